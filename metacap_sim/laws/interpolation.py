"""From a table of P-V points to a piecewise cubic: noise estimate and choice of interpolant.

Users' tables come from FE exports and spreadsheets: rounded to a few digits, or noisy. A C2
spline through such points invents extrema between nearly equal values, and an invented peak
moves every snap prediction. So the table's noise level is estimated from the data itself, and
an extremum is taken for noise when its prominence (the smaller pressure difference to its
neighbouring extrema) is below ``NOISE_FACTOR`` times that level.

Interpolations (all give P as a piecewise cubic, with P' and E = int P exact):

- ``cubic``: the C2 cubic spline through every point (exact on clean tables);
- ``pchip``: the shape-preserving C1 Hermite cubic (no overshoot between points);
- ``smoothing``: the cubic smoothing spline (:func:`smoothing_spline`) minimising
      sum_i w_i (P_i - s(dV_i))^2 + lam * int s''^2 d(dV/dV_max),
  pinned to s(0) = 0; with no ``lam`` given, the smallest lam (bisection in log lam) that
  leaves no extremum smaller than the noise. Tables longer than ``SMOOTHING_POINTS`` are first
  averaged in bins of equal count (weights = counts), which changes no smooth curve visibly;
- ``auto`` (the default): ``cubic`` where the table is clean (no spurious extremum), else
  ``smoothing``.

A table of fewer than ``MIN_NOISE_ROWS`` rows is too short to tell noise from shape (see
:func:`table_noise`): its noise is not estimated (``None``), and ``auto`` keeps the exact
``cubic`` through every point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import ppoly

INTERPOLATIONS = ("auto", "cubic", "pchip", "smoothing")
NOISE_FACTOR = 4.0  # extrema less prominent than 4 noise levels are taken for noise
SMOOTHING_POINTS = 5_000  # longer tables are bin-averaged before smoothing
# the noise estimate's 90 % quantile sets aside the largest tenth of the residuals; one sharp
# real feature (a peak, a kink) spoils the residuals of the five points whose stencils reach
# over it, so the quantile measures noise, not shape, from 50 residuals on: 54 rows
MIN_NOISE_ROWS = 54
TIES = 0.1  # a table with more repeated pressures than this is rounded finer than its rows


@dataclass(frozen=True)
class Interpolant:
    """A piecewise cubic P(dV): ``breaks`` [m^3], ``coeffs`` (4, n) [Pa/m^(3k)], the
    ``method`` used (``cubic``, ``pchip`` or ``smoothing``) and the table's ``noise`` [Pa]
    (None: too few rows to estimate it)."""

    breaks: np.ndarray
    coeffs: np.ndarray
    method: str
    noise: float | None

    def spurious_extrema(self):
        """Volumes [m^3] of the extrema less prominent than NOISE_FACTOR * noise (none when the
        noise is unknown)."""
        return spurious_extrema(self.breaks, self.coeffs, NOISE_FACTOR * (self.noise or 0.0))


def table_noise(dv, p) -> float | None:
    """Noise level of a table [Pa], from the data alone; None below MIN_NOISE_ROWS rows.

    Each interior point is predicted by the cubic through its two neighbours on either side;
    for a smooth law the residual r_i is the O(h^4) truncation error, for a noisy or rounded
    table it is dominated by the noise: r_i / sqrt(1 + sum w^2) has the standard deviation
    sigma of the noise (w: the four Lagrange weights). The level is the 90 % quantile of
    |r_i| / sqrt(1 + sum w^2), divided by 1.645: sigma for Gaussian noise, insensitive to the
    truncation error at a few sharp features, and on the safe side for rounding, whose step
    grows with |P|.

    A table rounded more coarsely than its pressure changes from row to row is a staircase:
    its runs of equal values predict each other exactly, and the rounding error shows only
    between rows further apart than one rounding step. So while more than ``TIES`` of the
    consecutive pressures are equal, every second row is dropped (keeping MIN_NOISE_ROWS).
    """
    if dv.size < MIN_NOISE_ROWS:
        return None
    while dv.size >= 2 * MIN_NOISE_ROWS and np.mean(np.diff(p) == 0) > TIES:
        dv, p = dv[::2], p[::2]
    n = dv.size
    around = [slice(k, n - 4 + k) for k in (0, 1, 3, 4)]  # two neighbours on either side
    x, y = dv[2:-2], p[2:-2]
    d = [dv[s] - x for s in around]  # the neighbours' offsets, never zero
    every = d[0] * d[1] * d[2] * d[3]
    # Lagrange weight of neighbour a at x: prod_(b != a) (x - x_b) / (x_a - x_b)
    weights = []
    for a in range(4):
        den = np.ones_like(x)
        for b in range(4):
            if b != a:
                den *= d[a] - d[b]
        weights.append(-every / (d[a] * den))
    predicted = sum(w * p[s] for w, s in zip(weights, around))
    r = (y - predicted) / np.sqrt(1 + sum(w * w for w in weights))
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
    if interpolation == "smoothing" and lam is None and noise is None:
        interpolation = "cubic"  # nothing to smooth to; pvlaw warns
    if interpolation in ("auto", "cubic"):
        poly = CubicSpline(dv, p)
        cubic = Interpolant(poly.x, poly.c, "cubic", noise)
        if interpolation == "cubic" or not cubic.spurious_extrema().size:
            return cubic
    elif interpolation == "pchip":
        poly = PchipInterpolator(dv, p)
        return Interpolant(poly.x, poly.c, "pchip", noise)
    breaks, coeffs = _smoothing_spline(dv, p, lam, NOISE_FACTOR * (noise or 0.0))
    return Interpolant(breaks, coeffs, "smoothing", noise)


def _smoothing_spline(dv, p, lam, threshold):
    """(breaks, coeffs) of the smoothing spline pinned at (0, 0); lam=None: the smallest penalty
    that leaves no extremum less prominent than ``threshold``."""
    x, y, w = _binned(dv, p)
    scale = dv[-1]

    def fit(log_lam):
        breaks, coeffs = smoothing_spline(x / scale, y, w, 10.0**log_lam)
        breaks = breaks * scale
        coeffs = coeffs / scale ** np.arange(3, -1, -1.0)[:, None]
        coeffs[-1] -= coeffs[-1, 0]  # exactly 0 at 0 (pinned to ~1e-9)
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


def smoothing_spline(x, y, w, lam):
    """(breaks, coeffs) of the cubic smoothing spline s minimising
        sum_i w_i (y_i - s(x_i))^2 + lam * int s''(x)^2 dx
    (natural: s'' = 0 at both ends), by Reinsch's algorithm (Green & Silverman 1994, ch. 2):
    with h_i = x_i+1 - x_i, Q the (n, n - 2) second-difference matrix (1/h_i-1, -1/h_i-1 - 1/h_i,
    1/h_i) and R the (n - 2) tridiagonal ((h_i-1 + h_i)/3, h_i/6), the interior second
    derivatives solve the pentadiagonal system (R + lam Q^T W^-1 Q) gamma = Q^T y, and the
    values are s(x_i) = y - lam W^-1 Q gamma. The same spline as SciPy's
    ``make_smoothing_spline``, in O(n) without its per-point Python loop."""
    from scipy.linalg import solveh_banded

    h = np.diff(x)
    u = 1.0 / h
    d = 1.0 / w
    a, b, c = u[:-1], -(u[:-1] + u[1:]), u[1:]  # the rows of Q^T
    band = np.zeros((3, x.size - 2))  # upper form: band[2] diagonal, band[1], band[0] above
    band[2] = (h[:-1] + h[1:]) / 3 + lam * (a**2 * d[:-2] + b**2 * d[1:-1] + c**2 * d[2:])
    band[1, 1:] = h[1:-1] / 6 + lam * (b[:-1] * a[1:] * d[1:-2] + c[:-1] * b[1:] * d[2:-1])
    band[0, 2:] = lam * c[:-2] * a[2:] * d[2:-2]
    gamma = solveh_banded(band, np.diff(np.diff(y) * u))
    q_gamma = np.zeros(x.size)  # Q gamma
    q_gamma[:-2] += a * gamma
    q_gamma[1:-1] += b * gamma
    q_gamma[2:] += c * gamma
    g = y - lam * d * q_gamma
    second = np.concatenate(([0.0], gamma, [0.0]))
    coeffs = np.stack([np.diff(second) / (6 * h), second[:-1] / 2,
                       np.diff(g) * u - h * (2 * second[:-1] + second[1:]) / 6, g[:-1]])
    return x, coeffs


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
