"""Notebooks are executed (so they cannot rot) and stored without outputs."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
FIGURES = {"workspace_analysis.ipynb": 4, "solver_comparison.ipynb": 1}
"""Figures each notebook must embed when executed (inline backend)."""


def test_there_are_notebooks():
    assert {p.name for p in NOTEBOOKS} >= {"workspace_analysis.ipynb", "solver_comparison.ipynb"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{path.name}: strip outputs before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_executes(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    pngs = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(pngs) == FIGURES[path.name], f"{path.name}: {len(pngs)} embedded figures"
    # no matplotlib artist leaked as a cell's value (e.g. "Text(0.5, 1.0, '...')")
    texts = [o["data"]["text/plain"] for o in outputs if o.output_type == "execute_result" and "text/plain" in o.data]
    assert not [t for t in texts if t.startswith(("Text(", "<matplotlib", "[<matplotlib"))], texts
    assert list(tmp_path.iterdir()) == [], "a notebook left files behind"
