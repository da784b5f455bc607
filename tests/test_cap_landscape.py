"""Landscapes over the cap's geometry (issue 22): every point of a t_c x t_r grid is the
`metacap-sim cap` run at that geometry, a run stopped part way resumes from its journal into
the same store, the store-safety rules hold, bad grids end in one line, and the map is drawn.

A 2 x 2 grid on 8 shell segments (its corners: monostable and softening caps): two points
solved in a run that stops, two in the run that resumes it, and four direct `cap` runs to
compare with; everything else reuses that store or fails before any work.
"""

import contextlib
import io
import json
import pickle
import shutil

import numpy as np
import pytest

from metacap_sim.apps.cap_landscape import CapGrid, CapPoint, cap_landscape
from metacap_sim.cli import main
from metacap_sim.errors import SolverError
from metacap_sim.apps.landscape import open_landscape, plot_landscape
from metacap_sim.laws.library import get_law
from metacap_sim.laws.shell import CapGeometry, NeoHookean

pytest.importorskip("zarr", reason="landscapes need xarray and zarr (pip install xarray zarr)")

R = 0.030
GRID = "t_c=0,0.33,t_r=0,0.33"
RATIOS = np.array([0.0, 0.33])
COARSE = ["--elements", "8"]


def refused(code, err, *words):
    """Exit 2 with one line on stderr that holds every word."""
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def resumed(tmp_path_factory):
    """A 2 x 2 store: a command run stopped in its third point (two journal batches saved),
    then resumed by the same command; returns (store, the resumed run's JSON)."""
    store = tmp_path_factory.mktemp("caps") / "caps.zarr"
    args = ["landscape", "--grid", GRID, *COARSE, "-o", str(store), "--json"]
    solve, calls = CapPoint.make_law, []

    def stopping(self):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt  # as a kill while the third point is computed
        return solve(self)

    CapPoint.make_law = stopping
    try:
        with pytest.raises((KeyboardInterrupt, SystemExit)):
            main(args)
    finally:
        CapPoint.make_law = solve
    assert len(list((store / "_journal").glob("[!.]*.npz"))) == 2
    assert not (store / ".zattrs").exists()  # nothing but the journal yet
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as end:
        main(args)
    assert end.value.code == 0
    return store, json.loads(out.getvalue())


def test_a_stopped_run_resumes_from_its_journal(resumed):
    store, data = resumed
    assert (data["computed"], data["reused"]) == (2, 2)
    assert not (store / "_journal").exists()
    assert data["dims"] == ["t_c", "t_r"] and not data["failed"]
    assert sorted({p["class"] for p in data["points"]}) == ["monostable", "softening"]


@pytest.mark.parametrize("i", range(2))
@pytest.mark.parametrize("j", range(2))
def test_each_point_is_the_cap_command_at_its_geometry(resumed, run_cli, i, j):
    ds = open_landscape(resumed[0])
    t_c, t_r = float(ds["t_c"][i]), float(ds["t_r"][j])
    assert (t_c, t_r) == (RATIOS[i] * R, RATIOS[j] * R)
    code, out, err = run_cli("cap", "--ring-thickness", f"{t_c!r}m", "--rib-thickness",
                             f"{t_r!r}m", *COARSE, "--json")
    assert code == 0, err
    cap = json.loads(out)
    point = ds.isel(t_c=i, t_r=j)
    assert str(point["class"].values) == cap["class"]
    assert str(point["error"].values) == ""
    peak = cap["peaks"][0]
    valley = next((v for v in cap["valleys"] if v["dv_m3"] > peak["dv_m3"]), None)
    expected = {"peak_dv_m3": peak["dv_m3"], "peak_p_pa": peak["p_pa"],
                "valley_dv_m3": valley and valley["dv_m3"],
                "valley_p_pa": valley and valley["p_pa"],
                "stored_energy_j": cap["stored_energy_j"],
                "energy_barrier_j": cap["energy_barrier_j"]}
    for name, value in expected.items():
        got = float(point[name])
        if value is None:
            assert np.isnan(got), name
        else:
            assert got == pytest.approx(value, rel=1e-12, abs=0), name


def test_a_rerun_reuses_every_point_and_other_settings_are_refused(resumed, tmp_path,
                                                                   run_cli):
    store = tmp_path / "caps.zarr"
    shutil.copytree(resumed[0], store)
    code, out, err = run_cli("landscape", "--grid", GRID, *COARSE, "-o", str(store), "--json")
    assert code == 0, err
    assert (json.loads(out)["computed"], json.loads(out)["reused"]) == (0, 4)
    before = {p: p.read_bytes() for p in store.rglob("*") if p.is_file()}
    code, _, err = run_cli("landscape", "--grid", GRID, *COARSE, "--shear-modulus", "1MPa",
                           "-o", str(store))
    refused(code, err, "computed with cap", "--overwrite")
    assert {p: p.read_bytes() for p in store.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize("extra", [[], ["--overwrite"]])
def test_a_folder_of_user_files_is_never_replaced(tmp_path, run_cli, extra):
    store = tmp_path / "mine.zarr"
    store.mkdir()
    (store / "notes.txt").write_text("my notes\n")
    code, _, err = run_cli("landscape", "--grid", GRID, *COARSE, "-o", str(store), *extra)
    refused(code, err, "not a landscape store", "notes.txt")
    assert (store / "notes.txt").read_text() == "my notes\n"


@pytest.mark.parametrize("args, words", [
    (["--grid", "t_c=-0.1:0.2:3"], ["--grid t_c", "-3 mm", "[0, 0.5 R]"]),
    (["--grid", "t_r=0,0.6"], ["--grid t_r", "t_r/R = 0.6", "[0, 0.5 R]"]),
    (["--grid", "t_x=0:0.2:3"], ["unknown coordinate 't_x'", "t_c or t_r"]),
    (["--grid", "t_c=0:0.2"], ["--grid t_c", "start:stop:n"]),
    (["--grid", "t_c=0,0"], ["--grid t_c", "repeat"]),
    (["--grid", "t_c=0,t_c=1"], ["t_c is given twice"]),
    (["--grid", "t_c"], ["NAME=AXIS"]),
    (["--grid", "t_c=0:0.2:3", "--ring-thickness", "2mm"], ["--ring-thickness", "exclude"]),
    (["--grid", "t_c=0", "--model", "solid", "--rib-model", "layer"], ["slotted or bonded"]),
    (["--grid", "t_c=0", "--elements", "500"], ["--elements 500", "8 to 480"]),
    (["--grid", "t_r=0", "--rib-angle", "70deg"], ["--rib-angle", "57.85 deg"]),
    (["--grid", "t_c=0", "--coords", "a"], ["--coords", "FAMILY"]),
    (["caps", "--grid", "t_c=0"], ["FAMILY", "--grid", "one of them"]),
    (["caps", "--measure", "class", "--thickness", "2mm"], ["--thickness", "goes with --grid"]),
])
def test_bad_grids_end_in_one_line(run_cli, args, words):
    code, _, err = run_cli("landscape", *args)
    refused(code, err, *words)


def test_a_point_whose_cap_model_fails_is_recorded_and_retried(tmp_path, monkeypatch):
    law = get_law("valve_cap")
    t_c = RATIOS * R

    def make_law(self):
        if self.geometry.ring_thickness > 0:
            raise SolverError("cap continuation stalled at dV = 1e-6 m^3")
        return law

    monkeypatch.setattr(CapPoint, "make_law", make_law)
    store = tmp_path / "f.zarr"
    ds = cap_landscape(t_c=t_c, store=store)
    assert ds.attrs["failed"] == 1 and list(ds["class"].values) == [law.features().law_class,
                                                                    ""]
    assert "stalled" in str(ds["error"].values[1])
    assert float(ds["peak_p_pa"][0]) == law.features().peaks[0].p
    import matplotlib.pyplot as plt

    two = cap_landscape(t_c=t_c, t_r=[0.0, 0.01], store=tmp_path / "two.zarr")
    monkeypatch.setattr(plt.Figure, "savefig", lambda fig, *a, **k: drawn.append(fig))
    drawn = []
    plot_landscape(two, tmp_path / "two.png", ["class", "peak_p_pa"])
    labels = [t.get_text() for t in drawn[0].axes[0].get_legend().get_texts()]
    assert labels == [law.features().law_class, "failed (see error)"]
    monkeypatch.setattr(CapPoint, "make_law", lambda self: law)
    again = cap_landscape(t_c=t_c, store=store, retry_failed=True)
    assert (again.attrs["computed"], again.attrs["failed"]) == (1, 0)


def test_a_grid_point_travels_to_a_worker_whole():
    grid = CapGrid({"t_c": RATIOS * R, "t_r": [0.01]}, CapGeometry(), NeoHookean(),
                   elements=8)
    assert len(grid) == 2 and grid.dims == ("t_c", "t_r")
    point = grid.load(grid.members[1])
    assert pickle.loads(pickle.dumps(point)) == point
    assert point.geometry.ring_thickness == RATIOS[1] * R
    assert point.geometry.rib_thickness == 0.01
    assert len({m.sha for m in grid.members}) == 2


def test_the_map_is_drawn(resumed, tmp_path, run_cli):
    ds = open_landscape(resumed[0])
    out = tmp_path / "map.png"
    plot_landscape(ds, out, ["class", "stored_energy_j", "energy_barrier_j", "peak_p_pa"])
    assert out.stat().st_size > 10_000
    store = tmp_path / "caps.zarr"
    shutil.copytree(resumed[0], store)
    code, _, err = run_cli("landscape", "--grid", GRID, *COARSE, "-o", str(store),
                           "--plot", str(tmp_path / "cli.png"))
    assert code == 0, err
    assert (tmp_path / "cli.png").stat().st_size > 10_000
