"""Tabulated pressure-volume laws P(dV) of caps and actuators.

A law gives the gauge pressure P [Pa] inside a cap or actuator as a function of its volume
change dV [m^3] from the undeformed state (dV >= 0), as a volume-controlled FE run or a bench
test reports it. The table is validated at load time and interpolated by a piecewise cubic
(see :mod:`metacap_sim.interpolation`: by default the C2 spline where the table is clean and a
smoothing spline where its noise would invent extrema; PCHIP, C2 or smoothing on request), which
also gives

    dP/d(dV)  [Pa/m^3]   and   E(dV) = integral_0^dV P(v) dv  [J]   (exact antiderivative).

Evaluation works on floats and NumPy arrays, and on JAX arrays inside ``jax.jit``.
Outside the table the law raises by default; ``extrapolate="linear"`` continues with the end
slope and ``"clip"`` holds the end pressure. Concrete JAX arrays are checked like NumPy
ones; only traced values (inside ``jax.jit``, where nothing can raise) fall back to the linear
continuation under the "error" policy, and the dynamic solvers check the range of their
trajectories afterwards and raise :class:`SolverError` when a trajectory left the table.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ._jax import is_jax_array, is_tracer
from .errors import InputTypeError, MetacapWarning, PVLawError
from .inputs import as_array, as_instance, as_number, show
from .interpolation import INTERPOLATIONS, MIN_NOISE_ROWS, NOISE_FACTOR, interpolate

EXTRAPOLATIONS = ("error", "linear", "clip")


@dataclass(frozen=True)
class PVLaw:
    """A validated, interpolated P-V law. Build it with :meth:`from_arrays` or a loader.

    Attributes: ``name``; ``dv`` and ``p``, the table [m^3], [Pa]; ``breaks`` and ``coeffs``,
    the piecewise cubic P = sum_k c[k] (dV - b_i)^(3-k) on [b_i, b_i+1]; ``energy_at_breaks``
    [J]; ``interpolation``, the interpolant used (``cubic``, ``pchip`` or ``smoothing``), and
    ``requested_interpolation`` (the same, or ``auto``); ``noise``, the table's estimated noise
    level [Pa] (None for a table too short to estimate it, see
    :data:`~metacap_sim.interpolation.MIN_NOISE_ROWS`); ``extrapolate``; ``metadata`` (the file's ``# key: value`` lines).
    """

    name: str
    dv: np.ndarray
    p: np.ndarray
    breaks: np.ndarray
    coeffs: np.ndarray
    energy_at_breaks: np.ndarray
    interpolation: str = "cubic"
    requested_interpolation: str = "auto"
    noise: float | None = 0.0
    extrapolate: str = "error"
    metadata: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, dv, p, *, name="law", interpolation="auto", extrapolate="error",
                    metadata=None, source=None, lines=None, p0_tol=None, shift_pressure=False,
                    dv_offset=None, smoothing=None) -> PVLaw:
        """Validate a table (dV [m^3], P [Pa]) and build its interpolant.

        Checks: at least 4 points, all finite, dV strictly increasing (exact duplicate rows are
        dropped with a warning), dV[0] = 0 (``dv_offset`` = a number or ``"first"`` shifts it),
        |P(0)| <= ``p0_tol`` (default 1e-4 max|P|; ``shift_pressure=True`` subtracts P(0)).
        Volumes must span 1e-15 to 1e3 m^3 and pressures stay below 1e12 Pa (anything else is a
        unit mistake, and would overflow the interpolant's coefficients).
        ``source`` and ``lines`` (file name and 1-based line of each row) go into messages.
        ``interpolation``: ``auto``, ``cubic``, ``pchip`` or ``smoothing`` (see
        :mod:`metacap_sim.interpolation`); ``smoothing`` is the smoothing-spline penalty lam
        > 0 (None: the smallest that leaves no extremum smaller than the noise). An explicit
        interpolation that keeps extrema smaller than the noise gives a :class:`MetacapWarning`,
        and so does ``smoothing`` without lam on a table too short to estimate its noise (it is
        then kept exact, ``cubic``). Arguments of the wrong type raise :class:`InputTypeError`.
        """
        where = source or as_instance(name, str, "name")
        offset = _dv_offset(dv_offset)
        lam = _positive_or_none(smoothing, "smoothing", "the smoothing-spline penalty lam",
                                where)
        p0_tol = _positive_or_none(p0_tol, "p0_tol", "the tolerance on |P(0)| [Pa]", where,
                                   zero=True)
        if interpolation not in INTERPOLATIONS:
            raise PVLawError(f"{where}: interpolation '{interpolation}' is not one of "
                             f"{', '.join(INTERPOLATIONS)}")
        if extrapolate not in EXTRAPOLATIONS:
            raise PVLawError(f"{where}: extrapolate '{extrapolate}' is not one of "
                             f"{', '.join(EXTRAPOLATIONS)}")
        dv, p, lines, at = checked_points(dv, p, where, source, lines, "row")
        if dv.size < 4:
            raise PVLawError(f"{where}: {dv.size} points; a P-V law needs at least 4")
        steps = np.diff(dv)
        bad = np.flatnonzero(steps <= 0)
        if bad.size:
            i = bad[0] + 1
            raise PVLawError(f"{at(i)}: dV = {dv[i]:.6g} m^3 after {dv[i - 1]:.6g} m^3; "
                             "dV must be strictly increasing")
        if offset is not None:
            dv = dv - (dv[0] if offset == "first" else offset)
        span = dv[-1] - dv[0]
        if abs(dv[0]) > 1e-9 * span:
            raise PVLawError(f"{at(0)}: the table starts at dV = {dv[0]:.6g} m^3; it must start "
                             "at 0 (the undeformed state), or pass dv_offset='first' "
                             "(command line: --dv-offset first; scene files: "
                             "dv_offset = \"first\")")
        dv[0] = 0.0
        tol = 1e-4 * np.max(np.abs(p)) if p0_tol is None else p0_tol
        if shift_pressure:
            p = p - p[0]
        elif abs(p[0]) > tol:
            raise PVLawError(f"{at(0)}: P(0) = {p[0]:.6g} Pa; a law must start at zero gauge "
                             f"pressure (|P(0)| <= {tol:.3g} Pa), or pass shift_pressure=True")
        if not np.any(p != 0):
            raise PVLawError(f"{where}: every pressure is zero")
        check_magnitudes(where, dv, p)

        fit = interpolate(dv, p, interpolation, lam)
        if interpolation == "smoothing" and fit.method != "smoothing":
            warnings.warn(f"{where}: {dv.size} rows are too few to estimate the table's noise "
                          f"(smoothing needs {MIN_NOISE_ROWS} rows, or a penalty: smoothing="
                          "lam); the interpolant is kept exact (cubic)", MetacapWarning,
                          stacklevel=2)
        elif interpolation != "auto":
            _warn_spurious(where, fit)
        meta = dict(metadata or {})
        if source:
            meta.setdefault("file", str(source))
        return cls(name=name, dv=dv, p=p, breaks=fit.breaks, coeffs=fit.coeffs,
                   energy_at_breaks=_energy_at_breaks(fit.breaks, fit.coeffs),
                   interpolation=fit.method, requested_interpolation=interpolation,
                   noise=fit.noise, extrapolate=extrapolate, metadata=meta)

    def with_options(self, *, interpolation=None, extrapolate=None) -> PVLaw:
        """The same table with another interpolation or range policy."""
        return PVLaw.from_arrays(self.dv, self.p, name=self.name, metadata=self.metadata,
                                 interpolation=interpolation or self.requested_interpolation,
                                 extrapolate=extrapolate or self.extrapolate,
                                 p0_tol=float("inf"))  # the table was validated at load

    # ------------------------------------------------------------------ evaluation
    @property
    def dv_max(self) -> float:
        """Largest tabulated volume change [m^3]."""
        return float(self.breaks[-1])

    def pressure(self, dv):
        """Gauge pressure P(dV) [Pa] of the interpolant at volume change ``dv`` [m^3]."""
        return self._evaluate(dv, (0,))[0]

    def stiffness(self, dv):
        """dP/d(dV) [Pa/m^3] at ``dv`` [m^3]."""
        return self._evaluate(dv, (1,))[0]

    def energy(self, dv):
        """Strain energy E(dV) = integral_0^dV P dv' [J] (exact for the interpolant)."""
        return self._evaluate(dv, (-1,))[0]

    def pressure_and_stiffness(self, dv):
        """(P [Pa], dP/d(dV) [Pa/m^3]) at ``dv`` [m^3], sharing one table look-up."""
        return self._evaluate(dv, (0, 1))

    def _evaluate(self, dv, orders):
        """The requested derivatives (0: P, 1: P', -1: E) at dv, with the range policy."""
        if is_jax_array(dv):
            from ._jax import jax_numpy

            xp = jax_numpy()
            if self.extrapolate == "error" and not is_tracer(dv):
                self._check_range(np.asarray(dv))
        else:
            xp = np
            dv = as_array(dv, f"law '{self.name}': dv", "m^3")
            if self.extrapolate == "error":
                self._check_range(dv)
        breaks, coeffs = xp.asarray(self.breaks), xp.asarray(self.coeffs)
        inside = xp.clip(dv, breaks[0], breaks[-1])
        beyond = dv - inside  # zero inside the table
        n = self.breaks.size - 1
        i = xp.clip(xp.searchsorted(breaks, inside, side="right") - 1, 0, n - 1)
        t = inside - breaks[i]
        c0, c1, c2, c3 = coeffs[:, i]
        p_in = ((c0 * t + c1) * t + c2) * t + c3
        slope_in = (3 * c0 * t + 2 * c1) * t + c2
        slope_out = slope_in * (self.extrapolate != "clip")
        out = []
        for order in orders:
            if order == 0:
                out.append(p_in + slope_out * beyond)
            elif order == 1:
                out.append(xp.where(beyond == 0, slope_in, slope_out))
            else:
                e_in = xp.asarray(self.energy_at_breaks)[i] + (
                    ((c0 / 4 * t + c1 / 3) * t + c2 / 2) * t + c3) * t
                out.append(e_in + p_in * beyond + 0.5 * slope_out * beyond**2)
        return out

    def _check_range(self, dv):
        lo, hi = self.breaks[0], self.breaks[-1]
        pad = 1e-12 * (hi - lo)
        outside = (dv < lo - pad) | (dv > hi + pad) | np.isnan(dv)
        if np.any(outside):
            bad = float(np.asarray(dv)[outside].flat[0])
            raise PVLawError(
                f"law '{self.name}': dV = {bad * 1e6:.6g} mL is outside its table "
                f"[{lo * 1e6:.6g}, {hi * 1e6:.6g}] mL; extend the table or choose "
                "extrapolate='linear' or 'clip'")

    # ------------------------------------------------------------------ features
    def features(self):
        """Peaks, valleys, zeros, class and energies of the law; see :mod:`features`
        (computed once: the law is immutable)."""
        return self._features

    @cached_property
    def _features(self):
        from .features import law_features

        return law_features(self)

    def __repr__(self):
        chosen = " (auto)" if self.requested_interpolation == "auto" else ""
        noise = ("noise not estimated (too few rows)" if self.noise is None
                 else f"noise {self.noise:.3g} Pa")
        return (f"PVLaw('{self.name}', {self.dv.size} points, dV in [0, "
                f"{self.dv_max * 1e6:.4g}] mL, {self.interpolation}{chosen}, {noise})")


def _dv_offset(value):
    """``dv_offset``: None, ``"first"`` or a finite volume [m^3]."""
    if value is None or (isinstance(value, str) and value == "first"):
        return value
    if isinstance(value, (str, bytes)):
        raise InputTypeError(f"dv_offset = {show(value)}: expected a volume in m^3 (a number) "
                             "or 'first' (shift the first row to dV = 0)")
    x = as_number(value, "dv_offset", "m^3")
    if not math.isfinite(x):
        raise PVLawError(f"dv_offset = {x:g}: must be a finite volume in m^3 or 'first'")
    return x


def _positive_or_none(value, name, what, where, zero=False):
    """None, or ``value`` as a number > 0 (>= 0 with ``zero``; inf only then), else an error
    naming the argument and its range."""
    if value is None:
        return None
    x = as_number(value, name)
    ok = x >= 0 if zero else (x > 0 and math.isfinite(x))
    if not ok:
        bound = ">= 0" if zero else "a finite number > 0"
        raise PVLawError(f"{where}: {name} = {x:g}: {what} must be {bound} (or None)")
    return x


def check_magnitudes(where, dv, p, noun="law"):
    """Refuse tables whose numbers no unit can make a P-V ``noun`` of (a unit mistake):
    volumes spanning 1e-15 to 1e3 m^3 (the largest |dV|), pressures below 1e12 Pa."""
    span, top = np.max(np.abs(dv)), np.max(np.abs(p))
    if not 1e-15 <= span <= 1e3:
        raise PVLawError(f"{where}: the volumes span {span:.3g} m^3; a P-V {noun} spans 1e-15 "
                         "to 1e3 m^3 (check the volume unit of the table)")
    if top > 1e12:
        raise PVLawError(f"{where}: the largest |P| is {top:.3g} Pa; a P-V {noun} stays below "
                         "1e12 Pa (check the pressure unit of the table)")


def _warn_spurious(where, fit):
    """One warning line naming the extrema of an explicit interpolant smaller than the noise."""
    bad = fit.spurious_extrema()
    if bad.size:
        shown = ", ".join(f"{v * 1e6:.6g}" for v in bad[:5]) + (", ..." if bad.size > 5 else "")
        warnings.warn(f"{where}: the {fit.method} interpolant has {bad.size} extrema smaller "
                      f"than the table's noise ({NOISE_FACTOR:g} x {fit.noise:.3g} Pa) at dV = "
                      f"{shown} mL; they are likely artefacts: use --interpolation smoothing "
                      "(or auto)", MetacapWarning, stacklevel=3)


def _energy_at_breaks(breaks, coeffs):
    """E at each break point: cumulative exact integrals of the cubic pieces [J]."""
    h = np.diff(breaks)
    c0, c1, c2, c3 = coeffs
    pieces = (((c0 / 4 * h + c1 / 3) * h + c2 / 2) * h + c3) * h
    return np.concatenate(([0.0], np.cumsum(pieces)))



def checked_points(dv, p, where, source=None, lines=None, noun="row"):
    """(dv, p, lines, at) of a table of volumes and pressures, checked: numbers, as many of
    each, all finite (else PVLawError naming the file line or the ``noun`` index); exact
    duplicate points dropped with a MetacapWarning. ``at(i)`` names point i in messages."""
    try:
        dv = np.array(dv, dtype=float).ravel()
        p = np.array(p, dtype=float).ravel()
    except (TypeError, ValueError) as err:
        raise PVLawError(f"{where}: table values are not numbers ({err})") from None
    if dv.shape != p.shape:
        raise PVLawError(f"{where}: {dv.size} volume values but {p.size} pressure values")
    lines = np.arange(1, dv.size + 1) if lines is None else np.asarray(lines)

    def at(i):
        return f"{where} line {int(lines[i])}" if source else f"{where} {noun} {i}"

    for values, what in ((dv, "dV"), (p, "P")):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise PVLawError(f"{at(bad[0])}: {what} = {values[bad[0]]} is not finite; "
                             "every value must be a finite number")
    if dv.size > 1:
        dup = np.flatnonzero((np.diff(dv) == 0) & (np.diff(p) == 0)) + 1
        if dup.size:
            warnings.warn(f"{at(dup[0])}: {dup.size} exact duplicate {noun}(s) removed",
                          MetacapWarning, stacklevel=3)
            keep = np.ones(dv.size, bool)
            keep[dup] = False
            dv, p, lines = dv[keep], p[keep], lines[keep]
    return dv, p, lines, at
