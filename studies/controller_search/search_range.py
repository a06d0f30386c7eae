"""Batched random search for a controller that walks cleanly over a range of belt speeds.

Extends ``search.py`` (same candidate sampling around a controller file, same vmapped runs) to
the clean-gait criteria: each candidate runs at the tied speeds ``--speeds`` and at the split
belts ``--splits`` in one batch, and is scored on
- a clean swing: no contact run shorter than 8 ms (``gait.flickers``), the flexion pulse
  starting before the toe leaves the belt (``lead``, ms), the toe well above the belt in the
  middle of each swing (``gait.swing_clearance``);
- entrainment: about one hip-reflex reset per stride at every speed, stride frequency rising
  and stance time falling with the belt speed, 1:1 stepping in split belts;
- the 6 m/min gait of ``shared/checks/gait_summary.py`` (frequency, duty factor, phase, toe
  moving with the belt) and the joint limits.
Rounds (``--rounds N:W_SIGMA:T_SIGMA,...``) each start from the best candidate so far.

  python -m studies.controller_search.search_range --rounds 2:0.3:0.2 --duration 3 --out runs/smoke.json
  python -m studies.controller_search.search_range --rounds 1024:0.35:0.25,1024:0.15:0.1 --out $OUT/s.json
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import multiprocessing as mp
import os
import time
from pathlib import Path

import jax
import numpy as np

from mjx_mouse.analysis import gait
from mjx_mouse.core import model, muscles, params as P, protocol, rollout as R
from studies.controller_search.search import PULSE

# The weights of search.py plus co-activations a stance that extends the hip may need.
FREE_WEIGHTS = [
    ("PMA", "F"), ("TA", "F"), ("POP", "F"), ("SM", "F"),
    ("PMA", "E1"), ("RF", "E1"), ("TA", "E1"), ("CF", "E1"), ("SM", "E1"),
    ("CF", "E2"), ("SM", "E2"), ("RF", "E2"), ("SOL", "E2"), ("LG", "E2"), ("TA", "E2"),
    ("CF", "E3"), ("SOL", "E3"), ("LG", "E3"), ("RF", "E3"), ("SM", "E3"), ("TA", "E3"),
]
M_PER_MIN = 1.0 / 60.0


def sample(base: P.Params, names, n: int, rng, w_sigma: float, t_sigma: float) -> list[dict]:
  """n candidates around ``base`` (candidate 0 = base): weights log-normal (floor 0.03 so a zero
  weight can grow), contiguous pulse cuts, hip threshold, reset window [lo, hi]."""
  w0 = np.asarray(base.cpg.weights)
  on0 = np.asarray(base.cpg.onset)
  th0 = float(base.cpg.hip_threshold)
  win0 = np.asarray(base.cpg.reset_window, float)
  out = []
  for i in range(n):
    w, on, th, win = w0.copy(), on0.copy(), th0, win0.copy()
    if i > 0:
      for m, j in FREE_WEIGHTS:
        mi = names.index(m)
        w[mi, PULSE[j]] = min(max(w[mi, PULSE[j]], 0.03) * math.exp(rng.normal(0, w_sigma)), 1.0)
      cut = np.clip(np.sort(on0[1:] + rng.normal(0, t_sigma, 3)), 0.8, 2 * math.pi - 0.3)
      on = np.concatenate([[0.0], cut])
      th = th0 + rng.normal(0, 0.3 * t_sigma + 0.02)
      hi = float(np.clip(win0[1] + rng.normal(0, t_sigma), 4.3, 6.2))
      lo = float(np.clip(win0[0] + rng.normal(0, t_sigma), 2.8, hi - 0.3))
      win = np.array([lo, hi])
    du = np.diff(np.concatenate([on, [2 * math.pi]]))
    out.append({"weights": w, "onset": on, "duration": du, "hip_threshold": th,
                "reset_window": win})
  return out


def apply(base: P.Params, cand: dict) -> P.Params:
  p = base
  for k in ("weights", "onset", "duration", "hip_threshold", "reset_window"):
    p = P.replace(p, f"cpg.{k}", np.asarray(cand[k]))
  return p


def conditions(speeds, splits, t_split):
  """(label, protocol) per condition: tied speeds, then (slow, fast) split belts, fast right."""
  out = [(f"tied_{v:g}", protocol.tied(v * M_PER_MIN)) for v in speeds]
  for slow, fast in splits:
    out.append((f"split_{slow:g}_{fast:g}", protocol.split_belt(slow * M_PER_MIN, fast / slow,
                                                                t_split, 1e3)))
  return out


# --- per-simulation metrics (NumPy, in worker processes) -------------------------------

_G = {}  # the batch of map_batch, inherited by its forked workers (the traces are not pickled)


def _call(fn, k: int):
  return fn(_G, k)


def map_batch(fn, batch: dict, workers: int) -> list:
  """``[fn(batch, k) for k]`` over the simulations k of ``batch`` (per-simulation arrays with a
  leading simulation axis, ``time`` among them, and shared constants), in ``workers`` forked
  processes when ``workers`` > 1; ``fn`` is a module-level function (it is pickled)."""
  _G.clear()
  _G.update(batch)
  n = len(batch["time"])
  if workers <= 1:
    return [fn(batch, k) for k in range(n)]
  with mp.get_context("fork").Pool(workers) as pool:
    return pool.map(functools.partial(_call, fn), range(n), chunksize=8)


def trace_batch(consts: dict, state, trace, **extra) -> dict:
  """The batch of :func:`map_batch` from a vmapped rollout: ``consts``, the arrays of the
  ``trace`` that :func:`metrics` reads, whether each simulation stayed finite, and ``extra``."""
  return dict(consts, time=np.asarray(trace.time), contact=np.asarray(trace.contact),
              toe=np.asarray(trace.toe), belt=np.asarray(trace.belt_speed),
              n_resets=np.asarray(trace.n_resets), phase=np.asarray(trace.phase),
              angles=np.asarray(trace.angles), finite=np.asarray(state.finite), **extra)


def lead_ms(time, contact, phase, n_debounce):
  """Per leg and stance: liftoff minus the first flexion onset (a phase reset or wrap to the F
  onset at 0) after that stance's touchdown, ms; negative when the toe left before it."""
  dt = float(time[1] - time[0])
  out = []
  for leg in range(2):
    at, new = gait.transitions(contact[:, leg], n_debounce)
    onsets = np.flatnonzero(np.diff(phase[:, leg]) < -math.pi) + 1
    vals = []
    for i in np.flatnonzero(new):
      nxt = np.flatnonzero(~new[i + 1:])
      if not nxt.size:
        continue
      td, lo = at[i], at[i + 1 + nxt[0]]
      k = onsets[(onsets > td) & (onsets <= lo + int(round(0.1 / dt)))]
      if k.size:
        vals.append(1e3 * (time[lo] - time[k[0]]))
    out.append(np.array(vals))
  return out


def metrics(a: dict, k: int) -> dict:
  """The gait numbers of simulation ``k`` of the batch ``a`` (see :func:`map_batch`)."""
  t, c = a["time"][k], a["contact"][k] > 0.5
  settle, radius = a["settle"], a["radius"]
  m = t >= settle
  g = gait.tied_summary(t, c, a["toe"][k][..., 0], a["belt"][k], a["n_resets"][k],
                        t_start=settle, finite=bool(a["finite"][k]))
  short, stances = gait.flickers(t, c, t_start=a["flicker_from"])
  g["flickers_per_stride"] = float(np.max(short / np.maximum(stances, 1)))
  clr = gait.swing_clearance(t, c, a["toe"][k][..., 2], radius, t_start=settle)
  g["clearance_min_mm"] = float(1e3 * min((x.min() for x in clr if x.size), default=np.nan))
  dt = float(t[1] - t[0])
  ld = lead_ms(t[m], c[m], a["phase"][k][m], max(1, int(round(0.01 / dt))))
  g["lead_min_ms"] = float(min((x.min() for x in ld if x.size), default=np.nan))
  g["lead_mean_ms"] = float(np.mean(np.concatenate(ld))) if sum(x.size for x in ld) else np.nan
  ang = a["angles"][k][m]
  lo, hi = a["joint_lo"], a["joint_hi"]
  g["angle_excess_deg"] = float(np.rad2deg(max(0.0, np.max(ang - hi), np.max(lo - ang))))
  ev = gait.detect_events(c[m], max(1, int(round(0.01 / dt))))
  g["n_td"] = [int(len(ev.touchdown[0])), int(len(ev.touchdown[1]))]
  nr = a["n_resets"][k][m]
  g["resets_per_leg"] = [int(nr[-1, 0] - nr[0, 0]), int(nr[-1, 1] - nr[0, 1])]
  return g


def sq(x, lo, hi, cap=10.0):
  if not np.isfinite(x):
    return cap
  c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
  return min(((x - c) / h) ** 2, cap)


def score(rows: dict, speeds) -> tuple[float, dict]:
  """Lower is better; the parts by name."""
  parts = {}
  for label, g in rows.items():
    s = 0.0
    s += 50.0 * (not g["finite"])
    s += 30.0 * min(g["flickers_per_stride"], 2.0) if np.isfinite(g["flickers_per_stride"]) else 60
    lead = g["lead_min_ms"]
    s += 10.0 if not np.isfinite(lead) else (3.0 * min(((6.0 - lead) / 6.0) ** 2, 3.0) if lead < 6.0 else 0.0)
    cl = g["clearance_min_mm"]
    s += 5.0 if not np.isfinite(cl) else (5.0 * ((1.5 - cl) / 1.5) ** 2 if cl < 1.5 else 0.0)
    s += g["angle_excess_deg"] ** 2
    per_leg = [r / max(n - 1, 1) for r, n in zip(g["resets_per_leg"], g["n_td"])]
    s += sum(4.0 * sq(r, 0.85, 1.15) for r in per_leg)
    if min(g["n_td"]) < 3:
      s += 25.0
    if label.startswith("split"):
      s += 10.0 * (abs(g["n_td"][0] - g["n_td"][1]) > 1)
    else:
      s += sq(g["relative_phase_rad"], math.pi - 0.5, math.pi + 0.5)
      w = 1.0 if label == "tied_6" else 0.5
      lo_r, hi_r = (0.85, 1.15) if label == "tied_6" else (0.75, 1.25)
      for leg in ("left", "right"):
        s += w * sq(g[f"stance_toe_speed_ratio_{leg}"], lo_r, hi_r)
      if label == "tied_6":
        s += sq(g["stride_frequency_hz"], 2.6, 3.8)
        for leg in ("left", "right"):
          s += sq(g[f"duty_factor_{leg}"], 0.5, 0.75)
    parts[label] = s
  f = [rows[f"tied_{v:g}"]["stride_frequency_hz"] for v in speeds]
  st = [0.5 * (rows[f"tied_{v:g}"]["stance_time_left_s"] + rows[f"tied_{v:g}"]["stance_time_right_s"])
        for v in speeds]
  mono = 0.0
  for i in range(len(speeds) - 1):
    mono += 3.0 * (not f[i + 1] > f[i] + 0.05) + 3.0 * (not st[i + 1] < 0.95 * st[i])
  parts["monotone"] = mono
  return float(sum(parts.values())), parts


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--rounds", default="16:0.35:0.25", help="N:W_SIGMA:T_SIGMA[,...]")
  ap.add_argument("--speeds", default="3,6,9,12,15", help="tied belt speeds, m/min")
  ap.add_argument("--splits", default="6:12,6:9", help="split belts SLOW:FAST (m/min), fast right")
  ap.add_argument("--duration", type=float, default=4.5, help="s per trial")
  ap.add_argument("--settle", type=float, default=1.5, help="s discarded before measuring")
  ap.add_argument("--t-split", type=float, default=1.0, help="s, split onset in the split trials")
  ap.add_argument("--chunk", type=int, default=8192, help="simulations per batch")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--controller", default=None, help="controller.toml to start from")
  ap.add_argument("--set", action="append", default=[],
                  help="override a start value, NAME=JSON (e.g. cpg.stance_hold=true)")
  ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
  ap.add_argument("--keep", type=int, default=20, help="rows written per round")
  ap.add_argument("--out", default="runs/gait_range_search.json")
  args = ap.parse_args(argv)

  speeds = [float(v) for v in args.speeds.split(",")]
  splits = [tuple(float(x) for x in s.split(":")) for s in args.splits.split(",") if s]
  hl = model.load()
  base, _ = P.default_params(controller_file=args.controller)
  for kv in args.set:
    name, val = kv.split("=", 1)
    base = P.replace(base, name, json.loads(val))
  _, names = muscles.load_params(model.MODELS_DIR / "muscles.toml")
  conds = conditions(speeds, splits, args.t_split)
  cfg = R.SimConfig(duration=args.duration, record_every=max(1, int(round(1e-3 / hl.timestep))))
  run = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))
  toe_geom = hl.mj_model.geom("toe_l").id
  consts = dict(settle=args.settle, flicker_from=max(0.5, args.t_split + 0.5 if splits else 0.5),
                radius=float(hl.mj_model.geom_size[toe_geom, 0]),
                joint_lo=np.asarray(hl.joint_range)[0, :, 0],
                joint_hi=np.asarray(hl.joint_range)[0, :, 1])
  rng = np.random.default_rng(args.seed)
  t_all = time.time()
  history, best = [], None
  for r_i, spec in enumerate(args.rounds.split(",")):
    n, ws, ts = spec.split(":")
    start = base if best is None else apply(base, best["candidate"])
    cands = sample(start, names, int(n), rng, float(ws), float(ts))
    sims = [apply(start, c)._replace(protocol=pr) for c in cands for _, pr in conds]
    results = []
    t0 = time.time()
    n_real = len(sims)
    chunk = min(args.chunk, n_real)
    sims += sims[-1:] * (-n_real % chunk)  # equal chunks: one compilation for every round
    for s0 in range(0, len(sims), chunk):
      tc = time.time()
      batch = P.stack(sims[s0:s0 + chunk])
      st, tr = run(batch)
      sims_batch = trace_batch(consts, st, tr)
      del tr
      t_sim = time.time() - tc
      results += map_batch(metrics, sims_batch, args.workers)
      print(f"round {r_i}: {min(s0 + chunk, n_real)}/{n_real} sims, sim {t_sim:.0f} s, "
            f"+analysis {time.time() - tc - t_sim:.0f} s", flush=True)
    results = results[:n_real]
    rows = []
    nc = len(conds)
    for i, c in enumerate(cands):
      by = {label: results[i * nc + j] for j, (label, _) in enumerate(conds)}
      sc, parts = score(by, speeds)
      rows.append({"score": sc, "parts": parts, "round": r_i,
                   "candidate": {k: np.asarray(v).tolist() for k, v in c.items()},
                   "gaits": by, "gait_6": by.get("tied_6")})
    base_score = rows[0]["score"]
    rows.sort(key=lambda r: r["score"])
    if best is None or rows[0]["score"] < best["score"]:
      best = rows[0]
    history.append({"round": r_i, "n": int(n), "w_sigma": float(ws), "t_sigma": float(ts),
                    "start_score": base_score, "best_score": rows[0]["score"],
                    "wall_s": time.time() - t0, "rows": rows[:args.keep]})
    print(f"round {r_i}: start {base_score:.2f} -> best {rows[0]['score']:.2f}", flush=True)
    for r in rows[:3]:
      print(json.dumps({k: round(v, 2) for k, v in r["parts"].items()}), flush=True)
    out = {"args": vars(args), "device": str(jax.devices()[0]), "wall_s": time.time() - t_all,
           "conditions": [label for label, _ in conds], "rows": [best], "rounds": history}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))  # after every round
  print(f"best score {best['score']:.3f} (round {best['round']}); wrote {args.out}")


if __name__ == "__main__":
  main()
