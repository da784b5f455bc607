"""Time modulation of sources: analytic waveforms and time tables.

A :class:`Waveform` is a dimensionless factor w(t) that multiplies a source's nominal value
(a mass flow, a pump's free flow, a supply's set gauge pressure). With the phase
tau = t - start:

    square  w = high for 0 <= tau mod period < duty period, low otherwise (tau >= 0)
    sine    w = low + (high - low) (1 - cos(2 pi tau / period)) / 2       (tau >= 0)
    ramp    w = low + (high - low) clip(tau / period, 0, 1)
    step    w = high for tau >= 0

and w = low before ``start``. ``rise`` > 0 [s] turns each edge of a square or step into a
linear ramp of that duration (beginning at the edge), making w continuous.

A :class:`TableWaveform` is a time table t_k -> v_k, linearly interpolated and held at its first
and last values outside [t_0, t_n]. Its ``kind`` is ``factor`` (a dimensionless w(t) as above)
or that of the quantity it replaces (``mass_flow`` [kg/s], ``pressure``: gauge Pa), in SI.

``jump_times(t1)`` gives the times in (0, t1] where w jumps or has a kink, for an ODE solver
to stop at. ``value(t)`` works on floats, NumPy arrays and JAX arrays (inside ``jax.jit`` too).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._jax import is_jax_array
from ..errors import SceneError
from ..inputs import MAX_POINTS, as_array, as_choice, as_number
from ..units import parse_quantity, unit_factor

SHAPES = ("square", "sine", "ramp", "step")
TABLE_KINDS = ("factor", "mass_flow", "pressure")


def _xp(t):
    if is_jax_array(t):
        from .._jax import jax_numpy

        return jax_numpy()
    return np


def _unit_ramp(xp, x, width):
    """clip(x/width, 0, 1) for width > 0, the step (x >= 0) for width = 0."""
    wide = width > 0
    return xp.where(wide, xp.clip(x / xp.where(wide, width, 1.0), 0.0, 1.0),
                    xp.where(x >= 0, 1.0, 0.0))


@dataclass(frozen=True)
class Waveform:
    """A dimensionless factor w(t) of ``shape`` square, sine, ramp or step (module docstring):
    ``period`` [s] (the ramp's duration; not used by step), ``duty`` [-] in (0, 1) (square),
    levels ``low`` and ``high`` [-], ``start`` [s], edge duration ``rise`` [s] (square, step)."""

    shape: str
    period: float | None = None
    duty: float = 0.5
    low: float = 0.0
    high: float = 1.0
    start: float = 0.0
    rise: float = 0.0

    kind = "factor"

    def __post_init__(self):
        object.__setattr__(self, "shape", as_choice(self.shape, SHAPES, "waveform shape"))
        if self.shape == "step":
            if self.period is not None:
                raise SceneError("waveform period: not used by shape 'step' (leave it out)")
        else:
            if self.period is None:
                raise SceneError(f"waveform period: required by shape '{self.shape}' (> 0 s)")
            self._check("period", lambda v: v > 0, "must be > 0 s")
        self._check("duty", lambda v: 0 < v < 1, "must be in (0, 1)")
        for key in ("low", "high", "start"):
            self._check(key, lambda v: True, "must be a finite number")
        if self.shape in ("square", "step"):
            self._check("rise", lambda v: v >= 0, "must be >= 0 s")
        else:
            self._check("rise", lambda v: v == 0, f"not used by shape '{self.shape}' (leave "
                        "it out)")
        if self.shape == "square":
            edge = min(self.duty, 1.0 - self.duty) * self.period
            self._check("rise", lambda v: v <= edge, f"must be <= min(duty, 1 - duty) period "
                        f"= {edge:g} s")

    def _check(self, key, ok, rule):
        value = getattr(self, key)
        if is_jax_array(value):
            return
        value = as_number(value, f"waveform {key}")
        object.__setattr__(self, key, value)
        if not (math.isfinite(value) and ok(value)):
            raise SceneError(f"waveform {key} = {value:g}: {rule}")

    def value(self, t):
        """w(t) [-] (module docstring)."""
        xp = _xp(t)
        tau = t - self.start
        if self.shape == "square":
            phase = xp.mod(tau, self.period)
            level = (_unit_ramp(xp, phase, self.rise)
                     - _unit_ramp(xp, phase - self.duty * self.period, self.rise))
        elif self.shape == "sine":
            level = (1.0 - xp.cos(2.0 * np.pi * tau / self.period)) / 2.0
        elif self.shape == "ramp":
            level = _unit_ramp(xp, tau, self.period)
        else:
            level = _unit_ramp(xp, tau, self.rise)
        level = xp.where(tau >= 0, level, 0.0)
        return self.low + (self.high - self.low) * level

    factor = value

    def jump_times(self, t1):
        """Times in (0, t1] [s] where w jumps or has a kink (NumPy array, increasing); a
        square wave of more than MAX_POINTS / 4 periods before t1 is refused (SceneError)."""
        if self.shape == "sine":
            times = np.array([])
        elif self.shape == "ramp":
            times = self.start + np.array([0.0, self.period])
        elif self.shape == "step":
            times = self.start + np.array([0.0, self.rise])
        else:
            periods = (t1 - self.start) / self.period
            if periods > MAX_POINTS // 4:
                raise SceneError(f"waveform period = {self.period:g} s: t1 = {t1:g} s spans "
                                 f"{periods:.3g} periods, more than the limit of "
                                 f"{MAX_POINTS // 4:,} (4 edges each, {MAX_POINTS:,} solver "
                                 f"stops); use a period >= {t1 / (MAX_POINTS // 4):.3g} s or "
                                 "a shorter t1")
            first = math.floor(-self.start / self.period)
            starts = self.start + self.period * np.arange(first, first + t1 / self.period + 2)
            edges = starts[:, None] + np.array([0.0, self.rise, self.duty * self.period,
                                                self.duty * self.period + self.rise])
            times = edges[starts >= self.start].ravel()
        times = np.unique(times)
        return times[(times > 0) & (times <= t1)]


@dataclass(frozen=True, eq=False)
class TableWaveform:
    """A time table: ``times`` [s] strictly increasing (at least 2, finite), ``values`` in SI
    of ``kind`` (factor, mass_flow, pressure); linear in between, held constant outside.
    ``source`` and ``lines`` (the file's line numbers) name the rows in error messages."""

    times: np.ndarray
    values: np.ndarray
    kind: str = "factor"
    source: str = "waveform table"
    lines: tuple | None = None

    def __post_init__(self):
        times = as_array(self.times, f"{self.source} times", "s")
        values = as_array(self.values, f"{self.source} values", "SI")
        object.__setattr__(self, "kind", as_choice(self.kind, TABLE_KINDS,
                                                   f"{self.source} kind"))
        if times.ndim != 1 or times.shape != values.shape:
            raise SceneError(f"{self.source}: times and values must be 1-D and of one length "
                             f"(got shapes {times.shape} and {values.shape})")
        if len(times) < 2:
            raise SceneError(f"{self.source}: needs at least 2 rows, got {len(times)}")
        where = (lambda i: f"{self.source} line {self.lines[i]}") if self.lines else \
            (lambda i: f"{self.source} row {i + 1}")
        bad = np.flatnonzero(~(np.isfinite(times) & np.isfinite(values)))
        if bad.size:
            i = bad[0]
            raise SceneError(f"{where(i)}: time {times[i]:g} s, value {values[i]:g}: not a "
                             "finite number")
        bad = np.flatnonzero(np.diff(times) <= 0)
        if bad.size:
            i = bad[0] + 1
            raise SceneError(f"{where(i)}: time {times[i]:g} s is not after the previous "
                             f"{times[i - 1]:g} s (times must increase strictly)")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)

    @classmethod
    def from_csv(cls, path):
        """Read a two-column CSV table: ``#`` lines are comments, the header names the time
        column with its unit and the value column either ``factor`` or with a mass-flow or
        pressure unit, e.g. ``time [s],factor``, ``t_s,rate_g_s``, ``time [ms], rate [g/s]``,
        ``t_s,p_set_kPa`` (units of :mod:`metacap_sim.units`; ``_`` inside a unit reads as
        ``/``). The kind comes from the value column's unit."""
        from ..laws.loaders import read_text

        path = Path(path)
        text = read_text(path, SceneError, "the waveform table")
        header, rows, lines = None, [], []
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            fields = [f.strip() for f in line.split(",")]
            if len(fields) != 2:
                raise SceneError(f"{path} line {lineno}: {len(fields)} fields, expected 2 "
                                 "(time, value)")
            if header is None:
                header = (lineno, fields)
                continue
            try:
                rows.append([float(f) for f in fields])
            except ValueError:
                raise SceneError(f"{path} line {lineno}: cannot read '{line}' as two "
                                 "numbers") from None
            lines.append(lineno)
        if header is None:
            raise SceneError(f"{path}: no header line; expected e.g. 'time [s],factor' or "
                             "'t_s,rate_g_s'")
        lineno, (time_column, value_column) = header
        where = f"{path} line {lineno}"
        time_scale = _column_unit(time_column, ("time",), where)[1]
        kind, scale = _column_unit(value_column, ("mass_flow", "pressure"), where)
        data = np.array(rows, float).reshape(-1, 2)
        return cls(data[:, 0] * time_scale, data[:, 1] * scale, kind, str(path), tuple(lines))

    def value(self, t):
        """The table's value at ``t`` [s] (SI of ``kind``), linear in between, held outside."""
        return _xp(t).interp(t, self.times, self.values)

    def jump_times(self, t1):
        """The table's times in (0, t1] [s] (its kinks)."""
        return self.times[(self.times > 0) & (self.times <= t1)]


def _column_unit(column, kinds, where):
    """(kind, factor to SI) of a header column: ``factor`` (value columns only, kind factor),
    ``name [unit]``, ``name (unit)`` or ``name_unit``, the unit of one of ``kinds``."""
    from ..laws.loaders import _BRACKETED

    if "time" not in kinds and column.lower() in ("factor", "factor [-]", "factor []"):
        return "factor", 1.0
    match = _BRACKETED.match(column)
    parts = column.split("_")
    candidates = ([match.group(2)] if match else
                  ["/".join(parts[i:]) for i in range(len(parts) - 1, 0, -1)])
    for unit in candidates:
        for kind in kinds:
            try:
                return kind, unit_factor(unit, kind)
            except SceneError:
                pass
    wanted = "a time unit, e.g. 'time [s]' or 't_ms'" if "time" in kinds else \
        "'factor' or a mass-flow or pressure unit, e.g. 'rate [g/s]', 'rate_g_s', 'p_kPa'"
    raise SceneError(f"{where}: column '{column}' needs {wanted}")


_TOML_KEYS = {"shape": None, "period": "time", "duty": "dimensionless", "low": "dimensionless",
              "high": "dimensionless", "start": "time", "rise": "time", "table": None}


def waveform_from_toml(value, where, folder="."):
    """A Waveform from a scene's inline table, e.g. ``{ shape = "square", period = "1 s",
    duty = 0.3 }`` (times with units, bare numbers in s), or a TableWaveform from
    ``{ table = "flow.csv" }`` (a path: absolute, else against ``folder``, then the current
    directory). ``where`` names the table in errors."""
    if not isinstance(value, dict):
        raise SceneError(f"{where}: expected an inline table, e.g. {{ shape = \"square\", "
                         f"period = \"1 s\" }} or {{ table = \"flow.csv\" }}")
    for key in value:
        if key not in _TOML_KEYS:
            close = difflib.get_close_matches(str(key), list(_TOML_KEYS), n=1, cutoff=0.5)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise SceneError(f"{where}: unknown key '{key}'{hint}; valid keys: "
                             f"{', '.join(_TOML_KEYS)}")
    if "table" in value:
        if len(value) > 1:
            raise SceneError(f"{where}: 'table' takes no other keys (got "
                             f"{', '.join(k for k in value if k != 'table')})")
        return TableWaveform.from_csv(_table_path(value["table"], folder, where))
    if "shape" not in value:
        raise SceneError(f"{where}: missing 'shape' ({', '.join(SHAPES)}) or 'table'")
    args = {key: parse_quantity(v, _TOML_KEYS[key], "s" if _TOML_KEYS[key] == "time" else "",
                                f"{where} {key}")
            for key, v in value.items() if key != "shape"}
    try:
        return Waveform(value["shape"], **args)
    except SceneError as err:
        raise SceneError(f"{where}: {err}") from None


def _table_candidates(text, folder):
    """The paths a scene's ``table = "..."`` may name: as is when absolute, else against
    ``folder`` (None: a scene built from a dict, which has none), then the current directory."""
    path = Path(text)
    return [path] if path.is_absolute() or folder is None else [Path(folder) / path, path]


def _table_path(text, folder, where):
    if not isinstance(text, str):
        raise SceneError(f"{where} table: expected a file path, got {text!r}")
    tried = _table_candidates(text, folder)
    for candidate in tried:
        if candidate.is_file():
            return candidate
    raise SceneError(f"{where} table '{text}': no such file (tried "
                     f"{', '.join(map(str, tried))})")


def source_tables(component, folder):
    """The files the TOML table ``component`` of a source reads as its time table
    (``table = "flow.csv"`` or ``waveform = { table = "flow.csv" }``), found as
    :func:`waveform_from_toml` finds them; none for a file that is not there."""
    wave = component.get("waveform")
    names = (component.get("table"), wave.get("table") if isinstance(wave, dict) else None)
    found = (next((p for p in _table_candidates(text, folder) if p.is_file()), None)
             for text in names if isinstance(text, str))
    return [p for p in found if p is not None]
