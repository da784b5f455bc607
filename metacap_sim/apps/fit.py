"""Calibrate a scene to a measured pressure trace: ``fit(scene, data, free=[...])``.

The experimenter has a chamber pressure recording and a scene whose numbers they half know
(the chamber's dead volume, an orifice's conductance, a pump's free flow). :func:`fit`
identifies the ``free`` numbers, by their paths (the keys of :meth:`Scene.parameters`, the
scene file's own keys: ``chamber.volume``, ``aperture.conductance``,
``supply.orifice.conductance``, ``pump.free_flow``, ...), from the trace, with their
uncertainty.

Data
    :func:`load_trace`: CSV with ``#`` comment lines and a header whose names carry the units,
    like every table here: ``t_s,p_gauge_Pa``, ``time [ms],pressure [kPa]``; a pressure column
    whose name says ``abs`` (``p_abs_kPa``) is absolute, otherwise gauge. Times are the
    scene's (t = 0 at the scene's start). Validated: finite values, times >= 0 and strictly
    increasing, at least as many points as free parameters; anything else is one
    :class:`FitError` naming the file and the line (exit 2 on the command line).

Method
    Nonlinear least squares on r_i = P_model(t_i) - P_data(t_i) [Pa] at the measured times,
    through the cheapest model level of the scene (:func:`metacap_sim.solve.simulation.simulate`
    with ``save_at`` = the data times; for the valve and the gripper that is the quasistatic
    quadrature, ~5-15 ms a run). Scale parameters (everything positive) are fitted in log
    space, u = ln(value); a parameter that may be zero (``chamber.pressure``) linearly.
    Bounds (default: a factor 1000 either side of the start, and the physical range of
    ratios such as ``b``) are imposed in u by SciPy's trust-region-reflective
    ``least_squares(method="trf")``: it takes bounds natively (optimistix's
    Levenberg-Marquardt has none) and the quadrature level is NumPy, not JAX. The Jacobian is
    by central finite differences in u (step 1e-4): the quadrature is deterministic and
    accurate to ~1e-10 relative, so the differences are honest to ~1e-5 relative, at
    2 runs per free parameter (< 0.1 s an iteration for two parameters). Autodiff through the
    JAX engine would serve the ODE levels; it is not used here.

Snaps (robustness to a jump a few samples early or late)
    A snapping trace is a step function in time, and a step residual has no useful gradient:
    a model snap one sample late gives one residual of the jump's size and nothing that
    points back. So the jumps are found in the data first (one-sample changes that differ
    from the changes on both sides: drops are ``snap``, rises ``snap_back``; threshold 8
    noise levels and 30 % of the smallest jump the scene makes at the start) and paired in
    order with the model's snap events. Data event k is known only to lie in its bracket
    [t_i, t_i+1] between two samples; delta_k = t_model,k - clip(t_model,k, t_i, t_i+1) is
    how far the model's event falls outside it. Then

    * every sample is compared with the model piece it belongs to by the data's events (the
      samples after data event k with the model's piece after model event k); where a sample
      falls outside that piece's time span (the model snaps a little early or late) the
      piece is continued linearly beyond its event (secant over one sample interval, at most
      4 intervals), so a late snap shows as the post-snap branch displaced in time, a
      residual proportional to the misfit, never a step;
    * beyond a dead zone of one sample interval dt, the misfit also shifts the pieces that
      follow (time since the last event: s_k = sign(delta_k) d^2 / (d + dt),
      d = max(|delta_k| - dt, 0), smooth) and is a residual of its own, w_k s_k with
      w_k = |jump_k| / (t_i+1 - t_i), so that a start 25 % off (snaps a third of a second
      and several cycles astray) is compared shape to shape and the timing is pulled in
      smoothly.

    Near the optimum every misfit is well inside the dead zone: no shift, no event residual,
    and the loss is the plain Gaussian least squares of the samples at their absolute times
    (with the one or two samples next to an event that the model puts on the other side
    compared with the continued branch), so the estimates and standard errors are those of
    the usual likelihood. (Tried first: event residuals w_k delta_k with no dead zone and the
    pieces clamped inside the model's spans. Noise puts the least-squares optimum a fraction
    of a sample outside a bracket, where the shifted pieces stop seeing that event's timing
    and the loss has a kink: with w_k as above the optimum sat on the kink; with w_k 100
    times steeper (a hard bracket) the optimiser stalled there, the conductance 3.6 % off
    after 200 evaluations.) A model event missing from the data is a residual against the
    end of the trace; a data event missing from the model one against the simulated end.

Uncertainty
    cov(u) = s^2 (J^T J)^-1 at the optimum, s^2 = RSS / (n - p) (n samples, p free
    parameters), J the samples' rows of the Jacobian without the samples next to an event
    (the two bracketing each of the trace's jumps, and those within one sample interval of
    a model event). They are fitted, but left out of the covariance: the branch ending in a
    snap has a square-root cusp at its fold (dp/dt -> infinity), so the sensitivity of a
    sample there depends on how close to the fold it happens to fall (one such sample can
    carry more information than a whole cycle) and the linearisation does not hold. Over 24
    noise draws of the valve trace of the tests (200 Hz, 0.1 kPa) the conductance estimates
    scatter by 0.64 % (volume 0.011 %); the standard errors without those samples are
    0.65-0.72 % (0.011-0.012 %), with them 0.03-0.46 % (0.0015-0.008 %): too small and
    erratic. ``cusp_samples="include"`` keeps them; the standard error of a log parameter is value *
    sqrt(cov_ii) (delta method); correlations are those of cov. When the Jacobian is singular
    (condition number of the column-scaled J > 1e8) the standard errors are not given and the
    message names the
    two parameters the data cannot separate; when |r| > 0.999 (``correlation_limit``) they
    are given, but the message (and a :class:`MetacapWarning`) names the pair. 0.999, not
    0.99: the valve's volume and conductance from a 200 Hz trace are correlated at r = 0.98
    and still each known to 0.5 %; at 0.999 the standard errors are inflated 22-fold by the
    correlation (variance inflation 1/(1 - r^2) = 500).

Quality
    A model that fits leaves residuals at the data's own noise: s = sqrt(RSS / (n - p)) is
    then the noise sigma to within a few percent for a few hundred samples (chi-square with
    n - p degrees of freedom). The trace's noise is estimated from the data alone
    (:func:`noise_level`: the median absolute deviation of the second differences, which
    neither a smooth signal nor a few snaps move), floored at 1e-4 of the trace's range (no
    recording is cleaner than 0.01 % of its span; a noise-free synthetic trace has noise
    ~0). When s exceeds ``LACK_OF_FIT`` = 3 times that level, the model does not describe the
    data whatever the optimiser reports (a wrong unit, a gauge column named absolute, a
    component the scene lacks): the result says so (``lack_of_fit``, ``noise_pa``), its
    message too, with a :class:`MetacapWarning`. 3, because a correct model at the noise
    gives s / sigma = 1 +- 1/sqrt(2 (n - p)) (+- 4 % for 300 samples) and the estimate of
    sigma from the second differences is good to ~10 %; a systematic misfit as large as the
    noise already gives s = 1.4 sigma, one of 3 sigma a visibly wrong curve.

Not done: networks (a column per node), a free time offset of the trace, cap volume
columns, autodiff gradients.
"""

from __future__ import annotations

import math
import re
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MetacapError, MetacapWarning, SceneError
from ..laws.loaders import read_text, split_column
from ..units import unit_factor

SNAP_KINDS = ("snap", "snap_back")
FD_STEP = 1e-4           # central-difference step in u = ln(value)
SINGULAR = 1e8           # condition number of the column-scaled Jacobian called singular
CORRELATED = 0.999       # |r| above which two parameters are called inseparable (VIF 500)
EXTRAPOLATE = 4          # sample intervals a model piece is continued beyond its events
DEFAULT_SPAN = 1e3       # default bounds: a factor DEFAULT_SPAN either side of the start
LACK_OF_FIT = 3.0        # residual sigma above this many noise levels: the model does not fit
NOISE_FLOOR = 1e-4       # the noise level is at least this fraction of the trace's range


class FitError(MetacapError, ValueError):
    """A trace or a fit request is malformed (bad file, bad bounds, events that cannot be
    matched); one line, exit 2 on the command line."""


# ============================================================================ parameters
# physical ranges (SI) that the default bounds respect
_RANGES = {"b": (1e-4, 0.9999), "m": (1e-3, 1.0), "laminar_ratio": (0.5, 0.99999),
           "n": (1.0, 2.0)}
_LINEAR = ("chamber.pressure",)  # may be zero: fitted linearly (in units of kPa)


@dataclass(frozen=True)
class _Free:
    path: str
    field: str
    kind: str
    si: str
    display: str
    factor: float
    log: bool
    start: float
    lo: float
    hi: float

    def to_u(self, v):
        return math.log(v) if self.log else v / self.factor

    def from_u(self, u):
        return math.exp(u) if self.log else u * self.factor

    def show(self, v):
        unit = f" {self.display}" if self.display else ""
        return f"{v / self.factor:.6g}{unit}"


def _field_of(path):
    if path == "p0":
        return "pressure"
    return path.rsplit(".", 1)[-1]


def parse_parameter_value(path, text, where="value", scene=None):
    """The SI value of the quantity ``text`` (a number in SI, or a number with a unit of the
    parameter's kind: ``120 mL`` for ``*.volume``, ``0.8 dm3/(s*bar)`` for ``*.conductance``,
    ``1.2 L/min`` for ``*.free_flow``) for the parameter ``path``; the kind is the scene
    schema's (:func:`metacap_sim.network.scene.parameter_unit`, of ``scene``'s component if
    given)."""
    from ..network.scene import _value, parameter_unit, unit_scale

    try:
        kind, unit = parameter_unit(path, scene)
    except SceneError as err:
        raise FitError(str(err)) from None
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
        if not math.isfinite(value):
            raise FitError(f"{where}: {text!r} is not a finite number")
        return value
    if kind == "dimensionless":
        try:
            value = float(str(text).strip())
        except ValueError:
            raise FitError(f"{where}: cannot read '{text}' as a number") from None
        if not math.isfinite(value):
            raise FitError(f"{where}: '{text}' is not a finite number")
        return value
    try:
        return _value(text, kind, unit_scale(kind, unit)[0], where)
    except SceneError as err:
        raise FitError(str(err)) from None


def _free_parameters(scene, free, bounds, start):
    """[_Free] for the paths ``free`` with their starts and bounds (validated)."""
    from ..network.scene import Scene, check_path, parameter_unit, unit_scale

    if isinstance(free, str):
        free = [p.strip() for p in free.split(",")]
    free = [p for p in (free or []) if p]
    if not free:
        raise FitError("free: name at least one parameter to fit (e.g. chamber.volume)")
    if len(set(free)) != len(free):
        dup = next(p for p in free if free.count(p) > 1)
        raise FitError(f"free: parameter '{dup}' is named twice")
    bounds, start = _mapping(bounds, "bounds"), _mapping(start, "start")
    for what, given in (("bounds", bounds), ("start", start)):
        for path in given:
            if path not in free:
                raise FitError(f"{what}: '{path}' is not a free parameter (free: "
                               f"{', '.join(free)})")
    if not isinstance(scene, Scene):
        raise FitError(f"fit takes a one-chamber Scene (load_scene(name)); got "
                       f"{type(scene).__name__} (networks are not fitted yet)")
    prm = scene.parameters()
    out = []
    for path in free:
        check_path(path, prm)
        name = _field_of(path)
        kind, display = parameter_unit(path, scene)
        si, factor = unit_scale(kind, display)
        if path in start:
            value = parse_parameter_value(path, start[path], f"start {path}", scene)
        else:
            value = float(prm[path])
        log = path not in _LINEAR
        if log and not value > 0:
            raise FitError(f"start {path} = {value:g}: a scale parameter must start > 0")
        lo_d, hi_d = _RANGES.get(name, (0.0, math.inf))
        if log:
            lo_d, hi_d = max(lo_d, value / DEFAULT_SPAN), min(hi_d, value * DEFAULT_SPAN)
        else:
            lo_d, hi_d = max(lo_d, value - DEFAULT_SPAN * factor), value + DEFAULT_SPAN * factor
        lo, hi = lo_d, hi_d
        if path in bounds:
            lo, hi = _bound(path, bounds[path], lo_d, hi_d, scene)
        free_p = _Free(path, name, kind, si, display, factor, log, value, lo, hi)
        if not lo < hi:
            raise FitError(f"bounds {path} = {free_p.show(lo)}:{free_p.show(hi)}: the lower "
                           "bound must be below the upper")
        if log and lo <= 0:
            raise FitError(f"bounds {path}: the lower bound {free_p.show(lo)} must be > 0 "
                           "(a scale parameter, fitted in log space)")
        if not lo <= value <= hi:
            raise FitError(f"bounds {path} = {free_p.show(lo)}:{free_p.show(hi)} excludes the "
                           f"start {free_p.show(value)}")
        out.append(free_p)
    return out


def _mapping(given, what):
    if given is None:
        return {}
    if isinstance(given, str):
        given = [given]
    if isinstance(given, (list, tuple)):
        out = {}
        for item in given:
            for part in (p for p in str(item).split(",") if p.strip()):
                path, sep, value = part.partition("=")
                if not sep or not path.strip():
                    raise FitError(f"{what}: '{part.strip()}' is not PATH=VALUE")
                out[path.strip()] = value.strip()
        return out
    if isinstance(given, dict):
        return dict(given)
    raise FitError(f"{what}: expected a dict {{path: value}} or 'PATH=VALUE,...', got "
                   f"{type(given).__name__}")


def _bound(path, given, lo_d, hi_d, scene=None):
    if isinstance(given, str):
        lo_t, sep, hi_t = given.partition(":")
        if not sep:
            raise FitError(f"bounds {path} = '{given}': expected LO:HI (either may be empty)")
        given = (lo_t.strip() or None, hi_t.strip() or None)
    if not (isinstance(given, (list, tuple)) and len(given) == 2):
        raise FitError(f"bounds {path}: expected (lo, hi) or 'LO:HI', got {given!r}")
    lo = lo_d if given[0] is None else parse_parameter_value(path, given[0], f"bounds {path}",
                                                             scene)
    hi = hi_d if given[1] is None else parse_parameter_value(path, given[1], f"bounds {path}",
                                                             scene)
    return lo, hi


# ============================================================================ traces
@dataclass(frozen=True)
class Trace:
    """A measured pressure trace: times ``t`` [s], pressures ``p`` [Pa] (gauge, or absolute
    when ``absolute``), the ``source`` it came from and the file ``lines`` of its rows."""

    t: np.ndarray
    p: np.ndarray
    absolute: bool = False
    source: str = "data"
    lines: np.ndarray | None = None

    def where(self, i):
        if self.lines is not None:
            return f"{self.source} line {int(self.lines[i])}"
        return f"{self.source} row {i}"


_TIME_STEMS = ("t", "time")
_PRESSURE_STEMS = ("p", "pressure", "p_gauge", "pressure_gauge", "gauge_pressure", "p_g",
                   "p_abs", "pressure_abs", "abs_pressure", "absolute_pressure", "p_absolute",
                   "pressure_absolute", "p_a")


def _column(name):
    """(kind, unit, absolute) of a header column, or (None, None, False)."""
    split = split_column(name)
    if split is None:
        return None, None, False
    stem, unit = split[0].replace(" ", "_"), split[1].strip()
    if stem in _TIME_STEMS:
        return "time", unit, False
    if stem in _PRESSURE_STEMS:
        return "pressure", unit, "abs" in stem or stem == "p_a"
    return None, None, False


def load_trace(path) -> Trace:
    """Read a pressure trace CSV (module docstring); SI, validated as a table (finite, time
    strictly increasing from >= 0)."""
    path = Path(path)
    text = read_text(path, FitError)
    header, cols, t, p, lines = None, None, [], [], []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            header = fields
            cols = _pick(path, lineno, header)
            continue
        if len(fields) != len(header):
            raise FitError(f"{path} line {lineno}: {len(fields)} fields, the header has "
                           f"{len(header)}")
        row = []
        for i in (cols[0], cols[1]):
            try:
                row.append(float(fields[i]))
            except ValueError:
                raise FitError(f"{path} line {lineno}: cannot read '{fields[i]}' as a "
                               "number") from None
        t.append(row[0])
        p.append(row[1])
        lines.append(lineno)
    if header is None:
        raise FitError(f"{path}: no header line; expected e.g. 't_s,p_gauge_Pa' or "
                       "'time [ms],pressure [kPa]'")
    trace = Trace(np.asarray(t, float) * cols[2], np.asarray(p, float) * cols[3],
                  absolute=cols[4], source=str(path), lines=np.asarray(lines, int))
    _validate(trace, None)
    return trace


def _pick(path, lineno, header):
    found = {}
    for i, name in enumerate(header):
        kind, unit, absolute = _column(name)
        if kind is None:
            continue
        if kind in found:
            raise FitError(f"{path} line {lineno}: two {kind} columns ('{header[found[kind][0]]}'"
                           f" and '{name}'); give one")
        found[kind] = (i, unit, absolute)
    if len(found) < 2:
        raise FitError(f"{path} line {lineno}: header '{','.join(header)}' needs a time column "
                       "and a pressure column with units, e.g. 't_s,p_gauge_Pa', "
                       "'time [ms],pressure [kPa]' or 't_s,p_abs_kPa' (absolute)")
    (it, ut, _), (ip, up, absolute) = found["time"], found["pressure"]
    try:
        ft, fp = unit_factor(ut, "time"), unit_factor(up, "pressure")
    except SceneError as err:
        raise FitError(f"{path} line {lineno}: {err}") from None
    return it, ip, ft, fp, absolute


def as_trace(data) -> Trace:
    """A :class:`Trace` from a path, a Trace, a (t [s], p_gauge [Pa]) pair or a dict with
    ``t`` and ``p_gauge`` (or ``p_abs``) arrays in SI."""
    if isinstance(data, Trace):
        return data
    if isinstance(data, (str, Path)):
        return load_trace(data)
    if isinstance(data, dict):
        absolute = "p_abs" in data
        key = "p_abs" if absolute else "p_gauge"
        if "t" not in data or key not in data:
            raise FitError("data: a dict needs 't' [s] and 'p_gauge' (or 'p_abs') [Pa]")
        t, p = data["t"], data[key]
    elif isinstance(data, (tuple, list)) and len(data) == 2:
        t, p, absolute = data[0], data[1], False
    else:
        raise FitError(f"data: expected a CSV path, a Trace, (t, p_gauge) or a dict; got "
                       f"{type(data).__name__}")
    try:
        t, p = np.asarray(t, float).ravel(), np.asarray(p, float).ravel()
    except (TypeError, ValueError):
        raise FitError("data: t and p must be arrays of numbers") from None
    if t.shape != p.shape:
        raise FitError(f"data: t has {t.size} values, p has {p.size}")
    return Trace(t, p, absolute=absolute, source="data")


def _validate(trace, n_free):
    t, p = trace.t, trace.p
    for name, values in (("time", t), ("pressure", p)):
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise FitError(f"{trace.where(i)}: {name} {values[i]} is not a finite number")
    if t.size and t[0] < 0:
        raise FitError(f"{trace.where(0)}: time {t[0]:g} s is negative (the scene starts at "
                       "t = 0)")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise FitError(f"{trace.where(i)}: time {t[i]:g} s is not after the previous "
                       f"{t[i - 1]:g} s (times must increase strictly)")
    if t.size == 0:
        raise FitError(f"{trace.source}: no data rows")
    need = max(n_free or 0, 2)
    if n_free is not None and t.size < need:
        raise FitError(f"{trace.source}: {t.size} data point{'s' * (t.size != 1)} for "
                       f"{n_free} free parameter{'s' * (n_free != 1)}; need at least {need}")


def noise_level(p):
    """Robust estimate of the white noise of the samples ``p`` [Pa] (MAD of the second
    differences, which a smooth signal hardly moves)."""
    d2 = np.diff(np.asarray(p, float), 2)
    if d2.size < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def detect_jumps(t, p, threshold):
    """Jumps of the trace: one-sample changes that differ from both neighbouring changes (the
    local slope on either side; a jump next to a steep stretch or another jump differs from
    both) by more than ``threshold`` [Pa], kept where largest among their same-sign
    neighbours. [{"i", "t_lo", "t_hi", "jump_pa", "kind"}]: the jump lies between
    samples i and i + 1; a drop is a ``snap``, a rise a ``snap_back``."""
    d = np.diff(np.asarray(p, float))
    n = d.size
    if n == 0:
        return []
    pad = np.pad(d, 1, mode="edge")
    left, right = d - pad[0:n], d - pad[2:n + 2]
    e = np.where(np.abs(left) < np.abs(right), left, right)  # vs the closer neighbour slope
    out = []
    for i in np.flatnonzero(np.abs(e) > threshold):
        s = np.sign(e[i])
        left = e[i - 1] if i > 0 else 0.0
        right = e[i + 1] if i + 1 < n else 0.0
        if (np.sign(left) == s and abs(left) > abs(e[i])) or \
                (np.sign(right) == s and abs(right) >= abs(e[i])):
            continue
        out.append({"i": int(i), "t_lo": float(t[i]), "t_hi": float(t[i + 1]),
                    "jump_pa": float(d[i]), "kind": "snap" if s < 0 else "snap_back"})
    return out


# ============================================================================ the problem
class _Problem:
    """Residuals of the free parameters u (module docstring)."""

    def __init__(self, scene, trace, frees, model):
        self.scene, self.trace, self.frees, self.model = scene, trace, frees, model
        self.t, self.y = trace.t, trace.p
        self.n = self.t.size
        self.t_last = float(self.t[-1])
        self.t_ext = 1.5 * self.t_last + 10 * float(np.median(np.diff(self.t)))
        self.eps = 1e-10 * self.t_ext
        self.runs = 0
        self.run_s = 0.0
        self.level = None
        self.events = None  # data events, set by setup()

    # ---------------------------------------------------------------- model runs
    def scene_at(self, u):
        scene = self.scene
        for f, uk in zip(self.frees, u):
            scene = scene.with_parameter(f.path, f.from_u(float(uk)))
        return scene

    def _run(self, scene, times):
        from ..solve.simulation import simulate

        start = time.perf_counter()
        self.runs += 1
        try:
            result = simulate(scene, self.t_ext, model=self.model, save_at=times)
        finally:
            self.run_s += time.perf_counter() - start
        self.level = result.model
        return result

    def _values(self, result, times, scene):
        st = np.asarray(result.series["t"], float)
        idx = np.clip(np.searchsorted(st, times, side="left"), 0, st.size - 1)
        if np.any(np.abs(st[idx] - times) > 1e-9 * max(1.0, self.t_ext)):
            raise MetacapError("internal: the model did not return the requested times")
        p = np.asarray(result.series["p_gauge"], float)[idx]
        return p + scene.p0 if self.trace.absolute else p

    @staticmethod
    def model_events(result):
        return [{"t_s": float(e["t_s"]), "kind": e["kind"],
                 "jump_pa": float(e.get("p_after_pa", math.nan) - e.get("p_pa", math.nan))}
                for e in result.events if e["kind"] in SNAP_KINDS]

    # ---------------------------------------------------------------- setup
    def setup(self, u0):
        """Find the data's jumps (threshold from the start's events) and check that they can
        be paired with the model's; the residual scale of invalid points."""
        scene = self.scene_at(u0)
        result = self._run(scene, self.t)
        model_ev = self.model_events(result)
        sigma = noise_level(self.y)
        jumps = [abs(e["jump_pa"]) for e in model_ev if math.isfinite(e["jump_pa"])]
        scale = 0.3 * min(jumps) if jumps else 0.05 * float(np.ptp(self.y))
        self.sigma0 = sigma
        self.threshold = max(8.0 * math.sqrt(2.0) * sigma, scale)
        self.events = detect_jumps(self.t, self.y, self.threshold)
        src = self.trace.source
        inside = [e for e in model_ev if e["t_s"] < self.t_last]
        if not self.events and inside:
            raise FitError(f"{src}: the trace never snaps (no pressure jump above "
                           f"{self.threshold / 1e3:.3g} kPa), but scene '{self.scene.name}' "
                           f"{inside[0]['kind'].replace('_', ' ')}s at t = "
                           f"{inside[0]['t_s']:.4g} s at the start values; check the file, its "
                           "units, or the start values")
        if self.events and not model_ev:
            e = self.events[0]
            raise FitError(f"{src}: the trace jumps by {e['jump_pa'] / 1e3:.3g} kPa at t = "
                           f"{e['t_hi']:.4g} s, but scene '{self.scene.name}' does not snap "
                           f"before {self.t_ext:.4g} s at the start values; give start values "
                           "closer to the recording")
        for k, (de, me) in enumerate(zip(self.events, model_ev)):
            if de["kind"] != me["kind"]:
                raise FitError(f"{src}: jump {k + 1} of the trace (t = {de['t_hi']:.4g} s, "
                               f"{de['jump_pa'] / 1e3:+.3g} kPa) is a {de['kind']}, event "
                               f"{k + 1} of the scene at the start values is a {me['kind']} "
                               f"(t = {me['t_s']:.4g} s); the events cannot be paired")
        self.brackets = np.array([[e["t_lo"], e["t_hi"]] for e in self.events]).reshape(-1, 2)
        self.weights = np.array([abs(e["jump_pa"]) / (e["t_hi"] - e["t_lo"])
                                 for e in self.events])
        if self.weights.size:
            self.w_extra = float(np.mean(self.weights))
        elif jumps:
            self.w_extra = max(jumps) / float(np.median(np.diff(self.t)))
        else:
            self.w_extra = 0.0
        self.dt = float(np.median(np.diff(self.t)))
        idx = np.array([e["i"] for e in self.events], int)
        self.piece = np.searchsorted(idx, np.arange(self.n), side="left")
        self.n_rows = self.n + len(self.events) + 1
        self.penalty = 10.0 * (float(np.ptp(self.y)) + 1e3)
        self.start_result = result

    # ---------------------------------------------------------------- residuals
    def residuals(self, u, full=False):
        try:
            scene = self.scene_at(u)
            result = self._run(scene, self.t)
            model_ev = self.model_events(result)
            if not all(d["kind"] == m["kind"] for d, m in zip(self.events, model_ev)):
                raise FitError("the model's events no longer pair with the trace's")
            r, values, misfit = self._compare(scene, result, model_ev)
        except MetacapError:
            if full:
                raise
            return np.full(self.n_rows, self.penalty)
        if full:
            return r, result, values, model_ev, misfit
        return r

    def _compare(self, scene, result, model_ev):
        """Residuals [samples, events] for the model run ``result`` (module docstring)."""
        tm = np.array([e["t_s"] for e in model_ev])
        n_d, n_m, a = len(self.events), tm.size, self.dt
        ev_rows = np.zeros(n_d + 1)
        shift = np.zeros(n_d + 1)  # piece j follows data event j - 1
        misfit = False
        for k in range(n_d):
            lo, hi = self.brackets[k]
            if k < n_m:
                delta = tm[k] - min(max(tm[k], lo), hi)
            else:  # the model's event is later than it simulates
                delta = self.t_ext - hi
            misfit |= abs(delta) > 0
            d = max(abs(delta) - a, 0.0)  # a smooth dead zone of one sample interval
            shift[k + 1] = s = math.copysign(d * d / (d + a), delta) if d > 0 else 0.0
            ev_rows[k] = self.weights[k] * s
        if n_m > n_d and tm[n_d] < self.t_last:  # a model event the trace does not show
            ev_rows[n_d] = self.w_extra * (tm[n_d] - self.t_last)
            misfit = True
        # model piece of each sample (by the data's events) and its time span [A, B]
        j = np.minimum(self.piece, n_m)
        starts = np.concatenate([[0.0], tm])
        ends = np.concatenate([tm, [self.t_ext]])
        A, B = starts[j], ends[j]
        tau = self.t + np.where(self.piece <= n_m, shift[np.minimum(self.piece, n_d)], 0.0)
        eps = self.eps
        lo = np.where(j > 0, A + eps, 0.0)
        hi = np.where(j < n_m, B - eps, self.t_ext)
        inside = (tau >= lo) & (tau <= hi)
        if inside.all() and np.array_equal(tau, self.t):
            values = self._values(result, self.t, scene)
        else:
            # outside its model piece a sample is compared with the piece continued linearly
            # (secant over one sample interval), at most EXTRAPOLATE intervals far
            used = np.unique(j[~inside])
            width = ends[used] - starts[used]
            h = np.minimum(a, 0.5 * width)
            edges = np.concatenate([starts[used] + eps, starts[used] + h,
                                    ends[used] - h, ends[used] - eps])
            edges = np.clip(edges, 0.0, self.t_ext)
            want = np.concatenate([np.clip(tau[inside], 0.0, self.t_ext), edges])
            times, inverse = np.unique(want, return_inverse=True)
            again = self._run(scene, times)
            got = self._values(again, times, scene)[inverse]
            values = np.empty(self.n)
            values[inside] = got[:inside.sum()]
            m = used.size
            e = got[inside.sum():]
            a0, a1, b1, b0 = e[:m], e[m:2 * m], e[2 * m:3 * m], e[3 * m:]
            slope_a = (a1 - a0) / np.maximum(h - eps, eps)
            slope_b = (b0 - b1) / np.maximum(h - eps, eps)
            out = ~inside
            where = np.searchsorted(used, j[out])
            limit = EXTRAPOLATE * a
            before = tau[out] < lo[out]
            dist_a = np.clip(tau[out] - (starts[used] + eps)[where], -limit, 0.0)
            dist_b = np.clip(tau[out] - (ends[used] - eps)[where], 0.0, limit)
            values[out] = np.where(before, a0[where] + slope_a[where] * dist_a,
                                   b0[where] + slope_b[where] * dist_b)
        return np.concatenate([values - self.y, ev_rows]), values, misfit

    def jacobian(self, u, *_):
        u = np.asarray(u, float)
        cols = []
        lo, hi = self.u_bounds
        for k in range(u.size):
            up, down = u.copy(), u.copy()
            h = FD_STEP
            up[k] = min(u[k] + h, hi[k])
            down[k] = max(u[k] - h, lo[k])
            cols.append((self.residuals(up) - self.residuals(down)) / (up[k] - down[k]))
        return np.stack(cols, axis=1)


# ============================================================================ result
@dataclass
class FitResult:
    """Estimates (SI, by path), their standard errors (None when the data cannot determine
    them) and correlation matrix, the fit's quality and the data and model it compared."""

    scene: object
    names: list
    values: dict
    stderr: dict
    start: dict
    correlation: np.ndarray | None
    rms_pa: float
    sigma_pa: float
    noise_pa: float
    lack_of_fit: bool
    iterations: int
    evaluations: int
    converged: bool
    message: str
    identifiable: bool
    run_s: float
    model: str
    trace: Trace
    fit_pa: np.ndarray
    residuals_pa: np.ndarray
    data_events: list = field(default_factory=list)
    model_events: list = field(default_factory=list)
    frees: list = field(default_factory=list, repr=False)

    def to_dict(self):
        """The JSON contract of ``metacap-sim fit --json`` (SI)."""
        corr = None if self.correlation is None else [
            [None if not math.isfinite(v) else float(v) for v in row]
            for row in self.correlation]
        return {"parameters": {n: {"value": self.values[n], "stderr": self.stderr[n]}
                               for n in self.names},
                "correlation": corr, "rms_pa": self.rms_pa, "noise_pa": self.noise_pa,
                "lack_of_fit": self.lack_of_fit,
                "iterations": self.iterations, "converged": self.converged,
                "message": self.message}

    def summary(self):
        """Human-readable lines: one per parameter (display units), then the fit's quality."""
        lines = []
        for f in self.frees:
            v, s = self.values[f.path], self.stderr[f.path]
            err = "" if s is None else f" +- {f.show(s)} ({100 * s / abs(v):.2g} %)"
            lines.append(f"  {f.path} = {f.show(v)}{err}  (start {f.show(self.start[f.path])})")
        lines.append(f"  rms {self.rms_pa:.4g} Pa (the trace's noise {self.noise_pa:.3g} Pa) "
                     f"over {self.trace.t.size} points, "
                     f"{len(self.data_events)} events; {self.iterations} iterations, "
                     f"{self.evaluations} runs ({self.model} model), {self.run_s:.2f} s")
        if self.correlation is not None and len(self.names) > 1:
            for i in range(len(self.names)):
                for j in range(i):
                    lines.append(f"  r({self.names[i]}, {self.names[j]}) = "
                                 f"{self.correlation[i, j]:+.3f}")
        lines.append(f"  {'converged' if self.converged else 'NOT converged'}: {self.message}")
        return lines

    def plot(self, path):
        """Data, fit and residuals against time, the trace's jumps (grey bands) and the
        model's events (dashed) marked."""
        import matplotlib.pyplot as plt

        tr = self.trace
        fig, (ax, ax_r) = plt.subplots(2, 1, figsize=(8, 6), sharex=True,
                                       gridspec_kw={"height_ratios": [3, 1]})
        label = "absolute" if tr.absolute else "gauge"
        ax.plot(tr.t, tr.p / 1e3, ".", ms=3, color="0.4", label="data")
        ax.plot(tr.t, self.fit_pa / 1e3, "-", lw=1.2, color="C0", label="fit")
        ax_r.plot(tr.t, self.residuals_pa, ".", ms=2, color="C3")
        ax_r.axhline(0.0, color="0.5", lw=0.8)
        for k, e in enumerate(self.data_events):
            for a in (ax, ax_r):
                a.axvspan(e["t_lo"], e["t_hi"], color="0.85", lw=0,
                          label="data jump" if (k == 0 and a is ax) else None)
        for k, e in enumerate(ev for ev in self.model_events if ev["t_s"] <= tr.t[-1]):
            for a in (ax, ax_r):
                a.axvline(e["t_s"], color="C1", lw=0.8, ls="--",
                          label="model event" if (k == 0 and a is ax) else None)
        ax.set_ylabel(f"{label} pressure [kPa]")
        ax_r.set_ylabel("residual [Pa]")
        ax_r.set_xlabel("time [s]")
        names = ", ".join(f"{f.path} = {f.show(self.values[f.path])}" for f in self.frees)
        ax.set_title(f"{self.scene.name}: {names}; rms {self.rms_pa:.3g} Pa", fontsize=9)
        ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)

    def scene_text(self, source, destination=None):
        """The scene file ``source`` (a path or a shipped scene name) with the fitted values
        written in (SI, with their units), as text that loads as is from the folder of
        ``destination`` (a relative law path is made absolute when the folder changes)."""
        return fitted_scene_text(source, self.scene, self.frees, destination,
                                 note=f"fitted by metacap-sim fit to {self.trace.source}: "
                                      f"rms {self.rms_pa:.4g} Pa")

    def write_scene(self, path, source):
        """Write :meth:`scene_text` to ``path`` (never the source itself)."""
        from ..network.scene_file import scene_files

        src = scene_files(source)[0]
        path = Path(path)
        if path.exists() and path.resolve() == src.resolve():
            raise FitError(f"{path}: is the input scene file; write the fitted scene elsewhere")
        path.write_text(self.scene_text(source, path), encoding="utf-8")
        return path


# ============================================================================ the fit
def fit(scene, data, free, bounds=None, start=None, *, model=None, max_evaluations=200,
        ftol=1e-10, xtol=1e-9, correlation_limit=CORRELATED,
        cusp_samples="exclude") -> FitResult:
    """Fit the parameters ``free`` (paths, or one comma-separated string) of ``scene`` to the
    pressure trace ``data`` (a CSV path, a :class:`Trace`, or (t [s], p_gauge [Pa]) arrays).

    ``bounds``: {path: (lo, hi)} or "PATH=LO:HI,..." (values SI numbers or quantities with
    units, either may be None/empty); ``start``: {path: value} or "PATH=VALUE,..." (default
    the scene's own values). ``model``: the level (None: the scene's, ``auto`` the cheapest).
    ``max_evaluations``: residual evaluations of the optimiser (each Jacobian costs 2 per free
    parameter more). ``correlation_limit``: |r| above which two parameters are reported as
    inseparable. ``cusp_samples``: ``"exclude"`` (default) leaves the samples next to an
    event out of the Jacobian of the covariance, ``"include"`` keeps them (module docstring,
    Uncertainty). Returns a :class:`FitResult`; an identifiability problem is in its
    ``message`` and a :class:`MetacapWarning`. See the module docstring for the method.
    """
    from scipy.optimize import least_squares

    clock = time.perf_counter()
    trace = as_trace(data)
    frees = _free_parameters(scene, free, bounds, start)
    _validate(trace, len(frees))
    problem = _Problem(scene, trace, frees, model)
    u0 = np.array([f.to_u(f.start) for f in frees])
    lo = np.array([f.to_u(f.lo) for f in frees])
    hi = np.array([f.to_u(f.hi) for f in frees])
    problem.u_bounds = (lo, hi)
    try:
        problem.scene_at(u0)
    except SceneError as err:
        raise FitError(f"start: {err}") from None
    problem.setup(u0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sol = least_squares(problem.residuals, u0, jac=problem.jacobian, bounds=(lo, hi),
                            method="trf", x_scale=1.0, ftol=ftol, xtol=xtol, gtol=1e-12,
                            max_nfev=max_evaluations)
    u = sol.x
    r, result, values, _, misfit = problem.residuals(u, full=True)
    fitted = problem.scene_at(u)
    n, p = trace.t.size, len(frees)
    samples = r[:n]
    rss = float(samples @ samples)
    rms = math.sqrt(rss / n)
    dof = n - p
    s2 = rss / dof if dof > 0 else math.nan
    jac = np.asarray(sol.jac, float)[:n]  # the samples' rows: the likelihood's
    if cusp_samples == "exclude":  # (module docstring, Uncertainty)
        near = np.zeros(n, bool)
        for e in problem.events:
            near[e["i"]:e["i"] + 2] = True
        for e in problem.model_events(result):
            near |= np.abs(trace.t - e["t_s"]) < problem.dt
        if np.count_nonzero(~near) > p:
            jac = jac[~near]
    names = [f.path for f in frees]
    vals = {f.path: f.from_u(float(uk)) for f, uk in zip(frees, u)}
    stderr = {name: None for name in names}
    corr, notes, identifiable = None, [], True
    norms = np.linalg.norm(jac, axis=0)
    if np.any(norms == 0) or not np.all(np.isfinite(jac)):
        k = int(np.argmin(np.where(np.isfinite(norms), norms, 0.0)))
        notes.append(f"not identifiable: '{names[k]}' does not change the simulated trace")
        identifiable = False
    else:
        js = jac / norms
        sv, vt = np.linalg.svd(js, full_matrices=False)[1:]
        cond = sv[0] / sv[-1] if sv[-1] > 0 else math.inf
        if cond > SINGULAR:
            v = np.abs(vt[-1])
            a, b = np.argsort(v)[::-1][:2] if p > 1 else (0, 0)
            notes.append(f"not identifiable: the data cannot separate '{names[a]}' and "
                         f"'{names[b]}' (singular Jacobian, condition number {cond:.2g})")
            identifiable = False
        else:
            cov_s = np.linalg.inv(js.T @ js)
            cov = cov_s / np.outer(norms, norms) * s2
            sd = np.sqrt(np.diag(cov))
            corr = cov / np.outer(sd, sd) if np.all(sd > 0) else None
            if corr is not None:
                np.fill_diagonal(corr, 1.0)
            for f, uk, sdk in zip(frees, u, sd):
                if math.isfinite(sdk):
                    stderr[f.path] = (f.from_u(float(uk)) * float(sdk) if f.log
                                      else float(sdk) * f.factor)
            if corr is not None and p > 1:
                off = np.abs(corr - np.eye(p))
                i, j = np.unravel_index(np.argmax(off), off.shape)
                if off[i, j] > correlation_limit:
                    notes.append(f"poorly identifiable: '{names[min(i, j)]}' and "
                                 f"'{names[max(i, j)]}' are correlated (r = "
                                 f"{corr[i, j]:+.4f}); the data hardly separate them")
                    identifiable = False
            if dof <= 0:
                notes.append("no degrees of freedom left for the residual variance")
    noise, lack = _lack_of_fit(trace, s2, p0=fitted.p0 if trace.absolute else None)
    if lack:
        notes.insert(0, lack)
    if misfit:
        notes.append("the model's events do not all fall between the same samples as the "
                     "trace's")
    converged = bool(sol.status > 0)
    at_bound = [f.path for f, uk, a, b in zip(frees, u, lo, hi)
                if min(uk - a, b - uk) < 1e-6 * max(1.0, abs(uk))]
    if at_bound:
        notes.append(f"at a bound: {', '.join(at_bound)}")
    message = "; ".join([sol.message.rstrip(".")] + notes)
    for note in notes:
        if note.startswith(("not identifiable", "poorly identifiable", "lack of fit")):
            warnings.warn(note, MetacapWarning, stacklevel=2)
    full_events = [dict(e) for e in problem.model_events(result)]
    return FitResult(scene=fitted, names=names, values=vals, stderr=stderr,
                     start={f.path: f.start for f in frees}, correlation=corr,
                     rms_pa=rms, sigma_pa=math.sqrt(s2) if math.isfinite(s2) else math.nan,
                     noise_pa=noise, lack_of_fit=bool(lack),
                     iterations=int(sol.njev or 0), evaluations=problem.runs,
                     converged=converged, message=message, identifiable=identifiable,
                     run_s=time.perf_counter() - clock, model=problem.level, trace=trace,
                     fit_pa=values, residuals_pa=samples,
                     data_events=[{k: v for k, v in e.items() if k != "i"}
                                  for e in problem.events],
                     model_events=full_events, frees=frees)


def _lack_of_fit(trace, s2, p0=None):
    """(noise level [Pa], None or the note) of a fit whose residual variance is ``s2`` [Pa^2]
    (module docstring, Quality). ``p0`` [Pa] for an absolute trace: one below half of it is
    likely gauge."""
    noise = max(noise_level(trace.p), NOISE_FLOOR * float(np.ptp(trace.p)))
    if not (math.isfinite(s2) and noise > 0 and math.sqrt(s2) > LACK_OF_FIT * noise):
        return noise, None
    hint = "check the units of the trace and the scene's components"
    if p0 is not None and np.median(trace.p) < 0.5 * p0:
        hint = (f"the absolute trace lies below half the ambient {p0 / 1e3:.4g} kPa: is the "
                "column gauge pressure? name it p_gauge_... or p_...")
    return noise, (f"lack of fit: the residual (sigma {math.sqrt(s2):.4g} Pa) is "
                   f"{math.sqrt(s2) / noise:.3g} times the trace's noise ({noise:.3g} Pa, "
                   f"from its second differences), above {LACK_OF_FIT:g}: the model does not "
                   f"describe the data; {hint}")


# ============================================================================ scene files
_HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
_ARRAY = re.compile(r"^\s*\[\[")
_KEYLINE = re.compile(r"^(\s*)([A-Za-z0-9_\-]+)\s*=\s*(.*)$")


def _section_name(text):
    head, _, rest = text.partition(".")
    return f"{head.strip()}.{rest.strip().strip(chr(34)).strip(chr(39))}" if rest else head


def _value_text(f, value):
    if not f.si:
        return repr(float(value))
    return f'"{float(value):.12g} {f.si}"'


def fitted_scene_text(source, scene, frees, destination=None, note=""):
    """The TOML text of the scene file ``source`` with each free parameter's value from
    ``scene`` written in SI with its unit (comments and layout kept; the old value is left
    in a comment). Checked by loading it back."""
    import tomllib

    from ..laws.library import shipped_law_names
    from ..network.scene_file import scene_files, scene_from_dict

    src = scene_files(source)[0]
    text = src.read_text(encoding="utf-8")
    doc = tomllib.loads(text)
    comps = doc.get("components", {})
    by_type = {}
    for name, table in comps.items():
        if isinstance(table, dict):
            by_type.setdefault(table.get("type"), name)
    prm = scene.parameters()
    edits, drops = {}, {}  # section -> {key: text}, section -> {keys}
    for f in frees:
        value = prm[f.path]
        if f.path == "p0":
            edits.setdefault("", {})["p0"] = _value_text(f, value)
            continue
        head = f.path.split(".")[0]
        comp = by_type.get(head) if head in ("chamber", "cap") else head
        if comp not in comps:
            raise FitError(f"{src}: no component for parameter '{f.path}'")
        section = f"components.{comp}"
        edits.setdefault(section, {})[f.field] = _value_text(f, value)
        if f.field == "conductance" and "diameter" in comps[comp]:
            drops.setdefault(section, set()).update({"diameter", "cd"})
            if "b" not in comps[comp]:
                prefix = f.path.rsplit(".", 1)[0]
                edits[section].setdefault("b", repr(float(prm[prefix + ".b"])))
    move = destination is not None and Path(destination).resolve().parent != src.resolve().parent
    lines = text.splitlines()
    out, section, done, last_key = [], "", set(), {}
    first_header = None
    for line in lines:
        if _ARRAY.match(line):
            section = "[[array]]"
            first_header = len(out) if first_header is None else first_header
            out.append(line)
            continue
        header = _HEADER.match(line)
        if header:
            section = _section_name(header.group(1))
            first_header = len(out) if first_header is None else first_header
            out.append(line)
            last_key[section] = len(out) - 1
            continue
        key = _KEYLINE.match(line)
        if key and section in edits and key.group(2) in edits[section]:
            name = key.group(2)
            out.append(f"{key.group(1)}{name} = {edits[section][name]}  "
                       f"# fitted (was {key.group(3).strip()})")
            done.add((section, name))
        elif key and key.group(2) in drops.get(section, ()):
            out.append(f"# {line.strip()}  (replaced by the fitted conductance)")
        elif key and move and key.group(2) in ("law", "table"):
            try:
                old = tomllib.loads(f"x = {key.group(3)}")["x"]
            except tomllib.TOMLDecodeError:
                old = None
            if isinstance(old, str) and old not in shipped_law_names() \
                    and not Path(old).is_absolute() and (src.parent / old).exists():
                out.append(f'{key.group(1)}{key.group(2)} = '
                           f'"{(src.parent / old).resolve().as_posix()}"')
            else:
                out.append(line)
        else:
            out.append(line)
        if key and section not in ("[[array]]",):
            last_key[section] = len(out) - 1
    # keys the file did not have: after the last key of their table
    inserts = []
    for section, keys in edits.items():
        for name, value in keys.items():
            if (section, name) in done:
                continue
            if section == "":
                at = (first_header if first_header is not None else len(out)) - 1
                at = max(last_key.get("", at), -1)
            elif section in last_key:
                at = last_key[section]
            else:
                raise FitError(f"{src}: no table [{section}] for the fitted '{name}'")
            inserts.append((at, f"{name} = {value}  # fitted"))
    for at, line in sorted(inserts, key=lambda x: -x[0]):
        out.insert(at + 1, line)
    if note:
        out.insert(0, f"# {note}")
    new = "\n".join(out) + "\n"
    folder = Path(destination).resolve().parent if destination is not None else src.parent
    try:
        loaded = scene_from_dict(tomllib.loads(new), name=src.stem, folder=folder)
    except (MetacapError, tomllib.TOMLDecodeError) as err:
        raise FitError(f"internal: the fitted scene file does not load back ({err})") from None
    back = loaded.parameters()
    for f in frees:
        key = f.path
        if not math.isclose(back[key], prm[key], rel_tol=1e-9, abs_tol=1e-300):
            raise FitError(f"internal: '{f.path}' reads back as {back[key]!r}, not "
                           f"{prm[key]!r}")
    return new


def synthetic_trace(scene, t1, rate, noise_pa, seed=0, *, absolute=False):
    """A recording made by the model itself: ``scene`` sampled at ``rate`` [Hz] from 0 to
    ``t1`` [s] with Gaussian noise of ``noise_pa`` [Pa] (NumPy generator ``seed``)."""
    from ..solve.simulation import simulate

    t = np.arange(0.0, t1, 1.0 / rate)
    result = simulate(scene, t1, save_at=t)
    st = np.asarray(result.series["t"])
    idx = np.searchsorted(st, t, side="left")
    p = np.asarray(result.series["p_gauge"], float)[idx]
    rng = np.random.default_rng(seed)
    p = p + noise_pa * rng.standard_normal(p.size)
    if absolute:
        p = p + scene.p0
    return Trace(t, p, absolute=absolute, source=f"synthetic {scene.name}")


def write_trace(trace, path, unit="kPa", comments=()):
    """Write ``trace`` as CSV (``t_s,p_gauge_kPa`` or ``t_s,p_abs_kPa``), after the
    ``comments`` lines (each written as ``# ...``)."""
    factor = unit_factor(unit, "pressure")
    col = f"p_{'abs' if trace.absolute else 'gauge'}_{unit}"
    head = "".join(f"# {line}\n" for line in comments)
    rows = "\n".join(f"{t:.6f},{p / factor:.6f}" for t, p in zip(trace.t, trace.p))
    Path(path).write_text(f"{head}t_s,{col}\n{rows}\n", encoding="utf-8")
    return Path(path)


__all__ = ["FitError", "FitResult", "Trace", "as_trace", "detect_jumps", "fit",
           "fitted_scene_text", "load_trace", "noise_level", "parse_parameter_value",
           "synthetic_trace", "write_trace"]
