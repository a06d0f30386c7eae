"""The cerebellum's spatial channel (core/cerebellum.py): the step-length error on hand-made
contact and toe sequences, the update rule against hand values and its signs, retention, its
independence from the temporal channel (also under vmap), and its config keys."""

import functools
import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse.config import batch as BA
from mjx_mouse.config import parameter_files as PF
from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.core import cerebellum as cb
from mjx_mouse.core import params as P
from mjx_mouse.core import recorder
from mjx_mouse.core import rollout as R
from mjx_mouse.paths import MODELS_DIR

DT = 1e-3
SLOW, FAST = jnp.int32(0), jnp.int32(1)


def _params(**kw):
  base = dict(alpha=jnp.float32(0.5), enabled=jnp.asarray(True), y_max=jnp.float32(1.0),
              signed=jnp.asarray(True))
  base.update({k: jnp.asarray(v, jnp.float32) if isinstance(v, float) else jnp.asarray(v)
               for k, v in kw.items()})
  return cb.CerebellumParams(**base)


def test_update_hand_values_and_signs():
  """y_s <- a_s y_s -/+ alpha_s e_s: a_s = 0.9, alpha_s = 2 rad/m, e_s = 3 mm."""
  p = _params(spatial_alpha=2.0, spatial_retention=0.9)
  y = jnp.array([-0.01, 0.02])
  np.testing.assert_allclose(cb.spatial_update(p, y, jnp.float32(0.003), SLOW, FAST),
                             [0.9 * -0.01 - 0.006, 0.9 * 0.02 + 0.006], rtol=1e-6)
  # the right leg slow: the signs follow the belts, not the sides
  np.testing.assert_allclose(cb.spatial_update(p, y, jnp.float32(0.003), FAST, SLOW),
                             [0.9 * -0.01 + 0.006, 0.9 * 0.02 - 0.006], rtol=1e-6)
  # clipped to +/- y_max
  np.testing.assert_allclose(cb.spatial_update(p, y, jnp.float32(1.0), SLOW, FAST),
                             [-1.0, 1.0])


def test_retention_decays_toward_zero():
  p = _params(spatial_alpha=2.0, spatial_retention=0.5)
  y = jnp.array([0.4, -0.2])
  for _ in range(3):
    y = cb.spatial_update(p, y, jnp.float32(0.0), SLOW, FAST)
  np.testing.assert_allclose(y, [0.05, -0.025], rtol=1e-6)
  # no forgetting with a_s = 1
  p1 = _params(spatial_alpha=2.0, spatial_retention=1.0)
  np.testing.assert_array_equal(cb.spatial_update(p1, y, jnp.float32(0.0), SLOW, FAST), y)


def _sequence(segments):
  """[(n_steps, slow_contact, fast_contact, slow_x, fast_x), ...] -> contacts (T, 2) bool and
  toe x (T, 2) m."""
  c = np.concatenate([np.tile([s, f], (n, 1)) for n, s, f, *_ in segments]).astype(bool)
  x = np.concatenate([np.tile([xs, xf], (n, 1)) for n, _, _, xs, xf in segments])
  return c, x.astype(np.float32)


# the fast foot lands first (its step: 8 - (-2) = 10 mm; no slow step yet); the slow foot lands
# (its step: 10 - (-5) = 15 mm); the fast foot lifts off and lands again (12 - 0 = 12 mm); the
# slow foot lifts off
STRIDES = [(20, 0, 1, -0.002, 0.008), (10, 1, 1, 0.010, -0.005), (20, 1, 0, 0.004, 0.0),
           (10, 1, 1, 0.0, 0.012), (5, 0, 1, 0.0, 0.0)]


def _run(p, segments=STRIDES):
  def body(carry, inp):
    rec, s = carry
    i, c, x = inp
    rec, td, lo = recorder.step(rec, c, i * DT, x, 1)
    s, _ = cb.step(p, s, lo, td, rec.last_td, rec.last_lo, SLOW, FAST)
    s = cb.spatial_step(p, s, td, recorder.event_toe_x(rec), SLOW, FAST)
    return (rec, s), (td, s.e_s, s.y_spatial)

  c, x = _sequence(segments)
  (_, state), out = jax.lax.scan(body, (recorder.init(8), cb.init(p)),
                                 (jnp.arange(len(c), dtype=jnp.float32), jnp.asarray(c),
                                  jnp.asarray(x)))
  return state, out


def test_step_lengths_error_and_one_update_per_stride():
  """Steps at the touchdowns (m): fast 10 mm (no slow step yet: no update), slow 15 mm, fast
  12 mm: one update at the fast touchdown with e_s = 15 - 12 = 3 mm."""
  p = _params(spatial_alpha=2.0)
  state, (td, e_s, y_s) = _run(p)
  td = np.asarray(td)
  assert np.flatnonzero(td[:, 1]).tolist() == [0, 50]  # fast touchdowns
  assert np.flatnonzero(td[:, 0]).tolist() == [20]
  np.testing.assert_allclose(np.asarray(state.step_length), [0.015, 0.012], atol=1e-7)
  np.testing.assert_allclose(float(state.e_s), 0.003, atol=1e-7)
  assert int(state.n_spatial) == 1
  np.testing.assert_allclose(np.asarray(state.y_spatial), [-0.006, 0.006], atol=1e-7)
  # no update at the first fast touchdown, nor at the slow one
  np.testing.assert_array_equal(np.asarray(y_s)[:50], 0.0)


def test_off_by_rate_or_switch_and_independent_of_the_temporal_channel():
  """spatial_alpha = 0 or learning off: y_s stays exactly 0 (e_s is still measured); the
  temporal channel's state is the same whatever the spatial channel does."""
  on, _ = _run(_params(spatial_alpha=2.0))
  for p in (_params(spatial_alpha=0.0, spatial_retention=0.5),
            _params(spatial_alpha=2.0, enabled=False)):
    off, (_, _, y_s) = _run(p)
    np.testing.assert_array_equal(np.asarray(y_s), 0.0)
    assert int(off.n_spatial) == 0 and float(off.e_s) == pytest.approx(0.003, abs=1e-7)
  off, _ = _run(_params(spatial_alpha=0.0))
  for f in ("ds", "e_t", "y", "x", "n_updates", "period"):
    np.testing.assert_array_equal(np.asarray(getattr(on, f)), np.asarray(getattr(off, f)), f)


def test_vmapped_cells_differ_only_in_the_spatial_output():
  """Two cells of one vmapped batch with spatial rates 0 and 5 rad/m: the same error and
  temporal state; y_s differs by the rate alone."""
  ps = jax.tree.map(lambda a, b: jnp.stack([a, b]), _params(spatial_alpha=0.0),
                    _params(spatial_alpha=5.0))
  state, _ = jax.vmap(_run)(ps)
  for f in ("ds", "e_t", "y", "x", "e_s", "step_length"):
    a = np.asarray(getattr(state, f))
    np.testing.assert_array_equal(a[0], a[1], f)
  np.testing.assert_array_equal(np.asarray(state.y_spatial[0]), [0.0, 0.0])
  np.testing.assert_allclose(np.asarray(state.y_spatial[1]), [-0.015, 0.015], atol=1e-7)


def test_config_keys_resolve_and_default_is_off(tmp_path):
  base = SP.resolve(SP.RunSpec()).params.cerebellum
  assert float(base.spatial_alpha) == 0.0 and float(base.spatial_retention) == 1.0
  c = SP.resolve(SP.RunSpec(learning=SP.LearningSpec(spatial_alpha=3.0, spatial_retention=0.99,
                                                     rule="two_rate"))).params.cerebellum
  assert float(c.spatial_alpha) == 3.0 and float(c.spatial_retention) == pytest.approx(0.99)
  # a controller file's [learning] keys, kept by a named (temporal) rule
  text = (MODELS_DIR / "controller.toml").read_text().replace(
      "e_max = 0.01", "e_max = 0.01\nspatial_alpha = 4.0\nspatial_retention = 0.9")
  f = tmp_path / "controller.toml"
  f.write_text(text)
  c = SP.resolve(SP.RunSpec(controller=SP.ControllerSpec(file=str(f)),
                            learning=SP.LearningSpec(rule="linear"))).params.cerebellum
  assert float(c.spatial_alpha) == 4.0 and float(c.spatial_retention) == pytest.approx(0.9)
  # a sweep axis: one rate per cell
  batch = BA.BatchSpec(axes={"cerebellum.spatial_alpha": (0.0, 2.5)})
  np.testing.assert_array_equal(np.asarray(BA.resolve_batch(batch).params.cerebellum.spatial_alpha),
                                [0.0, 2.5])
  # the controller text writes the keys that differ from the off channel, and reads back
  p, _ = P.default_params(controller_file=f)
  assert "spatial_alpha = 4" in P.controller_text(p, ("PMA",), [], {}, SP.resolve(SP.RunSpec()).sim)


@pytest.mark.parametrize("make, message", [
    (lambda: SP.LearningSpec(spatial_alpha=-1.0),
     "learning.spatial_alpha = -1.0: must be >= 0 and <= 1000 rad/m"),
    (lambda: SP.LearningSpec(spatial_alpha=float("nan")), "learning.spatial_alpha = nan: must be"),
    (lambda: SP.LearningSpec(spatial_retention=0.0),
     "learning.spatial_retention = 0.0: must be > 0 and <= 1"),
    (lambda: BA.BatchSpec(axes={"cerebellum.spatial_retention": (1.5,)}),
     "cerebellum.spatial_retention = 1.5: must be > 0 and <= 1"),
])
def test_bad_values_are_one_line(make, message):
  with pytest.raises(ConfigError) as e:
    make()
  assert message in str(e.value) and "\n" not in str(e.value)


def test_bad_controller_file_value_is_one_line(tmp_path):
  f = tmp_path / "controller.toml"
  f.write_text((MODELS_DIR / "controller.toml").read_text().replace(
      "e_max = 0.01", "e_max = 0.01\nspatial_alpha = -2"))
  names = PF.check_muscles(MODELS_DIR / "muscles.toml")
  with pytest.raises(ConfigError) as e:
    PF.check_controller(f, names)
  assert "learning.spatial_alpha = -2: must be >= 0 and <= 1000 rad/m" in str(e.value)
  assert "\n" not in str(e.value)


def test_the_config_reference_sees_the_channel_switched_on():
  """tests/data/make_config_reference.py leaves the spatial leaves and fields out only at the
  channel's off values: a config that switches it on differs from the reference."""
  path = Path(__file__).parent / "data" / "make_config_reference.py"
  spec = importlib.util.spec_from_file_location("make_config_reference", path)
  make = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(make)
  base = SP.RunSpec()
  on = SP.RunSpec(learning=SP.LearningSpec(spatial_alpha=2.0))
  assert make.resolved_sha(on) != make.resolved_sha(base)
  assert make.spec_dict(on)["learning"]["spatial_alpha"] == 2.0
  assert "spatial_alpha" not in make.spec_dict(base)["learning"]


@pytest.mark.slow
def test_in_the_closed_loop_the_channel_moves_the_thresholds_and_evens_the_steps():
  """A 1.5x split (1-4 s, default controller, learning on), vmapped over spatial_alpha 0 and
  5 rad/m: without the channel y_s stays exactly 0 and the steps stay uneven (the slow leg's
  longer); with it the fast leg's threshold rises, the slow leg's falls and the step-length
  asymmetry is smaller."""
  base = SP.RunSpec(protocol=SP.ProtocolSpec(duration_s=4.0, ratio=1.5, t_split_s=1.0,
                                             t_post_s=4.0),
                    learning=SP.LearningSpec(enabled=True), sim=SP.SimSpec(max_strides=32))
  batch = BA.BatchSpec(base=base, axes={"cerebellum.spatial_alpha": (0.0, 5.0)})
  params = BA.resolve_batch(batch).params
  r = SP.resolve(base)
  s, _ = jax.jit(jax.vmap(functools.partial(R.rollout, r.hindlimb, r.sim)))(params)
  c = s.cerebellum
  slow, fast = 0, 1  # fast_side right
  assert bool(np.all(np.asarray(s.finite)))
  np.testing.assert_array_equal(np.asarray(c.y_spatial[0]), [0.0, 0.0])
  assert int(c.n_spatial[0]) == 0 and int(c.n_spatial[1]) > 5
  assert float(c.y_spatial[1, fast]) > 0 > float(c.y_spatial[1, slow])
  assert float(c.e_s[0]) > 0.005  # m: uneven steps without the channel
  assert abs(float(c.e_s[1])) < 0.2 * float(c.e_s[0])
  # the recorder keeps y_s per stride (written at each liftoff): 0 without the channel, with it
  # the fast leg's last recorded value above 0 and the slow leg's below
  ys = np.asarray(s.recorder.y_spatial)  # (cells, legs, strides)
  rec0 = ys[0][np.isfinite(ys[0])]
  assert rec0.size > 10 and np.all(rec0 == 0.0)
  last = [ys[1, leg][np.isfinite(ys[1, leg])][-1] for leg in (slow, fast)]
  assert last[1] > 0 > last[0]
