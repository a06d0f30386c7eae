"""Gait event detection and summary on hand-made contact sequences."""

import math

import numpy as np

from mjx_mouse.analysis import gait


def test_debounce_removes_short_runs():
  c = np.array([0, 0, 0, 1, 0, 1, 1, 1, 1, 1, 0, 1, 0, 0, 0, 0], bool)
  got = gait.debounce(c, 3)
  # the 1-sample blip before the stance and the 1-sample gap inside it are removed
  np.testing.assert_array_equal(got.astype(int), [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0])


def test_events_pair_touchdown_with_liftoff():
  c = np.zeros((20, 2), bool)
  c[2:6, 0] = True
  c[10:14, 0] = True
  c[18:, 0] = True  # last stance never ends
  ev = gait.detect_events(c, 1)
  np.testing.assert_array_equal(ev.touchdown[0], [2, 10, 18])
  np.testing.assert_array_equal(ev.liftoff[0], [6, 14, -1])
  assert len(ev.touchdown[1]) == 0


def _synthetic(freq=3.0, duty=0.6, phase=math.pi, v=0.1, dt=1e-3, t_end=6.0):
  t = np.arange(0, t_end, dt)
  period = 1 / freq
  contact = np.zeros((t.size, 2), bool)
  x = np.zeros((t.size, 2))
  for leg, off in enumerate((0.0, phase / (2 * math.pi) * period)):
    s = np.mod(t - off, period) / period
    contact[:, leg] = s < duty
    # stance: toe moves back at belt speed from +L/2; swing: returns forward
    L = v * duty * period
    x[:, leg] = np.where(s < duty, L / 2 - v * s * period, -L / 2 + L * (s - duty) / (1 - duty))
  return t, contact, x, np.full((t.size, 2), v)


def test_tied_summary_on_synthetic_gait():
  t, c, x, v = _synthetic(freq=3.0, duty=0.6, phase=math.pi)
  g = gait.tied_summary(t, c, x, v, t_start=1.0)
  assert abs(g["stride_frequency_hz"] - 3.0) < 0.02
  assert abs(g["duty_factor_left"] - 0.6) < 0.01 and abs(g["duty_factor_right"] - 0.6) < 0.01
  assert abs(g["relative_phase_rad"] - math.pi) < 0.03
  assert abs(g["stance_toe_speed_ratio_left"] - 1.0) < 0.02
  # step length at left TD: left toe at +L/2, right toe half a cycle later in its cycle
  assert np.isfinite(g["step_length_left_m"])
  assert g["n_strides"] >= 14


def test_tied_summary_detects_dragging_and_phase():
  t, c, x, v = _synthetic(freq=2.5, duty=0.7, phase=math.pi / 2)
  g = gait.tied_summary(t, c, 0.5 * x, v, t_start=1.0)  # toe moves at half the belt speed
  assert abs(g["stance_toe_speed_ratio_right"] - 0.5) < 0.02
  assert abs(g["relative_phase_rad"] - math.pi / 2) < 0.05


def test_no_gait_gives_nan():
  t = np.arange(0, 3, 1e-3)
  g = gait.tied_summary(t, np.zeros((t.size, 2), bool), np.zeros((t.size, 2)),
                        np.full((t.size, 2), 0.1), t_start=1.0)
  assert math.isnan(g["stride_frequency_hz"]) and g["n_strides"] == 0
