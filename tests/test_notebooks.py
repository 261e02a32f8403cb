"""The notebooks run top to bottom (in a short mode) and are committed without outputs.

Short mode works like papermill: a cell with the short values is injected right after the notebook's
cell tagged ``parameters``; the notebooks themselves hold no logic of their own.
"""

import html
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"

SHORT = {
    "01_swingup": "duration = 6.0\nR_values = [0.002]",
    "02_observe_symbols": "duration = 5.0\nobserver_R_values = [0.001]",
    "03_imitation": "duration = 8.0\nlearner_R_values = [0.002]",
    "04_sweep": "R_values = [0.002, 0.01]\ntrials = 2\nworkers = 1",
    "05_learning": "episodes = 2\nduration = 5.0",
    "06_symbolic_imitation": "trials = 3\nR_values = [0.005]\nstarts = [math.pi / 12]\nteacher_names = [\"paper\", \"slower2.5\"]",
}

RECORDS = {"01_swingup", "03_imitation"}  # the notebooks that record a run


def test_every_notebook_has_a_short_mode():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == sorted(SHORT)


@pytest.mark.parametrize("name", sorted(SHORT))
def test_outputs_are_cleared_in_git(name):
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name}: clear the outputs"


@pytest.mark.slow  # each runs its experiments for real, in a kernel of its own
@pytest.mark.parametrize("name", sorted(SHORT))
def test_notebook_runs(name, tmp_path):
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    (index,) = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    injected = nbformat.v4.new_code_cell(SHORT[name])
    injected.metadata["tags"] = ["injected-parameters"]
    nb.cells.insert(index + 1, injected)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count for c in code), "every code cell ran"
    assert not any(o.get("output_type") == "error" for c in code for o in c.outputs)
    if name in RECORDS:  # the recording is shown in the notebook, not only written beside it
        written = tmp_path / "mosaic-output" / f"{name}.html"
        shown = [o["data"]["text/html"] for c in code for o in c.outputs if "text/html" in o.get("data", {})]
        assert written.is_file() and len(shown) == 1, shown
        assert "<iframe srcdoc=" in shown[0] and html.unescape(shown[0]).count(written.read_text()) == 1
