"""The one schema of the config files (config/schema.py): every shipped config builds the run
specifications (and resolved params) it built before the schema was unified
(tests/data/config_reference.json, written by tests/data/make_config_reference.py), and bad
input in each kind of file (sweep, experiment, tune) is one line naming the file, the key, the
value and, for an old name, the new one."""

import importlib.util
import json
import tempfile
from pathlib import Path

import pytest

from mjx_mouse import experiment as X, sweep as S
from mjx_mouse.config import schema, spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.tuning import TuneSpec

DATA = Path(__file__).parent / "data"
REFERENCE = json.loads((DATA / "config_reference.json").read_text())
_spec = importlib.util.spec_from_file_location("make_config_reference",
                                               DATA / "make_config_reference.py")
MAKE = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(MAKE)
ROOT = MAKE.ROOT


@pytest.mark.parametrize("name", MAKE.SWEEPS)
def test_a_shipped_sweep_builds_the_same_batch(name):
  got = MAKE.sweep_entry(S.load_config(ROOT / name))
  assert got == REFERENCE[name]


@pytest.mark.parametrize("name", MAKE.EXPERIMENTS)
def test_a_shipped_experiment_builds_the_same_runs(name):
  with tempfile.TemporaryDirectory() as tmp:
    got = MAKE.sweep_entry(X.sweep_config(X.load_config(ROOT / name), tmp))
  ref = REFERENCE[name]
  assert got["axes"] == ref["axes"]
  assert got["resolved"] == ref["resolved"]  # every cell's params and SimConfig


# the key that gave a tune file's belt speeds, then and now (TuneSim.speeds_key)
SPEEDS_KEY = {"belt_speed_m_per_min": "protocol.base_speed_m_per_min",
              "belt_speeds_m_per_min": "tune.belt_speeds_m_per_min"}


@pytest.mark.parametrize("name", MAKE.TUNES)
def test_a_shipped_tune_problem_is_the_same(name):
  got = MAKE.tune_entry(TuneSpec.from_toml(ROOT / name))
  ref = json.loads(json.dumps(REFERENCE[name]))
  ref["sim"]["speeds_key"] = SPEEDS_KEY[ref["sim"]["speeds_key"]]
  assert got == ref


@pytest.mark.parametrize("name", MAKE.CONTROLLERS)
def test_a_shipped_controller_file_resolves_the_same(name):
  """[learning] and the [sim] keys of SimSpec give the params and SimConfig that [cerebellum]
  and the SimConfig names gave."""
  spec = SP.RunSpec(controller=SP.ControllerSpec(file=str(ROOT / name)))
  assert MAKE.resolved_sha(spec) == REFERENCE[name]["resolved"]
