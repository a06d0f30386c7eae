"""JAX settings every command shares."""

from __future__ import annotations

import os
from pathlib import Path

import jax


def enable_compilation_cache() -> None:
  """JAX persistent compilation cache (``MJX_MOUSE_CACHE`` or ~/.cache/mjx_mouse/jax)."""
  path = os.environ.get("MJX_MOUSE_CACHE", str(Path.home() / ".cache" / "mjx_mouse" / "jax"))
  jax.config.update("jax_compilation_cache_dir", path)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
