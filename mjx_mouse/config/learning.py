"""Named learning rules (``models/learning_rules.toml``) and their keys' checks.

A rule is a set of ``CerebellumParams`` leaf values (``core/cerebellum.py``): the rule-shape
keys (:data:`SHAPE_KEYS`) it omits take their neutral values, so that every rule is complete
and the order of rules never matters; ``alpha``, ``y_max``, ``signed_ds``, ``enabled`` and the
spatial channel's ``spatial_alpha``, ``spatial_retention`` are the controller file's unless the
rule sets them. The rule is applied after the controller file and before any explicit key
(``spec.resolve``, ``batch.resolve_batch``).
"""

from __future__ import annotations

import functools
import math
import tomllib

import jax.numpy as jnp

from mjx_mouse.config import bounds as B
from mjx_mouse.config.errors import ConfigError, unknown
from mjx_mouse.paths import MODELS_DIR

RULES_FILE = MODELS_DIR / "learning_rules.toml"

# rule key -> (CerebellumParams leaf, bound name or "bool", neutral value)
SHAPE_KEYS = {
    "e_max": ("e_max", "e_max_s", math.inf),
    "retention": ("retention", "retention", 1.0),
    "alpha_slow": ("alpha_slow", "alpha_rad_per_s", 0.0),
    "retention_slow": ("retention_slow", "retention", 1.0),
    "normalise": ("normalise", "bool", False),
    "t_ref": ("t_ref", "t_ref_s", 1.0),
    "split_flexion": ("split_flexion", "split_share", 1.0),
    "split_e1": ("split_e1", "split_share", 1.0),
    "once_per_stride": ("once_per_stride", "bool", False),
}
# the controller file's unless set: a named (temporal) rule leaves the spatial channel as it is
OTHER_KEYS = {"alpha": ("alpha", "alpha_rad_per_s"), "y_max": ("y_max", "y_max_rad"),
              "signed_ds": ("signed", "bool"), "enabled": ("enabled", "bool"),
              "spatial_alpha": ("spatial_alpha", "spatial_alpha_rad_per_m"),
              "spatial_retention": ("spatial_retention", "retention")}


def check_key(key: str, value, where: str) -> None:
  """One rule key against its bound (one-line ConfigError naming ``where.key``)."""
  spec = SHAPE_KEYS.get(key) or OTHER_KEYS.get(key)
  if spec is None:
    raise ConfigError(f"{where}.{key} = {value!r}: "
                      + unknown("key", key, [*SHAPE_KEYS, *OTHER_KEYS]))
  if spec[1] == "bool":
    if not isinstance(value, bool):
      raise ConfigError(f"{where}.{key} = {value!r}: must be true or false")
  else:
    B.check(spec[1], value, f"{where}.{key}", ConfigError)


@functools.lru_cache(maxsize=4)
def _read(path: str) -> dict:
  with open(path, "rb") as f:
    raw = tomllib.load(f)
  for name, table in raw.items():
    for k, v in table.items():
      check_key(k, v, f"{RULES_FILE.name}: {name}")
  return raw


def rules(path=RULES_FILE) -> dict[str, dict]:
  """{rule name: its keys as written} of the rules file."""
  return _read(str(path))


def check_rule(name, where: str = "learning.rule") -> str:
  """``name`` if it is a rule of the rules file, else a one-line ConfigError."""
  known = rules()
  if not isinstance(name, str) or name not in known:
    raise ConfigError(f"{where} = {name!r}: must be one of {sorted(known)} "
                      f"({RULES_FILE.name})")
  return name


def rule_leaves(name: str) -> dict:
  """{CerebellumParams leaf: value} of rule ``name``: every shape key (neutral where the rule
  omits it) and the other keys it sets."""
  table = rules()[check_rule(name)]
  out = {leaf: table.get(k, neutral) for k, (leaf, _, neutral) in SHAPE_KEYS.items()}
  out.update({OTHER_KEYS[k][0]: v for k, v in table.items() if k in OTHER_KEYS})
  return out


def apply_rule(params, name: str):
  """``params`` (core Params) with rule ``name``'s leaves set (in the leaves' dtypes)."""
  cb = params.cerebellum
  new = {}
  for leaf, v in rule_leaves(name).items():
    old = jnp.asarray(getattr(cb, leaf))
    new[leaf] = jnp.asarray(v, old.dtype)
  return params._replace(cerebellum=cb._replace(**new))
