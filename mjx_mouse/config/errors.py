"""The errors every command reports as one line (exit status 2): bad input, bad config."""


class UsageError(ValueError):
  """A bad command-line value: the message names the option, the value and what is allowed."""


class ConfigError(UsageError):
  """A bad config or run-specification value: the message names the key, the value and what
  is allowed."""
