"""Loading law files: header forms, units, validation messages, shipped library, hypothesis."""

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from metacap_sim.errors import PVLawError
from metacap_sim.laws.library import data_dir, get_law, shipped_law_names
from metacap_sim.laws.loaders import load_law

ROWS = [(0.0, 0.0), (1.0, 10.0), (2.0, 15.0), (3.0, 12.0), (4.0, 14.0)]


def write(tmp_path, text, name="law.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def table(header, rows=ROWS, comments="# source: test\n"):
    return comments + header + "\n" + "\n".join(f"{a},{b}" for a, b in rows) + "\n"


@pytest.mark.parametrize("header, v_scale, p_scale", [
    ("dV_m3,P_Pa", 1.0, 1.0),
    ("dV_mL,P_kPa", 1e-6, 1e3),
    ("dV [mL],P [kPa]", 1e-6, 1e3),
    ("dV (uL),P (bar)", 1e-9, 1e5),
    ("volume_change_mL,pressure_kPa", 1e-6, 1e3),
    ("dV_L,P_MPa", 1e-3, 1e6),
    ("dV_mm3,P_mbar", 1e-9, 1e2),
    ("dV_mL,P_psi", 1e-6, 6894.757293168),
])
def test_header_forms_and_units(tmp_path, header, v_scale, p_scale):
    law = load_law(write(tmp_path, table(header)))
    np.testing.assert_allclose(law.dv, [r[0] * v_scale for r in ROWS])
    np.testing.assert_allclose(law.p, [r[1] * p_scale for r in ROWS])
    assert law.metadata["source"] == "test"


def test_normalised_law_is_scaled_by_mu_and_r(tmp_path):
    text = table("dV_over_R3,P_over_mu", rows=[(0, 0), (0.1, 0.05), (0.2, 0.08), (0.3, 0.1)],
                 comments="# shear_modulus: 0.36 MPa\n# radius: 30 mm\n")
    law = load_law(write(tmp_path, text))
    assert law.dv[1] == pytest.approx(0.1 * 0.03**3)
    assert law.p[1] == pytest.approx(0.05 * 0.36e6)
    other = load_law(write(tmp_path, text), shear_modulus=1e6, radius=0.01)
    assert other.p[1] == pytest.approx(0.05e6)
    with pytest.raises(PVLawError, match="shear_modulus"):
        load_law(write(tmp_path, table("dV_over_R3,P_over_mu", comments="")))


def test_abaqus_report(tmp_path):
    text = ("\n      X              FLUID_CAVITY_VOLUME\n\n"
            + "".join(f"   {a:.6E}   {b:.6E}\n" for a, b in ROWS))
    path = write(tmp_path, text, "cavity.rpt")
    law = load_law(path, volume_unit="mL", pressure_unit="kPa")
    assert law.p[2] == pytest.approx(15e3)
    with pytest.raises(PVLawError, match="volume_unit"):
        load_law(path)


@pytest.mark.parametrize("rows, pattern", [
    ([(0, 0), (1, 1), (2, float("nan")), (3, 1), (4, 2)], r"line 5: P = nan is not finite"),
    ([(0, 0), (1, 1), (0.5, 2), (3, 1), (4, 2)], r"line 5: .*strictly increasing"),
    ([(0, 0), (1, 1), (2, 2)], r"3 points; a P-V law needs at least 4"),
    ([(1, 0), (2, 1), (3, 2), (4, 1)], r"line 3: the table starts at dV"),
    ([(0, 5), (1, 10), (2, 15), (3, 12)], r"line 3: P\(0\) = 5000 Pa"),
])
def test_validation_messages_name_file_line_and_value(tmp_path, rows, pattern):
    path = write(tmp_path, table("dV_mL,P_kPa", rows=rows))
    with pytest.raises(PVLawError, match=pattern) as info:
        load_law(path)
    assert str(path) in str(info.value)


def test_options_fix_offsets_and_duplicates(tmp_path):
    shifted = write(tmp_path, table("dV_mL,P_kPa", rows=[(1, 5), (2, 10), (3, 15), (4, 12)]))
    law = load_law(shifted, dv_offset="first", shift_pressure=True)
    assert law.dv[0] == 0 and law.p[0] == 0 and law.p[1] == pytest.approx(5e3)
    dup = write(tmp_path, table("dV_mL,P_kPa", rows=ROWS[:3] + [ROWS[2]] + ROWS[3:]))
    with pytest.warns(UserWarning, match="duplicate"):
        assert load_law(dup).dv.size == len(ROWS)


@pytest.mark.parametrize("text, pattern", [
    ("dV,P\n0,0\n", "needs a volume column and a pressure column"),
    ("dV_mL,P_kPa\n0,0\n1,x\n", "line 3: cannot read 'x'"),
    ("dV_gallon,P_kPa\n0,0\n", "unknown volume unit 'gallon'"),
    ("# only comments\n", "no header"),
    ("dV_mL,P_kPa\n0,0\n1,2,3\n", "line 3: 3 fields"),
])
def test_bad_files(tmp_path, text, pattern):
    with pytest.raises(PVLawError, match=pattern):
        load_law(write(tmp_path, text))


def test_missing_file_and_unknown_name_suggest():
    with pytest.raises(PVLawError, match="no such file"):
        load_law("/nonexistent/law.csv")
    with pytest.raises(PVLawError, match="did you mean 'metacap_fig1'"):
        get_law("metacap_fig")


def readme_classes():
    """name -> class from the rows of data/pv_curves/README.md."""
    text = (data_dir() / "pv_curves" / "README.md").read_text()
    classes = {}
    for name in shipped_law_names():
        row = next(line for line in text.splitlines()
                   if line.startswith("|") and f"`{name}`" in line.split("|")[1])
        classes[name] = re.search(r"\b(monotone|monostable|bistable)\b", row).group(1)
    return classes


def test_every_shipped_law_loads_with_its_stated_class():
    names = shipped_law_names()
    assert {"metacap_fig1", "thin_cap", "thick_cap", "valve_cap", "swimmer_cap",
            "bending_actuator"} <= set(names)
    for name, expected in readme_classes().items():
        law = get_law(name)
        assert law.features().law_class == expected, name
        assert law.metadata["class"] == expected
        assert "source" in law.metadata


def test_shipped_data_is_package_data():
    """The data folder is found through the package, not the source tree."""
    assert (data_dir() / "pv_curves" / "metacap_fig1.csv").is_file()
    assert Path(data_dir()).name == "data"


# ---------------------------------------------------------------- property-based
volumes = st.lists(st.floats(1e-3, 1e3, allow_nan=False), min_size=3, max_size=30, unique=True)


@st.composite
def valid_tables(draw):
    xs = sorted(draw(volumes))
    ps = draw(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=len(xs),
                       max_size=len(xs)))
    ps[-1] = ps[-1] if ps[-1] != 0 else 1.0
    rows = [(0.0, 0.0)] + list(zip(xs, ps))
    unit_v, unit_p = draw(st.sampled_from(["mL", "uL", "m3"])), draw(st.sampled_from(
        ["kPa", "Pa", "bar"]))
    style = draw(st.sampled_from(["dV_{v},P_{p}", "dV [{v}],P [{p}]",
                                  "volume_change_{v},pressure_{p}"]))
    return style.format(v=unit_v, p=unit_p), rows


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(valid_tables())
def test_loader_accepts_every_valid_table(tmp_path, spec):
    header, rows = spec
    law = load_law(write(tmp_path, table(header, rows=rows)))
    assert law.dv.size == len(rows)
    assert np.all(np.isfinite(law.pressure(law.dv)))


MUTATIONS = ["nan", "inf", "text", "swap", "drop_column", "short", "offset", "unit", "empty"]


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(valid_tables(), st.sampled_from(MUTATIONS), st.integers(0, 1000))
def test_loader_rejects_mutated_tables_with_pvlawerror(tmp_path, spec, mutation, seed):
    header, rows = spec
    rows = [list(r) for r in rows]
    i = 1 + seed % (len(rows) - 1)
    lines = None
    if mutation in ("nan", "inf"):
        rows[i][seed % 2] = float(mutation)
    elif mutation == "text":
        lines = [f"{a},{b}" for a, b in rows]
        lines[i] = f"{rows[i][0]},12kPa?"
    elif mutation == "swap":
        rows[i][0] = rows[i - 1][0]
        rows[i][1] = rows[i - 1][1] + 1.0
    elif mutation == "drop_column":
        lines = [f"{a}" for a, _ in rows]
    elif mutation == "short":
        rows = rows[:3]
    elif mutation == "offset":
        rows[0][0] = -1.0
    elif mutation == "unit":
        header = header.replace("P", "P_furlong", 1).replace("_furlong_", "_furlong")
        header = "dV_furlong,P_Pa"
    elif mutation == "empty":
        lines, header = [], ""
    body = "\n".join(lines if lines is not None else [f"{a},{b}" for a, b in rows])
    path = write(tmp_path, f"{header}\n{body}\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(PVLawError):
            load_law(path)


def test_a_file_names_its_default_interpolation(tmp_path):
    """A law file with a '# interpolation: pchip' line (as the shell model writes for a law
    that jumps at a volume fold) loads with PCHIP unless the caller asks for another."""
    dv = np.linspace(0.0, 10.0, 12)
    p = 3.0 * dv + 0.1 * dv**2
    rows = "\n".join(f"{v:.6g},{q:.6g}" for v, q in zip(dv, p))
    path = tmp_path / "jump.csv"
    path.write_text(f"# interpolation: pchip\ndV_mL,P_kPa\n{rows}\n")
    assert load_law(path).interpolation == "pchip"
    assert load_law(path, interpolation="cubic").interpolation == "cubic"
