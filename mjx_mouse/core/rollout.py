"""The closed loop: contacts and joints -> CPG -> excitation -> muscles -> torques -> mjx.step.

``step`` is one pure function of (hindlimb, config, params, state); ``rollout`` runs it in
``lax.scan`` and is jittable and vmappable over a batch of ``Params``. Per-step traces are
recorded only when ``SimConfig.record_every > 0``, decimated by that many steps.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjx_mouse.core import cerebellum, cpg, muscles, protocol, recorder
from mjx_mouse.core.model import Hindlimb, drive_belts, initial_data, joint_angles, mjx, toe_contact, toe_position
from mjx_mouse.core.params import Params


@dataclasses.dataclass(frozen=True)
class SimConfig:
  """Static settings: changing one recompiles."""
  duration: float = 10.0          # s
  muscle_substeps: int = 8
  record_every: int = 0           # physics steps between trace records; 0 = no traces
  smooth_pulses: bool = False
  contact_threshold: float = 1e-5  # m
  debounce_s: float = 0.01         # s a contact change must persist to count as an event
  max_strides: int = 512           # per-leg stride buffer length
  scan_unroll: int = 1             # lax.scan unroll factor (a speed knob; results unchanged)

  def n_steps(self, dt: float) -> int:
    return int(round(self.duration / dt))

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
    import math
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

  def n_debounce(self, dt: float) -> int:
    return max(1, int(round(self.debounce_s / dt)))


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


class Trace(NamedTuple):
  """Decimated per-step record (leading axis = record index)."""
  time: jax.Array        # s
  contact: jax.Array     # (2,) bool
  toe: jax.Array         # (2, 3) m, world toe positions
  angles: jax.Array      # (2, 3) rad
  phase: jax.Array       # (2,) rad
  act: jax.Array         # (2, M)
  force: jax.Array       # (2, M) N
  n_resets: jax.Array    # (2,) cumulative
  belt_speed: jax.Array  # (2,) m/s
  y: jax.Array           # (2,) rad, cerebellar output
  e_t: jax.Array         # () s, latest double-support error


def init(hl: Hindlimb, params: Params, cfg: SimConfig | None = None) -> State:
  d = initial_data(hl)
  ang = joint_angles(hl, d.qpos)
  ms = muscles.init(params.muscle, muscles.mtu_length(params.muscle, ang))
  cs = cpg.init(params.cpg, params.phase0, ang[:, 0])
  cfg = cfg or SimConfig()
  return State(data=d, muscle=ms, cpg=cs, step=jnp.int32(0), finite=jnp.asarray(True),
               n_resets=jnp.zeros(2, jnp.int32), contact=jnp.zeros(2, bool),
               cerebellum=cerebellum.init(params.cerebellum),
               recorder=recorder.init(cfg.max_strides, d.qpos.dtype))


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
  t = state.step.astype(jnp.float32) * dt
  ang = joint_angles(hl, d.qpos)
  contact = toe_contact(hl, d, cfg.contact_threshold)
  # A diverged world (frozen below) records no further events: its contact is held.
  seen = jnp.where(state.finite, contact, state.recorder.contact)
  rec, touchdown, liftoff = recorder.step(state.recorder, seen, t,
                                          toe_position(hl, d)[:, 0], cfg.n_debounce(dt))
  slow, fast = protocol.slow_fast(params.protocol)
  cb, ended = cerebellum.step(params.cerebellum, state.cerebellum, liftoff, touchdown,
                              rec.last_td, rec.last_lo, slow, fast)
  rec = recorder.record_learning(rec, ended, cb.ds, cb.e_t, cb.y)
  cs = cpg.step(params.cpg, state.cpg, ang[:, 0], dt, params.reset_enabled)
  pulse = cpg.pulses(params.cpg, cs.phase, cb.y, cfg.smooth_pulses)
  stim = muscles.stimulation(params.muscle, cpg.motor_command(params.cpg, pulse))
  l_mtu = muscles.mtu_length(params.muscle, ang)
  ms, force = muscles.step(params.muscle, state.muscle, stim, l_mtu, dt, cfg.muscle_substeps)
  tau = muscles.joint_torques(params.muscle, ang, force)
  qfrc = jnp.zeros_like(d.qfrc_applied).at[hl.joint_dof.reshape(-1)].set(tau.reshape(-1))
  d = drive_belts(hl, d.replace(qfrc_applied=qfrc), belt_speed(params, t))
  d = mjx.step(hl.mjx_model, d)
  ok = _all_finite((d.qpos, d.qvel, ms))
  # A diverged world is frozen at its last finite state and flagged; it never spreads NaN.
  # The recorder is left out of the select: it only ever sees finite (pre-step) data, and
  # selecting its stride buffers every step would copy them every step.
  keep = lambda a, b: jax.tree.map(lambda x, y: jnp.where(ok, x, y), a, b)
  d, ms, cs, cb = keep((d, ms, cs, cb), (state.data, state.muscle, state.cpg, state.cerebellum))
  new = State(data=d, muscle=ms, cpg=cs, step=state.step + 1, finite=state.finite & ok,
              n_resets=state.n_resets + jnp.where(ok, cs.reset, False).astype(jnp.int32),
              contact=jnp.where(ok, contact, state.contact), cerebellum=cb, recorder=rec)
  return new, force


def _record(hl: Hindlimb, params: Params, state: State, force: jax.Array) -> Trace:
  t = state.step.astype(jnp.float32) * hl.timestep
  return Trace(time=t, contact=state.contact, toe=toe_position(hl, state.data),
               angles=joint_angles(hl, state.data.qpos), phase=state.cpg.phase,
               act=state.muscle.act, force=force, n_resets=state.n_resets,
               belt_speed=belt_speed(params, t), y=state.cerebellum.y, e_t=state.cerebellum.e_t)


def rollout(hl: Hindlimb, cfg: SimConfig, params: Params,
            state: State | None = None) -> tuple[State, Trace | None]:
  """Runs ``cfg.duration`` seconds; returns the final state and the decimated trace (or None).

  ``hl`` and ``cfg`` are static: wrap as ``jax.jit(partial(rollout, hl, cfg))`` and vmap over
  ``params``.
  """
  if state is None:
    state = init(hl, params, cfg)
  n = cfg.n_steps(hl.timestep)
  one = lambda s, _: (step(hl, cfg, params, s)[0], None)
  if cfg.record_every <= 0:
    state, _ = jax.lax.scan(one, state, None, length=n, unroll=cfg.scan_unroll)
    return state, None
  k = cfg.record_every
  n_rec, rest = divmod(n, k)

  def block(s, _):
    s, _ = jax.lax.scan(one, s, None, length=k - 1)
    s, force = step(hl, cfg, params, s)
    return s, _record(hl, params, s, force)

  state, trace = jax.lax.scan(block, state, None, length=n_rec)
  if rest:
    state, _ = jax.lax.scan(one, state, None, length=rest)
  return state, trace
