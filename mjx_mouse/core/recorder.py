"""Online gait-event recorder with fixed-size per-stride buffers (runs inside the scan).

Contacts are debounced causally, with the same rule as the offline
:func:`mjx_mouse.analysis.gait.detect_events`: a contact run (or a run without contact) persists
when it lasts ``n_debounce`` consecutive steps; a change of the debounced contact is confirmed
when a run of the other state persists, and the event is dated back to the first step that
disagreed with the debounced contact since its own last persistent run (the toe positions are
those of that step). Runs shorter than ``n_debounce`` between the two (a bounce at touchdown,
a scuff after liftoff) belong to the transition, so the date is the first contact change of a
transition that persists, whatever ``n_debounce`` is, as long as every such run is shorter
than it and the stance and swing runs are longer. Memory is fixed by ``max_strides`` and does
not grow with the number of steps; events past the buffer end are dropped and flagged.

The buffers are a ring: stride k lives in slot k mod K. ``n_drained`` (2,) counts the strides
a host has already copied out (``rollout.run`` streams them out between segments of the scan,
:func:`release`); a stride is written only while it lies within K strides of the oldest one not
drained, so without draining (``n_drained`` = 0) the slots are the strides 0..K-1 and later
ones are dropped and flagged, as above.

Per leg and stride k (k-th touchdown of that leg): touchdown time and toe x (own and other
leg), the liftoff ending that stance (time, toe x), and, written at that liftoff by the
rollout, the cerebellum's DS estimate, e_t, y and the spatial output y_s.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

NAN = float("nan")


class RecorderState(NamedTuple):
  contact: jax.Array      # (2,) bool, debounced contact
  pending: jax.Array      # (2,) int32, consecutive steps the raw contact has disagreed with it
  agree: jax.Array        # (2,) int32, consecutive steps it has agreed (saturates at n_debounce)
  armed: jax.Array        # (2,) bool, a disagreement began since the last persistent agreement
  pending_t: jax.Array    # (2,) s, time of that first disagreement
  pending_x: jax.Array    # (2, 2) m, toe x (own, other) at that time
  last_td: jax.Array      # (2,) s, time of the latest touchdown (-inf before any)
  last_lo: jax.Array      # (2,) s, time of the latest liftoff (-inf before any)
  n_td: jax.Array         # (2,) int32 touchdowns recorded (may exceed the buffer)
  n_lo: jax.Array         # (2,) int32 liftoffs recorded
  td_t: jax.Array         # (2, K) s
  td_x: jax.Array         # (2, K) m, own toe x at touchdown
  td_x_other: jax.Array   # (2, K) m, other toe x at that touchdown
  lo_t: jax.Array         # (2, K) s, liftoff ending stance k
  lo_x: jax.Array         # (2, K) m
  ds: jax.Array           # (2, K) s, cerebellum's DS ending with liftoff k
  e_t: jax.Array          # (2, K) s, error after liftoff k
  y: jax.Array            # (2, K) rad, this leg's y after liftoff k
  y_spatial: jax.Array    # (2, K) rad, this leg's spatial output y_s after liftoff k
  overflow: jax.Array     # () bool
  n_drained: jax.Array    # (2,) int32 strides already copied out by a host (release)


def init(max_strides: int, dtype=jnp.float32) -> RecorderState:
  """Empty buffers of ``max_strides`` strides per leg; times and positions in ``dtype``."""
  nan = jnp.full((2, max_strides), NAN, dtype)
  z2 = jnp.zeros(2, jnp.int32)
  never = jnp.full(2, -jnp.inf, dtype)
  return RecorderState(contact=jnp.zeros(2, bool), pending=z2, agree=z2,
                       armed=jnp.zeros(2, bool), pending_t=jnp.zeros(2, dtype),
                       pending_x=jnp.zeros((2, 2), dtype), last_td=never, last_lo=never, n_td=z2, n_lo=z2, td_t=nan, td_x=nan,
                       td_x_other=nan, lo_t=nan, lo_x=nan, ds=nan, e_t=nan, y=nan,
                       y_spatial=nan, overflow=jnp.asarray(False), n_drained=z2)


def _write(buf: jax.Array, idx: jax.Array, mask: jax.Array, value: jax.Array,
           drained: jax.Array) -> jax.Array:
  """buf[leg, idx[leg] mod K] = value[leg] where mask[leg] and stride idx lies within the K
  strides from the oldest not yet drained (``drained`` (2,))."""
  k = buf.shape[1]
  ok = mask & (idx >= 0) & (idx - drained < k)
  cols = jnp.mod(jnp.maximum(idx, 0), k)
  rows = jnp.arange(2)
  return buf.at[rows, cols].set(jnp.where(ok, value, buf[rows, cols]))


BUFFERS = ("td_t", "td_x", "td_x_other", "lo_t", "lo_x", "ds", "e_t", "y", "y_spatial")  # (2, K)


def release(state: RecorderState, n_new: jax.Array) -> RecorderState:
  """Marks strides below ``n_new`` (2,) as drained (copied out by a host): their slots are
  cleared (NaN) for the strides that will reuse them. Jittable and vmappable."""
  k = state.td_t.shape[1]
  slot = jnp.arange(k)
  last = state.n_td[:, None] - 1                      # latest stride of each leg
  j = slot[None, :] + k * jnp.floor_divide(last - slot[None, :], k)  # stride now in each slot
  clear = (j >= state.n_drained[:, None]) & (j < n_new[:, None]) & (j >= 0)
  bufs = {n: jnp.where(clear, jnp.nan, getattr(state, n)) for n in BUFFERS}
  return state._replace(n_drained=jnp.maximum(state.n_drained, n_new), **bufs)


def step(state: RecorderState, raw_contact: jax.Array, t: jax.Array, toe_x: jax.Array,
         n_debounce: int) -> tuple[RecorderState, jax.Array, jax.Array]:
  """One step: raw contacts (2,) bool, time t (s), toe x (2,) m.

  Returns (state, touchdown (2,) bool, liftoff (2,) bool) confirmed at this step.
  """
  differs = raw_contact != state.contact
  x_pair = jnp.stack([toe_x, toe_x[::-1]], -1)  # (leg, own/other)
  # A persistent agreeing run ends the transition: the next disagreement starts a new one.
  agree = jnp.where(differs, 0, jnp.minimum(state.agree + 1, n_debounce))
  armed = state.armed & (agree < n_debounce)
  starting = differs & ~armed
  pending_t = jnp.where(starting, t, state.pending_t)
  pending_x = jnp.where(starting[:, None], x_pair, state.pending_x)
  armed = armed | differs
  pending = jnp.where(differs, state.pending + 1, 0)
  flip = pending >= n_debounce
  contact = jnp.where(flip, ~state.contact, state.contact)
  # The new state has persisted n_debounce steps: that is its first persistent run.
  pending = jnp.where(flip, 0, pending)
  agree = jnp.where(flip, n_debounce, agree)
  armed = armed & ~flip
  td = flip & contact
  lo = flip & ~contact
  s = state._replace(contact=contact, pending=pending, agree=agree, armed=armed,
                     pending_t=pending_t, pending_x=pending_x)
  # Touchdowns open stride n_td; liftoffs close the stance of the latest touchdown.
  dr = s.n_drained
  s = s._replace(td_t=_write(s.td_t, s.n_td, td, pending_t, dr),
                 td_x=_write(s.td_x, s.n_td, td, pending_x[:, 0], dr),
                 td_x_other=_write(s.td_x_other, s.n_td, td, pending_x[:, 1], dr))
  n_td = s.n_td + td.astype(jnp.int32)
  lo_idx = n_td - 1  # a liftoff before any touchdown is dropped (index -1)
  lo_ok = lo & (lo_idx >= 0)
  s = s._replace(lo_t=_write(s.lo_t, lo_idx, lo_ok, pending_t, dr),
                 lo_x=_write(s.lo_x, lo_idx, lo_ok, pending_x[:, 0], dr))
  k = s.td_t.shape[1]
  overflow = s.overflow | jnp.any(td & (s.n_td - dr >= k))
  s = s._replace(n_td=n_td, n_lo=s.n_lo + lo_ok.astype(jnp.int32), overflow=overflow,
                 last_td=jnp.where(td, pending_t, s.last_td),
                 last_lo=jnp.where(lo_ok, pending_t, s.last_lo))
  return s, td, lo_ok


def event_toe_x(state: RecorderState) -> jax.Array:
  """Toe x (own, other) (2, 2) m at the dated time of each leg's latest transition: for a leg
  whose touchdown or liftoff :func:`step` confirmed at this step, the positions it wrote for
  that event (``td_x``, ``td_x_other`` / ``lo_x``)."""
  return state.pending_x


def record_learning(state: RecorderState, ended: jax.Array, ds: jax.Array, e_t: jax.Array,
                    y: jax.Array, y_spatial: jax.Array) -> RecorderState:
  """Stores the cerebellum's DS (2,), e_t (), y (2,) and spatial output y_s (2,) with the latest
  stance of each leg whose DS was completed at this step (``ended``: the leg has lifted off, so
  that stance is its latest)."""
  idx = state.n_td - 1
  dr = state.n_drained
  return state._replace(ds=_write(state.ds, idx, ended, ds, dr),
                        e_t=_write(state.e_t, idx, ended, jnp.broadcast_to(e_t, (2,)), dr),
                        y=_write(state.y, idx, ended, y, dr),
                        y_spatial=_write(state.y_spatial, idx, ended, y_spatial, dr))
