"""Design landscapes over families of laws (issue 12): family parsing, measures, the Zarr
store (resume, increments), Dask execution and the ``landscape`` command."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from metacap_sim import couple, get_law, predict_snap
from metacap_sim.errors import SceneError
from metacap_sim.laws.family import (Family, constructed_law, parse_coordinate,
                                     write_constructed_family)
from metacap_sim.apps.landscape import (landscape, open_landscape, parse_axis, plot_landscape,
                                        to_json)

pytest.importorskip("xarray", reason="landscapes need xarray and zarr (pip install xarray zarr)")
pytest.importorskip("zarr", reason="landscapes need xarray and zarr (pip install xarray zarr)")

MM = 1e-3
TC = np.array([2.0, 5.0, 8.0, 11.0]) * MM
TR = np.array([3.0, 6.0, 9.0]) * MM
V0 = np.linspace(10e-6, 200e-6, 6)
SNAP = "class,energy_barrier_j,stored_energy_j,de_total_j,critical_v0_m3"


@pytest.fixture
def fam(tmp_path):
    folder = tmp_path / "family"
    write_constructed_family(folder, TC, TR)
    return folder


def same(a, b):
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


# ------------------------------------------------------------------------------ family

def test_family_reads_coordinates_with_units(fam):
    f = Family.from_path(fam)
    assert f.dims == ("t_c", "t_r") and f.kinds == ("length", "length")
    assert len(f) == 12 and f.units == {"t_c": "m", "t_r": "m"}
    assert np.allclose(f.axes()["t_c"], TC, rtol=1e-12)
    classes = {f.load(m).features().law_class for m in f.members}
    assert classes == {"bistable", "monostable"}  # the boundary crosses the grid
    assert len(Family.from_path(str(fam / "*tc02*.csv"))) == 3  # a glob


def test_coordinate_kind_from_known_key_or_unit():
    assert parse_coordinate("t_c", "4 mm") == (pytest.approx(4e-3), "length")
    assert parse_coordinate("t_c", "0.004") == (pytest.approx(4e-3), "length")  # bare: SI
    assert parse_coordinate("volume", "10 mL") == (pytest.approx(1e-5), "volume")
    assert parse_coordinate("modulus", "0.36 MPa") == (pytest.approx(0.36e6), "pressure")
    assert parse_coordinate("angle_ratio", "1.5") == (1.5, "dimensionless")
    with pytest.raises(SceneError, match="unknown unit"):
        parse_coordinate("angle", "12 deg", "a.csv")


def test_missing_and_duplicated_coordinates_name_the_file(fam):
    bad = fam / "cap_extra.csv"
    text = (fam / "cap_tc02.000_tr03.000.csv").read_text()
    bad.write_text(text.replace("# t_r: 3.0 mm\n", ""))
    with pytest.raises(SceneError, match=r"cap_extra.csv: no coordinate 't_r'"):
        Family.from_path(fam, coords="t_c,t_r")
    bad.write_text(text)
    with pytest.raises(SceneError, match=r"duplicated coordinates \(t_c = 0.002, t_r = 0.003\)"
                       ) as err:
        Family.from_path(fam)
    assert "cap_extra.csv" in str(err.value) and "cap_tc02.000_tr03.000.csv" in str(err.value)


def test_parse_axis():
    assert np.allclose(parse_axis("10mL:200mL:20", "volume", "mL", "--v0"),
                       np.linspace(10e-6, 200e-6, 20))
    assert np.allclose(parse_axis("10:1000:3:log", "volume", "mL", "--v0"), [1e-5, 1e-4, 1e-3])
    assert np.allclose(parse_axis("10,0.09L", "volume", "mL", "--v0"), [1e-5, 9e-5])
    with pytest.raises(SceneError, match="--v0"):
        parse_axis("10:20:x", "volume", "mL", "--v0")


# ----------------------------------------------------------------------------- measures

def test_measures_match_the_single_law_functions(fam):
    act = get_law("bending_actuator")
    ds = landscape(fam, SNAP + ",de_actuator_j,peak_p_pa", v0=V0, actuator=act)
    assert ds["de_total_j"].dims == ("t_c", "t_r", "v0")
    assert ds["energy_barrier_j"].dims == ("t_c", "t_r")
    assert ds["de_total_j"].attrs["units"] == "J" and ds["t_c"].attrs["units"] == "m"
    assert json.loads(ds.attrs["config"])["gas"] == "isothermal"
    f = Family.from_path(fam)
    for member in f.members[::5]:
        law = f.load(member)
        sel = dict(zip(f.dims, member.coords))
        feats = law.features()
        res = predict_snap(law, V0)
        assert same(ds["de_total_j"].sel(sel).values, res.de_total)
        assert ds["class"].sel(sel).item() == feats.law_class
        assert ds["peak_p_pa"].sel(sel).item() == feats.peaks[0].p
        assert same(ds["energy_barrier_j"].sel(sel).item(),
                    np.nan if feats.energy_barrier is None else feats.energy_barrier)
        expected = couple(law, act)
        assert same(ds["de_actuator_j"].sel(sel).item(),
                    expected.de_actuator if expected.snaps else np.nan)


def test_valve_measures_only_for_monostable_laws(fam):
    ds = landscape(fam, "class,frequency_hz,mass_per_cycle_kg", inflow=[2e-6, 5e-6],
                   chamber=100e-6, orifice_c=2e-9)
    freq = ds["frequency_hz"]
    assert freq.dims == ("t_c", "t_r", "inflow")
    bistable = (ds["class"] == "bistable")
    assert bool(freq.where(bistable).isnull().all())
    assert int(freq.where(~bistable).count()) > 0 and ds.attrs["failed"] == 0


def test_failed_points_are_recorded_and_the_run_goes_on(fam):
    # a law dipping below vacuum: predict_snap refuses it, its features still exist
    dv = np.linspace(0, 40e-6, 200)
    p = 2e5 * np.sin(dv / 40e-6 * 2 * np.pi) * (1 - dv / 80e-6)
    text = "# t_c: 20 mm\n# t_r: 3 mm\ndV_m3,P_Pa\n" + "\n".join(
        f"{float(a)!r},{float(b)!r}" for a, b in zip(dv, p))
    (fam / "vacuum.csv").write_text(text)
    ds = landscape(fam, "class,de_total_j", v0=V0)
    sel = dict(t_c=20 * MM, t_r=3 * MM)
    assert (ds["error"].sel(sel).values != "").all()
    assert "below vacuum" in str(ds["error"].sel(sel).values[0])
    assert ds["class"].sel(sel).item() != ""
    out = to_json(ds)
    assert len(out["failed"]) == V0.size
    assert out["failed"][0]["coords"]["t_c"] == pytest.approx(20 * MM)
    assert len(out["points"]) == 12 * V0.size  # only existing laws, the failures left out
    # grid points of the outer product without a law are no points at all
    assert ds["law"].sel(t_c=20 * MM, t_r=6 * MM).item() == ""


# ------------------------------------------------------------------------ store, resume

def test_resume_after_a_kill_completes_only_the_missing_points(fam, tmp_path):
    store = tmp_path / "r.zarr"
    full = landscape(fam, SNAP, v0=V0)

    def kill(done, total):
        if done >= 3 * V0.size:
            raise KeyboardInterrupt  # the run dies after its third batch

    with pytest.raises(KeyboardInterrupt):
        landscape(fam, SNAP, v0=V0, store=store, callback=kill)
    assert len(list((store / "_journal").glob("*.npz"))) == 3  # saved as they completed
    resumed = landscape(fam, SNAP, v0=V0, store=store)
    assert resumed.attrs["reused"] == 3 * V0.size
    assert resumed.attrs["computed"] == (12 - 3) * V0.size
    assert not (store / "_journal").exists()
    for m in ("de_total_j", "energy_barrier_j", "stored_energy_j", "critical_v0_m3"):
        assert same(resumed[m].values, full[m].values)
    assert (resumed["class"].values == full["class"].values).all()
    again = landscape(fam, SNAP, v0=V0, store=store)
    assert again.attrs["computed"] == 0 and again.attrs["reused"] == 12 * V0.size
    stored = open_landscape(store)
    assert same(stored["de_total_j"].values, full["de_total_j"].values)


def test_new_files_new_volumes_and_edited_laws_are_computed_alone(fam, tmp_path):
    store = tmp_path / "r.zarr"
    landscape(fam, SNAP, v0=V0, store=store)
    write_constructed_family(fam, [14 * MM], TR)  # the family gains 3 laws
    ds = landscape(fam, SNAP, v0=V0, store=store)
    assert ds.attrs["computed"] == 3 * V0.size and ds.attrs["reused"] == 12 * V0.size
    assert ds.sizes["t_c"] == 5
    more = np.concatenate([V0, [300e-6]])
    ds = landscape(fam, SNAP, v0=more, store=store)
    assert ds.attrs["computed"] == 15 and ds.attrs["reused"] == 15 * V0.size
    edited = fam / "cap_tc02.000_tr03.000.csv"
    dv, p = constructed_law(2.5 * MM, 3 * MM)  # same coordinates, another table
    edited.write_text("# t_c: 2 mm\n# t_r: 3 mm\ndV_m3,P_Pa\n"
                      + "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in zip(dv, p)))
    ds = landscape(fam, SNAP, v0=more, store=store)
    assert ds.attrs["computed"] == more.size
    assert same(ds["de_total_j"].sel(t_c=2 * MM, t_r=3 * MM).values,
                predict_snap(Family.from_path(fam).load(
                    Family.from_path(fam).members[0]), more).de_total)


def test_store_of_another_scene_is_refused(fam, tmp_path, run_cli):
    store = tmp_path / "r.zarr"
    landscape(fam, SNAP, v0=V0, store=store)
    code, out, err = run_cli("landscape", str(fam), "--measure", "de_total_j", "--v0",
                             "10,200", "--gas", "polytropic", "-o", str(store))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "gas" in err and "r.zarr" in err


# ----------------------------------------------------------------------------------- CLI

def test_cli_json_contract_and_plot(fam, tmp_path, run_cli):
    plot = tmp_path / "l.png"
    code, out, err = run_cli("landscape", str(fam), "--measure",
                             "energy_barrier_j,stored_energy_j,class,de_total_j", "--v0",
                             "10mL:200mL:4", "-o", str(tmp_path / "r.zarr"), "--json",
                             "--plot", str(plot))
    assert code == 0, err
    data = json.loads(out)
    assert data["dims"] == ["t_c", "t_r", "v0"]
    assert data["computed"] == 48 and data["reused"] == 0 and data["failed"] == []
    point = data["points"][0]
    assert set(point) == {"coords", "energy_barrier_j", "stored_energy_j", "class",
                          "de_total_j"}
    assert point["coords"] == {"t_c": 0.002, "t_r": 0.003, "v0": pytest.approx(1e-5)}
    assert point["class"] in ("bistable", "monostable")
    assert plot.stat().st_size > 10_000
    code, out, _ = run_cli("landscape", str(fam), "--measure", "class,de_total_j", "--v0",
                           "10mL:200mL:4", "-o", str(tmp_path / "r.zarr"), "--json")
    assert json.loads(out)["reused"] == 48


@pytest.mark.parametrize("args, message", [
    (["--measure", "de_total_j"], "need chamber volumes"),
    (["--measure", "energy_barier_j"], "did you mean energy_barrier_j"),
    (["--measure", "class", "--workers", "2", "--scheduler", "tcp://x:1"], "exclude"),
    (["--measure", "class", "-o", "out.nc"], "supported: .zarr"),
    (["--measure", "de_actuator_j"], "--actuator"),
])
def test_cli_errors_are_one_line(fam, run_cli, args, message):
    code, out, err = run_cli("landscape", str(fam), *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_one_coordinate_plots_lines(tmp_path):
    folder = tmp_path / "line"
    write_constructed_family(folder, TC, [6 * MM])
    ds = landscape(Family.from_path(folder, coords="t_c"), "class,de_total_j,stored_energy_j",
                   v0=V0)
    path = tmp_path / "lines.png"
    plot_landscape(ds, path)
    assert path.stat().st_size > 10_000


# ---------------------------------------------------------------------------------- Dask

def test_local_cluster_gives_the_serial_numbers(fam, tmp_path):
    pytest.importorskip("distributed", reason="dask.distributed not installed "
                        "(pip install 'metacap-sim[distributed]')")
    serial = landscape(fam, SNAP, v0=V0)
    # threads of this process: a LocalCluster of processes costs seconds to start on CI
    local = landscape(fam, SNAP, v0=V0, workers=2, processes=False,
                      store=tmp_path / "d.zarr")
    for m in ("de_total_j", "energy_barrier_j", "critical_v0_m3"):
        assert same(local[m].values, serial[m].values)
    assert local.attrs["computed"] == 12 * V0.size


def test_scheduler_and_two_worker_processes(fam, tmp_path):
    pytest.importorskip("distributed", reason="dask.distributed not installed "
                        "(pip install 'metacap-sim[distributed]')")
    dask = Path(sys.executable).with_name("dask")
    if not dask.exists():
        pytest.skip("the 'dask' command is not installed beside this Python")
    info = tmp_path / "scheduler.json"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    procs = [subprocess.Popen([str(dask), "scheduler", "--port", "0", "--host", "127.0.0.1",
                               "--no-dashboard", "--scheduler-file", str(info)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(dask), "worker", "--scheduler-file", str(info), "--nthreads", "1",
                 "--no-dashboard", "--no-nanny"], stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, env=env))
        from distributed import Client

        deadline = time.time() + 60
        while not info.exists() and time.time() < deadline:
            time.sleep(0.1)
        client = Client(scheduler_file=str(info), timeout="30s")
        try:
            client.wait_for_workers(2, timeout=60)
            address = client.scheduler.address
            ds = landscape(fam, SNAP, v0=V0, scheduler=address)
            serial = landscape(fam, SNAP, v0=V0)
            assert same(ds["de_total_j"].values, serial["de_total_j"].values)
            assert same(ds["stored_energy_j"].values, serial["stored_energy_j"].values)
            ran_on = client.run(lambda: os.getpid())
            assert len(ran_on) == 2
        finally:
            client.close()
    finally:
        for proc in procs[::-1]:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    shutil.rmtree(tmp_path / "family", ignore_errors=True)
