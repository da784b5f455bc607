"""A pneumatic network: chambers (nodes) holding caps and actuators, flow devices (edges)
between them and the ambient reservoir, and sources feeding them.

Nodes are stateful volumes, edges stateless flow laws (as in Cantera's reactor networks):

- :class:`Node`: a rigid chamber of volume V0 [m^3] with its gas model (``isothermal``,
  ``adiabatic`` or ``energy``), its initial gauge pressure [Pa], temperature [K] and gas
  (``air`` or ``co2``), and the caps and actuators sitting on it (none: a rigid node). A
  node with a displacement ``rate`` is a syringe pump: its volume shrinks at that rate until
  its ``stroke`` ends.
- :class:`Edge`: a flow device (:class:`~metacap_sim.physics.flow.Orifice`,
  :class:`~metacap_sim.physics.flow.Tube`, :class:`~metacap_sim.physics.flow.CheckValve`) from node
  ``a`` to node ``b`` (either may be ``"ambient"``), optionally gated by a cap: open while that
  cap's
  volume change exceeds ``opens_above`` [m^3].
- :class:`Feed`: a source (pump, mass flow, supply, CO2 canister) into a node.

``ambient`` is one reservoir of air at p0 [Pa] and 293.15 K, shared by every device. Every
number is SI. A network is built in Python or read from a scene file (see
:mod:`metacap_sim.network.scene`); :meth:`Network.from_scene` turns a one-chamber scene into one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..errors import SceneError
from ..inputs import as_choice, as_instance, as_number, as_positive
from ..units import P_ATM, T_REF

AMBIENT = "ambient"
NODE_GASES = ("isothermal", "adiabatic", "energy", "polytropic")
NETWORK_MODELS = ("hybrid", "inertial")
SYRINGE_STROKE = 0.99  # a syringe's default stroke, as a fraction of its volume
HELD_VOLUME = 1e-3  # a scene file's pressure source [m^3]: only its mass column depends on it


@dataclass(frozen=True)
class Node:
    """A chamber: rigid volume ``volume`` [m^3]; ``gas`` ``isothermal`` (T fixed),
    ``adiabatic`` (energy equation, no heat transfer), ``energy`` (with wall heat transfer
    ``heat_transfer`` = hA [W/K] to a wall at ``wall_temperature`` [K]) or ``polytropic``
    (a closed mass, p V^n fixed, with the index ``n`` >= 1: no source or edge); initial gauge
    ``pressure`` [Pa], ``temperature`` [K] and ``species`` (``air`` or ``co2``); ``caps`` and
    ``actuators``: tuples of (name, Cap) and (name, Actuator) on its gas.

    An ideal pressure source is a node ``held`` at its gauge ``pressure``: p = P0 + P stays
    imposed whatever flows, and its gas mass is what flows in and out,

        p(t) = P0 + P w(t),      dm/dt = sum of the flows into it      [Pa, kg/s]

    (isothermal, rigid: no cap, actuator or plunger); its mass shows the gas it supplied.
    ``waveform`` (held nodes only): a :class:`~metacap_sim.physics.waveform.Waveform` or a factor
    table w(t) (1 without), or a ``pressure`` table, whose values are P(t) [Pa gauge].

    A syringe pump is a node with a ``rate``: its plunger displaces Q = ``rate`` [m^3/s] of
    the gas it holds (``volume`` at t = 0) until it has travelled ``stroke`` [m^3] (None: the
    whole volume less 1 %, following ``volume``), so that

        V(t) = V0 - Q min(t, t_end),      t_end = stroke / Q      [m^3, s].

    Q is an actual volume per time (the plunger's swept volume), not a standard-volume mass
    flow. A syringe holds no cap or actuator; it drives a chamber through an :class:`Edge`."""

    name: str
    volume: float
    gas: str = "isothermal"
    pressure: float = 0.0
    temperature: float = T_REF
    species: str = "air"
    heat_transfer: float = 0.0
    wall_temperature: float = T_REF
    caps: tuple = ()
    actuators: tuple = ()
    rate: float | None = None
    stroke: float | None = None
    n: float | None = None
    held: bool = False
    waveform: object = None

    def __post_init__(self):
        where = f"[components.{self.name}]"
        if (self.n is None) != (self.gas != "polytropic"):
            raise SceneError(f"{where} n: a polytropic node needs its index n, and only a "
                             "polytropic node has one")
        if self.n is not None:
            object.__setattr__(self, "n", as_number(self.n, f"{where} n", ""))
            if not (math.isfinite(self.n) and self.n >= 1):
                raise SceneError(f"{where} n = {self.n}: the polytropic index must be >= 1")
        for key, unit in (("volume", "m^3"), ("temperature", "K"), ("wall_temperature", "K")):
            object.__setattr__(self, key, as_positive(getattr(self, key), f"{where} {key}",
                                                      unit))
        for key, unit in (("pressure", "Pa"), ("heat_transfer", "W/K")):
            object.__setattr__(self, key, as_number(getattr(self, key), f"{where} {key}",
                                                    unit))
        as_choice(self.gas, NODE_GASES, f"{where} gas")
        from ..physics.species import SPECIES

        as_choice(self.species, SPECIES, f"{where} species")
        if self.heat_transfer < 0:
            raise SceneError(f"{where} heat_transfer = {self.heat_transfer}: must be >= 0 W/K")
        if self.heat_transfer > 0 and self.gas != "energy":
            raise SceneError(f"{where} heat_transfer = {self.heat_transfer} W/K needs gas = "
                             f"'energy' (gas is '{self.gas}')")
        if self.pressure < 0:
            raise SceneError(f"{where} pressure = {self.pressure}: the initial gauge pressure "
                             "must be >= 0 Pa")
        if not isinstance(self.held, bool):
            raise SceneError(f"{where} held = {self.held!r}: must be true or false")
        if self.held and (self.gas != "isothermal" or self.caps or self.actuators
                          or self.rate is not None):
            raise SceneError(f"{where} held: a pressure source is a rigid isothermal chamber "
                             "(gas = 'isothermal', no cap, actuator or rate)")
        snapping = [("cap", c) for _, c in self.caps] + [
            (f"actuator '{name}'", a) for name, a in self.actuators if a.law.features().peaks]
        for kind, element in snapping:
            peaks = element.law.features().peaks
            limit = peaks[0].p if peaks else float(element.law.pressure(element.law.dv_max))
            if self.pressure >= limit:
                raise SceneError(f"{where} pressure = {self.pressure / 1e3:.6g} kPa: must lie "
                                 f"below the {kind}'s first peak ({limit / 1e3:.6g} kPa)")
        self._check_syringe(where)
        if self.waveform is not None and (not self.held or getattr(
                self.waveform, "kind", None) not in ("factor", "pressure")):
            raise SceneError(f"{where} waveform: only a held chamber (a pressure source) takes "
                             "one, a Waveform or a table of kind 'factor' or 'pressure'")

    def _check_syringe(self, where):
        """A syringe's rate Q >= 0 [m^3/s] and stroke in (0, V0) [m^3], no cap or actuator."""
        if self.rate is None:
            if self.stroke is not None:
                raise SceneError(f"{where} stroke: only a syringe pump has a stroke (give its "
                                 "rate too)")
            return
        object.__setattr__(self, "rate", as_number(self.rate, f"{where} rate", "m^3/s"))
        if not self.rate >= 0:
            raise SceneError(f"{where} rate = {self.rate:g} m^3/s ({self.rate * 6e7:.6g} "
                             "mL/min): the plunger's displacement rate must be >= 0 (it "
                             "pushes)")
        if self.stroke is not None:
            object.__setattr__(self, "stroke", as_number(self.stroke, f"{where} stroke",
                                                         "m^3"))
            if not 0 < self.stroke < self.volume:
                raise SceneError(f"{where} stroke = {self.stroke * 1e6:.6g} mL: must lie "
                                 f"between 0 and the syringe's volume ({self.volume * 1e6:.6g} "
                                 "mL), both excluded")
        if self.caps or self.actuators:
            held = (self.caps + self.actuators)[0][0]
            raise SceneError(f"{where}: a syringe pump holds no cap or actuator ('{held}' is "
                             "on it); put it on a chamber joined to the syringe by an edge")

    def held_pressure(self, pressure, t):
        """The imposed gauge pressure [Pa] of a held node at time ``t`` [s] (``pressure``:
        its number, a float or traced): P w(t), or the ``pressure`` table's P(t)."""
        if self.waveform is None:
            return pressure + 0.0 * t
        if self.waveform.kind == "pressure":
            return self.waveform.value(t) + 0.0 * pressure
        return pressure * self.waveform.value(t)

    @property
    def syringe_stroke(self):
        """The stroke [m^3] of a syringe node (the given one, else 99 % of its volume)."""
        return SYRINGE_STROKE * self.volume if self.stroke is None else self.stroke

    @property
    def cap(self):
        """The first (name, Cap) on this node, or None."""
        return self.caps[0] if self.caps else None


@dataclass(frozen=True)
class Edge:
    """Flow device ``device`` named ``name`` from node ``a`` to node ``b`` (or ambient);
    ``gate`` = (cap name, x_open [m^3]) for a vent open only while that cap's x > x_open."""

    name: str
    a: str
    b: str
    device: object
    gate: tuple | None = None


@dataclass(frozen=True)
class Feed:
    """Source ``device`` named ``name`` feeding node ``node``."""

    name: str
    node: str
    device: object


@dataclass(frozen=True)
class Network:
    """Nodes, edges and sources of a pneumatic network; see the module docstring."""

    nodes: tuple
    edges: tuple = ()
    sources: tuple = ()
    name: str = "network"
    description: str = ""
    t1: float = 1.0
    p0: float = P_ATM
    model: str = "auto"

    def __post_init__(self):
        from ..physics.flow import (
            CheckValve,
            ConstantMassFlow,
            Orifice,
            Pump,
            RegulatedSupply,
            Tube,
            check_ambient,
        )

        object.__setattr__(self, "nodes", tuple(self.nodes))
        object.__setattr__(self, "edges", tuple(self.edges))
        object.__setattr__(self, "sources", tuple(self.sources))
        if not self.nodes:
            raise SceneError(f"network '{self.name}': needs at least one chamber")
        for node in self.nodes:
            as_instance(node, (Node,), "[network] nodes")
        names = [n.name for n in self.nodes]
        elements = [e for n in self.nodes for e, _ in n.caps + n.actuators]
        devices = [e.name for e in self.edges] + [s.name for s in self.sources]
        every = names + elements + devices
        twice = sorted({k for k in every if every.count(k) > 1})
        if twice or AMBIENT in every:
            raise SceneError(f"network '{self.name}': component name '{(twice or [AMBIENT])[0]}'"
                             " is used twice (or is the reserved 'ambient')")
        caps = {c: n for n in self.nodes for c, _ in n.caps}
        for edge in self.edges:
            as_instance(edge, (Edge,), "[network] edges")
            as_instance(edge.device, (Orifice, Tube, CheckValve), f"[components.{edge.name}]")
            for end in (edge.a, edge.b):
                if end != AMBIENT and end not in names:
                    raise SceneError(f"[components.{edge.name}]: no chamber '{end}'; chambers: "
                                     f"{', '.join(names)}")
            if edge.a == edge.b:
                raise SceneError(f"[components.{edge.name}]: connects '{edge.a}' to itself")
            if edge.gate is not None:
                cap, x_open = edge.gate
                if cap not in caps:
                    raise SceneError(f"[components.{edge.name}] gate: no cap '{cap}'; caps: "
                                     f"{', '.join(caps) or 'none'}")
                law = dict(caps[cap].caps)[cap].law
                x_open = as_number(x_open, f"[components.{edge.name}] opens_above", "m^3")
                if not 0 < x_open < law.dv_max:
                    raise SceneError(f"[components.{edge.name}] opens_above = {x_open} m^3: "
                                     f"must lie inside the cap's table, between 0 and "
                                     f"{law.dv_max * 1e6:.6g} mL")
                object.__setattr__(edge, "gate", (cap, x_open))
        closed = {n.name for n in self.nodes if n.gas == "polytropic"}
        for name in [e.name for e in self.edges if {e.a, e.b} & closed] + [
                f.name for f in self.sources if f.node in closed]:
            raise SceneError(f"[components.{name}]: gas 'polytropic' is the law of a closed "
                             "mass of gas (the algebraic snap), and a flow would carry gas at "
                             "the chamber's compressed temperature; give that chamber gas "
                             "'isothermal', or 'energy' (the energy equation, at every model "
                             "level of metacap_sim.simulate)")
        for feed in self.sources:
            as_instance(feed, (Feed,), "[network] sources")
            as_instance(feed.device, (Pump, ConstantMassFlow, RegulatedSupply),
                        f"[components.{feed.name}]")
            if feed.node not in names:
                raise SceneError(f"[components.{feed.name}]: no chamber '{feed.node}'; "
                                 f"chambers: {', '.join(names)}")
        object.__setattr__(self, "p0", as_positive(self.p0, "[scene] p0", "Pa"))
        for feed in self.sources:
            check_ambient(feed.device, self.p0, f"[components.{feed.name}]")
        object.__setattr__(self, "t1", as_positive(self.t1, "[scene] t1", "s"))
        as_choice(self.model, NETWORK_MODELS + ("auto",), "[scene] model")

    def node(self, name):
        """The node named ``name``."""
        return next(n for n in self.nodes if n.name == name)

    def index(self, name):
        """Index of node ``name`` in :attr:`nodes`, -1 for ambient."""
        return -1 if name == AMBIENT else [n.name for n in self.nodes].index(name)

    # ------------------------------------------------------------------ parameters
    def parameters(self):
        """Every number of the network by path (``chamber.volume``, ``channel.diameter``,
        ``pump.free_flow``, ``aperture.opens_above``, ``p0``): the solver's traced inputs."""
        prm = {"p0": self.p0}
        for node in self.nodes:
            prm.update(_numbers(node, node.name, skip=("caps", "actuators")))
            for name, cap in node.caps:
                prm.update(_numbers(cap, name, skip=("law",)))
        for edge in self.edges:
            prm.update(_numbers(edge.device, edge.name))
            if edge.gate is not None:
                prm[f"{edge.name}.opens_above"] = edge.gate[1]
        for feed in self.sources:  # a source's gas constant is that of its species, not a
            # number of the scene file
            prm.update(_numbers(feed.device, feed.name, skip=("gas_constant",)))
        return {k: float(v) for k, v in prm.items()}

    def with_parameter(self, path, value):
        """A copy with the number at ``path`` (a key of :meth:`parameters`) set to ``value``,
        rebuilt through the constructors, so validated like a new network."""
        keys = self.parameters()
        as_instance(path, str, "parameter path")
        if path not in keys:
            import difflib

            close = difflib.get_close_matches(path, list(keys), n=1, cutoff=0.5)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise SceneError(f"parameter '{path}'{hint}: valid names: {', '.join(keys)}")
        if path == "p0":
            return dataclasses.replace(self, p0=value)
        head, _, field = path.partition(".")
        if field == "opens_above":
            edges = tuple(dataclasses.replace(e, gate=(e.gate[0], value)) if e.name == head
                          else e for e in self.edges)
            return dataclasses.replace(self, edges=edges)
        nodes = tuple(_replaced(n, field, value) if n.name == head else n for n in self.nodes)
        nodes = tuple(dataclasses.replace(n, caps=tuple(
            (c, _replaced(cap, field, value) if c == head else cap) for c, cap in n.caps))
            for n in nodes)
        edges = tuple(dataclasses.replace(e, device=_replaced(e.device, field, value))
                      if e.name == head else e for e in self.edges)
        feeds = tuple(dataclasses.replace(s, device=_replaced(s.device, field, value))
                      if s.name == head else s for s in self.sources)
        return dataclasses.replace(self, nodes=nodes, edges=edges, sources=feeds)

    def with_parameters(self, params):
        net = self
        for path, value in (params or {}).items():
            net = net.with_parameter(path, value)
        return net

    def structure_key(self):
        """What compiled code depends on besides :meth:`parameters` (hashable)."""
        def law_key(law):
            return (law.name, law.coeffs.tobytes(), law.breaks.tobytes())

        return (tuple((n.name, n.gas, n.species, tuple(law_key(c.law) for _, c in n.caps),
                       tuple(law_key(a.law) for _, a in n.actuators), n.rate is None,
                       n.stroke is None, n.held,
                       None if n.waveform is None else repr(n.waveform)) for n in self.nodes),
                tuple((e.name, e.a, e.b, type(e.device).__name__, e.gate is not None,
                       _static(e.device)) for e in self.edges),
                tuple((s.name, s.node, type(s.device).__name__, _static(s.device))
                      for s in self.sources))

    # ------------------------------------------------------------------ one chamber
    @classmethod
    def from_scene(cls, scene, gas=None):
        """The one-chamber :class:`~metacap_sim.network.scene.Scene` as a network (node ``chamber``,
        cap ``cap``, actuator ``actuator``, its sources and vents); ``gas`` overrides the
        chamber's gas model (``polytropic``: a closed node of index ``chamber.n``)."""
        ch = scene.chamber
        gas = ch.gas if gas is None else gas
        species = _species_of(ch.gas_constant, "[chamber] gas_constant")
        node = Node("chamber", ch.volume, gas=gas, pressure=ch.pressure, species=species,
                    temperature=ch.temperature, heat_transfer=ch.heat_transfer,
                    wall_temperature=ch.wall_temperature, caps=(("cap", scene.cap),),
                    n=ch.n if gas == "polytropic" else None,
                    actuators=(("actuator", scene.actuator),) if scene.actuator else ())
        edges = tuple(Edge(name, "chamber", AMBIENT, device,
                           gate=("cap", scene.gates[name]) if name in scene.gates else None)
                      for name, device in scene.vents.items())
        feeds = tuple(Feed(name, "chamber", _with_species(device, name))
                      for name, device in scene.sources.items())
        return cls(nodes=(node,), edges=edges, sources=feeds, name=scene.name,
                   description=scene.description, t1=scene.t1, p0=scene.p0)


def _species_of(gas_constant, where):
    """The species (``air`` or ``co2``) whose gas constant is ``gas_constant`` [J/(kg K)]; a
    network node or source holds one of them (SceneError naming ``where`` otherwise)."""
    from ..physics.species import SPECIES, species_arrays

    r = species_arrays()[0]
    match = [name for name, value in zip(SPECIES, r) if abs(gas_constant - value) <= 1e-9 * value]
    if not match:
        raise SceneError(f"{where} = {gas_constant:g} J/(kg K): the network engine's gases are "
                         + ", ".join(f"{n} ({v:g} J/(kg K))" for n, v in zip(SPECIES, r)))
    return match[0]


def _with_species(device, name):
    """A source device whose explicit ``gas_constant`` names its species (a CO2 valve's feed
    given by its gas constant feeds CO2)."""
    r = getattr(device, "gas_constant", None)
    if r is None or not hasattr(device, "species"):
        return device
    return dataclasses.replace(device, species=_species_of(r, f"[components.{name}] "
                                                             "gas_constant"))


def _numbers(obj, prefix, skip=()):
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.name in skip:
            continue
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            if f.name != "waveform":
                out.update(_numbers(value, f"{prefix}.{f.name}"))
        elif isinstance(value, (int, float)) and not isinstance(value, bool) \
                and math.isfinite(value):
            out[f"{prefix}.{f.name}"] = value
    return out


def _replaced(obj, path, value):
    head, _, rest = path.partition(".")
    new = _replaced(getattr(obj, head), rest, value) if rest else value
    return dataclasses.replace(obj, **{head: new})


def _static(obj):
    """What compiled code takes from a device besides its numbers: which fields are None,
    its text fields (a source's species) and its waveform."""
    def kind(value):
        if value is None or isinstance(value, str):
            return value
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return repr(value) if hasattr(value, "jump_times") else _static(value)
        return "number"

    return tuple((f.name, kind(getattr(obj, f.name))) for f in dataclasses.fields(obj))


def with_numbers(obj, prefix, prm):
    """A copy of the device ``obj`` with its numbers taken from ``prm`` (traced values are
    set without re-validation)."""
    import copy

    new = copy.copy(obj)
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}.{f.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type) \
                and f.name != "waveform":
            object.__setattr__(new, f.name, with_numbers(value, key, prm))
        elif key in prm:
            object.__setattr__(new, f.name, prm[key])
    return new
