"""Gait event detection and summary on hand-made contact sequences."""

import math

import numpy as np

from mjx_mouse.analysis import gait


def test_debounce_dates_each_transition_at_its_first_change():
  c = np.array([0, 0, 0, 1, 0, 1, 1, 1, 1, 1, 0, 1, 0, 0, 0, 0], bool)
  got = gait.debounce(c, 3)
  # the touchdown starts with the 1-sample blip (its bounce is part of the landing); the
  # liftoff is the first loss of contact (the 1-sample re-contact after it is a scuff)
  np.testing.assert_array_equal(got.astype(int), [0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0])


def test_short_runs_between_runs_of_one_state_are_no_event():
  c = np.array([1] * 6 + [0, 0] + [1] * 6 + [0] * 5 + [1] + [0] * 5, bool)
  ev = gait.detect_events(c[:, None], 3)
  # a 2-sample loss inside the stance and a 1-sample touch in mid-swing move nothing
  np.testing.assert_array_equal(ev.touchdown[0], [])  # the trace starts in stance
  at, new = gait.transitions(c, 3)
  np.testing.assert_array_equal(at, [14])
  np.testing.assert_array_equal(new, [False])


def _scuffed_gait(rng, n_strides=12, dt=2.5e-4):
  """A contact trace with a bounce after every touchdown and 1-3 scuffs after every liftoff
  (each run 0.25-4 ms), and the true first-change dates of each event."""
  c, td, lo = [], [], []
  blip = lambda: int(rng.integers(1, 17))  # 0.25-4 ms in samples of 0.25 ms
  c += [False] * 200
  for _ in range(n_strides):
    td.append(len(c))
    c += [True] * blip() + [False] * blip()          # bounce at touchdown
    c += [True] * int(rng.integers(400, 800))        # stance, 100-200 ms
    lo.append(len(c))
    for _ in range(int(rng.integers(1, 4))):         # scuffs after liftoff
      c += [False] * blip() + [True] * blip()
    c += [False] * int(rng.integers(300, 600))       # swing, 75-150 ms
  return np.array(c, bool), np.array(td), np.array(lo)


def test_event_dates_do_not_move_with_the_debounce_between_5_and_20_ms():
  rng = np.random.default_rng(14)
  dt = 2.5e-4
  for _ in range(5):
    c, td, lo = _scuffed_gait(rng, dt=dt)
    for ms in (5, 8, 10, 15, 20):
      ev = gait.detect_events(c[:, None], int(round(ms * 1e-3 / dt)))
      np.testing.assert_array_equal(ev.touchdown[0], td)
      np.testing.assert_array_equal(ev.liftoff[0], lo)


def test_flickers_and_swing_clearance():
  dt = 1e-3
  t = np.arange(0, 3, dt)
  c = np.zeros((t.size, 2), bool)
  z = np.full((t.size, 2), 0.003)
  for k in range(9):
    a = 300 * k
    c[a:a + 150] = True
    z[a:a + 150] = 0.0007
  c[152:155, 0] = True  # one 3-sample scuff after the first liftoff of the left leg
  short, stances = gait.flickers(t, c, t_start=0.0, min_run=0.008)
  assert short.tolist() == [2, 0]  # the 2 ms gap before it and the 3 ms touch
  assert stances.tolist() == [8, 8]  # the first (cut-off) stance is left out
  z[2000:2010, 1] = 0.0012  # a dip in the middle of one right swing
  clr = gait.swing_clearance(t, c, z, radius=0.0007, t_start=0.0)
  np.testing.assert_allclose(clr[0], 0.0023, atol=1e-12)
  assert clr[1].min() == np.float64(0.0012) - 0.0007 and len(clr[1]) == 8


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
