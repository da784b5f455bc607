"""Quasi-static snap: closed forms, limits, bookkeeping, convergence, published numbers."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from metacap_sim.errors import SceneError
from metacap_sim.physics.gas import IdealGas, RealGasIsotherm
from metacap_sim.laws.library import get_law
from metacap_sim.laws.pvlaw import PVLaw
from metacap_sim.levels.snap import BEYOND, NO_PEAK, TOO_SMALL, critical_volume, predict_snap

ML, P0 = 1e-6, 101300.0
A, B, C, SPAN = 3e4, 7.2e4, 4e4, 10 * ML


def cubic(s_max=1.6, n=80):
    dv = np.linspace(0.0, s_max * SPAN, n)
    s = dv / SPAN
    return PVLaw.from_arrays(dv, A * s - B * s**2 + C * s**3, name="cubic")


def test_landing_of_a_cubic_on_an_infinite_chamber_is_closed_form():
    """V0 -> oo: P_gas stays at the peak pressure, so P(x) - P_pk = C/S^3 (x - x_pk)^2 (x - x_t)
    and the sum of the roots gives x_t = (B/C) S - 2 x_pk; dE_air = P_pk (x_t - x_pk)."""
    law = cubic()
    x_pk = law.features().peaks[0].dv
    p_pk = float(law.pressure(x_pk))
    x_t = B / C * SPAN - 2 * x_pk
    v0 = 1e3  # m^3: the gas pressure changes by ~1e-8 relative during the snap
    res = predict_snap(law, v0, onset="peak", p0=P0)
    assert res.post_dv[0] == pytest.approx(x_t, rel=1e-6)
    assert res.de_air[0] == pytest.approx(p_pk * (x_t - x_pk), rel=1e-6)
    s_pk, s_t = x_pk / SPAN, x_t / SPAN
    energy = lambda s: SPAN * (A * s**2 / 2 - B * s**3 / 3 + C * s**4 / 4)  # noqa: E731
    assert res.de_cap[0] == pytest.approx(energy(s_pk) - energy(s_t), rel=1e-6)


def independent_landing(law, v0, x_on, p0=P0, n=1.0):
    """Landing by a dense scan and brentq, written separately from the library code."""
    p_s, v_s = p0 + law.pressure(x_on), v0 + x_on
    drive = lambda x: p_s * (v_s / (v0 + x)) ** n - p0 - law.pressure(x)  # noqa: E731
    xs = np.linspace(x_on, law.dv_max, 20001)[1:]
    d = drive(xs)
    pushed = d > 0
    k = next(i for i in range(1, xs.size) if pushed[i - 1] and not pushed[i])
    return brentq(drive, xs[k - 1], xs[k], xtol=1e-18), drive


@pytest.mark.parametrize("onset", ["peak", "stability"])
@pytest.mark.parametrize("n", [1.0, 1.4])
def test_energy_bookkeeping_matches_an_independent_quadrature(onset, n):
    """dE = dE_air + dE_cap = integral (P_gas - P) dV from onset to landing."""
    law = get_law("metacap_fig1")
    for v0 in (10 * ML, 90 * ML):
        res = predict_snap(law, v0, gas=IdealGas(n), onset=onset, p0=P0)
        x_t, drive = independent_landing(law, v0, res.onset_dv[0], n=n)
        assert res.post_dv[0] == pytest.approx(x_t, rel=1e-9)
        total = quad(drive, res.onset_dv[0], x_t, limit=500, epsabs=1e-13,
                     points=law.breaks[(law.breaks > res.onset_dv[0]) & (law.breaks < x_t)])[0]
        assert res.de_total[0] == pytest.approx(total, rel=1e-7)


def test_stability_onset_tends_to_the_peak_as_v0_grows():
    law = get_law("metacap_fig1")
    peak = law.features().peaks[0].dv
    v0 = np.geomspace(5, 1e5, 12) * ML
    gap = predict_snap(law, v0, onset="stability").onset_dv - peak
    assert np.all(gap > 0) and np.all(np.diff(gap) < 0)
    assert gap[-1] < 1e-3 * peak
    # the gap shrinks like 1/V0 (the gas stiffness (P0 + P)/V0 vanishes)
    slope = np.polyfit(np.log(v0[-5:]), np.log(gap[-5:]), 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.05)


def test_stability_onset_is_where_the_gas_content_peaks():
    law = get_law("metacap_fig1")
    v0 = 20 * ML
    res = predict_snap(law, v0)
    x = np.linspace(law.features().peaks[0].dv, 8 * ML, 200001)
    content = (P0 + law.pressure(x)) * (v0 + x)  # proportional to the gas mass
    assert res.onset_dv[0] == pytest.approx(x[np.argmax(content)], abs=2e-4 * ML)


def test_de_is_continuous_in_v0():
    """Halving the V0 step halves the largest step of dE: no jump anywhere in 5-200 mL."""
    law = get_law("metacap_fig1")
    steps = []
    for n in (1000, 2000, 4000):
        res = predict_snap(law, np.linspace(5, 200, n) * ML)
        assert res.snaps.all()
        steps.append(np.abs(np.diff(res.de_total)).max())
    ratios = np.array(steps[:-1]) / np.array(steps[1:])
    np.testing.assert_allclose(ratios, 2.0, rtol=0.05)


def test_table_refinement_converges():
    """Sampling a smooth analytic law more densely converges dE at the cubic spline's order."""
    def sample(n):
        dv = np.linspace(0, 20 * ML, n)
        s = dv / (5 * ML)
        p = 4e4 * s * np.exp(1 - s) - 2.2e4 * (1 - np.exp(-s)) ** 3 + 900 * s**3
        return PVLaw.from_arrays(dv, p)

    volumes = [90 * ML, 200 * ML]
    ref = predict_snap(sample(8001), volumes).de_total
    errors = [np.max(np.abs(predict_snap(sample(n), volumes).de_total - ref))
              for n in (41, 81, 161, 321)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.diff(errors) < 0)
    assert np.all(orders > 2.5)


def test_finite_chamber_landing_of_a_cubic_is_a_polynomial_root():
    """Isothermal, peak onset, V0 = 200 mL: the landing solves (P0 + P(x))(V0 + x) = C with C the
    gas content at the peak, a quartic in s = x/S for the cubic law; its roots come from
    numpy.roots, independently of the library's root finding."""
    law, v0 = cubic(), 200 * ML  # above the cubic's critical volume (~71 mL)
    x_pk = law.features().peaks[0].dv
    content = (P0 + law.pressure(x_pk)) * (v0 + x_pk)
    # (P0 + A s - B s^2 + C s^3)(V0 + S s) - content, highest power first
    quartic = np.polymul([C, -B, A, P0], [SPAN, v0])
    quartic[-1] -= content
    roots = np.sort(np.roots(quartic).real[np.abs(np.roots(quartic).imag) < 1e-9]) * SPAN
    beyond = roots[roots > x_pk * (1 + 1e-6)]
    # the landing is where the gas content crosses C upward: the second crossing beyond the peak
    rising = [x for x in beyond
              if (P0 + law.pressure(x * 1.0001)) * (v0 + x * 1.0001) > content]
    res = predict_snap(law, v0, onset="peak", p0=P0)
    assert res.post_dv[0] == pytest.approx(rising[0], rel=1e-10)
    p_s, v_s, v_t = P0 + law.pressure(x_pk), v0 + x_pk, v0 + rising[0]
    assert res.de_air[0] == pytest.approx(p_s * v_s * np.log(v_t / v_s) - P0 * (v_t - v_s),
                                          rel=1e-9)


def test_metacap_fig1_calibration_reproduces_the_published_energies():
    """metacap_fig1 is calibrated (data/pv_curves/make_curves.py) so that the paper's model
    (peak onset, isothermal, P0 = 101.3 kPa) returns Jin, Yang et al.'s four energies: this
    checks the shipped table and its interpolation, not the snap algorithm (the closed-form
    tests above do that)."""
    law = get_law("metacap_fig1")
    for p0 in (101300.0, 101325.0):
        res = predict_snap(law, [10 * ML, 90 * ML], onset="peak", p0=p0)
        np.testing.assert_allclose(res.de_air * 1e3, [97.6, 370.2], rtol=0.01)
        np.testing.assert_allclose(res.de_cap * 1e3, [19.3, -10.3], rtol=0.01)
        np.testing.assert_allclose(res.de_total * 1e3, [116.9, 359.9], rtol=0.01)


def test_reasons_when_nothing_snaps():
    thick = get_law("thick_cap")
    res = predict_snap(thick, 50 * ML)
    assert not res.snaps[0] and res.reason[0] == NO_PEAK
    # the cubic's descending branch is shallow, so small chambers stay stable
    gentle = cubic()
    crit = critical_volume(gentle)
    assert crit > 0
    below, above = predict_snap(gentle, [0.5 * crit, 2 * crit]).snaps
    assert not below and above
    assert predict_snap(gentle, 0.5 * crit).reason[0] == TOO_SMALL
    short = cubic(s_max=0.9)  # ends before the cap climbs back to the peak pressure
    res = predict_snap(short, 1.0, onset="peak")
    assert res.reason[0] == BEYOND


def test_critical_volume_is_the_onset_boundary():
    law = cubic()
    crit = critical_volume(law)
    eps = 1e-6
    assert not predict_snap(law, crit * (1 - eps)).snaps[0]
    assert predict_snap(law, crit * (1 + eps)).snaps[0]


def test_reverse_snap_returns_to_the_early_branch():
    law = get_law("valve_cap")
    feats = law.features()
    res = predict_snap(law, 100 * ML, direction="reverse")
    assert res.snaps[0]
    assert feats.peaks[0].dv < res.onset_dv[0] < feats.valleys[0].dv
    assert res.post_dv[0] < feats.peaks[0].dv
    # gas mass is conserved through the jump: (P0 + P)(V0 + dV) equal before and after
    m_before = (101325 + res.onset_p[0]) * (100 * ML + res.onset_dv[0])
    m_after = (101325 + res.post_p[0]) * (100 * ML + res.post_dv[0])
    assert m_after == pytest.approx(m_before, rel=1e-10)


def test_real_air_is_close_to_ideal_and_co2_less_so():
    law = get_law("metacap_fig1")
    ideal = predict_snap(law, [10 * ML, 90 * ML]).de_total
    air = predict_snap(law, [10 * ML, 90 * ML], gas=RealGasIsotherm("Air")).de_total
    co2 = predict_snap(law, [10 * ML, 90 * ML], gas=RealGasIsotherm("CarbonDioxide")).de_total
    np.testing.assert_allclose(air, ideal, rtol=2e-3)
    assert np.max(np.abs(co2 / ideal - 1)) > np.max(np.abs(air / ideal - 1))


def test_gas_work_closed_forms():
    for n in (1.0, 1.3, 1.4):
        gas = IdealGas(n)
        w = gas.expansion_work(2e5, 1e-4, 0.5e-4)
        ref = quad(lambda v: gas.pressure(2e5, 1e-4, v), 1e-4, 1.5e-4)[0]
        assert w == pytest.approx(ref, rel=1e-12)


def test_vectorised_sweep_equals_single_calls():
    law = get_law("metacap_fig1")
    v0 = np.geomspace(3, 300, 17) * ML
    many = predict_snap(law, v0)
    for i in (0, 8, 16):
        one = predict_snap(law, v0[i])
        assert one.post_dv[0] == pytest.approx(many.post_dv[i], rel=1e-12)


@pytest.mark.parametrize("kwargs, pattern", [
    ({"v0": 0.0}, "V0"), ({"v0": -1e-6}, "V0"), ({"v0": float("nan")}, "V0"),
    ({"v0": 1e-5, "onset": "early"}, "onset"), ({"v0": 1e-5, "p0": -1.0}, "P0"),
])
def test_bad_arguments(kwargs, pattern):
    with pytest.raises(SceneError, match=pattern):
        predict_snap(get_law("metacap_fig1"), **kwargs)


def test_bad_gas_models():
    from metacap_sim.physics.gas import make_gas

    with pytest.raises(SceneError, match="polytropic index n = 0.9: must be >= 1"):
        IdealGas(0.9)
    with pytest.raises(SceneError, match="unknown gas model 'vdw'"):
        make_gas("vdw")
    with pytest.raises(SceneError, match="fluid 'Unobtainium'"):
        RealGasIsotherm("Unobtainium")
    with pytest.raises(SceneError, match="fluid 'Water' is not a gas"):
        RealGasIsotherm("Water")  # liquid at 293 K


@pytest.mark.parametrize("name", ["metacap_fig1", "valve_cap", "swimmer_cap", "thin_cap"])
@pytest.mark.parametrize("onset, direction", [("stability", "forward"), ("peak", "forward"),
                                              ("stability", "reverse")])
def test_fast_path_agrees_with_the_grid_scan(name, onset, direction):
    """The monotone-piece algorithm used for single-peak laws against the general grid scan."""
    from metacap_sim.levels.snap import _branch_of, _snap_general

    law = get_law(name)
    v0 = np.geomspace(1, 2000, 600) * ML
    fast = predict_snap(law, v0, onset=onset, direction=direction)
    branch = _branch_of(law, IdealGas(), 101325.0, law.features())
    assert branch.simple
    _, post, reason = _snap_general(law, IdealGas(), 101325.0, v0, onset, direction, branch)
    np.testing.assert_array_equal(np.isfinite(fast.post_dv), np.isfinite(post))
    np.testing.assert_allclose(fast.post_dv, post, rtol=1e-9, equal_nan=True)
    assert list(fast.reason) == [None if np.isfinite(p) else r for p, r in zip(post, reason)]
