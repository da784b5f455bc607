"""The gas content law of a cap on a chamber: written once, in NumPy and JAX, used by every level.

Definitions (SI; DESIGN.md section 1). A cap sits on its law at the volume change x [m^3]
with the gauge pressure P(x) [Pa] and the slope P'(x) [Pa/m^3]; the gas is at the absolute
pressure p = P0 + P(x) [Pa] in the gas volume V(x) = V0 + x (+ y(P(x)) of actuators on the
same gas) [m^3]. A gas that follows p V^n = const (n = 1: isothermal; n = gamma: adiabatic)
has along that path the **content**

    C(x) = p V^n = (P0 + P(x)) (V0 + x)^n                       [Pa m^(3n)]

(n = 1: C = p V = m R T [J], so the gas mass is C/(R T) [kg]). A closed chamber keeps C, so
it is stable where C rises with x; the slope is

    dC/dx = V^(n-1) (P'(x) V + n p dV/dx)                       [Pa m^(3n-3)]

and for a bare cap (dV/dx = 1) the sign of the bracket is DESIGN.md's stability law

    g(x) = P'(x) (V0 + x) + K(p)          [Pa],  K = n p  (the gas's bulk modulus -V dp/dV).

- **Critical V0**: where P' < 0, g < 0 reads V0 > h(x) = -x - K (dV/dx) / P'(x) [m^3]; the snap
  exists only for V0 > V0* = min h (the critical chamber volume).
- **Unstable interval** [x_a, x_b]: the first interval where dC/dx < 0; x_a (the first maximum
  of C) is the stability onset, x_b (the minimum after it) the end of the unstable branch.
- **Landing at fixed content**: during the snap the gas keeps C_s = C(x_s), so its pressure is
  p_gas(V) = C_s / V^n = p_s (V_s / V)^n and the cap is driven by D(x) = p_gas(V(x)) - p(x).
  The landing is the first x beyond the onset where D goes from + to -: for a bare cap
  D = (C_s - C(x)) / V^n, so it is the first x beyond the onset where C returns to C_s rising
  (for one unstable interval: the root of C(x) = C_s beyond x_b).
- **Actuator inverse**: the volume y(P) [m^3] of a monotone actuator law P_a(y) at the gauge
  pressure P: the root of P_a(y) = P.

Several elements on one node (caps and actuators alike, each on a monotone piece, its
*branch*, of its own law P_i; all at the node's gauge pressure P). At fixed content the total
potential Pi(x_1..x_N) = sum_i E_i(x_i) + U(V) + P0 V (U' = -p) has the Hessian

    H = diag(P_i'(x_i)) + (K / V) 1 1^T                                         [Pa/m^3]

- **Node stability**: H is positive definite iff at most one element has P_i' <= 0 (the
  volume-preserving mode x_i - x_j has the stiffness P_i' + P_j', which the gas does not see)
  and, k the softest element,

    g_N = P_k' (V + K sum_{j != k} 1/P_j') + K > 0                              [Pa]

  (g_N = V det H / prod_{j != k} P_j'): the softest element on a chamber of the *effective*
  volume V + K sum_{j != k} 1/P_j', each other element adding its compliance. N = 1 is g.
  With one softening element, g_N > 0 <=> V/K + sum_i 1/P_i' < 0.
- **Reduced content**: with the softest element k at x and the others on their branches at
  its pressure, x_j(P_k(x)), the content is C_k(x) = (P0 + P_k(x)) (V0 + x + sum x_j)^n, whose
  slope along x is V^(n-1) g_N (:func:`content_slope` with dV/dx = 1 + P_k' sum 1/P_j'): the
  node is a bare cap with its other elements as actuators. Landing of the node's snap: the
  first x beyond the onset where C_k returns to C_s rising (:func:`node_landing`).

Users: the algebraic snap (:mod:`metacap_sim.levels.snap`), the snap on a path
(:mod:`metacap_sim.levels.path_snap`), the coupling (:mod:`metacap_sim.levels.coupling`), the valve
(:mod:`metacap_sim.apps.valve`) and the quadrature (:mod:`metacap_sim.levels.quasistatic`). The
functions take floats, NumPy arrays or JAX arrays (the array module follows the inputs, or
``xp`` where a function builds arrays of its own), under ``jax.jit`` too.
"""

from __future__ import annotations

import numpy as np

from ..laws import ppoly
from .._jax import is_jax_array
from ..numerics import find_root, jax_root, law_grid


def _xp(*values):
    if any(is_jax_array(v) for v in values):
        from .._jax import jax_numpy

        return jax_numpy()
    return np


def gas_content(p_abs, volume, n=1.0):
    """C = p V^n [Pa m^(3n)] of gas at the absolute pressure ``p_abs`` [Pa] in ``volume``
    [m^3]; n = 1 gives p V = m R T [J]."""
    return p_abs * volume ** n


def content_pressure(content, volume, n=1.0):
    """p = C / V^n [Pa absolute]: the pressure of the gas content ``content`` [Pa m^(3n)] in
    ``volume`` [m^3] (the inverse of :func:`gas_content`)."""
    return content / volume ** n


def content_slope(p_abs, volume, p_slope, volume_slope, n=1.0):
    """dC/dx = V^(n-1) (P'(x) V + n p dV/dx) [Pa m^(3n-3)] along a path x, with
    ``p_slope`` = dp/dx [Pa/m^3] and ``volume_slope`` = dV/dx [-]."""
    return volume ** (n - 1.0) * (p_slope * volume + n * p_abs * volume_slope)


def stability(p_slope, volume, bulk_modulus):
    """g = P'(x) V + K [Pa]: a cap on a closed chamber of gas volume V [m^3] and bulk
    modulus K [Pa] (n p for a polytropic gas) is stable where g > 0 (DESIGN.md)."""
    return p_slope * volume + bulk_modulus


def limit_volume(dv, p_slope, bulk_modulus, volume_slope=1.0):
    """h(x) = -dV - K (dV/dx) / P'(x) [m^3] where P' < 0, +inf elsewhere: the chamber volume
    V0 whose stability limit lies at this point (g < 0 <=> V0 > h for a bare cap); the
    critical volume V0* is its minimum over the falling branch. ``dv`` [m^3] the cap's volume
    change, ``p_slope`` P' [Pa/m^3], ``bulk_modulus`` K [Pa], ``volume_slope`` dV/dx [-]."""
    xp = _xp(dv, p_slope, bulk_modulus, volume_slope)
    falling = p_slope < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        return xp.where(falling, -dv - bulk_modulus * volume_slope
                        / xp.where(falling, p_slope, -1.0), xp.inf)


def fixed_content_pressure(p_start, v_start, volume, n=1.0):
    """p = C_s / V^n = p_s (V_s / V)^n [Pa absolute]: the gas that held ``p_start`` [Pa] in
    ``v_start`` [m^3] at the onset, expanded (or compressed) at fixed content to ``volume``
    [m^3]. The landing's drive is this minus the absolute pressure of the law."""
    return p_start * (v_start / volume) ** n


def unstable_interval(slope, grid, end, xp=np):
    """(x_a, x_b, has_fold, lands) [m^3] of the first interval where the content falls.

    ``slope(x)``: dC/dx (any positive multiple, e.g. dm/dx); NumPy: vectorised over ``grid``;
    JAX (``xp`` = jax.numpy): a scalar function, vmapped here (``jax.grad`` of the content
    will do). The interval is located on ``grid`` [m^3] and its ends refined by a bracketed
    root of the slope: x_a the stability limit (the first maximum of C; the grid's first
    point if C falls from the start), x_b the end of the unstable interval (the minimum of
    C after it). Without a fall, x_a = x_b = ``end`` and has_fold False; when C still falls
    at the end of the grid, x_b = ``end`` and lands False (a snap would leave the table);
    ``lands`` means something only with ``has_fold``.

    NumPy, many designs at once: when ``slope(grid)`` has the shape (designs, grid), each
    row is one design and ``slope(x)`` of x of shape (designs, 1) gives (designs, 1); the
    results are then arrays, x_a and x_b of shape (designs, 1)."""
    if xp is np:
        grid = np.asarray(grid, float)
        falling = np.asarray(slope(grid)) < 0
        if falling.ndim == 2:
            return _unstable_rows(slope, grid, end, falling)
        if not falling.any():
            return end, end, False, False
        ia = int(np.argmax(falling))
        x_a = float(grid[0]) if ia == 0 else float(find_root(
            lambda x: -slope(x), grid[ia - 1], grid[ia], xtol=1e-15))
        after = np.flatnonzero(~falling & (np.arange(grid.size) > ia))
        if not after.size:
            return x_a, end, True, False
        ib = int(after[0])
        return x_a, float(find_root(slope, grid[ib - 1], grid[ib], xtol=1e-15)), True, True
    from .._jax import jax_module

    jax = jax_module()
    grid = xp.asarray(grid)
    falling = jax.vmap(slope)(grid) < 0
    ia = xp.argmax(falling)
    rising_after = (~falling) & (xp.arange(grid.size) > ia)
    ib = xp.argmax(rising_after)
    has_fold, lands = xp.any(falling), xp.any(rising_after)
    top = jax_root(lambda x: -slope(x), grid[xp.maximum(ia - 1, 0)], grid[ia])
    bottom = jax_root(slope, grid[xp.maximum(ib - 1, 0)], grid[ib])
    return (xp.where(has_fold, top, end), xp.where(has_fold & lands, bottom, end), has_fold,
            lands)


def _unstable_rows(slope, grid, end, falling):
    """:func:`unstable_interval` for the rows of ``falling`` (designs, grid) at once."""
    index = np.arange(grid.size)
    has_fold = falling.any(axis=1)
    ia = np.argmax(falling, axis=1)
    rising_after = ~falling & (index[None, :] > ia[:, None])
    lands = has_fold & rising_after.any(axis=1)
    ib = np.argmax(rising_after, axis=1)

    def limit(f, i, ok):
        x = find_root(f, grid[np.maximum(i - 1, 0)][:, None], grid[i][:, None], xtol=1e-15)
        return np.where(ok[:, None], np.where((i == 0)[:, None], grid[0], x), end)

    return (limit(lambda x: -slope(x), ia, has_fold), limit(slope, ib, lands),
            has_fold, lands)


def landing(content, target, lo, hi, xp=np, iterations=64):
    """The landing at fixed content [m^3]: the root x in [lo, hi] of C(x) = ``target`` on a
    piece where C rises (``content(x)``: the content or any positive multiple of it, e.g. the
    gas mass). Forward snap: target C(x_a) on [x_b, end]; reverse: C(x_b) on [0, x_a]
    (:func:`unstable_interval`). NumPy: vectorised (``lo``, ``hi`` and ``target`` arrays of
    one shape); JAX: bisection and a Newton step (``iterations`` of them), differentiable
    through the implicit function theorem."""
    if xp is np:
        return find_root(lambda x: content(x) - target, lo, hi, xtol=1e-15)
    return jax_root(lambda x: content(x) - target, lo, hi, iterations=iterations)


def actuator_volume(law, p_gauge, xp=np):
    """y = P_a^-1(P) [m^3]: the volume of the monotone actuator law ``law`` at the gauge
    pressure ``p_gauge`` [Pa] (the root of P_a(y) = P).

    NumPy: on the table [0, dV_max], NaN outside its pressure range (so that a path leaving
    the actuator's table is seen). JAX: a scalar, by bisection and a Newton step on
    [0, 1.5 dV_max] (the law continued beyond its table), y = 0 for P <= 0 (an actuator does
    not pull below ambient)."""
    if xp is np:
        p = np.asarray(p_gauge, dtype=float)
        lo, hi = 0.0, law.dv_max
        inside = (p >= law.pressure(lo)) & (p <= law.pressure(hi))
        target = np.where(inside, p, law.pressure(0.5 * hi))
        y = find_root(lambda v: law.pressure(v) - target, np.full(p.shape, lo),
                      np.full(p.shape, hi))
        return np.where(inside, y, np.nan)
    y = jax_root(lambda v: law.pressure(v) - p_gauge, 0.0, 1.5 * law.dv_max)
    return xp.where(p_gauge > 0, y, 0.0)


class ActuatorTable:
    """The actuator inverse tabulated once, for many NumPy evaluations (the quadrature's):
    ``ActuatorTable(law)(P)`` is (y, dy/dP) [m^3, m^3/Pa] of the monotone actuator law
    P_a(y) at the gauge pressure P [Pa], from a cubic Hermite table in P with the exact
    slopes dy/dP = 1/P_a'(y), polished by one Newton step; linear beyond the table, y = 0
    for P <= 0."""

    def __init__(self, law):
        self.law = law
        y = law_grid(law, 0.0, law.dv_max, minimum=4000)
        self.y, self.p = y, law.pressure(y)
        self.dy = 1.0 / law.stiffness(y)
        self.top, self.k_top = float(self.p[-1]), float(law.stiffness(law.dv_max))
        self.b, self.c, self.dc = law.breaks, law.coeffs, ppoly.derivative(law.coeffs)

    def _law(self, y):
        i = np.clip(np.searchsorted(self.b, y, side="right") - 1, 0, self.b.size - 2)
        t = y - self.b[i]
        c0, c1, c2, c3 = self.c[:, i]
        return ((c0 * t + c1) * t + c2) * t + c3, (3 * c0 * t + 2 * c1) * t + c2

    def __call__(self, p_gauge):
        p = np.asarray(p_gauge, float)
        pc = np.clip(p, 0.0, self.top)
        j = np.clip(np.searchsorted(self.p, pc, side="right") - 1, 0, self.p.size - 2)
        h = self.p[j + 1] - self.p[j]
        s = (pc - self.p[j]) / h
        y0, y1 = self.y[j], self.y[j + 1]
        d0, d1 = self.dy[j] * h, self.dy[j + 1] * h
        y = (y0 * (1 + 2 * s) * (1 - s) ** 2 + d0 * s * (1 - s) ** 2
             + y1 * s * s * (3 - 2 * s) - d1 * s * s * (1 - s))
        y = np.clip(y, y0, y1)
        pa, ka = self._law(y)
        y = np.clip(y - (pa - pc) / ka, y0, y1)
        _, ka = self._law(y)
        above = p > self.top
        y = np.where(above, self.law.dv_max + (p - self.top) / self.k_top, y)
        dy = np.where(above, 1.0 / self.k_top, 1.0 / ka)
        on = p > 0
        return np.where(on, y, 0.0), np.where(on, dy, 0.0)


def node_stability(stiffness, volume, bulk_modulus):
    """g_N [Pa] of a gas node of gas volume ``volume`` V [m^3] and bulk modulus
    ``bulk_modulus`` K [Pa] (n p) carrying elements of slopes ``stiffness`` P_i' [Pa/m^3]
    (the last axis: one entry per element): the node is stable iff g_N > 0,

        g_N = P_k' (V + K sum_{j != k} 1/P_j') + K,   k = argmin_i P_i',

    and g_N = -inf where a second element has P_j' <= 0 (the mode x_k - x_j at fixed gas
    volume then has the stiffness P_k' + P_j' <= 0). One element: DESIGN.md's P' V + K."""
    xp = _xp(stiffness, volume, bulk_modulus)
    k = xp.asarray(stiffness)
    soft = xp.min(k, axis=-1)
    first = xp.arange(k.shape[-1]) == xp.argmin(k, axis=-1)[..., None]
    others = xp.where(first, xp.inf, k)
    held = xp.min(others, axis=-1) > 0  # every element but the softest stiffens
    compliance = xp.sum(1.0 / xp.where(others > 0, others, xp.inf), axis=-1)
    g = soft * (volume + bulk_modulus * compliance) + bulk_modulus
    return xp.where(held, g, -xp.inf)


def branch_volume(law, p_gauge, lo, hi, xp=np):
    """x [m^3] on the monotone piece [``lo``, ``hi``] of ``law`` (rising or falling) at the
    gauge pressure ``p_gauge`` [Pa]: the root of P(x) = P there, the volume of an element
    held on that branch of a law of any shape (a non-monotone actuator too).

    Below the table (lo = 0, P between 0 and P(0) + (x < 0) P'(0)) the law is continued by
    its slope at 0: x = (P - P(0)) / P'(0) < 0 (a cap drawn in). NumPy: NaN where P lies
    outside the piece's pressure range otherwise (the element has left its branch). JAX: a
    scalar, clamped to the piece."""
    p_lo, p_hi = law.pressure(lo), law.pressure(hi)
    rising = p_hi > p_lo
    if xp is np:
        p = np.asarray(p_gauge, dtype=float)
        bottom, top = min(p_lo, p_hi), max(p_lo, p_hi)
        inside = (p >= bottom) & (p <= top)
        target = np.where(inside, p, 0.5 * (p_lo + p_hi))
        x = find_root(lambda v: law.pressure(v) - target, np.full(p.shape, float(lo)),
                      np.full(p.shape, float(hi)), xtol=1e-15)
        drawn = (lo == 0) & rising & (p < p_lo)
        x = np.where(drawn, (p - p_lo) / law.stiffness(0.0), x)
        return np.where(inside | drawn, x, np.nan)
    x = jax_root(lambda v: law.pressure(v) - p_gauge, lo, hi, increasing=bool(rising))
    if lo == 0 and rising:
        x = xp.where(p_gauge < p_lo, (p_gauge - p_lo) / law.stiffness(0.0), x)
    return x


def node_landing(content, target, grid, xp=np):
    """The landing of a node's snap at fixed content [m^3]: the first x beyond ``grid[0]``
    (the onset, ``grid`` ascending in the snap direction's coordinate) where the reduced
    content ``content(x)`` (C_k of the module docstring, or any positive multiple) returns
    to ``target`` = C_s from below, i.e. where the drive P_gas - P_k goes from + to -;
    refined by a bracketed root. Any number of folds may lie between (a law with several
    peaks); ``content`` is vectorised over the grid. Where P_k(x) lies beyond another
    element's branch on the way, hold that element at its branch end: the sign of
    C_k - C_s stays that of P_k - P_gas, the gas pressure staying on every branch down to the
    landing (it falls monotonically along the jump). NumPy: NaN if the content does not
    return within the grid (the landing lies beyond it); JAX: the grid's end then."""
    below = content(grid[1:]) < target
    if xp is np:
        grid = np.asarray(grid, float)
        back = np.flatnonzero(~below & np.concatenate(([True], below[:-1])))
        if not back.size:
            return np.nan
        i = int(back[0]) + 1
        return float(find_root(lambda x: content(x) - target, grid[i - 1], grid[i],
                               xtol=1e-15))
    back = ~below & xp.concatenate((xp.array([True]), below[:-1]))
    i = xp.argmax(back) + 1
    x = jax_root(lambda x: content(x) - target, grid[i - 1], grid[i])
    return xp.where(xp.any(back), x, grid[-1])
