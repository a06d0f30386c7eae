"""Compares two results of the same configs, number by number: before/after a refactor that
must not change behaviour, or two devices.

  python benchmarks/compare_results.py OLD NEW

OLD and NEW are experiment output directories (summary.csv, strides.csv), `mjx-mouse run`
outputs (summary.json and trace.npz: every array of the trace, and the summary's numbers except
``wall_time_s``) or sweep outputs (their directory, results.zarr or a dataset.nc: a dataset.nc
of the older netCDF-only engine compares with a results.zarr). Prints one line per file with the number of values compared,
the number that differ and the largest difference; exit status 1 if any value differs.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np


def _csv(path: Path, keys: list[str]) -> dict:
  with open(path, newline="") as f:
    rows = list(csv.DictReader(f))
  return {tuple(r[k] for k in keys if k in r): r for r in rows}


def _num(v: str) -> float:
  try:
    return float(v)
  except ValueError:
    return np.nan


def compare_csv(a: Path, b: Path, keys: list[str], columns: list[str] | None = None) -> tuple:
  ra, rb = _csv(a, keys), _csv(b, keys)
  if set(ra) != set(rb):
    return len(ra), max(len(ra), len(rb)), float("inf")
  cols = columns or [c for c in next(iter(ra.values())) if c not in keys]
  n = bad = 0
  worst = 0.0
  for k, r in ra.items():
    for c in cols:
      if c not in r:
        continue
      x, y = r[c], rb[k].get(c)
      n += 1
      if x == y:
        continue
      fx, fy = _num(x), _num(y if y is not None else "")
      if np.isnan(fx) and np.isnan(fy) and x.lower() in ("nan", "") and (y or "").lower() in ("nan", ""):
        continue
      bad += 1
      worst = max(worst, abs(fx - fy) if np.isfinite(fx - fy) else float("inf"))
  return n, bad, worst


def _load(p: Path):
  """A sweep result: its directory, results.zarr or a dataset.nc (``sweep.load``)."""
  from mjx_mouse import sweep as S
  return S.load(p)


def compare_dataset(a: Path, b: Path) -> list[tuple]:
  da, db = _load(a), _load(b)
  out = []
  for name in sorted(set(da.coords) & set(db.coords)):  # the axes' values, limb, stride
    x, y = da[name].values, db[name].values
    same = x.shape == y.shape and bool(np.all(x == y))
    out.append((f"coordinate {name}", x.size, 0 if same else x.size, 0.0 if same else float("inf")))
  for name in sorted(set(da.data_vars) & set(db.data_vars)):
    x, y = np.asarray(da[name].values, float), np.asarray(db[name].values, float)
    if x.shape != y.shape:
      out.append((name, x.size, x.size, float("inf")))
      continue
    same = (x == y) | (np.isnan(x) & np.isnan(y))
    diff = np.where(same, 0.0, np.abs(np.nan_to_num(x - y, nan=np.inf)))
    out.append((name, x.size, int((~same).sum()), float(diff.max()) if diff.size else 0.0))
  only = sorted(set(da.data_vars) ^ set(db.data_vars))
  if only:
    print(f"variables in one dataset only (not compared): {only}")
  return out


RUN_SUMMARY_SKIP = ("wall_time_s",)  # the machine's time, not a result


def compare_run(a: Path, b: Path) -> list[tuple]:
  """``mjx-mouse run`` outputs: each array of trace.npz, then the summary's numbers."""
  out = []
  with np.load(a / "trace.npz") as za, np.load(b / "trace.npz") as zb:
    for name in sorted(set(za.files) | set(zb.files)):
      if name not in za.files or name not in zb.files:
        out.append((f"trace.{name}", 0, 1, float("inf")))
        continue
      x, y = np.asarray(za[name], float), np.asarray(zb[name], float)
      if x.shape != y.shape:
        out.append((f"trace.{name}", x.size, x.size, float("inf")))
        continue
      same = (x == y) | (np.isnan(x) & np.isnan(y))
      diff = np.where(same, 0.0, np.abs(np.nan_to_num(x - y, nan=np.inf)))
      out.append((f"trace.{name}", x.size, int((~same).sum()), float(diff.max()) if diff.size else 0.0))
  import json
  sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
  keys = [k for k in sa if isinstance(sa[k], (int, float)) and k not in RUN_SUMMARY_SKIP]
  bad = [k for k in keys if not (sa[k] == sb.get(k) or (isinstance(sb.get(k), float)
                                                      and np.isnan(sa[k]) and np.isnan(sb[k])))]
  worst = max((abs(sa[k] - sb[k]) if isinstance(sb.get(k), (int, float)) else float("inf")
               for k in bad), default=0.0)
  out.append(("summary.json", len(keys), len(bad), worst))
  return out


def main(argv=None) -> int:
  a, b = (Path(x) for x in (argv or sys.argv[1:]))
  rows = []
  if (a / "summary.csv").is_file() or (a / "strides.csv").is_file():
    rows.append(("summary.csv", *compare_csv(a / "summary.csv", b / "summary.csv",
                                             ["ratio", "cerebellum"])))
    if (a / "runs.csv").is_file() or (b / "runs.csv").is_file():  # seed ensembles
      rows.append(("runs.csv", *compare_csv(a / "runs.csv", b / "runs.csv",
                                            ["ratio", "cerebellum", "seed"])))
    rows.append(("strides.csv", *compare_csv(a / "strides.csv", b / "strides.csv",
                                             ["ratio", "cerebellum", "seed", "limb", "stride"])))
  elif (a / "trace.npz").is_file():
    rows += compare_run(a, b)
  else:
    rows += compare_dataset(a, b)
  for name, n, bad, worst in rows:
    print(f"{name:24s} {n:8d} values, {bad:6d} differ, largest difference {worst:.3g}")
  return 1 if any(r[2] for r in rows) else 0


if __name__ == "__main__":
  sys.exit(main())
