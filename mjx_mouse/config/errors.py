"""The errors of bad input: one line naming the option or key, the value and what is allowed.

``mjx-mouse`` prints either as ``mjx-mouse COMMAND: error: MESSAGE`` on stderr and exits with
status 2, before anything is compiled. Imports nothing of the package (no import cycles).
"""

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
