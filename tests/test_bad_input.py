"""The bad-input table of the controller and muscle files: for every way a user hands one in
(``run --controller``, ``run --muscles``, a sweep's ``[controller] file``, a tune config's
``[controller] file``) an unknown key or table, an empty file, NaN, a value out of bounds and a
wrong type are refused with exit status 2 and one line on stderr naming the file, the key, the
value and what is allowed, before anything is compiled. And the schema
(config/parameter_files.py) is the loaders' own: every shipped file passes it, and the names it
repeats from the core match."""

import re

import pytest

from mjx_mouse.config import bounds as B, parameter_files as PF, spec as SP
from mjx_mouse.config.errors import ConfigError, unknown
from mjx_mouse.core import cerebellum, cpg, muscles, params as P
from mjx_mouse.paths import CONFIGS_DIR, CONTROLLERS_DIR, MODELS_DIR

from conftest import refused, sweep_config

CONTROLLER = (MODELS_DIR / "controller.toml").read_text()
MUSCLES = (MODELS_DIR / "muscles.toml").read_text()

# (kind, old text, new text, needle after "FILE: "): one edit of models/controller.toml each
CONTROLLER_CASES = [
    ("unknown-key", "k_phi = 7.5", "k_phi = 7.5\nomegaa = 19.0",
     "cpg.omegaa = 19.0: unknown key (did you mean 'omega'?); allowed: ["),
    ("unknown-table", "[knobs]", "[knob]",
     "knob = '[table]': unknown table (did you mean 'knobs'?); allowed: ["),
    ("unknown-muscle", "PMA = [", "PMAA = [",
     "weights.PMAA = [0.488802, 0.152704, -0.0317537, -0.0210789]: unknown key (did you mean "
     "'PMA'?); allowed: ['CF', 'LG', 'PMA', 'POP', 'RF', 'SM', 'SOL', 'TA']"),
    ("unknown-sim-key", "muscle_substeps = 8", "muscle_substeps = 8\nsubsteps = 4",
     "sim.substeps = 4: unknown key (did you mean 'muscle_substeps'?); allowed: ["),
    ("empty", None, "",
     "the file is empty; a controller file needs [cpg], [weights]"),
    ("missing-key", "k_phi = 7.5\n", "",
     "cpg.k_phi: missing (required: a number >= 0 and <= 200 rad/s)"),
    ("nan", "omega = 18.5025", "omega = nan", "cpg.omega = nan: must be >= 0.001 and <= 200 rad/s"),
    ("inf", "alpha = 0.4", "alpha = inf", "learning.alpha = inf: must be >= 0 and <= 100 rad/s"),
    ("out-of-bounds", "omega = 18.5025", "omega = -5",
     "cpg.omega = -5: must be >= 0.001 and <= 200 rad/s"),
    ("out-of-bounds-list", "duration = [1.87172,", "duration = [-1.87172,",
     "cpg.duration = [-1.87172, 0.780302, 2.31299, 2.20495]: must be >= 0 and <= 6.28319 rad"),
    ("out-of-bounds-sim", "muscle_substeps = 8", "muscle_substeps = 0",
     "sim.muscle_substeps = 0: must be an integer >= 1 and <= 64"),
    ("wrong-type", "omega = 18.5025", 'omega = "fast"',
     "cpg.omega = 'fast': must be a number >= 0.001 and <= 200 rad/s"),
    ("wrong-type-bool", "signed_ds = true", "signed_ds = 1",
     "learning.signed_ds = 1: must be true or false"),
    ("old-table", "[learning]", "[cerebellum]",
     "cerebellum = '[table]': unknown table (did you mean 'learning'?); allowed: ["),
    ("old-sim-key", "contact_threshold_m = ", "contact_threshold = ",
     "sim.contact_threshold = 1e-05: unknown key (did you mean 'contact_threshold_m'?); allowed: ["),
    ("wrong-length", "onset = [0.168406, 1.52063, 3.06108, 4.24251]", "onset = [0.168406, 1.52063]",
     "cpg.onset = [0.168406, 1.52063]: must be a list of 4 numbers"),
    ("stance-hold-window", "stance_hold = false", "stance_hold = true",
     "cpg.reset_window = [4, 6.2832]: with stance_hold = true: 0 <= reset_window[0] < "
     "reset_window[1] < 2 pi"),
]
# the same for models/muscles.toml (given with run --muscles)
MUSCLE_CASES = [
    ("unknown-key", "f_max = 1.338", "f_max = 1.338\nfmax = 1.0",
     "PMA.fmax = 1.0: unknown key (did you mean 'f_max'?); allowed: ["),
    ("unknown-table", "[shared]", "[share]",
     "share = '[table]': unknown table (did you mean 'shared'?); allowed: ["),
    ("empty", None, "", "the file is empty; a muscle file needs order, [shared]"),
    ("missing-table", '"SOL", "LG"]', '"SOL", "LG", "GM"]',
     "[GM]: missing table (required: order, [PMA], [CF], [SM], [POP], [RF], [TA], [SOL], [LG], "
     "[GM], [shared])"),
    ("nan", "tau_act = 0.01", "tau_act = nan", "shared.tau_act = nan: must be a finite number > 0 s"),
    ("out-of-bounds", "f_max = 1.338", "f_max = -1", "PMA.f_max = -1: must be >= 0 and <= 100 N"),
    ("out-of-bounds-length", "l_opt = 0.00697", "l_opt = 0.0",
     "PMA.l_opt = 0.0: must be a finite number > 0 m"),
    ("wrong-type", "rho = 0.728", 'rho = "0.728"', "PMA.rho = '0.728': must be a number > 0 and <= 1"),
    ("wrong-length", "r0 = [0.00558936, 0.00574158]", "r0 = [0.00558936]",
     "SM.r0 = [0.00558936]: must be a list of 2 numbers, each a finite number > 0 m"),
    ("wrong-joint", 'joints = ["hip"]', 'joints = ["hips"]',
     "PMA.joints = ['hips']: must be a non-empty list of distinct names from ['hip', 'knee', "
     "'ankle']"),
]


def _edit(text: str, old: str | None, new: str) -> str:
  """``text`` with the first ``old`` outside a comment replaced by ``new`` (a header's
  ``# alpha = 0.4`` is not the value ``alpha = 0.4``)."""
  if old is None:
    return new
  for m in re.finditer(re.escape(old), text):
    if "#" not in text[text.rfind("\n", 0, m.start()) + 1:m.start()]:
      return text[:m.start()] + new + text[m.end():]
  raise AssertionError(f"{old!r} is not in the file outside a comment")


def _tune_config(d, controller) -> str:
  """configs/tune_gait.toml with its [controller] file = ``controller`` (absolute)."""
  text = (CONFIGS_DIR / "tune_gait.toml").read_text()
  text = re.sub(r'(?m)^file = "[^"]*"', f'file = "{controller}"', text)
  p = d / "tune.toml"
  p.write_text(text.replace('output = "runs/tune_gait"', f'output = "{d / "tune_out"}"'))
  return str(p)


def _sweep_config(d, controller) -> str:
  """The small sweep of conftest with its [controller] file = ``controller``."""
  return str(sweep_config(d, "sweep_out", **{"[fixed]": f'[controller]\nfile = "{controller}"'
                                                        '\n[fixed]'}))


# how a user hands the file in: argv of mjx-mouse for a directory d and the file
ENTRY = {
    "run-controller": lambda d, f: ["run", "--controller", f, "--out", str(d / "run")],
    "sweep-controller": lambda d, f: ["sweep", _sweep_config(d, f)],
    "tune-controller": lambda d, f: ["tune", _tune_config(d, f)],
}




@pytest.mark.parametrize("entry", list(ENTRY))
@pytest.mark.parametrize("kind, old, new, needle", CONTROLLER_CASES,
                         ids=[c[0] for c in CONTROLLER_CASES])
def test_bad_controller_file_is_one_line(entry, kind, old, new, needle, tmp_path, capsys):
  bad = tmp_path / "bad_controller.toml"
  bad.write_text(_edit(CONTROLLER, old, new))
  line = refused(ENTRY[entry](tmp_path, str(bad)), capsys)
  assert f"{bad}: {needle}" in line, line
  assert not (tmp_path / "run").exists() and not (tmp_path / "sweep_out").exists()


@pytest.mark.parametrize("kind, old, new, needle", MUSCLE_CASES, ids=[c[0] for c in MUSCLE_CASES])
def test_bad_muscle_file_is_one_line(kind, old, new, needle, tmp_path, capsys):
  bad = tmp_path / "bad_muscles.toml"
  bad.write_text(_edit(MUSCLES, old, new))
  line = refused(["run", "--muscles", str(bad), "--out", str(tmp_path / "run")], capsys)
  assert f"{bad}: {needle}" in line, line
  assert not (tmp_path / "run").exists()


def test_controller_weights_follow_the_muscle_file(tmp_path, capsys):
  """[weights] needs a row for each muscle of the muscle file in use, and none else."""
  fewer = tmp_path / "muscles.toml"
  text = MUSCLES.replace('"SOL", "LG"]', '"SOL"]')
  fewer.write_text(text[:text.index("[LG]")] + text[text.index("# Constants shared"):])
  with pytest.raises(ConfigError, match=r"weights\.LG = \[.*\]: unknown key"):
    SP.ControllerSpec(muscles=str(fewer))
  line = refused(["run", "--muscles", str(fewer), "--out", str(tmp_path / "run")], capsys)
  assert "controller.toml: weights.LG = [" in line


def test_invalid_toml_names_the_file(tmp_path, capsys):
  bad = tmp_path / "bad.toml"
  bad.write_text("[cpg]\nomega = = 1\n")
  line = refused(["run", "--controller", str(bad)], capsys)
  assert f"error: {bad}: not valid TOML (" in line


def test_every_shipped_parameter_file_passes_and_loads():
  """models/controller.toml, models/controllers/*.toml and models/muscles.toml pass the schema, and what passes loads."""
  files = [MODELS_DIR / "controller.toml", *sorted(CONTROLLERS_DIR.glob("*.toml"))]
  assert len(files) >= 5
  names = PF.check_muscles(MODELS_DIR / "muscles.toml")
  assert names == muscles.load_params(MODELS_DIR / "muscles.toml")[1]
  for f in files:
    PF.check_controller(f, names)
    SP.ControllerSpec(file=str(f))
    P.default_params(controller_file=f)


def test_the_schema_repeats_the_core_names():
  """The names the JAX-free schema repeats from the core are the core's."""
  assert PF.JOINTS == muscles.JOINTS
  assert PF.KNOBS == cpg.LegOffsets._fields
  cb = PF.CONTROLLER["learning"]
  # every [learning] key load_controller reads, and every CerebellumParams leaf set by one
  assert set(cb) == {"alpha", "enabled", "y_max", "signed_ds", "e_max", "y0", *P.RULE_NEUTRAL}
  leaves = set(cerebellum.CerebellumParams._fields)
  assert {"signed" if k == "signed_ds" else k for k in cb} == leaves
  assert set(PF.CONTROLLER["cpg"]) == set(cpg.CpgParams._fields) - {"weights"}
  assert set(PF.MUSCLE) | set(PF.SHARED) >= (set(muscles.MuscleParams._fields)
                                            - {"crosses", "sign", "theta_ref", "theta_max"})


def test_every_bound_of_the_schema_is_in_the_bounds_table():
  keys = [*PF.CONTROLLER["cpg"].values(), *PF.CONTROLLER["learning"].values(),
          *PF.MUSCLE.values(), *PF.SHARED.values()]
  for k in keys:
    if k.bound is not None:
      B.bound(k.bound)  # KeyError if not
  assert all(b.doc for b in B.PARAMETER_FILES.values())


def test_nearest_name_hint():
  assert unknown("key", "omegaa", ["omega", "k_phi"]) == (
      "unknown key (did you mean 'omega'?); allowed: ['k_phi', 'omega']")
  assert unknown("key", "zzz", ["omega"]) == "unknown key; allowed: ['omega']"


def test_a_file_is_checked_again_after_it_changed(tmp_path):
  f = tmp_path / "c.toml"
  f.write_text(CONTROLLER)
  SP.ControllerSpec(file=str(f))
  f.write_text(CONTROLLER.replace("omega = 18.5025", "omega = 1e6"))
  with pytest.raises(ConfigError, match=r"cpg\.omega = 1000000\.0: must be"):
    SP.ControllerSpec(file=str(f))
