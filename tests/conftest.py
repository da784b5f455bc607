"""Shared fixtures."""

import pytest

from metacap_sim.cli import main
from metacap_sim.physics.flow import Orifice
from metacap_sim.laws.library import get_law
from metacap_sim.apps.valve import Valve


@pytest.fixture
def run_cli(capsys):
    """Run the ``metacap-sim`` command in-process: returns (exit code, stdout, stderr)."""
    def run(*argv):
        with pytest.raises(SystemExit) as stop:
            main(list(argv))
        out = capsys.readouterr()
        return stop.value.code, out.out, out.err

    return run


@pytest.fixture(scope="module")
def law():
    """The shipped monostable valve cap."""
    return get_law("valve_cap")


@pytest.fixture(scope="module")
def valve(law):
    """The reference valve of the valve tests: 100 mL, C = 2e-9 m^3/(s Pa), b = 0.3."""
    return Valve(law, 100e-6, Orifice(2e-9, b=0.3))
