"""Output locations checked before any work: the directory can be created and written.

:func:`check_dir` creates nothing: it finds the nearest existing ancestor of the path, which
must be a directory in which a file can be created (a probe file is made and removed at once),
so a file in the way or a read-only location is a one-line error before anything is compiled.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from mjx_mouse.config.errors import UsageError


def check_dir(key: str, path: str | os.PathLike, error: type = UsageError) -> Path:
  """``path`` as a Path if it is, or can be created as, a writable directory; else raises
  ``error`` naming ``key`` and the value."""
  p = Path(path)
  value = str(path)
  if p.exists() and not p.is_dir():
    raise error(f"{key} = {value!r}: is a file, not a directory")
  existing = p
  while not existing.exists():  # walk up to what is there (is_dir / exists resolve '..')
    if existing.parent == existing:
      break
    existing = existing.parent
  if existing != p and not existing.is_dir():
    raise error(f"{key} = {value!r}: cannot be created, {str(existing)!r} is a file")
  try:
    with tempfile.TemporaryFile(dir=existing, prefix=".mjx-mouse-write-check-"):
      pass
  except OSError as e:
    where = "" if existing == p else f" ({str(existing)!r})"
    raise error(f"{key} = {value!r}: not writable{where}: {e.strerror or e}") from None
  return p


def check_stem(key: str, stem: str | os.PathLike, suffixes, error: type = UsageError) -> Path:
  """An output stem (``runs/render/gait`` -> ``gait.mp4``, ``gait.gif``): its directory is
  writable (:func:`check_dir`) and no ``stem.SUFFIX`` is a directory."""
  s = Path(stem)
  check_dir(key, s.parent, error)
  for suf in suffixes:
    f = s.parent / f"{s.name}.{suf}"
    if f.is_dir():
      raise error(f"{key} = {str(stem)!r}: {str(f)!r} is a directory")
  return s


def atomic_write(path: Path, text: str) -> None:
  """Writes via a temporary file in the same directory and os.replace (never half a file)."""
  tmp = path.with_name(path.name + ".tmp")
  with open(tmp, "w") as f:
    f.write(text)
    f.flush()
    os.fsync(f.fileno())
  os.replace(tmp, path)
