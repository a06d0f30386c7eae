"""Batched parameter sweeps: validated TOML configs, chunked vmapped runs sharded over the
local devices, a Zarr store written region by region as chunks finish, resume, and a labelled
xarray dataset.

A config (``sweeps/*.toml``) has the tables ``[sweep]`` (name, output, chunk caps),
``[protocol]`` (as ``sweeps/paper.toml``), ``[fixed]`` (overrides by dotted parameter name) and
``[axes]`` (dotted name -> ``{list = [...]}``, ``{linear = [a, b, n]}`` or ``{log = [a, b, n]}``;
the axis ``seed`` jitters the initial CPG phases). Everything is validated before anything is
compiled.

How a sweep runs (issue 16, :func:`run`): the chunk's params are built as arrays
(:func:`chunk_params`); one dispatcher thread enqueues the chunks on the device (init, rollout
segments of ``SEGMENT_STEPS`` steps, the recorder buffers copied back), at most ``IN_FLIGHT``
ahead of the host; the host analyses chunk k (``analysis.cells``, in worker processes on an
accelerator's host) and writes it into its region of ``OUTPUT/results.zarr`` (``store``) while
chunk k+1 computes, then marks it done (``OUTPUT/chunks/chunk_K.done``: its timeline and the
checksums of its region).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import itertools
import json
import math
import multiprocessing
import os
import queue
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_mouse import store as ST
from mjx_mouse.core import model, params as P, recorder as REC, rollout as R

from mjx_mouse.analysis import cells as AC
from mjx_mouse.config import bounds as B
from mjx_mouse.config import learning as L
from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.config.tables import (PROTOCOL_SCHEMA, check as _check, check_tables,
                                     protocol_spec, read_toml, resolve_controller)
from mjx_mouse.paths import REPO

# One home for these names: the per-cell analysis (analysis.cells).
STATUS, STATUS_MEANING, FAILED, NO_GAIT_S = AC.STATUS, AC.STATUS_MEANING, AC.FAILED, AC.NO_GAIT_S
METRICS, STRIDE_VARS = AC.METRICS, AC.STRIDE_VARS

_TABLES = {"sweep": {"name": str, "output": str, "chunk_memory_mb": float,
                     "max_chunk_cells": int},
           "protocol": PROTOCOL_SCHEMA, "fixed": None, "axes": None,
           "sim": {"timestep_s": float, "muscle_substeps": int, "scan_unroll": int,
                   "x64": bool, "backend": str,  # backend: MJX's, "jax" (default) or "warp"
                   "solver_iterations": int, "ls_iterations": int,
                   "max_strides": int, "segment_s": float, "stream_strides": int},
           "controller": {"file": str}, "individuals": {"sd": float}}
_SIM_OPTIONAL = {f"sim.{k}" for k in _TABLES["sim"]}
RULE = "cerebellum.rule"  # axis / [fixed] name of a named learning rule (config/learning.py)
MAX_TIMESTEP_S = B.BOUNDS["timestep_s"].hi  # s; above it contacts and muscles are not resolved


def _axis_values(name: str, spec) -> list:
  _check(isinstance(spec, dict) and len(spec) == 1, f"axes.{name}", spec,
         "must be one of {list = [...]}, {linear = [start, stop, n]}, {log = [start, stop, n]}")
  (kind, v), = spec.items()
  _check(kind in ("list", "linear", "log"), f"axes.{name}", spec,
         "kind must be list, linear or log")
  if kind == "list":
    _check(isinstance(v, list) and len(v) > 0, f"axes.{name}.list", v, "must be a non-empty list")
    return list(v)
  _check(isinstance(v, list) and len(v) == 3 and isinstance(v[2], int) and v[2] >= 1,
         f"axes.{name}.{kind}", v, "must be [start, stop, n] with an integer n >= 1")
  a, b, n = float(v[0]), float(v[1]), v[2]
  if kind == "log":
    _check(a > 0 and b > 0, f"axes.{name}.log", v, "start and stop must be > 0")
    return list(np.geomspace(a, b, n))
  return list(np.linspace(a, b, n))


def _check_value(name: str, value, base: P.Params):
  if name == "seed":
    B.check("seed", value, error=ConfigError)
    return
  if name == RULE:
    L.check_rule(value, name)
    return
  try:
    leaf = P.get(base, name)
  except KeyError as e:
    raise ConfigError(f"{name} = {value!r}: {e.args[0]}") from None
  arr = np.asarray(value, dtype=float) if not isinstance(value, bool) else np.asarray(value)
  _check(arr.dtype != object, name, value, "must be a number, a bool or a list of numbers")
  if arr.dtype.kind == "f" and name not in B.PARAMS:  # bounded leaves: checked below
    _check(bool(np.all(np.isfinite(arr))), name, value, "must be finite (no NaN or inf)")
  try:
    np.broadcast_to(arr, np.shape(leaf))
  except ValueError:
    raise ConfigError(f"{name} = {value!r}: shape {arr.shape} does not fit the parameter's "
                      f"shape {np.shape(leaf)}") from None
  if name in B.PARAMS:
    B.check(name, value, error=ConfigError)


def _defaults(raw: dict) -> P.Params:
  """Params of the config's controller file (default models/controller.toml)."""
  ctl = SP.ControllerSpec(file=raw.get("controller", {}).get("file"))
  return SP.resolve(SP.RunSpec(controller=ctl)).params


def load_config(path: str | Path) -> dict:
  """Reads and validates a sweep TOML (errors name the key, the value and what is allowed)."""
  raw, text = read_toml(path)
  for t in ("sweep", "protocol", "axes"):
    _check(t in raw, t, None, "required table")
  check_tables(raw, _TABLES, optional={"sweep.chunk_memory_mb", "sweep.max_chunk_cells",
                                      "controller.file", "individuals.sd"} | _SIM_OPTIONAL)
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
  B.check("chunk_memory_mb", raw["sweep"].get("chunk_memory_mb", 1024.0), "sweep.chunk_memory_mb",
          ConfigError)
  if "max_chunk_cells" in raw["sweep"]:
    B.check("max_chunk_cells", raw["sweep"]["max_chunk_cells"], "sweep.max_chunk_cells",
            ConfigError)
  cfg = {"raw": raw, "text": text, "path": str(path)}
  cfg["spec"] = base_spec(cfg)  # checks [protocol] and builds the cells' run specification
  base = _defaults(raw)
  for k, v in raw.get("fixed", {}).items():
    _check_value(k, v, base)
  axes = {}
  _check(len(raw["axes"]) > 0, "axes", raw["axes"], "at least one axis")
  for k, spec in raw["axes"].items():
    vals = _axis_values(k, spec)
    for v in vals:
      _check_value(k, v, base)
    axes[k] = vals
  cfg["axes"] = axes
  return cfg


def base_spec(cfg: dict) -> SP.RunSpec:
  """The run specification every cell starts from: the config's protocol (ratio 1 until an
  axis sets it), ``[sim]`` (``x64 = true``: the float64 reference mode; ``backend``: MJX's
  implementation, ``"jax"`` or ``"warp"``; ``solver_iterations`` / ``ls_iterations``: MJX's
  constraint solver, default the model file's), ``[controller]``, ``[fixed]`` and
  ``[individuals] sd`` (the parameter jitter of each seed)."""
  raw = cfg["raw"]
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


def precision(cfg: dict):
  """The context every array of this sweep is made in: ``jax.enable_x64`` with ``[sim] x64``
  (the float64 reference mode; ``plan`` and ``run`` enter it themselves)."""
  return jax.enable_x64(bool(cfg["spec"].model.x64))


def base_params(cfg: dict) -> P.Params:
  """Default params with the config's protocol and fixed overrides."""
  return SP.resolve(cfg["spec"]).params


def cells(cfg: dict) -> list[tuple]:
  """Grid cells as tuples of axis indices, C order (last axis fastest)."""
  return list(itertools.product(*[range(len(v)) for v in cfg["axes"].values()]))


def cell_params(cfg: dict, base: P.Params, idx: tuple) -> P.Params:
  """Params of one cell: the axis values, then the seed's individual (initial phases; the
  parameter jitter of ``[individuals] sd`` last, as ``spec.resolve`` does)."""
  p = base
  seed = 0
  for (name, vals), i in zip(cfg["axes"].items(), idx):
    v = vals[i]
    if name == "seed":
      seed = int(v)
      p = P.replace(p, "phase0", SP.seed_phase0(v))
    elif name == RULE:
      p = L.apply_rule(p, v)
    else:
      p = P.replace(p, name, v)
  return SP.apply_individual(p, seed, cfg["spec"].individual_sd)


def cell_spec(spec: SP.RunSpec, values: dict) -> SP.RunSpec:
  """The run specification of one cell: ``spec`` with the cell's axis values (axis name ->
  value; ``seed`` sets the individual, the others become ``fixed`` overrides). Resolves to
  the same params as :func:`cell_params`."""
  for name, v in values.items():
    spec = spec.replace(seed=int(v)) if name == "seed" else spec.with_fixed(**{name: v})
  return spec


def stored_spec(ds) -> SP.RunSpec:
  """The base run specification stored with a sweep dataset; ConfigError if a file it names
  has changed since the sweep ran (its cells would no longer re-simulate exactly)."""
  d = json.loads(ds.attrs["run_spec"])
  changed = SP.check_files(d)
  _check(not changed, "run_spec files", changed, "changed since the sweep ran")
  return SP.RunSpec.from_dict(d)


def _state_bytes(hl, cfg_sim, base) -> int:
  shapes = jax.eval_shape(lambda p: R.init(hl, p, cfg_sim), base)
  return int(sum(np.prod(s.shape) * s.dtype.itemsize for s in jax.tree.leaves(shapes)))


def simulation(cfg: dict) -> tuple[model.Hindlimb, R.SimConfig]:
  """The model (with the config's ``sim.timestep_s``) and the static simulation settings."""
  r = SP.resolve(cfg["spec"])
  return r.hindlimb, r.sim


DEVICE_MEMORY_FRACTION = 0.4  # of the accelerator's free memory per chunk: two are in flight


def chunk_budget(cap_mb: float | None) -> tuple[float, str]:
  """Bytes a chunk may use, and where the number comes from. On an accelerator: a fraction of
  the first local device's free memory (``memory_stats``: bytes_limit - bytes_in_use; the next
  chunk is enqueued while one runs, so two are resident), capped by ``chunk_memory_mb`` when
  the config gives it. On the CPU (no memory statistics): ``chunk_memory_mb``, default 1024."""
  stats = None
  dev = jax.local_devices()[0]
  if dev.platform != "cpu":
    try:
      stats = dev.memory_stats()
    except Exception:  # noqa: BLE001 - a backend without statistics
      stats = None
  if stats and "bytes_limit" in stats:
    free = DEVICE_MEMORY_FRACTION * (stats["bytes_limit"] - stats.get("bytes_in_use", 0))
    if cap_mb is not None and cap_mb * 2**20 < free:
      return cap_mb * 2**20, "sweep.chunk_memory_mb"
    return free, f"{DEVICE_MEMORY_FRACTION:.0%} of the free memory of {dev.device_kind}"
  return (1024.0 if cap_mb is None else cap_mb) * 2**20, "sweep.chunk_memory_mb (CPU)"


def plan(cfg: dict, chunk: int | None = None) -> dict:
  """Cells, chunk size (from the memory budget and the device count, or ``chunk`` cells, a
  multiple of the device count) and a memory estimate."""
  with precision(cfg):
    return _plan(cfg, chunk)


def _plan(cfg: dict, chunk_size: int | None) -> dict:
  hl, cfg_sim = simulation(cfg)
  base = base_params(cfg)
  per_cell = 4 * _state_bytes(hl, cfg_sim, base)  # carry, its copy, params, outputs (estimate)
  budget, source = chunk_budget(cfg["raw"]["sweep"].get("chunk_memory_mb"))
  n_dev = jax.local_device_count()
  n_cells = len(cells(cfg))
  largest = max(n_dev, int(budget // per_cell) // n_dev * n_dev)
  cap = cfg["raw"]["sweep"].get("max_chunk_cells")
  if cap is not None and cap < largest:
    largest, source = max(n_dev, cap // n_dev * n_dev), "sweep.max_chunk_cells"
  # a chunk sized by the device's memory or max_chunk_cells (issue 16) is a multiple of the
  # store's read unit once it is that large; chunk_memory_mb keeps the chunks it always gave
  unit = math.lcm(n_dev, ST.CELLS_PER_READ)
  rounded = not source.startswith("sweep.chunk_memory_mb") and largest >= unit
  if rounded:
    largest = largest // unit * unit
  n_chunks = math.ceil(n_cells / largest)
  # equal chunks (the last one shorter by at most the rounding), a multiple of n_dev
  chunk = math.ceil(math.ceil(n_cells / n_chunks) / n_dev) * n_dev
  if rounded and chunk >= unit:
    chunk = math.ceil(chunk / unit) * unit  # <= largest, itself a multiple of unit
  if chunk_size is not None:
    _check(isinstance(chunk_size, int) and chunk_size >= 1 and chunk_size % n_dev == 0,
           "chunk", chunk_size, f"must be a positive multiple of the {n_dev} device(s)")
    chunk, source = chunk_size, "the caller"
  if hl.backend == "warp":  # Warp's shared contact buffer sized for one chunk
    _check(n_dev == 1, "sim.backend", "warp", f"runs on one device only (here {n_dev}: "
           "untested with sharding); use 'jax' or make one device visible")
    hl = model.with_worlds(hl, chunk)
  return {"n_cells": n_cells, "chunk": chunk, "n_chunks": math.ceil(n_cells / chunk),
          "bytes_per_cell": per_cell, "devices": n_dev, "hindlimb": hl, "base": base,
          "budget_bytes": budget, "budget_source": source,
          "sim": cfg_sim, "steps": cfg_sim.n_steps(hl.timestep)}


_status = AC.status  # the status rules (analysis.cells)


def run_status(finite: bool, rec, duration: float) -> str:
  """Status name (:data:`STATUS`) of one run from its finiteness and (unbatched, NumPy)
  recorder; ``duration`` in s. Also used by ``mjx-mouse run`` and ``experiment``."""
  return STATUS[AC.status(finite, rec, duration)]


def status_counts(ds) -> dict[str, int]:
  """Cells per status name of a sweep dataset, or of the sweep result at a path (reads its
  status alone); status -1 (not computed) is counted as ``missing``."""
  if isinstance(ds, (str, Path)):
    p = result_path(ds)
    s = (np.asarray(ST.open_flat(p)["status"].values) if p is not None and p.name == ST.NAME
         else np.asarray(load(ds)["status"].values))
  else:
    s = np.asarray(ds["status"].values)
  s = s.ravel()
  out = {name: int(np.sum(s == i)) for i, name in enumerate(STATUS)}
  if np.any(s < 0):
    out["missing"] = int(np.sum(s < 0))
  return out


def _marker(out: Path, k: int) -> Path:
  """Written (atomically) once chunk k's region of the store is complete: its timeline, cell
  range and the checksums of the files written (``store.checksums``)."""
  return out / "chunks" / f"chunk_{k:05d}.done"


class ChunkError(ValueError):
  """A chunk whose marker cannot be read, or whose region of the store no longer holds the
  files its marker says were written."""


def check_chunk(out: Path, k: int, lo: int, hi: int) -> None:
  """Checks chunk k's region [lo, hi) of ``OUTPUT/results.zarr`` against its marker: the cell
  range and the checksum of the files of every variable (``store.checksums``: a truncated,
  rewritten or lost file no longer matches, and nothing is decoded); ChunkError (one line)
  otherwise."""
  name = _marker(out, k).name
  try:
    m = json.loads(_marker(out, k).read_text())
  except (OSError, ValueError) as e:
    raise ChunkError(f"{name}: unreadable marker ({type(e).__name__}: {e})") from None
  if (m.get("lo"), m.get("hi")) != (lo, hi) or not isinstance(m.get("checksums"), dict):
    raise ChunkError(f"{name}: marks cells {m.get('lo')}..{m.get('hi')}, not {lo}..{hi} of "
                     "this config (or has no checksums)")
  want = ("status",) + METRICS + STRIDE_VARS
  got = ST.checksums(out / ST.NAME, want, lo, hi - lo)
  bad = [v for v in want if got[v] != m["checksums"].get(v)]
  if bad:
    raise ChunkError(f"{name}: its region of {ST.NAME} differs from what was written "
                     f"({', '.join(bad[:3])}{', ...' if len(bad) > 3 else ''})")


def check_output(cfg: dict, pl: dict, resume: bool, process: tuple[int, int] = (0, 1)) -> Path:
  """The output directory of ``cfg``, refused (ConfigError) if it holds another config's sweep,
  or results of this one without ``resume``. Creates nothing; ``mjx-mouse sweep --dry-run``
  runs it too."""
  out = Path(cfg["raw"]["sweep"]["output"])
  marker = out / "config.toml"
  if marker.is_file() and marker.read_text() != cfg["text"]:
    raise ConfigError(f"sweep.output = {str(out)!r}: holds a sweep of another config; "
                      "choose another output or delete it")
  index, count = process
  n_chunks = _layout(out, pl)[1]
  mine = [k for k in range(n_chunks) if k % count == index]
  if not resume and any(_marker(out, k).exists() for k in mine):
    raise ConfigError(f"sweep.output = {str(out)!r}: has results; pass --resume to continue")
  return out


def _layout(out: Path, pl: dict) -> tuple[int, int]:
  """(cells per chunk, chunks): the existing store's (a resume keeps its chunking, whatever
  this device's memory gives), else the plan's."""
  path = out / ST.NAME
  chunk = ST.chunk_cells(path) if (path / "zarr.json").is_file() else pl["chunk"]
  return chunk, math.ceil(pl["n_cells"] / chunk)


def stale_chunks(out: str | Path) -> list[Path]:
  """Chunk markers of the sweep output ``out`` written after its exported ``dataset.nc``
  (newest first): that export does not show them. Empty if there is no export."""
  out = Path(out)
  ds = out / "dataset.nc"
  if not ds.is_file():
    return []
  t = ds.stat().st_mtime_ns
  newer = [p for p in (out / "chunks").glob("chunk_*.done") if p.stat().st_mtime_ns > t]
  return sorted(newer, key=lambda p: p.stat().st_mtime_ns, reverse=True)


def _set_leaf(tree, name: str, value):
  parts = name.split(".")
  if len(parts) == 1:
    return tree._replace(**{name: value})
  return tree._replace(**{parts[0]: _set_leaf(getattr(tree, parts[0]), ".".join(parts[1:]), value)})


def chunk_params(cfg: dict, base: P.Params, start: int, stop: int, size: int | None = None
                 ) -> P.Params:
  """The batch of cells [start, stop) of the grid (C order) as one params pytree of NumPy
  arrays with a leading axis of ``size`` (default stop - start; extra rows repeat the last
  cell), built with array ops: each axis's values are cast once to the leaf's dtype and shape
  and gathered by the cells' axis indices, then each seed's individual jitter
  (``spec.apply_individual``: float64 factors on the leaves' current values). Equals
  ``P.stack([cell_params(...) ...])`` leaf by leaf and dtype by dtype (test)."""
  shape = tuple(len(v) for v in cfg["axes"].values())
  flat = np.arange(start, stop)
  if size is not None and size > len(flat):
    flat = np.concatenate([flat, np.full(size - len(flat), stop - 1)])
  idx = np.unravel_index(flat, shape)
  n = len(flat)
  p = jax.tree.map(lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)), base)
  seeds = np.zeros(n, np.int64)
  for a, (name, vals) in enumerate(cfg["axes"].items()):
    if name == "seed":
      leaf, name = P.get(base, "phase0"), "phase0"
      table = np.stack([SP.seed_phase0(v) for v in vals])
      seeds = np.asarray([int(v) for v in vals], np.int64)[idx[a]]
    elif name == RULE:  # a named rule sets several cerebellum leaves, as L.apply_rule
      rules = [L.rule_leaves(v) for v in vals]
      for leaf_name in dict.fromkeys(k for r in rules for k in r):
        full = f"cerebellum.{leaf_name}"
        cur = np.asarray(P.get(p, full))  # (n, ...): the cells' values so far
        sets = np.asarray([leaf_name in r for r in rules])[idx[a]]
        table = np.stack([np.broadcast_to(np.asarray(r.get(leaf_name, 0)), cur.shape[1:])
                          for r in rules]).astype(cur.dtype)
        p = _set_leaf(p, full, np.where(_expand(sets, cur.ndim), table[idx[a]], cur))
      continue
    else:
      leaf = P.get(base, name)
      table = np.stack([np.broadcast_to(np.asarray(v), np.shape(leaf)) for v in vals])
    p = _set_leaf(p, name, table.astype(np.asarray(leaf).dtype)[idx[a]])
  sd = cfg["spec"].individual_sd
  if sd:
    shapes = {m: np.shape(P.get(base, m)) for m in SP.INDIVIDUAL_PARAMS}
    uniq = np.unique(seeds)
    fac = {int(s): SP.individual_factors(int(s), sd, shapes) for s in uniq if s}
    for m in SP.INDIVIDUAL_PARAMS:
      leaf = np.asarray(P.get(p, m))
      f = np.stack([fac[int(s)][m] if s else np.ones(shapes[m]) for s in seeds])
      new = np.where(_expand(seeds != 0, leaf.ndim), leaf.astype(np.float64) * f, leaf)
      p = _set_leaf(p, m, new.astype(leaf.dtype))
  return p


def _expand(mask: np.ndarray, ndim: int) -> np.ndarray:
  return mask.reshape(mask.shape + (1,) * (ndim - 1))


def axis_coord(name: str, vals: list) -> tuple[np.ndarray, dict]:
  """The coordinate of an axis and its attributes: the values as float64, ``cerebellum.rule``
  as strings; a list-valued axis (e.g. ``"cerebellum.y0" = {list = [[-0.1, 0.1], ...]}``) is
  labelled by the value's index, its values (JSON) in the attribute ``values``."""
  if name == RULE:
    return np.asarray(vals, dtype=str), {}
  if any(isinstance(v, (list, tuple)) for v in vals):
    return np.arange(len(vals), dtype=float), {"values": json.dumps(
        [np.asarray(v, float).tolist() for v in vals])}
  return np.asarray(vals, float), {}


def _cell_coords(cfg: dict) -> dict[str, np.ndarray]:
  """Axis name -> its value in every cell (C order); seeds as int64, the rest as
  :func:`axis_coord` labels them."""
  shape = tuple(len(v) for v in cfg["axes"].values())
  idx = np.unravel_index(np.arange(int(np.prod(shape))), shape)
  return {n: (np.asarray(v, np.int64) if n == "seed" else axis_coord(n, v)[0])[idx[a]]
          for a, (n, v) in enumerate(cfg["axes"].items())}


SEGMENT_STEPS = 4000  # physics steps per device call (1 s at 0.25 ms): the progress grain
IN_FLIGHT = 2         # chunks enqueued on the device and not yet fetched by the host
_FETCH = AC.RECORDER_FIELDS + ("overflow",)


class _Engine:
  """The compiled device side of a sweep: init, rollout segments (state donated) and the
  fetch of the recorder buffers, each one jitted, sharded on the batch axis.

  Long protocols (``[sim] segment_s`` > 0, ``rollout.runner``'s streaming): the segments are
  ``segment_s`` long and the recorder on the device is a ring of ``stream_strides`` per leg;
  after each segment the host copies the new strides out (``rollout.StrideSink``) and the ring
  releases their slots (``recorder.release``), so the chunk's device memory does not depend
  on the protocol's length; the fetched buffers are the host's, ``max_strides`` per leg."""

  def __init__(self, hl, sim, batch: int, base: P.Params):
    self.mesh = jax.sharding.Mesh(np.array(jax.local_devices()), ("batch",))
    self.shard = jax.sharding.NamedSharding(self.mesh, jax.sharding.PartitionSpec("batch"))
    n = sim.n_steps(hl.timestep)
    self.stream = sim.events and sim.segment_s > 0
    self.max_strides = sim.max_strides
    seg = max(1, min(n, round(sim.segment_s / hl.timestep) if self.stream else SEGMENT_STEPS))
    self.segments = [seg] * (n // seg) + ([n % seg] if n % seg else [])
    self.steps = n
    vroll = lambda steps: jax.vmap(lambda p, s: R.rollout(
        hl, dataclasses.replace(sim, duration=steps * hl.timestep), p, s)[0])
    one = jax.sharding.NamedSharding(self.mesh, jax.sharding.PartitionSpec())
    sh = self.shard  # every batched input and output split on the batch axis
    init = jax.jit(jax.vmap(lambda p: R.init(hl, p, sim)), in_shardings=sh, out_shardings=sh)
    roll = {s: jax.jit(lambda p, st, f=vroll(s): (lambda o: (o, jnp.max(o.step)))(f(p, st)),
                       in_shardings=(sh, sh), out_shardings=(sh, one), donate_argnums=1)
            for s in set(self.segments)}
    fetch = jax.jit(lambda st: ({k: getattr(st.recorder, k) for k in _FETCH}, st.finite),
                    in_shardings=sh, out_shardings=sh)
    release = jax.jit(lambda st, n: st._replace(recorder=jax.vmap(REC.release)(st.recorder, n)),
                      in_shardings=(sh, sh), out_shardings=sh, donate_argnums=0)
    spec = jax.tree.map(lambda x: jax.ShapeDtypeStruct((batch,) + np.shape(x),
                                                       np.asarray(x).dtype, sharding=self.shard),
                        base)
    t = time.perf_counter()
    self.init = init.lower(spec).compile()
    st_spec = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=self.shard),
                           jax.eval_shape(init, spec))
    self.roll = {s: f.lower(spec, st_spec).compile() for s, f in roll.items()}
    self.fetch = fetch.lower(st_spec).compile()
    if self.stream:
      n_spec = jax.ShapeDtypeStruct((batch, 2), np.int32, sharding=self.shard)
      self.release = release.lower(st_spec, n_spec).compile()
    self.compile_s = time.perf_counter() - t
    self.memory = {}  # XLA's buffer assignment per call: arguments + outputs + temporaries
    for name, c in [("init", self.init), ("segment", self.roll[seg])]:
      try:
        m = c.memory_analysis()
        self.memory[name] = int(m.argument_size_in_bytes + m.output_size_in_bytes
                                + m.temp_size_in_bytes - m.alias_size_in_bytes)
      except Exception:  # noqa: BLE001 - a backend without the analysis
        pass

  def dispatch(self, params_host: P.Params, on_segment=lambda tick: None):
    """Enqueues one chunk; returns (recorder buffers, finite) as device arrays.

    ``on_segment(tick)`` gets, as each rollout segment is enqueued, a scalar that becomes ready
    when that segment is done (progress). On the CPU enqueuing returns at once; on the GPU
    (measured on an H100, issue 16) each call returned only when its computation was about
    done, so this runs in its own thread (``run``). The outputs' device-to-host copies are
    requested here, before anything later is enqueued."""
    p = jax.device_put(params_host, self.shard)
    st = self.init(p)
    sink = R.StrideSink(self.max_strides) if self.stream else None
    for s in self.segments:
      st, tick = self.roll[s](p, st)
      on_segment(tick)
      if sink is not None:  # waits for the segment: its strides to the host, their slots freed
        last = jax.device_get(st.recorder)
        st = self.release(st, jax.device_put(sink.drain(last), self.shard))
    if sink is None:
      out = self.fetch(st)
    else:  # the last copy holds every stride: the release after it only clears copied slots
      rec = sink.recorder(last)
      out = ({k: getattr(rec, k) for k in _FETCH}, st.finite)
    for leaf in jax.tree.leaves(out):
      if isinstance(leaf, jax.Array):
        leaf.copy_to_host_async()
    return out


def analysis_workers() -> int:
  """Worker processes of the host analysis: ``MJX_MOUSE_ANALYSIS_WORKERS`` if set; else none
  on the CPU backend (the device computation uses the host's cores; the analysis runs in the
  main process, beside it), else the host's cores less two (the dispatcher and the writer)."""
  env = os.environ.get("MJX_MOUSE_ANALYSIS_WORKERS")
  if env is not None:
    n = int(env)
    _check(n >= 0, "MJX_MOUSE_ANALYSIS_WORKERS", env, "must be an integer >= 0")
    return n
  if jax.default_backend() == "cpu":
    return 0
  try:
    cores = len(os.sched_getaffinity(0))
  except AttributeError:
    cores = os.cpu_count() or 1
  return max(0, min(32, cores - 2))


def _fmt_s(x: float) -> str:
  return f"{x:7.1f} s"


def run(cfg: dict, resume: bool = False, progress: bool = True, stop_after: int | None = None,
        process: tuple[int, int] | None = None, pl: dict | None = None, log=None) -> Path:
  """Runs every missing chunk of this process's share into ``OUTPUT/results.zarr``; returns
  the store once every chunk of the sweep is in it (else the output directory).

  Per chunk: its params are built as arrays (:func:`chunk_params`), the rollout runs in
  segments of ``SEGMENT_STEPS`` steps (progress), the recorder buffers come back and the host
  analyses them (``analysis.cells``: status, metrics, per-stride parameters; in
  :func:`analysis_workers` processes); the next chunk is enqueued by a dispatcher thread before
  the host fetches and writes the last one, so the device keeps computing while the host
  analyses and writes. Each chunk's region of the store is written, then its marker
  ``chunks/chunk_K.done`` (its timeline and checksums); a killed sweep rerun with ``resume``
  checks every marked region against its checksums (a region whose files no longer match is
  named on stderr and recomputed) and computes only the chunks without a valid marker. A timeline line is logged per chunk, and the run's wall time split (compile, device,
  host analysis, writing) and sustained env-steps/s at the end (also in ``OUTPUT/timing/`` and,
  once complete, the store's attributes).

  ``process = (index, count)`` (default ``(jax.process_index(), jax.process_count())``, i.e.
  the ``jax.distributed`` job, or (0, 1)): this process takes chunks k with
  k % count == index. Processes share nothing but the output directory (a shared file system
  past one host); whichever finishes last writes the final attributes. Runs inside
  :func:`precision` (float64 with ``[sim] x64 = true``).
  """
  with precision(cfg):
    return _run(cfg, resume, progress, stop_after, process, pl, log)


def _run(cfg, resume, progress, stop_after, process, pl, log) -> Path:
  from tqdm import tqdm
  t0 = time.perf_counter()
  index, count = process or (jax.process_index(), jax.process_count())
  _check(isinstance(count, int) and count >= 1, "process count", count, "must be an integer >= 1")
  _check(isinstance(index, int) and 0 <= index < count, "process index", index,
         f"must be an integer in [0, {count})")
  pl = pl or plan(cfg)  # a caller that printed the plan passes it
  out = check_output(cfg, pl, resume, (index, count))
  path = out / ST.NAME
  chunk, n_chunks = _layout(out, pl)
  n_cells = pl["n_cells"]
  cells_of = lambda k: min(n_cells, (k + 1) * chunk) - k * chunk
  mine = [k for k in range(n_chunks) if k % count == index]
  (out / "chunks").mkdir(parents=True, exist_ok=True)
  marker = out / "config.toml"
  if not marker.exists():
    marker.write_text(cfg["text"])
  hl, base, sim = pl["hindlimb"], pl["base"], pl["sim"]
  ST.create(path, n_cells=n_cells, chunk=chunk, n_strides=sim.max_strides, metrics=METRICS,
            stride_vars=STRIDE_VARS, coords=_cell_coords(cfg), attrs=_attrs(cfg, pl, chunk),
            status_meaning=", ".join(f"{i} = {s}" for i, s in enumerate(STATUS))
            + ", -1 = not computed")
  for k in mine:  # --resume keeps only regions that read back as written; the rest is redone
    if _marker(out, k).exists():
      try:
        check_chunk(out, k, k * chunk, k * chunk + cells_of(k))
      except ChunkError as e:
        print(f"sweep: {out / 'chunks'}/{e}; recomputing it", file=sys.stderr, flush=True)
        _marker(out, k).unlink()
  todo = [k for k in mine if not _marker(out, k).exists()]
  done_before = sum(cells_of(k) for k in mine if k not in todo)
  if stop_after is not None:
    todo = todo[:stop_after]
  n_mine = sum(cells_of(k) for k in mine)
  n_dev = jax.local_device_count()
  batch = math.ceil(chunk / n_dev) * n_dev
  if not todo:
    return _maybe_finish(cfg, out, n_chunks, time.perf_counter() - t0)
  say = (lambda s: tqdm.write(s)) if progress else (log or (lambda s: None))
  workers = analysis_workers()
  pool = None
  if workers:
    pool = concurrent.futures.ProcessPoolExecutor(
        workers, mp_context=multiprocessing.get_context("spawn"))
    warm = [pool.submit(AC.warm_up) for _ in range(workers)]  # start them while compiling
  eng = _Engine(hl, sim, batch, base)
  steps = eng.steps
  timing = {"process": f"{index}/{count}", "device": str(jax.devices()[0].device_kind),
            "n_devices": n_dev, "chunk_cells": chunk, "batch": batch, "steps_per_cell": steps,
            "chunks": 0, "cells": 0, "compile_s": eng.compile_s, "device_s": 0.0,
            "host_analysis_s": 0.0, "writing_s": 0.0, "analysis_workers": workers,
            "budget_bytes": pl.get("budget_bytes"), "budget_source": pl.get("budget_source")}
  say(f"compiled in {eng.compile_s:.1f} s (chunk {chunk} cells, batch {batch} on {n_dev} "
      f"device(s), {len(eng.segments)} segments of <= {eng.segments[0]} steps"
      + (f", strides streamed out after each (device ring {sim.stream_strides} per leg)"
         if eng.stream else "") + "; XLA memory per "
      f"call " + ", ".join(f"{k} {v / 2**30:.2f} GiB" for k, v in eng.memory.items())
      + f"; host analysis in {workers or 'no'} worker process(es))")
  if pool is not None:
    concurrent.futures.wait(warm)
    bad = next((f.exception() for f in warm if f.exception() is not None), None)
    if bad is not None:  # e.g. a script without an `if __name__ == "__main__":` guard
      say(f"note: the analysis worker processes did not start ({type(bad).__name__}: "
          f"{str(bad).splitlines()[0] if str(bad) else ''}); analysing in this process")
      pool.shutdown(wait=False, cancel_futures=True)
      pool, workers = None, 0
      timing["analysis_workers"] = 0
  bar = tqdm(total=n_mine * steps, initial=done_before * steps, unit="env-step", unit_scale=True,
             disable=not progress, mininterval=1.0 if sys.stderr.isatty() else 30.0,
             desc=cfg["raw"]["sweep"]["name"] + (f" [process {index}/{count}]" if count > 1
                                                 else ""))
  lock = threading.Lock()
  events: dict[int, dict] = {}
  slots = threading.Semaphore(IN_FLIGHT)  # chunks enqueued and not yet fetched
  abort = threading.Event()
  duration = cfg["raw"]["protocol"]["duration_s"]

  def watch(k, q, n):
    """Background, per chunk: waits for each segment in order (progress), then the outputs."""
    for s in eng.segments:
      q.get().block_until_ready()
      with lock:
        bar.update(n * s)
    jax.block_until_ready(q.get())
    events[k]["ready"] = time.perf_counter() - t0
    say(f"chunk {k}: device done {_fmt_s(events[k]['ready'])}")

  def launch(k):
    """In the dispatcher thread: builds chunk k's params and enqueues it (in the sweep's
    precision: ``jax.enable_x64`` is per thread)."""
    slots.acquire()
    if abort.is_set():
      return None
    with precision(cfg):
      return _launch(k)

  def _launch(k):
    lo, hi = k * chunk, k * chunk + cells_of(k)
    t = time.perf_counter()
    params = chunk_params(cfg, base, lo, hi, size=batch)
    ev = events[k] = {"params_s": time.perf_counter() - t, "dispatch": time.perf_counter() - t0}
    say(f"chunk {k}: dispatched {_fmt_s(ev['dispatch'])} (cells {lo}..{hi})")
    q = queue.SimpleQueue()
    th = threading.Thread(target=watch, args=(k, q, hi - lo), daemon=True)
    th.start()
    out_tree = eng.dispatch(params, on_segment=q.put)
    q.put(out_tree)
    ev["enqueued"] = time.perf_counter() - t0
    return {"k": k, "lo": lo, "hi": hi, "out": out_tree, "watcher": th, "params": params}

  def analyse(rec, finite, pr):
    n = len(finite)
    args = lambda a, b: ({f: rec[f][a:b] for f in _FETCH}, finite[a:b], pr["fast"][a:b],
                         pr["t_split"][a:b], pr["t_post"][a:b], pr["e_max"][a:b], duration)
    if pool is None:
      res, cpu = AC.timed_analyse_batch(*args(0, n))
      return res, cpu
    parts = [pool.submit(AC.timed_analyse_batch, *args(a, b)) for a, b in AC.slices(n, 4 * workers)]
    done = [f.result() for f in parts]
    return AC.merge([r for r, _ in done]), sum(c for _, c in done)

  def finish(launched: dict):
    k, lo, hi, th = launched["k"], launched["lo"], launched["hi"], launched["watcher"]
    rec_d, fin_d = launched.pop("out")  # the future keeps the dict, not the device arrays
    n = hi - lo
    rec = {f: np.asarray(v)[:n] for f, v in rec_d.items()}  # waits for chunk k
    finite = np.asarray(fin_d)[:n]
    del rec_d, fin_d
    slots.release()
    ev = events[k]
    ev["fetched"] = time.perf_counter() - t0
    th.join()
    ev["ready"] = min(ev.get("ready", ev["fetched"]), ev["fetched"])
    p = launched.pop("params")
    pr = {"fast": np.asarray(p.protocol.fast_side)[:n], "t_split": np.asarray(p.protocol.t_split)[:n],
          "t_post": np.asarray(p.protocol.t_post)[:n], "e_max": np.asarray(p.cerebellum.e_max)[:n]}
    data, cpu = analyse(rec, finite, pr)
    ev["analysed"] = time.perf_counter() - t0
    ev["analysis_cpu_s"] = cpu
    ST.write_region(path, lo, data)
    ev["written"] = time.perf_counter() - t0
    counts = {s: int(np.sum(data["status"] == i)) for i, s in enumerate(STATUS)}
    ev.update(chunk=k, lo=lo, hi=hi, cells=n, status=counts, process=f"{index}/{count}")
    ev["checksums"] = ST.checksums(path, list(data), lo, n)
    ev["marked"] = time.perf_counter() - t0
    tmp = _marker(out, k).with_suffix(f".partial{index}")
    tmp.write_text(json.dumps(ev))
    os.replace(tmp, _marker(out, k))  # atomic: a killed sweep never marks half a chunk
    return ev

  # One dispatcher thread enqueues the chunks in order, at most IN_FLIGHT ahead of the host,
  # which fetches, analyses and writes chunk k while chunk k+1 computes.
  timeline = []
  prev_ready = None
  try:
    if os.environ.get("MJX_MOUSE_SWEEP_MAIN_THREAD_DISPATCH"):
      # diagnostic, the order before issue 16: chunk k+1 enqueued by the host's own thread,
      # then chunk k fetched and written (serialised where enqueuing blocks, as on the GPU)
      in_flight = None
      for k in todo:
        launched = launch(k)
        if in_flight is not None:
          timeline.append(finish(in_flight))
          prev_ready = _log_chunk(say, timeline[-1], prev_ready, steps)
        in_flight = launched
      todo = []
      if in_flight is not None:
        timeline.append(finish(in_flight))
        prev_ready = _log_chunk(say, timeline[-1], prev_ready, steps)
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sweep-dispatch") as ex:
      futures = [ex.submit(launch, k) for k in todo]
      try:
        for f in futures:
          timeline.append(finish(f.result()))
          prev_ready = _log_chunk(say, timeline[-1], prev_ready, steps)
      except BaseException:
        abort.set()
        for f in futures:
          f.cancel()
        for _ in range(IN_FLIGHT):
          slots.release()
        raise
  finally:
    if pool is not None:
      pool.shutdown(wait=False, cancel_futures=True)
  bar.close()
  wall = time.perf_counter() - t0
  busy, last = 0.0, 0.0
  for ev in timeline:  # device busy: from when it could start (dispatched, or the last done)
    busy += ev["ready"] - max(ev["dispatch"], last)
    last = ev["ready"]
  n_done = sum(ev["cells"] for ev in timeline)
  tail = timeline[-1]["marked"] - timeline[-1]["ready"] if timeline else 0.0
  timing.update(chunks=len(timeline), cells=n_done, device_s=busy, wall_s=wall,
                host_analysis_s=sum(ev["analysed"] - ev["fetched"] for ev in timeline),
                host_analysis_cpu_s=sum(ev["analysis_cpu_s"] for ev in timeline),
                writing_s=sum(ev["marked"] - ev["analysed"] for ev in timeline),
                params_s=sum(ev["params_s"] for ev in timeline),
                host_tail_s=tail, env_steps=n_done * steps,
                sustained_env_steps_per_s=n_done * steps / max(wall - eng.compile_s, 1e-9),
                device_env_steps_per_s=n_done * steps / max(busy, 1e-9),
                timeline=timeline, finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
  say(_format_timing(timing))
  (out / "timing").mkdir(exist_ok=True)
  tpath = out / "timing" / f"run_{time.strftime('%Y%m%dT%H%M%S')}_{os.getpid()}_p{index}.json"
  tpath.write_text(json.dumps(timing, indent=1))
  return _maybe_finish(cfg, out, n_chunks, wall)


def _log_chunk(say, ev, prev_ready, steps) -> float:
  start = max(ev["dispatch"], prev_ready or 0.0)
  rate = ev["cells"] * steps / max(ev["ready"] - start, 1e-9)
  say(f"chunk {ev['chunk']}: dispatched {_fmt_s(ev['dispatch'])}, device done "
      f"{_fmt_s(ev['ready'])}, fetched {_fmt_s(ev['fetched'])}, analysed "
      f"{_fmt_s(ev['analysed'])}, written {_fmt_s(ev['marked'])} ({ev['cells']} cells, "
      f"{rate:.3g} env-steps/s on the device, host analysis {ev['analysis_cpu_s']:.1f} CPU-s; "
      + ", ".join(f"{v} {s}" for s, v in ev["status"].items() if v) + ")")
  return ev["ready"]


def _format_timing(t: dict) -> str:
  w = t["wall_s"]
  pct = lambda x: f"{100 * x / w:.1f} %" if w > 0 else "-"
  return (f"wall {w:.1f} s = compile {t['compile_s']:.1f} s ({pct(t['compile_s'])}), device "
          f"{t['device_s']:.1f} s ({pct(t['device_s'])}), host analysis "
          f"{t['host_analysis_s']:.2f} s ({pct(t['host_analysis_s'])}; "
          f"{t['host_analysis_cpu_s']:.1f} CPU-s in {t['analysis_workers'] or 'no'} worker(s)), "
          f"writing {t['writing_s']:.2f} s ({pct(t['writing_s'])}); analysis and writing overlap "
          f"the device except after the last chunk: {t['host_tail_s']:.2f} s "
          f"({pct(t['host_tail_s'])}); {t['cells']} cells x {t['steps_per_cell']} steps: "
          f"sustained {t['sustained_env_steps_per_s']:.3g} env-steps/s (wall less compile), "
          f"{t['device_env_steps_per_s']:.3g} while the device was busy")


def _attrs(cfg: dict, pl: dict, chunk: int) -> dict:
  import mujoco
  return {"config": cfg["text"], "run_spec": json.dumps(cfg["spec"].to_dict()),
          "mjx_mouse_version": _package_version(), "git_commit": _git_commit(),
          "jax_version": jax.__version__, "mujoco_version": mujoco.__version__,
          "device": str(jax.devices()[0].device_kind),
          "timestep_s": pl["hindlimb"].timestep, "muscle_substeps": pl["sim"].muscle_substeps,
          "n_devices": jax.local_device_count(), "chunk_cells": chunk, "axes": list(cfg["axes"]),
          "status_meaning": ", ".join(f"{i} = {s}" for i, s in enumerate(STATUS))
          + ", -1 = not computed", "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _maybe_finish(cfg: dict, out: Path, n_chunks: int, wall_s: float) -> Path:
  """Once every chunk is marked: the timing of every run so far into the store's attributes,
  and ``wall_s`` (this process's ``run``, compile included; two processes finishing together
  write one or the other); returns the store."""
  if any(not _marker(out, k).exists() for k in range(n_chunks)):
    return out
  runs = [json.loads(p.read_text()) for p in sorted((out / "timing").glob("run_*.json"))] \
      if (out / "timing").exists() else []
  keys = ("compile_s", "device_s", "host_analysis_s", "host_analysis_cpu_s", "writing_s",
          "wall_s", "env_steps")
  total = {k: float(sum(r.get(k, 0.0) for r in runs)) for k in keys}
  busy_wall = sum(r.get("wall_s", 0.0) - r.get("compile_s", 0.0) for r in runs)
  attrs = {f"timing_{k}": v for k, v in total.items()}
  attrs["timing_sustained_env_steps_per_s"] = total["env_steps"] / busy_wall if busy_wall else 0.0
  attrs["timing_runs"] = json.dumps([{k: v for k, v in r.items() if k != "timeline"}
                                     for r in runs])
  attrs["wall_s"] = float(wall_s)
  attrs["complete"] = True
  attrs["completed"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
  ST.set_attrs(out / ST.NAME, attrs)
  return out / ST.NAME


def _package_version() -> str:
  """Installed version, else the source tree's pyproject.toml (package on PYTHONPATH only)."""
  import importlib.metadata as md
  import tomllib
  try:
    return md.version("mjx-mouse")
  except md.PackageNotFoundError:
    pp = REPO / "pyproject.toml"
    return tomllib.loads(pp.read_text())["project"]["version"] + " (not installed)"


def _git_commit() -> str:
  try:
    return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                          cwd=Path(__file__).parent, check=True).stdout.strip()
  except Exception:  # noqa: BLE001 - not a checkout
    return "unknown"


def result_path(path: str | Path) -> Path | None:
  """The sweep result at ``path``: a ``results.zarr`` store (the directory itself or inside it)
  or a ``dataset.nc`` (the file, or inside the directory when it has no store: results of
  before issue 16, or an export); None if there is none."""
  p = Path(path)
  for c in (p, p / ST.NAME, p / "dataset.nc"):
    if c.name == ST.NAME and (c / "zarr.json").is_file():
      return c
    if c.suffix == ".nc" and c.is_file():
      return c
  return None


def open_store(path: str | Path):
  """The Zarr store, lazily (dims ``cell``, ``limb``, ``stride``; one coordinate per axis
  along ``cell``): ``open_store(p).isel(cell=i)`` reads one cell alone. Same as
  ``xarray.open_zarr(OUTPUT/results.zarr)``."""
  p = result_path(path)
  if p is None or p.suffix == ".nc":
    raise FileNotFoundError(f"{path}: no {ST.NAME} there")
  return ST.open_flat(p)


def attributes(path: str | Path) -> dict:
  """The attributes of the sweep result at ``path`` (store or netCDF), without its data."""
  import xarray as xr
  p = result_path(path)
  if p is None:
    raise FileNotFoundError(f"{path}: no sweep result ({ST.NAME} or dataset.nc) there")
  if p.suffix == ".nc":
    with xr.open_dataset(p, engine="scipy") as ds:
      return dict(ds.attrs)
  return ST.attrs(p)


def _axes_of(config_text: str, names: list[str]) -> dict[str, list]:
  import tomllib
  raw = tomllib.loads(config_text)
  return {a: _axis_values(a, raw["axes"][a]) for a in names}


def load(path: str | Path, strides: bool = True):
  """Opens a sweep result (its directory, ``results.zarr`` or a ``dataset.nc``) as an
  in-memory xarray Dataset with dims (axes..., limb, stride), as ``dataset.nc`` always had;
  status -1 = not computed yet. ``strides=False`` reads the per-cell variables only."""
  import xarray as xr
  p = result_path(path)
  if p is None:
    raise FileNotFoundError(f"{path}: no sweep result ({ST.NAME} or dataset.nc) there")
  if p.suffix == ".nc":
    newer = stale_chunks(p.parent)
    if newer:
      warnings.warn(f"{p}: older than {len(newer)} of its chunks (e.g. {newer[0].name}); "
                    "export it again with `mjx-mouse sweep CONFIG --resume --netcdf`",
                    stacklevel=2)
    ds = xr.load_dataset(p, engine="scipy")
    return ds if strides else ds.drop_vars([v for v in STRIDE_VARS if v in ds])
  flat = ST.open_flat(p)
  if not strides:
    flat = flat.drop_vars([v for v in STRIDE_VARS if v in flat]).drop_dims(["limb", "stride"],
                                                                            errors="ignore")
  flat = flat.load()
  axes = list(flat.attrs["axes"])
  return ST.to_grid(flat, {a: axis_coord(a, v) for a, v in
                          _axes_of(flat.attrs["config"], axes).items()})


def export_netcdf(path: str | Path, dest: str | Path | None = None) -> Path:
  """The sweep result as one netCDF file (default ``OUTPUT/dataset.nc``), via scipy: the
  layout and attributes of the pre-issue-16 ``dataset.nc`` plus the store's."""
  ds = load(path)
  # netCDF 3 attributes: numbers and strings only
  ds.attrs = {k: (int(v) if isinstance(v, bool) else json.dumps(v) if isinstance(v, (list, dict))
                  else v) for k, v in ds.attrs.items() if v is not None}
  p = result_path(path)
  dest = Path(dest) if dest is not None else p.parent / "dataset.nc"
  tmp = dest.with_name(dest.name + f".tmp{os.getpid()}")
  ds.to_netcdf(tmp, engine="scipy")
  os.replace(tmp, dest)
  return dest


def summary_table(ds) -> str:
  """Per-cell metrics as a text table (milliseconds for asymmetries)."""
  df = ds[list(METRICS) + ["status"]].to_dataframe().reset_index()
  for c in METRICS:
    if c.endswith("_s"):
      df[c[:-2] + "_ms"] = 1000 * df.pop(c)
  df["status"] = [STATUS[int(s)] if np.isfinite(s) and s >= 0 else "missing" for s in df["status"]]
  return df.to_string(index=False, float_format=lambda x: f"{x:.2f}")
