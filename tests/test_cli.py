"""The command line: JSON contracts, exit codes, one-line errors, outputs."""

import json
import subprocess
import sys
from pathlib import Path

import pytest


ML = 1e-6



def test_curves_lists_every_shipped_law(run_cli):
    code, out, _ = run_cli("curves")
    assert code == 0
    for name in ("metacap_fig1", "thin_cap", "thick_cap", "valve_cap", "swimmer_cap",
                 "bending_actuator"):
        assert name in out


def test_characterize_json_contract(run_cli):
    code, out, _ = run_cli("characterize", "--json")
    data = json.loads(out)
    assert code == 0
    assert set(data) == {"law", "class", "peaks", "valleys", "zeros_m3", "everted_dv_m3",
                         "energy_barrier_j", "stored_energy_j", "loop_energy_j", "range_m3",
                         "interpolation", "noise_pa"}
    assert data["interpolation"] == "cubic"  # the shipped law is clean: auto keeps the spline
    assert data["law"] == "metacap_fig1" and data["class"] == "bistable"
    assert set(data["peaks"][0]) == {"dv_m3", "p_pa"}
    assert data["peaks"][0]["p_pa"] == pytest.approx(40e3, rel=1e-3)


def test_energy_prints_the_papers_numbers(run_cli):
    code, out, _ = run_cli("energy", "--v0", "10,90", "--onset", "peak", "--json")
    data = json.loads(out)
    assert code == 0
    assert set(data) >= {"law", "gas", "n", "onset", "p0_pa", "results", "critical_v0_m3"}
    keys = {"v0_m3", "snaps", "reason", "onset_dv_m3", "onset_p_pa", "post_dv_m3", "post_p_pa",
            "de_air_j", "de_cap_j", "de_total_j"}
    assert all(set(r) == keys for r in data["results"])
    got = [(r["de_air_j"], r["de_cap_j"], r["de_total_j"]) for r in data["results"]]
    assert got[0] == pytest.approx((97.6e-3, 19.3e-3, 116.9e-3), rel=0.01)
    assert got[1] == pytest.approx((370.2e-3, -10.3e-3, 359.9e-3), rel=0.01)
    code, text, _ = run_cli("energy", "--v0", "10,90", "--onset", "peak")
    assert "97.57" in text and "370.18" in text


def test_energy_units_csv_and_plot(run_cli, tmp_path):
    csv_path, png = tmp_path / "e.csv", tmp_path / "e.png"
    code, out, _ = run_cli("energy", "--v0", "10mL,0.09L", "--gas", "polytropic", "--json",
                       "--csv", str(csv_path), "--plot", str(png))
    data = json.loads(out)
    assert code == 0 and data["n"] == 1.4
    assert [r["v0_m3"] for r in data["results"]] == pytest.approx([10 * ML, 90 * ML])
    assert csv_path.read_text().startswith("v0_m3,snaps")
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("argv, message", [
    (["energy", "--v0", "0"], "V0"),
    (["energy", "--v0", "-5"], "V0"),
    (["energy", "--v0", "10furlong"], "unknown volume unit"),
    (["energy", "--gas", "polytropic", "--n", "0.5"], "n = 0.5: must be >= 1"),
    (["energy", "--gas", "vdw"], "vdw"),
    (["energy", "thick_cap"], "no pressure peak"),
    (["energy", "metacap_fg1"], "did you mean 'metacap_fig1'"),
    (["characterize", "/no/such/law.csv"], "unknown law"),
    (["couple", "bending_actuator", "swimmer_cap"], "strictly increasing"),
])
def test_bad_input_is_one_line_and_exit_2(run_cli, argv, message):
    code, _, err = run_cli(*argv)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


@pytest.mark.parametrize("argv", [
    ["plot", "-o", "/no/such/folder/laws.png"],
    ["energy", "--csv", "/no/such/folder/e.csv"],
    ["couple", "--plot", "/no/such/folder/c.png"],
])
def test_unwritable_outputs_are_one_line_and_exit_2(run_cli, argv):
    code, _, err = run_cli(*argv)
    assert code == 2 and "/no/such/folder" in err and len(err.strip().splitlines()) == 1


def test_options_that_do_nothing_are_refused(run_cli):
    code, _, err = run_cli("energy", "--fluid", "CarbonDioxide")
    assert code == 2 and "--fluid goes with --gas real" in err
    code, _, err = run_cli("couple", "--gas-volume", "10", "--p0", "0")
    assert code == 2 and "P0" in err


def test_bad_file_names_the_line(run_cli, tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("dV_mL,P_kPa\n0,0\n1,2\n2,nan\n3,1\n")
    code, _, err = run_cli("characterize", str(path))
    assert code == 2 and "line 4" in err and "not finite" in err


def test_couple_json_contract(run_cli):
    code, out, _ = run_cli("couple", "--json")
    data = json.loads(out)
    assert code == 0
    assert set(data) >= {"snaps", "reason", "total_dv_m3", "I", "II", "de_actuator_j"}
    assert set(data["I"]) == {"cap_dv_m3", "act_dv_m3", "p_pa"}
    assert data["de_actuator_j"] > 0


def test_plot_writes_a_picture(run_cli, tmp_path):
    png = tmp_path / "laws.png"
    code, out, _ = run_cli("plot", "metacap_fig1", "thin_cap", "thick_cap", "-o", str(png))
    assert code == 0 and png.stat().st_size > 10_000


def test_quasistatic_cli_does_not_import_jax_or_coolprop(tmp_path):
    code = ("import sys; from metacap_sim.cli import main\n"
            "try:\n    main(['energy', '--v0', '10,90', '--json'])\n"
            "except SystemExit:\n    pass\n"
            "print('LOADED', 'jax' in sys.modules, 'CoolProp' in sys.modules)")
    # run outside the source tree, so the installed package is the one imported
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=tmp_path).stdout
    assert "LOADED False False" in out


def test_console_script_help():
    script = Path(sys.executable).parent / "metacap-sim"
    out = subprocess.run([str(script), "energy", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--onset" in out.stdout
