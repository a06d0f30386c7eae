"""Fits of the retention and two-rate rules to the reference curves of
models/learning_targets.toml (docs/learning.md), and their check by full simulations.

  python -m studies.learning_fits fit [--curves docs/learning/sensitivity_curves.json]
  python -m studies.learning_fits check --human runs/learning_fit_human --mouse runs/learning_fit_mouse

``fit``: grid then least squares on the surrogate loop (``analysis/learning_fit.py``: the plant
e(d) measured by the sensitivity sweep at the target's ratio, the rule's update once per
stride) for each target (human two-rate curve, mouse-like DS adaptation) and rule (retention,
two-rate); writes ``docs/learning/fits.json`` (parameters, RMS error of the grid optimum and of
the refined fit in units of the first split error, surrogate and target curves).

``check``: the full simulations of the fitted rules (``configs/learning_fit_human.toml``,
``configs/learning_fit_mouse.toml``, rules ``*_fit`` of models/learning_rules.toml): the fast
leg's e_t per stride over split and washout, normalised by the surrogate's e0, per seed; RMS
error against the target per seed; writes ``docs/learning/fit_runs.npz`` and
``docs/learning/fit_check.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from mjx_mouse.analysis import gait, learning_fit as F, stats
from mjx_mouse.paths import REPO
from studies.learning_tables.__main__ import load

OUT = REPO / "docs" / "learning"
TARGETS = {"human": (F.human_reference, 2.0), "mouse": (F.mouse_reference, None)}


def do_fit(curves_path: Path) -> dict:
  src = json.loads(curves_path.read_text())
  res = {"sensitivity": src["provenance"], "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
         "targets_file": str(F.TARGETS_FILE.relative_to(REPO)), "fits": {}}
  t = F.targets()
  for name, (ref, ratio) in TARGETS.items():
    r = ref(t)
    q = r.get("ratio", ratio)
    plant = F.plant_from_curves(src["curves"], q)
    for kind in F.RULES:
      t0 = time.time()
      f = F.fit(plant, r["fit"], r["n_split"], r["n_washout"], kind)
      key = f"{name}_{kind}"
      res["fits"][key] = {"target": name, "kind": kind, "ratio": q, "params": f["params"],
                          "grid_best": f["grid_best"], "grid_rms": f["grid_rms"],
                          "grid_size": f["grid_size"], "rms": f["rms"], "e0_s": f["e0_s"],
                          "n_split": r["n_split"], "n_washout": r["n_washout"],
                          "curve": f["curve"].tolist(), "target_curve": r["fit"].tolist(),
                          "rule_keys": F.rule_keys(f), "wall_s": round(time.time() - t0, 1)}
      print(f"{key}: ratio {q:g}, grid {f['grid_size']} rms {f['grid_rms']:.4f} -> "
            f"{f['rms']:.4f}; {f['params']}")
  OUT.mkdir(parents=True, exist_ok=True)
  (OUT / "fits.json").write_text(json.dumps(res, indent=1))
  return res


def _fast_e(ds, rule: str, seed) -> tuple[np.ndarray, np.ndarray]:
  """The fast leg's e_t per split and per post stride of one cell."""
  c = ds.sel({"cerebellum.rule": rule, "seed": seed}).isel({"protocol.ratio": 0})
  td, lo = (np.asarray(c[n].values, float)[1] for n in ("t_touchdown", "t_liftoff"))
  e = np.asarray(c["e_t"].values, float)[1]
  t_split = float(json.loads(ds.attrs["run_spec"])["protocol"]["t_split_s"])
  t_post = float(json.loads(ds.attrs["run_spec"])["protocol"]["t_post_s"])
  per = gait.stride_period(td, lo, t_split, t_post)
  ok = np.isfinite(e)
  return e[ok & (per == 1)], e[ok & (per == 2)]


def do_check(paths: dict, commit: str | None) -> dict:
  from mjx_mouse import sweep as S
  fits = json.loads((OUT / "fits.json").read_text())["fits"]
  res, arrays = {}, {}
  for name, path in paths.items():
    if path is None:
      continue
    ds = load(path)
    c = ds.attrs.get("git_commit", "unknown")
    prov = {"file": str(path), "commit": (commit if c in ("", "unknown") and commit else c)[:10],
            "device": ds.attrs.get("device"), "created": ds.attrs.get("created"),
            "wall_s": float(ds.attrs.get("wall_s", float("nan"))),
            "status": S.status_counts(ds)}
    for rule in [str(r) for r in ds["cerebellum.rule"].values]:
      kind = "two_rate" if "two_rate" in rule else "retention"
      fit = fits[f"{name}_{kind}"]
      target = np.asarray(fit["target_curve"])
      ns, nw = fit["n_split"], fit["n_washout"]
      e0 = fit["e0_s"]
      rows, rms, n_got = [], [], []
      for seed in ds["seed"].values:
        sp, po = _fast_e(ds, rule, seed)
        n_got.append((len(sp), len(po)))
        row = np.full(ns + nw, np.nan)
        row[:min(ns, len(sp))] = sp[:ns] / e0
        row[ns:ns + min(nw, len(po))] = po[:nw] / e0
        rows.append(row)
        rms.append(float(np.sqrt(np.nanmean((row - target) ** 2))))
      rows = np.array(rows)
      arrays[f"{name}.{rule}.e_norm"] = rows
      arrays[f"{name}.{rule}.seeds"] = np.asarray(ds["seed"].values, int)
      res[f"{name}.{rule}"] = {"provenance": prov, "rms_per_seed": rms,
                               "rms": stats.describe(rms), "strides_split_post": n_got,
                               "surrogate_rms": fit["rms"], "e0_s": e0,
                               "max_strides": int(ds.sizes["stride"])}
      print(name, rule, "rms", stats.describe(rms), "strides", n_got, prov["status"])
  np.savez_compressed(OUT / "fit_runs.npz", **arrays)
  (OUT / "fit_check.json").write_text(json.dumps(res, indent=1))
  return res


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m studies.learning_fits",
                               description=__doc__.splitlines()[0])
  sub = ap.add_subparsers(dest="cmd", required=True)
  f = sub.add_parser("fit")
  f.add_argument("--curves", type=Path, default=OUT / "sensitivity_curves.json")
  c = sub.add_parser("check")
  c.add_argument("--human", type=Path)
  c.add_argument("--mouse", type=Path)
  c.add_argument("--commit")
  a = ap.parse_args(argv)
  if a.cmd == "fit":
    do_fit(a.curves)
  else:
    do_check({"human": a.human, "mouse": a.mouse}, a.commit)
  return 0


if __name__ == "__main__":
  sys.exit(main())
