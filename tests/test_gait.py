"""The simulated mouse walks: closed-loop gait on tied belts (issue: a mouse that walks).

All trials come from one vmapped batch (conftest.gait_trials): 7 s each, measured after 2 s.
"""

import math

import numpy as np
import pytest

from conftest import GAIT_SPEEDS, SETTLE
from mjx_mouse.analysis import gait

# Every test here reads the session's gait trials (7 s closed-loop runs at 3 speeds, and at
# half the timestep).
pytestmark = pytest.mark.slow


def _summary(trials, i):
  finite, tr = trials
  return gait.tied_summary(tr.time[i], tr.contact[i], tr.toe[i, :, :, 0], tr.belt_speed[i],
                           tr.n_resets[i], t_start=SETTLE, finite=bool(finite[i]))


@pytest.fixture(scope="module")
def summaries(gait_trials):
  return {v: _summary(gait_trials, i) for i, v in enumerate(GAIT_SPEEDS)}


def test_tied_gait_at_6_m_per_min(summaries):
  g = summaries[6.0]
  assert g["finite"]
  assert g["n_strides"] >= 10  # >= 5 s measured
  assert abs(g["relative_phase_rad"] - math.pi) < 0.5
  assert 2.0 <= g["stride_frequency_hz"] <= 4.0
  for leg in ("left", "right"):
    assert 0.45 <= g[f"duty_factor_{leg}"] <= 0.8
    assert abs(g[f"stance_toe_speed_ratio_{leg}"] - 1.0) <= 0.25
  # the hip reflex resets the phase in (nearly) every step of every leg
  assert g["resets_per_stride"] >= 0.9


def test_one_stance_and_one_swing_per_stride(gait_trials):
  """Between consecutive touchdowns of a leg there is exactly one liftoff (no stumbles)."""
  _, tr = gait_trials
  i = GAIT_SPEEDS.index(6.0)
  m = tr.time[i] >= SETTLE
  ev = gait.detect_events(tr.contact[i][m], min_samples=10)
  for leg in range(2):
    td, lo = ev.touchdown[leg], ev.liftoff[leg]
    assert len(td) >= 10
    for k in range(len(td) - 1):
      assert td[k] < lo[k] < td[k + 1]


def test_entrainment_faster_belt_shorter_stance(summaries):
  st = {v: 0.5 * (g["stance_time_left_s"] + g["stance_time_right_s"]) for v, g in summaries.items()}
  f = {v: g["stride_frequency_hz"] for v, g in summaries.items()}
  assert st[6.0] > st[9.0] > st[12.0]
  assert f[6.0] < f[9.0] < f[12.0]
  for v in (9.0, 12.0):
    assert summaries[v]["finite"]
    assert abs(summaries[v]["relative_phase_rad"] - math.pi) < 0.5


def test_joint_angles_stay_in_range(gait_trials, hindlimb):
  """Over the whole trial; 0.5 deg allowed for the soft joint-limit constraint."""
  _, tr = gait_trials
  lo, hi = hindlimb.joint_range[..., 0], hindlimb.joint_range[..., 1]
  excess = np.rad2deg(np.maximum(tr.angles - hi, lo - tr.angles)).max(axis=1)  # (trial, leg, joint)
  assert excess.max() < 0.5, f"limit exceeded by {excess.max():.2f} deg: {excess.round(2).tolist()}"


def test_muscle_forces_and_activations_in_bounds(gait_trials, muscle_table):
  _, tr = gait_trials
  p, _ = muscle_table
  assert np.all(np.isfinite(tr.force))
  assert tr.force.max(axis=(0, 1, 2)).max() > 0
  assert np.all(tr.force <= 1.6 * np.asarray(p.f_max))
  assert tr.act.min() >= 0.01 - 1e-6 and tr.act.max() <= 1.0


def test_halving_the_timestep_keeps_the_gait(summaries, half_dt_trial):
  g1 = summaries[6.0]
  finite, tr = half_dt_trial
  g2 = gait.tied_summary(tr.time[0], tr.contact[0], tr.toe[0, :, :, 0], tr.belt_speed[0],
                         tr.n_resets[0], t_start=SETTLE, finite=bool(finite[0]))
  assert g2["finite"]
  df = abs(g2["stride_frequency_hz"] / g1["stride_frequency_hz"] - 1)
  assert df < 0.05, f"stride frequency changed by {df:.1%}"
  for leg in ("left", "right"):
    dd = abs(g2[f"duty_factor_{leg}"] / g1[f"duty_factor_{leg}"] - 1)
    assert dd < 0.05, f"duty factor {leg} changed by {dd:.1%}"
