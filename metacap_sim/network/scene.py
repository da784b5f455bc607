"""Scenes: one chamber with its cap (and actuator), the sources feeding it and the vents.

A scene is built in Python from the component classes below, or read from a small TOML file
whose quantities carry their units::

    name = "gripper_90mL"
    t1 = "4 s"
    model = "hybrid"

    [components.pump]
    type = "pump"
    free_flow = "1.5 L/min"
    stall_pressure = "70 kPa"

    [components.chamber]
    type = "chamber"
    volume = "90 mL"

    [components.cap]
    type = "cap"
    law = "metacap_fig1"

    [[connections]]            # a source feeds the chamber
    from = "pump"
    to = "chamber"

    [[connections]]            # the cap sits on the chamber
    from = "cap"
    to = "chamber"

Vents connect ``from = "chamber"``, ``to = "ambient"``, ``via = "<orifice component>"``.
An orifice with ``opens_above = "7.7 mL"`` is a gated vent (the valve's aperture): open while
the cap volume change x exceeds that value, shut otherwise.
Unknown keys, missing parameters, impossible values and dangling connections raise
:class:`SceneError` naming the key, its table and the valid choices. The files are read by
:mod:`metacap_sim.network.scene_file` (``load_scene``), which builds a network when the file
needs one; this module holds the components, their schema and the one-chamber builder.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputTypeError, MetacapError, SceneError
from ..physics.flow import (CheckValve, CO2Canister, ConstantMassFlow, Orifice, Pump,
                            RegulatedSupply, Tube, check_ambient)
from ..inputs import as_array, as_choice, as_instance, as_number, as_positive
from ..laws.library import as_law, get_law, shipped_law_names
from ..units import _UNITS as UNIT_TABLES
from ..units import (GAMMA_AIR, P_ATM, R_AIR, RHO_ISO8778, T_REF, parse_dv_offset, parse_quantity,
                     unit_factor)

GASES = ("isothermal", "polytropic", "energy")
CHAMBER_NUMBERS = ("volume", "n", "temperature", "wall_temperature", "heat_transfer",
                   "pressure")  # the Chamber's numbers that are parameters (scene-file keys)
DERIVED_FIELDS = ("gas_constant",)  # device fields that follow another (R: the species)
MODELS = ("hybrid", "inertial")  # the ODE levels (the network engine, metacap_sim.network)
SCENE_MODELS = ("auto", "quasistatic") + MODELS  # what a scene may ask for


@dataclass(frozen=True)
class Chamber:
    """Rigid chamber of volume ``volume`` [m^3], starting at the gauge pressure ``pressure``
    [Pa] (default 0: ambient) and ``temperature`` [K]. ``gas``: ``isothermal``,
    ``polytropic`` (index ``n``) or ``energy`` (energy equation
    with wall heat transfer ``heat_transfer`` = hA [W/K] to a wall at ``wall_temperature``)."""

    volume: float
    gas: str = "isothermal"
    n: float = GAMMA_AIR
    temperature: float = T_REF
    wall_temperature: float = T_REF
    heat_transfer: float = 0.0
    gas_constant: float = R_AIR
    gamma: float = GAMMA_AIR
    pressure: float = 0.0

    def __post_init__(self):
        for key, unit in (("volume", "m^3"), ("temperature", "K"), ("wall_temperature", "K"),
                          ("gas_constant", "J/(kg K)")):
            _number(self, "chamber", key, unit, positive=True)
        for key, unit in (("n", ""), ("heat_transfer", "W/K"), ("gamma", ""), ("pressure", "Pa")):
            _number(self, "chamber", key, unit)
        if not (math.isfinite(self.pressure) and self.pressure >= 0):
            raise SceneError(f"[chamber] pressure = {self.pressure}: the initial gauge pressure "
                             "must be >= 0 Pa (below the cap's first peak)")
        as_choice(self.gas, GASES, "[chamber] gas")
        if not (math.isfinite(self.n) and self.n >= 1):
            raise SceneError(f"[chamber] n = {self.n}: the polytropic index must be >= 1")
        if not (math.isfinite(self.heat_transfer) and self.heat_transfer >= 0):
            raise SceneError(f"[chamber] heat_transfer = {self.heat_transfer}: must be >= 0 W/K")
        if not (1 < self.gamma < 2):
            raise SceneError(f"[chamber] gamma = {self.gamma}: must be in (1, 2)")


@dataclass(frozen=True)
class Cap:
    """A cap with its P-V law. Inertial model: inertance M [Pa s^2/m^3] and damping c
    [Pa s/m^3]; None derives them:

        M = 4 rho t / (3 pi a^2)          (paraboloidal deflection w = w0 (1 - r^2/a^2) of a
                                            shell of density rho, thickness t, radius a:
                                            kinetic energy = M (dx/dt)^2 / 2)
        c = 2 zeta sqrt(k0 M)             (damping ratio zeta of the cap + trapped gas,
                                            linearised at the start: k0 = P'(0) + n P0/V0)

    For the Elite Double 32 metacap (rho = 1150 kg/m^3, t = 0.075 R = 2.25 mm, a = 30 mm):
    M = 1.2e3 Pa s^2/m^3. The default zeta = 1 (critical damping at the start).
    """

    law: object
    inertance: float | None = None
    damping: float | None = None
    damping_ratio: float = 1.0
    density: float = 1150.0
    thickness: float = 2.25e-3
    radius: float = 30e-3

    def __post_init__(self):
        object.__setattr__(self, "law", as_law(self.law, "[cap] law"))
        for key, unit in (("density", "kg/m^3"), ("thickness", "m"), ("radius", "m")):
            _number(self, "cap", key, unit, positive=True)
        if self.inertance is not None:
            _number(self, "cap", "inertance", "Pa s^2/m^3", positive=True)
        if self.damping is not None:
            _number(self, "cap", "damping", "Pa s/m^3")
        _number(self, "cap", "damping_ratio")
        if self.damping is not None and not (math.isfinite(self.damping) and self.damping >= 0):
            raise SceneError(f"[cap] damping = {self.damping}: must be >= 0 Pa s/m^3")
        if not (math.isfinite(self.damping_ratio) and self.damping_ratio >= 0):
            raise SceneError(f"[cap] damping_ratio = {self.damping_ratio}: must be >= 0")
        if self.inertance is None and not 0 < self.default_inertance() < math.inf:
            raise SceneError(f"[cap] density = {self.density:g} kg/m^3, thickness = "
                             f"{self.thickness:g} m, radius = {self.radius:g} m: the inertance "
                             "4 rho t / (3 pi a^2) they give is not a finite positive number; "
                             "check their units or give 'inertance'")

    def default_inertance(self):
        """M = 4 rho t / (3 pi a^2) [Pa s^2/m^3] (see the class docstring)."""
        return 4.0 * self.density * self.thickness / (3.0 * math.pi * self.radius * self.radius)


@dataclass(frozen=True)
class Actuator:
    """A bending actuator with its P-V law, on the chamber's gas: monotone (quasi-static at
    the chamber's pressure, y = P_a^-1(P), resting on its stop y = 0 below ambient) or with
    at most one pressure peak (it snaps like a cap, quasi-static on its law at the hybrid
    level; the inertial level needs a mass and takes it as a cap)."""

    law: object

    def __post_init__(self):
        object.__setattr__(self, "law", as_law(self.law, "[actuator] law"))


@dataclass(frozen=True)
class Scene:
    """A chamber with a cap, optional actuator, named sources and named vents (Orifice).

    ``gates`` maps a vent name to the cap volume change x_open [m^3] above which that vent is
    open (a membrane sealing an aperture in the cap); ungated vents are always open.
    ``model``: ``auto`` (the default, as in scene files: the cheapest level that answers the
    scene, see :func:`metacap_sim.simulate`), ``quasistatic``, ``hybrid`` or ``inertial``.
    """

    chamber: Chamber
    cap: Cap
    sources: dict = dataclasses.field(default_factory=dict)
    vents: dict = dataclasses.field(default_factory=dict)
    actuator: Actuator | None = None
    name: str = "scene"
    model: str = "auto"  # as in scene files: the cheapest level that answers the scene
    t1: float = 1.0
    p0: float = P_ATM
    description: str = ""
    gates: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        as_instance(self.chamber, (Chamber,), "[scene] chamber")
        as_instance(self.cap, (Cap,), "[scene] cap")
        if self.actuator is not None:
            as_instance(self.actuator, (Actuator,), "[scene] actuator")
        for key, kinds in (("sources", (Pump, ConstantMassFlow, RegulatedSupply)),
                           ("vents", (Orifice,))):
            as_instance(getattr(self, key), (dict,), f"[scene] {key}")
            for name, device in getattr(self, key).items():
                as_instance(name, (str,), f"[scene] {key} name")
                as_instance(device, kinds, f"[scene] {key}['{name}']")
        as_instance(self.gates, (dict,), "[scene] gates")
        for key in ("name", "description"):
            as_instance(getattr(self, key), (str,), f"[scene] {key}")
        as_choice(self.model, SCENE_MODELS, "[scene] model")
        _number(self, "scene", "p0", "Pa", positive=True)
        _number(self, "scene", "t1", "s", positive=True)
        for name, device in self.sources.items():
            check_ambient(device, self.p0, f"[components.{name}]")
        if self.chamber.pressure > 0:  # the default start (x = 0 at P = 0) is always valid
            peaks = self.cap.law.features().peaks
            limit = peaks[0].p if peaks else float(self.cap.law.pressure(self.cap.law.dv_max))
            if self.chamber.pressure >= limit:
                raise SceneError(f"[chamber] pressure = {self.chamber.pressure / 1e3:.6g} kPa: "
                                 f"the initial gauge pressure must lie below the cap's first "
                                 f"peak ({limit / 1e3:.6g} kPa), on the undeformed branch")
        top = self.cap.law.dv_max
        gates = {}
        for vent, x_open in self.gates.items():
            if vent not in self.vents:
                raise SceneError(f"[scene] gate on '{vent}': no such vent"
                                 f"{_closest(vent, self.vents)}; vents: "
                                 f"{', '.join(self.vents) or 'none'}")
            x_open = gates[vent] = as_number(x_open, f"[components.{vent}] opens_above", "m^3")
            if not 0 < x_open < top:
                raise SceneError(f"[components.{vent}] opens_above = {x_open} m^3: must lie "
                                 f"inside the cap's table, between 0 and {top * 1e6:.6g} mL")
        object.__setattr__(self, "gates", gates)
        clash = set(self.sources) & set(self.vents)
        if clash:
            raise SceneError(f"[scene] component name '{sorted(clash)[0]}' is used twice")

    def devices(self):
        """[(name, kind, device)]: sources (kind ``source``) then vents (kind ``vent``)."""
        return ([(n, "source", d) for n, d in self.sources.items()]
                + [(n, "vent", d) for n, d in self.vents.items()])

    # ------------------------------------------------------------------ parameters
    def parameters(self):
        """Every number of the scene as a flat dict {path: SI value}, the solver's ``prm``
        (vmappable). A path is the scene file's own key under its component's name
        (``chamber.volume``, ``chamber.pressure``, ``cap.damping_ratio``, ``pump.free_flow``,
        ``aperture.conductance``, ``supply.orifice.conductance``, ``aperture.opens_above``) or
        ``p0``: the names of sweeps, fits and :meth:`with_parameter`. ``cap.inertance`` is the
        default one when the cap has none, ``cap.damping`` -1 for "from damping_ratio". The
        gas's R and gamma are not listed: they follow the gas."""
        prm = {"p0": self.p0}
        prm.update({f"chamber.{k}": getattr(self.chamber, k) for k in CHAMBER_NUMBERS})
        cap = self.cap
        prm.update({"cap.inertance": cap.inertance or cap.default_inertance(),
                    "cap.damping": -1.0 if cap.damping is None else cap.damping,
                    "cap.damping_ratio": cap.damping_ratio})
        for name, _, device in self.devices():
            prm.update(_numbers(device, name))
        for name, x_open in self.gates.items():
            prm[f"{name}.opens_above"] = x_open
        return {k: float(v) for k, v in prm.items()}

    def with_parameter(self, name, value):
        """A copy of the scene with the number at the path ``name`` (a key of
        :meth:`parameters`) set to ``value``, rebuilt through the components' constructors:
        validated like a new scene, so a sweep's values pass the checks of a single scene."""
        check_path(name, self.parameters())
        if name == "p0":
            return dataclasses.replace(self, p0=value)
        part, _, path = name.partition(".")
        if part in ("chamber", "cap"):
            return dataclasses.replace(self, **{part: _replaced(getattr(self, part), path,
                                                                value)})
        if path == "opens_above":
            return dataclasses.replace(self, gates={**self.gates, part: value})
        table = "sources" if part in self.sources else "vents"
        devices = getattr(self, table)
        return dataclasses.replace(self, **{table: {**devices,
                                                    part: _replaced(devices[part], path, value)}})

    def with_parameters(self, params):
        """:meth:`with_parameter` for each ``name: value`` of the dict ``params`` (or None)."""
        scene = self
        for name, value in (params or {}).items():
            scene = scene.with_parameter(name, value)
        return scene

    def device_with(self, name, prm):
        """The device ``name`` with its numbers taken from ``prm`` (which may be traced)."""
        return _with_numbers(self.sources.get(name) or self.vents[name], name, prm)

    def structure_key(self):
        """What the compiled solver depends on besides ``prm`` (hashable)."""
        def law_key(law):
            return None if law is None else (law.name, law.coeffs.tobytes(), law.breaks.tobytes())

        return (law_key(self.cap.law), law_key(self.actuator.law if self.actuator else None),
                self.chamber.gas,
                tuple((n, k, type(d).__name__, _static(d)) for n, k, d in self.devices()),
                tuple(sorted(self.gates)))


def designs_of(scene, parameter, values):
    """(values, designs) of a sweep: ``values`` as a 1-D float array of at least one number,
    and ``scene`` (a Scene or a Network) with the number at path ``parameter`` set to each,
    through ``with_parameter`` (so validated like a single scene); SceneError naming
    ``parameter[i]`` for a value the scene refuses, InputTypeError for a wrong type."""
    values = as_array(values, f"sweep {parameter}", "SI units")
    if values.ndim != 1 or not values.size:
        raise SceneError(f"sweep {parameter}: got {values.size} value(s) of shape "
                         f"{values.shape}; pass a 1-D sequence of at least one number")
    designs = []
    for i, value in enumerate(values):
        try:
            designs.append(scene.with_parameter(parameter, float(value)))
        except InputTypeError:
            raise
        except MetacapError as err:
            raise SceneError(f"sweep {parameter}[{i}] = {value:g}: {err}") from None
    return values, designs


def check_path(path, keys):
    """SceneError unless ``path`` is one of the parameter paths ``keys``; the message names
    the closest one and lists them all."""
    as_instance(path, (str,), "parameter path")
    if path not in keys:
        raise SceneError(f"parameter '{path}'{_closest(path, keys)}: valid names: "
                         f"{', '.join(keys)}")


def _numbers(obj, prefix):
    """{path: value} of the numbers of the device ``obj`` named ``prefix`` (an orifice inside
    it as ``prefix.orifice.<field>``), without the gas's R (which follows its species)."""
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.name in DERIVED_FIELDS:
            continue
        if isinstance(value, Orifice):
            out.update(_numbers(value, f"{prefix}.{f.name}"))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[f"{prefix}.{f.name}"] = value
    return out


def _with_numbers(obj, prefix, prm):
    new = copy.copy(obj)  # frozen dataclass: set fields without re-validating traced values
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}.{f.name}"
        if isinstance(value, Orifice):
            object.__setattr__(new, f.name, _with_numbers(value, key, prm))
        elif key in prm:
            object.__setattr__(new, f.name, prm[key])
    return new


def _replaced(obj, path, value):
    """The dataclass ``obj`` with the field at the dotted ``path`` set to ``value``, through
    the constructors (so validated)."""
    head, _, rest = path.partition(".")
    new = _replaced(getattr(obj, head), rest, value) if rest else value
    return dataclasses.replace(obj, **{head: new})


def _static(obj):
    return tuple((f.name, getattr(obj, f.name) is None) for f in dataclasses.fields(obj))


def _number(obj, table, key, unit="", positive=False):
    """Coerce the field ``key`` of the frozen component ``obj`` to a float (checked finite
    and > 0 if ``positive``), in place."""
    name = f"[{table}] {key}"
    value = getattr(obj, key)
    value = as_positive(value, name, unit) if positive else as_number(value, name, unit)
    object.__setattr__(obj, key, value)


def _closest(word, choices):
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""


# ============================================================================ TOML
# Parameter schema of each component type: key -> (kind, default unit, default value); a
# default of REQUIRED means the key must be given. Kinds are those of units.parse_quantity,
# plus "standard_flow" (a standard volumetric flow at ISO 8778 [m^3/s], written as a mass flow
# or a standard volume flow), "text", "law", "number" (a bare float) and "dv_offset" ("first"
# or a volume). A law is loaded with the table's "interpolation" and "dv_offset" (None: the
# loader's defaults). This is the one unit schema: the scene reader, the parameter paths of
# :meth:`Scene.parameters` (:func:`parameter_unit`) and fit read their kinds and units here.
REQUIRED = object()
_ORIFICE = {"conductance": ("conductance", "dm3/(s*bar)", REQUIRED),
            "b": ("number", "", 0.5), "m": ("number", "", 0.5)}
_MODULATION = {"waveform": ("raw", "", None), "table": ("text", "", None)}
_INLET = {**_ORIFICE, "laminar_ratio": ("number", "", 0.999)}  # a source's inlet orifice
SCHEMA = {
    "chamber": {"volume": ("volume", "mL", REQUIRED), "gas": ("text", "", "isothermal"),
                "n": ("number", "", GAMMA_AIR), "temperature": ("temperature", "K", T_REF),
                "wall_temperature": ("temperature", "K", T_REF),
                "heat_transfer": ("heat_transfer", "W/K", 0.0),
                "pressure": ("pressure", "kPa", 0.0),
                "species": ("text", "", "air")},
    "cap": {"law": ("law", "", REQUIRED), "interpolation": ("text", "", None),
            "dv_offset": ("dv_offset", "mL", None),
            "inertance": ("inertance", "Pa*s2/m3", None),
            "damping": ("damping", "Pa*s/m3", None), "damping_ratio": ("number", "", 1.0),
            "density": ("density", "kg/m3", 1150.0), "thickness": ("length", "mm", 2.25e-3),
            "radius": ("length", "mm", 30e-3)},
    "actuator": {"law": ("law", "", REQUIRED), "interpolation": ("text", "", None),
                 "dv_offset": ("dv_offset", "mL", None)},
    "pump": {"free_flow": ("standard_flow", "L/min", REQUIRED),
             "stall_pressure": ("pressure", "kPa", REQUIRED),
             "temperature": ("temperature", "K", T_REF), **_MODULATION},
    "mass_flow": {"rate": ("mass_flow", "g/s", REQUIRED),
                  "temperature": ("temperature", "K", T_REF), **_MODULATION},
    "supply": {"pressure": ("pressure", "kPa", REQUIRED), **_INLET,
               "temperature": ("temperature", "K", T_REF), **_MODULATION},
    "co2_canister": {"mass": ("mass", "g", REQUIRED), "pressure": ("pressure", "kPa", REQUIRED),
                     **_INLET, "temperature": ("temperature", "K", T_REF),
                     "saturation_pressure": ("pressure", "kPa", None), **_MODULATION},
    "orifice": {**_ORIFICE, "conductance": ("conductance", "dm3/(s*bar)", None),
                "diameter": ("length", "mm", None), "cd": ("number", "", None),
                "laminar_ratio": ("number", "", 0.999),
                "opens_above": ("volume", "mL", None), "gate": ("text", "", None)},
    "tube": {"length": ("length", "mm", REQUIRED), "diameter": ("length", "mm", REQUIRED),
             "balance": ("text", "", "fanno")},
    "check_valve": {"cracking_pressure": ("pressure", "kPa", REQUIRED), **_ORIFICE},
    # a syringe pump: a chamber whose plunger sweeps ``rate`` (an actual volume per time, not a
    # standard-volume mass flow) until ``stroke`` (None: 99 % of ``volume``) has been swept
    "syringe_pump": {"volume": ("volume", "mL", REQUIRED),
                     "rate": ("volume_rate", "mL/min", REQUIRED),
                     "stroke": ("volume", "mL", None), "gas": ("text", "", "isothermal"),
                     "pressure": ("pressure", "kPa", 0.0),
                     "temperature": ("temperature", "K", T_REF),
                     "wall_temperature": ("temperature", "K", T_REF),
                     "heat_transfer": ("heat_transfer", "W/K", 0.0),
                     "species": ("text", "", "air")},
    # an ideal pressure source: a node held at ``pressure`` (or its waveform or pressure table)
    "pressure_source": {"pressure": ("pressure", "kPa", REQUIRED),
                        "temperature": ("temperature", "K", T_REF),
                        "species": ("text", "", "air"), **_MODULATION},
}
_ISO6358 = {
    "conductance": "sonic conductance C of ISO 6358 (1 dm3/(s*bar) = 1e-8 m^3/(s Pa)): the "
                   "choked flow is q = C p1 rho0 sqrt(T0/T1)",
    "b": "critical pressure ratio of ISO 6358; 0.5, the standard's usual value for valves "
         "(an ideal nozzle has 0.528)",
    "m": "subsonic index of ISO 6358; 0.5, the 1989 form",
}
_LAMINAR = {"laminar_ratio": "pressure ratio above which the law turns into a straight line to "
                             "zero flow at equal pressures (smooth for the solvers); 0.999; "
                             "none: the pure ISO 6358 law"}
_SOURCE_GAS = {
    "temperature": "temperature of the gas the source delivers; 293.15 K, the reference",
    "waveform": "modulation in time, e.g. { shape = \"square\", period = \"2 s\", duty = "
                "0.3 } (square, sine, ramp, step); none: constant",
    "table": "a CSV time table of the modulation (units in its header), read beside the "
             "scene; none: constant",
}
_CHAMBER_GAS = {
    "temperature": "initial gas temperature; 293.15 K, the reference",
    "wall_temperature": "wall temperature the gas exchanges heat with (gas 'energy'); 293.15 K",
    "heat_transfer": "wall heat transfer hA of the energy equation; 0: adiabatic walls",
    "pressure": "initial gauge pressure; 0: the chamber starts at ambient (it must stay below "
                "the cap's first peak)",
    "species": "the gas the chamber starts with: air or co2 (a network node)",
}
MEANINGS = {
    "chamber": {"volume": "rigid gas volume V0 (the cap's and actuators' volume changes add "
                          "to it)",
                "gas": "gas law: isothermal (the default: slow filling, p V = m R T), "
                       "polytropic (a closed chamber, index n), energy (energy equation with "
                       "wall heat transfer), adiabatic (a network node, no heat transfer)",
                "n": "polytropic index of gas 'polytropic'; 1.4, air's adiabatic value",
                **_CHAMBER_GAS},
    "cap": {"law": "the cap's P-V law: a shipped name (metacap-sim curves) or a table file "
                   "(CSV with units in its header, or an Abaqus .rpt)",
            "interpolation": "interpolant of the table: auto (exact through a clean table, a "
                             "smoothing spline through a noisy one), cubic, pchip, smoothing; "
                             "none: the file's own choice or auto",
            "dv_offset": "'first' (subtract the table's first dV: an FE run that does not "
                         "start at 0) or a volume to subtract; none: the table starts at 0",
            "inertance": "inertance M of the inertial model, M x'' + c x' = P_gas - P(x); "
                         "none: 4 rho t / (3 pi a^2) from density, thickness and radius",
            "damping": "damping c of the inertial model; none: from damping_ratio",
            "damping_ratio": "damping ratio zeta, c = 2 zeta sqrt(k0 M) with the stiffness k0 "
                             "of cap and gas at the start; 1: critical damping",
            "density": "elastomer density for the default inertance; 1150 kg/m3, the paper's "
                       "silicone",
            "thickness": "cap thickness for the default inertance; 2.25 mm, the paper's "
                         "metacap (0.075 R)",
            "radius": "cap base radius a for the default inertance; 30 mm, the paper's "
                      "metacap"},
    "actuator": {"law": "the actuator's P-V law (monotone: no pressure peak), on the "
                        "chamber's gas",
                 "interpolation": "interpolant of the table, as for a cap",
                 "dv_offset": "'first' or a volume to subtract from the table's dV, as for "
                              "a cap"},
    "pump": {"free_flow": "flow at zero gauge pressure: a mass flow (g/s) or a standard volume "
                          "flow (L/min, slpm: volumes at the ISO 8778 reference, 1.185 kg/m^3, "
                          "not the chamber's gas)",
             "stall_pressure": "gauge pressure at which the pump's flow falls to zero "
                               "(linear curve between the two)",
             **_SOURCE_GAS},
    "mass_flow": {"rate": "constant mass flow: g/s, or a standard volume flow (mL/min, sccm "
                          "at ISO 8778, 1.185 kg/m^3: 60 mL/min is 1.185 mg/s whatever the "
                          "chamber's pressure)",
                  **_SOURCE_GAS},
    "supply": {"pressure": "regulated gauge pressure upstream of the inlet orifice",
               **_ISO6358, **_LAMINAR, **_SOURCE_GAS},
    "co2_canister": {"mass": "CO2 content of the canister; the flow stops when it is used up",
                     "saturation_pressure": "absolute pressure of the canister while liquid "
                                            "remains; none: CoolProp's vapour pressure of CO2 "
                                            "at the temperature",
                     "pressure": "regulator set gauge pressure (capped at the canister's "
                                 "saturation pressure, CoolProp)",
                     **_ISO6358, **_LAMINAR, **_SOURCE_GAS},
    "orifice": {**_ISO6358,
                "conductance": "sonic conductance C of ISO 6358 (1 dm3/(s*bar) = 1e-8 "
                               "m^3/(s Pa)); or give diameter and cd",
                "diameter": "a round aperture's diameter (with cd: C and b of an ideal "
                            "nozzle)",
                "cd": "discharge coefficient of the round aperture",
                **_LAMINAR,
                "opens_above": "a gated vent: open while the cap's volume change exceeds "
                               "this (a membrane over an aperture in the cap)",
                "gate": "the cap that gates it (a network; default: the cap of its upstream "
                        "chamber)"},
    "tube": {"length": "tube length (isothermal compressible flow, Poiseuille to Blasius)",
             "diameter": "inner diameter of the tube (round, smooth wall)",
             "balance": "'fanno' (the isothermal Fanno balance: friction and the gas's "
                        "acceleration, choked exits) or 'friction' (friction only: a long tube "
                        "at a small pressure ratio)"},
    "check_valve": {"cracking_pressure": "pressure difference above which it opens (flow one "
                                         "way only, from 'from' to 'to')",
                    **_ISO6358},
    "syringe_pump": {"volume": "gas volume of the syringe at the start",
                     "rate": "plunger displacement rate: an actual volume per time (not a "
                             "standard volume)",
                     "stroke": "volume the plunger sweeps before it stops; none: 99 % of "
                               "the volume",
                     "gas": "gas law of the syringe's gas (as for a chamber)",
                     **_CHAMBER_GAS},
    "pressure_source": {"pressure": "gauge pressure it holds whatever flows in or out (an "
                                    "ideal source, FONSim's PressureSource), times its "
                                    "waveform",
                        "temperature": "temperature of the gas it holds and delivers; "
                                       "293.15 K, the reference",
                        "species": "the gas it holds: air or co2",
                        "waveform": _SOURCE_GAS["waveform"],
                        "table": "a CSV time table of the factor, or of the gauge pressure "
                                 "itself (a pressure column), read beside the scene; none: "
                                 "constant"},
}
"""What each key of :data:`SCHEMA` means, its unit's sense and why its default is what it is
(the scene-file reference is generated from both)."""

EDGE_TYPES = ("orifice", "tube", "check_valve")
_DEVICE_TYPES = ((CO2Canister, "co2_canister"), (RegulatedSupply, "supply"), (Pump, "pump"),
                 (ConstantMassFlow, "mass_flow"), (Orifice, "orifice"), (Tube, "tube"),
                 (CheckValve, "check_valve"))  # the scene-file type of each device class
NODE_TYPES = ("chamber", "syringe_pump", "pressure_source")  # the nodes of a network
SOURCE_TYPES = ("pump", "mass_flow", "supply", "co2_canister")
TOP_KEYS = ("name", "description", "model", "t1", "p0", "components", "connections")
CONNECTION_KEYS = ("from", "to", "via")


TOP_SCHEMA = {"t1": ("time", "s", 1.0), "p0": ("pressure", "Pa", P_ATM)}
"""The top-level numbers of a scene file: (kind, default unit, default), as in :data:`SCHEMA`."""


def unit_scale(kind, unit):
    """(SI spelling, factor to SI) of ``unit`` of the schema kind ``kind``: the SI spelling is
    the first of the kind's table in :mod:`metacap_sim.units` ("" for a bare number)."""
    if kind in ("number", "dimensionless"):
        return "", 1.0
    if kind == "standard_flow":  # a standard volume flow [m^3/s]: the mass flow table / rho0
        return "m3/s", unit_factor(unit, "mass_flow") / RHO_ISO8778
    return next(iter(UNIT_TABLES[kind])), unit_factor(unit, kind)


def parameter_unit(path, scene=None):
    """(kind, default unit) of the number at the parameter path ``path`` (a key of
    :meth:`Scene.parameters` or of a network's ``parameters()``), from :data:`SCHEMA`: the
    entry of its last key in the table of its component's type (the component's type read
    from ``scene`` when given, else the key alone, which has one kind in every table a
    one-chamber scene can hold). A source's inlet orifice (``supply.orifice.b``) is read in
    the source's table. SceneError if the path is not a scene file's key."""
    if path in TOP_SCHEMA:
        return TOP_SCHEMA[path][:2]
    head, _, key = path.partition(".")
    key = key.removeprefix("orifice.")
    if scene is not None:
        tables = [SCHEMA[t] for t in (component_types(scene).get(head),) if t in SCHEMA]
    else:
        tables = [SCHEMA[t] for t in SCHEMA if t not in NODE_TYPES[1:]]
    entries = {t[key][:2] for t in tables if key in t}
    if len(entries) != 1 or next(iter(entries))[0] in ("text", "raw", "law", "dv_offset"):
        raise SceneError(f"parameter '{path}': '{key}' is not a number of a scene file's "
                         f"component{'' if entries else ' (no such key)'}")
    kind, unit = entries.pop()
    return ("dimensionless" if kind == "number" else kind), unit


def component_types(scene):
    """{component name: scene-file type} of a Scene (its chamber and cap are named
    ``chamber`` and ``cap``) or of a network (nodes, caps, edges and feeds)."""
    def kind(device):
        return next(t for cls, t in _DEVICE_TYPES if isinstance(device, cls))

    if isinstance(scene, Scene):
        return {"chamber": "chamber", "cap": "cap",
                **{name: kind(device) for name, _, device in scene.devices()}}
    types = {}
    for node in scene.nodes:
        types[node.name] = ("pressure_source" if node.held else
                            "chamber" if node.rate is None else "syringe_pump")
        types.update({name: "cap" for name, _ in node.caps})
    types.update({e.name: kind(e.device) for e in scene.edges})
    types.update({f.name: kind(f.device) for f in scene.sources})
    return types


def _value(text, kind, unit, where):
    """The SI value of the scene-file value ``text`` of the schema kind ``kind`` (a bare
    number read in ``unit``)."""
    if kind == "standard_flow":
        return parse_quantity(text, "mass_flow", unit, where) / RHO_ISO8778
    if kind == "text":
        if not isinstance(text, str):
            raise SceneError(f"{where}: expected text, got {text!r}")
        return text
    if kind == "raw":
        return text
    if kind == "dv_offset":
        return parse_dv_offset(text, where)
    if kind == "number":
        try:
            return float(text)
        except (TypeError, ValueError, OverflowError):
            raise SceneError(f"{where}: '{text}' is not a finite number") from None
    return parse_quantity(text, kind, unit, where)


def _law_location(text, folder):
    """(what to load, paths tried) for a scene's law: a shipped law name as is; a path as is
    when absolute, else against the scene's folder, then the current directory."""
    if text in shipped_law_names():
        return text, []
    path = Path(text)
    tried = list(dict.fromkeys([path] if path.is_absolute()
                               else [Path(folder or Path.cwd()) / path, Path.cwd() / path]))
    return str(next((p for p in tried if p.exists()), text)), tried


def _law(text, interpolation, folder, where, dv_offset=None):
    """The law named by a scene (see :func:`_law_location`), read with its ``interpolation``
    and ``dv_offset`` when given; a missing file is reported with the paths tried."""
    location, tried = _law_location(str(text), folder)
    options = {} if interpolation is None else {"interpolation": interpolation}
    if dv_offset is not None:
        options["dv_offset"] = dv_offset
    try:
        return get_law(location, **options)
    except MetacapError as err:
        missing = tried and not any(p.exists() for p in tried)
        hint = f"; tried {', '.join(map(str, tried))}" if missing else ""
        raise SceneError(f"{where}: {err}{hint}") from None


def _read_table(table, ctype, cname, folder):
    """Parse one component table against its schema: {key: SI value}; a law is loaded
    (relative paths against ``folder`` first)."""
    schema = SCHEMA[ctype]
    where = f"[components.{cname}]"
    for key in table:
        if key != "type" and key not in schema:
            raise SceneError(f"{where}: unknown key '{key}'{_closest(key, schema)}; valid keys "
                             f"for type '{ctype}': {', '.join(schema)}")
    values = {}
    for key, (kind, unit, default) in schema.items():
        if key in table:
            values[key] = (table[key] if kind == "law"
                           else _value(table[key], kind, unit, f"{where} {key}"))
        elif default is REQUIRED:
            raise SceneError(f"{where}: missing parameter '{key}' (type '{ctype}' needs "
                             f"{', '.join(k for k, v in schema.items() if v[2] is REQUIRED)})")
        else:
            values[key] = default
    if "law" in values:
        values["law"] = _law(values["law"], values.pop("interpolation"), folder, f"{where} law",
                             values.pop("dv_offset"))
    return values


def _orifice(v, where):
    """An Orifice from its conductance (with b, m), or from a round aperture's ``diameter``
    and discharge coefficient ``cd`` (:meth:`Orifice.from_aperture`)."""
    aperture = v.get("diameter") is not None
    if aperture == (v.get("conductance") is not None):
        raise SceneError(f"{where}: give either 'conductance' or 'diameter' (with 'cd'), "
                         "not both and not neither")
    if not aperture and v.get("cd") is not None:
        raise SceneError(f"{where}: 'cd' goes with 'diameter', not with 'conductance'")
    try:
        if aperture:
            return Orifice.from_aperture(v["diameter"], 0.7 if v["cd"] is None else v["cd"],
                                         laminar_ratio=v.get("laminar_ratio", 0.999))
        return Orifice(conductance=v["conductance"], b=v["b"], m=v["m"],
                       laminar_ratio=v.get("laminar_ratio", 0.999))
    except SceneError as err:
        raise SceneError(f"{where}: {err}") from None


def modulation(v, where, folder=None):
    """{"waveform": ...} of a parsed table ``v`` with a waveform or a time table
    (``waveform = {...}`` or ``table = "file.csv"``, not both), {} with neither."""
    if v.get("waveform") is None and v.get("table") is None:
        return {}
    from ..physics.waveform import waveform_from_toml

    if v.get("waveform") is not None and v.get("table") is not None:
        raise SceneError(f"{where}: give 'waveform' or 'table', not both")
    if v.get("waveform") is not None:
        return {"waveform": waveform_from_toml(v["waveform"], f"{where} waveform", folder)}
    return {"waveform": waveform_from_toml({"table": v["table"]}, where, folder)}


def _source(ctype, v, where, folder=None):
    """The source of type ``ctype`` from its parsed table ``v``, with its waveform or time
    table if one is given (:func:`modulation`)."""
    extra = modulation(v, where, folder)
    try:
        if ctype == "pump":
            return Pump(free_flow=v["free_flow"],
                        stall_pressure=v["stall_pressure"], temperature=v["temperature"],
                        **extra)
        if ctype == "mass_flow":
            return ConstantMassFlow(rate=v["rate"], temperature=v["temperature"], **extra)
        if ctype == "supply":
            return RegulatedSupply(pressure=v["pressure"], orifice=_orifice(v, where),
                                   temperature=v["temperature"], **extra)
        return CO2Canister(pressure=v["pressure"], orifice=_orifice(v, where),
                           temperature=v["temperature"], mass=v["mass"],
                           saturation_pressure=v["saturation_pressure"], **extra)
    except SceneError as err:
        raise SceneError(f"{where}: {err}") from None


def read_components(data, where, folder):
    """({name: type}, {name: parsed table}) of the document's [components] (each table
    checked against the schema of its type; laws loaded, relative to ``folder`` first)."""
    comps = data.get("components")
    if not isinstance(comps, dict) or not comps:
        raise SceneError(f"{where}: missing table [components]")
    types, parsed = {}, {}
    for cname, table in comps.items():
        if not isinstance(table, dict):
            raise SceneError(f"[components.{cname}]: must be a table")
        ctype = table.get("type")
        if not isinstance(ctype, str) or ctype not in SCHEMA:
            raise SceneError(f"[components.{cname}] type = '{ctype}'{_closest(ctype, SCHEMA)}: "
                             f"choose one of {', '.join(SCHEMA)}")
        types[cname] = ctype
        parsed[cname] = _read_table(table, ctype, cname, folder)
    return types, parsed


def read_connections(data, types, where):
    """[(label, from, to, via)] of the document's [[connections]], each checked: a table with
    known keys, ``from`` and ``to`` given, every name a component or ``ambient``."""
    names = list(types) + ["ambient"]
    connections = data.get("connections", [])
    if not isinstance(connections, list):
        raise SceneError(f"{where}: 'connections' must be an array of tables [[connections]]")
    out = []
    for k, conn in enumerate(connections):
        cw = f"[[connections]] #{k + 1}"
        if not isinstance(conn, dict):
            raise SceneError(f"{cw}: must be a table with from/to")
        for key in conn:
            if key not in CONNECTION_KEYS:
                raise SceneError(f"{cw}: unknown key '{key}'{_closest(key, CONNECTION_KEYS)}; "
                                 f"valid keys: {', '.join(CONNECTION_KEYS)}")
        for key in ("from", "to"):
            if key not in conn:
                raise SceneError(f"{cw}: missing '{key}'")
        for key in CONNECTION_KEYS:
            if key in conn and conn[key] not in names:
                raise SceneError(f"{cw} {key} = '{conn[key]}': no such component"
                                 f"{_closest(conn[key], names)}; components: "
                                 f"{', '.join(names)}")
        out.append((cw, conn["from"], conn["to"], conn.get("via")))
    return out


def chamber_scene_from_dict(data, name, folder, p0, t1, model):
    """Build the one-chamber :class:`Scene` of the parsed scene file ``data`` (read by
    :func:`metacap_sim.network.scene_file.scene_from_dict`, which checks the top-level keys and
    reads ``p0`` [Pa], ``t1`` [s] and ``model``); errors name the component or connection."""
    where = f"scene '{name}'"
    types, parsed = read_components(data, where, folder)
    for kind in ("chamber", "cap"):
        count = sum(t == kind for t in types.values())
        if count != 1:
            raise SceneError(f"{where}: needs exactly one component of type '{kind}' "
                             f"(found {count})")
    if sum(t == "actuator" for t in types.values()) > 1:
        raise SceneError(f"{where}: at most one component of type 'actuator'")
    chamber_name = next(n for n, t in types.items() if t == "chamber")
    sources, vents, gates, attached, used = {}, {}, {}, set(), set()
    for cw, src, dst, via in read_connections(data, types, where):
        kind_src = types.get(src, "ambient")
        if dst == chamber_name and kind_src in SOURCE_TYPES and via is None:
            sources[src] = _source(kind_src, parsed[src], f"[components.{src}]", folder)
        elif dst == chamber_name and kind_src in ("cap", "actuator") and via is None:
            attached.add(src)
        elif src == chamber_name and dst == "ambient" and types.get(via) == "orifice":
            vents[via] = _orifice(parsed[via], f"[components.{via}]")
            if parsed[via]["opens_above"] is not None:
                gates[via] = parsed[via]["opens_above"]
        else:
            raise SceneError(f"{cw}: cannot connect '{src}' ({kind_src}) to '{dst}'"
                             f"{f' via {via!r}' if via else ''}; allowed: source -> chamber, "
                             "cap/actuator -> chamber, chamber -> ambient via an orifice")
        used.update({src, dst} | ({via} if via else set()))
    for cname in types:
        if cname not in used:
            raise SceneError(f"[components.{cname}]: not connected to anything (dangling); "
                             f"add a [[connections]] entry for it")
    cap_name = next(n for n, t in types.items() if t == "cap")
    act_name = next((n for n, t in types.items() if t == "actuator"), None)
    for part in (cap_name, act_name):
        if part is not None and part not in attached:
            raise SceneError(f"[components.{part}]: not attached to the chamber "
                             f"(connect from = '{part}', to = '{chamber_name}')")
    c = parsed[chamber_name]
    chamber = Chamber(volume=c["volume"], gas=c["gas"], n=c["n"], temperature=c["temperature"],
                      wall_temperature=c["wall_temperature"], heat_transfer=c["heat_transfer"],
                      pressure=c["pressure"])
    cp = parsed[cap_name]
    cap = Cap(**cp)
    actuator = Actuator(parsed[act_name]["law"]) if act_name else None
    return Scene(chamber=chamber, cap=cap, sources=sources, vents=vents, actuator=actuator,
                 name=str(data.get("name", name)), model=model, t1=t1, p0=p0,
                 description=str(data.get("description", "")), gates=gates)
