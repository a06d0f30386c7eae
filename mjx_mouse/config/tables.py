"""TOML config files: reading, type checks of a command's own tables, and writing them back
(the shared tables and every name: ``config/schema.py``).

Every check raises :class:`ConfigError` naming the key, the value and what is allowed, before
anything is compiled.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from mjx_mouse.config.errors import ConfigError, check_file, unknown


def check(cond: bool, key: str, value, allowed: str) -> None:
  if not cond:
    raise ConfigError(f"{key} = {value!r}: {allowed}")


def read_toml(path: str | Path) -> tuple[dict, str]:
  """(parsed table, text) of a config file; ConfigError if missing or not TOML."""
  path = Path(path)
  check_file("config", path, ConfigError)
  text = path.read_text()
  try:
    return tomllib.loads(text), text
  except tomllib.TOMLDecodeError as e:
    raise ConfigError(f"config = {str(path)!r}: not valid TOML ({e})") from None


def check_tables(raw: dict, schema: dict, optional: set = frozenset()) -> None:
  """Known tables only; in each typed table known keys of the right type, finite floats, and
  every key present unless ``"table.key"`` is in ``optional``. A table typed None is free-form."""
  for table in raw:
    check(table in schema, table, "[table]", unknown("table", table, schema))
  for table, keys in schema.items():
    if keys is None:
      continue
    got = raw.get(table, {})
    for k, v in got.items():
      check(k in keys, f"{table}.{k}", v, unknown("key", k, keys))
      typ = keys[k]
      ok = (isinstance(v, typ) and (typ is bool or not isinstance(v, bool))) or (
          typ is float and isinstance(v, int) and not isinstance(v, bool))
      art = "an" if typ.__name__[0] in "aeiou" else "a"
      check(ok, f"{table}.{k}", v, f"must be {art} {typ.__name__}")
      if typ is float:
        check(math.isfinite(v), f"{table}.{k}", v, "must be finite")
    for k in keys:
      check(k in got or f"{table}.{k}" in optional, f"{table}.{k}", None, "required")


def _value(v) -> str:
  if isinstance(v, bool):
    return "true" if v else "false"
  if isinstance(v, float):
    return "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)
  if isinstance(v, (int, str)):
    return json.dumps(v)
  if isinstance(v, (list, tuple)):
    return "[" + ", ".join(_value(x) for x in v) + "]"
  if isinstance(v, dict):
    return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
  raise TypeError(f"cannot write {v!r} as TOML")


def _key(k: str) -> str:
  return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def to_toml(raw: dict, header: str = "") -> str:
  """Tables of scalars, lists and inline tables as TOML text (``read_toml`` reads it back)."""
  lines = [f"# {h}" for h in header.splitlines()]
  for table, keys in raw.items():
    lines += ["", f"[{table}]"] + [f"{_key(k)} = {_value(v)}" for k, v in keys.items()]
  return "\n".join(lines).lstrip("\n") + "\n"
