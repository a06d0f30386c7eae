"""Static posture analysis: muscle forces and joint torques at rest, and weight design.

Used to design the CPG weight matrix (``design_weights``): for each pulse a target posture and
target joint torques (e.g. a downward toe push in stance) are given, and the activations that
hold that posture isometrically are solved for by bounded least squares, with a penalty that
pulls every activation towards a co-contraction baseline ``a0``. Outside jit (NumPy/SciPy).
"""

from __future__ import annotations

import numpy as np
import jax
import jax.numpy as jnp
import mujoco
from scipy.optimize import least_squares

from mjx_mouse.core import muscles
from mjx_mouse.core.model import JOINT_NAMES, LEGS


def _torques(mp: muscles.MuscleParams, angles: jax.Array, act: jax.Array) -> jax.Array:
  l_mtu = muscles.mtu_length(mp, angles)
  force = muscles.mtu_force(mp, muscles.init(mp, l_mtu, act=act).l_ce, l_mtu)
  return muscles.joint_torques(mp, angles, force)


def static_torques(mp: muscles.MuscleParams, angles: np.ndarray, act: np.ndarray) -> np.ndarray:
  """Joint torques (3,) N m of one leg holding ``angles`` (3,) rad isometrically at ``act`` (M,)."""
  return np.asarray(_torques(mp, jnp.asarray(angles, jnp.float32), jnp.asarray(act, jnp.float32)),
                    float)


def toe_jacobian(m: mujoco.MjModel, angles: np.ndarray, leg: int = 0) -> tuple[np.ndarray, np.ndarray]:
  """Toe position (x, z) in m and its Jacobian (2, 3) w.r.t. hip, knee, ankle of ``leg``."""
  d = mujoco.MjData(m)
  adr = [m.joint(f"{j}_{LEGS[leg]}").qposadr[0] for j in JOINT_NAMES]
  dof = [m.joint(f"{j}_{LEGS[leg]}").dofadr[0] for j in JOINT_NAMES]
  d.qpos[adr] = angles
  mujoco.mj_kinematics(m, d)
  mujoco.mj_comPos(m, d)
  site = m.site(f"toe_{LEGS[leg]}").id
  jacp = np.zeros((3, m.nv))
  mujoco.mj_jacSite(m, d, jacp, None, site)
  return d.site_xpos[site][[0, 2]].copy(), jacp[[0, 2]][:, dof]


def solve_activation(mp: muscles.MuscleParams, angles: np.ndarray, tau_target: np.ndarray,
                     a0: float, lam: float, tau_scale: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
  """Activations in [s_min, 1] whose isometric torques at ``angles`` match ``tau_target``.

  Minimises |(tau - tau_target)/tau_scale|^2 + lam |a - a0|^2. Returns (act, residual torque).
  """
  n = mp.f_max.shape[0]
  s_min = float(mp.s_min)
  ang = jnp.asarray(angles, jnp.float32)
  fun_j = jax.jit(lambda a: _torques(mp, ang, a))

  def resid(a):
    tau = np.asarray(fun_j(jnp.asarray(a, jnp.float32)), float)
    return np.concatenate([(tau - tau_target) / tau_scale, np.sqrt(lam) * (a - a0)])

  x0 = np.full(n, max(a0, s_min))
  sol = least_squares(resid, x0, bounds=(np.full(n, s_min), np.ones(n)), diff_step=1e-3)
  act = sol.x
  return act, static_torques(mp, angles, act) - tau_target
