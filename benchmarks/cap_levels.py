"""The two levels of the cap model side by side: the axisymmetric Kirchhoff shell
(metacap_sim.laws.shell) and the axisymmetric solid (metacap_sim.laws.cap_solid), accuracy against
cost on the first pressure maximum, and the paper's metacap with the solid level.

Cases (incompressible neo-Hookean, mu = 0.36 MPa, R = 30 mm, phi = 57.85 deg):
- ``thin``: the paper's thin cap t/R = 0.075, traced to a few steps past its first peak, by
  the shell at 30..480 segments and by the solid at 6..48 Q9 elements along (2 through the
  thickness). Reference: the solid's Richardson extrapolation of its two finest meshes with its
  observed order. The shell converges to its own limit, which is off the reference by its
  model error (no transverse shear, no thinning);
- ``metacap``: the paper's metacap, the whole path with the solid level, ribs ``slotted``
  (free in the hoop direction) and ``bonded`` (hoop-continuous): first maxima, lowest
  pressure after the first maximum, and whether it is bistable (the path crosses P = 0);
- ``metacap_modes``: the same (slotted, 16 elements) with the Fourier modes n = 2..12
  checked to its first axisymmetric maximum (``--modes-only`` redoes this part alone).

Times: each curve once, in one process, side by side; the first solid call of each mesh size
includes its JAX compilation (``compile_s`` = first minus second call, measured on the
coarsest and the finest solid mesh).

Run:  python benchmarks/cap_levels.py   (results/cap_levels.json, results/cap_levels.png;
about 8 min on 2 cores; ``--plot-only`` reclassifies and redraws from the JSON)

Measured (2 shared cores): thin cap first peak, solid 0.0325255 / 0.0318313 / 0.0317891 /
0.0317923 mu at 6 / 12 / 24 / 48 elements (observed order 3.7, not monotone between 24 and
48; reference 0.0317926 mu); shell 0.0341279 .. 0.0344603 mu at 30 .. 480 segments, 7.3 % to
8.4 % above the reference (its model error). One curve to the first peak: shell 1.2-2.5 s,
solid 2.5-5 s warm plus 6-7 s of JAX compilation per mesh size. Metacap, solid level, whole
path at 20 elements (about 220 s each): slotted ribs first maximum 0.1635 mu at 16.08 mL
(1.02 cap volumes, past eversion), lowest pressure after it +0.080 mu: not bistable; bonded
ribs first maximum 0.291 mu at 10.19 mL, then the continuation switches branches and ends at
dV < 0: inconclusive. Modes (slotted, 16 elements, 47 s): mode n = 3 turns unstable at
dV = 6.55 mL, P = 37.6 kPa (0.104 mu), 0.61 of the first axisymmetric maximum (61.1 kPa at
16.7 mL): the axisymmetric path past 6.6 mL is not the one the cap follows.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from common import RESULTS, dump

from metacap_sim.laws.shell import CapGeometry, NeoHookean, solve_cap

MU = 0.36e6
SHELL = [30, 60, 120, 240, 480]
SOLID = [6, 12, 24, 48]


def first_peak(geometry, model, n, **options):
    start = time.perf_counter()
    path = solve_cap(geometry, NeoHookean(MU), elements=n, model=model,
                     stop_after_first_peak=True, **options)
    wall = time.perf_counter() - start
    dv, p = path.peaks[0]
    print(f"  {model:5s} {n:4d}  P_peak/mu = {p / MU:.7f}  dV = {dv * 1e6:.5f} mL  "
          f"{wall:6.2f} s  ({path.metadata['mesh']})", flush=True)
    return {"model": model, "elements": n, "peak_p_pa": p, "peak_dv_m3": dv, "time_s": wall,
            "steps": path.steps, "mesh": path.metadata["mesh"]}


def accuracy_against_cost():
    thin = CapGeometry.plain()
    rows = [first_peak(thin, "shell", n) for n in SHELL]
    rows += [first_peak(thin, "solid", n) for n in SOLID]
    compile_s = {}
    for n in (SOLID[0], SOLID[-1]):
        again = first_peak(thin, "solid", n)
        first = next(r for r in rows if r["model"] == "solid" and r["elements"] == n)
        compile_s[n] = first["time_s"] - again["time_s"]
        first["warm_time_s"] = again["time_s"]
    p = [r["peak_p_pa"] for r in rows if r["model"] == "solid"]
    order = math.log2(abs(p[-3] - p[-2]) / abs(p[-2] - p[-1]))
    p_ref = p[-1] + (p[-1] - p[-2]) / (2 ** order - 1)
    for r in rows:
        r["p_error"] = abs(r["peak_p_pa"] - p_ref) / p_ref
    print(f"  solid order {order:.2f}, reference P/mu = {p_ref / MU:.7f}; compile {compile_s}",
          flush=True)
    return {"rows": rows, "solid_order": order, "p_ref_pa": p_ref,
            "compile_s": {str(k): v for k, v in compile_s.items()}}


def metacap_paths():
    out = {}
    for rib_model, n in (("slotted", 20), ("bonded", 20)):
        start = time.perf_counter()
        path = solve_cap(CapGeometry(), NeoHookean(MU), elements=n, model="solid",
                         rib_model=rib_model, max_step=0.1, tol=1e-8)
        wall = time.perf_counter() - start
        out[rib_model] = {"elements": n, "time_s": wall, "steps": path.steps,
                          "stop": path.stop_reason,
                          "first_peak": path.peaks[0] if path.peaks else None,
                          "cap_volume_m3": CapGeometry().cap_volume,
                          "dv_m3": path.dv.tolist(), "p_pa": path.p.tolist()}
        out[rib_model].update(classify(out[rib_model]))
        print(f"  metacap {rib_model}: first peak {path.peaks[:1]}, lowest after it at dV > 0 "
              f"{out[rib_model]['lowest_after_first_peak_pa'] / MU:.4f} mu, {wall:.0f} s, {path.steps} steps, "
              f"{path.stop_reason}", flush=True)
    return out


def classify(run):
    """The lowest pressure after the first maximum at dV > 0, and bistable = it is below 0;
    None (inconclusive) when the continuation ended by running to dV < 0: it then switched
    branches on the way (the bonded ribs' path does, from 12 mL on), so a zero crossing on
    it is not shown to be the everted state reached by inflation."""
    dv, p = np.array(run["dv_m3"]), np.array(run["p_pa"])
    k = int(np.argmin(np.abs(dv - run["first_peak"][0]))) if run["first_peak"] else 0
    after = p[k:][dv[k:] > 0]
    bistable = None if run["stop"] == "dv_negative" else bool(np.any(after < 0))
    return {"lowest_after_first_peak_pa": float(after.min()), "bistable": bistable}


def metacap_modes():
    """The paper's metacap (solid level, slotted ribs, 16 elements) with the Fourier modes
    n = 2..12 checked to its first axisymmetric maximum."""
    start = time.perf_counter()
    path = solve_cap(CapGeometry(), NeoHookean(MU), elements=16, model="solid",
                     modes=range(2, 13), stop_after_first_peak=True)
    out = {"elements": 16, "modes": [2, 12], "time_s": time.perf_counter() - start,
           "onset": path.asymmetric_onset, "first_peak": path.peaks[0] if path.peaks else None}
    print(f"  metacap modes: onset {out['onset']}, first axisymmetric peak "
          f"{out['first_peak']}, {out['time_s']:.0f} s", flush=True)
    return out


def plot(data):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    for model, marker in (("shell", "o-"), ("solid", "s-")):
        rows = [r for r in data["cost"]["rows"] if r["model"] == model]
        ax.loglog([r["time_s"] for r in rows], [r["p_error"] for r in rows], marker,
                  label=model)
        for r in rows:
            ax.annotate(str(r["elements"]), (r["time_s"], r["p_error"]), fontsize=7)
    ax.set(xlabel="time of one curve to its first peak [s]",
           ylabel="|P_peak - P_ref| / P_ref (ref: solid, extrapolated)",
           title="thin cap t/R = 0.075: accuracy against cost")
    ax.legend()
    vc = CapGeometry().cap_volume
    for rib_model, d in data["metacap"].items():
        ax2.plot(np.array(d["dv_m3"]) / vc, np.array(d["p_pa"]) / MU, lw=1,
                 label=f"solid, ribs {rib_model}")
    ax2.axhline(0, color="0.6", lw=0.8)
    ax2.set(xlabel="dV / cap volume", ylabel="P / mu",
            title="paper's metacap, solid level (path in arc length)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / "cap_levels.png", dpi=120)


def main():
    if "--plot-only" in sys.argv:
        import json

        data = json.loads((RESULTS / "cap_levels.json").read_text())
        for run in data["metacap"].values():
            run.update(classify(run))
        dump("cap_levels.json", data)
        plot(data)
        return
    if "--modes-only" in sys.argv:  # add or redo the metacap's mode check alone
        import json

        data = json.loads((RESULTS / "cap_levels.json").read_text())
        data["metacap_modes"] = metacap_modes()
        dump("cap_levels.json", data)
        return
    data = {"cost": accuracy_against_cost(), "metacap": metacap_paths(),
            "metacap_modes": metacap_modes()}
    dump("cap_levels.json", data)
    plot(data)


if __name__ == "__main__":
    main()
