"""Debounce independence of the online event dates with the default controller.

Runs the same trials (tied belts at ``--speeds`` and the paper's 1.5x and 2.0x splits on 6 m/min,
split from 2 s; the cerebellum on in the splits unless ``--no-learning``) with the recorder's debounce ``--debounces``
(s; SimConfig.debounce_s, the experiment's 10 ms among them) and reports, per trial, the largest
shift of any touchdown or liftoff date against the 10 ms debounce, in physics timesteps
(the criterion: at most one timestep between 5 and 20 ms), and whether the event counts agree.

  python -m studies.debounce_dates [--duration 10] [--out runs/debounce_dates.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import numpy as np



def main(argv=None):
  ap = argparse.ArgumentParser(prog="python -m studies.debounce_dates",
                               description=__doc__.splitlines()[0])
  ap.add_argument("--speeds", default="3,6,9,12,15", help="tied belt speeds, m/min (the default controller's stated range)")
  ap.add_argument("--ratios", default="1.5,2.0", help="split ratios on 6 m/min (cerebellum on)")
  ap.add_argument("--debounces", default="0.005,0.01,0.02", help="s")
  ap.add_argument("--duration", type=float, default=10.0)
  ap.add_argument("--no-learning", action="store_true", help="the splits with the cerebellum off")
  ap.add_argument("--out", default="runs/debounce_dates.json")
  a = ap.parse_args(argv)
  import jax
  from mjx_mouse.jaxsetup import enable_compilation_cache
  enable_compilation_cache()
  from mjx_mouse.core import model, params as P, protocol, rollout as R
  hl = model.load()
  base, sim = P.default_params()
  names, ps = [], []
  for v in (float(x) for x in a.speeds.split(",") if x):
    names.append(f"tied {v:g}")
    ps.append(base._replace(protocol=protocol.tied(v / 60)))
  for q in (float(x) for x in a.ratios.split(",") if x):
    names.append(f"split {q:g}x")
    p = base._replace(protocol=protocol.split_belt(0.1, q, 2.0, 1e3))
    ps.append(p._replace(cerebellum=p.cerebellum._replace(enabled=not a.no_learning)))
  batch = P.stack(ps)
  dates, wall = {}, {}
  for d in (float(x) for x in a.debounces.split(",")):
    cfg = R.SimConfig.from_table(sim, duration=a.duration, debounce_s=d)
    t0 = time.time()
    state, _ = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))(batch)
    jax.block_until_ready(state)
    wall[d] = time.time() - t0
    assert np.all(np.asarray(state.finite)), d
    dates[d] = (np.asarray(state.recorder.td_t), np.asarray(state.recorder.lo_t))
  dt = hl.timestep
  ref = dates[0.01]
  rows = []
  for i, name in enumerate(names):
    row = {"trial": name}
    for d, (td, lo) in dates.items():
      worst, same, first = 0.0, True, None
      for kind, got, want in (("td", td[i], ref[0][i]), ("lo", lo[i], ref[1][i])):
        for leg in range(2):
          g, w = got[leg][np.isfinite(got[leg])], want[leg][np.isfinite(want[leg])]
          # the last event may be cut off by the end of the trial for a long debounce
          n = min(len(g), len(w))
          same &= abs(len(g) - len(w)) <= 1
          if n:
            diff = np.abs(g[:n] - w[:n])
            worst = max(worst, float(np.max(diff)))
            k = np.flatnonzero(diff > 0.5 * dt)
            if k.size and (first is None or w[k[0]] < first["t_s"]):
              first = {"t_s": float(w[k[0]]), "event": kind, "leg": leg, "index": int(k[0]),
                       "shift_steps": round(float(diff[k[0]]) / dt, 3)}
      row[f"{d * 1e3:g} ms"] = {"max_shift_steps": round(worst / dt, 3), "counts_agree": bool(same),
                                "first_moved": first}
    rows.append(row)
  out = {"learning_in_splits": not a.no_learning, "timestep_s": dt, "duration_s": a.duration, "reference_debounce_s": 0.01,
         "wall_s": {f"{d:g}": w for d, w in wall.items()}, "rows": rows}
  Path(a.out).parent.mkdir(parents=True, exist_ok=True)
  Path(a.out).write_text(json.dumps(out, indent=1))
  for r in rows:
    print(r["trial"], {k: v["max_shift_steps"] for k, v in r.items() if k != "trial"},
          all(v["counts_agree"] for k, v in r.items() if k != "trial"),
          [v["first_moved"] for v in r.values() if isinstance(v, dict) and v["first_moved"]])
  print(f"wrote {a.out}")


if __name__ == "__main__":
  main()
