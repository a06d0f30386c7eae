"""The search methods of ``mjx-mouse tune``, each a pair of pure functions in the style of optax
and evosax: ``init(z0, key) -> state`` evaluates the starts, ``step(state) -> state`` makes one
update and evaluates the new points. Every state carries its :class:`Evaluation`, which the
driver (:mod:`mjx_mouse.tuning.driver`) records; the starts (leading axis S of z, the free
parameters' unbounded values {name: array}) are searched independently and at once.

- :func:`gradient_descent`: optax (Adam or SGD) after global-norm clipping, on a gradient
  estimator (:mod:`mjx_mouse.tuning.gradients`: the plain gradient or the smoothed one), with
  optional backtracking (a step that raised a start's loss is undone and the next one halved).
- :func:`apply_if_finite`: the non-finite safeguard around a gradient method (optax's
  ``apply_if_finite`` idea): a start whose loss or gradient is not finite keeps its previous
  point; after ``max_nonfinite`` such evaluations in a row, or with no finite point to return
  to, it is frozen.
- :func:`cma_es`: CMA-ES (Hansen 2016) from ``evosax`` (``evosax.algorithms.CMA_ES``), one
  independent strategy per start, vmapped, the whole population evaluated as one batch.
- hybrid: CMA-ES generations, then gradient steps from each start's best: a :class:`Phase`
  sequence (:func:`from_spec`), which the driver runs one after the other.

The loss evaluations and the optimiser updates are jitted; the per-start bookkeeping (which
point is each start's best, which are frozen) is a few host-side masks.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from mjx_mouse.tuning import gradients as G
from mjx_mouse.tuning.spec import TuneSpec

MAX_NONFINITE = 5  # consecutive non-finite evaluations after which a backtracking start is frozen
# A non-finite fitness (a diverged rollout) ranks below every finite one in CMA-ES.
WORST = 1e30


class Evaluation(NamedTuple):
  """One iteration's evaluated points, as the driver records them (host arrays, S starts)."""
  loss: np.ndarray        # (S,) loss of each start's evaluated point (non-finite as is)
  terms: dict             # the objective's terms of those points, (S, ...)
  point: dict             # those points, z (S, ...)
  cost: int               # rollouts per start the iteration spent
  counts: np.ndarray      # (S,) bool: starts whose point may become their best so far
  active: np.ndarray      # (S,) bool: starts still searching after this iteration
  nonfinite: np.ndarray   # (S,) bool: starts whose loss or gradient turned non-finite here
  frozen: np.ndarray      # (S,) bool: starts frozen here
  backtracks: int = 0     # steps undone before this evaluation (gradient_descent's backtrack)


class Method(NamedTuple):
  """A search method as pure functions; every state has an ``evaluation`` field."""
  init: Callable[[dict, Any], Any]   # (z0 (S, ...), key) -> state (the starts evaluated)
  step: Callable[..., Any]           # state -> state (one update, its points evaluated)
  result: Callable[[Any], dict]      # state -> z (S, ...): the points to continue from
  cost: int                          # rollouts per start of one evaluation


class Phase(NamedTuple):
  """A method run for ``iterations`` steps from the previous phase's result; ``name`` labels
  its iterations in the history ("step", "generation")."""
  method: Method
  key: Any
  iterations: int
  name: str


def _starts(z: dict) -> int:
  return jax.tree.leaves(z)[0].shape[0]


def _per_start(mask, a):
  """``mask`` (S,) shaped to broadcast against ``a`` (S, ...)."""
  return jnp.asarray(mask).reshape((-1,) + (1,) * (a.ndim - 1))


def _evaluation(loss, terms, point, cost: int, **masks) -> Evaluation:
  n = len(loss)
  full = {k: masks.get(k, np.ones(n, bool) if k in ("counts", "active") else np.zeros(n, bool))
          for k in ("counts", "active", "nonfinite", "frozen")}
  return Evaluation(loss, terms, point, cost, **full, backtracks=masks.get("backtracks", 0))


def first_nonfinite(loss: np.ndarray, grad: dict) -> np.ndarray:
  """(starts,) bool: the loss or any gradient entry of that start is not finite."""
  bad = ~np.isfinite(np.asarray(loss))
  for g in grad.values():
    g = np.asarray(g)
    bad |= ~np.all(np.isfinite(g.reshape(g.shape[0], -1)), axis=1)
  return bad


# --- Gradient descent ------------------------------------------------------------------------

class DescentState(NamedTuple):
  z: dict                # the evaluated points (S, ...)
  grad: dict             # the estimator's gradient there
  loss: np.ndarray       # (S,) their loss
  opt_state: Any         # optax state, per start
  key: Any               # the estimator's random stream
  own_z: dict            # per start: its best accepted point,
  own_grad: dict         # its gradient
  own_loss: np.ndarray   # and its loss (inf before the first)
  scale: np.ndarray      # (S,) step length factor (backtracking)
  evaluation: Evaluation


def gradient_descent(estimator: Callable, optimizer: optax.GradientTransformation,
                     backtrack: bool = False, cost: int = 1) -> Method:
  """Gradient descent of each start with ``optimizer`` on ``estimator``'s gradient.

  Args:
    estimator: ``(z, key) -> ((loss (S,), terms), grad, point)`` (:mod:`gradients`).
    optimizer: an optax transformation (e.g. clipping then Adam), applied per start.
    backtrack: a step that did not lower a start's loss is undone (back to its best point and
      gradient) and the next one halved; one that did lets the length grow back (x 1.5, at
      most the optimiser's).
    cost: rollouts per start of one estimate.

  Returns:
    A :class:`Method`; its ``step(state, accept=None, active=None)`` takes the starts whose last
    evaluation is accepted (default: all) and those that move (default: all).
  """
  update = jax.jit(jax.vmap(optimizer.update))

  def evaluate(z, key):
    key, sub = jax.random.split(key)
    (loss, terms), g, point = estimator(z, sub)
    return np.asarray(loss, float), terms, g, point, key

  def init(z0, key):
    n = _starts(z0)
    loss, terms, g, point, key = evaluate(z0, key)
    return DescentState(z0, g, loss, jax.vmap(optimizer.init)(z0), key, z0,
                        jax.tree.map(jnp.zeros_like, z0), np.full(n, np.inf), np.ones(n),
                        _evaluation(loss, terms, point, cost))

  def step(state, accept=None, active=None):
    n = len(state.loss)
    accept = np.ones(n, bool) if accept is None else accept
    active = np.ones(n, bool) if active is None else active
    better = np.isfinite(state.loss) & (state.loss < state.own_loss) & accept
    scale, backtracks = state.scale, 0
    if backtrack:
      worse = active & ~better
      scale = np.where(worse, 0.5 * scale, np.minimum(1.0, 1.5 * scale))  # grow on success
      backtracks = int(worse.sum())
    sel = lambda m, a, b: jnp.where(_per_start(m, a), a, b)
    own_z = jax.tree.map(lambda a, b: sel(better, a, b), state.z, state.own_z)
    own_g = jax.tree.map(lambda a, b: sel(better, a, b), state.grad, state.own_grad)
    own_loss = np.where(better, state.loss, state.own_loss)
    z, g = (own_z, own_g) if backtrack else (state.z, state.grad)
    g = jax.tree.map(lambda a: jnp.where(_per_start(active, a), jnp.nan_to_num(a), 0.0), g)
    upd, new_opt = update(g, state.opt_state, z)
    upd = jax.tree.map(lambda a: a * jnp.asarray(scale, a.dtype).reshape(
        (-1,) + (1,) * (a.ndim - 1)), upd)
    keep = lambda new, old: jnp.where(_per_start(active, new), new, old)
    opt_state = jax.tree.map(keep, new_opt, state.opt_state)
    z = jax.tree.map(keep, optax.apply_updates(z, upd), z)
    loss, terms, g, point, key = evaluate(z, state.key)
    return DescentState(z, g, loss, opt_state, key, own_z, own_g, own_loss, scale,
                        _evaluation(loss, terms, point, cost, backtracks=backtracks))

  return Method(init, step, lambda state: state.z, cost)


class FiniteState(NamedTuple):
  inner: Any             # the wrapped method's state (with ``loss``, ``grad``, ``own_loss``)
  active: np.ndarray     # (S,) bool: starts not frozen
  bad: np.ndarray        # (S,) bool: the last evaluation was not finite
  run_bad: np.ndarray    # (S,) int: consecutive non-finite evaluations
  evaluation: Evaluation


def apply_if_finite(method: Method, max_nonfinite: int = MAX_NONFINITE) -> Method:
  """``method`` (a :func:`gradient_descent`) with the non-finite safeguard.

  A start whose loss or gradient is not finite is not accepted: its point does not become its
  best, and the inner step moves it from its previous (best) point. After ``max_nonfinite``
  consecutive non-finite evaluations, or when it has no finite point to return to, it is
  frozen: no more updates, and its evaluations no longer count. Without backtracking a start
  has no earlier point to return to, so ``from_spec`` freezes it at once (``max_nonfinite`` 1).
  """

  def judge(inner, active, run_bad):
    bad = first_nonfinite(inner.loss, inner.grad) & active
    run_bad = np.where(bad, run_bad + 1, 0)
    freeze = bad & ((~np.isfinite(inner.own_loss)) | (run_bad >= max_nonfinite))
    e = inner.evaluation
    evaluation = e._replace(counts=active | bad, active=active & ~freeze, nonfinite=bad,
                            frozen=freeze)
    return FiniteState(inner, active & ~freeze, bad, run_bad, evaluation)

  def init(z0, key):
    inner = method.init(z0, key)
    n = len(inner.loss)
    return judge(inner, np.ones(n, bool), np.zeros(n, int))

  def step(state):
    inner = method.step(state.inner, accept=~state.bad, active=state.active)
    return judge(inner, state.active, state.run_bad)

  return Method(init, step, lambda state: method.result(state.inner), method.cost)


# --- CMA-ES ----------------------------------------------------------------------------------

class Strategy(NamedTuple):
  """One CMA-ES per start, as pure functions (evosax's ask / tell, vmapped over starts)."""
  init: Callable[[Any, jax.Array], Any]                   # (key, mean (S, D)) -> state
  ask: Callable[[Any, Any], tuple[jax.Array, Any]]        # (key, state) -> (x (S, P, D), state)
  tell: Callable[[Any, jax.Array, jax.Array, Any], Any]   # (key, x, fitness (S, P), state) -> state


def cma_strategy(dim: int, population: int, sigma: float, dtype=jnp.float32) -> Strategy:
  """CMA-ES on a D = ``dim`` vector with ``population`` points per generation and initial step
  ``sigma`` (in z; evosax's ``std_init``), other settings evosax's defaults."""
  try:
    from evosax.algorithms import CMA_ES
  except ImportError:  # pragma: no cover - checked by TuneSpec before compiling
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


class EsState(NamedTuple):
  es_state: Any          # the strategies' state (evosax), per start
  key: Any
  best_flat: jax.Array   # (S, D) each start's best point of the generations so far
  best_loss: np.ndarray  # (S,) its loss (inf before the first finite one)
  ops: tuple             # (strategy, batched loss, unravel) of this problem's dimension
  evaluation: Evaluation


def cma_es(loss: Callable, population: int, sigma: float) -> Method:
  """CMA-ES from each start's z as the initial mean; ``population`` points per generation and
  start, all evaluated as one batch. ``init`` evaluates the starts themselves (one rollout
  each); ``result`` is each start's best point of the generations (its start if none was
  finite)."""

  def init(z0, key):
    one = jax.tree.map(lambda a: a[0], z0)
    _, unravel = ravel_pytree(one)
    flat = jax.vmap(lambda zi: ravel_pytree(zi)[0])(z0)
    es = cma_strategy(flat.shape[1], population, sigma, flat.dtype)
    f = batched_loss(loss, unravel)
    key, sub = jax.random.split(key)
    state = es.init(sub, flat)
    loss0, terms0 = f(flat)
    n = flat.shape[0]
    return EsState(state, key, flat, np.full(n, np.inf), (es, f, unravel),
                   _evaluation(np.asarray(loss0, float), terms0, z0, 1))

  def step(state):
    es, f, unravel = state.ops
    key, ka, kt = jax.random.split(state.key, 3)
    x, es_state = es.ask(ka, state.es_state)             # (S, P, D)
    n = x.shape[0]
    values, terms = f(x.reshape(n * population, -1))
    values = np.asarray(values, float).reshape(n, population)
    ok = np.where(np.isfinite(values), values, np.inf)
    j = np.argmin(ok, axis=1)                            # each start's best of this generation
    gen_best = ok[np.arange(n), j]
    pts = x[np.arange(n), j]
    terms_best = jax.tree.map(lambda a: np.asarray(a).reshape((n, population) + a.shape[1:])[
        np.arange(n), j], terms)
    evaluation = _evaluation(np.where(np.isfinite(gen_best), gen_best, np.nan), terms_best,
                             jax.vmap(unravel)(pts), population)
    better = gen_best < state.best_loss
    best_loss = np.where(better, gen_best, state.best_loss)
    best_flat = jnp.where(jnp.asarray(better)[:, None], pts, state.best_flat)
    es_state = es.tell(kt, x, jnp.asarray(values, x.dtype), es_state)
    return EsState(es_state, key, best_flat, best_loss, state.ops, evaluation)

  def result(state):
    return jax.vmap(state.ops[2])(state.best_flat)

  return Method(init, step, result, population)


# --- From the spec ---------------------------------------------------------------------------

def descent_of(spec: TuneSpec, loss: Callable) -> Method:
  """The spec's gradient method (plain or smoothed gradient; optimiser, clipping,
  backtracking) on ``loss``, with the non-finite safeguard."""
  m = spec.method
  if m.name == "smoothed":
    estimator, cost = G.smoothed_value_and_grad(loss, m.smooth_samples, m.smooth_sigma), \
        m.smooth_samples
  else:
    estimator, cost = G.plain_value_and_grad(loss, m.mode), 1
  rule = optax.adam if m.optimizer == "adam" else optax.sgd
  opt = optax.chain(optax.clip_by_global_norm(m.clip_norm), rule(m.learning_rate))
  return apply_if_finite(gradient_descent(estimator, opt, m.backtrack, cost),
                         MAX_NONFINITE if m.backtrack else 1)


def from_spec(spec: TuneSpec, loss: Callable, steps: int | None = None) -> tuple[Phase, ...]:
  """The phases of the spec's method on ``loss``: the one place a method is chosen.

  ``steps`` overrides ``tune.steps`` (gradient steps, or CMA-ES generations for ``cma_es``).
  The random streams: ``seed + 1`` for the gradient estimator, ``seed + 2`` for CMA-ES.
  """
  m = spec.method
  n = int(steps or m.steps)

  def es(generations):
    return Phase(cma_es(loss, m.population, m.sigma), jax.random.key(spec.seed + 2),
                 generations, "generation")

  def descent():
    return Phase(descent_of(spec, loss), jax.random.key(spec.seed + 1), n, "step")

  if m.name == "cma_es":
    return (es(n),)
  if m.name == "hybrid":
    return (es(m.es_generations), descent())
  return (descent(),)
