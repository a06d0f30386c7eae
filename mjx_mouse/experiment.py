"""The paper's split-belt experiment, a preset of the sweep engine: speed ratios x cerebellum
on/off, each over N seeds ("individual mice"), written as per-stride and per-run CSVs, a
summary over seeds (mean, SD, bootstrap CI, n), the paper's claims tested over seeds, and the
paper's figures (mean with a CI band over seeds).

``load_config`` validates ``configs/paper.toml`` (the shared tables of ``config/schema.py`` and
the conditions, ``[runs]``); ``sweep_config`` turns it into a sweep over ``protocol.ratio`` x
``cerebellum.enabled`` x ``seed`` (the learning rule as its ``[learning]``); ``run_experiment`` runs that sweep (``sweep.run``: one analysis path and one status
vocabulary for both) and reads the runs back from its dataset.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from mjx_mouse import sweep as S
from mjx_mouse.analysis import claims as C, gait, stats
from mjx_mouse.analysis.cells import METRICS, STATUS
from mjx_mouse.config import bounds as B
from mjx_mouse.config import schema
from mjx_mouse.config.errors import ConfigError  # noqa: F401 (experiment.ConfigError)
from mjx_mouse.config.spec import FAST_SIDES
from mjx_mouse.config.tables import check, to_toml
from mjx_mouse.paths import CONFIGS_DIR

LIMBS = ("slow", "fast")
PERIOD_NAMES = ("baseline", "early_split", "split", "late_split", "early_post", "post",
                "late_post")

PAPER_CONFIG = CONFIGS_DIR / "paper.toml"  # the six runs
OWN = {"runs": {"ratio": list, "cerebellum": list}}  # the conditions: ratios x learning off/on
# shared tables: all keys but those the conditions set (protocol.ratio, learning.enabled)
USED = {**{t: None for t in schema.SHARED},
        "protocol": ("base_speed_m_per_min", "duration_s", "t_split_s", "t_post_s", "fast_side"),
        "learning": tuple(k for k in schema.fields("learning") if k != "enabled")}
DEFAULT_SEEDS = 8  # individuals per condition when neither --seeds nor [individuals] says


def seeds_of(cfg: dict) -> list[int]:
  """The seeds (individuals) of an experiment config: ``[individuals] seeds``, or 1..N with
  N = ``[individuals] n`` (default :data:`DEFAULT_SEEDS`). Seed 0, the un-jittered individual,
  is left out so that every individual is a draw of the same distribution."""
  ind = cfg.get("individuals", {})
  if "seeds" in ind:
    return list(ind["seeds"])
  return list(range(1, int(ind.get("n", DEFAULT_SEEDS)) + 1))


def with_seeds(cfg: dict, n: int) -> dict:
  """A copy of the loaded config ``cfg`` with the individuals 1..``n`` (``--seeds``), the
  jitter ``[individuals] sd`` kept."""
  B.check("seeds", n, "individuals.n", ConfigError)
  ind = {k: v for k, v in cfg.get("individuals", {}).items() if k != "seeds"}
  return {**cfg, "individuals": {**ind, "n": n}}


def learning_table(cfg: dict) -> dict:
  """The ``[learning]`` of the experiment's sweep: the config's; without a named rule an omitted
  e_max is the paper's linear rule (inf), with one it is the rule's."""
  t = dict(cfg["learning"])
  if "rule" not in t:
    t.setdefault("e_max", math.inf)
  return t


def load_config(path: str | Path) -> dict:
  """Reads and validates an experiment TOML (its tables as a dict, file names absolute);
  raises ConfigError naming the file, key, value and what is allowed."""
  raw, _ = schema.read(path, OWN, USED, kind="experiment",
                       required=("protocol", "runs", "learning"))
  schema.require(raw, path, "protocol", USED["protocol"])
  lr = raw["learning"]
  schema.require(raw, path, "learning", ("y_max", "signed_ds"))
  check("alpha" in lr or "rule" in lr, f"{path}: learning.alpha", None,
        "required (unless learning.rule names a rule)")
  spec = schema.run_spec({**raw, "learning": learning_table(raw)}, path)
  schema.check_split(spec.protocol, path)
  for t, keys in schema.FILES.items():  # absolute file names, as the sweep reads them
    for k in keys:
      if k in raw.get(t, {}):
        raw[t][k] = getattr(getattr(spec, t), k)
  r = raw["runs"]
  schema.require(raw, path, "runs", ("ratio", "cerebellum"))
  check(len(r["ratio"]) > 0, f"{path}: runs.ratio", r["ratio"], "must be a non-empty list")
  for q in r["ratio"]:
    B.check("speed_ratio", q, f"{path}: runs.ratio", ConfigError)
  check(len(r["cerebellum"]) > 0, f"{path}: runs.cerebellum", r["cerebellum"],
        "must be a non-empty list")
  for b in r["cerebellum"]:
    check(isinstance(b, bool), f"{path}: runs.cerebellum", b, "each entry must be true or false")
  return raw


def sweep_config(cfg: dict, out: str | Path) -> dict:
  """The experiment as a sweep (validated by ``sweep.load_config``), written to
  ``out/sweep.toml`` with its results in ``out/sweep``: axes ``protocol.ratio`` x
  ``cerebellum.enabled`` x ``seed`` (ratio outer, seed fastest; :func:`seeds_of`, as
  ``[individuals] seeds``), the learning rule as ``[learning]`` (:func:`learning_table`), the
  other shared tables passed on."""
  out = Path(out)
  raw = {"sweep": {"name": "experiment", "output": str(out / "sweep")},
         "protocol": dict(cfg["protocol"]), "learning": learning_table(cfg),
         "axes": {"protocol.ratio": {"list": [float(q) for q in cfg["runs"]["ratio"]]},
                  "cerebellum.enabled": {"list": list(cfg["runs"]["cerebellum"])}}}
  for table in ("model", "controller", "sim"):
    if table in cfg:
      raw[table] = dict(cfg[table])
  raw["individuals"] = {"seeds": seeds_of(cfg), **{k: v for k, v in cfg.get(
      "individuals", {}).items() if k == "sd"}}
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
  if out is None:
    with tempfile.TemporaryDirectory() as tmp:
      return run_experiment(cfg, tmp, progress)

  # the experiment owns out/sweep: a rerun recomputes it (as it rewrites the CSVs), never
  # reusing chunks computed from other files or code
  shutil.rmtree(Path(out) / "sweep", ignore_errors=True)
  scfg = sweep_config(cfg, out)
  pl = S.plan(scfg)
  n_seeds = len(seeds_of(cfg))
  progress(f"{pl['n_cells']} runs ({pl['n_cells'] // n_seeds} conditions x {n_seeds} seeds) x "
           f"{cfg['protocol']['duration_s']:g} s in {pl['n_chunks']} batch(es) ({pl['steps']} "
           "steps each)")
  t0, load0 = time.time(), _load_average()
  path = S.run(scfg, progress=False, pl=pl)
  result = from_dataset(S.load(path), cfg)
  result["machine"] = machine_info(total_wall_s=round(time.time() - t0, 1), load_start=load0)
  progress(f"done in {result['wall_s']:.1f} s")
  return result


def _load_average() -> float:
  try:
    return round(os.getloadavg()[0], 2)
  except OSError:
    return float("nan")


def machine_info(**extra) -> dict:
  """Where a result was computed: host, CPUs (count, model), platform, Python, JAX backend and
  version, the 1-minute load average (a shared machine runs slower), plus ``extra``."""
  model = ""
  try:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
      if line.startswith("model name"):
        model = line.split(":", 1)[1].strip()
        break
  except OSError:
    pass
  return {"host": platform.node(), "cpus": os.cpu_count(), "cpu_model": model or platform.processor(),
          "platform": platform.platform(), "python": platform.python_version(),
          "backend": jax.default_backend(), "jax_version": jax.__version__,
          "load_end": _load_average(), **extra}


KEYS = ("ratio", "cerebellum")        # one summary row per condition
RUN_KEYS = ("ratio", "cerebellum", "seed")  # one runs.csv row per individual run
FIRST_METRICS = ("early_split_asym_s", "late_split_asym_s", "strides_to_adapt",
                 "aftereffect_s", "strides_to_deadapt")


def from_dataset(ds, cfg: dict) -> dict:
  """The runs of an experiment sweep's dataset, as ``run_experiment`` returns them: ``labels``,
  ``strides`` and ``runs`` (metric rows) per run (ratio x cerebellum x seed), ``summary`` (one
  row per condition: :func:`summary_rows`), wall time, config, device."""
  pr = cfg["protocol"]
  fast = FAST_SIDES.index(pr["fast_side"])
  seeds = ds["seed"].values if "seed" in ds.dims else [0]
  labels, strides, rows = [], [], []
  for q in ds["protocol.ratio"].values:
    for on in ds["cerebellum.enabled"].values:
      for seed in seeds:
        sel = {"protocol.ratio": q, "cerebellum.enabled": on}
        if "seed" in ds.dims:
          sel["seed"] = seed
        cell = ds.sel(sel)
        lab = {"ratio": float(q), "cerebellum": bool(on), "seed": int(seed), "fast": fast}
        s = {n: np.asarray(cell[n].values, float) for n in gait.STRIDE_FIELDS}
        s["period"] = np.stack([period_labels(s["t_touchdown"][j], s["t_liftoff"][j],
                                              pr["t_split_s"], pr["t_post_s"]) for j in range(2)])
        status = STATUS[int(cell["status"])]
        m = {n: (int(cell[n]) if n.startswith("n_") and status == "ok" else float(cell[n]))
             for n in METRICS if n in cell}
        for n in ("tau_adapt_code", "tau_sat_code"):  # the reason, in words
          if n in m:
            m[n.replace("_code", "_reason")] = (gait.TAU_CODES[int(m[n])] if np.isfinite(m[n])
                                                else status)
        labels.append(lab)
        strides.append(s)
        rows.append({"ratio": lab["ratio"], "cerebellum": lab["cerebellum"], "seed": lab["seed"],
                     **m, "status": status})
  return {"labels": labels, "strides": strides, "runs": rows, "summary": summary_rows(ds),
          "seeds": [int(x) for x in seeds],
          "wall_s": float(ds.attrs.get("wall_s", float("nan"))), "config": cfg,
          "device": ds.attrs.get("device", ""), "git_commit": ds.attrs.get("git_commit", "")}


def summary_metrics(names) -> list[str]:
  """The metrics of summary.csv, in order: :data:`FIRST_METRICS`, then the others of
  ``analysis.cells.METRICS`` (``stats.seed_metrics``: no fit codes or per-run fit CIs)."""
  names = stats.seed_metrics(names)
  return [m for m in FIRST_METRICS if m in names] + [m for m in names if m not in FIRST_METRICS]


def summary_rows(ds) -> list[dict]:
  """One row per condition (ratio x cerebellum): ``n_seeds``, ``n_ok`` and, for each metric,
  ``NAME_mean``, ``NAME_sd``, ``NAME_ci_low``, ``NAME_ci_high``, ``NAME_n`` over the ok seeds
  where it is defined (``stats.reduce_seeds``; a dataset without a seed axis counts as one)."""
  if "seed" not in ds.dims:
    ds = ds.expand_dims(seed=[0])
  metrics = summary_metrics([m for m in METRICS if m in ds])
  red = stats.reduce_seeds(ds, metrics)
  rows = []
  for q in ds["protocol.ratio"].values:
    for on in ds["cerebellum.enabled"].values:
      c = red.sel({"protocol.ratio": q, "cerebellum.enabled": on})
      row = {"ratio": float(q), "cerebellum": bool(on), "n_seeds": int(c["n_seeds"]),
             "n_ok": int(c["n_ok"])}
      for m in metrics:
        for st in stats.STATS:
          v = c[f"{m}_{st}"].values
          row[f"{m}_{st}"] = int(v) if st == "n" else float(v)
      rows.append(row)
  return rows


def write_results(result: dict, out: Path) -> dict[str, Path]:
  """Writes summary.csv (one row per condition: statistics over seeds), runs.csv (one row per
  condition and seed), strides.csv (long format: one row per run, limb and stride),
  claims.csv / claims.json (``claims.evaluate`` of the runs) and run.json (config, device,
  wall time, seeds, summary, runs and claims); ``load_results`` reads them back."""
  out = Path(out)
  out.mkdir(parents=True, exist_ok=True)
  paths = {"summary": out / "summary.csv", "runs": out / "runs.csv",
           "strides": out / "strides.csv", "run": out / "run.json"}
  tests = C.evaluate(result["runs"])
  paths.update(C.write(tests, out))
  paths["run"].write_text(json.dumps(
      {"config": result["config"], "device": result["device"], "wall_s": result["wall_s"],
       "machine": result.get("machine", {}), "git_commit": result.get("git_commit", ""), "seeds": result.get("seeds", [0]),
       "summary": result["summary"], "runs": result["runs"], "claims": tests},
      indent=1, default=str))
  _write_rows(paths["summary"], result["summary"], KEYS)
  _write_rows(paths["runs"], result["runs"], RUN_KEYS)
  fields = ["ratio", "cerebellum", "seed", "limb", "stride", "period"] + list(gait.STRIDE_FIELDS)
  with open(paths["strides"], "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(fields)
    for lab, s in zip(result["labels"], result["strides"]):
      for j, limb in enumerate(LIMBS):
        for k in range(s["t_touchdown"].shape[1]):
          if not np.isfinite(s["t_touchdown"][j, k]):
            continue
          w.writerow([lab["ratio"], lab["cerebellum"], lab.get("seed", 0), limb, k,
                      s["period"][j, k]] + [f"{s[n][j, k]:.6g}" for n in gait.STRIDE_FIELDS])
  return paths


def _write_rows(path: Path, rows: list[dict], keys: tuple) -> None:
  names = list(keys) + [k for k in rows[0] if k not in keys]
  with open(path, "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=names)
    w.writeheader()
    for r in rows:
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def load_results(out: str | Path) -> dict:
  """Reads a directory written by ``write_results`` (or ``mjx-mouse experiment``) back into
  the dict of ``run_experiment`` (labels, strides as (2, K) arrays slow/fast, runs, summary,
  config), so the figures can be redrawn without re-running."""
  out = Path(out)
  for name in ("run.json", "strides.csv"):
    if not (out / name).is_file():
      raise FileNotFoundError(f"{out / name}: missing; run `mjx-mouse experiment --out {out}`")
  run = json.loads((out / "run.json").read_text())
  fast = FAST_SIDES.index(run["config"]["protocol"]["fast_side"])
  runs = run.get("runs", run["summary"])
  key = lambda r: (float(r["ratio"]), r["cerebellum"] in (True, "True"), int(r.get("seed", 0)))
  labels = [dict(zip(RUN_KEYS, key(r)), fast=fast) for r in runs]
  rows: dict[tuple, list] = {key(r): [] for r in runs}
  with open(out / "strides.csv", newline="") as f:
    for r in csv.DictReader(f):
      rows[key(r)].append(r)
  strides = []
  for lab in labels:
    got = rows[(lab["ratio"], lab["cerebellum"], lab["seed"])]
    k = 1 + max((int(r["stride"]) for r in got), default=-1)
    s = {n: np.full((2, k), np.nan) for n in gait.STRIDE_FIELDS}
    s["period"] = np.full((2, k), "", dtype=object)
    for r in got:
      j, i = LIMBS.index(r["limb"]), int(r["stride"])
      for n in gait.STRIDE_FIELDS:
        s[n][j, i] = float(r[n])
      s["period"][j, i] = r["period"]
    strides.append(s)
  return {"labels": labels, "strides": strides, "runs": runs, "summary": run["summary"],
          "claims": run.get("claims", []), "seeds": run.get("seeds", [0]),
          "wall_s": run.get("wall_s"), "config": run["config"], "device": run.get("device"),
          "machine": run.get("machine", {}), "git_commit": run.get("git_commit", "")}


def format_summary(rows: list[dict]) -> str:
  """The summary rows as a table: mean [95 % CI] over seeds, and ok / run seeds."""
  cols = (("early_split_asym_s", "early split (ms)", 1000), ("late_split_asym_s", "late split (ms)", 1000),
          ("strides_to_adapt", "strides to adapt", 1), ("aftereffect_s", "after-effect (ms)", 1000),
          ("strides_to_deadapt", "strides to de-adapt", 1))
  head = f"{'ratio':>5} {'cereb':>5} {'seeds':>7}  " + "  ".join(f"{c[1]:>24}" for c in cols)
  lines = [head, "-" * len(head)]
  for r in rows:
    cells = []
    for m, _, k in cols:
      d = {st: r.get(f"{m}_{st}", float("nan")) for st in stats.STATS}
      txt = stats.fmt_ci(d, k)
      n = d["n"]
      cells.append(f"{txt}{'' if n == r['n_ok'] else f' n={n}'}")
    lines.append(f"{r['ratio']:5.2f} {'on' if r['cerebellum'] else 'off':>5} "
                 f"{r['n_ok']:>3}/{r['n_seeds']:<3}  " + "  ".join(f"{c:>24}" for c in cells))
  lines.append(f"mean [{int(100 * stats.CI_LEVEL)} % bootstrap CI] over the ok seeds (n= where "
               "fewer seeds define the metric); asymmetry e_t = DS_slow - DS_fast (mean over the "
               f"period window); adapt/de-adapt: strides until |e_t| <= {1000 * gait.ADAPT_TOL_S:g} "
               f"ms for {gait.ADAPT_RUN} strides")
  return "\n".join(lines)
