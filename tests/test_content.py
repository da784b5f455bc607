"""The gas content law (metacap_sim.physics.content): closed forms, the snap's landing, NumPy = JAX."""

import numpy as np
import pytest

from metacap_sim import predict_snap
from metacap_sim.physics.content import (ActuatorTable, actuator_volume, content_slope,
                                         fixed_content_pressure, gas_content, landing,
                                         limit_volume, stability, unstable_interval)
from metacap_sim.laws.library import get_law
from metacap_sim.units import P_ATM

A, B, END = 2.0, 5.0, 10.0  # C(x) = x^3/3 - (A + B) x^2/2 + A B x: C' = (x - A)(x - B)


def cubic(x):
    return x**3 / 3 - (A + B) * x**2 / 2 + A * B * x


def cubic_slope(x):
    return (x - A) * (x - B)


def test_unstable_interval_and_landing_of_a_cubic_content():
    """C falls exactly on (A, B); C(x) = C(A) again at x = (3B - A)/2 beyond B (C - C(A) =
    (x - A)^2 (x - (3B - A)/2)/3), the landing; the reverse one at C(x) = C(B) below A."""
    grid = np.linspace(0.0, END, 37)
    x_a, x_b, has_fold, lands = unstable_interval(cubic_slope, grid, END)
    assert has_fold and lands
    assert (x_a, x_b) == (pytest.approx(A, rel=1e-13), pytest.approx(B, rel=1e-13))
    assert landing(cubic, cubic(A), x_b, END) == pytest.approx((3 * B - A) / 2, rel=1e-13)
    back = landing(cubic, cubic(B), 0.0, x_a)  # C - C(B) = (x - B)^2 (x - (3A - B)/2)/3
    assert back == pytest.approx((3 * A - B) / 2, rel=1e-13)
    assert unstable_interval(lambda x: 1.0 + x * x, grid, END) == (END, END, False, False)
    x_a, x_b, has_fold, lands = unstable_interval(lambda x: A - x, grid, END)
    assert (x_a, x_b, has_fold, lands) == (pytest.approx(A), END, True, False)


def test_unstable_interval_of_many_designs_at_once():
    """Rows of designs: C' = (x - a_i)(x - B) falls on (a_i, B); a design whose content
    only rises has x_a = x_b = end."""
    a = np.array([[1.0], [2.0], [3.5], [np.nan]])

    def slope(x):
        return np.where(np.isnan(a), 1.0 + x * x, (x - a) * (x - B))

    x_a, x_b, has_fold, lands = unstable_interval(slope, np.linspace(0.0, END, 37), END)
    assert has_fold.tolist() == lands.tolist() == [True, True, True, False]
    assert x_a[:3, 0] == pytest.approx(a[:3, 0], rel=1e-13)
    assert x_b[:3, 0] == pytest.approx([B] * 3, rel=1e-13)
    assert x_a[3, 0] == x_b[3, 0] == END


def test_slope_is_the_derivative_of_the_content():
    """dC/dx of C = p V^n along a path with p(x), V(x) of any shape (central differences)."""
    def path(x):
        return 1e5 + 3e9 * x - 2e14 * x**2, 2e-5 + 1.3 * x + 4e3 * x**2  # p [Pa], V [m^3]

    x, h = np.linspace(1e-6, 8e-6, 7), 1e-10
    for n in (1.0, 1.4):
        (p, v), (p_hi, v_hi), (p_lo, v_lo) = path(x), path(x + h), path(x - h)
        numeric = (gas_content(p_hi, v_hi, n) - gas_content(p_lo, v_lo, n)) / (2 * h)
        exact = content_slope(p, v, 3e9 - 4e14 * x, 1.3 + 8e3 * x, n)
        assert exact == pytest.approx(numeric, rel=1e-7)


def test_limit_volume_is_where_the_stability_law_vanishes():
    """On a falling straight law P = P1 - k x, h = -x + K/k: g(V0 = h) = -k (h + x) + K = 0,
    g < 0 for a larger V0; h = +inf where the law rises."""
    p1, k, n = 30e3, 2e9, 1.4
    x = np.linspace(0.0, 5e-6, 6)
    bulk = n * (P_ATM + p1 - k * x)
    h = limit_volume(x, -k * np.ones_like(x), bulk)
    assert h == pytest.approx(-x + bulk / k, rel=1e-14)
    assert np.all(np.abs(stability(-k, h + x, bulk)) <= 1e-9 * bulk)
    assert np.all(stability(-k, 1.01 * h + x, bulk) < 0)
    assert np.all(np.isinf(limit_volume(x, k * np.ones_like(x), bulk)))


@pytest.mark.parametrize("n", [1.0, 1.4])
def test_the_algebraic_snap_lands_where_the_content_returns(n):
    """predict_snap's onset (stability) and landing (first + to - change of P_gas - P) are the
    unstable interval's x_a and the return of the content C(x_a) beyond x_b; its critical V0
    the minimum of h."""
    from metacap_sim.physics.gas import IdealGas
    from metacap_sim.numerics import law_grid

    law, v0 = get_law("swimmer_cap"), 90e-6  # V0* = 8.3 mL (n = 1), 15.4 mL (n = 1.4)
    snap = predict_snap(law, v0, gas=IdealGas(n))

    def content(x):
        return gas_content(P_ATM + law.pressure(x), v0 + x, n)

    def slope(x):
        return content_slope(P_ATM + law.pressure(x), v0 + x, law.stiffness(x), 1.0, n)

    x_a, x_b, _, _ = unstable_interval(slope, law_grid(law, 0.0, law.dv_max), law.dv_max)
    assert x_a == pytest.approx(snap.onset_dv[0], rel=1e-10)
    assert landing(content, content(x_a), x_b, law.dv_max) == pytest.approx(snap.post_dv[0],
                                                                           rel=1e-10)
    x = snap.post_dv[0]  # there the expanded gas holds the law's pressure
    p_gas = fixed_content_pressure(P_ATM + law.pressure(x_a), v0 + x_a, v0 + x, n)
    assert p_gas == pytest.approx(P_ATM + law.pressure(x), rel=1e-12)
    grid = np.linspace(law.features().peaks[0].dv, law.features().valleys[0].dv, 4001)
    p, k = law.pressure_and_stiffness(grid)
    h = limit_volume(grid, k, n * (P_ATM + p))
    assert np.min(h) == pytest.approx(snap.critical_v0, rel=1e-6)


def test_actuator_inverse_numpy_table_and_jax():
    """y(P_a(y)) = y on the table by the root (NumPy, NaN outside), the table of the
    quadrature and the JAX root; the JAX unstable interval and landing equal NumPy's."""
    from metacap_sim._jax import jax_module

    jax = jax_module()  # 64-bit floats, as the package configures them
    jnp = jax.numpy
    law = get_law("bending_actuator")
    y = np.linspace(0.05, 0.95, 7) * law.dv_max
    p = law.pressure(y)
    assert actuator_volume(law, p) == pytest.approx(y, rel=1e-10)
    assert np.isnan(actuator_volume(law, np.array([-1.0, law.pressure(law.dv_max) + 1e3]))).all()
    table_y, table_dy = ActuatorTable(law)(p)
    assert table_y == pytest.approx(y, rel=1e-7)  # Hermite table and one Newton step
    assert table_dy == pytest.approx(1.0 / law.stiffness(y), rel=1e-6)
    assert ActuatorTable(law)(np.array([-5.0]))[0][0] == 0.0

    @jax.jit
    def jax_side(p_gauge):
        grid = jnp.linspace(0.0, END, 37)
        x_a, x_b, _, _ = unstable_interval(cubic_slope, grid, END, xp=jnp)
        land = landing(cubic, cubic(x_a), x_b, END, xp=jnp)
        return jax.vmap(lambda q: actuator_volume(law, q, xp=jnp))(p_gauge), x_a, x_b, land

    ys, x_a, x_b, land = jax_side(jnp.asarray(p))
    assert np.asarray(ys) == pytest.approx(y, rel=1e-9)
    assert (float(x_a), float(x_b)) == (pytest.approx(A, rel=1e-12), pytest.approx(B, rel=1e-12))
    assert float(land) == pytest.approx((3 * B - A) / 2, rel=1e-12)
