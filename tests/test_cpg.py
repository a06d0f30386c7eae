"""CPG: oscillator frequency, anti-phase locking, pulses and the phase reset."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse.core import cpg


def _run(params, phase0, t, dt=1e-3, hip=None, reset=False):
  state = cpg.init(params, jnp.asarray(phase0, jnp.float32), jnp.zeros(2))
  n = int(round(t / dt))
  hip = jnp.zeros((n, 2)) if hip is None else hip

  def body(s, h):
    s = cpg.step(params, s, h, dt, reset)
    return s, (s.phase, s.reset)

  return jax.lax.scan(body, state, hip)


@pytest.mark.slow
def test_uncoupled_oscillators_run_at_omega(default):
  p = default[0].cpg._replace(k_phi=jnp.float32(0.0))
  dt, n = 1e-3, 1000
  state = cpg.init(p, jnp.array([0.1, 2.0]), jnp.zeros(2))
  unwrapped = np.zeros(2)
  for _ in range(n):
    new = cpg.step(p, state, jnp.zeros(2), dt, False)
    unwrapped += np.mod(np.asarray(new.phase - state.phase), 2 * math.pi)
    state = new
  np.testing.assert_allclose(unwrapped / (n * dt), float(p.omega), rtol=1e-4)


def test_coupled_oscillators_lock_to_antiphase(default):
  p = default[0].cpg
  rng = np.random.default_rng(0)
  for _ in range(10):
    phase0 = rng.uniform(0, 2 * math.pi, 2)
    if abs(cpg.wrap(jnp.float32(phase0[0] - phase0[1]))) < 0.05:
      continue  # the in-phase state is an (unstable) equilibrium
    state, _ = _run(p, phase0, t=2.0)
    diff = float(jnp.mod(state.phase[0] - state.phase[1], 2 * math.pi))
    assert abs(diff - math.pi) < 1e-3


def test_smooth_pulse_converges_to_rectangular():
  phase = jnp.linspace(0, 2 * math.pi, 20001)[:-1]
  onset, dur = jnp.array([5.5]), jnp.array([1.6])  # wraps through 0
  rect = np.asarray(cpg.pulses_rect(phase, onset, dur))
  errs = [float(np.mean(np.abs(np.asarray(cpg.pulses_smooth(phase, onset, dur, w)) - rect)))
          for w in (0.2, 0.05, 0.01, 0.002)]
  assert all(a > b for a, b in zip(errs, errs[1:]))
  assert errs[-1] < 1e-3
  # continuity across the 2 pi wrap
  s = cpg.pulses_smooth(jnp.array([1e-6, 2 * math.pi - 1e-6]), onset, dur, 0.05)
  assert abs(float(s[0, 0] - s[1, 0])) < 1e-4


def test_rectangular_pulse_window():
  got = cpg.pulses_rect(jnp.array([0.9, 1.0, 2.0, 2.6, 2.7]), jnp.array([1.0]), jnp.array([1.6]))
  np.testing.assert_array_equal(np.asarray(got)[:, 0], [0, 1, 1, 1, 0])


def test_cerebellar_shift_moves_flexion_end_and_e1_onset(default):
  p = default[0].cpg
  on, du = cpg.pulse_onsets_durations(p, jnp.array([0.2, -0.1]))
  np.testing.assert_allclose(np.asarray(du[:, 0] - p.duration[0]), [0.2, -0.1], atol=1e-6)
  np.testing.assert_allclose(np.asarray(on[:, 1] - p.onset[1]), [0.2, -0.1], atol=1e-6)
  np.testing.assert_allclose(np.asarray(on[:, 0] + du[:, 0] - on[:, 1]),
                             float(p.onset[0] + p.duration[0] - p.onset[1]), atol=1e-6)


def test_phase_reset_fires_once_on_downward_crossing_in_window(default):
  p = default[0].cpg._replace(k_phi=jnp.float32(0.0), omega=jnp.float32(0.0),
                              hip_threshold=jnp.float32(0.2), reset_phase=jnp.float32(0.0),
                              reset_window=jnp.array([3.0, 2 * math.pi]))
  # leg 0 in the window, leg 1 outside it; hip goes 0.5 -> 0.1 -> 0.5 -> 0.1
  hip = jnp.array([[0.5, 0.5], [0.1, 0.1], [0.05, 0.05], [0.5, 0.5], [0.1, 0.1]])
  state, (phase, fired) = _run(p, [4.0, 1.0], t=5e-3, hip=hip, reset=True)
  fired = np.asarray(fired)
  np.testing.assert_array_equal(fired[:, 1], False)            # outside the window
  np.testing.assert_array_equal(fired[:, 0], [0, 1, 0, 0, 0])  # once; then the phase is 0,
  assert float(phase[-1, 0]) == 0.0                            # outside the window again
  _, (_, fired_off) = _run(p, [4.0, 1.0], t=5e-3, hip=hip, reset=False)
  assert not np.any(np.asarray(fired_off))


def test_stance_hold_waits_at_the_window_end_until_the_hip_extends(default):
  """With stance_hold the phase stops at the window's end while the hip stays flexed, resets on
  the level hip < threshold (also when it was already extended on entering the window), and
  without it the phase runs on through the wrap."""
  p = default[0].cpg._replace(k_phi=jnp.float32(0.0), omega=jnp.float32(10.0),
                              hip_threshold=jnp.float32(0.2), reset_phase=jnp.float32(0.0),
                              reset_window=jnp.array([4.0, 6.0]), stance_hold=jnp.asarray(True))
  dt = 1e-3
  n = 400
  hip = np.full((n, 2), 0.5, np.float32)
  hip[300:, 0] = 0.1   # leg 0: hip extends at step 300, long after reaching the window end
  hip[:, 1] = 0.1      # leg 1: hip extended all along (never a downward crossing)
  state, (phase, fired) = _run(p, [5.0, 3.5], t=n * dt, dt=dt, hip=jnp.asarray(hip), reset=True)
  phase, fired = np.asarray(phase), np.asarray(fired)
  # leg 0 reaches 6.0 after 100 steps and waits there until the hip extends
  np.testing.assert_allclose(phase[150:300, 0], 6.0, atol=1e-6)
  assert np.flatnonzero(fired[:, 0]).tolist() == [300]
  # leg 1 resets as soon as it enters the window (3.5 + 10 rad/s * 0.05 s = 4.0)
  first = int(np.flatnonzero(fired[:, 1])[0])
  assert abs(3.5 + 10.0 * (first + 1) * dt - 4.0) <= 10.0 * dt
  # without the hold: the edge-triggered reset never fires for leg 1 and leg 0 wraps
  q = p._replace(stance_hold=jnp.asarray(False))
  _, (phase_q, fired_q) = _run(q, [5.0, 3.5], t=n * dt, dt=dt, hip=jnp.asarray(hip), reset=True)
  assert not np.any(np.asarray(fired_q)[:, 1])
  assert float(np.asarray(phase_q)[200, 0]) < 1.0  # 5.0 + 2.0 rad wrapped past 2 pi
  # with the reflex off there is no hold either
  _, (phase_off, fired_off) = _run(p, [5.0, 3.5], t=n * dt, dt=dt, hip=jnp.asarray(hip), reset=False)
  assert not np.any(np.asarray(fired_off)) and float(np.asarray(phase_off)[200, 0]) < 1.0


def test_stance_hold_needs_a_window_below_two_pi(tmp_path):
  from mjx_mouse.core import params as P
  from mjx_mouse.core.model import MODELS_DIR
  text = (MODELS_DIR / "controller.toml").read_text()
  import re
  text = re.sub(r"^stance_hold = .*\n", "", text, flags=re.M)
  text = re.sub(r"^reset_window = .*$", "reset_window = [4.0, 6.2832]\nstance_hold = true", text,
                flags=re.M)
  f = tmp_path / "c.toml"
  f.write_text(text)
  names = ("PMA", "CF", "SM", "POP", "RF", "TA", "SOL", "LG")
  import pytest
  with pytest.raises(ValueError, match="stance_hold needs"):
    P.load_controller(f, names)
