"""Inverse tables of monotone curves: the node coordinates without root finding.

A node's state is its gas content C (see :mod:`metacap_sim.levels.network_model`); turning it into
the node's pressure and volumes means inverting a monotone function along an equilibrium
branch. Instead of a root finder inside the vector field, the inverse is tabulated once per
parameter set and read by a cubic Hermite interpolant, whose slopes are the exact inverse
derivatives, 1/f'(x) at each knot:

    v(u) = h00(s) v_i + h10(s) h m_i + h01(s) v_i+1 + h11(s) h m_i+1,
    s = (u - u_i)/h,  h = u_i+1 - u_i,

with the Hermite basis h00 = (1 + 2s)(1 - s)^2, h10 = s(1 - s)^2, h01 = s^2(3 - 2s),
h11 = s^2(s - 1); outside the knots it continues linearly with the end slope. Its error is
O(h^4) where the curve is smooth. Knots may repeat (a zero-width interval is never selected
for an inside point).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class HermiteTable(NamedTuple):
    """Knots ``u`` (non-decreasing), values ``v`` and slopes ``dv/du`` ``m`` (a pytree)."""

    u: object
    v: object
    m: object


def hermite(table: HermiteTable, u, xp):
    """The cubic Hermite interpolant of ``table`` at ``u`` (see the module docstring); ``xp``
    is numpy or jax.numpy."""
    n = table.u.shape[-1]
    return _interpolant(table, u, xp.clip(xp.searchsorted(table.u, u, side="right") - 1, 0,
                                          n - 2), xp)


def hermite_uniform(table: HermiteTable, u, xp):
    """:func:`hermite` on a table of equally spaced knots (:func:`on_uniform_knots`): the
    interval is i = floor((u - u_0) / du), found without a search. Under ``jax.vmap`` over
    tables of their own (a sweep), a search costs a chain of gathers per look-up and lane;
    this is one gather per array."""
    knots = table.u
    n = knots.shape[-1]
    step = (knots[-1] - knots[0]) / (n - 1)
    wide = step > 0
    place = (u - knots[0]) / xp.where(wide, step, 1.0)
    i = xp.clip(xp.floor(xp.where(wide & (place > 0), place, 0.0)), 0, n - 2).astype(int)
    return _interpolant(table, u, i, xp)


def on_uniform_knots(table: HermiteTable, polish, xp):
    """``table`` tabulated again on equally spaced knots over the same range (as many),
    for :func:`hermite_uniform`: the values read from ``table``, then ``polish(u, v)``
    returns them exact with their exact slopes, (v, dv/du) (Newton steps on the curve), so
    the new table is as exact as ``table`` at its knots. JAX or NumPy (``xp``)."""
    u = xp.linspace(table.u[0], table.u[-1], table.u.shape[-1])
    return HermiteTable(u, *polish(u, hermite(table, u, xp)))


def _interpolant(table, u, i, xp):
    """The cubic Hermite of ``table`` at ``u`` on the knot interval ``i`` (beyond the end
    knots, the linear continuation)."""
    knots, values, slopes = table
    u0, u1 = knots[i], knots[i + 1]
    h = u1 - u0
    wide = h > 0
    h_safe = xp.where(wide, h, 1.0)
    s = (u - u0) / h_safe  # in [0, 1] inside (no clip: its derivative vanishes at a knot)
    v0, v1, m0, m1 = values[i], values[i + 1], slopes[i], slopes[i + 1]
    inside = ((1 + 2 * s) * (1 - s) ** 2 * v0 + s * (1 - s) ** 2 * h * m0
              + s * s * (3 - 2 * s) * v1 + s * s * (s - 1) * h * m1)
    inside = xp.where(wide, inside, v0)
    below = values[0] + slopes[0] * (u - knots[0])
    above = values[-1] + slopes[-1] * (u - knots[-1])
    return xp.where(u < knots[0], below, xp.where(u > knots[-1], above, inside))


def actuator_inverse(law, points=4000) -> HermiteTable:
    """y(P): the volume change [m^3] of a monotone actuator law P_a(y) at gauge pressure P
    [Pa], as a table (NumPy): knots P_a(y_i), values y_i, slopes 1/P_a'(y_i). Callers set
    y = 0 for P <= 0 (the actuator rests on its stop)."""
    from ..numerics import law_grid

    y = law_grid(law, 0.0, law.dv_max, minimum=points)
    p, slope = (np.asarray(a, float) for a in law.pressure_and_stiffness(y))
    if np.any(np.diff(p) <= 0) or np.any(slope <= 0):
        from ..errors import SceneError

        raise SceneError(f"actuator law '{law.name}': pressure must rise strictly with volume "
                         "to be inverted (an actuator law is monotone)")
    return HermiteTable(p, y, 1.0 / slope)


class NodeCurve(NamedTuple):
    """The equilibrium curve of several elements on one node (NumPy, per structure): see
    :func:`node_curve`. ``table``: knots s [m^3] (uniform), values and slopes d/ds of
    (P [Pa], x_1 .. x_N [m^3]) (columns); ``falling``: per element, the (s_start, s_end) of
    its falling leg on the curve, or None where the curve ends before its peak; ``s_rise``:
    the end of the first leg (every element rising, P rising with s)."""

    table: HermiteTable
    falling: tuple
    s_rise: float
    held: np.ndarray


def node_curve(laws, points=8192) -> NodeCurve:
    """The equilibrium curve {P_i(x_i) = P for all i} of the elements of ``laws`` (P-V laws,
    each with at most one peak) on one gas node, from P = 0 with every element undeformed,
    as a table in its travel s [m^3] (NumPy, ``points`` uniform knots); ``held``: True at
    the knots where an element is held at the end of its piece, off equilibrium (below).

    It does not depend on the node's volume or gas, so it is built once per structure. The
    curve runs in legs: while every element rises, P rises to the lowest top of their
    rising pieces; then that element k falls (its volume x_k leads, the others follow
    P_k(x_k) down on their pieces) to its valley and rises on its everted piece; and so on,
    to the end of an element's table. Where a falling element pulls the pressure below
    another's piece (an everted cap below its valley), that one is held at its piece's end:
    such points are no equilibria (that element would snap back, a cascade), but they keep
    the sign of C - C_s along a jump (:func:`~metacap_sim.physics.content.node_landing`), so a
    landing beyond them is found on the curve. The element volumes are each monotone on a leg,
    so the travel

        ds = sum_i |dx_i|,   on a leg led by k:  ds/dx_k = 1 + sum_{j != k} |P_k'/P_j'|,

    rises strictly along the whole curve (through the unstable stretches too) and is
    continuous with its slope at the legs' joins (ds/dx_k = 1 at a peak or valley of k).
    The node's content C(s) = (P0 + P(s)) (V0 + sum x_i(s))^n then places its folds (the
    maxima of C, :mod:`metacap_sim.levels.network_model`) and landings on this one curve. Knots are
    exact points of the curve (the leading volume polished by Newton on s(x_k)), with the
    exact slopes (dP/ds, dx_i/ds) = (P_k', P_k'/P_i') / (ds/dx_k)."""
    from ..physics.content import branch_volume
    from ..errors import SceneError
    from ..numerics import law_grid

    n = len(laws)
    cuts = []
    for law in laws:
        f = law.features()
        cuts.append(np.array(sorted({0.0, law.dv_max, *(e.dv for e in (*f.peaks,
                                                                    *f.valleys))})))
    rising = [np.diff(law.pressure(c)) > 0 for law, c in zip(laws, cuts)]
    piece = [0] * n
    xs, legs, falling, s0 = np.zeros(n), [], [None] * n, 0.0
    while True:
        down = [i for i in range(n) if not rising[i][piece[i]]]
        tops = [float(law.pressure(c[p + 1])) for law, c, p in zip(laws, cuts, piece)]
        k = down[0] if down else int(np.argmin(tops))
        if not down and sum(abs(t - tops[k]) <= 1e-12 * abs(tops[k]) for t in tops) > 1:
            raise SceneError(f"laws {[law.name for law in laws]} on one node: two elements "
                             "reach their peaks at the same pressure (their snaps are not "
                             "ordered); change one law")
        leg = _Leg(laws, cuts, piece, k, xs[k], float(cuts[k][piece[k] + 1]), branch_volume,
                   law_grid)
        legs.append((leg, s0))
        if down:
            falling[k] = (s0, s0 + leg.travel(leg.x[-1:])[0])
        s0 = s0 + float(leg.travel(leg.x[-1:])[0])
        xs = leg.volumes(leg.x[-1:])[0]
        if piece[k] + 1 >= rising[k].size:
            break
        piece[k] += 1
    s = np.linspace(0.0, s0, points)
    starts = np.array([start for _, start in legs])
    which = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(legs) - 1)
    values, slopes = np.zeros((points, n + 1)), np.zeros((points, n + 1))
    held = np.zeros(points, bool)
    for i, (leg, start) in enumerate(legs):
        on = which == i
        x = leg.lead_at(s[on] - start)
        values[on], slopes[on] = leg.point(x)
        held[on] = leg.held(x).any(axis=-1)
    first = legs[0][0]
    return NodeCurve(HermiteTable(s, values, slopes), tuple(falling),
                     float(first.travel(first.x[-1:])[0]), held)


class _Leg:
    """One leg of :func:`node_curve`: element ``k`` leads on its piece from ``lo`` to ``hi``
    [m^3], the others on their pieces at its pressure (or held at a piece's end)."""

    def __init__(self, laws, cuts, piece, k, lo, hi, branch_volume, law_grid):
        self.laws, self.k, self.branch_volume = laws, k, branch_volume
        self.pieces = [(float(c[p]), float(c[p + 1])) for c, p in zip(cuts, piece)]
        self.x = law_grid(laws[k], lo, hi, minimum=4096)
        self.x0 = self.volumes(self.x[:1])[0]

    def _slaved(self, x):
        """(columns of the element volumes, NaN where held; P) with the leader at ``x``."""
        x = np.asarray(x, float)
        p = self.laws[self.k].pressure(x)
        with np.errstate(invalid="ignore"):
            cols = [x if i == self.k else self.branch_volume(law, p, *self.pieces[i])
                    for i, law in enumerate(self.laws)]
        return np.stack(cols, axis=-1), p

    def held(self, x):
        """(len(x), N) True where an element is held at its piece's end."""
        return np.isnan(self._slaved(x)[0])

    def volumes(self, x):
        """(len(x), N) element volumes [m^3] with the leader at ``x``."""
        xv, p = self._slaved(x)
        for i, law in enumerate(self.laws):
            lo, hi = self.pieces[i]
            near_lo = np.abs(p - law.pressure(lo)) < np.abs(p - law.pressure(hi))
            xv[:, i] = np.where(np.isnan(xv[:, i]), np.where(near_lo, lo, hi), xv[:, i])
        return xv

    def travel(self, x):
        """s(x) - s(x_start) [m^3] along the leg: the sum of |x_i - x_i(start)|."""
        return np.sum(np.abs(self.volumes(x) - self.x0), axis=-1)

    def point(self, x):
        """(P, x_1..x_N) at the leader's ``x`` and their slopes d/ds."""
        xv = self.volumes(x)
        p = self.laws[self.k].pressure(x)
        kk = self.laws[self.k].stiffness(x)
        still = self.held(x)
        dx = np.stack([np.ones_like(x) if i == self.k else
                       np.where(still[:, i], 0.0, kk / law.stiffness(xv[:, i]))
                       for i, law in enumerate(self.laws)], axis=-1)
        ds = np.sum(np.abs(dx), axis=-1)
        return (np.column_stack([p, xv]),
                np.column_stack([kk, dx]) / ds[:, None])

    def lead_at(self, travel):
        """The leader's volumes [m^3] where the leg's travel is ``travel`` [m^3]: inverse
        Hermite of the leg's samples, then Newton on s(x) (ds/dx from :meth:`point`)."""
        u = self.travel(self.x)
        x = hermite(HermiteTable(u, self.x, 1.0 / self.rate(self.x)),
                    np.clip(travel, 0.0, u[-1]), np)
        for _ in range(3):
            x = np.clip(x - (self.travel(x) - travel) / self.rate(x), self.x[0], self.x[-1])
        return x

    def rate(self, x):
        """ds/dx_k = 1 + sum_{j != k} |P_k'/P_j'| [-] at the leader's ``x``."""
        return np.sum(np.abs(self.point(x)[1][:, 1:]), axis=-1) / np.abs(
            self.point(x)[1][:, 1 + self.k])
