"""Execute notebooks/closed_loop_tuning.ipynb (issue 5) from top to bottom."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "closed_loop_tuning.ipynb"


def test_closed_loop_tuning_notebook_runs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    # committed without outputs, so the notebook in the repository is what runs here
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=300,
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
