"""Physical constants and the parsing of quantities written with units ("90 mL", "0.5 L/min").

Inside metacap-sim every number is SI (Pa, m^3, kg, s, K, J). Units appear only at the edges:
the CLI, scene files and tables. A small explicit table is used instead of a general unit
library so that the quasi-static CLI starts in a fraction of a second.
"""

import math
import re

from .errors import SceneError

P_ATM = 101325.0  # ambient pressure [Pa]
T_REF = 293.15  # reference temperature [K]
R_AIR = 287.05  # specific gas constant of air [J/(kg K)]
R_CO2 = 188.92  # specific gas constant of CO2 [J/(kg K)]
GAMMA_AIR = 1.4  # heat capacity ratio of air [-]
RHO_ISO8778 = 1.185  # ISO 8778 standard reference density of air [kg/m^3]

# Accepted spellings of each kind, with their factor to SI. Lookup ignores spaces, "^" and "**",
# reads "µ" as "u" and "·" as "*", and ignores letter case except for m and M, whose case is
# the meaning (milli or metre against mega): "kpa", "KPA" and "PA" are read, "mpa", "ML" and
# "MM" are refused.
_UNITS = {
    "volume": {"m3": 1.0, "dm3": 1e-3, "L": 1e-3, "cm3": 1e-6, "cc": 1e-6, "mL": 1e-6,
               "mm3": 1e-9, "uL": 1e-9},
    "pressure": {"Pa": 1.0, "hPa": 1e2, "kPa": 1e3, "MPa": 1e6, "bar": 1e5, "mbar": 1e2,
                 "psi": 6894.757293168},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0, "h": 3600.0},
    "mass": {"kg": 1.0, "g": 1e-3, "mg": 1e-6},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6},
    "force": {"N": 1.0, "mN": 1e-3, "kN": 1e3, "uN": 1e-6},
    # the mechanics of a point load: speeds, spring stiffnesses and dashpots
    "speed": {"m/s": 1.0, "mm/s": 1e-3, "cm/s": 1e-2, "km/h": 1.0 / 3.6},
    "stiffness": {"N/m": 1.0, "N/mm": 1e3, "kN/m": 1e3, "mN/mm": 1.0},
    "dashpot": {"N*s/m": 1.0, "kg/s": 1.0, "mN*s/mm": 1.0},
    # mass flows, and standard volumetric flows at the ISO 8778 reference density
    "mass_flow": {"kg/s": 1.0, "g/s": 1e-3, "mg/s": 1e-6, "g/min": 1e-3 / 60,
                  "kg/min": 1.0 / 60, "m3/s": RHO_ISO8778, "L/s": 1e-3 * RHO_ISO8778,
                  "L/min": 1e-3 / 60 * RHO_ISO8778, "mL/min": 1e-6 / 60 * RHO_ISO8778,
                  "slpm": 1e-3 / 60 * RHO_ISO8778, "sccm": 1e-6 / 60 * RHO_ISO8778},
    # volume displacement rates (a syringe pump's plunger): actual volumes per time, not the
    # standard volumes of a mass flow
    "volume_rate": {"m3/s": 1.0, "L/s": 1e-3, "L/min": 1e-3 / 60, "mL/s": 1e-6,
                    "mL/min": 1e-6 / 60, "mL/h": 1e-6 / 3600, "cm3/s": 1e-6,
                    "cm3/min": 1e-6 / 60, "uL/s": 1e-9, "uL/min": 1e-9 / 60,
                    "uL/h": 1e-9 / 3600},
    "conductance": {"m3/(s*Pa)": 1.0, "dm3/(s*bar)": 1e-8, "L/(s*bar)": 1e-8},
    "temperature": {"K": 1.0},
    "inertance": {"Pa*s2/m3": 1.0, "kg/m4": 1.0},
    "damping": {"Pa*s/m3": 1.0, "kg/(m4*s)": 1.0},
    "heat_transfer": {"W/K": 1.0, "mW/K": 1e-3},
    "density": {"kg/m3": 1.0, "g/cm3": 1e3},
    "dimensionless": {"": 1.0},
}

_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def _key(unit: str) -> str:
    """The lookup form of a unit spelling (see ``_UNITS``)."""
    unit = unit.strip().replace(" ", "").replace("^", "").replace("**", "")
    unit = unit.replace("µ", "u").replace("μ", "u").replace("·", "*")
    return "".join(c if c in "mM" else c.lower() for c in unit)


_LOOKUP = {kind: {_key(u): f for u, f in table.items()} for kind, table in _UNITS.items()}


def unit_factor(unit: str, kind: str) -> float:
    """Factor that converts a value in ``unit`` to SI for a quantity of ``kind``.

    Letter case matters only for m and M (``mL`` or ``ml``, never ``ML``; ``MPa``, never
    ``mpa``); an unknown or wrong-case spelling raises SceneError listing the accepted ones.
    """
    factor = _LOOKUP[kind].get(_key(unit))
    if factor is None:
        valid = ", ".join(u for u in _UNITS[kind] if u) or "(none)"
        raise SceneError(f"unknown {kind} unit '{unit}'; accepted: {valid} (letter case "
                         "matters only for m and M)")
    return factor


def parse_quantity(text, kind: str, default_unit: str, name: str = "value") -> float:
    """Parse ``text`` (a number, or a number followed by a unit) into SI.

    A bare number is read in ``default_unit``. Units accepted for each kind are those of the
    module table (for ``mass_flow``, standard volumetric flows such as ``0.5L/min`` are also
    accepted and converted with the ISO 8778 density 1.185 kg/m^3).
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        try:
            value, unit = float(text), ""
        except OverflowError:  # an int beyond the float range
            raise SceneError(f"{name}: an integer of {text.bit_length()} bits is not a finite "
                             "number") from None
    else:
        match = _NUMBER.match(str(text))
        if match is None:
            raise SceneError(f"{name}: cannot read '{text}' as a number with an optional unit")
        value, unit = float(match.group(1)), match.group(2)
    try:
        factor = unit_factor(unit or default_unit, kind)
    except SceneError as err:
        raise SceneError(f"{name}: {err}") from None
    result = value * factor
    if not math.isfinite(result):
        raise SceneError(f"{name}: '{text}' is not a finite number")
    return result


def parse_list(text: str, kind: str, default_unit: str, name: str) -> list[float]:
    """Parse a comma-separated list of quantities, e.g. ``"10mL,0.09L"``."""
    items = [item for item in str(text).split(",") if item.strip()]
    if not items:
        raise SceneError(f"{name}: expected a comma-separated list of values, got '{text}'")
    return [parse_quantity(item, kind, default_unit, name) for item in items]


def parse_dv_offset(text, name="dv_offset"):
    """A law's volume offset as written at the edges: ``"first"`` (subtract the table's
    first dV, for an FE run that does not start at 0) or a volume (a bare number in mL) [m^3]."""
    if isinstance(text, str) and text.strip().lower() == "first":
        return "first"
    return parse_quantity(text, "volume", "mL", name)
