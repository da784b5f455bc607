"""Small vectorised numerical helpers shared by the quasi-static models."""

import numpy as np


def law_grid(law, lo, hi, minimum=400):
    """The law's break points in [lo, hi] [m^3]; a uniform grid of ``minimum`` points is added
    when the table has fewer break points than that in the interval."""
    pts = law.breaks[(law.breaks > lo) & (law.breaks < hi)]
    extra = np.linspace(lo, hi, minimum) if pts.size < minimum else []
    return np.unique(np.concatenate(([lo, hi], pts, extra)))


def bisect(f, lo, hi, iterations=60):
    """Vectorised bisection of f on brackets [lo, hi] with sign(f(lo)) != sign(f(hi))."""
    f_lo = f(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        f_mid = f(mid)
        same = np.sign(f_mid) == np.sign(f_lo)
        lo, f_lo = np.where(same, mid, lo), np.where(same, f_mid, f_lo)
        hi = np.where(same, hi, mid)
    return 0.5 * (lo + hi)
