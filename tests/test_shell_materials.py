"""Tests of the Mooney-Rivlin and Gent materials of the cap shell model
(metacap_sim.laws.shell_geometry) and of every material's 3-D ``solid_energy``: derivatives against
finite differences, the neo-Hookean limits, closed forms in uniaxial and equibiaxial stress,
small-strain moduli, JAX tracing, cap paths, and the `metacap-sim cap --material` options."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from metacap_sim import MetacapError
from metacap_sim.laws.shell import (
    CapGeometry,
    CompressibleNeoHookean,
    Gent,
    MooneyRivlin,
    NeoHookean,
    solve_cap,
)

MATERIALS = [MooneyRivlin(1.0, 0.3), Gent(1.0, 10.0)]
STRETCH = st.floats(0.6, 1.8)  # Gent jm = 10 locks at I1 - 3 = 10, beyond this box


@pytest.mark.parametrize("material", MATERIALS, ids=["mooney-rivlin", "gent"])
@settings(max_examples=60, deadline=None)
@given(l1=STRETCH, l2=STRETCH)
def test_membrane_and_uniaxial_derivatives_match_finite_differences(material, l1, l2):
    # central differences of W alone (steps 1e-6 for the first, 1e-4 for the second
    # derivatives); measured worst relative errors over 2000 random points and the corners:
    # first derivatives 3e-10 (Mooney-Rivlin), 5e-10 (Gent); second 1.1e-7, 1.3e-6
    # (the truncation error of the step)
    def w(a, b):
        return material.membrane(np.array(a), np.array(b))[0]

    def wu(a):
        return material.uniaxial(np.array(a))[0]

    h1, h = 1e-6, 1e-4
    _, w1, w2, w11, w12, w22 = material.membrane(np.array(l1), np.array(l2))
    u, du, ddu = material.uniaxial(np.array(l1))
    first = ((w1, (w(l1 + h1, l2) - w(l1 - h1, l2)) / (2 * h1)),
             (w2, (w(l1, l2 + h1) - w(l1, l2 - h1)) / (2 * h1)),
             (du, (wu(l1 + h1) - wu(l1 - h1)) / (2 * h1)))
    second = ((w11, (w(l1 + h, l2) - 2 * w(l1, l2) + w(l1 - h, l2)) / h ** 2),
              (w12, (w(l1 + h, l2 + h) - w(l1 + h, l2 - h) - w(l1 - h, l2 + h)
                     + w(l1 - h, l2 - h)) / (4 * h * h)),
              (w22, (w(l1, l2 + h) - 2 * w(l1, l2) + w(l1, l2 - h)) / h ** 2),
              (ddu, (wu(l1 + h) - 2 * u + wu(l1 - h)) / h ** 2))
    for exact, approx in first:
        assert exact == pytest.approx(approx, rel=5e-9, abs=5e-9)
    for exact, approx in second:
        assert exact == pytest.approx(approx, rel=1e-5, abs=1e-5)


def stretch_grid():
    l1, l2 = np.meshgrid(np.linspace(0.5, 2.0, 31), np.linspace(0.5, 2.0, 29))
    return l1.ravel(), l2.ravel()


def test_mooney_rivlin_with_ratio_zero_is_neo_hookean_exactly():
    l1, l2 = stretch_grid()
    for mu in (1.0, 0.36e6):
        mr, nh = MooneyRivlin(mu, 0.0), NeoHookean(mu)
        for a, b in zip(mr.membrane(l1, l2), nh.membrane(l1, l2)):
            assert np.array_equal(a, b)  # bit for bit
        for a, b in zip(mr.uniaxial(l1), nh.uniaxial(l1)):
            assert np.array_equal(a, b)
    i1, j = 3.0 + l1, 0.7 + l2
    assert np.array_equal(MooneyRivlin(1.0, 0.0).solid_energy(i1, i1, j, bulk_ratio=50.0),
                          NeoHookean(1.0).solid_energy(i1, i1, j, bulk_ratio=50.0))


def test_gent_tends_to_neo_hookean_like_one_over_jm():
    # W_Gent - W_nH = (I1 - 3)^2/(4 Jm) + (I1 - 3)^3/(6 Jm^2) + ...: Jm x (difference) tends
    # to the first term (I1 - 3 <= 13.5 on stretches 0.5-2: within 9/Jm). Measured
    # max |W_G - W_nH| / max |W_nH| = 6.8e-3, 6.8e-4, 6.8e-5 at Jm = 1e3, 1e4, 1e5 (W1:
    # 1.4e-2, 1.4e-3, 1.4e-4; W11: 2.4e-2, 2.4e-3, 2.4e-4)
    l1, l2 = stretch_grid()
    nh = NeoHookean(1.0).membrane(l1, l2)
    i1 = l1 ** 2 + l2 ** 2 + 1 / (l1 * l2) ** 2
    errors = []
    for jm in (1e3, 1e4, 1e5):
        gent = Gent(1.0, jm).membrane(l1, l2)
        errors.append([np.max(np.abs(g - n)) / np.max(np.abs(n)) for g, n in zip(gent, nh)])
        assert jm * (gent[0] - nh[0]) == pytest.approx((i1 - 3) ** 2 / 4, rel=10 / jm)
    errors = np.array(errors)
    ratios = errors[:-1] / errors[1:]
    assert np.all((ratios > 9.5) & (ratios < 10.5))  # falls like 1/Jm


def test_uniaxial_nominal_stress_closed_forms():
    l = np.linspace(0.4, 3.0, 200)
    mu, r = 2.0, 0.35
    c10, c01 = (1 - r) * mu / 2, r * mu / 2
    _, s, _ = MooneyRivlin(1.0, r).uniaxial(l, mu=mu)
    assert np.allclose(s, 2 * (l - l ** -2) * (c10 + c01 / l), rtol=1e-13, atol=1e-13)
    jm = 8.0  # locks at l = 3.4 in uniaxial stress
    _, s, _ = Gent(1.0, jm).uniaxial(l, mu=mu)
    gent = mu * (l - l ** -2) / (1 - (l ** 2 + 2 / l - 3) / jm)
    assert np.allclose(s, gent, rtol=1e-13, atol=1e-13)
    # the lock: I1 - 3 = 8.9 >= jm at l = 3.5 (uniaxial) and 2.9 (equibiaxial membrane)
    with pytest.raises(FloatingPointError):
        Gent(1.0, jm).uniaxial(np.array([1.0, 3.5]))
    with pytest.raises(FloatingPointError):
        Gent(1.0, jm).membrane(np.array([2.9]), np.array([2.9]))


def test_equibiaxial_membrane_closed_forms():
    # l1 = l2 = l, l3 = l^-2: I1 = 2 l^2 + l^-4, I2 = 2 l^-2 + l^4; Cauchy stress l dW/dl1:
    # Mooney-Rivlin 2 (l^2 - l^-4)(C10 + l^2 C01); Gent mu (l^2 - l^-4)/(1 - (I1 - 3)/Jm)
    l = np.linspace(0.5, 2.2, 150)
    i1, i2 = 2 * l ** 2 + l ** -4, 2 * l ** -2 + l ** 4
    r = 0.25
    c10, c01 = (1 - r) / 2, r / 2
    w, w1, w2, *_ = MooneyRivlin(1.0, r).membrane(l, l)
    assert np.allclose(w, c10 * (i1 - 3) + c01 * (i2 - 3), rtol=1e-13, atol=1e-13)
    assert np.array_equal(w1, w2)
    assert np.allclose(l * w1, 2 * (l ** 2 - l ** -4) * (c10 + l ** 2 * c01), rtol=1e-13,
                       atol=1e-13)
    jm = 20.0
    w, w1, w2, *_ = Gent(1.0, jm).membrane(l, l)
    assert np.allclose(w, -jm / 2 * np.log(1 - (i1 - 3) / jm), rtol=1e-13, atol=1e-13)
    assert np.array_equal(w1, w2)
    assert np.allclose(l * w1, (l ** 2 - l ** -4) / (1 - (i1 - 3) / jm), rtol=1e-13,
                       atol=1e-13)


def invariants(F, xp=np):
    C = F.T @ F
    trc = xp.trace(C)
    return trc, 0.5 * (trc ** 2 - xp.trace(C @ C)), xp.linalg.det(F)


INCOMPRESSIBLE = [NeoHookean(), MooneyRivlin(0.36e6, 0.3), Gent(0.36e6, 5.0)]


@pytest.mark.parametrize("material", INCOMPRESSIBLE, ids=lambda m: m.name)
def test_solid_energy_at_unit_j_is_the_incompressible_energy(material):
    rng = np.random.default_rng(3)
    l1, l2 = rng.uniform(0.6, 1.6, 200), rng.uniform(0.6, 1.6, 200)
    l3 = 1 / (l1 * l2)
    i1 = l1 ** 2 + l2 ** 2 + l3 ** 2
    i2 = (l1 * l2) ** 2 + (l2 * l3) ** 2 + (l3 * l1) ** 2
    w = material.solid_energy(i1, i2, np.ones_like(i1), bulk_ratio=100.0)
    assert np.allclose(w, material.membrane(l1, l2)[0], rtol=1e-13, atol=1e-15)
    with pytest.raises(MetacapError, match="bulk_ratio"):
        material.solid_energy(i1, i2, np.ones_like(i1))


@pytest.mark.parametrize("material, lame", [
    (NeoHookean(), None), (MooneyRivlin(0.36e6, 0.3), None), (Gent(0.36e6, 5.0), None),
    (CompressibleNeoHookean(1e6, 0.3), 1.5), (CompressibleNeoHookean(1e6, -0.2), -2 / 7)],
    ids=["neo-hookean", "mooney-rivlin", "gent", "compressible nu=0.3", "compressible nu=-0.2"])
def test_solid_energy_small_strain_moduli(material, lame):
    # second differences of W(F) at F = I: simple shear F = I + g e1 e2 gives d2W/dg2 = mu = 1
    # (in units of scale); a dilatation F = J^(1/3) I gives d2W/dJ2 = K/mu = L/mu + 2/3 for
    # the compressible solid (L/mu = 2 nu/(1 - 2 nu)) and kappa/mu = bulk_ratio for the
    # incompressible ones (the isochoric part does not see it). Measured errors < 1e-7.
    bulk = 40.0

    def energy(F):
        return material.solid_energy(*invariants(F), bulk_ratio=bulk)

    h = 1e-4
    shear = np.zeros((3, 3))
    shear[0, 1] = 1.0

    def d2(F):
        return (F(h) - 2 * F(0.0) + F(-h)) / h ** 2

    assert d2(lambda g: energy(np.eye(3) + g * shear)) == pytest.approx(1.0, rel=1e-6)
    k = d2(lambda e: energy((1 + e) ** (1 / 3) * np.eye(3)))
    expected = bulk if lame is None else lame + 2 / 3
    assert k == pytest.approx(expected, rel=1e-6)
    assert abs(energy(np.eye(3))) < 1e-15  # stress- and energy-free reference


@pytest.mark.parametrize("material", INCOMPRESSIBLE + [CompressibleNeoHookean(1e6, 0.3)],
                         ids=lambda m: m.name)
def test_solid_energy_traces_and_differentiates_under_jax(material):
    from metacap_sim._jax import jax_module, jax_numpy

    jax, jnp = jax_module(), jax_numpy()  # float64 on

    def energy(F):
        return material.solid_energy(*invariants(F, jnp), bulk_ratio=40.0, xp=jnp)

    F = jnp.array([[1.2, 0.1, 0.0], [0.05, 0.9, 0.02], [0.0, -0.03, 1.05]])
    stress = jax.jit(jax.grad(energy))  # first Piola-Kirchhoff stress / mu
    tangent = jax.jit(jax.hessian(energy))(F)
    assert np.all(np.isfinite(np.asarray(stress(F)))) and np.all(np.isfinite(np.asarray(tangent)))
    assert np.max(np.abs(np.asarray(stress(jnp.eye(3))))) < 1e-12  # stress free at I
    t = np.asarray(tangent).reshape(9, 9)
    assert np.allclose(t, t.T, atol=1e-12)  # a second derivative: symmetric
    assert float(energy(F)) == pytest.approx(
        material.solid_energy(*invariants(np.asarray(F)), bulk_ratio=40.0), rel=1e-13)


def test_validation_is_one_line_naming_the_parameter():
    for make, words in ((lambda: MooneyRivlin(-1.0), "shear_modulus = -1 Pa: must be > 0"),
                        (lambda: MooneyRivlin(1.0, 1.0), "C01/(C10 + C01) = 1: must be in [0, 1)"),
                        (lambda: MooneyRivlin(1.0, -0.1), "must be in [0, 1)"),
                        (lambda: Gent(0.0), "shear_modulus = 0 Pa: must be > 0"),
                        (lambda: Gent(1.0, 0.0), "jm = 0: must be > 0"),
                        (lambda: Gent(1.0, float("inf")), "jm = inf: must be > 0 and finite")):
        with pytest.raises(MetacapError) as err:
            make()
        assert words in str(err.value) and "\n" not in str(err.value)


# ---------------------------------------------------------------- cap paths
@pytest.fixture(scope="module")
def thin_cap_paths():
    g = CapGeometry.plain(thickness=2.25e-3)
    return g, solve_cap(g, NeoHookean(0.36e6), elements=60)


def test_mooney_rivlin_cap_first_peak_is_near_the_neo_hookean_one(thin_cap_paths):
    # same initial shear modulus: the strains at the first peak are small, and the peak is
    # measured 0.90 % lower (12264.8 against 12376.2 Pa), at a 0.14 % smaller dV (3.8388
    # against 3.8441 mL); the path conserves energy (dU = P dV) to 4.7e-5 of its end value
    # (at its end, 2.4 cap volumes, the C01 term makes it 5.0 % stiffer)
    g, nh = thin_cap_paths
    path = solve_cap(g, MooneyRivlin(0.36e6, 0.2), elements=60)
    assert path.stop_reason == "dv_max"
    (v, p), (v_nh, p_nh) = path.peaks[0], nh.peaks[0]
    assert p == pytest.approx(p_nh, rel=0.03)
    assert v == pytest.approx(v_nh, rel=0.01)
    work, energy = path.energy_check()
    assert np.max(np.abs(work - energy)) < 1e-3 * energy[-1]
    assert path.metadata["material"] == "Mooney-Rivlin (incompressible)"


def test_gent_with_a_small_jm_stiffens_the_everted_cap(thin_cap_paths):
    # Jm = 3: the first peak is measured 2.0 % above the neo-Hookean one (12629.9 against
    # 12376.2 Pa) and at the end of the path (dV = 37.69 mL, 2.4 cap volumes, the everted cap
    # inflating) the pressure is 31 % higher (59.40 against 45.29 kPa at the same dV);
    # energy conserved to 4.9e-5
    g, nh = thin_cap_paths
    path = solve_cap(g, Gent(0.36e6, 3.0), elements=60)
    assert path.stop_reason == "dv_max"
    assert path.peaks[0][1] == pytest.approx(nh.peaks[0][1], rel=0.04)
    dv = min(path.dv[-1], nh.dv[-1])
    assert path.law().pressure(dv) > 1.2 * nh.law().pressure(dv)
    work, energy = path.energy_check()
    assert np.max(np.abs(work - energy)) < 1e-3 * energy[-1]


# ---------------------------------------------------------------- the command line
def test_cap_cli_mooney_rivlin_json(run_cli):
    code, out, err = run_cli("cap", "--plain", "--material", "mooney-rivlin", "--mooney-ratio",
                             "0.2", "--elements", "40", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["material"] == {"material": "Mooney-Rivlin (incompressible)",
                                "shear_modulus": "360000 Pa", "ratio": "0.2",
                                "c10": "144000 Pa", "c01": "36000 Pa"}
    assert data["model"]["material"] == data["material"]
    assert data["pressure_maxima"]


@pytest.mark.parametrize("argv, words", [
    (["--material", "gent", "--mooney-ratio", "0.3"], ["--mooney-ratio", "mooney-rivlin"]),
    (["--mooney-ratio", "0.3"], ["--mooney-ratio", "mooney-rivlin"]),
    (["--material", "mooney-rivlin", "--gent-jm", "5"], ["--gent-jm", "--material gent"]),
    (["--material", "gent", "--youngs-modulus", "1MPa", "--poisson", "0.3"],
     ["--youngs-modulus/--poisson", "--material gent"]),
    (["--material", "mooney-rivlin", "--poisson", "0.3"],
     ["--youngs-modulus/--poisson", "--material mooney-rivlin"]),
    (["--material", "mooney-rivlin", "--mooney-ratio", "1"], ["--mooney-ratio", "0<=x<1"]),
    (["--material", "gent", "--gent-jm", "0"], ["--gent-jm", "x>0"]),
    (["--material", "gent", "--gent-jm", "inf"], ["jm = inf", "finite"]),
    (["--material", "gent", "--shear-modulus", "-1"], ["shear_modulus = -1 Pa", "> 0"]),
    (["--material", "ogden"], ["--material"]),
])
def test_cap_cli_refuses_bad_material_options_in_one_line(run_cli, argv, words):
    code, out, err = run_cli("cap", "--plain", "--elements", "10", *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("metacap-sim: error:")
    assert "Traceback" not in err
    for word in words:
        assert word in err
