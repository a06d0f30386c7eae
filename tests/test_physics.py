"""Physics: MJX against MuJoCo C on the same inputs; determinism."""

import functools

import jax
import mujoco
import numpy as np
import pytest

from mjx_mouse.core import model, params as P, posture, protocol, rollout as R

from mjx_mouse.analysis import gait
from mjx_mouse.core.model import mjx

# Every test here compiles closed-loop or bare MJX rollouts (MJX against MuJoCo C).
pytestmark = pytest.mark.slow

N_STEPS = 1000


def _c_rollout(hl, qpos0, qfrc, speed, n):
  m, d = hl.mj_model, mujoco.MjData(hl.mj_model)
  d.qpos[:] = qpos0
  mujoco.mj_forward(m, d)
  out = []
  for _ in range(n):
    d.qpos[hl.belt_qpos] = 0.0
    d.qvel[hl.belt_dof] = -speed
    d.qfrc_applied[:] = qfrc
    mujoco.mj_step(m, d)
    out.append(d.qpos.copy())
  return np.array(out)


def _mjx_rollout(hl, qpos0, qfrc, speed, n):
  mx = hl.mjx_model

  def run(qpos0, qfrc, speed):  # one jit: run eagerly, forward compiled hundreds of small ops
    d = mjx.make_data(mx)
    dtype = d.qpos.dtype
    d = mjx.forward(mx, d.replace(qpos=qpos0.astype(dtype)))
    qfrc, speed = qfrc.astype(dtype), speed.astype(dtype)

    def body(d, _):
      d = model.drive_belts(hl, d.replace(qfrc_applied=qfrc), speed)
      d = mjx.step(mx, d)
      return d, d.qpos

    return jax.lax.scan(body, d, None, length=n)[1]

  return np.asarray(jax.jit(run)(*map(np.asarray, (qpos0, qfrc, speed))))


def test_mjx_matches_mujoco_c_with_contact(hindlimb):
  """Same model, state and applied torques in MJX (float32) and MuJoCo C (float64).

  Both toes start 3.5 mm above their belts, constant torques press them down with 5 mN, they
  touch down and are dragged back by belts at 0.02 and 0.03 m/s until the knees reach their
  limit. Tolerance: 1e-4 rad on every joint angle at every one of 1000 steps (0.25 s); measured
  3e-6 rad when this test was written.
  """
  hl = hindlimb
  qpos0 = hl.init_qpos.copy()
  qfrc = np.zeros(hl.mj_model.nv)
  for leg in range(2):
    _, jac = posture.toe_jacobian(hl.mj_model, qpos0[hl.joint_qpos[leg]], leg)
    qfrc[hl.joint_dof[leg]] = jac.T @ np.array([0.0, -0.005])
  speed = np.array([0.02, 0.03])
  c = _c_rollout(hl, qpos0, qfrc, speed, N_STEPS)
  x = _mjx_rollout(hl, qpos0, qfrc, speed, N_STEPS)
  joints = hl.joint_qpos.reshape(-1)
  err = np.abs(c[:, joints] - x[:, joints]).max()
  assert err < 1e-4, f"max joint-angle difference {err:.2e} rad"
  # the scenario exercises contact and a joint limit: toes on the belts, knees at -45 deg
  d = mujoco.MjData(hl.mj_model)
  d.qpos[:] = c[-1]
  mujoco.mj_forward(hl.mj_model, d)
  assert d.ncon == 2 and np.all(d.contact.dist < 1e-5)
  assert np.all(np.abs(c[-1, hl.joint_qpos[:, 1]] - np.deg2rad(-45)) < np.deg2rad(1))


def test_rollout_is_deterministic(hindlimb, default):
  params, sim = default
  # the configuration of test_vmap_rollout_equals_single's single runs: one compilation for both
  cfg = R.SimConfig.from_table(sim, duration=0.4, record_every=1)
  f = jax.jit(functools.partial(R.rollout, hindlimb, cfg))
  s1, t1 = f(params)
  s2, t2 = f(params)
  for a, b in zip(jax.tree.leaves((s1, t1)), jax.tree.leaves((s2, t2))):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# Holds for the default (problem 6b) and random_search_6_12; it did not for models/controllers/clean_6_15.toml
# (the default briefly, branch issue14f: a touchdown bounce at step 665 in one batched member,
# 3 vs 2 touchdowns), where it was a strict xfail.
def test_vmap_rollout_equals_single(hindlimb, default):
  """jit(vmap(rollout)) over different parameter sets equals each rollout run alone.

  float32 sums are reassociated differently in batched and unbatched kernels (1e-9 at the
  first step). For the first 10 ms the two agree to 1e-5; after it, a touchdown can
  be detected one step apart, so the bound is what one timestep of motion can make: every
  touchdown within 1 step and every angle within 2 * max|joint velocity| * dt.
  """
  params, sim = default
  cfg = R.SimConfig.from_table(sim, duration=0.4, record_every=1)
  plist = [P.with_tied_speed(params, 6.0),
           P.replace(params._replace(protocol=protocol.split_belt(0.1, 1.5, 0.0, 10.0)),
                     "cpg.omega", 21.0),
           P.replace(params, "cpg.weights", params.cpg.weights * 1.2)]
  _, tb = jax.jit(jax.vmap(functools.partial(R.rollout, hindlimb, cfg)))(P.stack(plist))
  single = jax.jit(functools.partial(R.rollout, hindlimb, cfg))
  dt = hindlimb.timestep
  for i, p in enumerate(plist):
    _, ts = single(p)
    a, b = np.asarray(tb.angles[i]), np.asarray(ts.angles)
    np.testing.assert_allclose(a[:40], b[:40], atol=1e-5, rtol=0)
    speed = np.abs(np.diff(b, axis=0)).max() / dt
    assert np.abs(a - b).max() <= 2 * speed * dt, f"member {i}"
    eb = gait.detect_events(np.asarray(tb.contact[i]), 1)
    es = gait.detect_events(np.asarray(ts.contact), 1)
    for leg in range(2):
      assert len(eb.touchdown[leg]) == len(es.touchdown[leg])
      assert np.all(np.abs(eb.touchdown[leg] - es.touchdown[leg]) <= 1)
  # the members really differ
  assert np.abs(np.asarray(tb.angles[0]) - np.asarray(tb.angles[1])).max() > 1e-2
