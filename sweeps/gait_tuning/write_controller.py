"""Writes the best candidate of a search JSON into a controller.toml (keeps its other tables).

  python sweeps/gait_tuning/write_controller.py runs/cpu_r2.json models/controller.toml \
      --note "search round 2 (seed 2), CPU"
"""

import argparse
import json
import re
from pathlib import Path

from mjx_mouse.core.muscles import load_params
from mjx_mouse.core.model import MODELS_DIR


def fmt(xs, nd=4):
  return "[" + ", ".join(f"{x:.{nd}f}" for x in xs) + "]"


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("search_json")
  ap.add_argument("controller_toml")
  ap.add_argument("--note", default="")
  a = ap.parse_args()
  row = json.loads(Path(a.search_json).read_text())["rows"][0]
  c = row["candidate"]
  _, names = load_params(MODELS_DIR / "muscles.toml")
  text = Path(a.controller_toml).read_text()
  text = re.sub(r"^onset = .*?(#.*)?$", f"onset = {fmt(c['onset'])}  # rad", text, flags=re.M)
  text = re.sub(r"^duration = .*?(#.*)?$", f"duration = {fmt(c['duration'])}  # rad", text, flags=re.M)
  text = re.sub(r"^hip_threshold = .*?(#.*)?$",
                f"hip_threshold = {c['hip_threshold']:.4f}  # rad; reset when the hip extends below this angle",
                text, flags=re.M)
  for n, w in zip(names, c["weights"]):
    text = re.sub(rf"^{n}\s*= \[.*\]$", f"{n:<3} = {fmt(w)}", text, flags=re.M)
  text = re.sub(r"^# search: .*$\n?", "", text, flags=re.M)
  g = row["gait_6"]
  stamp = (f"# search: {a.note}; score {row['score']:.3f}; at 6 m/min f={g['stride_frequency_hz']:.2f} Hz,"
           f" duty {g['duty_factor_left']:.2f}/{g['duty_factor_right']:.2f}\n")
  text = text.replace("\n[cpg]", "\n" + stamp + "\n[cpg]", 1) if "# search:" not in text else text
  Path(a.controller_toml).write_text(text)


if __name__ == "__main__":
  main()
