"""Small vectorised numerical helpers shared by the quasi-static models."""

import numpy as np


def law_grid(law, lo, hi, minimum=400):
    """The law's break points in [lo, hi] [m^3]; a uniform grid of ``minimum`` points is added
    when the table has fewer break points than that in the interval."""
    pts = law.breaks[(law.breaks > lo) & (law.breaks < hi)]
    extra = np.linspace(lo, hi, minimum) if pts.size < minimum else []
    return np.unique(np.concatenate(([lo, hi], pts, extra)))


def find_root(f, lo, hi, xtol=1e-15, max_iter=100):
    """Vectorised bracketed root of f on [lo, hi] (f(lo), f(hi) of opposite signs or zero).

    The Illinois variant of regula falsi: superlinear on smooth functions, and the bracket is
    kept, so it never leaves [lo, hi]. Stops when every bracket is narrower than
    ``xtol`` (relative to its position, absolute for brackets at zero) or hits an exact zero.
    """
    a, b = np.array(lo, dtype=float), np.array(hi, dtype=float)
    fa, fb = f(a), f(b)
    for _ in range(max_iter):
        width = np.abs(b - a)
        done = (width <= xtol * np.maximum(np.abs(b), np.abs(a)) + 1e-300) | (fb == 0) | (fa == 0)
        if np.all(done):
            break
        denom = np.where(fb != fa, fb - fa, 1.0)
        c = np.where(fb != fa, b - fb * (b - a) / denom, 0.5 * (a + b))
        c = np.clip(c, np.minimum(a, b), np.maximum(a, b))
        fc = f(c)
        crossed = np.sign(fc) != np.sign(fb)
        a, fa = (np.where(done, a, np.where(crossed, b, a)),
                 np.where(done, fa, np.where(crossed, fb, 0.5 * fa)))
        b, fb = np.where(done, b, c), np.where(done, fb, fc)
    return np.where(fa == 0, a, b)
