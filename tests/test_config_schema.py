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

from mjx_mouse import cli, experiment as X, sweep as S
from mjx_mouse.config import schema, spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.config.sweep_file import axes_of
from mjx_mouse.tuning import TuneSpec

from conftest import SWEEP_CONFIG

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


# the tune files as the schema change converted them (files written or changed in content later
# have no "before": the problems from the default controller, the two demonstrations)
@pytest.mark.parametrize("name", [n for n in MAKE.TUNES if n in REFERENCE])
def test_a_shipped_tune_problem_is_the_same(name):
  got = MAKE.tune_entry(TuneSpec.from_toml(ROOT / name))
  ref = json.loads(json.dumps(REFERENCE[name]))
  ref["sim"]["speeds_key"] = SPEEDS_KEY[ref["sim"]["speeds_key"]]
  assert got == ref


# the controller files of the schema change (files written later have no reference)
@pytest.mark.parametrize("name", [n for n in MAKE.CONTROLLERS if n in REFERENCE])
def test_a_shipped_controller_file_resolves_the_same(name):
  """[learning] and the [sim] keys of SimSpec give the params and SimConfig that [cerebellum]
  and the SimConfig names gave."""
  spec = SP.RunSpec(controller=SP.ControllerSpec(file=str(ROOT / name)))
  assert MAKE.resolved_sha(spec) == REFERENCE[name]["resolved"]


def test_the_reference_sees_a_newer_field_away_from_its_old_value():
  """make_config_reference leaves out spec fields and leaves the reference's commit lacks only at
  the value that reproduces it (protocol.split_speeds: the slow belt at the base speed)."""
  base = SP.RunSpec(protocol=SP.ProtocolSpec(ratio=2.0, t_split_s=1.0, t_post_s=2.0))
  mean = base.replace(protocol__split_speeds="mean_at_base")
  assert MAKE.resolved_sha(mean) != MAKE.resolved_sha(base)
  assert MAKE.spec_dict(mean)["protocol"]["split_speeds"] == "mean_at_base"
  assert "split_speeds" not in MAKE.spec_dict(base)["protocol"]


def test_every_shared_key_is_documented_and_the_page_holds_the_tables():
  """schema.DOCS names every field of every shared table, in the dataclass's order, and
  docs/configs.md's "Shared tables" section is ``schema.markdown()`` verbatim (regenerate it
  when a field changes)."""
  assert tuple(schema.DOCS) == schema.SHARED
  for table in schema.SHARED:
    assert tuple(schema.DOCS[table]) == schema.fields(table), table
  assert schema.markdown() in (ROOT / "docs" / "configs.md").read_text()


def _kind_file(tmp_path, kind: str, old: str, new: str) -> list[str]:
  """argv of mjx-mouse for a shipped file of ``kind`` with ``old`` replaced by ``new``."""
  if kind == "sweep":
    text = SWEEP_CONFIG.format(out=tmp_path / "out")
  elif kind == "experiment":
    text = (ROOT / "configs" / "paper.toml").read_text()
  else:
    text = (ROOT / "configs" / "tune_gait.toml").read_text().replace(
        "../models/", f"{ROOT / 'models'}/")
  assert old in text, old
  p = tmp_path / f"{kind}.toml"
  p.write_text(text.replace(old, new, 1))
  return {"sweep": ["sweep", "--dry-run", str(p)], "experiment": ["experiment", "--config", str(p)],
          "tune": ["tune", str(p)]}[kind]


# (kind, old, new, needle): an old table, a moved key, a wrong type and a bound, per file kind
BAD = [
    ("sweep", "[fixed]", "[cerebellum]\nalpha = 0.4\n[fixed]",
     "[cerebellum]: unknown table (did you mean 'learning'?)"),
    ("sweep", "[fixed]", "[sim]\nx64 = true\n[fixed]",
     "sim.x64 = True: unknown key (did you mean 'model.x64'?)"),
    ("sweep", "[fixed]", "[sim]\nmax_strides = \"many\"\n[fixed]",
     "sim.max_strides = 'many': must be an integer"),
    ("sweep", "[fixed]", "[learning]\ny_max = 20.0\n[fixed]",
     "learning.y_max = 20.0: must be > 0 and <= 10 rad"),
    ("sweep", 'fast_side = "right"', 'fast_side = "right"\nsplit_speeds = "mean"',
     "protocol.split_speeds = 'mean': one of ['slow_at_base', 'mean_at_base']"),
    ("experiment", 'fast_side = "right"', 'fast_side = "right"\nsplit_speeds = "mean_at_base"',
     "protocol.split_speeds = 'mean_at_base': not used by an experiment file"),
    ("experiment", "[learning]", "[cerebellum]",
     "[cerebellum]: unknown table (did you mean 'learning'?)"),
    ("experiment", "cerebellum = [false, true]", "cerebellum = [false, true]\nseeds = 3",
     "runs.seeds = 3: unknown key (did you mean 'individuals.n'?)"),
    ("experiment", "signed_ds = true", 'signed_ds = "yes"',
     "learning.signed_ds = 'yes': must be true or false"),
    ("experiment", "duration_s = 50.0", "duration_s = 5000.0",
     "protocol.duration_s = 5000.0: must be > 0 and <= 1800 s"),
    ("tune", "[target_weights]", "[weights]",
     "[weights]: unknown table (did you mean 'target_weights'?)"),
    ("tune", "checkpoint = true", "checkpoint = true\nduration_s = 2.0",
     "sim.duration_s = 2.0: unknown key (did you mean 'protocol.duration_s'?)"),
    ("tune", "checkpoint = true", 'checkpoint = "yes"', "sim.checkpoint = 'yes': must be true "
     "or false"),
    ("tune", "base_speed_m_per_min = 6.0", "base_speed_m_per_min = 600.0",
     "protocol.base_speed_m_per_min = 600.0: must be > 0 and <= 120 m/min"),
]


@pytest.mark.parametrize("kind, old, new, needle", BAD, ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD)])
def test_bad_input_in_each_kind_of_file_is_one_line(tmp_path, capsys, kind, old, new, needle):
  argv = _kind_file(tmp_path, kind, old, new)
  assert cli.main(argv) == cli.EXIT_USAGE
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "Traceback" not in err, err
  path = argv[-1] if kind != "experiment" else argv[2]
  assert err.startswith(f"mjx-mouse {kind}: error: {path}: "), err
  assert needle in err, err


def test_individuals_of_a_sweep_are_its_last_axis(tmp_path):
  """``[individuals] n`` / ``seeds`` of a sweep is the axis ``seed`` (the last, fastest), with
  its ``sd`` the jitter; given as well as an axis ``seed`` it is refused."""
  p = tmp_path / "s.toml"
  base = SWEEP_CONFIG.format(out=tmp_path / "out")
  p.write_text(base + "\n[individuals]\nn = 2\nsd = 0.05\n")
  cfg = S.load_config(p)
  assert list(cfg.axes) == ["protocol.ratio", "cerebellum.alpha", "seed"]
  assert cfg.axes["seed"] == (1, 2) and cfg.spec.individual_sd == 0.05
  p.write_text(base + "\n[individuals]\nseeds = [3, 7]\n")
  assert S.load_config(p).axes["seed"] == (3, 7)
  p.write_text(base + "seed = { list = [1] }\n[individuals]\nn = 2\n")
  with pytest.raises(ConfigError, match="the seeds are given twice"):
    S.load_config(p)
  p.write_text(base + "\n[individuals]\nn = 2\nseeds = [1, 2]\n")
  with pytest.raises(ConfigError, match="give one of individuals.n"):
    S.load_config(p)


def test_the_axes_stored_with_a_sweep_are_its_grid(tmp_path):
  """``axes_of`` the stored config text (what results.load and render read back) gives the
  loaded grid, the [individuals] seed axis included (an experiment's out/sweep.toml)."""
  cfg = X.sweep_config(X.load_config(ROOT / "configs" / "paper.toml"), tmp_path)
  got = axes_of(cfg.text, list(cfg.axes))
  assert {k: tuple(v) for k, v in got.items()} == dict(cfg.axes)
  assert list(got) == ["protocol.ratio", "cerebellum.enabled", "seed"]
