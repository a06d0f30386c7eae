"""The bounded <-> unbounded transform of the free parameters: each is optimised in an
unbounded space z through x = lo + (hi - lo) sigmoid(z)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def to_unbounded(x, lo, hi):
  """z = logit((x - lo) / (hi - lo)); inverse of :func:`to_bounded`."""
  u = (x - lo) / (hi - lo)
  return jnp.log(u) - jnp.log1p(-u)


def to_bounded(z, lo, hi):
  """x = lo + (hi - lo) sigmoid(z), strictly inside (lo, hi) for finite z."""
  return lo + (hi - lo) * jax.nn.sigmoid(z)
