"""Tabulated pressure-volume laws P(dV) of caps and actuators.

A law gives the gauge pressure P [Pa] inside a cap or actuator as a function of its volume
change dV [m^3] from the undeformed state (dV >= 0), as a volume-controlled FE run or a bench
test reports it. The table is validated at load time and interpolated by a piecewise cubic
(see :mod:`metacap_sim.laws.interpolation`: by default the C2 spline where the table is clean and a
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
from typing import ClassVar
from functools import cached_property

import numpy as np

from .._jax import is_jax_array, is_tracer
from ..errors import InputTypeError, MetacapWarning, PVLawError
from ..inputs import as_array, as_instance, as_number, show
from .interpolation import INTERPOLATIONS, MIN_NOISE_ROWS, NOISE_FACTOR, interpolate

EXTRAPOLATIONS = ("error", "linear", "clip")


@dataclass(frozen=True)
class LawKind:
    """What the two columns of a tabulated law are: the names, SI units and magnitudes used in
    messages and checks, the header stems and unit kinds a table file may use, and the JSON
    keys of its features. One law machinery (:class:`TabulatedLaw`) serves every kind."""

    short: str  # "P-V": "a P-V law"
    x: str  # the abscissa's symbol in messages ("dV")
    y: str  # the ordinate's symbol ("P")
    x_word: str  # "volume"
    y_word: str  # "pressure"
    x_si: str  # "m^3"
    y_si: str  # "Pa"
    shown: tuple  # (unit, factor from SI) of abscissae in messages: ("mL", 1e6)
    x_span: tuple  # (smallest, largest) max|x| of a plausible table [SI], and as written
    y_top: tuple  # largest plausible max|y| [SI], and as written
    zero: str  # what the law starts at: "gauge pressure"
    options: tuple  # the names of the (y(0) tolerance, shift, x offset) arguments
    offset_hint: str  # how to shift a table that does not start at 0
    arg: str  # the evaluation argument's name ("dv")
    x_stems: tuple  # header names of the abscissa column ("dv", "volume", ...)
    y_stems: tuple
    x_units: str  # unit kind of the abscissa column (units.py: "volume")
    y_units: str
    header_example: str  # "'dV_mL,P_kPa', 'dV [mL],P [kPa]'"
    unit_options: tuple  # (CLI options, Python arguments) giving an .rpt report's units
    keys: tuple  # JSON keys: (point x, point y, zeros, everted, range, noise)
    barrier: str  # "reverse": E(z_down) - E(everted); "forward": E(z_down)
    stiffness_key: str | None = None  # JSON key of the initial slope y'(0), if reported
    # the words of a folding path (metacap_sim.laws.path): what x is, how it starts rising, what
    # controls the laws it implies
    path_words: tuple = ("volume change", "volume", "inflating", "volume-controlled")


PV = LawKind(
    short="P-V", x="dV", y="P", x_word="volume", y_word="pressure", x_si="m^3", y_si="Pa",
    shown=("mL", 1e6), x_span=(1e-15, 1e3, "1e-15 to 1e3"), y_top=(1e12, "1e12"),
    zero="gauge pressure",
    offset_hint="pass dv_offset='first' (command line: --dv-offset first; scene files: "
                "dv_offset = \"first\")",
    options=("p0_tol", "shift_pressure", "dv_offset"), arg="dv",
    x_stems=("dv", "v", "volume", "volume_change", "dvolume", "delta_v", "cavity_volume"),
    y_stems=("p", "pressure", "gauge_pressure", "cavity_pressure"),
    x_units="volume", y_units="pressure",
    header_example="'dV_mL,P_kPa', 'dV [mL],P [kPa]', 'volume_change_mL,pressure_kPa' or "
                   "'dV_over_R3,P_over_mu'",
    unit_options=("--volume-unit and --pressure-unit", "volume_unit= and pressure_unit=",
                  "mL and kPa"),
    keys=("dv_m3", "p_pa", "zeros_m3", "everted_dv_m3", "range_m3", "noise_pa"),
    barrier="reverse")


@dataclass(frozen=True)
class TabulatedLaw:
    """A validated, interpolated law y(x) of a :class:`LawKind` (class attribute ``KIND``):
    the machinery every tabulated law shares. Build one with a subclass's ``from_arrays`` or a
    loader.

    Attributes: ``name``; ``x`` and ``y``, the table (SI units of the kind); ``breaks`` and
    ``coeffs``, the piecewise cubic y = sum_k c[k] (x - b_i)^(3-k) on [b_i, b_i+1];
    ``energy_at_breaks``, E = int_0^x y dx' at the breaks [J]; ``interpolation``, the
    interpolant used (``cubic``, ``pchip`` or ``smoothing``), and ``requested_interpolation``
    (the same, or ``auto``); ``noise``, the table's estimated noise level (units of y; None for
    a table too short to estimate it, see :data:`~metacap_sim.laws.interpolation.MIN_NOISE_ROWS`);
    ``extrapolate``; ``metadata`` (the file's ``# key: value`` lines).
    """

    KIND: ClassVar[LawKind] = PV

    name: str
    x: np.ndarray
    y: np.ndarray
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
    def _build(cls, dv, p, *, name, interpolation, extrapolate, metadata, source, lines,
               p0_tol, shift_pressure, dv_offset, smoothing, stacklevel=3):
        """Validate a table (x, y in SI) and build its interpolant: the checks of
        :meth:`PVLaw.from_arrays`, worded for the law's kind."""
        kind = cls.KIND
        tol_name, shift_name, _ = kind.options
        where = source or as_instance(name, str, "name")
        offset = _dv_offset(dv_offset, kind)
        lam = _positive_or_none(smoothing, "smoothing", "the smoothing-spline penalty lam",
                                where)
        p0_tol = _positive_or_none(p0_tol, tol_name,
                                   f"the tolerance on |{kind.y}(0)| [{kind.y_si}]", where,
                                   zero=True)
        if interpolation not in INTERPOLATIONS:
            raise PVLawError(f"{where}: interpolation '{interpolation}' is not one of "
                             f"{', '.join(INTERPOLATIONS)}")
        if extrapolate not in EXTRAPOLATIONS:
            raise PVLawError(f"{where}: extrapolate '{extrapolate}' is not one of "
                             f"{', '.join(EXTRAPOLATIONS)}")
        x_, y_, xu, yu = kind.x, kind.y, kind.x_si, kind.y_si
        dv, p, lines, at = checked_points(dv, p, where, source, lines, "row", kind)
        if dv.size < 4:
            raise PVLawError(f"{where}: {dv.size} points; a {kind.short} law needs at least 4")
        steps = np.diff(dv)
        bad = np.flatnonzero(steps <= 0)
        if bad.size:
            i = bad[0] + 1
            raise PVLawError(f"{at(i)}: {x_} = {dv[i]:.6g} {xu} after {dv[i - 1]:.6g} {xu}; "
                             f"{x_} must be strictly increasing")
        if offset is not None:
            dv = dv - (dv[0] if offset == "first" else offset)
        span = dv[-1] - dv[0]
        if abs(dv[0]) > 1e-9 * span:
            raise PVLawError(f"{at(0)}: the table starts at {x_} = {dv[0]:.6g} {xu}; it must "
                             f"start at 0 (the undeformed state), or {kind.offset_hint}")
        dv[0] = 0.0
        tol = 1e-4 * np.max(np.abs(p)) if p0_tol is None else p0_tol
        if shift_pressure:
            p = p - p[0]
        elif abs(p[0]) > tol:
            raise PVLawError(f"{at(0)}: {y_}(0) = {p[0]:.6g} {yu}; a law must start at zero "
                             f"{kind.zero} (|{y_}(0)| <= {tol:.3g} {yu}), or pass "
                             f"{shift_name}=True")
        if not np.any(p != 0):
            raise PVLawError(f"{where}: every {kind.y_word} is zero")
        check_magnitudes(where, dv, p, kind=kind)

        fit = interpolate(dv, p, interpolation, lam)
        if interpolation == "smoothing" and fit.method != "smoothing":
            warnings.warn(f"{where}: {dv.size} rows are too few to estimate the table's noise "
                          f"(smoothing needs {MIN_NOISE_ROWS} rows, or a penalty: smoothing="
                          "lam); the interpolant is kept exact (cubic)", MetacapWarning,
                          stacklevel=stacklevel)
        elif interpolation != "auto":
            _warn_spurious(where, fit, kind, stacklevel + 1)
        meta = dict(metadata or {})
        if source:
            meta.setdefault("file", str(source))
        return cls(name=name, x=dv, y=p, breaks=fit.breaks, coeffs=fit.coeffs,
                   energy_at_breaks=_energy_at_breaks(fit.breaks, fit.coeffs),
                   interpolation=fit.method, requested_interpolation=interpolation,
                   noise=fit.noise, extrapolate=extrapolate, metadata=meta)

    def with_options(self, *, interpolation=None, extrapolate=None):
        """The same table with another interpolation or range policy."""
        return self._build(self.x, self.y, name=self.name, metadata=self.metadata,
                           interpolation=interpolation or self.requested_interpolation,
                           extrapolate=extrapolate or self.extrapolate, source=None,
                           lines=None, p0_tol=float("inf"),  # the table was validated at load
                           shift_pressure=False, dv_offset=None, smoothing=None)

    # ------------------------------------------------------------------ evaluation
    @property
    def x_max(self) -> float:
        """Largest tabulated abscissa [SI]."""
        return float(self.breaks[-1])

    def value(self, x):
        """y(x) of the interpolant [SI]."""
        return self._evaluate(x, (0,))[0]

    def slope(self, x):
        """dy/dx at ``x`` [SI]."""
        return self._evaluate(x, (1,))[0]

    def energy(self, x):
        """Energy E(x) = integral_0^x y dx' [J] (exact for the interpolant)."""
        return self._evaluate(x, (-1,))[0]

    def _evaluate(self, dv, orders):
        """The requested derivatives (0: P, 1: P', -1: E) at dv, with the range policy."""
        if is_jax_array(dv):
            from .._jax import jax_numpy

            xp = jax_numpy()
            if self.extrapolate == "error" and not is_tracer(dv):
                self._check_range(np.asarray(dv))
        else:
            xp = np
            dv = as_array(dv, f"law '{self.name}': {self.KIND.arg}", self.KIND.x_si)
            if self.extrapolate == "error":
                self._check_range(dv)
        return evaluate_cubic(xp, self.breaks, self.coeffs, self.energy_at_breaks, dv, orders,
                              hold=self.extrapolate == "clip")

    def _check_range(self, dv):
        lo, hi = self.breaks[0], self.breaks[-1]
        pad = 1e-12 * (hi - lo)
        outside = (dv < lo - pad) | (dv > hi + pad) | np.isnan(dv)
        if np.any(outside):
            bad = float(np.asarray(dv)[outside].flat[0])
            unit, f = self.KIND.shown
            raise PVLawError(
                f"law '{self.name}': {self.KIND.x} = {bad * f:.6g} {unit} is outside its table "
                f"[{lo * f:.6g}, {hi * f:.6g}] {unit}; extend the table or choose "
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
        kind = self.KIND
        unit, f = kind.shown
        chosen = " (auto)" if self.requested_interpolation == "auto" else ""
        noise = ("noise not estimated (too few rows)" if self.noise is None
                 else f"noise {self.noise:.3g} {kind.y_si}")
        return (f"{type(self).__name__}('{self.name}', {self.x.size} points, {kind.x} in [0, "
                f"{self.x_max * f:.4g}] {unit}, {self.interpolation}{chosen}, {noise})")


class PVLaw(TabulatedLaw):
    """A validated, interpolated P-V law P(dV): ``dv`` [m^3] and ``p`` [Pa] are its table
    (the :class:`TabulatedLaw` attributes ``x`` and ``y``). Build it with :meth:`from_arrays`
    or a loader."""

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
        :mod:`metacap_sim.laws.interpolation`); ``smoothing`` is the smoothing-spline penalty lam
        > 0 (None: the smallest that leaves no extremum smaller than the noise). An explicit
        interpolation that keeps extrema smaller than the noise gives a :class:`MetacapWarning`,
        and so does ``smoothing`` without lam on a table too short to estimate its noise (it is
        then kept exact, ``cubic``). Arguments of the wrong type raise :class:`InputTypeError`.
        """
        return cls._build(dv, p, name=name, interpolation=interpolation,
                          extrapolate=extrapolate, metadata=metadata, source=source,
                          lines=lines, p0_tol=p0_tol, shift_pressure=shift_pressure,
                          dv_offset=dv_offset, smoothing=smoothing)

    @property
    def dv(self) -> np.ndarray:
        """The tabulated volume changes [m^3]."""
        return self.x

    @property
    def p(self) -> np.ndarray:
        """The tabulated gauge pressures [Pa]."""
        return self.y

    @property
    def dv_max(self) -> float:
        """Largest tabulated volume change [m^3]."""
        return self.x_max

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


def evaluate_cubic(xp, breaks, coeffs, energy_at_breaks, x, orders, hold=False):
    """The piecewise cubic y = sum_k c[k] (x - b_i)^(3-k) of a law's table and its
    derivatives at ``x`` (orders 0: y, 1: dy/dx, -1: E = int_0^x y dx'), with ``xp`` NumPy
    or ``jax.numpy`` (traced values too); beyond the breaks it continues with the end slope
    (``hold``: at the end value). No range check: the callers' policy."""
    breaks, coeffs = xp.asarray(breaks), xp.asarray(coeffs)
    inside = xp.clip(x, breaks[0], breaks[-1])
    beyond = x - inside  # zero inside the table
    n = breaks.shape[0] - 1
    i = xp.clip(xp.searchsorted(breaks, inside, side="right") - 1, 0, n - 1)
    t = inside - breaks[i]
    c0, c1, c2, c3 = coeffs[:, i]
    p_in = ((c0 * t + c1) * t + c2) * t + c3
    slope_in = (3 * c0 * t + 2 * c1) * t + c2
    slope_out = slope_in * (not hold)
    out = []
    for order in orders:
        if order == 0:
            out.append(p_in + slope_out * beyond)
        elif order == 1:
            out.append(xp.where(beyond == 0, slope_in, slope_out))
        else:
            e_in = xp.asarray(energy_at_breaks)[i] + (
                ((c0 / 4 * t + c1 / 3) * t + c2 / 2) * t + c3) * t
            out.append(e_in + p_in * beyond + 0.5 * slope_out * beyond**2)
    return out


def _dv_offset(value, kind=PV):
    """The abscissa offset (``dv_offset`` of a P-V law): None, ``"first"`` or a finite
    number in the kind's SI unit."""
    name, word, unit = kind.options[2], kind.x_word, kind.x_si
    if value is None or (isinstance(value, str) and value == "first"):
        return value
    if isinstance(value, (str, bytes)):
        raise InputTypeError(f"{name} = {show(value)}: expected a {word} in {unit} (a number) "
                             f"or 'first' (shift the first row to {kind.x} = 0)")
    x = as_number(value, name, unit)
    if not math.isfinite(x):
        raise PVLawError(f"{name} = {x:g}: must be a finite {word} in {unit} or 'first'")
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


def check_magnitudes(where, dv, p, noun="law", kind=PV):
    """Refuse tables whose numbers no unit can make a ``noun`` of the kind of (a unit
    mistake): for a P-V law, volumes spanning 1e-15 to 1e3 m^3 (the largest |dV|), pressures
    below 1e12 Pa; the other kinds' ranges are their :class:`LawKind`'s."""
    span, top = np.max(np.abs(dv)), np.max(np.abs(p))
    (lo, hi, spans), (most, below) = kind.x_span, kind.y_top
    what = f"a {kind.short} {noun}"
    if not lo <= span <= hi:
        raise PVLawError(f"{where}: the {kind.x_word}s span {span:.3g} {kind.x_si}; {what} "
                         f"spans {spans} {kind.x_si} (check the {kind.x_word} unit of the "
                         "table)")
    if top > most:
        raise PVLawError(f"{where}: the largest |{kind.y}| is {top:.3g} {kind.y_si}; {what} "
                         f"stays below {below} {kind.y_si} (check the {kind.y_word} unit of "
                         "the table)")


def _warn_spurious(where, fit, kind, stacklevel):
    """One warning line naming the extrema of an explicit interpolant smaller than the noise."""
    bad = fit.spurious_extrema()
    if bad.size:
        unit, f = kind.shown
        shown = ", ".join(f"{v * f:.6g}" for v in bad[:5]) + (", ..." if bad.size > 5 else "")
        warnings.warn(f"{where}: the {fit.method} interpolant has {bad.size} extrema smaller "
                      f"than the table's noise ({NOISE_FACTOR:g} x {fit.noise:.3g} "
                      f"{kind.y_si}) at {kind.x} = {shown} {unit}; they are likely artefacts: "
                      "use --interpolation smoothing (or auto)", MetacapWarning,
                      stacklevel=stacklevel)


def _energy_at_breaks(breaks, coeffs):
    """E at each break point: cumulative exact integrals of the cubic pieces [J]."""
    h = np.diff(breaks)
    c0, c1, c2, c3 = coeffs
    pieces = (((c0 / 4 * h + c1 / 3) * h + c2 / 2) * h + c3) * h
    return np.concatenate(([0.0], np.cumsum(pieces)))



def checked_points(dv, p, where, source=None, lines=None, noun="row", kind=PV):
    """(dv, p, lines, at) of a table of abscissae and ordinates of the ``kind`` (volumes and
    pressures of a P-V law), checked: numbers, as many of each, all finite (else PVLawError
    naming the file line or the ``noun`` index); exact duplicate points dropped with a
    MetacapWarning. ``at(i)`` names point i in messages."""
    try:
        dv = np.array(dv, dtype=float).ravel()
        p = np.array(p, dtype=float).ravel()
    except (TypeError, ValueError) as err:
        raise PVLawError(f"{where}: table values are not numbers ({err})") from None
    if dv.shape != p.shape:
        raise PVLawError(f"{where}: {dv.size} {kind.x_word} values but {p.size} "
                         f"{kind.y_word} values")
    lines = np.arange(1, dv.size + 1) if lines is None else np.asarray(lines)

    def at(i):
        return f"{where} line {int(lines[i])}" if source else f"{where} {noun} {i}"

    for values, what in ((dv, kind.x), (p, kind.y)):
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
