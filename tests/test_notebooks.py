"""The notebook runner (``notebooks/executor.py``, which the tests and the docs build share): it
counts the figures each cell draws, keeps the executed copy with its key, and refuses a notebook
whose page would lack a figure."""

import hashlib
import importlib.util
from pathlib import Path

import nbformat
import pytest
from nbclient.exceptions import CellExecutionError
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

_spec = importlib.util.spec_from_file_location(
    "executor", Path(__file__).resolve().parent.parent / "notebooks" / "executor.py")
executor = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(executor)


@pytest.fixture
def write(tmp_path, monkeypatch):
    """Write a notebook of these code cells; its executed copy goes to ``tmp_path``, its key
    is the notebook's hash alone (not the package's, which may change while the tests run)."""
    monkeypatch.setattr(executor, "BUILD", tmp_path / "build")
    monkeypatch.setattr(executor, "source_key",
                        lambda notebook: hashlib.sha256(notebook.read_bytes()).hexdigest())

    def write(*sources):
        path = tmp_path / "study.ipynb"
        cells = [new_markdown_cell("# A study"), *map(new_code_cell, sources)]
        nbformat.write(new_notebook(cells=cells), path)
        return path

    return write


def test_figures_counted_shown_and_kept(write):
    path = write("import matplotlib.pyplot as plt\nplt.plot([1, 2])",
                 "fig = plt.figure(); plt.close(fig)\nplt.plot([3]); plt.show()",
                 "print('no figure')")
    nb = executor.execute(path)
    assert nb.metadata["executed"]["figures_drawn"] == [1, 1, 0]
    assert executor.check_figures(nb, path.name) == 2
    assert [c.source for c in nb.cells] == [c.source for c in nbformat.read(path, 4).cells]
    assert executor.kept(path) == nb  # current
    path.write_text(path.read_text().replace("no figure", "still no figure"))
    assert executor.kept(path) is None  # stale


def test_a_figure_lost_to_a_backend_switch_is_refused(write):
    path = write("import matplotlib\nimport matplotlib.pyplot as plt\nmatplotlib.use('Agg')\n"
                 "plt.plot([1, 2]); plt.show()")
    with pytest.raises(RuntimeError, match=r"code cell 1: 2 figure\(s\) drawn, 0 shown"):
        executor.check_figures(executor.execute(path), path.name)


def test_a_failing_cell_names_its_error(write):
    with pytest.raises(CellExecutionError, match="ZeroDivisionError"):
        executor.execute(write("x = 1", "1 / 0"))
