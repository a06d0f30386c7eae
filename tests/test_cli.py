"""CLI: every subcommand refuses bad input (negative, zero, NaN, inf, out of range, missing file,
unwritable output, invalid TOML, unknown key) with exit status 2 and one line on stderr naming
the option or key and the value, before anything is compiled; `--help` shows every default;
`run --json` prints one JSON object."""

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mjx_mouse import cli
from mjx_mouse.paths import CONFIGS_DIR

from conftest import refused

MAX_WALL_S = 20.0     # a refused input returns in seconds; any rollout compiles for longer

SWEEP = """
[sweep]
name = "t"
output = "{out}"
[protocol]
base_speed_m_per_min = 6.0
t_split_s = 1.0
t_post_s = 2.0
duration_s = 3.0
fast_side = "right"
[fixed]
"cerebellum.enabled" = true
[axes]
"protocol.ratio" = {{ list = [1.5, 2.0] }}
"""


@pytest.fixture(scope="module")
def f(tmp_path_factory):
  """Paths used by the cases: a file in the way, a read-only directory, bad TOML files, and
  configs with one edit each (``f.sweep(old, new)`` and the like write one)."""
  d = tmp_path_factory.mktemp("cli")
  ns = argparse.Namespace(d=d)
  ns.afile = d / "afile"
  ns.afile.write_text("in the way\n")
  ns.blocked = ns.afile / "out"            # a file in the way of the output directory
  if os.geteuid() == 0:                    # root writes any mode: a location no one can write
    ns.readonly = Path("/proc/self/out")
  else:
    ro = d / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    ns.readonly = ro / "out"
  ns.invalid = d / "invalid.toml"
  ns.invalid.write_text("x = = 1\n")
  ns.missing = str(d / "no_such.toml")
  n = [0]

  def edited(text, old, new):
    assert old in text, old
    n[0] += 1
    p = d / f"c{n[0]}.toml"
    p.write_text(text.replace(old, new, 1))
    return str(p)

  good_sweep = SWEEP.format(out=d / "sweep_out")
  ns.sweep = lambda old="", new="": edited(good_sweep, old, new)
  paper = (CONFIGS_DIR / "paper.toml").read_text()
  ns.paper = lambda old, new: edited(paper, old, new)
  # its [controller] file is relative to configs/: the copy under d names the same file
  tune = (CONFIGS_DIR / "tune_gait.toml").read_text()
  rel = 'file = "../models/controller.toml"'
  assert rel in tune
  tune = tune.replace(rel, f'file = "{(CONFIGS_DIR / ".." / "models" / "controller.toml").resolve()}"')
  ns.tune = lambda old="", new="": edited(tune, old, new)
  return ns


def _cases():
  """(subcommand, label, argv(f), needle): needle names the option or key and the value."""
  c = []
  add = lambda cmd, kind, argv, needle: c.append(pytest.param(argv, needle, id=f"{cmd}-{kind}"))
  # run
  add("run", "negative", lambda f: ["run", "--duration", "-1"], "--duration = -1.0: must be > 0")
  add("run", "zero", lambda f: ["run", "--duration", "0"], "--duration = 0.0: must be > 0")
  add("run", "nan", lambda f: ["run", "--settle", "nan"], "--settle = nan: must be >= 0")
  add("run", "inf", lambda f: ["run", "--belt-speed", "inf"], "--belt-speed = inf: must be > 0")
  add("run", "range", lambda f: ["run", "--timestep", "0.01"],
      "--timestep = 0.01: must be > 0 and <= 0.002 s")
  add("run", "order", lambda f: ["run", "--duration", "2", "--settle", "3"],
      "--settle = 3.0: must be below --duration = 2.0")
  add("run", "not-a-number", lambda f: ["run", "--duration", "long"],
      "argument --duration: invalid float value: 'long'")
  add("run", "missing", lambda f: ["run", "--controller", f.missing], "--controller = '")
  add("run", "invalid-toml", lambda f: ["run", "--muscles", str(f.invalid)],
      "invalid.toml: not valid TOML (")
  add("run", "file-in-way", lambda f: ["run", "--out", str(f.blocked)],
      "--out = '")
  add("run", "read-only", lambda f: ["run", "--out", str(f.readonly)], "not writable")
  add("run", "unknown-option", lambda f: ["run", "--speed", "6"], "unrecognized arguments: --speed")
  add("run", "backend", lambda f: ["run", "--backend", "mjx"], "--backend = 'mjx': one of ['jax', 'warp']")
  # experiment
  add("experiment", "missing", lambda f: ["experiment", "--config", f.missing], "config = '")
  add("experiment", "invalid-toml", lambda f: ["experiment", "--config", str(f.invalid)],
      "not valid TOML")
  add("experiment", "unknown-key", lambda f: ["experiment", "--config",
      f.paper("y_max = 1.0", "y_max = 1.0\nbeta = 2")], "learning.beta = 2: unknown key; allowed: [")
  add("experiment", "misspelt-key", lambda f: ["experiment", "--config",
      f.paper("y_max = 1.0", "y_max = 1.0\nalpah = 2")],
      "learning.alpah = 2: unknown key (did you mean 'alpha'?); allowed: [")
  add("experiment", "misspelt-table", lambda f: ["experiment", "--config",
      f.paper("[learning]", "[learnin]")],
      "[learnin]: unknown table (did you mean 'learning'?); allowed: [")
  add("experiment", "old-table", lambda f: ["experiment", "--config",
      f.paper("[learning]", "[cerebellum]")],
      "[cerebellum]: unknown table (did you mean 'learning'?); allowed: [")
  add("experiment", "negative", lambda f: ["experiment", "--config",
      f.paper("base_speed_m_per_min = 6.0", "base_speed_m_per_min = -6.0")],
      "protocol.base_speed_m_per_min = -6.0: must be > 0")
  add("experiment", "zero", lambda f: ["experiment", "--config",
      f.paper("y_max = 1.0", "y_max = 0.0")], "learning.y_max = 0.0: must be > 0")
  add("experiment", "nan", lambda f: ["experiment", "--config",
      f.paper("alpha = 0.4", "alpha = nan")], "learning.alpha = nan: must be >= 0")
  add("experiment", "inf", lambda f: ["experiment", "--config",
      f.paper("duration_s = 50.0", "duration_s = inf")], "protocol.duration_s = inf")
  add("experiment", "range", lambda f: ["experiment", "--config",
      f.paper("ratio = [1.5, 1.7, 2.0]", "ratio = [1.5, 20.0]")],
      "runs.ratio = 20.0: must be >= 1 and <= 10")
  add("experiment", "seeds-zero", lambda f: ["experiment", "--seeds", "0"],
      "--seeds = 0: must be an integer >= 1 and <= 65536")
  add("experiment", "seeds-config", lambda f: ["experiment", "--config",
      f.paper("n = 8", "n = 2.5")],
      "individuals.n = 2.5: must be an integer")
  add("experiment", "individual-sd", lambda f: ["experiment", "--config",
      f.paper("n = 8", "n = 8\nsd = 0.5")],
      "individuals.sd = 0.5: must be >= 0 and <= 0.2")
  add("experiment", "backend", lambda f: ["experiment", "--config",
      f.paper("[learning]", '[model]\nbackend = "mjx"\n[learning]')], "model.backend = 'mjx': one of ['jax', 'warp']")
  add("experiment", "file-in-way", lambda f: ["experiment", "--out", str(f.blocked)], "--out = '")
  add("experiment", "read-only", lambda f: ["experiment", "--out", str(f.readonly)],
      "not writable")
  # sweep
  add("sweep", "missing", lambda f: ["sweep", f.missing], "config = '")
  add("sweep", "invalid-toml", lambda f: ["sweep", str(f.invalid)], "not valid TOML")
  add("sweep", "unknown-key", lambda f: ["sweep", f.sweep('name = "t"', 'name = "t"\nspeed = 1')],
      "sweep.speed = 1: unknown key; allowed: [")
  add("sweep", "negative", lambda f: ["sweep", f.sweep("[fixed]", "[model]\ntimestep_s = -1e-4\n[fixed]")],
      "model.timestep_s = -0.0001: must be > 0")
  add("sweep", "moved-key", lambda f: ["sweep", f.sweep("[fixed]", "[sim]\ntimestep_s = 1e-4\n[fixed]")],
      "sim.timestep_s = 0.0001: unknown key (did you mean 'model.timestep_s'?); allowed: [")
  add("sweep", "zero", lambda f: ["sweep", f.sweep('name = "t"', 'name = "t"\nchunk_memory_mb = 0')],
      "sweep.chunk_memory_mb = 0: must be a finite number > 0")
  add("sweep", "nan", lambda f: ["sweep", f.sweep("[1.5, 2.0]", "[1.5, nan]")],
      "protocol.ratio = nan: must be >= 1")
  add("sweep", "inf", lambda f: ["sweep", f.sweep('"cerebellum.enabled" = true',
      '"cerebellum.enabled" = true\n"cerebellum.alpha" = inf')], "cerebellum.alpha = inf")
  add("sweep", "range", lambda f: ["sweep", f.sweep("[fixed]", "[model]\ntimestep_s = 0.01\n[fixed]")],
      "model.timestep_s = 0.01: must be > 0 and <= 0.002 s")
  add("sweep", "backend", lambda f: ["sweep", f.sweep("[fixed]", '[model]\nbackend = "mjx"\n[fixed]')],
      "model.backend = 'mjx': one of ['jax', 'warp']")
  add("sweep", "backend-x64", lambda f: ["sweep", f.sweep("[fixed]",
      '[model]\nbackend = "warp"\nx64 = true\n[fixed]')],
      "model.x64 = True: float64 runs on the JAX backend only (model.backend = 'warp')")
  add("sweep", "file-in-way", lambda f: ["sweep", f.sweep(f'output = "{f.d / "sweep_out"}"',
      f'output = "{f.blocked}"')], "sweep.output = '")
  add("sweep", "file-in-way-dry-run", lambda f: ["sweep", "--dry-run", f.sweep(
      f'output = "{f.d / "sweep_out"}"', f'output = "{f.blocked}"')], "sweep.output = '")
  add("sweep", "read-only", lambda f: ["sweep", f.sweep(f'output = "{f.d / "sweep_out"}"',
      f'output = "{f.readonly}"')], "not writable")
  add("sweep", "process", lambda f: ["sweep", f.sweep(), "--process", "3/2"], "--process = '3/2'")
  add("sweep", "grid-too-large", lambda f: ["sweep", "--dry-run", f.sweep(
      '"protocol.ratio" = { list = [1.5, 2.0] }',
      '"protocol.ratio" = { linear = [1.5, 2.0, 1000] }\n'
      '"cerebellum.alpha" = { linear = [0.1, 1.0, 1000] }\nseed = { linear = [0, 9, 1000] }')],
      "axes = 1000 protocol.ratio x 1000 cerebellum.alpha x 1000 seed: 1000000000 cells")
  # tune
  add("tune", "missing", lambda f: ["tune", f.missing], "config = '")
  add("tune", "invalid-toml", lambda f: ["tune", str(f.invalid)], "not valid TOML")
  add("tune", "unknown-key", lambda f: ["tune", f.tune("steps = 8", "steps = 8\nsteps_max = 4")],
      "tune.steps_max = 4: unknown key (did you mean 'steps'?); allowed: [")
  add("tune", "negative", lambda f: ["tune", f.tune(), "--steps", "-1"], "--steps = -1: must be")
  add("tune", "zero", lambda f: ["tune", f.tune("clip_norm = 1.0", "clip_norm = 0.0")],
      "tune.clip_norm = 0.0: must be a finite number > 0")
  add("tune", "nan", lambda f: ["tune", f.tune("learning_rate = 0.5", "learning_rate = nan")],
      "tune.learning_rate = nan")
  add("tune", "inf", lambda f: ["tune", f.tune("duration_s = 1.5", "duration_s = inf")],
      "protocol.duration_s = inf")
  add("tune", "range", lambda f: ["tune", f.tune("starts = 2", "starts = 100")],
      "tune.starts = 100: must be an integer >= 1 and <= 64")
  add("tune", "backend", lambda f: ["tune", f.tune("[sim]\n", '[model]\nbackend = "warp"\n[sim]\n')],
      "model.backend = 'warp': gradient tuning runs on the JAX backend only")
  add("tune", "old-table", lambda f: ["tune", f.tune("[target_weights]", "[weights]")],
      "[weights]: unknown table (did you mean 'target_weights'?); allowed: [")
  add("tune", "file-in-way", lambda f: ["tune", f.tune(), "--out", str(f.blocked)], "--out = '")
  add("tune", "read-only-config-output", lambda f: ["tune", f.tune(
      'output = "runs/tune_gait"', f'output = "{f.readonly}"')], "tune.output = '")
  # summarize
  add("summarize", "missing", lambda f: ["summarize", str(f.d / "nothing")], "RESULTS = '")
  add("summarize", "not-a-dataset", lambda f: ["summarize", str(f.afile)], "RESULTS = '")
  # bench
  add("bench", "negative", lambda f: ["bench", "--batches", "-1"],
      "--batches = -1: must be an integer >= 1")
  add("bench", "zero", lambda f: ["bench", "--repeats", "0"], "--repeats = 0: must be")
  add("bench", "nan", lambda f: ["bench", "--duration", "nan"], "--duration = nan: must be > 0")
  add("bench", "inf", lambda f: ["bench", "--duration", "inf"], "--duration = inf: must be > 0")
  add("bench", "range", lambda f: ["bench", "--variant", "dt:timestep=0.01"],
      "--variant dt:timestep = 0.01: must be > 0 and <= 0.002 s")
  add("bench", "unknown-key", lambda f: ["bench", "--variant", "x:speed=2"],
      "--variant = 'x:speed=2': variant 'x:speed=2': unknown setting 'speed'")
  add("bench", "backend", lambda f: ["bench", "--backend", "jax", "mjx"],
      "--backend = 'mjx': one of ['jax', 'warp']")
  add("bench", "file-in-way", lambda f: ["bench", "--out", str(f.blocked)], "--out = '")
  add("bench", "read-only", lambda f: ["bench", "--out", str(f.readonly)], "not writable")
  # render
  add("render", "negative", lambda f: ["render", "--belt-speed", "-1"],
      "--belt-speed = -1.0: must be > 0")
  add("render", "zero", lambda f: ["render", "--fps", "0"], "--fps = 0.0: must be > 0")
  add("render", "nan", lambda f: ["render", "--alpha", "nan"], "--alpha = nan: must be >= 0")
  add("render", "inf", lambda f: ["render", "--playback", "inf"], "--playback = inf: must be > 0")
  add("render", "range", lambda f: ["render", "--ratio", "20"], "--ratio = 20.0: must be >= 1 and <= 10")
  add("render", "odd-pixels", lambda f: ["render", "--width", "101"], "--width = 101: must be an even")
  add("render", "missing", lambda f: ["render", "--sweep", str(f.d / "nothing"), "--cell", "ratio=1"],
      "--sweep = '")
  add("render", "file-in-way", lambda f: ["render", "--out", str(f.blocked / "gait")], "--out = '")
  # a tied protocol uses no --t-split / --t-post: the window alone is checked (was refused)
  add("render", "tied-short-window", lambda f: ["render", "--protocol", "tied", "--start", "0.1",
      "--end", "0.3", "--out", str(f.blocked / "gait")], "--out = '")
  add("render", "read-only", lambda f: ["render", "--out", str(f.readonly / "gait")],
      "not writable")
  return c


@pytest.mark.parametrize("argv, needle", _cases())
def test_bad_input_is_one_line_before_any_work(argv, needle, f, capsys):
  line = refused(argv(f), capsys, MAX_WALL_S)
  assert needle in line, line


def test_each_subcommand_has_the_bad_input_kinds():
  """The table above covers, for each subcommand, the kinds of bad input it can get."""
  ids = [p.id for p in _cases()]
  need = {"run": ["negative", "zero", "nan", "inf", "range", "missing", "invalid-toml",
                  "file-in-way", "read-only"],
          "experiment": ["negative", "zero", "nan", "inf", "range", "missing", "invalid-toml",
                         "unknown-key", "file-in-way", "read-only"],
          "sweep": ["negative", "zero", "nan", "inf", "range", "missing", "invalid-toml",
                    "unknown-key", "file-in-way", "file-in-way-dry-run", "read-only"],
          "tune": ["negative", "zero", "nan", "inf", "range", "missing", "invalid-toml",
                   "unknown-key", "file-in-way"],
          "summarize": ["missing"],
          "bench": ["negative", "zero", "nan", "inf", "range", "unknown-key", "file-in-way",
                    "read-only"],
          "render": ["negative", "zero", "nan", "inf", "range", "missing", "file-in-way",
                     "read-only"]}
  for cmd in ("run", "experiment", "sweep", "tune", "bench"):  # MJX backend
    need[cmd].append("backend")
  for cmd, kinds in need.items():
    for k in kinds:
      assert f"{cmd}-{k}" in ids


def _subparsers():
  ap = cli.build_parser()
  sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
  return sub.choices


@pytest.mark.parametrize("command", list(_subparsers()))
def test_help_shows_every_default_and_positionals_have_help(command):
  p = _subparsers()[command]
  fmt = p._get_formatter()
  for a in p._actions:
    if isinstance(a, argparse._HelpAction) or a.help == argparse.SUPPRESS:
      continue
    assert a.help, f"{command} {a.dest}: no help text"
    if a.option_strings and a.nargs != 0:  # an option with a value (flags default to off)
      assert "default" in fmt._get_help_string(a), f"{command} {a.option_strings[0]}: no default"
  text = p.format_help()
  if command == "run":
    assert "(default: 10.0)" in text and "0.25 ms" in text  # --duration, --timestep


@pytest.mark.slow
def test_run_json(tmp_path):
  out = subprocess.run(
      [sys.executable, "-m", "mjx_mouse.cli", "run", "--json", "--duration", "1.5",
       "--settle", "0.5", "--out", str(tmp_path / "r")], capture_output=True, text=True, check=True)
  summary = json.loads(out.stdout)  # stdout holds exactly one JSON object
  for key in ("stride_frequency_hz", "duty_factor_left", "duty_factor_right", "relative_phase_rad",
              "stance_toe_speed_ratio_left", "stance_toe_speed_ratio_right", "n_strides", "finite"):
    assert key in summary
  assert summary["finite"] is True and summary["status"] == "ok"
  assert summary["n_strides"] >= 1 and math.isfinite(summary["stride_frequency_hz"])
  assert (tmp_path / "r" / "trial.png").stat().st_size > 10_000
  assert (tmp_path / "r" / "trace.npz").exists()
  assert "warp" not in out.stderr  # mujoco.mjx's "Failed to import warp" lines are silenced


def test_configs_page_bounds_section_is_the_table():
  """docs/configs.md's "Bounds" section is `bounds.markdown()` verbatim (regenerate it when the
  table changes)."""
  from mjx_mouse.config import bounds as B
  from mjx_mouse.paths import REPO
  assert B.markdown() in (REPO / "docs" / "configs.md").read_text()
