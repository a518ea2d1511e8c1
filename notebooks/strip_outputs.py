"""Strip outputs from the notebooks before committing: ``python notebooks/strip_outputs.py``."""

from pathlib import Path

import nbformat

for path in sorted(Path(__file__).resolve().parent.glob("*.ipynb")):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    nbformat.write(nb, path)
    print(f"stripped {path.name}")
