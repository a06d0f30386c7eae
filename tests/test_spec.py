"""The run specification: validation one-liners, JSON round trip, and the one resolver."""

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.core import params as P, protocol


@pytest.mark.parametrize("make, message", [
    (lambda: SP.ProtocolSpec(base_speed_m_per_min=-1.0), "protocol.base_speed_m_per_min = -1.0: must be > 0"),
    (lambda: SP.ProtocolSpec(duration_s=math.nan), "protocol.duration_s = nan: must be > 0 and <= 1800 s"),
    (lambda: SP.ProtocolSpec(duration_s=0.0), "protocol.duration_s = 0.0: must be > 0"),
    (lambda: SP.ProtocolSpec(ratio=0.5), "protocol.ratio = 0.5: must be >= 1"),
    (lambda: SP.ProtocolSpec(ratio=1.5, t_split_s=3.0, t_post_s=2.0),
     "protocol.t_split_s / t_post_s = (3.0, 2.0): a split needs t_split_s < t_post_s"),
    (lambda: SP.ProtocolSpec(fast_side="up"), "protocol.fast_side = 'up': one of ['left', 'right']"),
    (lambda: SP.ModelSpec(timestep_s=0.01), "model.timestep_s = 0.01: must be > 0 and <= 0.002 s"),
    (lambda: SP.ModelSpec(solver_iterations=0), "model.solver_iterations = 0: must be an integer >= 1"),
    (lambda: SP.ModelSpec(backend="torch"), "model.backend = 'torch': one of ['jax', 'warp']"),
    (lambda: SP.ModelSpec(backend="warp", x64=True),
     "model.x64 = True: float64 runs on the JAX backend only (model.backend = 'warp')"),
    (lambda: SP.ModelSpec(file="/nowhere.xml"), "model.file = '/nowhere.xml': no such file"),
    (lambda: SP.LearningSpec(alpha=-0.1), "learning.alpha = -0.1: must be >= 0"),
    (lambda: SP.LearningSpec(e_max=0.0), "learning.e_max = 0.0: must be > 0 s, or inf"),
    (lambda: SP.SimSpec(muscle_substeps=0), "sim.muscle_substeps = 0: must be an integer >= 1"),
    (lambda: SP.SimSpec(reset="soft"), "sim.reset = 'soft': one of ['hard', 'interpolated']"),
    (lambda: SP.RunSpec(seed=-1), "seed = -1: must be an integer >= 0"),
    (lambda: SP.RunSpec(individual_sd=0.5), "individual_sd = 0.5: must be >= 0 and <= 0.2"),
    (lambda: SP.RunSpec(individual_sd=math.nan), "individual_sd = nan: must be >= 0"),
    (lambda: SP.RunSpec(protocol={"ratio": 2}), "protocol = {'ratio': 2}: must be a ProtocolSpec"),
])
def test_bad_values_are_one_line_naming_field_and_value(make, message):
  with pytest.raises(ConfigError) as e:
    make()
  assert message in str(e.value) and "\n" not in str(e.value)


def test_resolve_default_equals_the_default_params():
  r = SP.resolve(SP.RunSpec(protocol=SP.ProtocolSpec.tied(6.0, 2.0)))
  params, table = P.default_params(belt_speed_m_per_min=6.0)
  for a, b in zip(P.leaf_names(r.params), P.leaf_names(params)):
    assert a == b
    np.testing.assert_array_equal(np.asarray(P.get(r.params, a)), np.asarray(P.get(params, b)))
  assert r.sim.duration == 2.0 and r.sim.record_every == 0
  assert r.sim.muscle_substeps == table["muscle_substeps"]
  assert r.hindlimb is SP.resolve(SP.RunSpec()).hindlimb  # one model per model spec


def test_resolve_applies_every_part_in_order():
  spec = SP.RunSpec(
      protocol=SP.ProtocolSpec(base_speed_m_per_min=9.0, duration_s=4.0, ratio=1.5,
                               t_split_s=1.0, t_post_s=3.0, fast_side="left"),
      model=SP.ModelSpec(timestep_s=5e-4),
      controller=SP.ControllerSpec(reset_enabled=False),
      learning=SP.LearningSpec(enabled=True, alpha=0.2, e_max=math.inf),
      sim=SP.SimSpec(record_every_s=1e-3, muscle_substeps=4, smooth_pulses=True),
      fixed=(("cpg.omega", 18.0), ("cerebellum.alpha", 0.3)), seed=3)
  r = SP.resolve(spec)
  want = protocol.split_belt(9.0 / 60.0, 1.5, 1.0, 3.0, 0)
  for a, b in zip(r.params.protocol, want):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  assert r.hindlimb.timestep == 5e-4 and r.sim.record_every == 2
  assert r.sim.muscle_substeps == 4 and r.sim.smooth_pulses and r.sim.duration == 4.0
  assert not bool(r.params.reset_enabled) and bool(r.params.cerebellum.enabled)
  assert float(r.params.cerebellum.alpha) == pytest.approx(0.3)  # fixed comes last
  assert float(r.params.cpg.omega) == 18.0 and np.isinf(float(r.params.cerebellum.e_max))
  np.testing.assert_allclose(np.asarray(r.params.phase0), SP.seed_phase0(3), rtol=1e-6)
  assert not np.allclose(SP.seed_phase0(3), [0.0, math.pi])


def test_round_trip_through_json_and_file_hashes(tmp_path):
  ctl = tmp_path / "controller.toml"
  ctl.write_text((SP.MODELS_DIR / "controller.toml").read_text())
  spec = SP.RunSpec(protocol=SP.ProtocolSpec(ratio=2.0, t_split_s=1.0, t_post_s=2.0,
                                             duration_s=3.0),
                    controller=SP.ControllerSpec(file=str(ctl)),
                    fixed=(("cpg.onset", [0.0, 1.7, 2.7, 4.5]),), seed=2)
  d = json.loads(json.dumps(spec.to_dict()))
  back = SP.RunSpec.from_dict(d)
  assert back == spec and hash(back) == hash(spec)
  assert SP.check_files(d) == []
  ctl.write_text(ctl.read_text() + "\n# edited\n")
  assert SP.check_files(d) == [str(ctl.resolve())]
  with pytest.raises(ConfigError, match="protocol.speed = 1: unknown key"):
    SP.RunSpec.from_dict({"protocol": {"speed": 1}})


def test_fixed_override_errors_name_the_parameter():
  with pytest.raises(ConfigError, match="fixed.cpg.nope = 1.0: unknown parameter"):
    SP.resolve(SP.RunSpec(fixed=(("cpg.nope", 1.0),)))
  with pytest.raises(ConfigError, match=r"fixed.cpg.onset = \[1.0, 2.0\]: parameter 'cpg.onset'"):
    SP.resolve(SP.RunSpec(fixed=(("cpg.onset", [1.0, 2.0]),)))


def test_x64_spec_resolves_to_float64():
  import jax
  with jax.enable_x64(True):
    r = SP.resolve(SP.RunSpec(model=SP.ModelSpec(x64=True)))
    assert r.params.cpg.omega.dtype == jnp.float64
    assert r.hindlimb.mjx_model.opt.timestep.dtype == jnp.float64


def test_an_individual_is_a_deterministic_jitter_of_the_named_parameters():
  base = SP.resolve(SP.RunSpec()).params
  spec = SP.RunSpec(seed=3, individual_sd=0.05, fixed=(("cpg.omega", 18.0),))
  a, b = SP.resolve(spec).params, SP.resolve(spec).params
  shapes = {n: np.shape(P.get(base, n)) for n in SP.INDIVIDUAL_PARAMS}
  f = SP.individual_factors(3, 0.05, shapes)
  assert f["muscle.f_max"].shape == (8,) and f["cpg.onset"].shape == (4,)
  assert 0.0 < np.std(np.concatenate([v.ravel() for v in f.values()]) - 1) < 0.2
  # fixed first, then the individual's factor on the fixed value
  assert float(a.cpg.omega) == pytest.approx(18.0 * float(f["cpg.omega"]), rel=1e-6)
  for n in ("cpg.onset", "muscle.f_max"):
    np.testing.assert_allclose(np.asarray(P.get(a, n)), np.asarray(P.get(base, n)) * f[n],
                               rtol=1e-6)
  for n in P.leaf_names(a):  # deterministic, and nothing else changes
    np.testing.assert_array_equal(np.asarray(P.get(a, n)), np.asarray(P.get(b, n)))
    if n not in SP.INDIVIDUAL_PARAMS + ("phase0",):
      np.testing.assert_array_equal(np.asarray(P.get(a, n)), np.asarray(P.get(base, n)), n)
  other = SP.resolve(SP.RunSpec(seed=4, individual_sd=0.05)).params
  assert not np.allclose(np.asarray(other.muscle.f_max), np.asarray(a.muscle.f_max))
  # seed 0, or sd 0: no jitter; the phases of a seed do not depend on sd
  for s in (SP.RunSpec(seed=0, individual_sd=0.05), SP.RunSpec(seed=3)):
    r = SP.resolve(s).params
    np.testing.assert_array_equal(np.asarray(r.muscle.f_max), np.asarray(base.muscle.f_max))
  np.testing.assert_array_equal(np.asarray(SP.resolve(SP.RunSpec(seed=3)).params.phase0),
                                np.asarray(a.phase0))
  assert SP.RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
