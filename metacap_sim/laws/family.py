"""Families of P-V laws with coordinates: the design space of a landscape.

A family is a folder (or a glob) of law files whose ``# key: value`` metadata lines carry the
family's coordinates, e.g. ``# t_c: 4 mm`` and ``# t_r: 8 mm``. Each value is parsed like every
quantity of metacap-sim (:func:`metacap_sim.units.parse_quantity`) and kept in SI:

- known keys have a kind (``t_c``, ``t_r``, ``thickness``, ``radius``: length; ``shear_modulus``:
  pressure; ...); a bare number is then read in the kind's SI unit (m, Pa, ...);
- any other key takes the kind of the unit written after its number (``12 deg`` is refused,
  ``3 mm`` is a length, ``10 mL`` a volume, ``50 kPa`` a pressure); a bare number is
  dimensionless.

The coordinates are the keys named by ``coords``; by default every numeric metadata key whose
value differs between the files. A file without one of them, a value that is not a quantity,
or two files at the same coordinates is an error naming the file(s).

:func:`write_constructed_family` writes a family of constructed laws (cubic snap laws whose
peak, valley and class vary smoothly with a centre thickness t_c and a rib thickness t_r): not
a shell model, only a stand-in with the shape of one for tests and the notebook.
"""

from __future__ import annotations

import glob as _glob
import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..units import _UNITS, parse_quantity, unit_factor

# kind of the coordinates whose name says what they are (the geometry of a cap: law-file
# metadata, not scene-file keys; ``thickness`` and ``radius`` are a cap's, of the kind the
# scene schema gives them); a bare number is read in the kind's SI unit
KNOWN_KINDS = {"t_c": "length", "t_r": "length", "t": "length", "thickness": "length",
               "radius": "length", "height": "length", "aperture": "length",
               "shear_modulus": "pressure", "chamber": "volume"}
# the SI unit of each kind as written in results (the units table spells it first)
SI_UNITS = {"length": "m", "volume": "m^3", "pressure": "Pa", "time": "s", "mass": "kg",
            "mass_flow": "kg/s", "conductance": "m^3/(s Pa)", "temperature": "K",
            "inertance": "Pa s^2/m^3", "damping": "Pa s/m^3", "heat_transfer": "W/K",
            "density": "kg/m^3", "dimensionless": "1"}
_SI_SPELLING = {kind: next(iter(table)) for kind, table in _UNITS.items()}
# metadata that is never a coordinate (free text, or the loader's own keys)
NOT_COORDINATES = {"name", "source", "material", "geometry", "class", "generated_by", "file"}
LAW_SUFFIXES = (".csv", ".rpt")


def kind_of_unit(unit: str) -> list[str]:
    """The kinds (length, volume, ...) whose table accepts the spelling ``unit``."""
    kinds = []
    for kind in _UNITS:
        try:
            unit_factor(unit, kind)
        except SceneError:
            continue
        kinds.append(kind)
    return kinds


def parse_coordinate(key: str, text: str, where: str = "") -> tuple[float, str]:
    """(value in SI, kind) of the metadata value ``text`` of coordinate ``key``."""
    label = f"{where}: coordinate '{key}'" if where else f"coordinate '{key}'"
    text = str(text).strip()
    if key in KNOWN_KINDS:
        kind = KNOWN_KINDS[key]
        return parse_quantity(text, kind, _SI_SPELLING[kind], label), kind
    # the unit decides the kind: split the number off with the parser of every quantity
    try:
        value = parse_quantity(text, "dimensionless", "", label)
        return value, "dimensionless"
    except SceneError:
        pass
    match = re.match(r"^\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*(.*?)\s*$", text)
    if match is None:
        raise SceneError(f"{label} = '{text}': not a number with an optional unit")
    unit = match.group(1)
    kinds = kind_of_unit(unit)
    if len(kinds) != 1:
        what = "an unknown unit" if not kinds else f"ambiguous ({', '.join(kinds)})"
        raise SceneError(f"{label} = '{text}': '{unit}' is {what}; write it in m, mm, mL, "
                         "kPa, ... or give the coordinate a bare number")
    return parse_quantity(text, kinds[0], _SI_SPELLING[kinds[0]], label), kinds[0]


def _read_metadata(path: Path) -> dict:
    """The ``# key: value`` lines before the header of a law file (keys as the loader makes
    them: lower case, spaces as underscores)."""
    meta = {}
    with open(path, "rb") as handle:
        for number, raw in enumerate(handle, start=1):
            try:
                line = raw.decode("utf-8-sig" if number == 1 else "utf-8").strip()
            except UnicodeDecodeError as err:
                raise SceneError(f"{path}: line {number} is not UTF-8 text (byte "
                                 f"0x{raw[err.start]:02x} at column {err.start + 1}); save the "
                                 "law file as UTF-8, or move it out of the family") from None
            if not line:
                continue
            if not line.startswith("#"):
                break
            key, sep, value = line[1:].partition(":")
            if sep and key.strip():
                meta[key.strip().lower().replace(" ", "_")] = value.strip()
    return meta


def _sha(path: Path) -> str:
    return hashlib.sha1(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class Member:
    """One law of a family: its file, coordinates (SI, in the family's order) and content
    hash (a law edited in place is computed again)."""

    path: Path
    coords: tuple
    sha: str


@dataclass(frozen=True)
class Family:
    """Law files with coordinates. ``dims``: the coordinate names; ``kinds``: their kinds;
    ``members``: one :class:`Member` per file, sorted by coordinates; ``source``: the folder
    or pattern it was read from; ``law_options``: keyword options of the loader."""

    dims: tuple
    kinds: tuple
    members: tuple
    source: str = ""
    law_options: dict = field(default_factory=dict)

    @classmethod
    def from_path(cls, source, coords=None, **law_options) -> Family:
        """The family of the law files in folder ``source`` (``*.csv``, ``*.rpt``) or matching
        the glob ``source``. ``coords``: names of the coordinates (a list or a comma string;
        default: every numeric metadata key that varies). ``law_options`` go to the loader."""
        text = str(source)
        path = Path(text)
        if path.is_dir():
            files = sorted(p for p in path.iterdir()
                           if p.suffix.lower() in LAW_SUFFIXES and p.is_file())
        elif any(c in text for c in "*?["):
            files = sorted(Path(p) for p in _glob.glob(text, recursive=True)
                           if Path(p).is_file())
        elif path.is_file():
            files = [path]
        else:
            raise SceneError(f"family '{text}': no such folder or file, and no glob pattern")
        if not files:
            raise SceneError(f"family '{text}': no law files (*.csv, *.rpt) in it")
        metas = {p: _read_metadata(p) for p in files}
        if isinstance(coords, str):
            coords = [c.strip() for c in coords.split(",") if c.strip()]
        if coords:
            dims = tuple(c.lower().replace(" ", "_") for c in coords)
        else:
            dims = _varying_keys(metas)
            if not dims:
                _name_a_file_without(metas)
                raise SceneError(f"family '{text}': the files' metadata have no numeric key "
                                 "that varies between them; write the coordinates as "
                                 "'# t_c: 4 mm' lines, or name them with coords=")
        members, kinds, seen = [], {}, {}
        for p in files:
            values = []
            for key in dims:
                if key not in metas[p]:
                    raise SceneError(f"{p}: no coordinate '{key}' in its metadata; add a line "
                                     f"'# {key}: <value with unit>'")
                value, kind = parse_coordinate(key, metas[p][key], str(p))
                if kinds.setdefault(key, (kind, p))[0] != kind:
                    other = kinds[key]
                    raise SceneError(f"{p}: coordinate '{key}' is a {kind}, but a "
                                     f"{other[0]} in {other[1]}")
                values.append(value)
            key_values = tuple(values)
            if key_values in seen:
                where = ", ".join(f"{k} = {v:.6g}" for k, v in zip(dims, key_values))
                raise SceneError(f"{p}: duplicated coordinates ({where}) of {seen[key_values]}")
            seen[key_values] = p
            members.append(Member(p, key_values, _sha(p)))
        members.sort(key=lambda m: m.coords)
        return cls(tuple(dims), tuple(kinds[d][0] for d in dims), tuple(members), text,
                   dict(law_options))

    @property
    def units(self) -> dict:
        """SI unit of each coordinate."""
        return {d: SI_UNITS[k] for d, k in zip(self.dims, self.kinds)}

    def axes(self) -> dict:
        """Sorted distinct values of each coordinate: the family's grid (the outer product;
        a grid point without a law stays empty)."""
        return {d: np.unique([m.coords[i] for m in self.members])
                for i, d in enumerate(self.dims)}

    def load(self, member: Member):
        """The :class:`~metacap_sim.laws.pvlaw.PVLaw` of ``member``."""
        from .loaders import load_law

        return load_law(member.path, **self.law_options)

    def __len__(self):
        return len(self.members)


def _varying_keys(metas) -> tuple:
    """Metadata keys present in every file, numeric (a quantity) and not all equal."""
    files = list(metas)
    common = set(metas[files[0]])
    for p in files[1:]:
        common &= set(metas[p])
    keys = []
    for key in sorted(common - NOT_COORDINATES):
        try:
            values = {parse_coordinate(key, metas[p][key])[0] for p in files}
        except SceneError:
            continue
        if len(values) > 1:
            keys.append(key)
    return tuple(keys)


def _name_a_file_without(metas):
    """Raise naming a file that lacks a numeric metadata key some other files have (the
    reason no coordinate varies in every file: a stray or unreadable file, say)."""
    for key in sorted(set().union(*map(set, metas.values())) - NOT_COORDINATES):
        having = [p for p in metas if key in metas[p]]
        try:
            for p in having:
                parse_coordinate(key, metas[p][key])
        except SceneError:
            continue
        without = [p for p in metas if key not in metas[p]]
        if without:
            raise SceneError(f"{without[0]}: no coordinate '{key}' in its metadata, unlike "
                             f"{having[0]}; add a line '# {key}: <value with unit>' or move "
                             "the file out of the family")


# ------------------------------------------------------------------ constructed families

def constructed_law(t_c, t_r):
    """(dV [m^3], P [Pa]) of the constructed cap with centre thickness ``t_c`` and rib
    thickness ``t_r`` [m]: a cubic snap law P = a (x^3 - 1.5 (x_p + x_v) x^2 + 3 x_p x_v x)
    (make_curves.cubic_snap) with

    - peak pressure 30 kPa sqrt(t_c t_r) / 5.66 mm, at x_p = 4 mL (1 + 0.05 (t_r - 8 mm)/mm);
    - valley at x_v = r x_p, r = 3.6 - 0.05 (t_c + t_r)/mm: bistable (a negative valley) for
      r > 3, i.e. t_c + t_r < 12 mm, monostable above;
    - the table ends where P climbs back to twice the peak (200 rows).

    An illustration with the trends of the paper's Fig. 1f/g (thicker caps: higher peak, less
    bistable), not a shell model.
    """
    mm, ml, kpa = 1e-3, 1e-6, 1e3
    xp = 4.0 * (1.0 + 0.05 * (t_r / mm - 8.0))
    r = 3.6 - 0.05 * (t_c + t_r) / mm
    if r <= 1.05:
        raise SceneError(f"constructed law: t_c + t_r = {(t_c + t_r) / mm:.3g} mm leaves no "
                         "snap (valley ratio <= 1.05); keep t_c + t_r < 51 mm")
    xv = r * xp
    p_peak = 30.0 * np.sqrt(t_c * t_r) / (5.66 * mm)

    def shape(y):
        return y**3 - 1.5 * (xp + xv) * y**2 + 3.0 * xp * xv * y

    # end: P = 2 P_peak on the rising branch beyond the valley (bisection, monotone there)
    lo, hi = xv, 10.0 * xv
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if p_peak * shape(mid) / shape(xp) < 2 * p_peak else (lo, mid)
    x = np.linspace(0.0, 0.5 * (lo + hi), 200)
    p = p_peak * shape(x) / shape(xp)
    p[0] = 0.0
    return x * ml, p * kpa


def write_constructed_family(folder, t_c, t_r, skip=()):
    """Write the constructed law of every (t_c, t_r) of the grid (values in m) into
    ``folder`` as ``cap_tc<..>_tr<..>.csv`` with ``# t_c:`` and ``# t_r:`` lines in mm;
    ``skip``: (t_c, t_r) pairs left out. Returns the written paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    skip = {(round(a, 12), round(b, 12)) for a, b in skip}
    paths = []
    for a in np.atleast_1d(t_c):
        for b in np.atleast_1d(t_r):
            if (round(float(a), 12), round(float(b), 12)) in skip:
                continue
            dv, p = constructed_law(float(a), float(b))
            name = f"cap_tc{a * 1e3:06.3f}_tr{b * 1e3:06.3f}"
            lines = [f"# name: {name}", "# source: constructed cubic snap law "
                     "(metacap_sim.laws.family.constructed_law), not FE output",
                     f"# t_c: {round(float(a) * 1e3, 9)!r} mm",
                     f"# t_r: {round(float(b) * 1e3, 9)!r} mm", "dV_m3,P_Pa"]
            lines += [f"{float(u)!r},{float(v)!r}" for u, v in zip(dv, p)]
            path = folder / f"{name}.csv"
            path.write_text("\n".join(lines) + "\n", encoding="utf-8")
            paths.append(path)
    return paths
