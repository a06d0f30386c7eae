"""Search methods of ``mjx-mouse tune`` besides plain gradient descent, on the free parameters'
unbounded values z (a dict of arrays, ``tune.build``), batched over independent starts (leading
axis S). Pure JAX; the driver loop in :mod:`mjx_mouse.tune` calls them once per iteration.

- :func:`smoothed_value_and_grad`: the gradient of the Gaussian-smoothed loss
  E_eps[L(z + sigma eps)], estimated by averaging ``jax.grad`` at ``samples`` perturbed points
  (antithetic pairs, eps ~ N(0, I)). The loss through contacts, stiff muscles and the phase reset
  is rough at small scales (raw gradient norm 1e5-1e6 for a loss of ~10, docs/tuning.md); its
  smoothed version is not.
- :func:`cma_es`: CMA-ES (Hansen 2016) from ``evosax`` (a maintained JAX library of evolution
  strategies; ``evosax.algorithms.CMA_ES``), one independent strategy per start, vmapped, its
  whole population evaluated as one batch of rollouts.

Every evaluated point is a real parameter set with a real loss, so each returns the best point
it saw (``point``) next to its loss, for the driver's best-so-far bookkeeping.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

# A non-finite fitness (a diverged rollout) ranks below every finite one in CMA-ES.
WORST = 1e30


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
    del key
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


class Strategy(NamedTuple):
  """One CMA-ES per start, as pure functions (evosax's ask / tell, vmapped over starts)."""
  init: Callable[[Any, jax.Array], Any]                   # (key, mean (S, D)) -> state
  ask: Callable[[Any, Any], tuple[jax.Array, Any]]        # (key, state) -> (x (S, P, D), state)
  tell: Callable[[Any, jax.Array, jax.Array, Any], Any]   # (key, x, fitness (S, P), state) -> state


def cma_es(dim: int, population: int, sigma: float, dtype=jnp.float32) -> Strategy:
  """CMA-ES on a D = ``dim`` vector with ``population`` points per generation and initial step
  ``sigma`` (in z; evosax's ``std_init``), other settings evosax's defaults."""
  try:
    from evosax.algorithms import CMA_ES
  except ImportError:  # pragma: no cover - checked by tune.load_config before compiling
    raise ImportError("tune.method = 'cma_es' needs evosax (a dependency: pip install -e .)") from None
  es = CMA_ES(population_size=population, solution=jnp.zeros(dim, dtype))
  params = es.default_params.replace(std_init=jnp.asarray(sigma, dtype))

  def init(key, mean):
    keys = jax.random.split(key, mean.shape[0])
    return jax.vmap(lambda k, m: es.init(k, m, params))(keys, mean)

  def ask(key, state):
    keys = jax.random.split(key, state.mean.shape[0])
    return jax.vmap(lambda k, s: es.ask(k, s, params))(keys, state)

  def tell(key, x, fitness, state):
    keys = jax.random.split(key, x.shape[0])
    fitness = jnp.where(jnp.isfinite(fitness), fitness, WORST)
    return jax.vmap(lambda k, xi, fi, s: es.tell(k, xi, fi, s, params)[0])(keys, x, fitness, state)

  return Strategy(jax.jit(init), jax.jit(ask), jax.jit(tell))


def batched_loss(loss: Callable, unravel: Callable) -> Callable:
  """x (N, D) flat points -> (loss (N,), terms): ``loss`` of each, vmapped (one batch of N
  rollouts)."""
  return jax.jit(jax.vmap(lambda f: loss(unravel(f))))


def has_evosax() -> bool:
  try:
    import evosax  # noqa: F401
    return True
  except ImportError:
    return False
