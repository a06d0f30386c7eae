"""How a sweep is cut into chunks: cells, chunk size (from the device's memory, the config's
caps and the device count) and a memory estimate."""

from __future__ import annotations

import math

import jax
import numpy as np

from mjx_mouse.config.batch import precision, resolve
from mjx_mouse.config.sweep_file import DEFAULT_CHUNK_MEMORY_MB
from mjx_mouse.config.tables import check
from mjx_mouse.core import model, rollout as R
from mjx_mouse.engine.store import CELLS_PER_READ

DEVICE_MEMORY_FRACTION = 0.4  # of the accelerator's free memory per chunk: two are in flight


def state_bytes(hl, sim, params) -> int:
  """Bytes of one simulation's state (``rollout.init``), from shapes alone."""
  shapes = jax.eval_shape(lambda p: R.init(hl, p, sim), params)
  return int(sum(np.prod(s.shape) * s.dtype.itemsize for s in jax.tree.leaves(shapes)))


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
  return (DEFAULT_CHUNK_MEMORY_MB if cap_mb is None else cap_mb) * 2**20, \
      "sweep.chunk_memory_mb (CPU)"


def plan(sweep, chunk: int | None = None) -> dict:
  """Cells, chunk size (from the memory budget and the device count, or ``chunk`` cells, a
  multiple of the device count) and a memory estimate of a ``SweepSpec``, in its precision:
  a dict of ``n_cells``, ``chunk``, ``n_chunks``, ``bytes_per_cell``, ``devices``,
  ``hindlimb`` (Warp's with the contact buffer of one chunk), ``base`` (the base params),
  ``budget_bytes``, ``budget_source``, ``sim`` and ``steps`` (per cell)."""
  with precision(sweep.spec):
    return _plan(sweep, chunk)


def _plan(sweep, chunk_size: int | None) -> dict:
  hl, sim, base, _ = resolve(sweep.spec)
  per_cell = 4 * state_bytes(hl, sim, base)  # carry, its copy, params, outputs (estimate)
  budget, source = chunk_budget(sweep.chunk_memory_mb)
  n_dev = jax.local_device_count()
  n_cells = sweep.batch.n_cells
  largest = max(n_dev, int(budget // per_cell) // n_dev * n_dev)
  cap = sweep.max_chunk_cells
  if cap is not None and cap < largest:
    largest, source = max(n_dev, cap // n_dev * n_dev), "sweep.max_chunk_cells"
  # a chunk sized by the device's memory or max_chunk_cells is a multiple of the store's read
  # unit once it is that large; chunk_memory_mb keeps the chunks it always gave
  unit = math.lcm(n_dev, CELLS_PER_READ)
  rounded = not source.startswith("sweep.chunk_memory_mb") and largest >= unit
  if rounded:
    largest = largest // unit * unit
  n_chunks = math.ceil(n_cells / largest)
  # equal chunks (the last one shorter by at most the rounding), a multiple of n_dev
  chunk = math.ceil(math.ceil(n_cells / n_chunks) / n_dev) * n_dev
  if rounded and chunk >= unit:
    chunk = math.ceil(chunk / unit) * unit  # <= largest, itself a multiple of unit
  if chunk_size is not None:
    check(isinstance(chunk_size, int) and chunk_size >= 1 and chunk_size % n_dev == 0,
          "chunk", chunk_size, f"must be a positive multiple of the {n_dev} device(s)")
    chunk, source = chunk_size, "the caller"
  if hl.backend == "warp":  # Warp's shared contact buffer sized for one chunk
    check(n_dev == 1, "sim.backend", "warp", f"runs on one device only (here {n_dev}: "
          "untested with sharding); use 'jax' or make one device visible")
    hl = model.with_worlds(hl, chunk)
  return {"n_cells": n_cells, "chunk": chunk, "n_chunks": math.ceil(n_cells / chunk),
          "bytes_per_cell": per_cell, "devices": n_dev, "hindlimb": hl, "base": base,
          "budget_bytes": budget, "budget_source": source,
          "sim": sim, "steps": sim.n_steps(hl.timestep)}
