"""The differentiable loss of a tuning spec: the one closed loop with its differentiable switches
(``SimSpec.differentiable``: interpolated reset, smooth pulses, no event logic, y held at
``cerebellum.y0`` = ``knob.y``), vmapped over the belt speeds, scored by the objective's soft
terms (:mod:`mjx_mouse.analysis.objectives`)."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from mjx_mouse.analysis import objectives as O
from mjx_mouse.config import spec as SP
from mjx_mouse.core import params as P, protocol, rollout as R
from mjx_mouse.tuning.spec import TuneSpec
from mjx_mouse.tuning.transforms import to_bounded, to_unbounded


class Problem(NamedTuple):
  """What the methods optimise and the outputs need, built by :func:`build`."""
  loss: Callable      # z {name: array} -> (loss (), terms {name: array}); jittable
  z0: dict            # the start in the unbounded space {name: array}
  bounded: Callable   # z -> x {name: array}, the free values in the bounded space
  assemble: Callable  # x -> Params with the free values applied
  hl: Any             # the model (core.model.Hindlimb) of the tuning rollouts
  sim: R.SimConfig    # their static switches
  dtype: Any          # jnp.float64 or jnp.float32 (tune.precision)
  iterations: int | None  # their solver iterations (None: the model file's)


def dtype_of(spec: TuneSpec):
  """The tuning precision's dtype."""
  return jnp.float64 if spec.precision == "float64" else jnp.float32


def precision(spec: TuneSpec):
  """The context of the tuning precision: ``jax.enable_x64`` for float64."""
  return jax.enable_x64(spec.precision == "float64")


def build(spec: TuneSpec, duration_s: float | None = None,
          settle_s: float | None = None) -> Problem:
  """Model, base params and the jittable loss(z) of a spec.

  Call inside :func:`precision` (``jax.enable_x64`` for float64). ``loss(z)`` maps the
  unbounded free values {name: array} to (loss, terms); a world that diverged gives NaN.
  ``duration_s`` / ``settle_s`` replace the spec's rollout length and settle time (gradient
  measurements at horizons shorter than a tune file's checks allow; default the spec's).
  """
  s, obj = spec.sim, spec.objective
  dtype = dtype_of(spec)
  iterations = spec.solver_iterations
  # the one closed loop with its differentiable switches (y held at cerebellum.y0 = knob.y)
  hl, sim, base, _ = SP.resolve(spec.run_spec(duration=duration_s).replace(
      model=SP.ModelSpec(solver_iterations=iterations, x64=dtype == jnp.float64),
      sim=SP.SimSpec.differentiable(checkpoint=s.checkpoint, truncate_s=s.truncate_s)))
  fast = s.fast
  soft = O.Soft(contact_temperature=s.contact_temperature_m,
                contact_threshold=sim.contact_threshold,
                order_temperature=s.order_temperature_m)
  free = {n: {k: jnp.asarray(getattr(f, k), dtype) for k in ("lo", "hi", "x0")}
          for n, f in spec.free.items()}
  leaves = {n: f.leaf for n, f in spec.free.items()}
  settle = s.settle_s if settle_s is None else settle_s
  speeds = s.speeds
  # one protocol per belt speed (leading axis K), the rollout vmapped over them
  prots = jax.tree.map(lambda *a: jnp.stack(a).astype(dtype),
                       *[protocol.tied(v * P.M_PER_MIN) for v in speeds])
  targets = {k: jnp.asarray(v if isinstance(v, list) else [v] * len(speeds), dtype)
             for k, v in obj.targets.items()}
  weights, scales = dict(obj.weights), dict(obj.scales)

  def assemble(x: dict):
    """Params with the free values x (bounded space) applied."""
    return P.replace_many(base, {leaves[n]: v for n, v in x.items()})

  def bounded(z: dict) -> dict:
    return {n: to_bounded(z[n], free[n]["lo"], free[n]["hi"]) for n in z}

  def objective(out, target):
    if obj.name == "gait":
      return O.gait_loss(out, settle, target, weights, scales, soft)
    return O.symmetry_loss(out, settle, fast, weights.get("e_t_s", 1.0), soft)

  def loss(z: dict):
    p = assemble(bounded(z))
    if len(speeds) == 1:  # the split-belt protocol of run_spec (symmetry) stays as resolved
      state, out = R.rollout(hl, sim, p)
      value, terms = objective(out, {k: v[0] for k, v in targets.items()})
      finite = state.finite
    else:  # terms (K, ...) per speed; the loss is their mean
      state, out = jax.vmap(lambda pr: R.rollout(hl, sim, p._replace(protocol=pr)))(prots)
      values, terms = jax.vmap(objective)(out, targets)
      value, finite = jnp.mean(values), jnp.all(state.finite)
    # a world that diverged (frozen by the rollout) must not look like a good solution
    value = jnp.where(finite, value, jnp.nan)
    return value, terms

  z0 = {n: to_unbounded(f["x0"], f["lo"], f["hi"]) for n, f in free.items()}
  return Problem(loss=loss, z0=z0, bounded=bounded, assemble=assemble, hl=hl, sim=sim,
                 dtype=dtype, iterations=iterations)
