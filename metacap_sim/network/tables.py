"""Inverse tables of monotone curves: the node coordinates without root finding.

A node's state is its gas content C (see :mod:`metacap_sim.network.model`); turning it into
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
