"""Every notebooks/*.ipynb is stored without outputs and runs without a cell error.

Notebooks are executed with nbclient in a fresh kernel, from the notebooks/ directory, with
``MJX_MOUSE_NB_SMALL=1`` (each notebook then selects a tiny protocol or sweep, well under
1.5 min on 2 CPU cores) and ``MJX_MOUSE_NB_OUT`` set to a temporary directory for everything
they write. A new notebook is picked up automatically and must honour both variables.
"""

from pathlib import Path

import nbformat
import pytest

NB_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))
IDS = [p.stem for p in NOTEBOOKS]


def test_the_notebooks_are_found():
  names = {p.name for p in NOTEBOOKS}
  assert {"01_paper_reproduction.ipynb", "02_sweep_analysis.ipynb"} <= names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_stored_without_outputs(path):
  nb = nbformat.read(path, as_version=4)
  nbformat.validate(nb)
  code = [c for c in nb.cells if c.cell_type == "code"]
  assert code, f"{path.name}: no code cells"
  for i, c in enumerate(code):
    assert c.outputs == [] and c.execution_count is None, (
        f"{path.name}: code cell {i} has stored outputs; clear them before committing")


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_runs(path, tmp_path, monkeypatch):
  from nbclient import NotebookClient
  monkeypatch.setenv("MJX_MOUSE_NB_SMALL", "1")
  monkeypatch.setenv("MJX_MOUSE_NB_OUT", str(tmp_path))
  monkeypatch.setenv("MPLBACKEND", "Agg")
  nb = nbformat.read(path, as_version=4)
  client = NotebookClient(nb, timeout=600, kernel_name="python3",
                          resources={"metadata": {"path": str(NB_DIR)}})
  client.execute()  # raises CellExecutionError naming the cell on any error
  errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
            if o.output_type == "error"]
  assert not errors
  images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
            if "image/png" in o.get("data", {})]
  assert images, f"{path.name}: showed no figure"
  pngs = sorted(tmp_path.rglob("*.png"))
  assert pngs, f"{path.name}: wrote no figure under MJX_MOUSE_NB_OUT"
  for png in pngs:  # every figure is saved as PNG and PDF
    assert png.with_name(png.name[:-4] + ".pdf").is_file(), f"{png.name} has no PDF"
