"""Static posture analysis (mjx_mouse.core.posture), outside jit: the toe's Jacobian and the
activations that hold a posture."""

import mujoco
import numpy as np

from mjx_mouse.core import posture
from mjx_mouse.paths import MODELS_DIR

ANGLES = np.array([0.3, -0.6, 0.4])  # hip, knee, ankle, rad


def test_toe_jacobian_is_the_derivative_of_the_toe_position():
  m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "hindlimb.xml"))
  eps = 1e-6
  for leg in (0, 1):
    x, jac = posture.toe_jacobian(m, ANGLES, leg)
    assert x.shape == (2,) and jac.shape == (2, 3)
    fd = np.stack([(posture.toe_jacobian(m, ANGLES + eps * e, leg)[0]
                    - posture.toe_jacobian(m, ANGLES - eps * e, leg)[0]) / (2 * eps)
                   for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(jac, fd, atol=1e-6)
    assert np.abs(jac).max() > 1e-3  # the toe moves with the joints


def test_solved_activations_hold_a_posture_that_activations_produce(muscle_table):
  mp, _ = muscle_table
  want = np.full(mp.f_max.shape[0], 0.3)
  tau = posture.static_torques(mp, ANGLES, want)
  assert tau.shape == (3,) and np.abs(tau).max() > 0
  act, residual = posture.solve_activation(mp, ANGLES, tau, a0=0.3, lam=1e-6)
  assert np.all(act >= float(mp.s_min) - 1e-9) and np.all(act <= 1.0)
  np.testing.assert_allclose(residual, posture.static_torques(mp, ANGLES, act) - tau, atol=1e-9)
  assert np.abs(residual).max() < 1e-2 * np.abs(tau).max()
