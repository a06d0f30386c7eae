"""Cerebellar-like module: online double-support estimate, error and learning rule.

Jensen et al. 2020 (shared/reference/cpg_cerebellum_gait.md §4):
- inferior olive: each double-support (DS) period is timed from the debounced, back-dated
  contact events of ``recorder`` (the time from the later of the two touchdowns to the
  liftoff that ends it); the period ending with the liftoff of leg i is DS_i (0 when leg i lifts
  off while the other foot is in the air: no double support);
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
  ds: jax.Array            # (2,) s, latest DS ending with each leg's liftoff
  have_ds: jax.Array       # (2,) bool, a DS of that leg has been measured
  e_t: jax.Array           # () s, latest error
  y: jax.Array             # (2,) rad, per-leg output (left, right)
  n_updates: jax.Array     # () int32


def init(params: CerebellumParams) -> CerebellumState:
  del params  # Unused.
  return CerebellumState(ds=jnp.zeros(2), have_ds=jnp.zeros(2, bool), e_t=jnp.float32(0.0),
                         y=jnp.zeros(2), n_updates=jnp.int32(0))


def double_support(liftoff: jax.Array, last_td: jax.Array, last_lo: jax.Array) -> jax.Array:
  """DS (2,) s ending with each leg's liftoff (valid where ``liftoff``).

  ``last_td``/``last_lo`` (2,) are the latest event times including this step's liftoffs. The
  other leg o is in stance at leg i's liftoff t_i if it touched down before t_i and has not
  lifted off since; the DS then lasts from the later touchdown to t_i, else it is 0.
  """
  t_lo = last_lo
  o_td, o_lo = last_td[::-1], last_lo[::-1]
  other_down = (o_td <= t_lo) & ((o_lo < o_td) | (o_lo > t_lo))
  start = jnp.maximum(o_td, last_td)
  return jnp.where(liftoff & other_down, jnp.maximum(t_lo - start, 0.0), 0.0)


def error(ds: jax.Array, slow: jax.Array, fast: jax.Array) -> jax.Array:
  """e_t = DS_s - DS_f."""
  return ds[slow] - ds[fast]


def update(y: jax.Array, e_t: jax.Array, alpha: jax.Array, slow: jax.Array, fast: jax.Array,
           y_max: jax.Array) -> jax.Array:
  """y_s <- y_s - alpha e_t, y_f <- y_f + alpha e_t, clipped to +/- y_max."""
  sign = jnp.zeros(2).at[slow].set(-1.0).at[fast].set(1.0)
  return jnp.clip(y + sign * alpha * e_t, -y_max, y_max)


def step(params: CerebellumParams, state: CerebellumState, liftoff: jax.Array,
         last_td: jax.Array, last_lo: jax.Array, slow: jax.Array,
         fast: jax.Array) -> CerebellumState:
  """Processes this step's confirmed liftoffs (2,) bool: DS, error and (if enabled) learning."""
  ds = jnp.where(liftoff, double_support(liftoff, last_td, last_lo), state.ds)
  have = state.have_ds | liftoff
  e_t = error(ds, slow, fast)
  ready = jnp.any(liftoff) & have[0] & have[1]
  learn = ready & params.enabled
  y = jnp.where(learn, update(state.y, e_t, params.alpha, slow, fast, params.y_max), state.y)
  return CerebellumState(ds=ds, have_ds=have, e_t=jnp.where(ready, e_t, state.e_t), y=y,
                         n_updates=state.n_updates + learn.astype(jnp.int32))
