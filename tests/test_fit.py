"""Calibration of a scene to a pressure trace (metacap_sim.apps.fit, ``metacap-sim fit``)."""

import json
import tomllib
import warnings

import numpy as np
import pytest

from metacap_sim.errors import MetacapWarning, SceneError
from metacap_sim.apps.fit import (
    FitError,
    Trace,
    fit,
    load_trace,
    parse_parameter_value,
    synthetic_trace,
    write_trace,
)
from metacap_sim.laws.library import data_dir
from metacap_sim.network.scene_file import load_scene

ML = 1e-6
FREE_VALVE = ["chamber.volume", "aperture.conductance"]


@pytest.fixture(scope="module")
def valve():
    return load_scene("valve")


@pytest.fixture(scope="module")
def valve_trace(valve):
    """Four cycles of the valve at 200 Hz with 0.1 kPa Gaussian noise (the issue's target)."""
    return synthetic_trace(valve, 5.0, 200, 100.0, seed=11)


def _truth(scene, paths):
    prm = scene.parameters()
    return {p: prm[p] for p in paths}


def test_valve_volume_and_conductance_recovered_within_2_percent(valve, valve_trace):
    true = _truth(valve, FREE_VALVE)
    start = {"chamber.volume": 1.25 * true["chamber.volume"],
             "aperture.conductance": 0.75 * true["aperture.conductance"]}
    result = fit(valve, valve_trace, FREE_VALVE, start=start)
    assert result.converged and result.identifiable
    assert result.model == "quasistatic"
    for path in FREE_VALVE:
        err = result.values[path] / true[path] - 1
        assert abs(err) < 0.02, (path, err)
        # the error is what the standard error says it is (a few of them at most)
        assert abs(err * true[path]) < 4 * result.stderr[path]
    # the scatter of the estimates over 24 noise draws is 0.011 % and 0.64 % (fit.py)
    assert 0.008 < 100 * result.stderr["chamber.volume"] / true["chamber.volume"] < 0.016
    assert 0.45 < 100 * result.stderr["aperture.conductance"] / true["aperture.conductance"] < 0.9
    assert result.rms_pa == pytest.approx(100.0, rel=0.1)  # the noise, nothing more
    assert result.noise_pa == pytest.approx(100.0, rel=0.15)  # estimated from the trace alone
    assert not result.lack_of_fit and "lack of fit" not in result.message
    assert len(result.data_events) == 8  # 4 snaps and 4 snap-backs found in the data
    assert [e["kind"] for e in result.data_events[:2]] == ["snap", "snap_back"]
    assert result.correlation.shape == (2, 2)
    assert np.allclose(np.diag(result.correlation), 1.0)
    assert 0.5 < result.correlation[0, 1] < 0.999


def test_gripper_pump_free_flow_and_volume_recovered(tmp_path):
    scene = load_scene("gripper_90mL")
    free = ["pump.free_flow", "chamber.volume"]
    true = _truth(scene, free)
    trace = synthetic_trace(scene, 4.0, 200, 100.0, seed=5, absolute=True)
    path = write_trace(trace, tmp_path / "gripper.csv")  # p_abs_kPa: absolute pressure
    loaded = load_trace(path)
    assert loaded.absolute and loaded.p[0] == pytest.approx(scene.p0, abs=500)
    result = fit(scene, loaded, free, start={"pump.free_flow": "1.15 L/min",
                                             "chamber.volume": "115 mL"})
    assert result.converged
    for p in free:
        assert result.values[p] == pytest.approx(true[p], rel=0.02)
    assert len(result.data_events) == 1 and result.data_events[0]["kind"] == "snap"


def test_trace_headers_and_units(tmp_path):
    f = tmp_path / "a.csv"
    f.write_text("# a comment\ntime [ms],pressure [kPa],cap_dv_mL\n0,1.5,0\n10,2.5,0.1\n")
    tr = load_trace(f)
    assert tr.t == pytest.approx([0.0, 0.01]) and tr.p == pytest.approx([1500.0, 2500.0])
    assert not tr.absolute and list(tr.lines) == [3, 4]
    f.write_text("t_s,p_abs_Pa\n0,101325\n1,101400\n")
    assert load_trace(f).absolute
    f.write_text("t_s,p_gauge_mpa\n0,1\n1,2\n")
    with pytest.raises(FitError, match="a.csv line 1: .*unknown pressure unit 'mpa'"):
        load_trace(f)
    assert parse_parameter_value("chamber.volume", "90 mL") == pytest.approx(90 * ML)
    assert parse_parameter_value("aperture.conductance", "1 dm3/(s*bar)") == pytest.approx(1e-8)
    assert parse_parameter_value("pump.free_flow", "1.5 L/min") == pytest.approx(2.5e-5)
    assert parse_parameter_value("pump.free_flow", 2.5e-5) == 2.5e-5  # bare numbers: SI
    assert parse_parameter_value("supply.orifice.b", "0.4") == 0.4


def test_identifiability_is_reported_by_name():
    scene = load_scene("gripper_90mL")
    # before the snap the fill time is ~ (V0 + cap) / Q_free: volume and free flow inseparable
    trace = synthetic_trace(scene, 2.0, 100, 100.0, seed=1)
    with pytest.warns(MetacapWarning, match="'pump.free_flow' and 'chamber.volume'"):
        result = fit(scene, trace, ["pump.free_flow", "chamber.volume"])
    assert not result.identifiable and "correlated" in result.message
    with pytest.warns(MetacapWarning, match="'pump.temperature' does not change"):
        result = fit(scene, trace, ["pump.free_flow", "pump.temperature"])
    assert result.stderr == {"pump.free_flow": None, "pump.temperature": None}
    assert result.to_dict()["correlation"] is None


def test_cli_fit_json_scene_file_and_plot(run_cli, tmp_path, valve, valve_trace):
    data = tmp_path / "trace.csv"
    two = valve_trace.t < 2.5  # two cycles: the CLI's plumbing, not the estimator's precision
    ms = Trace(valve_trace.t[two], valve_trace.p[two])
    rows = "\n".join(f"{t * 1e3:.3f},{p / 1e3:.5f}" for t, p in zip(ms.t, ms.p))
    data.write_text(f"time [ms],pressure [kPa]\n{rows}\n")
    out_toml, png = tmp_path / "fitted.toml", tmp_path / "fit.png"
    code, out, err = run_cli("fit", "valve", "--data", str(data), "--free",
                             "chamber.volume,aperture.conductance", "--start",
                             "chamber.volume=75mL,aperture.conductance=1.25 dm3/(s*bar)",
                             "--bounds", "chamber.volume=50mL:200mL", "-o", str(out_toml),
                             "--plot", str(png), "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc) == {"parameters", "correlation", "rms_pa", "noise_pa", "lack_of_fit",
                        "iterations", "converged", "message"}
    assert doc["lack_of_fit"] is False
    assert set(doc["parameters"]) == set(FREE_VALVE)
    assert set(doc["parameters"]["aperture.conductance"]) == {"value", "stderr"}
    true = _truth(valve, FREE_VALVE)
    for p in FREE_VALVE:
        assert doc["parameters"][p]["value"] == pytest.approx(true[p], rel=0.02)
    assert doc["converged"] is True and len(doc["correlation"]) == 2
    assert png.stat().st_size > 10_000
    # the fitted scene runs as is and carries the fitted numbers, SI with units
    text = out_toml.read_text()
    assert 'volume = "' in text and ' m3"' in text and "# fitted (was \"100 mL\")" in text
    fitted = load_scene(out_toml)
    assert fitted.chamber.volume == pytest.approx(doc["parameters"]["chamber.volume"]["value"],
                                                  rel=1e-9)
    assert fitted.vents["aperture"].conductance == pytest.approx(
        doc["parameters"]["aperture.conductance"]["value"], rel=1e-9)
    assert tomllib.loads(text)["components"]["aperture"]["b"] == pytest.approx(0.5282817877)
    # never an input as output
    code, _, err = run_cli("fit", "valve", "--data", str(data), "--free", "chamber.volume",
                           "-o", str(data_dir() / "scenes" / "valve.toml"))
    assert code == 2 and "input file" in err and len(err.strip().splitlines()) == 1


def _bad(tmp_path, rows, header="t_s,p_gauge_kPa"):
    f = tmp_path / "bad.csv"
    f.write_text(header + "\n" + "\n".join(rows) + "\n")
    return str(f)


@pytest.mark.parametrize("case, match", [
    ("unsorted", r"bad.csv line 4: time 0.01 s is not after the previous 0.02 s"),
    ("nan", r"bad.csv line 3: pressure nan is not a finite number"),
    ("few", r"1 data point for 2 free parameters"),
    ("never_snaps", r"the trace never snaps .* snaps at t = 1.8\d* s"),
    ("no_path", r"parameter 'chamber.volum' .*chamber.volume"),
    ("bound_excludes_start", r"bounds chamber.volume = 50 mL:80 mL excludes the start 100 mL"),
    ("header", r"needs a time column and a pressure column"),
    ("text", r"bad.csv line 2: cannot read 'abc' as a number"),
])
def test_cli_bad_input_is_one_line_exit_2(run_cli, tmp_path, case, match):
    free = "chamber.volume,aperture.conductance"
    extra = []
    if case == "unsorted":
        data = _bad(tmp_path, ["0,0", "0.02,0.1", "0.01,0.2"])
    elif case == "nan":
        data = _bad(tmp_path, ["0,0", "0.01,nan", "0.02,0.2"])
    elif case == "few":
        data = _bad(tmp_path, ["0,0"])
    elif case == "never_snaps":  # 5 s of a flat trace: the valve must snap at 1.84 s
        data = _bad(tmp_path, [f"{t:.3f},0.0" for t in np.arange(0, 5, 0.005)])
    elif case == "header":
        data = _bad(tmp_path, ["0,0"], header="when,what")
    elif case == "text":
        data = _bad(tmp_path, ["abc,0", "1,2"])
    else:
        data = _bad(tmp_path, [f"{t:.3f},0.0" for t in np.arange(0, 1, 0.01)])
        if case == "no_path":
            free = "chamber.volum,aperture.conductance"
        else:
            extra = ["--bounds", "chamber.volume=50mL:80mL"]
    code, out, err = run_cli("fit", "valve", "--data", data, "--free", free, *extra)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("metacap-sim: error: ")
    import re

    assert re.search(match, err), err


def test_python_api_bad_requests(valve, valve_trace):
    with pytest.raises(FitError, match="not a free parameter"):
        fit(valve, valve_trace, ["chamber.volume"], start={"aperture.conductance": 1e-8})
    with pytest.raises(SceneError, match="parameter 'supply.p0'.*valid names: p0, "):
        fit(valve, valve_trace, ["supply.p0"])  # ambient is the scene's one p0
    with pytest.raises(FitError, match="lower bound must be below"):
        fit(valve, valve_trace, ["chamber.volume"], bounds={"chamber.volume": ("2 L", "1 L")})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the data file of the example is shipped and fits
        trace = load_trace(data_dir() / "traces" / "valve_200Hz.csv")
    assert trace.t.size == 1000 and not trace.absolute


def test_a_gauge_trace_in_an_absolute_column_is_a_lack_of_fit(run_cli, tmp_path, valve,
                                                              valve_trace):
    """Gauge values under a p_abs_kPa header: the model (absolute) cannot come within
    P0 of the data, whatever the optimiser says; the fit must say so, with the likely cause."""
    data = tmp_path / "gauge_as_abs.csv"
    rows = "\n".join(f"{t:.5f},{p / 1e3:.5f}" for t, p in zip(valve_trace.t, valve_trace.p))
    data.write_text(f"t_s,p_abs_kPa\n{rows}\n")
    with pytest.warns(MetacapWarning, match="lack of fit.*is the column gauge pressure"):
        result = fit(valve, data, FREE_VALVE, max_evaluations=1)
    assert result.lack_of_fit and result.sigma_pa > 3 * result.noise_pa
    assert result.noise_pa == pytest.approx(100.0, rel=0.15)
    code, out, err = run_cli("fit", "valve", "--data", str(data), "--free",
                             ",".join(FREE_VALVE), "--max-evaluations", "1", "--json")
    assert code == 0 and json.loads(out)["lack_of_fit"] is True
    assert "lack of fit" in err and len(err.strip().splitlines()) == 1


def test_a_model_off_by_a_few_noise_levels_is_flagged_and_one_at_the_noise_is_not(valve,
                                                                                    valve_trace):
    """The criterion itself: residual sigma against 3 noise levels. The true parameters leave
    the noise (s = sigma); the trace with a 1 kPa offset added leaves s ~ 10 sigma."""
    free = ["chamber.volume"]
    truth = _truth(valve, free)
    good = fit(valve, valve_trace, free, start=truth, max_evaluations=3)
    assert not good.lack_of_fit
    shifted = Trace(valve_trace.t, valve_trace.p + 1000.0)
    with pytest.warns(MetacapWarning, match="lack of fit"):
        bad = fit(valve, shifted, free, start=truth, max_evaluations=3)
    assert bad.lack_of_fit and bad.to_dict()["lack_of_fit"] is True
    assert bad.noise_pa == pytest.approx(good.noise_pa, rel=1e-9)  # an offset has no curvature
