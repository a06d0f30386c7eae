"""The closed loop traced, not compiled (``jax.eval_shape``): every stage of ``rollout.step``
(muscles, CPG, cerebellum, recorder, belts, MJX) runs on abstract values in seconds, so the
fast tier goes through the loop's code; its numbers are the slow tests' (test_physics,
test_gait, test_long_protocols)."""

import functools

import jax
import numpy as np
import pytest

from mjx_mouse.core import rollout as R


@pytest.mark.parametrize("switches", [{}, {"events": False, "reset": "interpolated",
                                           "smooth_pulses": True}], ids=["sweep", "tuning"])
def test_rollout_traces_to_the_documented_shapes(hindlimb, default, muscle_table, switches):
  params, sim = default
  n_muscles = len(muscle_table[1])
  cfg = R.SimConfig.from_table(sim, duration=0.02, record_every=4, **switches)
  state, trace = jax.eval_shape(functools.partial(R.rollout, hindlimb, cfg), params)
  n = cfg.n_steps(hindlimb.timestep) // 4
  assert n >= 2
  assert trace.time.shape == (n,) and trace.contact.shape == (n, 2)
  assert trace.contact.dtype == np.bool_ and trace.toe.shape == (n, 2, 3)
  assert trace.angles.shape == (n, 2, 3) and trace.act.shape == (n, 2, n_muscles)
  assert trace.e_t.shape == (n,) and trace.y.shape == (n, 2)
  assert state.finite.shape == () and state.finite.dtype == np.bool_
  assert state.force.shape == (2, n_muscles) and state.step.dtype == np.int32
  # without events (the tuning loop) the recorder is a one-slot placeholder
  assert state.recorder.td_t.shape == (2, cfg.max_strides if cfg.events else 1)

