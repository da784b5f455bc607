"""Scene files that describe networks (several chambers, channels between them, waveforms).

The same TOML as a one-chamber scene (:mod:`metacap_sim.network.scene`), with these additions::

    [components.body]            # any number of chambers; a chamber may hold no cap, or
                                 # several (each a [[connections]] from a cap to it)
    type = "chamber"
    volume = "5 mL"
    gas = "isothermal"           # or "adiabatic", "energy"
    species = "air"              # the gas it starts with: "air" or "co2"

    [components.channel]         # edges: orifice, tube, check_valve
    type = "tube"
    length = "40 mm"
    diameter = "1.5 mm"

    [[connections]]              # an edge between two chambers, or a chamber and ambient
    from = "cap_chamber"
    to = "body"
    via = "channel"

    [components.syringe]         # a syringe pump: a chamber whose plunger sweeps its gas
    type = "syringe_pump"
    volume = "60 mL"             # the gas in the syringe at t = 0
    rate = "60 mL/min"           # the plunger's swept volume per time (not a standard flow)
    stroke = "50 mL"             # optional; default: 99 % of the volume

    [[connections]]              # it drives a chamber through an edge, like a chamber
    from = "syringe"
    to = "body"
    via = "channel"

    [components.line]            # an ideal pressure source: a node held at its pressure
    type = "pressure_source"     # whatever flows (a compressor line, a wall outlet)
    pressure = "300 kPa"
    waveform = { shape = "ramp", period = "0.2 s" }    # optional; or table = "p.csv"

    [components.pump]            # a source may be modulated in time
    type = "pump"
    free_flow = "1.5 L/min"
    stall_pressure = "70 kPa"
    waveform = { shape = "square", period = "2 s", duty = 0.5 }

A gated orifice (``opens_above``) is gated by the cap named in its ``gate`` key, or by the cap
of its upstream chamber when that chamber holds exactly one. A file is read as a network when
it needs one of these features; otherwise it stays a one-chamber :class:`Scene`.

This module is the reader of every scene file (:func:`load_scene`, :func:`scene_from_dict`):
the components' schema and their builders are :mod:`metacap_sim.network.scene`'s.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..errors import SceneError
from ..laws.library import data_dir
from .scene import (EDGE_TYPES, NODE_TYPES, SCENE_MODELS, SCHEMA, SOURCE_TYPES, TOP_KEYS,
                    Actuator, Cap, _closest, _law_location, _orifice, _source, _value,
                    chamber_scene_from_dict, modulation, read_components, read_connections)
from ..units import P_ATM
from .description import AMBIENT, HELD_VOLUME, Edge, Feed, Network, Node

NETWORK_KEYS = {"chamber": ("species",), "orifice": ("gate",),
                **{t: ("waveform", "table") for t in ("pump", "mass_flow", "supply",
                                                      "co2_canister")},
                "syringe_pump": tuple(SCHEMA["syringe_pump"])}


def needs_network(data):
    """True when the parsed scene file ``data`` uses a network feature: several chambers
    or one with no cap or several, a tube or check valve, an edge between chambers or from
    ambient, a chamber gas or species only nodes have, a gate key, a source waveform, a
    syringe pump or a pressure source."""
    comps = data.get("components")
    if not isinstance(comps, dict):
        return False
    types = {n: t.get("type") for n, t in comps.items()
             if isinstance(t, dict) and isinstance(t.get("type"), str)}
    chambers = [n for n, t in types.items() if t == "chamber"]
    if len(chambers) > 1 or any(t in ("tube", "check_valve", "syringe_pump", "pressure_source")
                                for t in types.values()):
        return True
    for name, table in comps.items():
        if name not in types:
            continue
        if any(key in table for key in NETWORK_KEYS.get(types[name], ())):
            return True
        if table.get("type") == "chamber" and table.get("gas") == "adiabatic":
            return True
    connections = data.get("connections", [])
    caps_on = {c: 0 for c in chambers}
    for conn in connections if isinstance(connections, list) else []:
        if not isinstance(conn, dict):
            continue
        src, dst = conn.get("from"), conn.get("to")
        if src == AMBIENT or (types.get(src) == "chamber" and types.get(dst) == "chamber"):
            return True
        if types.get(src) == "cap" and dst in caps_on:
            caps_on[dst] += 1
    return bool(chambers) and (sum(caps_on.values()) == 0 or max(caps_on.values()) > 1)


def network_from_dict(data, name, folder, p0, t1, model):
    """Build a :class:`Network` from the parsed scene file ``data`` (see the module
    docstring); errors name the component or connection."""
    from ..physics.flow import CheckValve, Tube

    if model == "quasistatic":
        raise SceneError(f"scene '{name}' model = 'quasistatic': that level runs one chamber; "
                         "a network takes model = 'auto', 'hybrid' or 'inertial'")
    types, parsed = read_components(data, f"scene '{name}'", folder)
    chambers = [n for n, t in types.items() if t in NODE_TYPES]
    if not chambers:
        raise SceneError(f"scene '{name}': needs at least one component of type "
                         f"{', '.join(repr(t) for t in NODE_TYPES)}")
    held = {c: {"caps": [], "actuators": []} for c in chambers}
    edges, feeds, used = [], [], set()
    for cw, src, dst, via in read_connections(data, types, f"scene '{name}'"):
        ksrc, kdst = types.get(src, AMBIENT), types.get(dst, AMBIENT)
        if via is None and kdst in NODE_TYPES and ksrc in ("cap", "actuator"):
            if src in used:
                raise SceneError(f"{cw}: '{src}' is already attached to a chamber")
            held[dst]["caps" if ksrc == "cap" else "actuators"].append(src)
        elif via is None and kdst in NODE_TYPES and ksrc in SOURCE_TYPES:
            if src in used:
                raise SceneError(f"{cw}: source '{src}' already feeds a chamber")
            feeds.append(Feed(src, dst, _source(ksrc, parsed[src], f"[components.{src}]",
                                                folder)))
        elif (via is not None and types.get(via) in EDGE_TYPES and src != dst
              and ksrc in NODE_TYPES + (AMBIENT,) and kdst in NODE_TYPES + (AMBIENT,)):
            if via in used:
                raise SceneError(f"{cw}: device '{via}' is already used by another connection")
            edges.append((via, src, dst))
        else:
            raise SceneError(f"{cw}: cannot connect '{src}' ({ksrc}) to '{dst}' ({kdst})"
                             f"{f' via {via!r}' if via else ''}; allowed: source -> chamber, "
                             "cap/actuator -> chamber, chamber/syringe_pump/pressure_source/"
                             "ambient -> chamber/syringe_pump/pressure_source/ambient via an "
                             "orifice, tube or check_valve")
        used.update({src, dst} | ({via} if via else set()))
    for cname in types:
        if cname not in used:
            raise SceneError(f"[components.{cname}]: not connected to anything (dangling); "
                             "add a [[connections]] entry for it")
    nodes = []
    for c in chambers:
        v = parsed[c]
        elements = {"caps": tuple((n, Cap(**parsed[n])) for n in held[c]["caps"]),
                    "actuators": tuple((n, Actuator(parsed[n]["law"]))
                                       for n in held[c]["actuators"])}
        if types[c] == "pressure_source":
            nodes.append(Node(c, HELD_VOLUME, pressure=v["pressure"], held=True,
                              temperature=v["temperature"], species=v["species"], **elements,
                              **modulation(v, f"[components.{c}]", folder)))
            continue
        syringe = {"rate": v["rate"], "stroke": v["stroke"]} if "rate" in v else {}
        nodes.append(Node(c, v["volume"], gas=v["gas"], pressure=v["pressure"],
                          temperature=v["temperature"], species=v["species"],
                          heat_transfer=v["heat_transfer"],
                          wall_temperature=v["wall_temperature"], **elements, **syringe))
    cap_of = {c: held[c]["caps"] for c in chambers}
    built = []
    for via, src, dst in edges:
        v, where = parsed[via], f"[components.{via}]"
        kind = types[via]
        try:
            if kind == "tube":
                device = Tube(length=v["length"], diameter=v["diameter"], balance=v["balance"])
            elif kind == "check_valve":
                device = CheckValve(cracking_pressure=v["cracking_pressure"],
                                    conductance=v["conductance"], b=v["b"], m=v["m"])
            else:
                device = _orifice(v, where)
        except SceneError as err:
            raise SceneError(f"{where}: {err}") from None
        gate = None
        if kind == "orifice" and v["opens_above"] is not None:
            cap = v["gate"]
            if cap is None:
                own = cap_of.get(src, []) + cap_of.get(dst, [])
                if len(own) != 1:
                    raise SceneError(f"{where}: opens_above needs the gating cap: add gate = "
                                     "\"<cap name>\"")
                cap = own[0]
            gate = (cap, v["opens_above"])
        elif kind == "orifice" and v["gate"] is not None:
            raise SceneError(f"{where}: 'gate' needs 'opens_above' (the cap volume at which "
                             "it opens)")
        built.append(Edge(via, src, dst, device, gate))
    return Network(nodes=tuple(nodes), edges=tuple(built), sources=tuple(feeds),
                   name=str(data.get("name", name)),
                   description=str(data.get("description", "")), t1=t1, p0=p0,
                   model=model)


def scene_from_dict(data, name="scene", folder=None):
    """Build a :class:`~metacap_sim.network.scene.Scene` or a :class:`Network` from the parsed TOML
    document ``data``; relative law paths are looked for in ``folder`` (the scene file's),
    then in the current directory. An impact scene (an impactor, a linear actuator or a cap
    with a ``force_law``) is read as an :class:`~metacap_sim.network.impact_scene.ImpactScene`."""
    from .impact_scene import impact_scene_from_dict, is_impact_document

    if is_impact_document(data):
        return impact_scene_from_dict(data, name, folder)
    for key in data:
        if key not in TOP_KEYS:
            raise SceneError(f"scene '{name}': unknown top-level key '{key}'"
                             f"{_closest(key, TOP_KEYS)}; valid keys: {', '.join(TOP_KEYS)}")
    where = f"scene '{name}'"
    p0 = _value(data.get("p0", P_ATM), "pressure", "Pa", f"{where} p0")
    t1 = _value(data.get("t1", 1.0), "time", "s", f"{where} t1")
    model = data.get("model", "auto")
    if model not in SCENE_MODELS:
        raise SceneError(f"{where} model = '{model}'{_closest(model, SCENE_MODELS)}: "
                         f"choose one of {', '.join(SCENE_MODELS)}")
    if needs_network(data):
        return network_from_dict(data, name, folder, p0, t1, model)
    return chamber_scene_from_dict(data, name, folder, p0, t1, model)


def shipped_scene_names():
    """Names of the shipped scenes, sorted."""
    return sorted(p.stem for p in (data_dir() / "scenes").glob("*.toml"))


def _scene_path(name_or_path) -> Path:
    text = str(name_or_path)
    shipped = data_dir() / "scenes" / f"{text}.toml"
    path = shipped if shipped.is_file() else Path(text)
    if not path.is_file():
        names = shipped_scene_names()
        raise SceneError(f"unknown scene '{text}'{_closest(text, names)}: not a shipped scene "
                         f"nor a file; shipped scenes: {', '.join(names)}")
    return path


def _read_toml(path):
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(f"{path}: cannot read the file ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{path}: not valid TOML ({err})") from None


def load_scene(name_or_path):
    """A shipped scene by name (``gripper_90mL``) or a TOML file by path, as a one-chamber
    :class:`~metacap_sim.network.scene.Scene` or a :class:`Network`. A relative law path in the file
    is looked for in the file's folder, then in the current directory."""
    path = _scene_path(name_or_path)
    return scene_from_dict(_read_toml(path), name=path.stem, folder=path.parent)


def scene_files(name_or_path) -> list[Path]:
    """The files :func:`load_scene` reads: the TOML file, the law files and the sources' time
    tables it names."""
    from .impact_scene import force_law_files
    from ..physics.waveform import source_tables

    path = _scene_path(name_or_path)
    data = _read_toml(path)
    comps = data.get("components")
    tables = [t for t in (comps.values() if isinstance(comps, dict) else ())
              if isinstance(t, dict)]
    laws = [table["law"] for table in tables if isinstance(table.get("law"), str)]
    located = (Path(_law_location(law, path.parent)[0]) for law in laws)
    return ([path] + [p for p in located if p.is_file()]
            + [p for table in tables for p in source_tables(table, path.parent)]
            + force_law_files(data, path.parent))
