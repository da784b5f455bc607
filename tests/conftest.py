"""Shared fixtures."""

import pytest

from metacap_sim.cli import main


@pytest.fixture
def run_cli(capsys):
    """Run the ``metacap-sim`` command in-process: returns (exit code, stdout, stderr)."""
    def run(*argv):
        with pytest.raises(SystemExit) as stop:
            main(list(argv))
        out = capsys.readouterr()
        return stop.value.code, out.out, out.err

    return run
