"""Issue 23 for laws: short exact tables stay exact, rounded staircases are seen as rounded,
wrong Python arguments raise one-line MetacapErrors, and V0* is refined on every turn of h."""

import json
import math
import warnings

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from metacap_sim import PVLaw, get_law, load_law, predict_snap
from metacap_sim.errors import InputTypeError, MetacapError, MetacapWarning, PVLawError
from metacap_sim.laws.interpolation import MIN_NOISE_ROWS, table_noise
from metacap_sim.levels.snap import _h, critical_volume

ML = 1e-6
FIVE_DV = np.arange(5.0) * ML
FIVE_P = np.array([0.0, 10.0, 15.0, 12.0, 20.0]) * 1e3


@pytest.fixture(scope="module")
def fig1():
    return get_law("metacap_fig1")


@pytest.fixture
def five_csv(tmp_path):
    path = tmp_path / "five.csv"
    rows = "\n".join(f"{v / ML:g},{p / 1e3:g}" for v, p in zip(FIVE_DV, FIVE_P))
    path.write_text("dV_mL,P_kPa\n" + rows + "\n")
    return path


# ---------------------------------------------------------------- short tables stay exact
def test_a_five_row_table_keeps_its_real_peak():
    law = PVLaw.from_arrays(FIVE_DV, FIVE_P)
    assert law.interpolation == "cubic" and law.noise is None
    assert "noise not estimated" in repr(law)
    np.testing.assert_allclose(law.pressure(FIVE_DV), FIVE_P, atol=1e-9)  # exact at every row
    feats = law.features()
    assert feats.law_class == "monostable" and len(feats.peaks) == len(feats.valleys) == 1
    assert feats.peaks[0].p == pytest.approx(15e3, rel=1e-3)  # the cubic's top near row 2
    assert feats.to_dict()["noise_pa"] is None


def test_the_noise_is_estimated_from_min_noise_rows_on(fig1):
    for rows, estimated in ((MIN_NOISE_ROWS - 1, False), (MIN_NOISE_ROWS, True)):
        dv = np.linspace(0, fig1.dv_max, rows)
        assert (table_noise(dv, fig1.pressure(dv)) is not None) == estimated


def test_explicit_smoothing_of_a_short_table_warns_and_stays_exact():
    with pytest.warns(MetacapWarning, match="too few to estimate the table's noise"):
        law = PVLaw.from_arrays(FIVE_DV, FIVE_P, interpolation="smoothing")
    assert law.interpolation == "cubic"
    np.testing.assert_allclose(law.pressure(FIVE_DV), FIVE_P, atol=1e-9)
    lam = PVLaw.from_arrays(FIVE_DV, FIVE_P, interpolation="smoothing", smoothing=1e3)
    assert lam.interpolation == "smoothing"  # with a penalty the user decides


def test_the_cli_snaps_on_a_five_row_table_and_says_the_noise_is_unknown(run_cli, five_csv):
    code, out, _ = run_cli("characterize", str(five_csv), "--json")
    data = json.loads(out)
    assert code == 0 and data["class"] == "monostable" and data["noise_pa"] is None
    code, out, _ = run_cli("characterize", str(five_csv))
    assert code == 0 and "noise not estimated" in out
    code, out, err = run_cli("energy", str(five_csv), "--v0", "90", "--json")
    assert code == 0, err
    row = json.loads(out)["results"][0]
    assert row["snaps"] and row["onset_p_pa"] == pytest.approx(15e3, rel=0.01)
    code, out, err = run_cli("couple", str(five_csv), "bending_actuator")
    assert code == 0 and "no snap" not in out and "P =   15.004 kPa" in out, err


def test_pchip_puts_the_peak_of_a_short_table_on_its_row():
    """PCHIP's slope is zero at a row that is a local maximum: the peak is that row, exactly
    (a crossing of P' found at a node, not inside a piece)."""
    feats = PVLaw.from_arrays(FIVE_DV, FIVE_P, interpolation="pchip").features()
    assert feats.peaks[0].dv == pytest.approx(2 * ML, rel=1e-12)
    assert feats.peaks[0].p == pytest.approx(15e3, rel=1e-12)


# ---------------------------------------------------------------- rounded staircases
def test_a_table_rounded_coarser_than_its_rows_is_seen_as_rounded(fig1):
    """200,000 rows rounded to 0.01 kPa: runs of equal pressures. The noise is the rounding
    error's, step / sqrt(12), and the automatic fit keeps the law's one peak and valley."""
    dv = np.linspace(0, fig1.dv_max, 200_000)
    p = np.round(fig1.pressure(dv), -1)  # 10 Pa steps; the law changes < 1 Pa per row
    assert np.mean(np.diff(p) == 0) > 0.5
    assert table_noise(dv, p) == pytest.approx(10.0 / math.sqrt(12), rel=0.3)
    law = PVLaw.from_arrays(dv, p)
    feats = law.features()
    assert law.interpolation == "smoothing"
    assert len(feats.peaks) == len(feats.valleys) == 1
    clean = predict_snap(fig1, [10 * ML, 90 * ML]).de_total
    np.testing.assert_allclose(predict_snap(law, [10 * ML, 90 * ML]).de_total, clean, rtol=1e-3)


# ---------------------------------------------------------------- V0* on a wiggly branch
def test_critical_volume_is_the_minimum_of_h_on_a_branch_with_many_turns(fig1):
    """A C2 spline through 3,000 rows with 0.001 % noise keeps one peak but its slope wiggles,
    so h = -dV - K/P' has hundreds of local extrema; V0* is still its global minimum, checked
    against h sampled densely around the grid's minimum."""
    dv = np.linspace(0, fig1.dv_max, 3000)
    p = fig1.pressure(dv) + np.random.default_rng(5).normal(0, 0.05, dv.size)
    p[0] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MetacapWarning)
        law = PVLaw.from_arrays(dv, p, interpolation="cubic", p0_tol=1.0)
    feats = law.features()
    assert len(feats.peaks) == 1
    from metacap_sim.physics.gas import IdealGas

    x = np.linspace(feats.peaks[0].dv, feats.valleys[0].dv, 400_001)[1:-1]
    h = _h(law, IdealGas(), 101325.0, x)
    assert np.count_nonzero(np.diff(np.sign(np.diff(h[np.isfinite(h)])))) > 100
    assert critical_volume(law) == pytest.approx(max(np.min(h), 0.0), rel=1e-6, abs=1e-12)


def test_critical_volume_of_a_smooth_law_matches_its_dense_minimum():
    """A law whose descending branch (peak 5.8 mL, valley 14.2 mL) is gentle enough for
    V0* > 0."""
    dv = np.linspace(0, 16, 400) * ML
    p = 40e3 * np.sin(np.pi * dv / (10 * ML)) + 3e3 * dv / ML
    p[0] = 0.0
    law = PVLaw.from_arrays(dv, p)
    from metacap_sim.physics.gas import IdealGas

    feats = law.features()
    x = np.linspace(feats.peaks[0].dv, feats.valleys[0].dv, 200_001)[1:-1]
    h = _h(law, IdealGas(), 101325.0, x)
    v0_star = critical_volume(law)
    assert v0_star > 0
    assert v0_star == pytest.approx(np.min(h), rel=1e-8)
    assert v0_star <= np.min(h)  # the refinement finds the minimum, not a point above it


# ---------------------------------------------------------------- Python arguments
def _table(fig1, rows=60):
    dv = np.linspace(0, fig1.dv_max, rows)
    return dv, fig1.pressure(dv)


@pytest.mark.parametrize("call, kind, words", [
    (lambda law, dv, p: load_law(None), InputTypeError, "load_law path"),
    (lambda law, dv, p: load_law(3), InputTypeError, "load_law path"),
    (lambda law, dv, p: PVLaw.from_arrays(dv + ML, p, dv_offset="abc"), InputTypeError,
     "dv_offset"),
    (lambda law, dv, p: PVLaw.from_arrays(dv + ML, p, dv_offset="1e-6"), InputTypeError,
     "'first'"),
    (lambda law, dv, p: PVLaw.from_arrays(dv + ML, p, dv_offset=math.inf), PVLawError,
     "finite"),
    (lambda law, dv, p: PVLaw.from_arrays(dv, p, interpolation="smoothing", smoothing=-1),
     PVLawError, "smoothing = -1"),
    (lambda law, dv, p: PVLaw.from_arrays(dv, p, smoothing=0), PVLawError, "> 0"),
    (lambda law, dv, p: PVLaw.from_arrays(dv, p, smoothing=math.nan), PVLawError, "smoothing"),
    (lambda law, dv, p: PVLaw.from_arrays(dv, p, smoothing="x"), InputTypeError, "smoothing"),
    (lambda law, dv, p: PVLaw.from_arrays(dv, p, p0_tol="x"), InputTypeError, "p0_tol"),
    (lambda law, dv, p: PVLaw.from_arrays(dv, p, p0_tol=-1), PVLawError, ">= 0"),
    (lambda law, dv, p: PVLaw.from_arrays(dv, p, name=3), InputTypeError, "name"),
    (lambda law, dv, p: law.pressure("abc"), InputTypeError, "dv"),
    (lambda law, dv, p: law.energy([1e-6, "a"]), InputTypeError, "dv"),
    (lambda law, dv, p: law.stiffness(None), InputTypeError, "dv"),
    (lambda law, dv, p: law.pressure(True), InputTypeError, "dv"),
])
def test_wrong_python_arguments_raise_one_line_metacap_errors(fig1, call, kind, words):
    dv, p = _table(fig1)
    with pytest.raises(kind) as err:
        call(fig1, dv, p)
    assert isinstance(err.value, MetacapError)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_load_law_checks_its_keywords_and_scales(tmp_path, five_csv):
    with pytest.raises(InputTypeError, match="did you mean 'interpolation'"):
        load_law(five_csv, interpolaton="cubic")
    norm = tmp_path / "norm.csv"
    norm.write_text("dV_over_R3,P_over_mu\n0,0\n1,1\n2,1.5\n3,1.2\n4,2\n")
    with pytest.raises(InputTypeError, match="shear_modulus"):
        load_law(norm, shear_modulus="1 MPa", radius=0.01)
    with pytest.raises(PVLawError, match="radius = -0.01"):
        load_law(norm, shear_modulus=1e6, radius=-0.01)
    law = load_law(norm, shear_modulus=1e6, radius=0.01)
    assert law.pressure(2e-6) == pytest.approx(1.5e6)


def test_a_valid_text_offset_is_first_and_numbers_shift(fig1):
    dv, p = _table(fig1)
    a = PVLaw.from_arrays(dv + ML, p, dv_offset="first")
    b = PVLaw.from_arrays(dv + ML, p, dv_offset=np.float32(1.0) * ML)
    assert a.dv_max == pytest.approx(b.dv_max, rel=1e-6)
    assert CubicSpline(dv, p)(0.5 * fig1.dv_max) == pytest.approx(
        float(a.pressure(0.5 * fig1.dv_max)), rel=1e-9)
