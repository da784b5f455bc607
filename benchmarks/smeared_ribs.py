"""Does the 3-D level with many narrow ribs approach the shell level's smeared rib layer?

The project's issue asks for agreement where the cap levels overlap, among others "the
smeared-rib limit (ribs narrow and many) approaching the layer model". This script checks it.
The shell level (metacap_sim.laws.shell, ``rib_model="layer"``, the default) smears N radial
ribs of area fraction f into a bonded meridional layer in uniaxial stress; its result depends on
f and the rib height, not on N. The 3-D level (metacap_sim.laws.cap_3d.solve_cap_3d, half a rib
pitch, discrete ribs, Q2/P1-disc hexahedra) meshes the ribs as they are. At fixed f the ribs get
narrower as N grows, so the 3-D path should tend to a limit; the question is whether that limit
is the layer model.

Geometry (SI, CapGeometry; incompressible neo-Hookean, mu = 0.36 MPa, kappa/mu = 1000):

- the paper's thin cap, the CapGeometry defaults: R = 30 mm, Phi = 57.85 deg, t = 2.25 mm
  (t/R = 0.075), clamped at its edge; NO ring (t_c = 0);
- N = 8, 16, 32, 64, 128 radial ribs, each f = 0.25 of the pitch wide (theta_r = f 2 pi / N, area
  fraction N theta_r / (2 pi) = f at every polar angle), over the whole meridian
  (phi_r = Phi: from the pole to the clamp; both levels then have the ribs everywhere, so the
  rib span is the same by construction, and the smeared section is uniform along the meridian);
- rib height added on the convex side (the chamber's, ``ribs_outside=True``; both levels take
  the side from the same field) t_r = t = 2.25 mm: the total section is h/R = 0.15 where the
  ribs are, the paper's thick cap, where the shell level is still in its range (within about
  5-8 % of the solid level on plain caps, see metacap_sim.laws.shell), and the rib is a real
  stiffener (its meridional bending stiffness about the base mid-surface is 7 x the shell's),
  so that the ribs change the path by much more than the levels' own difference;
- the plain cap (no ribs) as the baseline: the level difference that is not due to the ribs.

Mesh: the 3-D level first on n_phi = 10 elements pole to edge, n_theta = 4 across the half
pitch, one element through the shell and one up the rib (the sector mesh makes the rib's
elements about 2 t tall, so t_r = t is one element; this cannot be refined from outside).
The sector mesh places an element edge at the rib's edge and puts round(n_theta f) elements
on the half rib and the rest on the half gap, so with f = 0.25 and n_theta = 4 or 8 every
azimuthal element is the same width and a rib covers whole elements (1 or 2 across the half
rib). The mesh does not depend on N (only the sector angle pi/N does), so each N costs the
same. Then 20 x 4, 40 x 4 and 10 x 8 (n_phi x n_theta) for the mesh's share of the
differences. The plain cap is meshed on the sector of N = 8 (``plain``: 22.5 deg, the same
base-shell mesh) and of N = 64 (``plain64``: the sector does not matter for it).
The shell level: 120 segments (converged to well under 1 %). ``stability=False`` (no eigenvalue
counts): this compares paths, not classes.

Range: each path runs to a few steps past its first pressure maximum (``stop_after_first_peak``;
at most dV = DV_MAX = 6 mL). Compared, as (3-D - layer) / layer: the first peak's pressure and
volume, and P at 25, 50, 75 and 100 % of the layer model's first-peak volume (the same volumes
for every N; for the plain cap, fractions of the plain shell path's peak volume).

Results: results/smeared_ribs.json (conditions; the layer and plain shell paths; per case the
numbers, the path, the wall time; written after every case, and a rerun keeps the cases already
stored at the same mesh) and results/smeared_ribs.png (P against dV of the layer model and the
3-D caps; the relative difference of the peak against 1/N).

Measured (22 Dec 2026, one core): the layer model's first peak 7.822 kPa at 1.613 mL (7.848 /
7.822 / 7.810 kPa at 60 / 120 / 240 segments), the plain shell's 12.399 kPa at 3.857 mL. The
3-D first peak relative to the layer model, N = 8 / 16 / 32 / 64 / 128:
+12.8 / +7.4 / +6.6 / +6.1 / +5.9 % at 10 x 4, +10.9 / +6.2 / +5.4 / +5.0 / +4.8 % at 20 x 4,
+9.6 / +5.3 / +4.6 / +4.2 % at 40 x 4 (N <= 64); n_theta = 8 changes it by < 0.06 %.
The plain cap, 3-D against the shell: -10.2 / -7.3 / -6.5 % at n_phi = 10 / 20 / 40 (second
order, Richardson -6.3 %: the shell level is stiff there). P at 25, 50, 75 % of the layer
model's peak volume: within -1.7 ... +0.4 % of the layer model for every N and mesh; at 100 %,
+3.9 ... +5.3 % (the layer path bends over before its peak, the 3-D paths rise nearly straight
to a sharp peak and turn back in volume at once: a volume fold 0.001-0.01 mL past the peak;
the layer path has no fold there).
The difference falls with N (about like 1/N beyond N = 16) and with n_phi, but the ribbed
peak converges slowly in n_phi (observed order 0.36-0.56 from 10 / 20 / 40, 2 for the
plain cap), so the limit is not settled at these meshes: the data neither show the 3-D peak
reaching the layer model's nor rule it out (at the finest mesh it stays 4.2 % above it at
N = 64 and still falls with n_phi). The ribs' own effect differs more than the peaks do: the
ribbed peak over the plain cap's is 0.631 on the shell level, 0.703 on the 3-D level
(40 x 4, N = 64), as the plain cap's level difference has the other sign.

Run:  python benchmarks/smeared_ribs.py [--cases 8,plain,16,32,64,128,plain64]
      [--n-phi 10 --n-theta 4]
      [--max-steps 300] [--trial] [--plot-only]
      (``--trial``: one short run of the first case, printed and not stored)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from metacap_sim.laws.cap_3d import solve_cap_3d
from metacap_sim.laws.shell import solve_cap
from metacap_sim.laws.shell_geometry import CapGeometry, NeoHookean

OUT = Path(__file__).parent / "results" / "smeared_ribs.json"
PNG = OUT.with_suffix(".png")
F = 0.25  # rib area fraction
DV_MAX = 6e-6  # [m^3]: the 3-D paths stop here at the latest
DV_STEP = 0.08e-6  # [m^3]: largest volume between two 3-D path points (``points``)
SHELL_ELEMENTS = 120
FRACTIONS = (0.25, 0.5, 0.75, 1.0)  # of the layer model's first-peak volume
BULK_RATIO = 1000.0


def geometry(n_ribs):
    """The thin cap with n_ribs ribs of area fraction F over the whole meridian (0: plain)."""
    base = CapGeometry()
    if not n_ribs:
        return CapGeometry.plain(radius=base.radius, angle=base.angle,
                                 thickness=base.thickness)
    return CapGeometry.metacap(ring_thickness=0.0, ribs=n_ribs,
                               rib_width=F * 2 * math.pi / n_ribs,
                               rib_thickness=base.thickness, rib_angle=base.angle,
                               ribs_outside=True)


def first_peak(path):
    return {"dv_ml": path.peaks[0][0] * 1e6, "p_kpa": path.peaks[0][1] / 1e3} \
        if path.peaks else None


def pressures_at(path, volumes):
    """P [kPa] at the given volumes [m^3] on what a volume-controlled inflation visits (the
    points whose dV exceeds all the earlier ones), linear between the points (None beyond the
    traced range)."""
    dv, p = np.asarray(path["dv_m3"]), np.asarray(path["p_pa"])
    keep = np.ones(dv.size, bool)
    keep[1:] = dv[1:] > np.maximum.accumulate(dv)[:-1]
    dv, p = dv[keep], p[keep]
    return [float(np.interp(v, dv, p) / 1e3) if dv[0] <= v <= dv[-1] else None
            for v in volumes]


def as_record(path, wall_s):
    """The numbers and the path (SI) of a CapPath."""
    return {"first_peak": first_peak(path),
            "peaks": [{"dv_ml": v * 1e6, "p_kpa": p / 1e3} for v, p in path.peaks],
            "valleys": [{"dv_ml": v * 1e6, "p_kpa": p / 1e3} for v, p in path.valleys],
            "volume_folds": [{"dv_ml": v * 1e6, "p_kpa": p / 1e3}
                             for v, p in path.volume_folds],
            "steps": path.steps, "stop_reason": path.stop_reason, "mesh": path.metadata["mesh"],
            "wall_s": round(wall_s, 1),
            "dv_m3": [float(v) for v in path.dv], "p_pa": [float(p) for p in path.p]}


def rel(a, b):
    return None if a is None or b is None else (a - b) / b


def compare(case, ref):
    """Relative differences (case - ref) / ref of the first peak and of P at the fixed
    volumes, the fractions FRACTIONS of ref's first-peak volume."""
    volumes = [x * ref["first_peak"]["dv_ml"] * 1e-6 for x in FRACTIONS]
    pc, pr = pressures_at(case, volumes), pressures_at(ref, volumes)
    out = {"fixed_volumes_ml": [v * 1e6 for v in volumes], "p_kpa": pc, "p_ref_kpa": pr,
           "p_rel": [rel(a, b) for a, b in zip(pc, pr)]}
    if case["first_peak"] and ref["first_peak"]:
        out["peak_p_rel"] = rel(case["first_peak"]["p_kpa"], ref["first_peak"]["p_kpa"])
        out["peak_dv_rel"] = rel(case["first_peak"]["dv_ml"], ref["first_peak"]["dv_ml"])
    return out


def load():
    return json.loads(OUT.read_text()) if OUT.exists() else {}


def save(res):
    """Write res (without meshes that hold no case yet) to OUT, atomically."""
    res["meshes"] = {m: st for m, st in res.get("meshes", {}).items() if st["cases"]}
    OUT.parent.mkdir(exist_ok=True)
    tmp = OUT.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(OUT)


def shell_path(n_ribs):
    g = geometry(n_ribs)
    t0 = time.perf_counter()
    path = solve_cap(g, NeoHookean(), elements=SHELL_ELEMENTS, dv_max=DV_MAX)
    return as_record(path, time.perf_counter() - t0)


def cube_path(n_ribs, mesh, max_steps, plain_sector=8):
    g = geometry(n_ribs)
    sector = math.pi / plain_sector if not n_ribs else None  # plain: on a half pitch
    t0 = time.perf_counter()
    path = solve_cap_3d(g, NeoHookean(), **mesh, sector=sector, bulk_ratio=BULK_RATIO,
                        dv_max=DV_MAX, stop_after_first_peak=True, max_steps=max_steps,
                        points=int(round(DV_MAX / DV_STEP)), stability=False)
    rec = as_record(path, time.perf_counter() - t0)
    fe = path.model
    rec.update(nodes=int(fe.mesh_data.X.shape[0]), unknowns=int(fe.q0.size),
               sector_deg=math.degrees(fe.mesh_data.alpha))
    return rec


def summarise(res):
    """Per mesh and N: the first peak's relative differences (3-D vs layer) and, to take out
    the level difference that is not due to the ribs, the ribs' own effect on each level:
    the ribbed peak over the plain cap's on the same level and 3-D mesh."""
    shell = res["shell"]
    lay, plain = shell["layer"]["first_peak"], shell["plain"]["first_peak"]
    out = {"shell_peak_over_plain": {"p": lay["p_kpa"] / plain["p_kpa"],
                                     "dv": lay["dv_ml"] / plain["dv_ml"]}}
    for mesh, store in res.get("meshes", {}).items():
        cases, rows = store["cases"], {}
        base = cases.get("plain", {}).get("first_peak")
        for name, c in cases.items():
            if not c.get("first_peak"):
                continue
            row = {"peak_kpa": c["first_peak"]["p_kpa"], "peak_ml": c["first_peak"]["dv_ml"],
                   "wall_s": c["wall_s"]}
            if "vs_layer" in c:
                v = c["vs_layer"]
                row.update(peak_p_rel=v.get("peak_p_rel"), peak_dv_rel=v.get("peak_dv_rel"),
                           p_rel_at_fixed_volumes=v["p_rel"])
                if base:
                    row["peak_over_plain"] = {"p": row["peak_kpa"] / base["p_kpa"],
                                              "dv": row["peak_ml"] / base["dv_ml"]}
                    row["peak_over_plain_rel_to_shell"] = {
                        k: row["peak_over_plain"][k] / out["shell_peak_over_plain"][k] - 1
                        for k in ("p", "dv")}
            else:
                v = c["vs_shell"]
                row.update(peak_p_rel=v.get("peak_p_rel"), peak_dv_rel=v.get("peak_dv_rel"),
                           p_rel_at_fixed_volumes=v["p_rel"])
            rows[name] = row
        out[mesh] = rows
    return out


def plot(res):
    """Left: P against dV of the shell paths and of the 3-D paths on the first and the last
    stored mesh (solid and dashed). Right: the first peak's pressure (solid) and volume
    (dashed) relative to the layer model against 1/N on every stored mesh, and the plain
    cap's peak pressure relative to the shell level's on the same mesh (dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5.2))
    lay, plain = res["shell"]["layer"], res["shell"]["plain"]
    ax.plot(np.array(lay["dv_m3"]) * 1e6, np.array(lay["p_pa"]) / 1e3, "k-", lw=2.4,
            label=f"shell, layer model (f = {F:g}, any N)")
    ax.plot(np.array(plain["dv_m3"]) * 1e6, np.array(plain["p_pa"]) / 1e3, "k--", lw=1.2,
            label="shell, plain cap")
    ns = (8, 16, 32, 64, 128)
    colours = dict(zip(ns, plt.cm.viridis(np.linspace(0, 0.9, len(ns)))))
    meshes = list(res.get("meshes", {}).items())
    shown = meshes[:1] + meshes[-1:] if len(meshes) > 1 else meshes
    for k, (mesh, store) in enumerate(shown):
        ls = "-" if k == 0 else "--"
        cases = store["cases"]
        for n, colour in colours.items():
            c = cases.get(str(n))
            if c and "dv_m3" in c:
                ax.plot(np.array(c["dv_m3"]) * 1e6, np.array(c["p_pa"]) / 1e3, ls, marker=".",
                        ms=3, lw=1, color=colour, label=f"3-D {mesh}, N = {n}")
        c = cases.get("plain")
        if c and "dv_m3" in c:
            ax.plot(np.array(c["dv_m3"]) * 1e6, np.array(c["p_pa"]) / 1e3, ls, marker=".",
                    ms=3, lw=1, color="grey", label=f"3-D {mesh}, plain cap")
    inset = ax.inset_axes([0.60, 0.06, 0.38, 0.42])  # the ribbed caps' peaks
    for line in ax.get_lines():
        inset.plot(*line.get_data(), line.get_linestyle(), marker=line.get_marker(), ms=3,
                   lw=line.get_linewidth(), color=line.get_color())
    inset.set_xlim(1.3, 1.85)
    inset.set_ylim(6.5, 9.0)
    inset.tick_params(labelsize=7)
    for k, (mesh, store) in enumerate(meshes):
        cases, colour = store["cases"], f"C{k}"
        xs, ps, vs = [], [], []
        for n in ns:
            c = cases.get(str(n), {})
            if c.get("vs_layer", {}).get("peak_p_rel") is not None:
                xs.append(1.0 / n)
                ps.append(100 * c["vs_layer"]["peak_p_rel"])
                vs.append(100 * c["vs_layer"]["peak_dv_rel"])
        if xs:
            bx.plot(xs, ps, "-o", color=colour, label=f"{mesh}: peak P, 3-D vs layer")
            bx.plot(xs, vs, "--s", color=colour, mfc="none", ms=5,
                    label=f"{mesh}: peak dV, 3-D vs layer")
        base = cases.get("plain", {}).get("vs_shell", {})
        if base.get("peak_p_rel") is not None:
            bx.axhline(100 * base["peak_p_rel"], color=colour, ls=":", lw=1.2,
                       label=f"{mesh}: plain cap peak P, 3-D vs shell")
    ax.set_xlim(0, 4.5)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("dV [mL]")
    ax.set_ylabel("P [kPa]")
    ax.set_title(f"thin cap (t/R = 0.075), N ribs of area fraction {F:g}, t_r = t, convex side",
                 fontsize=10)
    ax.legend(fontsize=6.5, ncol=2, loc="upper left")
    bx.axhline(0, color="k", lw=0.5)
    bx.set_xlim(left=0)
    bx.set_xlabel("1 / N")
    bx.set_ylabel("relative difference of the first peak [%]")
    bx.set_title("3-D (mesh n_phi x n_theta x shell layers) against the shell level",
                 fontsize=10)
    bx.legend(fontsize=6.5, ncol=2)
    fig.tight_layout()
    fig.savefig(PNG, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="8,plain,16,32,64,128,plain64")
    ap.add_argument("--n-phi", type=int, default=10)
    ap.add_argument("--n-theta", type=int, default=4)
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--trial", action="store_true")
    ap.add_argument("--plot-only", action="store_true")
    args = ap.parse_args(argv)
    res = load()
    if args.plot_only:
        print(json.dumps(summarise(res), indent=1))
        plot(res)
        return
    mesh = {"n_phi": args.n_phi, "n_theta": args.n_theta, "shell_layers": 1}
    mesh_name = f"{args.n_phi}x{args.n_theta}x1"
    cases = [c for c in args.cases.split(",") if c]
    if args.trial:
        n = 0 if cases[0].startswith("plain") else int(cases[0])
        rec = cube_path(n, mesh, args.max_steps)
        print({k: v for k, v in rec.items() if k not in ("dv_m3", "p_pa")}, flush=True)
        return
    g = geometry(8)
    mat = NeoHookean()
    res["conditions"] = {
        "material": f"{mat.name}, mu = {mat.shear_modulus:g} Pa; 3-D kappa/mu = {BULK_RATIO:g}",
        "geometry": {k: v for k, v in g.to_metadata().items() if k not in ("ribs", "rib_width",
                                                                            "ratios")},
        "ribs": f"area fraction f = {F:g} (rib_width = f 2 pi / N), over the whole meridian, "
                "t_r = t added on the convex side, no ring",
        "mesh_3d": "meshes: n_phi x n_theta x shell_layers; half a rib pitch, one element "
                   "up the rib; the plain cap ('plain') on a 22.5 deg sector, 'plainN' on "
                   "N's half pitch",
        "shell_elements": SHELL_ELEMENTS,
        "range": f"3-D: to 3 steps past the first peak, dV <= {DV_MAX * 1e6:g} mL, volume "
                 f"step <= {DV_STEP * 1e6:g} mL; stability=False",
        "fixed_volumes": f"{FRACTIONS} x the shell path's first-peak volume",
        "run": "one core (taskset), OMP/OPENBLAS/MKL threads 1",
    }
    store = res.setdefault("meshes", {}).setdefault(mesh_name, {"cases": {}})
    store["mesh"] = mesh
    shell = res.setdefault("shell", {})
    for key, n in (("layer", 8), ("plain", 0)):
        if key not in shell:
            shell[key] = shell_path(n)
            print(f"shell {key}: peak {shell[key]['first_peak']}, {shell[key]['wall_s']} s",
                  flush=True)
    shell["layer_independent_of_n"] = {
        str(n): shell_path(n)["first_peak"] for n in (16, 64)}
    if "convergence" not in shell:  # the first peak at half and twice the segments
        shell["convergence"] = {
            key: {str(el): first_peak(solve_cap(geometry(n), NeoHookean(), elements=el,
                                                dv_max=DV_MAX)) for el in (60, 120, 240)}
            for key, n in (("layer", 8), ("plain", 0))}
    save(res)
    for name in cases:
        if name in store["cases"]:
            continue
        n = 0 if name.startswith("plain") else int(name)
        print(f"{time.strftime('%H:%M:%S')} 3-D case {name} ...", flush=True)
        try:
            rec = cube_path(n, mesh, args.max_steps, int(name[5:] or 8) if n == 0 else 8)
        except Exception as err:  # a stalled continuation: stored, the sweep goes on
            rec = {"error": f"{type(err).__name__}: {err}"}
            print(rec, flush=True)
            store["cases"][name] = rec
            save(res)
            continue
        ref = shell["plain" if n == 0 else "layer"]
        rec["vs_shell" if n == 0 else "vs_layer"] = compare(rec, ref)
        store["cases"][name] = rec
        save(res)
        print({k: v for k, v in rec.items() if k not in ("dv_m3", "p_pa")}, flush=True)
        plot(res)
    res["summary"] = summarise(res)
    save(res)
    plot(res)


if __name__ == "__main__":
    main()
