"""Which reading of the paper's Fig. 1c makes its statements true? (issue 22)

The paper gives the metacap's dimensions (R = 30 mm, phi = 57.85 deg, t/R = 0.075,
phi_o = 5 deg, phi_c = 8 deg, t_c/R = 0.133, N = 8 radial ribs, phi_r = 47.85 deg,
theta_r = 35 deg, t_r/R = 0.267) but not what some of them mean. Each reading below is one
choice of four, traced with the 3-D level (metacap_sim.laws.cap_3d: half a rib pitch, discrete
ribs, Q2/P1-disc, volume control with arc length, the tangent's negative eigenvalues in the four
parity classes at every point; incompressible neo-Hookean, mu = 0.36 MPa, kappa/mu = 1000; no
constant tuned). Where the half pitch meets a rib-alternating bifurcation (class SA: fields
symmetric about the rib's middle, AS: about the gap's), the reading is traced again on a full
pitch between the middles of two ribs (SA) or two gaps (AS), where that mode is in the traced
class, with branch switching (part ``full``); its class then counts for the statements:

- ``width``: theta_r is each rib's azimuthal width (35 deg of the 45 deg pitch) or the gap
  between two ribs (``gap``: ribs 10 deg wide);
- ``side``: ribs (and ring) on the ``convex`` side (the chamber's) or the ``concave`` one;
- ``span``: the radial ribs run from the ring to the clamp (``clamp``: phi in
  [Phi - phi_r, Phi]) or from the pole (``pole``: phi in [0, phi_r]);
- ``heights``: t_r and t_c are ``added`` to the shell or the ``total`` thickness there.

The paper's statements (Fig. 1d-f): the metacap is bistable, with a sharp pressure drop after
its peak and a negative valley; the thin plain cap (t/R = 0.075) is monostable; the thick one
(t/R = 0.15) has no fold; the metacap is monostable when t_c/R >= 0.2 or t_r/R <= 0.067 (here
checked at t_c/R = 0.25 and t_r/R = 0.05 on every reading that makes the metacap bistable).
Plain caps do not depend on the reading. The part ``convergence`` gives the plain thin cap's
first peak on three meshes (n_phi = 12, 24, 48) and its observed order, and kappa/mu = 1e4.

Part ``landing`` follows a full-pitch reading's volume-controlled inflation as the cap does:
along the stable path (no branch switching) until it first goes unstable at fixed volume (a
volume fold or a bifurcation), then down the unstable mode to the stable state at the same
volume (metacap_sim.laws.cap_3d.land: a local minimum of the strain energy at that volume),
then on from it (and back from it to where its branch goes unstable, for the valley and the
question whether a stable state at negative pressure exists), up to ``--max-jumps`` jumps.

Part ``valley`` asks whether the positive valley of the two readings nearest the paper's sharp
drop (``pole/gap/concave/total``, ``pole/width/concave/total``) is a property of the model or of
the coarse mesh: each is traced on half a pitch, as in part ``readings``, on the meshes
(n_phi, n_theta, shell_layers) = (10, 2, 1), (14, 3, 1), (20, 4, 1) and (14, 3, 2), up to 1.3 x
the volume of its valley at the stored coarse mesh. For each mesh it stores the first peak, the
valley (the lowest pressure after the peak among the points stable at fixed volume in class SS;
see :func:`valley_features`), the drop, the class and the cost; from the first three meshes the
observed orders of the peak and valley pressures (h = 1 / the elements from pole to edge as
built: 10, 13, 20) and their Richardson values (key ``valley_convergence``). A mesh written
``10x2x1h`` halves the continuation steps there (the step convergence at that mesh).

Run:  python benchmarks/metacap_reading.py [--parts readings,full,variants,plain,convergence,
      landing,zero,valley]
      [--n-phi 12 --n-theta 3] [--only NAMES] [--max-steps 200]
      [--valley-meshes 10x2x1,14x3x1,20x4x1,14x3x2]
      (results/metacap_reading.json; resumable: cases already in
      the JSON at the same mesh are kept)
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

from metacap_sim.laws.cap_3d import land, solve_cap_3d
from metacap_sim.errors import MetacapError
from metacap_sim.numerics import find_root
from metacap_sim.laws.shell_geometry import DEG, CapGeometry, NeoHookean

OUT = Path(__file__).parent / "results" / "metacap_reading.json"
R = 0.030
FACTORS = {"span": ("pole", "clamp"), "width": ("width", "gap"), "side": ("convex", "concave"),
           "heights": ("added", "total")}
MAX_STEPS = 200  # a path not at its end by then is stored as it is (stop_reason max_steps)
PAPER = {"t_c": 4e-3, "t_r": 8e-3, "theta_r": 35 * DEG, "phi_r": 47.85 * DEG}


def reading_geometry(span, width, side, heights, t_c=PAPER["t_c"], t_r=PAPER["t_r"]):
    """The metacap of one reading: a CapGeometry and the radial ribs' polar span [rad]."""
    base = CapGeometry.metacap()
    pitch = 2 * math.pi / base.ribs
    rib_width = PAPER["theta_r"] if width == "width" else pitch - PAPER["theta_r"]
    lift = base.thickness if heights == "total" else 0.0
    g = CapGeometry.metacap(rib_width=rib_width, ribs_outside=side == "convex",
                            ring_thickness=max(t_c - lift, 0.0),
                            rib_thickness=max(t_r - lift, 0.0))
    rib_span = (g.angle - PAPER["phi_r"], g.angle) if span == "clamp" else (0.0, PAPER["phi_r"])
    return g, rib_span


def summarise(path):
    """Class, extrema, energies and the path itself (SI) of a CapPath."""
    try:
        feats = path.law().features().to_dict()
    except MetacapError as err:
        feats = {"class": None, "error": str(err)}
    drop = None
    if path.peaks:
        after = path.p[path.dv > path.peaks[0][0]]
        if after.size:
            drop = float((path.peaks[0][1] - after.min()) / path.peaks[0][1])
    return {"class": feats.get("class"), "features": feats,
            "peaks": [{"dv_m3": v, "p_pa": p} for v, p in path.peaks],
            "valleys": [{"dv_m3": v, "p_pa": p} for v, p in path.valleys],
            "volume_folds": [{"dv_m3": v, "p_pa": p} for v, p in path.volume_folds],
            "drop_after_peak": drop, "steps": path.steps, "stop_reason": path.stop_reason,
            "solve_s": round(path.solve_s, 1), "mesh": path.metadata["mesh"],
            "dv_m3": [float(v) for v in path.dv], "p_pa": [float(p) for p in path.p],
            "energy_j": [float(e) for e in path.energy],
            "negative_eigenvalues": {c: [int(n) for n in v] for c, v in path.negative.items()},
            "bifurcations": path.bifurcations, "sector_deg": float(path.metadata["sector_deg"]),
            "start": path.metadata["sector_start"]}


FULL_START = {"SA": "rib", "AS": "gap"}  # the full pitch whose class SS holds the mode


def run(geometry, rib_span, mesh, max_steps=MAX_STEPS, **options):
    try:
        path = solve_cap_3d(geometry, NeoHookean(), rib_span=rib_span, max_steps=max_steps,
                            **mesh, **options)
    except MetacapError as err:
        return {"class": None, "error": str(err)}
    return summarise(path)


def load():
    return json.loads(OUT.read_text()) if OUT.exists() else {}


def save(res):
    """Write ``res`` merged into the stored results (cases of other runs of this script, run
    side by side on other readings, are kept)."""
    OUT.parent.mkdir(exist_ok=True)
    stored = load()
    for key, value in res.items():
        if isinstance(value, dict) and isinstance(stored.get(key), dict) \
                and key not in ("conditions", "statements"):
            stored[key].update(value)
            value.update(stored[key])  # in place: callers hold these dicts
        else:
            stored[key] = value
    for key in stored.keys() - res.keys():
        res[key] = stored[key]
    tmp = OUT.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(stored, indent=1))
    tmp.replace(OUT)


def _segment(path, kind):
    """A traced segment of a landing sequence, SI, with its counts."""
    return {"kind": kind, "dv_m3": [float(v) for v in path.dv],
            "p_pa": [float(p) for p in path.p], "energy_j": [float(e) for e in path.energy],
            "negative_eigenvalues": {c: [int(n) for n in v] for c, v in path.negative.items()},
            "stop_reason": path.stop_reason, "steps": path.steps,
            "solve_s": round(path.solve_s, 1)}


def _finite(x):
    return x if math.isfinite(x) else None


def landings(geometry, rib_span, mesh, sector, start, max_steps, max_jumps, store):
    """The quasi-static inflation of one reading with its jumps (see the module docstring),
    written into ``store`` (segments, jumps, and the summary) as it goes."""
    options = dict(stop_when_unstable=True, max_steps=max_steps, branch_switching=False)
    path = solve_cap_3d(geometry, NeoHookean(), rib_span=rib_span, sector=sector, start=start,
                        **mesh, **options)
    store.update(segments=[_segment(path, "inflation")], jumps=[])
    yield
    dv_max = 2.4 * geometry.cap_volume  # the paths' default range
    while (path.stop_reason in ("unstable", "volume_fold") and len(store["jumps"]) < max_jumps
           and path.dv.max() < dv_max):
        t0 = time.perf_counter()
        if path.stop_reason == "unstable":  # at the same volume, not back where it was
            found = land(path.model, path.state)
            far = [x for x in found if x.energy_drop_j > 1e-6 * abs(x.energy_j)]
        else:  # a stable branch's volume maximum: 1 % past it
            far = found = land(path.model, path.state, dv_m3=1.01 * float(path.dv.max()))
        jump = {"from_dv_m3": float(path.dv[-1]), "from_p_pa": float(path.p[-1]),
                "kind": "jump" if path.stop_reason == "unstable" else "past a volume maximum",
                "landing_s": round(time.perf_counter() - t0, 1),
                "sides": [{"p_pa": x.p_pa, "energy_drop_j": _finite(x.energy_drop_j),
                           "negative": x.negative, "iterations": x.iterations}
                          for x in found]}
        store["jumps"].append(jump)
        if not far:
            jump["landing"] = None  # every side came back to the path it left
            break
        x = far[0]
        jump.update(dv_m3=x.dv_m3, p_pa=x.p_pa, energy_drop_j=_finite(x.energy_drop_j),
                    negative=x.negative, mode_eigenvalue=x.mode_eigenvalue)
        yield
        back = solve_cap_3d(initial=x, direction=-1, dv_min=-0.25 * dv_max, **options)
        store["segments"].append(_segment(back, f"back from landing {len(store['jumps'])}"))
        yield
        path = solve_cap_3d(initial=x, direction=1, **options)
        store["segments"].append(_segment(path, f"on from landing {len(store['jumps'])}"))
        yield


def _mirror_pairs(X, alpha):
    """For each node, the node at its mirror image about the plane theta = alpha / 2 (the
    middle of the full pitch), and that reflection's matrix."""
    from scipy.spatial import cKDTree

    c, s = math.cos(alpha), math.sin(alpha)
    M = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, 1.0]])
    dist, j = cKDTree(X).query(X @ M.T)
    return j, M, float(dist.max())


def shape_descriptors(fe, q, mode=None):
    """Numbers that say what shape the displacement field u = x - X of the state q is (SI,
    on the model ``fe``): the largest displacement and where (polar angle, azimuth), the
    apex's axial displacement (the mid-surface node on the axis; > 0 outward), the volume
    change carried by the mid-surface faces of the inner (phi < Phi / 2) and the outer half
    of the cap (each face's own share of the dome volume, summed: they add up to dV), with
    the sums of its positive and negative parts, the share of |u|^2 that alternates from
    rib to rib (the part antisymmetric about the full pitch's middle plane: the Fourier
    modes n = N/2, 3 N/2, ... of the cap; the rest is the same at every rib), and, given
    ``mode`` (q of a mode), the cosine between u and that mode's displacement field."""
    from metacap_sim.laws.cap_3d import _face_basis

    m, g = fe.mesh_data, fe.g
    R, Phi = g.radius, g.angle
    X = m.X
    u = (fe.T @ q).reshape(-1, 3)
    mag = np.linalg.norm(u, axis=1)
    i = int(np.argmax(mag))
    Xc = X + np.array([0.0, 0.0, math.cos(Phi)])
    ph = np.arctan2(np.hypot(Xc[:, 0], Xc[:, 1]), Xc[:, 2])
    th = np.arctan2(Xc[:, 1], Xc[:, 0])
    apex = m.meridian[0]
    Nf, dNf, Wf = _face_basis()
    factor = 2 * math.pi / m.alpha / 3.0

    def face_volumes(x):
        xf = x[m.faces]
        xs = np.einsum("gk,fka->fga", Nf, xf)
        t1 = np.einsum("gk,fka->fga", dNf[:, :, 0], xf)
        t2 = np.einsum("gk,fka->fga", dNf[:, :, 1], xf)
        return -factor * np.einsum("g,fg->f", Wf, np.sum(xs * np.cross(t1, t2), axis=2))

    dvf = (face_volumes(X + u) - face_volumes(X)) * R ** 3
    inner = ph[m.faces[:, 4]] < Phi / 2
    j, M, mismatch = _mirror_pairs(X, m.alpha)
    alt = 0.5 * (u - u[j] @ M.T)
    out = {"max_displacement_m": float(mag[i] * R),
           "max_displacement_at_deg": {"phi": math.degrees(ph[i]), "theta": math.degrees(th[i])},
           "apex_uz_m": float(u[apex, 2] * R),
           "dv_faces_m3": float(dvf.sum()),
           "dv_inner_half_m3": float(dvf[inner].sum()),
           "dv_outer_half_m3": float(dvf[~inner].sum()),
           "dv_positive_inner_outer_m3": [float(dvf[inner & (dvf > 0)].sum()),
                                          float(dvf[~inner & (dvf > 0)].sum())],
           "dv_negative_inner_outer_m3": [float(dvf[inner & (dvf < 0)].sum()),
                                          float(dvf[~inner & (dvf < 0)].sum())],
           "rib_alternating_share": float(np.sum(alt ** 2) / max(np.sum(u ** 2), 1e-300)),
           "mirror_mismatch": mismatch,
           "cap_rise_m": float(g.rise), "thickness_m": float(g.thickness)}
    # the mid-surface's normal displacement along the meridians through the two ribs
    # (theta = 0, alpha) and the gap between them (theta = alpha / 2), every other node
    normal = Xc / np.linalg.norm(Xc, axis=1)[:, None]
    un = np.sum(u * normal, axis=1) * R
    mid = np.unique(m.faces.ravel())
    prof = {}
    for key, t0 in (("rib_0", 0.0), ("gap", m.alpha / 2), ("rib_1", m.alpha)):
        sel = mid[np.abs(th[mid] - t0) < 1e-9]
        sel = sel[np.argsort(ph[sel])]
        if sel.size:
            sel = np.concatenate([[apex], sel]) if ph[sel[0]] > 1e-9 else sel
            prof[key] = {"phi_deg": [round(math.degrees(ph[k]), 2) for k in sel[::2]],
                         "u_normal_mm": [round(float(un[k]) * 1e3, 4) for k in sel[::2]]}
    out["normal_displacement_profiles"] = prof
    # where the strain energy is: each element's (the same quadrature as the model's)
    from metacap_sim.laws.cap_3d import _hex_basis

    dNX, wd, Minv = (np.asarray(a) for a in fe._args)
    Pl = _hex_basis()[2]
    F = np.einsum("eka,egkb->egab", (X + u)[m.hexes], dNX)
    C = np.einsum("egka,egkb->egab", F, F)
    I1 = np.trace(C, axis1=2, axis2=3)
    I2 = 0.5 * (I1 ** 2 - np.sum(C * C, axis=(2, 3)))
    J = np.linalg.det(F)
    iso = np.sum(wd * np.asarray(fe.mat.solid_energy(I1, I2, J, 0.0, xp=np)), axis=1)
    Jb = np.einsum("ga,ea->eg", Pl,
                   np.einsum("eab,eb->ea", Minv, np.einsum("ga,eg->ea", Pl, wd * J)))
    ee = iso + 0.5 * fe.bulk_ratio * np.sum(wd * (Jb - 1.0) ** 2, axis=1)
    order = np.argsort(-ee)
    share = np.cumsum(ee[order]) / ee.sum()
    top = order[0]
    cen = X[m.hexes[top, 13]] + np.array([0.0, 0.0, math.cos(Phi)])
    lam = np.sqrt(np.clip(np.linalg.eigvalsh(C[top]), 0.0, None))
    out["strain_energy_elements"] = {
        "elements": int(ee.size), "share_largest_1_2_4": [float(share[k]) for k in (0, 1, 3)],
        "largest": {"kind": ["shell", "ring", "rib"][int(m.kinds[top])],
                    "phi_deg": math.degrees(math.acos(cen[2] / np.linalg.norm(cen))),
                    "theta_deg": math.degrees(math.atan2(cen[1], cen[0])),
                    "height_above_mid_surface_m": float((np.linalg.norm(cen) - 1.0) * R),
                    "min_gauss_point_J": float(J[top].min()),
                    "stretch_range": [float(lam.min()), float(lam.max())]}}
    if mode is not None:
        v = (fe.T @ mode).reshape(-1, 3)
        out["cosine_with_mode"] = float(np.sum(u * v) / np.sqrt(np.sum(u * u) * np.sum(v * v)))
        va = 0.5 * (v - v[j] @ M.T)
        out["mode_rib_alternating_share"] = float(np.sum(va ** 2) / np.sum(v ** 2))
    return out


def _minimum_at(fe, state, dv_m3):
    """The local minimum of the strain energy at the volume dV = ``dv_m3`` from the
    equilibrium ``state`` (moved onto that volume along grad V, then
    :func:`metacap_sim.laws.cap_3d.minimise_at_volume`), as a :class:`Landing` (sign 0, no
    energy drop). Not :func:`land` with ``dv_m3``: that decides from the unstable mode at the
    moved start, which is no equilibrium, so a stable state several 0.1 mL away comes out
    "unstable" and is kicked by 0.02 R along a spurious mode (non-finite energy)."""
    from metacap_sim.laws.cap_3d import (Landing, _pull_direction, minimise_at_volume,
                                         negative_eigenvalues)

    R, Ms = fe.g.radius, fe.mat.scale
    q0, V = state[:-1], fe.V0 + dv_m3 / R ** 3
    q0 = q0 + (V - fe.volume(q0)[0]) * _pull_direction(fe, q0)
    q, P, it = minimise_at_volume(fe, q0, V)
    return Landing(model=fe, state=np.concatenate([q, [P]]), dv_m3=float(dv_m3),
                   p_pa=float(P * Ms), energy_j=float(fe.energy(q, False)[0] * Ms * R ** 3),
                   energy_drop_j=math.nan, start_p_pa=float(state[-1] * Ms),
                   negative=negative_eigenvalues(fe, q, P), sign=0.0, mode_eigenvalue=math.nan,
                   iterations=it)


def zero_pressure_check(geometry, rib_span, mesh, sector, start, max_steps, on_steps=60):
    """The stable state at zero pressure of a reading's first landing branch, checked: the
    inflation to its first instability and the landing again, the landing's branch traced
    back (arc length) to dV = 0.3 mL, then the strain energy minimised at fixed volumes
    (:func:`land` with ``dv_m3``, each from the last minimum) on a secant in dV toward P = 0
    (|P| < 1 Pa); at that state its counts at fixed volume, its stability also under
    pressure control (P ~ 0, no volume constraint: the inertia of K in each class), its
    shape (:func:`shape_descriptors`, against the unstable mode the cap jumped along, and
    the same for the landing); then the branch traced on to smaller volume until it goes
    unstable (the suction that returns the cap), at most ``on_steps`` steps."""
    from metacap_sim.laws.cap_3d import _negative_pivots, unstable_mode

    options = dict(stop_when_unstable=True, branch_switching=False)
    dv_max = 2.4 * geometry.cap_volume
    walls, t0 = {}, time.perf_counter()
    path = solve_cap_3d(geometry, NeoHookean(), rib_span=rib_span, sector=sector, start=start,
                        max_steps=max_steps, **mesh, **options)
    walls["inflation_s"], t0 = round(time.perf_counter() - t0, 1), time.perf_counter()
    fe = path.model
    if path.stop_reason != "unstable":
        return {"error": f"the inflation did not go unstable (stop: {path.stop_reason})"}
    lam, mode = unstable_mode(fe, path.state[:-1], path.state[-1])
    found = land(fe, path.state)
    far = [x for x in found if x.energy_drop_j > 1e-6 * abs(x.energy_j)]
    walls["landing_s"], t0 = round(time.perf_counter() - t0, 1), time.perf_counter()
    if not far:
        return {"error": "no landing away from the path", "wall": walls}
    x = far[0]
    inflation = {"end_dv_m3": float(path.dv[-1]), "end_p_pa": float(path.p[-1]),
                 "end_energy_j": float(path.energy[-1]),
                 "peak": path.peaks[0] if path.peaks else None,
                 "jump_mode_eigenvalue": lam,
                 "negative_at_end": {c: int(v[-1]) for c, v in path.negative.items()}}
    landing = {"dv_m3": x.dv_m3, "p_pa": x.p_pa, "energy_j": x.energy_j,
               "energy_drop_j": x.energy_drop_j, "negative": x.negative,
               "shape": shape_descriptors(fe, x.state[:-1], mode)}
    back = solve_cap_3d(initial=x, direction=-1, max_steps=max_steps, dv_min=0.3e-6,
                        **options)
    walls["back_s"], t0 = round(time.perf_counter() - t0, 1), time.perf_counter()
    out = {"inflation": inflation, "landing": landing, "back": _segment(back, "back to 0.3 mL")}
    if back.stop_reason != "dv_min":
        out.update(error=f"the landing's branch did not reach 0.3 mL (stop: "
                         f"{back.stop_reason})", wall=walls)
        return out
    # secant in dV on P toward P = 0, minimising at each volume from the last minimum
    state, v1, p1 = back.state, float(back.dv[-1]), float(back.p[-1])
    v0, p0 = float(back.dv[-2]), float(back.p[-2])
    secant, z = [], None
    for _ in range(8):
        v = v1 - p1 * (v1 - v0) / (p1 - p0)
        z = _minimum_at(fe, state, v)
        secant.append({"dv_m3": z.dv_m3, "p_pa": z.p_pa, "energy_j": z.energy_j,
                       "negative": z.negative, "iterations": z.iterations})
        print("  secant", secant[-1], flush=True)
        state, (v0, p0), (v1, p1) = z.state, (v1, p1), (z.dv_m3, z.p_pa)
        if abs(z.p_pa) < 1.0:
            break
    walls["secant_s"], t0 = round(time.perf_counter() - t0, 1), time.perf_counter()
    q, P = z.state[:-1], z.state[-1]
    Ks, _ = fe.stiffness_classes(q, P)
    out.update(dv_m3=z.dv_m3, p_pa=z.p_pa, energy_j=z.energy_j,
               energy_over_jump_energy=z.energy_j / inflation["end_energy_j"],
               negative_fixed_volume=z.negative,
               negative_pressure_control={c: _negative_pivots(K)[0] for c, K in Ks.items()},
               shape=shape_descriptors(fe, q, mode), secant=secant)
    out["max_displacement_m"] = out["shape"]["max_displacement_m"]
    on = solve_cap_3d(initial=z, direction=-1, max_steps=on_steps, dv_min=-0.25 * dv_max,
                      **options)
    walls["on_s"] = round(time.perf_counter() - t0, 1)
    out.update(on_to_smaller_volume=_segment(on, "on from the zero-pressure state"),
               wall=walls)
    return out


def landing_summary(store):
    """Peak (the stable inflation's pressure maximum before the first jump), valley (the
    lowest pressure of the stable states after it), the stable states after it at zero
    pressure (linear between two stable points of one segment on either side of P = 0: dV,
    strain energy, and whether every class is stable there), and the class: bistable when
    one of them is snapped through (its dV beyond the first jump's), i.e. the cap stays
    snapped when the pressure is removed. A deformed zero-pressure state near the undeformed
    volume does not count (clamp/width/convex/added at 10 x 2: one folded ring element,
    see :func:`zero_pressure_check`); it is listed under ``zero_pressure_states``."""
    first_stable, later, zeros = [], [], []
    for seg in store.get("segments", []):
        n = seg["negative_eigenvalues"]
        ss = [k == 0 for k in n["SS"]]
        every = [all(n[c][i] == 0 for c in n) for i in range(len(ss))]
        v, p, e = seg["dv_m3"], seg["p_pa"], seg["energy_j"]
        if seg["kind"] == "inflation":
            first_stable += [p[i] for i in range(len(p)) if ss[i]]
            continue
        later += [(v[i], p[i]) for i in range(len(p)) if ss[i]]
        for i in range(len(p) - 1):
            if ss[i] and ss[i + 1] and p[i] * p[i + 1] <= 0 and p[i] != p[i + 1]:
                u = p[i] / (p[i] - p[i + 1])
                zeros.append({"segment": seg["kind"], "dv_m3": v[i] + u * (v[i + 1] - v[i]),
                              "energy_j": e[i] + u * (e[i + 1] - e[i]),
                              "all_classes_stable": every[i] and every[i + 1]})
    jumps = [j for j in store.get("jumps", []) if "p_pa" in j]
    out = {"peak_pa": max(first_stable) if first_stable else None,
           "valley": dict(zip(("dv_m3", "p_pa"), min(later, key=lambda t: t[1])))
           if later else None,
           "negative_pressure_stable_ss": any(p < 0 for _, p in later),
           "negative_pressure_positive_volume_stable_ss": any(p < 0 < v for v, p in later),
           "zero_pressure_states": zeros}
    snapped = [z for z in zeros if jumps and z["dv_m3"] > jumps[0]["from_dv_m3"]]
    out["class"] = ("bistable" if snapped else "monostable") if jumps else None
    return out


VALLEY_READINGS = ("pole/gap/concave/total", "pole/width/concave/total")
VALLEY_MESHES = ((10, 2, 1), (14, 3, 1), (20, 4, 1), (14, 3, 2))


def _lowest_after_peak(case):
    """The first pressure maximum of a stored path and the point of lowest pressure after it
    (the traced points with dV beyond the peak's and no negative eigenvalue in class SS:
    stable at fixed volume in the traced class), as (peak, index of that point) or None."""
    if not case.get("peaks") or "negative_eigenvalues" not in case:
        return None
    pk, ss = case["peaks"][0], case["negative_eigenvalues"]["SS"]
    after = [i for i, v in enumerate(case["dv_m3"]) if v > pk["dv_m3"] and ss[i] == 0]
    return (pk, min(after, key=lambda i: case["p_pa"][i])) if after else None


def valley_features(case):
    """Peak, valley and drop of a traced half-pitch path (a dict of :func:`summarise`).

    peak: the first pressure maximum (``peaks[0]``, cubic Hermite along the path);
    valley: the lowest pressure after it on the stable path: among the traced points with dV
    beyond the peak's and stable at fixed volume in class SS, the one of lowest P, refined to
    the path's interpolated pressure minimum (``valleys``) between its two neighbours when
    there is one (else the point itself); this is the "lowest P after the peak" of
    :func:`summarise` and of the notebook, restricted to the SS-stable points;
    first_valley: the same for the first local pressure minimum along the path after the
    peak (the bottom of the drop, before any volume fold further on);
    lowest_any_point: the lowest P of every traced point beyond the peak's dV, stable or not
    (exactly summarise's ``drop_after_peak`` definition); drop: (peak - valley) / peak."""
    found = _lowest_after_peak(case)
    if found is None:
        return {"peak": None, "valley": None}
    pk, low = found
    dv, p, ss = case["dv_m3"], case["p_pa"], case["negative_eigenvalues"]["SS"]

    def refined(i):
        near = [v for v in case.get("valleys", []) if 0 < i < len(dv) - 1
                and min(dv[i - 1], dv[i + 1]) <= v["dv_m3"] <= max(dv[i - 1], dv[i + 1])
                and v["p_pa"] <= p[i]]
        if near:
            v = min(near, key=lambda v: abs(v["dv_m3"] - dv[i]))
            return {"dv_m3": v["dv_m3"], "p_pa": v["p_pa"], "index": i, "refined": True}
        return {"dv_m3": dv[i], "p_pa": p[i], "index": i, "refined": False}

    first = next((i for i in range(1, len(p) - 1) if dv[i] > pk["dv_m3"] and ss[i] == 0
                  and p[i - 1] > p[i] <= p[i + 1]), None)
    anyp = [i for i in range(len(p)) if dv[i] > pk["dv_m3"]]
    k = min(anyp, key=lambda i: p[i])
    valley = refined(low)
    return {"peak": {"dv_m3": pk["dv_m3"], "p_pa": pk["p_pa"]}, "valley": valley,
            "first_valley": refined(first) if first is not None else None,
            "lowest_any_point": {"dv_m3": dv[k], "p_pa": p[k], "index": k,
                                 "ss_negative": int(ss[k])},
            "drop": (pk["p_pa"] - valley["p_pa"]) / pk["p_pa"]}


def _annotate(row):
    """Add to a stored row of part ``valley`` the negative eigenvalues of each class at its
    valley points, and ``valley_all_classes``: the lowest P after the peak among the traced
    points stable in every class (SS, AA, SA, AS; the point itself, or the refined valley
    when it is the same point), with the drop to it. Rows without a path are left alone."""
    if not row.get("peak") or "negative_eigenvalues" not in row:
        return row
    n = row["negative_eigenvalues"]
    for key in ("valley", "first_valley", "lowest_any_point"):
        if row.get(key):
            row[key]["negative"] = {c: int(v[row[key]["index"]]) for c, v in n.items()}
    dv, p = row["dv_m3"], row["p_pa"]
    every = [i for i in range(len(p)) if dv[i] > row["peak"]["dv_m3"]
             and all(v[i] == 0 for v in n.values())]
    if not every:
        row["valley_all_classes"] = None
        return row
    i = min(every, key=lambda i: p[i])
    same = [row[k] for k in ("valley", "first_valley") if row.get(k) and row[k]["index"] == i]
    low = dict(same[0]) if same else {"dv_m3": dv[i], "p_pa": p[i], "index": i,
                                       "refined": False}
    low["drop"] = (row["peak"]["p_pa"] - low["p_pa"]) / row["peak"]["p_pa"]
    row["valley_all_classes"] = low
    return row


def _richardson(h, f):
    """The three-point Richardson model f = f_inf + C h^p through (h_i, f_i), h decreasing:
    (p, f_inf, C), p the bracketed root (metacap_sim.numerics.find_root) of
    (f1 - f2) / (f2 - f3) = (h1^p - h2^p) / (h2^p - h3^p) (unequal ratios), or
    (None, None, reason) when the differences are not monotone (no order exists) or the
    order is outside (0.05, 12)."""
    (h1, h2, h3), (f1, f2, f3) = h, f
    if (f1 - f2) * (f2 - f3) <= 0:
        return None, None, "not monotone: the differences change sign"
    ratio = (f1 - f2) / (f2 - f3)

    def g(q):
        return (h1 ** q - h2 ** q) / (h2 ** q - h3 ** q) - ratio

    lo, hi = 0.05, 12.0
    if g(lo) * g(hi) > 0:
        return None, None, f"no order in ({lo}, {hi}): difference ratio {ratio:.3g}"
    q = float(find_root(g, lo, hi))
    c = (f2 - f3) / (h2 ** q - h3 ** q)
    return q, f3 - c * h3 ** q, c


def _built_n_phi(row):
    """The number of elements from pole to edge the mesh was built with (the mesher puts
    element edges at the ribs' and the ring's ends, so it can differ from the n_phi asked)."""
    found = re.search(r"\((\d+) in phi", row.get("mesh", ""))
    return int(found[1]) if found else row["n_phi"]


def _orders(trio):
    """The Richardson fits (:func:`_richardson`) of the peak, valley and first valley
    pressures on three meshes (rows of part ``valley``, coarse to fine)."""
    n_built = [_built_n_phi(r) for r in trio]
    h = [1.0 / n for n in n_built]
    out = {"meshes": [[r["n_phi"], r["n_theta"], r["shell_layers"]] for r in trio],
           "n_phi_built": n_built, "h_values": h}
    for key in ("peak", "valley", "first_valley"):
        f = [(r.get(key) or {}).get("p_pa") for r in trio]
        if any(v is None for v in f):
            continue
        q, f_inf, c = _richardson(h, f)
        out[key] = {"p_pa": f, "differences_pa": [f[0] - f[1], f[1] - f[2]],
                    "observed_order": q, "richardson_pa": f_inf}
        if q is None:
            out[key]["note"] = c
        else:
            out[key]["richardson_c_pa"] = c
    return out


def valley_convergence(rows):
    """Observed orders and Richardson values of the peak and the valley pressures from the
    meshes (10, 2, 1), (14, 3, 1), (20, 4, 1) of ``rows``, when all three are there; h = 1 /
    the number of elements from pole to edge as built (10, 13, 20 for these readings).
    Further one-layer meshes, finer than (20, 4, 1), give the same from each later three
    (``further_triples``), to see whether the orders settle."""
    by = {(r["n_phi"], r["n_theta"], r["shell_layers"]): r for r in rows
          if "error" not in r and r.get("valley") is not None}
    trio = [by.get(m) for m in VALLEY_MESHES[:3]]
    if any(r is None for r in trio):
        return None
    out = dict(_orders(trio), h="1 / (elements from pole to edge, as built); n_theta "
                                "refined with it, one element through the shell")
    v = out.get("valley", {})
    out["extrapolated_valley_positive"] = (None if v.get("richardson_pa") is None
                                           else v["richardson_pa"] > 0)
    out["finest_valley_positive"] = trio[2]["valley"]["p_pa"] > 0
    finer = sorted((r for r in by.values() if r["shell_layers"] == 1
                    and _built_n_phi(r) > _built_n_phi(trio[2])), key=_built_n_phi)
    chain = trio + finer
    if finer:
        out["further_triples"] = [_orders(chain[i:i + 3]) for i in range(1, len(chain) - 2)]
        out["finest_valley_positive"] = chain[-1]["valley"]["p_pa"] > 0
    return out


def statements(res):
    """Which of the paper's statements each reading makes true."""
    plain = res.get("plain", {})
    thin_ok = plain.get("thin", {}).get("class") == "monostable"
    thick = plain.get("thick", {})
    thick_ok = bool(thick) and not thick.get("volume_folds") and thick.get("class") is not None
    out = {}
    for name, case in res.get("readings", {}).items():
        full = res.get("readings_full_pitch", {}).get(name, {})
        if full.get("class") is not None:
            case = full  # the larger sector admits the rib-alternating branch
        valley = case["valleys"][0]["p_pa"] if case.get("valleys") else None
        drop = case.get("drop_after_peak") or 0
        jumps = res.get("landings", {}).get(name, {})
        if jumps.get("complete") and jumps.get("peak_pa"):
            case = jumps  # the inflation the cap follows, with its jumps
            valley = case["valley"]["p_pa"] if case.get("valley") else None
            drop = 0 if valley is None else (case["peak_pa"] - valley) / case["peak_pa"]
        var = res.get("variants", {}).get(name, {})
        out[name] = {
            "metacap_bistable": case.get("class") == "bistable",
            "negative_valley": valley is not None and valley < 0,
            "sharp_drop": drop > 0.5,
            "thin_monostable": thin_ok, "thick_no_fold": thick_ok,
            "tc_0.25_monostable": var.get("tc_0.25", {}).get("class") in ("monostable",
                                                                          "softening",
                                                                          "monotone")
            if var else None,
            "tr_0.05_monostable": var.get("tr_0.05", {}).get("class") in ("monostable",
                                                                          "softening",
                                                                          "monotone")
            if var else None}
    return out


def valley_part(res, args):
    """Part ``valley``: each chosen reading traced on half a pitch (the options of part
    ``readings``) on the meshes of ``--valley-meshes``, up to 1.3 x the volume of its lowest
    stable point after the peak at the stored coarse mesh, ``points`` scaled with that range
    so that the largest step in dV is the readings' one; saved after each mesh."""
    names = args.only.split(",") if args.only else list(VALLEY_READINGS)
    specs = []
    for s in filter(None, args.valley_meshes.split(",")):
        n_phi, n_theta, rest = s.split("x")
        half = rest.endswith("h")  # steps halved: the step convergence at that mesh
        specs.append((int(n_phi), int(n_theta), int(rest.rstrip("h")), half))
    store = res.setdefault("valley_convergence", {})
    for name in names:
        coarse = res.get("readings", {}).get(name, {})
        found = _lowest_after_peak(coarse)
        if found is None:
            print(name, "no stored half-pitch path with a peak and a valley", flush=True)
            continue
        g, span = reading_geometry(*name.split("/"))
        dv_max = 1.3 * coarse["dv_m3"][found[1]]
        points = 40 * dv_max / (2.4 * g.cap_volume)
        entry = store.setdefault(name, {})
        if entry.get("dv_max_m3") != dv_max:
            entry.clear()
        entry.update(dv_max_m3=dv_max, points=points, max_steps=args.max_steps,
                     coarse_reading={"mesh": coarse.get("mesh"),
                                     "valley": valley_features(coarse)["valley"]},
                     definition=valley_features.__doc__.split("\n\n")[1].strip())
        rows = entry.setdefault("meshes", [])
        for r in rows:
            _annotate(r)
        entry["convergence"] = valley_convergence([r for r in rows if r["step_factor"] == 1.0])
        for n_phi, n_theta, layers, half in specs:
            key = dict(n_phi=n_phi, n_theta=n_theta, shell_layers=layers,
                       step_factor=0.5 if half else 1.0)
            if any(all(r.get(k) == v for k, v in key.items()) and "error" not in r
                   for r in rows):
                continue
            step = dict(step=0.025, max_step=0.25, points=2 * points) if half else \
                dict(points=points)
            t0 = time.perf_counter()
            case = run(g, span, {"n_phi": n_phi, "n_theta": n_theta, "shell_layers": layers},
                       max_steps=args.max_steps, dv_max=dv_max, **step)
            row = dict(key, wall_s=round(time.perf_counter() - t0, 1))
            if "error" in case:
                row["error"] = case["error"]
            else:
                row.update(valley_features(case))
                row.update({k: case[k] for k in ("class", "stop_reason", "steps", "solve_s",
                                                 "mesh", "peaks", "valleys", "volume_folds",
                                                 "bifurcations", "dv_m3", "p_pa",
                                                 "negative_eigenvalues")})
                _annotate(row)
            rows[:] = [r for r in rows if not all(r.get(k) == v for k, v in key.items())]
            rows.append(row)
            entry["convergence"] = valley_convergence([r for r in rows
                                                       if r["step_factor"] == 1.0])
            save(res)
            pk, va = row.get("peak") or {}, row.get("valley") or {}
            print(name, key, row.get("mesh"), row.get("class"), row.get("stop_reason"),
                  row.get("steps"), "peak", pk.get("p_pa"), pk.get("dv_m3"), "valley",
                  va.get("p_pa"), va.get("dv_m3"), "drop", row.get("drop"),
                  "solve_s", row.get("solve_s"), row.get("error", ""), flush=True)
        if entry.get("convergence"):
            print(name, "convergence", entry["convergence"], flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default="plain,readings,full,variants,convergence")
    ap.add_argument("--n-phi", type=int, default=12)
    ap.add_argument("--n-theta", type=int, default=3)
    ap.add_argument("--only", default=None, help="comma-separated reading names")
    ap.add_argument("--max-steps", type=int, default=MAX_STEPS,
                    help="continuation steps of a full-pitch path (a point costs twice the half "
                         "pitch's)")
    ap.add_argument("--max-jumps", type=int, default=3, help="jumps of a landing sequence")
    ap.add_argument("--verbose", action="store_true", help="every continuation step")
    ap.add_argument("--valley-meshes", default=",".join("x".join(map(str, m))
                                                        for m in VALLEY_MESHES),
                    help="part valley: n_phi x n_theta x shell_layers, comma-separated; a "
                         "trailing h halves the continuation steps (e.g. 10x2x1h)")
    args = ap.parse_args(argv)
    if args.verbose:
        import logging

        logging.basicConfig(level=logging.DEBUG, format="%(asctime)s %(message)s")
        for name in ("jax", "absl", "matplotlib"):
            logging.getLogger(name).setLevel(logging.WARNING)
    parts = args.parts.split(",")
    mesh = {"n_phi": args.n_phi, "n_theta": args.n_theta}
    res = load()
    if set(parts) - {"valley"}:  # (part valley sets its meshes itself)
        res["conditions"] = {"material": "incompressible neo-Hookean, mu = 0.36 MPa",
                             "bulk_ratio": 1000.0, "mesh": mesh,
                             "sector": "half a rib pitch (readings); a full pitch from a rib's "
                                       "or a gap's middle (readings_full_pitch)",
                             "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
    if "plain" in parts:
        plain = res.setdefault("plain", {})
        for name, tR in (("thin", 0.075), ("thick", 0.15)):
            if name not in plain:
                plain[name] = run(CapGeometry.plain(thickness=tR * R), None,
                                  {"n_phi": 2 * args.n_phi, "n_theta": 1})
                save(res)
                print(name, plain[name]["class"], plain[name].get("peaks"), flush=True)
    names = ["/".join(c) for c in itertools.product(*FACTORS.values())]
    if args.only:
        names = [n for n in names if n in args.only.split(",")]
    if "readings" in parts:
        readings = res.setdefault("readings", {})
        for name in names:
            done = readings.get(name, {})
            if (done.get("mesh_options") == mesh and "error" not in done
                    and "negative_eigenvalues" in done):
                continue
            g, span = reading_geometry(*name.split("/"))
            t0 = time.perf_counter()
            readings[name] = dict(run(g, span, mesh), mesh_options=mesh,
                                  wall_s=round(time.perf_counter() - t0, 1))
            save(res)
            c = readings[name]
            print(name, c["class"], c.get("peaks", [])[:1], c.get("valleys", [])[:1],
                  c.get("wall_s"), flush=True)
    if "full" in parts:
        full = res.setdefault("readings_full_pitch", {})
        for name in names:
            half = res.get("readings", {}).get(name, {})
            kinds = [b["class"] for b in half.get("bifurcations", [])
                     if b["class"] in FULL_START and b["change"] > 0]
            if not kinds or ("error" not in full.get(name, {"error": 1})
                             and full[name].get("mesh_options") == mesh):
                continue
            g, span = reading_geometry(*name.split("/"))
            start = FULL_START[kinds[0]]  # the first rib-alternating mode to go unstable
            t0 = time.perf_counter()
            full[name] = dict(run(g, span, mesh, max_steps=args.max_steps,
                                  sector=2 * math.pi / g.ribs, start=start),
                              mesh_options=mesh, max_steps=args.max_steps,
                              wall_s=round(time.perf_counter() - t0, 1))
            save(res)
            c = full[name]
            print(name, "full pitch from a", start, c["class"], c.get("peaks", [])[:1],
                  c.get("valleys", [])[:1], c.get("wall_s"), flush=True)
    if "variants" in parts:
        variants = res.setdefault("variants", {})
        for name in names:
            if res.get("readings", {}).get(name, {}).get("class") != "bistable":
                continue
            var = variants.setdefault(name, {})
            for key, change in (("tc_0.25", {"t_c": 0.25 * R}), ("tr_0.05", {"t_r": 0.05 * R})):
                if key in var:
                    continue
                g, span = reading_geometry(*name.split("/"), **change)
                var[key] = run(g, span, mesh)
                save(res)
                print(name, key, var[key]["class"], flush=True)
    if "convergence" in parts and "convergence" not in res:
        g = CapGeometry.plain(thickness=0.075 * R)
        rows = []
        for n in (12, 24, 48):
            p = solve_cap_3d(g, n_phi=n, n_theta=1, stop_after_first_peak=True)
            rows.append({"n_phi": n, "peak_pa": p.peaks[0][1], "peak_dv_m3": p.peaks[0][0],
                         "solve_s": round(p.solve_s, 1)})
            print(rows[-1], flush=True)
        pk = [r["peak_pa"] for r in rows]
        order = math.log2(abs(pk[1] - pk[0]) / abs(pk[2] - pk[1]))
        stiff = solve_cap_3d(g, n_phi=24, n_theta=1, bulk_ratio=1e4, stop_after_first_peak=True)
        res["convergence"] = {"case": "plain cap t/R = 0.075, first peak", "meshes": rows,
                              "observed_order": order,
                              "richardson_pa": pk[2] + (pk[2] - pk[1]) / (2 ** order - 1),
                              "bulk_ratio_1e4_n_phi_24_pa": stiff.peaks[0][1]}
        save(res)
        print(res["convergence"], flush=True)
    if "zero" in parts:
        for name in names:
            store = res.get("landings", {}).get(name, {})
            if not store.get("segments") or not landing_summary(store)["zero_pressure_states"]:
                continue
            key = ("zero_pressure_check" if mesh == store.get("mesh_options")
                   else f"zero_pressure_check_n_phi_{args.n_phi}_n_theta_{args.n_theta}")
            if store.get(key) and "error" not in store[key]:
                continue
            g, span = reading_geometry(*name.split("/"))
            t0 = time.perf_counter()
            store[key] = dict(
                zero_pressure_check(g, span, mesh, 2 * math.pi / g.ribs, store["start"],
                                    args.max_steps), mesh_options=mesh,
                wall_s=round(time.perf_counter() - t0, 1))
            save(res)
            print(name, key, {k: v for k, v in store[key].items()
                              if k not in ("on_to_smaller_volume", "back")}, flush=True)
    if "landing" in parts:
        done = res.setdefault("landings", {})
        for name in names:
            full = res.get("readings_full_pitch", {}).get(name)
            prev = done.get(name, {})
            if not full or "error" in full or (prev.get("complete")
                                               and prev.get("mesh_options") == mesh):
                continue
            g, span = reading_geometry(*name.split("/"))
            t0 = time.perf_counter()
            store = done[name] = {"mesh_options": mesh, "start": full["start"],
                                  "max_steps": args.max_steps}
            for _ in landings(g, span, mesh, 2 * math.pi / g.ribs, full["start"],
                              args.max_steps, args.max_jumps, store):
                store.update(landing_summary(store), wall_s=round(time.perf_counter() - t0, 1))
                save(res)
                print(name, [(j.get("dv_m3"), j.get("p_pa")) for j in store["jumps"]],
                      store["peak_pa"], store["valley"], store["wall_s"], flush=True)
            store.update(landing_summary(store), complete=True,
                         wall_s=round(time.perf_counter() - t0, 1))
            save(res)
    if "valley" in parts:
        valley_part(res, args)
    res["statements"] = statements(res)
    save(res)
    for name, st in res["statements"].items():
        print(name, {k: v for k, v in st.items() if v is not None})
    return 0


if __name__ == "__main__":
    sys.exit(main())
