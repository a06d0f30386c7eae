"""Command line: ``mjx-mouse run | experiment | sweep | tune | summarize | bench | render``.

Every input is checked before anything is compiled: numbers against the one table of bounds
(:mod:`mjx_mouse.config.bounds`), files, and that the output location can be written. Bad input
is one line on stderr naming the option or key, the value and what is allowed, exit status 2
(:data:`EXIT_USAGE`). A result that failed (the simulation diverged, no gait, or too short to
measure) is one line too, after the results are written, exit status 3 (:data:`EXIT_FAILED`).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import jax
import numpy as np

from mjx_mouse import bench as BN
from mjx_mouse import experiment as X
from mjx_mouse import launch as L
from mjx_mouse import render as RD
from mjx_mouse import sweep as S
from mjx_mouse import tuning
from mjx_mouse.analysis import cells as AC, claims as C, gait, plots, stats
from mjx_mouse.config import bounds as B
from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import ConfigError, UsageError, check_file  # noqa: F401 (cli.UsageError)
from mjx_mouse.config.output import check_dir, check_stem
from mjx_mouse.config.spec import FAST_SIDES
from mjx_mouse.core import muscles, rollout as R
from mjx_mouse.jaxsetup import enable_compilation_cache  # noqa: F401 (cli.enable_compilation_cache)
from mjx_mouse.paths import MODELS_DIR, CONFIGS_DIR

EXIT_USAGE = 2   # bad input, refused before any work
EXIT_FAILED = 3  # the result failed: non-finite (diverged), no gait, or too short to measure
# what to do about a failed `mjx-mouse run` (otherwise: read its outputs)
RUN_ADVICE = {"too_short": "lengthen --duration or shorten --settle (at ~3 Hz a gait needs "
              "about 1 s of measured time)"}


class ResultError(Exception):
  """A run that went through but failed (diverged, no gait): exit status 3, one line."""


def _backend(name: str, value: str) -> str:
  """An MJX backend name that can run here (warp: warp-lang installed), else a one-line
  UsageError naming the option (the run specification's check, before any compilation)."""
  return SP.check_backend(name, value)


def _existing(name: str, value: str | None) -> str | None:
  if value is not None:
    check_file(name, value)
  return value


def cmd_run(args) -> int:
  duration = B.check("duration_s", args.duration, "--duration")
  speed = B.check("belt_speed_m_per_min", args.belt_speed, "--belt-speed")
  settle = B.check("time_s", args.settle, "--settle")
  if settle >= duration:
    raise UsageError(f"--settle = {settle!r}: must be below --duration = {duration!r}")
  if args.timestep is not None:
    B.check("timestep_s", args.timestep, "--timestep")
  _existing("--controller", args.controller)
  _existing("--muscles", args.muscles)
  _backend("--backend", args.backend)
  spec = SP.RunSpec(protocol=SP.ProtocolSpec.tied(speed, duration),  # checks the files
                    model=SP.ModelSpec(timestep_s=args.timestep, backend=args.backend),
                    controller=SP.ControllerSpec(file=args.controller, muscles=args.muscles,
                                                 reset_enabled=not args.no_reset),
                    sim=SP.SimSpec(record_every_s=1e-3))  # 1 ms traces
  out = check_dir("--out", args.out)

  enable_compilation_cache()

  hl, cfg, params, _ = SP.resolve(spec)
  t0 = time.time()
  state, trace = jax.jit(functools.partial(R.rollout, hl, cfg))(params)
  jax.block_until_ready(state)
  wall = time.time() - t0
  status = AC.run_status(bool(state.finite), jax.tree.map(np.asarray, state.recorder), duration,
                         t_start=settle)
  summary = gait.summary_from_trace(trace, bool(state.finite), t_start=settle)
  summary.update({"status": status, "belt_speed_m_per_min": speed, "duration_s": duration,
                  "timestep_s": hl.timestep, "backend": hl.backend, "wall_time_s": round(wall, 2)})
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
    print(f"tied belts {speed:g} m/min, {duration:g} s (measured after {settle:g} s), {status}")
    print(f"  stride frequency  {f['stride_frequency_hz']:.2f} Hz over {f['n_strides']} strides")
    print(f"  duty factor       left {f['duty_factor_left']:.2f}, right {f['duty_factor_right']:.2f}")
    print(f"  left-right phase  {f['relative_phase_rad']:.2f} rad (pi = alternation)")
    print(f"  step length       {1000 * f['step_length_m']:.1f} mm")
    print(f"  stance toe/belt   left {f['stance_toe_speed_ratio_left']:.2f}, "
          f"right {f['stance_toe_speed_ratio_right']:.2f}")
    print(f"  phase resets      {f.get('resets_per_stride', float('nan')):.2f} per stride")
    print(f"wrote {out / 'trace.npz'}, {png}, {out / 'summary.json'} ({wall:.1f} s)")
  if status in AC.FAILED:
    raise ResultError(f"status = {status!r}: {AC.STATUS_MEANING[status]}; " + RUN_ADVICE.get(
        status, f"the outputs in {out} show what happened"))
  return 0


def cmd_experiment(args) -> int:
  cfg = X.load_config(args.config)  # ConfigError is a UsageError
  if args.seeds is not None:
    cfg["runs"]["seeds"] = B.check("seeds", args.seeds, "--seeds")
  out = check_dir("--out", args.out)
  enable_compilation_cache()
  log = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
  result = X.run_experiment(cfg, out, progress=log)  # the sweep's files in out/sweep
  paths = X.write_results(result, out)
  figs = [plots.plot_learning(result, out), plots.plot_gait_parameters(result, out, 1.5),
          plots.plot_double_support(result, out)]
  if args.json:
    print(json.dumps({"summary": result["summary"], "claims": C.evaluate(result["runs"])},
                     default=float))
  else:
    print(X.format_summary(result["summary"]))
    print()
    print(C.format_table(C.evaluate(result["runs"])))
    print("wrote " + ", ".join(str(p) for p in paths.values()) + ", "
          + ", ".join(str(f) for f in figs))
  bad = [r for r in result["runs"] if r["status"] != "ok"]
  if bad:
    raise ResultError(f"{len(bad)} of {len(result['runs'])} runs failed: " + "; ".join(
        f"ratio {r['ratio']:g} cerebellum {'on' if r['cerebellum'] else 'off'} seed "
        f"{r['seed']}: {r['status']}" for r in bad))
  return 0


# Rough throughput used by --dry-run (closed-loop env-steps/s, batched), measured on the 2-core
# CPU machine: configs/ratio_x_learning_rate_short.toml, 512 cells x 36000 steps in 7 min 57 s
# (chunks of ~100 cells); no GPU calibration yet.
CPU_STEPS_PER_S = 3.8e4
# Cold compilation (empty cache) of a sweep's closed loop, measured on that machine: 382 s for
# the 4-cell, 5 s sweep of tests/conftest.py (SWEEP_CONFIG: init and a 4000-step segment), with
# the machine shared (load average about 12 on its 2 cores). Long protocols and other segment
# lengths compile more; from the persistent compilation cache it takes seconds.
CPU_COMPILE_S = 382


def cmd_sweep(args) -> int:
  process = None
  if args.process is not None:
    i, _, n = args.process.partition("/")
    if not (i.isdigit() and n.isdigit() and 0 <= int(i) < int(n)):
      raise UsageError(f"--process = {args.process!r}: must be INDEX/COUNT with 0 <= INDEX < COUNT")
    process = (int(i), int(n))
  if args.distributed:  # before anything touches JAX: loading a config already creates arrays
    jax.distributed.initialize()  # cluster auto-detection (SLURM, Open MPI, ...) or JAX_* env
  cfg = S.load_config(args.config)  # ConfigError is a UsageError
  out = check_dir("sweep.output", cfg.output, ConfigError)
  enable_compilation_cache()
  pl = S.plan(cfg)
  msg = sys.stderr if args.json else sys.stdout
  print(f"{cfg.name}: {pl['n_cells']} cells ("
        + " x ".join(f"{len(v)} {k}" for k, v in cfg.axes.items()) + f"), chunks of "
        f"{pl['chunk']} on {pl['devices']} device(s): {pl['n_chunks']} chunks; about "
        f"{pl['bytes_per_cell'] / 2**20:.2f} MiB per cell, {pl['chunk'] * pl['bytes_per_cell'] / 2**30:.2f} "
        f"GiB per chunk (budget {pl['budget_bytes'] / 2**30:.2f} GiB: {pl['budget_source']}); "
        f"{pl['steps']} steps per cell", file=msg)
  if args.max_chunks is not None and args.max_chunks < 1:
    raise UsageError(f"--max-chunks = {args.max_chunks!r}: must be an integer >= 1")
  if args.dry_run:
    S.check_output(cfg, pl, resume=True)  # refuses an output holding another config's sweep
    done, n_chunks = S.chunks_done(out, pl)
    print(f"output {out}: writable; " + (f"{done} of {n_chunks} chunks there (--resume "
          "computes the rest)" if done else "no chunks yet"), file=msg)
    if jax.default_backend() == "cpu":
      eta = pl["n_cells"] * pl["steps"] / CPU_STEPS_PER_S
      print(f"estimated time on this CPU: {eta / 60:.1f} min, from {CPU_STEPS_PER_S:.3g} "
            "steps/s (calibrated on a 2-core CPU machine); compile: about "
            f"{CPU_COMPILE_S / 60:.0f} min on a 2-core CPU with a cold compilation cache "
            "(measured on a shared machine), more for long protocols, seconds from the cache",
            file=msg)
    else:
      print("estimated time: no calibration for this backend yet", file=msg)
    return 0
  path = S.run(cfg, resume=args.resume, progress=not args.no_progress, process=process, pl=pl,
               stop_after=args.max_chunks, log=print)
  if path.name != S.STORE_NAME:
    print(f"this process's chunks are in {path / S.STORE_NAME}; chunks of other processes (or a "
          "later --resume) are still missing")
    return 0
  print(f"wrote {path}")
  if args.netcdf:
    print(f"wrote {S.export_netcdf(path)}")
  counts = S.status_counts(path)
  n = sum(counts.values())
  failed = {k: v for k, v in counts.items() if k != "ok" and v}
  if failed:
    what = ", ".join(f"{v} {k}" for k, v in failed.items())
    if counts.get("ok", 0) == 0:
      raise ResultError(f"status: all {n} cells failed ({what}); see {path}")
    print(f"note: {sum(failed.values())} of {n} cells not ok ({what}); their metrics are NaN",
          file=sys.stderr)
  return 0


def cmd_launch(args) -> int:
  params = {}
  for kv in args.param:
    k, eq, v = kv.partition("=")
    if not eq or not k:
      raise UsageError(f"--param = {kv!r}: must be KEY=VALUE (a submitit parameter)")
    try:
      params[k] = json.loads(v)
    except json.JSONDecodeError:
      params[k] = v
  if args.tasks < 1:
    raise UsageError(f"--tasks = {args.tasks!r}: must be an integer >= 1")
  if args.timeout_min is not None:
    params["timeout_min"] = args.timeout_min
  jobs = L.submit(args.config, args.tasks, args.folder, cluster=args.cluster,
                  resume=args.resume, **params)
  print(f"submitted {len(jobs)} task(s): " + ", ".join(j.job_id for j in jobs)
        + f" (logs in {args.folder})")
  if args.wait:
    for j in jobs:
      print(f"task {j.job_id}: {j.result()}")
  return 0


def cmd_tune(args) -> int:
  spec = tuning.TuneSpec.from_toml(args.config)  # ConfigError is a UsageError
  if args.steps is not None:
    B.check("steps", args.steps, "--steps")
  if args.out is not None:
    check_dir("--out", args.out)
  else:
    check_dir("tune.output", spec.output, ConfigError)
  enable_compilation_cache()
  summary = tuning.tune(spec, out_dir=args.out, steps=args.steps, validate=not args.no_check)
  if not math.isfinite(summary["best"]["loss"]):
    raise ResultError(f"best loss = {summary['best']['loss']!r}: every start turned non-finite")
  return 0


def cmd_summarize(args) -> int:
  p = Path(args.results)
  found = S.result_path(p)
  if found is None:
    raise UsageError(f"RESULTS = {args.results!r}: no sweep result ({S.STORE_NAME} or dataset.nc) "
                     "there")
  if found.suffix == ".nc":
    newer = S.stale_chunks(found.parent)
    if newer:
      raise UsageError(f"RESULTS = {args.results!r}: dataset.nc is older than {len(newer)} of "
                       f"its chunks (e.g. {newer[0].name}); export it again with `mjx-mouse "
                       "sweep CONFIG --resume --netcdf`, or summarize the directory")
  try:
    ds = S.load(found, strides=False)
  except (OSError, ValueError, TypeError, KeyError) as e:  # not netCDF / Zarr, or not a sweep's
    raise UsageError(f"RESULTS = {args.results!r}: not a sweep dataset "
                     f"({str(e).strip().splitlines()[0]})") from None
  missing = S.status_counts(ds).get("missing", 0)
  if missing:
    print(f"note: {missing} of {ds['status'].size} cells not computed yet (status missing); "
          f"`mjx-mouse sweep CONFIG --resume` computes them", file=sys.stderr)
  if "status" not in ds:
    raise UsageError(f"RESULTS = {args.results!r}: not a sweep dataset (no status variable)")
  if "seed" in ds.dims and ds.sizes["seed"] > 1:
    print(stats.seed_table(ds))  # statistics over the seeds ("individuals")
  else:
    print(S.summary_table(ds))
  return 0


def cmd_bench(args) -> int:
  for opt, values in (("--batches", args.batches), ("--cpu-batch", [args.cpu_batch]),
                      ("--variant-batch", [args.variant_batch])):
    for b in values:
      B.check("batch", b, opt)
  B.check("duration_s", args.duration, "--duration")
  B.check("repeats", args.repeats, "--repeats")
  kinds = args.kinds
  backends = [_backend("--backend", b) for b in args.backend]
  variants = [BN.Variant()]
  for text in args.variant:
    try:
      v = BN.Variant.parse(text)
    except ValueError as e:
      raise UsageError(f"--variant = {text!r}: {e}") from None
    for field, name in (("iterations", "solver_iterations"), ("ls_iterations", "solver_iterations"),
                        ("muscle_substeps", "muscle_substeps"), ("timestep", "timestep_s"),
                        ("unroll", "scan_unroll")):
      if getattr(v, field) is not None:
        B.check(name, getattr(v, field), f"--variant {v.name}:{field}")
    variants.append(v)
  out = check_dir("--out", args.out)
  enable_compilation_cache()
  env = BN.environment()
  env.update({"duration_s": args.duration, "repeats": args.repeats})
  print(f"{env['device']} ({env['backend']}, {env['n_devices']} device(s)), jax {env['jax']}, "
        f"mujoco {env['mujoco']}, {env['host_cpus']} host CPUs; {args.duration:g} s simulated "
        f"per world at dt = {env['timestep_s'] * 1e3:g} ms", flush=True)
  rows = []

  def add(r):
    rows.append(r)
    print(BN.format_table([r]).splitlines()[1], flush=True)
    BN.write(rows, env, out)  # keep what is done if the run is cut short

  print(BN.format_table([]), flush=True)
  if "mujoco_c" in kinds:
    add(BN.mujoco_c(args.cpu_batch, args.duration, repeats=args.repeats))
  for v in variants:
    for b in (args.batches if v.name == "default" else [args.variant_batch]):
      for be in backends:
        if "bare" in kinds:
          add(BN.bare_mjx(b, args.duration, v, args.repeats, be))
        if "replay" in kinds:
          add(BN.replay_mjx(b, args.duration, v, args.repeats, be))
        if "closed" in kinds:
          add(BN.closed_loop(b, args.duration, v, args.repeats, be))
  if args.memory_check and "closed" in kinds:
    for d in (args.duration, 4 * args.duration):
      r = BN.closed_loop(args.variant_batch, d, BN.Variant(name=f"mem {d:g}s"), 1, backends[0])
      add(r)
  print("\n" + BN.format_table(rows))
  BN.write(rows, env, out)
  png = BN.plot(rows, env, out / "throughput")
  print(f"wrote {out / 'bench.csv'}, {out / 'bench.json'}, {png}")
  return 0


RENDER_PROTOCOL_OPTIONS = ("protocol", "belt_speed", "ratio", "t_split", "t_post", "cerebellum",
                           "alpha", "fast_side")


def _render_window(args, t_split: float | None, duration: float | None) -> tuple[float, float]:
  """--start / --end (s): defaults 0.5 s before the split onset to 2.5 s after (tied: 1 to 3 s)."""
  t0 = 1.0 if t_split is None else max(0.0, t_split - 0.5)
  start = B.check("time_s", args.start if args.start is not None else t0, "--start")
  end = args.end if args.end is not None else start + (2.0 if t_split is None else 3.0)
  if duration is not None and args.end is None:
    end = min(end, duration)
  B.check("time_s", end, "--end")
  if end <= start:
    raise UsageError(f"--end = {end!r}: must be above --start = {start!r}")
  if duration is not None and end > duration:
    raise UsageError(f"--end = {end!r}: must be at most the sweep's duration_s = {duration!r}")
  return start, end


def cmd_render(args) -> int:
  fps = B.check("fps", args.fps, "--fps")
  playback = B.check("playback", args.playback, "--playback")
  B.check("pixels", args.width, "--width")
  B.check("pixels", args.height, "--height")
  formats = tuple(f.strip().lower() for f in args.format.split(",") if f.strip())
  if not formats or any(f not in ("mp4", "gif") for f in formats):
    raise UsageError(f"--format = {args.format!r}: a comma-separated choice of mp4, gif")
  if args.sweep is not None:
    given = [o for o in RENDER_PROTOCOL_OPTIONS if getattr(args, o) is not None]
    if given:
      opt = "--" + given[0].replace("_", "-")
      raise UsageError(f"{opt} = {getattr(args, given[0])!r}: not allowed with --sweep (the "
                       "sweep cell defines the protocol)")
    p = Path(args.sweep)
    if S.result_path(p) is None:
      raise UsageError(f"--sweep = {args.sweep!r}: no sweep result (results.zarr or dataset.nc) there")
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
    speed = B.check("belt_speed_m_per_min", 6.0 if args.belt_speed is None else args.belt_speed,
                    "--belt-speed")
    for opt in ("ratio", "t_split", "t_post", "fast_side"):
      if kind == "tied" and getattr(args, opt) is not None:
        raise UsageError(f"--{opt.replace('_', '-')} = {getattr(args, opt)!r}: only with "
                         "--protocol split")
    ratio = B.check("speed_ratio", 1.5 if args.ratio is None else args.ratio, "--ratio")
    t_split = B.check("time_s", 2.0 if args.t_split is None else args.t_split, "--t-split")
    start, end = _render_window(args, t_split if kind == "split" else None, None)
    if kind == "split":
      t_post = end + 1.0 if args.t_post is None else B.check("time_s", args.t_post, "--t-post")
      if t_post <= t_split:
        raise UsageError(f"--t-post = {t_post!r}: must be above --t-split = {t_split!r}")
    else:  # tied belts: no split onset, no return (the protocol ignores both)
      t_split, t_post = 0.0, 0.0
    on = (args.cerebellum or "on") == "on"
    alpha = args.alpha  # None: the controller file's
    if alpha is not None:
      B.check("alpha_rad_per_s", alpha, "--alpha")
    side = FAST_SIDES.index(args.fast_side or "right")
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
    raise UsageError(f"--start/--end/--fps/--playback = {start:g}/{end:g}/{fps:g}/{playback:g}: "
                     f"{n_frames} frames; at most {RD.MAX_FRAMES} (shorten the window or raise "
                     "--playback)")
  check_stem("--out", args.out, formats)
  try:
    backend = RD.configure_gl(check=True)
  except (ValueError, RuntimeError) as e:
    raise UsageError(str(e)) from None
  enable_compilation_cache()
  print(f"{what}: simulating 0-{end:g} s, rendering {start:g}-{end:g} s ({n_frames} frames at "
        f"{fps:g} fps, {playback:g} simulated s per video s, {args.width}x{args.height}, "
        f"MUJOCO_GL={backend})", flush=True)
  t0 = time.time()
  res = RD.render_video(spec, args.out, start, end, fps=fps, playback=playback,
                        width=args.width, height=args.height, overlay=not args.no_overlay,
                        formats=formats)
  print(f"wrote {', '.join(str(x) for x in res['paths'])} ({res['n_frames']} frames, "
        f"{time.time() - t0:.1f} s)")
  if not res["replay"].finite:
    raise ResultError("the simulation diverged; the frames after that are frozen")
  return 0


class _Parser(argparse.ArgumentParser):
  """argparse with one-line errors (``PROG: error: MESSAGE``, exit 2) instead of usage + error."""

  def error(self, message):
    self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


class _Help(argparse.HelpFormatter):
  """Shows every default as "(default: X)" (a list as its values, space-separated), unless the
  help text says it already ("default:", the options whose default depends on something else),
  the option is a flag (default off) or a positional argument."""

  def _get_help_string(self, action):
    h = action.help or ""
    if ("default:" in h or not action.option_strings or action.nargs == 0
        or action.default in (None, argparse.SUPPRESS)):
      return h
    d = action.default
    shown = " ".join(map(str, d)) if isinstance(d, (list, tuple)) else str(d)
    return f"{h} (default: {shown.replace('%', '%%')})"


def _model_timestep_ms() -> str:
  """The physics timestep of models/hindlimb.xml in ms, read from the XML (no MuJoCo import)."""
  opt = ET.parse(MODELS_DIR / "hindlimb.xml").getroot().find("option")
  dt = opt.get("timestep") if opt is not None else None
  return f"{1e3 * float(dt):g} ms" if dt else "MuJoCo's 2 ms"


def build_parser() -> argparse.ArgumentParser:
  ap = _Parser(prog="mjx-mouse", description="Batched neuromechanical mouse hindlimb "
               "simulations on a split-belt treadmill (MuJoCo MJX). Exit status: 0 done, 2 bad "
               "input (refused before any work), 3 the result failed (diverged, no gait, or too short to measure).")
  sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
  add = lambda name, **kw: sub.add_parser(name, formatter_class=_Help, **kw)
  r = add("run", help="one tied-belt trial: gait summary, traces and a plot")
  r.add_argument("--duration", type=float, default=10.0, help="trial length, s")
  r.add_argument("--belt-speed", type=float, default=6.0, help="belt speed, m/min")
  r.add_argument("--settle", type=float, default=2.0, help="time ignored before measuring, s")
  r.add_argument("--timestep", type=float, default=None, help="physics timestep, s (default: "
                 f"models/hindlimb.xml's, {_model_timestep_ms()})")
  r.add_argument("--controller", default=None, help="controller parameter file, TOML "
                 "(default: models/controller.toml)")
  r.add_argument("--muscles", default=None, help="muscle parameter file, TOML (default: "
                 "models/muscles.toml)")
  r.add_argument("--no-reset", action="store_true", help="disable the hip-reflex phase reset")
  r.add_argument("--backend", default="jax", help="MJX physics backend: jax or warp (needs "
                 "the warp extra, pip install 'mjx-mouse[warp]')")
  r.add_argument("--out", default="runs/run", help="output directory")
  r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
  r.set_defaults(func=cmd_run)
  e = add("experiment", help="the paper's split-belt runs as one batch: per-stride results, "
          "summary.csv and figures")
  e.add_argument("--config", default=str(CONFIGS_DIR / "paper.toml"),
                 help="experiment TOML (default: configs/paper.toml)")
  e.add_argument("--out", default="runs/experiment", help="output directory")
  e.add_argument("--seeds", type=int, default=None, help="individuals (seeds 1..N) per "
                 "condition (default: the config's [runs] seeds, else 8)")
  e.add_argument("--json", action="store_true", help="print the summary rows and the claim "
                 "tests as JSON")
  e.set_defaults(func=cmd_experiment)
  w = add("sweep", help="a batched parameter sweep from a TOML config")
  w.add_argument("config", help="sweep TOML ([sweep], [protocol], [fixed], [axes]; e.g. "
                 "configs/ratio_x_learning_rate_short.toml)")
  w.add_argument("--resume", action="store_true", help="continue: compute only missing (or "
                 "unreadable) chunks")
  w.add_argument("--dry-run", action="store_true", help="check the config and the output, "
                 "print cells, chunks, memory and time; compute nothing")
  w.add_argument("--no-progress", action="store_true", help="no progress bar")
  w.add_argument("--distributed", action="store_true", help="call jax.distributed.initialize() "
                 "and take this process's share of the chunks (multi-host)")
  w.add_argument("--process", metavar="INDEX/COUNT", default=None, help="take the share of "
                 "process INDEX of COUNT independent processes (e.g. a job array), no JAX "
                 "communication (default: all chunks)")
  w.add_argument("--max-chunks", type=int, default=None, metavar="N", help="stop after N of "
                 "this process's missing chunks (a time-limited job; --resume continues; "
                 "default: all)")
  w.add_argument("--netcdf", action="store_true", help="once the sweep is complete, also "
                 "export OUTPUT/dataset.nc (netCDF) from the Zarr store")
  w.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
  w.set_defaults(func=cmd_sweep)
  u = add("tune", help="gradient-based tuning of controller parameters (optax) from a TOML "
          "config: tuned controller file and loss curves")
  u.add_argument("config", help="tuning TOML ([tune], [sim], [free], ...; e.g. "
                 "configs/tune_gait.toml)")
  u.add_argument("--out", default=None, help="output directory (default: the config's "
                 "tune.output)")
  u.add_argument("--steps", type=int, default=None, help="optimiser steps (default: the "
                 "config's tune.steps)")
  u.add_argument("--no-check", action="store_true",
                 help="skip the final check of start and best in the ordinary rollout")
  u.set_defaults(func=cmd_tune)
  la = add("launch", help="a sweep as a job array through submitit (Slurm, or processes on "
           "this machine): task I of N takes the share of --process I/N")
  la.add_argument("config", help="sweep TOML")
  la.add_argument("--tasks", type=int, required=True, help="array tasks (processes), e.g. one "
                  "per GPU (required, no default)")
  la.add_argument("--cluster", choices=["slurm", "local", "debug"], default=None,
                  help="submitit executor (default: Slurm where available, else local)")
  la.add_argument("--folder", default="runs/submitit", help="submitit's logs and job files")
  la.add_argument("--timeout-min", type=int, default=None, help="per task: the Slurm time "
                  "limit, minutes (default: submitit's)")
  la.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                  help="a submitit parameter, e.g. slurm_partition=gpu, gpus_per_node=1, "
                  "cpus_per_task=8, slurm_array_parallelism=16 (repeatable; default: none)")
  la.add_argument("--resume", action="store_true", help="continue an output that has results")
  la.add_argument("--wait", action="store_true", help="wait for every task and print its result")
  la.set_defaults(func=cmd_launch)
  m = add("summarize", help="print the per-cell summary table of a sweep result (with a "
          "seed axis: mean [95 %% CI] n over the seeds)")
  m.add_argument("results", help="sweep output directory, its results.zarr or a dataset.nc")
  m.set_defaults(func=cmd_summarize)
  b = add("bench", help="throughput: closed loop vs bare MJX vs MuJoCo C")
  b.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16],
                 help="batch sizes for the default variant")
  b.add_argument("--duration", type=float, default=0.25, help="simulated s per world")
  b.add_argument("--kinds", nargs="+", default=["closed", "replay", "bare", "mujoco_c"],
                 choices=["closed", "replay", "bare", "mujoco_c"], help="what to time")
  b.add_argument("--cpu-batch", type=int, default=64, help="worlds for the MuJoCo C baseline")
  b.add_argument("--backend", nargs="+", default=["jax"], metavar="BACKEND",
                 help="MJX backends to time, each at every batch: jax, warp, or both (jax "
                 "warp: the two on the same device, one table)")
  b.add_argument("--variant", action="append", default=[], metavar="NAME:K=V,...",
                 help="extra settings to time at --variant-batch, e.g. "
                 "it2:iterations=2,ls_iterations=4 (keys: iterations, ls_iterations, "
                 "muscle_substeps, timestep, unroll; default: none)")
  b.add_argument("--variant-batch", type=int, default=16, help="batch size of the variants")
  b.add_argument("--memory-check", action="store_true",
                 help="also compile at 1x and 4x --duration and report memory per simulation")
  b.add_argument("--repeats", type=int, default=1, help="timed runs after warm-up; best kept")
  b.add_argument("--out", default="runs/bench", help="output directory for CSV/JSON/plot")
  b.set_defaults(func=cmd_bench)
  v = add("render", help="MP4 / GIF of the mouse on the (split) belt, offscreen (MUJOCO_GL: "
          "egl or osmesa, found by itself when unset)")
  v.add_argument("--protocol", choices=["tied", "split"], default=None,
                 help="belt protocol (default: split)")
  v.add_argument("--belt-speed", type=float, default=None,
                 help="(slow) belt speed, m/min (default: 6)")
  v.add_argument("--ratio", type=float, default=None,
                 help="fast / slow belt speed (default: 1.5)")
  v.add_argument("--t-split", type=float, default=None, help="split onset, s (default: 2)")
  v.add_argument("--t-post", type=float, default=None,
                 help="back to tied belts, s (default: 1 s after --end)")
  v.add_argument("--cerebellum", choices=["on", "off"], default=None,
                 help="learning (default: on)")
  v.add_argument("--alpha", type=float, default=None,
                 help="learning rate alpha*, rad/s (default: models/controller.toml's)")
  v.add_argument("--fast-side", choices=["left", "right"], default=None,
                 help="fast belt (default: right)")
  v.add_argument("--sweep", default=None, metavar="RESULTS",
                 help="re-simulate one cell of this sweep result, directory, results.zarr or "
                 "dataset.nc "
                 "(default: the protocol options)")
  v.add_argument("--cell", default=None, metavar="NAME=V,...",
                 help="the cell, e.g. 'ratio=1.5,alpha=0.2895,seed=0' (axis names or their "
                 "last part; default: none, required with --sweep)")
  v.add_argument("--start", type=float, default=None,
                 help="first rendered time, s (default: 0.5 s before the split; tied: 1)")
  v.add_argument("--end", type=float, default=None,
                 help="last rendered time, s (default: start + 3; tied: start + 2)")
  v.add_argument("--fps", type=float, default=30.0, help="video frames per s")
  v.add_argument("--playback", type=float, default=0.25,
                 help="simulated s per video s (0.25 = 4x slow motion)")
  v.add_argument("--width", type=int, default=640, help="pixels, even")
  v.add_argument("--height", type=int, default=480, help="pixels, even")
  v.add_argument("--no-overlay", action="store_true", help="no time / speed / e_t text")
  v.add_argument("--format", default="mp4,gif", help="mp4, gif or both")
  v.add_argument("--out", default="runs/render/gait",
                 help="output path without suffix (STEM.mp4, STEM.gif)")
  v.set_defaults(func=cmd_render)
  return ap


def main(argv=None) -> int:
  parser = build_parser()
  argv = sys.argv[1:] if argv is None else list(argv)
  if not argv:  # no command: the top-level help (what the commands are), as a usage error
    parser.print_help(sys.stderr)
    return EXIT_USAGE
  args, extra = parser.parse_known_args(argv)
  if extra:  # named with the subcommand (argparse would say only "mjx-mouse: error: ...")
    print(f"mjx-mouse {args.command}: error: unrecognized arguments: {' '.join(extra)}",
          file=sys.stderr)
    return EXIT_USAGE
  try:
    return args.func(args)
  except UsageError as e:
    print(f"mjx-mouse {args.command}: error: " + " ".join(str(e).splitlines()), file=sys.stderr)
    return EXIT_USAGE
  except ResultError as e:
    print(f"mjx-mouse {args.command}: failed: " + " ".join(str(e).splitlines()), file=sys.stderr)
    return EXIT_FAILED


if __name__ == "__main__":
  sys.exit(main())
