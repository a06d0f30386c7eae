"""Command line: ``mjx-mouse run``.

Every input is validated before anything is compiled; errors name the option, the value and
what is allowed, and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from mjx_mouse.config.errors import UsageError  # noqa: F401 (cli.UsageError)
from mjx_mouse.paths import SWEEPS_DIR


def enable_compilation_cache() -> None:
  """JAX persistent compilation cache (``MJX_MOUSE_CACHE`` or ~/.cache/mjx_mouse/jax)."""
  import jax
  path = os.environ.get("MJX_MOUSE_CACHE", str(Path.home() / ".cache" / "mjx_mouse" / "jax"))
  jax.config.update("jax_compilation_cache_dir", path)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)




def _positive(name: str, value: float, allow_zero: bool = False) -> float:
  ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
  if not ok:
    allowed = "a finite number >= 0" if allow_zero else "a finite number > 0"
    raise UsageError(f"{name} = {value!r}: must be {allowed}")
  return value


def _existing(name: str, value: str | None) -> str | None:
  if value is not None and not Path(value).is_file():
    raise UsageError(f"{name} = {value!r}: no such file")
  return value


def cmd_run(args) -> int:
  duration = _positive("--duration", args.duration)
  speed = _positive("--belt-speed", args.belt_speed, allow_zero=True)
  settle = _positive("--settle", args.settle, allow_zero=True)
  if settle >= duration:
    raise UsageError(f"--settle = {settle!r}: must be below --duration = {duration!r}")
  if args.timestep is not None:
    _positive("--timestep", args.timestep)
  _existing("--controller", args.controller)
  _existing("--muscles", args.muscles)

  enable_compilation_cache()
  import functools

  import jax
  import numpy as np

  from mjx_mouse.config import spec as SP
  from mjx_mouse.core import muscles, rollout as R
  from mjx_mouse.analysis import gait, plots

  spec = SP.RunSpec(protocol=SP.ProtocolSpec.tied(speed, duration),
                    model=SP.ModelSpec(timestep_s=args.timestep),
                    controller=SP.ControllerSpec(file=args.controller, muscles=args.muscles,
                                                 reset_enabled=not args.no_reset),
                    sim=SP.SimSpec(record_every_s=1e-3))  # 1 ms traces
  hl, cfg, params, _ = SP.resolve(spec)
  t0 = time.time()
  state, trace = jax.jit(functools.partial(R.rollout, hl, cfg))(params)
  jax.block_until_ready(state)
  wall = time.time() - t0
  summary = gait.summary_from_trace(trace, bool(state.finite), t_start=settle)
  summary.update({"belt_speed_m_per_min": speed, "duration_s": duration,
                  "timestep_s": hl.timestep, "wall_time_s": round(wall, 2)})
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  np.savez_compressed(out / "trace.npz", **{k: np.asarray(v) for k, v in trace._asdict().items()})
  _, names = muscles.load_params(spec.files()[2])
  png = plots.plot_trial(trace, names, out / "trial")
  # the file also holds the run specification, to re-simulate this trial exactly
  (out / "summary.json").write_text(json.dumps({**summary, "run_spec": spec.to_dict()}, indent=1))
  if args.json:
    print(json.dumps(summary))
  else:
    f = summary
    print(f"tied belts {speed:g} m/min, {duration:g} s (measured after {settle:g} s), "
          f"{'finite' if f['finite'] else 'NON-FINITE'}")
    print(f"  stride frequency  {f['stride_frequency_hz']:.2f} Hz over {f['n_strides']} strides")
    print(f"  duty factor       left {f['duty_factor_left']:.2f}, right {f['duty_factor_right']:.2f}")
    print(f"  left-right phase  {f['relative_phase_rad']:.2f} rad (pi = alternation)")
    print(f"  step length       {1000 * f['step_length_m']:.1f} mm")
    print(f"  stance toe/belt   left {f['stance_toe_speed_ratio_left']:.2f}, "
          f"right {f['stance_toe_speed_ratio_right']:.2f}")
    print(f"  phase resets      {f.get('resets_per_stride', float('nan')):.2f} per stride")
    print(f"wrote {out / 'trace.npz'}, {png}, {out / 'summary.json'} ({wall:.1f} s)")
  return 0


def cmd_experiment(args) -> int:
  from mjx_mouse import experiment as X
  cfg = X.load_config(args.config)  # ConfigError is a UsageError
  enable_compilation_cache()
  from mjx_mouse.analysis import plots
  log = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
  out = Path(args.out)
  result = X.run_experiment(cfg, out, progress=log)  # the sweep's files in out/sweep
  paths = X.write_results(result, out)
  figs = [plots.plot_learning(result, out), plots.plot_gait_parameters(result, out, 1.5),
          plots.plot_double_support(result, out)]
  if args.json:
    print(json.dumps(result["summary"]))
  else:
    print(X.format_summary(result["summary"]))
    print(f"wrote {paths['summary']}, {paths['strides']}, " + ", ".join(str(f) for f in figs))
  return 0


# Rough throughput used by --dry-run (closed-loop env-steps/s, batched), measured on the 2-core
# CPU machine: sweeps/ratio_x_learning_rate_short.toml, 512 cells x 36000 steps in 7 min 57 s
# (chunks of ~100 cells); no GPU calibration yet.
CPU_STEPS_PER_S = 3.8e4


def cmd_sweep(args) -> int:
  process = None
  if args.process is not None:
    i, _, n = args.process.partition("/")
    if not (i.isdigit() and n.isdigit() and 0 <= int(i) < int(n)):
      raise UsageError(f"--process = {args.process!r}: must be INDEX/COUNT with 0 <= INDEX < COUNT")
    process = (int(i), int(n))
  if args.distributed:  # before anything touches JAX: loading a config already creates arrays
    import jax
    jax.distributed.initialize()  # cluster auto-detection (SLURM, Open MPI, ...) or JAX_* env
  from mjx_mouse import sweep as S
  cfg = S.load_config(args.config)  # ConfigError is a UsageError
  enable_compilation_cache()
  pl = S.plan(cfg)
  import jax
  print(f"{cfg['raw']['sweep']['name']}: {pl['n_cells']} cells ("
        + " x ".join(f"{len(v)} {k}" for k, v in cfg["axes"].items()) + f"), chunks of "
        f"{pl['chunk']} on {pl['devices']} device(s): {pl['n_chunks']} chunks; about "
        f"{pl['bytes_per_cell'] / 2**20:.2f} MiB per cell, {pl['chunk'] * pl['bytes_per_cell'] / 2**30:.2f} "
        f"GiB per chunk; {pl['steps']} steps per cell", file=sys.stderr if args.json else sys.stdout)
  if args.dry_run:
    if jax.default_backend() == "cpu":
      eta = pl["n_cells"] * pl["steps"] / CPU_STEPS_PER_S
      print(f"estimated time on this CPU: {eta / 60:.1f} min (+ ~30 s compile), from "
            f"{CPU_STEPS_PER_S:.3g} steps/s")
    else:
      print("estimated time: no calibration for this backend yet")
    return 0
  path = S.run(cfg, resume=args.resume, progress=not args.no_progress, process=process, pl=pl)
  print(f"wrote {path}" if path.name == "dataset.nc" else
        f"this process's chunks are in {path / 'chunks'}; the dataset is assembled by the "
        "process that finishes last (or by a later --resume)")
  return 0


def cmd_tune(args) -> int:
  from mjx_mouse import tune as TU
  cfg = TU.load_config(args.config)  # ConfigError is a UsageError
  if args.steps is not None and args.steps < 1:
    raise UsageError(f"--steps = {args.steps!r}: must be an integer >= 1")
  enable_compilation_cache()
  summary = TU.run(cfg, out_dir=args.out, steps=args.steps, validate=not args.no_check)
  return 0 if math.isfinite(summary["best"]["loss"]) else 1


def cmd_summarize(args) -> int:
  from mjx_mouse import sweep as S
  p = Path(args.results)
  if not (p.is_file() or (p / "dataset.nc").is_file()):
    raise UsageError(f"RESULTS = {args.results!r}: no dataset.nc there")
  print(S.summary_table(S.load(p)))
  return 0


def cmd_bench(args) -> int:
  batches = args.batches
  for b in batches + [args.cpu_batch]:
    if b < 1:
      raise UsageError(f"batch size {b!r}: must be an integer >= 1")
  _positive("--duration", args.duration)
  if args.repeats < 1:
    raise UsageError(f"--repeats = {args.repeats!r}: must be an integer >= 1")
  kinds = args.kinds
  from mjx_mouse import bench as B
  try:
    variants = [B.Variant()] + [B.Variant.parse(v) for v in args.variant]
  except ValueError as e:
    raise UsageError(f"--variant: {e}") from None
  enable_compilation_cache()
  env = B.environment()
  env.update({"duration_s": args.duration, "repeats": args.repeats})
  print(f"{env['device']} ({env['backend']}, {env['n_devices']} device(s)), jax {env['jax']}, "
        f"mujoco {env['mujoco']}, {env['host_cpus']} host CPUs; {args.duration:g} s simulated "
        f"per world at dt = {env['timestep_s'] * 1e3:g} ms", flush=True)
  rows = []

  def add(r):
    rows.append(r)
    print(B.format_table([r]).splitlines()[1], flush=True)
    B.write(rows, env, Path(args.out))  # keep what is done if the run is cut short

  print(B.format_table([]), flush=True)
  if "mujoco_c" in kinds:
    add(B.mujoco_c(args.cpu_batch, args.duration, repeats=args.repeats))
  for v in variants:
    for b in (batches if v.name == "default" else [args.variant_batch]):
      if "bare" in kinds:
        add(B.bare_mjx(b, args.duration, v, args.repeats))
      if "replay" in kinds:
        add(B.replay_mjx(b, args.duration, v, args.repeats))
      if "closed" in kinds:
        add(B.closed_loop(b, args.duration, v, args.repeats))
  if args.memory_check and "closed" in kinds:
    for d in (args.duration, 4 * args.duration):
      r = B.closed_loop(args.variant_batch, d, B.Variant(name=f"mem {d:g}s"), 1)
      add(r)
  print("\n" + B.format_table(rows))
  B.write(rows, env, Path(args.out))
  png = B.plot(rows, env, Path(args.out) / "throughput")
  print(f"wrote {Path(args.out) / 'bench.csv'}, {Path(args.out) / 'bench.json'}, {png}")
  return 0


RENDER_PROTOCOL_OPTIONS = ("protocol", "belt_speed", "ratio", "t_split", "t_post", "cerebellum",
                           "alpha", "fast_side")


def _render_window(args, t_split: float | None, duration: float | None) -> tuple[float, float]:
  """--start / --end (s): defaults 0.5 s before the split onset to 2.5 s after (tied: 1 to 3 s)."""
  t0 = 1.0 if t_split is None else max(0.0, t_split - 0.5)
  start = _positive("--start", args.start if args.start is not None else t0, allow_zero=True)
  end = args.end if args.end is not None else start + (2.0 if t_split is None else 3.0)
  if duration is not None and args.end is None:
    end = min(end, duration)
  _positive("--end", end)
  if end <= start:
    raise UsageError(f"--end = {end!r}: must be above --start = {start!r}")
  if duration is not None and end > duration:
    raise UsageError(f"--end = {end!r}: must be at most the sweep's duration_s = {duration!r}")
  return start, end


def cmd_render(args) -> int:
  fps = _positive("--fps", args.fps)
  if fps > 120:
    raise UsageError(f"--fps = {fps!r}: must be at most 120")
  playback = _positive("--playback", args.playback)
  if playback > 10:
    raise UsageError(f"--playback = {playback!r}: must be at most 10 (simulated s per video s)")
  for name, v in (("--width", args.width), ("--height", args.height)):
    if not (32 <= v <= 3840 and v % 2 == 0):
      raise UsageError(f"{name} = {v!r}: must be an even number of pixels in [32, 3840]")
  formats = tuple(f.strip().lower() for f in args.format.split(",") if f.strip())
  if not formats or any(f not in ("mp4", "gif") for f in formats):
    raise UsageError(f"--format = {args.format!r}: a comma-separated choice of mp4, gif")
  from mjx_mouse import render as RD
  if args.sweep is not None:
    given = [o for o in RENDER_PROTOCOL_OPTIONS if getattr(args, o) is not None]
    if given:
      opt = "--" + given[0].replace("_", "-")
      raise UsageError(f"{opt} = {getattr(args, given[0])!r}: not allowed with --sweep (the "
                       "sweep cell defines the protocol)")
    p = Path(args.sweep)
    if not (p.is_file() or (p / "dataset.nc").is_file()):
      raise UsageError(f"--sweep = {args.sweep!r}: no dataset.nc there")
    if args.cell is None:
      raise UsageError("--cell: required with --sweep, e.g. --cell 'ratio=1.5,alpha=0.3,seed=0'")
    try:
      cell = RD.sweep_cell(p, args.cell)
    except UsageError as e:  # the stored config no longer validates
      raise UsageError(f"--sweep = {args.sweep!r}: its config is not valid here ({e})") from None
    except ValueError as e:
      raise UsageError(f"--cell = {args.cell!r}: {e}") from None
    spec = cell["spec"]
    start, end = _render_window(args, spec.protocol.t_split_s, cell["duration"])
    what = ", ".join(f"{k} = {v:.4g}" for k, v in cell["values"].items())
    what = f"sweep cell {what} (status in the sweep: {cell['status']})"
  else:
    if args.cell is not None:
      raise UsageError(f"--cell = {args.cell!r}: only with --sweep RESULTS")
    kind = args.protocol or "split"
    speed = _positive("--belt-speed", 6.0 if args.belt_speed is None else args.belt_speed)
    ratio = 1.5 if args.ratio is None else args.ratio
    if not (math.isfinite(ratio) and 1.0 <= ratio <= 10.0):
      raise UsageError(f"--ratio = {ratio!r}: must be a number in [1, 10] (fast / slow speed)")
    for opt in ("ratio", "t_split", "t_post", "fast_side"):
      if kind == "tied" and getattr(args, opt) is not None:
        raise UsageError(f"--{opt.replace('_', '-')} = {getattr(args, opt)!r}: only with "
                         "--protocol split")
    t_split = _positive("--t-split", 2.0 if args.t_split is None else args.t_split,
                        allow_zero=True)
    start, end = _render_window(args, t_split if kind == "split" else None, None)
    t_post = end + 1.0 if args.t_post is None else _positive("--t-post", args.t_post)
    if t_post <= t_split:
      raise UsageError(f"--t-post = {t_post!r}: must be above --t-split = {t_split!r}")
    on = (args.cerebellum or "on") == "on"
    alpha = args.alpha  # None: the controller file's
    if alpha is not None and not (math.isfinite(alpha) and 0.0 <= alpha <= 100.0):
      raise UsageError(f"--alpha = {alpha!r}: must be in [0, 100] rad/s")
    side = 0 if (args.fast_side or "right") == "left" else 1
    try:
      spec = RD.protocol_spec(kind, speed, ratio, t_split, t_post, on, alpha, side,
                              duration=max(end, t_post))
    except UsageError as e:  # a ConfigError of the run specification
      raise UsageError(f"render: {e}") from None
    what = (f"tied belts at {speed:g} m/min" if kind == "tied" else
            f"split belts {speed:g} m/min x {ratio:g} from {t_split:g} s to {t_post:g} s, "
            f"{args.fast_side or 'right'} fast") + f", cerebellum {'on' if on else 'off'}"
  n_frames = int(round((end - start) * fps / playback))
  if n_frames > RD.MAX_FRAMES:
    raise UsageError(f"--start/--end/--fps/--playback: {n_frames} frames; at most "
                     f"{RD.MAX_FRAMES} (shorten the window or raise --playback)")
  try:
    backend = RD.configure_gl()
  except ValueError as e:
    raise UsageError(str(e)) from None
  enable_compilation_cache()
  print(f"{what}: simulating 0-{end:g} s, rendering {start:g}-{end:g} s ({n_frames} frames at "
        f"{fps:g} fps, {playback:g} simulated s per video s, {args.width}x{args.height}, "
        f"MUJOCO_GL={backend})", flush=True)
  t0 = time.time()
  res = RD.render_video(spec, args.out, start, end, fps=fps, playback=playback,
                        width=args.width, height=args.height, overlay=not args.no_overlay,
                        formats=formats)
  if not res["replay"].finite:
    print("warning: the simulation diverged; frames after that are frozen", file=sys.stderr)
  print(f"wrote {', '.join(str(x) for x in res['paths'])} ({res['n_frames']} frames, "
        f"{time.time() - t0:.1f} s)")
  return 0


def build_parser() -> argparse.ArgumentParser:
  ap = argparse.ArgumentParser(prog="mjx-mouse", description="Batched neuromechanical mouse "
                               "hindlimb simulations on a split-belt treadmill (MuJoCo MJX).")
  sub = ap.add_subparsers(dest="command", required=True)
  r = sub.add_parser("run", help="one tied-belt trial: gait summary, traces and a plot")
  r.add_argument("--duration", type=float, default=10.0, help="trial length in s (default 10)")
  r.add_argument("--belt-speed", type=float, default=6.0, help="belt speed in m/min (default 6)")
  r.add_argument("--settle", type=float, default=2.0, help="s ignored before measuring (default 2)")
  r.add_argument("--timestep", type=float, default=None, help="physics timestep in s")
  r.add_argument("--controller", default=None, help="controller parameter file (TOML)")
  r.add_argument("--muscles", default=None, help="muscle parameter file (TOML)")
  r.add_argument("--no-reset", action="store_true", help="disable the hip-reflex phase reset")
  r.add_argument("--out", default="runs/run", help="output directory (default runs/run)")
  r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
  r.set_defaults(func=cmd_run)
  e = sub.add_parser("experiment", help="the paper's split-belt runs as one batch: per-stride "
                     "results, summary.csv and figures")
  e.add_argument("--config", default=str(SWEEPS_DIR / "paper.toml"), help="experiment TOML (default sweeps/paper.toml)")
  e.add_argument("--out", default="runs/experiment", help="output directory")
  e.add_argument("--json", action="store_true", help="print the summary rows as JSON")
  e.set_defaults(func=cmd_experiment)
  w = sub.add_parser("sweep", help="a batched parameter sweep from a TOML config")
  w.add_argument("config")
  w.add_argument("--resume", action="store_true", help="continue: compute only missing chunks")
  w.add_argument("--dry-run", action="store_true", help="print cells, chunks, memory and time")
  w.add_argument("--no-progress", action="store_true", help="no progress bar")
  w.add_argument("--distributed", action="store_true", help="call jax.distributed.initialize() "
                 "and take this process's share of the chunks (multi-host)")
  w.add_argument("--process", metavar="INDEX/COUNT", default=None, help="take the share of "
                 "process INDEX of COUNT independent processes (e.g. a job array), no JAX "
                 "communication")
  w.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
  w.set_defaults(func=cmd_sweep)
  u = sub.add_parser("tune", help="gradient-based tuning of controller parameters (optax) from "
                     "a TOML config: tuned controller file and loss curves")
  u.add_argument("config")
  u.add_argument("--out", default=None, help="output directory (default: tune.output)")
  u.add_argument("--steps", type=int, default=None, help="optimiser steps (default: tune.steps)")
  u.add_argument("--no-check", action="store_true",
                 help="skip the final check of start and best in the ordinary rollout")
  u.set_defaults(func=cmd_tune)
  m = sub.add_parser("summarize", help="print the per-cell summary table of a sweep result")
  m.add_argument("results", help="sweep output directory or its dataset.nc")
  m.set_defaults(func=cmd_summarize)
  b = sub.add_parser("bench", help="throughput: closed loop vs bare MJX vs MuJoCo C")
  b.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16],
                 help="batch sizes for the default variant (default 1 4 16)")
  b.add_argument("--duration", type=float, default=0.25, help="simulated s per world (0.25)")
  b.add_argument("--kinds", nargs="+", default=["closed", "replay", "bare", "mujoco_c"],
                 choices=["closed", "replay", "bare", "mujoco_c"])
  b.add_argument("--cpu-batch", type=int, default=64, help="worlds for the MuJoCo C baseline")
  b.add_argument("--variant", action="append", default=[], metavar="NAME:K=V,...",
                 help="extra settings to time at --variant-batch, e.g. "
                 "it2:iterations=2,ls_iterations=4 (keys: iterations, ls_iterations, "
                 "muscle_substeps, timestep, unroll)")
  b.add_argument("--variant-batch", type=int, default=16)
  b.add_argument("--memory-check", action="store_true",
                 help="also compile at 1x and 4x --duration and report memory per simulation")
  b.add_argument("--repeats", type=int, default=1, help="timed runs after warm-up; best kept")
  b.add_argument("--out", default="runs/bench", help="output directory for CSV/JSON/plot")
  b.set_defaults(func=cmd_bench)
  v = sub.add_parser("render", help="MP4 / GIF of the mouse on the (split) belt, offscreen "
                     "(MUJOCO_GL=egl on a GPU, osmesa on the CPU)")
  v.add_argument("--protocol", choices=["tied", "split"], default=None, help="default split")
  v.add_argument("--belt-speed", type=float, default=None, help="(slow) belt speed, m/min (6)")
  v.add_argument("--ratio", type=float, default=None, help="fast / slow belt speed (1.5)")
  v.add_argument("--t-split", type=float, default=None, help="split onset, s (2)")
  v.add_argument("--t-post", type=float, default=None, help="back to tied belts, s (after --end)")
  v.add_argument("--cerebellum", choices=["on", "off"], default=None, help="learning (on)")
  v.add_argument("--alpha", type=float, default=None, help="learning rate alpha*, rad/s (default: models/controller.toml's)")
  v.add_argument("--fast-side", choices=["left", "right"], default=None, help="fast belt (right)")
  v.add_argument("--sweep", default=None, metavar="RESULTS",
                 help="re-simulate one cell of this sweep result (directory or dataset.nc)")
  v.add_argument("--cell", default=None, metavar="NAME=V,...",
                 help="the cell, e.g. 'ratio=1.5,alpha=0.2895,seed=0' (axis names or their last part)")
  v.add_argument("--start", type=float, default=None,
                 help="first rendered time, s (0.5 s before the split; tied: 1)")
  v.add_argument("--end", type=float, default=None,
                 help="last rendered time, s (start + 3; tied: start + 2)")
  v.add_argument("--fps", type=float, default=30.0, help="video frames per s (30)")
  v.add_argument("--playback", type=float, default=0.25,
                 help="simulated s per video s (0.25 = 4x slow motion)")
  v.add_argument("--width", type=int, default=640, help="pixels (640)")
  v.add_argument("--height", type=int, default=480, help="pixels (480)")
  v.add_argument("--no-overlay", action="store_true", help="no time / speed / e_t text")
  v.add_argument("--format", default="mp4,gif", help="mp4, gif or both (default mp4,gif)")
  v.add_argument("--out", default="runs/render/gait", help="output path without suffix")
  v.set_defaults(func=cmd_render)
  return ap


def main(argv=None) -> int:
  args = build_parser().parse_args(argv)
  try:
    return args.func(args)
  except UsageError as e:
    print(f"mjx-mouse {args.command}: error: {e}", file=sys.stderr)
    return 2


if __name__ == "__main__":
  sys.exit(main())
