"""Hard edges: a corrupt chunk region is named and recomputed on --resume, `summarize` refuses a
netCDF export older than its chunks, unwritable outputs and `run --timestep 0.01` are refused before any
work, failed results exit 3, the warp import lines are silenced, and the render tests skip
(naming libosmesa6) without a GL backend except under CI=true."""

import os
import re
import shutil
import subprocess
import sys
import time
import types

import numpy as np
import pytest

from mjx_mouse import cli, render as RD, sweep as S
from mjx_mouse.analysis import cells as AC
from mjx_mouse.engine import store as ST
from mjx_mouse.paths import MODELS_DIR, REPO

from conftest import refused, sweep_config  # sweep_config: the small sweep (SWEEP_CONFIG)


def _cli(argv, capsys):
  """(exit status, stdout, stderr, wall s) of an in-process ``mjx-mouse`` call."""
  t0 = time.time()
  rc = cli.main([str(a) for a in argv])
  out = capsys.readouterr()
  return rc, out.out, out.err, time.time() - t0


@pytest.fixture(scope="module")
def finished(small_sweep):
  """A finished sweep (conftest.small_sweep): (config path, output directory, its dataset)."""
  return small_sweep.path, small_sweep.out, small_sweep.ds


def _copy(finished, tmp_path, name):
  """A copy of the finished sweep at tmp_path/name with its config pointing there."""
  path, out, _ = finished
  dst = tmp_path / name
  shutil.copytree(out, dst)
  text = (dst / "config.toml").read_text().replace(str(out), str(dst))
  (dst / "config.toml").write_text(text)
  cfg = tmp_path / f"{name}.toml"
  cfg.write_text(text)
  return cfg, dst


def _region_file(dst, var, k):
  """The file of variable ``var`` holding chunk k's region (one zarr chunk / shard)."""
  import zarr
  a = zarr.open_array(str(dst / ST.NAME / var), mode="r")
  return dst / ST.NAME / var / a.metadata.encode_chunk_key((k,) + (0,) * (a.ndim - 1))


@pytest.mark.slow
@pytest.mark.parametrize("how", ["truncated", "rewritten", "deleted"])
def test_corrupt_chunk_is_named_and_recomputed_on_resume(finished, tmp_path, capsys, how):
  """A chunk's region of results.zarr damaged after its marker was written (truncated by a full
  disk or a killed copy, overwritten with other values, a file lost) no longer matches the
  checksums in its marker: --resume names it and recomputes that chunk alone."""
  import zarr
  _, _, ds_full = finished
  path, dst = _copy(finished, tmp_path, how)
  markers = sorted((dst / "chunks").glob("chunk_*.done"))
  assert len(markers) >= 2
  bad, good = markers[1], markers[0]
  f = _region_file(dst, "t_touchdown", 1)
  if how == "truncated":
    size = f.stat().st_size
    with open(f, "r+b") as fh:
      fh.truncate(size // 2)
  elif how == "rewritten":  # valid zarr, other numbers: only the checksum can tell
    a = zarr.open_array(str(dst / ST.NAME / "late_split_asym_s"), mode="r+")
    lo = 1 * ST.chunk_cells(dst / ST.NAME)
    a[lo] = a[lo] + 1e-3
    bad_var = "late_split_asym_s"
  else:
    f.unlink()
  good_mtime = good.stat().st_mtime_ns
  with pytest.raises(S.ChunkError, match="differs from what was written"):
    lo = ST.chunk_cells(dst / ST.NAME)
    S.check_chunk(dst, 1, lo, 2 * lo)
  rc, _, err, _ = _cli(["sweep", path, "--resume", "--no-progress"], capsys)
  assert rc == 0, err
  what = ("its region of results.zarr differs from what was written "
          f"({bad_var if how == 'rewritten' else 't_touchdown'})")
  assert f"sweep: {dst / 'chunks'}/{bad.name}: {what}" in err, err
  assert err.count("recomputing it") == 1, err
  assert good.stat().st_mtime_ns == good_mtime  # the intact chunk was kept
  ds = S.load(dst)
  for v in ds.data_vars:
    np.testing.assert_array_equal(ds[v].values, ds_full[v].values, err_msg=v)


@pytest.mark.slow
def test_summarize_refuses_a_netcdf_export_older_than_its_chunks(finished, tmp_path, capsys):
  cfg, copy = _copy(finished, tmp_path, "copy")
  rc, _, err, _ = _cli(["sweep", cfg, "--resume", "--no-progress", "--netcdf"], capsys)
  assert rc == 0 and (copy / "dataset.nc").is_file(), err
  rc, table, err, _ = _cli(["summarize", copy / "dataset.nc"], capsys)
  assert rc == 0 and "status" in table, err
  marker = sorted((copy / "chunks").glob("chunk_*.done"))[0]
  t = (copy / "dataset.nc").stat().st_mtime + 5
  os.utime(marker, (t, t))  # a chunk rewritten after the export
  rc, _, err, _ = _cli(["summarize", copy / "dataset.nc"], capsys)
  assert rc == 2
  assert err.count("\n") == 1 and f"{marker.name}" in err and "--netcdf" in err, err
  with pytest.warns(UserWarning, match="older than 1 of its chunks"):
    S.load(copy / "dataset.nc")
  rc, table2, err, _ = _cli(["summarize", copy], capsys)  # the store itself is current
  assert rc == 0 and table2 == table, err


@pytest.mark.slow
def test_sweep_whose_every_cell_fails_exits_3(tmp_path, capsys):
  path = sweep_config(tmp_path, "diverging", **{'"cerebellum.enabled" = true':
                                                 '"cerebellum.enabled" = true\n"muscle.f_max" = 100.0'})
  rc, _, err, _ = _cli(["sweep", path, "--no-progress"], capsys)
  assert rc == cli.EXIT_FAILED
  assert err.strip().splitlines()[-1] == (
      f"mjx-mouse sweep: failed: status: all 4 cells failed (4 diverged); see "
      f"{tmp_path / 'diverging' / 'results.zarr'}")
  assert S.status_counts(S.load(tmp_path / "diverging"))["diverged"] == 4


def test_unwritable_output_is_refused_before_any_work(tmp_path, capsys):
  (tmp_path / "afile").write_text("")
  line = refused(["run", "--out", tmp_path / "afile" / "run"], capsys)
  assert line == (f"mjx-mouse run: error: --out = '{tmp_path / 'afile' / 'run'}': cannot be "
                  f"created, '{tmp_path / 'afile'}' is a file")
  assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing written


def test_run_timestep_above_2ms_is_refused(tmp_path, capsys):
  line = refused(["run", "--timestep", "0.01", "--out", tmp_path / "r"], capsys)
  assert line == "mjx-mouse run: error: --timestep = 0.01: must be > 0 and <= 0.002 s"
  assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_nonfinite_run_exits_3_with_one_line(tmp_path, capsys):
  """Muscles 100 N strong (instead of 0.3-4 N) blow the state up within 1.5 s; the run writes
  its outputs, reports `diverged` and exits 3 (was: NON-FINITE and exit 0)."""
  text = re.sub(r"(?m)^f_max = .*$", "f_max = 100.0", (MODELS_DIR / "muscles.toml").read_text())
  strong = tmp_path / "strong.toml"
  strong.write_text(text)
  rc, out, err, _ = _cli(["run", "--muscles", strong, "--duration", "1.5", "--settle", "0.5",
                          "--out", tmp_path / "r"], capsys)
  assert rc == cli.EXIT_FAILED
  assert err == (f"mjx-mouse run: failed: status = 'diverged': the state became non-finite "
                 f"(the simulation diverged); the outputs in {tmp_path / 'r'} show what "
                 "happened\n")
  assert "diverged" in out.splitlines()[0]
  assert (tmp_path / "r" / "summary.json").is_file()


def _recorder(left, right, k=16):
  """A recorder with these touchdown times (s) per leg."""
  td = np.full((2, k), np.nan)
  for leg, t in enumerate((left, right)):
    td[leg, :len(t)] = t
  return types.SimpleNamespace(overflow=np.bool_(False), td_t=td)


def test_too_short_needs_two_strides_per_leg_in_the_measured_time():
  steady = list(np.arange(0.1, 3.0, 0.3))
  assert AC.STATUS[AC.status(True, _recorder(steady, steady), 3.0)] == "ok"
  # 3 touchdowns = 2 complete strides after t_start: still measured
  assert AC.STATUS[AC.status(True, _recorder(steady, steady), 3.0, t_start=2.2)] == "ok"
  assert AC.STATUS[AC.status(True, _recorder(steady, steady), 3.0, t_start=2.3)] == "too_short"
  assert AC.STATUS[AC.status(True, _recorder(steady, [0.4, 0.9]), 1.0)] == "too_short"
  # a gap over NO_GAIT_S is no gait, whatever the stride count
  assert AC.STATUS[AC.status(True, _recorder(steady, [0.4, 0.7, 1.0]), 3.0)] == "no_gait"
  assert "too_short" in AC.FAILED and AC.STATUS.index("too_short") == len(AC.STATUS) - 1


@pytest.mark.slow
def test_run_too_short_to_measure_exits_3_saying_what_to_do(tmp_path, capsys):
  """0.3 s measured holds at most one stride per leg: the metrics would be NaN or one stride's;
  the run writes its outputs, reports `too_short` and exits 3 (was: ok and exit 0)."""
  rc, out, err, _ = _cli(["run", "--duration", "1.5", "--settle", "1.2", "--out", tmp_path / "r"],
                         capsys)
  assert rc == cli.EXIT_FAILED, err
  assert err == ("mjx-mouse run: failed: status = 'too_short': " + AC.STATUS_MEANING["too_short"]
                 + "; lengthen --duration or shorten --settle (at ~3 Hz a gait needs about 1 s "
                 "of measured time)\n")
  assert "too_short" in out.splitlines()[0]
  assert (tmp_path / "r" / "summary.json").is_file()


@pytest.mark.slow
def test_warp_import_lines_are_silenced_and_nothing_else():
  code = ("import mjx_mouse.core.model as m, sys\n"
          "print('x', flush=True)\n"
          "m._WARP_ABSENT.match(\"Failed to import warp: No module named 'warp'\") or sys.exit(1)\n"
          "m._WARP_ABSENT.match(\"Failed to import warp: CUDA driver too old\") and sys.exit(2)\n")
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
  assert r.returncode == 0, r.stderr
  assert r.stdout == "x\n" and "warp" not in r.stderr, r.stderr


def test_no_gl_backend_is_one_line_naming_libosmesa6(monkeypatch, tmp_path, capsys):
  monkeypatch.delenv("MUJOCO_GL", raising=False)
  monkeypatch.setattr(RD, "_SELECTED", None)
  monkeypatch.setattr(RD, "probe_backend", lambda b: "libOSMesa not found" if b == "osmesa"
                      else "EGL: no display")
  with pytest.raises(RuntimeError) as e:
    RD.configure_gl()
  msg = str(e.value)
  assert msg.startswith("MUJOCO_GL (unset): no offscreen OpenGL backend renders here "
                        "(osmesa: libOSMesa not found; egl: EGL: no display)")
  assert "apt-get install -y libosmesa6" in msg and "\n" not in msg
  rc, _, err, wall = _cli(["render", "--out", tmp_path / "v"], capsys)  # before simulating
  assert rc == 2 and err.count("\n") == 1 and "libosmesa6" in err and wall < 20
  assert "KeyError" not in RD._gl_hint("?", OSError("x"))  # was KeyError('?')


@pytest.mark.slow
@pytest.mark.parametrize("ci", ["", "true"])
def test_render_tests_skip_without_a_backend_except_in_ci(ci):
  """With a backend that cannot render here (glfw, no display) the pixel tests are skipped with
  the package to install; under CI=true they error instead, so CI cannot pass by skipping."""
  env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
  env.update(MUJOCO_GL="glfw", CI=ci)
  r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                      "tests/test_render.py::test_frames_not_blank_and_changing"], cwd=REPO,
                     env=env, capture_output=True, text=True, timeout=300)
  out = r.stdout + r.stderr
  if ci:
    assert r.returncode != 0 and "1 error" in out and "CI must run the render tests" in out, out
  else:
    assert r.returncode == 0 and "1 skipped" in out, out
    assert "install Debian's libosmesa6 (apt-get install -y libosmesa6)" in out, out
