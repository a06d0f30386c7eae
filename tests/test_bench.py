"""Benchmark plumbing on the CPU: memory per simulation does not grow with the protocol length
(per-stride buffers, no per-step logs), rows are complete, bad variants are refused."""

import math

import pytest

from mjx_mouse import bench as B, cli


@pytest.mark.slow
def test_memory_per_simulation_is_independent_of_protocol_length():
  short = B.closed_loop(2, 0.02)
  long = B.closed_loop(2, 0.08)
  assert long["steps"] == 4 * short["steps"]
  assert math.isfinite(short["bytes_per_sim"]) and short["bytes_per_sim"] > 0
  assert long["bytes_per_sim"] == short["bytes_per_sim"]
  assert short["finite"] == long["finite"] == 2 and short["steps_per_s"] > 0


def test_mujoco_c_baseline_runs_every_world():
  r = B.mujoco_c(4, 0.02, nthread=2)
  assert r["finite"] == 4 and r["steps"] == 80 and r["steps_per_s"] > 0


def test_bad_variant_is_refused(capsys):
  with pytest.raises(ValueError, match="unknown setting 'solver'"):
    B.Variant.parse("x:solver=2")
  assert cli.main(["bench", "--variant", "x:solver=2"]) == 2
  assert "--variant" in capsys.readouterr().err
  assert cli.main(["bench", "--batches", "0"]) == 2


@pytest.mark.slow
def test_replay_follows_the_closed_loop_trajectory():
  """The replay ceiling is the same physics: replaying the closed loop's torques and belt
  speeds lands on the closed loop's joint angles (0.05 s, through touchdowns at the start)."""
  r = B.replay_mjx(2, 0.05)
  assert r["finite"] == 2 and r["steps_per_s"] > 0
  assert r["max_joint_diff_rad"] < 1e-4, r["max_joint_diff_rad"]
