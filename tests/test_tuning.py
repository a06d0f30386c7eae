"""Gradient tuning: gradients against finite differences, bounds, config validation, driver
safeguards and the tuned file."""

import functools
import json
import math
from pathlib import Path

import jax
from jax.flatten_util import ravel_pytree
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse import cli

from mjx_mouse.core import model, muscles, params as P, protocol

from mjx_mouse.analysis import objectives as O
from mjx_mouse import tune as TU
from mjx_mouse.core import rollout as R

ROOT = Path(__file__).resolve().parent.parent

# Free parameters of the gradient check: every CPG quantity the tuning configs free, plus the
# per-leg knob of the symmetry objective (44 numbers).
GRAD_FREE = ("cpg.omega", "cpg.onset", "cpg.duration", "cpg.weights", "cpg.hip_threshold",
             "knob.y")
# Central difference step (float64). The loss is rough at small scales (stiff contacts and
# muscles): at 1e-5 the truncation error of some weight derivatives reaches 24 %, at 1e-6
# 1e-4 (relative to max |g|), at 1e-7 1e-6; below, roundoff grows (1e-8: 7e-6).
FD_STEP = 1e-7
GRAD_RTOL = 1e-4       # |g - g_fd| <= GRAD_RTOL * max(|g|) + GRAD_ATOL, entry by entry
GRAD_ATOL = 1e-7


def _gradcheck_loss(hl, sim, base):
  """A scalar combining the gait and symmetry objectives over a short rollout."""
  targets = {"stride_frequency_hz": 3.0, "duty_factor": 0.54, "relative_phase_rad": math.pi,
             "stance_toe_speed_ratio": 1.0}
  weights = {k: 1.0 for k in targets}

  def loss(x):
    p = base
    for n, v in x.items():
      p = P.replace(p, TU.KNOBS.get(n, n), v)
    _, out = R.rollout(hl, sim, p)
    a, _ = O.gait_loss(out, 0.05, targets, weights)
    b, _ = O.symmetry_loss(out, 0.05, 1)
    return a + 1e-2 * b

  return loss


def test_reverse_gradient_matches_central_differences_float64():
  """jax.grad through 0.15 s of the closed loop (600 physics steps, solver iterations 1, as the
  reverse-mode tuning uses) against central differences, for all 44 free numbers."""
  with jax.enable_x64(True):
    hl = model.load(iterations=1, x64=True)
    base, _ = P.default_params()
    base = P.cast(base._replace(protocol=protocol.split_belt(0.1, 1.5, 0.0, 1e9)), jnp.float64)
    sim = R.SimConfig(duration=0.15).differentiable()
    loss = _gradcheck_loss(hl, sim, base)
    x0 = {n: (P.get(base, n) if not n.startswith("knob.") else jnp.array([0.05, -0.05]))
          for n in GRAD_FREE}
    g = jax.jit(jax.grad(loss))(x0)
    flat0, unravel = ravel_pytree(x0)
    n = flat0.size
    eye = np.eye(n) * FD_STEP
    batch = jnp.concatenate([flat0[None] + eye, flat0[None] - eye])
    vals = np.asarray(jax.jit(jax.vmap(lambda f: loss(unravel(f))))(batch))
    fd = (vals[:n] - vals[n:]) / (2 * FD_STEP)
    ad = np.asarray(ravel_pytree(g)[0])
    assert ad.dtype == np.float64 and np.all(np.isfinite(ad))
    assert np.max(np.abs(ad)) > 1e-3, "the objective must depend on the free parameters"
    tol = GRAD_RTOL * np.max(np.abs(ad)) + GRAD_ATOL
    names = [f"{k}[{i}]" for k in sorted(x0) for i in range(np.size(x0[k]))]  # ravel order
    bad = [(names[i], ad[i], fd[i]) for i in np.flatnonzero(np.abs(ad - fd) > tol)]
    assert not bad, f"gradient != central differences (tol {tol:.2e}): {bad[:5]}"
    # every free leaf moves the objective (none is silently disconnected)
    for k in ("cpg.omega", "cpg.onset", "cpg.duration", "cpg.weights", "knob.y"):
      assert np.max(np.abs(np.asarray(g[k]))) > 1e-6, k
  assert jnp.zeros(1).dtype == jnp.float32  # x64 did not leak out of the context


def test_bounds_transform_round_trip():
  lo = np.array([-1.0, 0.0, 2.0])
  hi = np.array([1.0, 1e-3, 7.0])
  for u in (1e-6, 0.01, 0.5, 0.99, 1 - 1e-6):
    x = lo + (hi - lo) * u
    z = TU.to_unbounded(x, lo, hi)
    np.testing.assert_allclose(np.asarray(TU.to_bounded(z, lo, hi)), x, rtol=1e-5, atol=1e-9)
  xb = np.asarray(TU.to_bounded(jnp.array([-50.0, 0.0, 50.0]), lo, hi))
  assert np.all(xb >= lo) and np.all(xb <= hi)
  np.testing.assert_allclose(xb[1], 0.5 * (lo[1] + hi[1]))


def _write(tmp_path, text):
  p = tmp_path / "t.toml"
  p.write_text(text)
  return p


GOOD = """
[tune]
objective = "gait"
output = "OUT"
steps = 3
learning_rate = 0.1
clip_norm = 1.0
starts = 2
start_spread = 0.2
[sim]
duration_s = 1.0
settle_s = 0.3
belt_speed_m_per_min = 6.0
[free]
"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}
"cpg.onset" = {lo = [-1.0, 0.7, 1.7, 3.5], hi = [1.0, 2.7, 3.7, 5.5]}
[targets]
stride_frequency_hz = 3.0
[weights]
stride_frequency_hz = 1.0
"""


@pytest.mark.parametrize("old,new,expect", [
    ("steps = 3", "steps = 3\nsteps_max = 4", "tune.steps_max = 4: unknown key"),
    ("learning_rate = 0.1", "learning_rate = \"fast\"", "tune.learning_rate = 'fast': must be a float"),
    ("steps = 3", "steps = 0", "tune.steps = 0: must be an integer >= 1"),
    ("steps = 3", 'steps = 3\noptimizer = "lbfgs"', "tune.optimizer = 'lbfgs': one of"),
    ('"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}', '"cpg.hip_threshold" = {lo = 0.5, hi = -0.2}',
     "need lo < hi"),
    ('"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}', '"cpg.omegaa" = {lo = 1.0, hi = 30.0}',
     "free.cpg.omegaa"),
    ('"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}', '"cpg.hip_threshold" = {lo = 0.3, hi = 0.5}',
     "strictly inside"),
    ("hi = [1.0, 2.7, 3.7, 5.5]", "hi = [1.0, 2.7, 3.7]", "does not fit the parameter's shape (4,)"),
    ('objective = "gait"', 'objective = "speed"', "tune.objective = 'speed': one of"),
    ("stride_frequency_hz = 1.0", "cadence = 1.0", "weights.cadence = 1.0: unknown gait term"),
    ("[targets]\nstride_frequency_hz = 3.0\n", "", "targets.stride_frequency_hz = None: required"),
    ("steps = 3", 'steps = 3\nmode = "reverse"\n[x]', "unknown table"),
    ("belt_speed_m_per_min = 6.0", "belt_speed_m_per_min = 6.0\nsolver_iterations = 4",
     "sim.solver_iterations = 4: reverse mode needs 1"),
])
def test_config_errors_name_key_value_and_allowed(tmp_path, old, new, expect):
  assert old in GOOD
  with pytest.raises(cli.UsageError) as e:
    TU.load_config(_write(tmp_path, GOOD.replace(old, new, 1)))
  assert expect in str(e.value)


def test_cli_tune_refuses_bad_config_before_compiling(tmp_path, capsys):
  p = _write(tmp_path, GOOD.replace("clip_norm = 1.0", "clip_norm = -1.0"))
  assert cli.main(["tune", str(p)]) == 2
  assert "tune.clip_norm = -1.0: must be a finite number > 0" in capsys.readouterr().err


def test_shipped_configs_validate():
  g = TU.load_config(ROOT / "sweeps" / "tune_gait.toml")
  s = TU.load_config(ROOT / "sweeps" / "tune_symmetry.toml")
  assert g["raw"]["tune"]["objective"] == "gait" and s["raw"]["tune"]["objective"] == "symmetry"
  # the gait start is perturbed away from the file's values
  base, _ = P.default_params()
  assert not np.allclose(g["free"]["cpg.weights"]["x0"], np.asarray(base.cpg.weights))
  assert list(s["free"]) == ["knob.y"]


def test_first_nonfinite_flags_each_start():
  loss = np.array([1.0, 2.0, np.nan])
  g = {"a": np.array([[0.0, 1.0], [np.inf, 0.0], [0.0, 0.0]]), "b": np.zeros((3, 2, 2))}
  assert TU.first_nonfinite(loss, g).tolist() == [False, True, True]


def test_driver_reports_nonfinite_gradient_and_keeps_best_on_disk(tmp_path, monkeypatch):
  """A cheap quadratic loss stands in for the rollout; the driver, optax, the safeguards and
  the files are the real ones. Start 1's gradient is made NaN at step 2."""
  cfg = TU.load_config(_write(tmp_path, GOOD.replace("OUT", str(tmp_path / "out"))))
  real_build = TU.build

  def build(cfg):
    setup = real_build(cfg)

    def loss(z):
      x = setup["bounded"](z)
      v = (x["cpg.hip_threshold"] - 0.3) ** 2 + jnp.sum((x["cpg.onset"] - 1.0) ** 2)
      return v, {"threshold": x["cpg.hip_threshold"]}

    setup["loss"] = loss
    return setup

  calls = []
  real_vg = TU.value_and_grad

  def vg(setup, mode):
    f = real_vg(setup, mode)

    def g(z):
      (v, terms), grad = f(z)
      if len(calls) == 2:
        grad = {**grad, "cpg.onset": grad["cpg.onset"].at[1, 0].set(jnp.nan)}
      calls.append(1)
      return (v, terms), grad

    return g

  monkeypatch.setattr(TU, "build", build)
  monkeypatch.setattr(TU, "value_and_grad", vg)
  lines = []
  summary = TU.run(cfg, steps=3, progress=lines.append, validate=False)
  assert summary["nonfinite_events"] == [
      {"start": 1, "step": 2, "loss": summary["nonfinite_events"][0]["loss"]}]
  assert any("start 1: non-finite gradient at step 2" in ln for ln in lines)
  hist = summary["history"]
  assert hist.shape == (4, 2)
  assert np.all(np.diff(hist[:, 0]) < 0)           # start 0 keeps descending
  assert hist[3, 1] == hist[2, 1]                  # start 1 frozen after step 2
  out = tmp_path / "out"
  assert sorted(p.name for p in out.iterdir()) == sorted(
      ["best.json", "fixed.toml", "history.json", "loss.pdf", "loss.png", "summary.json",
       "tuned.toml"])
  best = json.loads((out / "best.json").read_text())
  assert best["loss"] == pytest.approx(float(np.nanmin(hist)))
  # the tuned file is a controller that the loaders accept
  _, names = muscles.load_params(model.MODELS_DIR / "muscles.toml")
  cp, cb, sim = P.load_controller(out / "tuned.toml", names)
  assert float(cp.hip_threshold) == pytest.approx(best["x"]["cpg.hip_threshold"], abs=1e-5)
  np.testing.assert_allclose(np.asarray(cp.onset), best["x"]["cpg.onset"], atol=1e-5)
  base, _ = P.default_params()
  np.testing.assert_allclose(np.asarray(cp.weights), np.asarray(base.cpg.weights), atol=1e-6)
  from mjx_mouse.core import rollout as R
  assert R.SimConfig.from_table(sim).smooth_pulses is True
  assert not bool(cb.enabled)
  # the knob.y of the best start is the cerebellum's initial output y0
  np.testing.assert_allclose(np.asarray(cb.y0), best["x"].get("knob.y", [0.0, 0.0]), atol=1e-5)


def test_backtracking_undoes_bad_steps_and_halves_them(tmp_path, monkeypatch):
  """Normalised gradient descent with a step far too long for a quadratic bowl: each step
  that raises the loss is undone and halved, so the loss still falls by > 95 %."""
  text = GOOD.replace("OUT", str(tmp_path / "out")).replace(
      "clip_norm = 1.0", 'clip_norm = 1.0\noptimizer = "sgd"\nbacktrack = true').replace(
      "learning_rate = 0.1", "learning_rate = 4.0").replace("starts = 2", "starts = 1")
  cfg = TU.load_config(_write(tmp_path, text))
  real_build = TU.build

  def build(cfg):
    setup = real_build(cfg)
    setup["loss"] = lambda z: (jnp.sum((z["cpg.onset"] - 0.2) ** 2) + (z["cpg.hip_threshold"]
                                                                     - 0.1) ** 2, {})
    return setup

  monkeypatch.setattr(TU, "build", build)
  summary = TU.run(cfg, steps=12, progress=lambda *a: None, validate=False)
  assert summary["backtracks"] >= 2
  assert summary["best"]["loss"] < 0.05 * summary["loss_start0_initial"]


def test_soft_gait_terms_match_the_hard_summary_of_the_same_trajectory(hindlimb, default):
  """The objective's soft terms against gait.tied_summary on the same 3 s trajectory (hard
  contact = clearance below the contact threshold), default controller at 6 m/min. The duty
  factor is compared with the fraction of time in hard contact: the soft indicator does not
  merge contact bounces as the summary's 10 ms debounce does (that one reads ~0.03 higher)."""
  params, _ = default
  sim = R.SimConfig(duration=3.0).differentiable()
  state, out = jax.jit(functools.partial(R.rollout, hindlimb, sim))(params)
  assert bool(state.finite)
  soft = {k: np.asarray(v) for k, v in O.gait_terms(out, 1.0).items()}
  from mjx_mouse.analysis import gait
  hard = gait.tied_summary(np.asarray(out.time), np.asarray(out.clearance) < sim.contact_threshold,
                           np.asarray(out.toe[..., 0]), np.asarray(out.belt_speed), t_start=1.0)
  assert hard["n_strides"] >= 5
  assert soft["stride_frequency_hz"] == pytest.approx(hard["stride_frequency_hz"], rel=0.02)
  window = np.asarray(out.time) >= 1.0
  in_contact = np.mean(np.asarray(out.clearance)[window] < sim.contact_threshold, axis=0)
  # the soft duty factor converges to it as the temperature falls (2e-5 m: light stance
  # contacts with clearance just below the threshold count partly)
  err = np.abs(soft["duty_factor"] - in_contact)
  sharp = np.asarray(O.gait_terms(out, 1.0, O.Soft(contact_temperature=2e-6))["duty_factor"])
  err_sharp = np.abs(sharp - in_contact)
  assert np.all(err < 0.03) and np.all(err_sharp < 0.3 * err) and np.all(err_sharp < 0.01)
  assert abs(soft["relative_phase_rad"] - hard["relative_phase_rad"]) < 0.05
  np.testing.assert_allclose(soft["step_length_m"], hard["step_length_m"], rtol=0.05)
  # whole stance (soft) vs its middle half (hard): the toe moves with the belt in both
  np.testing.assert_allclose(soft["stance_toe_speed_ratio"],
                             [hard["stance_toe_speed_ratio_left"],
                              hard["stance_toe_speed_ratio_right"]], atol=0.06)
  ds = {k: float(v) for k, v in O.double_support(out, 1.0, 1).items()}
  assert abs(ds["e_t_s"]) < 0.005  # tied belts: symmetric double support


def test_experiment_config_takes_a_controller_file(tmp_path):
  from mjx_mouse import experiment as X
  text = (ROOT / "sweeps" / "paper.toml").read_text()
  good = _write(tmp_path, text + '\n[controller]\nfile = "%s"\n' % (model.MODELS_DIR / "controller.toml"))
  assert X.load_config(good)["controller"]["file"] == str(model.MODELS_DIR / "controller.toml")
  bad = tmp_path / "bad.toml"
  bad.write_text(text + '\n[controller]\nfile = "missing_tuned.toml"\n')
  with pytest.raises(cli.UsageError, match="controller.file = 'missing_tuned.toml': no such file"):
    X.load_config(bad)


def test_tuned_knobs_are_written_and_read_back(tmp_path):
  """params.controller_text writes knob.y as [cerebellum] y0 and the per-leg offsets as [knobs]; the
  loaders read back the same params."""
  import jax.numpy as jnp
  base, _ = P.default_params()
  _, names = muscles.load_params(model.MODELS_DIR / "muscles.toml")
  tuned = P.replace(P.replace(base, "cerebellum.y0", jnp.array([-0.26, 0.36])),
                    "knobs.e1_onset", jnp.array([0.05, -0.07]))
  f = tmp_path / "tuned.toml"
  f.write_text(P.controller_text(tuned, names, ["test"], {"loss": 1.0}, R.SimConfig()))
  back, _ = P.default_params(controller_file=f)
  np.testing.assert_allclose(np.asarray(back.cerebellum.y0), [-0.26, 0.36], atol=1e-6)
  np.testing.assert_allclose(np.asarray(back.knobs.e1_onset), [0.05, -0.07], atol=1e-6)
  np.testing.assert_array_equal(np.asarray(back.knobs.flexion_duration), [0.0, 0.0])


def test_differentiable_loop_with_hard_switches_is_the_sweep_rollout(hindlimb, default):
  """The one closed loop: with hard settings (hard reset, rectangular pulses) the tuning
  configuration (no event logic, checkpointed steps) gives the sweep rollout's joint
  trajectory exactly, for 1 s with a split belt and nonzero knobs."""
  import jax.numpy as jnp
  params, table = default
  params = P.replace(params._replace(protocol=protocol.split_belt(0.1, 1.5, 0.3, 1e9)),
                     "cerebellum.y0", jnp.array([0.1, -0.05]))
  params = P.replace(params, "knobs.flexion_duration", jnp.array([0.02, -0.03]))
  sweep = R.SimConfig.from_table(table, duration=1.0, record_every=4)
  tuning = sweep.differentiable(reset="hard", smooth_pulses=sweep.smooth_pulses)
  assert not tuning.events and tuning.checkpoint
  a = jax.jit(functools.partial(R.rollout, hindlimb, sweep))(params)[1]
  b = jax.jit(functools.partial(R.rollout, hindlimb, tuning))(params)[1]
  np.testing.assert_array_equal(np.asarray(a.angles), np.asarray(b.angles))
  np.testing.assert_array_equal(np.asarray(a.cycles), np.asarray(b.cycles))
  assert np.asarray(a.n_resets)[-1].sum() >= 2  # the reset fired: the switch was exercised
  # the interpolated reset dates the same resets inside the step: the phase differs, by at
  # most omega dt (+ coupling) per reset until the trajectories part
  c = jax.jit(functools.partial(R.rollout, hindlimb, sweep.differentiable(
      smooth_pulses=sweep.smooth_pulses)))(params)[1]
  first = int(np.argmax(np.asarray(a.n_resets).sum(1) > 0))
  np.testing.assert_array_equal(np.asarray(c.cycles)[:first], np.asarray(a.cycles)[:first])
  jump = np.abs(np.asarray(c.cycles)[first] - np.asarray(a.cycles)[first])
  assert 0 < jump.max() <= 2 * 19.0 * hindlimb.timestep * 4  # within one record interval
