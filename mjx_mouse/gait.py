"""Gait events and tied-belt gait summary from decimated traces (NumPy, outside jit).

Definitions (shared/reference/cpg_cerebellum_gait.md §5):
- touchdown (TD) / liftoff (LO): onset / end of a toe-belt contact run, after runs shorter than
  ``min_run`` seconds (contact bounces, toe scuffs in swing) are merged into their neighbours;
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

LEG_NAMES = ("left", "right")


class Events(NamedTuple):
  touchdown: list[np.ndarray]  # per leg, sample indices
  liftoff: list[np.ndarray]    # per leg, sample indices (LO[i] ends the stance begun at TD[i])


def debounce(contact: np.ndarray, min_samples: int) -> np.ndarray:
  """Removes contact or swing runs shorter than ``min_samples`` (1-D bool), shortest first."""
  c = np.asarray(contact, bool).copy()
  if min_samples <= 1 or c.size == 0:
    return c
  while True:
    edges = np.flatnonzero(np.diff(c.astype(np.int8))) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [c.size]])
    lengths = ends - starts
    inner = np.arange(len(starts))[1:-1] if len(starts) > 2 else np.array([], int)
    short = [i for i in inner if lengths[i] < min_samples]
    if not short:
      return c
    i = min(short, key=lambda k: lengths[k])
    c[starts[i]:ends[i]] = ~c[starts[i]]


def detect_events(contact: np.ndarray, min_samples: int) -> Events:
  """TD/LO indices per leg from a (T, 2) contact trace; each TD is paired with its LO."""
  tds, los = [], []
  for leg in range(contact.shape[1]):
    c = debounce(contact[:, leg], min_samples).astype(np.int8)
    d = np.diff(c)
    td = np.flatnonzero(d == 1) + 1
    lo = np.flatnonzero(d == -1) + 1
    lo = np.array([lo[lo > t][0] if np.any(lo > t) else -1 for t in td], int)
    tds.append(td); los.append(lo)
  return Events(tds, los)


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
