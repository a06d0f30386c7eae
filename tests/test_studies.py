"""The studies (studies/NAME): each a package with a README, importable, and a client of the
public API of mjx_mouse only (no sys.path edits, no private names of the package)."""

import ast
import importlib

import numpy as np
import pytest

from mjx_mouse.paths import STUDIES_DIR

FILES = sorted(p for p in STUDIES_DIR.rglob("*.py"))
FOLDERS = sorted(p for p in STUDIES_DIR.iterdir() if p.is_dir() and p.name != "__pycache__")


def _module(path) -> str:
  rel = path.relative_to(STUDIES_DIR.parent).with_suffix("")
  return ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)


def test_every_study_folder_is_a_package_with_a_readme():
  assert len(FOLDERS) >= 9
  for d in FOLDERS:
    assert (d / "__init__.py").is_file(), d
    assert (d / "README.md").is_file(), d


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(STUDIES_DIR)))
def test_study_uses_only_public_names_and_no_sys_path(path):
  """No ``sys.path`` anywhere; no ``_name`` imported from, or read off, a module of mjx_mouse or
  of another study (NamedTuple's ``_replace`` / ``_asdict`` / ``_fields`` are public)."""
  tree = ast.parse(path.read_text())
  modules = set()  # local names bound to modules of mjx_mouse or studies
  for node in ast.walk(tree):
    if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in (
        "mjx_mouse", "studies"):
      for a in node.names:
        assert not a.name.startswith("_") or a.name == "__main__", (path, a.name)
        modules.add(a.asname or a.name)
    elif isinstance(node, ast.Import):
      for a in node.names:
        if a.name.split(".")[0] in ("mjx_mouse", "studies"):
          modules.add(a.asname or a.name.split(".")[0])
  for node in ast.walk(tree):
    if isinstance(node, ast.Attribute):
      if isinstance(node.value, ast.Name) and node.value.id in ("sys", "_sys"):
        assert node.attr != "path", f"{path}:{node.lineno}: sys.path"
      if (isinstance(node.value, ast.Name) and node.value.id in modules
          and node.attr.startswith("_") and node.attr not in ("_replace", "_asdict", "_fields")):
        raise AssertionError(f"{path}:{node.lineno}: {node.value.id}.{node.attr}")


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(STUDIES_DIR)))
def test_study_module_imports(path):
  importlib.import_module(_module(path))


def _row_sum(batch, k):
  return float(batch["time"][k].sum()) + batch["offset"]


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # JAX warns about forking
@pytest.mark.parametrize("workers", [1, 2])
def test_map_batch_gives_each_simulation_the_whole_batch(workers):
  from studies.controller_search import search_range as SR
  batch = {"time": np.arange(12.0).reshape(4, 3), "offset": 0.5}
  assert SR.map_batch(_row_sum, batch, workers) == [3.5, 12.5, 21.5, 30.5]
