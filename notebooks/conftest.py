"""Every notebook here is a test: executed top to bottom once (``executor.execute``), its
executed copy kept in ``build/notebooks/`` for the docs. Each notebook is its own file node, so
that pytest-xdist's ``--dist loadfile`` spreads them over the workers."""

import pytest
from nbclient.exceptions import CellExecutionError

from executor import check_figures, execute


def pytest_collect_file(file_path, parent):
    if file_path.suffix == ".ipynb":
        return NotebookFile.from_parent(parent, path=file_path)
    return None


class NotebookFile(pytest.File):
    def collect(self):
        yield NotebookItem.from_parent(self, name=self.path.stem)


class NotebookItem(pytest.Item):
    def runtest(self):
        check_figures(execute(self.path), self.path.name)

    def repr_failure(self, excinfo):
        if isinstance(excinfo.value, (CellExecutionError, RuntimeError)):
            return str(excinfo.value)
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self.path, None, f"notebook {self.path.name}"
