"""Force-deflection laws F(delta): the P-V law's machinery on another pair of quantities.

Closed forms of a bistable cubic F = k d (1 - d/a)(1 - d/b) (its features exactly), the table
contract ``delta [mm],F [N]`` in every unit, one-line refusals, a property test of the
loader, and the P-V laws unchanged beside it.
"""

import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from metacap_sim import MetacapError, PVLaw
from metacap_sim.errors import PVLawError
from metacap_sim.laws.force_law import ForceLaw, get_force_law, load_force_law
from metacap_sim.laws.library import get_law

K, A, B = 2000.0, 4e-3, 8e-3  # [N/m], [m], [m]: a bistable cubic


def cubic(d, k=K, a=A, b=B):
    return k * d * (1 - d / a) * (1 - d / b)


def cubic_law(points=81, top=10e-3, **kw):
    d = np.linspace(0.0, top, points)
    return ForceLaw.from_arrays(d, cubic(d), name="cubic", **kw)


def write(tmp_path, text, name="f.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_cubic_features_are_its_closed_forms():
    """A C2 spline reproduces a cubic exactly, so every feature is the formula's:
    zeros a and b, E_b = E(a) = k a^2 (1/6 - a/(12 b)), E(b) = k b^2 (1/6 - b/(12 a)), the
    extrema at the roots of F' = k (1 - 2 d (1/a + 1/b) + 3 d^2/(a b)), F'(0) = k."""
    feats = cubic_law().features()
    assert feats.law_class == "bistable"
    np.testing.assert_allclose(feats.zeros, [A, B], rtol=1e-12)
    assert feats.everted_dv == pytest.approx(B, rel=1e-12)
    assert feats.energy_barrier == pytest.approx(K * A**2 * (1 / 6 - A / (12 * B)), rel=1e-12)
    assert feats.stored_energy == pytest.approx(K * B**2 * (1 / 6 - B / (12 * A)), abs=1e-15)
    s = 1 / A + 1 / B
    roots = np.sort(np.roots([3 / (A * B), -2 * s, 1.0]))
    assert feats.peaks[0].x == pytest.approx(roots[0], rel=1e-10)
    assert feats.valleys[0].x == pytest.approx(roots[1], rel=1e-10)
    assert feats.peaks[0].y == pytest.approx(cubic(roots[0]), rel=1e-10)
    assert feats.initial_stiffness == pytest.approx(K, rel=1e-12)
    doc = feats.to_dict()
    for key in ("initial_stiffness_n_per_m", "peaks", "valleys", "class", "energy_barrier_j",
                "everted_delta_m", "zeros_m", "range_m", "noise_n"):
        assert key in doc
    assert set(doc["peaks"][0]) == {"delta_m", "f_n"}


def test_energy_is_the_integral_of_force():
    law = cubic_law()
    d = np.linspace(0, 10e-3, 7)
    exact = K * (d**2 / 2 - d**3 * (1 / A + 1 / B) / 3 + d**4 / (4 * A * B))
    np.testing.assert_allclose(law.energy(d), exact, rtol=1e-12, atol=1e-18)
    assert law.force(2e-3) == pytest.approx(cubic(2e-3), rel=1e-12)


def test_monostable_law_cannot_snap():
    d = np.linspace(0, 10e-3, 41)
    law = ForceLaw.from_arrays(d, cubic(d) + 3.0 * d / 10e-3 * 2.0)  # the valley stays > 0
    feats = law.features()
    assert feats.law_class == "monostable"
    assert feats.energy_barrier is None and feats.everted_dv is None


@pytest.mark.parametrize("header, dscale, fscale", [
    ("delta [mm],F [N]", 1e-3, 1.0),
    ("delta_m,F_N", 1.0, 1.0),
    ("deflection_um,force_mN", 1e-6, 1e-3),
    ("delta (mm),F (kN)", 1e-3, 1e3),
    ("displacement_cm,load_N", 1e-2, 1.0),
])
def test_table_contract_in_every_unit(tmp_path, header, dscale, fscale):
    rows = [(0, 0), (1, 2.5), (2, 3), (3, 1.5), (4, 0), (5, -1), (6, 0), (7, 3)]
    text = "# source: test\n" + header + "\n" + "\n".join(f"{a},{b}" for a, b in rows)
    law = load_force_law(write(tmp_path, text))
    np.testing.assert_allclose(law.delta, [r[0] * dscale for r in rows])
    np.testing.assert_allclose(law.f, [r[1] * fscale for r in rows])
    assert law.metadata["source"] == "test" and law.features().law_class == "bistable"


def test_rpt_report_needs_its_units(tmp_path):
    rows = "".join(f"  {a:.6E}  {b:.6E}\n" for a, b in [(0, 0), (1, 2), (2, 3), (3, 1), (4, 0)])
    path = write(tmp_path, "  X  RF2\n" + rows, "run.rpt")
    with pytest.raises(PVLawError, match="--length-unit and --force-unit"):
        load_force_law(path)
    law = load_force_law(path, length_unit="mm", force_unit="mN")
    assert law.delta[-1] == pytest.approx(4e-3) and law.f[2] == pytest.approx(3e-3)


@pytest.mark.parametrize("body, match", [
    ("delta [mm],F [N]\n0,0\n1,1\n1,2\n3,1\n", r"line 4: delta = 0.001 m after 0.001 m; "
     "delta must be strictly increasing"),
    ("delta [mm],F [N]\n0,1\n1,2\n2,3\n3,1\n", r"line 2: F\(0\) = 1 N; a law must start at zero "
     "force"),
    ("delta [mm],F [N]\n0,0\n1,nan\n2,3\n3,1\n", r"line 3: F = nan is not finite"),
    ("delta [mm],F [N]\n0,0\n1,1\n2,2\n", r"3 points; a force law needs at least 4"),
    ("dV [mL],F [N]\n0,0\n1,1\n2,2\n3,1\n", r"needs a deflection column and a force column"),
    ("delta [mm],F [MN]\n0,0\n1,1\n2,2\n3,1\n", r"unknown force unit 'MN'"),
    ("delta [km],F [N]\n0,0\n1,1\n2,2\n3,1\n", r"unknown length unit 'km'"),
    ("delta [m],F [N]\n0,0\n100,1\n200,2\n300,1\n", r"deflections span 300 m"),
])
def test_bad_force_tables_fail_in_one_line(tmp_path, body, match):
    with pytest.raises(PVLawError, match=match) as info:
        load_force_law(write(tmp_path, body))
    assert "\n" not in str(info.value)


def test_out_of_table_evaluation_names_the_deflection():
    with pytest.raises(PVLawError, match=r"delta = 12 mm is outside its table \[0, 10\] mm"):
        cubic_law().force(12e-3)
    assert cubic_law(extrapolate="linear").force(11e-3) == pytest.approx(
        cubic(10e-3) + (11e-3 - 10e-3) * float(cubic_law().stiffness(10e-3)), rel=1e-9)


def test_shipped_force_laws_and_pv_laws_side_by_side():
    law = get_force_law("passive_gripper_flex80")
    feats = law.features()
    assert feats.law_class == "bistable"
    assert feats.initial_stiffness == pytest.approx(2275.5 * 1.55 / 0.36, rel=1e-6)
    with pytest.raises(PVLawError, match="did you mean 'passive_gripper_flex80'"):
        get_force_law("passive_gripper_flex8")
    pv = get_law("metacap_fig1").features().to_dict()  # P-V keys as before
    assert "initial_stiffness_n_per_m" not in pv and "dv_m3" in pv["peaks"][0]
    assert isinstance(get_law("metacap_fig1"), PVLaw) and not isinstance(law, PVLaw)


def test_characterize_and_plot_take_force_laws(tmp_path, run_cli):
    path = write(tmp_path, "delta [mm],F [N]\n" + "\n".join(
        f"{d * 1e3:.9g},{cubic(d):.12g}" for d in np.linspace(0, 10e-3, 41)))
    code, out, _ = run_cli("characterize", str(path), "--json")
    assert code == 0, out
    doc = json.loads(out)
    assert doc["class"] == "bistable"
    assert doc["initial_stiffness_n_per_m"] == pytest.approx(K, rel=1e-9)
    assert doc["energy_barrier_j"] == pytest.approx(K * A**2 * (1 / 6 - A / (12 * B)))
    code, out, _ = run_cli("characterize", "passive_gripper_elite32")
    assert code == 0 and "initial stiffness [N/m]:  2276" in out, out
    png = tmp_path / "f.png"
    code, out, err = run_cli("plot", str(path), "passive_gripper_flex80", "-o", str(png))
    assert code == 0 and png.stat().st_size > 0, err
    code, _, err = run_cli("plot", str(path), "metacap_fig1", "-o", str(png))
    assert code == 2 and "force laws and P-V laws" in err and err.count("\n") == 1
    code, _, err = run_cli("characterize", str(path), "--length-unit", "mm", "--force-unit", "N")
    assert code == 2 and "go with an .rpt report" in err


SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@st.composite
def force_tables(draw):
    """A force table, valid or mutated: a header from the accepted forms and some others,
    rows of numbers (random, or a monotone deflection with a snap-like force)."""
    header = draw(st.sampled_from(["delta [mm],F [N]", "delta_m,F_N", "deflection_um,force_mN",
                                   "delta [mm],F [Pa]", "x,y", "delta [mm]"]))
    n = draw(st.integers(0, 12))
    if draw(st.booleans()):
        d = np.cumsum([0.0] + draw(st.lists(st.floats(0.01, 5), min_size=n, max_size=n)))
        rows = [f"{a:.6g},{cubic(a * 1e-3) * 100:.6g}" for a in d]
    else:
        cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                         st.text(alphabet="0123456789.-e,", max_size=6))
        rows = [",".join(draw(st.lists(cell, min_size=1, max_size=3))) for _ in range(n)]
    return header + "\n" + "\n".join(rows) + "\n"


@SETTINGS
@given(text=force_tables())
def test_any_force_table_loads_or_fails_in_one_line(tmp_path, text):
    path = tmp_path / "f.csv"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            law = load_force_law(path)
            feats = law.features()
        except Exception as err:  # noqa: BLE001 - the property: only one-line MetacapErrors
            assert isinstance(err, MetacapError), repr(err)
            assert "\n" not in str(err)
            return
    assert feats.law_class in ("bistable", "monostable", "monotone", "softening", "irregular")
    if feats.energy_barrier is not None:
        assert math.isfinite(feats.energy_barrier)


def test_a_force_path_that_folds_gives_the_deflection_controlled_push(tmp_path):
    """A path whose deflection turns back (snap-back under a rigid indenter): the push jumps
    at fixed delta from the fold to the later branch, as a P-V path's inflation law does."""
    from metacap_sim.laws.force_law import load_force_path

    s = np.linspace(0.0, 1.0, 201)
    delta = 10e-3 * s + 2e-3 * np.sin(2 * np.pi * s)  # turns back near s = 0.4, on at 0.6
    force = 3.0 * np.sin(np.pi * s) + 0.5 * s
    path = write(tmp_path, "delta [mm],F [N]\n" + "\n".join(
        f"{d * 1e3:.12g},{f:.12g}" for d, f in zip(delta, force)))
    folding = load_force_path(path)
    assert [f.kind for f in folding.folds] == ["max", "min"]
    push = folding.inflation_law()
    assert isinstance(push, ForceLaw) and np.all(np.diff(push.delta) > 0)
    assert "deflection-controlled inflation" in push.metadata["law"]
    with pytest.raises(PVLawError, match="delta must be strictly increasing; if the table is "
                       "an equilibrium path"):
        load_force_law(path)
    assert "delta up to" in repr(folding) and "deflection fold(s)" in repr(folding)
