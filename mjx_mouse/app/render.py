"""``mjx-mouse render``: an MP4 / GIF of the mouse on the (split) belt, offscreen, of a protocol
given by options or of one cell of a sweep result."""

from __future__ import annotations

import time
from pathlib import Path

from mjx_mouse import render as RD
from mjx_mouse import sweep as S
from mjx_mouse.app import ResultError, options_named
from mjx_mouse.config import bounds as B
from mjx_mouse.config.errors import UsageError
from mjx_mouse.config.output import check_stem
from mjx_mouse.config.spec import FAST_SIDES
from mjx_mouse.jaxsetup import enable_compilation_cache


# the run specification's keys that come from options, named as the options in a refusal
OPTIONS = {"protocol.base_speed_m_per_min": "--belt-speed", "protocol.ratio": "--ratio",
           "learning.alpha": "--alpha"}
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


def main(args) -> int:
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
    speed = 6.0 if args.belt_speed is None else args.belt_speed
    for opt in ("ratio", "t_split", "t_post", "fast_side"):
      if kind == "tied" and getattr(args, opt) is not None:
        raise UsageError(f"--{opt.replace('_', '-')} = {getattr(args, opt)!r}: only with "
                         "--protocol split")
    ratio = 1.5 if args.ratio is None else args.ratio
    t_split = B.check("time_s", 2.0 if args.t_split is None else args.t_split, "--t-split")
    start, end = _render_window(args, t_split if kind == "split" else None, None)
    if kind == "split":
      t_post = end + 1.0 if args.t_post is None else B.check("time_s", args.t_post, "--t-post")
      if t_post <= t_split:
        raise UsageError(f"--t-post = {t_post!r}: must be above --t-split = {t_split!r}")
    else:  # tied belts: no split onset, no return (the protocol ignores both)
      t_split, t_post = 0.0, 0.0
    on = (args.cerebellum or "on") == "on"
    side = FAST_SIDES.index(args.fast_side or "right")
    with options_named(OPTIONS):  # validated once, by the specification
      spec = RD.protocol_spec(kind, speed, ratio, t_split, t_post, on, args.alpha, side,
                              duration=max(end, t_post))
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
