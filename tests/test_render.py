"""Offscreen rendering (OSMesa or Mesa's EGL on the CPU): belt motion, frames not blank and
changing, the belt cue moving, cell selection, and the CLI writing MP4 + GIF.

The tests that draw pixels need a working backend (fixture ``gl``): where none renders they are
skipped with the package to install, except under CI=true (``.ci/run`` installs libosmesa6),
where a missing backend fails them."""

import os

import jax
import numpy as np
import pytest

from mjx_mouse import cli, render as RD
from mjx_mouse.core import protocol


@pytest.fixture(scope="module")
def gl():
  """The offscreen backend this process renders with (``render.configure_gl``)."""
  try:
    return RD.configure_gl(check=True)
  except RuntimeError as e:
    if os.environ.get("CI", "").lower() == "true":
      pytest.fail(f"CI must run the render tests: {e}")
    fix = "" if "libosmesa6" in str(e) else "; install Debian's libosmesa6 (apt-get install -y libosmesa6)"
    pytest.skip(f"{e}{fix}")

# One short split-belt replay shared by the tests (the CLI test uses the same shapes, so its
# rollout comes from the compilation cache): split at 0.1 s, 2x, frames every 20 ms
# (0.06, 0.08, ..., 0.24 s).
T_START, T_END, FRAME_DT = 0.06, 0.25, 0.02
W, H = 160, 120


def _params():
  return RD.protocol_spec("split", 6.0, 2.0, 0.1, T_END + 1.0, True, 0.3, fast_side=1)


@pytest.fixture(scope="module")
def replay():
  return RD.simulate(_params(), T_START, T_END, FRAME_DT)


@pytest.mark.parametrize("mode, at_3s", [(protocol.SLOW_AT_BASE, [0.1 * 3 + 0.05, 0.3]),
                                         (protocol.MEAN_AT_BASE, [0.1 * 2 + 0.12, 0.1 * 2 + 0.08])])
def test_belt_displacement_integrates_the_protocol(mode, at_3s):
  """Split 1 to 2 s: 0.15 / 0.1 m/s (slow at base) or 0.12 / 0.08 m/s (mean at base)."""
  p = protocol.split_belt(0.1, 1.5, 1.0, 2.0, fast_side=protocol.LEFT, split_speeds=mode)
  dt = 1e-4
  t = np.arange(0, 3.0, dt)
  v = np.array([np.asarray(protocol.belt_speed(p, np.float32(x))) for x in t[::100]])
  numeric = np.cumsum(np.repeat(v, 100, axis=0), axis=0) * dt  # speeds piecewise constant
  exact = RD.belt_displacement(p, t + dt)
  np.testing.assert_allclose(exact, numeric, atol=0.15 * 100 * dt)
  np.testing.assert_allclose(RD.belt_displacement(p, 3.0), at_3s, rtol=1e-6)


def test_parse_and_select_cell():
  coords = {"protocol.ratio": np.array([1.25, 1.5, 2.0]),
            "cerebellum.alpha": np.geomspace(0.02, 3.0, 4), "seed": np.array([0.0, 1.0])}
  idx = RD.select_cell(coords, RD.parse_cell("ratio=1.5, alpha=0.5646,seed=1"))
  assert idx == {"protocol.ratio": 1, "cerebellum.alpha": 2, "seed": 1}
  assert RD.select_cell(coords, {"protocol.ratio": 2.0, "cerebellum.alpha": 3.0, "seed": 0})[
      "protocol.ratio"] == 2
  with pytest.raises(ValueError, match="protocol.ratio = 1.7 is not in the sweep; allowed: 1.25, 1.5, 2"):
    RD.select_cell(coords, {"ratio": 1.7, "alpha": 0.02, "seed": 0})
  with pytest.raises(ValueError, match="axis seed missing"):
    RD.select_cell(coords, {"ratio": 1.5, "alpha": 0.02})
  with pytest.raises(ValueError, match="'omega' is not an axis"):
    RD.select_cell(coords, {"omega": 19.0})
  with pytest.raises(ValueError, match="is not NAME=NUMBER"):
    RD.parse_cell("ratio=fast")


@pytest.mark.slow
def test_replay_follows_the_protocol(replay):
  assert replay.finite and replay.fast_side == 1
  assert len(replay.time) == 10 and abs(replay.time[0] - T_START) < 1e-3
  np.testing.assert_allclose(np.diff(replay.time), FRAME_DT, atol=1e-6)
  split = replay.time > 0.1 + 1e-3
  np.testing.assert_allclose(replay.belt_speed[split], [[0.1, 0.2]] * split.sum(), rtol=1e-5)
  # the belt cue advances by speed x frame interval, the fast belt twice as far
  step = np.diff(replay.belt_shift, axis=0)[split[1:]]
  np.testing.assert_allclose(step, [[0.1 * FRAME_DT, 0.2 * FRAME_DT]] * len(step), rtol=1e-4)
  assert np.ptp(replay.angles[:, :, 0]) > 0.01  # the hips move


@pytest.mark.slow
def test_frames_not_blank_and_changing(gl, replay):
  imgs = np.stack(list(RD.frames(replay, W, H, FRAME_DT, overlay=True, t_split=0.1,
                                 t_post=T_END + 1.0)))
  assert imgs.shape == (len(replay.time), H, W, 3) and imgs.dtype == np.uint8
  for img in imgs:
    assert img.std() > 20 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50
  diffs = [np.abs(a.astype(int) - b).mean() for a, b in zip(imgs[:-1], imgs[1:])]
  assert min(diffs) > 0.5, diffs


@pytest.mark.slow
def test_belt_cue_moves_on_the_belt_pixels(gl, replay):
  period = RD.checker_period(0.2, FRAME_DT)
  with RD.GaitRenderer(W, H, fast_side=1, period=period) as r:
    a = r.frame(replay.angles[5], replay.belt_shift[5])
    belt = r.geom_mask(["belt_l", "belt_r"])
    b = r.frame(replay.angles[5], replay.belt_shift[6])           # same pose, belts moved on
    c = r.frame(replay.angles[5], replay.belt_shift[5] + period)  # one full period further
  assert belt.mean() > 0.05
  moved = np.abs(a.astype(int) - b).sum(-1) > 30
  assert moved[belt].mean() > 0.05      # the belt pattern changed ...
  assert not moved[~belt].any() or moved[~belt].mean() < 0.002  # ... and nothing else did
  np.testing.assert_array_equal(a, c)   # the cue repeats with its period exactly


@pytest.mark.parametrize("argv, needle", [
    (["--fps", "0"], "--fps = 0.0: must be > 0 and <= 120 frames/s"),
    (["--width", "101"], "--width = 101: must be an even integer >= 32 and <= 3840 px"),
    (["--format", "avi"], "--format = 'avi': a comma-separated choice of mp4, gif"),
    (["--ratio", "0.5"], "--ratio = 0.5: must be >= 1 and <= 10"),
    (["--start", "3", "--end", "2"], "--end = 2.0: must be above --start = 3.0"),
    (["--protocol", "tied", "--t-split", "1"], "--t-split = 1.0: only with --protocol split"),
    (["--sweep", "nowhere", "--cell", "ratio=1"], "--sweep = 'nowhere': no sweep result (results.zarr or dataset.nc) there"),
    (["--cell", "ratio=1.5"], "--cell = 'ratio=1.5': only with --sweep RESULTS"),
    (["--playback", "0.001", "--end", "100"], "at most 20000"),
])
def test_bad_render_input_is_refused(argv, needle, capsys):
  assert cli.main(["render"] + argv) == 2
  assert needle in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # reading the MP4 runs ffmpeg
def test_cli_writes_mp4_and_gif(gl, tmp_path, replay):
  import imageio.v3 as iio
  stem = tmp_path / "gait"
  rc = cli.main(["render", "--ratio", "2", "--t-split", "0.1", "--start", str(T_START),
                 "--end", str(T_END), "--fps", "25", "--playback", str(25 * FRAME_DT),
                 "--width", str(W), "--height", str(H), "--out", str(stem)])
  assert rc == 0
  video = iio.imread(stem.with_suffix(".mp4"))
  assert video.shape == (len(replay.time), H, W, 3)
  assert video.std() > 20 and np.abs(np.diff(video.astype(int), axis=0)).mean() > 0.5
  gif = iio.imread(stem.with_suffix(".gif"), index=None)
  assert gif.shape[0] == len(replay.time) and gif.shape[1:3] == (H, W)


SWEEP_TOML = """
[sweep]
name = "t"
output = "unused"

[protocol]
base_speed_m_per_min = 6.0
t_split_s = 2.0
t_post_s = 5.0
duration_s = 7.0
fast_side = "left"

[fixed]
"cerebellum.enabled" = true

[axes]
"protocol.ratio" = { list = [1.5, 2.0] }
"cerebellum.alpha" = { log = [0.1, 1.0, 3] }
seed = { list = [0, 1] }
"""


@pytest.mark.slow
def test_sweep_cell_rebuilds_the_cell_spec(tmp_path):
  import xarray as xr

  from mjx_mouse import sweep as S

  from mjx_mouse.core import params as P
  coords = {"protocol.ratio": [1.5, 2.0], "cerebellum.alpha": np.geomspace(0.1, 1.0, 3),
            "seed": [0.0, 1.0]}
  status = np.zeros((2, 3, 2), np.int8)
  status[1, 2, 1] = 1
  import json

  from mjx_mouse.config import batch as BA, spec as SP
  cfg = S.load_config(_write(tmp_path, SWEEP_TOML))
  xr.Dataset({"status": (list(coords), status)}, coords=coords,
             attrs={"config": SWEEP_TOML, "run_spec": json.dumps(cfg.spec.to_dict())}
             ).to_netcdf(tmp_path / "dataset.nc", engine="scipy")
  cell = RD.sweep_cell(tmp_path, "ratio=2,alpha=1,seed=1")
  assert cell["index"] == {"protocol.ratio": 1, "cerebellum.alpha": 2, "seed": 1}
  assert cell["status"] == "diverged" and cell["duration"] == 7.0
  p = SP.resolve(cell["spec"]).params
  assert float(P.get(p, "protocol.ratio")) == 2.0 and int(P.get(p, "protocol.fast_side")) == 0
  assert float(P.get(p, "cerebellum.alpha")) == pytest.approx(1.0)
  assert bool(P.get(p, "cerebellum.enabled"))
  assert float(P.get(p, "protocol.t_split")) == 2.0
  i = int(np.ravel_multi_index((1, 2, 1), cfg.batch.shape))
  want = jax.tree.map(lambda x: x[i], BA.resolve_batch(cfg.batch).params)
  for name in P.leaf_names(want):  # the spec resolves to the sweep's own cell params
    np.testing.assert_array_equal(np.asarray(P.get(p, name)), np.asarray(P.get(want, name)))
  assert RD.sweep_cell(tmp_path, "ratio=1.5,alpha=0.316,seed=0")["status"] == "ok"
  assert cli.main(["render", "--sweep", str(tmp_path), "--cell", "ratio=1.7,alpha=1,seed=0"]) == 2
  assert cli.main(["render", "--sweep", str(tmp_path), "--cell", "ratio=2,alpha=1,seed=0",
                   "--end", "8"]) == 2  # beyond the sweep's duration


def _write(tmp_path, text):
  path = tmp_path / "c.toml"
  path.write_text(text)
  return path


@pytest.mark.slow
def test_sweep_cell_with_its_own_sim_table_re_simulates_that_cell(tmp_path):
  """A sweep with a non-default [sim] table (0.5 ms timestep, 4 muscle sub-steps, a controller
  file with smooth pulses): the cell's run specification resolves to that model and those
  settings, and its rollout (batch of one, as the sweep ran it) gives the dataset's touchdown
  times exactly."""
  import functools

  import jax

  from mjx_mouse import sweep as S
  from mjx_mouse.config import spec as SP
  from mjx_mouse.core import rollout as R
  from mjx_mouse.paths import MODELS_DIR
  ctl = tmp_path / "smooth.toml"
  import re
  src = re.sub(r"^smooth_pulses = .*\n", "", (MODELS_DIR / "controller.toml").read_text(), flags=re.M)
  ctl.write_text(src.replace("[sim]\n", "[sim]\nsmooth_pulses = true\n"))
  text = f"""[sweep]
name = "t"
output = "{tmp_path / 'out'}"
[protocol]
base_speed_m_per_min = 6.0
t_split_s = 0.5
t_post_s = 1.5
duration_s = 2.0
fast_side = "right"
[model]
timestep_s = 0.0005
[sim]
muscle_substeps = 4
[controller]
file = "{ctl}"
[fixed]
"cerebellum.enabled" = true
[axes]
"protocol.ratio" = {{ list = [1.5] }}
"""
  cfg = S.load_config(_write(tmp_path, text))
  ds = S.load(S.run(cfg, progress=False))
  cell = RD.sweep_cell(tmp_path / "out", "ratio=1.5")
  hl, sim, params, _ = SP.resolve(cell["spec"])
  assert hl.timestep == 5e-4 and sim.muscle_substeps == 4 and sim.smooth_pulses
  state, _ = jax.jit(jax.vmap(functools.partial(R.rollout, hl, sim)))(
      jax.tree.map(lambda x: x[None], params))
  td = np.asarray(state.recorder.td_t[0])  # (left, right) = (slow, fast): right is fast
  want = np.asarray(ds["t_touchdown"].isel({"protocol.ratio": 0}).values)  # (slow, fast)
  assert np.isfinite(want).sum() >= 8
  np.testing.assert_array_equal(td[:, :want.shape[1]], want[:, :td.shape[1]])
