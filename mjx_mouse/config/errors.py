"""The errors of bad input: one line naming the option or key, the value and what is allowed.

``mjx-mouse`` prints either as ``mjx-mouse COMMAND: error: MESSAGE`` on stderr and exits with
status 2, before anything is compiled. Imports nothing of the package (no import cycles).
"""

import difflib
import os


class UsageError(ValueError):
  """A bad command-line option (or anything a command refuses before its work)."""


class ConfigError(UsageError):
  """A bad value in a config file (TOML); reported like any bad input."""


def fail(key: str, value, allowed: str, error: type = UsageError):
  """Raises ``error("{key} = {value!r}: {allowed}")``."""
  raise error(f"{key} = {value!r}: {allowed}")


def check_file(key: str, path, error: type = UsageError, given=None) -> None:
  """Raises ``error`` naming ``key`` and ``given`` (default: ``path``) unless ``path`` is an
  existing file: "no such file", or "a directory, not a file" where a folder is given."""
  shown = str(path) if given is None else given
  if os.path.isdir(path):
    fail(key, shown, "a directory, not a file", error)
  if not os.path.isfile(path):
    fail(key, shown, "no such file", error)


# Names of older schemas of the config and controller files -> the name now: a table, or
# "table.key". config/schema.py shows the new name where it is allowed in the file at hand.
RENAMED = {
    "cerebellum": "learning",
    "weights": "target_weights",
    "sim.timestep_s": "model.timestep_s",
    "sim.x64": "model.x64",
    "sim.backend": "model.backend",
    "sim.solver_iterations": "model.solver_iterations",
    "sim.ls_iterations": "model.ls_iterations",
    "sim.duration_s": "protocol.duration_s",
    "sim.belt_speed_m_per_min": "protocol.base_speed_m_per_min",
    "sim.speed_ratio": "protocol.ratio",
    "sim.fast_side": "protocol.fast_side",
    "sim.settle_s": "tune.settle_s",
    "sim.belt_speeds_m_per_min": "tune.belt_speeds_m_per_min",
    "sim.contact_temperature_m": "tune.contact_temperature_m",
    "sim.order_temperature_m": "tune.order_temperature_m",
    "sim.contact_threshold": "sim.contact_threshold_m",
    "tune.controller": "controller.file",
    "runs.seeds": "individuals.n",
    "learning.signed": "learning.signed_ds",
}


def unknown(what: str, name: str, allowed, old: str | None = None) -> str:
  """What is allowed instead of an unknown ``name``, with its new name if ``old`` (its dotted
  name, ``"table.key"`` or the table) was renamed (:data:`RENAMED`) to an allowed name, else
  the nearest allowed name if one is close (``difflib``): ``"unknown key (did you mean
  'omega'?); allowed: [...]"``."""
  allowed = sorted(allowed)
  new = RENAMED.get(old or "", "").rpartition(".")[2]
  near = [new] if new in allowed else difflib.get_close_matches(str(name), allowed, n=1)
  hint = f" (did you mean {near[0]!r}?)" if near else ""
  return f"unknown {what}{hint}; allowed: {allowed}"
