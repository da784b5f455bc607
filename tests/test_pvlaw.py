"""P-V law objects: interpolation, exact energy, derivatives, range policy, features."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from metacap_sim.errors import MetacapWarning, PVLawError
from metacap_sim.laws.pvlaw import PVLaw

ML = 1e-6


def cubic_law(n=60, interpolation="cubic", a=3e4, b=7.2e4, c=4e4, span=10 * ML, s_max=1.0):
    """P(s) = a s - b s^2 + c s^3, s = dV/span: a cubic the C2 spline reproduces exactly."""
    dv = np.linspace(0.0, s_max * span, n)
    s = dv / span
    return PVLaw.from_arrays(dv, a * s - b * s**2 + c * s**3, name="cubic",
                             interpolation=interpolation)


@pytest.mark.parametrize("interpolation", ["cubic", "pchip"])
def test_nodes_are_reproduced_exactly(interpolation):
    law = cubic_law(interpolation=interpolation)
    np.testing.assert_allclose(law.pressure(law.dv), law.p, rtol=0, atol=1e-9)


@pytest.mark.parametrize("interpolation", ["cubic", "pchip", "smoothing"])
def test_energy_is_the_integral_of_pressure(interpolation):
    rng = np.random.default_rng(1)
    dv = np.sort(np.concatenate(([0.0], rng.uniform(0, 8 * ML, 80))))  # enough rows to smooth
    p = 5e4 * np.sin(dv / (3 * ML)) * np.exp(-dv / (5 * ML))
    law = PVLaw.from_arrays(dv, p, interpolation=interpolation)
    for x in np.linspace(0, law.dv_max, 7):
        reference, _ = quad(law.pressure, 0.0, x, epsabs=1e-14, limit=400,
                            points=law.breaks[law.breaks < x])
        assert law.energy(x) == pytest.approx(reference, rel=1e-10, abs=1e-12)


def test_stiffness_matches_finite_difference():
    law = cubic_law()
    x = np.linspace(0.3, 9.7, 25) * ML
    h = 1e-6 * ML
    fd = (law.pressure(x + h) - law.pressure(x - h)) / (2 * h)
    np.testing.assert_allclose(law.stiffness(x), fd, rtol=1e-6)


def test_cubic_features_are_exact():
    """dP/ds = 3c s^2 - 2b s + a = 0 gives the peak and the valley in closed form."""
    a, b, c, span = 3e4, 7.2e4, 4e4, 10 * ML
    law = cubic_law()
    roots = np.sort(np.roots([3 * c, -2 * b, a]).real) * span
    feats = law.features()
    assert [pt.dv for pt in feats.peaks] == pytest.approx([roots[0]], rel=1e-9)
    assert [pt.dv for pt in feats.valleys] == pytest.approx([roots[1]], rel=1e-9)
    # P(s) = s (c s^2 - b s + a): zeros at the roots of the quadratic
    zeros = np.sort(np.roots([c, -b, a]).real) * span
    inside = zeros[zeros < span]
    assert list(feats.zeros) == pytest.approx(list(inside), rel=1e-9)
    assert feats.law_class == "bistable"


def test_mooney_rivlin_balloon_peak_at_known_stretch():
    """P = 4 t0/r0 (1/l - 1/l^7)(C1 + l^2 C2), V = 4/3 pi r0^3 l^3: the pressure maximum."""
    t0, r0, c1, c2 = 1e-3, 10e-3, 0.2e6, 0.02e6

    def pressure(lam):
        return 4 * t0 / r0 * (1 / lam - lam**-7) * (c1 + lam**2 * c2)

    def dpressure(lam, h=1e-7):
        return (pressure(lam + h) - pressure(lam - h)) / (2 * h)

    lam_peak = brentq(dpressure, 1.05, 1.8)
    lam = np.linspace(1.0, 2.5, 400)
    dv = 4 / 3 * np.pi * r0**3 * (lam**3 - 1)
    law = PVLaw.from_arrays(dv, pressure(lam), name="balloon")
    peak = law.features().peaks[0]
    assert (1 + peak.dv / (4 / 3 * np.pi * r0**3)) ** (1 / 3) == pytest.approx(lam_peak, rel=1e-5)
    assert peak.p == pytest.approx(pressure(lam_peak), rel=1e-8)
    neo = PVLaw.from_arrays(dv, 4 * t0 / r0 * (1 / lam - lam**-7) * c1)
    lam_neo = (1 + neo.features().peaks[0].dv / (4 / 3 * np.pi * r0**3)) ** (1 / 3)
    assert lam_neo == pytest.approx(7 ** (1 / 6), rel=1e-5)  # neo-Hookean: l = 7^(1/6)


def test_range_policy_is_never_silent():
    law = cubic_law()
    with pytest.raises(PVLawError, match="outside its table"):
        law.pressure(11 * ML)
    with pytest.raises(PVLawError, match="outside its table"):
        law.energy(-1 * ML)
    end, slope = law.pressure(law.dv_max), law.stiffness(law.dv_max)
    linear = law.with_options(extrapolate="linear")
    assert linear.pressure(11 * ML) == pytest.approx(end + slope * ML, rel=1e-12)
    clip = law.with_options(extrapolate="clip")
    assert clip.pressure(11 * ML) == pytest.approx(end, rel=1e-12)
    assert clip.energy(11 * ML) == pytest.approx(law.energy(law.dv_max) + end * ML, rel=1e-12)


def test_pchip_invents_no_extrema_on_monotone_data():
    dv = np.array([0, 1, 2, 2.2, 6, 6.1, 9]) * ML
    p = np.array([0, 10, 11, 11.01, 30, 30.5, 31]) * 1e3
    feats = PVLaw.from_arrays(dv, p, interpolation="pchip").features()
    assert feats.law_class == "monotone" and not feats.peaks and not feats.valleys


def test_smoothing_spline_keeps_the_extrema_of_noisy_data():
    rng = np.random.default_rng(7)
    clean = cubic_law(n=200)
    noisy = clean.p + rng.normal(0.0, 150.0, clean.p.size)
    noisy[0] = 0.0
    with pytest.warns(MetacapWarning, match="extrema smaller than the table's noise"):
        raw = PVLaw.from_arrays(clean.dv, noisy, p0_tol=1e3, interpolation="cubic")
    assert len(raw.features().peaks) > 1  # the plain spline follows the noise
    assert raw.noise == pytest.approx(150.0, rel=0.3)  # estimated from the table alone
    smooth = PVLaw.from_arrays(clean.dv, noisy, interpolation="smoothing", p0_tol=1e3)
    feats, truth = smooth.features(), clean.features()
    assert len(feats.peaks) == 1 and len(feats.valleys) == 1
    assert feats.peaks[0].dv == pytest.approx(truth.peaks[0].dv, rel=0.05)
    assert feats.peaks[0].p == pytest.approx(truth.peaks[0].p, abs=150.0)  # one noise sigma


def test_bistable_energy_barrier_and_stored_energy():
    law = cubic_law(c=5e4, b=7.8e4, a=3e4)  # valley below zero and an everted zero
    feats = law.features()
    assert feats.law_class == "bistable"
    down, up = feats.zeros[0], feats.zeros[1]
    assert feats.everted_dv == pytest.approx(up)
    assert feats.stored_energy == pytest.approx(law.energy(up))
    assert feats.energy_barrier == pytest.approx(law.energy(down) - law.energy(up))
    assert feats.energy_barrier > 0


def test_monostable_loop_energy_is_the_enclosed_area():
    law = cubic_law(b=6.9e4, s_max=1.5)  # valley above zero: monostable
    feats = law.features()
    assert feats.law_class == "monostable"
    pk, va = feats.peaks[0], feats.valleys[0]
    # independent: the jump targets by root finding, the area by quadrature
    dv_j = brentq(lambda x: law.pressure(x) - pk.p, va.dv, law.dv_max)
    dv_b = brentq(lambda x: law.pressure(x) - va.p, 0.0, pk.dv)
    up = quad(law.pressure, dv_b, pk.dv)[0] + pk.p * (dv_j - pk.dv)
    down = quad(law.pressure, va.dv, dv_j)[0] + va.p * (va.dv - dv_b)
    assert feats.loop_energy == pytest.approx(up - down, rel=1e-8)
    assert feats.loop_energy > 0


def test_jax_evaluation_matches_numpy_inside_jit():
    from metacap_sim._jax import jax_module, jax_numpy

    jax, jnp = jax_module(), jax_numpy()
    law = cubic_law()
    x = np.linspace(0, law.dv_max, 33)
    for method in (law.pressure, law.stiffness, law.energy):
        np.testing.assert_allclose(np.asarray(jax.jit(method)(jnp.asarray(x))), method(x),
                                   rtol=1e-12, atol=1e-12)
    grad = jax.grad(law.energy)(jnp.asarray(4 * ML))
    assert float(grad) == pytest.approx(law.pressure(4 * ML), rel=1e-12)
    assert jnp.asarray(x).dtype == jnp.float64
