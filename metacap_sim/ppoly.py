"""Exact evaluation and level crossings of piecewise polynomials (the interpolants of laws).

A piecewise polynomial of degree k on break points b_0 < ... < b_n (SciPy's PPoly layout) is

    f(x) = sum_j c[j, i] (x - b_i)^(k - j)     on [b_i, b_i+1].

Between consecutive break points and the sign-changing roots of f', f is monotone, so each
sign change of f - level between those nodes brackets exactly one crossing, which a vectorised
bracketed root finder refines to machine precision. Applied recursively (f' is a piecewise
polynomial of degree k - 1, f'' of degree k - 2, ...), every crossing of a cubic is found with
O(n) vectorised work, however long the table: a million pieces take well under a second.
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
    crossing; crossings within 1e-9 of the range of either end are left out."""
    nodes = breaks
    if coeffs.shape[0] > 2:  # split the pieces where f' changes sign: f is monotone between
        turns, _ = crossings(breaks, derivative(coeffs))
        nodes = np.union1d(breaks, turns)

    def f(x):
        return evaluate(breaks, coeffs, x) - level

    sign = np.sign(f(nodes))
    x, sign = nodes[sign != 0], sign[sign != 0]
    change = np.flatnonzero(sign[:-1] != sign[1:])
    if not change.size:
        return np.empty(0), np.empty(0, dtype=int)
    roots = find_root(f, x[change], x[change + 1])
    direction = sign[change + 1].astype(int)
    eps = 1e-9 * (breaks[-1] - breaks[0])
    inside = (roots > breaks[0] + eps) & (roots < breaks[-1] - eps)
    return roots[inside], direction[inside]
