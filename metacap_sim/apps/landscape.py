"""Design landscapes: measures of every law of a family, over its coordinates and scene axes.

``landscape(family, measures, v0=..., ...)`` evaluates named measures at every point of the
grid family coordinates x scene axes (``v0`` chamber volumes for the closed-chamber snap,
``inflow`` mass flows for the valve) and returns a labelled :class:`xarray.Dataset`:

- ``features`` (per law): ``class``, ``energy_barrier_j``, ``stored_energy_j``,
  ``loop_energy_j``, ``peak_dv_m3``, ``peak_p_pa``, ``valley_dv_m3``, ``valley_p_pa`` (the
  first peak and the first valley after it);
- closed-chamber snap (:func:`metacap_sim.levels.snap.predict_snap`, per law and V0):
  ``de_total_j``, ``de_air_j``, ``de_cap_j``, ``onset_dv_m3``, ``post_dv_m3``; ``critical_v0_m3``
  (per law);
- ``de_actuator_j`` (per law): the energy an ``actuator`` law receives from the cap
  (:func:`metacap_sim.levels.coupling.couple`, incompressible fluid, peak onset);
- the quasi-static valve (:func:`metacap_sim.apps.valve.quasistatic_cycle`, per law and inflow, on a
  ``chamber`` with an aperture of conductance ``orifice_c``): ``frequency_hz``,
  ``mass_per_cycle_kg``, ``duty`` (NaN for a law that is not monostable).

The family may also be a grid of cap geometries (:mod:`metacap_sim.apps.cap_landscape`): each
point's law is then solved from its geometry on the worker that computes it.

NaN marks a value that does not exist (no snap at that V0, no barrier for a monostable law);
a point whose computation raised is recorded with its message in ``error`` and does not stop
the run. The variable ``class`` is always there (the plots shade the monostable region).

**Store, resume, increments.** With ``store="results.zarr"`` each batch of points is saved
as it completes (a small file in ``results.zarr/_journal/``), and at the end the whole
dataset is written as Zarr (format 2) in one piece, replacing the previous one. A rerun
reuses every stored point whose law file (by content hash), coordinates, axis values and
scene settings match, so a killed run loses only the batches in flight and a family that
gained files computes only theirs. The store holds what was asked last: points of earlier
runs outside the current grid are dropped. Scene settings that differ from the store's
(gas, onset, P0, actuator, valve) are an error: write to another store, or start this one
afresh with ``overwrite=True`` (``--overwrite``).

**What a store may replace.** The store folder must be new, empty or a store of ours (its
``.zattrs`` say so and it holds nothing metacap-sim does not write); a folder of other files,
or one that is or holds an input (the family folder, a law file, the actuator), is refused,
with ``overwrite`` too. A store that cannot be read (``.zgroup``, ``.zattrs`` or
``.zmetadata`` missing or not JSON, a chunk that does not decode) or a Zarr store of another
program is refused in one line and replaced only with ``overwrite``. Every chunk is written as
a file (``write_empty_chunks``), so a chunk file that is missing was lost: its points are
computed again, with a warning, never reported as NaN values. A journal batch is written under
a hidden name and renamed when complete; a batch cut short by a kill is skipped.

**Size.** A grid (family grid x axes) of more than ``MAX_POINTS`` points is refused before
any work unless ``max_points`` (``--max-points``) allows it; a run of ``ANNOUNCE_POINTS``
points or more prints its point count on stderr, and after its second batch an estimate of
the time left (the bar shows the rest on a terminal).

**Execution.** Serial in this process by default; ``workers=N`` starts a
``dask.distributed.LocalCluster`` of N single-threaded worker processes, ``scheduler=`` uses
an existing cluster (an address ``tcp://host:port`` or a ``distributed.Client``). Tasks are
batches of laws with all their pending axis points (a law's V0 sweep is one vectorised
``predict_snap`` call), the laws are scattered once to every worker, and results are saved
as tasks complete. Every point is computed by the same function on the same inputs, and each
V0 of a vectorised call is independent of the others, so serial, local and cluster runs and
resumed runs give the same numbers.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import sys
import time
import uuid
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MetacapError, MetacapWarning, SceneError
from ..laws.family import Family, Member
from ..units import P_ATM, parse_list, parse_quantity

FEATURES = {"class": None, "energy_barrier_j": "J", "stored_energy_j": "J",
            "loop_energy_j": "J", "peak_dv_m3": "m^3", "peak_p_pa": "Pa",
            "valley_dv_m3": "m^3", "valley_p_pa": "Pa"}
SNAP = {"de_total_j": "J", "de_air_j": "J", "de_cap_j": "J", "onset_dv_m3": "m^3",
        "post_dv_m3": "m^3"}
VALVE = {"frequency_hz": "Hz", "mass_per_cycle_kg": "kg", "duty": "1"}
# measure -> (group, unit, axis it runs over or None)
MEASURES = {**{m: ("features", u, None) for m, u in FEATURES.items()},
            **{m: ("snap", u, "v0") for m, u in SNAP.items()},
            "critical_v0_m3": ("critical", "m^3", None),
            "de_actuator_j": ("actuator", "J", None),
            **{m: ("valve", u, "inflow") for m, u in VALVE.items()}}
AXES = {"v0": ("m^3", "chamber volume V0"), "inflow": ("kg/s", "valve inflow")}
JOURNAL = "_journal"
FORMAT = "metacap-sim landscape 1"
MAX_POINTS = 1_000_000  # a larger grid only when asked (max_points=, --max-points)
MAX_AXIS = 10_000_000  # values of one axis at most
BATCH_POINTS = 10_000  # points of one law computed (and saved) together at most
ANNOUNCE_POINTS = 10_000  # a run this large says its size and an estimate on stderr


# ------------------------------------------------------------------------------ inputs

def parse_axis(text, kind, default_unit, name):
    """Values of an axis [SI]: ``start:stop:n`` (n evenly spaced, ends included),
    ``start:stop:n:log`` (geometric) or a comma list; bare numbers in ``default_unit``."""
    text = str(text).strip()
    if ":" not in text:
        return np.array(parse_list(text, kind, default_unit, name))
    parts = [p.strip() for p in text.split(":")]
    if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] not in ("log", "lin")):
        raise SceneError(f"{name}: '{text}' is not start:stop:n or start:stop:n:log")
    lo, hi = (parse_quantity(p, kind, default_unit, name) for p in parts[:2])
    try:
        n = int(parts[2])
    except ValueError:
        raise SceneError(f"{name}: '{parts[2]}' in '{text}' is not a whole number of "
                         "points") from None
    if not 1 <= n <= MAX_AXIS:
        raise SceneError(f"{name}: '{text}' asks for {n} points; give 1 to {MAX_AXIS}")
    if len(parts) == 4 and parts[3] == "log":
        if lo <= 0 or hi <= 0:
            raise SceneError(f"{name}: a log axis needs ends > 0, got '{text}'")
        return np.geomspace(lo, hi, n)
    return np.linspace(lo, hi, n)


def _axis(values, name, positive=True):
    if values is None:
        return None
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if arr.ndim != 1 or arr.size == 0:
        raise SceneError(f"{name}: expected a 1-D list of values in SI")
    if not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
        bad = arr[~(np.isfinite(arr) & (arr > 0))][0]
        raise SceneError(f"{name} = {bad}: every value must be finite and > 0")
    if np.unique(arr).size != arr.size:
        raise SceneError(f"{name}: values repeat; give each value once")
    return arr


def check_measures(measures):
    """The measure names as a tuple (a list or a comma string), each one known."""
    if isinstance(measures, str):
        measures = [m.strip() for m in measures.split(",") if m.strip()]
    measures = tuple(dict.fromkeys(measures))
    if not measures:
        raise SceneError("no measure given; choose from " + ", ".join(MEASURES))
    import difflib

    for m in measures:
        if m not in MEASURES:
            close = difflib.get_close_matches(m, list(MEASURES), n=2, cutoff=0.5)
            hint = f"did you mean {', '.join(close)}? " if close else ""
            raise SceneError(f"unknown measure '{m}'; {hint}choose from {', '.join(MEASURES)}")
    return measures


@dataclass(frozen=True)
class Spec:
    """What every point needs besides its law (sent once to each worker with the laws)."""

    measures: tuple
    gas: str = "isothermal"
    n: float | None = None
    fluid: str = "Air"
    onset: str = "stability"
    p0: float = P_ATM
    actuator: object = None
    chamber: float | None = None
    orifice_c: float | None = None
    orifice_b: float = 0.5
    valve_gas: str = "air"

    def groups(self):
        return {MEASURES[m][0] for m in self.measures}


# --------------------------------------------------------------------------- computing

def _message(err):
    text = str(err) if isinstance(err, MetacapError) else f"{type(err).__name__}: {err}"
    return " ".join(text.split()) or type(err).__name__


def _add_error(errors, where, message):
    current = errors[where]
    errors[where] = np.where(current == "", message, current + "; " + message)


def compute_point_batch(law, v0, inflow, spec):
    """Every measure of ``spec`` for ``law`` on the grid v0 x inflow (either may be None).

    Returns (values: measure -> array of the grid's shape, law class, errors: array of str).
    Exceptions are caught and written into ``errors`` of the points they concern.
    """
    shape = tuple(a.size for a in (v0, inflow) if a is not None)
    values = {m: np.full(shape, np.nan) for m in spec.measures if m != "class"}
    errors = np.full(shape, "", dtype=object)
    groups = spec.groups()
    try:
        law = _law_of(law)
        feats = law.features()
    except Exception as err:  # noqa: BLE001  (recorded, the run goes on)
        errors[...] = _message(err)
        return values, "", errors
    cls = feats.law_class
    peak = feats.peaks[0] if feats.peaks else None
    valley = next((v for v in feats.valleys if peak and v.dv > peak.dv), None)
    scalars = {"energy_barrier_j": feats.energy_barrier, "stored_energy_j": feats.stored_energy,
               "loop_energy_j": feats.loop_energy,
               "peak_dv_m3": peak.dv if peak else None, "peak_p_pa": peak.p if peak else None,
               "valley_dv_m3": valley.dv if valley else None,
               "valley_p_pa": valley.p if valley else None}
    for m, x in scalars.items():
        if m in values:
            values[m][...] = np.nan if x is None else x
    v0_axis = (slice(None),) + (None,) * (inflow is not None)  # V0 is the first grid axis
    if groups & {"snap", "critical"}:
        from ..physics.gas import make_gas
        from ..levels.snap import critical_volume, predict_snap

        try:
            gas = make_gas(spec.gas, n=spec.n, fluid=spec.fluid)
        except Exception as err:  # noqa: BLE001
            gas = None
            _add_error(errors, ..., _message(err))
        if gas is not None and "snap" in groups:
            columns = {m: np.full(v0.size, np.nan) for m in SNAP if m in values}
            bad = [""] * v0.size
            kw = dict(gas=gas, onset=spec.onset, p0=spec.p0)
            try:
                results = [(slice(None), predict_snap(law, v0, **kw))]
            except Exception:  # noqa: BLE001  (isolate the failing volumes)
                results = []
                for i in range(v0.size):
                    try:
                        results.append((slice(i, i + 1), predict_snap(law, v0[i:i + 1], **kw)))
                    except Exception as err:  # noqa: BLE001
                        bad[i] = _message(err)
            for where, res in results:
                for m, arr in (("de_total_j", res.de_total), ("de_air_j", res.de_air),
                               ("de_cap_j", res.de_cap), ("onset_dv_m3", res.onset_dv),
                               ("post_dv_m3", res.post_dv)):
                    if m in columns:
                        columns[m][where] = arr
            for m, col in columns.items():
                values[m][...] = col[v0_axis]
            if any(bad):
                grid_bad = np.broadcast_to(np.array(bad, dtype=object)[v0_axis], shape)
                mask = grid_bad != ""
                errors[mask] = np.where(errors[mask] == "", grid_bad[mask],
                                        errors[mask] + "; " + grid_bad[mask])
        if gas is not None and "critical" in groups:
            try:
                crit = critical_volume(law, gas, spec.p0, feats)
                values["critical_v0_m3"][...] = np.nan if crit is None else crit
            except Exception as err:  # noqa: BLE001
                _add_error(errors, ..., _message(err))
    if "actuator" in groups:
        from ..levels.coupling import couple

        try:
            res = couple(law, spec.actuator, p0=spec.p0)
            values["de_actuator_j"][...] = res.de_actuator if res.snaps else np.nan
        except Exception as err:  # noqa: BLE001
            _add_error(errors, ..., _message(err))
    if "valve" in groups and cls == "monostable" and valley is not None and valley.p > 0:
        from ..physics.flow import Orifice
        from .valve import Valve, quasistatic_cycle

        try:
            valve = Valve(law, spec.chamber, Orifice(spec.orifice_c, b=spec.orifice_b),
                          gas=spec.valve_gas, p0=spec.p0)
            res = quasistatic_cycle(valve, inflow)
            for m, arr in (("frequency_hz", res.frequency), ("mass_per_cycle_kg",
                                                             res.mass_per_cycle),
                           ("duty", res.duty)):
                if m in values:
                    values[m][...] = np.asarray(arr, float)[(None,) * (v0 is not None)]
        except Exception as err:  # noqa: BLE001
            idx = (slice(None),) * len(shape)
            _add_error(errors, idx, _message(err))
    return values, cls, errors


def _law_of(item):
    """The law of a family member as its family loads it: a law, or a recipe whose
    ``make_law()`` makes it here, on the worker (a cap of a :class:`~metacap_sim.apps.cap_landscape.
    CapGrid` solved from its geometry)."""
    make = getattr(item, "make_law", None)
    return item if make is None else make()


def _compute_task(payload, task):
    """Run one task (a list of (law key, v0 subset, inflow subset)) on a worker."""
    laws, spec = payload["laws"], payload["spec"]
    out = []
    for key, v0, inflow in task:
        values, cls, errors = compute_point_batch(laws[key], v0, inflow, spec)
        out.append((key, v0, inflow, values, cls, errors))
    return out


# ------------------------------------------------------------------------------- grid

class _Grid:
    """The arrays of one landscape in memory: every measure over the full point grid
    (family coordinates, then the axes), the class and law of each family point, and the
    done and error flags of each point."""

    def __init__(self, family, axes, measures):
        self.family, self.axes, self.measures = family, axes, measures
        self.fam_axes = family.axes()
        self.fam_shape = tuple(a.size for a in self.fam_axes.values())
        self.shape = self.fam_shape + tuple(a.size for a in axes.values())
        self.index = {d: {float(v): i for i, v in enumerate(vals)}
                      for d, vals in {**self.fam_axes, **axes}.items()}
        self.values = {m: np.full(self.shape, np.nan) for m in measures if m != "class"}
        self.cls = np.full(self.fam_shape, "", dtype=object)
        self.law = np.full(self.fam_shape, "", dtype=object)
        self.sha = np.full(self.fam_shape, "", dtype=object)
        self.done = np.zeros(self.shape, bool)
        self.error = np.full(self.shape, "", dtype=object)
        self.members = {}
        for m in family.members:
            fi = self.family_index(m.coords)
            self.members[fi] = m
            self.law[fi], self.sha[fi] = _member_name(m), m.sha

    def family_index(self, coords):
        return tuple(self.index[d][float(c)] for d, c in zip(self.family.dims, coords))

    def axis_index(self, name, values):
        return np.array([self.index[name][float(v)] for v in values], dtype=int)

    def put(self, key, v0, inflow, values, cls, errors):
        """Write a computed batch (``key`` the family coordinates) into the grid."""
        fi = self.family_index(key)
        sel = fi + tuple(self.axis_index(n, a) for n, a in (("v0", v0), ("inflow", inflow))
                         if a is not None)
        sel = np.ix_(*[np.atleast_1d(s) for s in sel])
        for m, arr in values.items():
            if m in self.values:
                self.values[m][sel] = arr.reshape(self.values[m][sel].shape)
        self.cls[fi] = cls
        self.error[sel] = np.asarray(errors, dtype=object).reshape(self.error[sel].shape)
        self.done[sel] = True

    def pending(self, retry_failed):
        """(law key, pending v0 subset, pending inflow subset) for every law with work."""
        todo = ~self.done
        if retry_failed:
            todo |= self.error != ""
        items = []
        names = list(self.axes)
        for fi, member in self.members.items():
            sub = todo[fi]
            if not sub.any():
                continue
            subsets = {}
            for k, name in enumerate(names):
                other = tuple(j for j in range(len(names)) if j != k)
                rows = sub.any(axis=other) if other else sub
                subsets[name] = self.axes[name][rows]
            items.append((member.coords, subsets.get("v0"), subsets.get("inflow")))
        return items


def _member_name(member):
    """What the store's ``law`` variable says of a member: its file name, or its own name
    (a point of a cap grid)."""
    return member.path.name if isinstance(member, Member) else member.name


def _match(old, new):
    """Index in ``new`` of each value of ``old`` (-1 where none matches to 1e-12)."""
    old, new = np.asarray(old, float), np.asarray(new, float)
    order = np.argsort(new)
    pos = np.clip(np.searchsorted(new[order], old), 0, max(new.size - 1, 0))
    out = np.full(old.size, -1)
    for k in (pos, np.clip(pos - 1, 0, None)):
        if not new.size:
            break
        cand = order[k]
        ok = np.isclose(new[cand], old, rtol=1e-12, atol=0.0) & (out < 0)
        out[ok] = cand[ok]
    return out


# ------------------------------------------------------------------------------- store

def _config(family, axes, spec, interpolation):
    """The settings a stored point depends on besides its law, coordinates and axis values."""
    act = spec.actuator
    cap = {} if isinstance(family, Family) else {"cap": family.config}  # a cap grid's settings
    return {"format": FORMAT, "dims": list(family.dims), "axes": list(axes), **cap,
            "gas": spec.gas, "n": spec.n, "fluid": spec.fluid, "onset": spec.onset,
            "p0_pa": spec.p0, "interpolation": interpolation,
            "actuator": None if act is None else {
                "name": act.name, "table": _array_hash(act.dv, act.p)},
            "chamber_m3": spec.chamber, "orifice_c": spec.orifice_c,
            "orifice_b": spec.orifice_b, "valve_gas": spec.valve_gas}


def _array_hash(*arrays):
    import hashlib

    h = hashlib.sha1()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


TITLE = "metacap-sim design landscape"
ZARR_FILES = {".zgroup", ".zattrs", ".zmetadata", ".zarray", "zarr.json"}
_CHUNK = re.compile(r"^\d+(\.\d+)*$")


def _is_journal(folder):
    """Whether ``folder`` holds only journal batches (``*.npz``, finished or cut short)."""
    return folder.is_dir() and all(p.is_file() and p.suffix == ".npz" for p in folder.iterdir())


def _is_array_folder(folder):
    """Whether ``folder`` holds only what Zarr (format 2) writes for one array."""
    return folder.is_dir() and all(
        p.is_file() and (p.name in (".zarray", ".zattrs") or _CHUNK.match(p.name))
        for p in folder.iterdir())


def _store_kind(path):
    """(kind, detail) of what is at ``path``: ``new`` (nothing, or an empty folder), ``ours``
    (a landscape store of metacap-sim: its ``.zattrs`` say so and every entry is one it
    writes), ``journal`` (only the journal of a run of ours cut short before its first
    store), ``zarr`` (a Zarr store that is not readable as ours: another program's, or damaged)
    or ``other`` (anything else: the user's files). ``detail`` says why, for the messages."""
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return "new", ""
    entries = {p.name: p for p in path.iterdir()}
    if set(entries) == {JOURNAL} and _is_journal(entries[JOURNAL]):
        return "journal", ""
    try:
        ours = json.loads((path / ".zattrs").read_bytes()).get("title") == TITLE
    except (OSError, ValueError, AttributeError):
        ours = False
    if ours:
        foreign = sorted(n for n, p in entries.items() if not (
            (n in ZARR_FILES and p.is_file()) or (n == JOURNAL and _is_journal(p))
            or _is_array_folder(p)))
        if foreign:
            return "other", f"'{foreign[0]}' in it was not written by metacap-sim"
        return "ours", ""
    if set(entries) & ZARR_FILES:
        why = "its .zattrs are not those of a landscape" if ".zattrs" in entries else \
            "it has no .zattrs of a landscape"
        return "zarr", why
    names = ", ".join(sorted(entries)[:3]) + (", ..." if len(entries) > 3 else "")
    return "other", f"it holds {names}"


def _check_store(path, overwrite, inputs):
    """Refuse ``path`` as the store when it holds an input (a law file of the family, the
    actuator), is a folder that metacap-sim did not write (never replaced), or is a Zarr
    store that is not readable as ours (replaced only with ``overwrite``); first settles
    what a store swap cut short left. Returns the kind of :func:`_store_kind`."""
    if path.suffix.lower() != ".zarr":
        raise SceneError(f"store '{path}': name a .zarr folder")
    if path.exists() and not path.is_dir():
        raise SceneError(f"store '{path}': exists and is not a folder")
    here = path.resolve()
    for source in inputs:
        full = Path(source).resolve()
        if full == here or here in full.parents:
            what = "is" if full == here else "holds"
            raise SceneError(f"store '{path}' {what} the input '{source}'; writing the store "
                             "would delete it: choose another -o")
    _clear_leftovers(path)
    kind, detail = _store_kind(path)
    if kind == "other":
        raise SceneError(f"'{path}' is not a landscape store ({detail}); metacap-sim replaces "
                         "only its own stores: choose another -o")
    if kind == "zarr" and not overwrite:
        raise SceneError(f"store '{path}' is not a metacap-sim landscape ({detail}); "
                         "replace it with --overwrite, or choose another -o")
    return kind


def _clear_leftovers(path):
    """Settle the folders a store swap cut short leaves beside ``path``: ``.old`` (the previous
    store of ours) comes back when ``path`` is gone; ``.writing`` and a leftover ``.old`` are
    removed when they hold a (partial) store, and refused in one line when they hold other
    files."""
    old, tmp = (path.with_name(path.name + s) for s in (".old", ".writing"))
    if not path.exists() and _store_kind(old)[0] == "ours":
        os.replace(old, path)
    for p in (tmp, old):
        if p.exists():
            if _store_kind(p)[0] not in ("new", "ours", "zarr", "journal"):
                raise SceneError(f"'{p}' is in the way of the store '{path}' and was not "
                                 "written by metacap-sim: move it away")
            shutil.rmtree(p)


def _read_store(path):
    """The dataset at ``path`` (loaded), and the points (a boolean mask over ``done``'s dims)
    whose chunk file of some variable is missing. Raises SceneError naming the store when a
    part of it cannot be read."""
    import xarray as xr

    for name in (".zgroup", ".zattrs", ".zmetadata"):
        try:
            json.loads((path / name).read_bytes())
        except (OSError, ValueError) as err:
            why = "is missing" if isinstance(err, FileNotFoundError) else "is not Zarr's JSON"
            raise SceneError(f"store '{path}' is damaged (its {name} {why}); compute it again "
                             "with --overwrite, or choose another -o") from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = xr.open_zarr(path, consolidated=True, chunks=None).load()
        config = json.loads(ds.attrs["config"])
        if config.get("format") != FORMAT or "done" not in ds:
            raise SceneError(f"format {config.get('format')!r}")
    except Exception as err:  # noqa: BLE001  (every reader error means the same to the user)
        raise SceneError(f"store '{path}' is damaged ({_message(err)[:200]}); compute it "
                         "again with --overwrite, or choose another -o") from None
    lost = np.zeros(ds["done"].shape, bool)
    missing = []
    for name, var in ds.variables.items():
        chunks = var.encoding.get("chunks") or var.shape
        grid = [range(math.ceil(n / c)) if n else range(0) for n, c in zip(var.shape, chunks)]
        for idx in np.ndindex(*[len(g) for g in grid]):
            key = ".".join(map(str, idx)) or "0"
            if (path / name / key).is_file():
                continue
            if name in ds.dims:
                raise SceneError(f"store '{path}' is damaged (the chunk {name}/{key} of a "
                                 "coordinate is missing); compute it again with --overwrite")
            missing.append(f"{name}/{key}")
            sel = dict.fromkeys(ds["done"].dims, slice(None))
            sel.update({d: slice(i * c, (i + 1) * c) for d, i, c in zip(var.dims, idx, chunks)})
            lost[tuple(sel.values())] = True
    return ds, lost, missing


def _relevant(config):
    """The settings that decide the stored values (the dims and axes may grow or change)."""
    return {k: v for k, v in config.items() if k not in ("axes",)}


def _check_config(path, stored, config):
    if stored.get("format") != FORMAT:
        raise SceneError(f"{path}: not a metacap-sim landscape store; choose another -o")
    old, new = _relevant(stored), _relevant(config)
    for key in new:
        if old.get(key) != new[key]:
            raise SceneError(f"{path}: its points were computed with {key} = "
                             f"{json.dumps(old.get(key))}, this run asks {json.dumps(new[key])}; "
                             "write to another store, or replace this one with --overwrite")


def _load_store(path, grid, config, measures):
    """Copy the matching points of the stored dataset at ``path`` into ``grid`` (not those
    whose chunk files are missing: they are computed again, with a warning)."""
    ds, lost, missing = _read_store(path)
    _check_config(path, json.loads(ds.attrs["config"]), config)
    if missing:
        warnings.warn(f"store '{path}': {len(missing)} chunk file(s) missing "
                      f"({', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''}); "
                      f"their {int(np.count_nonzero(lost))} points are computed again",
                      MetacapWarning, stacklevel=3)
    point_dims = list(grid.family.dims) + list(grid.axes)
    if list(ds["done"].dims) != point_dims:
        return  # other axes: nothing matches point for point
    if not set(m for m in measures if m != "class") <= set(ds.data_vars):
        return  # a new measure: every point is computed again
    maps = [_match(ds[d].values, vals) for d, vals in {**grid.fam_axes, **grid.axes}.items()]
    old_idx = [np.flatnonzero(m >= 0) for m in maps]
    new_idx = [m[m >= 0] for m in maps]
    if any(not o.size for o in old_idx):
        return
    old_sel, new_sel = np.ix_(*old_idx), np.ix_(*new_idx)
    nf = len(grid.fam_shape)
    fam_old, fam_new = np.ix_(*old_idx[:nf]), np.ix_(*new_idx[:nf])
    same_law = (ds["law_sha"].values.astype(object)[fam_old] == grid.sha[fam_new]) & \
        (grid.sha[fam_new] != "")
    done = (ds["done"].values & ~lost)[old_sel] & \
        same_law.reshape(same_law.shape + (1,) * len(grid.axes))
    target_done = grid.done[new_sel]
    for m in grid.values:
        old = ds[m].broadcast_like(ds["done"]).transpose(*point_dims).values[old_sel]
        cur = grid.values[m][new_sel]
        grid.values[m][new_sel] = np.where(done, old, cur)
    err = ds["error"].values.astype(object)[old_sel]
    grid.error[new_sel] = np.where(done, err, grid.error[new_sel])
    grid.done[new_sel] = target_done | done
    cls = ds["class"].values.astype(object)[fam_old]
    grid.cls[fam_new] = np.where(same_law, cls, grid.cls[fam_new])


def _journal_write(folder, config_hash, run, count, batch):
    """Save ``batch`` (results of :func:`_compute_task`) as the journal file number ``count``
    of the run named ``run``: written beside its place under a hidden name, then renamed."""
    folder.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for k, (key, v0, inflow, values, cls, errors) in enumerate(batch):
        arrays[f"{k}.key"] = np.asarray(key, float)
        for name, a in (("v0", v0), ("inflow", inflow)):
            if a is not None:
                arrays[f"{k}.{name}"] = a
        for m, arr in values.items():
            arrays[f"{k}.m.{m}"] = arr
        arrays[f"{k}.class"] = np.array(cls, dtype=str)
        arrays[f"{k}.error"] = np.asarray(errors, dtype=str)
    arrays["config"] = np.array(config_hash)
    arrays["items"] = np.array(len(batch))
    name = f"{run}-{count:08d}.npz"
    tmp = folder / f".{name}"
    with open(tmp, "wb") as handle:
        np.savez(handle, **arrays)
    os.replace(tmp, folder / name)  # a batch is in the journal whole, or not at all


def _on_grid(values, axis):
    """``values`` as the values of ``axis`` they match to 1e-12 (as the store's points are
    matched), or None when one of them matches none."""
    idx = _match(values, axis)
    return None if np.any(idx < 0) else np.asarray(axis)[idx]


def _journal_read(folder, config_hash, grid):
    """Put the journal's batches (a run that stopped early) into ``grid``; returns how many
    points they held."""
    points = 0
    if not folder.is_dir():
        return 0
    for path in sorted(folder.glob("[!.]*.npz")):  # hidden: a file cut short while written
        try:
            data = np.load(path, allow_pickle=False)
            if str(data["config"]) != config_hash:
                continue
            for k in range(int(data["items"])):
                key = [_on_grid([c], axis) for c, axis in zip(data[f"{k}.key"],
                                                                grid.fam_axes.values())]
                if any(c is None for c in key):
                    continue
                key = tuple(float(c[0]) for c in key)
                fi = grid.family_index(key)
                axes = {n: (data[f"{k}.{n}"] if f"{k}.{n}" in data else None)
                        for n in ("v0", "inflow")}
                if any((a is None) != (n not in grid.axes) for n, a in axes.items()):
                    continue
                axes = {n: a if a is None else _on_grid(a, grid.axes[n])
                        for n, a in axes.items()}
                if any(axes[n] is None for n in grid.axes):
                    continue
                values = {m: data[f"{k}.m.{m}"] for m in grid.values}
                if fi not in grid.members or len(values) != len(grid.values):
                    continue
                errors = data[f"{k}.error"].astype(object)
                grid.put(key, axes["v0"], axes["inflow"], values, str(data[f"{k}.class"]),
                         errors)
                points += errors.size
        except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile):
            continue  # a damaged batch: its points are computed again
    return points


def _dataset(grid, config, measures, computed, reused, elapsed):
    """The :class:`xarray.Dataset` of ``grid`` (measures over their own dims)."""
    import xarray as xr

    from .._version import __version__

    fam_dims, axis_dims = list(grid.family.dims), list(grid.axes)
    point_dims = fam_dims + axis_dims
    coords = {}
    for d, vals in grid.fam_axes.items():
        coords[d] = (d, vals, {"units": grid.family.units[d], "long_name": d})
    for d, vals in grid.axes.items():
        coords[d] = (d, vals, {"units": AXES[d][0], "long_name": AXES[d][1]})
    data = {}
    for m in measures:
        if m == "class":
            continue
        group, unit, axis = MEASURES[m]
        arr = np.where(grid.done, grid.values[m], np.nan)
        dims = list(fam_dims)
        if axis is not None:
            dims.append(axis)
        drop = tuple(len(fam_dims) + k for k, a in enumerate(axis_dims) if a not in dims)
        if drop:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                arr = np.nanmax(arr, axis=drop)
        data[m] = (dims, arr, {"units": unit, "long_name": m, "measure_group": group})
    data["class"] = (fam_dims, grid.cls.astype(str), {
        "long_name": "law class (monotone, bistable, monostable, softening, irregular)"})
    data["law"] = (fam_dims, grid.law.astype(str), {"long_name": "law file ('' = none)"})
    data["law_sha"] = (fam_dims, grid.sha.astype(str), {"long_name": "SHA-1 of the law file"})
    data["done"] = (point_dims, grid.done, {"long_name": "point computed"})
    data["error"] = (point_dims, grid.error.astype(str),
                     {"long_name": "error message of a failed point ('' = none)"})
    n_points = int(sum(grid.done[fi].size for fi in grid.members))
    failed = int(sum(np.count_nonzero(grid.error[fi] != "") for fi in grid.members))
    attrs = {"title": TITLE, "config": json.dumps(config),
             "measures": json.dumps(list(measures)), "family": grid.family.source,
             "family_dims": json.dumps(fam_dims), "axes": json.dumps(axis_dims),
             "laws": len(grid.members), "points": n_points, "computed": int(computed),
             "reused": int(reused), "failed": failed, "elapsed_s": round(elapsed, 3),
             "metacap_sim_version": __version__,
             "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
             "conventions": "SI units (DESIGN.md section 1); NaN: no such value at that point"}
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _write_store(ds, path):
    """Write ``ds`` as Zarr (format 2) at ``path``, replacing the old store (and its journal)
    only once the new one is complete."""
    tmp = path.with_name(path.name + ".writing")
    old = path.with_name(path.name + ".old")
    _clear_leftovers(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds.to_zarr(tmp, mode="w", zarr_format=2, consolidated=True,
                   write_empty_chunks=True)  # every chunk a file: a missing one was lost
    if path.exists():
        os.replace(path, old)
    os.replace(tmp, path)
    if old.exists():
        shutil.rmtree(old)


def open_landscape(path):
    """The dataset stored at ``path`` by :func:`landscape` (SceneError naming the store when
    it is not one, is damaged or misses chunk files)."""
    path = Path(path)
    kind, detail = _store_kind(path)
    if kind in ("new", "journal"):
        raise SceneError(f"{path}: no landscape stored there")
    if kind != "ours":
        raise SceneError(f"store '{path}' is not a metacap-sim landscape ({detail})")
    ds, _, missing = _read_store(path)
    if missing:
        raise SceneError(f"store '{path}': chunk file(s) {', '.join(missing[:3])} missing; "
                         "run the landscape on it again to compute their points")
    return ds


# ---------------------------------------------------------------------------- executing

def _split(items, size=BATCH_POINTS):
    """``items`` with every law's pending points cut into batches of at most ``size`` points
    along its first axis (a killed run loses one batch; the progress moves in small steps)."""
    out = []
    for key, v0, inflow in items:
        axes = [a for a in (v0, inflow) if a is not None]
        if math.prod(a.size for a in axes) <= size:
            out.append((key, v0, inflow))
            continue
        rows = max(1, size // math.prod(a.size for a in axes[1:]))
        for start in range(0, axes[0].size, rows):
            part = axes[0][start:start + rows]
            out.append((key, part, inflow) if v0 is not None else (key, None, part))
    return out


def _tasks(items, n_workers, serial):
    """Group the per-law items into tasks: one law per task in this process (each is saved
    as it ends), else about 4 tasks per worker (and at most ~4000 points a task)."""
    if serial:
        return [[item] for item in items]
    sizes = [math.prod(a.size for a in item[1:] if a is not None) for item in items]
    target = max(1, min(4000, math.ceil(sum(sizes) / max(1, 4 * n_workers))))
    tasks, current, size = [], [], 0
    for item, s in zip(items, sizes):
        current.append(item)
        size += s
        if size >= target:
            tasks.append(current)
            current, size = [], 0
    if current:
        tasks.append(current)
    return tasks


def _run_serial(tasks, payload, on_result):
    for task in tasks:
        on_result(_compute_task(payload, task))


def _distributed():
    """The ``distributed`` module, or a one-line SceneError naming the extra to install."""
    try:
        import distributed
    except ModuleNotFoundError:
        raise SceneError("running on workers (--workers, --scheduler) needs dask.distributed: "
                         'pip install "metacap-sim[distributed]"') from None
    return distributed


def _client(workers, scheduler, processes):
    """(client, cluster or None, whether to close the client)."""
    import logging

    Client, LocalCluster = _distributed().Client, _distributed().LocalCluster

    if scheduler is not None:
        if isinstance(scheduler, Client):
            return scheduler, None, False
        try:
            return Client(str(scheduler), timeout="10s"), None, True
        except (OSError, TimeoutError) as err:
            raise SceneError(f"scheduler '{scheduler}': cannot connect ({_message(err)}); "
                             "start one with 'dask scheduler' and 'dask worker ADDRESS'") \
                from None
    cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=processes,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster, True


def _run_dask(items, payload, workers, scheduler, processes, on_result):
    client, cluster, close = _client(workers, scheduler, processes)
    as_completed = _distributed().as_completed
    try:
        n_workers = max(1, len(client.scheduler_info().get("workers", {})) or int(workers or 1))
        tasks = _tasks(items, n_workers, serial=False)
        [shared] = client.scatter([payload], broadcast=True)  # laws sent once to each worker
        futures = [client.submit(_compute_task, shared, task, pure=False) for task in tasks]
        by_future = dict(zip(futures, tasks))
        try:
            for future in as_completed(futures):
                try:
                    results = future.result()
                except Exception as err:  # noqa: BLE001  (a lost worker, a pickling error)
                    msg = f"task failed: {_message(err)}"
                    results = []
                    for key, v0, inflow in by_future[future]:
                        shape = tuple(a.size for a in (v0, inflow) if a is not None)
                        results.append((key, v0, inflow, {}, "", np.full(shape, msg, object)))
                on_result(results)
        finally:
            for future in futures:
                future.cancel()
    finally:
        if close:
            client.close()
        if cluster is not None:
            cluster.close()


class _Progress:
    """Points done, rate and time left on stderr (the bar only on a terminal, tqdm's rule).
    A run of at least ANNOUNCE_POINTS points also says on any stderr how many it computes,
    before the work, and after its second batch how long the rest should take (the first
    pays for imports and the start of workers)."""

    def __init__(self, total, enabled, what):
        self.bar, self.total, self.done, self.batches = None, total, 0, []
        self.announce = enabled is not False and total >= ANNOUNCE_POINTS
        if self.announce:
            self.say(f"landscape: computing {total} points ({what})")
        if total and enabled is not False:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="pt", file=sys.stderr, leave=False,
                            disable=None if enabled is None else False, smoothing=0.1,
                            desc="landscape", dynamic_ncols=True)

    @staticmethod
    def say(text):
        """One line on stderr that leaves the bar whole."""
        from tqdm import tqdm

        tqdm.write(text, file=sys.stderr)

    def update(self, n):
        self.done += n
        self.batches.append(time.perf_counter())
        if self.bar is not None:
            self.bar.update(n)
        if self.announce and len(self.batches) == 2 and self.done < self.total:
            rate = n / max(self.batches[1] - self.batches[0], 1e-9)
            self.say(f"landscape: about {_duration((self.total - self.done) / rate)} for the "
                     f"other {self.total - self.done} points ({rate:.3g} points/s)")

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _duration(seconds):
    """``seconds`` for a person: 40 s, 12 min, 3.1 h."""
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


# ------------------------------------------------------------------------------- API

def _check_size(family, axes, measures, max_points):
    """Refuse a grid (family grid x axes) of more than ``max_points`` points before any work,
    naming its size, the memory it needs and the option that allows it."""
    shape = [a.size for a in family.axes().values()] + [a.size for a in axes.values()]
    size = math.prod(shape)
    if size > max_points:
        memory = size * (8 * len(measures) + 9) / 1e6  # a float a measure, error and done
        raise SceneError(f"the landscape has {size} points ({' x '.join(map(str, shape))}, "
                         f"about {memory:.3g} MB), more than the limit of {max_points}; "
                         "allow it with --max-points N (max_points=), or take fewer values")



def landscape(family, measures, v0=None, actuator=None, store=None, workers=None,
              scheduler=None, *, inflow=None, chamber=None, orifice_c=None, orifice_b=0.5,
              valve_gas="air", gas="isothermal", n=None, fluid="Air", onset="stability",
              p0=P_ATM, coords=None, interpolation="auto", retry_failed=False,
              overwrite=False, max_points=MAX_POINTS, processes=True, progress=None,
              callback=None):
    """Evaluate ``measures`` at every point of ``family`` x axes; see the module docstring.

    ``family``: a :class:`~metacap_sim.laws.family.Family`, a folder/glob of law files, or a
    :class:`~metacap_sim.apps.cap_landscape.CapGrid` (caps solved from their geometry on the
    workers; :func:`metacap_sim.apps.cap_landscape.cap_landscape` builds one).
    ``measures``: names (list or comma string) from :data:`MEASURES`. ``v0`` [m^3]: chamber
    volumes (an axis; needed by the snap measures); ``inflow`` [kg/s]: valve inflows (an axis;
    needed by the valve measures, with ``chamber`` [m^3] and ``orifice_c`` [m^3/(s Pa)]).
    ``actuator``: a law (object, name or path) for ``de_actuator_j``. ``gas``/``n``/``fluid``,
    ``onset``, ``p0`` [Pa]: the closed-chamber snap. ``store``: a ``.zarr`` folder to save to,
    resume from and extend; it must be new, empty or a store of ours, never a folder of other
    files or one holding an input (``overwrite=True`` starts it afresh, and replaces a
    damaged store or another program's Zarr store). ``max_points``: the largest grid (family
    grid x axes) computed (default MAX_POINTS). ``workers``: run on a local Dask cluster of
    that many worker processes (``processes=False``: threads of this process);
    ``scheduler``: an address or a ``distributed.Client``. ``retry_failed``: compute the
    stored failures again.
    ``progress``: None (a bar on a terminal; the point count and a time estimate on stderr
    from ANNOUNCE_POINTS points on), True or False. ``callback(done, total)`` is
    called after each batch is saved (raising from it stops the run; saved points stay).

    Returns the dataset; ``attrs["computed"]`` and ``attrs["reused"]`` count the points
    computed now and taken from the store.
    """
    from ..laws.library import as_law

    t_start = time.perf_counter()
    measures = check_measures(measures)
    if workers is not None or scheduler is not None:
        _distributed()  # before any work
    inputs = [actuator] if isinstance(actuator, (str, Path)) and Path(actuator).is_file() \
        else []
    fam = Family.from_path(family, coords=coords, interpolation=interpolation) \
        if isinstance(family, (str, os.PathLike)) else family
    groups = {MEASURES[m][0] for m in measures}
    axes = {}
    v0 = _axis(v0, "v0")
    inflow = _axis(inflow, "inflow")
    if "snap" in groups:
        if v0 is None:
            raise SceneError("measures " + ", ".join(m for m in measures if m in SNAP)
                             + " need chamber volumes: give v0 (--v0 10mL:200mL:20)")
        axes["v0"] = v0
    elif v0 is not None:
        raise SceneError("v0 goes with a snap measure (de_total_j, de_air_j, de_cap_j, ...)")
    if "valve" in groups:
        missing = [f"{name} (--{name.replace('_', '-')})" for name, x in
                   (("inflow", inflow), ("chamber", chamber), ("orifice_c", orifice_c))
                   if x is None]
        if missing:
            raise SceneError(f"valve measures ({', '.join(m for m in measures if m in VALVE)})"
                             f" need "
                             f"{' and '.join(missing)}: the valve's inflows, chamber volume "
                             "and aperture conductance")
        axes["inflow"] = inflow
    elif inflow is not None:
        raise SceneError("inflow goes with a valve measure (frequency_hz, mass_per_cycle_kg)")
    for d in axes:
        if d in fam.dims:
            raise SceneError(f"family coordinate '{d}' clashes with the axis of the same name")
    if "actuator" in groups:
        if actuator is None:
            raise SceneError("de_actuator_j needs an actuator law (--actuator LAW)")
        actuator = as_law(actuator, "actuator")
    elif actuator is not None:
        raise SceneError("actuator goes with the measure de_actuator_j")
    spec = Spec(measures, gas=gas, n=n, fluid=fluid, onset=onset, p0=float(p0),
                actuator=actuator, chamber=None if chamber is None else float(chamber),
                orifice_c=None if orifice_c is None else float(orifice_c),
                orifice_b=float(orifice_b), valve_gas=valve_gas)
    config = _config(fam, axes, spec, interpolation)
    config_hash = _array_hash(np.frombuffer(json.dumps(config, sort_keys=True).encode(),
                                            np.uint8).astype(float))
    _check_size(fam, axes, measures, max_points)
    grid = _Grid(fam, axes, measures)

    path = None if store is None else Path(store)
    journal = None
    if path is not None:
        if isinstance(fam, Family):
            inputs += [fam.source] * Path(fam.source).is_dir() + [m.path for m in fam.members]
        kind = _check_store(path, overwrite, inputs)
        if overwrite and kind != "new":
            shutil.rmtree(path)
        elif kind == "ours":
            _load_store(path, grid, config, measures)
        journal = path / JOURNAL
        _journal_read(journal, config_hash, grid)
    reused = int(sum(np.count_nonzero(grid.done[fi]) for fi in grid.members))
    items = grid.pending(retry_failed)
    if retry_failed:
        reused -= int(sum(np.count_nonzero(grid.done[fi] & (grid.error[fi] != ""))
                          for fi in grid.members))
    total = int(sum(math.prod(a.size for a in it[1:] if a is not None) for it in items))
    counter = {"batches": 0, "points": 0}
    run = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"  # names this run's journal files
    what = f"{len(fam)} laws" + "".join(f" x {a.size} {d}" for d, a in axes.items())
    bar = _Progress(total, progress, what + (f"; {reused} reused" if reused else ""))

    def on_result(results):
        for res in results:
            grid.put(*res)
        if journal is not None:
            _journal_write(journal, config_hash, run, counter["batches"], results)
        done = sum(np.asarray(r[5]).size for r in results)
        counter["batches"] += 1
        counter["points"] += done
        bar.update(done)
        if callback is not None:
            callback(counter["points"], total)

    try:
        if items:
            keys = {it[0] for it in items}
            laws = {m.coords: fam.load(m) for m in fam.members if m.coords in keys}
            payload = {"laws": laws, "spec": spec}
            items = _split(items)
            if workers is None and scheduler is None:
                _run_serial(_tasks(items, 1, serial=True), payload, on_result)
            else:
                _run_dask(items, payload, workers, scheduler, processes, on_result)
    finally:
        bar.close()
    ds = _dataset(grid, config, measures, counter["points"], reused,
                  time.perf_counter() - t_start)
    if path is not None:
        _write_store(ds, path)
    return ds


# ------------------------------------------------------------------------------ output

def _value(x):
    if isinstance(x, (str, np.str_)):
        return str(x)
    x = float(x)
    return x if math.isfinite(x) else None


def to_json(ds, measures=None):
    """The JSON contract of ``metacap-sim landscape --json``: dims, points (coords in SI
    and each measure, None where it has no value), failed points with their message, and how
    many points were computed and reused."""
    measures = json.loads(ds.attrs["measures"]) if measures is None else list(measures)
    dims = list(ds["done"].dims)
    fam_dims = json.loads(ds.attrs["family_dims"])
    coords = [ds[d].values for d in dims]
    shape = ds["done"].shape
    full = {}
    for m in measures:
        var = ds[m].broadcast_like(ds["done"]).transpose(*dims)
        full[m] = var.values
    has_law = (ds["law"].values != "")
    points, failed = [], []
    done, error = ds["done"].values, ds["error"].values
    for idx in np.ndindex(*shape):
        if not has_law[idx[:len(fam_dims)]] or not done[idx]:
            continue
        c = {d: float(coords[k][i]) for k, (d, i) in enumerate(zip(dims, idx))}
        if error[idx]:
            failed.append({"coords": c, "error": str(error[idx])})
            continue
        row = {"coords": c}
        for m in measures:
            row[m] = _value(full[m][idx])
        points.append(row)
    return {"dims": dims, "points": points, "failed": failed,
            "computed": int(ds.attrs["computed"]), "reused": int(ds.attrs["reused"])}


LABELS = {"energy_barrier_j": ("energy barrier E_b", 1e3, "mJ"),
          "stored_energy_j": ("stored energy E_r", 1e3, "mJ"),
          "loop_energy_j": ("loop energy", 1e3, "mJ"),
          "peak_dv_m3": ("peak volume", 1e6, "mL"), "peak_p_pa": ("peak pressure", 1e-3, "kPa"),
          "valley_dv_m3": ("valley volume", 1e6, "mL"),
          "valley_p_pa": ("valley pressure", 1e-3, "kPa"),
          "de_total_j": ("snap energy dE", 1e3, "mJ"), "de_air_j": ("dE_air", 1e3, "mJ"),
          "de_cap_j": ("dE_cap", 1e3, "mJ"), "onset_dv_m3": ("onset volume", 1e6, "mL"),
          "post_dv_m3": ("landing volume", 1e6, "mL"),
          "critical_v0_m3": ("critical V0*", 1e6, "mL"),
          "de_actuator_j": ("actuator energy", 1e3, "mJ"),
          "frequency_hz": ("valve frequency", 1.0, "Hz"),
          "mass_per_cycle_kg": ("gas per cycle", 1e6, "mg"), "duty": ("duty", 1.0, "-")}
_COORD_SCALE = {"m": (1e3, "mm"), "m^3": (1e6, "mL"), "kg/s": (1e3, "g/s"), "Pa": (1e-3, "kPa")}


def _coord_label(ds, d):
    unit = ds[d].attrs.get("units", "")
    scale, shown = _COORD_SCALE.get(unit, (1.0, unit))
    return scale, f"{d} [{shown}]" if shown and shown != "1" else d


CLASS_COLORS = {"monostable": "0.55", "bistable": "#1f77b4", "softening": "#ff7f0e",
                "monotone": "#2ca02c", "irregular": "#9467bd"}


def _class_map(ax, ds, dims):
    """The law class of every point of a two-coordinate landscape, one colour a class (a
    cell around each point), its failed points crossed out (a cap whose model failed)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    def edges(v):
        if v.size == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        mid = 0.5 * (v[1:] + v[:-1])
        return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])

    xs, xl = _coord_label(ds, dims[0])
    ys, yl = _coord_label(ds, dims[1])
    x, y = ds[dims[0]].values * xs, ds[dims[1]].values * ys
    cls = ds["class"].transpose(dims[1], dims[0]).values.astype(str)
    names = [c for c in CLASS_COLORS if c in set(cls.ravel())]
    code = np.full(cls.shape, np.nan)
    for k, c in enumerate(names):
        code[cls == c] = k
    if names:
        ax.pcolormesh(edges(x), edges(y), np.ma.masked_invalid(code), vmin=-0.5,
                      vmax=len(names) - 0.5,
                      cmap=ListedColormap([CLASS_COLORS[c] for c in names]))
    key = [Patch(color=CLASS_COLORS[c], label=c) for c in names]
    err = ds["error"]
    for d in err.dims:
        if d not in dims:
            err = err.isel({d: -1})
    failed = (err.transpose(dims[1], dims[0]).values != "") & (cls == "")
    if failed.any():
        gx, gy = np.meshgrid(x, y)
        ax.plot(gx[failed], gy[failed], "kx", ms=9, mew=2)
        key.append(Line2D([], [], color="k", marker="x", ls="", mew=2,
                          label="failed (see error)"))
    ax.legend(handles=key, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.17),
              ncol=min(3, max(1, len(key))))
    ax.set(xlabel=xl, ylabel=yl, title="law class", xlim=edges(x)[[0, -1]],
           ylim=edges(y)[[0, -1]])


def plot_landscape(ds, path, measures=None):
    """Draw ``ds`` into ``path``: with two family coordinates, a map of the law classes
    (when ``class`` is a measure) and one contour map per numeric measure over them (a
    measure with an axis at its last value), the monostable region shaded and its boundary
    dashed (the paper's Fig. 1f/1g/4e); with one, lines against the
    coordinate (or, for a measure with an axis, against the axis, one line per law, as
    Fig. 3f)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from .plotting import _pyplot

    plt = _pyplot()
    measures = json.loads(ds.attrs["measures"]) if measures is None else list(measures)
    numeric = [m for m in measures if m != "class"]
    fam_dims = json.loads(ds.attrs["family_dims"])
    if not numeric:
        numeric = []
    if len(fam_dims) > 2:
        raise SceneError(f"a landscape plot takes one or two family coordinates; this one has "
                         f"{', '.join(fam_dims)}")
    mono = (ds["class"] == "monostable").astype(float).where(ds["law"] != "")
    shown = (["class"] if "class" in measures and len(fam_dims) == 2 else []) + numeric
    shown = shown or ["class"]
    panels = len(shown)
    cols = min(3, panels)
    rows = math.ceil(panels / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.9 * rows), squeeze=False)
    for ax in axs.flat[panels:]:
        ax.set_visible(False)
    for ax, m in zip(axs.flat, shown):
        if m == "class" and len(fam_dims) == 2:
            _class_map(ax, ds, fam_dims)
            continue
        label, scale, unit = LABELS.get(m, (m, 1.0, ""))
        var = ds[m] if m != "class" else mono
        extra = [d for d in var.dims if d not in fam_dims]
        title = f"{label} [{unit}]"
        if len(fam_dims) == 2:
            for d in extra:
                var = var.isel({d: -1})
                s, lab = _coord_label(ds, d)
                title += f"\nat {lab.split(' [')[0]} = {float(ds[d][-1]) * s:.4g} " \
                    f"{lab.split('[')[-1].rstrip(']')}"
            xs, xl = _coord_label(ds, fam_dims[0])
            ys, yl = _coord_label(ds, fam_dims[1])
            x, y = ds[fam_dims[0]].values * xs, ds[fam_dims[1]].values * ys
            z = var.transpose(fam_dims[1], fam_dims[0]).values * scale
            zm = np.ma.masked_invalid(z)
            if zm.count() >= 4 and x.size > 1 and y.size > 1 and np.ptp(zm.compressed()) > 0:
                cs = ax.contourf(x, y, zm, levels=14, cmap="viridis")
                fig.colorbar(cs, ax=ax, label=f"{label} [{unit}]")
            elif zm.count():
                sc = ax.scatter(*np.meshgrid(x, y), c=z, cmap="viridis")
                fig.colorbar(sc, ax=ax, label=f"{label} [{unit}]")
            mz = mono.transpose(fam_dims[1], fam_dims[0]).values
            if np.nanmax(np.nan_to_num(mz, nan=0.0)) > 0 and x.size > 1 and y.size > 1:
                ax.contourf(x, y, np.ma.masked_invalid(mz), levels=[0.5, 1.5], colors="0.55",
                            alpha=0.45)
                key = [Patch(color="0.55", alpha=0.45, label="shaded: monostable laws")]
                if np.nanmin(np.nan_to_num(mz, nan=1.0)) < 1:
                    ax.contour(x, y, np.nan_to_num(mz, nan=0.0), levels=[0.5], colors="k",
                               linestyles="--", linewidths=1.2)
                    key.append(Line2D([], [], color="k", ls="--", lw=1.2,
                                      label="boundary of the monostable region"))
                ax.legend(handles=key, fontsize=8, loc="upper center",
                          bbox_to_anchor=(0.5, -0.17))  # below the map, hiding none of it
            ax.set(xlabel=xl, ylabel=yl, title=title)
        else:
            d0 = fam_dims[0]
            xs, xl = _coord_label(ds, d0)
            if extra:
                a = extra[0]
                s_a, al = _coord_label(ds, a)
                cmap = plt.get_cmap("viridis")
                vals = ds[d0].values
                for k, v in enumerate(vals):
                    line = var.sel({d0: v})
                    for other in extra[1:]:
                        line = line.isel({other: -1})
                    mono_k = bool(mono.sel({d0: v}) == 1)
                    ax.plot(ds[a].values * s_a, line.values * scale,
                            color=cmap(k / max(1, vals.size - 1)),
                            ls="--" if mono_k else "-",
                            label=f"{d0} = {v * xs:.4g}" if vals.size <= 8 else None)
                ax.set(xlabel=al, ylabel=f"{label} [{unit}]",
                       title=f"{label} (dashed: monostable)")
                if vals.size <= 8:
                    ax.legend(fontsize=7)
            else:
                x = ds[d0].values * xs
                ax.plot(x, var.values * scale, "o-")
                mk = mono.values == 1
                for xi, flag in zip(x, mk):
                    if flag:
                        half = (np.ptp(x) / max(1, x.size - 1)) / 2 if x.size > 1 else 0.5
                        ax.axvspan(xi - half, xi + half, color="0.8", lw=0)
                ax.set(xlabel=xl, ylabel=f"{label} [{unit}]",
                       title=f"{label} (grey: monostable)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
