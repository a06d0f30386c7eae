"""MJX backends: JAX and Warp load and step the model, toe contacts read the same on
both data layouts, a closed-loop trial with Warp walks the gait of JAX, and bad backend names
(or Warp where it is not installed, or in gradient tuning) are refused in one line before
anything is compiled.

Warp runs on the CPU here (about 15-30 ms a physics step on the 2 shared cores, whatever the
batch: launch overhead) and builds its kernels once (about 1 min, cached in ~/.cache/warp).
"""

import dataclasses
import functools
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse import cli, experiment as X, sweep as S, tuning
from mjx_mouse.analysis import gait
from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.core import model, params as P, rollout as R
from mjx_mouse.core.model import mjx
from mjx_mouse.paths import CONFIGS_DIR

from conftest import GAIT_SPEEDS, sweep_config as _config

needs_warp = pytest.mark.skipif(not model.warp_installed(),
                                reason="warp-lang not installed (pip install -e '.[warp]')")
BACKENDS = ["jax", pytest.param("warp", marks=needs_warp)]

# Closed loop, Warp against JAX (test_warp_closed_loop_walks_the_jax_gait). Warp's constraint
# solver is a different implementation, so the trajectories drift apart slowly (joint angles
# differ by up to 0.07 rad after 3 s at 12 m/min, measured); the gait must stay the same:
# measured over 3 s at 6 and 12 m/min, events within 2 ms, stride frequency within 0.06 %,
# duty factor within 0.4 %, phase within 0.006 rad.
TRIAL_S = 2.0            # s simulated
MEASURE_FROM_S = 0.5     # s: metrics over [0.5, 2.0] s
EVENT_TOL_S = 0.003      # every touchdown and liftoff within 3 ms of JAX's
FREQ_RTOL = 0.01         # stride frequency within 1 %
DUTY_RTOL = 0.03         # duty factor within 3 %
PHASE_TOL_RAD = 0.05     # left-right phase within 0.05 rad


def _steps(hl, n):
  """n steps from the initial pose with zero applied torque and belts at 0.1 m/s: the toes
  drop onto the belts (first contact after about 100 steps). Returns the final data and
  per-step (toe_distance, extra): on Warp, extra is Warp's contact buffer; on JAX, the toe
  distance as the Warp path computes it (from the geom positions) on the same data."""
  speed = jnp.full(2, 0.1, jnp.float32)
  warp_like = dataclasses.replace(hl, backend="warp")  # only toe_distance reads it here

  def body(d, _):
    d = mjx.step(hl.mjx_model, model.drive_belts(hl, d, speed))
    extra = ((d._impl.nacon, d._impl.contact__dist, d._impl.contact__geom)
             if hl.backend == "warp" else model.toe_distance(warp_like, d))
    return d, (model.toe_distance(hl, d), extra)

  # initial_data inside the jit: run eagerly, its mjx.forward compiles hundreds of small ops
  return jax.jit(lambda: jax.lax.scan(body, model.initial_data(hl), None, length=n))()


@pytest.fixture(scope="module")
def stepped():
  """``stepped(backend)``: (model, ``_steps(model, 400)``), each backend's 400
  steps run once and shared by the tests below."""
  runs = {}

  def get(backend):
    if backend not in runs:
      hl = model.load(backend=backend)
      runs[backend] = (hl, _steps(hl, 400))
    return runs[backend]
  return get


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_both_backends_load_and_step(backend, stepped):
  hl, (d, (dist, _)) = stepped(backend)
  qpos0 = np.asarray(hl.init_qpos, np.asarray(d.qpos).dtype)  # initial_data's qpos
  assert hl.backend == backend and hl.mjx_model.impl.value == backend
  assert np.all(np.isfinite(np.asarray(d.qpos))) and bool(model.physics_ok(hl, d))
  dist = np.asarray(dist)
  # the toes start above their belts (1.0 = no contact), drop onto them (contact chatters on
  # the moving belt without muscles) and penetrate by at most 0.2 mm
  assert np.all(dist[0] == 1.0)
  assert np.all(np.sum(dist < 0, axis=0) > 50) and dist.min() > -2e-4, dist.min(axis=0)
  assert np.max(np.abs((np.asarray(d.qpos) - qpos0)[hl.joint_qpos])) > 1e-3


@pytest.mark.slow
def test_toe_distance_of_jax_equals_the_geometric_one_of_warp(stepped):
  """The Warp path's sphere-box distance from the geom positions equals JAX's pair contact
  distance at every step, contact (negative) or not (1.0), on the JAX backend's trajectory."""
  _, (_, (a, b)) = stepped("jax")
  a, b = np.asarray(a), np.asarray(b)
  assert np.sum(a == 1.0) > 10 and np.sum(a < 0) > 100  # separated and penetrating steps
  np.testing.assert_array_equal(a == 1.0, b == 1.0)
  np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


@pytest.mark.slow
@needs_warp
def test_warp_contacts_equal_the_geometric_toe_distance(stepped):
  """Warp's own contact buffer (one world: no other world's contacts in it) against
  ``toe_distance``: the same pairs in contact at every step, with the same distances."""
  hl, (_, (dist, (nacon, cdist, cgeom))) = stepped("warp")
  dist, nacon, cdist, cgeom = map(np.asarray, (dist, nacon, cdist, cgeom))
  in_contact = 0
  for t in range(len(dist)):
    own = np.ones(2)
    for i in range(int(nacon[t].reshape(-1)[0])):
      leg = list(hl.toe_geom).index(int(cgeom[t, i, 0]))
      assert int(cgeom[t, i, 1]) == hl.belt_geom[leg]
      own[leg] = cdist[t, i]
    np.testing.assert_allclose(dist[t], own, rtol=0, atol=1e-9, err_msg=f"step {t}")
    in_contact += int(np.sum(own < 0))
  assert in_contact > 100


@pytest.mark.slow
@needs_warp
def test_warp_flags_worlds_whose_contacts_did_not_fit():
  """A Warp model sized for fewer worlds than the batch has too small a contact buffer: the
  rollout must flag the worlds that lost contacts (non-finite, frozen) instead of letting the
  toes fall through the belts. 0.2 s: the toes touch down at about 0.14 s."""
  base, sim = P.default_params()
  cfg = R.SimConfig.from_table(sim, duration=0.2)
  small = model.load(backend="warp", worlds=1)
  state, _ = jax.jit(jax.vmap(functools.partial(R.rollout, small, cfg)))(P.stack([base] * 3))
  assert not np.all(np.asarray(state.finite))


@pytest.fixture(scope="module")
def warp_trials():
  """The conftest gait trials (6, 9, 12 m/min), TRIAL_S long, with Warp, one vmapped batch."""
  hl = model.load(backend="warp", worlds=len(GAIT_SPEEDS))
  base, sim = P.default_params()
  cfg = R.SimConfig.from_table(sim, duration=TRIAL_S, record_every=round(1e-3 / hl.timestep))
  batch = P.stack([P.with_tied_speed(base, v) for v in GAIT_SPEEDS])
  state, trace = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))(batch)
  return np.asarray(state.finite), jax.tree.map(np.asarray, trace)


def _window(trace, i, t_end):
  keep = np.asarray(trace.time[i]) <= t_end + 1e-9
  return jax.tree.map(lambda x: np.asarray(x[i])[keep], trace)


@needs_warp
@pytest.mark.slow
def test_warp_closed_loop_walks_the_jax_gait(warp_trials, gait_trials):
  finite_w, tw = warp_trials
  finite_j, tj = gait_trials  # JAX, 7 s: its first TRIAL_S are the same trial (causal)
  assert finite_w.all() and finite_j.all()
  n_debounce = 10  # samples (10 ms at 1 ms records, as SimConfig.debounce_s)
  for i, speed in enumerate(GAIT_SPEEDS):
    w, j = _window(tw, i, TRIAL_S), _window(tj, i, TRIAL_S)
    assert w.time.shape == j.time.shape and np.allclose(w.time, j.time)
    ew, ej = gait.detect_events(w.contact, n_debounce), gait.detect_events(j.contact, n_debounce)
    for leg in range(2):
      for kind in ("touchdown", "liftoff"):
        a, b = getattr(ew, kind)[leg], getattr(ej, kind)[leg]
        a, b = a[a >= 0], b[b >= 0]
        assert len(a) == len(b) >= 5, (speed, leg, kind, len(a), len(b))
        dt = np.abs(w.time[a] - j.time[b])
        assert dt.max() <= EVENT_TOL_S, (speed, leg, kind, dt.max())
    sw = gait.summary_from_trace(w, True, t_start=MEASURE_FROM_S)
    sj = gait.summary_from_trace(j, True, t_start=MEASURE_FROM_S)
    assert sw["n_strides"] == sj["n_strides"] >= 3
    np.testing.assert_allclose(sw["stride_frequency_hz"], sj["stride_frequency_hz"], rtol=FREQ_RTOL)
    for leg in ("left", "right"):
      np.testing.assert_allclose(sw[f"duty_factor_{leg}"], sj[f"duty_factor_{leg}"], rtol=DUTY_RTOL)
    assert abs(sw["relative_phase_rad"] - sj["relative_phase_rad"]) <= PHASE_TOL_RAD


# --- refusals: one line naming the field, the value and what is allowed -------------------

@pytest.mark.parametrize("bad", ["mjx", "JAX", "", None, 1])
def test_bad_backend_names_are_refused(bad):
  with pytest.raises(ValueError) as e:
    model.load(backend=bad)
  msg = str(e.value)
  assert msg == f"backend = {bad!r}: must be one of 'jax', 'warp'"


def test_spec_and_core_list_the_same_backends():
  assert SP.BACKENDS == model.BACKENDS == ("jax", "warp")


@pytest.mark.parametrize("backend", BACKENDS)
def test_resolve_passes_the_backend_to_the_model(backend):
  """``model.backend`` of the run specification is what ``resolve`` loads (one model per spec)."""
  spec = SP.RunSpec(model=SP.ModelSpec(backend=backend))
  hl = SP.resolve(spec).hindlimb
  assert hl.backend == backend and hl.mjx_model.impl.value == backend and hl.worlds == 1
  assert SP.RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))).model.backend == backend
  assert model.with_worlds(hl, 8).worlds == 8 and model.with_worlds(hl, 1) is hl


def test_missing_warp_is_one_line_before_compiling(monkeypatch, capsys, tmp_path):
  monkeypatch.setattr(model, "warp_installed", lambda: False)
  with pytest.raises(ValueError, match=r"^backend = 'warp': needs warp-lang, which is not "
                     r"installed here; pip install 'mjx-mouse\[warp\]' \(or use 'jax'\)$"):
    model.load(backend="warp")
  with pytest.raises(ConfigError, match=r"^model.backend = 'warp': needs warp-lang, which is "
                     r"not installed here; pip install 'mjx-mouse\[warp\]' \(or use 'jax'\)$"):
    SP.ModelSpec(backend="warp")
  for argv in (["run", "--backend", "warp"], ["bench", "--backend", "jax", "warp"]):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"mjx-mouse {argv[0]}: error: --backend = 'warp': needs " \
        "warp-lang" in err, err
  path = _config(tmp_path, **{"[fixed]": '[model]\nbackend = "warp"\n[fixed]'})
  assert cli.main(["sweep", str(path)]) == 2
  assert "model.backend = 'warp': needs warp-lang" in capsys.readouterr().err


@pytest.mark.slow
def test_missing_warp_in_a_fresh_process(tmp_path):
  """As a user without the extra sees it: ``import warp`` fails, MJX reports it on stderr
  (not stdout), and ``run --backend warp`` exits 2 with one line."""
  (tmp_path / "warp.py").write_text("raise ImportError('no warp here')\n")
  env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path)] + sys.path)}
  out = subprocess.run([sys.executable, "-m", "mjx_mouse.cli", "run", "--backend", "warp",
                        "--json"], capture_output=True, text=True, env=env, timeout=300)
  assert out.returncode == 2 and out.stdout == ""
  last = out.stderr.strip().splitlines()[-1]
  assert last.startswith("mjx-mouse run: error: --backend = 'warp': needs warp-lang")


def test_sweep_sim_backend_is_checked(tmp_path):
  for value, needle in (('"mjx"', "model.backend = 'mjx': one of ['jax', 'warp']"),
                        ("1", "model.backend = 1: one of ['jax', 'warp']"),
                        ('"warp"\nx64 = true', "model.x64 = True: float64 runs on the JAX backend "
                         "only (model.backend = 'warp')")):
    path = _config(tmp_path, **{"[fixed]": f"[model]\nbackend = {value}\n[fixed]"})
    with pytest.raises(X.ConfigError) as e:
      S.load_config(path)
    assert needle in str(e.value)
  with pytest.raises(ConfigError, match=r"^model.x64 = True: float64 runs on the JAX backend"):
    SP.ModelSpec(backend="warp", x64=True)
  path = _config(tmp_path, **{"[fixed]": '[model]\nbackend = "jax"\n[fixed]'})
  cfg = S.load_config(path)
  assert cfg.spec.model.backend == "jax" and S.plan(cfg)["hindlimb"].backend == "jax"


@needs_warp
def test_sweep_sim_backend_warp_reaches_the_model(tmp_path):
  """``[model] backend = "warp"`` is the cells' ModelSpec.backend, and the plan sizes Warp's
  contact buffer for one chunk (nothing is compiled)."""
  path = _config(tmp_path, **{"[fixed]": '[model]\nbackend = "warp"\n[fixed]'})
  cfg = S.load_config(path)
  assert cfg.spec.model.backend == "warp"
  pl = S.plan(cfg)
  assert pl["hindlimb"].backend == "warp" and pl["hindlimb"].worlds == pl["chunk"]


def test_experiment_sim_backend_is_checked(tmp_path):
  text = (CONFIGS_DIR / "paper.toml").read_text()
  assert "[model]" not in text
  for value, needle in (('"mjx"', "model.backend = 'mjx': one of ['jax', 'warp']"),
                        ('"warp"\nx64 = true', "model.x64 = True: float64 runs on the JAX")):
    path = tmp_path / "paper.toml"
    path.write_text(text + f"\n[model]\nbackend = {value}\n")
    with pytest.raises(X.ConfigError) as e:
      X.load_config(path)
    assert needle in str(e.value)
  path.write_text(text + '\n[model]\nbackend = "jax"\n')
  assert X.load_config(path)["model"]["backend"] == "jax"


def test_gradient_tuning_refuses_warp(tmp_path):
  text = (CONFIGS_DIR / "tune_gait.toml").read_text()
  # its [controller] file is relative to configs/: the copy in tmp_path names the same file
  text = text.replace('file = "../models/controllers/random_search_6_12.toml"',
                      f'file = "{(CONFIGS_DIR / ".." / "models" / "controllers" / "random_search_6_12.toml").resolve()}"')
  text = text.replace("[sim]\n", '[model]\nbackend = "warp"\n[sim]\n', 1)
  path = tmp_path / "tune.toml"
  path.write_text(text)
  with pytest.raises(X.ConfigError) as e:
    tuning.TuneSpec.from_toml(path)
  assert str(e.value) == (f"{path}: model.backend = 'warp': gradient tuning runs on the JAX backend only "
                          "('jax'): gradients are taken through MJX's JAX step, not Warp's")
