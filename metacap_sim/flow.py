"""Flow devices: stateless laws giving a mass flow [kg/s] from the pressures around them.

ISO 6358 orifice (DESIGN.md section 1), absolute pressures p1 > p2, r = p2/p1:

    q_m = C p1 rho0 sqrt(T0/T1)                                   r <= b   (choked)
    q_m = C p1 rho0 sqrt(T0/T1) (1 - ((r - b)/(1 - b))^2)^m       b < r <= 1

with the sonic conductance C [m^3/(s Pa)] (1 dm^3/(s bar) = 1e-8 m^3/(s Pa)), the critical
pressure ratio b [-], the subsonic index m (0.5 in the 1989 standard, the default), the ISO 8778
reference rho0 = 1.185 kg/m^3, T0 = 293.15 K. Flow reverses with the pressure difference.

For m = 0.5 the law has an infinite slope dq/dp at r -> 1, which stalls implicit solvers as a
chamber empties to ambient. ``laminar_ratio`` (default 0.999) replaces the law above that
ratio by the straight line through its value at r = laminar_ratio and zero at r = 1
(continuous, finite slope; below 0.1 % of pressure difference, where real orifices are laminar
anyway). Pass ``laminar_ratio=None`` to use the pure standard law.

The functions work on floats, NumPy arrays and JAX arrays (inside ``jax.jit`` too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jax import is_jax_array
from .errors import InputTypeError, SceneError
from .inputs import as_number, show
from .units import GAMMA_AIR, R_AIR, RHO_ISO8778, T_REF


def _xp(*values):
    if any(is_jax_array(v) for v in values):
        from ._jax import jax_numpy

        return jax_numpy()
    return np


@dataclass(frozen=True)
class Orifice:
    """ISO 6358 flow device with sonic conductance ``c`` [m^3/(s Pa)], critical ratio ``b``,
    subsonic index ``m`` and the laminar blend ratio (None: off)."""

    c: float
    b: float = 0.5
    m: float = 0.5
    laminar_ratio: float | None = 0.999

    def __post_init__(self):
        _check(self, "c", "orifice conductance C", lambda v: v > 0,
               "must be > 0 m^3/(s Pa) (1 dm3/(s*bar) = 1e-8)")
        _check(self, "b", "orifice critical ratio b", lambda v: 0.0 <= v < 1.0,
               "must be in [0, 1)")
        _check(self, "m", "orifice subsonic index m", lambda v: 0.0 < v <= 1.0,
               "must be in (0, 1]")
        if self.laminar_ratio is not None:
            _check(self, "laminar_ratio", "laminar_ratio", lambda v: self.b < v < 1.0,
                   "must be in (b, 1) or None")

    @classmethod
    def from_aperture(cls, diameter, cd=0.7, gas_constant=R_AIR, gamma=GAMMA_AIR, **kw):
        """Orifice of a round aperture of ``diameter`` [m] and discharge coefficient ``cd``.

        A choked ideal nozzle of area A = cd pi d^2 / 4 passes
        q_m = A p1 psi / sqrt(R T1),  psi = sqrt(gamma) (2/(gamma+1))^((gamma+1)/(2(gamma-1))),
        so C = A psi / (rho0 sqrt(R T0)), with b = (2/(gamma+1))^(gamma/(gamma-1)) (0.528 for
        air) unless given.
        """
        diameter = as_number(diameter, "aperture diameter", "m")
        cd = as_number(cd, "discharge coefficient cd")
        if not (math.isfinite(diameter) and diameter > 0):
            raise SceneError(f"aperture diameter {diameter} m: must be > 0")
        if not (0.0 < cd <= 1.0):
            raise SceneError(f"discharge coefficient cd = {cd}: must be in (0, 1]")
        area = cd * math.pi * diameter**2 / 4.0
        psi = math.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))
        c = area * psi / (RHO_ISO8778 * math.sqrt(gas_constant * T_REF))
        kw.setdefault("b", (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0)))
        return cls(c=c, **kw)

    def mass_flow(self, p_up, p_down, temperature=T_REF, temperature_down=None):
        """Mass flow [kg/s] from the side at ``p_up`` to the side at ``p_down`` (absolute Pa;
        negative when p_down > p_up). ``temperature`` [K] is the gas's on the ``p_up`` side,
        ``temperature_down`` on the other (None: the same); the flow takes the temperature of
        the side it leaves, T1 of the ISO 6358 law, in either direction."""
        if temperature_down is not None:
            temperature = _xp(p_up, p_down, temperature).where(p_up >= p_down, temperature,
                                                               temperature_down)
        return iso6358_mass_flow(p_up, p_down, self.c, self.b, self.m, temperature,
                                 self.laminar_ratio)


def _subsonic_factor(xp, r, b, m):
    x = xp.clip((r - b) / (1.0 - b), 0.0, 1.0)
    return xp.where(r <= b, 1.0, (xp.maximum(1.0 - x * x, 0.0)) ** m)


def iso6358_mass_flow(p_up, p_down, c, b=0.5, m=0.5, temperature=T_REF, laminar_ratio=0.999):
    """ISO 6358 mass flow [kg/s] (see the module docstring), signed, in either direction."""
    xp = _xp(p_up, p_down, c, b, m, temperature)
    hi = xp.maximum(p_up, p_down)
    lo = xp.minimum(p_up, p_down)
    r = lo / hi
    phi = _subsonic_factor(xp, r, b, m)
    if laminar_ratio is not None:
        phi_l = _subsonic_factor(xp, xp.asarray(laminar_ratio), b, m)
        phi = xp.where(r > laminar_ratio, phi_l * (1.0 - r) / (1.0 - laminar_ratio), phi)
    q = c * hi * RHO_ISO8778 * xp.sqrt(T_REF / temperature) * phi
    return xp.where(p_up >= p_down, q, -q)


# --------------------------------------------------------------------------- sources
#
# A source feeds a chamber. Its law gives the mass flow q [kg/s] into the chamber from the
# chamber's absolute pressure p [Pa], the chamber temperature T [K] (for flow reversing through
# an orifice) and the mass it has delivered so far [kg] (for sources of finite content). Numbers
# may be floats or JAX values (so a sweep can vmap over them); checks skip traced values.
# ``temperature`` is the temperature of the gas the source delivers (used by the energy
# equation), ``gas_constant`` its R [J/(kg K)].


def _check(obj, key, name, ok, rule):
    """Coerce the field ``key`` of the frozen device ``obj`` to a float and check it is
    finite with ``ok(value)``, else SceneError ``name = value: rule`` (JAX values pass)."""
    value = getattr(obj, key)
    if is_jax_array(value):
        return
    value = as_number(value, name)
    object.__setattr__(obj, key, value)
    if not (math.isfinite(value) and ok(value)):
        raise SceneError(f"{name} = {value}: {rule}")


def _check_gas(obj, kind):
    """The checks every source shares: delivery temperature and gas constant > 0."""
    _check(obj, "temperature", f"{kind} temperature", lambda v: v > 0, "must be > 0 K")
    _check(obj, "gas_constant", f"{kind} gas_constant", lambda v: v > 0,
           "must be > 0 J/(kg K)")


@dataclass(frozen=True)
class ConstantMassFlow:
    """Constant mass flow:  q = q_m  [kg/s]."""

    q: float
    temperature: float = T_REF
    gas_constant: float = R_AIR

    def __post_init__(self):
        _check(self, "q", "mass flow", lambda v: True, "must be a finite number in kg/s")
        _check_gas(self, "mass flow")

    @classmethod
    def from_standard_flow(cls, q_standard, **kw):
        """A constant standard volumetric flow Q_n [m^3/s] at the ISO 8778 reference:
        q = rho0 Q_n [kg/s], rho0 = 1.185 kg/m^3 (1 L/min = 1.975e-5 kg/s)."""
        q_standard = as_number(q_standard, "standard flow", "m^3/s")
        return cls(RHO_ISO8778 * q_standard, **kw)

    def mass_flow(self, p, temperature, delivered):
        """q_m [kg/s], whatever the pressures."""
        return self.q + 0.0 * p


@dataclass(frozen=True)
class Pump:
    """Pump with a linear pressure-flow curve between free flow and stall:

        q = rho0 Q_free max(0, 1 - (p - P0)/P_stall)   [kg/s]

    Q_free [m^3/s] is the free (standard, ISO 8778) flow at zero gauge pressure, P_stall [Pa]
    the gauge pressure at which the flow stops; the pump does not run backwards.
    """

    free_flow: float
    stall_pressure: float
    p0: float = 101325.0
    temperature: float = T_REF
    gas_constant: float = R_AIR

    def __post_init__(self):
        _check(self, "free_flow", "pump free_flow", lambda v: v > 0, "must be > 0 m^3/s")
        _check(self, "stall_pressure", "pump stall_pressure", lambda v: v > 0, "must be > 0 Pa")
        _check(self, "p0", "pump p0", lambda v: v > 0, "must be > 0 Pa (absolute ambient)")
        _check_gas(self, "pump")

    def mass_flow(self, p, temperature, delivered):
        xp = _xp(p, self.free_flow, self.stall_pressure)
        return RHO_ISO8778 * self.free_flow * xp.maximum(
            0.0, 1.0 - (p - self.p0) / self.stall_pressure)


@dataclass(frozen=True)
class RegulatedSupply:
    """Supply held at the gauge pressure P_set by a (relieving) regulator, feeding through an
    ISO 6358 inlet orifice:

        q = q_ISO6358(P0 + P_set, p; C, b, m, T_up)   [kg/s]

    with T_up the supply temperature for inflow and the chamber's for backflow (the relieving
    regulator takes gas back when the chamber is above the set pressure).
    """

    pressure: float
    orifice: Orifice
    p0: float = 101325.0
    temperature: float = T_REF
    gas_constant: float = R_AIR

    def __post_init__(self):
        if not isinstance(self.orifice, Orifice):
            raise InputTypeError(f"supply orifice = {show(self.orifice)}: expected an Orifice, "
                                 f"got {type(self.orifice).__name__}")
        _check(self, "p0", "supply p0", lambda v: v > 0, "must be > 0 Pa (absolute ambient)")
        _check(self, "pressure", "supply pressure", lambda v: v > -self.p0,
               "must be above vacuum (gauge Pa)")
        _check_gas(self, "supply")

    def supply_pressure(self, delivered):
        """Absolute pressure upstream of the orifice [Pa]."""
        return self.p0 + self.pressure

    def mass_flow(self, p, temperature, delivered):
        xp = _xp(p, temperature)
        p_up = self.supply_pressure(delivered) + 0.0 * p
        t_up = xp.where(p_up >= p, self.temperature, temperature)
        o = self.orifice
        return iso6358_mass_flow(p_up, p, o.c, o.b, o.m, t_up, o.laminar_ratio)


@dataclass(frozen=True)
class CO2Canister(RegulatedSupply):
    """A CO2 canister of finite content ``mass`` [kg] behind a regulator and an inlet orifice.

    While liquid remains the canister sits at the saturation pressure p_sat(T) (CoolProp,
    evaluated once when the source is built); the regulator delivers
        p_up = min(P0 + P_set, p_sat)
    and the flow is that of :class:`RegulatedSupply` times a cut-off that ramps from 1 to 0 over
    the last 1 % of the content, q -> q clip((mass - delivered)/(0.01 mass), 0, 1), so the
    supply ends when the content is used up (the short vapour-only tail is neglected).
    R = 188.92 J/(kg K); a chamber of air counts the CO2 by its content m R (see chamber).
    """

    mass: float = 0.016
    saturation_pressure: float | None = None
    gas_constant: float = 188.92

    def __post_init__(self):
        super().__post_init__()
        _check(self, "mass", "canister mass", lambda v: v > 0, "must be > 0 kg")
        if self.saturation_pressure is None:
            object.__setattr__(self, "saturation_pressure",
                               co2_saturation_pressure(self.temperature))
        _check(self, "saturation_pressure", "canister saturation_pressure", lambda v: v > 0,
               "must be > 0 Pa")

    def supply_pressure(self, delivered):
        xp = _xp(delivered, self.pressure)
        return xp.minimum(self.p0 + self.pressure, self.saturation_pressure)

    def mass_flow(self, p, temperature, delivered):
        xp = _xp(p, delivered)
        left = xp.clip((self.mass - delivered) / (0.01 * self.mass), 0.0, 1.0)
        return super().mass_flow(p, temperature, delivered) * left


def co2_saturation_pressure(temperature=T_REF):
    """Vapour pressure of CO2 [Pa] at ``temperature`` [K] (CoolProp; below 304.13 K)."""
    if not (216.6 < float(temperature) < 304.13):
        raise SceneError(f"CO2 canister temperature {temperature} K: must be between the "
                         "triple point 216.6 K and the critical point 304.1 K")
    from CoolProp.CoolProp import PropsSI

    return float(PropsSI("P", "T", float(temperature), "Q", 0, "CarbonDioxide"))
