"""Batched parameter sweeps: validated TOML configs, chunked vmapped runs sharded over the
local devices, atomic per-chunk files, resume, and a labelled xarray dataset.

A config (``sweeps/*.toml``) has the tables ``[sweep]`` (name, output, chunk memory budget),
``[protocol]`` (as ``sweeps/paper.toml``), ``[fixed]`` (overrides by dotted parameter name) and
``[axes]`` (dotted name -> ``{list = [...]}``, ``{linear = [a, b, n]}`` or ``{log = [a, b, n]}``;
the axis ``seed`` jitters the initial CPG phases). Everything is validated before anything is
compiled.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np

from mjx_mouse.core import model, params as P, rollout as R

from mjx_mouse.analysis import gait
from mjx_mouse.config import bounds as B
from mjx_mouse.config import learning as L
from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.config.tables import (PROTOCOL_SCHEMA, check as _check, check_tables,
                                     protocol_spec, read_toml, resolve_controller)
from mjx_mouse.paths import REPO

STATUS = ("ok", "diverged", "no_gait", "buffer_overflow")
STATUS_MEANING = {"ok": "a gait to the end", "diverged": "the state became non-finite (the "
                  "simulation diverged)", "no_gait": "a leg without touchdown for 1 s",
                  "buffer_overflow": "more strides than the recorder holds"}
FAILED = ("diverged", "no_gait")  # results that make `mjx-mouse run` / `experiment` exit 3
NO_GAIT_S = 1.0  # a leg without touchdown for this long (s) means the gait broke down
METRICS = ("early_split_asym_s", "late_split_asym_s", "strides_to_adapt", "tau_adapt_strides",
           "aftereffect_s", "strides_to_deadapt", "baseline_asym_s", "late_post_asym_s",
           "n_split_strides", "n_post_strides",
           # fits that say why they give no value (gait.TAU_CODES), the bounded rule's model
           "tau_adapt_code", "tau_sat_strides", "tau_sat_ci_low", "tau_sat_ci_high",
           "tau_sat_code",
           # period-2 gaits per period (gait.lag1_autocorrelation of DS), stance per limb
           "ds_lag1_baseline", "ds_lag1_split", "ds_lag1_post",
           "period2_baseline", "period2_split", "period2_post",
           "late_split_stance_slow_s", "late_split_stance_fast_s")
STRIDE_VARS = gait.STRIDE_FIELDS

_TABLES = {"sweep": {"name": str, "output": str, "chunk_memory_mb": float},
           "protocol": PROTOCOL_SCHEMA, "fixed": None, "axes": None,
           "sim": {"timestep_s": float, "muscle_substeps": int, "scan_unroll": int,
                   "x64": bool, "max_strides": int, "segment_s": float, "stream_strides": int},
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
  check_tables(raw, _TABLES, optional={"sweep.chunk_memory_mb", "controller.file",
                                      "individuals.sd"} | _SIM_OPTIONAL)
  resolve_controller(raw, path)
  sim = raw.get("sim", {})
  for k in ("timestep_s", "muscle_substeps", "scan_unroll"):
    if k in sim:
      B.check(k, sim[k], f"sim.{k}", ConfigError)
  if "sd" in raw.get("individuals", {}):
    B.check("individual_sd", raw["individuals"]["sd"], "individuals.sd", ConfigError)
  B.check("chunk_memory_mb", raw["sweep"].get("chunk_memory_mb", 1024.0), "sweep.chunk_memory_mb",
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
  axis sets it), ``[sim]`` (``x64 = true``: the float64 reference mode), ``[controller]``,
  ``[fixed]`` and ``[individuals] sd`` (the parameter jitter of each seed)."""
  raw = cfg["raw"]
  sim = dict(raw.get("sim", {}))
  return SP.RunSpec(
      protocol=protocol_spec(raw["protocol"]),
      model=SP.ModelSpec(timestep_s=sim.pop("timestep_s", None), x64=sim.pop("x64", False)),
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


def plan(cfg: dict, chunk: int | None = None) -> dict:
  """Cells, chunk size (from the memory budget and the device count, or ``chunk`` cells, a
  multiple of the device count) and a memory estimate."""
  with precision(cfg):
    return _plan(cfg, chunk)


def _plan(cfg: dict, chunk_size: int | None) -> dict:
  hl, cfg_sim = simulation(cfg)
  base = base_params(cfg)
  per_cell = 4 * _state_bytes(hl, cfg_sim, base)  # carry, its copy, params, outputs (estimate)
  budget = cfg["raw"]["sweep"].get("chunk_memory_mb", 1024.0) * 2**20
  n_dev = jax.local_device_count()
  n_cells = len(cells(cfg))
  largest = max(n_dev, int(budget // per_cell) // n_dev * n_dev)
  n_chunks = math.ceil(n_cells / largest)
  # equal chunks (the last one padded by at most n_dev - 1 + rounding), a multiple of n_dev
  chunk = math.ceil(math.ceil(n_cells / n_chunks) / n_dev) * n_dev
  if chunk_size is not None:
    _check(isinstance(chunk_size, int) and chunk_size >= 1 and chunk_size % n_dev == 0,
           "chunk", chunk_size, f"must be a positive multiple of the {n_dev} device(s)")
    chunk = chunk_size
  return {"n_cells": n_cells, "chunk": chunk, "n_chunks": math.ceil(n_cells / chunk),
          "bytes_per_cell": per_cell, "devices": n_dev, "hindlimb": hl, "base": base,
          "sim": cfg_sim, "steps": cfg_sim.n_steps(hl.timestep)}


def _status(finite: bool, rec, duration: float) -> int:
  if not finite:
    return STATUS.index("diverged")
  if bool(rec.overflow):
    return STATUS.index("buffer_overflow")
  for leg in range(2):
    t = np.asarray(rec.td_t[leg])
    t = np.concatenate([[0.0], t[np.isfinite(t)], [duration]])
    if np.max(np.diff(t)) > NO_GAIT_S:
      return STATUS.index("no_gait")
  return STATUS.index("ok")


def run_status(finite: bool, rec, duration: float) -> str:
  """Status name (:data:`STATUS`) of one run from its finiteness and (unbatched, NumPy)
  recorder; ``duration`` in s. Also used by ``mjx-mouse run`` and ``experiment``."""
  return STATUS[_status(finite, rec, duration)]


def status_counts(ds) -> dict[str, int]:
  """Cells per status name of a sweep dataset."""
  s = np.asarray(ds["status"].values).ravel()
  return {name: int(np.sum(s == i)) for i, name in enumerate(STATUS)}


def _chunk_path(out: Path, k: int) -> Path:
  return out / "chunks" / f"chunk_{k:05d}.npz"


class ChunkError(ValueError):
  """A chunk file that cannot be read, or does not hold the cells it should."""


def read_chunk(path: Path, idx: list[tuple]) -> dict[str, np.ndarray]:
  """Every array of the chunk file ``path``, checked to hold exactly the cells ``idx`` (axis
  index tuples) with every metric and stride variable; ChunkError (one line) otherwise."""
  try:
    with np.load(path) as z:
      arrays = {k: z[k] for k in z.files}  # reads (and CRC-checks) every member
  except Exception as e:  # noqa: BLE001 - truncated / not a zip / bad member: all unreadable
    raise ChunkError(f"{path.name}: unreadable ({type(e).__name__}: {e})") from None
  want = ["index"] + [f"m_{n}" for n in METRICS + ("status",)] + [f"s_{n}" for n in STRIDE_VARS]
  missing = [k for k in want if k not in arrays]
  if missing:
    raise ChunkError(f"{path.name}: lacks {', '.join(missing)}")
  got = arrays["index"]
  if got.shape[0] != len(idx) or not np.array_equal(got.reshape(len(idx), -1),
                                                   np.array(idx, np.int64).reshape(len(idx), -1)):
    raise ChunkError(f"{path.name}: holds other cells than chunk {path.stem} of this config")
  bad = [k for k in want[1:] if arrays[k].shape[:1] != (len(idx),)]
  if bad:
    raise ChunkError(f"{path.name}: {', '.join(bad)} not of {len(idx)} cells")
  return arrays


def _chunk_cells(grid: list, pl: dict, k: int) -> list:
  return grid[k * pl["chunk"]:(k + 1) * pl["chunk"]]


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
  mine = [k for k in range(pl["n_chunks"]) if k % count == index]
  if not resume and any(_chunk_path(out, k).exists() for k in mine):
    raise ConfigError(f"sweep.output = {str(out)!r}: has results; pass --resume to continue")
  return out


def stale_chunks(out: str | Path) -> list[Path]:
  """Chunk files of the sweep output ``out`` written after its ``dataset.nc`` (newest first):
  the dataset does not show them. Empty if there is no dataset."""
  out = Path(out)
  ds = out / "dataset.nc"
  if not ds.is_file():
    return []
  t = ds.stat().st_mtime_ns
  newer = [p for p in (out / "chunks").glob("chunk_*.npz") if p.stat().st_mtime_ns > t]
  return sorted(newer, key=lambda p: p.stat().st_mtime_ns, reverse=True)


def run(cfg: dict, resume: bool = False, progress: bool = True, stop_after: int | None = None,
        process: tuple[int, int] | None = None, pl: dict | None = None) -> Path:
  """Runs every missing chunk of this process's share, then, once every chunk of the sweep
  exists, assembles ``dataset.nc``; returns the dataset path (or the output directory while
  chunks are missing).

  ``process = (index, count)`` (default ``(jax.process_index(), jax.process_count())``, i.e.
  the ``jax.distributed`` job, or (0, 1)): this process takes chunks k with
  k % count == index. Processes share nothing but the output directory (a shared file system
  past one host); whichever finishes last assembles the dataset. Runs inside
  :func:`precision` (float64 with ``[sim] x64 = true``).
  """
  with precision(cfg):
    return _run(cfg, resume, progress, stop_after, process, pl)


def _run(cfg, resume, progress, stop_after, process, pl) -> Path:
  from tqdm import tqdm
  t_start = time.time()
  index, count = process or (jax.process_index(), jax.process_count())
  _check(isinstance(count, int) and count >= 1, "process count", count, "must be an integer >= 1")
  _check(isinstance(index, int) and 0 <= index < count, "process index", index,
         f"must be an integer in [0, {count})")
  pl = pl or plan(cfg)  # a caller that printed the plan passes it
  out = check_output(cfg, pl, resume, (index, count))
  (out / "chunks").mkdir(parents=True, exist_ok=True)
  marker = out / "config.toml"
  if not marker.exists():
    marker.write_text(cfg["text"])
  mine = [k for k in range(pl["n_chunks"]) if k % count == index]
  grid = cells(cfg)
  for k in mine:  # --resume keeps only chunks that read back whole; the others are recomputed
    path = _chunk_path(out, k)
    if path.exists():
      try:
        read_chunk(path, _chunk_cells(grid, pl, k))
      except ChunkError as e:
        print(f"sweep: {out / 'chunks'}/{e}; recomputing it", file=sys.stderr, flush=True)
        path.unlink()
  hl, base, sim = pl["hindlimb"], pl["base"], pl["sim"]
  duration = cfg["raw"]["protocol"]["duration_s"]
  mesh = jax.sharding.Mesh(np.array(jax.local_devices()), ("batch",))
  shard = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
  fn = R.runner(hl, sim, batched=True)  # [sim] segment_s > 0: strides streamed out (long runs)
  todo = [k for k in mine if not _chunk_path(out, k).exists()]
  n_mine = sum(len(grid[k * pl["chunk"]:(k + 1) * pl["chunk"]]) for k in mine)
  bar = tqdm(total=n_mine, initial=n_mine - sum(
      len(grid[k * pl["chunk"]:(k + 1) * pl["chunk"]]) for k in todo), unit="cell",
      disable=not progress, desc=cfg["raw"]["sweep"]["name"] + (
          f" [process {index}/{count}]" if count > 1 else ""))
  def launch(k):
    idx = grid[k * pl["chunk"]:(k + 1) * pl["chunk"]]
    plist = [cell_params(cfg, base, i) for i in idx]
    plist += [plist[-1]] * (pl["chunk"] - len(plist))  # pad the last chunk
    state, _ = fn(jax.device_put(P.stack(plist), shard))  # asynchronous dispatch
    return k, idx, plist, state

  def finish(k, idx, plist, state):
    rec = jax.tree.map(np.asarray, state.recorder)
    finite = np.asarray(state.finite)
    res = {name: [] for name in METRICS + ("status",)}
    strides = {name: [] for name in STRIDE_VARS}
    for c in range(len(idx)):
      one = jax.tree.map(lambda x: x[c], rec)
      s = gait.recorder_strides(one, fast=int(np.asarray(plist[c].protocol.fast_side)))
      st = _status(bool(finite[c]), one, duration)
      m = gait.split_metrics(s, 1, float(plist[c].protocol.t_split), float(plist[c].protocol.t_post),
                             e_max=float(plist[c].cerebellum.e_max))
      for name in METRICS:
        res[name].append(m[name] if st == 0 else np.nan)
      res["status"].append(st)
      for name in STRIDE_VARS:
        strides[name].append(s[name] if st == 0 else np.full_like(s[name], np.nan))
    final = _chunk_path(out, k)
    tmp = final.with_name(final.name + ".partial")
    with open(tmp, "wb") as fh:
      np.savez(fh, index=np.array(idx, dtype=np.int64).reshape(len(idx), -1),
               **{f"m_{n}": np.asarray(v, float) for n, v in res.items()},
               **{f"s_{n}": np.stack(v) for n, v in strides.items()})
    os.replace(tmp, final)  # atomic: a killed sweep never leaves half a chunk
    bar.update(len(idx))

  # The next chunk is dispatched before the host analyses the last one, so the device never
  # waits for the per-stride analysis and file writes.
  if stop_after is not None:
    todo = todo[:stop_after]
  in_flight = None
  for k in todo:
    launched = launch(k)
    if in_flight is not None:
      finish(*in_flight)
    in_flight = launched
  if in_flight is not None:
    finish(*in_flight)
  bar.close()
  if any(not _chunk_path(out, k).exists() for k in range(pl["n_chunks"])):
    return out
  return assemble(cfg, out, pl, tag=str(index), wall_s=time.time() - t_start)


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


def assemble(cfg: dict, out: Path, pl: dict, tag: str = "0", wall_s: float = float("nan")) -> Path:
  """All chunk files -> ``dataset.nc`` (netCDF via scipy) with labelled dims and attrs."""
  import mujoco
  import xarray as xr
  names = list(cfg["axes"])
  shape = tuple(len(v) for v in cfg["axes"].values())
  K = None
  metrics = {n: np.full(shape, np.nan) for n in METRICS + ("status",)}
  strides = {}
  grid = cells(cfg)
  for k in range(pl["n_chunks"]):
    try:
      z = read_chunk(_chunk_path(out, k), _chunk_cells(grid, pl, k))
    except ChunkError as e:  # another process's chunk: its --resume recomputes it
      raise ConfigError(f"sweep.output = {str(out)!r}: chunks/{e}; rerun with --resume to "
                        "recompute it") from None
    idx = tuple(z["index"].T)
    for n in METRICS + ("status",):
      metrics[n][idx] = z[f"m_{n}"]
    for n in STRIDE_VARS:
      a = z[f"s_{n}"]
      if n not in strides:
        K = a.shape[-1]
        strides[n] = np.full(shape + (2, K), np.nan)
      strides[n][idx] = a
  coords = {n: np.asarray(v) if n == RULE else np.asarray(v, float)
            for n, v in cfg["axes"].items()}
  vector = [n for n, c in coords.items() if c.ndim > 1]  # e.g. cerebellum.y0 = [[-v, v], ...]
  for n in vector:  # labelled by the value's index; the values in the coordinate's attrs
    coords[n] = np.arange(len(cfg["axes"][n]), dtype=float)
  coords.update(limb=["slow", "fast"], stride=np.arange(K))
  data = {n: (names, metrics[n]) for n in METRICS}
  data["status"] = (names, metrics["status"].astype(np.int8))
  data.update({n: (names + ["limb", "stride"], strides[n]) for n in STRIDE_VARS})
  ds = xr.Dataset(data, coords=coords)
  for n in vector:
    ds[n].attrs["values"] = json.dumps(np.asarray(cfg["axes"][n], float).tolist())
  ds["status"].attrs["meaning"] = ", ".join(f"{i} = {s}" for i, s in enumerate(STATUS))
  ds.attrs.update({
      "config": cfg["text"], "run_spec": json.dumps(cfg["spec"].to_dict()), "mjx_mouse_version": _package_version(),
      "git_commit": _git_commit(), "jax_version": jax.__version__,
      "mujoco_version": mujoco.__version__, "device": str(jax.devices()[0].device_kind),
      "timestep_s": pl["hindlimb"].timestep, "muscle_substeps": pl["sim"].muscle_substeps,
      "n_devices": jax.local_device_count(),
      "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
      "wall_s": wall_s,  # this process's sweep.run, compile included
  })
  path = out / "dataset.nc"
  tmp = out / f"dataset.tmp{tag}.nc"  # per process: two finishing together never collide
  ds.to_netcdf(tmp, engine="scipy")
  os.replace(tmp, path)
  return path


def load(path: str | Path):
  """Opens a sweep result (``dataset.nc`` or its directory) as an xarray Dataset."""
  import xarray as xr
  path = Path(path)
  if path.is_dir():
    path = path / "dataset.nc"
  newer = stale_chunks(path.parent)
  if newer:
    warnings.warn(f"{path}: older than {len(newer)} of its chunks (e.g. {newer[0].name}); "
                  "reassemble it with `mjx-mouse sweep CONFIG --resume`", stacklevel=2)
  return xr.load_dataset(path, engine="scipy")


def summary_table(ds) -> str:
  """Per-cell metrics as a text table (milliseconds for asymmetries)."""
  df = ds[list(METRICS) + ["status"]].to_dataframe().reset_index()
  for c in METRICS:
    if c.endswith("_s"):
      df[c[:-2] + "_ms"] = 1000 * df.pop(c)
  df["status"] = [STATUS[int(s)] if np.isfinite(s) else "missing" for s in df["status"]]
  return df.to_string(index=False, float_format=lambda x: f"{x:.2f}")
