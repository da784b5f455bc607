"""What an impact scene is: a cap on its force-deflection law, struck at its apex by an
impactor, and perhaps pushed back open by a linear actuator (the paper's passive gripper,
Fig. 2). The components are validated at construction; :func:`impact_scene_from_dict` reads
them from a scene file, :mod:`metacap_sim.levels.impact` runs them.

Scene file (units written out; every key's meaning below)::

    t1 = "10 ms"

    [components.ball]
    type = "impactor"
    mass = "50 g"                    # m [kg] > 0
    speed = "5.8 m/s"                # v0 [m/s] >= 0, toward the cap, at contact at t = 0
    # contact_stiffness = "2e5 N/m"  # kc: a penalty spring; left out: a rigid contact

    [components.cap]
    type = "cap"
    force_law = "cap.csv"            # delta [mm],F [N]: a shipped name, or a path (beside the
                                     # scene file first, then the current directory)
    mass = "1 g"                     # mc: the cap's effective (modal) mass [kg] >= 0
    damping = "0.2 N*s/m"            # c [N s/m] >= 0
    # start = "everted"              # the initial state: undeformed (default) or everted

    [components.opener]              # optional
    type = "linear_actuator"
    force = "4 N"                    # pushes the apex back open (or displacement = "5 mm")
    waveform = { shape = "step", start = "20 ms" }   # a factor w(t), as for sources
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import MetacapError, SceneError
from ..laws.force_law import as_force_law, get_force_law, shipped_force_law_names
from ..inputs import as_choice, as_instance, as_number
from ..units import parse_quantity
from ..physics.waveform import TableWaveform, Waveform, waveform_from_toml

IMPACT_TYPES = ("impactor", "linear_actuator")
STARTS = ("undeformed", "everted")
TOP_KEYS = ("name", "description", "model", "t1", "components")
# key -> (unit kind, default unit) of each component type's numbers; force_law, start and
# waveform are read apart
SCHEMA = {
    "impactor": {"mass": ("mass", "kg"), "speed": ("speed", "m/s"),
                 "contact_stiffness": ("stiffness", "N/m")},
    "cap": {"force_law": None, "mass": ("mass", "kg"), "damping": ("dashpot", "N*s/m"),
            "start": None, "interpolation": None},
    "linear_actuator": {"force": ("force", "N"), "displacement": ("length", "m"),
                        "waveform": None},
}
REQUIRED = {"impactor": ("mass", "speed"), "cap": ("force_law",), "linear_actuator": ()}


def _checked(value, name, unit, positive=False):
    """``value`` as a finite float >= 0 (> 0 with ``positive``), else SceneError."""
    x = as_number(value, name, unit)
    ok = math.isfinite(x) and (x > 0 if positive else x >= 0)
    if not ok:
        rule = "> 0" if positive else ">= 0"
        raise SceneError(f"{name} = {x:g}: must be a finite number {rule} ({unit})")
    return x


@dataclass(frozen=True)
class Impactor:
    """A rigid body of mass ``mass`` [kg] that touches the apex at t = 0 moving at ``speed``
    [m/s] toward it; ``contact_stiffness`` kc [N/m] makes the contact a penalty spring
    N = kc max(x - delta, 0), None a rigid (perfectly plastic) contact."""

    mass: float
    speed: float
    contact_stiffness: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "mass", _checked(self.mass, "[impactor] mass", "kg", True))
        object.__setattr__(self, "speed", _checked(self.speed, "[impactor] speed", "m/s"))
        if self.contact_stiffness is not None:
            object.__setattr__(self, "contact_stiffness", _checked(
                self.contact_stiffness, "[impactor] contact_stiffness", "N/m", True))


@dataclass(frozen=True)
class ForceCap:
    """A cap on its force-deflection ``law`` (:class:`~metacap_sim.laws.force_law.ForceLaw`, or
    a path of a force table), with the effective mass ``mass`` [kg] of its moving apex and a
    viscous ``damping`` [N s/m]; it starts ``undeformed`` (delta = 0) or ``everted`` (at the
    law's everted state)."""

    law: object
    mass: float = 0.0
    damping: float = 0.0
    start: str = "undeformed"

    def __post_init__(self):
        object.__setattr__(self, "law", as_force_law(self.law, "[cap] force_law"))
        object.__setattr__(self, "mass", _checked(self.mass, "[cap] mass", "kg"))
        object.__setattr__(self, "damping", _checked(self.damping, "[cap] damping", "N s/m"))
        object.__setattr__(self, "start", as_choice(self.start, STARTS, "[cap] start"))
        if self.start == "everted" and self.law.features().everted_dv is None:
            raise SceneError(f"[cap] start = 'everted': force law '{self.law.name}' has no "
                             f"everted state (class {self.law.features().law_class})")


@dataclass(frozen=True)
class LinearActuator:
    """A rod on the apex that pushes it back toward the undeformed state (to reopen the
    gripper): a ``force`` [N] > 0, F_a(t) = force w(t), or a ``displacement`` [m] > 0 that
    it imposes, delta(t) = delta(0) - displacement w(t) (exactly one of them); ``waveform``
    w(t) (a :class:`~metacap_sim.physics.waveform.Waveform` factor; None: 1 from t = 0)."""

    force: float | None = None
    displacement: float | None = None
    waveform: object = None

    def __post_init__(self):
        if (self.force is None) == (self.displacement is None):
            raise SceneError("[linear_actuator]: give exactly one of force (N) and "
                             "displacement (m)")
        for key, unit in (("force", "N"), ("displacement", "m")):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _checked(getattr(self, key),
                                                       f"[linear_actuator] {key}", unit, True))
        if self.waveform is not None:
            as_instance(self.waveform, (Waveform, TableWaveform), "[linear_actuator] waveform")
            if getattr(self.waveform, "kind", "factor") != "factor":
                raise SceneError("[linear_actuator] waveform: a table of factors (a "
                                 "'factor' column), not of a flow or a pressure")

    def factor(self, t):
        """w(t) [-] (NumPy or JAX)."""
        return 1.0 + 0.0 * t if self.waveform is None else self.waveform.value(t)


@dataclass(frozen=True)
class ImpactScene:
    """A cap (:class:`ForceCap`) struck by an ``impactor`` and/or driven by an ``actuator``,
    run from 0 to ``t1`` [s] by :func:`metacap_sim.levels.impact.simulate_impact`."""

    cap: ForceCap
    impactor: Impactor | None = None
    actuator: LinearActuator | None = None
    t1: float = 0.01
    name: str = "impact"
    description: str = ""

    def __post_init__(self):
        as_instance(self.cap, ForceCap, "cap")
        if self.impactor is not None:
            as_instance(self.impactor, Impactor, "impactor")
        if self.actuator is not None:
            as_instance(self.actuator, LinearActuator, "actuator")
        if self.impactor is None and self.actuator is None:
            raise SceneError(f"scene '{self.name}': an impact scene needs an impactor or a "
                             "linear_actuator acting on its cap")
        if self.impactor is not None and self.impactor.contact_stiffness is not None \
                and self.cap.mass == 0:
            raise SceneError("[cap] mass = 0 with a contact_stiffness: a penalty contact "
                             "needs the cap's effective mass > 0 (or leave contact_stiffness "
                             "out for a rigid contact)")
        if self.actuator is not None and self.actuator.force is not None \
                and self.cap.mass == 0 and self.cap.damping == 0:
            raise SceneError("[linear_actuator] force on a cap with mass = 0 and damping = 0: "
                             "give the cap a mass or a damping")
        object.__setattr__(self, "t1", _checked(self.t1, f"scene '{self.name}' t1", "s", True))

    model = "impact"


def is_impact_document(data):
    """True when the parsed scene file ``data`` describes an impact scene (an impactor, a
    linear actuator or a cap with a ``force_law``)."""
    comps = data.get("components") if isinstance(data, dict) else None
    tables = [t for t in (comps.values() if isinstance(comps, dict) else ()) if isinstance(t, dict)]
    return any(t.get("type") in IMPACT_TYPES or "force_law" in t for t in tables)


def force_law_files(data, folder):
    """The force tables an impact scene file names (for the CLI's output checks)."""
    comps = data.get("components", {})
    return [p for t in comps.values() if isinstance(t, dict)
            and isinstance(t.get("force_law"), str)
            for p in [_law_path(t["force_law"], folder)] if p.is_file()]


def _law_path(text, folder):
    """A scene's force law: a shipped name as is, else a path beside the scene file (when it
    exists there), else as written (the current directory)."""
    path = Path(text)
    if text in shipped_force_law_names() or path.is_absolute() or folder is None:
        return path
    beside = Path(folder) / path
    return beside if beside.exists() else path


def impact_scene_from_dict(data, name="impact", folder=None) -> ImpactScene:
    """An :class:`ImpactScene` from a parsed scene file; a relative ``force_law`` path is
    looked up beside the scene file (``folder``), then in the current directory."""
    where = f"scene '{data.get('name', name)}'"
    for key in data:
        if key not in TOP_KEYS:
            raise SceneError(f"{where}: unknown top-level key '{key}' of an impact scene; "
                             f"valid keys: {', '.join(TOP_KEYS)}")
    if data.get("model", "impact") not in ("auto", "impact"):
        raise SceneError(f"{where} model = {data['model']!r}: an impact scene runs its own "
                         "level (model = 'auto' or 'impact')")
    comps = data.get("components")
    if not isinstance(comps, dict) or not comps:
        raise SceneError(f"{where}: no [components.<name>] tables")
    parts = {"impactor": [], "cap": [], "linear_actuator": []}
    for cname, table in comps.items():
        ctype = table.get("type") if isinstance(table, dict) else None
        if ctype not in SCHEMA:
            raise SceneError(f"{where} [components.{cname}] type = {ctype!r}: an impact scene "
                             f"takes {', '.join(SCHEMA)}")
        parts[ctype].append(_component(ctype, cname, table, folder))
    if len(parts["cap"]) != 1:
        raise SceneError(f"{where}: an impact scene has exactly one cap (with force_law), "
                         f"found {len(parts['cap'])}")
    for ctype in IMPACT_TYPES:
        if len(parts[ctype]) > 1:
            raise SceneError(f"{where}: at most one {ctype}, found {len(parts[ctype])}")
    t1 = parse_quantity(data.get("t1", "10 ms"), "time", "s", f"{where} t1")
    return ImpactScene(parts["cap"][0], next(iter(parts["impactor"]), None),
                       next(iter(parts["linear_actuator"]), None), t1=t1,
                       name=str(data.get("name", name)),
                       description=str(data.get("description", "")))


def _a(noun):
    return f"{'an' if noun[0] in 'aeiou' else 'a'} {noun}"


def _component(ctype, cname, table, folder):
    """One component of an impact scene from its table (units parsed, keys checked)."""
    where = f"[components.{cname}]"
    schema = SCHEMA[ctype]
    for key in table:
        if key != "type" and key not in schema:
            raise SceneError(f"{where}: unknown key '{key}' of {_a(ctype)}; valid keys: "
                             f"{', '.join(schema)}")
    for key in REQUIRED[ctype]:
        if key not in table:
            raise SceneError(f"{where}: missing '{key}' ({_a(ctype)} needs "
                             f"{', '.join(REQUIRED[ctype])})")
    values = {key: parse_quantity(v, *schema[key], f"{where} {key}")
              for key, v in table.items() if key != "type" and schema.get(key)}
    try:
        if ctype == "impactor":
            return Impactor(**values)
        if ctype == "linear_actuator":
            wave = table.get("waveform")
            return LinearActuator(**values, waveform=None if wave is None else
                                  waveform_from_toml(wave, f"{where} waveform",
                                                     folder or "."))
        law_text = table["force_law"]
        if not isinstance(law_text, str):
            raise SceneError(f"force_law: expected a file path, got {law_text!r}")
        options = {} if "interpolation" not in table else {"interpolation":
                                                            table["interpolation"]}
        law = get_force_law(_law_path(law_text, folder), **options)
        return ForceCap(law, start=table.get("start", "undeformed"), **values)
    except MetacapError as err:
        raise SceneError(f"{where}: {err}") from None
