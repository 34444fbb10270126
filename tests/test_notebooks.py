"""Execute every workflow notebook from top to bottom (committed without outputs)."""

import json
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"

# what each notebook's story must print (beyond running without error)
EXPECTED_TEXT = {
    "linearisation.ipynb": [],
    "identification.ipynb": ["refused: the estimation record lasts", "steps with the fitted set",
                             "the model explains the log: True", "as if clean: refused", "lags the drive"],
    "closed_loop_tuning.ipynb": [],
    "step_modelling.ipynb": ["refused: these step data leave `mu_c` free", "give a skid record at >=",
                             "reached the target on the hidden plant", "truth inside the 95 % intervals: True"],
}


def test_every_notebook_is_listed():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(EXPECTED_TEXT)


@pytest.mark.parametrize("name", sorted(EXPECTED_TEXT))
def test_notebook_is_valid_nbformat_with_cell_ids(name):
    # nbformat 4.5: every cell has a unique id in the file (nbformat.read fills missing ones in memory,
    # with a warning that will become an error)
    raw = json.loads((NOTEBOOKS / name).read_text(encoding="utf-8"))
    ids = [c.get("id") for c in raw["cells"]]
    assert None not in ids and len(set(ids)) == len(ids)
    nbformat.validate(nbformat.from_dict(raw))


@pytest.mark.parametrize("name", sorted(EXPECTED_TEXT))
def test_notebook_runs(name):
    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    # committed without outputs, so the notebook in the repository is what runs here
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=300,
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs)
    for fragment in EXPECTED_TEXT[name]:
        assert fragment in text
