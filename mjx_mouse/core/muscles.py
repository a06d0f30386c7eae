"""Geyer Hill-type muscle-tendon units (Geyer et al. 2003; Geyer & Herr 2010).

Pure JAX functions. Sign convention: CE velocity > 0 is lengthening; forces are in units of
F_max where written ``f_*``. Equations and constants: shared/reference/muscle_and_body.md §2-4.
Parameters are loaded from ``models/muscles.toml``.

State per muscle is ``(A, l_CE)``; everything else is algebraic. Arrays of muscle parameters
have shape ``(M,)`` (one entry per muscle, shared by both legs); joint geometry is dense over
the three joints of a leg, shape ``(M, 3)``, with ``crosses`` zero where a muscle does not
cross a joint. States have shape ``(..., M)`` (e.g. ``(2, 8)`` for two legs).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

JOINTS = ("hip", "knee", "ankle")


class MuscleParams(NamedTuple):
  """Muscle-tendon parameters (SI units; angles in rad)."""
  f_max: jax.Array      # (M,) N
  l_opt: jax.Array      # (M,) m
  l_slack: jax.Array    # (M,) m
  v_max: jax.Array      # (M,) l_opt/s, positive magnitude
  rho: jax.Array        # (M,) Geyer's rho (scales angle changes into l_MTU changes)
  crosses: jax.Array    # (M, 3) 1 where the muscle crosses hip/knee/ankle
  sign: jax.Array       # (M, 3) +1 clockwise, -1 counter-clockwise
  r0: jax.Array         # (M, 3) m, peak moment arm
  theta_ref: jax.Array  # (M, 3) rad, angle where l_MTU = l_opt + l_slack
  theta_max: jax.Array  # (M, 3) rad, angle of peak moment arm
  tau_act: jax.Array    # () s
  s_min: jax.Array      # () lower clip of the stimulation
  w: jax.Array          # () force-length width
  c: jax.Array          # () ln 0.05
  n_ecc: jax.Array      # () eccentric plateau N
  k_curv: jax.Array     # () force-velocity curvature K
  eps_ref: jax.Array    # () tendon reference strain
  arm_shape: jax.Array  # () 1 = Geyer variable moment arm r0 cos(phi - theta_max), 0 = constant r0


class MuscleState(NamedTuple):
  act: jax.Array   # (..., M) activation A
  l_ce: jax.Array  # (..., M) m, contractile element length


def load_params(path: str | Path) -> tuple[MuscleParams, tuple[str, ...]]:
  """Reads a muscle table (``models/muscles.toml`` layout); returns params and muscle names."""
  with open(path, "rb") as f:
    raw = tomllib.load(f)
  names = tuple(raw["order"])
  m = len(names)
  crosses = np.zeros((m, 3)); sign = np.zeros((m, 3))
  r0 = np.zeros((m, 3)); t_ref = np.zeros((m, 3)); t_max = np.zeros((m, 3))
  for i, n in enumerate(names):
    e = raw[n]
    for k, joint in enumerate(e["joints"]):
      if joint not in JOINTS:
        raise ValueError(f"muscle {n}: joints[{k}] = {joint!r}; allowed: {JOINTS}")
      j = JOINTS.index(joint)
      if e["direction"][k] not in ("cw", "ccw"):
        raise ValueError(f"muscle {n}: direction[{k}] = {e['direction'][k]!r}; allowed: cw, ccw")
      crosses[i, j] = 1.0
      sign[i, j] = 1.0 if e["direction"][k] == "cw" else -1.0
      r0[i, j] = e["r0"][k]
      t_ref[i, j] = math.radians(e["theta_ref_deg"][k])
      t_max[i, j] = math.radians(e["theta_max_deg"][k])
  col = lambda key: jnp.asarray([raw[n][key] for n in names], jnp.float32)
  sh = raw["shared"]
  f32 = lambda x: jnp.asarray(x, jnp.float32)
  params = MuscleParams(
      f_max=col("f_max"), l_opt=col("l_opt"), l_slack=col("l_slack"), v_max=col("v_max"),
      rho=col("rho"), crosses=f32(crosses), sign=f32(sign), r0=f32(r0), theta_ref=f32(t_ref),
      theta_max=f32(t_max), tau_act=f32(sh["tau_act"]), s_min=f32(sh["s_min"]), w=f32(sh["w"]),
      c=f32(sh["c"]), n_ecc=f32(sh["n_ecc"]), k_curv=f32(sh["k_curv"]),
      eps_ref=f32(sh["eps_ref"]), arm_shape=f32(sh.get("arm_shape", 1.0)))
  return params, names


# --- Force curves (normalised) -------------------------------------------------------------

def force_length(l_norm: jax.Array, w, c) -> jax.Array:
  """f_l = exp(c |(l~ - 1)/w|^3); 1 at l~ = 1, 0.05 at 1 +/- w."""
  return jnp.exp(c * jnp.abs((l_norm - 1.0) / w) ** 3)


def force_velocity(v_norm: jax.Array, n_ecc, k) -> jax.Array:
  """f_v(v~), v~ = v_CE/(v_max l_opt), v~ < 0 shortening; f_v(-1) = 0, f_v(0) = 1."""
  v_s = jnp.minimum(v_norm, 0.0)
  v_l = jnp.maximum(v_norm, 0.0)
  short = (1.0 + v_s) / (1.0 - k * v_s)
  length = n_ecc + (n_ecc - 1.0) * (v_l - 1.0) / (1.0 + 7.56 * k * v_l)
  return jnp.where(v_norm < 0.0, short, length)


def velocity_from_fv(fv: jax.Array, n_ecc, k) -> jax.Array:
  """Exact inverse of :func:`force_velocity` on f_v in [0, N]; returns v~."""
  fv = jnp.clip(fv, 0.0, n_ecc)
  short = (fv - 1.0) / (1.0 + k * fv)
  length = (fv - 1.0) / ((n_ecc - 1.0) - 7.56 * k * (fv - n_ecc))
  return jnp.where(fv < 1.0, short, length)


def tendon_force(l_se: jax.Array, l_slack, eps_ref) -> jax.Array:
  """f_se = (eps/eps_ref)^2 for strain eps > 0, else 0."""
  eps = jnp.maximum((l_se - l_slack) / l_slack, 0.0)
  return (eps / eps_ref) ** 2


def parallel_force(l_norm: jax.Array, w) -> jax.Array:
  """f_pe = ((l~ - 1)/w)^2 for l~ > 1, else 0."""
  return (jnp.maximum(l_norm - 1.0, 0.0) / w) ** 2


def buffer_force(l_norm: jax.Array, w) -> jax.Array:
  """f_be = ((l~_min - l~)/(w/2))^2 for l~ < l~_min = 1 - w, else 0."""
  return (jnp.maximum((1.0 - w) - l_norm, 0.0) / (0.5 * w)) ** 2


# --- Geometry -------------------------------------------------------------------------------

def _arm_terms(p: MuscleParams, angles: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Per muscle and joint (..., M, 3): length change per rho, and the moment-arm factor.

  Blends the variable (Geyer & Herr 2010) and constant moment-arm models with ``arm_shape``:
  dl = r0 [v (sin(phi - th_max) - sin(th_ref - th_max)) + (1 - v)(phi - th_ref)] and its
  derivative r = r0 [v cos(phi - th_max) + (1 - v)], so torque and length stay consistent.
  """
  phi = angles[..., None, :]
  v = p.arm_shape
  dl = p.r0 * (v * (jnp.sin(phi - p.theta_max) - jnp.sin(p.theta_ref - p.theta_max))
               + (1.0 - v) * (phi - p.theta_ref))
  r = p.r0 * (v * jnp.cos(phi - p.theta_max) + (1.0 - v))
  return dl, r


def mtu_length(p: MuscleParams, angles: jax.Array) -> jax.Array:
  """l_MTU (m) from joint angles ``(..., 3)`` (hip, knee, ankle; rad) -> ``(..., M)``."""
  dl, _ = _arm_terms(p, angles)
  return p.l_opt + p.l_slack + p.rho * jnp.sum(p.crosses * p.sign * dl, axis=-1)


def moment_arms(p: MuscleParams, angles: jax.Array) -> jax.Array:
  """Signed lever ``-s r(phi)`` per muscle and joint, ``(..., M, 3)`` m.

  Joint torque = lever * F_MTU (rho is not in the torque).
  """
  _, r = _arm_terms(p, angles)
  return -p.crosses * p.sign * r


def joint_torques(p: MuscleParams, angles: jax.Array, force: jax.Array) -> jax.Array:
  """Torques (N m) on hip, knee, ankle ``(..., 3)`` from MTU forces ``(..., M)`` (N)."""
  return jnp.sum(moment_arms(p, angles) * force[..., :, None], axis=-2)


# --- Dynamics -------------------------------------------------------------------------------

def ce_velocity(p: MuscleParams, act: jax.Array, l_ce: jax.Array, l_mtu: jax.Array) -> jax.Array:
  """CE velocity (m/s) from the force balance f_se = A f_l f_v + f_pe f_v - f_be."""
  l_norm = l_ce / p.l_opt
  f_se = tendon_force(l_mtu - l_ce, p.l_slack, p.eps_ref)
  f_l = jnp.maximum(force_length(l_norm, p.w, p.c), 1e-3)
  f_pe = parallel_force(l_norm, p.w)
  f_be = buffer_force(l_norm, p.w)
  fv = (f_se + f_be) / (act * f_l + f_pe)
  return velocity_from_fv(fv, p.n_ecc, p.k_curv) * p.v_max * p.l_opt


def mtu_force(p: MuscleParams, l_ce: jax.Array, l_mtu: jax.Array) -> jax.Array:
  """F_MTU = F_SE (N)."""
  return p.f_max * tendon_force(l_mtu - l_ce, p.l_slack, p.eps_ref)


def stimulation(p: MuscleParams, u: jax.Array) -> jax.Array:
  """Clips a motor command to the stimulation range [s_min, 1]."""
  return jnp.clip(u, p.s_min, 1.0)


def init(p: MuscleParams, l_mtu: jax.Array, act: jax.Array | None = None,
         n_iter: int = 40) -> MuscleState:
  """Steady state: isometric (v_CE = 0) balance A f_l + f_pe = f_se (+ f_be), by bisection.

  ``act`` defaults to ``s_min``. With A -> 0 this is the passive equilibrium whose closed form
  is :func:`passive_equilibrium_lce`.
  """
  if act is None:
    act = jnp.full(l_mtu.shape, p.s_min)
  lo = jnp.full(l_mtu.shape, 0.2) * p.l_opt
  hi = jnp.maximum(l_mtu - p.l_slack, lo + 1e-6)

  def residual(l_ce):
    l_norm = l_ce / p.l_opt
    return (act * force_length(l_norm, p.w, p.c) + parallel_force(l_norm, p.w)
            - buffer_force(l_norm, p.w) - tendon_force(l_mtu - l_ce, p.l_slack, p.eps_ref))

  def body(_, lohi):
    lo, hi = lohi
    mid = 0.5 * (lo + hi)
    neg = residual(mid) < 0.0
    return jnp.where(neg, mid, lo), jnp.where(neg, hi, mid)

  lo, hi = jax.lax.fori_loop(0, n_iter, body, (lo, hi))
  return MuscleState(act=act, l_ce=0.5 * (lo + hi))


def passive_equilibrium_lce(p: MuscleParams, l_mtu: jax.Array) -> jax.Array:
  """Closed-form l_CE with F_SE = F_PE (A = 0); l_opt when the MTU is not stretched."""
  l_se = p.l_slack * (p.l_opt * p.w + p.eps_ref * (l_mtu - p.l_opt)) / (
      p.l_opt * p.w + p.eps_ref * p.l_slack)
  return jnp.where(l_mtu <= p.l_opt + p.l_slack, p.l_opt, l_mtu - l_se)


def step(p: MuscleParams, state: MuscleState, stim: jax.Array, l_mtu: jax.Array,
         dt: float, n_substeps: int) -> tuple[MuscleState, jax.Array]:
  """Advances (A, l_CE) by ``dt`` (s) with ``n_substeps`` explicit Euler sub-steps.

  Args:
    stim: stimulation S, already clipped to [s_min, 1], shape like the state.
    l_mtu: MTU length (m), held over the step.
  Returns:
    (new state, MTU force in N).
  """
  h = dt / n_substeps
  floor = 0.05 * p.l_opt

  def sub(carry, _):
    act, l_ce = carry
    act = act + h * (stim - act) / p.tau_act
    l_ce = jnp.maximum(l_ce + h * ce_velocity(p, act, l_ce, l_mtu), floor)
    return (act, l_ce), None

  (act, l_ce), _ = jax.lax.scan(sub, (state.act, state.l_ce), None, length=n_substeps)
  return MuscleState(act=act, l_ce=l_ce), mtu_force(p, l_ce, l_mtu)
