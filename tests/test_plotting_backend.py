"""A library never switches matplotlib's backend: importing the package and drawing each of its
figures leaves the backend the user chose (after an ``Agg`` switch, ``plt.show()`` shows nothing,
in a user's Jupyter as on the docs' study pages)."""

import os
import subprocess
import sys

import matplotlib
import numpy as np
import pytest

from metacap_sim import couple, get_law, make_gas, predict_snap
from metacap_sim.laws.family import Family, write_constructed_family
from metacap_sim.apps.fit import fit, synthetic_trace
from metacap_sim.apps.landscape import landscape, plot_landscape
from metacap_sim.solve.results import NetworkResult
from metacap_sim.apps.plotting import plot_coupling, plot_laws, plot_snap
from metacap_sim.network.scene_file import load_scene
from metacap_sim.apps.plotting import plot_geometry, plot_path
from metacap_sim.laws.shell import solve_cap
from metacap_sim.laws.shell_geometry import CapGeometry, NeoHookean

USER_BACKEND = "svg"  # any backend but Agg, which the library used to switch to


@pytest.fixture
def user_backend():
    """The test's process on a backend of the user's choosing; the previous one afterwards."""
    before = matplotlib.get_backend()
    matplotlib.use(USER_BACKEND)
    yield
    matplotlib.use(before)


def test_importing_every_module_leaves_the_backend():
    code = ("import pkgutil, importlib, matplotlib, metacap_sim\n"
            "for m in pkgutil.walk_packages(metacap_sim.__path__, 'metacap_sim.'):\n"
            "    importlib.import_module(m.name)\n"
            "print(matplotlib.get_backend())")
    env = {**os.environ, "MPLBACKEND": USER_BACKEND}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.split()[-1] == USER_BACKEND


def _network_result():
    """A small NetworkResult built by hand (a network run compiles for tens of seconds)."""
    t = np.linspace(0.0, 1.0, 50)
    return NetworkResult(
        scene="two chambers", model="hybrid", solver="Tsit5", t1=1.0, t=t,
        nodes={"chamber": {"p_gauge": 1e4 * t}}, elements={"cap": {"dv": 1e-6 * t}},
        flows={}, events=[{"kind": "snap", "t_s": 0.5}], stats={}, species=("air",),
        element_nodes={"cap": "chamber"}, at_t1={})


def test_every_figure_leaves_the_backend(user_backend, tmp_path):
    cap, actuator = get_law("swimmer_cap"), get_law("bending_actuator")
    law = get_law("metacap_fig1")
    plot_laws([law, cap], tmp_path / "laws.png")
    plot_snap(law, predict_snap(law, [10e-6, 90e-6]), make_gas(), tmp_path / "snap.png")
    plot_coupling(cap, actuator, couple(cap, actuator), tmp_path / "couple.png")

    geometry = CapGeometry.plain(thickness=4.5e-3)
    plot_geometry(geometry, tmp_path / "geometry.png")
    path = solve_cap(geometry, NeoHookean(), elements=20, stop_after_first_peak=True)
    plot_path(path, tmp_path / "path.png")

    write_constructed_family(tmp_path / "family", [3e-3, 5e-3], [4e-3, 6e-3])
    ds = landscape(Family.from_path(tmp_path / "family"), "class,stored_energy_j")
    plot_landscape(ds, tmp_path / "landscape.png")

    valve = load_scene("valve")
    trace = synthetic_trace(valve, 0.5, 100, 100.0, seed=1)
    fit(valve, trace, ["chamber.volume"]).plot(tmp_path / "fit.png")

    _network_result().plot(tmp_path / "network.png")

    assert matplotlib.get_backend() == USER_BACKEND
    assert len(list(tmp_path.glob("*.png"))) == 8
