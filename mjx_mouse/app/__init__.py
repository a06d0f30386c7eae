"""The commands of ``mjx-mouse``: one module per command, each with ``main(args) -> int``
(``args``: the parsed command line of :func:`mjx_mouse.cli.build_parser`). A command converts its
options into a specification, calls the library, prints and returns the exit status; the entry
point :mod:`mjx_mouse.cli` imports only the module of the command that runs.

This package's own namespace is light (no JAX): the entry point reads the exit statuses and
:class:`ResultError` from it before any command module is imported.
"""

import contextlib

from mjx_mouse.config.errors import ConfigError, UsageError

EXIT_USAGE = 2   # bad input, refused before any work
EXIT_FAILED = 3  # the result failed: non-finite (diverged), no gait, or too short to measure


class ResultError(Exception):
  """A run that went through but failed (diverged, no gait, too short): exit status 3, one
  line."""


@contextlib.contextmanager
def options_named(names: dict[str, str]):
  """Refusals of a specification built from command-line options name the option: inside,
  a ``ConfigError`` ``"model.timestep_s = 0.01: ..."`` leaves as the ``UsageError``
  ``"--timestep = 0.01: ..."`` (``names``: spec key -> option). The spec validates each value
  once; the command does not check it again."""
  try:
    yield
  except ConfigError as e:
    msg = str(e)
    for key, option in names.items():
      if msg.startswith(key + " = "):
        raise UsageError(option + msg[len(key):]) from None
    raise
