"""A sweep config file (``sweeps/*.toml``) -> a frozen :class:`SweepSpec`.

Tables: ``[sweep]`` (name, output, chunk caps), ``[protocol]`` (as ``sweeps/paper.toml``),
``[fixed]`` (overrides by dotted parameter name), ``[axes]`` (dotted name -> ``{list = [...]}``,
``{linear = [a, b, n]}`` or ``{log = [a, b, n]}``; the axis ``seed`` jitters the initial CPG
phases), and the optional ``[sim]``, ``[controller] file``, ``[individuals] sd``. Everything is
validated here, before anything is compiled: errors name the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

from mjx_mouse.config import bounds as B
from mjx_mouse.config import spec as SP
from mjx_mouse.config.batch import BatchSpec, check_grid, check_value, defaults
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.config.tables import (PROTOCOL_SCHEMA, check, check_tables, protocol_spec,
                                     read_toml, resolve_controller)

TABLES = {"sweep": {"name": str, "output": str, "chunk_memory_mb": float,
                    "max_chunk_cells": int},
          "protocol": PROTOCOL_SCHEMA, "fixed": None, "axes": None,
          "sim": {"timestep_s": float, "muscle_substeps": int, "scan_unroll": int,
                  "x64": bool, "backend": str,  # backend: MJX's, "jax" (default) or "warp"
                  "solver_iterations": int, "ls_iterations": int,
                  "max_strides": int, "segment_s": float, "stream_strides": int},
          "controller": {"file": str}, "individuals": {"sd": float}}
_OPTIONAL = ({"sweep.chunk_memory_mb", "sweep.max_chunk_cells", "controller.file",
              "individuals.sd"} | {f"sim.{k}" for k in TABLES["sim"]})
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


def axes_of(config_text: str, names) -> dict[str, list]:
  """The values of the axes ``names`` of a sweep config's text (as stored with its results)."""
  raw = tomllib.loads(config_text)
  return {a: axis_values(a, raw["axes"][a]) for a in names}


def base_spec(raw: dict) -> SP.RunSpec:
  """The run specification every cell starts from: the config's protocol (ratio 1 until an
  axis sets it), ``[sim]`` (``x64 = true``: the float64 reference mode; ``backend``: MJX's
  implementation, ``"jax"`` or ``"warp"``; ``solver_iterations`` / ``ls_iterations``: MJX's
  constraint solver, default the model file's), ``[controller]``, ``[fixed]`` and
  ``[individuals] sd`` (the parameter jitter of each seed)."""
  sim = dict(raw.get("sim", {}))
  return SP.RunSpec(
      protocol=protocol_spec(raw["protocol"]),
      model=SP.ModelSpec(timestep_s=sim.pop("timestep_s", None), x64=sim.pop("x64", False),
                         backend=sim.pop("backend", "jax"),
                         solver_iterations=sim.pop("solver_iterations", None),
                         ls_iterations=sim.pop("ls_iterations", None)),
      controller=SP.ControllerSpec(file=raw.get("controller", {}).get("file")),
      sim=SP.SimSpec(**sim), fixed=tuple(raw.get("fixed", {}).items()),
      individual_sd=float(raw.get("individuals", {}).get("sd", 0.0)))


def load_config(path: str | Path) -> SweepSpec:
  """Reads and validates a sweep TOML (errors name the key, the value and what is allowed)."""
  raw, text = read_toml(path)
  for t in ("sweep", "protocol", "axes"):
    check(t in raw, t, None, "required table")
  check_tables(raw, TABLES, optional=_OPTIONAL)
  resolve_controller(raw, path)
  sim = raw.get("sim", {})
  for k in ("timestep_s", "muscle_substeps", "scan_unroll"):
    if k in sim:
      B.check(k, sim[k], f"sim.{k}", ConfigError)
  SP.check_sim_backend(sim)
  for k in ("solver_iterations", "ls_iterations"):
    if k in sim:
      B.check("solver_iterations", sim[k], f"sim.{k}", ConfigError)
  if "sd" in raw.get("individuals", {}):
    B.check("individual_sd", raw["individuals"]["sd"], "individuals.sd", ConfigError)
  sw = raw["sweep"]
  B.check("chunk_memory_mb", sw.get("chunk_memory_mb", DEFAULT_CHUNK_MEMORY_MB),
          "sweep.chunk_memory_mb", ConfigError)
  if "max_chunk_cells" in sw:
    B.check("max_chunk_cells", sw["max_chunk_cells"], "sweep.max_chunk_cells", ConfigError)
  base = base_spec(raw)  # checks [protocol] and builds the cells' run specification
  p = defaults(base)
  for k, v in raw.get("fixed", {}).items():
    check_value(k, v, p)
  check(len(raw["axes"]) > 0, "axes", raw["axes"], "at least one axis")
  kinds = {k: _axis_kind(k, spec) for k, spec in raw["axes"].items()}
  check_grid({k: len(v) if kind == "list" else v[2] for k, (kind, v) in kinds.items()})
  axes = {k: axis_values(k, spec) for k, spec in raw["axes"].items()}  # checked by BatchSpec
  return SweepSpec(name=sw["name"], output=sw["output"], batch=BatchSpec(base, axes), text=text,
                   path=str(path), chunk_memory_mb=sw.get("chunk_memory_mb"),
                   max_chunk_cells=sw.get("max_chunk_cells"))
