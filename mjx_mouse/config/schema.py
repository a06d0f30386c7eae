"""The one schema of the config files (sweep, experiment, tune): their shared tables as a
:class:`~mjx_mouse.config.spec.RunSpec`, and the check of every table name and key.

Shared tables, one per part of the run specification, keyed by its dataclass's field names
(so that the allowed keys are the fields; there is no second list):

- ``[model]`` = :class:`ModelSpec`, ``[protocol]`` = :class:`ProtocolSpec`,
  ``[controller]`` = :class:`ControllerSpec`, ``[learning]`` = :class:`LearningSpec`,
  ``[sim]`` = :class:`SimSpec`; each value is checked once, by the part's ``__post_init__``
  (against ``config.bounds``).
- ``[individuals]``: ``n`` (seeds 1..n) or ``seeds`` (a list), and ``sd`` (the parameter
  jitter of each, ``RunSpec.individual_sd``).

A command adds its own tables (sweep ``[sweep] [fixed] [axes]``; experiment ``[runs]``; tune
``[tune] [free] [perturb] [targets] [target_weights] [scales] [success]``) and may use only
some keys of a shared table. File names (``model.file``, ``controller.file``,
``controller.muscles``) are relative to the config's folder. Every error is one
:class:`ConfigError` line ``FILE: KEY = VALUE: what is allowed``; a name of an older schema
gets its new name (``errors.RENAMED``, shared with the controller files).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from mjx_mouse.config import bounds as B
from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import RENAMED, ConfigError, check_file, unknown
from mjx_mouse.config.tables import check, check_tables, read_toml

# table -> the part of RunSpec it sets
PARTS = {"model": SP.ModelSpec, "protocol": SP.ProtocolSpec, "controller": SP.ControllerSpec,
         "learning": SP.LearningSpec, "sim": SP.SimSpec}
INDIVIDUALS = ("n", "seeds", "sd")  # how many (seeds 1..n) or which seeds; their jitter
SHARED = (*PARTS, "individuals")
FILES = {"model": ("file",), "controller": ("file", "muscles")}  # relative to the config


def fields(table: str) -> tuple[str, ...]:
  """The keys of a shared table, in their dataclass's order."""
  if table == "individuals":
    return INDIVIDUALS
  return tuple(f.name for f in dataclasses.fields(PARTS[table]))


def _renamed(name: str, allowed: dict) -> str | None:
  """The new name of an old table or ``table.key``, if it is allowed here."""
  new = RENAMED.get(name)
  if new is None:
    return None
  table, _, key = new.partition(".")
  keys = allowed.get(table, ())
  return new if table in allowed and (not key or keys is None or key in keys) else None


def _unknown(what: str, name: str, choices, allowed: dict) -> str:
  new = _renamed(name, allowed)
  if new is not None:
    return f"unknown {what} (did you mean {new!r}?); allowed: {sorted(choices)}"
  return unknown(what, name.rpartition(".")[2], choices)


def check_names(raw: dict, path, allowed: dict, kind: str) -> None:
  """Every table of ``raw`` in ``allowed`` (table -> its keys, None: free-form) and every key
  of a keyed table among them; a shared table's field that ``allowed`` leaves out is refused
  as not used by this ``kind`` of file."""
  for table, got in raw.items():
    if table not in allowed:
      raise ConfigError(f"{path}: [{table}]: " + _unknown("table", table, allowed, allowed))
    check(isinstance(got, dict), f"{path}: {table}", got, "must be a table")
    keys = allowed[table]
    if keys is None:
      continue
    for k, v in got.items():
      if k in keys:
        continue
      if table in SHARED and k in fields(table):
        article = "an" if kind[0] in "aeiou" else "a"
        raise ConfigError(f"{path}: {table}.{k} = {v!r}: not used by {article} {kind} file; "
                          f"allowed here: {sorted(keys)}")
      raise ConfigError(f"{path}: {table}.{k} = {v!r}: "
                        + _unknown("key", f"{table}.{k}", keys, allowed))


def shared(used: dict | None = None) -> dict:
  """The shared tables and their keys (``used``: table -> the keys a command uses, or None
  for all of a table's fields; tables left out of ``used`` are not allowed)."""
  used = {t: None for t in SHARED} if used is None else used
  return {t: tuple(fields(t) if keys is None else keys) for t, keys in used.items()}


def read(path, own: dict, used: dict | None = None, *, kind: str,
         optional: set = frozenset(), required: tuple = ()) -> tuple[dict, str]:
  """(tables, text) of the config ``path``: names checked (:func:`check_names`) against the
  shared tables (``used``, see :func:`shared`) and the command's ``own`` tables (as
  ``tables.check_tables`` types them, ``optional`` their optional keys); the tables in
  ``required`` must be there."""
  raw, text = read_toml(path)
  allowed = {**shared(used), **{t: (None if s is None else tuple(s)) for t, s in own.items()}}
  check_names(raw, path, allowed, kind)
  for t in required:
    check(t in raw, f"{path}: [{t}]", None, "required table")
  try:
    check_tables({t: v for t, v in raw.items() if t in own}, own, optional)
  except ConfigError as e:
    raise ConfigError(f"{path}: {e}") from None
  return raw, text


def _file(path, table: str, key: str, v) -> str:
  """A file name of the config ``path`` made absolute (relative: to the config's folder)."""
  check(isinstance(v, str), f"{path}: {table}.{key}", v, "must be a file name (a string)")
  f = Path(v).expanduser()
  f = f if f.is_absolute() else Path(path).resolve().parent / f
  check_file(f"{path}: {table}.{key}", f, ConfigError, given=v)
  return str(f.resolve())


def part(raw: dict, table: str, path, defaults: dict | None = None):
  """The part of RunSpec the table ``table`` of the config ``path`` gives (``defaults``
  under the file's keys; file names made absolute), checked by its ``__post_init__``."""
  got = {**(defaults or {}), **raw.get(table, {})}
  for k in FILES.get(table, ()):
    if got.get(k) is not None and k in raw.get(table, {}):
      got[k] = _file(path, table, k, got[k])
  try:
    return PARTS[table](**got)
  except ConfigError as e:
    text = str(e)
    raise ConfigError(text if text.startswith(str(path)) else f"{path}: {text}") from None


def individuals(raw: dict, path) -> tuple[list[int] | None, float]:
  """(seeds or None, sd) of the ``[individuals]`` table: ``n`` gives seeds 1..n, ``seeds``
  the list; at most one of them."""
  t = raw.get("individuals", {})
  check(not ("n" in t and "seeds" in t), f"{path}: individuals.seeds", t.get("seeds"),
        "give one of individuals.n (seeds 1..n) and individuals.seeds (a list)")
  seeds = None
  if "n" in t:
    B.check("seeds", t["n"], f"{path}: individuals.n", ConfigError)
    seeds = list(range(1, t["n"] + 1))
  if "seeds" in t:
    v = t["seeds"]
    check(isinstance(v, list) and len(v) > 0, f"{path}: individuals.seeds", v,
          "must be a non-empty list of integers")
    for s in v:
      B.check("seed", s, f"{path}: individuals.seeds", ConfigError)
    check(len(set(v)) == len(v), f"{path}: individuals.seeds", v, "seeds must be distinct")
    seeds = list(v)
  sd = t.get("sd", 0.0)
  B.check("individual_sd", sd, f"{path}: individuals.sd", ConfigError)
  return seeds, float(sd)


def run_spec(raw: dict, path, defaults: dict | None = None, **rest) -> SP.RunSpec:
  """The RunSpec of a config's shared tables (``defaults``: table -> values under the file's;
  ``rest``: RunSpec fields, e.g. ``fixed``)."""
  defaults = defaults or {}
  parts = {t: part(raw, t, path, defaults.get(t)) for t in PARTS}
  _, sd = individuals(raw, path)
  return SP.RunSpec(**parts, individual_sd=sd, **rest)


def require(raw: dict, path, table: str, keys) -> None:
  """Each of ``keys`` is given in the table ``table`` of the config ``path``."""
  for k in keys:
    check(k in raw[table], f"{path}: {table}.{k}", None, "required")


def check_split(p: SP.ProtocolSpec, path) -> None:
  """A protocol with a split window: ``0 <= t_split_s < t_post_s <= duration_s``."""
  check(0 <= p.t_split_s < p.t_post_s <= p.duration_s, f"{path}: protocol.t_split_s / t_post_s",
        (p.t_split_s, p.t_post_s), f"need 0 <= t_split_s < t_post_s <= duration_s = "
        f"{p.duration_s}")


# What each key of the shared tables means: (allowed, default where the field's own default is
# None, meaning); a bound's name (config/bounds.py) as allowed gives its text. The checks are
# the parts' __post_init__; tests check that every field has an entry and that docs/configs.md
# holds :func:`markdown`.
DOCS = {
    "model": {
        "file": ("a file name", "models/hindlimb.xml", "the MJCF model"),
        "timestep_s": ("timestep_s", "the model's (0.25 ms)", "physics timestep"),
        "solver_iterations": ("solver_iterations", "the model's (4)", "MJX constraint-solver "
                              "iterations"),
        "ls_iterations": ("solver_iterations", "the model's (8)", "MJX line-search iterations"),
        "x64": ("true or false", None, "float64 model and params (the reference mode; JAX "
                "backend only)"),
        "backend": ("`\"jax\"` or `\"warp\"`", None, "MJX's implementation (`warp`: `pip "
                    "install -e \".[warp]\"`)"),
    },
    "protocol": {
        "base_speed_m_per_min": ("belt_speed_m_per_min", None, "tied belt speed (with "
                                 "`slow_at_base` also the slow belt's in the split)"),
        "duration_s": ("duration_s", None, "protocol length"),
        "ratio": ("speed_ratio", None, "fast / slow belt speed during the split"),
        "t_split_s": ("time_s", None, "split onset"),
        "t_post_s": ("time_s", None, "return to tied belts (a split needs t_split_s < "
                     "t_post_s <= duration_s)"),
        "fast_side": ("`\"left\"` or `\"right\"`", None, "the fast belt's side"),
        "split_speeds": ("`\"slow_at_base\"` or `\"mean_at_base\"`", None, "the split belts "
                         "against the tied speed: the slow belt at it (fast = ratio x base), or "
                         "the two belts' mean at it (slow = 2 base / (1 + ratio); the Carey "
                         "lab's mouse protocol)"),
    },
    "controller": {
        "file": ("a file name", "models/controller.toml", "the controller file (CPG, weights, "
                 "learning rule, [sim]; e.g. a tuned.toml)"),
        "muscles": ("a file name", "models/muscles.toml", "the muscle file"),
        "reset_enabled": ("true or false", None, "the hip-reflex phase reset"),
    },
    "learning": {
        "enabled": ("true or false", "the controller's", "learning on"),
        "alpha": ("alpha_rad_per_s", "the controller's", "learning rate alpha* (b of the first "
                  "process)"),
        "y_max": ("y_max_rad", "the controller's", "bound of the cerebellar output \\|y\\|"),
        "signed_ds": ("true or false", "the controller's", "double support as in Appendix A "
                      "(negative when both feet are up)"),
        "e_max": ("e_max_s", "the controller's", "saturation of the teaching signal, e_max "
                  "tanh(e_t / e_max); inf: the paper's linear rule"),
        "rule": ("a rule of models/learning_rules.toml", "none", "a named rule, applied before "
                 "the keys here (docs/learning.md)"),
        "retention": ("retention", "the controller's", "a of the first process per update"),
        "alpha_slow": ("alpha_rad_per_s", "the controller's", "b of the slow process (0: one "
                       "state)"),
        "retention_slow": ("retention", "the controller's", "a of the slow process"),
        "normalise": ("true or false", "the controller's", "error as a fraction of the stride "
                      "period"),
        "t_ref": ("t_ref_s", "the controller's", "reference stride period of the normalised "
                  "error"),
        "split_flexion": ("split_share", "the controller's", "share of y added to the flexion "
                          "duration"),
        "split_e1": ("split_share", "the controller's", "share of y added to the E1 onset"),
        "once_per_stride": ("true or false", "the controller's", "update only at the end of "
                            "the fast leg's double support"),
        "spatial_alpha": ("spatial_alpha_rad_per_m", "the controller's (0: off)", "rate of the "
                          "spatial channel: per stride, the fast leg's hip-reflex threshold "
                          "rises and the slow leg's falls by spatial_alpha e_s, e_s the step-"
                          "length asymmetry SL_slow - SL_fast (m; docs/learning.md)"),
        "spatial_retention": ("retention", "the controller's (1)", "a_s of the spatial channel "
                              "per stride (1: no forgetting)"),
    },
    "sim": {
        "record_every_s": (">= 0 s", None, "trace record interval (0: no traces)"),
        "record_every": ("an integer >= 0", "from record_every_s", "physics steps between "
                         "records (instead of record_every_s)"),
        "muscle_substeps": ("muscle_substeps", "the controller's (8)", "l_CE sub-steps per "
                            "physics step"),
        "scan_unroll": ("scan_unroll", "the controller's (1)", "`lax.scan` unroll (speed only)"),
        "smooth_pulses": ("true or false", "the controller's", "smooth pulse edges"),
        "contact_threshold_m": (">= 0 and <= 0.01 m", "the controller's", "toe-belt distance "
                                "below which the toe is in contact"),
        "debounce_s": (">= 0 and <= 0.1 s", "the controller's (0.01 s)", "time a contact "
                       "change must persist to count as an event"),
        "max_strides": ("an integer >= 1 and <= 100000", "the controller's (512)", "stride "
                        "buffer per leg (status buffer_overflow beyond)"),
        "segment_s": (">= 0 and <= 1000 s", "the controller's (0)", "long protocols: stream "
                      "the strides out every segment (0: one scan)"),
        "stream_strides": ("an integer >= 2 and <= 100000", "the controller's (256)",
                           "per-leg device ring of strides while streaming"),
        "reset": ("`\"hard\"` or `\"interpolated\"`", "the controller's (hard)", "phase reset "
                  "(interpolated: dated inside the step, for gradients)"),
        "events": ("true or false", "the controller's (true)", "event recorder and "
                   "cerebellum (false: y held at y0)"),
        "checkpoint": ("true or false", "the controller's (false)", "checkpoint every physics "
                       "step (reverse-mode memory)"),
        "truncate_s": (">= 0 s", "the controller's (0)", "`stop_gradient` windows (0: off)"),
    },
    "individuals": {
        "n": ("seeds", "none", "how many individuals: seeds 1..n"),
        "seeds": ("list:seed", "none", "the individuals' seeds "
                  "(instead of n)"),
        "sd": ("individual_sd", "0", "relative SD of each individual's jitter of cpg.omega, "
               "cpg.onset, muscle.f_max (N(1, sd) per element)"),
    },
}


def _allowed(text: str) -> str:
  """A bound's text for its name (``list:NAME``: a list of distinct such integers)."""
  name = text.removeprefix("list:")
  if name not in B.BOUNDS:
    return text
  allowed = B.bound(name).allowed()
  return allowed if name == text else "a list of " + allowed.replace("an integer", "distinct integers")


def markdown() -> str:
  """The shared tables as Markdown, one section each (docs/configs.md holds this text)."""
  what = {"model": "the MJCF model and its solver (`ModelSpec`)",
          "protocol": "belts over time (`ProtocolSpec`)",
          "controller": "the parameter files (`ControllerSpec`)",
          "learning": "the cerebellar learning rule (`LearningSpec`); the controller file's "
                      "`[learning]` has the same keys",
          "sim": "static simulation settings over the controller file's `[sim]` (`SimSpec`); "
                 "the controller file's `[sim]` has the same keys",
          "individuals": "the individuals of a sweep or an experiment (`RunSpec.individual_sd`)"}
  lines = []
  for table in SHARED:
    lines += [f"### `[{table}]`: {what[table]}", "", "| key | allowed | default | meaning |",
              "|---|---|---|---|"]
    defaults = ({f.name: f.default for f in dataclasses.fields(PARTS[table])}
                if table in PARTS else {})
    for key, (allowed, default, meaning) in DOCS[table].items():
      d = defaults.get(key)
      shown = default if d is None else ("true" if d is True else "false" if d is False
                                         else f'`"{d}"`' if isinstance(d, str) else f"{d:g}")
      lines.append(f"| `{key}` | {_allowed(allowed)} | {shown} | {meaning} |")
    lines.append("")
  return "\n".join(lines).rstrip("\n")
