"""Tuned values judged in the ordinary rollout (float32, the file's solver, smooth pulses, hard
reset and contacts, event recorder on, cerebellum off so y stays at ``knob.y``), and the
``[success]`` judgement of such a check."""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import numpy as np

from mjx_mouse.analysis import gait
from mjx_mouse.config import spec as SP
from mjx_mouse.config.batch import BatchSpec, resolve_batch
from mjx_mouse.core import params as P, rollout as R
from mjx_mouse.tuning.spec import KNOBS, TuneSpec

GAIT_CHECK_KEYS = ("finite", "stride_frequency_hz", "duty_factor_left", "duty_factor_right",
                   "relative_phase_rad", "phase_locking", "stance_toe_speed_ratio_left",
                   "stance_toe_speed_ratio_right", "step_length_m", "n_strides",
                   "resets_per_stride")
CHECK_RECORD_EVERY = 4  # physics steps per trace sample of a check run
CHECK_MIN_DURATION_S = 4.0  # a check run lasts at least this long
CHECK_SETTLE_S = 1.0  # strides counted from max(this, settle_s)


def check_batch(runs: list[SP.RunSpec], xs: dict) -> tuple:
  """The batch of the check runs: every point at every belt speed, speed-major (row
  ``j * N + i`` is point ``i`` at speed ``j``), resolved as one :class:`BatchSpec` (an axis of
  belt speeds, an axis of points; each value a mapping of the leaves it sets).

  Args:
    runs: the base run specification per belt speed (:meth:`TuneSpec.run_spec` at that speed
      with the check's sim settings); they differ in the belt speed only.
    xs: the points' values, {tuning name (``knob.*`` or a dotted leaf): (N, ...) bounded}.

  Returns:
    ``(hindlimb, sim, params)``: the model and static settings the runs share, and the batched
    Params (leading axis ``len(runs) * N``; the free values as float32).
  """
  base = runs[0]
  for run in runs:
    if run.replace(protocol=base.protocol) != base or dataclasses.replace(
        run.protocol, base_speed_m_per_min=base.protocol.base_speed_m_per_min) != base.protocol:
      raise ValueError("check runs must differ in the belt speed only")
  n = len(next(iter(xs.values())))
  speeds = [{"protocol.base_speed": run.protocol.base_speed_m_per_min * P.M_PER_MIN}
            for run in runs]
  points = [{KNOBS.get(name, name): np.asarray(v[i], np.float32).tolist()
             for name, v in xs.items()} for i in range(n)]
  r = resolve_batch(BatchSpec(base, {"belt_speed": speeds, "point": points}))
  return r.hindlimb, r.sim, r.params


def hard_check(spec: TuneSpec, x: dict, duration: float | None = None) -> dict:
  """The free values x (bounded, {name: array}) in the ordinary ``rollout``: :func:`hard_checks`
  of one point. One belt speed: its summary dict; several: ``{"per_speed": [...], "finite"}``."""
  return hard_checks(spec, {n: np.asarray(v)[None] for n, v in x.items()}, duration)[0]


def hard_checks(spec: TuneSpec, xs: dict, duration: float | None = None) -> list[dict]:
  """Points xs ({name: (N, ...)} bounded values) in the ordinary ``rollout``, all N (x belt
  speeds) as one vmapped batch.

  Returns per point the ``gait.tied_summary`` keys (gait; with several belt speeds
  ``{"per_speed": [one dict per speed], "finite"}``) or the recorder's mean DS_s, DS_f and e_t
  over the strides after the settle time (symmetry).
  """
  s = spec.sim
  fast = s.fast
  n = len(next(iter(xs.values())))
  t_start = max(CHECK_SETTLE_S, s.settle_s)
  runs = [spec.run_spec(duration or max(CHECK_MIN_DURATION_S, s.duration_s), speed).replace(
      sim=SP.SimSpec(record_every=CHECK_RECORD_EVERY, smooth_pulses=True)) for speed in s.speeds]
  hl, sim, params = check_batch(runs, xs)
  roll = jax.jit(jax.vmap(functools.partial(R.rollout, hl, sim)))
  state, trace = jax.tree.map(np.asarray, roll(params))
  out = []
  for i in range(n):
    per = []
    for j in range(len(s.speeds)):
      st_i, tr_i = jax.tree.map(lambda a: a[j * n + i], (state, trace))
      if spec.objective.name == "gait":
        g = gait.summary_from_trace(tr_i, bool(st_i.finite), t_start=t_start)
        short, stances = gait.flickers(tr_i.time, tr_i.contact, t_start=t_start)
        per.append({k: g[k] for k in GAIT_CHECK_KEYS}
                   | {"flickers_per_stride": float(np.max(short / np.maximum(stances, 1)))})
        continue
      st = gait.recorder_strides(st_i.recorder, fast=fast)  # rows (slow, fast)
      keep = np.isfinite(st["t_touchdown"]) & (st["t_touchdown"] >= t_start)
      ds = st["double_support"]
      ds_s = float(np.nanmean(np.where(keep[0], ds[0], np.nan)))
      ds_f = float(np.nanmean(np.where(keep[1], ds[1], np.nan)))
      per.append({"finite": bool(st_i.finite), "ds_slow_s": ds_s, "ds_fast_s": ds_f,
                  "e_t_s": ds_s - ds_f, "n_strides": int(min(keep.sum(1)))})
    out.append(per[0] if len(per) == 1 else
               {"per_speed": per, "finite": all(d["finite"] for d in per)})
  return out


def term_values(check: dict, term: str) -> list[float]:
  """The hard-check values of a gait term (per leg where the summary has two)."""
  if term in ("duty_factor", "stance_toe_speed_ratio"):
    return [check[f"{term}_left"], check[f"{term}_right"]]
  return [check[term]]


def success(spec: TuneSpec, check: dict) -> dict:
  """Judges a :func:`hard_checks` result against the spec's ``[success]`` criteria.

  Returns ``{"reached": bool, "terms": {term: {"values", "target", "ok"}}}`` (per belt speed
  with several); ``reached`` is None when the spec states no criteria."""
  if not spec.success:
    return {"reached": None, "terms": {}}
  checks = check["per_speed"] if "per_speed" in check else [check]
  terms, reached = {}, bool(check["finite"])
  for k, c in spec.success.items():
    kind, val = next(iter(c.items()))
    rows = []
    for j, ch in enumerate(checks):
      target = spec.objective.target(k, j)
      vals = term_values(ch, k)
      if kind == "range":
        ok = all(val[0] <= v <= val[1] for v in vals)
      else:
        d = val if kind == "abs" else val * abs(target)
        err = [abs((v - target + math.pi) % (2 * math.pi) - math.pi) if k == "relative_phase_rad"
               else abs(v - target) for v in vals]
        ok = all(e <= d for e in err)  # NaN fails
      rows.append({"values": vals, "target": target, "ok": bool(ok)})
      reached &= bool(ok)
    terms[k] = rows if len(rows) > 1 else rows[0]
  return {"reached": reached, "terms": terms}
