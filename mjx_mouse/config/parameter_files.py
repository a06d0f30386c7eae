"""The controller and muscle parameter files: their one schema and its checks.

A controller file (``models/controller.toml`` and the other ``models/controller_*.toml``, the
files ``mjx-mouse tune`` writes) has the tables ``[cpg]`` and ``[weights]`` (one row of 4 pulse
weights F, E1, E2, E3 per muscle of the muscle file's ``order``), and optionally
``[learning]`` (the learning rule, with the keys of ``spec.LearningSpec``, and ``y0``),
``[knobs]``, ``[sim]`` (the keys of ``spec.SimSpec``, checked by ``SimSpec.from_file_table``) and
``[tuned]`` (what the tuning recorded, free-form). A muscle file (``models/muscles.toml``) has
``order``, one table per muscle in it and ``[shared]``. Every key has a type, a shape and a
bound (:mod:`mjx_mouse.config.bounds`; keys without one need only be finite): :data:`CONTROLLER`,
:data:`MUSCLE` and :data:`SHARED` list them.

Each check raises one :class:`ConfigError` line ``"FILE: KEY = VALUE: ALLOWED"`` (unknown keys
and tables with the nearest allowed name), before anything is compiled. Anything a file passes
here loads (``core.params.load_controller``, ``load_knobs``, ``core.muscles.load_params``).
JAX-free (it runs whenever a spec is built): the core's names these files use are repeated here (JOINTS, the knobs),
and tests/test_bad_input.py checks that they match.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from mjx_mouse.config import bounds as B
from mjx_mouse.config import learning as L
from mjx_mouse.config.errors import ConfigError, unknown

JOINTS = ("hip", "knee", "ankle")      # core.muscles.JOINTS
DIRECTIONS = ("cw", "ccw")             # clockwise: s = +1
KNOBS = ("flexion_duration", "e1_onset")  # core.cpg.LegOffsets fields


@dataclasses.dataclass(frozen=True)
class Key:
  """One key: ``kind`` "number", "numbers" (a list), "per_leg" (a number or a list of 2, left
  and right), "bool" or "names" (a list of distinct ``choices``); ``length`` of a list (an int,
  or the name of the key in the same table whose list it matches); ``bound`` a bounds name
  (None: finite only)."""
  kind: str
  length: int | str | None = None
  bound: str | None = None
  required: bool = True
  choices: tuple = ()

  def allowed(self, table: dict | None = None) -> str:
    """What is allowed, in words."""
    what = {"bool": "true or false", "per_leg": "a number or a list of 2 (left, right)"}.get(
        self.kind)
    if what is None:
      n = self.length if not isinstance(self.length, str) else (
          len(table[self.length]) if table and isinstance(table.get(self.length), list) else
          f"as many as {self.length}")
      what = ("a number" if self.kind == "number" else
              f"a list of {n} numbers" if self.kind == "numbers" else
              f"a list of {n} names from {list(self.choices)}" if self.length else
              f"a non-empty list of distinct names from {list(self.choices)}")
    if self.bound is not None:
      what += f", each {B.bound(self.bound).allowed()}" if self.kind != "number" else (
          f" {B.bound(self.bound).allowed()}")
    return what


_RULE = {k: Key("bool", required=False) if bound == "bool" else
         Key("number", bound=bound, required=False)
         for k, (_, bound, *_) in {**L.SHAPE_KEYS, **L.OTHER_KEYS}.items()}

CONTROLLER: dict[str, dict[str, Key] | None] = {
    "cpg": {"omega": Key("number", bound="cpg.omega"),
            "k_phi": Key("number", bound="cpg.k_phi"),
            "onset": Key("numbers", 4),
            "duration": Key("numbers", 4, bound="cpg.duration"),
            "hip_threshold": Key("number", bound="cpg.hip_threshold"),
            "reset_phase": Key("number"),
            "reset_window": Key("numbers", 2),
            "edge_width": Key("number", bound="cpg.edge_width"),
            "stance_hold": Key("bool", required=False)},
    "weights": None,     # a row of 4 numbers per muscle (muscle_weights)
    "learning": {**_RULE, "y0": Key("per_leg", bound="cerebellum.y0", required=False)},
    "knobs": {k: Key("per_leg", required=False) for k in KNOBS},
    "sim": None,         # spec.SimSpec.from_file_table
    "tuned": None,       # free-form: what `mjx-mouse tune` recorded
}
CONTROLLER_REQUIRED = ("cpg", "weights")
WEIGHTS_ROW = Key("numbers", 4)  # F, E1, E2, E3

MUSCLE: dict[str, Key] = {
    "f_max": Key("number", bound="muscle.f_max"),
    "l_opt": Key("number", bound="muscle.l_opt"),
    "l_slack": Key("number", bound="muscle.l_slack"),
    "v_max": Key("number", bound="muscle.v_max"),
    "rho": Key("number", bound="muscle.rho"),
    "joints": Key("names", choices=JOINTS),
    "r0": Key("numbers", "joints", bound="muscle.r0"),
    "theta_ref_deg": Key("numbers", "joints", bound="muscle.theta_deg"),
    "theta_max_deg": Key("numbers", "joints", bound="muscle.theta_deg"),
    "direction": Key("names", "joints", choices=DIRECTIONS),
}
SHARED: dict[str, Key] = {
    k: Key("number", bound=f"muscle.{k}", required=k != "arm_shape")
    for k in ("tau_act", "s_min", "w", "c", "n_ecc", "k_curv", "eps_ref", "arm_shape")}


def _fail(where: str, key: str, value, allowed: str):
  raise ConfigError(f"{where}: {key} = {value!r}: {allowed}")


def read(path: str | Path) -> dict:
  """The parsed TOML of a parameter file; ConfigError if it is no file or not TOML."""
  path = Path(path)
  if not path.is_file():
    raise ConfigError(f"{path}: no such file")
  try:
    return tomllib.loads(path.read_text())
  except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
    raise ConfigError(f"{path}: not valid TOML ({e})") from None


def _is_number(v) -> bool:
  return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_value(where: str, key: str, v, spec: Key, table: dict | None = None) -> None:
  """One value against its :class:`Key` (``table``: the value's table, for list lengths)."""
  bad = lambda: _fail(where, key, v, f"must be {spec.allowed(table)}")
  if spec.kind == "bool":
    return None if isinstance(v, bool) else bad()
  if spec.kind == "number" or (spec.kind == "per_leg" and not isinstance(v, list)):
    items = [v]
  else:
    n = 2 if spec.kind == "per_leg" else (
        len(table[spec.length]) if isinstance(spec.length, str) else spec.length)
    if not (isinstance(v, list) and (n is None or len(v) == n)):
      bad()
    items = v
  if spec.kind == "names":
    distinct = spec.length is not None or 0 < len(items) == len(set(items))
    return None if distinct and all(x in spec.choices for x in items) else bad()
  if not all(_is_number(x) for x in items):
    bad()
  if spec.bound is not None:
    B.check(spec.bound, v, f"{where}: {key}", ConfigError)
  elif not all(math.isfinite(x) for x in items):
    _fail(where, key, v, "must be finite" if spec.kind == "number" else "each must be finite")


def check_table(where: str, name: str, table, schema: dict[str, Key]) -> None:
  """A table of keys: a table, known keys only, each required one present, every value."""
  if not isinstance(table, dict):
    _fail(where, name, table, "must be a table [" + name + "]")
  for k in table:
    if k not in schema:
      _fail(where, f"{name}.{k}", table[k], unknown("key", k, schema))
  for k, spec in schema.items():
    if k not in table:
      if spec.required:
        raise ConfigError(f"{where}: {name}.{k}: missing (required: {spec.allowed(table)})")
      continue
    if isinstance(spec.length, str) and not isinstance(table.get(spec.length), list):
      continue  # its length key is refused itself
    check_value(where, f"{name}.{k}", table[k], spec, table)


def _tables(where: str, raw: dict, allowed, required, what: str) -> None:
  """Known tables (and no loose keys), the required ones present; an empty file said so."""
  needed = ", ".join(f"[{t}]" if t != "order" else t for t in required)
  if not raw:
    raise ConfigError(f"{where}: the file is empty; a {what} file needs {needed}")
  for t, v in raw.items():
    if t not in allowed:
      table = isinstance(v, dict)
      _fail(where, t, "[table]" if table else v, unknown("table" if table else "key", t, allowed, old=t))
  for t in required:
    if t not in raw:
      raise ConfigError(f"{where}: [{t}]: missing table (required: {needed})")


def check_muscles(path: str | Path) -> tuple[str, ...]:
  """Checks a muscle file against :data:`MUSCLE` and :data:`SHARED`; returns its muscle order."""
  where = str(path)
  raw = read(path)
  order = raw.get("order")
  names_ok = (isinstance(order, list) and len(order) > 0 and
              all(isinstance(n, str) for n in order) and len(set(order)) == len(order))
  if raw and "order" in raw and not names_ok:
    _fail(where, "order", order, "must be a non-empty list of distinct muscle names")
  names = tuple(order) if names_ok else ()
  _tables(where, raw, {"order", "shared", *names}, ("order", *names, "shared"), "muscle")
  for n in names:
    check_table(where, n, raw[n], MUSCLE)
  check_table(where, "shared", raw["shared"], SHARED)
  return names


def check_controller(path: str | Path, muscle_names: tuple[str, ...]) -> dict:
  """Checks a controller file against :data:`CONTROLLER` (``[weights]``: one row per muscle of
  ``muscle_names``, none else); returns its ``[sim]`` table, for ``spec.SimSpec`` to check."""
  where = str(path)
  raw = read(path)
  _tables(where, raw, CONTROLLER, CONTROLLER_REQUIRED, "controller")
  for t, schema in CONTROLLER.items():
    if t in raw and schema is not None:
      check_table(where, t, raw[t], schema)
  check_table(where, "weights", raw["weights"], {n: WEIGHTS_ROW for n in muscle_names})
  for t in ("sim", "tuned"):
    if not isinstance(raw.get(t, {}), dict):
      _fail(where, t, raw[t], f"must be a table [{t}]")
  c = raw["cpg"]
  lo, hi = c["reset_window"]
  if c.get("stance_hold", False) and not (0.0 <= lo < hi < 2 * math.pi
                                          and not lo <= c["reset_phase"] <= hi):
    _fail(where, "cpg.reset_window", c["reset_window"], "with stance_hold = true: 0 <= "
          "reset_window[0] < reset_window[1] < 2 pi and reset_phase = "
          f"{c['reset_phase']!r} outside the window")
  return raw.get("sim", {})
