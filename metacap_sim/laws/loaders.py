"""Reading P-V law files: comment-headed CSV tables and Abaqus-style XY reports.

CSV: lines starting with ``#`` are comments; ``# key: value`` lines are metadata (source,
material, shear_modulus, radius, geometry, ...). The first other line is the header; its column
names carry the units, in any of the forms ``dV_m3``, ``dV_mL``, ``dV [mL]``, ``dV (mL)``,
``volume_change_mL`` for the volume and ``P_Pa``, ``P_kPa``, ``P [kPa]``, ``pressure_kPa`` for the
pressure (volume units m3, dm3, L, cm3, mL, mm3, uL; pressure units Pa, hPa, kPa, MPa, bar,
mbar, psi). A normalised law (P/mu against dV/R^3, columns ``dV_over_R3`` and ``P_over_mu``) is
scaled by the shear modulus mu and the radius R from the metadata or the arguments:
dV = (dV/R^3) R^3, P = (P/mu) mu.

Abaqus ``.rpt`` XY reports: two whitespace-separated columns, every line that is not two numbers
is skipped; the caller gives the units.

The reader is the same for every kind of tabulated law (:class:`~metacap_sim.laws.pvlaw.LawKind`):
a force-deflection law's columns are named by its kind's stems and units (``delta [mm],F [N]``,
``delta_m,F_N``; see :mod:`metacap_sim.laws.force_law`), and it has no normalised form.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from pathlib import Path

import numpy as np

from ..errors import InputTypeError, PVLawError, SceneError
from ..inputs import as_instance, as_number
from .interpolation import INTERPOLATIONS
from .pvlaw import PV, PVLaw
from ..units import parse_quantity, unit_factor

_NORMALISED = {"volume": ("dv_over_r3", "dv/r^3", "dv/r3"), "pressure": ("p_over_mu", "p/mu")}
_BRACKETED = re.compile(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$")
LAW_OPTIONS = ("interpolation", "extrapolate", "shift_pressure", "dv_offset", "p0_tol",
               "smoothing")


def load_law(path, *, name=None, volume_unit=None, pressure_unit=None, shear_modulus=None,
             radius=None, **options) -> PVLaw:
    """Load a P-V law from a CSV table or an Abaqus ``.rpt`` report.

    ``volume_unit``/``pressure_unit`` are required for ``.rpt`` files. ``shear_modulus`` [Pa]
    and ``radius`` [m] override the metadata of a normalised table. Other keyword arguments
    (``interpolation``, ``extrapolate``, ``shift_pressure``, ``dv_offset``, ``p0_tol``) go to
    :meth:`PVLaw.from_arrays`. A file's ``# interpolation: pchip`` line (written for laws with
    jumps, where a spline would overshoot) is its default interpolation.
    """
    path = _as_path(path, "load_law path")
    check_options(options, LAW_OPTIONS, "load_law")
    metadata, dv, p, lines = _read_table(path, volume_unit, pressure_unit, shear_modulus, radius)
    law_name = name or metadata.get("name") or path.stem
    if "interpolation" not in options and metadata.get("interpolation") in INTERPOLATIONS:
        options["interpolation"] = metadata["interpolation"]  # the file says how (see below)
    try:
        return PVLaw.from_arrays(dv, p, name=law_name, metadata=metadata, source=str(path),
                                 lines=lines, **options)
    except PVLawError as err:
        if "strictly increasing" not in str(err):
            raise
        raise PVLawError(f"{err}; if the table is an equilibrium path that folds in volume, "
                         "load it as a path: load_path(...)") from None


def load_path(path, volume_unit=None, pressure_unit=None, *, name=None, shear_modulus=None,
              radius=None, **options):
    """Load an equilibrium path (dV, P in path order; dV need not be monotone) from a CSV
    table or an Abaqus ``.rpt`` report (e.g. a Riks run), as a
    :class:`metacap_sim.laws.path.FoldingPath`.

    The header, units, metadata and normalised columns are read exactly as by
    :func:`load_law` (``write_path_csv(..., full_path=True)`` files load as they are: the
    ``point`` column is ignored); only the check that dV increases is left out. Other keyword
    arguments (``interpolation``, ``p0_tol``, ``shift_pressure``) go to
    :class:`~metacap_sim.laws.path.FoldingPath`. Errors name the file and the line.
    """
    from .path import FoldingPath

    path = _as_path(path, "load_path path")
    metadata, dv, p, lines = _read_table(path, volume_unit, pressure_unit, shear_modulus, radius)
    path_name = name or metadata.get("name") or path.stem
    return FoldingPath(dv, p, name=path_name, metadata=metadata, source=str(path),
                       lines=lines, **options)


def _as_path(path, name):
    """``path`` (a string or path-like) as a Path, else InputTypeError."""
    return Path(as_instance(path, (str, os.PathLike), name))


def check_options(options, known, where):
    """Refuse keyword arguments not in ``known``, naming the closest valid one."""
    for key in options:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise InputTypeError(f"{where}: unknown keyword argument '{key}'{hint}; valid: "
                                 f"{', '.join(known)}")


def _scale(value, name, unit):
    """A shear modulus or radius given by the caller: a finite number > 0."""
    x = as_number(value, name, unit)
    if not (math.isfinite(x) and x > 0):
        raise PVLawError(f"{name} = {x:g}: must be a finite number > 0 ({unit}) to scale a "
                         "normalised law")
    return x


def read_text(path, error=PVLawError, what="the file"):
    """The text of the table file ``path`` (a byte-order mark dropped); a missing or
    unreadable file raises ``error`` in one line naming it."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"{path}: cannot read {what} ({err})") from None


def _read_table(path, volume_unit, pressure_unit, shear_modulus, radius, kind=PV):
    """(metadata, x, y, line numbers) of a CSV table or an ``.rpt`` report of a law of
    ``kind``, in SI (for a P-V law dV [m^3], P [Pa]); ``volume_unit``/``pressure_unit`` are
    the units of an ``.rpt`` report's two columns."""
    text = read_text(path)
    if path.suffix.lower() == ".rpt":
        if not (volume_unit and pressure_unit):
            cli_names, py_names, example = kind.unit_options
            raise PVLawError(f"{path}: an .rpt report has no units; give them with "
                             f"{cli_names} (command line) or {py_names} (Python), e.g. "
                             f"{example}")
        dv, p, lines = _read_rpt(path, text)
        metadata, scale_v, scale_p = {}, _factor(path, volume_unit, kind.x_units), \
            _factor(path, pressure_unit, kind.y_units)
    else:
        metadata, header_line, header, dv, p, lines = _read_csv(path, text, kind)
        scale_v, scale_p = _column_scales(path, header_line, header, metadata, shear_modulus,
                                          radius, kind)
    return (metadata, np.asarray(dv, float) * scale_v, np.asarray(p, float) * scale_p, lines)


def read_law_table(path, kind, x_unit=None, y_unit=None):
    """(metadata, x, y, line numbers) of the table file ``path`` of a law of ``kind`` in SI,
    with the units of an ``.rpt`` report's columns; ``path`` a string or path-like."""
    return _read_table(_as_path(path, "path"), x_unit, y_unit, None, None, kind)


def table_kind(path, kinds):
    """The kind among ``kinds`` whose columns the header of the CSV file ``path`` names, or
    None (no such header, an ``.rpt`` report, or no readable file)."""
    path = Path(path)
    if path.suffix.lower() == ".rpt":
        return None
    try:
        with path.open(encoding="utf-8-sig") as stream:
            header = next((line for line in stream
                           if line.strip() and not line.lstrip().startswith("#")), None)
    except (OSError, UnicodeDecodeError):
        return None
    if header is None:
        return None
    columns = [f.strip() for f in header.split(",")]
    for kind in kinds:
        found = {_classify(c, kind)[0] for c in columns}
        if {"volume", "pressure"} <= found:
            return kind
    return None


def _factor(path, unit, kind):
    try:
        return unit_factor(unit, kind)
    except SceneError as err:
        raise PVLawError(f"{path}: {err}") from None


def _numbers(path, lineno, fields):
    values = []
    for field in fields:
        try:
            values.append(float(field))
        except ValueError:
            raise PVLawError(f"{path} line {lineno}: cannot read '{field.strip()}' as a "
                             "number") from None
    return values


def _read_csv(path, text, kind=PV):
    metadata, header, header_line = {}, None, 0
    dv, p, lines = [], [], []
    columns = None
    rows = text.splitlines()
    for lineno, raw in enumerate(rows, start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if sep and key.strip():
                metadata[key.strip().lower().replace(" ", "_")] = value.strip()
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            header, header_line = fields, lineno
            columns = _pick_columns(path, lineno, header, kind)
            table = _fast_rows(rows[lineno:], len(header), lineno + 1)
            if table is not None:
                values, lines = table
                dv, p = values[:, columns[0]], values[:, columns[1]]
                break
            continue
        if len(fields) != len(header):
            raise PVLawError(f"{path} line {lineno}: {len(fields)} fields, the header has "
                             f"{len(header)}")
        values = _numbers(path, lineno, fields)
        dv.append(values[columns[0]])
        p.append(values[columns[1]])
        lines.append(lineno)
    if header is None:
        raise PVLawError(f"{path}: no header line; expected e.g. "
                         f"{kind.header_example.split(', ')[0]}")
    return metadata, header_line, [header[columns[0]], header[columns[1]]], dv, p, lines


def _fast_rows(rows, width, first_line):
    """(values, line numbers) of plain data rows, read by NumPy's C parser; None when a row is
    blank, a comment or malformed, so that the line-by-line reader names the line."""
    if not rows or any(not row.strip() or "#" in row for row in (rows[0], rows[-1])):
        return None
    try:
        values = np.loadtxt(rows, delimiter=",", ndmin=2, comments=None)
    except ValueError:
        return None
    if values.shape != (len(rows), width):
        return None
    return values, np.arange(first_line, first_line + len(rows))


def split_column(column):
    """(stem, unit) of a header column written ``name [unit]``, ``name (unit)`` or
    ``name_unit`` (the stem stripped and lower-case; the unit as written, its case being its
    meaning), or None for a column without a unit."""
    column = column.strip()
    match = _BRACKETED.match(column)
    if match:
        stem, unit = match.group(1), match.group(2)
    elif "_" in column:
        stem, unit = column.rsplit("_", 1)
    else:
        return None
    return stem.strip(" _").lower(), unit


def _classify(column, kind=PV):
    """(role, unit) of a column name: role 'volume' (the abscissa of a law of ``kind``: a
    P-V law's volume) or 'pressure' (the ordinate), unit (as written: its case is its
    meaning, mL against ML) or 'normalised' (P-V laws only)."""
    column = column.strip()
    if kind is PV:
        for role, names in _NORMALISED.items():
            if column.lower().replace(" ", "") in names:
                return role, "normalised"
    split = split_column(column)
    if split is None:
        return None, None
    stem, unit = split
    if stem in kind.x_stems:
        return "volume", unit
    if stem in kind.y_stems:
        return "pressure", unit
    return None, None


def _pick_columns(path, lineno, header, kind=PV):
    found = {}
    for i, column in enumerate(header):
        role, _ = _classify(column, kind)
        if role and role not in found:
            found[role] = i
    if len(found) < 2:
        raise PVLawError(
            f"{path} line {lineno}: header '{','.join(header)}' needs a {kind.x_word} column "
            f"and a {kind.y_word} column with units, e.g. {kind.header_example}")
    return found["volume"], found["pressure"]


def _column_scales(path, lineno, header, metadata, shear_modulus, radius, kind=PV):
    (_, v_unit), (_, p_unit) = _classify(header[0], kind), _classify(header[1], kind)
    where = f"{path} line {lineno}"
    if "normalised" in (v_unit, p_unit):
        mu = (_scale(shear_modulus, "shear_modulus", "Pa") if shear_modulus is not None
              else _meta(path, metadata, "shear_modulus", "pressure"))
        r = _scale(radius, "radius", "m") if radius is not None else _meta(path, metadata,
                                                                           "radius", "length")
        if not (mu > 0 and r > 0 and math.isfinite(mu * r)):
            raise PVLawError(f"{path}: shear modulus and radius must be > 0 to scale a "
                             "normalised law")
    try:
        scale_v = r**3 if v_unit == "normalised" else unit_factor(v_unit, kind.x_units)
        scale_p = mu if p_unit == "normalised" else unit_factor(p_unit, kind.y_units)
    except SceneError as err:
        raise PVLawError(f"{where}: {err}") from None
    return scale_v, scale_p


def _meta(path, metadata, key, kind):
    if key not in metadata:
        raise PVLawError(f"{path}: a normalised law needs '# {key}: ...' in its header or the "
                         f"{key} argument")
    try:
        return parse_quantity(metadata[key], kind, {"pressure": "Pa", "length": "m"}[kind], key)
    except SceneError as err:
        raise PVLawError(f"{path}: {err}") from None


def _read_rpt(path, text):
    dv, p, lines = [], [], []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        fields = raw.split()
        if len(fields) != 2:
            continue
        try:
            x, y = float(fields[0]), float(fields[1])
        except ValueError:
            continue
        dv.append(x)
        p.append(y)
        lines.append(lineno)
    if not dv:
        raise PVLawError(f"{path}: no two-column numeric rows found in the report")
    return dv, p, lines
