"""The lab's split-belt metrics against hand values on synthetic strides."""

import math

import numpy as np
import pytest

from mjx_mouse.analysis import gait, lab_metrics as LM


def alternating(n=40, period=0.3, duty=0.6, lead=0.5, x_td=(0.010, 0.012), x_lo=(-0.006, -0.004)):
  """Two legs stepping with one period; the right leg touches down ``lead`` of a stride after
  the left. Toe x at touchdown / liftoff per leg (m)."""
  td = np.stack([np.arange(n) * period, (np.arange(n) + lead) * period])
  lo = td + duty * period
  td_x = np.stack([np.full(n, x_td[0]), np.full(n, x_td[1])])
  lo_x = np.stack([np.full(n, x_lo[0]), np.full(n, x_lo[1])])
  other = np.stack([np.full(n, x_lo[1]), np.full(n, x_lo[0])])  # the other toe, far back
  nan = np.full((2, n), np.nan)
  return gait.stride_parameters(td, td_x, other, lo, lo_x, nan, nan, nan)


def test_per_leg_metrics_equal_hand_values():
  m = LM.per_leg(alternating(duty=0.6, lead=0.5))
  k = slice(0, 30)
  # the other leg lands half a stride after this one: stance phase 0.5 for both legs
  assert np.allclose(m["stance_phase"][:, k], 0.5)
  # DS ending with this leg's liftoff: liftoff at 0.6 T, the other's touchdown at 0.5 T: 10 %
  assert np.allclose(m["double_support_pct"][:, k], 10.0)
  # centre of oscillation: midway between the touchdown and liftoff x
  assert np.allclose(m["centre_of_oscillation_m"][0, k], 0.002)
  assert np.allclose(m["centre_of_oscillation_m"][1, k], 0.004)
  assert np.allclose(m["stride_time_s"][:, k], 0.3)
  assert np.isnan(m["stride_time_s"][0, -1])  # the last stride has no next touchdown


def test_stance_phase_and_symmetry_of_a_shifted_gait():
  s = alternating(duty=0.6, lead=0.4)  # the right leg lands at 0.4 of the left's stride
  m = LM.per_leg(s)
  assert np.allclose(m["stance_phase"][0, :30], 0.4)
  assert np.allclose(m["stance_phase"][1, :30], 0.6)
  sym = LM.symmetry(s, fast=1, t_split=3.0, t_post=6.0)
  # fast (right) minus slow (left)
  assert np.allclose(sym["stance_phase"]["split"][:-1], 0.2)
  assert np.allclose(sym["centre_of_oscillation_m"]["split"], 0.002)
  # DS: left's ends 0.2 T after the right's touchdown, the right's 0.0 T after the left's
  assert np.allclose(sym["double_support_pct"]["split"][:-1], 0.0 - 20.0)


def test_component_summary_of_exponential_adaptation():
  n = np.arange(600.0)
  tau, c, a = 40.0, 0.2, 1.0
  split = c + (a - c) * np.exp(-n / tau)
  post = -0.5 * np.exp(-np.arange(300.0) / 15.0)
  r = LM.component_summary({"baseline": np.zeros(100), "split": split, "post": post})
  assert r["baseline"] == 0.0
  assert r["initial"] == pytest.approx(np.mean(split[:5]))
  assert r["late"] == pytest.approx(np.mean(split[-60:]))
  assert r["residual_fraction"] == pytest.approx(r["late"] / r["initial"])
  assert r["tau_strides"] == pytest.approx(tau, rel=1e-6)
  assert r["aftereffect_fraction"] == pytest.approx(np.mean(post[:5]) / np.mean(split[:5]))
  # where the curve has covered 63 % of the way from the initial to the late value (the
  # centred running mean of a convex curve lies a little above it: up to 2 strides later)
  target = r["initial"] + 0.63 * (r["late"] - r["initial"])
  want = -tau * math.log((target - c) / (a - c))
  assert want - 0.5 <= r["strides_to_63"] <= want + 2
  want = -15.0 * math.log(0.37 * abs(np.mean(post[:5])) / 0.5)
  assert want - 0.5 <= r["strides_to_37_washout"] <= want + 2


def test_a_flat_series_has_no_time_constant():
  flat = np.full(200, 0.3)
  r = LM.component_summary({"baseline": np.zeros(60), "split": flat, "post": np.zeros(50)})
  assert math.isnan(r["tau_strides"])
  assert r["residual_fraction"] == pytest.approx(1.0)
  assert math.isnan(r["strides_to_37_washout"])  # no after-effect to wash out


def test_reference_summaries_of_the_learning_targets():
  from mjx_mouse.analysis import learning_fit
  h = learning_fit.human_reference()
  r = LM.reference_summary(h["e"][h["split"]], h["e"][h["washout"]])
  # the two-rate model: a first washout error about 0.9 of the initial one, of opposite sign
  assert -1.0 < r["aftereffect_fraction"] < -0.7
  m = learning_fit.mouse_reference()
  ns = m["n_split"]
  r = LM.reference_summary(m["fit"][:ns], m["fit"][ns:])
  t = learning_fit.targets()["mouse_ds"]
  assert r["tau_strides"] == pytest.approx(t["tau_strides"], rel=1e-3)
  assert r["residual_fraction"] == pytest.approx(
      t["residual"] + (1 - t["residual"]) * math.exp(-(ns - 1) / t["tau_strides"]), abs=0.02)
