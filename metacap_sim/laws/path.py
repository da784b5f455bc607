"""Equilibrium paths that fold in volume and the volume-controlled laws they imply.

A P-V *law* (:class:`~metacap_sim.laws.pvlaw.PVLaw`) needs dV strictly increasing. A cap's
equilibrium *path* does not: a thin cap's path turns back in volume (a volume fold) after its
pressure peak and turns forward again later (Fig. 1e inset of the paper), and so do Abaqus Riks
outputs. :class:`FoldingPath` holds such a path, (dV [m^3], P [Pa] gauge) in path order.

Parameter and interpolant
-------------------------
The path is parametrised by its scaled arc length s (the chord length of the polyline in the
plane (dV / max|dV|, P / max|P|), so s is dimensionless and does not depend on the units);
dV(s) and P(s) are each interpolated in s by a C2 cubic spline (``"cubic"``, not-a-knot ends),
the shape-preserving PCHIP (``"pchip"``: no overshoot, extrema only at the points) or the
polyline (``"linear"``). The default ``"auto"`` takes the spline unless it has another number of
volume folds than the points themselves (a coarse table whose spline overshoots in dV near a
sharp turn or an end invents a fold), and then PCHIP. Volume folds are the extrema of dV(s)
(roots of dV'(s), exact for the interpolant). The strain energy along the path

    E(s) = integral_0^s P(s') dV'(s') ds'                                     [J]

is the exact integral of the path's own interpolant (3-point Gauss-Legendre per piece, exact
for the degree-5 integrand of the cubics; with ``"linear"`` this is the trapezoid rule). Along a
true equilibrium path dU = P dV, so E(s) is the cap's strain energy, through the folds too.

Volume-controlled laws (``inflation_law``, ``deflation_law``)
------------------------------------------------------------
Under volume control the cap follows the path while dV increases. At a volume fold (dV reaches
a local maximum d) no neighbouring equilibrium has a larger volume: the cap jumps, at the fixed
volume d, to the first later point of the path where dV crosses d going up again, and follows
the path on from there (to the next fold, and so on). If the path never comes back to d, the
inflation law ends at the fold. Deflation is the same from the end of the path backwards: dV
decreases along the path read backwards until a local minimum of dV, where the cap jumps at
fixed dV to the first earlier point with that dV (dV crossing it going up in path order), down
to the undeformed state. If the path ends while dV decreases, deflation starts from the last
volume maximum (the state a volume-controlled inflation reaches last on that branch).
Both laws are single-valued with dV strictly increasing, so they are ordinary PVLaws; they
agree with the path away from the folds and differ between the folds (the hysteresis loop).

A jump is a step of P at fixed dV, which a continuous interpolant cannot hold: it is tabulated
as the fold point (exact) and the landing point moved by ``jump_width`` (default 1e-6 of the
dV span) in the direction of travel, and a law with jumps is interpolated by PCHIP by default
(a C2 spline through a near-step rings, inventing peaks and valleys beside it). On a path that
never folds, ``inflation_law()`` is exactly ``PVLaw.from_arrays(dv, p)``.

The algebraic snap of a chamber on such a path is :mod:`metacap_sim.levels.path_snap`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import ppoly
from ..errors import PVLawError
from .pvlaw import PVLaw, check_magnitudes, checked_points

__all__ = ["Fold", "FoldingPath"]

PATH_INTERPOLATIONS = ("auto", "cubic", "pchip", "linear")
_GL_X = np.array([0.5 - 0.5 * np.sqrt(0.6), 0.5, 0.5 + 0.5 * np.sqrt(0.6)])
_GL_W = np.array([5.0, 8.0, 5.0]) / 18.0


class Fold(NamedTuple):
    """A volume fold: path parameter ``s``, ``dv`` [m^3], ``p`` [Pa], ``kind`` ("max": dV
    turns back, "min": dV turns forward again)."""

    s: float
    dv: float
    p: float
    kind: str


class FoldingPath:
    """A validated equilibrium path (dV [m^3], P [Pa] gauge) in path order; dV need not be
    monotone. See the module docstring for the parameter, the interpolant and the laws.

    Checks: at least 4 points, all finite, starts at dV = 0 (within 1e-9 of max|dV|) and
    |P(0)| <= ``p0_tol`` (default 1e-4 max|P|; ``shift_pressure=True`` subtracts P(0)),
    dV >= 0 all along, the path starts by inflating (dV[1] > 0); exact consecutive duplicate
    points are dropped with a warning (as by the law loader), so no two neighbours coincide.
    ``source``/``lines`` (file and 1-based line of each point) go into messages.
    """

    LAW = PVLaw  # the class of the laws it implies; its KIND words the messages

    def __init__(self, dv, p, *, name="path", metadata=None, interpolation="auto",
                 source=None, lines=None, p0_tol=None, shift_pressure=False):
        kind = self.LAW.KIND
        x, xu, y, yu = kind.x, kind.x_si, kind.y, kind.y_si
        what, smallest, rising, _ = kind.path_words
        where = source or name
        if interpolation not in PATH_INTERPOLATIONS:
            raise PVLawError(f"{where}: path interpolation '{interpolation}' is not one of "
                             f"{', '.join(PATH_INTERPOLATIONS)}")
        dv, p, lines, at = checked_points(dv, p, where, source, lines, "point", kind)
        if dv.size < 4:
            raise PVLawError(f"{where}: {dv.size} points; a path needs at least 4")
        check_magnitudes(where, dv, p, "path", kind)
        span = np.max(np.abs(dv))
        if abs(dv[0]) > 1e-9 * span:
            raise PVLawError(f"{at(0)}: the path starts at {x} = {dv[0]:.6g} {xu}; it must "
                             "start at 0 (the undeformed state)")
        dv[0] = 0.0
        low = np.flatnonzero(dv < -1e-9 * span)
        if low.size:
            raise PVLawError(f"{at(low[0])}: {x} = {dv[low[0]]:.6g} {xu} < 0; a path's {what} "
                             f"stays >= 0 (the undeformed state is its smallest {smallest})")
        if dv[1] <= 0:
            raise PVLawError(f"{at(1)}: {x} = {dv[1]:.6g} {xu} after 0; a path must start by "
                             f"{rising} ({x} rising from 0)")
        top = np.max(np.abs(p))
        if not top > 0:
            raise PVLawError(f"{where}: every {kind.y_word} is zero")
        tol = 1e-4 * top if p0_tol is None else float(p0_tol)
        if shift_pressure:
            p = p - p[0]
        elif abs(p[0]) > tol:
            raise PVLawError(f"{at(0)}: {y}(0) = {p[0]:.6g} {yu}; a path must start at zero "
                             f"{kind.zero} (|{y}(0)| <= {tol:.3g} {yu}), or pass "
                             f"{kind.options[1]}=True")
        self.name = name
        self.metadata = dict(metadata or {})
        if source:
            self.metadata.setdefault("file", str(source))
        self.dv, self.p, self.lines = dv, p, lines
        self._scale = (span, top)
        step = np.hypot(np.diff(dv) / span, np.diff(p) / top)
        self.s = np.concatenate(([0.0], np.cumsum(step)))
        self.requested_interpolation = interpolation
        data_folds = _vertex_folds(dv)[0].size
        for method in (("cubic", "pchip") if interpolation == "auto" else (interpolation,)):
            self._build(method, step)
            if method != "cubic" or interpolation == "cubic" or len(self.folds) == data_folds:
                break

    def _build(self, method, step):
        """The interpolant (PPoly coefficients of dV(s), P(s)), energies and folds."""
        from scipy.interpolate import CubicSpline, PchipInterpolator

        dv, p = self.dv, self.p
        if method == "linear":
            self._cdv = np.vstack((np.diff(dv) / step, dv[:-1]))
            self._cp = np.vstack((np.diff(p) / step, p[:-1]))
        else:
            kind = CubicSpline if method == "cubic" else PchipInterpolator
            self._cdv, self._cp = kind(self.s, dv).c, kind(self.s, p).c
        self.interpolation = method
        self._ddv, self._dp = ppoly.derivative(self._cdv), ppoly.derivative(self._cp)
        h = np.diff(self.s)
        self.energy = np.concatenate(([0.0], np.cumsum(self._piece_energy(
            np.arange(h.size), h))))
        self.folds = self._find_folds()

    @classmethod
    def from_cap(cls, cap, name="cap", **options):
        """The path of a :class:`metacap_sim.laws.shell.CapPath` (every point along its arc)."""
        return cls(cap.dv, cap.p, name=name, metadata=cap.metadata, p0_tol=float("inf"),
                   **options)

    # ------------------------------------------------------------------ evaluation
    @property
    def length(self) -> float:
        """The path parameter at its end (scaled arc length, dimensionless)."""
        return float(self.s[-1])

    def _check(self, s):
        s = np.asarray(s, dtype=float)
        pad = 1e-12 * self.length
        if np.any((s < -pad) | (s > self.length + pad) | np.isnan(s)):
            bad = float(s[(s < -pad) | (s > self.length + pad) | np.isnan(s)].flat[0])
            raise PVLawError(f"path '{self.name}': s = {bad:.6g} is outside [0, "
                             f"{self.length:.6g}]")
        return np.clip(s, 0.0, self.length)

    def volume(self, s):
        """dV(s) [m^3] of the interpolant."""
        return ppoly.evaluate(self.s, self._cdv, self._check(s))

    def pressure(self, s):
        """P(s) [Pa] of the interpolant."""
        return ppoly.evaluate(self.s, self._cp, self._check(s))

    def state(self, s):
        """(dV, P, dV/ds, dP/ds) at path parameter(s) ``s``."""
        s = self._check(s)
        return tuple(ppoly.evaluate(self.s, c, s)
                     for c in (self._cdv, self._cp, self._ddv, self._dp))

    def strain_energy(self, s):
        """E(s) = integral_0^s P dV along the path [J] (exact for the interpolant)."""
        s = self._check(s)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, self.s.size - 2)
        return self.energy[i] + self._piece_energy(i, s - self.s[i])

    def _piece_energy(self, i, t):
        """integral_0^t P dV'(s) ds on piece i (t = s - s_i), by 3-point Gauss-Legendre."""
        t = np.asarray(t, dtype=float)
        total = np.zeros(np.broadcast(i, t).shape)
        for x, w in zip(_GL_X, _GL_W):
            tau = x * t
            total = total + w * _horner(self._cp, i, tau) * _horner(self._ddv, i, tau)
        return total * t

    def _grid(self):
        """The scan grid of the snap: the knots and 3 points inside each piece."""
        return _refine(self.s)

    # ------------------------------------------------------------------ folds
    def _find_folds(self):
        if self.interpolation == "linear":
            k, kinds = _vertex_folds(self.dv)
            s_f = self.s[k]
        else:
            roots, direction = ppoly.crossings(self.s, self._ddv)
            s_f, kinds = roots, np.where(direction < 0, "max", "min")
        return [Fold(float(a), float(self.volume(a)), float(self.pressure(a)), str(kind))
                for a, kind in zip(s_f, kinds)]

    @property
    def volume_folds(self):
        """[(dV [m^3], P [Pa])] where dV has a local maximum or minimum along the path, in
        path order (empty when the path never turns back in volume); :attr:`folds` says which
        (and where in s)."""
        return [(f.dv, f.p) for f in self.folds]

    def _crossing(self, level, after=None, before=None):
        """The first s > ``after`` (or the last s < ``before``) where dV crosses ``level``
        going up in path order; None if there is none."""
        roots, direction = ppoly.crossings(self.s, self._cdv, level)
        up = roots[direction > 0]
        eps = 1e-12 * self.length
        if after is not None:
            up = up[up > after + eps]
            return float(up[0]) if up.size else None
        up = up[up < before - eps]
        return float(up[-1]) if up.size else None

    # ------------------------------------------------------------------ laws
    def _branch(self, direction, jump_width):
        """(dV, P, jumps) of the volume-controlled branch, in increasing dV."""
        width = jump_width * float(np.max(self.dv))
        maxima = [f.s for f in self.folds if f.kind == "max"]
        minima = [f.s for f in self.folds if f.kind == "min"]
        pieces, jumps = [], []  # pieces: (s_start, s_end) in the direction of travel
        if direction > 0:
            start = 0.0
            while True:
                fold = next((m for m in maxima if m > start), None)
                if fold is None:
                    pieces.append((start, self.length))
                    break
                pieces.append((start, fold))
                level = float(self.volume(fold))
                nxt = self._crossing(level, after=fold)
                if nxt is None:
                    break
                moved = self._crossing(level + width, after=fold)
                nxt_fold = next((m for m in maxima if m > nxt), self.length)
                if moved is None or moved >= nxt_fold:
                    moved = nxt
                jumps.append((level, float(self.pressure(fold)), float(self.pressure(nxt))))
                start = moved
        else:
            start = self.length
            if self.state(start)[2] < 0 and maxima:  # ends while dV falls
                start = maxima[-1]
            while True:
                fold = next((m for m in reversed(minima) if m < start), None)
                if fold is None:
                    pieces.append((start, 0.0))
                    break
                pieces.append((start, fold))
                level = float(self.volume(fold))
                nxt = self._crossing(level, before=fold)
                if nxt is None:
                    break
                moved = self._crossing(level - width, before=fold)
                nxt_fold = next((m for m in reversed(minima) if m < nxt), 0.0)
                if moved is None or moved <= nxt_fold:
                    moved = nxt
                jumps.append((level, float(self.pressure(fold)), float(self.pressure(nxt))))
                start = moved
        dv_parts, p_parts = [], []
        for a, b in pieces:
            lo, hi = min(a, b), max(a, b)
            inner = self.s[(self.s > lo) & (self.s < hi)]
            s = np.concatenate(([lo], inner, [hi]))
            v = self.volume(s)
            keep = np.ones(s.size, bool)  # drop knots that rounding puts out of order
            keep[1:-1] = (v[1:-1] > v[0]) & (v[1:-1] < v[-1])
            s, v = s[keep], v[keep]
            dv_parts.append(v)
            p_parts.append(self.pressure(s))
        if direction < 0:
            dv_parts, p_parts = dv_parts[::-1], p_parts[::-1]
        dv, p = np.concatenate(dv_parts), np.concatenate(p_parts)
        keep = np.concatenate(([True], np.diff(dv) > 0))
        return dv[keep], p[keep], jumps

    def _law(self, direction, name, jump_width, options):
        kind = self.LAW.KIND
        if not self.folds:
            dv, p, jumps = self.dv, self.p, []
        else:
            dv, p, jumps = self._branch(direction, jump_width)
        way = "inflation" if direction > 0 else "deflation"
        xu = kind.x_si.replace("^", "")
        meta = dict(self.metadata)
        meta["law"] = f"{kind.path_words[3]} {way} of path '{self.name}'" + (
            f" (jumps at fixed {kind.x} at " + "; ".join(
                f"{v:.6g} {xu} {a:.6g} -> {b:.6g} {kind.y_si}" for v, a, b in jumps) + ")"
            if jumps else "")
        if jumps:
            options.setdefault("interpolation", "pchip")
        options.setdefault(kind.options[0], float("inf"))  # the path was validated
        return self.LAW.from_arrays(dv, p, name=name or self.name, metadata=meta, **options)

    def inflation_law(self, name=None, *, jump_width=1e-6, **options):
        """The volume-controlled inflation law as a :class:`PVLaw`: the path while dV
        increases, a jump at fixed dV at each volume maximum to the first later point with
        that dV (module docstring). ``jump_width``: the step's width relative to the dV span;
        other options (``interpolation``, default ``pchip`` when there are jumps, else
        ``auto``; ``extrapolate``) go to :meth:`PVLaw.from_arrays`."""
        return self._law(+1, name, jump_width, options)

    def deflation_law(self, name=None, *, jump_width=1e-6, **options):
        """The volume-controlled deflation law (from the end of the path backwards, jumping at
        each volume minimum to the first earlier point with that dV) as a :class:`PVLaw`."""
        return self._law(-1, name, jump_width, options)

    def __repr__(self):
        kind = self.LAW.KIND
        unit, f = kind.shown
        return (f"{type(self).__name__}('{self.name}', {self.dv.size} points, {kind.x} up to "
                f"{np.max(self.dv) * f:.4g} {unit}, {len(self.folds)} "
                f"{kind.path_words[1]} fold(s), "
                f"{self.interpolation})")


def _vertex_folds(dv):
    """(indices, kinds) of the points of a polyline where dV turns (zero steps skipped)."""
    step = np.diff(dv)
    nz = np.flatnonzero(step != 0)
    sign = np.sign(step[nz])
    turn = np.flatnonzero(sign[:-1] * sign[1:] < 0)
    return nz[turn] + 1, np.where(sign[turn] > 0, "max", "min")


def _horner(coeffs, i, t):
    y = coeffs[0, i]
    for row in coeffs[1:]:
        y = y * t + row[i]
    return y


class _LawCurve:
    """A PVLaw read as a path with s = dV (its own interpolant, so results are the law's)."""

    def __init__(self, law):
        self.name, self.law = law.name, law
        self.length = law.dv_max

    def state(self, s):
        s = np.asarray(s, dtype=float)
        p, slope = self.law.pressure_and_stiffness(s)
        return s, p, np.ones_like(s), slope

    def strain_energy(self, s):
        return self.law.energy(s)

    def _grid(self):
        return _refine(self.law.breaks)


def _refine(knots, sub=4):
    """The knots with ``sub - 1`` equally spaced points inside each interval."""
    t = np.arange(sub) / sub
    inner = (knots[:-1, None] + np.diff(knots)[:, None] * t[None, :]).ravel()
    return np.append(inner, knots[-1])
