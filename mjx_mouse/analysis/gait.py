"""Gait events and tied-belt gait summary from decimated traces (NumPy, outside jit).

Definitions (shared/reference/cpg_cerebellum_gait.md §5):
- touchdown (TD) / liftoff (LO): the first contact change of a transition that ends in a contact
  run (TD) or a run without contact (LO) of at least ``min_run`` seconds; shorter runs inside
  the transition (contact bounces, toe scuffs) do not move the date;
- stride: from one TD of a leg to its next TD; stride frequency = 1 / mean stride duration;
- duty factor: stance time / stride duration;
- relative phase: 2 pi (TD_right - TD_left) / stride_left, for the first right TD after each
  left TD (pi = perfect alternation);
- step length (Appendix A): x_self(TD_self) - x_other(TD_self);
- stance toe speed ratio: mean horizontal toe speed over the middle half of each stance,
  backwards positive, divided by the belt speed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import stats
from scipy.optimize import least_squares

LEG_NAMES = ("left", "right")


class Events(NamedTuple):
  touchdown: list[np.ndarray]  # per leg, sample indices
  liftoff: list[np.ndarray]    # per leg, sample indices (LO[i] ends the stance begun at TD[i])


def contact_runs(contact: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Runs of equal values of a 1-D bool trace: (start indices, lengths, values)."""
  c = np.asarray(contact, bool)
  if c.size == 0:
    return np.zeros(0, int), np.zeros(0, int), np.zeros(0, bool)
  edges = np.flatnonzero(np.diff(c.astype(np.int8))) + 1
  starts = np.concatenate([[0], edges])
  lengths = np.diff(np.concatenate([starts, [c.size]]))
  return starts, lengths, c[starts]


def transitions(contact: np.ndarray, min_samples: int) -> tuple[np.ndarray, np.ndarray]:
  """Indices and new values of the debounced contact's changes (1-D bool trace).

  A run persists when it lasts at least ``min_samples`` samples (the first run, the trace's
  initial state, always does). The debounced contact changes where two consecutive persistent
  runs differ, and the change is dated at the end of the earlier one, i.e. at the first raw
  change of the transition: the runs shorter than ``min_samples`` between them (bounces, scuffs)
  are part of it. Two persistent runs of the same value with short runs between are one run.
  """
  starts, lengths, values = contact_runs(contact)
  if starts.size == 0:
    return np.zeros(0, int), np.zeros(0, bool)
  keep = lengths >= max(1, min_samples)
  keep[0] = True
  p = np.flatnonzero(keep)
  change = values[p[1:]] != values[p[:-1]]
  at = (starts[p[:-1]] + lengths[p[:-1]])[change]
  return at, values[p[1:]][change]


def debounce(contact: np.ndarray, min_samples: int) -> np.ndarray:
  """The debounced 1-D contact trace (see :func:`transitions`): the initial state, then a change
  at the first raw change of every transition that ends in a run of ``min_samples`` or more."""
  c = np.asarray(contact, bool)
  if c.size == 0:
    return c.copy()
  at, new = transitions(c, min_samples)
  out = np.empty_like(c)
  bounds = np.concatenate([[0], at, [c.size]])
  vals = np.concatenate([[c[0]], new])
  for a, b, v in zip(bounds[:-1], bounds[1:], vals):
    out[a:b] = v
  return out


def detect_events(contact: np.ndarray, min_samples: int) -> Events:
  """TD/LO indices per leg from a (T, 2) contact trace; each TD is paired with its LO.

  Same rule as the online recorder (``core/recorder.py``): an event is dated at the first
  contact change of a transition that ends in a run of at least ``min_samples`` samples, so
  the dates do not depend on ``min_samples`` while the bounces and scuffs are shorter than it
  and the stance and swing runs longer.
  """
  tds, los = [], []
  for leg in range(contact.shape[1]):
    at, new = transitions(contact[:, leg], min_samples)
    td, lo = at[new], at[~new]
    lo = np.array([lo[lo > t][0] if np.any(lo > t) else -1 for t in td], int)
    tds.append(td); los.append(lo)
  return Events(tds, los)


def flickers(time: np.ndarray, contact: np.ndarray, t_start: float = 0.5,
             min_run: float = 0.008) -> tuple[np.ndarray, np.ndarray]:
  """Brief contact changes per leg in a (T, 2) raw contact trace from ``t_start`` on.

  Returns (short, stances) (2,) each: the runs of contact or of no contact shorter than
  ``min_run`` s, and the contact runs at least that long, the first and last (cut-off) runs
  left out; the rule of ``shared/checks/contact_flicker.py``. A clean gait has short = 0.
  """
  time = np.asarray(time)
  dt = float(np.median(np.diff(time)))
  keep = time >= t_start
  short, stances = np.zeros(2, int), np.zeros(2, int)
  for leg in range(contact.shape[1]):
    _, lengths, values = contact_runs(np.asarray(contact)[keep, leg] > 0.5)
    lengths, values = lengths[1:-1] * dt, values[1:-1]
    brief = lengths < min_run - 1e-9
    short[leg] = int(brief.sum())
    stances[leg] = int((values & ~brief).sum())
  return short, stances


def swing_clearance(time: np.ndarray, contact: np.ndarray, toe_z: np.ndarray, radius: float,
                    t_start: float = 2.0, min_run: float = 0.01) -> list[np.ndarray]:
  """Minimum toe height above the belt surface (m) in the middle half of each swing, per leg.

  Swings run from a liftoff to the next touchdown (:func:`detect_events`); the height is the
  toe sphere's lowest point, ``toe_z - radius`` (belt top at z = 0). Only swings that start at
  or after ``t_start`` and end inside the trace count.
  """
  time = np.asarray(time)
  dt = float(time[1] - time[0])
  n = max(1, int(round(min_run / dt)))
  out = []
  for leg in range(contact.shape[1]):
    at, new = transitions(np.asarray(contact)[:, leg] > 0.5, n)
    td, lo = at[new], at[~new]
    vals = []
    for l in lo:
      nxt = td[td > l]
      if time[l] < t_start or not nxt.size:
        continue
      a, b = l + (nxt[0] - l) // 4, l + 3 * (nxt[0] - l) // 4
      if b > a:
        vals.append(float(np.min(toe_z[a:b, leg]) - radius))
    out.append(np.array(vals))
  return out


def tied_summary(time: np.ndarray, contact: np.ndarray, toe_x: np.ndarray,
                 belt_speed: np.ndarray, n_resets: np.ndarray | None = None,
                 t_start: float = 2.0, min_run: float = 0.01, finite: bool = True) -> dict:
  """Gait summary over ``time >= t_start`` of a tied-belt trial.

  Args:
    time: (T,) s, uniformly sampled.
    contact: (T, 2) bool toe contact, left and right.
    toe_x: (T, 2) m horizontal toe position (world frame, forward +).
    belt_speed: (T, 2) m/s belt surface speeds (backwards +).
    n_resets: (T, 2) cumulative hip-reflex phase resets, optional.
  Returns:
    A JSON-ready dict (NaN where undefined).
  """
  dt = float(time[1] - time[0])
  ev = detect_events(contact, max(1, int(round(min_run / dt))))
  t0 = t_start
  nan = float("nan")
  out = {"finite": bool(finite), "t_start_s": t0, "t_end_s": float(time[-1])}
  stride_durs, duty, stance_times, speed_ratio, step_len, n_strides = [], [], [], [], [], []
  vx = np.gradient(toe_x, dt, axis=0)
  for leg in range(2):
    td, lo = ev.touchdown[leg], ev.liftoff[leg]
    keep = time[td] >= t0
    td, lo = td[keep], lo[keep]
    sd, df, st, sr, sl = [], [], [], [], []
    for i in range(len(td) - 1):
      if lo[i] < 0 or lo[i] > td[i + 1]:
        continue
      stride = time[td[i + 1]] - time[td[i]]
      stance = time[lo[i]] - time[td[i]]
      sd.append(stride); df.append(stance / stride); st.append(stance)
      a, b = td[i] + (lo[i] - td[i]) // 4, td[i] + 3 * (lo[i] - td[i]) // 4
      if b > a:
        v_belt = np.mean(belt_speed[a:b, leg])
        sr.append(float(-np.mean(vx[a:b, leg]) / v_belt) if v_belt > 0 else nan)
    for i in range(len(td)):
      sl.append(float(toe_x[td[i], leg] - toe_x[td[i], 1 - leg]))
    stride_durs += sd; duty.append(df); stance_times.append(st); speed_ratio.append(sr)
    step_len.append(sl); n_strides.append(len(sd))
  mean = lambda x: float(np.mean(x)) if len(x) else nan
  out["stride_frequency_hz"] = 1.0 / mean(stride_durs) if stride_durs else nan
  for leg, name in enumerate(LEG_NAMES):
    out[f"duty_factor_{name}"] = mean(duty[leg])
    out[f"stance_time_{name}_s"] = mean(stance_times[leg])
    out[f"stance_toe_speed_ratio_{name}"] = mean(speed_ratio[leg])
    out[f"step_length_{name}_m"] = mean(step_len[leg])
  # Relative phase of right TDs within left strides (circular mean).
  tl = ev.touchdown[0][time[ev.touchdown[0]] >= t0]
  tr = ev.touchdown[1][time[ev.touchdown[1]] >= t0]
  phases = []
  for i in range(len(tl) - 1):
    nxt = tr[(tr > tl[i]) & (tr <= tl[i + 1])]
    if len(nxt):
      phases.append(2 * math.pi * (time[nxt[0]] - time[tl[i]]) / (time[tl[i + 1]] - time[tl[i]]))
  if phases:
    z = np.mean(np.exp(1j * np.array(phases)))
    out["relative_phase_rad"] = float(np.mod(np.angle(z), 2 * math.pi))
    out["phase_locking"] = float(abs(z))
  else:
    out["relative_phase_rad"] = nan
    out["phase_locking"] = nan
  out["n_strides"] = int(min(n_strides))
  if n_resets is not None:
    m = time >= t0
    fired = n_resets[m][-1] - n_resets[m][0] if m.any() else np.zeros(2)
    out["resets_per_stride"] = float(np.sum(fired) / max(1, sum(n_strides)))
  out["step_length_m"] = mean(step_len[0] + step_len[1])
  return out


def summary_from_trace(trace, finite: bool, t_start: float = 2.0) -> dict:
  """:func:`tied_summary` of one (unbatched) :class:`rollout.Trace`."""
  return tied_summary(np.asarray(trace.time), np.asarray(trace.contact),
                      np.asarray(trace.toe)[..., 0], np.asarray(trace.belt_speed),
                      np.asarray(trace.n_resets), t_start=t_start, finite=bool(finite))


# --- Per-stride parameters from the online recorder (Appendix A) ------------------------

STRIDE_FIELDS = ("t_touchdown", "t_liftoff", "stance_time", "stance_length", "step_time",
                 "step_length", "centre_of_oscillation", "double_support", "ds_online", "e_t",
                 "y", "y_spatial")


def stride_parameters(td_t, td_x, td_x_other, lo_t, lo_x, ds_online, e_t, y,
                      y_spatial=None) -> dict:
  """Appendix A parameters per leg and stride from the recorder buffers (2, K) each.

  Stride k of a leg starts at its k-th touchdown. With o the other leg:
    stance_time = t_LO - t_TD;  stance_length = x(t_TD) - x(t_LO);
    step_length = x_self(t_TD,self) - x_other(t_TD,self);
    centre_of_oscillation = (x(t_TD) + x(t_LO)) / 2 (world x; the pelvis is fixed);
    step_time   = t_TD,self - (latest t_TD,o before it);
    double_support (DS ending with this leg's liftoff) = t_LO,self - t_TD,o for the first
      t_TD,o after t_TD,self (the other leg's touchdown during this stance); negative when
      that touchdown comes after the liftoff (no double support); NaN if it never comes.
  ``ds_online`` is the cerebellum's timer estimate (0 instead of negative); ``y_spatial`` the
  spatial channel's output (NaN when not given). Missing events
  (NaN in the buffers, e.g. a stance without a recorded liftoff) give NaN, never a wrong pair.
  """
  td_t, lo_t = np.asarray(td_t, float), np.asarray(lo_t, float)
  out = {"t_touchdown": td_t, "t_liftoff": lo_t,
         "stance_time": lo_t - td_t,
         "stance_length": np.asarray(td_x, float) - np.asarray(lo_x, float),
         "step_length": np.asarray(td_x, float) - np.asarray(td_x_other, float),
         "centre_of_oscillation": 0.5 * (np.asarray(td_x, float) + np.asarray(lo_x, float)),
         "ds_online": np.asarray(ds_online, float), "e_t": np.asarray(e_t, float),
         "y": np.asarray(y, float),
         "y_spatial": np.full(td_t.shape, np.nan) if y_spatial is None
         else np.asarray(y_spatial, float)}
  step_time = np.full(td_t.shape, np.nan)
  ds = np.full(td_t.shape, np.nan)
  for leg in range(2):
    other = td_t[1 - leg]
    other = np.sort(other[np.isfinite(other)])
    for k, t in enumerate(td_t[leg]):
      if not np.isfinite(t):
        continue
      before = other[other < t]
      if before.size:
        step_time[leg, k] = t - before[-1]
      after = other[other > t]
      if after.size and np.isfinite(lo_t[leg, k]):
        # the other leg's next touchdown must belong to this stride (before our next TD)
        nxt = td_t[leg, k + 1] if k + 1 < td_t.shape[1] else np.inf
        if not np.isfinite(nxt) or after[0] < nxt:
          ds[leg, k] = lo_t[leg, k] - after[0]
  out["step_time"] = step_time
  out["double_support"] = ds
  return out


def recorder_strides(rec, fast: int | None = None) -> dict:
  """:func:`stride_parameters` of one (unbatched) ``recorder.RecorderState``.

  Legs are (left, right), or (slow, fast) when the fast leg's index ``fast`` is given.
  """
  s = stride_parameters(rec.td_t, rec.td_x, rec.td_x_other, rec.lo_t, rec.lo_x, rec.ds,
                        rec.e_t, rec.y, getattr(rec, "y_spatial", None))
  if fast is None:
    return s
  order = [1 - fast, fast]
  return {k: v[order] for k, v in s.items()}


# --- Split-belt metrics ------------------------------------------------------------------

EARLY_STRIDES = 5    # first strides of a period
LATE_STRIDES = 10    # last strides of a period
ADAPT_TOL_S = 0.002  # |e_t| tolerance that counts as adapted, s
ADAPT_RUN = 5        # consecutive strides within the tolerance


def strides_within(e: np.ndarray, tol: float = ADAPT_TOL_S, run: int = ADAPT_RUN) -> float:
  """Strides until |e| stays within ``tol`` for ``run`` consecutive strides (NaN if never)."""
  ok = np.abs(np.asarray(e)) <= tol
  for k in range(len(ok) - run + 1):
    if np.all(ok[k:k + run]):
      return float(k)
  return float("nan")


# Why a fit gives no time constant (the ``*_code`` metrics; ``TAU_CODES[code]``): 0 a time
# constant; 1 fewer than ``min_strides`` finite strides; 2 the least-squares fit failed (or its
# covariance is singular); 3 nothing decays (|A| or |e_0 - c| below TAU_MIN_AMPLITUDE_S); 4 a
# parameter ended at a bound of the fit (tau at TAU_BOUNDS: a step, or no decay at all); 5 tau
# longer than the fitted window (less than 63 % of the decay is seen, so tau is not measured);
# 6 tau below one stride (a step between two strides: the strides cannot resolve a decay); 7 the
# residuals zig-zag (their lag-1 autocorrelation below PERIOD2_R1: a period-2 gait that the
# curve does not describe, e.g. a transient of its first strides).
TAU_CODES = ("ok", "too_few_strides", "fit_failed", "no_decay", "at_bound", "beyond_window",
             "sub_stride", "zigzag")
TAU_BOUNDS = (0.05, 1e4)      # strides, bounds of tau in both fits
TAU_MIN_AMPLITUDE_S = 1e-3    # s, a decay smaller than this is "nothing decays"
TAU_MIN_STRIDES = 8
_AT_BOUND_REL = 0.01          # within 1 % of a bound counts as "at the bound"


def _tau_code(tau: float, amplitude: float, n: int, at_bound: bool, resid_r1: float) -> int:
  if abs(amplitude) < TAU_MIN_AMPLITUDE_S:
    return TAU_CODES.index("no_decay")
  if at_bound or tau <= TAU_BOUNDS[0] * (1 + _AT_BOUND_REL) or tau >= TAU_BOUNDS[1] / (1 + _AT_BOUND_REL):
    return TAU_CODES.index("at_bound")
  if tau > n:
    return TAU_CODES.index("beyond_window")
  if tau < 1.0:
    return TAU_CODES.index("sub_stride")
  if resid_r1 < PERIOD2_R1:
    return TAU_CODES.index("zigzag")
  return 0


def saturated_decay(n, c, d0, tau, e_max=math.inf):
  """The response of the bounded learning rule: e_n = c + E asinh(sinh(d0 / E) exp(-n / tau)),
  E = ``e_max`` (s), d0 = e_0 - c (s), tau (strides).

  It solves de/dn = -(E / tau) tanh((e - c) / E), the continuous form of the teaching signal
  e_max tanh(e_t / e_max) acting on a linear loop: while |e - c| >> E the error falls on a linear
  ramp of slope E / tau, once |e - c| << E it decays exponentially with time constant tau. With
  E = inf it is the exponential c + d0 exp(-n / tau).
  """
  n = np.asarray(n, float)
  if not math.isfinite(e_max):
    return c + d0 * np.exp(-n / tau)
  return c + e_max * np.arcsinh(np.sinh(d0 / e_max) * np.exp(-n / tau))


def _fit(model, n, e, p0, lo, hi):
  """Least squares of ``model(n, *p)`` to e inside [lo, hi]: (p, covariance or None, ok)."""
  lo, hi = np.asarray(lo, float), np.asarray(hi, float)
  p0 = np.clip(np.asarray(p0, float), lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
  try:
    r = least_squares(lambda p: model(n, *p) - e, p0, bounds=(lo, hi), method="trf",
                      x_scale="jac", max_nfev=5000)
  except (ValueError, FloatingPointError):
    return None, None, False
  if not r.success or not np.all(np.isfinite(r.x)):
    return None, None, False
  dof = len(e) - len(p0)
  cov = None
  if dof > 0:
    jtj = r.jac.T @ r.jac
    if np.linalg.cond(jtj) < 1e12:
      cov = np.linalg.inv(jtj) * (2 * r.cost / dof)
  at_bound = bool(np.any(np.abs(np.asarray(r.active_mask)) > 0))
  r1 = lag1_autocorrelation(r.fun)  # NaN (no test) for residuals at rounding
  return r.x, (cov, at_bound, r1 if math.isfinite(r1) else 0.0), True


def adaptation_fits(e: np.ndarray, e_max: float = math.inf,
                    min_strides: int = TAU_MIN_STRIDES) -> dict:
  """The two adaptation fits of an error series e_n (s, one per stride, n from 0):

  - ``tau_adapt_strides``: e_n = c + A exp(-n / tau) (tau in ``TAU_BOUNDS``);
  - ``tau_sat_strides``: the bounded rule's :func:`saturated_decay` with E = ``e_max`` (the
    run's teaching-signal bound; inf: the same exponential), with ``tau_sat_ci_low`` /
    ``_high``, a 95 % CI from the fit's covariance (t quantile, in log tau; it assumes
    independent residuals, so it is too narrow when the strides zig-zag, see ``period2_*``).

  A time constant is NaN unless its ``*_code`` (``TAU_CODES``) is 0: never a bound returned as
  a value. The CI is NaN with the time constant, or when the covariance is singular.
  """
  nan = float("nan")
  out = {"tau_adapt_strides": nan, "tau_adapt_code": float(TAU_CODES.index("too_few_strides")),
         "tau_sat_strides": nan, "tau_sat_ci_low": nan, "tau_sat_ci_high": nan,
         "tau_sat_code": float(TAU_CODES.index("too_few_strides"))}
  e = np.asarray(e, float)
  e = e[np.isfinite(e)]
  if len(e) < min_strides:
    return out
  n = np.arange(len(e), dtype=float)
  lu = np.log(TAU_BOUNDS)
  u0 = math.log(max(1.0, len(e) / 5))
  # exponential: (c, A, log tau)
  exp_model = lambda n, c, a, u: c + a * np.exp(-n / np.exp(u))
  p, info, ok = _fit(exp_model, n, e, (e[-1], e[0] - e[-1], u0), (-1.0, -1.0, lu[0]),
                     (1.0, 1.0, lu[1]))
  if not ok:
    out["tau_adapt_code"] = float(TAU_CODES.index("fit_failed"))
  else:
    tau = math.exp(p[2])
    code = _tau_code(tau, p[1], len(e), info[1], info[2])
    out["tau_adapt_code"] = float(code)
    out["tau_adapt_strides"] = tau if code == 0 else nan
  # the saturated rule: (c, d0, log tau)
  sat = lambda n, c, d0, u: saturated_decay(n, c, d0, np.exp(u), e_max)
  p, info, ok = _fit(sat, n, e, (e[-1], e[0] - e[-1], u0), (-1.0, -1.0, lu[0]), (1.0, 1.0, lu[1]))
  if not ok:
    out["tau_sat_code"] = float(TAU_CODES.index("fit_failed"))
    return out
  tau = math.exp(p[2])
  code = _tau_code(tau, p[1], len(e), info[1], info[2])
  if code == 0 and info[0] is None:
    code = TAU_CODES.index("fit_failed")
  out["tau_sat_code"] = float(code)
  if code == 0:
    se = math.sqrt(max(info[0][2, 2], 0.0))
    q = stats.t.ppf(0.975, len(e) - 3)
    out.update(tau_sat_strides=tau, tau_sat_ci_low=math.exp(p[2] - q * se),
               tau_sat_ci_high=math.exp(p[2] + q * se))
  return out


def adaptation_tau(e: np.ndarray, min_strides: int = TAU_MIN_STRIDES) -> float:
  """Adaptation time constant (strides) of e_n = c + A exp(-n / tau), least squares; NaN
  unless the fit gives one (:func:`adaptation_fits`, ``tau_adapt_code``)."""
  return adaptation_fits(e, min_strides=min_strides)["tau_adapt_strides"]


PERIOD2_R1 = -0.5   # lag-1 autocorrelation of the stride-by-stride DS below which a period is period-2
PERIOD2_MIN_STRIDES = 8


def lag1_autocorrelation(x: np.ndarray, min_strides: int = PERIOD2_MIN_STRIDES) -> float:
  """sum (x_k - m)(x_k+1 - m) / sum (x_k - m)^2 over the finite values in order (NaN with
  fewer than ``min_strides`` or no variance). A stride-to-stride zig-zag gives about -1."""
  x = np.asarray(x, float)
  x = x[np.isfinite(x)]
  if len(x) < min_strides:
    return float("nan")
  d = x - x.mean()
  den = float(np.sum(d * d))
  if den <= 1e-18 * len(x):  # constant (to rounding)
    return float("nan")
  return float(np.sum(d[:-1] * d[1:]) / den)


def stride_period(t_td: np.ndarray, t_lo: np.ndarray, t_split: float, t_post: float) -> np.ndarray:
  """Period index per stride: 0 baseline, 1 split, 2 post, -1 transition or incomplete.

  A stride belongs to a period only if its touchdown and its liftoff both fall inside it; the
  stride during which the belts change speed is a transition stride, in no window.
  """
  p_td = np.where(t_td < t_split, 0, np.where(t_td < t_post, 1, 2))
  p_lo = np.where(t_lo < t_split, 0, np.where(t_lo < t_post, 1, 2))
  ok = np.isfinite(t_td) & np.isfinite(t_lo) & (p_td == p_lo)
  return np.where(ok, p_td, -1)


PERIODS = ("baseline", "split", "post")  # stride_period indices 0, 1, 2


def split_metrics(strides: dict, fast: int, t_split: float, t_post: float,
                  e_max: float = math.inf) -> dict:
  """Per-run summary from the fast leg's strides (e_t recorded with each fast-leg stride).

  Strides are assigned to periods by :func:`stride_period`. Windows (fixed up front): early =
  first 5 strides of a period, late = last 10 strides. ``strides_to_adapt``: split strides
  until |e_t| <= 2 ms for 5 consecutive strides; ``strides_to_deadapt``: the same in post;
  ``aftereffect_s``: mean e_t of early post. Fits of the split e_t (:func:`adaptation_fits`,
  E = ``e_max``, the run's teaching-signal bound). Period-2 per period: ``ds_lag1_<period>`` is
  the lower of the two limbs' :func:`lag1_autocorrelation` of their DS (each limb's strides of
  that period), ``period2_<period>`` 1 if it is below ``PERIOD2_R1``, else 0 (NaN if
  undefined). ``late_split_stance_<limb>_s``: mean stance time of the limb's last 10 split
  strides (slow = the other leg than ``fast``).
  """
  per = stride_period(strides["t_touchdown"][fast], strides["t_liftoff"][fast], t_split, t_post)
  e = strides["e_t"][fast]
  ok = np.isfinite(e)
  base, split, post = (e[ok & (per == k)] for k in (0, 1, 2))
  mean = lambda x: float(np.mean(x)) if len(x) else float("nan")
  out = {
      "baseline_asym_s": mean(base[-LATE_STRIDES:]),
      "early_split_asym_s": mean(split[:EARLY_STRIDES]),
      "late_split_asym_s": mean(split[-LATE_STRIDES:]),
      "strides_to_adapt": strides_within(split),
      "aftereffect_s": mean(post[:EARLY_STRIDES]),
      "late_post_asym_s": mean(post[-LATE_STRIDES:]),
      "strides_to_deadapt": strides_within(post),
      "n_split_strides": int(len(split)),
      "n_post_strides": int(len(post)),
  }
  out.update(adaptation_fits(split, e_max=e_max))
  legs = {"slow": 1 - fast, "fast": fast}
  leg_per = {j: stride_period(strides["t_touchdown"][j], strides["t_liftoff"][j], t_split, t_post)
             for j in legs.values()}
  for k, name in enumerate(PERIODS):
    r1 = [lag1_autocorrelation(strides["double_support"][j][leg_per[j] == k])
          for j in legs.values()]
    r1 = [r for r in r1 if np.isfinite(r)]
    low = min(r1) if r1 else float("nan")
    out[f"ds_lag1_{name}"] = low
    out[f"period2_{name}"] = float(low < PERIOD2_R1) if np.isfinite(low) else float("nan")
  for limb, j in legs.items():
    st = strides["stance_time"][j][(leg_per[j] == 1) & np.isfinite(strides["stance_time"][j])]
    out[f"late_split_stance_{limb}_s"] = mean(st[-LATE_STRIDES:])
  return out
