"""Geyer muscle-tendon unit: equations against hand-computed values."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse.core import muscles as mu

W, C, N, K = 0.56, math.log(0.05), 1.5, 5.0


def test_force_length_values():
  l = jnp.array([1.0, 1.0 + W, 1.0 - W, 1.28])
  got = np.asarray(mu.force_length(l, W, C))
  want = [1.0, 0.05, 0.05, math.exp(C * (0.28 / W) ** 3)]
  np.testing.assert_allclose(got, want, rtol=1e-6)


def test_force_velocity_values():
  v = jnp.array([-1.0, -0.5, 0.0, 0.5, 50.0])
  got = np.asarray(mu.force_velocity(v, N, K))
  # hand-computed from the §2 forms
  want = [0.0, 0.5 / 3.5, 1.0, N + (N - 1) * (-0.5) / (1 + 7.56 * K * 0.5),
          N + (N - 1) * 49 / (1 + 7.56 * K * 50)]
  np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("v", [-0.95, -0.6, -0.2, -1e-3, 0.0, 1e-3, 0.3, 0.9, 1.0])
def test_force_velocity_inverse_roundtrip(v):
  fv = mu.force_velocity(jnp.float32(v), N, K)
  np.testing.assert_allclose(float(mu.velocity_from_fv(fv, N, K)), v, atol=2e-5, rtol=1e-4)


def test_force_velocity_inverse_clips_at_plateau():
  """f_v reaches N at v~ = 1; the balance clips f_v to [0, N], so larger forces give v~ = 1."""
  assert float(mu.force_velocity(jnp.float32(1.0), N, K)) == pytest.approx(N)
  assert float(mu.velocity_from_fv(jnp.float32(1.51), N, K)) == pytest.approx(1.0)
  assert float(mu.velocity_from_fv(jnp.float32(-0.2), N, K)) == pytest.approx(-1.0)


def test_tendon_parallel_buffer():
  l_slack, eps = 0.01, 0.04
  assert float(mu.tendon_force(jnp.float32(l_slack * (1 + eps)), l_slack, eps)) == pytest.approx(1.0, rel=1e-5)
  assert float(mu.tendon_force(jnp.float32(l_slack * 0.9), l_slack, eps)) == 0.0
  assert float(mu.parallel_force(jnp.float32(1.0 + W), W)) == pytest.approx(1.0)
  assert float(mu.parallel_force(jnp.float32(0.9), W)) == 0.0
  assert float(mu.buffer_force(jnp.float32(1 - W - W / 2), W)) == pytest.approx(1.0, rel=1e-5)
  assert float(mu.buffer_force(jnp.float32(0.9), W)) == 0.0


def test_isometric_force_is_fmax_at_lopt(muscle_table):
  """Full activation, CE held at l_opt, MTU at l_opt + l_slack(1 + eps_ref): F = F_max, v = 0."""
  p, _ = muscle_table
  l_ce = p.l_opt
  l_mtu = p.l_opt + p.l_slack * (1 + p.eps_ref)
  force = np.asarray(mu.mtu_force(p, l_ce, l_mtu))
  np.testing.assert_allclose(force, np.asarray(p.f_max), rtol=1e-4)
  v = np.asarray(mu.ce_velocity(p, jnp.ones_like(p.f_max), l_ce, l_mtu))
  np.testing.assert_allclose(v, 0.0, atol=1e-6)


def test_init_is_equilibrium(muscle_table):
  """The initial l_CE balances the forces (v_CE = 0) and matches the passive closed form."""
  p, _ = muscle_table
  scale = jnp.linspace(0.9, 1.25, 8)
  l_mtu = (p.l_opt + p.l_slack) * scale
  for act in (0.01, 0.3, 1.0):
    st = mu.init(p, l_mtu, act=jnp.full(l_mtu.shape, act))
    v = np.asarray(mu.ce_velocity(p, st.act, st.l_ce, l_mtu)) / np.asarray(p.l_opt)
    np.testing.assert_allclose(v, 0.0, atol=1e-3)  # l_opt/s
  # The closed form holds where the MTU is stretched (below that the tendon is slack and any
  # l_CE <= l_MTU - l_slack balances the vanishing passive forces).
  stretched = (p.l_opt + p.l_slack) * 1.1
  st = mu.init(p, stretched, act=jnp.full(stretched.shape, 1e-6))
  np.testing.assert_allclose(np.asarray(st.l_ce),
                             np.asarray(mu.passive_equilibrium_lce(p, stretched)), rtol=2e-4)


def test_torque_signs_are_anatomical(muscle_table):
  """PMA flexes the hip, CF/SM extend it, RF extends the knee, TA dorsiflexes, SOL/LG plantarflex.

  Joint convention (models/hindlimb.xml): hip + flexion, knee - flexion, ankle + dorsiflexion.
  """
  p, names = muscle_table
  ang = jnp.deg2rad(jnp.array([20.0, -90.0, 10.0]))
  lever = np.asarray(mu.moment_arms(p, ang))
  sign = {n: np.sign(lever[i]) for i, n in enumerate(names)}
  assert sign["PMA"][0] > 0 and sign["CF"][0] < 0 and sign["SM"][0] < 0
  assert sign["SM"][1] < 0 and sign["POP"][1] < 0 and sign["LG"][1] < 0  # knee flexors
  assert sign["RF"][1] > 0                                                # knee extensor
  assert sign["TA"][2] > 0 and sign["SOL"][2] < 0 and sign["LG"][2] < 0


def test_torque_is_virtual_work_consistent(muscle_table):
  """tau_j = -(F/rho) dl_MTU/dphi_j for every muscle (the rho-free torque of §3)."""
  p, _ = muscle_table
  ang = jnp.deg2rad(jnp.array([15.0, -85.0, 5.0]))
  jac = np.asarray(jax.jacfwd(lambda a: mu.mtu_length(p, a))(ang))  # (M, 3)
  lever = np.asarray(mu.moment_arms(p, ang))
  np.testing.assert_allclose(lever, -jac / np.asarray(p.rho)[:, None], rtol=1e-4, atol=1e-9)


def test_substep_convergence(muscle_table):
  """A step of muscle contraction converges as the sub-step count grows (explicit Euler)."""
  p, _ = muscle_table
  l_mtu = (p.l_opt + p.l_slack) * 1.05
  st0 = mu.init(p, l_mtu)
  stim = jnp.full(l_mtu.shape, 0.8)

  def final(n_sub, n_steps=80, dt=2.5e-4):
    body = lambda st, _: (mu.step(p, st, stim, l_mtu, dt, n_sub)[0], None)
    st, _ = jax.lax.scan(body, st0, None, length=n_steps)
    return np.asarray(mu.mtu_force(p, st.l_ce, l_mtu))

  ref = final(64)
  errs = [np.max(np.abs(final(n) - ref) / np.asarray(p.f_max)) for n in (4, 8, 16)]
  assert errs[0] > errs[1] > errs[2]
  assert errs[1] < 1e-2  # the default (8 sub-steps) is within 1 % of F_max of the converged value
