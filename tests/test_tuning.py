"""Gradient tuning: gradients against finite differences, bounds, config validation, driver
safeguards and the tuned file."""

import functools
import json
import math
import re
from pathlib import Path

import jax
from jax.flatten_util import ravel_pytree
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse import cli
from mjx_mouse.config import spec as SP

from mjx_mouse.core import model, muscles, params as P, protocol

from mjx_mouse.analysis import objectives as O
from mjx_mouse import tuning
from mjx_mouse.tuning import gradients as G, methods as M
from mjx_mouse.core import rollout as R

ROOT = Path(__file__).resolve().parent.parent

# The tuner's own loss at the default controller (the gait objective of configs/tune_gait.toml
# over 0.15 s, settle 0.05 s, 6 m/min), in the unbounded z with bounds centred on the default
# (z0 = 0, dx/dz = half-width / 2). Measured by studies/gradient_check
# (docs/tuning/gradient_check.csv, float64, 0.15 s): central differences with h = 1e-5 ... 1e-7
# agree with AD to <= 6e-4 absolute at h = 1e-6 (6e-6 of max|g| = 112); h >= 1e-4 steps over
# kinks of the loss (FD up to 42x AD, or of the other sign); h = 1e-8 is roundoff (up to 5e-2
# absolute). Hence h = 1e-6 and the tolerance 1e-4 max|g| (about 20x the largest error measured
# at h = 1e-6). Cost on the 2-core CPU: 145 s with a warm compilation cache (load 2-4), 478 s
# cold (load 9), mostly tracing and lowering the reverse-mode graph.
DEFAULT_HALF_WIDTHS = {"cpg.onset": 1.0, "cpg.duration": 0.5, "cpg.weights": 0.5,
                       "cpg.hip_threshold": 0.35, "cpg.omega": 5.0}
DEFAULT_FD_STEP = 1e-6
DEFAULT_GRAD_RTOL = 1e-4


@pytest.mark.slow
def test_tuning_gradient_at_the_default_controller_matches_central_differences():
  """jax.grad of tuning.build's loss (reverse mode, 1 solver iteration, float64) at
  models/controller.toml against central differences in z, for every free number, one
  compile."""
  shapes = tuning.spec.param_shapes()
  free = {n: tuning.FreeParam(n, lo=shapes[n][1] - w, hi=shapes[n][1] + w, x0=shapes[n][1])
          for n, w in DEFAULT_HALF_WIDTHS.items()}
  targets = {"stride_frequency_hz": 3.0, "duty_factor": 0.54, "relative_phase_rad": math.pi,
             "stance_toe_speed_ratio": 1.0, "step_length_m": 0.0177}
  spec = tuning.TuneSpec(
      path="<test>", output="unused", starts=1, free=free,
      objective=tuning.Objective("gait", targets, dict.fromkeys(targets, 1.0)),
      method=tuning.MethodSpec(steps=1, learning_rate=0.1, clip_norm=1.0, name="gradient"),
      sim=tuning.TuneSim(duration_s=1.5, settle_s=0.5, speeds=(6.0,)))
  with tuning.precision(spec):
    prob = tuning.build(spec, duration_s=0.15, settle_s=0.05)
    assert prob.iterations == 1
    flat0, unravel = ravel_pytree(prob.z0)
    np.testing.assert_allclose(np.asarray(flat0), 0.0, atol=1e-12)  # centred bounds
    f = lambda flat: prob.loss(unravel(flat))[0]
    steps = DEFAULT_FD_STEP * jnp.eye(flat0.size, dtype=flat0.dtype)

    @jax.jit
    def ad_and_points(x):
      return jax.grad(f)(x), jax.vmap(f)(jnp.concatenate([x + steps, x - steps]))

    g, vals = ad_and_points(flat0)
  ad, vals = np.asarray(g), np.asarray(vals)
  n = flat0.size
  fd = (vals[:n] - vals[n:]) / (2 * DEFAULT_FD_STEP)
  assert ad.dtype == np.float64 and np.all(np.isfinite(ad)) and np.all(np.isfinite(fd))
  assert np.max(np.abs(ad)) > 1.0, "the loss must depend on the free parameters"
  tol = DEFAULT_GRAD_RTOL * np.max(np.abs(ad))
  names = [f"{k}[{i}]" for k in sorted(prob.z0) for i in range(np.size(prob.z0[k]))]
  bad = [(names[i], ad[i], fd[i]) for i in np.flatnonzero(np.abs(ad - fd) > tol)]
  assert not bad, f"gradient != central differences (tol {tol:.2e}): {bad[:5]}"


def test_bounds_transform_round_trip():
  lo = np.array([-1.0, 0.0, 2.0])
  hi = np.array([1.0, 1e-3, 7.0])
  for u in (1e-6, 0.01, 0.5, 0.99, 1 - 1e-6):
    x = lo + (hi - lo) * u
    z = tuning.to_unbounded(x, lo, hi)
    np.testing.assert_allclose(np.asarray(tuning.to_bounded(z, lo, hi)), x, rtol=1e-5, atol=1e-9)
  xb = np.asarray(tuning.to_bounded(jnp.array([-50.0, 0.0, 50.0]), lo, hi))
  assert np.all(xb >= lo) and np.all(xb <= hi)
  np.testing.assert_allclose(xb[1], 0.5 * (lo[1] + hi[1]))


def _write(tmp_path, text):
  p = tmp_path / "t.toml"
  p.write_text(text)
  return p


GOOD = """
[tune]
method = "gradient"
objective = "gait"
output = "OUT"
steps = 3
learning_rate = 0.1
clip_norm = 1.0
starts = 2
start_spread = 0.2
settle_s = 0.3
[protocol]
duration_s = 1.0
base_speed_m_per_min = 6.0
[free]
"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}
"cpg.onset" = {lo = [-1.0, 0.7, 1.7, 3.5], hi = [1.0, 2.7, 3.7, 5.5]}
[targets]
stride_frequency_hz = 3.0
[target_weights]
stride_frequency_hz = 1.0
"""
ONE_SPEED = "settle_s = 0.3\n[protocol]\nduration_s = 1.0\nbase_speed_m_per_min = 6.0\n"


def _speeds(text: str, speeds: str) -> str:
  """``text`` (GOOD's tables) tuned at the belt speeds ``speeds`` (a TOML list) at once."""
  assert ONE_SPEED in text
  return text.replace(ONE_SPEED, ONE_SPEED.replace("base_speed_m_per_min = 6.0\n", "").replace(
      "settle_s = 0.3\n", f"settle_s = 0.3\nbelt_speeds_m_per_min = {speeds}\n"))


@pytest.mark.parametrize("old,new,expect", [
    ("steps = 3", "steps = 3\nsteps_max = 4", "tune.steps_max = 4: unknown key"),
    ("learning_rate = 0.1", "learning_rate = \"fast\"", "tune.learning_rate = 'fast': must be a float"),
    ("steps = 3", "steps = 0", "tune.steps = 0: must be an integer >= 1"),
    ("steps = 3", 'steps = 3\noptimizer = "lbfgs"', "tune.optimizer = 'lbfgs': one of"),
    ('"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}', '"cpg.hip_threshold" = {lo = 0.5, hi = -0.2}',
     "need lo < hi"),
    ('"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}', '"cpg.omegaa" = {lo = 1.0, hi = 30.0}',
     "free.cpg.omegaa"),
    # bounds that exclude the default's hip threshold (0.049 rad; clean_6_15 0.341, random_search_6_12 0.185)
    ('"cpg.hip_threshold" = {lo = -0.2, hi = 0.5}', '"cpg.hip_threshold" = {lo = 0.4, hi = 0.5}',
     "strictly inside"),
    ("hi = [1.0, 2.7, 3.7, 5.5]", "hi = [1.0, 2.7, 3.7]", "does not fit the parameter's shape (4,)"),
    ('objective = "gait"', 'objective = "speed"', "tune.objective = 'speed': one of"),
    ("stride_frequency_hz = 1.0", "cadence = 1.0", "target_weights.cadence = 1.0: unknown gait term"),
    ("[targets]\nstride_frequency_hz = 3.0\n", "", "targets.stride_frequency_hz = None: required"),
    ("steps = 3", 'steps = 3\nmode = "reverse"\n[x]', "unknown table"),
    ("base_speed_m_per_min = 6.0", "base_speed_m_per_min = 6.0\n[model]\nsolver_iterations = 4",
     "model.solver_iterations = 4: reverse mode needs 1"),
    # the shared tables: old names, wrong types, bounds, keys a tune file does not use
    ("[protocol]", "[sim]", "sim.duration_s = 1.0: unknown key (did you mean 'protocol.duration_s'?)"),
    ("[target_weights]", "[weights]", "[weights]: unknown table (did you mean 'target_weights'?)"),
    ("steps = 3", 'steps = 3\ncontroller = "x.toml"',
     "tune.controller = 'x.toml': unknown key (did you mean 'controller.file'?)"),
    ("duration_s = 1.0", "duration_s = -1.0", "protocol.duration_s = -1.0: must be > 0"),
    ("base_speed_m_per_min = 6.0", 'base_speed_m_per_min = "fast"',
     "protocol.base_speed_m_per_min = 'fast': must be > 0"),
    ("base_speed_m_per_min = 6.0", "base_speed_m_per_min = 6.0\nt_split_s = 1.0",
     "protocol.t_split_s = 1.0: not used by a tune file"),
    ("[free]", "[controller]\nfile = \"nope.toml\"\n[free]", "controller.file = 'nope.toml': no such file"),
    # the methods
    ('method = "gradient"', 'method = "lbfgs"', "tune.method = 'lbfgs': one of ['gradient', "
     "'smoothed', 'cma_es', 'hybrid']"),
    ('method = "gradient"', 'method = "cma_es"\npopulation = 3',
     "tune.population = 3: must be an integer >= 4"),
    ('method = "gradient"', 'method = "cma_es"\npopulation = 8.0',
     "tune.population = 8.0: must be an int"),
    ('method = "gradient"', 'method = "cma_es"\nsigma = 0', "tune.sigma = 0: must be > 0"),
    ('method = "gradient"', 'method = "cma_es"\nsigma = -0.5', "tune.sigma = -0.5: must be > 0"),
    ('method = "gradient"', 'method = "smoothed"\nsmooth_samples = 5',
     "tune.smooth_samples = 5: must be an even integer >= 2"),
    ('method = "gradient"', 'method = "smoothed"\nsmooth_sigma = "wide"',
     "tune.smooth_sigma = 'wide': must be a float"),
    ('method = "gradient"', 'method = "hybrid"\nes_generations = 0',
     "tune.es_generations = 0: must be an integer >= 1"),
    ('method = "gradient"', 'method = "smoothed"\nmode = "forward"',
     "tune.mode = 'forward': tune.method = 'smoothed' uses reverse mode"),
    ("steps = 3", 'steps = 3\npopulations = 8', "tune.populations = 8: unknown key"),
    # several belt speeds, [success]
    ("settle_s = 0.3", "settle_s = 0.3\nbelt_speeds_m_per_min = [4.0]", "give exactly one of"),
    (ONE_SPEED, _speeds(ONE_SPEED, "[4.0, -6.0]"),
     "tune.belt_speeds_m_per_min = [4.0, -6.0]: must be > 0"),
    (ONE_SPEED, _speeds(ONE_SPEED, "[4.0, 6.0]"), None),  # valid: one target for both speeds
    ("stride_frequency_hz = 3.0\n[target_weights]", "stride_frequency_hz = [3.0, 3.1]\n[target_weights]",
     "targets.stride_frequency_hz = [3.0, 3.1]: must be a finite number or a list of 1"),
    ("[target_weights]", "[success]\nstride_frequency_hz = {rel = 0.03}\nduty_factor = {abs = 0.03}"
     "\n[target_weights]", "success.duty_factor = {'abs': 0.03}: needs targets.duty_factor"),
    ("[target_weights]", "[success]\nstride_frequency_hz = {within = 0.03}\n[target_weights]",
     "success.stride_frequency_hz = {'within': 0.03}: must be one of {abs = d}"),
    ("[target_weights]", "[success]\nduty_factor = {range = [0.7, 0.6]}\n[target_weights]",
     "range must be [lo, hi] with lo < hi"),
    ("[target_weights]", "[success]\nstride_frequency_hz = {rel = -1}\n[target_weights]",
     "rel must be a number > 0"),
    # candidates judged in the ordinary rollout: an integer >= 1, > 1 only with [success]
    ("steps = 3", "steps = 3\ncheck_candidates = 0",
     "tune.check_candidates = 0: must be an integer >= 1 and <= 64"),
    ("steps = 3", "steps = 3\ncheck_candidates = 2.0", "tune.check_candidates = 2.0: must be an int"),
    ("steps = 3", "steps = 3\ncheck_candidates = 3",
     "tune.check_candidates = 3: must be 1 without [success] criteria"),
])
def test_config_errors_name_key_value_and_allowed(tmp_path, old, new, expect):
  assert old in GOOD
  path = _write(tmp_path, GOOD.replace(old, new, 1))
  if expect is None:
    tuning.TuneSpec.from_toml(path)
    return
  with pytest.raises(cli.UsageError) as e:
    tuning.TuneSpec.from_toml(path)
  assert expect in str(e.value)


def test_cli_tune_refuses_bad_config_before_compiling(tmp_path, capsys):
  p = _write(tmp_path, GOOD.replace("clip_norm = 1.0", "clip_norm = -1.0"))
  assert cli.main(["tune", str(p)]) == 2
  assert "tune.clip_norm = -1.0: must be a finite number > 0" in capsys.readouterr().err


def test_shipped_configs_validate():
  g = tuning.TuneSpec.from_toml(ROOT / "configs" / "tune_gait.toml")
  s = tuning.TuneSpec.from_toml(ROOT / "configs" / "tune_symmetry.toml")
  assert g.objective.name == "gait" and s.objective.name == "symmetry"
  # the gait start is perturbed away from the values of its controller file (the default)
  assert Path(g.controller).resolve() == (ROOT / "models" / "controller.toml").resolve()
  base, _ = P.default_params(controller_file=g.controller)
  assert not np.allclose(g.free["cpg.weights"].x0, np.asarray(base.cpg.weights))
  assert list(s.free) == ["knob.y"]


def test_first_nonfinite_flags_each_start():
  loss = np.array([1.0, 2.0, np.nan])
  g = {"a": np.array([[0.0, 1.0], [np.inf, 0.0], [0.0, 0.0]]), "b": np.zeros((3, 2, 2))}
  assert M.first_nonfinite(loss, g).tolist() == [False, True, True]


def _nan_gradient_at_call(monkeypatch, n: int):
  """The plain gradient estimator, whose n-th call (from 0) returns a NaN in start 1's onset
  gradient."""
  calls = []
  real_vg = G.plain_value_and_grad

  def vg(loss, mode):
    f = real_vg(loss, mode)

    def g(z, key):
      (v, terms), grad, point = f(z, key)
      if len(calls) == n:
        grad = {**grad, "cpg.onset": grad["cpg.onset"].at[1, 0].set(jnp.nan)}
      calls.append(1)
      return (v, terms), grad, point
    return g

  monkeypatch.setattr(G, "plain_value_and_grad", vg)


def _problem(spec, loss_of_z):
  """The spec's problem (built in the tuning precision) with ``loss_of_z(problem, z)`` in place
  of the rollout."""
  with tuning.precision(spec):
    problem = tuning.build(spec)
  return problem._replace(loss=functools.partial(loss_of_z, problem))


@pytest.mark.slow
def test_driver_reports_nonfinite_gradient_and_keeps_best_on_disk(tmp_path, monkeypatch):
  """A cheap quadratic loss stands in for the rollout; the driver, optax, the safeguards and
  the files are the real ones. Start 1's gradient is made NaN at step 2."""
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, GOOD.replace("OUT", str(tmp_path / "out"))))

  def loss(problem, z):
    x = problem.bounded(z)
    v = (x["cpg.hip_threshold"] - 0.3) ** 2 + jnp.sum((x["cpg.onset"] - 1.0) ** 2)
    return v, {"threshold": x["cpg.hip_threshold"]}

  _nan_gradient_at_call(monkeypatch, 2)
  lines = []
  summary = tuning.tune(spec, steps=3, progress=lines.append, validate=False,
                        problem=_problem(spec, loss))
  assert summary["nonfinite_events"] == [
      {"start": 1, "step": 2, "loss": summary["nonfinite_events"][0]["loss"], "frozen": True}]
  assert any("start 1: non-finite gradient at step 2" in ln for ln in lines)
  hist = summary["history"]
  assert hist.shape == (4, 2)
  assert np.all(np.diff(hist[:, 0]) < 0)           # start 0 keeps descending
  assert hist[3, 1] == hist[2, 1]                  # start 1 frozen after step 2
  out = tmp_path / "out"
  assert sorted(p.name for p in out.iterdir()) == sorted(
      ["best.json", "fixed.toml", "history.json", "loss.pdf", "loss.png", "starts",
       "summary.json", "tuned.toml"])
  assert sorted(p.name for p in (out / "starts").iterdir()) == ["start_0.toml", "start_1.toml"]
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


@pytest.mark.slow
def test_backtracking_undoes_a_nonfinite_step_instead_of_freezing(tmp_path, monkeypatch):
  """With backtracking, start 1's NaN gradient at step 2 is undone like a worse step; the start
  goes on descending and is not frozen."""
  text = GOOD.replace("OUT", str(tmp_path / "out")).replace(
      "clip_norm = 1.0", 'clip_norm = 1.0\noptimizer = "sgd"\nbacktrack = true').replace(
      "learning_rate = 0.1", "learning_rate = 0.3")
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, text))
  _nan_gradient_at_call(monkeypatch, 2)
  lines = []
  summary = tuning.tune(spec, steps=8, progress=lines.append, validate=False,
                        problem=_stand_in(spec, _bowl))
  assert [(e["start"], e["step"], e["frozen"]) for e in summary["nonfinite_events"]] == [
      (1, 2, False)]
  assert any("start 1: non-finite gradient at step 2; the step is undone" in ln for ln in lines)
  hist = summary["history"]
  assert hist.shape == (9, 2) and np.nanmin(hist[3:, 1]) < hist[2, 1]   # start 1 goes on


@pytest.mark.slow
def test_backtracking_undoes_bad_steps_and_halves_them(tmp_path):
  """Normalised gradient descent with a step far too long for a quadratic bowl: each step
  that raises the loss is undone and halved, so the loss still falls by > 95 %."""
  text = GOOD.replace("OUT", str(tmp_path / "out")).replace(
      "clip_norm = 1.0", 'clip_norm = 1.0\noptimizer = "sgd"\nbacktrack = true').replace(
      "learning_rate = 0.1", "learning_rate = 4.0").replace("starts = 2", "starts = 1")
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, text))

  def loss(problem, z):
    del problem  # Unused: a bowl in z.
    return jnp.sum((z["cpg.onset"] - 0.2) ** 2) + (z["cpg.hip_threshold"] - 0.1) ** 2, {}

  summary = tuning.tune(spec, steps=12, progress=lambda *a: None, validate=False,
                        problem=_problem(spec, loss))
  assert summary["backtracks"] >= 2
  assert summary["best"]["loss"] < 0.05 * summary["loss_start0_initial"]


@pytest.mark.slow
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
  text = (ROOT / "configs" / "paper.toml").read_text()
  good = _write(tmp_path, text + '\n[controller]\nfile = "%s"\n' % (model.MODELS_DIR / "controller.toml"))
  assert X.load_config(good)["controller"]["file"] == str(model.MODELS_DIR / "controller.toml")
  bad = tmp_path / "bad.toml"
  bad.write_text(text + '\n[controller]\nfile = "missing_tuned.toml"\n')
  with pytest.raises(cli.UsageError, match="controller.file = 'missing_tuned.toml': no such file"):
    X.load_config(bad)


def test_tuned_knobs_are_written_and_read_back(tmp_path):
  """params.controller_text writes knob.y as [learning] y0 and the per-leg offsets as [knobs]; the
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


@pytest.mark.slow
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


# --- The methods: smoothed gradient, CMA-ES, hybrid ------------------------------

@pytest.mark.slow
def test_smoothed_gradient_is_exact_on_a_quadratic_and_smooths_a_rough_loss():
  """Antithetic pairs make the smoothed gradient of a quadratic its exact gradient; on a
  quadratic plus a fast ripple (period 0.06 in z, sigma 0.2) it is the quadratic's gradient,
  while the raw gradient at the same point is dominated by the ripple."""
  a = jnp.array([1.0, 3.0, -2.0])

  def quad(z):
    return jnp.sum((z["x"] - a) ** 2) + 0.5 * z["y"] ** 2, {"x0": z["x"][0]}

  z = {"x": jnp.array([[0.3, 0.1, 0.0], [2.0, -1.0, 1.0]]), "y": jnp.array([1.5, -0.5])}
  (v, terms), g, point = G.smoothed_value_and_grad(quad, 8, 0.3)(z, jax.random.key(0))
  np.testing.assert_allclose(np.asarray(g["x"]), 2 * (np.asarray(z["x"]) - np.asarray(a)),
                             rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(np.asarray(g["y"]), np.asarray(z["y"]), rtol=1e-5, atol=1e-5)
  # the reported loss is that of the reported point, one of the samples
  np.testing.assert_allclose(np.asarray(v), [float(quad(jax.tree.map(lambda q: q[i], point))[0])
                                             for i in range(2)], rtol=1e-5)

  def rough(z):
    x = z["x"]
    return jnp.sum(x ** 2) + 0.01 * jnp.sum(jnp.sin(x / 0.01)), {}

  z = {"x": jnp.array([[0.5, -0.25]])}
  _, g_raw, _ = G.plain_value_and_grad(rough, "reverse")(z, None)
  _, g_s, _ = G.smoothed_value_and_grad(rough, 256, 0.2)(z, jax.random.key(1))
  smooth = 2 * np.asarray(z["x"])
  assert np.max(np.abs(np.asarray(g_raw["x"]) - smooth)) > 0.5   # the ripple's slope is +-1
  np.testing.assert_allclose(np.asarray(g_s["x"]), smooth, atol=0.1)


def test_smoothed_gradient_ignores_nonfinite_samples_and_is_nan_only_when_all_are():

  def loss(z):
    x = z["x"]
    return jnp.where(x[0] > 1.0, jnp.nan, jnp.sum(x ** 2)), {}

  z = {"x": jnp.array([[1.0, 0.0], [5.0, 0.0]])}
  (v, _), g, _ = G.smoothed_value_and_grad(loss, 16, 0.5)(z, jax.random.key(2))
  assert np.isfinite(float(v[0])) and np.all(np.isfinite(np.asarray(g["x"][0])))
  assert np.isnan(float(v[1])) and np.all(np.isnan(np.asarray(g["x"][1])))


def _stand_in(spec, loss_of_x):
  """The spec's problem with a cheap loss of the bounded values instead of the rollout."""
  def loss(problem, z):
    v = loss_of_x(problem.bounded(z))
    return v, {"v": v}
  return _problem(spec, loss)


def _with(text, method, extra):
  """GOOD's [tune] with the method and its keys (``extra`` may override the learning rate)."""
  if "learning_rate" in extra:
    text = text.replace("learning_rate = 0.1\n", "")
  return text.replace('method = "gradient"', f'method = "{method}"\n{extra}')


def _bowl(x):
  """Minimum inside the bounds of GOOD's free parameters."""
  return (x["cpg.hip_threshold"] - 0.3) ** 2 + jnp.sum(
      (x["cpg.onset"] - jnp.array([0.5, 1.2, 2.2, 4.0])) ** 2)


def _rough_bowl(x):
  """The bowl with a ripple (period ~0.01 rad) whose slopes trap plain gradient steps."""
  return _bowl(x) + 0.02 * jnp.sum(jnp.sin(x["cpg.onset"] / 0.003) ** 2)


@pytest.mark.slow
def test_plain_gradient_stalls_on_the_ripple_where_smoothing_and_cma_es_do_not(tmp_path):
  """The reason for the other methods, on a stand-in loss: the same 12 iterations from the same
  start on the rough bowl."""
  best = {}
  for method, extra in (("gradient", 'optimizer = "sgd"\nbacktrack = true\nlearning_rate = 0.4'),
                        ("smoothed", 'optimizer = "sgd"\nlearning_rate = 0.4\nsmooth_samples = 8\nsmooth_sigma = 0.2'),
                        ("cma_es", "population = 8\nsigma = 0.5")):
    text = _with(GOOD.replace("OUT", str(tmp_path / method)), method, extra)
    spec = tuning.TuneSpec.from_toml(_write(tmp_path, text))
    s = tuning.tune(spec, steps=12, progress=lambda *a: None, validate=False,
                    problem=_stand_in(spec, _rough_bowl))
    best[method] = s["best"]["loss"] / s["loss_start0_initial"]
  # measured: gradient 0.46 of the start's loss (stuck in a ripple), smoothed 0.13, CMA-ES 0.055
  assert best["gradient"] > 0.3
  assert best["smoothed"] < 0.5 * best["gradient"] and best["cma_es"] < 0.5 * best["gradient"]


@pytest.mark.slow
@pytest.mark.parametrize("method,extra,steps", [
    ("gradient", 'optimizer = "sgd"\nbacktrack = true\nlearning_rate = 0.4', 12),
    ("smoothed", 'optimizer = "sgd"\nlearning_rate = 0.4\nsmooth_samples = 8\nsmooth_sigma = 0.2', 12),
    ("cma_es", "population = 8\nsigma = 0.5", 12),
    ("hybrid", 'population = 8\nsigma = 0.5\nes_generations = 6\noptimizer = "sgd"\nbacktrack = true\nlearning_rate = 0.4', 6),
])
def test_each_method_lowers_the_loss_and_counts_its_rollouts(tmp_path, method, extra, steps):
  """The real driver, optax / evosax and files, a cheap rough loss in place of the rollout."""
  text = _with(GOOD.replace("OUT", str(tmp_path / "out")), method, extra)
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, text))
  summary = tuning.tune(spec, steps=steps, progress=lambda *a: None, validate=False,
                        problem=_stand_in(spec, _bowl))
  assert summary["best"]["loss"] < 0.5 * summary["loss_start0_initial"]
  hist = json.loads((tmp_path / "out" / "history.json").read_text())
  per_iter = {"gradient": 1, "smoothed": 8, "cma_es": 8}
  if method == "hybrid":
    want = 1 + 8 * 6 + (steps + 1)
  else:
    want = per_iter[method] * (steps + 1) - (7 if method == "cma_es" else 0)  # ES: start = 1
  assert summary["rollouts_per_start"] == hist["rollouts"][-1] == want
  # the best point on disk is the best loss of the history
  best = json.loads((tmp_path / "out" / "best.json").read_text())
  assert best["loss"] == pytest.approx(np.nanmin(np.array(hist["loss"], float)))
  with jax.enable_x64(True):  # the tuning's precision
    x = {n: jnp.asarray(v, jnp.float64) for n, v in best["x"].items()}
    assert float(_bowl(x)) == pytest.approx(best["loss"], rel=1e-9)
  # every start's best as a controller file; the overall best's is tuned.toml's controller
  files = sorted((tmp_path / "out" / "starts").glob("start_*.toml"))
  assert [f.name for f in files] == ["start_0.toml", "start_1.toml"]
  names = muscles.load_params(P.MODELS_DIR / "muscles.toml")[1]
  got = P.load_controller(tmp_path / "out" / "starts" / f"start_{best['start']}.toml", names)
  want = P.load_controller(tmp_path / "out" / "tuned.toml", names)
  assert jax.tree.all(jax.tree.map(lambda a, b: bool(np.array_equal(a, b)), got, want))


def _real_cma_es(tmp_path) -> str:
  """A tiny real problem: CMA-ES (the file's solver, no gradient) on the hip threshold and
  omega from a perturbed start, 0.6 s rollouts at 6 m/min, 2 starts x 6 points, the stride
  frequency within 3 % as [success]."""
  text = GOOD.replace("OUT", str(tmp_path / "out")).replace(
      'method = "gradient"', 'method = "cma_es"\npopulation = 6\nsigma = 0.6').replace(
      "duration_s = 1.0", "duration_s = 0.6").replace("settle_s = 0.3", "settle_s = 0.2").replace(
      '"cpg.onset" = {lo = [-1.0, 0.7, 1.7, 3.5], hi = [1.0, 2.7, 3.7, 5.5]}',
      '"cpg.omega" = {lo = 10.0, hi = 30.0}\n[perturb]\n"cpg.omega" = {scale = 1.3}').replace(
      "seed", 'precision = "float32"\nseed')
  return text.replace("[target_weights]", "[success]\nstride_frequency_hz = {rel = 0.03}\n"
                      "[target_weights]")


@pytest.mark.slow
def test_cma_es_on_the_real_rollout_lowers_the_gait_loss(tmp_path):
  """The tiny real problem, 3 generations."""
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, _real_cma_es(tmp_path)))
  summary = tuning.tune(spec, steps=3, progress=lambda *a: None, validate=True)
  assert summary["solver_iterations"] is None        # the file's solver: no gradient needed
  assert summary["rollouts_per_start"] == 1 + 3 * 6
  assert summary["best"]["loss"] < 0.8 * summary["loss_start0_initial"]
  # every start's best judged in the ordinary rollout (one batch); the best start's check is
  # the same simulation as check_best
  checks = summary["check_starts"]
  assert len(checks) == 2 and all(np.isfinite(c["stride_frequency_hz"]) for c in checks)
  assert checks[summary["best"]["start"]] == summary["check_best"]
  ok = [abs(c["stride_frequency_hz"] - 3.0) <= 0.09 and c["finite"] for c in checks]
  assert summary["success"]["starts_reached"] == ok
  assert summary["success"]["rate"] == pytest.approx(np.mean(ok))


def test_success_judges_the_ordinary_rollout_against_the_criteria(tmp_path):
  text = GOOD.replace("[target_weights]", "[success]\nstride_frequency_hz = {rel = 0.03}\n"
                      "duty_factor = {range = [0.6, 0.7]}\n[target_weights]")
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, text))
  check = {"finite": True, "stride_frequency_hz": 3.05, "duty_factor_left": 0.62,
           "duty_factor_right": 0.69}
  assert tuning.success(spec, check)["reached"] is True
  assert tuning.success(spec, {**check, "stride_frequency_hz": 3.1})["reached"] is False  # 3.3 %
  assert tuning.success(spec, {**check, "duty_factor_right": 0.71})["reached"] is False
  assert tuning.success(spec, {**check, "duty_factor_left": float("nan")})["reached"] is False
  assert tuning.success(spec, {**check, "finite": False})["reached"] is False
  two = tuning.TuneSpec.from_toml(_write(tmp_path, _speeds(text, "[4.0, 9.0]").replace(
      "stride_frequency_hz = 3.0\n[success]", "stride_frequency_hz = [2.5, 3.5]\n[success]")))
  per = {"finite": True, "per_speed": [{**check, "stride_frequency_hz": 2.55},
                                       {**check, "stride_frequency_hz": 3.45}]}
  judged = tuning.success(two, per)
  assert judged["reached"] is True and len(judged["terms"]["stride_frequency_hz"]) == 2
  per["per_speed"][1]["stride_frequency_hz"] = 3.3
  assert tuning.success(two, per)["reached"] is False


def test_symmetry_success_is_a_range_of_e_t_judged_in_the_ordinary_rollout(tmp_path):
  """The symmetry objective's [success]: e_t_s within {range = [lo, hi]} s; it has no target,
  so abs / rel and gait terms are refused in one line."""
  text = (ROOT / "configs" / "tune_symmetry.toml").read_text().replace(
      'file = "../models/controller.toml"', f'file = "{ROOT / "models" / "controller.toml"}"')
  ok = text + "\n[success]\ne_t_s = {range = [-0.002, 0.002]}\n"
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, ok))
  check = {"finite": True, "e_t_s": 0.0015}
  assert tuning.success(spec, check)["reached"] is True
  assert tuning.success(spec, {**check, "e_t_s": -0.0025})["reached"] is False
  assert tuning.success(spec, {**check, "e_t_s": float("nan")})["reached"] is False
  assert tuning.success(spec, {**check, "finite": False})["reached"] is False
  for bad, needle in (("e_t_s = {abs = 0.002}", "must be {range = [lo, hi]}"),
                      ("e_t_s = {range = [0.002, -0.002]}", "lo < hi"),
                      ("duty_factor = {range = [0.6, 0.7]}", "unknown term of the symmetry")):
    with pytest.raises(tuning.ConfigError, match=re.escape(needle)):
      tuning.TuneSpec.from_toml(_write(tmp_path, text + f"\n[success]\n{bad}\n"))


def test_check_batch_is_every_point_at_every_speed_speed_major(tmp_path):
  """The check runs' one batch: point i at speed j is row j * N + i, the free values set (knob
  names to their leaves), the protocol that speed's."""
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, _speeds(GOOD, "[4.0, 9.0]")))
  xs = {"cpg.hip_threshold": np.array([0.1, 0.2, 0.3]), "knob.y": np.array([[0.1, -0.1]] * 3)}
  runs = [spec.run_spec(2.0, v) for v in spec.sim.speeds]
  _, sim, params = tuning.checks.check_batch(runs, xs)
  assert sim.duration == 2.0
  np.testing.assert_allclose(np.asarray(params.cpg.hip_threshold), [0.1, 0.2, 0.3] * 2, rtol=1e-6)
  np.testing.assert_allclose(np.asarray(params.cerebellum.y0), [[0.1, -0.1]] * 6, rtol=1e-6)
  np.testing.assert_allclose(np.asarray(params.protocol.base_speed),
                             np.repeat([4.0, 9.0], 3) * P.M_PER_MIN, rtol=1e-6)


def test_check_batch_rows_are_each_run_resolved_with_its_point(tmp_path):
  """Row j * N + i of the check batch is run j resolved on its own with point i's values set,
  leaf by leaf and dtype by dtype."""
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, _speeds(GOOD, "[4.0, 9.0]")))
  xs = {"cpg.hip_threshold": np.array([0.1, 0.2]), "cpg.onset": np.array([[0.1, 1.6, 2.9, 4.2],
                                                                          [0.2, 1.5, 3.0, 4.1]])}
  runs = [spec.run_spec(2.0, v) for v in spec.sim.speeds]
  _, _, params = tuning.checks.check_batch(runs, xs)
  for j, run in enumerate(runs):
    for i in range(2):
      want = P.replace_many(SP.resolve(run).params, {n: np.asarray(v[i], np.float32)
                                                     for n, v in xs.items()})
      got = jax.tree.map(lambda a: np.asarray(a)[j * 2 + i], params)
      for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        assert np.asarray(a).dtype == np.asarray(b).dtype
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# --- Several candidates per start judged in the ordinary rollout (tune.check_candidates) ------

def _candidates_spec(tmp_path, k: int):
  """GOOD with a [success] criterion (stride frequency within 3 % of 3 Hz) and ``k`` candidates
  per start."""
  text = GOOD.replace("[target_weights]", "[success]\nstride_frequency_hz = {rel = 0.03}\n"
                      "[target_weights]").replace("steps = 3", f"steps = 3\ncheck_candidates = {k}")
  return tuning.TuneSpec.from_toml(_write(tmp_path, text))


def _fake_checks(monkeypatch, succeeds):
  """checks.hard_checks replaced: a point reaches the 3 Hz target iff ``succeeds(hip_threshold,
  onset)``; each check carries its point's hip threshold ("h"). Returns the list of batches."""
  batches = []

  def fake(spec, xs, duration=None):
    batches.append(xs)
    return [{"finite": True, "h": float(h),
             "stride_frequency_hz": 3.0 if succeeds(float(h), np.asarray(o)) else 4.0}
            for h, o in zip(xs["cpg.hip_threshold"], xs["cpg.onset"])]

  monkeypatch.setattr(tuning.checks, "hard_checks", fake)
  return batches


# per iteration, per start: (loss, hip threshold) of the evaluated point
ITERATIONS = [[(3.0, 0.30), (0.7, 0.21)], [(2.0, 0.20), (0.5, 0.11)], [(1.0, 0.10), (0.5, 0.11)],
              [(5.0, 0.40), (np.nan, 0.31)]]


def _initial(spec) -> dict:
  """Both starts' initial points: the spec's start."""
  return {n: np.stack([np.asarray(f.x0, float)] * 2) for n, f in spec.free.items()}


def _filled_record(k: int) -> "tuning.driver.Record":
  rec = tuning.driver.Record(2, lambda z: z, lambda best: None, lambda *a: None, keep=k)
  for i, row in enumerate(ITERATIONS):
    loss = np.array([v for v, _ in row])
    point = {"cpg.hip_threshold": np.array([h for _, h in row]),
             "cpg.onset": np.zeros((2, 4)) + 0.5}
    rec.add(M.Evaluation(loss, {"v": loss}, point, 1, np.ones(2, bool), np.ones(2, bool),
                         np.zeros(2, bool), np.zeros(2, bool)), "generation", i)
  return rec


@pytest.mark.parametrize("k", [1, 3])
def test_each_start_keeps_its_lowest_loss_candidate_that_succeeds(tmp_path, monkeypatch, k):
  """All candidates of all starts in one batch after the start; start 0's lowest loss (1.0)
  fails and its next (2.0) succeeds: with 3 candidates that is its point, and tuned.toml's,
  although start 1 has the lower loss (0.5; none of its points succeeds, so it keeps its lowest
  loss). With 1 candidate both keep their lowest loss and tuned.toml the lowest overall."""
  spec = _candidates_spec(tmp_path, k)
  batches = _fake_checks(monkeypatch, lambda h, onset: h in (0.20, 0.30))
  rec = _filled_record(k)
  out, chosen = tuning.run.judge(spec, rec, lambda *a: None, _initial(spec))
  assert len(batches) == 1
  h = batches[0]["cpg.hip_threshold"].tolist()
  x0 = float(spec.free["cpg.hip_threshold"].x0)
  assert h == [x0, x0] + ([0.10, 0.20, 0.30, 0.11, 0.21] if k == 3 else [0.10, 0.11])
  per = out["candidates"]["per_start"]
  assert [c["losses"] for c in per] == ([[1.0, 2.0, 3.0], [0.5, 0.7]] if k == 3 else
                                        [[1.0], [0.5]])
  assert [c["steps"] for c in per] == ([[2, 1, 0], [1, 0]] if k == 3 else [[2], [1]])
  assert [c["reached"] for c in per] == ([[False, True, True], [False, False]] if k == 3 else
                                         [[False], [False]])
  rank0 = 1 if k == 3 else 0
  assert [c["rank"] for c in per] == [rank0, 0]
  assert [c["step"] for c in per] == [[2, 1][rank0], 1]
  assert [c["x"]["cpg.hip_threshold"] for c in chosen] == [[0.10, 0.20][rank0], 0.11]
  assert [c["h"] for c in out["check_starts"]] == [[0.10, 0.20][rank0], 0.11]
  assert out["success"]["starts_reached"] == [k == 3, False]
  assert out["success"]["rate"] == (0.5 if k == 3 else 0.0)
  assert out["success"]["initially_reached"] == [x0 in (0.20, 0.30)] * 2  # both start at x0
  tuned = 0 if k == 3 else 1
  assert out["candidates"]["tuned_start"] == tuned
  assert out["check_best"] == out["check_starts"][tuned]
  assert out["success"]["best"]["reached"] is (k == 3)


def test_without_a_success_every_start_keeps_its_lowest_loss(tmp_path, monkeypatch):
  spec = _candidates_spec(tmp_path, 3)
  _fake_checks(monkeypatch, lambda h, onset: False)
  out, chosen = tuning.run.judge(spec, _filled_record(3), lambda *a: None, _initial(spec))
  assert [c["rank"] for c in out["candidates"]["per_start"]] == [0, 0]
  assert [c["loss"] for c in chosen] == [1.0, 0.5]
  assert out["candidates"]["tuned_start"] == 1 and out["success"]["rate"] == 0.0


def test_candidates_are_accepted_with_success_criteria(tmp_path):
  assert _candidates_spec(tmp_path, 3).check_candidates == 3
  assert tuning.TuneSpec.from_toml(_write(tmp_path, GOOD)).check_candidates == 1


@pytest.mark.slow
def test_tune_writes_each_starts_chosen_candidate(tmp_path, monkeypatch):
  """CMA-ES on the stand-in bowl, 3 candidates per start; the ordinary rollout is a fake that
  fails the lowest-loss point of the batch only: that start's file holds its second-lowest
  loss, the others their lowest, and tuned.toml the lowest-loss point that succeeds."""
  spec = _candidates_spec(tmp_path, 3)
  spec = spec.replace(output=str(tmp_path / "out"), method=tuning.MethodSpec(
      steps=4, learning_rate=0.1, clip_norm=1.0, name="cma_es", population=6, sigma=0.5))

  def lowest(h, onset):  # _bowl in NumPy's float64, the tuning's precision
    return (h - 0.3) ** 2 + float(np.sum((onset - np.array([0.5, 1.2, 2.2, 4.0])) ** 2))

  # a first run finds the candidates (CPU: the second run is the same search)
  batches = _fake_checks(monkeypatch, lambda h, onset: True)
  tuning.tune(spec, progress=lambda *a: None, problem=_stand_in(spec, _bowl))
  xs = batches[0]
  bowl = [float(lowest(h, o)) for h, o in zip(xs["cpg.hip_threshold"], xs["cpg.onset"])][1:]
  monkeypatch.undo()
  fail = float(np.min(bowl))
  _fake_checks(monkeypatch, lambda h, onset: float(lowest(h, onset)) != fail)
  summary = tuning.tune(spec, progress=lambda *a: None, problem=_stand_in(spec, _bowl))
  hist = summary["history"]
  per = summary["candidates"]["per_start"]
  for i, c in enumerate(per):
    # the 3 lowest losses of the start's history (CMA-ES: a new point every generation)
    np.testing.assert_allclose(c["losses"], np.sort(hist[:, i])[:3], rtol=1e-12)
    assert c["rank"] == (1 if c["losses"][0] == pytest.approx(fail, rel=1e-9) else 0)
  assert sorted(c["rank"] for c in per) == [0, 1]
  names = muscles.load_params(P.MODELS_DIR / "muscles.toml")[1]
  out = tmp_path / "out"
  for i, check in enumerate(summary["check_starts"]):
    cp = P.load_controller(out / "starts" / f"start_{i}.toml", names)[0]
    assert float(cp.hip_threshold) == pytest.approx(check["h"], abs=1e-6)
  chosen = [c["losses"][c["rank"]] for c in per]
  tuned = summary["candidates"]["tuned_start"]
  assert tuned == int(np.argmin(chosen))
  cp = P.load_controller(out / "tuned.toml", names)[0]
  assert float(cp.hip_threshold) == pytest.approx(summary["check_starts"][tuned]["h"], abs=1e-6)
  assert json.loads((out / "best.json").read_text())["loss"] == pytest.approx(chosen[tuned])


@pytest.mark.slow
def test_real_candidates_are_judged_in_one_ordinary_rollout_batch(tmp_path):
  """The tiny real problem with 2 candidates per start: each start's check is its chosen
  candidate's, which is its first candidate that reaches [success] (else its first)."""
  text = _real_cma_es(tmp_path).replace("steps = 3", "steps = 3\ncheck_candidates = 2")
  spec = tuning.TuneSpec.from_toml(_write(tmp_path, text))
  summary = tuning.tune(spec, steps=2, progress=lambda *a: None, validate=True)
  per = summary["candidates"]["per_start"]
  assert [len(c["losses"]) for c in per] == [2, 2]
  for c, check, reached in zip(per, summary["check_starts"], summary["success"]["starts_reached"]):
    assert c["losses"] == sorted(c["losses"])
    assert c["rank"] == next((r for r, ok in enumerate(c["reached"]) if ok), 0)
    assert reached == c["reached"][c["rank"]]
    ok = abs(check["stride_frequency_hz"] - 3.0) <= 0.09 and check["finite"]
    assert ok == reached
