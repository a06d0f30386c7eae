"""Split-belt metrics as a mouse locomotion lab defines them (Darmohray et al. 2019, Neuron), per
stride and per component, from the per-stride parameters of :func:`gait.stride_parameters`.

Per leg and stride k (stride k starts at the leg's k-th touchdown):

- ``step_length_m``: the leg's toe x at its touchdown minus the other toe's x then (the step
  length at stance onset);
- ``double_support_pct``: the double support ending with this leg's liftoff (the other leg's
  touchdown to this leg's liftoff) as % of the stride (touchdown k to touchdown k + 1);
- ``centre_of_oscillation_m``: the midpoint of the toe's x at touchdown and at liftoff (the
  anterior and posterior extremes of the stance), relative to the fixed pelvis;
- ``stance_phase``: the other leg's touchdown as a fraction of this leg's stride (0.5 =
  alternation).

Symmetry of a metric: fast minus slow, stride by stride within a period (the k-th stride of the
fast leg against the k-th of the slow leg in that period). Note the sign against the
cerebellum's error e_t = DS_slow - DS_fast: a positive e_t is a negative DS symmetry.

Per component and run, :func:`component_summary` gives the baseline (mean of the last
``BASELINE_STRIDES`` tied strides), the initial perturbation (first ``EARLY_STRIDES`` split
strides minus baseline), the late split change (last ``LATE_FRACTION`` of split), the residual
fraction (late / initial), the time constant of c + A exp(-n / tau) over the split, the strides
until the running mean has covered 63 % of the change from the initial to the late value, the
after-effect (first ``EARLY_STRIDES`` washout strides minus baseline) as a fraction of the
initial perturbation, and the washout strides until the running mean is within 37 % of the
after-effect of the baseline.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from mjx_mouse.analysis import gait

COMPONENTS = ("step_length_m", "double_support_pct", "centre_of_oscillation_m", "stance_phase")
TEMPORAL = ("double_support_pct", "stance_phase")  # the rest are spatial
EARLY_STRIDES = 5        # first strides of split and of washout
BASELINE_STRIDES = 50    # last tied strides before the split
LATE_FRACTION = 0.1      # last tenth of the split
RUNNING_STRIDES = 10     # running mean for the 63 % and 37 % crossings
SUMMARY_KEYS = ("baseline", "initial", "late", "residual_fraction", "tau_strides",
                "strides_to_63", "aftereffect", "aftereffect_fraction", "strides_to_37_washout")


def per_leg(strides: dict) -> dict:
  """The four lab metrics per leg and stride, (2, K) each, from :func:`gait.stride_parameters`
  (or a stored run's stride variables: ``t_touchdown``, ``t_liftoff``, ``step_length``,
  ``double_support``, ``centre_of_oscillation``)."""
  td = np.asarray(strides["t_touchdown"], float)
  stride_time = np.full(td.shape, np.nan)
  stride_time[:, :-1] = td[:, 1:] - td[:, :-1]
  phase = np.full(td.shape, np.nan)
  for leg in range(2):
    other = td[1 - leg]
    other = np.sort(other[np.isfinite(other)])
    for k in range(td.shape[1] - 1):
      t0, t1 = td[leg, k], td[leg, k + 1]
      if not (np.isfinite(t0) and np.isfinite(t1)):
        continue
      inside = other[(other >= t0) & (other < t1)]
      if inside.size:
        phase[leg, k] = (inside[0] - t0) / (t1 - t0)
  return {"step_length_m": np.asarray(strides["step_length"], float),
          "double_support_pct": 100.0 * np.asarray(strides["double_support"], float) / stride_time,
          "centre_of_oscillation_m": np.asarray(strides["centre_of_oscillation"], float),
          "stance_phase": phase, "stride_time_s": stride_time}


def symmetry(strides: dict, fast: int, t_split: float, t_post: float) -> dict:
  """Per component and period (``gait.PERIODS``): the fast-minus-slow series, one value per
  stride pair of that period ({component: {period: (n,)}}); a stride belongs to a period when
  its touchdown and liftoff both fall inside it (:func:`gait.stride_period`)."""
  m = per_leg(strides)
  slow = 1 - fast
  period = [gait.stride_period(strides["t_touchdown"][j], strides["t_liftoff"][j], t_split,
                               t_post) for j in range(2)]
  out = {}
  for c in COMPONENTS:
    out[c] = {}
    for k, name in enumerate(gait.PERIODS):
      f = m[c][fast][(period[fast] == k)]
      s = m[c][slow][(period[slow] == k)]
      n = min(len(f), len(s))
      out[c][name] = f[:n] - s[:n]
  return out


def running_mean(x: np.ndarray, n: int = RUNNING_STRIDES) -> np.ndarray:
  """Centred mean over a window of ``n`` strides (k - n // 2 ... k + n - n // 2 - 1, cut at
  the ends), of the finite values in it (NaN-aware); same length as x."""
  x = np.asarray(x, float)
  ok = np.isfinite(x)
  cs = np.concatenate([[0.0], np.cumsum(np.where(ok, x, 0.0))])
  cn = np.concatenate([[0], np.cumsum(ok)])
  k = np.arange(len(x))
  lo = np.maximum(k - n // 2, 0)
  i = np.minimum(k + n - n // 2, len(x))
  cnt = cn[i] - cn[lo]
  with np.errstate(invalid="ignore", divide="ignore"):
    return np.where(cnt > 0, (cs[i] - cs[lo]) / cnt, np.nan)


def first_crossing(x: np.ndarray, done) -> float:
  """The first index where ``done(running_mean(x))`` holds and keeps holding for
  ``RUNNING_STRIDES`` strides (NaN if never)."""
  ok = done(running_mean(x))
  for k in range(len(ok) - RUNNING_STRIDES + 1):
    if np.all(ok[k:k + RUNNING_STRIDES]):
      return float(k)
  return float("nan")


NO_DECAY = 0.05  # |A| below this fraction of max |x|: no decay to fit (tau NaN)


def exp_tau(x: np.ndarray) -> float:
  """tau (strides) of x_n = c + A exp(-n / tau) by least squares over the finite values; NaN
  when the fit fails, tau ends at a bound (``gait.TAU_BOUNDS``: a step or no decay) or the
  amplitude |A| is below ``NO_DECAY`` of the series' largest magnitude (tau undefined)."""
  x = np.asarray(x, float)
  n = np.arange(len(x), dtype=float)[np.isfinite(x)]
  x = x[np.isfinite(x)]
  if len(x) < gait.TAU_MIN_STRIDES:
    return float("nan")
  scale = max(float(np.max(np.abs(x))), 1e-12)
  y = x / scale
  lo, hi = np.log(gait.TAU_BOUNDS)
  late = float(np.mean(y[-max(1, len(y) // 10):]))
  p0 = (late, y[0] - late, np.clip(math.log(max(1.0, len(y) / 5)), lo + 0.1, hi - 0.1))
  try:
    r = least_squares(lambda p: p[0] + p[1] * np.exp(-n / np.exp(p[2])) - y, p0,
                      bounds=((-10.0, -10.0, lo), (10.0, 10.0, hi)), method="trf")
  except (ValueError, FloatingPointError):
    return float("nan")
  u = float(r.x[2])
  if not r.success or u <= lo + 1e-3 or u >= hi - 1e-3 or abs(r.x[1]) < NO_DECAY:
    return float("nan")
  return math.exp(u)


def component_summary(series: dict) -> dict:
  """The summary of one component's symmetry series ({period: (n,)}): the ``SUMMARY_KEYS``
  (values in the component's unit, fractions of the initial perturbation, strides)."""
  base, split, post = (np.asarray(series[p], float) for p in gait.PERIODS)
  mean = lambda v: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
  b = mean(base[-BASELINE_STRIDES:])
  init = mean(split[:EARLY_STRIDES]) - b
  n_late = max(1, int(round(LATE_FRACTION * len(split))))
  late = mean(split[-n_late:]) - b
  ae = mean(post[:EARLY_STRIDES]) - b
  frac = lambda v: v / init if init != 0 and math.isfinite(init) else float("nan")
  change = late - init
  to63 = first_crossing(split - b, lambda r: (r - init) * np.sign(change) >= 0.63 * abs(change)) \
      if math.isfinite(change) and change != 0 else float("nan")
  to37 = first_crossing(post - b, lambda r: np.abs(r) <= 0.37 * abs(ae)) \
      if math.isfinite(ae) and ae != 0 else float("nan")
  return {"baseline": b, "initial": init, "late": late, "residual_fraction": frac(late),
          "tau_strides": exp_tau(split - b), "strides_to_63": to63, "aftereffect": ae,
          "aftereffect_fraction": frac(ae), "strides_to_37_washout": to37}


def run_summary(strides: dict, fast: int, t_split: float, t_post: float) -> dict:
  """{component: :func:`component_summary`} of one run."""
  sym = symmetry(strides, fast, t_split, t_post)
  return {c: component_summary(sym[c]) for c in COMPONENTS}


def reference_summary(split: np.ndarray, washout: np.ndarray) -> dict:
  """:func:`component_summary` of a reference curve, per stride and normalised by its first
  split error (baseline 0): e.g. the human two-rate curve or the mouse-like target of
  ``analysis.learning_fit``."""
  return component_summary({"baseline": np.zeros(BASELINE_STRIDES),
                            "split": np.asarray(split, float),
                            "post": np.asarray(washout, float)})
