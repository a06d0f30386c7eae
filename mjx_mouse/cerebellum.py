"""Cerebellar-like module: online double-support estimate, error and learning rule.

Jensen et al. 2020 (shared/reference/cpg_cerebellum_gait.md §4):
- inferior olive: a state machine with a timer measures each double-support (DS) period from
  the (debounced) foot contacts; the period ending with the liftoff of leg i is DS_i (0 when
  leg i lifts off while the other foot is in the air: no double support);
- error e_t = DS_s - DS_f (slow minus fast), from the latest DS of each leg;
- Purkinje output, at the end of every DS period: y_s <- y_s - alpha e_t, y_f <- y_f + alpha e_t
  (alpha = the paper's alpha*, rad/s), clipped to [-y_max, y_max]; y is added to the flexion
  duration and to the E1 onset of that leg's CPG (``cpg.pulse_onsets_durations``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class CerebellumParams(NamedTuple):
  alpha: jax.Array    # () rad/s, learning rate alpha*
  enabled: jax.Array  # () bool, learning on/off (the DS estimate always runs)
  y_max: jax.Array    # () rad, bound on |y|


class CerebellumState(NamedTuple):
  contact_prev: jax.Array  # (2,) bool
  timer: jax.Array         # () s, time both feet have been in contact
  ds: jax.Array            # (2,) s, latest DS ending with each leg's liftoff
  have_ds: jax.Array       # (2,) bool, a DS of that leg has been measured
  e_t: jax.Array           # () s, latest error
  y: jax.Array             # (2,) rad, per-leg output (left, right)
  n_updates: jax.Array     # () int32


def init(params: CerebellumParams) -> CerebellumState:
  del params  # Unused.
  return CerebellumState(contact_prev=jnp.zeros(2, bool), timer=jnp.float32(0.0),
                         ds=jnp.zeros(2), have_ds=jnp.zeros(2, bool), e_t=jnp.float32(0.0),
                         y=jnp.zeros(2), n_updates=jnp.int32(0))


def error(ds: jax.Array, slow: jax.Array, fast: jax.Array) -> jax.Array:
  """e_t = DS_s - DS_f."""
  return ds[slow] - ds[fast]


def update(y: jax.Array, e_t: jax.Array, alpha: jax.Array, slow: jax.Array, fast: jax.Array,
           y_max: jax.Array) -> jax.Array:
  """y_s <- y_s - alpha e_t, y_f <- y_f + alpha e_t, clipped to +/- y_max."""
  sign = jnp.zeros(2).at[slow].set(-1.0).at[fast].set(1.0)
  return jnp.clip(y + sign * alpha * e_t, -y_max, y_max)


def step(params: CerebellumParams, state: CerebellumState, contact: jax.Array, dt: float,
         slow: jax.Array, fast: jax.Array) -> tuple[CerebellumState, jax.Array]:
  """Advances the DS timer by one step of ``dt`` s with contacts (2,) bool.

  Returns (state, liftoff (2,) bool: which legs ended a stance at this step).
  """
  prev = state.contact_prev
  both_prev = prev[0] & prev[1]
  liftoff = prev & ~contact
  # A liftoff ends a DS period (of length timer) only if both feet were down just before.
  ds = jnp.where(liftoff, jnp.where(both_prev, state.timer, 0.0), state.ds)
  have = state.have_ds | liftoff
  both = contact[0] & contact[1]
  timer = jnp.where(both, jnp.where(both_prev, state.timer + dt, dt), 0.0)
  e_t = error(ds, slow, fast)
  ready = jnp.any(liftoff) & have[0] & have[1]
  learn = ready & params.enabled
  y = jnp.where(learn, update(state.y, e_t, params.alpha, slow, fast, params.y_max), state.y)
  new = CerebellumState(contact_prev=contact, timer=timer, ds=ds, have_ds=have,
                        e_t=jnp.where(ready, e_t, state.e_t), y=y,
                        n_updates=state.n_updates + learn.astype(jnp.int32))
  return new, liftoff
