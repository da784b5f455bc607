"""Issue 9, "trust every number": units read as written, outputs that cannot destroy inputs
or fail late, a CSV without repeated rows, remedies that name existing options, scene laws
found next to their scene, one-line warnings."""

import json
import re
import shutil
import warnings

import pytest

from metacap_sim.laws import library
from metacap_sim.solve import simulation
from metacap_sim.errors import SceneError
from metacap_sim.laws.library import data_dir, shipped_law_names
from metacap_sim.network.scene_file import load_scene, shipped_scene_names
from metacap_sim.units import P_ATM, parse_quantity

LAW_COMMANDS = ["characterize", "plot", "energy", "couple", "valve"]
VALVE = ["valve", "--inflow", "5e-6", "--orifice-c", "2e-9"]


def one_line_error(code, err):
    return code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.fixture
def law_csv(tmp_path):
    """A copy of the shipped metacap law in a temporary folder."""
    path = tmp_path / "law.csv"
    shutil.copy(data_dir() / "pv_curves" / "metacap_fig1.csv", path)
    return path


@pytest.fixture
def scene_dir(tmp_path, law_csv):
    """A folder with a scene whose cap law is the relative path 'law.csv'."""
    text = (data_dir() / "scenes" / "gripper_10mL.toml").read_text()
    (tmp_path / "scene.toml").write_text(text.replace('"metacap_fig1"', '"law.csv"'))
    return tmp_path


# ------------------------------------------------------------ item 2: units as written
@pytest.mark.parametrize("text, kind, si", [
    ("1 m3", "volume", 1.0), ("1 dm3", "volume", 1e-3), ("1 L", "volume", 1e-3),
    ("1 l", "volume", 1e-3), ("1 cm3", "volume", 1e-6), ("1 cc", "volume", 1e-6),
    ("1 mL", "volume", 1e-6), ("1 ml", "volume", 1e-6), ("1 mm3", "volume", 1e-9),
    ("1 uL", "volume", 1e-9), ("1 µL", "volume", 1e-9), ("1 ul", "volume", 1e-9),
    ("1 Pa", "pressure", 1.0), ("1 hPa", "pressure", 1e2), ("1 kPa", "pressure", 1e3),
    ("1 kpa", "pressure", 1e3), ("1 KPA", "pressure", 1e3), ("1 MPa", "pressure", 1e6),
    ("1 bar", "pressure", 1e5), ("1 mbar", "pressure", 1e2),
    ("1 psi", "pressure", 6894.757293168), ("1 s", "time", 1.0), ("1 ms", "time", 1e-3),
    ("1 us", "time", 1e-6), ("1 kg", "mass", 1.0), ("1 g", "mass", 1e-3),
    ("1 mg", "mass", 1e-6), ("1 m", "length", 1.0), ("1 cm", "length", 1e-2),
    ("1 mm", "length", 1e-3), ("1 um", "length", 1e-6), ("1 g/s", "mass_flow", 1e-3),
    ("60 L/min", "mass_flow", 1.185e-3), ("60 mL/min", "mass_flow", 1.185e-6),
    ("60 slpm", "mass_flow", 1.185e-3), ("60 sccm", "mass_flow", 1.185e-6),
    ("1 dm3/(s*bar)", "conductance", 1e-8), ("1 m3/(s*Pa)", "conductance", 1.0),
    ("1 Pa*s2/m3", "inertance", 1.0), ("1 W/K", "heat_transfer", 1.0),
])
def test_natural_spellings_are_read(text, kind, si):
    assert parse_quantity(text, kind, "") == pytest.approx(si)


@pytest.mark.parametrize("text, kind", [("1 mpa", "pressure"), ("1 mPa", "pressure"),
                                        ("1 ML", "volume"), ("1 MM", "length"),
                                        ("1 Ms", "time"), ("1 MG", "mass")])
def test_wrong_case_prefixes_are_refused(text, kind):
    with pytest.raises(SceneError, match="accepted: .*letter case matters only for m and M"):
        parse_quantity(text, kind, "")


def test_shipped_files_use_accepted_spellings():
    assert [library.get_law(name).name for name in shipped_law_names()]
    assert [load_scene(name).name for name in shipped_scene_names()]


@pytest.mark.parametrize("argv, unit", [(["energy", "--p0", "101325000mPa"], "'mPa'"),
                                        (["energy", "--v0", "10ML"], "'ML'")])
def test_cli_refuses_mega_for_milli(run_cli, argv, unit):
    code, _, err = run_cli(*argv)
    assert one_line_error(code, err) and unit in err and "accepted:" in err


def test_cli_reads_lower_case_where_it_is_unambiguous(run_cli):
    code, out, _ = run_cli("energy", "--v0", "10ml", "--p0", "101.325KPA", "--json")
    data = json.loads(out)
    assert code == 0 and data["p0_pa"] == pytest.approx(P_ATM)
    assert data["results"][0]["v0_m3"] == pytest.approx(10e-6)


def test_header_units_keep_their_case(run_cli, tmp_path):
    rows = "0,0\n1,0.02\n2,0.03\n3,0.01\n4,0.02\n"
    mega = tmp_path / "mega.csv"
    mega.write_text("dV_ml,P_MPa\n" + rows)
    code, out, _ = run_cli("characterize", str(mega), "--json")
    assert code == 0 and json.loads(out)["range_m3"][1] == pytest.approx(4e-6)
    for header in ("dV_mL,P_mPa", "dV_ML,P_kPa"):
        bad = tmp_path / "bad.csv"
        bad.write_text(header + "\n" + rows)
        code, _, err = run_cli("characterize", str(bad))
        assert one_line_error(code, err) and "unknown" in err and "accepted:" in err


# ------------------------------------------------------------ item 7: inputs are never outputs
@pytest.mark.parametrize("argv", [
    ["energy", "{law}", "--csv", "{law}"],
    ["energy", "{law}", "--csv", "{link}"],
    ["energy", "{figure}", "--plot", "{figure}"],
    ["couple", "swimmer_cap", "{figure}", "--plot", "{figure}"],
    ["plot", "{figure}", "-o", "{figure}"],
    [*VALVE, "{figure}", "--plot", "{figure}"],
])
def test_an_output_that_is_an_input_is_refused(run_cli, law_csv, argv):
    figure = law_csv.with_name("law.svg")
    shutil.copy(law_csv, figure)
    law_csv.with_name("link.csv").symlink_to(law_csv)
    before = law_csv.read_bytes()
    names = {"law": law_csv, "link": law_csv.with_name("link.csv"), "figure": figure}
    code, _, err = run_cli(*[a.format(**names) for a in argv])
    assert one_line_error(code, err) and "is the input file" in err
    assert law_csv.read_bytes() == before and figure.read_bytes() == before


def test_simulate_refuses_to_write_over_its_scene_law(run_cli, scene_dir):
    before = (scene_dir / "law.csv").read_bytes()
    code, _, err = run_cli("simulate", str(scene_dir / "scene.toml"), "-o",
                           str(scene_dir / "law.csv"))
    assert one_line_error(code, err) and "is the input file" in err
    assert (scene_dir / "law.csv").read_bytes() == before


# ------------------------------------------------------------ item 8: outputs checked first
@pytest.mark.parametrize("argv, supported", [
    (["energy", "--csv", "{d}/e.csv", "--plot", "{d}/e.txt"], ".png"),
    (["energy", "--csv", "{d}/e.xyz"], ".csv"),
    (["couple", "--plot", "{d}/c.txt"], ".png"),
    (["plot", "-o", "{d}/laws"], ".png"),
    (["simulate", "gripper_10mL", "-o", "{d}/g.xyz"], ".csv"),
    (["simulate", "gripper_10mL", "--plot", "{d}/g.csv"], ".png"),
    ([*VALVE, "--plot", "{d}/v.txt"], ".png"),
])
def test_bad_output_formats_are_refused_before_anything_is_written(run_cli, tmp_path, argv,
                                                                    supported):
    code, _, err = run_cli(*[a.format(d=tmp_path) for a in argv])
    assert one_line_error(code, err) and "supported:" in err and supported in err
    assert list(tmp_path.iterdir()) == []


def test_missing_output_folder_is_refused_before_simulating(run_cli, monkeypatch):
    monkeypatch.setattr(simulation, "simulate", lambda *a, **k: pytest.fail("simulated"))
    code, _, err = run_cli("simulate", "gripper_10mL", "-o", "/no/such/folder/g.csv")
    assert one_line_error(code, err) and "/no/such/folder" in err and "does not exist" in err


# ------------------------------------------------------------ item 9 (and 8): simulate outputs
def test_simulate_csv_has_no_repeated_rows_and_plots_svg(run_cli, tmp_path):
    csv_path, svg = tmp_path / "g.csv", tmp_path / "g.svg"
    code, _, err = run_cli("simulate", "gripper_10mL", "--t1", "1", "-o", str(csv_path),
                           "--plot", str(svg))
    assert code == 0, err
    rows = csv_path.read_text().splitlines()[2:]
    assert all(a != b for a, b in zip(rows, rows[1:]))
    assert float(rows[-1].split(",")[0]) == 1.0 and float(rows[-2].split(",")[0]) < 1.0
    assert svg.read_text().lstrip().startswith("<?xml")


# ------------------------------------------------------------ item 13: remedies that exist
def test_valve_solver_options_are_forwarded_and_named_in_the_remedy(run_cli):
    code, help_text, _ = run_cli("valve", "--help")
    assert code == 0
    # an explicit solver (auto would take Kvaerno5 for a budget of 3 steps, and then not
    # name another solver in the remedy)
    code, _, err = run_cli(*VALVE, "--model", "hybrid", "--solver", "tsit5", "--max-steps", "3")
    assert one_line_error(code, err) and "now 3" in err
    named = set(re.findall(r"--[a-z][a-z-]+", err))
    assert "--solver" in named and named <= set(re.findall(r"--[a-z][a-z-]+", help_text))
    for option in ("--solver", "--rtol", "--atol", "--max-steps"):
        assert option in help_text


def test_solver_options_go_with_a_time_domain_model(run_cli):
    code, _, err = run_cli(*VALVE, "--rtol", "1e-6")
    assert one_line_error(code, err) and "--model hybrid or inertial" in err
    code, out, _ = run_cli("simulate", "--help")
    assert "--max-steps" in out


@pytest.mark.parametrize("command", LAW_COMMANDS)
def test_every_law_command_has_the_law_options(run_cli, command):
    code, out, _ = run_cli(command, "--help")
    assert code == 0
    for option in ("--interpolation", "--volume-unit", "--pressure-unit", "auto"):
        assert option in out


@pytest.mark.parametrize("argv, key", [
    (["characterize", "thin_cap", "--json"], lambda d: d["peaks"][0]["dv_m3"]),
    (["energy", "--v0", "10", "--json"], lambda d: d["results"][0]["de_total_j"]),
    (["couple", "--json"], lambda d: d["de_actuator_j"]),
    ([*VALVE, "--json"], lambda d: d["results"][0]["period_s"]),
])
def test_interpolation_reaches_the_law(run_cli, argv, key):
    got = {}
    for method in ("cubic", "pchip"):
        code, out, err = run_cli(*argv, "--interpolation", method)
        assert code == 0, err
        got[method] = key(json.loads(out))
    assert got["cubic"] != pytest.approx(got["pchip"], rel=1e-6)


def test_rpt_reports_take_their_units_on_the_command_line(run_cli, tmp_path):
    rpt = tmp_path / "run.rpt"
    rpt.write_text("X Y\n0 0\n1 20\n2 30\n3 10\n4 20\n")
    code, _, err = run_cli("characterize", str(rpt))
    assert one_line_error(code, err)
    for hint in ("--volume-unit", "--pressure-unit", "volume_unit=", "pressure_unit="):
        assert hint in err
    code, out, err = run_cli("characterize", str(rpt), "--volume-unit", "mL",
                             "--pressure-unit", "kPa", "--json")
    assert code == 0, err
    assert json.loads(out)["range_m3"][1] == pytest.approx(4e-6)
    code, _, err = run_cli("characterize", "thin_cap", "--volume-unit", "mL")
    assert one_line_error(code, err) and ".rpt" in err


def test_scene_laws_take_an_interpolation(scene_dir):
    path = scene_dir / "scene.toml"
    text = path.read_text()
    path.write_text(text.replace('law = "law.csv"', 'law = "law.csv"\ninterpolation = "pchip"'))
    assert load_scene(path).cap.law.interpolation == "pchip"
    path.write_text(text.replace('law = "law.csv"', 'law = "law.csv"\ninterpolation = "pchp"'))
    with pytest.raises(SceneError, match=r"\[components\.cap\].*pchp"):
        load_scene(path)


# ------------------------------------------------------------ item 14: laws next to the scene
def test_scene_law_is_found_next_to_the_scene(scene_dir, tmp_path_factory, monkeypatch):
    monkeypatch.chdir(tmp_path_factory.mktemp("elsewhere"))
    scene = load_scene(scene_dir / "scene.toml")
    assert scene.cap.law.pressure(5e-6) == pytest.approx(
        library.get_law("metacap_fig1").pressure(5e-6))


def test_missing_scene_law_names_the_paths_tried(run_cli, scene_dir, tmp_path_factory,
                                                 monkeypatch):
    elsewhere = tmp_path_factory.mktemp("elsewhere")
    monkeypatch.chdir(elsewhere)
    (scene_dir / "law.csv").unlink()
    code, _, err = run_cli("simulate", str(scene_dir / "scene.toml"))
    assert one_line_error(code, err)
    assert str(scene_dir / "law.csv") in err and str(elsewhere / "law.csv") in err


# ------------------------------------------------------------ item 16: one-line warnings
def test_warnings_are_one_line_on_stderr_and_json_stays_pure(run_cli, tmp_path):
    dup = tmp_path / "dup.csv"
    dup.write_text("dV_mL,P_kPa\n0,0\n1,10\n2,20\n2,20\n3,15\n4,5\n5,10\n")
    code, out, err = run_cli("characterize", str(dup), "--json")
    assert code == 0 and json.loads(out)["law"] == "dup"
    assert err.startswith("metacap-sim: warning: ") and "duplicate" in err
    assert len(err.strip().splitlines()) == 1 and ".py" not in err


def test_any_user_warning_is_one_line(run_cli, monkeypatch):
    real = library.get_law

    def noisy(*args, **kwargs):
        warnings.warn("a plain\nuser warning")
        return real(*args, **kwargs)

    monkeypatch.setattr(library, "get_law", noisy)
    code, _, err = run_cli("characterize")
    assert code == 0 and err == "metacap-sim: warning: a plain user warning\n"
