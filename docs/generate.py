"""Writes the results tables of the docs from output files, never from memory.

  python docs/generate.py EXPERIMENT_DIR [--reproducibility REPRO_DIR] [--out docs/results.md]

EXPERIMENT_DIR is an `mjx-mouse experiment --out DIR` output (summary.csv, claims.json,
run.json, sweep/results.zarr); REPRO_DIR a `studies/reproducibility --out DIR` output
(reproducibility.json). Every number in the page is read from those files; the page is stamped
with the commit and machine of each run and of this generation. Rerun it after a new run.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _git(*args) -> str:
  try:
    return subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT,
                          check=True).stdout.strip()
  except Exception:  # noqa: BLE001
    return "unknown"


def _commit() -> str:
  dirty = _git("status", "--porcelain", "--untracked-files=no")
  return _git("rev-parse", "--short", "HEAD") + ("+dirty" if dirty else "")


def g(v, k: float = 1.0, digits: int = 3) -> str:
  try:
    v = float(v)
  except (TypeError, ValueError):
    return "-"
  return f"{k * v:.{digits}g}" if math.isfinite(v) else "-"


def ci(row: dict, name: str, k: float = 1.0, sd: bool = True) -> str:
  """``mean ± SD [ci_low, ci_high] (n)`` of a summary.csv row."""
  m = row.get(f"{name}_mean")
  n = int(float(row.get(f"{name}_n", 0) or 0))
  if not n:
    return "n/a (0)"
  s = f" ± {g(row[f'{name}_sd'], k)}" if sd else ""
  return f"{g(m, k)}{s} [{g(row[f'{name}_ci_low'], k)}, {g(row[f'{name}_ci_high'], k)}] ({n})"


def experiment_section(d: Path) -> tuple[list[str], dict]:
  from mjx_mouse import sweep as S
  run = json.loads((d / "run.json").read_text())
  rows = list(csv.DictReader(open(d / "summary.csv", newline="")))
  tests = json.loads((d / "claims.json").read_text())["tests"]
  attrs = {}
  if S.result_path(d / "sweep") is not None:  # results.zarr (or a dataset.nc of before issue 16)
    attrs = {k: v for k, v in S.attributes(d / "sweep").items()
             if k not in ("config", "run_spec", "timing_runs")}
  elif (d / "dataset_attrs.json").is_file():  # an archived copy (--archive)
    attrs = json.loads((d / "dataset_attrs.json").read_text())
  mach = run.get("machine", {})
  cfg = run["config"]
  pr = cfg["protocol"]
  seeds = run.get("seeds", [])
  sd = cfg.get("individuals", {}).get("sd", 0.0)
  # the learning rule: the config's [learning] ([cerebellum] in the runs archived in docs/results/)
  rule = cfg["learning"] if "learning" in cfg else cfg["cerebellum"]
  out = [
      "## Split-belt experiment over seeds" + (f" (parameter jitter sd = {sd:g})" if sd else ""),
      "",
      f"Source: `{d}` (`mjx-mouse experiment`), commit `{run.get('git_commit') or attrs.get('git_commit', '?')}`, "
      f"device {run.get('device') or attrs.get('device', '?')}"
      + (f", host {mach.get('host')} ({mach.get('cpus')} CPUs, {mach.get('cpu_model', '?')})" if mach else "")
      + f", jax {attrs.get('jax_version', mach.get('jax_version', '?'))}, mujoco "
      f"{attrs.get('mujoco_version', '?')}, created {attrs.get('created', '?')}. Run time "
      f"**{g(run.get('wall_s'), digits=4)} s** (the sweep, compile included)"
      + (f", {g(mach.get('total_wall_s'), digits=4)} s until its results were read back (figures and CSVs not included)" if mach.get("total_wall_s") else "")
      + (f"; 1-min load average {g(mach.get('load_start'))} at the start, {g(mach.get('load_end'))} "
         f"at the end (a shared machine: expect faster runs alone)" if "load_start" in mach else "")
      + ".",
      "",
      f"Protocol: tied {pr['base_speed_m_per_min']:g} m/min to {pr['t_split_s']:g} s, split "
      f"(fast {pr['fast_side']}) to {pr['t_post_s']:g} s, tied to {pr['duration_s']:g} s; "
      f"learning rule alpha = {rule['alpha']:g} rad/s, e_max = "
      f"{rule.get('e_max', math.inf):g} s. Seeds {seeds[0] if seeds else '?'}.."
      f"{seeds[-1] if seeds else '?'} ({len(seeds)} individuals per condition: initial CPG phases"
      + (f" and parameters jittered by N(1, {sd:g})" if sd else " jittered; parameters equal")
      + ").",
      "",
      "Each cell: mean ± SD [95 % percentile-bootstrap CI of the mean] (n seeds where the metric is "
      "defined), over the seeds whose run is ok. Asymmetries e_t = DS_slow - DS_fast in ms.",
      "",
      "| ratio | cerebellum | ok / seeds | early split e_t (ms) | late split e_t (ms) | strides to adapt | "
      "after-effect (ms) | strides to de-adapt | tau, bounded-rule model (strides) | tau, exponential (strides) | period-2 in split (fraction) |",
      "|---|---|---|---|---|---|---|---|---|---|---|"]
  for r in rows:
    on = str(r["cerebellum"]) == "True"
    out.append(f"| {g(r['ratio'])} | {'on' if on else 'off'} | {r['n_ok']} / {r['n_seeds']} | "
               f"{ci(r, 'early_split_asym_s', 1000)} | {ci(r, 'late_split_asym_s', 1000)} | "
               f"{ci(r, 'strides_to_adapt')} | {ci(r, 'aftereffect_s', 1000)} | "
               f"{ci(r, 'strides_to_deadapt')} | {ci(r, 'tau_sat_strides')} | "
               f"{ci(r, 'tau_adapt_strides')} | {ci(r, 'period2_split', sd=False)} |")
  out += ["", "n/a (0): no seed defines the metric (strides to adapt: never within 2 ms for 5 "
          "strides; the fits: `tau_*_reason` in runs.csv says why for each run).", ""]
  paper = {1.5: 30, 1.7: 40, 2.0: 50}
  on_rows = [r for r in rows if str(r["cerebellum"]) == "True"]
  if on_rows:
    out.append("Strides to adapt against the paper (Jensen et al. 2020: about 30 / 40 / 50): "
               + ", ".join(f"{g(r['ratio'])}x {g(r['strides_to_adapt_mean'])} "
                           f"[{g(r['strides_to_adapt_ci_low'])}, {g(r['strides_to_adapt_ci_high'])}]"
                           + (f" (paper ~{paper[round(float(r['ratio']), 1)]})"
                              if round(float(r['ratio']), 1) in paper else "") for r in on_rows)
               + ".")
    out.append("")
  out += ["### The paper's claims, tested over seeds", "",
          f"`claims.json` of the same run (`mjx_mouse/analysis/claims.py`): estimate [95 % bootstrap CI "
          "over seeds], the test's p value per test and Holm-adjusted over all tests; holds: p < 0.05.",
          "", "| claim | ratio | statistic | estimate [95 % CI] | n | test | p | p (Holm) | holds |",
          "|---|---|---|---|---|---|---|---|---|"]
  for t in tests:
    if t["claim"] == "period2":
      continue
    holds = {True: "yes", False: "**no**"}.get(t["holds"], "-")
    out.append(f"| `{t['claim']}` | {t['ratio']} | {t['statistic'].replace('|', chr(92) + '|')} | {g(t['estimate'])} "
               f"[{g(t['ci_low'])}, {g(t['ci_high'])}] {t['unit']} | {t['n']} | {t['test']} | "
               f"{g(t['p_value'])} | {g(t['p_holm'])} | {holds} |")
  p2 = [t for t in tests if t["claim"] == "period2"]
  if p2:
    out += ["", "Period-2 gaits (lag-1 autocorrelation of the stride-by-stride DS below -0.5, "
            "the lower of the two limbs), seeds with one of n [Clopper-Pearson 95 % CI]:", "",
            "| ratio | cerebellum | baseline | split | post |", "|---|---|---|---|---|"]
    by: dict = {}
    for t in p2:
      by.setdefault((t["ratio"], t["cerebellum"]), {})[t["period"]] = t
    for (q, cb), per in by.items():
      cell = lambda t: (f"{t['note'].split(' seeds')[0]} [{g(t['ci_low'], digits=2)}, "
                        f"{g(t['ci_high'], digits=2)}]; r = {t['note'].split('= ')[-1]}" if t else "-")
      out.append(f"| {g(q)} | {'on' if cb else 'off'} | {cell(per.get('baseline'))} | "
                 f"{cell(per.get('split'))} | {cell(per.get('post'))} |")
  return out + [""], run, attrs


ARCHIVED = ("summary.csv", "runs.csv", "claims.csv", "claims.json", "run.json", "learning.png",
            "reproducibility.csv", "reproducibility.json")


# run.json's copies of the rows of summary.csv, runs.csv and claims.json: left out of the
# archived run.json, which keeps what the page reads (config, machine, commit, times, seeds)
RUN_ROWS = ("summary", "runs", "claims")


def archive(src: Path, dest: Path, attrs: dict | None = None) -> Path:
  """Copies the small source files of a section (:data:`ARCHIVED`, run.json without
  :data:`RUN_ROWS`, and the dataset's attributes as dataset_attrs.json) to ``dest``, so that
  the page's sources stay with it."""
  import shutil
  dest.mkdir(parents=True, exist_ok=True)
  for name in ARCHIVED:
    if (src / name).is_file() and (src / name).resolve() != (dest / name).resolve():
      if name == "run.json":
        run = json.loads((src / name).read_text())
        (dest / name).write_text(json.dumps({k: v for k, v in run.items() if k not in RUN_ROWS},
                                            indent=1) + "\n")
      else:
        shutil.copy2(src / name, dest / name)
  if attrs:
    (dest / "dataset_attrs.json").write_text(json.dumps(attrs, indent=1, default=str) + "\n")
  return dest


def _inside_other_spread(table: list, summary: Path) -> tuple[int, int, list]:
  """Of the batch ranges in ``table`` (reproducibility.json rows), how many lie inside the 95 %
  CI half-width of another experiment's seeds (its summary.csv, same metric and condition);
  returns (inside, compared, sorted batch range / that experiment's seed SD)."""
  rows = {(float(r["ratio"]), r["cerebellum"] == "True"): r
          for r in csv.DictReader(open(summary, newline=""))}
  inside, n, ratios = 0, 0, []
  for t in table:
    r = rows.get((float(t["ratio"]), bool(t["cerebellum"])))
    m = t["metric"]
    if r is None or f"{m}_ci_low" not in r or t["batch_range_max"] is None:
      continue
    lo, hi, sd = (float(r[f"{m}_{k}"]) for k in ("ci_low", "ci_high", "sd"))
    rng = float(t["batch_range_max"])
    if not all(map(math.isfinite, (lo, hi, rng))):
      continue
    n += 1
    inside += rng <= (hi - lo) / 2
    if sd > 0:
      ratios.append(rng / sd)
  return inside, n, sorted(ratios)


def reproducibility_section(d: Path, others: dict | None = None) -> list[str]:
  from studies.reproducibility import __main__ as RP
  s = json.loads((d / "reproducibility.json").read_text())
  ev = s.get("events_vs_batch6", {})
  x64 = s.get("x64_events_batch1_vs_batch6")
  comp = ", ".join(f"`{k}` ({v} cells, {g(s['wall_s'].get(k), digits=4)} s)"
                   for k, v in s["compositions"].items())
  out = ["## Batch composition against seed spread", "",
         f"Source: `{d}` (`studies/reproducibility`), commit `{s['commit']}`, device "
         f"{s['device']} ({s['backend']}), host {s['host']} ({s['cpus']} CPUs), jax "
         f"{s['jax_version']}, created {s['created']}, {g(s['total_wall_s'], digits=4)} s in all.",
         "", f"Compositions: {comp}. The same cell (ratio, cerebellum, seed) in different batches "
         "and chunks. *batch range*: the largest, over the seeds, of one cell's range (max - min) "
         "over the compositions that ran it; *seed 1*: the cell in every composition; *seed SD* "
         "and *CI half-width*: over the seeds of `experiment` (the experiment's own sweep). "
         "*inside*: batch range <= CI half-width.", "",
         RP.markdown(s), ""]
  rows = [r for r in s["table"] if r["inside_ci_half"] is not None]
  inside = sum(bool(r["inside_ci_half"]) for r in rows)
  ratios = sorted(r["range_over_sd"] for r in rows if isinstance(r["range_over_sd"], float)
                  and math.isfinite(r["range_over_sd"]))
  if rows:
    med = ratios[len(ratios) // 2] if ratios else float("nan")
    out.append(f"Summary: the batch range is inside the seed CI half-width for {inside} of "
               f"{len(rows)} (metric, condition) pairs; batch range / seed SD: median "
               f"{g(med)}, largest {g(ratios[-1] if ratios else float('nan'))}.")
    out.append("")
  for name, summary in (others or {}).items():  # the same batch ranges against other seeds
    k, n, rs = _inside_other_spread(s["table"], summary)
    if n:
      out.append(f"Against the seeds of `{name}` (their 95 % CI half-width and SD, same metric "
                 f"and condition): the batch range is inside for {k} of {n} pairs; batch range / "
                 f"seed SD: median {g(rs[len(rs) // 2]) if rs else 'n/a'}, largest "
                 f"{g(rs[-1]) if rs else 'n/a'}.")
      out.append("")
  classes = _identical_compositions(d / "reproducibility.csv")
  if classes:
    out.append("Compositions that agree exactly (every metric and status of every cell they "
               "share): " + "; ".join(" = ".join(f"`{n}`" for n in c) + (
                   f" ({k} cell comparisons)" if len(c) > 1 else "") for c, k in classes) + ".")
    out.append("")
  if ev:
    out.append(f"Events: {ev['diverged']} of {ev['cells_compared']} seed-1 cells have a touchdown "
               "that differs from the same cell in `batch6` by more than a timestep; the earliest "
               f"at t = {g(ev['earliest_s'], digits=4)} s, the median at "
               f"{g(ev['median_s'], digits=4)} s (split at {g(s['t_split_s'])} s)."
               + (f" In float64 (`[model] x64 = true`), batch 1 against batch 6: {x64['diverged']} "
                  f"of {x64['cells_compared']} cells differ." if x64 else ""))
    out.append("")
  return out


def _identical_compositions(path: Path) -> list[tuple[list[str], int]]:
  """Groups of compositions that agree on every metric and status of every cell they share
  (pairs joined transitively), with the number of cells compared inside each group."""
  if not path.is_file():
    return []
  skip = {"composition", "first_divergence_s"}
  by: dict = {}
  for r in csv.DictReader(open(path, newline="")):
    by.setdefault(r["composition"], {})[(r["ratio"], r["cerebellum"], r["seed"])] = tuple(
        (k, v) for k, v in sorted(r.items()) if k not in skip)
  names = list(by)
  parent = {n: n for n in names}
  find = lambda n: n if parent[n] == n else find(parent[n])
  shared = {}
  for i, x in enumerate(names):
    for y in names[i + 1:]:
      common = set(by[x]) & set(by[y])
      if common and all(by[x][k] == by[y][k] for k in common):
        parent[find(y)] = find(x)
        shared[(x, y)] = len(common)
  groups: dict = {}
  for n in names:
    groups.setdefault(find(n), []).append(n)
  return [(g_, sum(v for (x, y), v in shared.items() if x in g_ and y in g_))
          for g_ in groups.values()]


def _rel(p: Path) -> str:
  try:
    return str(p.resolve().relative_to(ROOT))
  except ValueError:
    return str(p)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  ap.add_argument("experiment", nargs="+", help="experiment output directories (one section each)")
  ap.add_argument("--reproducibility", default=None)
  ap.add_argument("--out", default=str(ROOT / "docs" / "results.md"))
  ap.add_argument("--archive", default=None, help="copy each section's source files (summary, "
                  "runs, claims, run.json, reproducibility tables) to ARCHIVE/<name>/")
  a = ap.parse_args(argv)
  lines = ["# Results", "",
           "<!-- generated by docs/generate.py from output files; do not edit by hand -->", "",
           f"Generated by `python docs/generate.py {' '.join(a.experiment)}"
           + (f" --reproducibility {a.reproducibility}" if a.reproducibility else "")
           + (f" --archive {a.archive}" if a.archive else "")
           + f"` at commit `{_commit()}` on {platform.node()} ({platform.machine()}), "
           f"{time.strftime('%Y-%m-%d %H:%M %z')}. Regenerate it after a new run; the numbers below "
           "are read from the files named in each section.", ""]
  for d in a.experiment:
    sec, _, attrs = experiment_section(Path(d))
    if a.archive:
      dest = archive(Path(d), Path(a.archive) / Path(d).name, attrs)
      sec.insert(2, f"Files: a copy of the run's summary, runs, claims and run.json is kept in "
                    f"`{_rel(dest)}`.")
      sec.insert(3, "")
      if (dest / "learning.png").is_file():
        rel = os.path.relpath(dest / "learning.png", Path(a.out).resolve().parent)
        sec.insert(4, f"![e_t and y_fast per stride: mean over seeds, 95 % CI band]({rel})")
        sec.insert(5, "")
    lines += sec
  if a.reproducibility:
    others = {d: Path(d) / "summary.csv" for d in a.experiment[1:]
              if (Path(d) / "summary.csv").is_file()}  # e.g. the individuals' run
    sec = reproducibility_section(Path(a.reproducibility), others)
    if a.archive:
      dest = archive(Path(a.reproducibility), Path(a.archive) / Path(a.reproducibility).name)
      sec.insert(2, f"Files: a copy of reproducibility.csv / .json is kept in `{_rel(dest)}`.")
      sec.insert(3, "")
    lines += sec
  Path(a.out).write_text("\n".join(lines).rstrip() + "\n")
  print(f"wrote {a.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
