"""Writes the best candidate of a search JSON into a controller.toml (keeps its other tables).

  python -m studies.controller_search.write_controller runs/cpu_r2.json models/controller.toml \
      --note "search round 2 (seed 2), CPU"
  python -m studies.controller_search.write_controller runs/gait_range_search_h200.json \
      models/controller.toml --pick 1:5 --note "..."   # round 1, rank 5 of search_range.py

A candidate with ``reset_window`` (search_range.py) also writes the window and turns the stance
hold on.
"""

import argparse
import json
import re
from pathlib import Path

from mjx_mouse.core.muscles import load_params
from mjx_mouse.paths import MODELS_DIR


def fmt(xs, nd=4):
  return "[" + ", ".join(f"{x:.{nd}f}" for x in xs) + "]"


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("search_json")
  ap.add_argument("controller_toml")
  ap.add_argument("--note", default="")
  ap.add_argument("--pick", default=None, help="ROUND:RANK of a search_range.py JSON (default: best)")
  ap.add_argument("--out", default=None, help="write here instead of over controller_toml")
  a = ap.parse_args()
  d = json.loads(Path(a.search_json).read_text())
  if a.pick:
    r, k = (int(x) for x in a.pick.split(":"))
    row = d["rounds"][r]["rows"][k]
  else:
    row = d["rows"][0]
  c = row["candidate"]
  _, names = load_params(MODELS_DIR / "muscles.toml")
  text = Path(a.controller_toml).read_text()
  text = re.sub(r"^onset = .*?(#.*)?$", f"onset = {fmt(c['onset'])}  # rad", text, flags=re.M)
  text = re.sub(r"^duration = .*?(#.*)?$", f"duration = {fmt(c['duration'])}  # rad", text, flags=re.M)
  text = re.sub(r"^hip_threshold = .*?(#.*)?$",
                f"hip_threshold = {c['hip_threshold']:.4f}  # rad; reset when the hip extends below this angle",
                text, flags=re.M)
  if "reset_window" in c:
    lo, hi = c["reset_window"]
    text = re.sub(r"^reset_window = .*?(#.*)?$",
                  f"reset_window = {fmt([lo, hi])}  # rad; reset allowed from lo; with the hold the "
                  "phase waits at hi until the hip is extended", text, flags=re.M)
    text = re.sub(r"^stance_hold = .*\n", "", text, flags=re.M)
    # search_range.py candidates always have the hold; search_swing.py ones say
    if c.get("stance_hold", True):
      text = re.sub(r"^(reset_window = .*)$", r"\1\nstance_hold = true                  # docs/parameters.md",
                    text, flags=re.M)
  for n, w in zip(names, c["weights"]):
    text = re.sub(rf"^{n}\s*= \[.*\]$", f"{n:<3} = {fmt(w)}", text, flags=re.M)
  text = re.sub(r"^# search( gaits)?: .*$\n?", "", text, flags=re.M)
  g = row["gait_6"]
  stamp = (f"# search: {a.note}; score {row['score']:.3f}; at 6 m/min f={g['stride_frequency_hz']:.2f} Hz,"
           f" duty {g['duty_factor_left']:.2f}/{g['duty_factor_right']:.2f}\n")
  if "gaits" in row:
    stamp += "# search gaits: " + "; ".join(f"{k}: f={v['stride_frequency_hz']:.2f} Hz" for k, v in row["gaits"].items()
                              if k.startswith("tied")) + "\n"
  text = re.sub(r"\n\n+\[cpg\]", "\n\n" + stamp.replace("\\", "\\\\") + "\n[cpg]", text, count=1)
  Path(a.out or a.controller_toml).write_text(text)


if __name__ == "__main__":
  main()
