"""The tube law (flow.Tube): exact Poiseuille friction up to Re 2300, Blasius from 4000, the
isothermal Fanno balance with its acceleration term and choked limit, and Tube.validity.

References: the closed forms of the laminar branch, a direct scipy integration of the
momentum equation dp/dx = -(f G^2 R T / (2 D p)) / (1 - G^2 R T / p^2) along the tube (shot
to the exit pressure with brentq), and the isothermal Fanno choking relation
f L / D = (1 - M1^2)/M1^2 + ln M1^2."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from metacap_sim.errors import SceneError
from metacap_sim.physics.flow import (RE_LAMINAR, RE_TURBULENT, Tube, _log_friction,
                                      darcy_friction)
from metacap_sim.physics.species import GasProperties, mixture, pure

P0 = 101325.0
AIR, CO2 = pure("air"), pure("co2")


def rt(gas):
    return gas.gas_constant * gas.temperature


def poiseuille(tube, p1, p2, gas):
    """q = pi D^4 (p1^2 - p2^2) / (256 mu L R T) [kg/s]."""
    return (math.pi * tube.diameter**4 * (p1 - p2) * (p1 + p2)
            / (256 * gas.viscosity * tube.length * rt(gas)))


def laminar_fanno(tube, p1, p2, gas):
    """The root of G/k + G^2 ln(p1/p2) = (p1^2 - p2^2)/(2 R T), k = D^2/(32 mu L), as q,
    in exact rational arithmetic (the other root formula, (-1 + sqrt(1 + 4 k^2 s l))/(2 k l),
    with the square root refined by Newton steps on Fractions)."""
    from fractions import Fraction

    k = Fraction(tube.diameter**2) / (32 * Fraction(gas.viscosity) * Fraction(tube.length))
    s = (Fraction(p1)**2 - Fraction(p2)**2) / (2 * Fraction(gas.gas_constant)
                                               * Fraction(gas.temperature))
    lam = Fraction(math.log(p1 / p2))
    x = 4 * k * k * s * lam
    root = Fraction(math.sqrt(1 + float(x)))
    for _ in range(4):
        root = (root + (1 + x) / root) / 2
    g = (root - 1) / (2 * k * lam)
    return float(g) * math.pi * tube.diameter**2 / 4


def exit_pressure(tube, g, p1, gas):
    """p at x = L of the momentum equation at mass flux g from p1 (scipy, rtol 1e-12); None
    if the flow reaches the sound speed sqrt(R T) inside the tube."""
    f = float(darcy_friction(g * tube.diameter / gas.viscosity)[0])
    a2 = rt(gas)

    def rhs(x, y):
        return [-(f * g * g * a2 / (2 * tube.diameter * y[0])) / (1 - g * g * a2 / y[0]**2)]

    def sonic(x, y):
        return y[0] - (1 + 1e-7) * g * math.sqrt(a2)

    sonic.terminal = True
    sol = solve_ivp(rhs, (0.0, tube.length), [p1], method="DOP853", rtol=1e-12, atol=1e-9,
                    events=sonic)
    return float(sol.y[0, -1]) if sol.status == 0 else None


def shot_flux(tube, p1, p2, gas):
    """The mass flux that takes the gas from p1 to p2 along the tube (scipy reference)."""
    g_top = p2 / math.sqrt(rt(gas)) * (1 - 1e-9)  # exit at the sound speed at most

    def miss(g):
        p = exit_pressure(tube, g, p1, gas)
        return -p2 if p is None else p - p2

    return brentq(miss, 1e-6 * g_top, g_top, xtol=1e-13, rtol=1e-13)


def flux(tube, p1, p2, gas):
    return float(tube.mass_flux(p1, p2, rt(gas), gas.viscosity))


def at_reynolds(tube, re, p2, gas):
    """p1 at which the tube carries Re = ``re`` into p2 (bisection on the law itself)."""
    return brentq(lambda p1: flux(tube, p1, p2, gas) * tube.diameter / gas.viscosity - re,
                  p2 * (1 + 1e-12), 100 * p2, xtol=1e-12, rtol=1e-15)


TUBES = [Tube(0.5, 0.3e-3), Tube(0.04, 2e-3), Tube(0.06, 1.5e-3), Tube(1.0, 1e-3)]


@pytest.mark.parametrize("tube", TUBES)
@pytest.mark.parametrize("gas", [AIR, CO2, mixture([0.3, 0.7], 320.0)])
def test_laminar_branch_is_exact_poiseuille_up_to_the_transition(tube, gas):
    p2 = 0.7 * P0
    for re in (1e-3, 1.0, 100.0, 1100.0, 2000.0, 2299.0):
        friction = Tube(tube.length, tube.diameter, balance="friction")
        p1 = at_reynolds(friction, re, p2, gas)
        q = friction.edge_flow(p1, p2, gas, AIR)
        assert q == pytest.approx(poiseuille(tube, p1, p2, gas), rel=1e-12, abs=0)
        # with the acceleration term: Poiseuille friction plus G^2 ln(p1/p2), exactly
        p1 = at_reynolds(tube, re, p2, gas)
        q = tube.edge_flow(p1, p2, gas, AIR)
        assert q == pytest.approx(laminar_fanno(tube, p1, p2, gas), rel=1e-12, abs=0)
        # which leaves Poiseuille by the share of that term, Re D ln(p1/p2) / (32 L)
        share = re * tube.diameter * math.log(p1 / p2) / (32 * tube.length)
        assert 1 - q / poiseuille(tube, p1, p2, gas) == pytest.approx(share, rel=0.02 + share)


def test_a_long_laminar_tube_near_re_1100_is_poiseuille_within_half_a_percent():
    """The issue's target: the laminar branch is not bent by the transition (the old blend
    left Poiseuille by -7 % at Re 1,130). The 40 mm x 2 mm tube's acceleration term is
    0.08 % there; the friction-only law is exact."""
    tube = Tube(0.04, 2e-3)
    p1 = at_reynolds(tube, 1130.0, P0, AIR)
    assert abs(tube.edge_flow(p1, P0, AIR, AIR) / poiseuille(tube, p1, P0, AIR) - 1) < 1e-3


def test_friction_factor_is_continuous_and_its_laws_at_the_ends():
    re = np.geomspace(10.0, 1e5, 20001)
    f, sigma = darcy_friction(re)
    assert np.all(np.abs(np.diff(np.log(f))) < 2 * np.diff(np.log(re)))  # no jump
    lam, turb = re <= RE_LAMINAR, re >= RE_TURBULENT
    assert f[lam] == pytest.approx(64 / re[lam], rel=1e-15)
    assert f[turb] == pytest.approx(0.3164 * re[turb] ** -0.25, rel=1e-15)
    # the residual of the balance rises with ln G: 2 + sigma > 0 everywhere
    assert np.all(2 + sigma >= 1)


@settings(max_examples=30, deadline=None)
@given(length=st.floats(0.01, 2.0), diameter=st.floats(0.2e-3, 4e-3),
       p2=st.floats(3e4, 3e5), y=st.floats(0.0, 1.0), balance=st.sampled_from(["fanno",
                                                                               "friction"]))
def test_continuous_and_monotone_across_the_transition(length, diameter, p2, y, balance):
    tube = Tube(length, diameter, balance=balance)
    gas = mixture([y, 1 - y], 293.15)
    top = flux(tube, 100 * p2, p2, gas) * diameter / gas.viscosity
    assume(top > 2 * RE_TURBULENT)  # else the tube chokes before it turns turbulent
    lo, hi = (at_reynolds(tube, re, p2, gas) for re in (0.5 * RE_LAMINAR, 2 * RE_TURBULENT))
    p1 = np.linspace(lo, hi, 4001)
    q = tube.edge_flow(p1, p2, gas, AIR)
    assert np.all(np.diff(q) > 0)
    # continuous: neighbouring steps differ at most by the kinks of the friction's slope,
    # dq/dp changing by (2 + sigma_left)/(2 + sigma_right): 1/2.65 at Re 2300, 2.65/1.75
    # at Re 4000 (less where the acceleration term shares the balance)
    step = np.diff(q)
    assert 0.3 < np.min(step[1:] / step[:-1]) and np.max(step[1:] / step[:-1]) < 1.6
    # and at the two joins themselves, from either side
    for re in (RE_LAMINAR, RE_TURBULENT):
        pj = at_reynolds(tube, re, p2, gas)
        eps, h = 1e-9 * pj, 1e-5 * (pj - p2)
        below, above = (tube.edge_flow(pj + e, p2, gas, AIR) for e in (-eps, eps))
        slope = max(tube.edge_flow(pj + h, p2, gas, AIR) - tube.edge_flow(pj, p2, gas, AIR),
                    tube.edge_flow(pj, p2, gas, AIR) - tube.edge_flow(pj - h, p2, gas, AIR)) / h
        assert 0 < above - below < 1.01 * slope * 2 * eps  # no jump: the local slope only


@pytest.mark.parametrize("tube, p1, p2", [
    (Tube(0.06, 1.5e-3), P0 + 2e3, P0),   # Re ~ 4,600: Blasius, short tube
    (Tube(0.06, 1.5e-3), P0 + 4e4, P0),   # Re ~ 21,000: ln(p1/p2) ~ f L/(2D)
    (Tube(0.5, 0.3e-3), 2.5e5, 1.2e5),    # laminar, ln(p1/p2) = 0.73
    (Tube(0.3, 1e-3), 1.3e5, 1.2e5),      # transitional Re
    (Tube(1.0, 4e-3), 3e5, 2e5),          # Re ~ 1e5
])
def test_fanno_balance_against_a_direct_integration_along_the_tube(tube, p1, p2):
    g = flux(tube, p1, p2, AIR)
    assert g == pytest.approx(shot_flux(tube, p1, p2, AIR), rel=1e-6)
    assert g * math.sqrt(rt(AIR)) < p2  # these are subsonic at the exit


def test_choked_limit():
    """Below the exit pressure p2* = G sqrt(R T) the flow stays at its choked value; there
    the inlet Mach number solves f L / D = (1 - M1^2)/M1^2 + ln M1^2 and the integrated
    momentum equation reaches the sound speed exactly at the exit."""
    tube, p1 = Tube(0.06, 1.5e-3), 3e5
    p2s = np.linspace(0.2 * p1, 0.999 * p1, 4000)
    g = np.array([flux(tube, p1, p2, AIR) for p2 in p2s])
    a = math.sqrt(rt(AIR))
    choked = g * a >= p2s
    assert choked.any() and not choked.all()
    g_c = g[choked]
    assert np.ptp(g_c) < 1e-12 * g_c[0]  # one value: independent of p2
    assert np.all(np.diff(g) <= 1e-12 * g_c[0]) and np.all(g <= g_c[0] * (1 + 1e-12))
    m1 = g_c[0] * a / p1
    f = float(darcy_friction(g_c[0] * tube.diameter / AIR.viscosity)[0])
    assert f * tube.length / tube.diameter == pytest.approx((1 - m1**2) / m1**2
                                                            + math.log(m1**2), rel=1e-10)
    # the tube's own momentum equation at a hair below the choked flux ends at p = G a
    p_end = exit_pressure(tube, g_c[0] * (1 - 1e-9), p1, AIR)
    assert p_end == pytest.approx(g_c[0] * a, rel=1e-3)
    assert exit_pressure(tube, g_c[0] * (1 + 1e-6), p1, AIR) is None  # more cannot pass
    # the onset is smooth: the subsonic flux approaches the choked one with zero slope
    i = np.flatnonzero(choked)[-1] + 1
    assert (g[i + 1] - g[i]) / (p2s[i + 1] - p2s[i]) > -1e-3 * g_c[0] / p1 * 100


def test_newton_converges_over_a_wide_range_of_tubes_and_states():
    rng = np.random.default_rng(7)
    n = 2000
    for d, length in zip(10 ** rng.uniform(-4.3, -2, 12), 10 ** rng.uniform(-2.5, 0.5, 12)):
        p1 = 10 ** rng.uniform(4.5, 6.3, n)
        p2 = p1 * 10 ** rng.uniform(-2, -1e-9, n)
        for balance in ("fanno", "friction"):
            tube = Tube(length, d, balance=balance)
            g = tube.mass_flux(p1, p2, rt(AIR), AIR.viscosity)
            assert np.all(np.isfinite(g)) and np.all(g > 0)
            r, _ = tube._residual(np, np.log(g), p1, p2, rt(AIR), AIR.viscosity,
                                  balance == "fanno")
            assert np.max(np.abs(r)) < 1e-12


def balance_root(tube, p1, p2, gas_rt, mu):
    """The mass flux [kg/(m^2 s)] of the class docstring's balance by bisection on ln G
    (NumPy, vectorised, 90 halvings), an independent reference: the sign of
    G^2 (f L/(2D) + ln(p1/p_e)) - (p1^2 - p_e^2)/(2 R T), p_e = max(p2, G a) (``fanno``)
    or p2, with f from darcy_friction, on ln G in [ln(1e-12 p1/a), ln(p1/a)] (friction:
    no choked limit, up to ln(1e6 p1/a))."""
    a = np.sqrt(gas_rt)
    lo = np.log(1e-12 * p1 / a)
    hi = np.log((1.0 if tube.balance == "fanno" else 1e6) * p1 / a)
    for _ in range(90):
        x = 0.5 * (lo + hi)
        g = np.exp(x)
        cf = darcy_friction(g * tube.diameter / mu)[0] * tube.length / (2 * tube.diameter)
        if tube.balance == "fanno":
            p_e = np.maximum(p2, g * a)
            miss = g * g * (cf + np.log(p1 / p_e)) - (p1 - p_e) * (p1 + p_e) / (2 * gas_rt)
        else:
            miss = g * g * cf - (p1 - p2) * (p1 + p2) / (2 * gas_rt)
        lo, hi = np.where(miss > 0, lo, x), np.where(miss > 0, x, hi)
    return np.exp(0.5 * (lo + hi))


@pytest.mark.parametrize("balance", ["fanno", "friction"])
def test_newton_steps_reach_the_root_to_round_off_against_bisection(balance):
    """The Newton steps from the start of Tube._start (the friction balance's exact root on
    its piece, the acceleration term and the choked root by closed-form estimates) land on
    the balance's root to 1e-12 over tubes of 0.2-8 mm and 5 mm-3 m, inlets of 0.3-20 bar,
    pressure ratios down to 1e-2, air, CO2 and a mixture at 250-400 K: the scenes' channels
    (1-4 mm, 40-500 mm, up to a few bar) and far beyond, choked flows, the transition and
    Re up to 1e7 included."""
    rng = np.random.default_rng(19)
    n = 4000
    for _ in range(16):
        d, length = 10 ** rng.uniform(np.log10(0.2e-3), np.log10(8e-3)), 10 ** rng.uniform(
            np.log10(5e-3), np.log10(3.0))
        gas = mixture([rng.uniform(), 0.0], rng.uniform(250.0, 400.0))
        gas = (AIR, CO2, gas)[rng.integers(3)]
        p1 = 10 ** rng.uniform(np.log10(3e4), np.log10(2e6), n)
        p2 = p1 * 10 ** rng.uniform(-2, -1e-9, n)
        tube = Tube(length, d, balance=balance)
        g = tube.mass_flux(p1, p2, rt(gas), gas.viscosity)
        ref = balance_root(tube, p1, p2, rt(gas), gas.viscosity)
        assert np.max(np.abs(g / ref - 1)) < 1e-12


def test_log_friction_is_the_darcy_friction():
    re = np.geomspace(1e-3, 1e8, 20001)
    ln_f, sigma = _log_friction(np.log(re), np)
    f, sigma_ref = darcy_friction(re)
    assert np.max(np.abs(np.exp(ln_f) / f - 1)) < 1e-13
    assert np.array_equal(sigma, sigma_ref)


def test_jax_flux_equals_numpy_over_a_grid():
    """The jitted, vmapped law (every state runs the fixed Newton steps, the laminar ones on
    their stand-in) gives NumPy's mass flux to 1e-13, choked and laminar states included."""
    from metacap_sim._jax import jax_module

    jax = jax_module()
    rng = np.random.default_rng(5)
    p1 = 10 ** rng.uniform(4.6, 6.3, 3000)
    p2 = p1 * 10 ** rng.uniform(-2, -1e-9, 3000)
    for tube in (Tube(0.06, 1.5e-3), Tube(0.5, 1e-3), Tube(0.01, 4e-3, balance="friction")):
        got = jax.jit(jax.vmap(lambda a, b: tube.mass_flux(a, b, rt(AIR), AIR.viscosity)))(
            p1, p2)
        want = tube.mass_flux(p1, p2, rt(AIR), AIR.viscosity)
        assert np.max(np.abs(np.asarray(got) / want - 1)) < 1e-13


def test_jax_values_and_derivatives_match_numpy():
    from metacap_sim._jax import jax_module, jax_numpy

    jax, jnp = jax_module(), jax_numpy()
    tube = Tube(0.06, 1.5e-3)
    gas = GasProperties(*(jnp.asarray(v) for v in AIR))

    def q(p1, p2, diameter):
        return Tube(0.06, diameter).edge_flow(p1, p2, gas, gas)

    grad = jax.jit(jax.grad(q, argnums=(0, 1, 2)))
    for p1, p2 in ((P0 + 1.0, P0), (P0 + 2e3, P0), (P0 + 4e4, P0), (4e5, P0)):
        value = float(jax.jit(q)(p1, p2, 1.5e-3))
        assert value == pytest.approx(float(tube.edge_flow(p1, p2, AIR, AIR)), rel=1e-12)
        got = [float(v) for v in grad(p1, p2, 1.5e-3)]
        for k, (x, h) in enumerate(((p1, 1e-6 * p1), (p2, 1e-6 * p2), (1.5e-3, 1e-9))):
            args = [p1, p2, 1.5e-3]
            args[k] = x + h
            up = float(Tube(0.06, args[2]).edge_flow(args[0], args[1], AIR, AIR))
            args[k] = x - h
            down = float(Tube(0.06, args[2]).edge_flow(args[0], args[1], AIR, AIR))
            assert got[k] == pytest.approx((up - down) / (2 * h), rel=1e-5, abs=1e-14)
    # at equal pressures: zero flow, the laminar slope pi D^4 2 p / (256 mu L R T)
    slope = float(grad(P0, P0, 1.5e-3)[0])
    assert slope == pytest.approx(math.pi * 1.5e-3**4 * 2 * P0
                                  / (256 * AIR.viscosity * 0.06 * rt(AIR)), rel=1e-12)


def test_validity_names_the_tube_the_time_and_the_condition():
    tube = Tube(0.06, 1.5e-3)
    t = np.linspace(0.0, 1.0, 11)
    p1 = P0 + np.linspace(0.0, 3e5, 11)
    q = np.array([tube.edge_flow(p, P0, AIR, AIR) for p in p1])
    first = tube.validity(t, p1, np.full_like(t, P0), q, AIR, AIR, name="channel")
    g = q / (math.pi * tube.diameter**2 / 4)
    sonic = g * math.sqrt(rt(AIR)) >= P0
    assert first[0] == t[np.flatnonzero(sonic)[0]]
    assert "tube 'channel'" in first[1] and "choked" in first[1] and f"{first[0]:.6g} s" in \
        first[1]
    # reversed flow: the same, from b to a
    again = tube.validity(t, np.full_like(t, P0), p1, -q, AIR, AIR, name="channel")
    assert again == first
    # a gentle state is inside: none
    assert tube.validity(t[:2], p1[:2], np.full(2, P0), q[:2], AIR, AIR) is None
    # Re beyond Blasius' range, before the exit chokes (a wide tube at high pressure)
    wide = Tube(1.0, 8e-3)
    q = wide.edge_flow(6e5, 5.6e5, AIR, AIR)
    hit = wide.validity([0.5], [6e5], [5.6e5], [q], AIR, AIR, name="pipe")
    assert hit[0] == 0.5 and "Re = " in hit[1] and "Blasius" in hit[1]
    # the friction-only law where ln(p1/p2) is not small against f L / (2 D)
    short = Tube(0.06, 1.5e-3, balance="friction")
    q = short.edge_flow(P0 + 1e4, P0, AIR, AIR)
    hit = short.validity([0.2], [P0 + 1e4], [P0], [q], AIR, AIR, name="channel")
    assert hit[0] == 0.2 and "f L/(2D)" in hit[1] and "'fanno'" in hit[1]
    assert hit[1].count("\n") == 0


def test_bad_balance_is_one_line():
    with pytest.raises(SceneError, match="tube balance = 'euler': choose 'fanno'"):
        Tube(0.06, 1.5e-3, balance="euler")
