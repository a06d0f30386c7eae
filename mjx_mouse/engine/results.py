"""Reading a sweep's results back: the store (lazily, or as a labelled grid), its attributes,
the netCDF export, status counts, the summary table and the stored run specification."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

from mjx_mouse.analysis.cells import METRICS, STATUS, STRIDE_VARS
from mjx_mouse.config import spec as SP
from mjx_mouse.config.batch import axis_coord
from mjx_mouse.config.sweep_file import axes_of
from mjx_mouse.config.tables import check
from mjx_mouse.engine import store as ST
from mjx_mouse.engine.resume import stale_chunks


def result_path(path: str | Path) -> Path | None:
  """The sweep result at ``path``: a ``results.zarr`` store (the directory itself or inside it)
  or a ``dataset.nc`` (the file, or inside the directory when it has no store: older results,
  or an export); None if there is none."""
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
  p = result_path(path)
  if p is None:
    raise FileNotFoundError(f"{path}: no sweep result ({ST.NAME} or dataset.nc) there")
  if p.suffix == ".nc":
    with xr.open_dataset(p, engine="scipy") as ds:
      return dict(ds.attrs)
  return ST.attrs(p)


def load(path: str | Path, strides: bool = True):
  """Opens a sweep result (its directory, ``results.zarr`` or a ``dataset.nc``) as an
  in-memory xarray Dataset with dims (axes..., limb, stride), as ``dataset.nc`` always had;
  status -1 = not computed yet. ``strides=False`` reads the per-cell variables only."""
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
                          axes_of(flat.attrs["config"], axes).items()})


def export_netcdf(path: str | Path, dest: str | Path | None = None) -> Path:
  """The sweep result as one netCDF file (default ``OUTPUT/dataset.nc``), via scipy: the
  layout and attributes of the older ``dataset.nc`` plus the store's."""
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


def summary_table(ds) -> str:
  """Per-cell metrics as a text table (milliseconds for asymmetries)."""
  df = ds[list(METRICS) + ["status"]].to_dataframe().reset_index()
  for c in METRICS:
    if c.endswith("_s"):
      df[c[:-2] + "_ms"] = 1000 * df.pop(c)
  df["status"] = [STATUS[int(s)] if np.isfinite(s) and s >= 0 else "missing" for s in df["status"]]
  return df.to_string(index=False, float_format=lambda x: f"{x:.2f}")


def stored_spec(ds) -> SP.RunSpec:
  """The base run specification stored with a sweep dataset; ConfigError if a file it names
  has changed since the sweep ran (its cells would no longer re-simulate exactly)."""
  d = json.loads(ds.attrs["run_spec"])
  changed = SP.check_files(d)
  check(not changed, "run_spec files", changed, "changed since the sweep ran")
  return SP.RunSpec.from_dict(d)
