"""mjx-mouse launch (mjx_mouse.launch) refuses bad input before anything is submitted; the
submitted sweep itself is tests/test_sweep_engine.py's (slow)."""

import pytest

from conftest import sweep_config
from mjx_mouse import cli, launch as L
from mjx_mouse.config.errors import ConfigError


def test_bad_task_counts_and_configs_are_refused_before_submitting(tmp_path):
  folder = tmp_path / "submitit"
  path = sweep_config(tmp_path)
  with pytest.raises(ConfigError, match=r"^tasks = 0: must be an integer >= 1$"):
    L.submit(path, 0, folder, cluster="debug")
  bad = sweep_config(tmp_path, "bad", **{'name = "test"': 'name = "test"\nspeed = 1'})
  with pytest.raises(ConfigError, match="sweep.speed = 1: unknown key"):
    L.submit(bad, 1, folder, cluster="debug")
  assert not folder.exists()  # nothing submitted


def test_cli_launch_refuses_bad_params(tmp_path, capsys):
  path = sweep_config(tmp_path)
  assert cli.main(["launch", str(path), "--tasks", "1", "--param", "novalue"]) == cli.EXIT_USAGE
  err = capsys.readouterr().err
  assert err == ("mjx-mouse launch: error: --param = 'novalue': must be KEY=VALUE (a submitit "
                 "parameter)\n")
