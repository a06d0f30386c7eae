"""Batch composition against seed spread: the same cells of the experiment (configs/paper.toml)
run in batches of 1, 6 and 64 and in two sweep chunk sizes; the spread of each metric over
these compositions is set beside the spread over seeds (individuals).

  python -m studies.reproducibility [--experiment runs/exp_seeds] [--out runs/reproducibility]
                                   [--seeds 8] [--chunk-seeds 4] [--chunk 8] [--x64]

Compositions (every cell is one (ratio, cerebellum, seed) of the experiment; seeds 1..N):

- ``batch1``: the seed-1 cells of every condition, each alone (a vmapped batch of 1);
- ``batch6``: the same cells in one batch (the six runs of the one-seed experiment);
- ``batch64``: all N-seed cells plus filler cells (seeds N+1, ...) to 64 in one batch;
- ``chunk<C>``: the sweep engine with chunks of C cells over seeds 1..``--chunk-seeds``;
- ``experiment``: the experiment's own sweep (``--experiment DIR``, its ``sweep/results.zarr``;
  the sweep engine's memory-budget chunking, one chunk of all its cells), or the same run here.
- with ``--x64``: ``x64_batch1`` and ``x64_batch6``, the seed-1 cells in float64 (``[model] x64``).

Each composition is saved to ``OUT/compositions/NAME.npz`` when it is done; ``--resume`` reads
those back instead of running them again. Writes ``OUT/reproducibility.csv`` (one row per composition and cell: every metric, status, the
first touchdown time, s, at which the cell's events leave those of ``batch6`` by more than a
timestep) and ``OUT/reproducibility.json`` (the table per metric and condition: the largest
range over compositions of one cell, the SD and the 95 % CI half-width over seeds in
``experiment``; plus device, commit, times). ``docs/generate.py`` renders it into docs.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mjx_mouse.jaxsetup import enable_compilation_cache
from mjx_mouse.paths import CONFIGS_DIR, REPO as ROOT

METRICS = ("early_split_asym_s", "late_split_asym_s", "strides_to_adapt", "aftereffect_s",
           "strides_to_deadapt", "tau_sat_strides", "late_split_stance_slow_s",
           "late_split_stance_fast_s", "ds_lag1_split")


def _commit() -> str:
  try:
    sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True, cwd=ROOT).stdout.strip()
    return sha + ("+dirty" if dirty else "")
  except Exception:  # noqa: BLE001
    return "unknown"


def cell_params(batch) -> dict:
  """Each cell's params (the rows of ``resolve_batch``) by (ratio, cerebellum, seed)."""
  import jax

  from mjx_mouse.config import batch as BA
  rows = BA.resolve_batch(batch).params
  out = {}
  for i in range(batch.n_cells):
    v = batch.values(i)
    k = (float(v["protocol.ratio"]), bool(v["cerebellum.enabled"]), int(v["seed"]))
    out[k] = jax.tree.map(lambda x, i=i: x[i], rows)
  return out


def analyse(state, plist, duration: float) -> list[dict]:
  """Metrics of a batch of rollouts, as the sweep computes them (sweep.run's analysis)."""
  import jax

  from mjx_mouse.analysis import cells as AC, gait
  rec = jax.tree.map(np.asarray, state.recorder)
  finite = np.asarray(state.finite)
  out = []
  for c, p in enumerate(plist):
    one = jax.tree.map(lambda x: x[c], rec)
    s = gait.recorder_strides(one, fast=int(np.asarray(p.protocol.fast_side)))
    status = AC.run_status(bool(finite[c]), one, duration)
    m = gait.split_metrics(s, 1, float(p.protocol.t_split), float(p.protocol.t_post),
                           e_max=float(p.cerebellum.e_max))
    out.append({"status": status, **{k: (m[k] if status == "ok" else math.nan) for k in METRICS},
                "td": s["t_touchdown"]})
  return out


def run_batch(fn, plist, duration):
  import jax

  from mjx_mouse.core import params as P
  t0 = time.time()
  state, _ = fn(P.stack(plist))
  jax.block_until_ready(state.finite)
  return analyse(state, plist, duration), time.time() - t0


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m studies.reproducibility",
                               description=__doc__.split("\n")[0])
  ap.add_argument("--config", default=str(CONFIGS_DIR / "paper.toml"))
  ap.add_argument("--experiment", default=None, help="an experiment output of the same config "
                  "(its sweep/results.zarr is the 'experiment' composition)")
  ap.add_argument("--out", default="runs/reproducibility")
  ap.add_argument("--seeds", type=int, default=8)
  ap.add_argument("--chunk-seeds", type=int, default=4)
  ap.add_argument("--chunk", type=int, default=8)
  ap.add_argument("--batch", type=int, default=64)
  ap.add_argument("--x64", action="store_true")
  ap.add_argument("--resume", action="store_true", help="read back the compositions already "
                  "saved in OUT/compositions (a killed run) instead of running them again")
  a = ap.parse_args(argv)
  from mjx_mouse import experiment as X
  from mjx_mouse.config import bounds as B
  from mjx_mouse.config.errors import UsageError
  try:
    for opt, v in (("--seeds", a.seeds), ("--chunk-seeds", a.chunk_seeds)):
      B.check("seeds", v, opt)
    B.check("batch", a.chunk, "--chunk")
    B.check("batch", a.batch, "--batch")
    cfg = X.load_config(a.config)
    n_cond = len(cfg["runs"]["ratio"]) * len(cfg["runs"]["cerebellum"])
    if a.batch < n_cond * a.seeds:
      raise UsageError(f"--batch = {a.batch}: must be >= the {n_cond * a.seeds} cells of "
                       f"{a.seeds} seeds")
  except UsageError as e:
    print(f"reproducibility: error: {e}", file=sys.stderr)
    return 2
  enable_compilation_cache()
  import jax

  from mjx_mouse import sweep as S
  from mjx_mouse.analysis import stats
  from mjx_mouse.config import batch as BA
  from mjx_mouse.core import rollout as R
  out = Path(a.out)
  out.mkdir(parents=True, exist_ok=True)
  t_all = time.time()
  n_extra = a.batch - n_cond * a.seeds
  cfg = X.with_seeds(cfg, a.seeds + math.ceil(n_extra / n_cond))  # filler seeds for batch 64
  scfg = X.sweep_config(cfg, out / "cells")
  pl = S.plan(scfg)
  hl, sim = pl["hindlimb"], pl["sim"]
  duration = cfg["protocol"]["duration_s"]
  params = cell_params(scfg.batch)
  conds = [(q, on) for q in cfg["runs"]["ratio"] for on in cfg["runs"]["cerebellum"]]
  seed1 = [(float(q), on, 1) for q, on in conds]
  cells = [(float(q), on, s) for q, on in conds for s in range(1, a.seeds + 1)]
  filler = [k for k in params if k[2] > a.seeds][:n_extra]
  fn = jax.jit(jax.vmap(functools.partial(R.rollout, hl, sim)))
  results: dict[str, dict] = {}
  times = {}

  saved = out / "compositions"
  saved.mkdir(exist_ok=True)

  def record(name, keys, res, wall):
    results[name] = dict(zip(keys, res))
    times[name] = round(wall, 1)
    print(f"{name}: {len(keys)} cells in {wall:.0f} s", flush=True)
    tmp = saved / f"{name}.partial.npz"  # kept, so that --resume skips it after a kill
    np.savez(tmp, keys=np.array(keys, float), wall=wall, status=np.array([r["status"] for r in res]),
             td=np.stack([r["td"] for r in res]),
             **{f"m_{m}": np.array([r[m] for r in res], float) for m in METRICS})
    tmp.replace(saved / f"{name}.npz")

  def cached(name, keys) -> bool:
    """With --resume: the composition's saved results, if they hold exactly these cells."""
    f = saved / f"{name}.npz"
    if not (a.resume and f.is_file()):
      return False
    with np.load(f) as z:
      got = [(float(q), bool(on), int(sd)) for q, on, sd in z["keys"]]
      if got != list(keys):
        return False
      res = [{"status": str(z["status"][i]), "td": z["td"][i],
              **{m: float(z[f"m_{m}"][i]) for m in METRICS}} for i in range(len(got))]
      results[name] = dict(zip(got, res))
      times[name] = round(float(z["wall"]), 1)
    print(f"{name}: {len(keys)} cells read back from {f}", flush=True)
    return True

  if not cached("batch1", seed1):
    res = []
    t0 = time.time()
    for k in seed1:
      r, _ = run_batch(fn, [params[k]], duration)
      res += r
    record("batch1", seed1, res, time.time() - t0)
  if not cached(f"batch{len(seed1)}", seed1):
    r, w = run_batch(fn, [params[k] for k in seed1], duration)
    record(f"batch{len(seed1)}", seed1, r, w)
  keys = cells + filler
  if not cached(f"batch{len(keys)}", keys):
    r, w = run_batch(fn, [params[k] for k in keys], duration)
    record(f"batch{len(keys)}", keys, r, w)
  # the sweep engine, chunks of a.chunk cells, seeds 1..chunk_seeds
  ccfg = X.with_seeds(cfg, a.chunk_seeds)
  sc = X.sweep_config(ccfg, out / f"chunk{a.chunk}")
  import shutil
  ckeys = [(float(q), on, s_) for q, on in conds for s_ in range(1, a.chunk_seeds + 1)]
  if not cached(f"chunk{a.chunk}", ckeys):
    shutil.rmtree(out / f"chunk{a.chunk}" / "sweep", ignore_errors=True)
    t0 = time.time()
    ds = S.load(S.run(sc, progress=False, pl=S.plan(sc, chunk=a.chunk)))
    record(f"chunk{a.chunk}", *_from_dataset(ds), time.time() - t0)
  # the experiment's own sweep
  exp_ds = None
  if a.experiment:
    p = Path(a.experiment) / "sweep"  # its results.zarr (or an older output's dataset.nc)
    exp_ds = S.load(p)
    want = X.sweep_config(X.with_seeds(cfg, a.seeds), out / "experiment_check")
    if _cells_of(exp_ds.attrs["config"]) != _cells_of(want["text"]):
      print(f"reproducibility: error: --experiment = {a.experiment!r}: its sweep is not the "
            f"experiment of {a.config} with {a.seeds} seeds", file=sys.stderr)
      return 2
    record("experiment", *_from_dataset(exp_ds), float(exp_ds.attrs.get("wall_s", math.nan)))
  else:
    ecfg = X.with_seeds(cfg, a.seeds)
    shutil.rmtree(out / "experiment" / "sweep", ignore_errors=True)
    se = X.sweep_config(ecfg, out / "experiment")
    t0 = time.time()
    exp_ds = S.load(S.run(se, progress=False))
    record("experiment", *_from_dataset(exp_ds), time.time() - t0)
  if a.x64:
    cfg64 = dict(X.with_seeds(cfg, 1), model={"x64": True})
    s64 = X.sweep_config(cfg64, out / "x64")
    pl64 = S.plan(s64)
    with BA.precision(s64.spec):
      fn64 = jax.jit(jax.vmap(functools.partial(R.rollout, pl64["hindlimb"], pl64["sim"])))
      p64 = cell_params(s64.batch)
      if not cached("x64_batch1", seed1):
        res, t0 = [], time.time()
        for k in seed1:
          r, _ = run_batch(fn64, [p64[k]], duration)
          res += r
        record("x64_batch1", seed1, res, time.time() - t0)
      if not cached(f"x64_batch{len(seed1)}", seed1):
        r, w = run_batch(fn64, [p64[k] for k in seed1], duration)
        record(f"x64_batch{len(seed1)}", seed1, r, w)
  # --- the table --------------------------------------------------------------------------
  dt = hl.timestep
  refn, refn64 = f"batch{len(seed1)}", f"x64_batch{len(seed1)}"
  ref = results[refn]
  rows = []
  for name, res in results.items():
    other = results[refn64] if name.startswith("x64") else ref
    for k, r in res.items():
      div = math.nan
      if k in other:
        a_, b_ = r["td"], other[k]["td"]
        n = min(a_.shape[1], b_.shape[1])
        d = np.abs(a_[:, :n] - b_[:, :n])
        bad = (d > 1.5 * dt) | (np.isfinite(a_[:, :n]) != np.isfinite(b_[:, :n]))
        if bad.any():
          div = float(np.nanmin(np.where(bad, np.fmin(a_[:, :n], b_[:, :n]), np.nan)))
      rows.append({"composition": name, "ratio": k[0], "cerebellum": k[1], "seed": k[2],
                   "status": r["status"], **{m: r[m] for m in METRICS},
                   "first_divergence_s": div})
  with open(out / "reproducibility.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
  f32 = [n for n in results if not n.startswith("x64")]
  table = []
  for m in METRICS:
    for q, on in conds:
      q = float(q)
      ranges, defined = [], []
      for s in range(1, a.seeds + 1):
        vals = [results[n][(q, on, s)][m] for n in f32 if (q, on, s) in results[n]]
        fin = [v for v in vals if math.isfinite(v)]
        defined.append(f"{len(fin)}/{len(vals)}")
        if len(fin) >= 2:
          ranges.append(max(fin) - min(fin))
      seed_vals = [results["experiment"][(q, on, s)][m] for s in range(1, a.seeds + 1)]
      d = stats.describe(seed_vals)
      half = (d["ci_high"] - d["ci_low"]) / 2 if d["n"] >= 2 else math.nan
      s1 = [results[n][(q, on, 1)][m] for n in f32 if (q, on, 1) in results[n]]
      fin1 = [v for v in s1 if math.isfinite(v)]
      table.append({
          "metric": m, "ratio": q, "cerebellum": on,
          "batch_range_max": max(ranges) if ranges else math.nan,
          "batch_range_mean": float(np.mean(ranges)) if ranges else math.nan,
          "seed1_range": (max(fin1) - min(fin1)) if len(fin1) >= 2 else math.nan,
          "seed1_compositions": len(s1),
          "seed_mean": d["mean"], "seed_sd": d["sd"], "seed_ci_half": half, "n_seeds": d["n"],
          "range_over_sd": (max(ranges) / d["sd"]) if ranges and d["sd"] > 0 else math.nan,
          "inside_ci_half": (bool(max(ranges) <= half) if ranges and math.isfinite(half)
                             else None),
          "x64_batch_range": (abs(results["x64_batch1"][(q, on, 1)][m]
                                  - results[refn64][(q, on, 1)][m])
                              if "x64_batch1" in results else math.nan),
          "defined": " ".join(defined)})
  # events of the seed-1 cells against batch6 (float32), x64_batch1 against x64_batch6 (6 =
  # the conditions of the config)
  cmp = [r for r in rows if r["seed"] == 1 and r["composition"] not in (refn, refn64)
         and not r["composition"].startswith("x64")]
  div = np.array([r["first_divergence_s"] for r in cmp], float)
  div64 = np.array([r["first_divergence_s"] for r in rows if r["composition"] == "x64_batch1"],
                   float)
  summary = {
      "config": str(a.config), "seeds": a.seeds, "compositions": {n: len(v) for n, v in results.items()},
      "wall_s": times, "total_wall_s": round(time.time() - t_all, 1),
      "device": str(jax.devices()[0].device_kind), "backend": jax.default_backend(),
      "host": platform.node(), "cpus": __import__("os").cpu_count(), "commit": _commit(),
      "jax_version": jax.__version__, "timestep_s": dt,
      "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
      "reference": refn,
      "events_vs_batch6": {
          "cells_compared": len(cmp), "diverged": int(np.isfinite(div).sum()),
          "earliest_s": float(np.nanmin(div)) if np.isfinite(div).any() else math.nan,
          "median_s": float(np.nanmedian(div)) if np.isfinite(div).any() else math.nan},
      "x64_events_batch1_vs_batch6": ({"cells_compared": len(div64),
                                       "diverged": int(np.isfinite(div64).sum())}
                                      if len(div64) else None),
      "t_split_s": cfg["protocol"]["t_split_s"], "t_post_s": cfg["protocol"]["t_post_s"],
      "table": table}
  (out / "reproducibility.json").write_text(json.dumps(summary, indent=1, default=float) + "\n")
  print(markdown(summary))
  print(f"wrote {out / 'reproducibility.csv'}, {out / 'reproducibility.json'} "
        f"({summary['total_wall_s']:.0f} s)")
  return 0


def _cells_of(text: str) -> dict:
  """A sweep config's tables except [sweep] (name, output): what its cells are."""
  import tomllib
  raw = tomllib.loads(text)
  raw.pop("sweep", None)
  return raw


def _from_dataset(ds):
  """(cell keys, per-cell results) of a sweep dataset over ratio x cerebellum x seed."""
  from mjx_mouse.analysis.cells import STATUS
  keys, res = [], []
  for q in ds["protocol.ratio"].values:
    for on in ds["cerebellum.enabled"].values:
      for s in ds["seed"].values:
        c = ds.sel({"protocol.ratio": q, "cerebellum.enabled": on, "seed": s})
        keys.append((float(q), bool(on), int(s)))
        res.append({"status": STATUS[int(c["status"])],
                    **{m: float(c[m]) for m in METRICS},
                    "td": np.asarray(c["t_touchdown"].values, float)})
  return keys, res


def _yes(v) -> str:
  return "-" if v is None else "yes" if v else "**no**"


def markdown(summary: dict) -> str:
  """The table of ``reproducibility.json`` as Markdown."""
  g = lambda v, k=1.0: f"{k * v:.3g}" if isinstance(v, (int, float)) and math.isfinite(v) else "-"
  lines = ["| metric | ratio | cerebellum | batch range, max over seeds | seed 1: range over "
           "compositions | seed SD | seed 95 % CI half-width | range / SD | inside CI half-width |"
           + (" float64 batch 1 vs 6 |" if summary.get("x64_events_batch1_vs_batch6") is not None
              else ""),
           "|---|---|---|---|---|---|---|---|---|" + ("---|" if summary.get(
               "x64_events_batch1_vs_batch6") is not None else "")]
  for r in summary["table"]:
    k = 1000.0 if r["metric"].endswith("_s") else 1.0
    unit = " ms" if k != 1.0 else ""
    lines.append(
        f"| `{r['metric']}` | {r['ratio']:g} | {'on' if r['cerebellum'] else 'off'} | "
        f"{g(r['batch_range_max'], k)}{unit} | {g(r['seed1_range'], k)}{unit} "
        f"({r['seed1_compositions']}) | {g(r['seed_sd'], k)}{unit} | {g(r['seed_ci_half'], k)}{unit} | "
        f"{g(r['range_over_sd'])} | {_yes(r['inside_ci_half'])} |"
        + (f" {g(r['x64_batch_range'], k)}{unit} |" if summary.get(
            "x64_events_batch1_vs_batch6") is not None else ""))
  return "\n".join(lines)


if __name__ == "__main__":
  sys.exit(main())
