"""The zero-flow singularity of ISO 6358 orifices and check valves (flow.iso6358_mass_flow).

For m < 1 the standard law's slope is infinite at zero pressure drop. With the default
laminar blend (laminar_ratio = 0.999) the pressures of two volumes meet exponentially; the
pure law (laminar_ratio = None) keeps the standard values for 1 - r >= 2 eps and lands at zero
flow at 1 - r = eps = 5e-7, so the pressures meet in finite time and stay within 2 eps p.
Both are checked in one network of independent pairs of chambers (one compile), run far past
equalisation: success, equal pressures, each pair's gas mass conserved."""

import math

import numpy as np
import pytest

from metacap_sim.physics.flow import ZERO_FLOW_BAND, CheckValve, Orifice, iso6358_mass_flow
from metacap_sim.network.description import Edge, Network, Node
from metacap_sim.solve.run import simulate_network
from metacap_sim.physics.species import air
from metacap_sim.units import P_ATM, RHO_ISO8778

ML = 1e-6
C = 1e-9  # m^3/(s Pa): 0.1 dm^3/(s bar)
V, P_START = 10 * ML, 50e3
CRACK = 2e3
T1 = 3.0  # the pairs meet within 0.05 s (2 R T q / V ~ 2.8 MPa/s at the start)
TIMES = np.r_[np.linspace(0.0, 0.06, 13), np.linspace(0.1, T1, 30)]

DEVICES = {  # one pair of 10 mL chambers (50 kPa and 0 gauge) per law choice
    "blend": Orifice(C),
    "blend_m065": Orifice(C, m=0.65),
    "pure": Orifice(C, laminar_ratio=None),
    "pure_m065": Orifice(C, m=0.65, laminar_ratio=None),
    "pure_b03": Orifice(C, b=0.3, laminar_ratio=None),
    "valve_blend": CheckValve(cracking_pressure=0.0, conductance=C),
    "valve_pure": CheckValve(cracking_pressure=0.0, conductance=C, laminar_ratio=None),
    "valve_pure_cracking": CheckValve(cracking_pressure=CRACK, conductance=C,
                                      laminar_ratio=None),
}


def closed_form(p1, p2, b=0.5, m=0.5):
    """ISO 6358 (DESIGN.md section 1) for p1 >= p2, T1 = 293.15 K."""
    r = p2 / p1
    phi = 1.0 if r <= b else (1 - ((r - b) / (1 - b)) ** 2) ** m
    return C * p1 * RHO_ISO8778 * phi


@pytest.mark.parametrize("b, m", [(0.5, 0.5), (0.3, 0.65), (0.528, 1.0)])
def test_pure_law_is_the_standard_away_from_zero_drop(b, m):
    p1 = 2.5e5
    for u in (0.9, 0.5, 0.1, 1e-2, 1e-3, 1e-4, 1e-5, 2.0000001 * ZERO_FLOW_BAND):
        q = iso6358_mass_flow(p1, (1 - u) * p1, C, b=b, m=m, laminar_ratio=None)
        assert q == pytest.approx(closed_form(p1, (1 - u) * p1, b, m), rel=1e-12)
        assert -q == iso6358_mass_flow((1 - u) * p1, p1, C, b=b, m=m, laminar_ratio=None)
    # the landing: continuous and rising from zero at 1 - r = eps to the law at 2 eps
    u = np.linspace(0.0, 3 * ZERO_FLOW_BAND, 3001)
    q = iso6358_mass_flow(p1, (1 - u) * p1, C, b=b, m=m, laminar_ratio=None)
    assert np.all(q[u < 0.999 * ZERO_FLOW_BAND] == 0.0)
    assert np.all(np.diff(q) >= 0)
    # continuous: the largest step falls with the spacing (as its square root, at the edge)
    finer = iso6358_mass_flow(p1, (1 - u[:301] / 10) * p1, C, b=b, m=m, laminar_ratio=None)
    assert np.max(np.diff(finer)) < 0.5 * np.max(np.diff(q))
    top = iso6358_mass_flow(p1, (1 - 2 * ZERO_FLOW_BAND) * p1, C, b=b, m=m,
                            laminar_ratio=None)
    assert top == pytest.approx(closed_form(p1, (1 - 2 * ZERO_FLOW_BAND) * p1, b, m),
                                rel=1e-6)


def test_pure_law_gradient_is_finite_everywhere():
    from metacap_sim._jax import jax_module, jax_numpy

    jax, jnp = jax_module(), jax_numpy()
    grad = jax.jit(jax.grad(lambda p2: iso6358_mass_flow(jnp.asarray(2e5), p2, C,
                                                         laminar_ratio=None)))
    for u in (0.0, 0.5e-6, 1.5e-6, 1e-3, 0.2, 0.8):
        assert math.isfinite(float(grad(jnp.asarray((1 - u) * 2e5))))
    assert float(grad(jnp.asarray(2e5))) == 0.0  # inside the band: no flow, no slope


@pytest.fixture(scope="module")
def pairs():
    nodes, edges = [], []
    for name, device in DEVICES.items():
        nodes += [Node(f"{name}_a", V, pressure=P_START), Node(f"{name}_b", V)]
        edges.append(Edge(name, f"{name}_a", f"{name}_b", device))
    net = Network(nodes=tuple(nodes), edges=tuple(edges), name="pairs", t1=T1)
    # the blend's straight line is stiff against the scene (its time constant ~1 ms after
    # the pairs meet): an explicit solver pays ~2,500 steps per second of equal pressures
    # there, so the budget is raised; the pure law's pairs land in ~30 steps
    return simulate_network(net, save_at=TIMES, max_steps=16384)


@pytest.mark.parametrize("name", DEVICES)
def test_two_chambers_equalise_and_stay_equal_to_t1(pairs, name):
    """Equal pressures from t = 1 s to t1 = 3 s, to 1e-6 of the pressure: the pure law holds
    them within 2 eps p = 1e-6 p (zero flow inside eps, the full law beyond 2 eps; between,
    the output's dense interpolation of steps whose stages straddle the landing may sit
    above eps); the blend's straight line
    has a time constant V_s R T / (C rho0 phi(0.999)/1e-3) of under 3 ms (V_s = V/2, m 0.5;
    5 ms for m 0.65), e^-200 of the gap left by 1 s. A check valve with cracking pressure
    P_c stops at p_a - P_c = p_b (within eps p)."""
    res = pairs
    pa = res.nodes[f"{name}_a"]["p_gauge"] + P_ATM
    pb = res.nodes[f"{name}_b"]["p_gauge"] + P_ATM
    assert res.t[-1] == T1
    crack = DEVICES[name].cracking_pressure if isinstance(DEVICES[name], CheckValve) else 0.0
    late = res.t >= 1.0
    gap = pa[late] - crack - pb[late]
    assert np.all(np.abs(gap) <= 2 * ZERO_FLOW_BAND * pa[late])  # 1e-6 of the pressure
    # the pair's gas stays in the pair
    mass = res.nodes[f"{name}_a"]["mass"].sum(axis=1) + res.nodes[f"{name}_b"]["mass"].sum(
        axis=1)
    assert np.max(np.abs(mass / mass[0] - 1)) < 1e-12
    # the gas moved: the final pressure is the shared one (less half the cracking pressure)
    p_mean = P_ATM + P_START / 2
    assert pb[-1] == pytest.approx(p_mean - crack / 2, rel=2 * ZERO_FLOW_BAND)


def test_the_pure_pair_follows_the_standard_law_until_it_meets(pairs):
    """Up to equalisation the pure law's pair follows a scipy integration of the standard
    law (no band) of the same two chambers: the band changes nothing before the end."""
    from scipy.integrate import solve_ivp

    rt = air().gas_constant * air().temperature

    def rhs(t, p):
        q = closed_form(max(p[0], p[1]), min(p[0], p[1])) * np.sign(p[0] - p[1])
        return [-rt * q / V, rt * q / V]

    def met(t, p):  # a kPa of difference left: the integration stops short of the singularity
        return p[0] - p[1] - 1e3

    met.terminal = True
    sol = solve_ivp(rhs, (0, T1), [P_ATM + P_START, P_ATM], method="DOP853", rtol=1e-12,
                    atol=1e-6, t_eval=TIMES, events=met)
    n = sol.t.size
    assert 2 < n < TIMES.size
    pa = pairs.nodes["pure_a"]["p_gauge"][np.searchsorted(pairs.t, TIMES[:n])] + P_ATM
    assert pa == pytest.approx(sol.y[0], rel=1e-7)
