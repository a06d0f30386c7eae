"""Tuning benchmark: every method on every problem from the same starts, on equal
budgets of rollouts per start, judged by each problem's ``[success]`` criteria in the ordinary
rollout (hard contacts, the file's solver).

    python -m studies.tuning.benchmark [--problems p1 p2 p3] [--methods gradient smoothed cma_es hybrid]
        [--budget 161] [--starts 16] [--duration S] [--candidates K] [--out runs/tuning_benchmark]
        [--resume]
    python -m studies.tuning.benchmark --tables DIR [DIR ...] [--figure PATH]  # finished runs
    python -m studies.tuning.benchmark --rescore DIR   # score a finished run again from its files

Problems: ``configs/tuning/*.toml`` (ordinary tune configs, method-agnostic). The budget
B is rollouts per start (a reverse-mode gradient counts as one rollout, although it costs about
3-5x its wall time: the wall time is reported beside): gradient B - 1 steps; smoothed
B / samples - 1 steps; CMA-ES (B - 1) / population generations; hybrid half the budget in
CMA-ES generations, the rest in gradient steps. ``--candidates K`` judges each start's K
lowest-loss points in the ordinary rollout (``tune.check_candidates``). A start that succeeds
is scored at the iteration that found its chosen point (the one the ordinary rollout judged a
success): the rollouts and the wall time (compilation included) spent until then. Success rates come with their exact
(Clopper-Pearson) 95 % interval. Writes OUT/PROBLEM/METHOD/ (the tune files,
``benchmark_row.json`` and ``loss.csv``: every start's loss per iteration), OUT/benchmark.json
and OUT/benchmark.md (the table); a finished (problem, method) is kept with ``--resume``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

from mjx_mouse import tuning
from mjx_mouse.paths import CONFIGS_DIR, REPO as ROOT

# The benchmark's problems, all from the default controller (models/controller.toml); the
# earlier problems from random_search_6_12.toml are in configs/tuning/archive/.
PROBLEMS = {"p1": "p1_default_recover_6.toml", "p2": "p2_default_recover_6_12.toml",
            "p3": "p3_default_mouse_duty.toml", "sym": "sym_default_split_1p5.toml"}
METHODS = ("gradient", "smoothed", "cma_es", "hybrid")


def method_overrides(method: str, budget: int, samples: int, population: int) -> dict:
  """tune.* keys that spend ``budget`` rollouts per start with ``method``."""
  if method == "gradient":
    return {"tune.method": method, "tune.steps": budget - 1}
  if method == "smoothed":
    return {"tune.method": method, "tune.steps": max(1, budget // samples - 1),
            "tune.smooth_samples": samples}
  if method == "cma_es":
    return {"tune.method": method, "tune.steps": max(1, (budget - 1) // population),
            "tune.population": population}
  gens = max(1, budget // (2 * population))
  return {"tune.method": method, "tune.es_generations": gens, "tune.population": population,
          "tune.steps": max(1, budget - 1 - gens * population - 1)}


def found_at(out: Path, starts: int) -> tuple[list, list]:
  """Per start: the rollouts spent and the wall time (s, compilation included; None where the
  history has no times) at the iteration that found the point the ordinary rollout judged: the
  one summary.json's ``candidates`` names, or in a summary without them (the committed runs
  in docs/tuning/, a run without checks) the first to reach the start's best loss."""
  hist = json.loads((out / "history.json").read_text())
  summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() \
      else {}
  walls = hist.get("wall_s") or [None] * len(hist["rollouts"])
  if "candidates" in summary:
    rows = [c["step"] for c in summary["candidates"]["per_start"]]
  else:
    loss = np.array([[np.inf if v is None else v for v in row] for row in hist["loss"]], float)
    rows = [int(np.argmin(loss[:, i])) for i in range(starts)]
  return ([None if k is None else hist["rollouts"][k] for k in rows],
          [None if k is None else walls[k] for k in rows])


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
  """Exact (Clopper-Pearson) interval of a success rate k / n."""
  a = 1.0 - level
  lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
  hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
  return lo, hi


def score(problem: str, method: str, out: Path, wall: float, over: dict) -> dict:
  """The benchmark row of a finished ``tune`` output directory (summary.json, history.json)."""
  summary = json.loads((out / "summary.json").read_text())
  reached = summary["success"]["starts_reached"]
  n = len(reached)
  at, at_wall = found_at(out, n)
  hits = [b for b, r in zip(at, reached) if r and b is not None]
  hit_walls = [w for w, r in zip(at_wall, reached) if r and w is not None]
  k = int(sum(map(bool, reached)))
  initially = summary["success"].get("initially_reached")  # None in runs without that check
  return {"problem": problem, "method": method, "starts": n,
          "budget_rollouts": summary["rollouts_per_start"],
          "physics_steps_per_rollout": summary["physics_steps_per_rollout"],
          "success_rate": k / n, "n_reached": k, "success_ci95": clopper_pearson(k, n),
          "n_initially_reached": None if initially is None else int(sum(initially)),
          "median_rollouts_to_success": float(np.median(hits)) if hits else None,
          "median_wall_s_to_success": float(np.median(hit_walls)) if hit_walls else None,
          "median_best_loss": float(np.nanmedian([v if v is not None else np.nan
                                                  for v in summary["start_best_loss"]])),
          "best_loss": summary["best"]["loss"], "wall_s": wall,
          "tune_wall_s": summary["wall_s"], "device": summary["device"], "overrides": over,
          "rollouts_to_best": at, "wall_s_to_best": at_wall, "reached": reached}


def run_overrides(method: str, args) -> dict:
  """The keys a benchmark run sets in a problem's config (recorded in its row): the method's
  budget, the starts, and where given the candidates judged and the rollout length."""
  over = method_overrides(method, args.budget, args.samples, args.population)
  over["tune.starts"] = args.starts
  if args.candidates is not None:
    over["tune.check_candidates"] = args.candidates
  if args.duration:  # a shorter rollout keeps the problem's measured fraction
    over["protocol.duration_s"] = args.duration
    over["tune.settle_s"] = round(args.duration / 3, 6)
  return over


def run_one(problem: str, method: str, args) -> dict:
  path = CONFIGS_DIR / "tuning" / PROBLEMS[problem]
  over = run_overrides(method, args)
  spec = tuning.TuneSpec.from_toml(path, over)
  out = Path(args.out) / problem / method
  t0 = time.time()
  tuning.tune(spec, out_dir=out, progress=lambda m: print(f"[{problem} {method}] {m}",
                                                          flush=True))
  row = score(problem, method, out, time.time() - t0, over)
  (out / "benchmark_row.json").write_text(json.dumps(row, indent=1, default=float))
  write_curves(out)
  return row


def rescore(d: Path) -> list:
  """Every finished (problem, method) of a benchmark directory scored again from its files
  (its rows rewritten; the benchmark's wall time and overrides kept)."""
  rows = []
  for f in sorted(d.glob("*/*/benchmark_row.json")):
    old = json.loads(f.read_text())
    row = score(old["problem"], old["method"], f.parent, old["wall_s"], old["overrides"])
    f.write_text(json.dumps(row, indent=1, default=float))
    write_curves(f.parent)
    rows.append(row)
  return rows


def table(rows: list) -> str:
  lines = ["| problem | method | starts | rollouts per start (x physics steps) | success rate "
           "(ordinary rollout), 95 % CI | met at the start | median rollouts to success | median wall "
           "s to success | median best loss | wall s |",
           "|---|---|---|---|---|---|---|---|---|---|"]
  for r in rows:
    med, medw = r["median_rollouts_to_success"], r.get("median_wall_s_to_success")
    ci = r.get("success_ci95") or clopper_pearson(r["n_reached"], r["starts"])
    init = r.get("n_initially_reached")
    lines.append(f"| {r['problem']} | {r['method']} | {r['starts']} | {r['budget_rollouts']} "
                 f"(x {r['physics_steps_per_rollout']}) | {r['n_reached']} / {r['starts']} = "
                 f"{r['success_rate']:.2f} ({ci[0]:.2f}-{ci[1]:.2f}) | "
                 f"{'not checked' if init is None else init} | "
                 f"{'-' if med is None else f'{med:.0f}'} | "
                 f"{'-' if medw is None else f'{medw:.0f}'} | "
                 f"{r['median_best_loss']:.3g} | {r['wall_s']:.0f} |")
  return "\n".join(lines)


def write_curves(out: Path) -> Path:
  """``loss.csv`` of a finished pair: per iteration the rollouts and wall time spent so far and
  every start's loss (empty where not finite), the loss curves' small source."""
  hist = json.loads((out / "history.json").read_text())
  walls = hist.get("wall_s") or [None] * len(hist["rollouts"])
  n = len(hist["loss"][0])
  lines = [",".join(["rollouts", "wall_s"] + [f"loss_start_{i}" for i in range(n)])]
  for spent, t, row in zip(hist["rollouts"], walls, hist["loss"]):
    lines.append(",".join([str(spent), "" if t is None else f"{t:.2f}"] +
                          ["" if v is None else f"{v:.6g}" for v in row]))
  (out / "loss.csv").write_text("\n".join(lines) + "\n")
  return out / "loss.csv"


def curves(d: Path, problem: str, method: str) -> tuple | None:
  """(rollouts (K,), wall s (K,), best-so-far loss (K, starts)) of a pair's ``loss.csv``, or
  None."""
  f = d / problem / method / "loss.csv"
  if not f.is_file():
    return None
  a = np.genfromtxt(f, delimiter=",", skip_header=1, ndmin=2)
  loss = np.where(np.isfinite(a[:, 2:]), a[:, 2:], np.inf)
  return a[:, 0], a[:, 1], np.minimum.accumulate(loss, axis=0)


def figure(dirs: list, path: Path) -> list:
  """Loss curves: per problem with runs, each method's median over starts of the best loss so far
  (band: the quartiles) against the rollouts per start (top) and the wall time, compilation
  included (bottom), from the first DIR holding that pair; the files written (PNG and PDF)."""
  import matplotlib
  matplotlib.use("Agg")
  from matplotlib import pyplot as plt
  problems = [p for p in PROBLEMS
              if any(curves(Path(d), p, m) for d in dirs for m in METHODS)]  # those with runs
  fig, axes = plt.subplots(2, len(problems), figsize=(4.2 * len(problems), 6.4), squeeze=False)
  for col, problem in enumerate(problems):
    for color, method in zip(("C0", "C1", "C2", "C3"), METHODS):
      c = next((c for c in (curves(Path(d), problem, method) for d in dirs) if c), None)
      if c is None:
        continue
      x, wall, best = c
      q = np.nanpercentile(np.where(np.isfinite(best), best, np.nan), [25, 50, 75], axis=1)
      for ax, t in zip(axes[:, col], (x, wall)):
        ax.plot(t, q[1], color=color, label=method)
        ax.fill_between(t, q[0], q[2], color=color, alpha=0.2, lw=0)
    axes[0, col].set(title=problem, xlabel="rollouts per start", yscale="log")
    axes[1, col].set(xlabel="wall time, s (compilation included)", yscale="log")
  for ax in axes[:, 0]:
    ax.set_ylabel("best loss so far (median, quartiles)")
  axes[0, 0].legend(frameon=False)
  fig.tight_layout()
  path.parent.mkdir(parents=True, exist_ok=True)
  files = [path.with_suffix(".png"), path.with_suffix(".pdf")]
  for f in files:
    fig.savefig(f, dpi=120)
  plt.close(fig)
  return files


def combined(dirs: list) -> str:
  """One table of the rows of several finished benchmarks (``DIR/benchmark.json``), then the
  command, commit and machine that produced each."""
  rows, src = [], []
  for d in dirs:
    b = json.loads((Path(d) / "benchmark.json").read_text())
    rows += b["rows"]
    m = b["meta"]
    src.append(f"- `{d}`: `python -m studies.tuning.benchmark {' '.join(m['argv'])}` at commit "
               f"`{m['commit'][:7]}` on {m['host']} ({m.get('gpu') or 'CPU'}), {m['created']}")
  return table(rows) + "\n\nSources:\n\n" + "\n".join(src)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--problems", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
  ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
  ap.add_argument("--budget", type=int, default=161, help="rollouts per start")
  ap.add_argument("--starts", type=int, default=16)
  ap.add_argument("--samples", type=int, default=8, help="smoothed gradient: samples per step")
  ap.add_argument("--population", type=int, default=16, help="CMA-ES points per generation")
  ap.add_argument("--duration", type=float, default=None,
                  help="override protocol.duration_s, s (settle_s becomes a third of it)")
  ap.add_argument("--candidates", type=int, default=None, metavar="K",
                  help="judge each start's K lowest-loss points in the ordinary rollout "
                       "(tune.check_candidates; default the config's, 1)")
  ap.add_argument("--out", default="runs/tuning_benchmark")
  ap.add_argument("--resume", action="store_true")
  ap.add_argument("--tables", nargs="+", metavar="DIR",
                  help="print one table of the rows of each DIR/benchmark.json (earlier runs), "
                       "with the command and commit of each, and run nothing")
  ap.add_argument("--figure", metavar="PATH",
                  help="with --tables: also draw the loss curves of those runs to PATH.png/.pdf")
  ap.add_argument("--rescore", metavar="DIR",
                  help="score the finished pairs of DIR again from their tune files (rows, "
                       "benchmark.json, benchmark.md), and run nothing")
  args = ap.parse_args(argv)
  if args.rescore:
    d = Path(args.rescore)
    b = json.loads((d / "benchmark.json").read_text()) if (d / "benchmark.json").is_file() else {}
    rows = rescore(d)
    meta = b.get("meta", {})
    (d / "benchmark.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1,
                                                 default=float))
    print(table(rows))
    return 0
  if args.tables:
    missing = [d for d in args.tables if not (Path(d) / "benchmark.json").is_file()]
    if missing:
      print(f"benchmark.py: error: --tables {missing[0]}: no benchmark.json there (a finished "
            "benchmark's --out directory)", file=sys.stderr)
      return 2
    print(combined(args.tables))
    if args.figure:
      print("wrote " + ", ".join(map(str, figure(args.tables, Path(args.figure)))))
    return 0
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  rows = []
  for p in args.problems:
    for m in args.methods:
      done = out / p / m / "benchmark_row.json"
      if args.resume and done.is_file():
        rows.append(json.loads(done.read_text()))
        continue
      try:
        rows.append(run_one(p, m, args))
      except tuning.ConfigError as e:
        print(f"benchmark.py: error: {e}", file=sys.stderr)
        return 2
      print(table(rows), flush=True)
  # COMMIT, where set, names the code that ran (a copied tree's git metadata may be stale)
  commit = os.environ.get("COMMIT", "")
  if not commit:
    try:
      commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
    except OSError:
      commit = "unknown"
  meta = {"commit": commit, "host": platform.node(), "machine": platform.machine(),
          "argv": sys.argv[1:], "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
  try:
    gpu = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"],
                         capture_output=True, text=True).stdout.strip()
    meta["gpu"] = gpu or None
  except OSError:
    meta["gpu"] = None
  (out / "benchmark.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1,
                                                 default=float))
  md = table(rows)
  (out / "benchmark.md").write_text(
      f"Generated by `python -m studies.tuning.benchmark {' '.join(sys.argv[1:])}` at commit "
      f"`{commit[:7]}` on {meta['host']} ({meta['gpu'] or 'CPU'}).\n\n" + md + "\n")
  print(md)
  return 0


if __name__ == "__main__":
  sys.exit(main())
