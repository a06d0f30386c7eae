"""The README states what the code does: its table of defaults against the parser of
``mjx-mouse`` and tune's default method, its test command against CI's. No simulation."""

import tomllib
from pathlib import Path

import pytest

from mjx_mouse import cli, experiment, tuning
from mjx_mouse.config import spec as SP
from mjx_mouse.paths import MODELS_DIR, REPO

README = REPO / "README.md"


def _defaults_table() -> list[tuple[str, str, str]]:
  """(command, option, default) of each row of the README's table under "### Defaults"."""
  section = README.read_text().split("### Defaults", 1)[1]
  rows, started = [], False
  for line in section.splitlines():
    if not line.startswith("|"):
      if started:
        break
      continue
    started = True
    cells = [c.strip().strip("`").strip() for c in line.strip("|").split("|")]
    if cells[0] in ("command", "") or set(cells[0]) <= {"-"}:
      continue
    rows.append(tuple(cells))
  return rows


ROWS = _defaults_table()


def _action(command: str, option: str):
  """The argparse action of ``option`` of ``mjx-mouse command``."""
  parser = cli.build_parser()
  sub = next(a for a in parser._actions if a.dest == "command").choices[command]
  return next(a for a in sub._actions if option in a.option_strings)


def _same(stated: str, default) -> bool:
  if isinstance(default, str) and Path(default).is_absolute():  # a file of the repository
    return Path(default) == REPO / stated
  if isinstance(default, list):
    return [type(default[0])(v) for v in stated.split()] == default
  if isinstance(default, (int, float)) and not isinstance(default, bool):
    return float(stated) == default
  return stated == default


def test_the_readme_has_a_table_of_defaults():
  assert len(ROWS) >= 20
  assert {r[0] for r in ROWS} >= {"run", "experiment", "tune", "render", "bench", "launch"}


@pytest.mark.parametrize("command,option,stated", ROWS, ids=[f"{c} {o}" for c, o, _ in ROWS])
def test_a_stated_default_is_the_codes(command, option, stated):
  if option == "[tune] method":
    assert stated == tuning.DEFAULTS["tune"]["method"]
    return
  action = _action(command, option)
  if action.default is not None:
    assert _same(stated, action.default), (command, option, stated, action.default)
    return
  # None: the command fills it in; its help says with what
  said = action.help.split("default: ", 1)[1].rstrip(")")
  if command == "experiment" and option == "--seeds":
    assert "[individuals] n" in stated and stated.endswith(str(experiment.DEFAULT_SEEDS))
  elif option == "--controller":  # the file the run specification reads by default
    assert SP.RunSpec().files()[1] == (REPO / stated).resolve()
  elif "controller.toml" in said:  # the default controller file's value
    table = tomllib.loads((MODELS_DIR / "controller.toml").read_text())["learning"]
    assert float(stated) == table[action.dest], (option, stated, table[action.dest])
  else:
    assert said == stated or _same(stated, float(said) if said[0].isdigit() else said), (
        command, option, stated, said)


def test_the_test_command_is_cis():
  line = 'pip install -q -e ".[test]" && python -m pytest -q'
  assert line in README.read_text()
  assert line in (REPO / ".ci" / "run").read_text().splitlines()


def test_the_readme_is_a_short_guide():
  assert README.stat().st_size < 12 * 1024
