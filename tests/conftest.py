"""Shared, session-scoped fixtures: the model and the compiled rollouts are built once."""

import functools
import os
from pathlib import Path

import jax
import numpy as np
import pytest

os.environ.setdefault("MJX_MOUSE_CACHE", str(Path(__file__).resolve().parent.parent / ".jax_cache"))

from mjx_mouse.cli import enable_compilation_cache  # noqa: E402

enable_compilation_cache()

from mjx_mouse.core import model, muscles, params as P, rollout as R  # noqa: E402

# Gait trials: 2 s settle + 5 s measured (issue: >= 5 s after a 2 s settle).
GAIT_DURATION = 7.0
SETTLE = 2.0
GAIT_SPEEDS = (6.0, 9.0, 12.0)  # m/min


@pytest.fixture(scope="session")
def hindlimb():
  return model.load()


@pytest.fixture(scope="session")
def default():
  """(params, sim table) from models/."""
  return P.default_params()


@pytest.fixture(scope="session")
def muscle_table():
  return muscles.load_params(model.MODELS_DIR / "muscles.toml")


def _batched_trials(hl, base, sim, speeds, duration, record_every):
  plist = [P.with_tied_speed(base, v) for v in speeds]
  cfg = R.SimConfig.from_table(sim, duration=duration, record_every=record_every)
  state, trace = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))(P.stack(plist))
  trace = jax.tree.map(np.asarray, trace)
  return np.asarray(state.finite), trace


@pytest.fixture(scope="session")
def gait_trials(hindlimb, default):
  """Tied trials at 6, 9 and 12 m/min, one vmapped batch, 1 ms traces."""
  params, sim = default
  rec = int(round(1e-3 / hindlimb.timestep))
  return _batched_trials(hindlimb, params, sim, GAIT_SPEEDS, GAIT_DURATION, rec)


@pytest.fixture(scope="session")
def half_dt_trial(default):
  """The 6 m/min trial with the physics timestep halved."""
  params, sim = default
  hl = model.load()
  hl2 = model.load(timestep=hl.timestep / 2)
  rec = int(round(1e-3 / hl2.timestep))
  return _batched_trials(hl2, params, sim, (6.0,), GAIT_DURATION, rec)
