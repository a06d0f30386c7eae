"""Cerebellar-like module: online double-support estimate, error and learning rule.

Jensen et al. 2020 (shared/reference/cpg_cerebellum_gait.md §4):
- inferior olive: each double-support (DS) period is timed from the debounced, back-dated
  contact events of ``recorder`` (the time from the later of the two touchdowns to the
  liftoff that ends it); the period ending with the liftoff of leg i is DS_i (0 when leg i lifts
  off while the other foot is in the air: no double support);
- with ``signed`` the DS is the Appendix A value t_LO,i - t_TD,o, negative when leg i lifts
  off before the other foot lands (completed at that touchdown if it is still to come), so
  the error stays informative when a double support vanishes;
- error e_t = DS_s - DS_f (slow minus fast), from the latest DS of each leg;
- Purkinje output, at the end of every DS period: y_s <- y_s - alpha e_t, y_f <- y_f + alpha e_t
  (alpha = the paper's alpha*, rad/s), clipped to [-y_max, y_max]; y is added to the flexion
  duration and to the E1 onset of that leg's CPG (``cpg.pulse_onsets_durations``);
- optional saturation of the teaching signal (``e_max``, not in the paper): the update uses
  e_max tanh(e_t / e_max), equal to e_t for |e_t| << e_max and bounded by e_max, as the
  climbing-fibre signal of the inferior olive is bounded (docs/parameters.md).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class CerebellumParams(NamedTuple):
  alpha: jax.Array    # () rad/s, learning rate alpha*
  enabled: jax.Array  # () bool, learning on/off (the DS estimate always runs)
  y_max: jax.Array    # () rad, bound on |y|
  signed: jax.Array   # () bool, signed DS (Appendix A; negative = both feet up) instead of 0
  e_max: jax.Array = float("inf")  # () s, saturation of the olivary error (inf = linear rule)
  y0: jax.Array | None = None  # (2,) rad, initial output (left, right); None = zeros


class CerebellumState(NamedTuple):
  ds: jax.Array            # (2,) s, latest DS ending with each leg's liftoff
  have_ds: jax.Array       # (2,) bool, a DS of that leg has been measured
  pending: jax.Array       # (2,) bool, lifted off with the other foot up; DS awaits its landing
  e_t: jax.Array           # () s, latest error
  y: jax.Array             # (2,) rad, per-leg output (left, right)
  n_updates: jax.Array     # () int32


def init(params: CerebellumParams) -> CerebellumState:
  """Initial state; y starts at ``params.y0`` (e.g. tuned knobs), clipped to +/- y_max."""
  dtype = jnp.asarray(params.y_max).dtype  # float32, or float64 for an x64 run
  y = jnp.zeros(2, dtype) if params.y0 is None else jnp.clip(
      jnp.broadcast_to(jnp.asarray(params.y0, dtype), (2,)), -params.y_max, params.y_max)
  return CerebellumState(ds=jnp.zeros(2, dtype), have_ds=jnp.zeros(2, bool),
                         pending=jnp.zeros(2, bool), e_t=jnp.zeros((), dtype), y=y,
                         n_updates=jnp.int32(0))


def double_support(liftoff: jax.Array, last_td: jax.Array, last_lo: jax.Array,
                   signed: jax.Array | bool = False) -> tuple[jax.Array, jax.Array]:
  """DS (2,) s ending with each leg's liftoff t_i, and whether it is still pending (2,).

  ``last_td``/``last_lo`` (2,) are the latest event times including this step's events. With
  the other leg o: if o is down at t_i, DS = t_i - (later of the two touchdowns) >= 0. If o
  touched down after t_i (an event confirmed earlier because debouncing delays differ),
  DS = t_i - t_TD,o < 0 when ``signed``. If o is still in the air, DS = 0 (clipped) or, when
  ``signed``, pending until o lands.
  """
  t_lo = last_lo
  o_td, o_lo = last_td[::-1], last_lo[::-1]
  other_down = (o_td <= t_lo) & ((o_lo < o_td) | (o_lo > t_lo))
  landed_after = o_td > t_lo
  ds_down = jnp.maximum(t_lo - jnp.maximum(o_td, last_td), 0.0)
  ds_gap = jnp.where(signed & landed_after, t_lo - o_td, 0.0)
  ds = jnp.where(liftoff, jnp.where(other_down, ds_down, ds_gap), 0.0)
  pending = liftoff & ~other_down & ~landed_after & jnp.asarray(signed)
  return ds, pending


def error(ds: jax.Array, slow: jax.Array, fast: jax.Array) -> jax.Array:
  """e_t = DS_s - DS_f."""
  return ds[slow] - ds[fast]


def teaching_signal(e_t: jax.Array, e_max: jax.Array) -> jax.Array:
  """e_max tanh(e_t / e_max) (s); e_t itself where e_max is infinite (the paper's rule)."""
  finite = jnp.isfinite(e_max)
  scale = jnp.where(finite, e_max, 1.0)
  return jnp.where(finite, scale * jnp.tanh(e_t / scale), e_t)


def update(y: jax.Array, e_t: jax.Array, alpha: jax.Array, slow: jax.Array, fast: jax.Array,
           y_max: jax.Array, e_max: jax.Array = float("inf")) -> jax.Array:
  """y_s <- y_s - alpha e, y_f <- y_f + alpha e, clipped to +/- y_max; e = teaching_signal(e_t)."""
  sign = jnp.zeros(2).at[slow].set(-1.0).at[fast].set(1.0)
  return jnp.clip(y + sign * alpha * teaching_signal(e_t, e_max), -y_max, y_max)


def step(params: CerebellumParams, state: CerebellumState, liftoff: jax.Array,
         touchdown: jax.Array, last_td: jax.Array, last_lo: jax.Array, slow: jax.Array,
         fast: jax.Array) -> tuple[CerebellumState, jax.Array]:
  """Processes this step's confirmed liftoffs and touchdowns (2,) bool.

  Returns (state, ended (2,) bool: the legs whose DS value was completed at this step). Each
  completed DS updates e_t and, if enabled, y.
  """
  ds_lo, pend = double_support(liftoff, last_td, last_lo, params.signed)
  closes = state.pending & touchdown[::-1]      # the other foot has landed
  gap = jnp.minimum(last_lo - last_td[::-1], 0.0)
  done_lo = liftoff & ~pend
  ds = jnp.where(done_lo, ds_lo, jnp.where(closes, gap, state.ds))
  ended = done_lo | closes
  pending = (state.pending & ~closes & ~liftoff) | pend
  have = state.have_ds | ended
  e_t = error(ds, slow, fast)
  ready = jnp.any(ended) & have[0] & have[1]
  learn = ready & params.enabled
  y = jnp.where(learn, update(state.y, e_t, params.alpha, slow, fast, params.y_max,
                                      params.e_max), state.y)
  new = CerebellumState(ds=ds, have_ds=have, pending=pending,
                        e_t=jnp.where(ready, e_t, state.e_t), y=y,
                        n_updates=state.n_updates + learn.astype(jnp.int32))
  return new, ended
