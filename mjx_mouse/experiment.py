"""The paper's split-belt experiment, a preset of the sweep engine: speed ratios x cerebellum
on/off, written as per-stride CSVs, a summary table and the paper's figures.

``load_config`` validates ``sweeps/paper.toml``; ``sweep_config`` turns it into a sweep over
``protocol.ratio`` x ``cerebellum.enabled`` (the learning rule as ``[fixed]`` values);
``run_experiment`` runs that sweep (``sweep.run``: one analysis path and one status vocabulary
for both) and reads the runs back from its dataset.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from mjx_mouse.analysis import gait
from mjx_mouse.config import bounds as B
from mjx_mouse.config.errors import ConfigError  # noqa: F401 (experiment.ConfigError)
from mjx_mouse.config.spec import FAST_SIDES
from mjx_mouse.config.tables import (PROTOCOL_SCHEMA, check, check_protocol,  # noqa: F401
                                     check_tables, read_toml, resolve_controller, to_toml)
from mjx_mouse.paths import SWEEPS_DIR

LIMBS = ("slow", "fast")
PERIOD_NAMES = ("baseline", "early_split", "split", "late_split", "early_post", "post",
                "late_post")

PAPER_CONFIG = SWEEPS_DIR / "paper.toml"  # the six runs
_SCHEMA = {
    "protocol": PROTOCOL_SCHEMA,
    "runs": {"ratio": list, "cerebellum": list},
    "cerebellum": {"alpha": float, "y_max": float, "signed_ds": bool, "e_max": float},
    "controller": {"file": str},  # optional: a controller TOML instead of models/controller.toml
}
_check = check


def load_config(path: str | Path) -> dict:
  """Reads and validates an experiment TOML; raises ConfigError naming key, value, allowed."""
  raw, _ = read_toml(path)
  check_tables(raw, _SCHEMA, optional={"cerebellum.e_max", "controller.file"})  # no e_max: linear
  resolve_controller(raw, path)
  p, c, r = raw["protocol"], raw["cerebellum"], raw["runs"]
  check_protocol(p)
  B.check("alpha_rad_per_s", c["alpha"], "cerebellum.alpha", ConfigError)
  B.check("y_max_rad", c["y_max"], "cerebellum.y_max", ConfigError)
  if "e_max" in c:  # omitted: the paper's linear rule
    B.check("e_max_s", c["e_max"], "cerebellum.e_max", ConfigError)
  _check(len(r["ratio"]) > 0, "runs.ratio", r["ratio"], "must be a non-empty list")
  for q in r["ratio"]:
    B.check("speed_ratio", q, "runs.ratio", ConfigError)
  for b in r["cerebellum"]:
    _check(isinstance(b, bool), "runs.cerebellum", b, "each entry must be true or false")
  return raw


def sweep_config(cfg: dict, out: str | Path) -> dict:
  """The experiment as a sweep (validated by ``sweep.load_config``), written to
  ``out/sweep.toml`` with its results in ``out/sweep``: axes ``protocol.ratio`` x
  ``cerebellum.enabled`` (ratio outer), the learning rule in ``[fixed]``."""
  from mjx_mouse import sweep as S
  out = Path(out)
  cb = cfg["cerebellum"]
  fixed = {"cerebellum.alpha": cb["alpha"], "cerebellum.y_max": cb["y_max"],
           "cerebellum.signed": cb["signed_ds"], "cerebellum.e_max": cb.get("e_max", math.inf)}
  raw = {"sweep": {"name": "experiment", "output": str(out / "sweep")},
         "protocol": dict(cfg["protocol"]), "fixed": fixed,
         "axes": {"protocol.ratio": {"list": [float(q) for q in cfg["runs"]["ratio"]]},
                  "cerebellum.enabled": {"list": list(cfg["runs"]["cerebellum"])}}}
  if "controller" in cfg:
    raw["controller"] = dict(cfg["controller"])
  out.mkdir(parents=True, exist_ok=True)
  path = out / "sweep.toml"
  path.write_text(to_toml(raw, "the split-belt experiment as a sweep (mjx-mouse experiment)"))
  return S.load_config(path)


def period_labels(t_td: np.ndarray, t_lo: np.ndarray, t_split: float, t_post: float) -> np.ndarray:
  """Period name per stride (``gait.stride_period``); early/late = first 5 / last 10 strides.

  Strides straddling a speed change are labelled "transition"; labels are exclusive (in a
  period of fewer than 15 strides, late takes what early leaves).
  """
  per_idx = gait.stride_period(t_td, t_lo, t_split, t_post)
  per = np.where(np.isfinite(t_td), "transition", "").astype(object)
  per[per_idx == 0] = "baseline"
  for k, name in ((1, "split"), (2, "post")):
    idx = np.flatnonzero(per_idx == k)
    per[idx] = name
    per[idx[:gait.EARLY_STRIDES]] = f"early_{name}"
    late = idx[max(gait.EARLY_STRIDES, len(idx) - gait.LATE_STRIDES):]  # never overlaps early
    per[late] = f"late_{name}"
  return per


def run_experiment(cfg: dict, out: str | Path | None = None, progress=print) -> dict:
  """Runs the experiment's sweep into ``out/sweep`` (a temporary directory if None) and returns
  its runs: labels, per-stride parameters (2, K) slow/fast with period labels, summary rows
  (metrics and status), wall time, config and device."""
  import tempfile
  if out is None:
    with tempfile.TemporaryDirectory() as tmp:
      return run_experiment(cfg, tmp, progress)
  import shutil

  from mjx_mouse import sweep as S
  # the experiment owns out/sweep: a rerun recomputes it (as it rewrites the CSVs), never
  # reusing chunks computed from other files or code
  shutil.rmtree(Path(out) / "sweep", ignore_errors=True)
  scfg = sweep_config(cfg, out)
  pl = S.plan(scfg)
  progress(f"{pl['n_cells']} runs x {cfg['protocol']['duration_s']:g} s in "
           f"{pl['n_chunks']} batch(es) ({pl['steps']} steps each)")
  path = S.run(scfg, progress=False, pl=pl)
  result = from_dataset(S.load(path), cfg)
  progress(f"done in {result['wall_s']:.1f} s")
  return result


def from_dataset(ds, cfg: dict) -> dict:
  """The runs of an experiment sweep's dataset, as ``run_experiment`` returns them."""
  from mjx_mouse import sweep as S
  pr = cfg["protocol"]
  fast = FAST_SIDES.index(pr["fast_side"])
  labels, strides, rows = [], [], []
  for q in ds["protocol.ratio"].values:
    for on in ds["cerebellum.enabled"].values:
      cell = ds.sel({"protocol.ratio": q, "cerebellum.enabled": on})
      lab = {"ratio": float(q), "cerebellum": bool(on), "fast": fast}
      s = {n: np.asarray(cell[n].values, float) for n in gait.STRIDE_FIELDS}
      s["period"] = np.stack([period_labels(s["t_touchdown"][j], s["t_liftoff"][j],
                                            pr["t_split_s"], pr["t_post_s"]) for j in range(2)])
      status = S.STATUS[int(cell["status"])]
      m = {n: (int(cell[n]) if n.startswith("n_") and status == "ok" else float(cell[n]))
           for n in S.METRICS}
      labels.append(lab)
      strides.append(s)
      rows.append({"ratio": lab["ratio"], "cerebellum": lab["cerebellum"], **m, "status": status})
  return {"labels": labels, "strides": strides, "summary": rows,
          "wall_s": float(ds.attrs.get("wall_s", float("nan"))), "config": cfg,
          "device": ds.attrs.get("device", "")}


SUMMARY_COLUMNS = ("ratio", "cerebellum", "early_split_asym_s", "late_split_asym_s",
                   "strides_to_adapt", "aftereffect_s", "strides_to_deadapt")


def write_results(result: dict, out: Path) -> dict[str, Path]:
  """Writes summary.csv, strides.csv (long format: one row per run, limb and stride) and
  run.json (config, device, wall time, summary rows); ``load_results`` reads them back."""
  import json
  out = Path(out)
  out.mkdir(parents=True, exist_ok=True)
  paths = {"summary": out / "summary.csv", "strides": out / "strides.csv", "run": out / "run.json"}
  paths["run"].write_text(json.dumps(
      {"config": result["config"], "device": result["device"], "wall_s": result["wall_s"],
       "summary": result["summary"]}, indent=1, default=str))
  extra = [k for k in result["summary"][0] if k not in SUMMARY_COLUMNS]
  with open(paths["summary"], "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(SUMMARY_COLUMNS) + extra)
    w.writeheader()
    for r in result["summary"]:
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
  fields = ["ratio", "cerebellum", "limb", "stride", "period"] + list(gait.STRIDE_FIELDS)
  with open(paths["strides"], "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(fields)
    for lab, s in zip(result["labels"], result["strides"]):
      for j, limb in enumerate(LIMBS):
        for k in range(s["t_touchdown"].shape[1]):
          if not np.isfinite(s["t_touchdown"][j, k]):
            continue
          w.writerow([lab["ratio"], lab["cerebellum"], limb, k, s["period"][j, k]]
                     + [f"{s[n][j, k]:.6g}" for n in gait.STRIDE_FIELDS])
  return paths


def load_results(out: str | Path) -> dict:
  """Reads a directory written by ``write_results`` (or ``mjx-mouse experiment``) back into
  the dict of ``run_experiment`` (labels, strides as (2, K) arrays slow/fast, summary, config),
  so the figures can be redrawn without re-running."""
  import json
  out = Path(out)
  for name in ("run.json", "strides.csv"):
    if not (out / name).is_file():
      raise FileNotFoundError(f"{out / name}: missing; run `mjx-mouse experiment --out {out}`")
  run = json.loads((out / "run.json").read_text())
  fast = FAST_SIDES.index(run["config"]["protocol"]["fast_side"])
  labels = [{"ratio": float(r["ratio"]), "cerebellum": r["cerebellum"] in (True, "True"),
             "fast": fast} for r in run["summary"]]
  rows: dict[tuple, list] = {(lab["ratio"], lab["cerebellum"]): [] for lab in labels}
  with open(out / "strides.csv", newline="") as f:
    for r in csv.DictReader(f):
      rows[(float(r["ratio"]), r["cerebellum"] == "True")].append(r)
  strides = []
  for lab in labels:
    got = rows[(lab["ratio"], lab["cerebellum"])]
    k = 1 + max((int(r["stride"]) for r in got), default=-1)
    s = {n: np.full((2, k), np.nan) for n in gait.STRIDE_FIELDS}
    s["period"] = np.full((2, k), "", dtype=object)
    for r in got:
      j, i = LIMBS.index(r["limb"]), int(r["stride"])
      for n in gait.STRIDE_FIELDS:
        s[n][j, i] = float(r[n])
      s["period"][j, i] = r["period"]
    strides.append(s)
  return {"labels": labels, "strides": strides, "summary": run["summary"],
          "wall_s": run.get("wall_s"), "config": run["config"], "device": run.get("device")}


def format_summary(rows: list[dict]) -> str:
  head = (f"{'ratio':>5} {'cereb':>5} {'early split':>11} {'late split':>10} {'adapt':>6} "
          f"{'after-effect':>12} {'de-adapt':>8}  status")
  lines = [head, "-" * len(head)]
  for r in rows:
    lines.append(f"{r['ratio']:5.2f} {'on' if r['cerebellum'] else 'off':>5} "
                 f"{1000 * r['early_split_asym_s']:9.1f}ms {1000 * r['late_split_asym_s']:8.1f}ms "
                 f"{r['strides_to_adapt']:6.0f} {1000 * r['aftereffect_s']:10.1f}ms "
                 f"{r['strides_to_deadapt']:8.0f}  {r['status']}")
  lines.append("asymmetry e_t = DS_slow - DS_fast (mean over the period window); adapt/de-adapt:"
               f" strides until |e_t| <= {1000 * gait.ADAPT_TOL_S:g} ms for {gait.ADAPT_RUN} strides")
  return "\n".join(lines)
