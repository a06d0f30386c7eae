"""The command line's help: ``mjx-mouse --help`` and ``mjx-mouse COMMAND --help`` for every
command exit 0 without a traceback and show every option's default; ``mjx-mouse`` alone prints
the top-level help; a directory given for a file is named as one."""

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mjx_mouse import cli
from mjx_mouse.paths import REPO


def _commands() -> dict[str, argparse.ArgumentParser]:
  sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
  return dict(sub.choices)


COMMANDS = sorted(_commands())


def _mjx_mouse(*args) -> subprocess.CompletedProcess:
  """The installed entry point beside this interpreter (else ``python -m mjx_mouse.cli``), on
  this checkout's package."""
  exe = Path(sys.executable).parent / "mjx-mouse"
  cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "mjx_mouse.cli"]
  path = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
  env = {**os.environ, "PYTHONPATH": path}
  return subprocess.run(cmd + list(args), capture_output=True, text=True, env=env, timeout=120)


def test_commands_are_the_documented_ones():
  assert set(COMMANDS) == {"run", "experiment", "sweep", "tune", "launch", "summarize", "bench",
                           "render"}


def test_top_level_help():
  r = _mjx_mouse("--help")
  assert r.returncode == 0, r.stderr
  assert "Traceback" not in r.stdout + r.stderr
  for c in COMMANDS:
    assert f"    {c}" in r.stdout, c


def test_no_command_prints_the_top_level_help():
  r = _mjx_mouse()
  assert r.returncode == cli.EXIT_USAGE
  assert "Traceback" not in r.stdout + r.stderr
  assert "usage: mjx-mouse" in r.stderr and all(f"    {c}" in r.stderr for c in COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_command_help_shows_every_default(command):
  r = _mjx_mouse(command, "--help")
  assert r.returncode == 0, r.stderr
  assert "Traceback" not in r.stdout + r.stderr
  assert r.stdout.startswith(f"usage: mjx-mouse {command}")
  blocks = {}  # option -> its help text (the lines from "  --option" to the next option)
  for line in r.stdout.splitlines():
    if line.startswith("  -"):
      name = line.split()[0].rstrip(",")
      blocks[name] = line
    elif blocks and line.startswith("   "):
      blocks[name] += " " + line.strip()
  for action in _commands()[command]._actions:
    if not action.option_strings or action.help == argparse.SUPPRESS or action.dest == "help":
      continue
    opt = action.option_strings[0]
    assert opt in blocks, (command, opt)
    if action.nargs != 0 and not action.required:  # store_true flags: off unless given
      assert "default: " in blocks[opt], (command, opt, blocks[opt])


def test_list_defaults_shown_as_values():
  r = _mjx_mouse("bench", "--help")
  text = " ".join(r.stdout.split())
  assert "batch sizes for the default variant (default: 1 4 16)" in text
  assert "(default: closed replay bare mujoco_c)" in text


@pytest.mark.parametrize("argv", [["run", "--controller", "models"], ["sweep", "configs"],
                                  ["tune", "configs"], ["experiment", "--config", "configs"]])
def test_a_directory_where_a_file_is_expected_is_named_as_such(argv, capsys, monkeypatch):
  monkeypatch.chdir(REPO)
  assert cli.main(argv) == cli.EXIT_USAGE
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and f"= '{argv[-1]}': a directory, not a file" in err, err
