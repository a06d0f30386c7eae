"""Online gait-event recorder: debounce, back-dated events, fixed buffers, Appendix A."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse.core import recorder

from mjx_mouse.analysis import gait

DT = 1e-3


def _record(contacts, toe_x, n_debounce=3, k=8):
  def body(s, inp):
    i, c, x = inp
    s, td, lo = recorder.step(s, c, i * DT, x, n_debounce)
    return s, (td, lo)

  n = len(contacts)
  xs = (jnp.arange(n, dtype=jnp.float32), jnp.asarray(contacts, bool), jnp.asarray(toe_x, jnp.float32))
  return jax.lax.scan(body, recorder.init(k), xs)


def test_debounced_events_are_back_dated():
  c = np.zeros((60, 2), bool)
  c[10:30, 0] = True
  c[12, 0] = False  # a 1-step bounce right after touchdown is ignored
  c[40:50, 0] = True
  x = np.tile(np.arange(60, dtype=float)[:, None] * 1e-3, (1, 2))
  state, (td, lo) = _record(c, x)
  assert int(state.n_td[0]) == 2 and int(state.n_lo[0]) == 2 and int(state.n_td[1]) == 0
  np.testing.assert_allclose(np.asarray(state.td_t[0, :2]), [10 * DT, 40 * DT], atol=1e-7)
  np.testing.assert_allclose(np.asarray(state.lo_t[0, :2]), [30 * DT, 50 * DT], atol=1e-7)
  np.testing.assert_allclose(np.asarray(state.td_x[0, :2]), [0.010, 0.040], atol=1e-7)
  np.testing.assert_allclose(np.asarray(state.lo_x[0, :2]), [0.030, 0.050], atol=1e-7)
  # confirmed once contact has persisted 3 consecutive steps (after the bounce: 13, 14, 15)
  assert np.flatnonzero(np.asarray(td)[:, 0]).tolist() == [15, 42]
  assert not bool(state.overflow)


@pytest.mark.slow
def test_online_events_match_offline_detection_and_ignore_the_debounce():
  """Bounces and scuffs of 0.25-4 ms around each event (0.25 ms steps); debounces of 5 to 20 ms
  date every event at its first contact change, as gait.detect_events does offline."""
  import test_gait_events as tge
  rng = np.random.default_rng(3)
  c1, td, lo = tge._scuffed_gait(rng, n_strides=6)
  c = np.stack([c1, np.zeros_like(c1)], 1)
  x = np.zeros(c.shape)
  for n in (20, 32, 40, 60, 80):  # 5 to 20 ms in steps of 0.25 ms (times below in steps)
    state, _ = _record(c, x, n_debounce=n, k=16)
    np.testing.assert_array_equal(np.asarray(state.td_t[0, :len(td)]), td.astype(np.float32) * DT)
    np.testing.assert_array_equal(np.asarray(state.lo_t[0, :len(lo)]), lo.astype(np.float32) * DT)
    ev = gait.detect_events(c, n)
    np.testing.assert_array_equal(ev.touchdown[0], td)
    np.testing.assert_array_equal(ev.liftoff[0], lo)


def test_buffer_overflow_is_flagged():
  c = np.zeros((200, 2), bool)
  for k in range(10):
    c[20 * k:20 * k + 10, 0] = True
  state, _ = _record(c, np.zeros((200, 2)), k=4)
  assert bool(state.overflow) and int(state.n_td[0]) == 10
  assert np.all(np.isfinite(np.asarray(state.td_t[0])))


def test_appendix_a_on_a_hand_made_stride_sequence():
  """Two legs, two strides each, with hand-computed parameters; leg 1 misses a touchdown."""
  nan = math.nan
  #              leg 0 (slow)            leg 1 (fast)
  td_t = np.array([[0.00, 0.40, nan], [0.22, 0.85, nan]])
  lo_t = np.array([[0.30, 0.70, nan], [0.50, 1.10, nan]])
  td_x = np.array([[0.010, 0.011, nan], [0.012, 0.013, nan]])
  lo_x = np.array([[-0.012, -0.010, nan], [-0.015, -0.014, nan]])
  td_xo = np.array([[-0.008, -0.009, nan], [-0.004, -0.006, nan]])
  z = np.zeros((2, 3))
  s = gait.stride_parameters(td_t, td_x, td_xo, lo_t, lo_x, z, z, z)
  np.testing.assert_allclose(s["stance_time"][:, :2], [[0.30, 0.30], [0.28, 0.25]])
  np.testing.assert_allclose(s["stance_length"][:, :2], [[0.022, 0.021], [0.027, 0.027]])
  np.testing.assert_allclose(s["step_length"][:, :2], [[0.018, 0.020], [0.016, 0.019]])
  # step time: own TD minus the latest TD of the other leg before it
  assert math.isnan(s["step_time"][0, 0])
  np.testing.assert_allclose(s["step_time"][0, 1], 0.40 - 0.22)
  np.testing.assert_allclose(s["step_time"][1, :2], [0.22 - 0.00, 0.85 - 0.40])
  # DS ending with this leg's liftoff = LO_self - next TD of the other leg within the stride
  np.testing.assert_allclose(s["double_support"][0, 0], 0.30 - 0.22)
  np.testing.assert_allclose(s["double_support"][1, 0], 0.50 - 0.40)
  # leg 0's second stance: leg 1 lands at 0.85, after leg 0's liftoff at 0.70 -> negative DS
  np.testing.assert_allclose(s["double_support"][0, 1], 0.70 - 0.85)
  # leg 1's second stance: leg 0 never lands again (missing touchdown) -> NaN, not a wrong pair
  assert math.isnan(s["double_support"][1, 1])
  assert np.all(np.isnan(s["stance_time"][:, 2]))


def test_strides_within_tolerance():
  e = np.array([0.04, 0.03, 0.01, 0.0015, 0.003, 0.001, 0.001, 0.0, -0.001, 0.0015, 0.001])
  assert gait.strides_within(e, tol=0.002, run=5) == 5.0
  assert math.isnan(gait.strides_within(np.full(10, 0.01)))
