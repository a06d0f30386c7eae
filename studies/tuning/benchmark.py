"""Tuning benchmark: every method on every problem from the same starts, on equal
budgets of rollouts per start, judged by each problem's ``[success]`` criteria in the ordinary
rollout (hard contacts, the file's solver).

    python -m studies.tuning.benchmark [--problems p1 p2 p3] [--methods gradient smoothed cma_es hybrid]
        [--budget 161] [--starts 16] [--duration S] [--out runs/tuning_benchmark] [--resume]
    python -m studies.tuning.benchmark --tables DIR [DIR ...]   # one table of finished runs

Problems: ``configs/tuning/*.toml`` (ordinary tune configs, method-agnostic). The budget
B is rollouts per start (a reverse-mode gradient counts as one rollout, although it costs about
3-5x its wall time: the wall time is reported beside): gradient B - 1 steps; smoothed
B / samples - 1 steps; CMA-ES (B - 1) / population generations; hybrid half the budget in
CMA-ES generations, the rest in gradient steps. Budget to success: rollouts until a start's
evaluated point first met the criteria on the soft terms of the tuning loss (the ordinary-rollout
check is made once, on each start's best). Writes OUT/PROBLEM/METHOD/ (the tune files),
OUT/benchmark.json and OUT/benchmark.md (the table); a finished (problem, method) is kept with
``--resume``.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mjx_mouse import tuning
from mjx_mouse.paths import CONFIGS_DIR, REPO as ROOT

# The benchmark's problems, all from the default controller (models/controller.toml); the
# earlier problems from random_search_6_12.toml are in configs/tuning/archive/.
PROBLEMS = {"p1": "p1_default_recover_6.toml", "p2": "p2_default_recover_6_12.toml",
            "p3": "p3_default_mouse_duty.toml"}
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


def soft_check(terms: dict, i: int, n_speeds: int) -> dict:
  """A hard-check-like dict of start i's soft terms at one iteration (for ``tuning.success``)."""
  def one(t):
    d, r = np.asarray(t["duty_factor"]), np.asarray(t["stance_toe_speed_ratio"])
    return {"finite": True, "stride_frequency_hz": float(t["stride_frequency_hz"]),
            "duty_factor_left": float(d[0]), "duty_factor_right": float(d[1]),
            "relative_phase_rad": float(t["relative_phase_rad"]),
            "stance_toe_speed_ratio_left": float(r[0]), "stance_toe_speed_ratio_right": float(r[1]),
            "step_length_m": float(np.mean(t["step_length_m"])),
            # the hard check's counts are one number: the worse leg's brief contacts, the
            # resets per stride of both legs
            "flickers_per_stride": float(np.max(t["flickers_per_stride"])),
            "resets_per_stride": float(np.mean(t["resets_per_stride"]))}
  ti = {k: np.asarray(v)[i] for k, v in terms.items()}
  if n_speeds == 1:
    return one(ti)
  return {"finite": True, "per_speed": [one({k: v[j] for k, v in ti.items()})
                                        for j in range(n_speeds)]}


def budget_to_success(spec: tuning.TuneSpec, out: Path) -> tuple[list, list]:
  """Per start: the rollouts spent and the wall time (s, compilation included) until its
  evaluated point first met the criteria on the soft terms, or None."""
  hist = json.loads((out / "history.json").read_text())
  n = spec.starts
  k = len(spec.sim.speeds)
  first, wall = [None] * n, [None] * n
  walls = hist.get("wall_s") or [None] * len(hist["rollouts"])
  for row, (terms, spent, t) in enumerate(zip(hist["terms"], hist["rollouts"], walls)):
    for i in range(n):
      if first[i] is None and hist["loss"][row][i] is not None:
        if tuning.success(spec, soft_check(terms, i, k))["reached"]:
          first[i], wall[i] = spent, t
  return first, wall


def run_one(problem: str, method: str, args) -> dict:
  path = CONFIGS_DIR / "tuning" / PROBLEMS[problem]
  over = method_overrides(method, args.budget, args.samples, args.population)
  over["tune.starts"] = args.starts
  if args.duration:  # a shorter rollout keeps the problem's measured fraction
    over["protocol.duration_s"] = args.duration
    over["tune.settle_s"] = round(args.duration / 3, 6)
  spec = tuning.TuneSpec.from_toml(path, over)
  out = Path(args.out) / problem / method
  t0 = time.time()
  summary = tuning.tune(spec, out_dir=out, progress=lambda m: print(f"[{problem} {method}] {m}",
                                                              flush=True))
  wall = time.time() - t0
  first, first_wall = budget_to_success(spec, out)
  reached = summary["success"]["starts_reached"]
  hits = [b for b, r in zip(first, reached) if r and b is not None]
  hit_walls = [w for b, w, r in zip(first, first_wall, reached) if r and w is not None]
  row = {"problem": problem, "method": method, "starts": args.starts,
         "budget_rollouts": summary["rollouts_per_start"],
         "physics_steps_per_rollout": summary["physics_steps_per_rollout"],
         "success_rate": summary["success"]["rate"], "n_reached": int(sum(map(bool, reached))),
         "median_rollouts_to_success": float(np.median(hits)) if hits else None,
         "median_wall_s_to_success": float(np.median(hit_walls)) if hit_walls else None,
         "median_best_loss": float(np.nanmedian([v if v is not None else np.nan
                                                 for v in summary["start_best_loss"]])),
         "best_loss": summary["best"]["loss"], "wall_s": wall, "tune_wall_s": summary["wall_s"],
         "device": summary["device"], "overrides": over,
         "soft_first_success": first, "soft_first_success_wall_s": first_wall,
         "reached": reached}
  (out / "benchmark_row.json").write_text(json.dumps(row, indent=1, default=float))
  return row


def table(rows: list) -> str:
  lines = ["| problem | method | starts | rollouts per start (x physics steps) | success rate "
           "(ordinary rollout) | median rollouts to success | median best loss | wall s |",
           "|---|---|---|---|---|---|---|---|"]
  for r in rows:
    med = r["median_rollouts_to_success"]
    lines.append(f"| {r['problem']} | {r['method']} | {r['starts']} | {r['budget_rollouts']} "
                 f"(x {r['physics_steps_per_rollout']}) | {r['n_reached']} / {r['starts']} = "
                 f"{r['success_rate']:.2f} | {'-' if med is None else f'{med:.0f}'} | "
                 f"{r['median_best_loss']:.3g} | {r['wall_s']:.0f} |")
  return "\n".join(lines)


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
  ap.add_argument("--out", default="runs/tuning_benchmark")
  ap.add_argument("--resume", action="store_true")
  ap.add_argument("--tables", nargs="+", metavar="DIR",
                  help="print one table of the rows of each DIR/benchmark.json (earlier runs), "
                       "with the command and commit of each, and run nothing")
  args = ap.parse_args(argv)
  if args.tables:
    missing = [d for d in args.tables if not (Path(d) / "benchmark.json").is_file()]
    if missing:
      print(f"benchmark.py: error: --tables {missing[0]}: no benchmark.json there (a finished "
            "benchmark's --out directory)", file=sys.stderr)
      return 2
    print(combined(args.tables))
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
