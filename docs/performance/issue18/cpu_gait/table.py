"""Prints the CPU gait table of docs/performance.md ("MuJoCo 4.1 and the Warp backend") from
the summary.json files next to this script (``mjx-mouse run --json --duration 5``, see
machine.txt): python docs/performance/issue18/cpu_gait/table.py"""
import json
from pathlib import Path

HERE = Path(__file__).parent
print("| belt | MuJoCo | stride Hz | duty L | duty R | phase rad | step length mm | toe/belt L "
      "| strides | resets / stride |")
print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
for v in (6, 12):
  for tag, name in (("317", "3.17.0"), ("41", "4.1.0")):
    s = json.loads((HERE / f"{tag}_{v}" / "summary.json").read_text())
    print(f"| {v} m/min | {name} | {s['stride_frequency_hz']:.4f} | {s['duty_factor_left']:.4f} | "
          f"{s['duty_factor_right']:.4f} | {s['relative_phase_rad']:.4f} | "
          f"{1e3 * s['step_length_m']:.2f} | {s['stance_toe_speed_ratio_left']:.4f} | "
          f"{s['n_strides']} | {s['resets_per_stride']:.3f} |")
