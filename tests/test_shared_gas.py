"""Several caps on one gas node (metacap_sim.levels.shared_gas): one cap is the algebraic snap and the
quadrature; two caps against a brute-force minimisation of the total potential at fixed
content, swept finely from the previous state."""

import bisect
import math

import numpy as np
import pytest

from metacap_sim import predict_snap
from metacap_sim.physics.content import node_stability
from metacap_sim.errors import SceneError
from metacap_sim.physics.flow import ConstantMassFlow, Pump
from metacap_sim.physics.gas import IdealGas
from metacap_sim.laws.library import get_law
from metacap_sim.levels.quasistatic import simulate_quasistatic
from metacap_sim.network.scene import Actuator, Cap, Chamber, Scene
from metacap_sim.levels.shared_gas import fill_node, follow_node
from metacap_sim.units import P_ATM, R_AIR, T_REF

UL = 1e-6  # the brute force's volume unit [m^3] (1 mL): its variables are of order 1


# ---------------------------------------------------------------- the brute-force reference
class Cubic:
    """A law's piecewise cubic on Python floats (fast scalar calls for the minimiser): P(x)
    [Pa], P'(x) [Pa/m^3], E(x) [J], continued beyond the table by the end slope (below 0 as
    shared_gas does)."""

    def __init__(self, law):
        self.b = law.breaks.tolist()
        self.c = law.coeffs.T.tolist()
        self.e = law.energy_at_breaks.tolist()

    def _at(self, x):
        i = min(max(bisect.bisect_right(self.b, x) - 1, 0), len(self.b) - 2)
        xc = min(max(x, self.b[0]), self.b[-1])
        return i, xc - self.b[i], x - xc

    def pressure(self, x):
        i, t, out = self._at(x)
        c0, c1, c2, c3 = self.c[i]
        return ((c0 * t + c1) * t + c2) * t + c3 + ((3 * c0 * t + 2 * c1) * t + c2) * out

    def stiffness(self, x):
        i, t, _ = self._at(x)
        c0, c1, c2, _ = self.c[i]
        return (3 * c0 * t + 2 * c1) * t + c2

    def energy(self, x):
        i, t, out = self._at(x)
        c0, c1, c2, c3 = self.c[i]
        inside = self.e[i] + (((c0 / 4 * t + c1 / 3) * t + c2 / 2) * t + c3) * t
        p, k = ((c0 * t + c1) * t + c2) * t + c3, (3 * c0 * t + 2 * c1) * t + c2
        return inside + p * out + 0.5 * k * out * out


class BruteNode:
    """Total potential at fixed content C = p V (isothermal): Pi = sum E_i(x_i) - C ln V +
    P0 V [J] (dPi/dx_i = P_i(x_i) - (C/V - P0)), minimised over the volumes from the
    previous state."""

    def __init__(self, laws, v0):
        self.laws, self.v0 = [Cubic(law) for law in laws], v0

    def gradient(self, x, c):
        p_gas = c / (self.v0 + sum(x)) - P_ATM
        return np.array([law.pressure(xi) - p_gas for law, xi in zip(self.laws, x)])

    def hessian(self, x, c):
        return np.diag([law.stiffness(xi) for law, xi in zip(self.laws, x)]) \
            + c / (self.v0 + sum(x)) ** 2

    def potential(self, x, c):
        v = self.v0 + sum(x)
        if v <= 0:
            return math.inf
        return sum(law.energy(xi) for law, xi in zip(self.laws, x)) - c * math.log(v) \
            + P_ATM * v

    def minimum(self, c, start, max_move=0.5 * UL):
        """The local minimum of Pi reached from ``start`` [m^3]: saddle-free Newton steps
        (|H|^-1 g, a descent direction wherever H is indefinite), each at most
        ``max_move`` long, with a backtracking line search on Pi; plain Newton steps once
        H > 0 and the steps are small (the final quadratic convergence)."""
        x = np.array(start, float)
        for _ in range(400):
            g = self.gradient(x, c)
            if np.max(np.abs(g)) < 1e-7:
                break
            w, q = np.linalg.eigh(self.hessian(x, c))
            step = -q @ ((q.T @ g) / np.maximum(np.abs(w), 1e-6 * np.max(np.abs(w))))
            if w[0] > 0 and np.max(np.abs(step)) < 1e-3 * max_move:  # Newton, converging
                x = x + step
                continue
            step *= min(1.0, max_move / np.max(np.abs(step)))
            f0, alpha = self.potential(x, c), 1.0
            while self.potential(x + alpha * step, c) > f0 + 1e-4 * alpha * (g @ step) \
                    and alpha > 1e-12:
                alpha *= 0.5
            if alpha <= 1e-12:  # no descent left at the rounding level: done
                break
            x = x + alpha * step
        return x

    def sweep(self, c_values, start=None, jump=0.5 * UL, nudge=None):
        """Equilibria along ``c_values``, each from the last; the onsets (content, state
        before, state after) refined by bisection in C where a volume jumps by > ``jump``.
        ``nudge``: a small offset of the start of each step (to leave a symmetric saddle)."""
        x = np.zeros(len(self.laws)) if start is None else start
        snaps, path = [], [x]
        for c_lo, c_hi in zip(c_values[:-1], c_values[1:]):
            offset = 0.0 if nudge is None else nudge
            new = self.minimum(c_hi, x + offset)
            if np.max(np.abs(new - x)) > jump:
                lo, hi, x_lo, x_hi = c_lo, c_hi, x, new
                for _ in range(36):
                    mid = 0.5 * (lo + hi)
                    trial = self.minimum(mid, x_lo + offset)
                    if np.max(np.abs(trial - x_lo)) > jump:
                        hi, x_hi = mid, trial
                    else:
                        lo, x_lo = mid, trial
                if np.max(np.abs(x_hi - x_lo)) > jump:  # not a steep but continuous stretch
                    snaps.append((hi, x_lo, x_hi))
            x = new
            path.append(x)
        return snaps, np.array(path)


# ---------------------------------------------------------------- one cap: the existing levels
@pytest.mark.parametrize("name,v0,n", [("metacap_fig1", 20e-6, 1.0), ("swimmer_cap", 90e-6, 1.4),
                                       ("thin_cap", 90e-6, 1.0)])
def test_one_cap_is_the_algebraic_snap(name, v0, n):
    law = get_law(name)
    ref = predict_snap(law, v0, gas=IdealGas(n))
    path = follow_node([law], v0, (P_ATM + 30e3) * (v0 + 0.95 * law.dv_max) ** n, n=n)
    (snap,) = path.snaps
    assert snap.dv_before[0] == pytest.approx(ref.onset_dv[0], rel=1e-10)
    assert snap.dv_after[0] == pytest.approx(ref.post_dv[0], rel=1e-10)
    assert snap.p_before == pytest.approx(ref.onset_p[0], rel=1e-10)
    assert snap.p_after == pytest.approx(ref.post_p[0], rel=1e-10, abs=1e-6)
    # the content is conserved through the snap and rises along the path
    p, x = path.p_gauge, path.dv[:, 0]
    assert np.all(np.diff(path.content) >= 0)
    assert path.content == pytest.approx((P_ATM + p) * (v0 + x) ** n, rel=1e-12)
    assert np.all(np.abs(p - law.pressure(x)) <= 1e-9 * P_ATM)


def test_one_cap_fed_is_the_quadrature():
    """The constant-flow scene of the quasi-static level: the same snap time and states."""
    law, v0, q = get_law("metacap_fig1"), 50e-6, 2e-5
    scene = Scene(chamber=Chamber(volume=v0), cap=Cap(law),
                  sources={"feed": ConstantMassFlow(rate=q)}, t1=3.0, name="constant")
    (ev,) = [e for e in simulate_quasistatic(scene).events if e["kind"] == "snap"]
    (snap,) = fill_node([law], v0, q, 3.0).snaps
    assert snap.t_s == pytest.approx(ev["t_s"], rel=1e-10)
    assert snap.dv_before[0] == pytest.approx(ev["dv_before_m3"], rel=1e-10)
    assert snap.dv_after[0] == pytest.approx(ev["dv_after_m3"], rel=1e-10)
    assert snap.p_before == pytest.approx(ev["p_pa"], rel=1e-10)
    assert snap.p_after == pytest.approx(ev["p_after_pa"], rel=1e-10)
    assert snap.content / (R_AIR * T_REF) == pytest.approx(ev["gas_mass_kg"], rel=1e-10)


# ---------------------------------------------------------------- the node's stability law
def test_node_stability_is_the_hessian_at_fixed_content():
    """g_N > 0 exactly where diag(P_i') + K/V 1 1^T is positive definite, and g_N = V det H /
    prod_{j != k} P_j' where at most one element softens; one element: P' V + K."""
    rng = np.random.default_rng(3)
    v, bulk = 2e-5, 1.4 * 1.3e5
    k = rng.normal(0.0, 1e10, size=(4000, 3))
    g = node_stability(k, v, bulk)
    h = np.einsum("ij,jk->ijk", k, np.eye(3)) + bulk / v
    positive = np.linalg.eigvalsh(h)[:, 0] > 0
    assert np.array_equal(g > 0, positive) and (~positive).any() and positive.any()
    one_soft = (np.sort(k, axis=1)[:, 1] > 0)
    soft = np.argmin(k, axis=1)
    others = np.prod(np.where(np.arange(3) == soft[:, None], 1.0, k), axis=1)
    det = np.linalg.det(h)
    assert g[one_soft] == pytest.approx((v * det / others)[one_soft], rel=1e-8)
    assert np.all(np.isinf(g[~one_soft]))
    assert node_stability(np.array([-3e9]), v, bulk) == pytest.approx(-3e9 * v + bulk)


# ---------------------------------------------------------------- two identical caps
def test_two_identical_caps_snap_at_their_peak_for_any_chamber():
    """Two equal caps rise together (x1 = x2); at the peak the mode x1 - x2, which keeps the
    gas volume, has the stiffness 2 P' = 0 and a negative one beyond: the node snaps at the
    peak pressure whatever V0 (one cap alone on 1 mL would not snap before its valley, V0* =
    8.3 mL for swimmer_cap). One cap everts, the other goes back along its rising branch;
    the landing is the brute-force minimum of the total potential at the same content."""
    law = get_law("swimmer_cap")
    peak = law.features().peaks[0]
    for v0 in (1e-6, 20e-6):
        path = follow_node([law, law], v0, (P_ATM + peak.p) * (v0 + 2 * peak.dv) * 1.02)
        first = path.snaps[0]
        assert first.element == 0 and first.p_before == pytest.approx(peak.p, rel=1e-12)
        assert first.content == pytest.approx((P_ATM + peak.p) * (v0 + 2 * peak.dv), rel=1e-12)
        after = np.array(first.dv_after)
        assert after[0] > peak.dv > after[1]  # (on 1 mL it lands on its falling branch,
        k = law.stiffness(np.clip(after, 0, None))  # held stable there by the node: g_N > 0)
        assert node_stability(k, v0 + after.sum(), P_ATM + first.p_after) > 0
        brute = BruteNode([law, law], v0)
        # from the symmetric state moved along x1 - x2 (a mode flat to fourth order at the
        # peak, so moved by 0.1 mL) the potential falls to the landing
        start = np.array(first.dv_before) + np.array([0.1, -0.1]) * UL
        assert brute.minimum(first.content, start) == pytest.approx(after, rel=1e-7, abs=1e-13)
        assert [Cubic(law).pressure(v) for v in after] == pytest.approx([first.p_after] * 2,
                                                                        rel=1e-9, abs=1e-5)
    assert not predict_snap(law, 1e-6).snaps[0]


# ---------------------------------------------------------------- two different caps
@pytest.mark.parametrize("names,v0,order", [
    (("thin_cap", "swimmer_cap"), 90e-6, [0, 1]),   # the lower peak first, then the other
    (("swimmer_cap", "metacap_fig1"), 10e-6, [0, 1]),  # swimmer_cap past its peak, late
    (("thin_cap", "metacap_fig1"), 2e-6, [1]),        # the higher peak snaps first
])
def test_two_caps_snap_in_order_against_brute_force(names, v0, order):
    laws = [get_law(n) for n in names]
    c_end = (P_ATM + 35e3) * (v0 + 0.9 * sum(law.dv_max for law in laws))
    path = follow_node(laws, v0, c_end)
    assert [s.element for s in path.snaps] == order
    c0 = P_ATM * v0
    snaps, _ = BruteNode(laws, v0).sweep(np.linspace(c0, c_end, 81))
    assert len(snaps) == len(order)
    for mine, (c_s, before, after) in zip(path.snaps, snaps):
        assert mine.content == pytest.approx(c_s, rel=1e-8)
        assert np.array(mine.dv_before) == pytest.approx(before, rel=1e-4, abs=1e-3 * UL)
        assert np.array(mine.dv_after) == pytest.approx(after, rel=1e-6, abs=1e-4 * UL)


def test_the_higher_peak_snaps_first_only_past_a_stable_fall():
    """The claim of the derivation: while all elements rise P rises with C, so the lowest
    peak is reached first; the higher peak snaps first only when the lower-peak cap crosses
    its whole falling branch with g_N > 0 (held by the gas and the other cap's compliance)."""
    thin, fig1 = get_law("thin_cap"), get_law("metacap_fig1")
    v0 = 2e-6
    path = follow_node([thin, fig1], v0, (P_ATM + 35e3) * (v0 + 3e-5))
    peak, valley = thin.features().peaks[0], thin.features().valleys[0]
    (snap,) = path.snaps
    assert snap.element == 1 and snap.dv_before[0] > valley.dv  # thin_cap everted already
    fall = (path.dv[:, 0] > peak.dv) & (path.dv[:, 0] < valley.dv)
    assert fall.sum() > 50
    x = path.dv[fall]
    k = np.column_stack([thin.stiffness(x[:, 0]), fig1.stiffness(x[:, 1])])
    p = P_ATM + path.p_gauge[fall]
    g = node_stability(k, v0 + x.sum(axis=1), p)
    assert np.all(g > 0) and np.all(np.diff(path.content[fall]) > 0)
    # alone on the same chamber thin_cap does not snap, and neither does it on the node
    assert not predict_snap(thin, v0).snaps[0]


def test_bad_input_is_named():
    law = get_law("swimmer_cap")
    with pytest.raises(SceneError, match="laws"):
        follow_node([], 1e-5, 2.0)
    with pytest.raises(SceneError, match="node volume V0"):
        follow_node([law], -1.0, 2.0)
    with pytest.raises(SceneError, match="content_end"):
        follow_node([law], 1e-5, 0.5)
    with pytest.raises(SceneError, match="mass_flow"):
        fill_node([law], 1e-5, 0.0, 1.0)


def test_node_law_numpy_equals_jax():
    """node_stability, branch_volume (a falling branch) and node_landing in JAX, jitted."""
    from metacap_sim._jax import jax_module
    from metacap_sim.physics.content import branch_volume, node_landing

    jax = jax_module()
    jnp = jax.numpy
    law = get_law("swimmer_cap")
    peak, valley = law.features().peaks[0].dv, law.features().valleys[0].dv
    k = np.array([[-2e9, 5e9, 8e9], [3e9, 1e9, 2e9], [-1e9, -1e9, 4e9]])
    p = np.array([5e3, 15e3, 25e3])
    a, b = 2.0, 5.0  # C = x^3/3 - (a + b) x^2/2 + a b x returns to C(a) at (3b - a)/2

    def cubic(x):
        return x**3 / 3 - (a + b) * x**2 / 2 + a * b * x

    @jax.jit
    def jax_side(k, p):
        g = node_stability(k, 3e-5, 1.3e5)
        x = jax.vmap(lambda q: branch_volume(law, q, peak, valley, xp=jnp))(p)
        land = node_landing(cubic, cubic(a), jnp.linspace(a, 10.0, 41), xp=jnp)
        return g, x, land

    g, x, land = jax_side(jnp.asarray(k), jnp.asarray(p))
    assert np.asarray(g) == pytest.approx(node_stability(k, 3e-5, 1.3e5), rel=1e-13)
    mine = branch_volume(law, p, peak, valley)
    assert np.asarray(x) == pytest.approx(mine, rel=1e-10)
    assert law.pressure(mine) == pytest.approx(p, rel=1e-12)
    assert float(land) == pytest.approx((3 * b - a) / 2, rel=1e-12)
    assert node_landing(cubic, cubic(a), np.linspace(a, 10.0, 41)) == pytest.approx(
        (3 * b - a) / 2, rel=1e-13)
    assert np.isnan(node_landing(cubic, cubic(a), np.linspace(a, 5.5, 41)))


def test_a_pump_times_the_same_path():
    """A pressure-dependent source (a pump's curve q(p)) times the path by the quadrature
    t = integral dC / (R T q(p)): one cap as the quasi-static level's; two caps pass through
    the same states (the path in content does not depend on the feed); a constant q given as
    a function is the exact linear time."""
    pump = Pump(free_flow=1.5 / 60e3, stall_pressure=70e3)

    def flow(p):
        return pump.mass_flow(p, T_REF, 0.0, P_ATM)

    law, v0 = get_law("metacap_fig1"), 90e-6
    scene = Scene(chamber=Chamber(volume=v0), cap=Cap(law), sources={"pump": pump}, t1=3.0,
                  name="pumped")
    (ev,) = [e for e in simulate_quasistatic(scene).events if e["kind"] == "snap"]
    (snap,) = fill_node([law], v0, flow, 3.0).snaps
    assert snap.t_s == pytest.approx(ev["t_s"], rel=1e-10)
    assert snap.dv_after[0] == pytest.approx(ev["dv_after_m3"], rel=1e-10)
    laws = [get_law("thin_cap"), get_law("swimmer_cap")]
    pumped = fill_node(laws, v0, flow, 3.5)
    steady = fill_node(laws, v0, 2e-5, 4.0)
    assert [s.element for s in pumped.snaps] == [s.element for s in steady.snaps] == [0, 1]
    for a, b in zip(pumped.snaps, steady.snaps):
        assert a.content == pytest.approx(b.content, rel=1e-12)
        assert a.dv_after == pytest.approx(b.dv_after, rel=1e-10)
    assert pumped.t[-1] == pytest.approx(3.5, rel=1e-12)
    t_const = fill_node(laws, v0, lambda p: 2e-5 + 0.0 * p, 4.0)
    assert [s.t_s for s in t_const.snaps] == pytest.approx([s.t_s for s in steady.snaps],
                                                           rel=1e-12)


def test_an_actuator_is_an_element_of_the_node():
    """A cap and a (monotone) actuator on one node: the quasi-static level's cap-with-actuator
    scene, whose actuator follows y(P) on the same gas (the node's other element)."""
    law, act, v0, q = get_law("metacap_fig1"), get_law("bending_actuator"), 20e-6, 2e-5
    scene = Scene(chamber=Chamber(volume=v0), cap=Cap(law), actuator=Actuator(act),
                  sources={"feed": ConstantMassFlow(rate=q)}, t1=3.0, name="actuated")
    (ev,) = [e for e in simulate_quasistatic(scene).events if e["kind"] == "snap"]
    (snap,) = fill_node([law, act], v0, q, 3.0).snaps
    assert snap.element == 0 and snap.t_s == pytest.approx(ev["t_s"], rel=1e-10)
    assert snap.dv_before[0] == pytest.approx(ev["dv_before_m3"], rel=1e-10)
    assert snap.dv_after[0] == pytest.approx(ev["dv_after_m3"], rel=1e-10)
    assert snap.p_after == pytest.approx(ev["p_after_pa"], rel=1e-10)
