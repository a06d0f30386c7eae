"""Split-belt protocol: belt speeds as a pure function of time, and the period labels.

Tied baseline at ``base_speed`` until ``t_split``; split (the belt on ``fast_side`` at
``ratio * base_speed``, the other at ``base_speed``) until ``t_post``; tied post-adaptation at
``base_speed`` to the end. A tied trial is ``ratio = 1``. Speeds in m/s, times in s.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

LEFT, RIGHT = 0, 1


class ProtocolParams(NamedTuple):
  base_speed: jax.Array  # () m/s
  ratio: jax.Array       # () fast / slow belt speed during the split (1 = tied throughout)
  fast_side: jax.Array   # () int32, 0 = left belt fast, 1 = right belt fast
  t_split: jax.Array     # () s, split onset
  t_post: jax.Array      # () s, return to tied belts


def tied(speed: float) -> ProtocolParams:
  """A tied trial at ``speed`` m/s."""
  return ProtocolParams(base_speed=jnp.float32(speed), ratio=jnp.float32(1.0),
                        fast_side=jnp.int32(RIGHT), t_split=jnp.float32(0.0),
                        t_post=jnp.float32(0.0))


def split_belt(base_speed: float, ratio: float, t_split: float, t_post: float,
               fast_side: int = RIGHT) -> ProtocolParams:
  return ProtocolParams(base_speed=jnp.float32(base_speed), ratio=jnp.float32(ratio),
                        fast_side=jnp.int32(fast_side), t_split=jnp.float32(t_split),
                        t_post=jnp.float32(t_post))


def belt_speed(p: ProtocolParams, t: jax.Array) -> jax.Array:
  """Belt surface speeds (2,) m/s (left, right) at time t."""
  in_split = (t >= p.t_split) & (t < p.t_post)
  fast = jnp.where(in_split, p.ratio * p.base_speed, p.base_speed)
  is_fast = jnp.arange(2) == p.fast_side
  return jnp.where(is_fast, fast, p.base_speed)


def slow_fast(p: ProtocolParams) -> tuple[jax.Array, jax.Array]:
  """Leg indices (slow, fast)."""
  return 1 - p.fast_side, p.fast_side
