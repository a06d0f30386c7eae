"""Timestep / solver-iteration study (issue 16): each setting's 4 cells (ratio 1.5 and 2.0 x
seeds 1, 2; the paper's cerebellum-on condition, 50 s protocol) against the dt / 2 reference
(0.125 ms, the model file's 4 / 8 solver iterations). Relative difference |x - ref| / |ref| per
metric and cell; a setting passes if every metric of every cell is within 2 %.

  for n in ref_dt0125 dt025 dt025_b1 dt025_it2 dt025_it1 dt05 dt05_it2 dt1; do
    mjx-mouse sweep docs/performance/issue16/timestep/$n.toml --no-progress; done
  python docs/performance/issue16/timestep/analyse.py runs/timestep ref_dt0125 dt025 dt025_b1 \
    dt025_it2 dt025_it1 dt05 dt05_it2 dt1 > result.json   # the first name is the reference
"""
import json, sys
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path(__file__).resolve().parents[4]))
from mjx_mouse import sweep as S
from mjx_mouse.analysis import gait
ROOT = Path(sys.argv[1])
names = sys.argv[2:]
GAIT = ["baseline_stance_slow_s", "baseline_stance_fast_s", "baseline_stride_s",
        "late_split_stance_slow_s", "late_split_stance_fast_s", "n_split_strides"]
ADAPT = ["early_split_asym_s", "aftereffect_s", "strides_to_adapt", "tau_sat_strides"]

def metrics(ds):
  out = {}
  for r in range(ds.sizes["protocol.ratio"]):
    for s in range(ds.sizes["seed"]):
      c = ds.isel({"protocol.ratio": r, "seed": s})
      key = f"{float(c['protocol.ratio']):g}x seed {int(c['seed'])}"
      m = {k: float(c[k]) for k in ADAPT + ["n_split_strides", "late_split_stance_slow_s",
                                            "late_split_stance_fast_s"]}
      td, lo, st = c["t_touchdown"].values, c["t_liftoff"].values, c["stance_time"].values
      for j, limb in enumerate(("slow", "fast")):
        per = gait.stride_period(td[j], lo[j], 10.0, 30.0)
        x = st[j][(per == 0) & np.isfinite(st[j])]
        m[f"baseline_stance_{limb}_s"] = float(np.mean(x[-10:]))
      t = td[1][np.isfinite(td[1]) & (td[1] < 10.0)]
      m["baseline_stride_s"] = float(np.mean(np.diff(t)[-10:]))
      m["status"] = int(c["status"])
      out[key] = m
  return out

res = {}
for n in names:
  p = ROOT / n
  ds = S.load(p)
  t = json.loads(sorted((p / "timing").glob("run_*.json"))[0].read_text())
  res[n] = {"metrics": metrics(ds), "timestep_s": float(ds.attrs["timestep_s"]),
            "run_spec_model": json.loads(ds.attrs["run_spec"])["model"],
            "wall_s": t["wall_s"], "compile_s": t["compile_s"], "cells": t["cells"],
            "env_steps_per_s": t["sustained_env_steps_per_s"],
            "mouse_s_per_s": t["cells"] * 50.0 / (t["wall_s"] - t["compile_s"]),
            "device": t["device"]}
def worst(a_name, b_name):
  out = {}
  for cell, m in res[a_name]["metrics"].items():
    for k in GAIT + ADAPT:
      a, b = m[k], res[b_name]["metrics"][cell][k]
      if np.isfinite(a) and np.isfinite(b) and b != 0:
        d = abs(a - b) / abs(b)
      else:
        d = 0.0 if a == b or (np.isnan(a) and np.isnan(b)) else float("inf")
      out[k] = max(out.get(k, 0.0), d)
  return out

for n in names[1:]:
  w = worst(n, names[0])
  res[n]["max_rel_diff_vs_ref"] = w
  res[n]["gait_within_2pct"] = all(w[k] <= 0.02 for k in GAIT)
  res[n]["adaptation_within_2pct"] = all(w[k] <= 0.02 for k in ADAPT)
if "dt025_b1" in res:  # the float32 noise floor: the same setting, another batch composition
  res["noise_floor_dt025_batch1_vs_batch4"] = worst("dt025_b1", "dt025")
for a, b in (("dt025_it2", "dt025"), ("dt025_it1", "dt025"), ("dt05_it2", "dt05")):
  if a in res and b in res:  # the solver iterations alone, at the same timestep
    res[f"iterations_{a}_vs_{b}"] = worst(a, b)
res["_about"] = __doc__
print(json.dumps(res, indent=1, default=float))
