"""Spinal central pattern generator: rhythm generation and 4-pulse pattern formation.

After Fujiki et al. 2018 as adapted by Jensen et al. 2020 (shared/reference/
cpg_cerebellum_gait.md §2-3). Two phase oscillators, one per hindlimb (index 0 = left,
1 = right), coupled towards anti-phase:

    dphi_i/dt = omega - K_phi sin(phi_i - phi_j - pi)

Phase reset (hip reflex): when a leg's hip angle crosses ``hip_threshold`` downwards (hip
extension at the end of stance) while the leg's phase is inside its reset window, the phase
jumps to ``reset_phase``. The crossing is edge-triggered, so the reset fires at most once per
extension. With ``stance_hold`` the reset can also lengthen a cycle: the phase may not leave the
window ``[lo, hi]`` without a reset (it waits at ``hi``, so the stance, E3, is prolonged until
the hip is extended), and the reset fires on the level ``hip < hip_threshold`` inside the
window (a hip already extended on entering the window resets at once); ``reset_phase`` lies
outside the window, so it still fires at most once per cycle. Pulses ``F, E1, E2, E3`` of unit height are active on ``[onset, onset + duration]``
(mod 2 pi); the motor command is ``u_m = sum_j w[m, j] pulse_j``. The cerebellar correction
``y`` (rad, per leg) lengthens the F pulse and delays the E1 onset by the same amount.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

PULSES = ("F", "E1", "E2", "E3")
TWO_PI = 2.0 * jnp.pi


class CpgParams(NamedTuple):
  omega: jax.Array          # () rad/s intrinsic frequency
  k_phi: jax.Array          # () rad/s anti-phase coupling strength
  onset: jax.Array          # (4,) rad, pulse onsets, order F, E1, E2, E3
  duration: jax.Array       # (4,) rad, pulse durations
  weights: jax.Array        # (M, 4) muscle x pulse weights
  hip_threshold: jax.Array  # () or (2,) rad, hip angle whose downward crossing resets the phase
  reset_phase: jax.Array    # () rad, phase after a reset (flexion onset)
  reset_window: jax.Array   # (2,) rad, [lo, hi): phases in which a reset may fire
  edge_width: jax.Array     # () rad, sigmoid edge width of the smooth pulses (0 = rectangular)
  stance_hold: jax.Array    # () bool, hold the phase at the window's end until the reset fires


class LegOffsets(NamedTuple):
  """Constant per-leg pattern offsets (2,) rad (left, right), on top of the cerebellar output y
  (which moves F duration and E1 onset together): tunable, zero by default."""
  flexion_duration: jax.Array  # (2,) rad, added to the F pulse duration
  e1_onset: jax.Array          # (2,) rad, added to the E1 pulse onset


class CpgState(NamedTuple):
  phase: jax.Array     # (2,) rad in [0, 2 pi)
  hip_prev: jax.Array  # (2,) rad, hip angle at the previous step
  reset: jax.Array     # (2,) bool, reset fired at the last step
  cycles: jax.Array    # (2,) rad, unwrapped phase: continuous advance plus reset jumps


def zero_offsets(dtype=jnp.float32) -> LegOffsets:
  z = jnp.zeros(2, dtype)
  return LegOffsets(flexion_duration=z, e1_onset=z)


def init(params: CpgParams, phase0: jax.Array, hip0: jax.Array) -> CpgState:
  """Initial state with the given phases (2,) and hip angles (2,)."""
  del params  # Unused.
  phase = jnp.mod(phase0, TWO_PI)
  return CpgState(phase=phase, hip_prev=hip0, reset=jnp.zeros(phase0.shape, bool),
                  cycles=phase)


def wrap(x: jax.Array) -> jax.Array:
  """Wraps an angle to [-pi, pi)."""
  return jnp.mod(x + jnp.pi, TWO_PI) - jnp.pi


def pulse_onsets_durations(params: CpgParams, y: jax.Array,
                           offsets: LegOffsets | None = None) -> tuple[jax.Array, jax.Array]:
  """Per-leg onsets and durations (2, 4) with the cerebellar correction y (2,) applied (F
  lengthened and E1 delayed by y), plus the constant per-leg ``offsets`` if given."""
  zero = jnp.zeros_like(y)
  on, dur = y, y
  if offsets is not None:
    on, dur = y + offsets.e1_onset, y + offsets.flexion_duration
  shift_on = jnp.stack([zero, on, zero, zero], -1)   # E1 onset delayed
  shift_dur = jnp.stack([dur, zero, zero, zero], -1)  # F lengthened
  return params.onset + shift_on, jnp.maximum(params.duration + shift_dur, 0.0)


def pulses_rect(phase: jax.Array, onset: jax.Array, duration: jax.Array) -> jax.Array:
  """Rectangular unit pulses: 1 on [onset, onset + duration] (mod 2 pi). phase (...,) -> (..., 4)."""
  d = jnp.mod(phase[..., None] - onset, TWO_PI)
  return (d <= duration).astype(phase.dtype)


def pulses_smooth(phase: jax.Array, onset: jax.Array, duration: jax.Array,
                  width: jax.Array) -> jax.Array:
  """Smooth unit pulses with sigmoid edges of width ``width`` (rad).

  Centred form: with d = wrap(phase - centre), pulse = sig((d + D/2)/w) sig((D/2 - d)/w); it is
  continuous in phase and converges to :func:`pulses_rect` as w -> 0.
  """
  half = 0.5 * duration
  d = wrap(phase[..., None] - (onset + half))
  return jax.nn.sigmoid((d + half) / width) * jax.nn.sigmoid((half - d) / width)


def pulses(params: CpgParams, phase: jax.Array, y: jax.Array, smooth: bool,
           offsets: LegOffsets | None = None) -> jax.Array:
  """Pulse activities (2, 4) of both legs; ``smooth`` is static."""
  onset, duration = pulse_onsets_durations(params, y, offsets)
  if smooth:
    return pulses_smooth(phase, onset, duration, params.edge_width)
  return pulses_rect(phase, onset, duration)


def motor_command(params: CpgParams, pulse: jax.Array) -> jax.Array:
  """u_m = sum_j w[m, j] pulse_j: (2, 4) -> (2, M)."""
  return pulse @ params.weights.T


def phase_velocity(params: CpgParams, phase: jax.Array) -> jax.Array:
  """dphi/dt (2,) of the anti-phase-coupled pair."""
  other = phase[::-1]
  return params.omega - params.k_phi * jnp.sin(phase - other - jnp.pi)


def step(params: CpgParams, state: CpgState, hip: jax.Array, dt: float,
         reset_enabled: jax.Array | bool = True, interpolate: bool = False) -> CpgState:
  """Advances both oscillators by ``dt`` (s), then applies the hip-reflex phase reset.

  A reset fires on a downward crossing of ``hip_threshold`` while the advanced phase is inside
  ``reset_window``, and sets the phase to ``reset_phase``. With ``interpolate`` (static) the
  crossing is dated inside the step (linear in the hip angle) and the phase restarts from
  ``reset_phase`` advanced by the phase velocity times the time since the crossing: it differs
  from the hard reset by at most ``omega dt`` and is differentiable in the event time.

  Args:
    hip: current hip angles (2,) in rad (+ = flexion).
    reset_enabled: scalar bool, False disables the reflex (for tests and ablations); with the
      reflex off there is no stance hold either.
  """
  vel = phase_velocity(params, state.phase)
  lo, hi = params.reset_window[0], params.reset_window[1]
  thr = params.hip_threshold
  hold = jnp.asarray(params.stance_hold) & jnp.asarray(reset_enabled)
  moved = state.phase + dt * vel  # not yet wrapped
  # Stance hold: a leg inside the window stops at its end until its reset fires.
  waiting = hold & (state.phase >= lo) & (state.phase <= hi) & (moved >= hi)
  moved = jnp.where(waiting, hi, moved)
  advance = jnp.where(waiting, moved - state.phase, dt * vel)
  moved = jnp.mod(moved, TWO_PI)
  below = hip < thr
  crossed = (state.hip_prev >= thr) & below
  trigger = jnp.where(hold, below, crossed)
  in_window = (moved >= lo) & jnp.where(hold, moved <= hi, moved < hi)
  fire = trigger & in_window & jnp.asarray(reset_enabled)
  if interpolate:
    # a crossing is dated inside the step; a level trigger of the stance hold restarts at
    # reset_phase itself
    drop = jnp.where(crossed, state.hip_prev - hip, 1.0)  # > 0 where crossed
    after = jnp.where(crossed, jnp.clip((thr - hip) / drop, 0.0, 1.0), 0.0)
    target = jnp.mod(params.reset_phase + vel * dt * after, TWO_PI)
  else:
    target = params.reset_phase
  phase = jnp.where(fire, target, moved)
  advance = jnp.where(fire, jnp.mod(phase - state.phase, TWO_PI), advance)
  return CpgState(phase=phase, hip_prev=hip, reset=fire, cycles=state.cycles + advance)
