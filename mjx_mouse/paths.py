"""Where the repository's data folders are (the one home of these paths)."""

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MODELS_DIR = REPO / "models"   # hindlimb.xml, muscles.toml, controller.toml
SWEEPS_DIR = REPO / "sweeps"   # shipped sweep / experiment / tuning configs
