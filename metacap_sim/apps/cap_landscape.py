"""Landscapes over the cap's own geometry: a grid of ring and rib thicknesses (the paper's
Fig. 1f/1g), each point's P-V law computed from its geometry by a cap model.

:class:`CapGrid` is a family of caps for :func:`metacap_sim.apps.landscape.landscape`: its
coordinates are the ring thickness ``t_c`` and the radial rib thickness ``t_r`` [m] (one or
both), every other dimension, the material and the model level are fixed. Each point is a
:class:`CapPoint`, sent to the worker that computes it, which solves the cap there
(:func:`metacap_sim.laws.shell.solve_cap`, the same call as ``metacap-sim cap``) and takes its
volume-controlled law, so a point's measures are those of ``metacap-sim cap`` at that
geometry, bit for bit. Everything else is a landscape's: the Zarr store, its journal and
resume, the store-safety rules, ``max_points``, serial or Dask execution; a point whose cap
model fails (a stalled continuation) is recorded with its message in ``error``.

The measures of the map are the law features of :mod:`metacap_sim.laws.features`, where the two
energies of Fig. 1f/1g are defined: the energy released ``stored_energy_j``
E_r = E(dV_everted) = int_0^dV_everted P dV [J], released when the everted state returns to
the undeformed one, and the barrier ``energy_barrier_j`` E_b = E(dV_down) - E(dV_everted)
[J], the energy that leaves the everted state toward the undeformed one (dV_down the zero of P
after the first peak). Both exist only for a bistable law (NaN otherwise).

``cap_landscape(t_c=..., t_r=..., geometry=..., material=..., model=...)`` builds the grid
and runs the landscape.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..errors import SceneError
from .landscape import landscape

# grid coordinate -> the CapGeometry dimension it sets
GRID = {"t_c": "ring_thickness", "t_r": "rib_thickness"}
MAX_RATIO = 0.5  # t_c/R, t_r/R at most: a rib section thicker than R/2 is not a shell
MEASURES = ("class", "stored_energy_j", "energy_barrier_j", "peak_dv_m3", "peak_p_pa",
            "valley_dv_m3", "valley_p_pa")


@dataclass(frozen=True)
class CapPoint:
    """One cap of a grid: its geometry, material and model level, solved where it is
    computed (a worker). ``elements``, ``dv_max`` [m^3], ``model`` and ``rib_model`` are
    those of :func:`metacap_sim.laws.shell.solve_cap` (None: its defaults)."""

    geometry: object
    material: object
    model: str = "shell"
    rib_model: str | None = None
    elements: int = 120
    dv_max: float | None = None

    def solve(self):
        """The cap's equilibrium path under volume control
        (:class:`~metacap_sim.laws.shell.CapPath`)."""
        from ..laws.shell import solve_cap

        return solve_cap(self.geometry, self.material, elements=self.elements,
                         dv_max=self.dv_max, model=self.model, rib_model=self.rib_model)

    def make_law(self):
        """The cap's volume-controlled inflation law (``CapPath.law()``, as ``cap`` writes)."""
        return self.solve().law()


@dataclass(frozen=True)
class CapMember:
    """One point of a :class:`CapGrid`: coordinates [m] in the grid's order, a name, the
    hash of everything it depends on (a changed point is computed again) and its cap."""

    coords: tuple
    name: str
    sha: str
    point: CapPoint


class CapGrid:
    """The caps of a grid of ring and rib thicknesses ``values`` (coordinate -> values [m],
    coordinates from :data:`GRID`), on the fixed ``geometry`` (its other dimensions),
    ``material`` and level (``model``, ``rib_model``, ``elements``, ``dv_max``). Every
    point's geometry is checked here, before any work; ``names`` maps CapGeometry fields to the
    names an error message uses (the command line's options)."""

    def __init__(self, values, geometry, material, *, model="shell", rib_model=None,
                 elements=120, dv_max=None, names=None):
        from ..laws.cap_solid import RIB_MODELS as SOLID_RIBS
        from ..laws.shell import RIB_MODELS as SHELL_RIBS
        from ..laws.shell import CapGeometryError

        ribs = {"shell": SHELL_RIBS, "solid": SOLID_RIBS}
        if model not in ribs:
            raise SceneError(f"cap grid: model '{model}' is not a level; choose shell or solid")
        if rib_model is not None and rib_model not in ribs[model]:
            raise SceneError(f"cap grid: rib model '{rib_model}' is not one of the {model} "
                             f"level (choose {' or '.join(ribs[model])})")

        if not values:
            raise SceneError("cap grid: give t_c, t_r or both (values in m)")
        unknown = [d for d in values if d not in GRID]
        if unknown:
            raise SceneError(f"cap grid: unknown coordinate '{unknown[0]}'; choose from "
                             f"{', '.join(GRID)}")
        R = geometry.radius
        self.dims = tuple(d for d in GRID if d in values)
        self._axes = {}
        for d in self.dims:
            arr = np.atleast_1d(np.asarray(values[d], dtype=float))
            if arr.ndim != 1 or arr.size == 0:
                raise SceneError(f"{d}: expected a 1-D list of thicknesses in m")
            for x in arr:
                if not (math.isfinite(x) and 0 <= x <= MAX_RATIO * R):
                    raise SceneError(f"{d} = {x * 1e3:.6g} mm ({d}/R = {x / R:.4g}): must be "
                                     f"in [0, {MAX_RATIO:g} R] = [0, {MAX_RATIO * R * 1e3:.6g} "
                                     f"mm] (R = {R * 1e3:.6g} mm)")
            if np.unique(arr).size != arr.size:
                raise SceneError(f"{d}: values repeat; give each value once")
            self._axes[d] = np.sort(arr)
        self.units = dict.fromkeys(self.dims, "m")
        fixed = {k: v for k, v in asdict(geometry).items() if k not in
                 {GRID[d] for d in self.dims}}
        self.config = {"geometry": fixed, "material": material.describe(), "model": model,
                       "rib_model": rib_model, "elements": int(elements),
                       "dv_max_m3": None if dv_max is None else float(dv_max)}
        self.source = (f"cap grid over {' x '.join(self.dims)} ({model} level, "
                       f"{int(elements)} elements)")
        names = {**(names or {}), **{GRID[d]: d for d in self.dims}}
        members = []
        for coords in np.array(np.meshgrid(*self._axes.values(), indexing="ij")).reshape(
                len(self.dims), -1).T:
            coords = tuple(float(c) for c in coords)
            change = {GRID[d]: c for d, c in zip(self.dims, coords)}
            try:
                geo = replace(geometry, **change)
            except CapGeometryError as err:
                raise SceneError(err.render(names)) from None
            point = CapPoint(geo, material, model, rib_model, int(elements), dv_max)
            text = json.dumps({**self.config, "point": asdict(geo)}, sort_keys=True,
                              default=str)
            name = ", ".join(f"{d}/R = {c / R:.6g}" for d, c in zip(self.dims, coords))
            members.append(CapMember(coords, name, hashlib.sha1(text.encode()).hexdigest(),
                                     point))
        self.members = tuple(members)

    def axes(self):
        """Sorted values of each coordinate [m] (every combination is a member)."""
        return dict(self._axes)

    def load(self, member):
        """The cap of ``member``: solved on the worker that computes it."""
        return member.point

    def __len__(self):
        return len(self.members)


def cap_landscape(t_c=None, t_r=None, geometry=None, material=None, *, model="shell",
                  rib_model=None, elements=None, dv_max=None, measures=MEASURES, names=None,
                  **options):
    """The landscape of the caps on the grid ``t_c`` x ``t_r`` (ring and radial rib
    thicknesses [m], each a list of values or None to keep the ``geometry``'s) of the
    ``geometry`` (default: the paper's metacap) in ``material`` (default: neo-Hookean,
    mu = 0.36 MPa), each solved by the ``model`` level (``"shell"`` or ``"solid"``, with
    ``rib_model``, ``elements`` and ``dv_max`` [m^3] as :func:`metacap_sim.laws.shell.solve_cap`
    takes them; ``elements`` defaults to ``metacap-sim cap``'s, 120 shell segments or 30 Q9
    elements). ``measures``: default class, E_r, E_b, first peak and valley (any measure of
    :data:`metacap_sim.apps.landscape.MEASURES`, with its axes). ``options`` go to
    :func:`metacap_sim.apps.landscape.landscape` (``store``, ``workers``, ``overwrite``,
    ``max_points``, ``v0``, ...). Returns the dataset, with coordinates ``t_c``/``t_r`` [m]."""
    from ..laws.shell import CapGeometry, NeoHookean

    values = {d: v for d, v in (("t_c", t_c), ("t_r", t_r)) if v is not None}
    if elements is None:
        elements = 120 if model == "shell" else 30
    grid = CapGrid(values, geometry or CapGeometry(), material or NeoHookean(), model=model,
                   rib_model=rib_model, elements=elements, dv_max=dv_max, names=names)
    return landscape(grid, measures, **options)
