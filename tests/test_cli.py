"""CLI: bad input is refused before compilation; `run --json` prints one JSON object."""

import json
import math
import subprocess
import sys

import pytest

from mjx_mouse import cli


@pytest.mark.parametrize("argv, needle", [
    (["run", "--duration", "-1"], "--duration = -1.0: must be a finite number > 0"),
    (["run", "--duration", "nan"], "--duration = nan"),
    (["run", "--belt-speed", "-3"], "--belt-speed = -3.0: must be a finite number >= 0"),
    (["run", "--duration", "2", "--settle", "3"], "--settle = 3.0: must be below --duration"),
    (["run", "--timestep", "0"], "--timestep = 0.0"),
    (["run", "--controller", "/no/such.toml"], "--controller = '/no/such.toml': no such file"),
])
def test_bad_input_is_refused(argv, needle, capsys):
  assert cli.main(argv) == 2
  assert needle in capsys.readouterr().err


def test_run_json(tmp_path):
  out = subprocess.run(
      [sys.executable, "-m", "mjx_mouse.cli", "run", "--json", "--duration", "1.5",
       "--settle", "0.5", "--out", str(tmp_path / "r")], capture_output=True, text=True, check=True)
  summary = json.loads(out.stdout)  # stdout holds exactly one JSON object
  for key in ("stride_frequency_hz", "duty_factor_left", "duty_factor_right", "relative_phase_rad",
              "stance_toe_speed_ratio_left", "stance_toe_speed_ratio_right", "n_strides", "finite"):
    assert key in summary
  assert summary["finite"] is True
  assert summary["n_strides"] >= 1 and math.isfinite(summary["stride_frequency_hz"])
  assert (tmp_path / "r" / "trial.png").stat().st_size > 10_000
  assert (tmp_path / "r" / "trace.npz").exists()
