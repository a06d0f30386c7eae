"""Cerebellar-like module: online double-support estimate, error and learning rules.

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
  duration and to the E1 onset of that leg's CPG (``cpg.pulse_onsets_durations``).

The learning rules (docs/learning.md) are one graph with batchable parameters, so that every
rule runs in the same compiled sweep; each neutral value gives the paper's rule back exactly:

1. teaching signal: e = e_t, or with ``normalise`` e = e_t t_ref / T, the error as a fraction of
   the stride T (the mean of both legs' latest stride periods; DS in % of the stride, as mouse
   studies give it) expressed in seconds at the reference period ``t_ref``; then, with a finite
   ``e_max`` (not in the paper), the bounded signal e_max tanh(e / e_max), equal to e for
   |e| << e_max and bounded by e_max, as the climbing-fibre signal of the inferior olive is;
2. state: y = y0 + x_1 + x_2 per leg, two processes x_k <- a_k x_k -/+ b_k e (slow leg -, fast
   leg +): x_1 with b_1 = ``alpha``, a_1 = ``retention`` (1: no forgetting), x_2 with
   b_2 = ``alpha_slow`` (0: one state), a_2 = ``retention_slow``. a_1 < 1 alone is the retention
   rule y <- a y -/+ alpha e (forgetting toward y0); both is the two-rate model of Smith et al.
   2006 (reference parameters in the reference file §8). Each x_k and y are clipped so that
   |y| <= y_max;
3. when: at the end of every DS period, or with ``once_per_stride`` only at the end of the fast
   leg's DS (one update per stride);
4. where: the flexion duration moves by ``split_flexion`` y and the E1 onset by ``split_e1`` y
   (the paper: 1 and 1, keeping the F -> E1 spacing): :func:`pattern_shift`.

A second, spatial channel (not in the paper; split-belt adaptation has a temporal and a spatial
part that adapt at different rates and dissociate: Darmohray et al. 2019, Malone & Bastian
2010; reference file §8), independent of the first (its own error, state and rate; off with
``spatial_alpha`` = 0):

- error: the step length of leg i, measured at its touchdown, is SL_i = x_i - x_o, its toe's x
  minus the other toe's x at that touchdown (m, world frame, forward +; the recorder's dated
  event positions, the ``step_length`` of ``analysis.gait.stride_parameters``); the spatial
  error is e_s = SL_s - SL_f (slow minus fast, m), from the latest step of each leg;
- rule, once per stride at the fast leg's touchdown once both legs have a step:
  y_s,slow <- a_s y_s,slow - alpha_s e_s, y_s,fast <- a_s y_s,fast + alpha_s e_s, with
  alpha_s = ``spatial_alpha`` (rad of hip angle per m of asymmetry, per stride) and
  a_s = ``spatial_retention``, clipped to +/- y_max;
- where: y_s is added to that leg's hip-reflex threshold (:func:`threshold_shift`,
  ``cpg.step``). In this CPG the stance ends, and the swing starts, when the extending hip
  crosses that threshold: it sets how far back the foot goes (the posterior extreme position),
  and with it the placement of one foot relative to the other at the next touchdown, while the
  pulse timing (F duration, E1 onset) is the temporal channel's. Early in a split the fast foot
  is carried further back during the slow leg's step, so SL_s > SL_f (e_s > 0, as in humans);
  raising the fast leg's threshold (less extension before its swing) and lowering the slow
  leg's moves the feet toward symmetric steps.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class CerebellumParams(NamedTuple):
  alpha: jax.Array    # () rad/s, learning rate alpha* (b_1 of the first process)
  enabled: jax.Array  # () bool, learning on/off (the DS estimate always runs)
  y_max: jax.Array    # () rad, bound on |y|
  signed: jax.Array   # () bool, signed DS (Appendix A; negative = both feet up) instead of 0
  e_max: jax.Array = float("inf")  # () s, saturation of the olivary error (inf = linear rule)
  y0: jax.Array | None = None  # (2,) rad, initial output (left, right); None = zeros
  retention: jax.Array = 1.0        # () a_1 per update, in (0, 1] (1 = no forgetting)
  alpha_slow: jax.Array = 0.0       # () rad/s, b_2 of the second (slow) process (0 = one state)
  retention_slow: jax.Array = 1.0   # () a_2 per update, in (0, 1]
  normalise: jax.Array = False      # () bool, error as a fraction of the stride period
  t_ref: jax.Array = 1.0            # () s, reference stride period of the normalised error
  split_flexion: jax.Array = 1.0    # () share of y added to the flexion (F) duration
  split_e1: jax.Array = 1.0         # () share of y added to the E1 onset
  once_per_stride: jax.Array = False  # () bool, update only at the end of the fast leg's DS
  spatial_alpha: jax.Array = 0.0      # () rad/m per stride, rate alpha_s of the spatial channel
  spatial_retention: jax.Array = 1.0  # () a_s per stride of the spatial channel, in (0, 1]


class CerebellumState(NamedTuple):
  ds: jax.Array            # (2,) s, latest DS ending with each leg's liftoff
  have_ds: jax.Array       # (2,) bool, a DS of that leg has been measured
  pending: jax.Array       # (2,) bool, lifted off with the other foot up; DS awaits its landing
  e_t: jax.Array           # () s, latest error
  y: jax.Array             # (2,) rad, per-leg output (left, right)
  n_updates: jax.Array     # () int32
  x: jax.Array             # (2, 2) rad, processes (x_1, x_2) x leg; y = clip(y0 + x_1 + x_2)
  td_prev: jax.Array       # (2,) s, each leg's latest touchdown (-inf before any)
  period: jax.Array        # (2,) s, each leg's latest stride period (0 = none yet)
  step_length: jax.Array   # (2,) m, each leg's latest step length SL_i (spatial channel)
  have_step: jax.Array     # (2,) bool, a step length of that leg has been measured
  e_s: jax.Array           # () m, latest spatial error SL_s - SL_f
  y_spatial: jax.Array     # (2,) rad, per-leg spatial output (hip-threshold shift)
  n_spatial: jax.Array     # () int32, spatial updates


def _y0(params: CerebellumParams, dtype) -> jax.Array:
  if params.y0 is None:
    return jnp.zeros(2, dtype)
  return jnp.broadcast_to(jnp.asarray(params.y0, dtype), (2,))


def init(params: CerebellumParams) -> CerebellumState:
  """Initial state; y starts at ``params.y0`` (e.g. tuned knobs), clipped to +/- y_max."""
  dtype = jnp.asarray(params.y_max).dtype  # float32, or float64 for an x64 run
  y = jnp.clip(_y0(params, dtype), -params.y_max, params.y_max)
  return CerebellumState(ds=jnp.zeros(2, dtype), have_ds=jnp.zeros(2, bool),
                         pending=jnp.zeros(2, bool), e_t=jnp.zeros((), dtype), y=y,
                         n_updates=jnp.int32(0), x=jnp.zeros((2, 2), dtype),
                         td_prev=jnp.full(2, -jnp.inf, dtype), period=jnp.zeros(2, dtype),
                         step_length=jnp.zeros(2, dtype), have_step=jnp.zeros(2, bool),
                         e_s=jnp.zeros((), dtype), y_spatial=jnp.zeros(2, dtype),
                         n_spatial=jnp.int32(0))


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


def stride_scale(params: CerebellumParams, period: jax.Array) -> jax.Array:
  """t_ref / T with T the mean of the legs' known stride periods (2,) s (0 = not yet known);
  1 without ``normalise`` or before any period is known."""
  known = period > 0
  n = jnp.sum(known)
  t = jnp.sum(jnp.where(known, period, 0.0)) / jnp.maximum(n, 1)
  use = jnp.asarray(params.normalise) & (n > 0)
  return jnp.where(use, params.t_ref / jnp.where(use, t, 1.0), 1.0)


def signal(params: CerebellumParams, e_t: jax.Array, period: jax.Array) -> jax.Array:
  """The teaching signal e (s) of error e_t: normalised (``normalise``), then bounded (``e_max``)."""
  return teaching_signal(e_t * stride_scale(params, period), params.e_max)


def update(y: jax.Array, e_t: jax.Array, alpha: jax.Array, slow: jax.Array, fast: jax.Array,
           y_max: jax.Array, e_max: jax.Array = float("inf")) -> jax.Array:
  """The paper's one-state rule: y_s <- y_s - alpha e, y_f <- y_f + alpha e, clipped to
  +/- y_max; e = teaching_signal(e_t)."""
  sign = jnp.zeros(2).at[slow].set(-1.0).at[fast].set(1.0)
  return jnp.clip(y + sign * alpha * teaching_signal(e_t, e_max), -y_max, y_max)


def update_states(params: CerebellumParams, x: jax.Array, e: jax.Array, slow: jax.Array,
                  fast: jax.Array) -> tuple[jax.Array, jax.Array]:
  """One update of the processes x (2, 2) [process, leg] with teaching signal e (s):
  x_k <- a_k x_k + s b_k e (s = -1 slow leg, +1 fast leg), each clipped so that y0 + x_k stays
  within +/- y_max; returns (x, y = clip(y0 + x_1 + x_2, +/- y_max))."""
  y0 = _y0(params, x.dtype)
  sign = jnp.zeros(2, x.dtype).at[slow].set(-1.0).at[fast].set(1.0)
  lo, hi = -params.y_max - y0, params.y_max - y0
  # x_k itself where a_k = 1: then the sum has one product, as the paper's rule (update) has,
  # so that XLA contracts the same multiply-add and the default rule rounds as it did
  keep = lambda a, xk: jnp.where(a == 1, xk, a * xk)
  x1 = jnp.clip(keep(params.retention, x[0]) + sign * params.alpha * e, lo, hi)
  x2 = jnp.clip(keep(params.retention_slow, x[1]) + sign * params.alpha_slow * e, lo, hi)
  y = jnp.clip(y0 + x1 + x2, -params.y_max, params.y_max)
  return jnp.stack([x1, x2]), y


def pattern_shift(params: CerebellumParams, y: jax.Array) -> tuple[jax.Array, jax.Array]:
  """(flexion-duration shift, E1-onset shift) (2,) rad each of output y: ``split_flexion`` y and
  ``split_e1`` y (the paper: y and y)."""
  return params.split_flexion * y, params.split_e1 * y


def step(params: CerebellumParams, state: CerebellumState, liftoff: jax.Array,
         touchdown: jax.Array, last_td: jax.Array, last_lo: jax.Array, slow: jax.Array,
         fast: jax.Array) -> tuple[CerebellumState, jax.Array]:
  """Processes this step's confirmed liftoffs and touchdowns (2,) bool.

  Returns (state, ended (2,) bool: the legs whose DS value was completed at this step). Each
  completed DS updates e_t and, if enabled, y (with ``once_per_stride`` only the fast leg's).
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
  # stride periods from consecutive touchdowns of each leg (for the normalised error)
  period = jnp.where(touchdown & jnp.isfinite(state.td_prev), last_td - state.td_prev,
                     state.period)
  td_prev = jnp.where(touchdown, last_td, state.td_prev)
  ready = jnp.any(ended) & have[0] & have[1]
  when = jnp.where(jnp.asarray(params.once_per_stride), ended[fast], True)
  learn = ready & params.enabled & when
  x_new, y_new = update_states(params, state.x, signal(params, e_t, period), slow, fast)
  new = state._replace(ds=ds, have_ds=have, pending=pending,
                       e_t=jnp.where(ready, e_t, state.e_t),
                       y=jnp.where(learn, y_new, state.y),
                       n_updates=state.n_updates + learn.astype(jnp.int32),
                       x=jnp.where(learn, x_new, state.x), td_prev=td_prev, period=period)
  return new, ended


def step_lengths(touchdown_x: jax.Array) -> jax.Array:
  """SL (2,) m of each leg at its touchdown: own toe x minus the other toe's x, from the toe x
  (own, other) (2, 2) at that touchdown (forward +)."""
  return touchdown_x[:, 0] - touchdown_x[:, 1]


def spatial_update(params: CerebellumParams, y_s: jax.Array, e_s: jax.Array, slow: jax.Array,
                   fast: jax.Array) -> jax.Array:
  """One spatial update of y_s (2,) rad with error e_s (m): y_s <- a_s y_s - alpha_s e_s (slow
  leg), a_s y_s + alpha_s e_s (fast leg), clipped to +/- y_max."""
  sign = jnp.zeros(2, y_s.dtype).at[slow].set(-1.0).at[fast].set(1.0)
  y = params.spatial_retention * y_s + sign * params.spatial_alpha * e_s
  return jnp.clip(y, -params.y_max, params.y_max)


def spatial_step(params: CerebellumParams, state: CerebellumState, touchdown: jax.Array,
                 touchdown_x: jax.Array, slow: jax.Array, fast: jax.Array) -> CerebellumState:
  """The spatial channel at this step's confirmed touchdowns (2,) bool, with the toe x (own,
  other) (2, 2) m at each (``recorder.event_toe_x``): the step lengths, e_s and, if learning is
  enabled and ``spatial_alpha`` > 0, one update of y_s at the fast leg's touchdown once both legs
  have a step. With ``spatial_alpha`` = 0, y_s stays exactly 0."""
  sl = jnp.where(touchdown, step_lengths(touchdown_x), state.step_length)
  have = state.have_step | touchdown
  ready = touchdown[fast] & have[0] & have[1]
  e_s = sl[slow] - sl[fast]
  learn = ready & params.enabled & (params.spatial_alpha > 0)
  y_s = spatial_update(params, state.y_spatial, e_s, slow, fast)
  return state._replace(step_length=sl, have_step=have,
                        e_s=jnp.where(ready, e_s, state.e_s),
                        y_spatial=jnp.where(learn, y_s, state.y_spatial),
                        n_spatial=state.n_spatial + learn.astype(jnp.int32))


def threshold_shift(state: CerebellumState) -> jax.Array:
  """Per-leg shift (2,) rad of the hip-reflex threshold: the spatial output y_s."""
  return state.y_spatial
