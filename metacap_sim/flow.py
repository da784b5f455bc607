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

Gases other than air (``edge_flow`` of the devices, with the GasProperties of
:mod:`metacap_sim.species` on each side): C is an air figure. An ideal nozzle chokes at
q_m = A p1 psi(gamma) / sqrt(R T1), psi(gamma) = sqrt(gamma) (2/(gamma+1))^((gamma+1)/(2(gamma-1))),
so another gas passes the air law times

    gas_factor(R, gamma) = sqrt(R_air / R) psi(gamma) / psi(gamma_air)     (1 for air)

with b and m kept as given. Edge devices (Orifice, Tube, CheckValve) give the signed mass flow
from node a to node b; the flow takes the gas of the side it leaves.

The functions work on floats, NumPy arrays and JAX arrays (inside ``jax.jit`` too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jax import is_jax_array
from .errors import InputTypeError, SceneError
from .inputs import as_number, show
from .species import GasProperties, pure, species_index
from .units import GAMMA_AIR, R_AIR, RHO_ISO8778, T_REF
from .waveform import TableWaveform, Waveform


def _xp(*values):
    if any(is_jax_array(v) for v in values):
        from ._jax import jax_numpy

        return jax_numpy()
    return np


@dataclass(frozen=True)
class Orifice:
    """ISO 6358 flow device with sonic conductance ``conductance`` C [m^3/(s Pa)], critical
    ratio ``b``, subsonic index ``m`` and the laminar blend ratio (None: off). The field names
    are the scene file's keys (``[components.<name>] conductance = ...``)."""

    conductance: float
    b: float = 0.5
    m: float = 0.5
    laminar_ratio: float | None = 0.999

    def __post_init__(self):
        _check_iso6358(self, "orifice", "laminar_ratio")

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
        return cls(conductance=c, **kw)

    def mass_flow(self, p_up, p_down, temperature=T_REF, temperature_down=None):
        """Mass flow [kg/s] from the side at ``p_up`` to the side at ``p_down`` (absolute Pa;
        negative when p_down > p_up). ``temperature`` [K] is the gas's on the ``p_up`` side,
        ``temperature_down`` on the other (None: the same); the flow takes the temperature of
        the side it leaves, T1 of the ISO 6358 law, in either direction."""
        if temperature_down is not None:
            temperature = _xp(p_up, p_down, temperature).where(p_up >= p_down, temperature,
                                                               temperature_down)
        return iso6358_mass_flow(p_up, p_down, self.conductance, self.b, self.m, temperature,
                                 self.laminar_ratio)

    def edge_flow(self, p_a, p_b, gas_a, gas_b):
        """Signed mass flow [kg/s] from node a to node b (absolute Pa; GasProperties of each
        side): q = gas_factor(R1, gamma1) q_ISO6358(p_a, p_b; T1), with T1, R1, gamma1 those of
        the side the flow leaves. Equals :meth:`mass_flow` for air."""
        xp = _xp(p_a, p_b, *gas_a, *gas_b)
        up = _upstream(xp, p_a >= p_b, gas_a, gas_b)
        q = iso6358_mass_flow(p_a, p_b, self.conductance, self.b, self.m, up.temperature,
                              self.laminar_ratio)
        return q * gas_factor(up.gas_constant, up.gamma)


def _upstream(xp, forward, gas_a, gas_b):
    """GasProperties of side a where ``forward``, else of side b."""
    return GasProperties(*(xp.where(forward, a, b) for a, b in zip(gas_a, gas_b)))


def _psi(xp, gamma):
    return xp.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))


def gas_factor(gas_constant, gamma):
    """Factor [-] on an ISO 6358 air flow for a gas of R [J/(kg K)] and gamma [-]:
    sqrt(R_air / R) psi(gamma) / psi(gamma_air) (module docstring); 1 for air."""
    xp = _xp(gas_constant, gamma)
    return xp.sqrt(R_AIR / gas_constant) * _psi(xp, gamma) / _psi(np, GAMMA_AIR)


def _subsonic_factor(xp, r, b, m):
    x = xp.clip((r - b) / (1.0 - b), 0.0, 1.0)
    return xp.where(r <= b, 1.0, (xp.maximum(1.0 - x * x, 0.0)) ** m)


def iso6358_mass_flow(p_up, p_down, c, b=0.5, m=0.5, temperature=T_REF, laminar_ratio=0.999):
    """ISO 6358 mass flow [kg/s] (see the module docstring), signed, in either direction."""
    xp = _xp(p_up, p_down, c, b, m, temperature)
    forward = p_up >= p_down
    # upstream and downstream by one predicate (not max/min, whose tie at equal pressures
    # splits the gradient and gives a zero slope there)
    hi = xp.where(forward, p_up, p_down)
    lo = xp.where(forward, p_down, p_up)
    r = lo / hi
    if laminar_ratio is None:
        phi = _subsonic_factor(xp, r, b, m)
    else:
        # the standard law only up to laminar_ratio, so that its infinite slope at r = 1
        # cannot leak a NaN into the gradient through the unselected branch
        phi = _subsonic_factor(xp, xp.minimum(r, laminar_ratio), b, m)
        phi_l = _subsonic_factor(xp, xp.asarray(laminar_ratio), b, m)
        phi = xp.where(r > laminar_ratio, phi_l * (1.0 - r) / (1.0 - laminar_ratio), phi)
    q = c * hi * RHO_ISO8778 * xp.sqrt(T_REF / temperature) * phi
    return xp.where(forward, q, -q)


@dataclass(frozen=True)
class Tube:
    """A round tube of ``length`` L [m] and inner ``diameter`` D [m] between two volumes:
    isothermal compressible flow of the upstream gas (T, R, mu), smooth wall.

    With G = 4 q / (pi D^2) [kg/(m^2 s)], Re = G D / mu and the isothermal momentum balance
    (the acceleration term G^2 ln(p1/p2) neglected: long tubes, f L/D >> ln(p1/p2))

        (p1^2 - p2^2) / (2 R T) = f (L/D) G^2 / 2

    laminar flow, f = 64/Re (Hagen-Poiseuille), gives
        q_lam = pi D^4 (p1^2 - p2^2) / (256 mu L R T)                          [kg/s]
    and turbulent flow, f = 0.316 Re^(-1/4) (Blasius), gives
        G_turb = ((p1^2 - p2^2) D^(5/4) / (0.316 R T L mu^(1/4)))^(4/7)
        q_turb = pi D^2 G_turb / 4                                             [kg/s]

    The tube takes the larger friction of the two, smoothly:
        q = (q_lam^-k + q_turb^-k)^(-1/k),  k = 8
    exact Poiseuille as dp -> 0 (finite slope there; relative deviation ~ (Re/1190)^(24/7)/8),
    Blasius at large dp. The two frictions meet at Re = (64/0.316)^(4/3) = 1190, where the
    blend is 2^(-1/8) = 0.917 of either (the largest departure from the sharp minimum).
    No choked limit: valid while the exit velocity G R T / p2 stays below the isothermal sonic
    speed sqrt(R T).
    """

    length: float
    diameter: float

    def __post_init__(self):
        _check(self, "length", "tube length", lambda v: v > 0, "must be > 0 m")
        _check(self, "diameter", "tube diameter", lambda v: v > 0, "must be > 0 m")

    def edge_flow(self, p_a, p_b, gas_a, gas_b):
        """Signed mass flow [kg/s] from node a to node b (absolute Pa; GasProperties of each
        side, the upstream one used) by the blended law of the class docstring."""
        xp = _xp(p_a, p_b, *gas_a, *gas_b, self.length, self.diameter)
        up = _upstream(xp, p_a >= p_b, gas_a, gas_b)
        d, length, mu = self.diameter, self.length, up.viscosity
        # s = (p1^2 - p2^2)/(2 R T) signed; q_lam = a s, q_turb = b |s|^(4/7)
        s = (p_a - p_b) * (p_a + p_b) / (2.0 * up.gas_constant * up.temperature)
        a = np.pi * d**4 / (128.0 * mu * length)
        b = np.pi * d**2 / 4.0 * (2.0 * d**1.25 / (0.316 * length * mu**0.25)) ** (4.0 / 7.0)
        # (q_lam/q_turb)^k = (a/b)^k |s|^(3k/7), written as one power so its slope at s = 0
        # is 0 rather than 0 * inf
        ratio_k = (a / b) ** _TUBE_BLEND * xp.abs(s) ** (3.0 * _TUBE_BLEND / 7.0)
        return a * s * (1.0 + ratio_k) ** (-1.0 / _TUBE_BLEND)

    def reynolds(self, p_a, p_b, gas_a, gas_b):
        """Reynolds number Re = 4 |q| / (pi D mu) [-] of the flow, mu of the upstream side."""
        xp = _xp(p_a, p_b, *gas_a, *gas_b, self.length, self.diameter)
        mu = _upstream(xp, p_a >= p_b, gas_a, gas_b).viscosity
        return 4.0 * xp.abs(self.edge_flow(p_a, p_b, gas_a, gas_b)) / (np.pi * self.diameter
                                                                        * mu)


_TUBE_BLEND = 8.0  # k of Tube's blend of laminar and turbulent flow


@dataclass(frozen=True)
class CheckValve:
    """A check valve: flow only from node a to node b, through an ISO 6358 conductance ``conductance``
    (``b``, ``m``, ``laminar_ratio`` as for :class:`Orifice`) once the pressure difference
    exceeds the ``cracking_pressure`` P_c [Pa]:

        q = gas_factor(R_a, gamma_a) q_ISO6358(p_a - P_c, p_b; T_a)   for p_a - P_c > p_b
        q = 0                                                        otherwise

    continuous at cracking (the ISO law is zero at equal pressures).
    """

    cracking_pressure: float
    conductance: float
    b: float = 0.5
    m: float = 0.5
    laminar_ratio: float | None = 0.999

    def __post_init__(self):
        _check(self, "cracking_pressure", "check valve cracking_pressure", lambda v: v >= 0,
               "must be >= 0 Pa")
        _check_iso6358(self, "check valve", "check valve laminar_ratio")

    def edge_flow(self, p_a, p_b, gas_a, gas_b):
        """Mass flow [kg/s] from node a to node b (absolute Pa), >= 0; see the class."""
        xp = _xp(p_a, p_b, *gas_a, self.cracking_pressure)
        p_up = xp.maximum(p_a - self.cracking_pressure, p_b)
        q = iso6358_mass_flow(p_up, p_b, self.conductance, self.b, self.m, gas_a.temperature,
                              self.laminar_ratio)
        return q * gas_factor(gas_a.gas_constant, gas_a.gamma)


# --------------------------------------------------------------------------- sources
#
# A source feeds a chamber. Its law gives the mass flow q [kg/s] into the chamber from the
# chamber's absolute pressure p [Pa], the chamber temperature T [K] (for flow reversing through
# an orifice) and the mass it has delivered so far [kg] (for sources of finite content). Numbers
# may be floats or JAX values (so a sweep can vmap over them); checks skip traced values.
# ``temperature`` is the temperature of the gas the source delivers (used by the energy
# equation), ``gas_constant`` its R [J/(kg K)] (None: that of ``species``, one of
# species.SPECIES). ``waveform`` (None, a Waveform or a TableWaveform) modulates the source in
# time: ``flow_at(t, p, temperature, delivered)`` is ``mass_flow`` with the modulation applied
# (equal to it without a waveform); ``waveform.jump_times`` gives the solver its stops.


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


def _check_iso6358(obj, kind, laminar_name):
    """The checks of an ISO 6358 device's fields conductance > 0, 0 <= b < 1, 0 < m <= 1 and
    b < laminar_ratio < 1 (or None); messages name the device ``kind``."""
    _check(obj, "conductance", f"{kind} conductance", lambda v: v > 0,
           "must be > 0 m^3/(s Pa) (1 dm3/(s*bar) = 1e-8)")
    _check(obj, "b", f"{kind} critical ratio b", lambda v: 0.0 <= v < 1.0, "must be in [0, 1)")
    _check(obj, "m", f"{kind} subsonic index m", lambda v: 0.0 < v <= 1.0, "must be in (0, 1]")
    if obj.laminar_ratio is not None:
        _check(obj, "laminar_ratio", laminar_name, lambda v: obj.b < v < 1.0,
               "must be in (b, 1) or None")


def _check_gas(obj, kind, table_kinds=("factor",)):
    """The checks every source shares: species, delivery temperature and gas constant > 0,
    a waveform whose kind is one of ``table_kinds``."""
    species_index(obj.species, f"{kind} species")
    if obj.gas_constant is None:
        object.__setattr__(obj, "gas_constant", pure(obj.species).gas_constant)
    waveform = obj.waveform
    if waveform is not None and not isinstance(waveform, (Waveform, TableWaveform)):
        raise InputTypeError(f"{kind} waveform = {show(waveform)}: expected a Waveform or a "
                             f"TableWaveform, got {type(waveform).__name__}")
    if waveform is not None and waveform.kind not in table_kinds:
        raise SceneError(f"{kind} waveform: a table of {waveform.kind} cannot drive a {kind} "
                         f"(use a table of {' or '.join(table_kinds)})")
    _check(obj, "temperature", f"{kind} temperature", lambda v: v > 0, "must be > 0 K")
    _check(obj, "gas_constant", f"{kind} gas_constant", lambda v: v > 0,
           "must be > 0 J/(kg K)")


@dataclass(frozen=True)
class ConstantMassFlow:
    """Constant mass flow:  q = q_m  [kg/s], the field ``rate`` (the scene file's key)."""

    rate: float
    temperature: float = T_REF
    gas_constant: float | None = None
    waveform: object = None
    species: str = "air"

    def __post_init__(self):
        _check(self, "rate", "mass_flow rate", lambda v: True, "must be a finite number in kg/s")
        _check_gas(self, "mass flow", ("factor", "mass_flow"))

    @classmethod
    def from_standard_flow(cls, q_standard, **kw):
        """A constant standard volumetric flow Q_n [m^3/s] at the ISO 8778 reference:
        q = rho0 Q_n [kg/s], rho0 = 1.185 kg/m^3 (1 L/min = 1.975e-5 kg/s)."""
        q_standard = as_number(q_standard, "standard flow", "m^3/s")
        return cls(RHO_ISO8778 * q_standard, **kw)

    def mass_flow(self, p, temperature, delivered):
        """q_m [kg/s], whatever the pressures."""
        return self.rate + 0.0 * p

    def flow_at(self, t, p, temperature, delivered):
        """q_m w(t), or the table's mass flow at ``t`` [kg/s]."""
        if self.waveform is None:
            return self.mass_flow(p, temperature, delivered)
        return _modulated(self.waveform, self.rate, t) + 0.0 * p


def _modulated(waveform, nominal, t):
    """``nominal`` (SI) at time ``t``: itself without a waveform, times a factor waveform, or
    the value of a table of the quantity itself."""
    if waveform is None:
        return nominal
    if waveform.kind == "factor":
        return nominal * waveform.value(t)
    return waveform.value(t)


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
    gas_constant: float | None = None
    waveform: object = None
    species: str = "air"

    def __post_init__(self):
        _check(self, "free_flow", "pump free_flow", lambda v: v > 0, "must be > 0 m^3/s")
        _check(self, "stall_pressure", "pump stall_pressure", lambda v: v > 0, "must be > 0 Pa")
        _check(self, "p0", "pump p0", lambda v: v > 0, "must be > 0 Pa (absolute ambient)")
        _check_gas(self, "pump")

    def mass_flow(self, p, temperature, delivered):
        xp = _xp(p, self.free_flow, self.stall_pressure)
        return RHO_ISO8778 * self.free_flow * xp.maximum(
            0.0, 1.0 - (p - self.p0) / self.stall_pressure)

    def flow_at(self, t, p, temperature, delivered):
        """The pump's flow with its free flow scaled by the factor w(t) [kg/s]."""
        q = self.mass_flow(p, temperature, delivered)
        return q if self.waveform is None else q * self.waveform.value(t)


@dataclass(frozen=True)
class RegulatedSupply:
    """Supply held at the gauge pressure P_set by a (relieving) regulator, feeding through an
    ISO 6358 inlet orifice:

        q = q_ISO6358(P0 + P_set, p; C, b, m, T_up)   [kg/s]

    with T_up the supply temperature for inflow and the chamber's for backflow (the relieving
    regulator takes gas back when the chamber is above the set pressure). Inflow of a gas
    other than air is scaled by :func:`gas_factor` (the conductance is an air figure).
    """

    pressure: float
    orifice: Orifice
    p0: float = 101325.0
    temperature: float = T_REF
    gas_constant: float | None = None
    waveform: object = None
    species: str = "air"

    def __post_init__(self):
        if not isinstance(self.orifice, Orifice):
            raise InputTypeError(f"supply orifice = {show(self.orifice)}: expected an Orifice, "
                                 f"got {type(self.orifice).__name__}")
        _check(self, "p0", "supply p0", lambda v: v > 0, "must be > 0 Pa (absolute ambient)")
        _check(self, "pressure", "supply pressure", lambda v: v > -self.p0,
               "must be above vacuum (gauge Pa)")
        _check_gas(self, "supply", ("factor", "pressure"))

    def set_pressure(self, t):
        """Gauge set pressure at time ``t`` [Pa]: ``pressure``, times a factor waveform, or a
        table's (gauge) pressure."""
        return _modulated(self.waveform, self.pressure, t)

    def supply_pressure(self, delivered, gauge=None):
        """Absolute pressure upstream of the orifice [Pa] for the set gauge pressure ``gauge``
        (None: ``pressure``)."""
        return self.p0 + (self.pressure if gauge is None else gauge)

    def mass_flow(self, p, temperature, delivered):
        return self._flow(p, temperature, delivered, self.supply_pressure(delivered))

    def flow_at(self, t, p, temperature, delivered):
        """The flow [kg/s] with the set pressure of :meth:`set_pressure` at ``t``."""
        if self.waveform is None:
            return self.mass_flow(p, temperature, delivered)
        p_up = self.supply_pressure(delivered, self.set_pressure(t))
        return self._flow(p, temperature, delivered, p_up)

    def _flow(self, p, temperature, delivered, p_up):
        xp = _xp(p, temperature, p_up)
        p_up = p_up + 0.0 * p
        t_up = xp.where(p_up >= p, self.temperature, temperature)
        o = self.orifice
        q = iso6358_mass_flow(p_up, p, o.conductance, o.b, o.m, t_up, o.laminar_ratio)
        own = pure(self.species)  # the inflow is the source's gas (gas_factor: 1 for air)
        return xp.where(p_up >= p, q * gas_factor(own.gas_constant, own.gamma), q)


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
    species: str = "co2"

    def __post_init__(self):
        super().__post_init__()
        _check(self, "mass", "canister mass", lambda v: v > 0, "must be > 0 kg")
        if self.saturation_pressure is None:
            object.__setattr__(self, "saturation_pressure",
                               co2_saturation_pressure(self.temperature))
        _check(self, "saturation_pressure", "canister saturation_pressure", lambda v: v > 0,
               "must be > 0 Pa")

    def supply_pressure(self, delivered, gauge=None):
        xp = _xp(delivered, self.pressure, gauge)
        return xp.minimum(super().supply_pressure(delivered, gauge), self.saturation_pressure)

    def _flow(self, p, temperature, delivered, p_up):
        xp = _xp(p, delivered)
        left = xp.clip((self.mass - delivered) / (0.01 * self.mass), 0.0, 1.0)
        return super()._flow(p, temperature, delivered, p_up) * left


def co2_saturation_pressure(temperature=T_REF):
    """Vapour pressure of CO2 [Pa] at ``temperature`` [K] (CoolProp; below 304.13 K)."""
    if not (216.6 < float(temperature) < 304.13):
        raise SceneError(f"CO2 canister temperature {temperature} K: must be between the "
                         "triple point 216.6 K and the critical point 304.1 K")
    from CoolProp.CoolProp import PropsSI

    return float(PropsSI("P", "T", float(temperature), "Q", 0, "CarbonDioxide"))
