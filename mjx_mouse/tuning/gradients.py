"""Gradient estimators of a loss of the free parameters' unbounded values z (a dict of arrays),
batched over independent starts (leading axis S). Pure JAX, jitted.

Each maps ``(z (S, ...), key)`` to ``((loss (S,), terms), grad, point)``: ``point`` is the
evaluated point the loss belongs to (z itself, or the best smoothing sample), for the driver's
best-so-far bookkeeping.

- :func:`plain_value_and_grad`: ``jax.grad`` (reverse) or ``jax.jacfwd`` (forward) per start.
- :func:`smoothed_value_and_grad`: the gradient of the Gaussian-smoothed loss
  E_eps[L(z + sigma eps)], estimated by averaging ``jax.grad`` at ``samples`` perturbed points
  (antithetic pairs, eps ~ N(0, I)). The loss through contacts, stiff muscles and the phase reset
  is rough at small scales (raw gradient norm 1e5-1e6 for a loss of ~10, docs/tuning.md); its
  smoothed version is not.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree


def plain_value_and_grad(loss: Callable, mode: str) -> Callable:
  """(z (S, ...), key) -> ((loss (S,), terms), grad, point): jax.grad (reverse) or jax.jacfwd
  (forward) of ``loss`` per start; ``point`` is z itself."""
  if mode == "reverse":
    one = jax.value_and_grad(loss, has_aux=True)
  else:
    def one(z):
      def f(z):
        v, terms = loss(z)
        return v, (v, terms)
      g, (v, terms) = jax.jacfwd(f, has_aux=True)(z)
      return (v, terms), g
  batched = jax.vmap(one)

  def vg(z, key):
    del key  # Unused.
    out, g = batched(z)
    return out, g, z
  return jax.jit(vg)


def smoothed_value_and_grad(loss: Callable, samples: int, sigma: float) -> Callable:
  """(z (S, ...), key) -> ((loss (S,), terms), grad, point): per start, the mean of the finite
  reverse-mode gradients at z + sigma eps_i (i < samples, antithetic: eps, -eps), i.e. the
  gradient of L smoothed with N(0, sigma^2 I) in z; ``loss`` and ``terms`` are those of the best
  sample, ``point`` that sample. NaN loss only when every sample is non-finite."""
  assert samples >= 2 and samples % 2 == 0, samples
  one = jax.value_and_grad(loss, has_aux=True)

  def per_start(z, key):
    flat, unravel = ravel_pytree(z)
    eps = jax.random.normal(key, (samples // 2, flat.size), flat.dtype)
    pts = flat + sigma * jnp.concatenate([eps, -eps])
    (v, terms), g = jax.vmap(lambda f: one(unravel(f)))(pts)
    gflat = jax.vmap(lambda gi: ravel_pytree(gi)[0])(g)
    ok = jnp.isfinite(v) & jnp.all(jnp.isfinite(gflat), axis=1)
    n_ok = jnp.sum(ok)
    gmean = jnp.sum(jnp.where(ok[:, None], gflat, 0.0), 0) / jnp.maximum(n_ok, 1)
    gmean = jnp.where(n_ok > 0, gmean, jnp.nan)
    i = jnp.argmin(jnp.where(ok, v, jnp.inf))
    best_v = jnp.where(n_ok > 0, v[i], jnp.nan)
    return (best_v, jax.tree.map(lambda a: a[i], terms)), unravel(gmean), unravel(pts[i])

  def vg(z, key):
    keys = jax.random.split(key, jax.tree.leaves(z)[0].shape[0])
    return jax.vmap(per_start)(z, keys)
  return jax.jit(vg)
