"""Belt speeds of the split-belt protocol (core/protocol.py) in both relations of the split belts
to the tied speed (``protocol.split_speeds``), batched, from the spec and from a shipped sweep
(configs/carey.toml: the Carey lab's mouse protocol). Hand values; no rollout."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse import sweep as S
from mjx_mouse.config import spec as SP
from mjx_mouse.config.batch import BatchSpec, resolve_batch
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.core import params as P, protocol
from mjx_mouse.paths import CONFIGS_DIR, MODELS_DIR

CAREY = 15.0 / 7.0  # 22.5 / 10.5 m/min


def _speeds(p, t):
  return np.asarray(protocol.belt_speed(p, jnp.float32(t)))


@pytest.mark.parametrize("side", [protocol.LEFT, protocol.RIGHT])
def test_mean_at_base_puts_the_belts_around_the_tied_speed(side):
  """Tied 0.275 m/s, split 0.175 / 0.375 m/s (mean 0.275, ratio 15/7), tied again."""
  p = protocol.split_belt(0.275, CAREY, 300.0, 900.0, side, protocol.MEAN_AT_BASE)
  split = [0.375, 0.175] if side == protocol.LEFT else [0.175, 0.375]
  for t, want in [(0.0, [0.275] * 2), (299.9, [0.275] * 2), (300.0, split), (899.9, split),
                  (900.0, [0.275] * 2), (1500.0, [0.275] * 2)]:
    np.testing.assert_allclose(_speeds(p, t), want, rtol=1e-6, err_msg=f"t = {t}")
  slow, fast = protocol.slow_fast(p)
  assert int(fast) == side and int(slow) == 1 - side


@pytest.mark.parametrize("side", [protocol.LEFT, protocol.RIGHT])
def test_slow_at_base_keeps_the_slow_belt_at_the_tied_speed(side):
  p = protocol.split_belt(0.275, CAREY, 300.0, 900.0, side)  # the default
  split = np.where(np.arange(2) == side, 0.275 * CAREY, 0.275)  # 0.589 / 0.275 m/s
  np.testing.assert_allclose(_speeds(p, 600.0), split, rtol=1e-6)
  np.testing.assert_allclose(_speeds(p, 100.0), [0.275] * 2, rtol=1e-6)
  np.testing.assert_allclose(_speeds(p, 1000.0), [0.275] * 2, rtol=1e-6)


def test_the_default_gives_the_speeds_of_the_fast_belt_at_ratio_x_base_bit_for_bit():
  """The slow belt at the base speed, the fast at float32(ratio * base): every existing result
  keeps its belts exactly."""
  for base, ratio, side in [(0.1, 1.5, 1), (0.1, 1.7, 0), (0.15, 2.0, 1), (0.275, CAREY, 0)]:
    p = protocol.split_belt(base, ratio, 1.0, 2.0, side)
    b, q = np.float32(base), np.float32(ratio)
    for t in (0.5, 1.0, 1.5, 2.0):
      fast = q * b if 1.0 <= t < 2.0 else b
      want = np.where(np.arange(2) == side, fast, b).astype(np.float32)
      np.testing.assert_array_equal(_speeds(p, t), want)
  assert int(protocol.tied(0.1).split_speeds) == protocol.SLOW_AT_BASE


def test_a_tied_ratio_is_tied_in_either_mode():
  p = protocol.split_belt(0.2, 1.0, 1.0, 2.0, protocol.RIGHT, protocol.MEAN_AT_BASE)
  np.testing.assert_allclose(_speeds(p, 1.5), [0.2, 0.2], rtol=1e-7)


def test_belt_speed_batches_ratios_and_modes_under_vmap_and_jit():
  """One vmapped, jitted call over cells of different base speeds, ratios, modes and sides."""
  cells = [(0.1, 1.5, protocol.RIGHT, protocol.SLOW_AT_BASE, [0.1, 0.15]),
           (0.275, CAREY, protocol.RIGHT, protocol.MEAN_AT_BASE, [0.175, 0.375]),
           (0.3, 2.0, protocol.LEFT, protocol.MEAN_AT_BASE, [0.4, 0.2]),
           (0.3, 2.0, protocol.LEFT, protocol.SLOW_AT_BASE, [0.6, 0.3])]
  ps = [protocol.split_belt(b, q, 1.0, 3.0, s, m) for b, q, s, m, _ in cells]
  batch = jax.tree.map(lambda *x: jnp.stack(x), *ps)
  f = jax.jit(jax.vmap(protocol.belt_speed, in_axes=(0, None)))
  np.testing.assert_allclose(np.asarray(f(batch, jnp.float32(2.0))), [c[-1] for c in cells],
                             rtol=1e-6)
  np.testing.assert_allclose(np.asarray(f(batch, jnp.float32(3.0))),
                             [[c[0]] * 2 for c in cells], rtol=1e-6)  # tied again


def test_the_spec_names_the_mode_and_refuses_another_in_one_line():
  with pytest.raises(ConfigError) as e:
    SP.ProtocolSpec(split_speeds="mean")
  assert str(e.value) == ("protocol.split_speeds = 'mean': one of ['slow_at_base', "
                          "'mean_at_base']")
  spec = SP.RunSpec(protocol=SP.ProtocolSpec(base_speed_m_per_min=16.5, duration_s=4.0,
                                             ratio=CAREY, t_split_s=1.0, t_post_s=3.0,
                                             split_speeds="mean_at_base"))
  p = SP.resolve(spec).params.protocol
  assert int(p.split_speeds) == protocol.MEAN_AT_BASE
  np.testing.assert_allclose(_speeds(p, 2.0), [0.175, 0.375], rtol=1e-6)
  assert SP.RunSpec.from_dict(spec.to_dict()) == spec
  assert int(SP.resolve(SP.RunSpec()).params.protocol.split_speeds) == protocol.SLOW_AT_BASE


def test_a_batch_axis_of_the_mode_resolves_per_cell():
  """``protocol.split_speeds`` and ``protocol.ratio`` as axes: every row is its cell."""
  base = SP.RunSpec(protocol=SP.ProtocolSpec(base_speed_m_per_min=16.5, duration_s=4.0,
                                             t_split_s=1.0, t_post_s=3.0))
  b = BatchSpec(base, {"protocol.split_speeds": [0, 1], "protocol.ratio": [1.5, CAREY]})
  prot = resolve_batch(b).params.protocol
  np.testing.assert_array_equal(np.asarray(prot.split_speeds), [0, 0, 1, 1])
  got = np.asarray(jax.vmap(protocol.belt_speed, in_axes=(0, None))(
      jax.tree.map(jnp.asarray, prot), jnp.float32(2.0)))
  v = 16.5 / 60
  np.testing.assert_allclose(got, [[v, 1.5 * v], [v, CAREY * v], [2 * v / 2.5, 1.5 * 2 * v / 2.5],
                                   [0.175, 0.375]], rtol=1e-6)
  with pytest.raises(ConfigError, match=r"protocol.split_speeds = 2: must be an integer >= 0 "
                                        r"and <= 1"):
    BatchSpec(base, {"protocol.split_speeds": [2]})


def test_the_carey_preset_runs_the_labs_belts():
  """configs/carey.toml: tied 16.5 m/min for 5 min, split 10.5 / 22.5 m/min for 10 min, tied
  16.5 m/min for 10 min; cerebellum on, the 3-25 m/min controller."""
  cfg = S.load_config(CONFIGS_DIR / "carey.toml")
  pr = cfg.spec.protocol
  assert (pr.split_speeds, pr.t_split_s, pr.t_post_s, pr.duration_s) == (
      "mean_at_base", 300.0, 900.0, 1500.0)
  assert Path(cfg.spec.controller.file) == MODELS_DIR / "controllers" / "range_3_25_p7s15.toml"
  r = resolve_batch(cfg.batch, 0, 1).params
  p = jax.tree.map(lambda x: jnp.asarray(x[0]), r.protocol)
  assert bool(np.asarray(r.cerebellum.enabled)[0])
  per_min = lambda t: _speeds(p, t) * 60
  np.testing.assert_allclose(per_min(299.0), [16.5, 16.5], rtol=1e-6)
  np.testing.assert_allclose(per_min(600.0), [10.5, 22.5], rtol=1e-6)  # right belt fast
  np.testing.assert_allclose(per_min(1499.0), [16.5, 16.5], rtol=1e-6)
