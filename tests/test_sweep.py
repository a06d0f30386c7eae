"""Sweep engine: config validation, batched = single, resume after kill -9, divergence,
1 device = 4 devices."""

import functools
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from mjx_mouse import cli, experiment as X, sweep as S
from mjx_mouse.analysis.cells import METRICS, STATUS
from mjx_mouse.config import batch as BA, spec as SP

from mjx_mouse.core import rollout as R

from mjx_mouse.analysis import gait

from conftest import SWEEP_CONFIG as CONFIG, sweep_config as _config  # the small sweep


@pytest.mark.parametrize("old, new, needle", [
    ('name = "test"', 'name = "test"\nspeed = 1', "sweep.speed = 1: unknown key"),
    ("[fixed]", "[extra]\nx = 1\n[fixed]", "[extra]: unknown table"),
    ("[fixed]", "[cerebellum]\nalpha = 0.4\n[fixed]", "[cerebellum]: unknown table (did you mean 'learning'?)"),
    ("[fixed]", "[sim]\ntimestep_s = 1e-4\n[fixed]", "sim.timestep_s = 0.0001: unknown key (did you mean 'model.timestep_s'?)"),
    ("[fixed]", "[learning]\nalpha = -1\n[fixed]", "learning.alpha = -1: must be >= 0 and <= 100 rad/s"),
    ("[fixed]", "[individuals]\nn = 0\n[fixed]", "individuals.n = 0: must be an integer >= 1"),
    ("duration_s = 5.0", 'duration_s = "long"', "protocol.duration_s = 'long': must be > 0"),
    ("base_speed_m_per_min = 6.0", "base_speed_m_per_min = -6.0", "protocol.base_speed_m_per_min = -6.0: must be > 0"),
    ("[1.5, 2.0]", "[0.5, 2.0]", "protocol.ratio = 0.5: must be >= 1 and <= 10"),
    ("[1.5, 2.0]", "[1.5, nan]", "protocol.ratio = nan: must be >= 1 and <= 10"),
    ('"cerebellum.alpha"', '"cerebellum.beta"', "unknown parameter 'cerebellum.beta'"),
    ("log = [0.1, 1.0, 2]", "log = [0.0, 1.0, 2]", "axes.cerebellum.alpha.log = [0.0, 1.0, 2]: start and stop must be > 0"),
    ("log = [0.1, 1.0, 2]", "log = [0.1, 1.0, -2]", "must be [start, stop, n] with an integer n >= 1"),
    ("chunk_memory_mb = 0.3", "chunk_memory_mb = 0", "sweep.chunk_memory_mb = 0: must be a finite number > 0 MiB"),
    ("[fixed]", "[model]\ntimestep_s = 0.0\n[fixed]", "model.timestep_s = 0.0: must be > 0 and <= 0.002 s"),
    ("[fixed]", "[model]\ntimestep_s = -1e-4\n[fixed]", "model.timestep_s = -0.0001: must be > 0"),
    ("[fixed]", "[sim]\nmuscle_substeps = 0\n[fixed]", "sim.muscle_substeps = 0: must be an integer >= 1"),
    ("[fixed]", "[sim]\nmuscle_substeps = 2.5\n[fixed]", "sim.muscle_substeps = 2.5: must be an integer"),
    ("[fixed]", "[model]\nx64 = 1\n[fixed]", "model.x64 = 1: must be true or false"),
    ("[fixed]", "[model]\nsolver_iterations = 0\n[fixed]", "model.solver_iterations = 0: must be an integer >= 1 and <= 100"),
    ("[fixed]", "[individuals]\nsd = 0.3\n[fixed]", "individuals.sd = 0.3: must be >= 0 and <= 0.2"),
    ("[fixed]", "[individuals]\nspread = 0.1\n[fixed]", "individuals.spread = 0.1: unknown key"),
    ('"cerebellum.enabled" = true', '"cerebellum.enabled" = true\n"cerebellum.e_max" = nan', "cerebellum.e_max = nan: must be > 0 s, or inf"),
])
def test_bad_config_is_refused(tmp_path, old, new, needle, capsys):
  path = _config(tmp_path, **{old: new})
  with pytest.raises(X.ConfigError) as e:
    S.load_config(path)
  assert needle in str(e.value)
  assert cli.main(["sweep", str(path), "--dry-run"]) == 2
  assert needle in capsys.readouterr().err


@pytest.fixture(scope="module")
def full_run(small_sweep):
  """(config, dataset) of the session's small sweep (conftest.small_sweep)."""
  return small_sweep.cfg, small_sweep.ds


@pytest.mark.slow
def test_dataset_is_labelled(full_run):
  cfg, ds = full_run
  assert ds.sizes["protocol.ratio"] == 2 and ds.sizes["cerebellum.alpha"] == 2
  assert ds.sizes["limb"] == 2 and ds.sizes["stride"] > 0
  assert set(METRICS) <= set(ds.data_vars) and "double_support" in ds
  for key in ("config", "git_commit", "jax_version", "mujoco_version", "device"):
    assert key in ds.attrs
  assert (ds.status.values == 0).all()
  np.testing.assert_allclose(ds["cerebellum.alpha"].values, [0.1, 1.0])


def _single_vs_batched(full_run):
  """Max |touchdown-time difference| (s) and max |metric difference| (s) over all cells."""
  cfg, ds = full_run
  plan = S.plan(cfg)
  f = jax.jit(functools.partial(R.rollout, plan["hindlimb"], plan["sim"]))
  dt_max, dm_max, n = 0.0, 0.0, 0
  for i, idx in enumerate(cfg.batch.cells()):
    p = SP.resolve(cfg.batch.cell(i)).params
    state, _ = f(p)
    s = gait.recorder_strides(jax.tree.map(np.asarray, state.recorder))
    cell = ds.isel({"protocol.ratio": idx[0], "cerebellum.alpha": idx[1]})
    td = cell.t_touchdown.values  # right belt fast: slow = left = leg 0, as stored
    assert np.array_equal(np.isfinite(td), np.isfinite(s["t_touchdown"]))
    ok = np.isfinite(td)
    n += ok.sum()
    dt_max = max(dt_max, float(np.abs(td[ok] - s["t_touchdown"][ok]).max()))
    m = gait.split_metrics(s, 1, float(p.protocol.t_split), float(p.protocol.t_post))
    for k in ("early_split_asym_s", "late_split_asym_s", "aftereffect_s"):
      dm_max = max(dm_max, abs(float(cell[k]) - m[k]))
  return dt_max, dm_max, n


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "issue target not met in float32: batched and unbatched kernels differ by rounding, and "
    "over a 5 s cell with learning single touchdowns drift by up to 6 steps (1.5 ms measured); "
    "in float64 they are identical (test_in_float64_each_cell_equals_its_single_run_exactly)"))
def test_each_cell_equals_a_single_run_within_one_timestep(full_run):
  dt_max, dm_max, n = _single_vs_batched(full_run)
  assert n > 80
  assert dt_max <= 2.6e-4 and dm_max <= 2.6e-4, (dt_max, dm_max)


@pytest.mark.slow
def test_in_float64_each_cell_equals_its_single_run_exactly(full_run):
  """The float32 drift above is rounding amplified at contact events, not a batching error:
  in float64 the batched cells and the single runs give identical touchdown times (every
  event of the 5 s cells with learning)."""
  from mjx_mouse.core import model, params as P
  cfg, _ = full_run
  pl = S.plan(cfg)
  with jax.enable_x64(True):
    hl = model.load(x64=True)
    ps = [P.cast(SP.resolve(cfg.batch.cell(i)).params, jax.numpy.float64)
          for i in range(cfg.batch.n_cells)]
    batched, _ = jax.jit(jax.vmap(functools.partial(R.rollout, hl, pl["sim"])))(P.stack(ps))
    single = jax.jit(functools.partial(R.rollout, hl, pl["sim"]))
    n = 0
    for c, p in enumerate(ps):
      s1, _ = single(p)
      assert s1.data.qpos.dtype == np.float64
      a, b = np.asarray(s1.recorder.td_t), np.asarray(batched.recorder.td_t[c])
      np.testing.assert_array_equal(a, b)
      n += np.isfinite(a).sum()
  assert not jax.config.jax_enable_x64
  assert n > 80


@pytest.mark.slow
def test_resume_after_kill_gives_identical_dataset(tmp_path, full_run):
  cfg_full, ds_full = full_run
  path = _config(tmp_path, name="killed")
  env = {**os.environ, "PYTHONUNBUFFERED": "1"}
  proc = subprocess.Popen([sys.executable, "-m", "mjx_mouse.cli", "sweep", str(path),
                           "--no-progress"], env=env, stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL)
  chunks = tmp_path / "killed" / "chunks"
  deadline = time.time() + 300
  while time.time() < deadline and not (chunks.exists() and any(chunks.glob("chunk_*.done"))):
    time.sleep(0.2)
  proc.send_signal(signal.SIGKILL)
  proc.wait()
  done = sorted(chunks.glob("chunk_*.done"))
  n_chunks = S.plan(S.load_config(path))["n_chunks"]
  assert n_chunks >= 2 and 1 <= len(done) < n_chunks, "the kill should land mid-sweep"
  before = {p.name: p.stat().st_mtime_ns for p in done}
  assert cli.main(["sweep", str(path)]) == 2  # results exist: refuses without --resume
  cfg = S.load_config(path)
  ds = S.load(S.run(cfg, resume=True, progress=False))
  for p in done:  # nothing already computed was computed again
    assert p.stat().st_mtime_ns == before[p.name]
  assert len(list(chunks.glob("chunk_*.done"))) == n_chunks
  for v in ds.data_vars:
    np.testing.assert_array_equal(ds[v].values, ds_full[v].values, err_msg=v)


@pytest.mark.slow
def test_processes_share_the_chunks_and_the_last_assembles(tmp_path, full_run):
  """Two processes of a job (index k of 2, as jax.distributed or a job array would number them)
  take alternate chunks of one output's store; once the second has finished it holds the same
  dataset."""
  cfg_full, ds_full = full_run
  cfg = S.load_config(_config(tmp_path, name="shared"))
  n_chunks = S.plan(cfg)["n_chunks"]
  assert n_chunks >= 2
  out = S.run(cfg, progress=False, process=(1, 2))
  chunks = sorted(p.name for p in (out / "chunks").glob("chunk_*.done"))
  assert chunks == [f"chunk_{k:05d}.done" for k in range(1, n_chunks, 2)]
  assert out.name != S.STORE_NAME  # not complete: the output directory is returned
  ds = S.load(S.run(cfg, progress=False, process=(0, 2)))
  for v in ds.data_vars:
    np.testing.assert_array_equal(ds[v].values, ds_full[v].values, err_msg=v)
  with pytest.raises(X.ConfigError, match="process index = 2"):
    S.run(cfg, progress=False, process=(2, 2))
  assert cli.main(["sweep", str(_config(tmp_path, name="p")), "--process", "3/2"]) == 2


@pytest.mark.slow
def test_distributed_initialises_before_jax_is_used(tmp_path):
  """`--distributed` must call jax.distributed.initialize() before any JAX backend use (JAX
  refuses it afterwards, and loading a config creates arrays): a one-process job runs the
  sweep to its store."""
  path = _config(tmp_path, name="dist")
  code = ("import socket, sys, jax\n"
          "s = socket.socket(); s.bind(('localhost', 0)); port = s.getsockname()[1]; s.close()\n"
          "real = jax.distributed.initialize\n"
          "jax.distributed.initialize = lambda: real(f'localhost:{port}', 1, 0)\n"
          "from mjx_mouse import cli\n"
          f"rc = cli.main(['sweep', {str(path)!r}, '--distributed', '--no-progress'])\n"
          "assert jax.process_count() == 1\n"
          "sys.exit(rc)\n")
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
  assert r.returncode == 0, r.stderr[-2000:]
  assert "4 cells" in r.stdout and (tmp_path / "dist" / "results.zarr" / "zarr.json").is_file()


@pytest.mark.slow
def test_diverging_cell_is_flagged_and_neighbours_unchanged(tmp_path):
  # the good cell: muscles.toml's own f_max (the default controller has no gait with every
  # muscle at one value, e.g. 1.338, which random_search_6_12 walked with); the other: 100 N each
  good = "[1.338, 0.554, 1.916, 0.307, 4.162, 2.422, 0.591, 3.784]"
  text = CONFIG.replace('"cerebellum.alpha" = {{ log = [0.1, 1.0, 2] }}',
                        '"muscle.f_max" = {{ list = [%s, [%s]] }}' % (good, ", ".join(["100.0"] * 8)))
  text = text.replace("[1.5, 2.0]", "[1.5]")
  ds = S.load(S.run(S.load_config(_config(tmp_path, name="div", text=text)), progress=False))
  status = ds.status.values.ravel()
  assert status.tolist() == [0, STATUS.index("diverged")]
  assert np.isnan(ds.early_split_asym_s.values.ravel()[1])
  assert np.isfinite(ds.early_split_asym_s.values.ravel()[0])
  # the good cell equals the same cell run in a sweep without the diverging one
  alone = text.replace("[%s, [%s]]" % (good, ", ".join(["100.0"] * 8)), "[%s]" % good)
  assert alone != text
  ds1 = S.load(S.run(S.load_config(_config(tmp_path, name="alone", text=alone)), progress=False))
  np.testing.assert_array_equal(ds.t_touchdown.values[..., 0, :, :], ds1.t_touchdown.values[..., 0, :, :])


@pytest.mark.slow
def test_four_cpu_devices_equal_one(tmp_path, full_run):
  """The same sweep sharded over 4 forced host devices gives the same events and metrics."""
  cfg_full, ds_full = full_run
  path = _config(tmp_path, name="four")
  env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
  code = ("import jax; assert jax.local_device_count() == 4, jax.devices();"
          "from mjx_mouse import sweep as S; S.run(S.load_config(%r), progress=False)" % str(path))
  subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)
  ds = S.load(tmp_path / "four")
  assert ds.attrs["n_devices"] == 4
  td, td1 = ds.t_touchdown.values, ds_full.t_touchdown.values
  ok = np.isfinite(td) & np.isfinite(td1)
  assert np.array_equal(np.isfinite(td), np.isfinite(td1))
  assert np.abs(td[ok] - td1[ok]).max() <= 2.6e-4  # within one timestep
  for k in ("early_split_asym_s", "late_split_asym_s", "aftereffect_s"):
    np.testing.assert_allclose(ds[k].values, ds_full[k].values, atol=5e-4, err_msg=k)


@pytest.mark.slow
def test_individuals_and_x64_reach_every_cell(tmp_path):
  """[individuals] sd jitters each seed's parameters as spec.resolve does (resolve_batch ==
  resolve(cell), leaf by leaf and dtype by dtype); [model] x64 = true gives float64 params and
  model in the plan."""
  from mjx_mouse.core import params as P
  path = _config(tmp_path, **{"[fixed]": "[individuals]\nsd = 0.05\n[model]\nx64 = true\n[fixed]",
                              '"cerebellum.alpha" = { log = [0.1, 1.0, 2] }':
                              'seed = { list = [0, 2] }'})
  cfg = S.load_config(path)
  assert cfg.spec.individual_sd == 0.05 and cfg.spec.model.x64
  pl = S.plan(cfg)
  assert pl["base"].cpg.omega.dtype == np.float64
  assert pl["hindlimb"].mjx_model.opt.timestep.dtype == np.float64
  assert not jax.config.jax_enable_x64  # only inside the sweep's own context
  batch = BA.resolve_batch(cfg.batch).params
  with BA.precision(cfg.spec):
    for i in range(cfg.batch.n_cells):
      values = cfg.batch.values(i)
      a = jax.tree.map(lambda x: x[i], batch)
      b = SP.resolve(cfg.batch.cell(i)).params
      for n in P.leaf_names(a):
        x, y = np.asarray(P.get(a, n)), np.asarray(P.get(b, n))
        assert x.dtype == y.dtype, n
        np.testing.assert_array_equal(x, y, err_msg=n)
      f_max = np.asarray(a.muscle.f_max)
      base_f = np.asarray(pl["base"].muscle.f_max)
      assert np.array_equal(f_max, base_f) == (values["seed"] == 0)


def test_adaptation_tau_recovers_a_synthetic_time_constant():
  n = np.arange(60)
  e = 0.002 + 0.05 * np.exp(-n / 12.0)
  assert abs(gait.adaptation_tau(e) - 12.0) < 0.1
  assert np.isnan(gait.adaptation_tau(np.full(40, 0.03)))  # nothing decays
  assert np.isnan(gait.adaptation_tau(e[:5]))


@pytest.mark.slow
def test_sweep_plots(full_run, tmp_path):
  from mjx_mouse.analysis import plots
  _, ds = full_run
  plots.sweep_heatmap(ds, "late_split_asym_s", "cerebellum.alpha", "protocol.ratio",
                      tmp_path / "heat")
  plots.sweep_lines(ds, "aftereffect_s", "cerebellum.alpha", hue="protocol.ratio",
                    path=tmp_path / "lines")
  assert (tmp_path / "heat.png").stat().st_size > 5000
  assert (tmp_path / "lines.pdf").exists()
  assert "tau_adapt_strides" in ds


@pytest.mark.slow
def test_controller_file_sets_the_base_parameters(tmp_path):
  """A [controller] file (e.g. tune's tuned.toml) replaces models/controller.toml for every
  cell; a missing or broken one is refused before anything is compiled."""
  from mjx_mouse.core import model, params as P
  src = (model.MODELS_DIR / "controller.toml").read_text()
  import re
  assert re.search(r"^omega = ", src, flags=re.M)
  (tmp_path / "ctl.toml").write_text(re.sub(r"^omega = .*$", "omega = 17.5", src, flags=re.M))
  cfg = S.load_config(_config(tmp_path, **{"[fixed]": '[controller]\nfile = "ctl.toml"\n[fixed]'}))
  assert float(P.get(S.plan(cfg)["base"], "cpg.omega")) == 17.5
  with pytest.raises(X.ConfigError, match="controller.file = 'nope.toml': no such file"):
    S.load_config(_config(tmp_path, name="b", **{"[fixed]": '[controller]\nfile = "nope.toml"\n[fixed]'}))
  (tmp_path / "bad.toml").write_text("[cpg]\nomega = 1.0\n")
  with pytest.raises(X.ConfigError, match=re.escape(
      f"{tmp_path / 'bad.toml'}: [weights]: missing table (required: [cpg], [weights])")):
    S.load_config(_config(tmp_path, name="c", **{"[fixed]": '[controller]\nfile = "bad.toml"\n[fixed]'}))
