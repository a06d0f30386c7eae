"""``mjx-mouse tune`` from the default controller with each method, one start each: the loss
falls, and the controller file it writes re-simulates (``mjx-mouse run``) to the gait that its
summary reports for that file."""

import json

import numpy as np
import pytest

from mjx_mouse import cli

# The default controller (no [controller] file) with its CPG frequency 12 % high: 0.6 s
# rollouts at 6 m/min (0.2 s settle), the stride frequency and duty factor towards the
# default's own gait (docs/gait_range.md), the frequency and the hip threshold free.
CONFIG = """
[tune]
method = "METHOD"
objective = "gait"
output = "OUT"
steps = STEPS
optimizer = "sgd"
learning_rate = 0.3
clip_norm = 1.0
backtrack = true
starts = 1
seed = 0
settle_s = 0.2
population = 6
sigma = 0.5
smooth_samples = 8
smooth_sigma = 0.3
es_generations = 1
[protocol]
duration_s = 0.6
base_speed_m_per_min = 6.0
[free]
"cpg.omega" = {lo = 14.0, hi = 24.0}
"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}
[perturb]
"cpg.omega" = {scale = 1.12}
[targets]
stride_frequency_hz = 3.17
duty_factor = 0.51
[target_weights]
stride_frequency_hz = 1.0
duty_factor = 1.0
"""
STEPS = {"gradient": 4, "smoothed": 2, "cma_es": 3, "hybrid": 2}
# The gradient methods do not lower the loss from here (measured): every plain gradient step,
# halved by the backtracking down to 0.04 in z, raises it (1.364 -> 2.24, 1.77, 1.56, 1.48), and
# so does each smoothed step (8 samples at sigma 0.3: 0.295 -> 0.452, 0.412; at sigma 0.05 with
# 4 samples likewise), because the loss is rough on scales far below such steps (docs/tuning.md,
# "Are the gradients right?"). Strict: a gradient method that starts to work here fails them.
GRADIENT_STALLS = pytest.mark.xfail(strict=True, reason="the gradient of the rough loss is no "
                                    "descent direction at useful step lengths")


@pytest.mark.slow
@pytest.mark.parametrize("method", [pytest.param(m, marks=GRADIENT_STALLS)
                                    if m in ("gradient", "smoothed") else m for m in STEPS])
def test_tune_from_the_default_lowers_the_loss_and_its_file_resimulates(tmp_path, method):
  out = tmp_path / "tune"
  cfg = tmp_path / "tune.toml"
  cfg.write_text(CONFIG.replace("METHOD", method).replace("STEPS", str(STEPS[method]))
                 .replace("OUT", str(out)))
  assert cli.main(["tune", str(cfg)]) == 0
  s = json.loads((out / "summary.json").read_text())
  assert s["best"]["loss"] < s["loss_start0_initial"], (method, s["best"], s["loss_start0_initial"])
  # the written file in the ordinary rollout: the trial the summary's check_best reports
  # (4 s at 6 m/min, measured from 1 s, 1 ms samples)
  run = tmp_path / "run"
  assert cli.main(["run", "--controller", str(out / "tuned.toml"), "--belt-speed", "6",
                   "--duration", "4", "--settle", "1", "--out", str(run)]) == 0
  got = json.loads((run / "summary.json").read_text())
  want = s["check_best"]
  assert got["stride_frequency_hz"] == pytest.approx(want["stride_frequency_hz"], rel=1e-2)
  for k in ("duty_factor_left", "duty_factor_right"):
    assert got[k] == pytest.approx(want[k], abs=0.01), k
  assert abs(got["relative_phase_rad"] - want["relative_phase_rad"]) < 0.05
  assert np.isfinite(want["stride_frequency_hz"])
