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

from ..numerics import find_root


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


def crossings(breaks, coeffs, level=0.0, turns=None):
    """Interior points where f crosses ``level`` with a change of sign, sorted, and their
    directions (+1 upward, -1 downward). Touching the level without crossing it is not a
    crossing; where f equals the level on a stretch of nodes, the crossing is the first of
    them; crossings within 1e-9 of the range of either end are left out. ``turns``: the
    :func:`turns` of f if they are known (several levels of one f)."""
    roots, direction, _ = _crossings(breaks, coeffs, level, turns)
    return roots, direction


def turns(breaks, coeffs):
    """The sign changes of f' (the extrema of f): (points, directions of f', pieces)."""
    return _crossings(breaks, derivative(coeffs), 0.0)


def _crossings(breaks, coeffs, level, known_turns=None):
    """:func:`crossings` with the piece of each root. Nodes: each piece's start and the
    turns of f inside it (local t = x - b_i), merged in order, so that every node's piece is
    known without a search."""
    n = breaks.size - 1
    piece, t = np.arange(n), np.zeros(n)
    if coeffs.shape[0] > 2:  # split the pieces where f' changes sign: f is monotone between
        at, _, piece_of = turns(breaks, coeffs) if known_turns is None else known_turns
        is_turn = np.zeros(n + at.size, bool)  # merge: piece i's start, then its turns
        is_turn[np.arange(at.size) + piece_of + 1] = True
        piece, t = np.empty(n + at.size, int), np.empty(n + at.size)
        piece[~is_turn], t[~is_turn] = np.arange(n), 0.0
        piece[is_turn], t[is_turn] = piece_of, at - breaks[piece_of]
    piece, t = np.append(piece, n - 1), np.append(t, breaks[-1] - breaks[-2])  # the end
    shifted = coeffs.copy()
    shifted[-1] = shifted[-1] - level
    sign = np.sign(_local(shifted[:, piece], t))
    nonzero = np.flatnonzero(sign) if not sign.all() else np.arange(sign.size)
    signs = sign[nonzero]
    change = np.flatnonzero(signs[:-1] != signs[1:])
    if not change.size:
        return np.empty(0), np.empty(0, dtype=int), np.empty(0, dtype=int)
    left, right = nonzero[change], nonzero[change + 1]
    direction = sign[right].astype(int)
    root_piece, root_t = piece[left + 1], t[left + 1]  # f = level on the nodes between
    gap = right == left + 1  # a sign change between two adjacent nodes, inside one piece
    i = piece[left[gap]]
    root_piece[gap] = i
    root_t[gap] = _piece_roots(shifted[:, i], t[left[gap]],
                               np.where(piece[right[gap]] == i, t[right[gap]],
                                        breaks[i + 1] - breaks[i]))
    roots = breaks[root_piece] + root_t
    eps = 1e-9 * (breaks[-1] - breaks[0])
    inside = (roots > breaks[0] + eps) & (roots < breaks[-1] - eps)
    return roots[inside], direction[inside], root_piece[inside]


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
