"""What the figures say (issue 24): one legend entry per distinct thing, every shading and
mark explained, titles that do not repeat themselves, and the benchmark charts readable at the
docs' page width. Each figure is caught as it is saved (its artists are inspected after the
function returns); every input is cheap (algebraic or quadrature results, no JAX run)."""

import json
import sys
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

from metacap_sim import get_law, make_gas, predict_snap
from metacap_sim.solve.results import NetworkResult
from metacap_sim.apps.plotting import plot_geometry, plot_snap
from metacap_sim.laws.shell_geometry import CapGeometry

ROOT = Path(__file__).resolve().parent.parent
DOCS_WIDTH_IN = 7.2  # the docs' content column (about 690 px at 96 px per inch)


@pytest.fixture
def saved(monkeypatch):
    """The figures saved while the test runs, in order."""
    figures = []
    original = Figure.savefig

    def savefig(self, *args, **kwargs):
        figures.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return figures


def legend_labels(fig):
    """{legend: its labels} for every legend of ``fig`` (axes' and figure's)."""
    legends = [ax.get_legend() for ax in fig.axes] + list(fig.legends)
    return {leg: [t.get_text() for t in leg.get_texts()] for leg in legends if leg is not None}


def assert_no_duplicate_entries(fig):
    for labels in legend_labels(fig).values():
        twice = [lab for lab, n in Counter(labels).items() if n > 1]
        assert not twice, f"legend entries listed more than once: {twice}"


def all_labels(fig):
    return [lab for labels in legend_labels(fig).values() for lab in labels]


# ------------------------------------------------------------------------------ geometry

@pytest.mark.parametrize("geometry, entries", [
    (CapGeometry.plain(thickness=2.25e-3), 1),
    (CapGeometry(ring_thickness=4e-3, rib_thickness=8e-3), 3),
])
def test_geometry_legend_lists_each_part_once(saved, tmp_path, geometry, entries):
    plot_geometry(geometry, tmp_path / "geometry.png")
    (fig,) = saved
    labels = all_labels(fig)
    assert len(labels) == entries and len(set(labels)) == entries
    assert sum(lab.startswith("shell t = ") for lab in labels) == 1


def test_geometry_legend_hides_no_dimension(saved, tmp_path):
    """The legend sits below the section, clear of the R and phi texts it used to cover."""
    plot_geometry(CapGeometry(ring_thickness=4e-3, rib_thickness=8e-3), tmp_path / "g.png")
    (fig,) = saved
    fig.canvas.draw()
    section = fig.axes[0]
    box = section.get_legend().get_window_extent()
    for text in section.texts:
        assert not box.overlaps(text.get_window_extent()), text.get_text()


# ------------------------------------------------------------------------------ snap

def test_snap_legend_explains_the_shaded_release_and_the_points(saved, tmp_path):
    law = get_law("metacap_fig1")
    plot_snap(law, predict_snap(law, [10e-6, 90e-6]), make_gas(), tmp_path / "snap.png")
    (fig,) = saved
    assert_no_duplicate_entries(fig)
    labels = legend_labels(fig)[fig.axes[0].get_legend()]
    shaded = [lab for lab in labels if lab.startswith("shaded:")]
    assert len(shaded) == 1 and "dE_air" in shaded[0] and "gas" in shaded[0]
    assert any("onset" in lab and "landing" in lab for lab in labels)
    assert sum("V0 =" in lab for lab in labels) == 2  # one gas curve per chamber volume


def test_law_and_coupling_figures_list_each_entry_once(saved, tmp_path):
    from metacap_sim import couple
    from metacap_sim.apps.plotting import plot_coupling, plot_laws

    cap, actuator = get_law("swimmer_cap"), get_law("bending_actuator")
    plot_laws([get_law("metacap_fig1"), cap, get_law("valve_cap")], tmp_path / "laws.png")
    plot_coupling(cap, actuator, couple(cap, actuator), tmp_path / "couple.png")
    laws, coupling = saved
    for fig in saved:
        assert_no_duplicate_entries(fig)
    assert len(all_labels(laws)) == 3
    assert any(lab.startswith("actuator release") for lab in all_labels(coupling))


# ------------------------------------------------------------------------------ landscape

def test_landscape_map_explains_its_shading(saved, tmp_path):
    pytest.importorskip("xarray")
    pytest.importorskip("zarr")
    from metacap_sim.laws.family import Family, write_constructed_family
    from metacap_sim.apps.landscape import landscape, plot_landscape

    write_constructed_family(tmp_path / "family", [2e-3, 11e-3], [3e-3, 9e-3])
    ds = landscape(Family.from_path(tmp_path / "family"), "class,stored_energy_j")
    assert set(ds["class"].values.ravel()) == {"bistable", "monostable"}
    plot_landscape(ds, tmp_path / "landscape.png")
    (fig,) = saved
    assert_no_duplicate_entries(fig)
    labels = all_labels(fig)
    assert "shaded: monostable laws" in labels
    assert any("boundary" in lab for lab in labels)


# ------------------------------------------------------------------------------ valve

def _valve_plot(tmp_path, model="quasistatic"):
    from metacap_sim.cli.valve import _plot
    from metacap_sim.physics.flow import Orifice
    from metacap_sim.apps.valve import Valve, quasistatic_cycle, valve_inflows

    valve = Valve(get_law("valve_cap"), 100e-6, Orifice(2e-9))
    source = valve_inflows(valve, np.array([2e-6, 5e-6, 1e-5]))
    result = quasistatic_cycle(valve, source.sources)
    if model != "quasistatic":  # the dynamic levels' result, without running them
        import dataclasses

        result = dataclasses.replace(result, model=model)
    _plot(valve, source, result, valve.inflow_range(), tmp_path / "valve.png")


@pytest.mark.parametrize("model", ["quasistatic", "hybrid"])
def test_valve_title_and_key_name_the_points(saved, tmp_path, model):
    _valve_plot(tmp_path, model)
    (fig,) = saved
    ax = fig.axes[0]
    words = (ax.get_title() + " " + " ".join(all_labels(fig))).lower().replace("-", "")
    assert "quasistatic" not in ax.get_title().lower().replace("-", "")
    assert words.count("quasistatic") == 1  # the line, named once
    points = [lab for lab in all_labels(fig) if lab.startswith("requested")]
    assert len(points) == 1
    assert (model in points[0]) == (model != "quasistatic")
    assert_no_duplicate_entries(fig)


# ------------------------------------------------------------------------------ time series

def test_network_plot_explains_the_event_lines_once(saved, tmp_path):
    t = np.linspace(0.0, 1.0, 50)
    NetworkResult(
        scene="two chambers", model="hybrid", solver="Tsit5", t1=1.0, t=t,
        nodes={"chamber": {"p_gauge": 1e4 * t}}, elements={"cap": {"dv": 1e-6 * t}},
        flows={}, events=[{"kind": "snap", "t_s": 0.4}, {"kind": "snap_back", "t_s": 0.7},
                          {"kind": "snap", "t_s": 0.9}], stats={}, species=("air",),
        element_nodes={"cap": "chamber"}, at_t1={}).plot(tmp_path / "network.png")
    (fig,) = saved
    assert_no_duplicate_entries(fig)
    assert all_labels(fig).count("events (snap, snap_back)") == 1


def test_simulate_plot_explains_the_event_lines_and_keeps_the_backend(saved, tmp_path):
    import matplotlib

    from metacap_sim.cli.simulate import _plot

    t = np.linspace(0.0, 5.0, 400)
    series = {"t": t, "p_gauge": 4e4 * np.minimum(t / 2.6, 1.0),
              "cap_dv": 5e-6 * t + 11e-6 * (t > 2.6), "actuator_dv": np.zeros_like(t)}
    result = SimpleNamespace(series=series, events=[{"kind": "snap", "t_s": 2.6}],
                             t1=5.0, scene="gripper_90mL", model="quasistatic")
    before = matplotlib.get_backend()
    _plot(result, tmp_path / "sim.png")
    assert matplotlib.get_backend() == before
    (fig,) = saved
    assert all_labels(fig) == ["events (snap)"]
    assert "saved points" in fig.axes[1].get_title()


# ------------------------------------------------------------------------------ benchmarks

def _benchmark(name):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))


@pytest.mark.parametrize("name", ["stability_map", "network_speed"])
def test_benchmark_charts_readable_at_the_docs_width(saved, tmp_path, name):
    """Redrawn from the stored results (no run): at the docs' column width every text is at
    least 7.5 pt (about 10 px; the charts had 3-4), and each legend entry is listed once."""
    stored = ROOT / "benchmarks" / "results" / f"{name}.json"
    if not stored.exists():
        pytest.skip(f"no stored {stored.name}")
    module = _benchmark(name)
    module.plot(json.loads(stored.read_text()), tmp_path / f"{name}.png")
    (fig,) = saved
    assert (tmp_path / f"{name}.png").exists()
    shrink = min(1.0, DOCS_WIDTH_IN / fig.get_figwidth())
    fig.canvas.draw()
    texts = [t for t in fig.findobj(lambda a: hasattr(a, "get_fontsize") and
                                    hasattr(a, "get_text"))
             if t.get_text().strip() and t.get_visible()]
    assert texts
    smallest = min(t.get_fontsize() for t in texts)
    assert smallest * shrink >= 7.5, f"smallest text {smallest} pt at {fig.get_figwidth()} in"
    assert_no_duplicate_entries(fig)
