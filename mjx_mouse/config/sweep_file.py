"""A sweep config file (``configs/*.toml``) -> a frozen :class:`SweepSpec`.

Its own tables: ``[sweep]`` (name, output, chunk caps), ``[fixed]`` (overrides by dotted
parameter name) and ``[axes]`` (dotted name -> ``{list = [...]}``, ``{linear = [a, b, n]}`` or
``{log = [a, b, n]}``; the axis ``seed`` is the individual); the shared tables
(``config/schema.py``): ``[protocol]`` (required: the split window), ``[model]``,
``[controller]``, ``[learning]``, ``[sim]``, ``[individuals]`` (``n`` / ``seeds``: a seed
axis, last; ``sd``). Everything is validated here, before anything is compiled: errors name
the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

from mjx_mouse.config import bounds as B
from mjx_mouse.config import spec as SP
from mjx_mouse.config import schema
from mjx_mouse.config.batch import SEED, BatchSpec, check_grid, check_value, defaults
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.config.tables import check

OWN = {"sweep": {"name": str, "output": str, "chunk_memory_mb": float, "max_chunk_cells": int},
       "fixed": None, "axes": None}
_OPTIONAL = {"sweep.chunk_memory_mb", "sweep.max_chunk_cells"}
# the split window of the sweep's protocol is given (the ratio is an axis or [fixed])
PROTOCOL_REQUIRED = ("base_speed_m_per_min", "t_split_s", "t_post_s", "duration_s", "fast_side")
DEFAULT_CHUNK_MEMORY_MB = 1024.0  # on the CPU, without [sweep] chunk_memory_mb


@dataclasses.dataclass(frozen=True)
class SweepSpec:
  """A validated sweep config: its grid (:class:`~mjx_mouse.config.batch.BatchSpec`), where it
  writes, its chunk caps, and the file's text (stored with the results; a resume compares it)."""
  name: str
  output: str
  batch: BatchSpec
  text: str
  path: str
  chunk_memory_mb: float | None = None  # cap on the memory of a chunk (None: the device's)
  max_chunk_cells: int | None = None    # cap on the cells of a chunk

  @property
  def spec(self) -> SP.RunSpec:
    """The run specification every cell starts from."""
    return self.batch.base

  @property
  def axes(self):
    """Axis name -> values (C order, the last axis fastest)."""
    return self.batch.axes


def _axis_kind(name: str, spec) -> tuple[str, list]:
  check(isinstance(spec, dict) and len(spec) == 1, f"axes.{name}", spec,
        "must be one of {list = [...]}, {linear = [start, stop, n]}, {log = [start, stop, n]}")
  (kind, v), = spec.items()
  check(kind in ("list", "linear", "log"), f"axes.{name}", spec,
        "kind must be list, linear or log")
  if kind == "list":
    check(isinstance(v, list) and len(v) > 0, f"axes.{name}.list", v, "must be a non-empty list")
  else:
    check(isinstance(v, list) and len(v) == 3 and isinstance(v[2], int) and v[2] >= 1,
          f"axes.{name}.{kind}", v, "must be [start, stop, n] with an integer n >= 1")
  return kind, v


def axis_values(name: str, spec) -> list:
  """The values of the ``[axes]`` entry ``name = spec`` (list, linear or log)."""
  kind, v = _axis_kind(name, spec)
  if kind == "list":
    return list(v)
  a, b, n = float(v[0]), float(v[1]), v[2]
  if kind == "log":
    check(a > 0 and b > 0, f"axes.{name}.log", v, "start and stop must be > 0")
    return list(np.geomspace(a, b, n))
  return list(np.linspace(a, b, n))


def grid(raw: dict, path) -> dict[str, list]:
  """The axes of a sweep config's tables: ``[axes]`` in their order, then the seeds of
  ``[individuals]`` (``n`` / ``seeds``) as the axis ``seed``; the grid's size is checked from
  the lengths first."""
  check(len(raw["axes"]) > 0, "axes", raw["axes"], "at least one axis")
  kinds = {k: _axis_kind(k, spec) for k, spec in raw["axes"].items()}
  lengths = {k: len(v) if kind == "list" else v[2] for k, (kind, v) in kinds.items()}
  seeds, _ = schema.individuals(raw, path)
  if seeds is not None:
    check(SEED not in lengths, f"{path}: individuals", raw["individuals"],
          "the seeds are given twice: as [individuals] and as the axis seed")
    lengths[SEED] = len(seeds)
  check_grid(lengths)
  axes = {k: axis_values(k, spec) for k, spec in raw["axes"].items()}
  return axes if seeds is None else {**axes, SEED: seeds}


def axes_of(config_text: str, names) -> dict[str, list]:
  """The values of the axes ``names`` of a sweep config's text (as stored with its results)."""
  axes = grid(tomllib.loads(config_text), "config")
  return {a: axes[a] for a in names}


def base_spec(raw: dict, path) -> SP.RunSpec:
  """The run specification every cell starts from: the config's shared tables
  (``schema.run_spec``: ``[protocol]`` with ratio 1 until an axis or ``[fixed]`` sets it,
  ``[model]``, ``[controller]``, ``[learning]``, ``[sim]``, ``[individuals] sd``) and
  ``[fixed]``."""
  schema.require(raw, path, "protocol", PROTOCOL_REQUIRED)
  spec = schema.run_spec(raw, path, fixed=tuple(raw.get("fixed", {}).items()))
  schema.check_split(spec.protocol, path)
  return spec


def load_config(path: str | Path) -> SweepSpec:
  """Reads and validates a sweep TOML (errors name the key, the value and what is allowed)."""
  raw, text = schema.read(path, OWN, kind="sweep", optional=_OPTIONAL,
                          required=("sweep", "protocol", "axes"))
  sw = raw["sweep"]
  B.check("chunk_memory_mb", sw.get("chunk_memory_mb", DEFAULT_CHUNK_MEMORY_MB),
          "sweep.chunk_memory_mb", ConfigError)
  if "max_chunk_cells" in sw:
    B.check("max_chunk_cells", sw["max_chunk_cells"], "sweep.max_chunk_cells", ConfigError)
  base = base_spec(raw, path)  # checks the shared tables and builds the cells' spec
  p = defaults(base)
  for k, v in raw.get("fixed", {}).items():
    check_value(k, v, p)
  axes = grid(raw, path)  # its values are checked by BatchSpec
  return SweepSpec(name=sw["name"], output=sw["output"], batch=BatchSpec(base, axes), text=text,
                   path=str(path), chunk_memory_mb=sw.get("chunk_memory_mb"),
                   max_chunk_cells=sw.get("max_chunk_cells"))
