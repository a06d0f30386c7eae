"""Differentiable closed-loop rollout for gradient-based tuning of the controller.

The physics, muscles and CPG are those of :mod:`rollout`, with three changes that make the loss
a piecewise-smooth function of the parameters (``rollout.step`` itself is left untouched):

- smooth pulses (``cpg.pulses_smooth``, edge width ``cpg.edge_width``);
- the hip-reflex phase reset is dated inside the physics step: the hip angle is interpolated
  linearly to find the crossing time, and the phase restarts from ``reset_phase`` advanced by
  the phase velocity times the time since the crossing. Its value differs from the hard reset
  by at most ``omega dt`` (5 mrad), and its gradient carries the event-time sensitivity that a
  hard ``where`` would drop;
- the online event recorder and the cerebellum are not run: contact-based quantities are
  computed afterwards from soft contact indicators (:mod:`objectives`), and the cerebellum's
  output is replaced by constant per-leg knobs (:class:`Knobs`), the same pattern knobs it
  drives (``cpg.pulse_onsets_durations``).

Memory: every physics step is wrapped in ``jax.checkpoint`` (the tape holds one carry per step,
not the solver's intermediates), and ``Sim.truncate_s`` optionally cuts the horizon into windows
with ``stop_gradient`` between them. Reverse mode through ``mjx.step`` needs a solver with
``opt.iterations == 1`` (mujoco issue #2259); :func:`load_hindlimb` builds one. Forward mode
(``jax.jacfwd``) works with the file's solver.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_mouse.core import cpg, model, muscles, protocol, rollout as R
from mjx_mouse.core.model import Hindlimb, drive_belts, joint_angles, mjx, toe_position
from mjx_mouse.core.params import Params

TWO_PI = 2.0 * math.pi


@dataclasses.dataclass(frozen=True)
class Sim:
  """Static settings of a differentiable rollout (changing one recompiles)."""
  duration: float = 2.0            # s
  record_every: int = 4            # physics steps per output sample
  muscle_substeps: int = 8
  contact_threshold: float = 1e-5  # m, toe-belt distance of the hard contact (as rollout)
  contact_temperature: float = 2e-4  # m, width of the soft contact sigmoid
  checkpoint: bool = True          # jax.checkpoint around every physics step
  truncate_s: float = 0.0          # s, stop_gradient between windows of this length (0 = off)

  def n_steps(self, dt: float) -> int:
    return int(round(self.duration / dt))


class Knobs(NamedTuple):
  """Constant per-leg pattern offsets (2,) in rad, (left, right)."""
  y: jax.Array                  # cerebellum-equivalent: F duration and E1 onset both + y
  flexion_duration: jax.Array   # F duration only
  e1_onset: jax.Array           # E1 onset only


def zero_knobs(dtype=jnp.float32) -> Knobs:
  z = jnp.zeros(2, dtype)
  return Knobs(y=z, flexion_duration=z, e1_onset=z)


class DiffState(NamedTuple):
  data: mjx.Data
  muscle: muscles.MuscleState
  phase: jax.Array      # (2,) rad in [0, 2 pi)
  hip_prev: jax.Array   # (2,) rad
  cycles: jax.Array     # (2,) rad, unwrapped CPG phase (continuous advance plus reset jumps)
  n_resets: jax.Array   # (2,) float, resets fired
  step: jax.Array       # () int32
  finite: jax.Array     # () bool


class Outputs(NamedTuple):
  """Decimated outputs (leading axis = sample), all differentiable except ``finite``."""
  time: jax.Array        # s
  contact_dist: jax.Array  # (2,) m, toe clearance above its belt (negative = penetrating)
  toe_x: jax.Array       # (2,) m, horizontal toe position (forward +)
  toe_vx: jax.Array      # (2,) m/s, horizontal toe velocity
  hip: jax.Array         # (2,) rad
  cycles: jax.Array      # (2,) rad, unwrapped CPG phase
  belt_speed: jax.Array  # (2,) m/s
  n_resets: jax.Array    # (2,)
  finite: jax.Array      # () bool


def load_hindlimb(iterations: int | None = None, x64: bool = False) -> Hindlimb:
  """``model.load()`` with the constraint solver's iteration count overridden (None = file's).

  With ``x64`` the MJX model arrays are float64 (call inside ``jax.enable_x64(True)``).
  """
  hl = model.load(iterations=None if iterations is None else int(iterations))
  if not x64:
    return hl
  return dataclasses.replace(hl, mjx_model=cast(hl.mjx_model, jnp.float64))


@functools.lru_cache(maxsize=8)
def clearance_offset(hl: Hindlimb) -> np.ndarray:
  """(2,) m: belt top height plus toe sphere radius, so clearance = toe site z - offset.

  Unlike MJX's contact distance (reported only inside the contact margin), the clearance is
  continuous over the whole swing.
  """
  import mujoco
  m = hl.mj_model
  d = mujoco.MjData(m)
  d.qpos[:] = hl.init_qpos
  mujoco.mj_forward(m, d)
  out = []
  for leg in model.LEGS:
    belt, toe = m.geom(f"belt_{leg}").id, m.geom(f"toe_{leg}").id
    out.append(d.geom_xpos[belt][2] + m.geom_size[belt][2] + m.geom_size[toe][0])
  return np.array(out)


def cast(tree, dtype):
  """Casts every floating jax.Array leaf of ``tree`` to ``dtype``."""
  return jax.tree.map(lambda a: a.astype(dtype) if isinstance(a, jax.Array)
                      and jnp.issubdtype(a.dtype, jnp.floating) else a, tree)


def init(hl: Hindlimb, params: Params) -> DiffState:
  s = R.init(hl, params, R.SimConfig(max_strides=1))
  dtype = params.cpg.omega.dtype
  data = cast(s.data, dtype)
  return DiffState(data=data, muscle=cast(s.muscle, dtype), phase=s.cpg.phase.astype(dtype),
                   hip_prev=s.cpg.hip_prev.astype(dtype), cycles=s.cpg.phase.astype(dtype),
                   n_resets=jnp.zeros(2, dtype), step=jnp.int32(0), finite=jnp.asarray(True))


def cpg_step(p: cpg.CpgParams, phase, hip_prev, hip, dt: float, enabled):
  """Oscillators plus the reset dated inside the step; returns (phase, advance, fired).

  On a downward crossing of ``hip_threshold`` inside the reset window the crossing time is
  interpolated linearly in the hip angle, and the new phase is ``reset_phase`` plus the phase
  velocity times the time elapsed since it. ``advance`` (2,) rad is the forward phase change
  (continuous motion plus the reset jump), so its running sum is continuous in the parameters.
  """
  vel = cpg.phase_velocity(p, phase)
  moved = jnp.mod(phase + dt * vel, TWO_PI)
  thr = p.hip_threshold
  crossed = (hip_prev >= thr) & (hip < thr)
  in_window = (moved >= p.reset_window[0]) & (moved < p.reset_window[1])
  fire = crossed & in_window & jnp.asarray(enabled)
  drop = jnp.where(crossed, hip_prev - hip, 1.0)      # > 0 where crossed
  after = jnp.clip((thr - hip) / drop, 0.0, 1.0)      # fraction of the step after the crossing
  reset = jnp.mod(p.reset_phase + vel * dt * after, TWO_PI)
  new = jnp.where(fire, reset, moved)
  advance = jnp.where(fire, jnp.mod(reset - phase, TWO_PI), dt * vel)
  return new, advance, fire


def belt_speed(params: Params, t):
  return protocol.belt_speed(params.protocol, t)


def step(hl: Hindlimb, sim: Sim, params: Params, knobs: Knobs,
         state: DiffState) -> DiffState:
  """One physics step of the differentiable closed loop."""
  dt = hl.timestep
  d = state.data
  dtype = state.phase.dtype
  t = state.step.astype(dtype) * dt
  ang = joint_angles(hl, d.qpos)
  phase, advance, fired = cpg_step(params.cpg, state.phase, state.hip_prev, ang[:, 0], dt,
                                   params.reset_enabled)
  onset, duration = cpg.pulse_onsets_durations(params.cpg, knobs.y)
  zero = jnp.zeros_like(knobs.y)
  onset = onset + jnp.stack([zero, knobs.e1_onset, zero, zero], -1)
  duration = jnp.maximum(duration + jnp.stack([knobs.flexion_duration, zero, zero, zero], -1),
                         0.0)
  pulse = cpg.pulses_smooth(phase, onset, duration, params.cpg.edge_width)
  stim = muscles.stimulation(params.muscle, cpg.motor_command(params.cpg, pulse))
  l_mtu = muscles.mtu_length(params.muscle, ang)
  ms, force = muscles.step(params.muscle, state.muscle, stim, l_mtu, dt, sim.muscle_substeps)
  tau = muscles.joint_torques(params.muscle, ang, force)
  qfrc = jnp.zeros_like(d.qfrc_applied).at[hl.joint_dof.reshape(-1)].set(
      tau.reshape(-1).astype(d.qfrc_applied.dtype))
  d = drive_belts(hl, d.replace(qfrc_applied=qfrc), belt_speed(params, t).astype(dtype))
  d = mjx.step(hl.mjx_model, d)
  new = DiffState(data=d, muscle=ms, phase=phase, hip_prev=ang[:, 0],
                  cycles=state.cycles + advance, n_resets=state.n_resets + fired.astype(dtype),
                  step=state.step + 1, finite=state.finite)
  ok = R._all_finite((d.qpos, d.qvel, ms))
  new = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, state)
  return new._replace(finite=state.finite & ok, step=state.step + 1)


def _sample(hl: Hindlimb, params: Params, s: DiffState, x_before: jax.Array,
            interval: float) -> Outputs:
  """Output sample; ``x_before`` (2,) m is the toe x one sample ``interval`` (s) earlier."""
  dtype = s.phase.dtype
  t = s.step.astype(dtype) * hl.timestep
  d = s.data
  toe = toe_position(hl, d)
  clear = toe[:, 2] - jnp.asarray(clearance_offset(hl), dtype)
  return Outputs(time=t, contact_dist=clear, toe_x=toe[:, 0],
                 toe_vx=(toe[:, 0] - x_before) / interval, hip=joint_angles(hl, d.qpos)[:, 0],
                 cycles=s.cycles, belt_speed=belt_speed(params, t).astype(dtype),
                 n_resets=s.n_resets, finite=s.finite)


def rollout(hl: Hindlimb, sim: Sim, params: Params, knobs: Knobs,
            state: DiffState | None = None) -> tuple[DiffState, Outputs]:
  """Runs ``sim.duration`` s; returns the final state and outputs every ``record_every`` steps.

  Differentiable in ``params`` and ``knobs`` (jittable, vmappable). The toe velocity of a
  sample is the toe displacement since the previous sample over the sample interval, m/s.
  The physics step appears once in the compiled graph (a scan of scans), which keeps the
  reverse-mode compilation to about a minute on 2 CPU cores.
  """
  if state is None:
    state = init(hl, params)
  n = sim.n_steps(hl.timestep)
  k = sim.record_every
  n_rec = n // k
  body = lambda s, _: (step(hl, sim, params, knobs, s), None)
  if sim.checkpoint:
    body = jax.checkpoint(body)

  def block(s, _):
    x0 = toe_position(hl, s.data)[:, 0]
    s, _ = jax.lax.scan(body, s, None, length=k)
    return s, _sample(hl, params, s, x0, k * hl.timestep)

  if sim.truncate_s > 0:
    per = max(1, int(round(sim.truncate_s / (k * hl.timestep))))
    n_win, rest = divmod(n_rec, per)

    def window(s, _):
      s = jax.lax.stop_gradient(s)
      return jax.lax.scan(block, s, None, length=per)

    state, out = jax.lax.scan(window, state, None, length=n_win)
    out = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:]), out)
    if rest:
      state, tail = jax.lax.scan(block, jax.lax.stop_gradient(state), None, length=rest)
      out = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), out, tail)
    return state, out
  return jax.lax.scan(block, state, None, length=n_rec)
