"""Where the repository's data folders are (the one home of these paths)."""

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MODELS_DIR = REPO / "models"     # hindlimb.xml, muscles.toml, controller.toml (the default)
CONTROLLERS_DIR = MODELS_DIR / "controllers"  # the other controller files (README.md: the index)
CONFIGS_DIR = REPO / "configs"   # shipped sweep / experiment / tuning configs (tuning problems: tuning/)
STUDIES_DIR = REPO / "studies"   # studies: one folder each, run as python -m studies.NAME
