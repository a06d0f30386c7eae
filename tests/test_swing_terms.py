"""The clean-swing and entrainment terms of the gait objective: brief contacts per
stride and hip-reflex resets per stride, on hand-made traces, and problem 4's config (a start
from a controller file)."""

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from mjx_mouse import cli, tuning
from mjx_mouse.analysis import objectives as O

ROOT = Path(__file__).resolve().parent.parent
SHARP = O.Soft(contact_temperature=1e-8)  # the soft contact indistinguishable from the hard one


def _trace(graze: bool = True):
  """2 s at 1 ms, 8 strides of 250 ms per leg (stance the first 150 ms of each); the right toe
  touches the belt again for 3 ms, 10 ms after each liftoff (graze); the left leg resets once per
  stride (at each touchdown), the right never."""
  i = np.arange(2001)
  stance = i % 250 < 150
  grazes = (i % 250 >= 160) & (i % 250 < 163) if graze else np.zeros_like(stance)
  contact = np.stack([stance, stance | grazes], 1)
  clearance = np.where(contact, -1e-4, 1e-3)  # m
  t = i * 1e-3
  cycles = np.stack([2 * math.pi * t / 0.25] * 2, 1)
  n_resets = np.stack([i // 250, np.zeros_like(i)], 1)
  T = len(i)
  return SimpleNamespace(time=t, clearance=clearance, cycles=cycles, n_resets=n_resets,
                         toe=np.zeros((T, 2, 3)), toe_vx=np.zeros((T, 2)),
                         belt_speed=np.full((T, 2), 0.1))


def test_flickers_per_stride_counts_the_grazes():
  f = np.asarray(O.flickers_per_stride(_trace(), 0.0, SHARP))
  # left: 16 changes over 8 strides (touchdown, liftoff) = 2 -> 0; right: 32 -> (4 - 2) / 2 = 1
  np.testing.assert_allclose(f, [0.0, 1.0], atol=1e-9)
  np.testing.assert_allclose(O.flickers_per_stride(_trace(graze=False), 0.0, SHARP), [0, 0],
                             atol=1e-9)


def test_resets_per_stride_over_the_window():
  np.testing.assert_allclose(O.resets_per_stride(_trace(), 0.0), [1.0, 0.0], atol=1e-12)
  # from 0.5 s: resets 2 -> 8 over cycles 2 -> 8
  np.testing.assert_allclose(O.resets_per_stride(_trace(), 0.5), [1.0, 0.0], atol=1e-12)


def test_gait_loss_weights_the_new_terms_with_their_scales():
  targets = {"flickers_per_stride": 0.0, "resets_per_stride": 1.0}
  loss, terms = O.gait_loss(_trace(), 0.0, targets, {"flickers_per_stride": 1.0}, soft=SHARP)
  assert float(loss) == pytest.approx(0.5 * (0 + (1.0 / 0.1) ** 2), rel=1e-9)  # mean over legs
  loss, _ = O.gait_loss(_trace(), 0.0, targets, {"resets_per_stride": 2.0},
                        {"resets_per_stride": 0.2}, soft=SHARP)
  assert float(loss) == pytest.approx(2.0 * 0.5 * (0 + (1.0 / 0.2) ** 2), rel=1e-9)
  assert set(terms) == set(O.GAIT_TERMS)


def test_problem_4_starts_from_its_controller_file(tmp_path):
  path = ROOT / "configs" / "tuning" / "p4_clean_entrained.toml"
  spec = tuning.TuneSpec.from_toml(path)
  assert Path(spec.controller) == ROOT / "models" / "controllers" / "mouse_duty.toml"
  assert spec.free["cpg.hip_threshold"].x0 == pytest.approx(0.185626)  # p3's, not default's
  check = {"finite": True, "relative_phase_rad": 3.13, "stance_toe_speed_ratio_left": 1.05,
           "stance_toe_speed_ratio_right": 1.04, "flickers_per_stride": 0.0,
           "resets_per_stride": 1.08}
  per = {"finite": True, "per_speed": [check, dict(check)]}
  assert tuning.success(spec, per)["reached"] is True
  per["per_speed"][1]["flickers_per_stride"] = 0.1
  assert tuning.success(spec, per)["reached"] is False
  bad = tmp_path / "p.toml"
  bad.write_text(path.read_text().replace("../../models/controllers/mouse_duty.toml", "nope.toml"))
  with pytest.raises(cli.UsageError) as e:
    tuning.TuneSpec.from_toml(bad)
  assert f"{bad}: controller.file = 'nope.toml': no such file" in str(e.value)
