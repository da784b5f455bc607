"""From a cap's geometry to its force law: the clamped (ribbed) spherical cap under a load at
its apex, force F against apex deflection delta, on both cap levels (the shell of
:mod:`metacap_sim.laws.shell`, the solid of :mod:`metacap_sim.laws.cap_solid`).

Load (a dead axial force pushing the apex toward the centre of curvature, as an object
pressing the centre of the passive gripper's cap, Fig. 2): the deflection

    delta(q) = sum_k w_k (z0_k - z_k)   [m],   sum_k w_k = 1,

a weighted mean of the axial displacements of the meridian of the base shell's mid-surface
(the line whose swept volume the volume control uses), with F as its multiplier: the
equilibria of U(q) - F delta(q) satisfy grad U = F grad delta, so F [N] is the force a rigid
indenter imposing delta must apply, and dU = F d(delta) along the path. The weights are those
of a uniform pressure F / (pi a^2) on the disc of reference arc length a = ``load_radius``
around the pole, w_k proportional to int N_k(s) r(s) ds over s < a (N_k the piecewise-linear
hat of node k): a = 0 puts the whole load on the pole node (the point load of shell theory,
the shell level's default). A solid cannot carry a point load (the deflection under it grows
without bound as the mesh is refined), so the solid level needs a > 0 (default: the shell
thickness t).

The path is traced with the continuation of :func:`metacap_sim.laws.shell.trace_path` in
deflection control, in the scaled (q, F) arc length, so force maxima (the snap of a
force-controlled push) and deflection folds (snap-back: the cap jumps under a rigid indenter)
are both passed. The first point is the linear response: ``initial_stiffness`` =
1 / (grad delta . K^-1 grad delta) [N/m] at the undeformed state, exactly.

Check (thin shallow sphere, many bending lengths wide: Reissner 1946): a point load F on a
shell of radius R, thickness t, E, nu deflects it by w0 = F / k with

    k = 4 E t^2 / (R sqrt(3 (1 - nu^2)))   [N/m]

(the plate-on-foundation form k = 8 sqrt(D E t) / R, D = E t^3 / (12 (1 - nu^2)): the hoop
membrane acts as a foundation of modulus E t / R^2); incompressible, E = 3 mu, nu = 1/2:
sqrt(3 * 3/4) = 3/2 and k = 8 mu t^2 / R. See :func:`reissner_stiffness`.

Measured (plain cap R = 30 mm, t = 0.3 mm, phi = 30 deg, 8.7 bending lengths wide; shell,
point load): k / k_Reissner - 1 = +1.92 % incompressible, +1.32 % at nu = 0.3 (Richardson
limits of 480/960/1920 segments; observed orders 1.2, 1.4, 1.5 on the triples from 120 to 1920
segments, the h^2 ln h of the point load's logarithmic curvature at the pole). The residual is
the Kirchhoff model's thickness error, not the mesh's: +6.9 %, +1.9 %, +0.75 % at t/R = 0.02,
0.01, 0.005 (incompressible). A load disc of radius a stiffens the cap (a = t: +2.8 %); the
solid level, with its transverse shear, is softer than the shell on the same disc by ~3 %.
Large deflection (the inverted dimple): the axisymmetric path has a force maximum of 12.3 mN at
delta = 6.28 mm (21 t) on both levels (shell 120 segments, point load; solid 30 x 2 Q9, a = t:
within 0.1 %), then a valley; but with ``modes=range(2, 25)`` the solid finds mode n = 5
unstable at delta = 5.88 mm, F = 12.06 mN, just before it: the real cap goes polygonal there.
Thick shells under a point load kink at the pole (the shell's Kirchhoff stretch turns
negative through the thickness): give those a load radius of about t.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import MetacapError, SolverError
from .shell import arc_scale, build_model, meridians, trace_path
from .shell_geometry import CapGeometry, NeoHookean

__all__ = ["ApexPath", "apex_load_curve", "reissner_stiffness", "write_force_csv"]

LOADS = ("volume", "apex")  # what controls a cap's path: its swept volume or its apex


class ApexLoadError(MetacapError, ValueError):
    """An apex load a cap model cannot take (a deflection range or load radius out of
    bounds, a point load on the solid level)."""


def reissner_stiffness(youngs, poisson, thickness, radius):
    """Point-load stiffness of a thin shallow spherical shell (Reissner 1946),
    k = 4 E t^2 / (R sqrt(3 (1 - nu^2))) [N/m], from Young's modulus E [Pa], Poisson's ratio
    nu, thickness t [m] and radius R [m] (incompressible E = 3 mu, nu = 1/2: 8 mu t^2 / R).
    Valid for t << R and a cap many bending lengths sqrt(R t) / (12 (1 - nu^2))^(1/4) wide."""
    return 4.0 * youngs * thickness ** 2 / (radius * math.sqrt(3.0 * (1.0 - poisson ** 2)))


def plate_stiffness(youngs, poisson, thickness, base_radius):
    """Point-load stiffness of a clamped circular plate of radius a [m] at its centre,
    k = 16 pi D / a^2 [N/m], D = E t^3 / (12 (1 - nu^2)) (the flat-cap limit)."""
    d = youngs * thickness ** 3 / (12.0 * (1.0 - poisson ** 2))
    return 16.0 * math.pi * d / base_radius ** 2


def apex_weights(fe, load_radius):
    """The weights w_k (sum 1) of the meridian nodes of model ``fe`` in the apex deflection
    delta = sum_k w_k (z0_k - z_k): a uniform pressure on the reference disc of arc length
    ``load_radius`` a [model units, / R] around the pole, w_k ~ int_0^a N_k(s) r(s) ds
    (N_k the hat of node k, r linear between the nodes: two Gauss points per segment are
    exact); a = 0: the pole node alone."""
    r0, z0 = fe.meridian(fe.q0)
    w = np.zeros(r0.size)
    if load_radius <= 0:
        w[0] = 1.0
        return w
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(r0), np.diff(z0)))])
    xg = np.array([-1.0, 1.0]) / math.sqrt(3.0)
    for k in range(r0.size - 1):
        lo, hi = s[k], min(s[k + 1], load_radius)
        if hi <= lo:
            break
        h = s[k + 1] - s[k]
        sg = 0.5 * (lo + hi) + 0.5 * (hi - lo) * xg
        nb = (sg - s[k]) / h
        na = 1.0 - nb
        rg = na * r0[k] + nb * r0[k + 1]
        w[k] += 0.5 * (hi - lo) * np.sum(na * rg)
        w[k + 1] += 0.5 * (hi - lo) * np.sum(nb * rg)
    return w / w.sum()


@dataclass
class ApexPath:
    """The equilibrium path of a cap under an apex load, in order of arc length (SI).

    ``delta`` [m] (apex deflection, toward the centre of curvature), ``force`` [N] (the load
    that holds it), ``energy`` [J] (strain energy at each point), ``r``, ``z`` [m] (the
    mid-surface meridian of each point, shape (points, nodes)); ``peaks`` and ``valleys``
    (force maxima and minima along the path) and ``deflection_folds`` (where delta turns
    back), each a list of (delta [m], F [N]); ``initial_stiffness`` [N/m] (the exact linear
    stiffness at delta = 0); ``load_radius`` [m]; ``asymmetric_onset``: with
    ``apex_load_curve(..., modes=...)``, the first point where a Fourier mode n becomes
    unstable, ``{"mode": n, "delta_m": ..., "force_n": ...}``, or None. ``delta_m, force_n =
    path`` unpacks the two arrays."""

    geometry: CapGeometry
    material: object
    model: str
    elements: int
    delta: np.ndarray
    force: np.ndarray
    energy: np.ndarray
    r: np.ndarray
    z: np.ndarray
    peaks: list
    valleys: list
    deflection_folds: list
    initial_stiffness: float
    load_radius: float
    solve_s: float
    steps: int
    stop_reason: str
    metadata: dict = field(default_factory=dict)
    asymmetric_onset: dict | None = None

    def __iter__(self):
        return iter((self.delta, self.force))

    @property
    def folds(self) -> bool:
        return bool(self.deflection_folds)

    def control_indices(self):
        """Points a deflection-controlled push visits: every point whose delta exceeds all the
        earlier ones (at a deflection fold the cap jumps, at fixed delta, to the later
        branch)."""
        running = np.maximum.accumulate(self.delta)
        keep = np.ones(self.delta.size, bool)
        keep[1:] = self.delta[1:] > running[:-1]
        return np.flatnonzero(keep)

    def law(self, name="cap", **options):
        """The deflection-controlled force law as a :class:`metacap_sim.laws.force_law.ForceLaw`
        (delta strictly increasing; at a deflection fold it jumps to the later branch, and is
        then interpolated ``pchip`` by default, which does not overshoot the jump)."""
        from .force_law import ForceLaw

        idx = self.control_indices()
        meta = dict(self.metadata)
        meta["law"] = "deflection-controlled apex load" + (" (jumps at the deflection folds)"
                                                            if self.folds else "")
        options.setdefault("interpolation", "pchip" if self.folds else "auto")
        return ForceLaw.from_arrays(self.delta[idx], self.force[idx], name=name,
                                    metadata=meta, **options)

    def energy_check(self):
        """(int F d(delta) along the path [J] by the trapezoid rule, strain energy [J]): equal
        to the accuracy of the rule on an equilibrium path."""
        work = np.concatenate([[0.0], np.cumsum(0.5 * (self.force[1:] + self.force[:-1])
                                                 * np.diff(self.delta))])
        return work, self.energy


def apex_load_curve(geometry: CapGeometry | None = None, material=None, *,
                    elements: int = 120, delta_max: float | None = None,
                    f_max: float | None = None, load_radius: float | None = None,
                    model: str = "shell", rib_model: str | None = None, layers: int = 2,
                    points: int = 150, max_steps: int = 3000, step: float = 0.05,
                    max_step: float = 0.5, min_step: float = 1e-7, tol: float = 1e-9,
                    keep_shapes: bool = True, modes=None) -> ApexPath:
    """Trace the force-deflection path F(delta) of a clamped (ribbed) spherical cap under an
    apex load, by deflection control with pseudo-arclength continuation (module docstring:
    the load, delta = sum w_k (z0_k - z_k), grad U = F grad delta).

    Geometry, material, ``elements``, ``model`` (``"shell"`` or ``"solid"``), ``rib_model``
    and ``layers`` as in :func:`metacap_sim.laws.shell.solve_cap`. The path runs from the
    undeformed state until delta reaches ``delta_max`` [m] (default twice the rise H: the apex
    at the mirror image of its start; at most 3 H), or |F| exceeds ``f_max`` [N].
    ``load_radius`` [m]: the loaded disc around the pole (shell default 0, a point load; solid
    default the thickness t; at most half the meridian, R phi / 2). ``points``: at least this
    many steps over [0, delta_max]. ``modes`` (solid level only, e.g. ``range(2, 13)``): the
    Fourier modes n >= 2 whose stability is checked at every step until the first one turns
    unstable (:mod:`metacap_sim.laws.cap_modes`: S_n = d2U/dq_n^2, the dead axial load having no
    second variation and, for n >= 1, no first variation either). Returns an :class:`ApexPath` (SI;
    ``delta_m, force_n =`` unpacks it). Raises ApexLoadError on a load the model cannot take,
    SolverError if the
    continuation stalls."""
    geometry = geometry or CapGeometry()
    material = material or NeoHookean()
    t_start = time.perf_counter()
    R, Ms, H = geometry.radius, material.scale, geometry.rise
    if delta_max is None:
        delta_max = 2.0 * H
    if not 0 < delta_max <= 3.0 * H:
        raise ApexLoadError(f"apex load: delta_max = {delta_max * 1e3:.6g} mm: must be in "
                            f"(0, 3 H = {3e3 * H:.6g} mm] (H the cap's rise)")
    if f_max is not None and not f_max > 0:
        raise ApexLoadError(f"apex load: f_max = {f_max:.6g} N: must be > 0")
    a_max = 0.5 * R * geometry.angle
    if load_radius is None:
        load_radius = geometry.thickness if model == "solid" else 0.0
    if not 0 <= load_radius <= a_max:
        raise ApexLoadError(f"apex load: load_radius = {load_radius * 1e3:.6g} mm: must be in "
                            f"[0, R phi / 2 = {a_max * 1e3:.6g} mm]")
    if model == "solid" and load_radius == 0:
        raise ApexLoadError("apex load: load_radius = 0 (a point load) on the solid level: "
                            "its deflection grows without bound with the mesh; give a load "
                            f"radius in (0, {a_max * 1e3:.6g} mm] (default: the thickness)")
    if modes is not None and model != "solid":
        raise ApexLoadError("apex load: non-axisymmetric modes are checked by the solid level: "
                            "give model='solid' with modes")
    fe = build_model(geometry, material, elements, model, rib_model, layers)
    w = apex_weights(fe, load_radius / R)
    dofs = fe.meridian_z
    z_ref = fe.q0[dofs]

    def measure(q, derivatives):
        delta = float(w @ (z_ref - q[dofs]))
        if not derivatives:
            return delta, None, None
        g = np.zeros(q.size)
        g[dofs] = -w
        return delta, g, None

    E, nu, t = material.youngs, material.poisson, geometry.thickness
    k_scale = max(reissner_stiffness(E, nu, t, R), plate_stiffness(E, nu, t,
                                                                   geometry.base_radius))
    fs = k_scale * t / (Ms * R * R)  # force scale: the force that deflects the apex by t
    d_target = delta_max / R
    f_stop = np.inf if f_max is None else f_max / (Ms * R * R)

    def stop(n_steps, d, F, peak_seen_at):
        if d >= d_target:
            return "delta_max"
        if abs(F) > f_stop:
            return "f_max"
        if d < -0.5 * d_target:
            return "delta_negative"
        return None

    fN, mm = Ms * R * R, 1e3 * R
    watch = None
    if modes is not None:
        from .cap_modes import OnsetTracker

        watch = ModeWatch(OnsetTracker(fe, modes))
    try:
        trace = trace_path(
            fe, measure, arc_scale(fe, geometry, fs), dm_step=d_target / points,
            load_scale=fs, stop=stop,
            describe=lambda d, F: f"delta = {d * mm:.4g} mm, F = {F * fN:.4g} N",
            step=step, max_step=max_step, min_step=min_step, tol=tol, max_steps=max_steps,
            on_step=watch)
    except SolverError as err:
        if load_radius > 0:
            raise
        raise SolverError(f"{err} (a point load kinks the pole of a thick shell: spread it "
                          "over a load radius of about the thickness, load_radius= or "
                          "--load-radius)") from None
    peaks, valleys, folds = ([(d * R, F * fN) for d, F in pts] for pts in trace.landmarks())
    r_s, z_s = meridians(fe, trace.y if keep_shapes else trace.y[:0])
    solve_s = time.perf_counter() - t_start
    meta = {"source": f"metacap_sim.laws.cap_load: axisymmetric {fe.kind}, apex load, deflection "
                      "control, pseudo-arclength continuation"}
    meta.update(geometry.to_metadata())
    meta.update(material.describe())
    meta.update({"model": fe.description, "rib_model": fe.rib_model, "mesh": fe.mesh,
                 "load_radius": f"{load_radius * 1e3:.6g} mm",
                 "solve_s": f"{solve_s:.3g}", "deflection_folds": str(len(folds))})
    return ApexPath(geometry=geometry, material=material, model=model, elements=fe.elements,
                    delta=trace.measure * R, force=trace.y[:, -1] * fN,
                    energy=trace.energy * Ms * R ** 3, r=r_s * R, z=z_s * R, peaks=peaks,
                    valleys=valleys, deflection_folds=folds,
                    initial_stiffness=Ms * R / trace.compliance0, load_radius=load_radius,
                    solve_s=solve_s, steps=trace.steps, stop_reason=trace.stop_reason,
                    metadata=meta, asymmetric_onset=watch.onset(R, fN) if watch else None)


class ModeWatch:
    """Checks the Fourier modes along an apex-load path (``on_step`` of the continuation)
    with a :class:`metacap_sim.laws.cap_modes.OnsetTracker`: the dead axial load adds nothing to
    S_n, so the tracker sees zero pressure; the force at the onset is interpolated between the
    bracketing steps like its deflection."""

    def __init__(self, tracker):
        self.tracker = tracker
        self.points = []
        self.found = None

    def __call__(self, q, force, delta):
        if self.found is None:
            self.points.append((delta, force))
            if self.tracker.check(q, 0.0, delta):
                self.found = self.tracker.onset

    def onset(self, length, force_unit):
        """``{"mode", "delta_m", "force_n"}`` of the first unstable mode, or None."""
        if self.found is None:
            return None
        n, delta, _ = self.found
        (d0, f0), (d1, f1) = self.points[-2:]
        t = (delta - d0) / (d1 - d0) if d1 != d0 else 1.0
        return {"mode": n, "delta_m": float(delta * length),
                "force_n": float((f0 + t * (f1 - f0)) * force_unit)}


def write_force_csv(path: ApexPath, filename, *, full_path=False):
    """Write the force law ``delta [mm],F [N]`` (default: the deflection-controlled push,
    delta strictly increasing; with ``full_path`` every point in arc-length order, delta not
    monotone where the path folds), with the geometry, material, model, mesh and the path's
    landmarks as ``# key: value`` lines."""
    idx = np.arange(path.delta.size) if full_path else path.control_indices()
    meta = {"name": "cap", **path.metadata}
    meta["table"] = ("apex-load equilibrium path in arc-length order" if full_path else
                     "deflection-controlled apex load" + (" (jumps at deflection folds)"
                                                          if path.folds else ""))
    if path.folds and not full_path:  # load_force_law takes it as its default
        meta["interpolation"] = "pchip"
    meta["initial_stiffness"] = f"{path.initial_stiffness:.6g} N/m"
    for key, pts in (("force_peaks", path.peaks), ("force_valleys", path.valleys),
                     ("deflection_fold_points", path.deflection_folds)):
        meta[key] = "; ".join(f"{d * 1e3:.6g} mm {f:.6g} N" for d, f in pts) or "none"
    lines = [f"# {k}: {v}" for k, v in meta.items()]
    lines.append("delta [mm],F [N]")
    lines += [f"{d * 1e3:.12g},{f:.12g}" for d, f in zip(path.delta[idx], path.force[idx])]
    with open(filename, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
