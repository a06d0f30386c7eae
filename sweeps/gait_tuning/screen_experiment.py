"""Screens search_range.py candidates on the split-belt experiment (issue 14).

For each picked candidate (ROUND:RANK of a search JSON) runs the experiment's runs (ratios x
cerebellum of the experiment TOML, its learning rule) in one batch, optionally with a shorter
protocol, and prints the claims of shared/checks/experiment_summary.py per candidate.

  python sweeps/gait_tuning/screen_experiment.py sweeps/gait_tuning/gait_range_search_h200.json \
      1:11 1:15 --t-split 4 --t-post 24 --duration 34
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import search_range as S  # noqa: E402

from mjx_mouse import experiment as X  # noqa: E402
from mjx_mouse.analysis import gait  # noqa: E402
from mjx_mouse.core import model, params as P, rollout as R  # noqa: E402


def claims(rows):
  """The checks of shared/checks/experiment_summary.py on summary rows; (failures, strides)."""
  by = {(round(r["ratio"], 2), r["cerebellum"]): r for r in rows}
  bad, strides = [], []
  for q in (1.5, 1.7, 2.0):
    off, on = by[(q, False)], by[(q, True)]
    e0, e1 = off["early_split_asym_s"], off["late_split_asym_s"]
    if not abs(e1 - e0) <= 0.2 * abs(e0):
      bad.append(f"{q}x without: late {e1:.4f} vs early {e0:.4f}")
    l0, l1 = on["early_split_asym_s"], on["late_split_asym_s"]
    if not abs(l1) <= 0.5 * abs(l0):
      bad.append(f"{q}x with: late {l1:.4f} vs early {l0:.4f}")
    if not on["aftereffect_s"] * l0 < 0:
      bad.append(f"{q}x with: after-effect {on['aftereffect_s']:.4f}")
    strides.append(on["strides_to_adapt"])
  if not strides[0] < strides[1] < strides[2]:
    bad.append(f"strides to adapt {strides}")
  return bad, strides


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("search_json")
  ap.add_argument("picks", nargs="+", help="ROUND:RANK")
  ap.add_argument("--config", default=str(Path(__file__).resolve().parents[1] / "paper.toml"))
  ap.add_argument("--t-split", type=float, default=None)
  ap.add_argument("--t-post", type=float, default=None)
  ap.add_argument("--duration", type=float, default=None)
  ap.add_argument("--out", default=None, help="JSON with every candidate's summary rows")
  a = ap.parse_args(argv)
  cfg = X.load_config(a.config)
  pr = cfg["protocol"]
  for k, v in (("t_split_s", a.t_split), ("t_post_s", a.t_post), ("duration_s", a.duration)):
    if v is not None:
      pr[k] = v
  d = json.loads(Path(a.search_json).read_text())
  hl = model.load()
  base, sim = P.default_params()
  labels, plists = [], []
  for pick in a.picks:
    r, k = (int(x) for x in pick.split(":"))
    cand = d["rounds"][r]["rows"][k]["candidate"]
    lab, batch = X.build_runs(cfg, S.apply(base, cand))
    labels.append(lab)
    plists.append(batch)
  batch = jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *plists)
  sc = R.SimConfig.from_table(sim, duration=pr["duration_s"], record_every=0)
  t0 = time.time()
  state, _ = jax.jit(jax.vmap(functools.partial(R.rollout, hl, sc)))(batch)
  jax.block_until_ready(state)
  print(f"{len(a.picks)} candidates x {len(labels[0])} runs, {pr['duration_s']:g} s: "
        f"{time.time() - t0:.0f} s on {jax.devices()[0]}")
  rec = jax.tree.map(np.asarray, state.recorder)
  out = {}
  i = 0
  for pick, lab in zip(a.picks, labels):
    rows = []
    for l in lab:
      one = jax.tree.map(lambda x: x[i], rec)
      s = gait.recorder_strides(one, fast=l["fast"])
      m = gait.split_metrics(s, 1, pr["t_split_s"], pr["t_post_s"])
      rows.append({"ratio": l["ratio"], "cerebellum": l["cerebellum"], **m,
                   "finite": bool(np.asarray(state.finite)[i])})
      i += 1
    bad, strides = claims(rows)
    out[pick] = {"rows": rows, "failures": bad}
    print(f"{pick}: strides to adapt {strides}; early/late without "
          + ", ".join(f"{r['early_split_asym_s'] * 1e3:.0f}/{r['late_split_asym_s'] * 1e3:.0f}"
                      for r in rows if not r["cerebellum"])
          + "; with " + ", ".join(f"{r['early_split_asym_s'] * 1e3:.0f}/{r['late_split_asym_s'] * 1e3:.1f}"
                                  f" ae {r['aftereffect_s'] * 1e3:.1f}" for r in rows if r["cerebellum"])
          + (f"; FAIL {bad}" if bad else "; all claims pass"), flush=True)
  if a.out:
    Path(a.out).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
  main()
