"""``mjx-mouse summarize``: the per-cell summary table of a sweep result (with a seed axis: the
statistics over the seeds)."""

from __future__ import annotations

import sys
from pathlib import Path

from mjx_mouse import sweep as S
from mjx_mouse.analysis import stats
from mjx_mouse.config.errors import UsageError


def main(args) -> int:
  p = Path(args.results)
  found = S.result_path(p)
  if found is None:
    raise UsageError(f"RESULTS = {args.results!r}: no sweep result ({S.STORE_NAME} or dataset.nc) "
                     "there")
  if found.suffix == ".nc":
    newer = S.stale_chunks(found.parent)
    if newer:
      raise UsageError(f"RESULTS = {args.results!r}: dataset.nc is older than {len(newer)} of "
                       f"its chunks (e.g. {newer[0].name}); export it again with `mjx-mouse "
                       "sweep CONFIG --resume --netcdf`, or summarize the directory")
  try:
    ds = S.load(found, strides=False)
  except (OSError, ValueError, TypeError, KeyError) as e:  # not netCDF / Zarr, or not a sweep's
    raise UsageError(f"RESULTS = {args.results!r}: not a sweep dataset "
                     f"({str(e).strip().splitlines()[0]})") from None
  missing = S.status_counts(ds).get("missing", 0)
  if missing:
    print(f"note: {missing} of {ds['status'].size} cells not computed yet (status missing); "
          f"`mjx-mouse sweep CONFIG --resume` computes them", file=sys.stderr)
  if "status" not in ds:
    raise UsageError(f"RESULTS = {args.results!r}: not a sweep dataset (no status variable)")
  if "seed" in ds.dims and ds.sizes["seed"] > 1:
    print(stats.seed_table(ds))  # statistics over the seeds ("individuals")
  else:
    print(S.summary_table(ds))
  return 0
