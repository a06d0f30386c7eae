"""Shared, session-scoped fixtures: the model and the compiled rollouts are built once."""

import functools
import importlib
import os
import time
from pathlib import Path

import jax
import numpy as np
import pytest

os.environ.setdefault("MJX_MOUSE_CACHE", str(Path(__file__).resolve().parent.parent / ".jax_cache"))

from mjx_mouse.jaxsetup import enable_compilation_cache  # noqa: E402

enable_compilation_cache()

from mjx_mouse import cli  # noqa: E402
from mjx_mouse.core import model, muscles, params as P, rollout as R  # noqa: E402

# Every XLA compilation in this process (s): a refused input must not add any of weight.
COMPILES: list[float] = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, secs, **kw: COMPILES.append(secs)
    if event == "/jax/core/compile/backend_compile_duration" else None)
MAX_COMPILE_S = 1.0  # eager one-op kernels of loading a config at most, never a rollout


def refused(argv, capsys, max_wall_s: float = 10.0) -> str:
  """The one stderr line of a refused in-process ``mjx-mouse`` call: exit 2, one line naming
  the command, no traceback, nothing compiled, within ``max_wall_s`` (a rollout compiles for
  a minute or more). The command's module is imported first: importing it is not the
  refusal's work (a fresh ``mjx-mouse`` process pays it once)."""
  argv = [str(a) for a in argv]
  if argv and argv[0] in cli.COMMANDS:
    importlib.import_module(f"mjx_mouse.app.{argv[0]}")
  n_compiles = len(COMPILES)
  t0 = time.time()
  try:
    rc = cli.main(argv)
  except SystemExit as e:  # argparse's own errors
    rc = e.code
  wall = time.time() - t0
  out = capsys.readouterr()
  assert rc == cli.EXIT_USAGE, out.err
  lines = out.err.strip().splitlines()
  assert len(lines) == 1, out.err
  assert lines[0].startswith(f"mjx-mouse {argv[0]}: error: "), lines[0]
  assert "Traceback" not in out.err + out.out
  assert wall < max_wall_s, f"{wall:.1f} s: work was done before refusing"
  assert sum(COMPILES[n_compiles:]) < MAX_COMPILE_S, "something was compiled before refusing"
  return lines[0]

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
