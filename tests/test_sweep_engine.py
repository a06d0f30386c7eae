"""Sweep engine: the engine (params as arrays, rollout in segments, host analysis of
a whole chunk, in worker processes or not) gives exactly what the engine before it gave (one
rollout call per chunk, the per-cell analysis loop), chunk params built as arrays equal the
per-cell ones, the Zarr store written by two processes (CLI ``--process``, and submitit's local
executor) equals a one-process run, chunks overlap (the timeline), a half-written chunk is
recomputed alone, the chunk budget. Corrupt regions after their marker: test_hard_edges."""

import functools
import json
import os
import shutil
import subprocess
import sys
import types

import jax
import numpy as np
import pytest
import xarray as xr

from mjx_mouse import cli, sweep as S
from mjx_mouse.analysis import cells as AC, gait
from mjx_mouse.config import batch as BA, spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.core import params as P, rollout as R
from mjx_mouse.engine import driver, plan as PL, store as ST

from conftest import SWEEP_CONFIG as CONFIG, sweep_config as _config  # the small sweep


def _env(**extra):
  return {**os.environ, "PYTHONUNBUFFERED": "1", **extra}


def _markers(out):
  return [json.loads(m.read_text()) for m in sorted((out / "chunks").glob("chunk_*.done"))]


@pytest.fixture(scope="module")
def one_process(small_sweep):
  """The session's small sweep (conftest.small_sweep), run in this process: (config, store
  path, dataset); 2 chunks."""
  assert S.plan(small_sweep.cfg)["n_chunks"] >= 2
  return small_sweep.cfg, small_sweep.store, small_sweep.ds


def _assert_same(ds, ref):
  assert set(ds.data_vars) == set(ref.data_vars)
  for v in ref.data_vars:
    np.testing.assert_array_equal(ds[v].values, ref[v].values, err_msg=v)
    assert ds[v].dtype == ref[v].dtype, v


# --- the engine gives what one rollout call per chunk and a per-cell loop give ---------------

@pytest.mark.slow
def test_the_engine_equals_one_rollout_call_per_chunk_and_the_per_cell_loop(one_process):
  """The reference: a chunk as one jitted vmap of the whole rollout (init included) over
  ``P.stack`` of the cells' params (the last chunk padded with its last cell), analysed by a
  per-cell loop. The engine (init and 4000-step segments as separate calls, params as arrays,
  the analysis of the whole chunk) stores the same numbers, bit for bit."""
  cfg, path, ds = one_process
  pl = S.plan(cfg)
  chunk = ST.chunk_cells(path)
  grid = cfg.batch.cells()
  f = jax.jit(jax.vmap(functools.partial(R.rollout, pl["hindlimb"], pl["sim"])))
  flat = S.open_store(path).load()
  duration = cfg.spec.protocol.duration_s
  n_ok = 0
  for k in range(pl["n_chunks"]):
    idx = grid[k * chunk:(k + 1) * chunk]
    plist = [SP.resolve(cfg.batch.cell(k * chunk + c)).params for c in range(len(idx))]
    plist += [plist[-1]] * (chunk - len(plist))
    state, _ = f(P.stack(plist))
    rec = jax.tree.map(np.asarray, state.recorder)
    finite = np.asarray(state.finite)
    for c in range(len(idx)):  # the pre-issue-16 loop (sweep.finish)
      one = jax.tree.map(lambda x: x[c], rec)
      s = gait.recorder_strides(one, fast=int(np.asarray(plist[c].protocol.fast_side)))
      st = AC.status(bool(finite[c]), one, duration)
      m = gait.split_metrics(s, 1, float(plist[c].protocol.t_split),
                             float(plist[c].protocol.t_post),
                             e_max=float(plist[c].cerebellum.e_max))
      cell = k * chunk + c
      assert int(flat["status"].values[cell]) == st
      n_ok += st == 0
      for name in AC.METRICS:
        want = float(m[name]) if st == 0 else np.nan
        np.testing.assert_array_equal(flat[name].values[cell], want, err_msg=name)
      for name in AC.STRIDE_VARS:
        want = s[name] if st == 0 else np.full_like(s[name], np.nan)
        np.testing.assert_array_equal(flat[name].values[cell], want, err_msg=name)
  assert n_ok == len(grid)


@pytest.mark.slow
def test_analysis_in_worker_processes_equals_the_main_process(tmp_path, one_process):
  """The host analysis split over worker processes (``spawn``), as on an accelerator's host,
  stores the same numbers as the analysis in the main process."""
  _, _, ref = one_process
  path = _config(tmp_path, "workers")
  r = subprocess.run([sys.executable, "-m", "mjx_mouse.cli", "sweep", str(path), "--no-progress"],
                     env=_env(MJX_MOUSE_ANALYSIS_WORKERS="2"), capture_output=True, text=True,
                     timeout=600)
  assert r.returncode == 0, r.stderr[-3000:]
  assert "host analysis in 2 worker process(es)" in r.stdout, r.stdout
  _assert_same(S.load(tmp_path / "workers"), ref)
  assert all(m["analysis_cpu_s"] > 0 for m in _markers(tmp_path / "workers"))


@pytest.mark.slow
def test_x64_sweep_runs_its_chunks_in_float64(tmp_path):
  """``jax.enable_x64`` is per thread: the dispatcher thread enters the sweep's precision, so
  an x64 sweep's chunks run in float64 and equal the pre-issue-16 engine's, cell by cell."""
  text = (CONFIG.replace("[fixed]", "[model]\nx64 = true\n[fixed]")
          .replace("t_split_s = 2.0", "t_split_s = 0.5").replace("t_post_s = 3.5", "t_post_s = 1.0")
          .replace("duration_s = 5.0", "duration_s = 1.5")
          .replace('"protocol.ratio" = {{ list = [1.5, 2.0] }}', '"protocol.ratio" = {{ list = [2.0] }}'))
  cfg = S.load_config(_config(tmp_path, "x64", text))
  path = S.run(cfg, progress=False)
  flat = S.open_store(path).load()
  pl = S.plan(cfg)
  assert pl["n_chunks"] == 2
  with BA.precision(cfg.spec):
    f = jax.jit(jax.vmap(functools.partial(R.rollout, pl["hindlimb"], pl["sim"])))
    for c in range(cfg.batch.n_cells):
      state, _ = f(P.stack([SP.resolve(cfg.batch.cell(c)).params]))
      td = np.asarray(state.recorder.td_t[0])
      assert td.dtype == np.float64 and np.isfinite(td).sum() >= 4
      s = gait.recorder_strides(jax.tree.map(lambda x: np.asarray(x[0]), state.recorder), fast=1)
      np.testing.assert_array_equal(flat["t_touchdown"].values[c], s["t_touchdown"])


# --- chunk params as arrays -------------------------------------------------------------

@pytest.mark.parametrize("extra", ["", pytest.param("[individuals]\nsd = 0.05\n", marks=pytest.mark.slow),
                                   pytest.param("[model]\nx64 = true\n", marks=pytest.mark.slow)])
def test_resolve_batch_equals_the_stacked_resolved_cells(tmp_path, extra):
  """``resolve_batch`` of a slice (padded with its last cell) equals ``spec.resolve`` of each
  ``BatchSpec.cell``, stacked, leaf by leaf and dtype by dtype."""
  text = CONFIG.replace('"cerebellum.alpha" = {{ log = [0.1, 1.0, 2] }}',
                        '"cerebellum.alpha" = {{ log = [0.1, 1.0, 3] }}\n'
                        'seed = {{ list = [0, 3, 7] }}\n'
                        '"cpg.onset" = {{ list = [[0.0, 0.1, 0.2, 0.3], 0.5] }}\n'
                        '"cerebellum.signed" = {{ list = [true, false] }}\n'
                        '"protocol.fast_side" = {{ list = [0, 1] }}')
  text = text.replace("[fixed]", extra + "[fixed]")
  cfg = S.load_config(_config(tmp_path, "params", text))
  batch = cfg.batch
  with BA.precision(cfg.spec):
    base = SP.resolve(cfg.spec).params
    assert batch.n_cells == 144
    for lo, hi, size in [(0, 144, None), (5, 40, None), (130, 144, 16)]:
      want = [SP.resolve(batch.cell(i)).params for i in range(lo, hi)]
      want += [want[-1]] * ((size or hi - lo) - len(want))
      want = P.stack(want)
      got = BA.resolve_batch(batch, lo, hi, size=size).params
      for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(want), jax.tree.leaves(got)):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, path
        np.testing.assert_array_equal(a, b, err_msg=str(path))
    if "sd" in extra:  # the jitter reached the seeds' cells, not seed 0's
      omega = np.asarray(BA.resolve_batch(batch, 0, 144).params.cpg.omega)
      seeds = np.array([batch.axes["seed"][i[2]] for i in batch.cells()])
      assert np.all(omega[seeds == 0] == np.asarray(base.cpg.omega))
      assert np.all(omega[seeds != 0] != np.asarray(base.cpg.omega))


# --- store: processes, resume, timeline ---------------------------------------------------

@pytest.mark.slow
def test_two_processes_write_one_zarr_store_equal_to_one_process(tmp_path, one_process):
  """`mjx-mouse sweep --process 0/2` and `1/2` started together on one output: each writes its
  own chunks' regions; the store equals the one-process run and opens with xarray.open_zarr."""
  _, _, ref = one_process
  path = _config(tmp_path, "two")
  procs = [subprocess.Popen([sys.executable, "-m", "mjx_mouse.cli", "sweep", str(path),
                             "--process", f"{i}/2", "--no-progress"], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
           for i in range(2)]
  logs = [p.communicate(timeout=900)[0] for p in procs]
  assert [p.returncode for p in procs] == [0, 0], logs
  assert sum("wrote" in log for log in logs) >= 1, logs  # the last to finish completes it
  store = tmp_path / "two" / ST.NAME
  flat = xr.open_zarr(store, consolidated=False)
  assert flat.attrs["complete"] and flat.sizes["cell"] == 4
  one = xr.open_zarr(store, consolidated=False).isel(cell=2)  # one cell alone
  assert one["t_touchdown"].shape == (2, 512)
  import zarr
  a = zarr.open_array(str(store / "t_touchdown"), mode="r")
  chunk = ST.chunk_cells(store)
  assert a.shards == (chunk, 2, 512)  # one shard per sweep chunk
  procs_of = [m["process"] for m in _markers(tmp_path / "two")]
  assert procs_of == [f"{k % 2}/2" for k in range(len(procs_of))]
  _assert_same(S.load(store), ref)
  runs = json.loads(flat.attrs["timing_runs"])
  assert sorted(r["process"] for r in runs) == ["0/2", "1/2"]


def _check_timeline(ev):
  for e in ev:
    assert e["dispatch"] <= e["enqueued"] <= e["fetched"] <= e["analysed"] <= e["written"]
    assert e["dispatch"] <= e["ready"] <= e["fetched"]
  for a, b in zip(ev, ev[1:]):
    assert b["dispatch"] < a["written"]     # the device does not wait for the host's writing:
    assert b["dispatch"] < a["ready"] + 1.0  # the next chunk goes as this one is done (or before)
    assert a["written"] < b["ready"]        # and this one is written while the next computes


@pytest.mark.slow
def test_timeline_shows_overlap_and_timing_attributes(one_process):
  """Chunk k+1 is enqueued before chunk k is written, and chunk k is written before chunk k+1
  is done; the wall-time split is in the attributes."""
  cfg, path, ds = one_process
  ev = _markers(path.parent)
  assert len(ev) == S.plan(cfg)["n_chunks"]
  _check_timeline(ev)
  for k in ("compile_s", "device_s", "host_analysis_s", "writing_s", "wall_s",
            "sustained_env_steps_per_s", "host_analysis_cpu_s"):
    assert ds.attrs[f"timing_{k}"] > 0, k
  assert ds.attrs["timing_env_steps"] == 4 * 20000
  assert ds.attrs["timing_device_s"] < ds.attrs["timing_wall_s"]
  assert 0 < ds.attrs["wall_s"] and ds.attrs["chunk_cells"] == ST.chunk_cells(path)


@pytest.mark.slow
def test_overlap_holds_when_enqueuing_blocks_as_on_the_gpu(tmp_path, monkeypatch, one_process):
  """On the GPU (H100, jax 0.11.2) enqueuing a chunk returned only when its computation was
  about done, so an engine that enqueued chunk k+1 on the host's own thread wrote chunk k only
  after chunk k+1 had finished. Here enqueuing is made to block the same way: the dispatcher
  thread still lets the host write chunk k while chunk k+1 computes, with the same results."""
  _, _, ref = one_process
  real = driver.Driver.dispatch

  def blocking(self, params, on_segment=lambda t: None):
    out = real(self, params, on_segment)
    jax.block_until_ready(out)
    return out

  monkeypatch.setattr(driver.Driver, "dispatch", blocking)
  cfg = S.load_config(_config(tmp_path, "blocking"))
  path = S.run(cfg, progress=False)
  ev = _markers(path.parent)
  _check_timeline(ev)
  for e in ev:
    assert e["ready"] <= e["enqueued"] + 0.5  # enqueuing did block until the chunk was done
  _assert_same(S.load(path), ref)


@pytest.mark.slow
def test_half_written_chunk_is_recomputed_alone(tmp_path, one_process):
  """A chunk whose region was half written (no marker: the process died while writing) is
  recomputed on --resume; chunks already marked are not touched; --netcdf exports the result
  as the old dataset.nc."""
  cfg, path, ref = one_process
  src = path.parent
  dst = tmp_path / "one"
  shutil.copytree(src, dst)
  (dst / "config.toml").write_text((dst / "config.toml").read_text().replace(str(src), str(dst)))
  cfg_path = tmp_path / "one.toml"
  cfg_path.write_text((dst / "config.toml").read_text())
  last = len(_markers(dst)) - 1
  (dst / "chunks" / f"chunk_{last:05d}.done").unlink()
  import zarr
  a = zarr.open_array(str(dst / ST.NAME / "t_touchdown"), mode="r")
  shard = dst / ST.NAME / "t_touchdown" / a.metadata.encode_chunk_key((last, 0, 0))
  assert shard.is_file()
  shard.write_bytes(shard.read_bytes()[:10])  # truncated
  kept = {m.name: m.stat().st_mtime_ns for m in (dst / "chunks").glob("chunk_*.done")}
  assert cli.main(["sweep", str(cfg_path), "--no-progress"]) == 2  # results: needs --resume
  assert cli.main(["sweep", str(cfg_path), "--resume", "--no-progress", "--netcdf"]) == 0
  for name, t in kept.items():
    assert (dst / "chunks" / name).stat().st_mtime_ns == t
  _assert_same(S.load(dst), ref)
  nc = S.load(dst / "dataset.nc")  # the netCDF export: the old layout
  _assert_same(nc, ref)
  assert nc["status"].dims == ("protocol.ratio", "cerebellum.alpha")


@pytest.mark.slow
def test_max_chunks_stops_and_resume_continues(tmp_path, one_process):
  _, _, ref = one_process
  path = _config(tmp_path, "part")
  assert cli.main(["sweep", str(path), "--no-progress", "--max-chunks", "1"]) == 0
  assert len(_markers(tmp_path / "part")) == 1
  part = S.load(tmp_path / "part")
  assert S.status_counts(part)["missing"] == 4 - ST.chunk_cells(tmp_path / "part" / ST.NAME)
  assert not S.attributes(tmp_path / "part").get("complete")
  assert cli.main(["sweep", str(path), "--no-progress", "--resume"]) == 0
  _assert_same(S.load(tmp_path / "part"), ref)
  assert cli.main(["sweep", str(path), "--max-chunks", "0"]) == 2


@pytest.mark.slow
def test_submitit_local_executor_runs_the_sweep_as_two_tasks(tmp_path, one_process):
  from mjx_mouse import launch as L
  _, _, ref = one_process
  path = _config(tmp_path, "array")
  jobs = L.submit(path, 2, tmp_path / "submitit", cluster="local", timeout_min=20)
  results = [j.result() for j in jobs]
  assert any(r.endswith(ST.NAME) for r in results), results
  _assert_same(S.load(tmp_path / "array"), ref)
  with pytest.raises(ConfigError, match="has results; pass --resume"):
    L.submit(path, 2, tmp_path / "submitit", cluster="local")


# --- chunk size from the device's memory -----------------------------------------------------

def test_chunk_budget_from_device_memory(monkeypatch):
  assert S.chunk_budget(None) == (1024 * 2**20, "sweep.chunk_memory_mb (CPU)")
  assert S.chunk_budget(8.0)[0] == 8 * 2**20
  gpu = types.SimpleNamespace(platform="gpu", device_kind="Fake GPU",
                              memory_stats=lambda: {"bytes_limit": 60 * 2**30, "bytes_in_use": 10 * 2**30})
  monkeypatch.setattr(PL.jax, "local_devices", lambda: [gpu])
  budget, source = S.chunk_budget(None)
  assert budget == pytest.approx(PL.DEVICE_MEMORY_FRACTION * 50 * 2**30) and "free memory" in source
  assert S.chunk_budget(1024.0) == (1024 * 2**20, "sweep.chunk_memory_mb")  # a cap
  assert S.chunk_budget(1e9)[0] == budget  # a cap above the free memory does not raise it


def test_plan_caps_and_rounds_chunks(tmp_path):
  """max_chunk_cells caps a chunk (equal chunks rounded up to the store's 64-cell read unit,
  never above the cap); chunk_memory_mb gives the chunks it always gave."""
  text = CONFIG.replace('"cerebellum.alpha" = {{ log = [0.1, 1.0, 2] }}',
                        '"cerebellum.alpha" = {{ log = [0.1, 1.0, 50] }}\nseed = {{ list = [0, 1] }}')
  capped = text.replace("chunk_memory_mb = 0.3", "max_chunk_cells = 130")
  pl = S.plan(S.load_config(_config(tmp_path, "capped", capped)))
  assert (pl["n_chunks"], pl["chunk"], pl["budget_source"]) == (2, 128, "sweep.max_chunk_cells")
  pl = S.plan(S.load_config(_config(tmp_path, "mb", text.replace("0.3", "3.0"))))
  assert pl["budget_source"] == "sweep.chunk_memory_mb (CPU)" and pl["chunk"] % 64 != 0
  assert ST.inner_cells(pl["chunk"]) <= 64 and pl["chunk"] % ST.inner_cells(pl["chunk"]) == 0
  with pytest.raises(ConfigError, match="sweep.max_chunk_cells = 0: must be an integer >= 1"):
    S.load_config(_config(tmp_path, "bad", text.replace("chunk_memory_mb = 0.3", "max_chunk_cells = 0")))
