"""Resuming a sweep: the output directory's layout, one marker per finished chunk (its
timeline, cell range and the checksums of the files written), and the checks of both."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from mjx_mouse.analysis.cells import METRICS, STRIDE_VARS
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.engine import store as ST


def marker(out: Path, k: int) -> Path:
  """Written (atomically) once chunk k's region of the store is complete: its timeline, cell
  range and the checksums of the files written (``store.checksums``)."""
  return Path(out) / "chunks" / f"chunk_{k:05d}.done"


def write_marker(out: Path, k: int, event: dict, tag: str) -> None:
  """Marks chunk k done with ``event`` (JSON), atomically: a killed sweep never marks half a
  chunk (``tag`` names this process's temporary file)."""
  tmp = marker(out, k).with_suffix(f".partial{tag}")
  tmp.write_text(json.dumps(event))
  os.replace(tmp, marker(out, k))


class ChunkError(ValueError):
  """A chunk whose marker cannot be read, or whose region of the store no longer holds the
  files its marker says were written."""


def check_chunk(out: Path, k: int, lo: int, hi: int) -> None:
  """Checks chunk k's region [lo, hi) of ``OUTPUT/results.zarr`` against its marker: the cell
  range and the checksum of the files of every variable (``store.checksums``: a truncated,
  rewritten or lost file no longer matches, and nothing is decoded); ChunkError (one line)
  otherwise."""
  name = marker(out, k).name
  try:
    m = json.loads(marker(out, k).read_text())
  except (OSError, ValueError) as e:
    raise ChunkError(f"{name}: unreadable marker ({type(e).__name__}: {e})") from None
  if (m.get("lo"), m.get("hi")) != (lo, hi) or not isinstance(m.get("checksums"), dict):
    raise ChunkError(f"{name}: marks cells {m.get('lo')}..{m.get('hi')}, not {lo}..{hi} of "
                     "this config (or has no checksums)")
  want = ("status",) + METRICS + STRIDE_VARS
  got = ST.checksums(Path(out) / ST.NAME, want, lo, hi - lo)
  bad = [v for v in want if got[v] != m["checksums"].get(v)]
  if bad:
    raise ChunkError(f"{name}: its region of {ST.NAME} differs from what was written "
                     f"({', '.join(bad[:3])}{', ...' if len(bad) > 3 else ''})")


def layout(out: Path, pl: dict) -> tuple[int, int]:
  """(cells per chunk, chunks): the existing store's (a resume keeps its chunking, whatever
  this device's memory gives), else the plan's."""
  path = Path(out) / ST.NAME
  chunk = ST.chunk_cells(path) if (path / "zarr.json").is_file() else pl["chunk"]
  return chunk, math.ceil(pl["n_cells"] / chunk)


def chunks_done(out: Path, pl: dict) -> tuple[int, int]:
  """(chunks marked done, chunks) of the output ``out`` (``mjx-mouse sweep --dry-run``)."""
  n_chunks = layout(out, pl)[1]
  return sum(marker(out, k).exists() for k in range(n_chunks)), n_chunks


def check_output(sweep, pl: dict, resume: bool, process: tuple[int, int] = (0, 1)) -> Path:
  """The output directory of ``sweep``, refused (ConfigError) if it holds another config's
  sweep, or results of this one without ``resume``. Creates nothing; ``mjx-mouse sweep
  --dry-run`` runs it too."""
  out = Path(sweep.output)
  config = out / "config.toml"
  if config.is_file() and config.read_text() != sweep.text:
    raise ConfigError(f"sweep.output = {str(out)!r}: holds a sweep of another config; "
                      "choose another output or delete it")
  index, count = process
  n_chunks = layout(out, pl)[1]
  mine = [k for k in range(n_chunks) if k % count == index]
  if not resume and any(marker(out, k).exists() for k in mine):
    raise ConfigError(f"sweep.output = {str(out)!r}: has results; pass --resume to continue")
  return out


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
