"""What the studies record of the code that produced their files."""

import subprocess

from mjx_mouse.paths import REPO


def git_commit() -> str:
  """The checkout's HEAD commit (full SHA), "unknown" outside a git checkout."""
  try:
    return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                          cwd=REPO, check=True).stdout.strip()
  except Exception:  # noqa: BLE001 - not a checkout, or no git
    return "unknown"
