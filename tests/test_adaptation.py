"""Adaptation metrics that cannot lie: fits that return NaN with a reason instead of a bound,
the bounded learning rule's own model with its CI, and period-2 detection."""

import math

import numpy as np
import pytest

from mjx_mouse.analysis import gait as G

CODE = {name: float(i) for i, name in enumerate(G.TAU_CODES)}


def test_exponential_recovered_and_sat_model_with_e_max_inf_is_the_same():
  n = np.arange(60.0)
  e = 0.002 + 0.03 * np.exp(-n / 12.0)
  f = G.adaptation_fits(e)
  assert f["tau_adapt_strides"] == pytest.approx(12.0, rel=1e-4) and f["tau_adapt_code"] == 0
  assert f["tau_sat_strides"] == pytest.approx(12.0, rel=1e-4)
  assert f["tau_sat_ci_low"] <= 12.0 <= f["tau_sat_ci_high"]


@pytest.mark.parametrize("series, code", [
    (np.full(40, 0.03), "no_decay"),                                   # nothing decays
    (0.02 + 1e-4 * np.sin(np.arange(40.0)), "no_decay"),
    (np.r_[0.05, np.full(39, 0.01)], "sub_stride"),                    # a step, not a decay
    (0.03 - 1e-4 * np.arange(69.0), "beyond_window"),                  # tau >> the 69 strides
    (np.full(5, 0.03), "too_few_strides"),
    (0.02 + 0.01 * np.exp(-np.arange(60.0) / 3) + 0.004 * (-1.0) ** np.arange(60),
     "zigzag"),                                                        # a period-2 gait
])
def test_no_time_constant_is_nan_with_its_reason(series, code):
  f = G.adaptation_fits(series, e_max=0.01)
  for model in ("adapt", "sat"):
    assert math.isnan(f[f"tau_{model}_strides"]), (model, f)
    assert f[f"tau_{model}_code"] == CODE[code], (model, f)
  assert math.isnan(f["tau_sat_ci_low"]) and math.isnan(f["tau_sat_ci_high"])
  assert math.isnan(G.adaptation_tau(series))


def test_a_fit_ending_at_a_bound_is_nan():
  # a decay from +1 s to -1 s: the amplitude bound of the fit (|A| <= 1 s) is hit
  n = np.arange(40.0)
  e = -0.9 + 1.9 * np.exp(-n / 5.0)
  f = G.adaptation_fits(e)
  assert math.isnan(f["tau_adapt_strides"]) and f["tau_adapt_code"] == CODE["at_bound"]


def _bounded_rule(k, e0, e_max, n, noise=0.0, seed=0):
  """The learning rule on a linear loop: e_{n+1} = e_n - k e_max tanh(e_n / e_max)."""
  rng = np.random.default_rng(seed)
  e = [e0]
  for _ in range(n - 1):
    e.append(e[-1] - k * e_max * math.tanh(e[-1] / e_max))
  return np.array(e) + noise * rng.standard_normal(n)


def test_saturated_model_fits_the_bounded_rule_and_the_exponential_does_not():
  k, e_max = 0.08, 0.01  # tau = 1 / k = 12.5 strides once |e| << e_max
  e = _bounded_rule(k, 0.05, e_max, 70, noise=3e-4)
  f = G.adaptation_fits(e, e_max=e_max)
  tau = 1.0 / k  # the rule's gain per stride (the model is its continuous form)
  assert f["tau_sat_code"] == 0
  assert f["tau_sat_ci_low"] <= tau <= f["tau_sat_ci_high"]
  assert f["tau_sat_strides"] == pytest.approx(tau, rel=0.02)
  # a linear ramp then an exponential is no exponential: its fit gives no tau, or a wrong one
  assert f["tau_adapt_code"] != 0 or abs(f["tau_adapt_strides"] - tau) > 0.2 * tau
  # the model itself: a ramp of slope E / tau while |e| >> E
  ramp = G.saturated_decay(np.arange(3.0), 0.0, 0.1, 10.0, e_max)
  np.testing.assert_allclose(np.diff(ramp), -e_max / 10.0, rtol=1e-3)
  np.testing.assert_allclose(G.saturated_decay(np.arange(5.0), 0.0, 1e-5, 10.0, e_max),
                             1e-5 * np.exp(-np.arange(5.0) / 10.0), rtol=1e-6)


def test_lag1_autocorrelation():
  zig = np.where(np.arange(30) % 2 == 0, 0.010, 0.045)
  assert G.lag1_autocorrelation(zig) == pytest.approx(-29 / 30, abs=0.02)
  assert G.lag1_autocorrelation(np.exp(-np.arange(30) / 8.0)) > 0.5
  assert math.isnan(G.lag1_autocorrelation(np.full(30, 0.01)))   # no variance
  assert math.isnan(G.lag1_autocorrelation(zig[:5]))            # too few strides


def _strides(ds_split, n_base=20, n_post=20):
  """Synthetic (slow, fast) strides: 3 per second, split from t = n_base / 3."""
  k = n_base + len(ds_split) + n_post
  td = np.stack([np.arange(k) / 3.0 + 0.15, np.arange(k) / 3.0])
  s = {"t_touchdown": td, "t_liftoff": td + 0.2,
       "stance_time": np.stack([np.full(k, 0.2), np.full(k, 0.12)]),
       "e_t": np.zeros((2, k)), "double_support": np.full((2, k), 0.02)}
  i = np.arange(n_base, n_base + len(ds_split))
  s["double_support"][0, i] = ds_split
  s["e_t"][1, i] = 0.01
  return s, n_base / 3.0 - 0.01, (n_base + len(ds_split)) / 3.0 - 0.01


def test_period2_metric_per_period():
  zig = np.where(np.arange(40) % 2 == 0, 0.010, 0.045)
  s, t_split, t_post = _strides(zig)
  s["double_support"][:, :20] += 1e-4 * np.random.default_rng(0).standard_normal((2, 20))
  m = G.split_metrics(s, 1, t_split, t_post)
  assert m["period2_split"] == 1.0 and m["ds_lag1_split"] < -0.9
  assert m["period2_baseline"] == 0.0 or math.isnan(m["period2_baseline"])
  assert math.isnan(m["ds_lag1_post"]) and math.isnan(m["period2_post"])  # constant DS
  smooth = 0.01 + 0.03 * np.exp(-np.arange(40) / 8.0)
  m = G.split_metrics(_strides(smooth)[0], 1, t_split, t_post)
  assert m["period2_split"] == 0.0 and m["ds_lag1_split"] > 0.5
  assert m["late_split_stance_slow_s"] == pytest.approx(0.2)
  assert m["late_split_stance_fast_s"] == pytest.approx(0.12)
