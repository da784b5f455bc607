"""Executes a study notebook once and keeps the result, for the tests and the docs alike.

``pytest`` runs every notebook through :func:`execute` (``notebooks/conftest.py``), which writes
the executed copy to ``build/notebooks/<name>.ipynb``; the docs build (``docs/gen_pages.py``)
takes that copy (:func:`kept`) when it was made from the same notebook and the same package,
and executes the notebook itself otherwise. Either way every figure the notebook draws
must be on its page: :func:`check_figures` compares, cell by cell, the matplotlib figures that
were open when they were due to be shown (at ``plt.show()`` and at the end of the cell) with the
figures in the cell's outputs. This module needs nbclient and ipykernel, not pytest.
"""

import hashlib
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "build" / "notebooks"
TIMEOUT_S = 300  # per cell

# Run in the kernel before the notebook: count the pyplot figures open at each plt.show() and
# at the end of each cell (before the inline backend shows and closes them).
_COUNT_FIGURES = """\
def _setup():
    import matplotlib.pyplot as plt
    from matplotlib._pylab_helpers import Gcf

    due = [0]
    show = plt.show

    def count(*args, **kwargs):
        due[0] += len(Gcf.get_all_fig_managers())

    def counted_show(*args, **kwargs):
        count()
        return show(*args, **kwargs)

    plt.show = counted_show
    get_ipython().events.callbacks["post_execute"].insert(0, count)
    return due


_figures_due = _setup()
del _setup
"""
_TAKE_COUNT = "print(_figures_due[0]); _figures_due[0] = 0"


def source_key(notebook):
    """A hash of the notebook and of the package's code and data: an executed copy with
    another key is stale."""
    digest = hashlib.sha256(Path(notebook).read_bytes())
    files = [*(ROOT / "metacap_sim").rglob("*.py"), *(ROOT / "data").rglob("*")]
    for path in sorted(p for p in files if p.is_file() and "__pycache__" not in p.parts):
        digest.update(str(path.relative_to(ROOT)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _run_hidden(client, source):
    """Run ``source`` in the notebook's kernel without keeping it in the notebook (nbclient
    stores each cell it runs at its index, so it is appended for the run); its printed text."""
    cell = nbformat.v4.new_code_cell(source)
    client.nb.cells.append(cell)
    client.execute_cell(cell, len(client.nb.cells) - 1, store_history=False)
    client.nb.cells.pop()
    return "".join(o.get("text", "") for o in cell.outputs if o.output_type == "stream")


def execute(notebook):
    """Execute ``notebook`` (a path) top to bottom in its own folder; raises
    ``nbclient.exceptions.CellExecutionError`` with the failing cell's source and traceback.
    Writes the executed copy, with the source key and the figures each code cell drew, to
    ``build/notebooks/`` and returns it."""
    notebook = Path(notebook)
    key = source_key(notebook)
    nb = nbformat.read(notebook, as_version=4)
    client = NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(notebook.parent)}})
    drawn = []
    with client.setup_kernel():
        _run_hidden(client, _COUNT_FIGURES)
        for index, cell in enumerate(nb.cells):
            if cell.cell_type == "code":
                client.execute_cell(cell, index)
                drawn.append(int(_run_hidden(client, _TAKE_COUNT)))
    nb.metadata["executed"] = {"source_key": key, "figures_drawn": drawn}
    BUILD.mkdir(parents=True, exist_ok=True)
    partial = BUILD / f".{notebook.name}.partial"
    nbformat.write(nb, partial)
    partial.replace(BUILD / notebook.name)
    return nb


def kept(notebook):
    """The executed copy of ``notebook`` in ``build/notebooks/`` if it is current, else None."""
    notebook = Path(notebook)
    copy = BUILD / notebook.name
    if copy.exists():
        nb = nbformat.read(copy, as_version=4)
        if nb.metadata.get("executed", {}).get("source_key") == source_key(notebook):
            return nb
    return None


def _is_figure(output):
    data = output.get("data", {})
    return (any(kind.startswith("image/") for kind in data)
            and data.get("text/plain", "").startswith("<Figure"))


def check_figures(nb, name):
    """Raise ``RuntimeError`` unless each code cell of the executed notebook ``nb`` shows every
    figure it drew; returns the number of images (figures and displayed files) it shows."""
    drawn = nb.metadata["executed"]["figures_drawn"]
    cells = [c for c in nb.cells if c.cell_type == "code"]
    for number, (cell, n) in enumerate(zip(cells, drawn, strict=True), start=1):
        shown = sum(map(_is_figure, cell.outputs))
        if shown != n:
            raise RuntimeError(f"{name}, code cell {number}: {n} figure(s) drawn, {shown} shown "
                               "(was matplotlib's backend switched, e.g. to Agg?)")
    return sum(any(k.startswith("image/") for k in o.get("data", {}))
               for c in cells for o in c.outputs)
