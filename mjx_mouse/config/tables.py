"""TOML config files: reading, schema checks of their tables, and writing them back.

Every check raises :class:`ConfigError` naming the key, the value and what is allowed, before
anything is compiled.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from mjx_mouse.config.errors import ConfigError, check_file

# [protocol] of experiment and sweep configs (ProtocolSpec fields)
PROTOCOL_SCHEMA = {"base_speed_m_per_min": float, "t_split_s": float, "t_post_s": float,
                   "duration_s": float, "fast_side": str}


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
    check(table in schema, table, "[table]", f"unknown table; allowed: {sorted(schema)}")
  for table, keys in schema.items():
    if keys is None:
      continue
    got = raw.get(table, {})
    for k, v in got.items():
      check(k in keys, f"{table}.{k}", v, f"unknown key; allowed: {sorted(keys)}")
      typ = keys[k]
      ok = (isinstance(v, typ) and (typ is bool or not isinstance(v, bool))) or (
          typ is float and isinstance(v, int) and not isinstance(v, bool))
      art = "an" if typ.__name__[0] in "aeiou" else "a"
      check(ok, f"{table}.{k}", v, f"must be {art} {typ.__name__}")
      if typ is float:
        check(math.isfinite(v), f"{table}.{k}", v, "must be finite")
    for k in keys:
      check(k in got or f"{table}.{k}" in optional, f"{table}.{k}", None, "required")


def check_protocol(p: dict) -> None:
  """Bounds (:mod:`mjx_mouse.config.bounds`) and order of a ``[protocol]`` table."""
  from mjx_mouse.config import bounds as B
  B.check("belt_speed_m_per_min", p["base_speed_m_per_min"], "protocol.base_speed_m_per_min",
          ConfigError)
  B.check("duration_s", p["duration_s"], "protocol.duration_s", ConfigError)
  for k in ("t_split_s", "t_post_s"):
    B.check("time_s", p[k], f"protocol.{k}", ConfigError)
  check(0 <= p["t_split_s"] < p["t_post_s"] <= p["duration_s"], "protocol.t_split_s / t_post_s",
        (p["t_split_s"], p["t_post_s"]), "need 0 <= t_split_s < t_post_s <= duration_s")
  check(p["fast_side"] in ("left", "right"), "protocol.fast_side", p["fast_side"],
        "'left' or 'right'")


def protocol_spec(p: dict):
  """A ``[protocol]`` table (checked) as the tied baseline of a ``ProtocolSpec``; the split
  values t_split_s / t_post_s / fast_side are kept, the ratio is set per run."""
  from mjx_mouse.config.spec import ProtocolSpec
  check_protocol(p)
  return ProtocolSpec(**{k: (float(v) if k != "fast_side" else v) for k, v in p.items()})


def resolve_controller(raw: dict, path: str | Path) -> None:
  """An optional ``[controller] file`` (e.g. the tuned.toml of `mjx-mouse tune`), relative to
  the config's directory, made absolute in place; ConfigError if it does not load."""
  if "controller" not in raw:
    return
  from mjx_mouse.config import spec as SP
  given = raw["controller"].get("file", "")
  f = Path(given)
  f = f if f.is_absolute() or f.is_file() else Path(path).parent / f
  check_file("controller.file", f, ConfigError, given=given)
  try:
    SP.resolve(SP.RunSpec(controller=SP.ControllerSpec(file=str(f))))
  except ConfigError as e:
    msg = str(e)
    if msg.startswith("controller.file = "):  # the resolver names the absolute path: name it once
      msg = msg.split(": ", 1)[1]
    raise ConfigError(f"controller.file = {given!r}: {msg}") from None
  raw["controller"]["file"] = str(f)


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
