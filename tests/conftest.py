"""Shared, session-scoped fixtures: the model and the compiled rollouts are built once."""

import functools
import os
from pathlib import Path

import jax
import numpy as np
import pytest

os.environ.setdefault("MJX_MOUSE_CACHE", str(Path(__file__).resolve().parent.parent / ".jax_cache"))

from mjx_mouse.jaxsetup import enable_compilation_cache  # noqa: E402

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


# The small sweep of tests/test_sweep.py, test_sweep_engine.py, test_hard_edges.py and
# test_backend.py: 4 cells (ratio 1.5, 2.0 x alpha 0.1, 1.0) of 5 s with learning;
# chunk_memory_mb = 0.3 -> 2 chunks of 2 cells. Tests that edit it keep these shapes where they
# can, so their compilations come from the persistent cache.
SWEEP_CONFIG = """
[sweep]
name = "test"
output = "{out}"
chunk_memory_mb = 0.3

[protocol]
base_speed_m_per_min = 6.0
t_split_s = 2.0
t_post_s = 3.5
duration_s = 5.0
fast_side = "right"

[fixed]
"cerebellum.enabled" = true

[axes]
"protocol.ratio" = {{ list = [1.5, 2.0] }}
"cerebellum.alpha" = {{ log = [0.1, 1.0, 2] }}
"""


def sweep_config(tmp_path, name="out", text=SWEEP_CONFIG, **edits):
  """Writes tmp_path/NAME.toml: ``text`` (a template with ``{out}``) with its output at
  tmp_path/NAME, then each ``old=new`` edit (``old`` must occur)."""
  text = text.format(out=tmp_path / name)
  for old, new in edits.items():
    assert old in text, old
    text = text.replace(old, new)
  p = tmp_path / f"{name}.toml"
  p.write_text(text)
  return p


@pytest.fixture(scope="session")
def small_sweep(tmp_path_factory):
  """SWEEP_CONFIG run once to its store, in this process: a namespace with ``path`` (the
  config file), ``out`` (the output directory), ``store`` (results.zarr), ``cfg`` (the loaded
  config) and ``ds`` (the dataset). Read-only: tests that alter a sweep copy ``out`` first."""
  import types
  from mjx_mouse import sweep as S
  tmp = tmp_path_factory.mktemp("small_sweep")
  path = sweep_config(tmp, "done")
  cfg = S.load_config(path)
  store = S.run(cfg, progress=False)
  return types.SimpleNamespace(path=path, out=tmp / "done", store=store, cfg=cfg, ds=S.load(store))
