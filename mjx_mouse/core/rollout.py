"""The closed loop: contacts and joints -> CPG -> excitation -> muscles -> torques -> mjx.step.

``step`` is the one closed-loop step of the package, a pure function of (hindlimb, config,
params, state); ``rollout`` runs it in ``lax.scan`` and is jittable and vmappable over a batch
of ``Params``. Per-step traces are recorded only when ``SimConfig.record_every > 0``, decimated
by that many steps.

Static switches of :class:`SimConfig` select what a sweep runs and what gradient tuning
differentiates, through the same step:

- ``reset``: ``"hard"`` phase reset, or ``"interpolated"`` (dated inside the physics step, so
  the loss carries the event-time sensitivity; ``cpg.step``);
- ``smooth_pulses``: rectangular or smooth (sigmoid-edged) CPG pulses;
- ``events``: run the online event recorder and the cerebellum (the sweep), or hold the
  cerebellar output at ``cerebellum.y0`` as a constant knob and skip the event logic (tuning:
  contact quantities then come from the trace's toe clearance, ``analysis.objectives``);
- ``checkpoint`` / ``truncate_s``: reverse-mode memory (``jax.checkpoint`` per physics step,
  ``stop_gradient`` between windows).

Reverse mode through ``mjx.step`` needs ``opt.iterations == 1`` (mujoco issue #2259); forward
mode works with the file's solver.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjx_mouse.core import cerebellum, cpg, muscles, protocol, recorder
from mjx_mouse.core.model import (Hindlimb, cast, clearance_offset, drive_belts, initial_data,
                                  joint_angles, mjx, physics_ok, select_data, toe_contact,
                                  toe_position)
from mjx_mouse.core.params import Params

RESETS = ("hard", "interpolated")
# The switches of gradient tuning: smooth pulses, the reset dated inside the step, no event
# logic, a sample every 4 steps, every step checkpointed (reverse-mode memory).
DIFFERENTIABLE = dict(record_every=4, smooth_pulses=True, reset="interpolated", events=False,
                      checkpoint=True)


@dataclasses.dataclass(frozen=True)
class SimConfig:
  """Static settings: changing one recompiles."""
  duration: float = 10.0          # s
  muscle_substeps: int = 8
  record_every: int = 0           # physics steps between trace records; 0 = no traces
  smooth_pulses: bool = False
  contact_threshold: float = 1e-5  # m
  debounce_s: float = 0.01         # s a contact change must persist to count as an event
  max_strides: int = 512           # per-leg stride buffer length (with segments: on the host)
  segment_s: float = 0.0           # s, strides streamed out every segment (engine.driver; 0: one scan)
  stream_strides: int = 256        # per-leg device ring of strides while streaming
  scan_unroll: int = 1             # lax.scan unroll factor (a speed knob; results unchanged)
  reset: str = "hard"              # "hard" | "interpolated" phase reset (cpg.step)
  events: bool = True              # event recorder + cerebellum; False: y held at y0
  checkpoint: bool = False         # jax.checkpoint around every physics step (reverse mode)
  truncate_s: float = 0.0          # s, stop_gradient between windows of this length (0 = off)

  def n_steps(self, dt: float) -> int:
    return int(round(self.duration / dt))

  def differentiable(self, **overrides) -> "SimConfig":
    """These settings made differentiable (``DIFFERENTIABLE``), then ``overrides``."""
    return dataclasses.replace(self, **{**DIFFERENTIABLE, **overrides})

  @classmethod
  def from_table(cls, table: dict, **overrides) -> "SimConfig":
    """From the ``[sim]`` table of ``controller.toml`` (unknown keys raise), then overrides."""
    known = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(table) - known)
    if bad:
      raise ValueError(f"[sim]: unknown keys {bad}; allowed: {sorted(known)}")
    cfg = cls(**{**table, **overrides})
    cfg.validate()
    return cfg

  def validate(self) -> None:
    """Raises ValueError naming the field, its value and what is allowed."""
    if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration)
            and self.duration > 0):
      raise ValueError(f"duration = {self.duration!r}: must be a positive finite number of s")
    if not (isinstance(self.muscle_substeps, int) and self.muscle_substeps >= 1):
      raise ValueError(f"muscle_substeps = {self.muscle_substeps!r}: must be an integer >= 1")
    if not (isinstance(self.record_every, int) and self.record_every >= 0):
      raise ValueError(f"record_every = {self.record_every!r}: must be an integer >= 0")
    if not (math.isfinite(self.contact_threshold) and self.contact_threshold >= 0):
      raise ValueError(f"contact_threshold = {self.contact_threshold!r}: must be >= 0 m")
    if not (math.isfinite(self.debounce_s) and self.debounce_s >= 0):
      raise ValueError(f"debounce_s = {self.debounce_s!r}: must be >= 0 s")
    if not (isinstance(self.max_strides, int) and self.max_strides >= 1):
      raise ValueError(f"max_strides = {self.max_strides!r}: must be an integer >= 1")
    if not (isinstance(self.scan_unroll, int) and self.scan_unroll >= 1):
      raise ValueError(f"scan_unroll = {self.scan_unroll!r}: must be an integer >= 1")
    if not (math.isfinite(self.segment_s) and self.segment_s >= 0):
      raise ValueError(f"segment_s = {self.segment_s!r}: must be >= 0 s (0 = one scan)")
    if not (isinstance(self.stream_strides, int) and self.stream_strides >= 2):
      raise ValueError(f"stream_strides = {self.stream_strides!r}: must be an integer >= 2")
    if self.reset not in RESETS:
      raise ValueError(f"reset = {self.reset!r}: must be one of {list(RESETS)}")
    if not (math.isfinite(self.truncate_s) and self.truncate_s >= 0):
      raise ValueError(f"truncate_s = {self.truncate_s!r}: must be >= 0 s (0 = off)")

  def n_debounce(self, dt: float) -> int:
    return max(1, int(round(self.debounce_s / dt)))

  def device_strides(self) -> int:
    """Per-leg stride slots of the recorder on the device: ``stream_strides`` while streaming
    (``segment_s`` > 0), else ``max_strides``."""
    return self.stream_strides if self.segment_s > 0 else self.max_strides


class State(NamedTuple):
  data: mjx.Data
  muscle: muscles.MuscleState  # (2, M)
  cpg: cpg.CpgState
  step: jax.Array              # () int32, physics steps taken
  finite: jax.Array            # () bool, False once any state became non-finite
  n_resets: jax.Array          # (2,) int32, phase resets fired so far
  contact: jax.Array           # (2,) bool, raw toe contact at the last step
  cerebellum: cerebellum.CerebellumState
  recorder: recorder.RecorderState
  force: jax.Array             # (2, M) N, MTU forces of the last step


class Trace(NamedTuple):
  """Decimated per-step record (leading axis = record index)."""
  time: jax.Array        # s
  contact: jax.Array     # (2,) bool
  toe: jax.Array         # (2, 3) m, world toe positions
  clearance: jax.Array   # (2,) m, toe sphere above its belt top (negative = penetrating)
  toe_vx: jax.Array      # (2,) m/s, toe x displacement since the previous record / interval
  cycles: jax.Array      # (2,) rad, unwrapped CPG phase (continuous advance plus reset jumps)
  angles: jax.Array      # (2, 3) rad
  phase: jax.Array       # (2,) rad
  act: jax.Array         # (2, M)
  force: jax.Array       # (2, M) N
  n_resets: jax.Array    # (2,) cumulative
  belt_speed: jax.Array  # (2,) m/s
  y: jax.Array           # (2,) rad, cerebellar output
  e_t: jax.Array         # () s, latest double-support error


def init(hl: Hindlimb, params: Params, cfg: SimConfig | None = None) -> State:
  """Initial state at the model's initial pose, in the float dtype of ``params``."""
  cfg = cfg or SimConfig()
  dtype = params.cpg.omega.dtype  # float32, or float64 for a cast x64 run
  d = cast(initial_data(hl), dtype)
  ang = joint_angles(hl, d.qpos)
  ms = muscles.init(params.muscle, muscles.mtu_length(params.muscle, ang))
  cs = cpg.init(params.cpg, params.phase0, ang[:, 0])
  return State(data=d, muscle=ms, cpg=cs, step=jnp.int32(0), finite=jnp.asarray(True),
               n_resets=jnp.zeros(2, jnp.int32), contact=jnp.zeros(2, bool),
               cerebellum=cerebellum.init(params.cerebellum),
               recorder=recorder.init(cfg.device_strides() if cfg.events else 1, d.qpos.dtype),
               force=jnp.zeros_like(ms.act))


def belt_speed(params: Params, t: jax.Array) -> jax.Array:
  """Belt surface speeds (2,) m/s at time t, from the protocol."""
  return protocol.belt_speed(params.protocol, t)


def _all_finite(tree) -> jax.Array:
  leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
            if jnp.issubdtype(x.dtype, jnp.floating)]
  return jnp.all(jnp.stack(leaves))


def step(hl: Hindlimb, cfg: SimConfig, params: Params, state: State) -> tuple[State, jax.Array]:
  """One physics step of the closed loop; returns (state, MTU forces (2, M))."""
  dt = hl.timestep
  d = state.data
  t = state.step.astype(d.qpos.dtype) * dt
  ang = joint_angles(hl, d.qpos)
  rec, cb, contact = state.recorder, state.cerebellum, state.contact
  if cfg.events:
    contact = toe_contact(hl, d, cfg.contact_threshold)
    # A diverged world (frozen below) records no further events: its contact is held.
    seen = jnp.where(state.finite, contact, state.recorder.contact)
    rec, touchdown, liftoff = recorder.step(state.recorder, seen, t,
                                            toe_position(hl, d)[:, 0], cfg.n_debounce(dt))
    slow, fast = protocol.slow_fast(params.protocol)
    cb, ended = cerebellum.step(params.cerebellum, state.cerebellum, liftoff, touchdown,
                                rec.last_td, rec.last_lo, slow, fast)
    cb = cerebellum.spatial_step(params.cerebellum, cb, touchdown, recorder.event_toe_x(rec),
                                 slow, fast)
    rec = recorder.record_learning(rec, ended, cb.ds, cb.e_t, cb.y, cb.y_spatial)
  # the spatial output moves each leg's hip-reflex threshold (cerebellum.threshold_shift)
  cpg_p = params.cpg._replace(
      hip_threshold=params.cpg.hip_threshold + cerebellum.threshold_shift(cb))
  cs = cpg.step(cpg_p, state.cpg, ang[:, 0], dt, params.reset_enabled,
                interpolate=cfg.reset == "interpolated")
  # the cerebellar output moves the F duration and the E1 onset (cerebellum.pattern_shift)
  shift_f, shift_e1 = cerebellum.pattern_shift(params.cerebellum, cb.y)
  offsets = cpg.LegOffsets(flexion_duration=params.knobs.flexion_duration + shift_f,
                           e1_onset=params.knobs.e1_onset + shift_e1)
  pulse = cpg.pulses(params.cpg, cs.phase, jnp.zeros_like(cb.y), cfg.smooth_pulses, offsets)
  stim = muscles.stimulation(params.muscle, cpg.motor_command(params.cpg, pulse))
  l_mtu = muscles.mtu_length(params.muscle, ang)
  ms, force = muscles.step(params.muscle, state.muscle, stim, l_mtu, dt, cfg.muscle_substeps)
  tau = muscles.joint_torques(params.muscle, ang, force)
  qfrc = jnp.zeros_like(d.qfrc_applied).at[hl.joint_dof.reshape(-1)].set(
      tau.reshape(-1).astype(d.qfrc_applied.dtype))
  d = drive_belts(hl, d.replace(qfrc_applied=qfrc), belt_speed(params, t).astype(d.qvel.dtype))
  d = mjx.step(hl.mjx_model, d)
  ok = _all_finite((d.qpos, d.qvel, ms)) & physics_ok(hl, d)
  # A diverged world is frozen at its last finite state and flagged; it never spreads NaN.
  # The recorder is left out of the select: it only ever sees finite (pre-step) data, and
  # selecting its stride buffers every step would copy them every step.
  keep = lambda a, b: jax.tree.map(lambda x, y: jnp.where(ok, x, y), a, b)
  d = select_data(ok, d, state.data)  # Warp's data is not selected leaf by leaf
  ms, cs, cb, force = keep((ms, cs, cb, force),
                           (state.muscle, state.cpg, state.cerebellum, state.force))
  new = State(data=d, muscle=ms, cpg=cs, step=state.step + 1, finite=state.finite & ok,
              n_resets=state.n_resets + jnp.where(ok, cs.reset, False).astype(jnp.int32),
              contact=jnp.where(ok, contact, state.contact), cerebellum=cb, recorder=rec,
              force=force)
  return new, force


def _record(hl: Hindlimb, params: Params, state: State, x_before: jax.Array,
            interval: float) -> Trace:
  """Trace sample of ``state``; ``x_before`` (2,) m is the toe x one record ``interval`` (s)
  earlier."""
  dtype = state.data.qpos.dtype
  t = state.step.astype(dtype) * hl.timestep
  toe = toe_position(hl, state.data)
  return Trace(time=t, contact=state.contact, toe=toe,
               clearance=toe[:, 2] - jnp.asarray(clearance_offset(hl), dtype),
               toe_vx=(toe[:, 0] - x_before) / interval, cycles=state.cpg.cycles,
               angles=joint_angles(hl, state.data.qpos), phase=state.cpg.phase,
               act=state.muscle.act, force=state.force, n_resets=state.n_resets,
               belt_speed=belt_speed(params, t).astype(dtype), y=state.cerebellum.y,
               e_t=state.cerebellum.e_t)


def rollout(hl: Hindlimb, cfg: SimConfig, params: Params,
            state: State | None = None) -> tuple[State, Trace | None]:
  """Runs ``cfg.duration`` seconds; returns the final state and the decimated trace (or None).

  ``hl`` and ``cfg`` are static: wrap as ``jax.jit(partial(rollout, hl, cfg))`` and vmap over
  ``params``. Differentiable in ``params`` with ``cfg.events = False`` (see the module notes).
  The physics step appears once in the compiled graph (a scan of scans).
  """
  if state is None:
    state = init(hl, params, cfg)
  n = cfg.n_steps(hl.timestep)
  one = lambda s, _: (step(hl, cfg, params, s)[0], None)
  if cfg.checkpoint:
    one = jax.checkpoint(one)
  scan = functools.partial(jax.lax.scan, unroll=cfg.scan_unroll)
  if cfg.record_every <= 0:
    state, _ = scan(one, state, None, length=n)
    return state, None
  k = cfg.record_every
  n_rec, rest = divmod(n, k)

  def block(s, _):
    x0 = toe_position(hl, s.data)[:, 0]
    s, _ = scan(one, s, None, length=k)
    return s, _record(hl, params, s, x0, k * hl.timestep)

  if cfg.truncate_s > 0:
    per = max(1, int(round(cfg.truncate_s / (k * hl.timestep))))
    n_win, tail = divmod(n_rec, per)

    def window(s, _):
      return jax.lax.scan(block, jax.lax.stop_gradient(s), None, length=per)

    state, trace = jax.lax.scan(window, state, None, length=n_win)
    trace = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:]), trace)
    if tail:
      state, last = jax.lax.scan(block, jax.lax.stop_gradient(state), None, length=tail)
      trace = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), trace, last)
  else:
    state, trace = jax.lax.scan(block, state, None, length=n_rec)
  if rest:
    state, _ = scan(one, state, None, length=rest)
  return state, trace
