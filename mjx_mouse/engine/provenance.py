"""What a result records of where it was computed: the package version, the git commit, and
the attributes of a sweep's store."""

from __future__ import annotations

import importlib.metadata as md
import json
import subprocess
import time
import tomllib
from pathlib import Path

import jax
import mujoco

from mjx_mouse.analysis.cells import STATUS
from mjx_mouse.paths import REPO

STATUS_MEANING = ", ".join(f"{i} = {s}" for i, s in enumerate(STATUS)) + ", -1 = not computed"


def package_version() -> str:
  """Installed version, else the source tree's pyproject.toml (package on PYTHONPATH only)."""
  try:
    return md.version("mjx-mouse")
  except md.PackageNotFoundError:
    pp = REPO / "pyproject.toml"
    return tomllib.loads(pp.read_text())["project"]["version"] + " (not installed)"


def git_commit() -> str:
  """The commit of the source tree, or ``"unknown"`` outside a checkout."""
  try:
    return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                          cwd=Path(__file__).parent, check=True).stdout.strip()
  except Exception:  # noqa: BLE001 - not a checkout
    return "unknown"


def sweep_attrs(sweep, pl: dict, chunk: int) -> dict:
  """The attributes a sweep's store is created with: its config and run specification, the
  versions, the device, the time step, the chunking and the axes."""
  return {"config": sweep.text, "run_spec": json.dumps(sweep.spec.to_dict()),
          "mjx_mouse_version": package_version(), "git_commit": git_commit(),
          "jax_version": jax.__version__, "mujoco_version": mujoco.__version__,
          "device": str(jax.devices()[0].device_kind),
          "timestep_s": pl["hindlimb"].timestep, "muscle_substeps": pl["sim"].muscle_substeps,
          "n_devices": jax.local_device_count(), "chunk_cells": chunk,
          "axes": list(sweep.axes), "status_meaning": STATUS_MEANING,
          "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
