"""From a table of P-V points to a piecewise cubic: noise estimate and choice of interpolant.

Users' tables come from FE exports and spreadsheets: rounded to a few digits, or noisy. A C2
spline through such points invents extrema between nearly equal values, and an invented peak
moves every snap prediction. So the table's noise level is estimated from the data itself, and
an extremum is taken for noise when its prominence (the smaller pressure difference to its
neighbouring extrema) is below ``NOISE_FACTOR`` times that level.

Interpolations (all give P as a piecewise cubic, with P' and E = int P exact):

- ``cubic``: the C2 cubic spline through every point (exact on clean tables);
- ``pchip``: the shape-preserving C1 Hermite cubic (no overshoot between points);
- ``smoothing``: the cubic smoothing spline minimising
      sum_i w_i (P_i - s(dV_i))^2 + lam * int s''^2 d(dV/dV_max),
  pinned to s(0) = 0; with no ``lam`` given, the smallest lam (bisection in log lam) that
  leaves no extremum smaller than the noise. Tables longer than ``SMOOTHING_POINTS`` are first
  averaged in bins of equal count (weights = counts), which changes no smooth curve visibly;
- ``auto`` (the default): ``cubic`` where the table is clean (no spurious extremum), else
  ``smoothing``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import ppoly

INTERPOLATIONS = ("auto", "cubic", "pchip", "smoothing")
NOISE_FACTOR = 4.0  # extrema less prominent than 4 noise levels are taken for noise
SMOOTHING_POINTS = 5_000  # longer tables are bin-averaged before smoothing


@dataclass(frozen=True)
class Interpolant:
    """A piecewise cubic P(dV): ``breaks`` [m^3], ``coeffs`` (4, n) [Pa/m^(3k)], the
    ``method`` used (``cubic``, ``pchip`` or ``smoothing``) and the table's ``noise`` [Pa]."""

    breaks: np.ndarray
    coeffs: np.ndarray
    method: str
    noise: float

    def spurious_extrema(self):
        """Volumes [m^3] of the extrema less prominent than NOISE_FACTOR * noise."""
        return spurious_extrema(self.breaks, self.coeffs, NOISE_FACTOR * self.noise)


def table_noise(dv, p) -> float:
    """Noise level of a table [Pa], from the data alone.

    Each interior point is predicted by the cubic through its two neighbours on either side;
    for a smooth law the residual r_i is the O(h^4) truncation error, for a noisy or rounded
    table it is dominated by the noise: r_i / sqrt(1 + sum w^2) has the standard deviation
    sigma of the noise (w: the four Lagrange weights). The level is the 90 % quantile of
    |r_i| / sqrt(1 + sum w^2), divided by 1.645: sigma for Gaussian noise, insensitive to the
    truncation error at a few sharp features, and on the safe side for rounding, whose step
    grows with |P|. Tables of fewer than 5 points: 0.
    """
    if dv.size < 5:
        return 0.0
    i = np.arange(2, dv.size - 2)
    xs = np.stack([dv[i - 2], dv[i - 1], dv[i + 1], dv[i + 2]])
    weights = np.ones_like(xs)
    for a in range(4):
        for b in range(4):
            if a != b:
                weights[a] *= (dv[i] - xs[b]) / (xs[a] - xs[b])
    neighbours = np.stack([p[i - 2], p[i - 1], p[i + 1], p[i + 2]])
    r = (p[i] - np.sum(weights * neighbours, axis=0)) / np.sqrt(1 + np.sum(weights**2, axis=0))
    return float(np.quantile(np.abs(r), 0.9) / 1.645)


def spurious_extrema(breaks, coeffs, threshold):
    """Volumes [m^3] of the interior extrema of the piecewise cubic whose prominence (the
    smaller |P| difference to a neighbouring extremum) is below ``threshold``. A table end is
    no extremum: a law may end just past a real valley, so the rise from the last extremum to
    the end does not count."""
    turns, _ = ppoly.crossings(breaks, ppoly.derivative(coeffs))
    if turns.size < 2 or threshold <= 0:
        return np.empty(0)
    steps = np.abs(np.diff(ppoly.evaluate(breaks, coeffs, turns)))
    prominence = np.minimum(np.append(steps, np.inf), np.insert(steps, 0, np.inf))
    return turns[prominence < threshold]


def interpolate(dv, p, interpolation="auto", lam=None) -> Interpolant:
    """The :class:`Interpolant` of a validated table (dV [m^3] from 0, P [Pa])."""
    from scipy.interpolate import CubicSpline, PchipInterpolator

    noise = table_noise(dv, p)
    if interpolation in ("auto", "cubic"):
        poly = CubicSpline(dv, p)
        cubic = Interpolant(poly.x, poly.c, "cubic", noise)
        if interpolation == "cubic" or not cubic.spurious_extrema().size:
            return cubic
    elif interpolation == "pchip":
        poly = PchipInterpolator(dv, p)
        return Interpolant(poly.x, poly.c, "pchip", noise)
    breaks, coeffs = _smoothing_spline(dv, p, lam, NOISE_FACTOR * noise)
    return Interpolant(breaks, coeffs, "smoothing", noise)


def _smoothing_spline(dv, p, lam, threshold):
    """(breaks, coeffs) of the smoothing spline pinned at (0, 0); lam=None: the smallest penalty
    that leaves no extremum less prominent than ``threshold``."""
    x, y, w = _binned(dv, p)
    scale = dv[-1]

    def fit(log_lam):
        from scipy.interpolate import PPoly, make_smoothing_spline

        spline = make_smoothing_spline(x / scale, y, w=w, lam=10.0**log_lam)
        poly = PPoly.from_spline(spline)
        keep = np.flatnonzero(np.diff(poly.x) > 0)  # drop the repeated boundary knots
        breaks = np.append(poly.x[keep], poly.x[keep[-1] + 1]) * scale
        coeffs = poly.c[:, keep] / scale ** np.arange(3, -1, -1.0)[:, None]
        coeffs[-1] -= ppoly.evaluate(breaks, coeffs, 0.0)  # exactly 0 at 0 (pinned to ~1e-9)
        return breaks, coeffs

    if lam is not None:
        return fit(np.log10(lam))
    lo, hi = -16.0, 4.0  # penalty too small (noise kept) .. large enough (a near-line)
    best = fit(hi)
    while hi - lo > 0.1:
        mid = 0.5 * (lo + hi)
        trial = fit(mid)
        if spurious_extrema(*trial, threshold).size:
            lo = mid
        else:
            hi, best = mid, trial
    return best


def _binned(dv, p):
    """Table points, averaged in bins of equal count beyond SMOOTHING_POINTS, with weights;
    the first point (the origin) is pinned by a weight far above the others'."""
    if dv.size > SMOOTHING_POINTS:
        inner_dv, inner_p = dv[1:-1], p[1:-1]
        starts = np.unique(np.linspace(0, inner_dv.size, SMOOTHING_POINTS - 1).astype(int))
        counts = np.diff(starts).astype(float)
        x = np.concatenate(([dv[0]], np.add.reduceat(inner_dv, starts[:-1]) / counts, [dv[-1]]))
        y = np.concatenate(([p[0]], np.add.reduceat(inner_p, starts[:-1]) / counts, [p[-1]]))
        w = np.concatenate(([1.0], counts, [1.0]))
    else:
        x, y, w = dv, p, np.ones(dv.size)
    w = w.copy()
    w[0] = 1e6 * w.sum()
    return x, y, w
