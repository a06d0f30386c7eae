"""Hard edges: a corrupt chunk is named and recomputed on --resume, `summarize` refuses a dataset
older than its chunks, unwritable outputs and `run --timestep 0.01` are refused before any
work, failed results exit 3, the warp import lines are silenced, and the render tests skip
(naming libosmesa6) without a GL backend except under CI=true."""

import os
import re
import shutil
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from mjx_mouse import cli, render as RD, sweep as S
from mjx_mouse.paths import MODELS_DIR, REPO

# The sweep of tests/test_sweep.py (same cells, duration and chunks: its compilation is reused
# from the persistent cache): 4 cells, 5 s, chunk_memory_mb = 0.3 -> 2 chunks of 2.
CONFIG = """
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
{fixed}
[axes]
"protocol.ratio" = {{ list = [1.5, 2.0] }}
"cerebellum.alpha" = {{ log = [0.1, 1.0, 2] }}
"""


def _config(tmp_path, name, fixed=""):
  p = tmp_path / f"{name}.toml"
  p.write_text(CONFIG.format(out=tmp_path / name, fixed=fixed))
  return p


def _cli(argv, capsys):
  """(exit status, stdout, stderr, wall s) of an in-process ``mjx-mouse`` call."""
  t0 = time.time()
  rc = cli.main([str(a) for a in argv])
  out = capsys.readouterr()
  return rc, out.out, out.err, time.time() - t0


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
  """A finished sweep: (config path, output directory, its dataset)."""
  tmp = tmp_path_factory.mktemp("edges")
  path = _config(tmp, "done")
  ds = S.load(S.run(S.load_config(path), progress=False))
  return path, tmp / "done", ds


def test_corrupt_chunk_is_named_and_recomputed_on_resume(finished, capsys):
  path, out, ds_full = finished
  chunks = sorted((out / "chunks").glob("chunk_*.npz"))
  assert len(chunks) >= 2
  bad, good = chunks[1], chunks[0]
  size = bad.stat().st_size
  with open(bad, "r+b") as fh:  # truncated, as by a full disk or a killed copy
    fh.truncate(size // 2)
  good_mtime = good.stat().st_mtime_ns
  with pytest.raises(S.ChunkError, match="unreadable"):
    S.read_chunk(bad, [(0, 0)])
  rc, _, err, _ = _cli(["sweep", path, "--resume", "--no-progress"], capsys)
  assert rc == 0, err
  assert re.search(rf"{bad.name}: unreadable \(.*\); recomputing it", err), err
  assert bad.stat().st_size == size            # recomputed whole
  assert good.stat().st_mtime_ns == good_mtime  # the readable chunk was kept
  ds = S.load(out)
  for v in ds.data_vars:
    np.testing.assert_array_equal(ds[v].values, ds_full[v].values, err_msg=v)


def test_summarize_refuses_a_dataset_older_than_its_chunks(finished, tmp_path, capsys):
  _, out, _ = finished
  copy = tmp_path / "copy"
  shutil.copytree(out, copy)
  rc, table, err, _ = _cli(["summarize", copy], capsys)
  assert rc == 0 and "status" in table, err
  chunk = sorted((copy / "chunks").glob("chunk_*.npz"))[0]
  t = (copy / "dataset.nc").stat().st_mtime + 5
  os.utime(chunk, (t, t))  # a chunk rewritten after the dataset was assembled
  rc, _, err, _ = _cli(["summarize", copy], capsys)
  assert rc == 2
  assert err.count("\n") == 1 and f"{chunk.name}" in err and "--resume" in err, err
  with pytest.warns(UserWarning, match="older than 1 of its chunks"):
    S.load(copy)


def test_sweep_whose_every_cell_fails_exits_3(tmp_path, capsys):
  path = _config(tmp_path, "diverging", fixed='"muscle.f_max" = 100.0')
  rc, _, err, _ = _cli(["sweep", path, "--no-progress"], capsys)
  assert rc == cli.EXIT_FAILED
  assert err.strip().splitlines()[-1] == (
      f"mjx-mouse sweep: failed: status: all 4 cells failed (4 diverged); see "
      f"{tmp_path / 'diverging' / 'dataset.nc'}")
  assert S.status_counts(S.load(tmp_path / "diverging"))["diverged"] == 4


def _mjx_mouse(*argv, timeout=300):
  """The installed command line in a fresh interpreter: (rc, stdout, stderr, wall s)."""
  t0 = time.time()
  r = subprocess.run([sys.executable, "-m", "mjx_mouse.cli", *map(str, argv)],
                     capture_output=True, text=True, timeout=timeout)
  return r.returncode, r.stdout, r.stderr, time.time() - t0


def test_unwritable_output_is_refused_before_any_work(tmp_path):
  (tmp_path / "afile").write_text("")
  rc, out, err, wall = _mjx_mouse("run", "--out", tmp_path / "afile" / "run")
  assert rc == 2 and out == ""
  assert err == (f"mjx-mouse run: error: --out = '{tmp_path / 'afile' / 'run'}': cannot be "
                 f"created, '{tmp_path / 'afile'}' is a file\n")
  assert wall < 30  # interpreter start and imports; a run compiles for about a minute here
  assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing written


def test_run_timestep_above_2ms_is_refused(tmp_path):
  rc, out, err, wall = _mjx_mouse("run", "--timestep", "0.01", "--out", tmp_path / "r")
  assert rc == 2 and out == ""
  assert err == "mjx-mouse run: error: --timestep = 0.01: must be > 0 and <= 0.002 s\n"
  assert wall < 30 and not (tmp_path / "r").exists()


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
