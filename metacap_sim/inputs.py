"""Coercion of the values users pass from Python, shared by every public entry point.

Numbers may be Python or NumPy numbers or 0-d arrays; arrays anything NumPy reads as numbers.
Strings are refused where a number is expected (a bare "10" has no unit: pass SI numbers, or
parse a quantity such as "10 mL" with :func:`metacap_sim.units.parse_quantity`). A law may be
given by name or path (:func:`metacap_sim.laws.library.get_law`), a gas model by name
(:func:`metacap_sim.physics.gas.make_gas`). Wrong types raise :class:`InputTypeError` (a TypeError),
impossible values :class:`SceneError` (a ValueError); every message is one line.
"""

from __future__ import annotations

import difflib
import math

import numpy as np

from .errors import InputTypeError, SceneError


def show(value, width=60):
    """A one-line, shortened repr of ``value`` for messages."""
    text = " ".join(repr(value).split())
    return text if len(text) <= width else text[:width - 3] + "..."


def as_instance(value, kinds, name):
    """``value`` if it is an instance of one of the classes ``kinds``, else InputTypeError."""
    kinds = kinds if isinstance(kinds, tuple) else (kinds,)
    if not isinstance(value, kinds):
        expected = " or ".join(k.__name__ for k in kinds)
        raise InputTypeError(f"{name} = {show(value)}: expected {expected}, got "
                             f"{type(value).__name__}")
    return value


def as_array(values, name, unit):
    """``values`` (a number, a sequence or an array of numbers) as a float array."""
    hint = f"pass numbers in {unit}" if unit else "pass numbers"
    if isinstance(values, (str, bytes)):
        raise InputTypeError(f"{name} = {show(values)}: a string; {hint} (or parse a "
                             "quantity with its unit by metacap_sim.units.parse_quantity)")
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError) as err:
        raise InputTypeError(f"{name} = {show(values)}: not numbers ({err}); {hint}") from None
    if arr.dtype.kind not in "iuf":
        raise InputTypeError(f"{name} = {show(values)}: not a number ({type(values).__name__}"
                             f"); {hint}")
    return arr.astype(float)


def as_number(value, name, unit=""):
    """``value`` as one float (finite or not: the caller checks its range)."""
    arr = as_array(value, name, unit)
    if arr.ndim:
        raise InputTypeError(f"{name} = {show(value)}: expected one number, got an array of "
                             f"shape {arr.shape}")
    return float(arr)


def as_positive(value, name, unit):
    """``value`` as a finite float > 0, else SceneError."""
    x = as_number(value, name, unit)
    if not (math.isfinite(x) and x > 0):
        raise SceneError(f"{name} = {x:g}: must be a finite number > 0 ({unit})")
    return x


def as_count(value, name, low=1):
    """``value`` as an integer >= ``low`` (an integral float such as 1e5 is accepted)."""
    x = as_number(value, name)
    if not (math.isfinite(x) and x.is_integer() and x >= low):
        raise SceneError(f"{name} = {value}: must be an integer >= {low}")
    return int(x)


def as_choice(value, choices, name):
    """``value`` if it is one of the strings ``choices``, else SceneError with the closest."""
    if isinstance(value, str) and value in choices:
        return value
    close = difflib.get_close_matches(str(value), list(choices), n=1, cutoff=0.5)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise SceneError(f"{name} = {show(value)}{hint}: choose one of {', '.join(choices)}")


MAX_POINTS = 1_000_000
"""The most output times (or waveform edges, or solver steps) a run takes: 8 MB a series on
the one-chamber levels; beyond it a run is refused before any work."""
NETWORK_POINTS = 50_000
"""The most output times of a run on the network engine: its output pass holds about 33 kB a
point (padded to a power of four), 2 GB at this limit."""


def as_times(values, t1, name="save_at", limit=MAX_POINTS):
    """``values`` as output times [s]: a 1-D float array of 1 to ``limit`` finite times,
    strictly increasing, inside [0, t1] (a last time within 1e-12 t1 above t1 is taken as
    t1). The one check of output times of every model level; SceneError naming ``name``."""
    ts = as_array(values, name, "s")
    rule = f"output times must be strictly increasing, inside [0, {t1:g}] s (0 to t1)"
    if ts.ndim != 1 or not ts.size:
        raise SceneError(f"{name}: got {ts.size} time(s) of shape {ts.shape}; {rule}, as a "
                         "1-D sequence of at least one")
    if ts.size > limit:
        raise SceneError(f"{name}: {ts.size:,} output times, more than the limit of "
                         f"{limit:,}; ask for fewer")
    bad = np.flatnonzero(~np.isfinite(ts) | (ts < 0) | (ts > t1 * (1 + 1e-12)))
    if bad.size:
        raise SceneError(f"{name}[{bad[0]}] = {ts[bad[0]]:g} s: {rule}")
    ts = np.minimum(ts, t1)
    bad = np.flatnonzero(np.diff(ts) <= 0)
    if bad.size:
        i = bad[0] + 1
        raise SceneError(f"{name}[{i}] = {ts[i]:g} s is not after {name}[{i - 1}] = "
                         f"{ts[i - 1]:g} s: {rule}")
    return ts
