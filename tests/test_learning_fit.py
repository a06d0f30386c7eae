"""The surrogate loop of the learning-rule fits (mjx_mouse.analysis.learning_fit): the reference
curves, a plant from sensitivity curves, and a fit that recovers the rule it was made with."""

import numpy as np

from mjx_mouse.analysis import learning_fit as F

# e(d) of a linear plant: split e = 0.02 - 0.01 d (s), tied e = -0.01 d, d in rad
D = np.linspace(0.0, 4.0, 9)
CURVES = [{"ratio": 1.5, "d": (D - 2.0).tolist(), "e_mean": (0.02 - 0.01 * (D - 2.0)).tolist()},
          {"ratio": 1.0, "d": D.tolist(), "e_mean": (-0.01 * D).tolist()}]


def test_reference_curves_follow_their_targets():
  h = F.human_reference()
  assert h["fit"].shape == (h["n_split"] + h["n_washout"],)
  assert abs(h["e"][h["split"]][0] - 1.0) < 1e-12  # the first split error is the full step
  assert h["e"][h["split"]][-1] < h["e"][h["split"]][0]  # learning lowers it
  m = F.mouse_reference()
  assert m["fit"][0] == 1.0 and m["fit"][m["n_split"]] < 0  # washout after-effect


def test_plant_from_curves_odd_extends_the_tied_curve():
  plant = F.plant_from_curves(CURVES, 1.5)
  assert plant.ratio == 1.5 and abs(plant.e0() - 0.02) < 1e-12
  np.testing.assert_allclose(plant.e_tied, -0.01 * plant.d, atol=1e-12)  # also at d < 0


def test_fit_recovers_the_retention_rule_it_was_simulated_with():
  plant = F.plant_from_curves(CURVES, 1.5)
  target = F.simulate(plant, 0.98, 2.0, n_split=60, n_washout=40)
  assert target.shape == (100,) and target[0] == 1.0 and target[59] < 0.5
  r = F.fit(plant, target, 60, 40, kind="retention")
  assert r["rms"] < 1e-6 and r["rms"] <= r["grid_rms"]
  np.testing.assert_allclose([r["params"]["a"], r["params"]["b"]], [0.98, 2.0], rtol=1e-3)
  assert F.rule_keys(r) == {"once_per_stride": True, "retention": r["params"]["a"],
                            "alpha": r["params"]["b"]}
