"""Claim 4 (learning changes the fast limb's stance less than the slow limb's) measured per leg:
stance, swing and stride times, and where in the cycle each leg's stance ends (the hip-reflex
phase reset), with the cerebellar output held at y = 0 and at an adapted value.

  python -m studies.claim4_resets [--out docs/learning/claim4.json] [--d RATIO=D ...]

Learning off; y0 = (-d/2, +d/2) (slow left, fast right) from the start; 1 s tied, then the split
to the end (``--duration``); the strides of the last ``--window`` s are summarised. Per leg:
stance / swing / stride time (mean, s), resets per stride, the phase the leg had reached when
its reset fired (``phase_at_reset``: the advanced phase, in the window [lo, 2 pi) of
controller.toml), the fraction of cycles that ended without a reset (``missed``: the phase
wrapped past 2 pi), and the hip angle at touchdown and liftoff. Defaults: d = 0 and the zero
crossing d* of e_t(d) at 1.5x and 2.0x (``--d``, rad; docs/learning/sensitivity.csv).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import jax

from mjx_mouse import experiment as X
from mjx_mouse.analysis import gait
from mjx_mouse.config import spec as SP
from mjx_mouse.core import params as P
from mjx_mouse.engine import driver
from mjx_mouse.paths import REPO
from studies.provenance import git_commit


def measure(trace, fast: int, t0: float, window_lo: float, thr: float) -> dict:
  t = np.asarray(trace.time)
  keep = t >= t0
  out = {}
  for limb, leg in (("slow", 1 - fast), ("fast", fast)):
    c = np.asarray(trace.contact)[:, leg]
    dt = float(t[1] - t[0])
    ev = gait.detect_events(np.asarray(trace.contact), max(1, int(round(0.01 / dt))))
    td, lo = ev.touchdown[leg], ev.liftoff[leg]
    sel = (t[td] >= t0) & (lo >= 0)
    td, lo = td[sel], lo[sel]
    stance = t[lo] - t[td]
    stride = np.diff(t[td])
    swing = t[td[1:]] - t[lo[:-1]]
    ph = np.asarray(trace.phase)[:, leg]
    nres = np.asarray(trace.n_resets)[:, leg]
    fired = np.flatnonzero(np.diff(nres) > 0) + 1
    fired = fired[t[fired] >= t0]
    # phase the leg had reached when its reset fired: the phase one sample before, advanced
    before = ph[fired - 1]
    wraps = np.flatnonzero((np.diff(ph) < -3.0)) + 1          # phase went past 2 pi or reset
    wraps = wraps[t[wraps] >= t0]
    missed = np.setdiff1d(wraps, fired)                        # wrapped without a reset
    hip = np.asarray(trace.angles)[:, leg, 0]
    # downward crossings of the hip threshold: the phase the leg had then (a crossing before
    # the window opens cannot reset the phase: the reset is edge-triggered)
    cross = np.flatnonzero((hip[:-1] >= thr) & (hip[1:] < thr)) + 1
    cross = cross[t[cross] >= t0]
    ph_cross = ph[cross - 1]
    out[limb] = {
        "stance_s": float(np.mean(stance)), "swing_s": float(np.mean(swing)),
        "stride_s": float(np.mean(stride)), "n_strides": int(len(stride)),
        "resets_per_stride": float(len(fired) / max(1, len(stride))),
        "phase_at_reset_rad": float(np.mean(before)) if len(before) else float("nan"),
        "phase_at_reset_min_rad": float(np.min(before)) if len(before) else float("nan"),
        "at_window_start": float(np.mean(before < window_lo + 0.1)) if len(before) else float("nan"),
        "missed_fraction": float(len(missed) / max(1, len(wraps))),
        "hip_at_touchdown_rad": float(np.mean(hip[td])),
        "hip_at_liftoff_rad": float(np.mean(hip[lo])),
        "duty": float(np.mean(stance[:-1] / stride)) if len(stride) else float("nan"),
        "hip_crossings_per_stride": float(len(cross) / max(1, len(stride))),
        "phase_at_hip_crossing_rad": float(np.mean(ph_cross)) if len(cross) else float("nan"),
        "crossing_before_window": float(np.mean(ph_cross < window_lo)) if len(cross) else float("nan"),
    }
  return out


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m studies.claim4_resets",
                               description=__doc__.splitlines()[0])
  ap.add_argument("--out", type=Path, default=REPO / "docs" / "learning" / "claim4.json")
  ap.add_argument("--d", nargs="*", default=["1.5=0", "1.5=0.724", "2.0=0", "2.0=1.18"],
                  help="RATIO=D pairs (D = y_fast - y_slow, rad)")
  ap.add_argument("--duration", type=float, default=9.0)
  ap.add_argument("--window", type=float, default=4.0)
  ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
  a = ap.parse_args(argv)
  pairs = [tuple(float(x) for x in s.split("=")) for s in a.d]
  spec = SP.RunSpec(protocol=SP.ProtocolSpec(duration_s=a.duration, ratio=2.0, t_split_s=1.0,
                                             t_post_s=a.duration),
                    learning=SP.LearningSpec(enabled=False),
                    sim=SP.SimSpec(record_every=2))
  r = SP.resolve(spec)
  plist, seeds = [], []
  for seed in a.seeds:
    base = P.replace(r.params, "phase0", SP.seed_phase0(seed))
    for q, d in pairs:
      plist.append(P.replace(P.replace(base, "protocol.ratio", q), "cerebellum.y0", [-d / 2, d / 2]))
      seeds.append(seed)
  pairs = pairs * len(a.seeds)
  t0 = time.time()
  state, trace = driver.runner(r.hindlimb, r.sim, batched=True)(P.stack(plist))
  jax.block_until_ready(state.data.qpos)
  wall = time.time() - t0
  lo = float(np.asarray(r.params.cpg.reset_window)[0])
  thr = float(r.params.cpg.hip_threshold)
  rows = []
  for c, (q, d) in enumerate(pairs):
    one = jax.tree.map(lambda x: np.asarray(x)[c], trace)
    rows.append({"ratio": q, "d_rad": d, "seed": seeds[c],
                 **measure(one, 1, a.duration - a.window, lo, thr)})
  res = {"rows": rows, "reset_window_rad": np.asarray(r.params.cpg.reset_window).tolist(),
         "hip_threshold_rad": thr, "seeds": a.seeds,
         "duration_s": a.duration, "window_s": a.window, "commit": git_commit(),
         "machine": X.machine_info(wall_s=round(wall, 1)),
         "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
  a.out.parent.mkdir(parents=True, exist_ok=True)
  a.out.write_text(json.dumps(res, indent=1))
  for row in rows:
    print(row["ratio"], row["d_rad"], row["seed"], {k: {kk: round(vv, 4) for kk, vv in v.items()}
                                       for k, v in row.items() if isinstance(v, dict)})
  return 0


if __name__ == "__main__":
  sys.exit(main())
