"""The problem-3 tables (docs/tuning/benchmark_cpu_p3) from their output files.

Reads DIR (docs/tuning/benchmark_cpu_p3): benchmark.json / benchmark.md, p3_cma_es/summary.json
(every start's ordinary-rollout check), screen.json (screen_claims.py), clean_swing.json
(clean_swing.py), run/ (the shared gait checks' outputs) and experiment/ (summary.csv, claims.json of `mjx-mouse experiment`, the shared
checker's output in experiment/check.txt); replaces the text between ``<!-- p3 -->`` and
``<!-- /p3 -->`` of the doc (or prints it).

  python -m studies.tuning.report_p3 docs/tuning/benchmark_cpu_p3
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path


def f(x, fmt=".3f"):
  return "-" if x is None or x != x else format(x, fmt)


def section(d: Path) -> str:
  out = []
  bench = json.loads((d / "benchmark.json").read_text())
  md = (d / "benchmark.md").read_text().strip()
  out += [f"From `{d}/benchmark.md` (benchmark.json: commit `{bench['meta']['commit'][:7]}`, "
          f"host {bench['meta']['host']}, {bench['meta']['created']}):", "", md, ""]
  for sdir in sorted(d.glob("p3_*")):
    s = json.loads((sdir / "summary.json").read_text())
    reached = s["success"]["starts_reached"]
    out += [f"Every start's best in the ordinary rollout (`{sdir.name}/summary.json`, 4 s, "
            "measured after 1 s; success: duty 0.60-0.70 both legs, phase pi +- 0.05 rad, toe "
            "speed ratio 1 +- 0.1, 2.0-3.4 Hz):", "",
            "| start | best loss | stride frequency (Hz) | duty factor L / R | phase (rad) | "
            "toe speed ratio L / R | resets per stride | success |", "|---|---|---|---|---|---|---|---|"]
    for i, (c, loss) in enumerate(zip(s["check_starts"], s["start_best_loss"])):
      out.append(f"| {i} | {f(loss, '.4f')} | {f(c['stride_frequency_hz'])} | "
                 f"{f(c['duty_factor_left'])} / {f(c['duty_factor_right'])} | "
                 f"{f(c['relative_phase_rad'])} | {f(c['stance_toe_speed_ratio_left'])} / "
                 f"{f(c['stance_toe_speed_ratio_right'])} | {f(c['resets_per_stride'], '.2f')} | "
                 f"{'yes' if reached[i] else 'no'} |")
    c = s["check_start"]
    out += ["", f"The start (models/controller.toml, smooth pulses): {f(c['stride_frequency_hz'])} Hz, "
            f"duty {f(c['duty_factor_left'])} / {f(c['duty_factor_right'])}, phase "
            f"{f(c['relative_phase_rad'])} rad, toe {f(c['stance_toe_speed_ratio_left'])}, resets "
            f"per stride {f(c['resets_per_stride'], '.2f')}.", ""]
  cmp = d / "compare"
  if (cmp / "benchmark.md").is_file():
    out += ["Two methods on a smaller budget (`compare/benchmark.md`; every start's best in the "
            "ordinary rollout from `compare/p3_*/summary.json`):", "",
            (cmp / "benchmark.md").read_text().strip(), "",
            "| method | start | best loss | stride frequency (Hz) | duty factor L / R | phase (rad) | "
            "toe speed ratio L / R | success |", "|---|---|---|---|---|---|---|---|"]
    for sdir in sorted(cmp.glob("p3_*")):
      s = json.loads((sdir / "summary.json").read_text())
      for i, (c, loss) in enumerate(zip(s["check_starts"], s["start_best_loss"])):
        out.append(f"| {s['method']} | {i} | {f(loss, '.4f')} | {f(c['stride_frequency_hz'])} | "
                   f"{f(c['duty_factor_left'])} / {f(c['duty_factor_right'])} | "
                   f"{f(c['relative_phase_rad'])} | {f(c['stance_toe_speed_ratio_left'])} / "
                   f"{f(c['stance_toe_speed_ratio_right'])} | "
                   f"{'yes' if s['success']['starts_reached'][i] else 'no'} |")
    out.append("")
  out.append(checks(d, "models/controllers/mouse_duty.toml"))
  return "\n".join(out)


def checks(d: Path, controller: str, screened: str = "the successful starts") -> str:
  """The screens and checks of ``controller`` in DIR d: screen.json (of ``screened``),
  clean_swing.json, run/ and experiment/ (each where present), as markdown."""
  out = []
  sc = d / "screen.json"
  if sc.is_file():
    j = json.loads(sc.read_text())
    p = j["protocol"]
    out += [f"Pre-screen of {screened} (`screen.json`, `screen_claims.py`): {j['seeds']} "
            f"seed, tied to {p['t_split_s']:g} s, split to {p['t_post_s']:g} s, tied to "
            f"{p['duration_s']:g} s, learning rule of configs/paper.toml; the shared checker's tests "
            "on the seed's values:", "",
            "| controller | no-cerebellum e_t early / late (ms), 1.5 / 1.7 / 2.0x | late e_t with (ms) "
            "| strides to adapt | after-effect (ms) | fails |", "|---|---|---|---|---|---|"]
    for name, c in j["controllers"].items():
      rows = c["rows"]
      off = [r for r in rows if not r["cerebellum"]]
      on = [r for r in rows if r["cerebellum"]]
      out.append(f"| `{Path(name).name}` | " + ", ".join(
          f"{r['early_split_asym_s'] * 1e3:.0f} / {r['late_split_asym_s'] * 1e3:.0f}" for r in off)
          + " | " + " / ".join(f"{r['late_split_asym_s'] * 1e3:.1f}" for r in on) + " | "
          + " / ".join(f(r["strides_to_adapt"], ".0f") for r in on) + " | "
          + " / ".join(f"{r['aftereffect_s'] * 1e3:.1f}" for r in on) + " | "
          + ("; ".join(c["failures"]) or "none") + " |")
    out.append(f"\n({next(iter(j['controllers'].values()))['wall_s']:.0f} s for the batch.)\n")
  cs = d / "clean_swing.json"
  if cs.is_file():
    j = json.loads(cs.read_text())
    out += [f"Clean swing at tied speeds (`clean_swing.json`, `clean_swing.py`, {j['duration_s']:g} s "
            f"trials measured after {j['settle_s']:g} s; flk: contact runs < 8 ms per stride, worst "
            "leg; clearance: lowest toe height in the middle half of the swings; lead: shortest F "
            "onset to liftoff, negative = toe left first; tests/test_gait_range.py asks flk 0, "
            "clearance > 1 mm, lead 5-50 ms):", "",
            "| controller | speed (m/min) | frequency (Hz) | duty L / R | phase (rad) | toe ratio | "
            "flk per stride | clearance (mm) | lead (ms) | resets per stride |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for name, c in j["controllers"].items():
      for v, g in c["speeds"].items():
        out.append(f"| `{Path(name).name}` | {v} | {f(g['stride_frequency_hz'])} | "
                   f"{f(g['duty_factor_left'])} / {f(g['duty_factor_right'])} | "
                   f"{f(g['relative_phase_rad'])} | {f(g['stance_toe_speed_ratio_left'])} | "
                   f"{f(g['flickers_per_stride'], '.2f')} | {f(g['clearance_min_mm'], '.2f')} | "
                   f"{f(g['lead_min_ms'], '.0f')} | {f(g['resets_per_stride'], '.2f')} |")
    out.append("")
  rd = d / "run"
  if rd.is_dir():
    # the belt speeds run: run{V}.json (and contact_flicker_{V}.txt), V in m/min; 6 and 12 for
    # gait_summary.py, more where a problem asks about its range
    speeds = sorted((p.stem[3:] for p in rd.glob("run*.json")), key=float)
    said = ", ".join(speeds[:-1]) + (" and " if len(speeds) > 1 else "") + speeds[-1] \
        if speeds else "6 and 12"
    out += [f"The shared gait checks on `mjx-mouse run --controller {controller} "
            f"--duration 8 --json` at {said} m/min (`run/`):", "", "```"]
    items = [("gait_summary.txt", "gait_summary.py run6.json run12.json")] + [
        (f"contact_flicker_{v}.txt", f"contact_flicker.py ({v} m/min trace.npz)")
        for v in speeds or ("6", "12")]
    for name, cmd in items:
      if (rd / name).is_file():
        out += [f"$ {cmd}", (rd / name).read_text().strip()]
    out += ["```", ""]
    runs = [(v, json.loads((rd / f"run{v}.json").read_text())) for v in speeds]
    if runs:
      out += ["Hip-reflex resets per stride in those runs: " + ", ".join(
          f"{r['resets_per_stride']:.2f} at {v} m/min ({r['n_strides']} strides)"
          for v, r in runs) + ".", ""]
  ex = d / "experiment"
  if (ex / "summary.csv").is_file():
    rows = list(csv.DictReader(open(ex / "summary.csv")))
    run = json.loads((ex / "run_meta.json").read_text()) if (ex / "run_meta.json").is_file() else {}
    out += [f"The experiment (`experiment/`, `mjx-mouse experiment`, configs/paper.toml's protocol "
            f"and learning rule{run.get('note', '')}), seed means [95 % CI]:", "",
            "| ratio | cerebellum | ok / seeds | early split e_t (ms) | late split e_t (ms) | "
            "strides to adapt | after-effect (ms) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
      cell = lambda k, s=1e3: ("n/a" if float(r[k + "_mean"]) != float(r[k + "_mean"]) else
                               f"{float(r[k + '_mean']) * s:.1f} [{float(r[k + '_ci_low']) * s:.1f}, "
                               f"{float(r[k + '_ci_high']) * s:.1f}]")
      out.append(f"| {r['ratio']} | {'on' if r['cerebellum'] == 'True' else 'off'} | "
                 f"{r['n_ok']} / {r['n_seeds']} | {cell('early_split_asym_s')} | "
                 f"{cell('late_split_asym_s')} | {cell('strides_to_adapt', 1)} | "
                 f"{cell('aftereffect_s')} |")
    if (ex / "check.txt").is_file():
      out += ["", "`python /work/shared/checks/experiment_summary.py experiment/summary.csv`:", "",
              "```", (ex / "check.txt").read_text().strip(), "```"]
    if (ex / "claims.json").is_file():
      cl = json.loads((ex / "claims.json").read_text())
      out += ["", "`claims.json` (`mjx_mouse/analysis/claims.py`; holds: p < 0.05; the descriptive "
              "period-2 rows left out):", "",
              "| claim | ratio | estimate [95 % CI] | n | p | holds |", "|---|---|---|---|---|---|"]
      for t in [t for t in cl["tests"] if t["p_value"] == t["p_value"]]:  # period2: no test
        out.append(f"| `{t['claim']}` | {t.get('ratio', '')} | {t['estimate']:.4g} "
                   f"[{t['ci_low']:.4g}, {t['ci_high']:.4g}] {t['unit']} | {t['n']} | "
                   f"{t['p_value']:.3g} | {'yes' if t['holds'] else '**no**'} |")
    out.append("")
  return "\n".join(out)


def main(argv=None, section=section, marker: str = "p3", doc_string: str = __doc__) -> int:
  """The command line of a report: DIR [--doc DOC]; ``section(DIR)`` replaces the text between
  the ``<!-- marker -->`` markers of DOC (or is printed)."""
  ap = argparse.ArgumentParser(description=doc_string.splitlines()[0])
  ap.add_argument("dir")
  ap.add_argument("--doc", default=None)
  a = ap.parse_args(argv)
  text = section(Path(a.dir))
  if not a.doc:
    print(text)
    return 0
  doc = Path(a.doc).read_text()
  lo, hi = f"<!-- {marker} -->", f"<!-- /{marker} -->"
  if lo not in doc or hi not in doc:
    print(f"{Path(sys.argv[0]).name}: error: {a.doc} has no {lo} ... {hi} markers",
          file=sys.stderr)
    return 2
  head, rest = doc.split(lo, 1)
  _, tail = rest.split(hi, 1)
  Path(a.doc).write_text(f"{head}{lo}\n{text}\n{hi}{tail}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
