"""Pre-screen of controller files on the split-belt experiment (tuning problem 3).

Each controller TOML gets the experiment's runs (ratios x cerebellum x seeds of the experiment
TOML, its learning rule, cells built by the sweep's own ``resolve_batch``); controllers whose
``[sim]`` tables agree run as one batch (the CPU cost is set by the number of physics steps more
than by the batch). Prints the checks of shared/checks/experiment_summary.py on each controller's
seed means. A screen only: the result to report comes from ``mjx-mouse experiment`` and the
shared checker.

  python -m studies.tuning.screen_claims A.toml B.toml --t-split 2 --t-post 22 --duration 24 \
      --seeds 1 --out screen.json
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from mjx_mouse import experiment as X
from mjx_mouse.analysis import gait
from mjx_mouse.analysis.claims import mean_checks
from mjx_mouse.config.batch import resolve_batch
from mjx_mouse.core import rollout as R
from mjx_mouse.paths import CONFIGS_DIR

KEYS = ("early_split_asym_s", "late_split_asym_s", "aftereffect_s", "strides_to_adapt")


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("controllers", nargs="+", help="controller TOML files")
  ap.add_argument("--config", default=str(CONFIGS_DIR / "paper.toml"))
  ap.add_argument("--t-split", type=float, default=None)
  ap.add_argument("--t-post", type=float, default=None)
  ap.add_argument("--duration", type=float, default=None)
  ap.add_argument("--seeds", type=int, default=1)
  ap.add_argument("--out", default=None, help="JSON with every controller's rows")
  a = ap.parse_args(argv)
  cfg = X.load_config(a.config)
  pr = cfg["protocol"]
  for k, v in (("t_split_s", a.t_split), ("t_post_s", a.t_post), ("duration_s", a.duration)):
    if v is not None:
      pr[k] = v
  cfg = X.with_seeds(cfg, a.seeds)
  fast = X.FAST_SIDES.index(pr["fast_side"])
  e_max = float(cfg["learning"].get("e_max", float("inf")))
  groups: dict = {}  # sim config -> [(file, sweep cfg, params batch)]
  with tempfile.TemporaryDirectory() as tmp:
    for i, f in enumerate(a.controllers):
      c = {**cfg, "controller": {"file": str(Path(f).resolve())}}
      scfg = X.sweep_config(c, Path(tmp) / str(i))
      hl, sim, batch, _ = resolve_batch(scfg.batch)
      sim = dataclasses.replace(sim, record_every=0)
      n = scfg.batch.n_cells
      groups.setdefault(repr(sim), (hl, sim, []))[2].append((f, scfg, batch, n))
  out = {}
  for hl, sim, members in groups.values():
    batch = jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]),
                         *[m[2] for m in members])
    t0 = time.time()
    state, _ = jax.jit(jax.vmap(functools.partial(R.rollout, hl, sim)))(batch)
    jax.block_until_ready(state)
    wall = time.time() - t0
    print(f"{len(members)} controller(s) x {members[0][3]} runs, {pr['duration_s']:g} s: "
          f"{wall:.0f} s on {jax.devices()[0]}", flush=True)
    rec = jax.tree.map(np.asarray, state.recorder)
    finite = np.asarray(state.finite)
    i = 0
    for f, scfg, _, n in members:
      runs = []
      for c in range(n):
        lab = scfg.batch.values(c)
        one = jax.tree.map(lambda x: x[i], rec)
        s = gait.recorder_strides(one, fast=fast)
        m = gait.split_metrics(s, 1, pr["t_split_s"], pr["t_post_s"], e_max=e_max)
        runs.append({"ratio": float(lab["protocol.ratio"]),
                     "cerebellum": bool(lab["cerebellum.enabled"]), "seed": int(lab["seed"]),
                     "finite": bool(finite[i]), **{k: float(m[k]) for k in KEYS}})
        i += 1
      rows = []
      for q in cfg["runs"]["ratio"]:
        for on in cfg["runs"]["cerebellum"]:
          sel = [r for r in runs if r["ratio"] == float(q) and r["cerebellum"] == bool(on)]
          rows.append({"ratio": float(q), "cerebellum": bool(on),
                       **{k: float(np.nanmean([r[k] for r in sel])) for k in KEYS}})
      bad, strides = mean_checks(rows)
      out[f] = {"rows": rows, "runs": runs, "failures": bad, "wall_s": wall}
      print(f"{f}: strides to adapt {strides}; without e_t early/late (ms) "
            + ", ".join(f"{r['early_split_asym_s'] * 1e3:.0f}/{r['late_split_asym_s'] * 1e3:.0f}"
                        for r in rows if not r["cerebellum"])
            + "; with " + ", ".join(f"{r['early_split_asym_s'] * 1e3:.0f}/"
                                    f"{r['late_split_asym_s'] * 1e3:.1f} ae "
                                    f"{r['aftereffect_s'] * 1e3:.1f}" for r in rows if r["cerebellum"])
            + (f"; FAIL {bad}" if bad else "; all claims pass"), flush=True)
  if a.out:
    Path(a.out).write_text(json.dumps({"argv": sys.argv[1:], "protocol": pr, "seeds": a.seeds,
                                       "controllers": out}, indent=1, default=float))
  return 0


if __name__ == "__main__":
  sys.exit(main())
