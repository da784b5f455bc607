"""Stability map of the inertial gripper (gripper_90mL, t1 = 5 s): cap inertance M against
tolerance, for every diffrax solver offered and the scipy peers on the same equations.

Each cell is one run, classified as
  ok              finished, same snaps and same final branch as the hybrid model
  slower          ok, but slower than the hybrid model (default solver) at the same tolerance
  max_steps       ran out of steps (diffrax max_steps; scipy: evaluation budget)
  step_collapse   step size collapsed / solver gave up
  wrong_branch    finished but with other snaps or landed on another branch than the hybrid
  failed          any other failure (message kept)
  skipped         not run: the same method already ran out of steps at a larger M and this
                  tolerance (a smaller M is stiffer), recorded as max_steps (inferred)
Stiffness ratio: |lambda_max| t1, the largest eigenvalue modulus of the Jacobian at t = 0 times
the horizon (jax.jacfwd of the model's vector field).

Run:  python benchmarks/stability_map.py   (results/stability_map.json, stability_map.png);
``--plot-only`` redraws the figure from the JSON.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402

from common import (RESULTS, SCIPY_METHODS, OurRunner, ScipyRunner, dump,  # noqa: E402
                    failure_text, median_time)
from metacap_sim.solve.run import DEFAULT_SOLVER, SOLVERS  # noqa: E402
from metacap_sim.network.scene_file import load_scene  # noqa: E402

SCENE, T1 = "gripper_90mL", 5.0
INERTANCES = [1e-3, 1e-2, 1e-1, 1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6]   # Pa s^2/m^3
TOLS = [1e-3, 1e-5, 1e-7, 1e-9]
SCIPY_BUDGET = 100_000
STATUSES = ("ok", "slower", "max_steps", "step_collapse", "wrong_branch", "failed", "skipped")
COLORS = {"ok": "#2ca02c", "slower": "#ffbf00", "max_steps": "#d62728",
          "step_collapse": "#9467bd", "wrong_branch": "#000000", "failed": "#8c564b",
          "skipped": "#f4a6a6"}


def classify_failure(text):
    t = text.lower()
    if "max_steps" in t or "maximum number of" in t or "evaluations" in t or "max steps" in t:
        return "max_steps"
    if "step size" in t or "spacing between numbers" in t or "dt" in t.split() \
            or "too small" in t:
        return "step_collapse"
    return "failed"


def branch_of(x, x_a, x_b):
    return int(x > 0.5 * (x_a + x_b))


def main(log=print):
    scene = load_scene(SCENE)
    t0 = time.perf_counter()
    hyb = OurRunner(scene, "hybrid", DEFAULT_SOLVER["hybrid"], T1)
    hybrid = {}
    for tol in TOLS:
        hyb.run(tol)
        sec, (res, solve, wall) = median_time(lambda: hyb.run(tol), 5)
        hybrid[tol] = {"seconds": float(np.median([hyb.run(tol)[1] for _ in range(3)])),
                       "wall_s": sec, "snaps": len(res.events),
                       "final_branch": branch_of(res.series["cap_dv"][-1], res.folds["x_a_m3"],
                                                 res.folds["x_b_m3"])}
    log(f"hybrid baseline {hybrid}")
    ours = list(SOLVERS)
    runners = {s: None for s in ours}
    cells, stiffness, failed_at = [], {}, {}
    for M in sorted(INERTANCES, reverse=True):
        over = {"cap.inertance": M}
        sp = ScipyRunner(scene, "inertial", T1, over)
        lam = np.linalg.eigvals(sp.jac(0.0, sp.y0, 0))
        stiffness[M] = float(np.max(np.abs(lam)) * T1)
        x_a, x_b = sp.folds[0], sp.folds[1]
        for method in ours + list(SCIPY_METHODS):
            is_ours = method in ours
            for tol in TOLS:
                cell = {"M": M, "method": method, "family": "ours" if is_ours else "scipy",
                        "rtol": tol}
                if failed_at.get((method, tol)):
                    cell.update(status="skipped", inferred="max_steps",
                                reason=f"ran out of steps at M = {failed_at[(method, tol)]:g}")
                    cells.append(cell)
                    continue
                try:
                    if is_ours:
                        runner = OurRunner(scene, "inertial", method, T1, over)
                        if runners[method] is None:
                            runner.run(tol)  # compile (shared by every M and tolerance)
                            runners[method] = True
                        res, solve, wall = runner.run(tol)
                        if solve < 0.1:
                            solve = float(np.median([solve] + [runner.run(tol)[1]
                                                               for _ in range(2)]))
                        snaps = [e for e in res.events if e["kind"] == "snap"]
                        final_x = float(res.series["cap_dv"][-1])
                        cell.update(seconds=solve, steps=res.stats["steps"])
                    else:
                        out = sp.run(method, tol, budget=SCIPY_BUDGET)
                        solve = out["seconds"]
                        if solve < 0.1:
                            solve = float(np.median([solve] + [sp.run(method, tol)["seconds"]
                                                               for _ in range(2)]))
                        snaps, final_x = out["snaps"], out["final_x"]
                        cell.update(seconds=solve, steps=out["steps"], nfev=out["nfev"])
                    fb = branch_of(final_x, x_a, x_b)
                    ref = hybrid[tol]
                    if len(snaps) != ref["snaps"] or fb != ref["final_branch"]:
                        cell.update(status="wrong_branch",
                                    reason=f"{len(snaps)} snaps, final branch {fb}; hybrid "
                                           f"{ref['snaps']} snaps, branch {ref['final_branch']}")
                    elif solve > ref["seconds"]:
                        cell["status"] = "slower"
                    else:
                        cell["status"] = "ok"
                except Exception as err:  # noqa: BLE001
                    text = failure_text(err)
                    cell.update(status=classify_failure(text), reason=text)
                    if cell["status"] == "max_steps":
                        failed_at[(method, tol)] = M
                cells.append(cell)
        log(f"{time.perf_counter() - t0:6.1f}s M = {M:g}: stiffness ratio {stiffness[M]:.3g}; "
            + ", ".join(f"{c['method']}@{c['rtol']:.0e}={c['status']}" for c in cells
                        if c["M"] == M and c["status"] not in ("ok",)))
    out = {"scene": SCENE, "t1_s": T1, "inertances": INERTANCES, "tolerances": TOLS,
           "default_inertance": scene.cap.default_inertance(),
           "stiffness_ratio_by_M": stiffness, "hybrid_baseline": hybrid,
           "scipy_budget_nfev": SCIPY_BUDGET, "cells": cells,
           "boundaries": boundaries(cells), "elapsed_s": time.perf_counter() - t0}
    dump("stability_map.json", out)
    plot(out)
    return out


def boundaries(cells):
    """Per method and tolerance: the largest M where it fails and the largest M where it is
    slower than the hybrid model (None: never)."""
    out = {}
    for method in sorted({c["method"] for c in cells}):
        row = {}
        for tol in sorted({c["rtol"] for c in cells}, reverse=True):
            cs = [c for c in cells if c["method"] == method and c["rtol"] == tol]
            bad = [c["M"] for c in cs if c["status"] not in ("ok", "slower")]
            slow = [c["M"] for c in cs if c["status"] == "slower"]
            row[f"{tol:.0e}"] = {"fails_at_M_le": max(bad) if bad else None,
                                 "slower_than_hybrid_at_M": sorted(slow),
                                 "statuses": {f"{c['M']:g}": c["status"] for c in cs}}
        out[method] = row
    return out


def plot(out, path=None):
    """Draw ``out`` (as returned by main(), or read back from stability_map.json) into
    ``path`` (default results/stability_map.png): one panel per method, sized for the docs'
    page width (two panels a row, text of 10 pt or more)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    methods = []
    for c in out["cells"]:
        if c["method"] not in methods:
            methods.append(c["method"])
    ncol = 2
    nrow = int(np.ceil((len(methods) + 1) / ncol))  # a last slot for the colour key
    fig, axes = plt.subplots(nrow, ncol, figsize=(9.5, 1.95 * nrow + 0.9), squeeze=False,
                             sharex=True, sharey=True, layout="constrained")
    Ms, tols = sorted(out["inertances"]), out["tolerances"]
    for ax, method in zip(axes.ravel(), methods):
        for c in out["cells"]:
            if c["method"] != method:
                continue
            i, j = Ms.index(c["M"]), tols.index(c["rtol"])
            ax.add_patch(plt.Rectangle((i - 0.5, j - 0.5), 1, 1, color=COLORS[c["status"]]))
            if "seconds" in c:
                ax.text(i, j, f"{c['seconds'] * 1e3:.0f}", ha="center", va="center",
                        fontsize=10, color="w" if c["status"] == "wrong_branch" else "k")
        ax.set_xlim(-0.5, len(Ms) - 0.5)
        ax.set_ylim(-0.5, len(tols) - 0.5)
        ax.set_xticks(range(len(Ms)), [f"{m:.0e}" for m in Ms], fontsize=10, rotation=50)
        ax.set_yticks(range(len(tols)), [f"{t:.0e}" for t in tols], fontsize=10)
        fam = "scipy " if method in SCIPY_METHODS else ""
        ax.set_title(f"{fam}{method}", fontsize=11.5)
    for ax in axes[:, 0]:
        ax.set_ylabel("rtol", fontsize=11)
    spare = axes.ravel()[len(methods):]
    for ax in spare:
        ax.axis("off")
    for ax in axes.ravel()[len(methods) - ncol:len(methods)]:  # the lowest panel of a column
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel("inertance M [Pa s^2/m^3]", fontsize=11)
    key = {"ok": "ok, faster than hybrid", "slower": "ok, slower than hybrid",
           "wrong_branch": "wrong snaps or branch",
           "skipped": "skipped (out of steps\nat a larger M)"}
    spare[0].legend(handles=[Patch(color=COLORS[s], label=key.get(s, s.replace("_", " ")))
                             for s in STATUSES], loc="center", ncol=2, fontsize=10.5,
                    title="status of each run", title_fontsize=11, frameon=False)
    st = {float(m): v for m, v in out["stiffness_ratio_by_M"].items()}  # JSON keys: text
    fig.suptitle(f"inertial {out['scene']}: status per inertance M and rtol; numbers in the "
                 "cells: solve time [ms]\nstiffness ratio |lambda_max| t1: "
                 + ", ".join(f"{st[m]:.1e} at M = {m:g}" for m in (Ms[0], Ms[len(Ms) // 2],
                                                                     Ms[-1])),
                 fontsize=11.5)
    fig.savefig(RESULTS / "stability_map.png" if path is None else path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    if "--plot-only" in sys.argv:  # redraw from results/stability_map.json (no runs)
        import json

        plot(json.loads((RESULTS / "stability_map.json").read_text()))
    else:
        main()
