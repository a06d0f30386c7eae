"""Writes rollout_reference_bounded_linear_off.npz: recorder buffers, final qpos and y of three
short runs (learning bounded, linear, off), computed with the code of main at f4bfaf4 (run it
with that checkout first on PYTHONPATH):

  PYTHONPATH=/path/to/main-checkout python tests/data/make_rollout_reference.py OUT.npz

tests/test_long_protocols.py compares the current code with it value by value."""
import functools
import sys

import jax
import numpy as np

from mjx_mouse.config import spec as SP
from mjx_mouse.core import rollout as R

out = {}
for name, lr in (("bounded", SP.LearningSpec(enabled=True)),
                 ("linear", SP.LearningSpec(enabled=True, e_max=float("inf"), alpha=1.0)),
                 ("off", SP.LearningSpec(enabled=False))):
  spec = SP.RunSpec(protocol=SP.ProtocolSpec(duration_s=4.0, ratio=2.0, t_split_s=1.0, t_post_s=3.0),
                    learning=lr, seed=3, sim=SP.SimSpec(max_strides=32))
  r = SP.resolve(spec)
  s, _ = jax.jit(functools.partial(R.rollout, r.hindlimb, r.sim))(r.params)
  for f in ("td_t", "td_x", "td_x_other", "lo_t", "lo_x", "ds", "e_t", "y", "n_td", "n_lo",
            "overflow"):
    out[f"{name}.{f}"] = np.asarray(getattr(s.recorder, f))
  out[f"{name}.qpos"] = np.asarray(s.data.qpos)
  out[f"{name}.cb_y"] = np.asarray(s.cerebellum.y)
np.savez(sys.argv[1], **out)
