"""Split-belt protocol: belt speeds as a pure function of time, and the period labels.

Tied baseline at ``base_speed`` until ``t_split``; split until ``t_post``; tied
post-adaptation at ``base_speed`` to the end. In the split the belt on ``fast_side`` runs
``ratio`` times as fast as the other, and ``split_speeds`` says how the two relate to the tied
speed: :data:`SLOW_AT_BASE` (the slow belt stays at ``base_speed``, the fast one runs at
``ratio * base_speed``) or :data:`MEAN_AT_BASE` (the two belts' mean is ``base_speed``: slow
``2 base_speed / (1 + ratio)``, fast ``ratio`` times that; the Carey lab's mouse protocol).
A tied trial is ``ratio = 1``. Speeds in m/s, times in s.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

LEFT, RIGHT = 0, 1
SLOW_AT_BASE, MEAN_AT_BASE = 0, 1  # values of ProtocolParams.split_speeds


class ProtocolParams(NamedTuple):
  base_speed: jax.Array  # () m/s, tied speed
  ratio: jax.Array       # () fast / slow belt speed during the split (1 = tied throughout)
  fast_side: jax.Array   # () int32, 0 = left belt fast, 1 = right belt fast
  t_split: jax.Array     # () s, split onset
  t_post: jax.Array      # () s, return to tied belts
  split_speeds: jax.Array  # () int32, SLOW_AT_BASE or MEAN_AT_BASE: the split's speeds vs base


def tied(speed: float) -> ProtocolParams:
  """A tied trial at ``speed`` m/s."""
  return split_belt(speed, 1.0, 0.0, 0.0)


def split_belt(base_speed: float, ratio: float, t_split: float, t_post: float,
               fast_side: int = RIGHT, split_speeds: int = SLOW_AT_BASE) -> ProtocolParams:
  return ProtocolParams(base_speed=jnp.float32(base_speed), ratio=jnp.float32(ratio),
                        fast_side=jnp.int32(fast_side), t_split=jnp.float32(t_split),
                        t_post=jnp.float32(t_post), split_speeds=jnp.int32(split_speeds))


def speeds_in_split(p: ProtocolParams) -> tuple[jax.Array, jax.Array]:
  """Belt speeds (slow, fast) m/s during the split."""
  slow = p.base_speed * jnp.where(p.split_speeds == MEAN_AT_BASE, 2.0 / (1.0 + p.ratio), 1.0)
  return slow, p.ratio * slow


def belt_speed(p: ProtocolParams, t: jax.Array) -> jax.Array:
  """Belt surface speeds (2,) m/s (left, right) at time t."""
  in_split = (t >= p.t_split) & (t < p.t_post)
  slow, fast = speeds_in_split(p)
  is_fast = jnp.arange(2) == p.fast_side
  return jnp.where(in_split, jnp.where(is_fast, fast, slow), p.base_speed)


def slow_fast(p: ProtocolParams) -> tuple[jax.Array, jax.Array]:
  """Leg indices (slow, fast)."""
  return 1 - p.fast_side, p.fast_side
