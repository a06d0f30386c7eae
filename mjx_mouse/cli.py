"""Command line: ``mjx-mouse run | experiment | sweep | launch | tune | summarize | bench | render``.

This module parses the command line and hands it to the command's module in
:mod:`mjx_mouse.app` (``app.run``, ``app.sweep``, ...), which builds the specification, calls the
library and prints. It imports only light modules and then the one command that runs, so that
``mjx-mouse --help`` and a mistyped option answer in well under a second instead of after the
seconds JAX, MuJoCo MJX and the analysis stack take to import.

Every input is checked before anything is compiled: numbers against the one table of bounds
(:mod:`mjx_mouse.config.bounds`), files, and that the output location can be written. Bad input
is one line on stderr naming the option or key, the value and what is allowed, exit status 2
(:data:`EXIT_USAGE`). A result that failed (the simulation diverged, no gait, or too short to
measure) is one line too, after the results are written, exit status 3 (:data:`EXIT_FAILED`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import xml.etree.ElementTree as ET

from mjx_mouse.app import EXIT_FAILED, EXIT_USAGE, ResultError
from mjx_mouse.config.errors import UsageError
from mjx_mouse.paths import CONFIGS_DIR, MODELS_DIR

__all__ = ["COMMANDS", "EXIT_FAILED", "EXIT_USAGE", "ResultError", "UsageError", "build_parser",
           "main"]
# the commands; each is the module mjx_mouse.app.NAME
COMMANDS = ("run", "experiment", "sweep", "tune", "launch", "summarize", "bench", "render")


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
  e = add("experiment", help="the paper's split-belt runs as one batch: per-stride results, "
          "summary.csv and figures")
  e.add_argument("--config", default=str(CONFIGS_DIR / "paper.toml"),
                 help="experiment TOML (default: configs/paper.toml)")
  e.add_argument("--out", default="runs/experiment", help="output directory")
  e.add_argument("--seeds", type=int, default=None, help="individuals (seeds 1..N) per "
                 "condition (default: the config's [individuals] n, else 8)")
  e.add_argument("--json", action="store_true", help="print the summary rows and the claim "
                 "tests as JSON")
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
  u = add("tune", help="gradient-based tuning of controller parameters (optax) from a TOML "
          "config: tuned controller file and loss curves")
  u.add_argument("config", help="tuning TOML ([tune], [protocol], [free], ...; e.g. "
                 "configs/tune_gait.toml)")
  u.add_argument("--out", default=None, help="output directory (default: the config's "
                 "tune.output)")
  u.add_argument("--steps", type=int, default=None, help="optimiser steps (default: the "
                 "config's tune.steps)")
  u.add_argument("--no-check", action="store_true",
                 help="skip the final check of start and best in the ordinary rollout")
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
  m = add("summarize", help="print the per-cell summary table of a sweep result (with a "
          "seed axis: mean [95 %% CI] n over the seeds)")
  m.add_argument("results", help="sweep output directory, its results.zarr or a dataset.nc")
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
    return importlib.import_module(f"mjx_mouse.app.{args.command}").main(args)
  except UsageError as e:
    print(f"mjx-mouse {args.command}: error: " + " ".join(str(e).splitlines()), file=sys.stderr)
    return EXIT_USAGE
  except ResultError as e:
    print(f"mjx-mouse {args.command}: failed: " + " ".join(str(e).splitlines()), file=sys.stderr)
    return EXIT_FAILED


if __name__ == "__main__":
  sys.exit(main())
