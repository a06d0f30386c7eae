"""The sweep result as a Zarr store, written region by region as chunks finish.

Layout (``OUTPUT/results.zarr``, Zarr format 3, readable with ``xarray.open_zarr``): one flat
dimension ``cell`` (the grid's cells in C order, last axis fastest, as ``BatchSpec.cells``),
``limb`` (slow, fast) and ``stride``:

- ``status`` (cell) int8, fill -1 = not computed yet; the ``METRICS`` (cell) float64;
- the per-stride ``STRIDE_VARS`` (cell, limb, stride) float64 (the values the host analysis
  computes, as ``dataset.nc`` held them), in shards of one sweep chunk (the unit one process
  writes: one file per variable and chunk) holding inner chunks of at most ``CELLS_PER_READ``
  cells (the unit a reader fetches: one cell is read without the rest of the store);
- one coordinate per sweep axis along ``cell`` (its value in that cell; strings, as the
  ``cerebellum.rule`` axis's names, in Zarr's variable-length ``string`` type), written at
  creation.

Several processes can write one store: it is created complete (metadata and coordinates) in a
temporary directory and renamed into place, so exactly one creation wins and every process
sees the same arrays; each sweep chunk is one shard-aligned region that exactly one process
writes, and every file is written atomically (zarr's local store writes a temporary file and
renames it). Which chunks are done is recorded outside the store, by the caller's markers, with
the :func:`checksums` of the files written (``engine.resume`` checks them).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
import warnings
import zlib
from pathlib import Path

import numpy as np
import xarray as xr
import zarr

NAME = "results.zarr"
CELLS_PER_READ = 64  # largest per-stride inner chunk: what reading one cell fetches; one cell
# per inner chunk makes writing many cells slow (minutes for 16384 cells on a CPU)
LIMBS = ["slow", "fast"]  # limb 0, 1


def inner_cells(chunk: int) -> int:
  """Cells per inner chunk of the per-stride arrays: the largest divisor of ``chunk`` that is
  at most ``CELLS_PER_READ`` (a shard holds whole inner chunks)."""
  return max(d for d in range(1, min(chunk, CELLS_PER_READ) + 1) if chunk % d == 0)


def create(path: Path, *, n_cells: int, chunk: int, n_strides: int, metrics: tuple,
           stride_vars: tuple, coords: dict[str, np.ndarray], attrs: dict,
           status_meaning: str = "") -> bool:
  """Creates the store at ``path`` unless it exists; True if this call created it.

  ``coords``: axis name -> (n_cells,) value per cell.
  """
  if path.exists():
    return False
  tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
  root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
  root.attrs.update(attrs)
  names = " ".join(coords)
  cell = (chunk,)
  root.create_array("status", shape=(n_cells,), chunks=cell, dtype="int8", fill_value=-1,
                    dimension_names=["cell"],
                    attributes={"coordinates": names, "meaning": status_meaning})
  for m in metrics:
    root.create_array(m, shape=(n_cells,), chunks=cell, dtype="float64", fill_value=np.nan,
                      dimension_names=["cell"], attributes={"coordinates": names})
  inner = inner_cells(chunk)
  for v in stride_vars:
    root.create_array(v, shape=(n_cells, 2, n_strides), shards=(chunk, 2, n_strides),
                      chunks=(inner, 2, n_strides), dtype="float64", fill_value=np.nan,
                      dimension_names=["cell", "limb", "stride"],
                      attributes={"coordinates": names})
  for name, vals in coords.items():
    dtype = np.asarray(vals).dtype
    a = root.create_array(name, shape=(n_cells,), chunks=(max(1, n_cells),),
                          dtype=str if dtype.kind == "U" else dtype,  # Zarr's string type
                          dimension_names=["cell"])
    a[:] = vals
  root.create_array("limb", shape=(2,), dtype="int8", dimension_names=["limb"],
                    attributes={"labels": LIMBS})[:] = np.arange(2, dtype=np.int8)
  root.create_array("stride", shape=(n_strides,), dtype="int64",
                    dimension_names=["stride"])[:] = np.arange(n_strides, dtype=np.int64)
  root.create_array("cell", shape=(n_cells,), chunks=(max(1, n_cells),), dtype="int64",
                    dimension_names=["cell"])[:] = np.arange(n_cells)
  _consolidate(tmp)
  try:
    os.rename(tmp, path)  # atomic; fails if another process created it first
  except OSError:
    shutil.rmtree(tmp, ignore_errors=True)
    if not path.exists():
      raise
    return False
  return True


def chunk_cells(path: Path) -> int:
  """The store's chunk size (cells per sweep chunk)."""
  return int(zarr.open_array(str(path / "status"), mode="r").chunks[0])


def region_files(path: Path, name: str, start: int, n: int) -> list[Path]:
  """The files of variable ``name`` that hold cells [start, start + n) (whole zarr chunks, or
  shards, along ``cell``)."""
  meta = json.loads((path / name / "zarr.json").read_text())  # cheaper than opening the array
  grid, enc = meta["chunk_grid"], meta["chunk_key_encoding"]
  if grid["name"] != "regular" or enc["name"] != "default":
    raise ValueError(f"{path / name}: not a layout of this module ({grid}, {enc})")
  sep = enc.get("configuration", {}).get("separator", "/")
  step = grid["configuration"]["chunk_shape"][0]  # the shard's, with sharding
  rest = [0] * (len(meta["shape"]) - 1)
  return [path / name / sep.join(["c"] + [str(i) for i in [k] + rest])
          for k in range(start // step, (start + n - 1) // step + 1)]


def checksums(path: Path, names, start: int, n: int) -> dict[str, str]:
  """CRC-32 (hex) of the bytes of the files holding cells [start, start + n) of each variable
  in ``names``, ``"absent"`` for a file zarr did not write (all fill values): what a chunk's
  marker holds, to recognise its region later without decoding it."""
  out = {}
  for name in names:
    crc, parts = 0, []
    for f in region_files(path, name, start, n):
      try:
        crc = zlib.crc32(f.read_bytes(), crc)
        parts.append("")
      except FileNotFoundError:
        parts.append("absent")
    out[name] = "absent" if parts and all(parts) else f"{crc:08x}" + "".join(
        f"/{i}" for i, p in enumerate(parts) if p)
  return out


def write_region(path: Path, start: int, data: dict[str, np.ndarray]) -> None:
  """Writes cells [start, start + len) of every variable in ``data`` (a whole shard each).

  The region's old files go first: zarr merges a shard write into the shard already stored
  (it reads it, even when the write covers it whole), so a shard left corrupt by a killed
  write would make the rewrite fail."""
  root = zarr.open_group(str(path), mode="r+")
  for name, values in data.items():
    for f in region_files(path, name, start, len(values)):
      f.unlink(missing_ok=True)
    root[name][start:start + len(values)] = values


def read_region(path: Path, start: int, stop: int, names) -> dict[str, np.ndarray]:
  """Cells [start, stop) of the variables ``names`` (exceptions of a corrupt file pass)."""
  root = zarr.open_group(str(path), mode="r")
  return {n: np.asarray(root[n][start:stop]) for n in names}


def _consolidate(path: Path) -> None:
  """Writes the arrays' metadata into the root ``zarr.json`` (Zarr's consolidated metadata), so
  that ``xarray.open_zarr`` opens the store in one read and without a warning. The arrays'
  metadata never changes after :func:`create`, so this stays true while regions are written."""
  with warnings.catch_warnings():  # "not part of the Zarr format 3 specification": known, wanted
    warnings.filterwarnings("ignore", "Consolidated metadata", UserWarning)
    zarr.consolidate_metadata(str(path))


def set_attrs(path: Path, attrs: dict) -> None:
  """Adds attributes to the root group (one atomic rewrite of its ``zarr.json``, consolidated
  metadata included)."""
  root = zarr.open_group(str(path), mode="r+")
  root.attrs.update(attrs)
  _consolidate(path)


def attrs(path: Path) -> dict:
  """The root group's attributes."""
  return dict(zarr.open_group(str(path), mode="r").attrs)


def open_flat(path: Path):
  """The store as a lazy xarray Dataset (dims cell, limb, stride): ``.isel(cell=i)`` reads one
  cell's inner chunks only."""
  return xr.open_zarr(str(path), consolidated=False, mask_and_scale=False)


def to_grid(flat, axes: dict[str, tuple[np.ndarray, dict]]):
  """The flat dataset (loaded) -> dims (axes..., limb, stride), as ``dataset.nc`` has them;
  ``axes``: axis name -> (its coordinate, the coordinate's attributes)."""
  names = list(axes)
  shape = tuple(len(v) for v, _ in axes.values())
  coords = {n: xr.Variable(n, v, a) for n, (v, a) in axes.items()}
  if "limb" in flat.dims:
    coords.update(limb=[LIMBS[int(i)] for i in flat["limb"].values], stride=flat["stride"].values)
  data = {}
  for name, var in flat.data_vars.items():
    v = var.values
    dims = names + list(var.dims[1:])
    a = dict(var.attrs)
    a.pop("coordinates", None)
    data[name] = (dims, v.reshape(shape + v.shape[1:]), a)
  return xr.Dataset(data, coords=coords, attrs=dict(flat.attrs))
