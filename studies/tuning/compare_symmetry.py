"""Objective (b) at 1.5x: the gradient solution (``mjx-mouse tune configs/tune_symmetry.toml``)
against what the cerebellar rule learns (the experiment's 1.5x runs, configs/paper.toml).

  python -m studies.tuning.compare_symmetry runs/tune_symmetry [--exp-out runs/exp_1.5]

Prints a Markdown table: knob values y (slow, fast) and the residual double-support asymmetry
e_t = DS_slow - DS_fast, (i) in the experiment (late split, cerebellum learning online), and
(ii) every y held fixed in the same short split rollout that checks the tuning (hard contacts,
the file's solver), so the two solutions are compared on equal terms.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from mjx_mouse import experiment as X, tuning
from mjx_mouse.jaxsetup import enable_compilation_cache
from mjx_mouse.paths import CONFIGS_DIR


def main():
  enable_compilation_cache()
  ap = argparse.ArgumentParser()
  ap.add_argument("tune_out")
  ap.add_argument("--config", default=str(CONFIGS_DIR / "tune_symmetry.toml"))
  ap.add_argument("--exp-out", default=None, help="also write the experiment's CSVs here")
  a = ap.parse_args()
  summ = json.loads((Path(a.tune_out) / "summary.json").read_text())
  tspec = tuning.TuneSpec.from_toml(a.config)
  fast = tspec.sim.fast
  slow = 1 - fast

  cfg = X.load_config(CONFIGS_DIR / "paper.toml")
  cfg["runs"]["ratio"] = [1.5]
  cfg["runs"]["cerebellum"] = [False, True]
  cfg = X.with_seeds(cfg, 1)  # one individual (seed 1), as the tuning compares one solution
  res = X.run_experiment(cfg)
  if a.exp_out:
    X.write_results(res, Path(a.exp_out))
  rows = {}
  for lab, s, r in zip(res["labels"], res["strides"], res["runs"]):
    late = s["period"] == "late_split"   # (2 limbs slow/fast, K)
    y = [float(np.nanmean(np.where(late[j], s["y"][j], np.nan))) for j in range(2)]
    rows[lab["cerebellum"]] = {"y_slow": y[0], "y_fast": y[1], "e_t": r["late_split_asym_s"]}
  cb = rows[True]
  y_cb = np.zeros(2)
  y_cb[slow], y_cb[fast] = cb["y_slow"], cb["y_fast"]
  y_gd = np.asarray(summ["best"]["x"]["knob.y"])
  check = {name: tuning.hard_check(tspec, {"knob.y": y}) for name, y in
           (("none", np.zeros(2)), ("cerebellum", y_cb), ("gradient", y_gd))}
  ms = lambda v: f"{1000 * v:+.1f}"
  print("| solution | y_slow (rad) | y_fast (rad) | e_t, experiment late split (ms) | "
        "e_t, y held fixed (ms) | DS_slow / DS_fast, y fixed (ms) | soft e_t (ms) |")
  print("|---|---|---|---|---|---|---|")
  print(f"| no correction | 0 | 0 | {ms(rows[False]['e_t'])} | {ms(check['none']['e_t_s'])} | "
        f"{ms(check['none']['ds_slow_s'])} / {ms(check['none']['ds_fast_s'])} | "
        f"{ms(summ['initial_terms_start0']['e_t_s'])} |")
  print(f"| cerebellum (alpha 0.3, late split) | {cb['y_slow']:+.3f} | {cb['y_fast']:+.3f} | "
        f"{ms(cb['e_t'])} | {ms(check['cerebellum']['e_t_s'])} | "
        f"{ms(check['cerebellum']['ds_slow_s'])} / {ms(check['cerebellum']['ds_fast_s'])} | - |")
  print(f"| gradient (tune_symmetry, best) | {y_gd[slow]:+.3f} | {y_gd[fast]:+.3f} | - | "
        f"{ms(check['gradient']['e_t_s'])} | {ms(check['gradient']['ds_slow_s'])} / "
        f"{ms(check['gradient']['ds_fast_s'])} | {ms(summ['best']['terms']['e_t_s'])} |")
  print(json.dumps({"experiment": rows, "check": check, "y_gradient": y_gd.tolist()},
                   default=float))


if __name__ == "__main__":
  main()
