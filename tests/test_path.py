"""Equilibrium paths that fold in volume: validation, folds, the volume-controlled inflation and
deflation laws, the strain energy along the path, the snap of a gas chamber on the path, and
path files (CSV from write_path_csv, Abaqus .rpt)."""


import numpy as np
import pytest
from scipy.optimize import brentq

from metacap_sim import PVLaw, predict_snap
from metacap_sim.errors import PVLawError
from metacap_sim.physics.gas import IdealGas
from metacap_sim.laws.loaders import load_law, load_path
from metacap_sim.laws.path import FoldingPath
from metacap_sim.levels.path_snap import snap_on_path
from metacap_sim.units import P_ATM

# ---------------------------------------------------------------- a constructed S-shaped path
# dV(t) = A (t^3 - 1.5 t^2 + 0.6 t) turns back at t1 and forward again at t2 (dV' = 0);
# P(t) = K t (t - 0.75)^2 peaks at t = 0.25 (before the fold), falls through both folds to a
# valley at t = 0.75 and rises again: a cubic-like law, folded in volume.
A, K = 1e-4, 3.2e5
T1, T2 = (3 - np.sqrt(1.8)) / 6, (3 + np.sqrt(1.8)) / 6
DV = np.polynomial.Polynomial([0.0, 0.6 * A, -1.5 * A, A])
PP = np.polynomial.Polynomial([0.0, 0.5625 * K, -1.5 * K, K])


def s_path(points=201, t_end=1.0, **options):
    t = np.linspace(0.0, t_end, points)
    return FoldingPath(DV(t), PP(t), name="s-curve", **options)


def branch_pressure(x, lo, hi):
    """P on the branch t in [lo, hi] where dV is monotone, at volume x."""
    return np.array([PP(brentq(lambda t, v=v: DV(t) - v, lo, hi, xtol=1e-15)) for v in x])


D1, D2 = DV(T1), DV(T2)  # the volume maximum and minimum
T3 = brentq(lambda t: DV(t) - D1, T2, 1.0)  # where the path comes back up to D1
T0 = brentq(lambda t: DV(t) - D2, 0.0, T1)  # where the first branch has D2


def test_folds_are_the_extrema_of_dv_along_the_path():
    path = s_path()
    assert path.interpolation == "cubic"
    assert [f.kind for f in path.folds] == ["max", "min"]
    (v1, p1), (v2, p2) = path.volume_folds
    assert v1 == pytest.approx(D1, rel=1e-6) and p1 == pytest.approx(PP(T1), rel=1e-4)
    assert v2 == pytest.approx(D2, rel=1e-6) and p2 == pytest.approx(PP(T2), rel=1e-2)
    assert path.folds[0].s < path.folds[1].s
    monotone = FoldingPath(DV(np.linspace(0, T1 * 0.99, 50)), PP(np.linspace(0, T1 * 0.99, 50)))
    assert monotone.volume_folds == []


def test_strain_energy_along_the_path_is_the_integral_of_p_dv():
    path = s_path()
    integrand = (PP * DV.deriv()).integ()
    # through the fold and back: E(s) is a state function of the path, not of dV
    assert path.energy[-1] == pytest.approx(integrand(1.0), rel=1e-7)
    s_fold = path.folds[0].s
    assert path.strain_energy(s_fold) == pytest.approx(integrand(T1), rel=1e-5)
    np.testing.assert_allclose(path.strain_energy(path.s), path.energy, rtol=0, atol=1e-15)
    # the polyline: the trapezoid rule
    lin = s_path(interpolation="linear")
    trapezoid = np.concatenate(([0.0], np.cumsum(0.5 * (lin.p[1:] + lin.p[:-1])
                                                 * np.diff(lin.dv))))
    np.testing.assert_allclose(lin.energy, trapezoid, rtol=1e-12, atol=1e-18)


def test_inflation_and_deflation_laws_are_single_valued_and_hysteretic():
    path = s_path()
    up, down = path.inflation_law(), path.deflation_law()
    for law in (up, down):
        assert isinstance(law, PVLaw)
        assert np.all(np.diff(law.dv) > 0) and law.dv[0] == 0.0
        assert law.dv_max == pytest.approx(DV(1.0), rel=1e-12)
    # away from the folds both follow the path's branches
    below = np.linspace(0.0, 0.9 * D2, 40)
    above = np.linspace(D1 * 1.05, DV(1.0), 40)
    for law in (up, down):
        np.testing.assert_allclose(law.pressure(below), branch_pressure(below, 0, T1),
                                   rtol=2e-3, atol=1.0)
        np.testing.assert_allclose(law.pressure(above), branch_pressure(above, T2, 1.0),
                                   rtol=2e-3, atol=1.0)
    # between the folds: inflation stays on the first branch, deflation on the last one
    between = np.linspace(D2 * 1.1, D1 * 0.95, 30)
    np.testing.assert_allclose(up.pressure(between), branch_pressure(between, 0, T1),
                               rtol=2e-3)
    np.testing.assert_allclose(down.pressure(between), branch_pressure(between, T2, 1.0),
                               rtol=2e-3)
    assert np.all(up.pressure(between) - down.pressure(between) > 1e3)
    # the jumps, at fixed dV: inflation at the volume maximum, deflation at the minimum
    w = 1e-6 * DV(1.0)
    assert up.pressure(D1) == pytest.approx(PP(T1), rel=1e-4)
    assert up.pressure(D1 + 2 * w) == pytest.approx(PP(T3), rel=1e-3)
    assert down.pressure(D2) == pytest.approx(PP(T2), rel=1e-2)
    assert down.pressure(D2 - 2 * w) == pytest.approx(PP(T0), rel=1e-3)
    assert "jumps at fixed dV" in up.metadata["law"]
    # the laws work everywhere a law does: features, snaps
    assert up.features().peaks[0].dv == pytest.approx(DV(0.25), rel=1e-4)
    assert predict_snap(up, 1e-5).snaps[0]


def test_laws_of_a_path_that_never_folds_are_the_law_itself():
    t = np.linspace(0.0, 1.0, 60)
    dv, p = 1e-5 * t, 2e4 * (6.75 * t * (t - 1) ** 2 + 0.9 * t ** 3)
    path, law = FoldingPath(dv, p), PVLaw.from_arrays(dv, p)
    for derived in (path.inflation_law(), path.deflation_law()):
        np.testing.assert_array_equal(derived.coeffs, law.coeffs)


def test_a_path_ending_in_a_fold_ends_its_inflation_law_there():
    path = s_path(t_end=0.5)  # past the volume maximum, before the path turns forward
    up, down = path.inflation_law(), path.deflation_law()
    assert up.dv_max == pytest.approx(D1, rel=1e-9)
    assert down.dv_max == pytest.approx(D1, rel=1e-9)
    assert "jumps" not in up.metadata["law"]


def test_linear_path_has_its_folds_at_vertices():
    path = s_path(interpolation="linear")
    assert [f.kind for f in path.folds] == ["max", "min"]
    assert path.folds[0].dv == pytest.approx(D1, rel=1e-4)
    up = path.inflation_law()
    assert np.all(np.diff(up.dv) > 0)


# ---------------------------------------------------------------- snap on the path
def test_gas_snaps_before_the_volume_fold_and_lands_on_the_later_branch():
    path = s_path()
    v0 = np.geomspace(1e-7, 1e-2, 12)
    res = snap_on_path(path, v0)
    assert res.snaps.all()
    fold = path.folds[0]
    assert np.all(res.onset_s < fold.s) and np.all(res.onset_dv < fold.dv)
    assert np.all(res.post_s > path.folds[1].s)
    # a smaller chamber is stiffer: its onset is later, toward the fold (volume control)
    assert np.all(np.diff(res.onset_s) < 0)
    assert res.onset_dv[0] == pytest.approx(fold.dv, rel=1e-3)
    assert res.onset_dv[-1] == pytest.approx(DV(0.25), rel=1e-3)  # large V0: the peak
    # the content returns to its onset value at the landing
    c_on = (P_ATM + res.onset_p) * (v0 + res.onset_dv)
    c_post = (P_ATM + res.post_p) * (v0 + res.post_dv)
    np.testing.assert_allclose(c_post, c_on, rtol=1e-12)
    # isothermal closed form of the air's work, and the cap's energy along the path
    p_s, v_s, v_t = P_ATM + res.onset_p, v0 + res.onset_dv, v0 + res.post_dv
    np.testing.assert_allclose(res.de_air, p_s * v_s * np.log(v_t / v_s) - P_ATM * (v_t - v_s),
                               rtol=1e-6)
    np.testing.assert_allclose(
        res.de_cap, path.strain_energy(res.onset_s) - path.strain_energy(res.post_s))
    assert np.all(res.de_total > 0)
    assert res.critical_v0 == 0.0  # every chamber snaps at or before a volume fold
    # vectorised = one by one
    one = snap_on_path(path, v0[5])
    assert one.post_dv[0] == pytest.approx(res.post_dv[5], rel=1e-12)


def test_polytropic_snap_and_no_snap_cases():
    path = s_path()
    res = snap_on_path(path, [1e-5, 1e-3], n=1.4)
    iso = snap_on_path(path, [1e-5, 1e-3])
    assert res.snaps.all() and np.all(res.onset_dv > iso.onset_dv)  # the stiffer gas
    n = 1.4
    c_on = (P_ATM + res.onset_p) * (res.v0 + res.onset_dv) ** n
    c_post = (P_ATM + res.post_p) * (res.v0 + res.post_dv) ** n
    np.testing.assert_allclose(c_post, c_on, rtol=1e-10)
    # a path cut before it comes back: no landing on it
    short = snap_on_path(s_path(t_end=0.6), 1e-4)
    assert not short.snaps[0] and "beyond the end of the path" in short.reason[0]
    assert np.isnan(short.de_air[0])
    # a law that never softens enough: the content rises all along
    t = np.linspace(0, 1, 50)
    stiff = FoldingPath(1e-5 * t, 1e4 * t * (1 + 0.1 * t))
    assert "rises all along the path" in snap_on_path(stiff, 1e-4).reason[0]


def smooth_law_table(points):
    t = np.linspace(0.0, 1.0, points)
    return 1e-5 * t, 2e4 * (6.75 * t * (t - 1) ** 2 + 1.5 * t ** 4)


@pytest.mark.parametrize("n", [1.0, 1.4])
def test_on_a_path_that_never_folds_the_snap_is_predict_snaps(n):
    dv, p = smooth_law_table(400)
    law = PVLaw.from_arrays(dv, p)
    v0 = np.geomspace(3e-5, 3e-3, 9)
    ref = predict_snap(law, v0, gas=IdealGas(n), onset="stability")
    assert ref.snaps.sum() >= 6 and not ref.snaps[0]
    for path, tol in ((law, 1e-9), (FoldingPath(dv, p), 1e-6)):
        res = snap_on_path(path, v0, n=n)
        np.testing.assert_array_equal(res.snaps, ref.snaps)
        assert res.reason[0] is not None
        ok = ref.snaps
        for key in ("onset_dv", "post_dv", "de_air", "de_cap", "de_total"):
            np.testing.assert_allclose(getattr(res, key)[ok], getattr(ref, key)[ok], rtol=tol,
                                       err_msg=key)
    assert snap_on_path(law, v0, n=n).critical_v0 == pytest.approx(ref.critical_v0, rel=1e-6)


# ---------------------------------------------------------------- the shell model's thin cap
@pytest.fixture(scope="module")
def thin_cap():
    from metacap_sim.laws.shell import CapGeometry, NeoHookean, solve_cap

    return solve_cap(CapGeometry.plain(), NeoHookean(0.36e6), elements=60)


def test_thin_cap_path_through_a_file(thin_cap, tmp_path):
    from metacap_sim.laws.shell import write_path_csv

    assert thin_cap.volume_folds
    file = tmp_path / "thin_path.csv"
    write_path_csv(thin_cap, file, full_path=True)
    with pytest.raises(PVLawError, match=r"strictly increasing.*load_path\(\.\.\.\)"):
        load_law(file)
    path = load_path(file)
    np.testing.assert_allclose(path.dv, thin_cap.dv, rtol=1e-11, atol=1e-20)
    assert path.metadata["mesh"] == "60 segments along the meridian"
    normalised = tmp_path / "thin_path_n.csv"
    write_path_csv(thin_cap, normalised, full_path=True, normalised=True)
    np.testing.assert_allclose(load_path(normalised).p, path.p, rtol=1e-10, atol=1e-9)
    # one S: a volume maximum (the shell model's fold) and the minimum after it
    assert [f.kind for f in path.folds] == ["max", "min"]
    assert path.folds[0].dv == pytest.approx(thin_cap.volume_folds[0][0], rel=1e-2)
    # the path's energy is the shell's strain energy, through the fold
    np.testing.assert_allclose(path.energy, thin_cap.energy, rtol=1e-3,
                               atol=1e-4 * thin_cap.energy[-1])
    up, down = path.inflation_law(), path.deflation_law()
    assert up.features().law_class == "monostable"
    # beyond the jump it passes through the path's own points (CapPath.law() interpolates
    # across the jump from the last point before the fold to the first one beyond it)
    idx = thin_cap.inflation_indices()
    idx = idx[thin_cap.dv[idx] > 1.2 * path.folds[0].dv]
    np.testing.assert_allclose(up.pressure(thin_cap.dv[idx]), thin_cap.p[idx], rtol=1e-9)
    first = np.arange(np.argmax(np.diff(thin_cap.dv) < 0))  # the points before the fold
    np.testing.assert_allclose(up.pressure(thin_cap.dv[first]), thin_cap.p[first], rtol=1e-9,
                               atol=1e-9)
    between = 0.5 * (path.folds[0].dv + path.folds[1].dv)
    assert up.pressure(between) > down.pressure(between) + 1e3  # the hysteresis loop
    # the gas snaps before the fold; the cap's energy is taken along the path
    v0 = np.array([1e-6, 1e-5, 1e-4])
    res = snap_on_path(path, v0)
    assert res.snaps.all() and np.all(res.onset_s < path.folds[0].s)
    assert np.all(res.post_s > path.folds[1].s)
    direct = snap_on_path(thin_cap, v0)
    np.testing.assert_allclose(direct.post_dv, res.post_dv, rtol=1e-9)
    # the inflation law's energy at the landing counts the loop's area, which the path does not
    law_snap = predict_snap(up, v0)
    assert np.all(res.de_cap > law_snap.de_cap)


# ---------------------------------------------------------------- files
def write(tmp_path, text, name="path.csv"):
    file = tmp_path / name
    file.write_text(text)
    return file


def csv(rows, header="dV_mL,P_kPa"):
    return "# source: test\n" + header + "\n" + "".join(f"{a},{b}\n" for a, b in rows)


FOLDED = [(0, 0), (1, 5), (2, 8), (2.5, 7), (2.2, 5), (2.4, 3), (3, 4), (4, 9)]


def test_path_files_load_with_units_and_metadata(tmp_path):
    path = load_path(write(tmp_path, csv(FOLDED, "dV [mL],P [kPa]")))
    assert path.dv[3] == pytest.approx(2.5e-6) and path.p[1] == pytest.approx(5e3)
    assert path.metadata["source"] == "test" and path.name == "path"
    assert [f.kind for f in path.folds] == ["max", "min"]
    assert path.interpolation == "pchip"  # the spline of these 8 points invents a third fold
    assert FoldingPath(path.dv, path.p, interpolation="cubic").interpolation == "cubic"
    report = "\n   X   Y\n\n" + "".join(f"  {a:.6E}  {b:.6E}\n" for a, b in FOLDED)
    rpt = write(tmp_path, report, "riks.rpt")
    from_rpt = load_path(rpt, volume_unit="mL", pressure_unit="kPa")
    np.testing.assert_allclose(from_rpt.dv, path.dv)
    with pytest.raises(PVLawError, match="volume_unit"):
        load_path(rpt)
    # a monotone law file loads as a path whose inflation law is the law
    law_file = write(tmp_path, csv([(0, 0), (1, 5), (2, 8), (3, 7), (4, 9)]), "law.csv")
    np.testing.assert_array_equal(load_path(law_file).inflation_law().coeffs,
                                  load_law(law_file).coeffs)


@pytest.mark.parametrize("rows, header, pattern", [
    ([(0, 0), (1, 1), (2, float("nan")), (1.5, 1), (3, 2)], "dV_mL,P_kPa",
     r"line 5: P = nan is not finite"),
    ([(0, 0), (1, 1), (0.5, 2)], "dV_mL,P_kPa", r"3 points; a path needs at least 4"),
    ([(1, 0), (2, 1), (1.5, 2), (4, 1)], "dV_mL,P_kPa", r"line 3: the path starts at dV"),
    ([(0, 5), (1, 10), (0.5, 15), (3, 12)], "dV_mL,P_kPa", r"line 3: P\(0\) = 5000 Pa"),
    ([(0, 0), (1, 1), (-0.5, 2), (3, 1)], "dV_mL,P_kPa", r"line 5: dV = -5e-07 m\^3 < 0"),
    ([(0, 0), (0, 1), (1, 2), (3, 1)], "dV_mL,P_kPa", r"line 4: .*must start by inflating"),
    ([(0, 0), (1, 1), (2, 2), (3, 1)], "dV,P", r"line 2: header 'dV,P' needs a volume"),
    ([(0, 0), (1, 1), ("x", 2), (3, 1)], "dV_mL,P_kPa", r"line 5: cannot read 'x'"),
])
def test_bad_path_files_give_one_line_errors_naming_file_and_line(tmp_path, rows, header,
                                                                    pattern):
    file = write(tmp_path, csv(rows, header))
    with pytest.raises(PVLawError, match=pattern) as info:
        load_path(file)
    assert str(file) in str(info.value) and "\n" not in str(info.value)


def test_duplicate_points_are_dropped_with_a_warning():
    from metacap_sim.errors import MetacapWarning

    with pytest.warns(MetacapWarning, match="duplicate"):
        path = FoldingPath([0, 1, 1, 2, 1.5, 3], [0, 1, 1, 2, 1.8, 3])
    assert path.dv.size == 5
