"""Events of a network run (NumPy only): the hybrid snaps and gate switches at the end of a
solve segment, and the inertial snaps found on the saved steps.

An inertial cap passes its fold without a solver event; its snap is the crossing of the
stability limit x_a upward (``snap``) or of x_b downward (``snap_back``), timed on the
solution's own dense output between two saved steps: the quintic Hermite of (x, dx/dt,
d^2x/dt^2) at both ends, accurate to O(h^6). Its landing is the quasi-static one from the
fold (the equilibrium on the other branch at the content of the fold), the 10-90 % rise time
runs between the limit and that landing, and the overshoot is the largest excursion past the
moving equilibrium x_eq(t) of the landing branch (whose values and rates at the steps give a
cubic Hermite between them).
"""

from __future__ import annotations

import numpy as np


def quintic_hermite(t, x, v, a, k):
    """Coefficients c_0..c_5 (ascending powers of the local time s = (t - t[k-1])/h in
    [0, 1], h = t[k] - t[k-1]) of the quintic Hermite interpolant of (x, dx/dt, d^2x/dt^2) at
    the two ends of the steps k (an index array): rows of shape (6, k.size)."""
    h = t[k] - t[k - 1]
    d = x[k] - x[k - 1]
    d0, d1 = v[k - 1] * h, v[k] * h
    e0, e1 = a[k - 1] * h * h, a[k] * h * h
    return np.array([x[k - 1], d0, 0.5 * e0, 10 * d - 6 * d0 - 4 * d1 - 1.5 * e0 + 0.5 * e1,
                     -15 * d + 8 * d0 + 7 * d1 + 1.5 * e0 - e1,
                     6 * d - 3 * d0 - 3 * d1 - 0.5 * e0 + 0.5 * e1])


def cubic_hermite(t, y, rate, k):
    """Coefficients c_0..c_3 (as :func:`quintic_hermite`) of the cubic Hermite interpolant
    of (y, dy/dt) at the two ends of the steps k: rows of shape (4, k.size)."""
    h = t[k] - t[k - 1]
    d = y[k] - y[k - 1]
    d0, d1 = rate[k - 1] * h, rate[k] * h
    return np.array([y[k - 1], d0, 3 * d - 2 * d0 - d1, -2 * d + d0 + d1])


def hermite_crossings(t, x, v, a, k, level):
    """Times [s] where x(t) crosses ``level`` inside the steps [t[k-1], t[k]] (k an index
    array, the level bracketed by x[k-1], x[k]): roots of the quintic Hermite dense output
    (:func:`quintic_hermite`), by bisection in the local time (60 halvings)."""
    k = np.asarray(k, int)
    t0, t1 = t[k - 1], t[k]
    h = t1 - t0
    c = quintic_hermite(t, x, v, a, k)
    c[0] = c[0] - level

    def poly(s):
        return c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))

    lo, hi = np.zeros(k.size), np.ones(k.size)
    sign = np.where(x[k] >= x[k - 1], 1.0, -1.0)  # orientation of the bracket
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        above = sign * poly(mid) > 0
        lo, hi = np.where(above, lo, mid), np.where(above, mid, hi)
    return np.where(h > 0, t0 + 0.5 * (lo + hi) * h, t1)


def overshoot(t, x, v, a, x_eq, x_eq_rate, sign, t_start, t_stop):
    """max over t in [t_start, t_stop] of sign (x(t) - x_eq(t)) [m^3], 0 if never positive.

    Between steps x(t) is the quintic Hermite dense output and x_eq(t) the cubic Hermite of
    its values and rates, so the difference is a quintic in the local time; its maximum on
    each step's part of the window is at an end or at a real root of its derivative."""
    k = np.flatnonzero((t[1:] > t_start) & (t[:-1] < t_stop) & (t[1:] > t[:-1])) + 1
    if not k.size:
        return 0.0
    c = sign * quintic_hermite(t, x, v, a, k)
    c[:4] -= sign * cubic_hermite(t, x_eq, x_eq_rate, k)
    h = t[k] - t[k - 1]
    s_lo = np.clip((t_start - t[k - 1]) / h, 0.0, 1.0)
    s_hi = np.clip((t_stop - t[k - 1]) / h, 0.0, 1.0)
    poly = np.polynomial.polynomial
    best = 0.0
    for j in range(k.size):
        roots = poly.polyroots(poly.polyder(c[:, j]))
        roots = roots.real[(np.abs(roots.imag) < 1e-12) & (roots.real > s_lo[j])
                           & (roots.real < s_hi[j])]
        best = max(best, float(np.max(poly.polyval(np.r_[s_lo[j], s_hi[j], roots], c[:, j]))))
    return best


def inertial_snaps(steps, fold, element, node):
    """Snaps of one inertial cap on the saved ``steps`` (dict of arrays over the steps:
    ``t`` [s], ``x``, ``v``, ``a`` the cap's volume [m^3], rate and acceleration, ``x_eq``
    and ``x_eq_rate`` (points, 2) the equilibria on branches 0 and 1 and their rates, ``p``
    the node's gauge pressure [Pa]); ``fold``: ``x_a``, ``x_b`` (the stability limits),
    ``landing_up``, ``landing_down`` (the quasi-static landings from them) [m^3].

    Each event: ``t_s`` (the crossing), ``dv_before_m3`` (the limit), ``dv_after_m3`` (the
    landing), ``p_pa``, ``t10_s``/``t90_s``/``duration_s`` (the 10-90 % rise between limit
    and landing) and ``overshoot_m3`` (:func:`overshoot`, from the onset to ten rise times
    after t90)."""
    t, x, v, a = steps["t"], steps["x"], steps["v"], steps["a"]
    events = []
    for level, target, sign, kind, branch in (
            (fold["x_a"], fold["landing_up"], 1.0, "snap", 1),
            (fold["x_b"], fold["landing_down"], -1.0, "snap_back", 0)):
        s = sign * x

        def crossing(value, start, s=s, sign=sign):
            later = np.flatnonzero(s[start:] >= sign * value)
            if not later.size:
                return float("nan")
            j = start + later[0]
            if j == 0:
                return float(t[0])
            return float(hermite_crossings(t, x, v, a, [j], value)[0])

        for k in np.flatnonzero((s[:-1] <= sign * level) & (s[1:] > sign * level)) + 1:
            t_on = crossing(level, k - 1)
            t10 = crossing(level + 0.1 * (target - level), k - 1)
            t90 = crossing(level + 0.9 * (target - level), k - 1)
            past = (overshoot(t, x, v, a, steps["x_eq"][:, branch],
                              steps["x_eq_rate"][:, branch], sign, t_on,
                              t90 + 10 * (t90 - t10)) if np.isfinite(t90) else 0.0)
            events.append({"t_s": t_on, "kind": kind, "element": element, "node": node,
                           "dv_before_m3": float(level), "dv_after_m3": float(target),
                           "p_pa": float(np.interp(t_on, t, steps["p"])),
                           "t10_s": t10, "t90_s": t90, "duration_s": t90 - t10,
                           "overshoot_m3": past})
    return events
