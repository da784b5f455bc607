"""Exact evaluation and level crossings of piecewise polynomials (the interpolants of laws).

A piecewise polynomial of degree k on break points b_0 < ... < b_n (SciPy's PPoly layout) is

    f(x) = sum_j c[j, i] (x - b_i)^(k - j)     on [b_i, b_i+1].

Between consecutive break points and the sign-changing roots of f', f is monotone, so each
sign change of f - level between those nodes brackets exactly one crossing. Applied recursively
(f' is a piecewise polynomial of degree k - 1, f'' of degree k - 2, ...), every crossing is
found with O(n) vectorised work on the pieces that hold it, however long the table: a root of a
linear or quadratic piece in closed form, one of a cubic piece by a vectorised bracketed root
finder to machine precision. A million pieces take well under a second.
"""

from __future__ import annotations

import numpy as np

from .numerics import find_root


def derivative(coeffs):
    """Coefficients of f' (degree k - 1) from those of f (shape (k + 1, n))."""
    k = coeffs.shape[0] - 1
    return coeffs[:-1] * np.arange(k, 0, -1, dtype=float)[:, None]


def evaluate(breaks, coeffs, x):
    """f(x) for x in [b_0, b_n] (Horner's scheme on the piece that holds each x)."""
    x = np.asarray(x, dtype=float)
    i = np.clip(np.searchsorted(breaks, x, side="right") - 1, 0, breaks.size - 2)
    t = x - breaks[i]
    y = coeffs[0, i]
    for row in coeffs[1:]:
        y = y * t + row[i]
    return y


def crossings(breaks, coeffs, level=0.0):
    """Interior points where f crosses ``level`` with a change of sign, sorted, and their
    directions (+1 upward, -1 downward). Touching the level without crossing it is not a
    crossing; where f equals the level on a stretch of nodes, the crossing is the first of
    them; crossings within 1e-9 of the range of either end are left out."""
    nodes = breaks
    if coeffs.shape[0] > 2:  # split the pieces where f' changes sign: f is monotone between
        turns, _ = crossings(breaks, derivative(coeffs))
        nodes = np.union1d(breaks, turns)
    shifted = coeffs.copy()
    shifted[-1] = shifted[-1] - level
    piece = np.clip(np.searchsorted(breaks, nodes, side="right") - 1, 0, breaks.size - 2)
    sign = np.sign(_local(shifted[:, piece], nodes - breaks[piece]))
    nonzero = np.flatnonzero(sign)
    change = np.flatnonzero(sign[nonzero[:-1]] != sign[nonzero[1:]])
    if not change.size:
        return np.empty(0), np.empty(0, dtype=int)
    left, right = nonzero[change], nonzero[change + 1]
    direction = sign[right].astype(int)
    roots = nodes[left + 1]  # f = level on the nodes between: the first of them
    gap = right == left + 1  # a sign change between two adjacent nodes, inside one piece
    i = piece[left[gap]]
    roots[gap] = breaks[i] + _piece_roots(shifted[:, i], nodes[left[gap]] - breaks[i],
                                          nodes[right[gap]] - breaks[i])
    eps = 1e-9 * (breaks[-1] - breaks[0])
    inside = (roots > breaks[0] + eps) & (roots < breaks[-1] - eps)
    return roots[inside], direction[inside]


def _local(c, t):
    """sum_j c[j] t^(k - j): each column of ``c`` the polynomial of one piece, at local t."""
    y = c[0]
    for row in c[1:]:
        y = y * t + row
    return y


def _piece_roots(c, lo, hi):
    """The root in [lo, hi] of each piece polynomial (columns of ``c``, local t) that changes
    sign once there: closed form for a line (-c1/c0) and a quadratic (the stable pair
    q = -(b + sgn(b) sqrt(b^2 - 4ac))/2, t = q/a or c/q), else (cubics, and a sign change that
    is a jump at a break) the bracketed root finder."""
    t = np.full(lo.shape, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        if c.shape[0] == 2:
            t = -c[1] / c[0]
        elif c.shape[0] == 3:
            a, b, cc = c
            q = -0.5 * (b + np.copysign(np.sqrt(np.maximum(b * b - 4 * a * cc, 0.0)), b))
            t1, t2 = q / a, cc / q
            t = np.where((t1 >= lo) & (t1 <= hi), t1, t2)
    bad = ~((t >= lo) & (t <= hi))
    if np.any(bad):
        cb = c[:, bad]
        t[bad] = find_root(lambda x: _local(cb, x), lo[bad], hi[bad])
    return t
