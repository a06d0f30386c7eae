"""The problem-4, -5 and -6 sections of docs/controller_search.md from their output files (issue 14).

Reads DIR (docs/controller_search/p4, p5 or p6): controller.txt (the controller file checked),
tune/summary.json (`mjx-mouse tune` of the problem: every start's best in the ordinary rollout
at the tuned belt speeds), then the screens and checks of that controller as
report_p3.py writes them (screen.json, clean_swing.json, run/, experiment/), and those of
DIR/start_*/ (another start's, with its own controller.txt); replaces the text
between ``<!-- NAME -->`` and ``<!-- /NAME -->`` of the doc, NAME = DIR's name (or prints it).

  python -m studies.tuning.report_p4 docs/controller_search/p4 --doc docs/controller_search.md
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

from mjx_mouse.paths import REPO as ROOT
from studies.tuning import report_p3 as R

f = R.f


def controller(d: Path) -> str:
  """The controller file the checks of DIR are about (DIR/controller.txt)."""
  return (d / "controller.txt").read_text().strip()


def start_file(s: dict) -> str:
  """The controller file the problem started from (its [controller] file, relative to the
  problem file), as a path from the repository root."""
  cfg = ROOT / s["config"]
  rel = tomllib.loads(cfg.read_text()).get("controller", {}).get(
      "file", "../../models/controller.toml")
  return str((cfg.parent / rel).resolve().relative_to(ROOT))


def section(d: Path) -> str:
  s = json.loads((d / "tune" / "summary.json").read_text())
  start = start_file(s)
  label = f"start ({Path(start).stem.removeprefix('controller_')})"
  speeds = s.get("belt_speeds_m_per_min")  # older summaries: the problem file's
  if speeds is None:
    raw = tomllib.loads((ROOT / s["config"]).read_text())
    speeds = raw["tune"].get("belt_speeds_m_per_min",
                             [raw["protocol"].get("base_speed_m_per_min")])
  reached = s["success"]["starts_reached"]
  out = [f"`mjx-mouse tune` (`tune/summary.json`): {s['method']}, {len(reached)} starts, "
         f"{s['rollouts_per_start']} rollouts per start of {s['physics_steps_per_rollout']} "
         f"physics steps (all speeds), {s['wall_s']:.0f} s on {s['device']}; best loss "
         f"{s['best']['loss']:.4g} (start {s['best']['start']}), start 0's initial loss "
         f"{s['loss_start0_initial']:.4g}. Every start's best and the start "
         f"({start}) in the ordinary rollout (4 s, measured after 1 s; flk: "
         "contact runs < 8 ms per stride, worst leg, `gait.flickers`):", "",
         "| start | best loss | belt (m/min) | frequency (Hz) | duty L / R | phase (rad) | "
         "toe ratio L / R | flk per stride | resets per stride | success |",
         "|---|---|---|---|---|---|---|---|---|---|"]
  rows = [(label, None, s["check_start"], None)] + [
      (str(i), loss, c, reached[i]) for i, (c, loss) in
      enumerate(zip(s["check_starts"], s["start_best_loss"]))]
  for name, loss, c, ok in rows:
    for v, g in zip(speeds, c["per_speed"]):
      out.append(f"| {name} | {f(loss, '.3f')} | {v:g} | {f(g['stride_frequency_hz'])} | "
                 f"{f(g['duty_factor_left'])} / {f(g['duty_factor_right'])} | "
                 f"{f(g['relative_phase_rad'])} | {f(g['stance_toe_speed_ratio_left'])} / "
                 f"{f(g['stance_toe_speed_ratio_right'])} | {f(g['flickers_per_stride'], '.2f')} "
                 f"| {f(g['resets_per_stride'], '.2f')} | "
                 f"{'-' if ok is None else 'yes' if ok else 'no'} |")
  out += ["", R.checks(d, controller(d), "every start's best")]
  for sub in sorted(x for x in d.glob("start_*") if x.is_dir()):  # another start, checked too
    out += [f"#### `{controller(sub)}`", "", R.checks(sub, controller(sub))]
  return "\n".join(out)


if __name__ == "__main__":
  # the doc's markers are DIR's name: <!-- p4 --> for docs/controller_search/p4
  name = Path(next((a for a in sys.argv[1:] if not a.startswith("-")), ".")).name
  sys.exit(R.main(section=section, marker=name, doc_string=__doc__))
