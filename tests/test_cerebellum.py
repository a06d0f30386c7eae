"""Cerebellar module: DS estimate on hand-made contact sequences, learning-rule signs.

Contacts go through the online recorder (debounce of 1 step, so events are exact) and then
the cerebellum, as in the rollout.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse.core import cerebellum as cb
from mjx_mouse.core import recorder

DT = 1e-3
SLOW, FAST = 0, 1


def _run(contacts, alpha=0.0, enabled=False, signed=False, y0=None):
  p = cb.CerebellumParams(alpha=jnp.float32(alpha), enabled=jnp.asarray(enabled),
                          y_max=jnp.float32(1.0), signed=jnp.asarray(signed),
                          y0=None if y0 is None else jnp.asarray(y0, jnp.float32))

  def body(carry, inp):
    rec, s = carry
    i, c = inp
    rec, td, lo = recorder.step(rec, c, i * DT, jnp.zeros(2), 1)
    s, _ = cb.step(p, s, lo, td, rec.last_td, rec.last_lo, jnp.int32(SLOW), jnp.int32(FAST))
    return (rec, s), (lo, s.ds, s.e_t, s.y)

  c = jnp.asarray(contacts, bool)
  (_, state), out = jax.lax.scan(body, (recorder.init(8), cb.init(p)),
                                 (jnp.arange(len(c), dtype=jnp.float32), c))
  return state, out


def _sequence(segments):
  """[(n_steps, slow_contact, fast_contact), ...] -> (T, 2) bool."""
  return np.concatenate([np.tile([s, f], (n, 1)) for n, s, f in segments]).astype(bool)


def test_double_support_durations():
  # slow stance with the fast foot landing: DS that ends with the slow liftoff lasts 30 steps;
  # then the fast leg stands alone, the slow lands, DS of 12 steps ends with the fast liftoff.
  seq = _sequence([(20, 1, 0), (30, 1, 1), (40, 0, 1), (12, 1, 1), (25, 1, 0)])
  state, (lo, ds, e, _) = _run(seq)
  lo = np.asarray(lo)
  assert np.flatnonzero(lo[:, SLOW]).tolist() == [50]
  assert np.flatnonzero(lo[:, FAST]).tolist() == [102]
  np.testing.assert_allclose(np.asarray(state.ds), [30 * DT, 12 * DT], atol=1e-6)
  np.testing.assert_allclose(float(state.e_t), 30 * DT - 12 * DT, atol=1e-6)


def test_liftoff_without_double_support_gives_zero():
  # the fast leg lifts off while the slow foot is in the air: no fast DS period (as at 2.0x)
  seq = _sequence([(10, 1, 1), (10, 0, 1), (10, 0, 0), (10, 1, 0), (5, 1, 1), (5, 0, 1)])
  state, _ = _run(seq)
  np.testing.assert_allclose(np.asarray(state.ds), [5 * DT, 0.0], atol=1e-6)
  assert np.asarray(state.have_ds).all()


def test_double_support_formula():
  """The other leg landed at 0.30 during this leg's stance (from 0.10), liftoff at 0.42."""
  lo = jnp.array([True, False])
  ds, pend = cb.double_support(lo, jnp.array([0.10, 0.30]), jnp.array([0.42, 0.05]))
  np.testing.assert_allclose(np.asarray(ds), [0.12, 0.0], atol=1e-7)
  assert not np.any(np.asarray(pend))
  # the other leg lifted off at 0.35, before this liftoff, and is in the air: no double support
  # (clipped), or pending until it lands (signed)
  ds, pend = cb.double_support(lo, jnp.array([0.10, 0.30]), jnp.array([0.42, 0.35]))
  np.testing.assert_allclose(np.asarray(ds), [0.0, 0.0], atol=1e-7)
  assert not np.any(np.asarray(pend))
  ds, pend = cb.double_support(lo, jnp.array([0.10, 0.30]), jnp.array([0.42, 0.35]), True)
  assert np.asarray(pend).tolist() == [True, False]
  # the other leg's touchdown at 0.45 was confirmed before this liftoff at 0.42: DS = -0.03
  ds, pend = cb.double_support(lo, jnp.array([0.10, 0.45]), jnp.array([0.42, 0.35]), True)
  np.testing.assert_allclose(np.asarray(ds), [-0.03, 0.0], atol=1e-7)
  assert not np.any(np.asarray(pend))


def test_signed_double_support_is_negative_gap():
  # the fast leg lifts off at step 20, the slow foot lands at step 30: signed DS_f = -10 steps,
  # completed at the slow touchdown; the clipped variant gives 0 at the liftoff
  seq = _sequence([(10, 1, 1), (10, 0, 1), (10, 0, 0), (10, 1, 0), (5, 1, 1), (5, 0, 1)])
  state, (_, ds, _, _) = _run(seq, signed=True)
  np.testing.assert_allclose(np.asarray(state.ds), [5 * DT, -10 * DT], atol=1e-6)
  ds = np.asarray(ds)
  assert ds[29, FAST] == 0.0 and abs(ds[30, FAST] + 10 * DT) < 1e-6  # pending until step 30
  state, _ = _run(seq, signed=False)
  np.testing.assert_allclose(np.asarray(state.ds), [5 * DT, 0.0], atol=1e-6)


def test_learning_rule_signs():
  """e_t > 0 (slow DS longer): the fast leg's y grows, the slow leg's shrinks, mirror-symmetric."""
  y = cb.update(jnp.zeros(2), jnp.float32(0.01), jnp.float32(2.0), jnp.int32(SLOW),
                jnp.int32(FAST), jnp.float32(1.0))
  np.testing.assert_allclose(np.asarray(y), [-0.02, 0.02], atol=1e-7)
  y = cb.update(jnp.array([0.9, -0.9]), jnp.float32(-1.0), jnp.float32(1.0), jnp.int32(SLOW),
                jnp.int32(FAST), jnp.float32(1.0))
  np.testing.assert_allclose(np.asarray(y), [1.0, -1.0])  # clipped at y_max


def test_updates_only_at_ds_ends_when_enabled():
  seq = _sequence([(20, 1, 0), (30, 1, 1), (40, 0, 1), (12, 1, 1), (25, 1, 0)] * 2)
  _, (lo, _, e, y) = _run(seq, alpha=1.0, enabled=True)
  y, lo = np.asarray(y), np.asarray(lo)
  changed = np.flatnonzero(np.any(np.diff(y, axis=0) != 0, axis=1)) + 1
  ends = np.flatnonzero(lo.any(axis=1))
  assert set(changed) <= set(ends) and len(changed) >= 2
  assert np.all(y[:, FAST] >= 0) and np.allclose(y[:, SLOW], -y[:, FAST])
  _, (_, _, _, y_off) = _run(seq, alpha=1.0, enabled=False)
  assert not np.any(np.asarray(y_off))


@pytest.mark.parametrize("alpha", [0.5, 2.0])
def test_error_of_latest_values(alpha):
  seq = _sequence([(5, 1, 1), (10, 0, 1), (7, 1, 1), (9, 1, 0), (3, 1, 1), (4, 0, 1)])
  state, _ = _run(seq, alpha=alpha, enabled=True)
  np.testing.assert_allclose(np.asarray(state.ds), [3 * DT, 7 * DT], atol=1e-6)


def test_saturating_teaching_signal():
  """e_max tanh(e / e_max): hand values; linear for small errors; bounded; inf = paper's rule."""
  e = jnp.array([0.005, -0.005, 0.1, 1e-5])
  np.testing.assert_allclose(cb.teaching_signal(e, jnp.float32(0.01)),
                             [0.0046211716, -0.0046211716, 0.0099999959, 9.9999997e-06],
                             rtol=1e-5)
  np.testing.assert_array_equal(cb.teaching_signal(e, jnp.float32(jnp.inf)), e)
  # in the update: a huge error moves y by at most alpha e_max, with the rule's signs
  y = cb.update(jnp.zeros(2), jnp.float32(0.5), jnp.float32(0.3), jnp.int32(SLOW),
                jnp.int32(FAST), jnp.float32(1.0), jnp.float32(0.01))
  np.testing.assert_allclose(y, [-0.003, 0.003], rtol=1e-5)


def test_initial_output_y0_from_the_controller_file(tmp_path):
  """[learning] y0 (e.g. tune's knob.y) is the initial y, clipped to y_max; absent -> 0."""
  from mjx_mouse.core import model, params as P
  import re
  src = re.sub(r"^y0 = .*\n", "", (model.MODELS_DIR / "controller.toml").read_text(), flags=re.M)
  base, _ = P.default_params()
  np.testing.assert_array_equal(cb.init(base.cerebellum).y, [0.0, 0.0])
  f = tmp_path / "c.toml"
  f.write_text(src.replace("[learning]\n", "[learning]\ny0 = [-0.25, 1.5]\n"))
  p, _ = P.default_params(controller_file=f)
  np.testing.assert_allclose(p.cerebellum.y0, [-0.25, 1.5])
  np.testing.assert_allclose(cb.init(p.cerebellum).y, [-0.25, 1.0])  # y_max = 1
  # held when learning is off; the start of learning when it is on
  seq = _sequence([(20, 1, 1), (10, 1, 0), (20, 1, 1), (10, 0, 1), (5, 1, 1), (10, 1, 0)])
  s, _ = _run(seq, alpha=0.5, y0=[-0.25, 0.5])
  np.testing.assert_array_equal(s.y, np.float32([-0.25, 0.5]))
  s, _ = _run(seq, alpha=0.5, enabled=True, y0=[-0.25, 0.5])
  assert int(s.n_updates) >= 1 and not np.allclose(s.y, [-0.25, 0.5])
  np.testing.assert_allclose(np.asarray(s.y).sum(), 0.25, atol=1e-6)  # updates are +/- pairs
