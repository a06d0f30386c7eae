"""The gait over the belt-speed range: runs, speed table, docs/gait_range.md.

Runs the default model and controller (``models/controller.toml``; ``--controller`` another) at the
tied belt speeds ``--speeds`` (default: its stated range, 3-15 m/min) and
the split belts ``--splits`` (SLOW:FAST m/min, fast belt right, split from ``--t-split`` s) in
one vmapped batch, exactly as ``mjx-mouse run`` does one trial (same SimConfig from the
controller's [sim] table, 1 ms traces), writes each run's ``trace.npz`` (the ``mjx-mouse run``
format, so ``shared/checks/contact_flicker.py`` reads it) and ``summary.json`` under ``--out``,
then the table of stride frequency, stride length, duty factor, swing clearance, flickers and
resets against speed (``table.md``, ``table.json``). ``--from-runs DIR`` skips the simulation
and rebuilds the table from the traces already in DIR.

  python -m studies.gait_range --out runs/gait_range --doc docs/gait_range.md
  python -m studies.gait_range --from-runs runs/gait_range --doc docs/gait_range.md
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from mjx_mouse.paths import REPO as ROOT

M_PER_MIN = 1.0 / 60.0


def label(cond) -> str:
  return f"tied_{cond[0]:g}" if cond[1] is None else f"split_{cond[0]:g}_{cond[1]:g}"


def simulate(conds, duration, t_split, out: Path, controller=None) -> dict:
  """Runs every condition in one batch; writes RUN/trace.npz per condition; returns meta."""
  import jax
  from mjx_mouse.jaxsetup import enable_compilation_cache
  enable_compilation_cache()
  from mjx_mouse.core import model, params as P, protocol, rollout as R

  hl = model.load()
  base, sim = P.default_params(controller_file=controller)
  ps = []
  for slow, fast in conds:
    pr = (protocol.tied(slow * M_PER_MIN) if fast is None else
          protocol.split_belt(slow * M_PER_MIN, fast / slow, t_split, 1e3))
    ps.append(base._replace(protocol=pr))
  cfg = R.SimConfig.from_table(sim, duration=duration,
                               record_every=max(1, int(round(1e-3 / hl.timestep))))
  t0 = time.time()
  state, trace = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))(P.stack(ps))
  jax.block_until_ready(state)
  wall = time.time() - t0
  finite = np.asarray(state.finite)
  for i, cond in enumerate(conds):
    d = out / label(cond)
    d.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(d / "trace.npz", **{k: np.asarray(v)[i] for k, v in trace._asdict().items()})
    (d / "finite.json").write_text(json.dumps({"finite": bool(finite[i])}))
  return {"device": str(jax.devices()[0]), "sim_wall_s": round(wall, 1), "batch": len(conds),
          "timestep_s": hl.timestep, "debounce_s": cfg.debounce_s}


def cpu_name() -> str:
  try:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
      if line.startswith("model name"):
        return line.split(":", 1)[1].strip()
  except OSError:
    pass
  return platform.processor() or platform.machine()


def toe_radius() -> float:
  from mjx_mouse.core import model
  hl = model.load()
  return float(hl.mj_model.geom_size[hl.mj_model.geom("toe_l").id, 0])


def analyse(run_dir: Path, settle: float, radius: float) -> dict:
  """Per-leg and per-run numbers of one trace (tied or split)."""
  from mjx_mouse.analysis import gait
  z = np.load(run_dir / "trace.npz")
  t, c, toe = z["time"], z["contact"] > 0.5, z["toe"]
  finite = json.loads((run_dir / "finite.json").read_text())["finite"] if (run_dir / "finite.json").exists() else True
  g = gait.tied_summary(t, c, toe[..., 0], z["belt_speed"], z["n_resets"], t_start=settle,
                        finite=finite)
  dt = float(t[1] - t[0])
  short, stances = gait.flickers(t, c, t_start=0.5)
  clr = gait.swing_clearance(t, c, toe[..., 2], radius, t_start=settle)
  ev = gait.detect_events(c, max(1, int(round(0.01 / dt))))
  m = t >= settle
  legs = []
  for leg in range(2):
    td, lo = ev.touchdown[leg], ev.liftoff[leg]
    keep = t[td] >= settle
    td, lo = td[keep], lo[keep]
    strides = np.diff(t[td])
    stance = np.array([t[lo[i]] - t[td[i]] for i in range(len(td) - 1) if 0 <= lo[i] < td[i + 1]])
    v = float(np.mean(z["belt_speed"][m, leg]))
    nr = z["n_resets"][:, leg]
    legs.append({
        "belt_m_per_min": v / M_PER_MIN,
        "stride_frequency_hz": float(1 / np.mean(strides)) if strides.size else math.nan,
        "stride_length_mm": float(1e3 * v * np.mean(strides)) if strides.size else math.nan,
        "duty_factor": float(np.mean(stance / strides[:stance.size])) if stance.size else math.nan,
        "stance_ms": float(1e3 * np.mean(stance)) if stance.size else math.nan,
        "swing_ms": float(1e3 * np.mean(strides[:stance.size] - stance)) if stance.size else math.nan,
        "stance_length_mm": float(1e3 * v * np.mean(stance)) if stance.size else math.nan,
        "clearance_min_mm": float(1e3 * clr[leg].min()) if clr[leg].size else math.nan,
        "clearance_mean_mm": float(1e3 * clr[leg].mean()) if clr[leg].size else math.nan,
        "flickers": int(short[leg]), "stances": int(stances[leg]),
        # resets fired between the first and the last measured touchdown, per stride
        "resets_per_stride": float((nr[td[-1]] - nr[td[0]]) / strides.size) if strides.size else math.nan,
        "n_strides": int(strides.size)})
  return {"summary": g, "legs": legs}


def fmt(x, nd=2):
  return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def table_md(rows: dict) -> str:
  head = ("| run | belt (m/min) | stride freq. (Hz) | stride length (mm) | duty factor | stance / swing (ms) "
          "| min. mid-swing clearance (mm) | flickers / stances | resets / stride | L-R phase (rad) |\n"
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n")
  lines = []
  for name, r in rows.items():
    legs, g = r["legs"], r["summary"]
    tied = name.startswith("tied")
    show = [legs[0]] if tied else legs
    for i, l in enumerate(show):
      who = name if tied else f"{name} ({'slow' if i == 0 else 'fast'} leg)"
      # tied: both legs' worst clearance, flicker and reset counts
      clr = min(x["clearance_min_mm"] for x in legs) if tied else l["clearance_min_mm"]
      fl = (f"{sum(x['flickers'] for x in legs)} / {sum(x['stances'] for x in legs)}" if tied
            else f"{l['flickers']} / {l['stances']}")
      res = np.mean([x["resets_per_stride"] for x in legs]) if tied else l["resets_per_stride"]
      lines.append(f"| {who} | {l['belt_m_per_min']:g} | {fmt(l['stride_frequency_hz'])} | "
                   f"{fmt(l['stride_length_mm'], 1)} | {fmt(l['duty_factor'])} | "
                   f"{fmt(l['stance_ms'], 0)} / {fmt(l['swing_ms'], 0)} | {fmt(clr)} | {fl} | "
                   f"{fmt(res)} | {fmt(g['relative_phase_rad'])} |")
  return head + "\n".join(lines) + "\n"


def main(argv=None):
  ap = argparse.ArgumentParser(prog="python -m studies.gait_range",
                               description=__doc__.splitlines()[0])
  ap.add_argument("--speeds", default="3,4.5,6,9,12,15",
                  help="tied belt speeds, m/min (default: the default controller's stated range)")
  ap.add_argument("--controller", default=None, help="controller TOML (default models/controller.toml)")
  ap.add_argument("--splits", default="6:9,6:10.2,6:12", help="SLOW:FAST m/min, fast belt right")
  ap.add_argument("--duration", type=float, default=8.0, help="s per trial")
  ap.add_argument("--settle", type=float, default=2.0, help="s before measuring")
  ap.add_argument("--t-split", type=float, default=2.0, help="s, split onset")
  ap.add_argument("--out", default="runs/gait_range", help="run directory")
  ap.add_argument("--from-runs", default=None, help="rebuild the table from the traces in DIR")
  ap.add_argument("--doc", default=None, help="also write the table into this markdown file")
  args = ap.parse_args(argv)

  conds = [(float(v), None) for v in args.speeds.split(",") if v]
  conds += [tuple(float(x) for x in s.split(":")) for s in args.splits.split(",") if s]
  out = Path(args.from_runs or args.out)
  meta_file = out / "meta.json"
  if args.from_runs is None:
    meta = simulate(conds, args.duration, args.t_split, out, args.controller)
    meta["controller"] = args.controller or "models/controller.toml"
    meta.update(duration_s=args.duration, settle_s=args.settle, t_split_s=args.t_split,
                host=platform.node(), cpu=f"{cpu_name()}, {os.cpu_count()} cores",
                commit=subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                      capture_output=True, text=True).stdout.strip(),
                dirty=bool(subprocess.run(["git", "status", "--porcelain", "models", "mjx_mouse"],
                                          cwd=ROOT, capture_output=True, text=True).stdout.strip()),
                date=time.strftime("%Y-%m-%d %H:%M"))
    meta_file.write_text(json.dumps(meta, indent=1))
  meta = json.loads(meta_file.read_text())
  radius = toe_radius()
  rows = {label(c): analyse(out / label(c), args.settle, radius) for c in conds}
  (out / "table.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1, default=float))
  md = table_md(rows)
  (out / "table.md").write_text(md)
  print(md)
  if args.doc:
    stamp = (f"Generated by `python -m studies.gait_range` at commit `{meta['commit']}`"
             f"{' (with uncommitted changes)' if meta.get('dirty') else ''} on {meta['device']} "
             f"({meta['cpu']}), {meta['date']}: {meta['duration_s']:g} s trials, measured from "
             f"{meta['settle_s']:g} s (flickers from 0.5 s), split from {meta['t_split_s']:g} s; "
             f"one vmapped batch of {meta['batch']} runs in {meta['sim_wall_s']} s.")
    doc = Path(args.doc)
    text = doc.read_text() if doc.exists() else "<!-- table -->\n<!-- /table -->\n"
    start, end = "<!-- table -->", "<!-- /table -->"
    if start not in text:
      text += f"\n{start}\n{end}\n"
    a, b = text.index(start) + len(start), text.index(end)
    text = text[:a] + "\n" + stamp + "\n\n" + md + text[b:]
    doc.write_text(text)
    print(f"wrote {doc}")


if __name__ == "__main__":
  main()
