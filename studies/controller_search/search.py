"""Batched random search for CPG weights and timings that give a walking gait.

How the controller in models/controller.toml was tuned (docs/parameters.md). Candidates are
drawn around the current parameter file (weights log-normally, timings normally), each is run
at 6 and 12 m/min tied belts in one vmapped batch, and scored on the issue's gait criteria.
Writes every candidate's gait numbers and the best candidates to --out (JSON).

  python -m studies.controller_search.search --n 16 --duration 4          # CPU smoke run
  python -m studies.controller_search.search --n 2048 --duration 7 --out runs/search.json   # GPU
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import time
from pathlib import Path

import jax
import numpy as np

from mjx_mouse.analysis import gait
from mjx_mouse.core import model, muscles, params as P, rollout as R

# Free weights (muscle, pulse) with anatomical meaning; all other weights stay as in the file.
FREE_WEIGHTS = [
    ("PMA", "F"), ("TA", "F"), ("POP", "F"), ("SM", "F"),
    ("PMA", "E1"), ("RF", "E1"), ("TA", "E1"),
    ("CF", "E2"), ("SM", "E2"), ("RF", "E2"), ("SOL", "E2"), ("LG", "E2"),
    ("CF", "E3"), ("SOL", "E3"), ("LG", "E3"), ("RF", "E3"),
]
PULSE = {"F": 0, "E1": 1, "E2": 2, "E3": 3}
SPEEDS_M_PER_MIN = (6.0, 12.0)


def sample(base: P.Params, names: tuple[str, ...], n: int, rng: np.random.Generator,
           w_sigma: float, t_sigma: float) -> list[dict]:
  """n candidate override dicts (candidate 0 = the base itself)."""
  w0 = np.asarray(base.cpg.weights)
  on0, du0 = np.asarray(base.cpg.onset), np.asarray(base.cpg.duration)
  th0 = float(base.cpg.hip_threshold)
  out = []
  for i in range(n):
    w = w0.copy()
    on, du, th = on0.copy(), du0.copy(), th0
    if i > 0:
      for m, j in FREE_WEIGHTS:
        mi = names.index(m)
        val = max(w[mi, PULSE[j]], 0.02) * math.exp(rng.normal(0, w_sigma))
        w[mi, PULSE[j]] = min(val, 1.0)
      # Contiguous pulses: F starts at 0; E1, E2, E3 onsets move, durations follow.
      cut = np.sort(on0[1:] + rng.normal(0, t_sigma, 3))
      cut = np.clip(cut, 0.8, 2 * math.pi - 0.3)
      on = np.concatenate([[0.0], cut])
      du = np.diff(np.concatenate([on, [2 * math.pi]]))
      th = th0 + rng.normal(0, 0.08)
    out.append({"weights": w, "onset": on, "duration": du, "hip_threshold": th})
  return out


def apply(base: P.Params, cand: dict, speed: float) -> P.Params:
  p = P.replace(base, "cpg.weights", cand["weights"])
  p = P.replace(p, "cpg.onset", cand["onset"])
  p = P.replace(p, "cpg.duration", cand["duration"])
  p = P.replace(p, "cpg.hip_threshold", cand["hip_threshold"])
  return P.with_tied_speed(p, speed)


def score(g6: dict, g12: dict, angle_excess_deg: float, duty: float = 0.625,
          duty_halfwidth: float = 0.125) -> float:
  """Lower is better; 0 would meet every target at its centre."""
  def sq(x, lo, hi):
    if not np.isfinite(x):
      return 25.0
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return ((x - c) / h) ** 2
  s = sq(g6["stride_frequency_hz"], 2.0, 4.0)
  d0, d1 = duty - duty_halfwidth, duty + duty_halfwidth
  s += sq(g6["duty_factor_left"], d0, d1) + sq(g6["duty_factor_right"], d0, d1)
  s += sq(g6["relative_phase_rad"], math.pi - 0.4, math.pi + 0.4)
  s += sq(g6["stance_toe_speed_ratio_left"], 0.85, 1.15) + sq(g6["stance_toe_speed_ratio_right"], 0.85, 1.15)
  s += sq(g6.get("resets_per_stride", 0.0), 0.8, 1.2)
  s += sq(g12["relative_phase_rad"], math.pi - 0.5, math.pi + 0.5)
  st6 = 0.5 * (g6["stance_time_left_s"] + g6["stance_time_right_s"])
  st12 = 0.5 * (g12["stance_time_left_s"] + g12["stance_time_right_s"])
  s += 0.0 if st12 < 0.9 * st6 else 4.0
  s += angle_excess_deg ** 2
  s += 5.0 * (not g6["finite"]) + 5.0 * (not g12["finite"])
  return float(s)


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--n", type=int, default=16, help="candidates (each runs at 6 and 12 m/min)")
  ap.add_argument("--duration", type=float, default=5.0, help="s per trial")
  ap.add_argument("--settle", type=float, default=2.0, help="s discarded before measuring")
  ap.add_argument("--chunk", type=int, default=4096, help="simulations per batch")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--w-sigma", type=float, default=0.35, help="log-normal sigma of the weights")
  ap.add_argument("--t-sigma", type=float, default=0.25, help="rad, sigma of the pulse onsets")
  ap.add_argument("--controller", default=None, help="controller.toml to start from")
  ap.add_argument("--duty", type=float, default=0.625, help="target duty factor at 6 m/min")
  ap.add_argument("--duty-halfwidth", type=float, default=0.125)
  ap.add_argument("--start", default=None, help="a previous --out JSON: start from its best")
  ap.add_argument("--out", default="runs/gait_search.json")
  args = ap.parse_args(argv)

  hl = model.load()
  base, _ = P.default_params(controller_file=args.controller)
  _, names = muscles.load_params(model.MODELS_DIR / "muscles.toml")
  if args.start:
    best = json.loads(Path(args.start).read_text())["rows"][0]["candidate"]
    base = apply(base, {k: np.asarray(v) for k, v in best.items()}, 6.0)
  rng = np.random.default_rng(args.seed)
  cands = sample(base, names, args.n, rng, args.w_sigma, args.t_sigma)
  sims = [apply(base, c, v) for c in cands for v in SPEEDS_M_PER_MIN]
  cfg = R.SimConfig(duration=args.duration, record_every=8)
  run = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))
  lo, hi = np.asarray(hl.joint_range)[0, :, 0], np.asarray(hl.joint_range)[0, :, 1]
  results = []
  t0 = time.time()
  for start in range(0, len(sims), args.chunk):
    batch = P.stack(sims[start:start + args.chunk])
    s, tr = run(batch)
    tm, ct, tx = np.asarray(tr.time), np.asarray(tr.contact), np.asarray(tr.toe[..., 0])
    bs, nr, ang = np.asarray(tr.belt_speed), np.asarray(tr.n_resets), np.asarray(tr.angles)
    fin = np.asarray(s.finite)
    for k in range(len(tm)):
      m = tm[k] >= args.settle
      excess = float(np.rad2deg(max(0.0, np.max(ang[k][m] - hi), np.max(lo - ang[k][m]))))
      g = gait.tied_summary(tm[k], ct[k], tx[k], bs[k], nr[k], t_start=args.settle,
                            finite=bool(fin[k]))
      g["angle_excess_deg"] = excess
      results.append(g)
    done = min(start + args.chunk, len(sims))
    rate = done / (time.time() - t0)
    print(f"{done}/{len(sims)} sims, {rate:.1f} sims/s, ETA {(len(sims) - done) / rate:.0f} s",
          flush=True)
  rows = []
  for i, c in enumerate(cands):
    g6, g12 = results[2 * i], results[2 * i + 1]
    sc = score(g6, g12, max(g6["angle_excess_deg"], g12["angle_excess_deg"]), args.duty,
               args.duty_halfwidth)
    rows.append({"score": sc, "candidate": {k: np.asarray(v).tolist() for k, v in c.items()},
                 "gait_6": g6, "gait_12": g12})
  rows.sort(key=lambda r: r["score"])
  Path(args.out).parent.mkdir(parents=True, exist_ok=True)
  Path(args.out).write_text(json.dumps({"args": vars(args), "device": str(jax.devices()[0]),
                                        "wall_s": time.time() - t0, "rows": rows}, indent=1))
  print(f"base score {next(r['score'] for r in rows if r['candidate']['weights'] == np.asarray(base.cpg.weights).tolist()):.3f}")
  for r in rows[:5]:
    g6, g12 = r["gait_6"], r["gait_12"]
    print(f"score {r['score']:.3f}: f={g6['stride_frequency_hz']:.2f} duty={g6['duty_factor_left']:.2f}/"
          f"{g6['duty_factor_right']:.2f} phase={g6['relative_phase_rad']:.2f} toe="
          f"{g6['stance_toe_speed_ratio_left']:.2f}/{g6['stance_toe_speed_ratio_right']:.2f} "
          f"resets={g6.get('resets_per_stride', 0):.2f} stance6={g6['stance_time_left_s']:.3f} "
          f"stance12={g12['stance_time_left_s']:.3f} excess={g6['angle_excess_deg']:.1f}")


if __name__ == "__main__":
  main()
