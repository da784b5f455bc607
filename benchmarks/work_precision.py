"""Work-precision: error against warm wall time for every diffrax solver metacap-sim offers and
the scipy ``solve_ivp`` peers, on the same equations (see common.py), per scene and error measure.

Run:  python benchmarks/work_precision.py [--quick] [--cases a,b]
Writes results/work_precision.json, results/work_precision.csv, results/wp_<case>_<measure>.png.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402

from common import (RESULTS, SCIPY_METHODS, TOLERANCES, OurRunner, Reference,  # noqa: E402
                    ScipyRunner, check_against_simulate, dump, errors, failure_text,
                    our_series, time_at_error)
from metacap_sim.solve.run import SOLVERS  # noqa: E402
from metacap_sim.network.scene_file import load_scene  # noqa: E402

MEASURES = {"snap_time_error": "snap-time error |t - t_ref| / t_ref",
            "pressure_error": "pressure error in the snap window, max |dp| / max |P|"}
TARGETS = (1e-3, 1e-6)
QUICK_TOLS = (1e-3, 1e-5, 1e-7, 1e-9)
CASES = [
    # (case name, scene, model, t1 [s], solvers (None: all offered), tolerances (None: all))
    ("gripper_90mL_hybrid", "gripper_90mL", "hybrid", 5.0, None, None),
    ("gripper_90mL_inertial", "gripper_90mL", "inertial", 5.0, None, None),
    ("swimmer_inertial", "swimmer", "inertial", 3.0, None, None),
    # the swimmer's hybrid run costs ~1.3 s warm (see README): a reduced grid keeps the budget
    ("swimmer_hybrid", "swimmer", "hybrid", 3.0, ("tsit5", "dopri8", "kvaerno5"),
     (1e-3, 1e-5, 1e-7, 1e-9)),
]


def repeats(seconds):
    """Warm repeats: 5 under 0.1 s, 3 under 1 s, else 1 (keeps the whole run ~10 min)."""
    return 5 if seconds < 0.1 else 3 if seconds < 1.0 else 1


def run_case(name, scene_name, model, t1, solvers, tols, log):
    scene = load_scene(scene_name)
    solvers = solvers or SOLVERS
    tols = tols or TOLERANCES
    case = {"case": name, "scene": scene_name, "model": model, "t1_s": t1, "runs": []}
    # ---------------------------------------------------------------- reference
    sp = ScipyRunner(scene, model, t1)
    ref = Reference(sp, "DOP853")
    window = 0.1 * ref.snaps[0]
    case.update(reference={"method": "scipy DOP853 rtol 1e-12 atol 1e-14", "snaps_s": ref.snaps,
                           "p_scale_pa": ref.p_scale, "seconds": ref.seconds,
                           "window_s": [ref.snaps[0] - window, ref.snaps[0] + window]})
    checks = {}
    try:
        ref2 = sp.run("Radau", 1e-12, atol=1e-14, budget=3_000_000)
        checks["scipy Radau rtol 1e-12"] = errors(ref, ref2["t"], ref2["p"], ref2["branch"],
                                                  ref2["snaps"], window)
    except Exception as err:  # noqa: BLE001
        checks["scipy Radau rtol 1e-12"] = {"failure": failure_text(err)}
    try:
        big = None if model == "hybrid" else 60_000
        res = OurRunner(scene, model, "dopri8", t1, max_steps=big).run(1e-12)[0]
        checks["diffrax Dopri8 rtol 1e-12"] = errors(ref, *our_series(res), window)
    except Exception as err:  # noqa: BLE001
        checks["diffrax Dopri8 rtol 1e-12"] = {"failure": failure_text(err)}
    case["reference"]["cross_checks"] = checks
    log(f"[{name}] reference snaps {ref.snaps} ({ref.seconds:.1f} s); checks {checks}")
    case["runner_check"] = check_against_simulate(scene, model, solvers[0], t1, 1e-6)

    # ---------------------------------------------------------------- ours
    for solver in solvers:
        runner = OurRunner(scene, model, solver, t1)
        first = None
        for k, tol in enumerate(tols):
            row = {"family": "metacap-sim (diffrax)", "method": solver, "rtol": tol}
            try:
                start = time.perf_counter()
                res, solve_s, wall = runner.run(tol)
                if first is None:
                    first = time.perf_counter() - start
                n = repeats(wall)
                walls, solves = [], []
                for _ in range(n):
                    res, solve_s, wall = runner.run(tol)
                    walls.append(wall)
                    solves.append(solve_s)
                row.update(seconds=float(np.median(solves)), wall_s=float(np.median(walls)),
                           repeats=n, steps=res.stats["steps"],
                           rejected=res.stats["rejected_steps"])
                if k == 0:
                    row["compile_s"] = max(first - row["wall_s"], 0.0)
                    case.setdefault("compile_s", {})[solver] = row["compile_s"]
                row.update(errors(ref, *our_series(res), window))
            except Exception as err:  # noqa: BLE001  (every failure is recorded)
                row["failure"] = failure_text(err)
            case["runs"].append(row)
            log(f"[{name}] {solver:>14} {tol:.0e}: " + _short(row))
    # ---------------------------------------------------------------- scipy
    case.setdefault("compile_s", {})["scipy (jit of the JAX field + jacfwd)"] = sp.compile_s
    for method in SCIPY_METHODS:
        for tol in tols:
            row = {"family": "scipy solve_ivp", "method": method, "rtol": tol}
            try:
                out = sp.run(method, tol)
                n = repeats(out["seconds"])
                secs = [out["seconds"]]
                for _ in range(n - 1):
                    secs.append(sp.run(method, tol)["seconds"])
                row.update(seconds=float(np.median(secs)), wall_s=float(np.median(secs)),
                           repeats=n, steps=out["steps"], nfev=out["nfev"])
                row.update(errors(ref, out["t"], out["p"], out["branch"], out["snaps"], window))
            except Exception as err:  # noqa: BLE001
                row["failure"] = failure_text(err)
            case["runs"].append(row)
            log(f"[{name}] {method:>14} {tol:.0e}: " + _short(row))
    case["targets"] = targets(case)
    return case


def _short(row):
    if "failure" in row:
        return "FAIL " + row["failure"][:120]
    return (f"{row['seconds'] * 1e3:8.2f} ms (wall {row['wall_s'] * 1e3:7.2f}), "
            f"t err {row.get('snap_time_error', float('nan')):.2e}, "
            f"p err {row.get('pressure_error', float('nan')):.2e}")


def targets(case):
    """Per measure and target error: the fastest of ours and of scipy, their ratio."""
    out = {}
    for measure in MEASURES:
        out[measure] = {}
        for target in TARGETS:
            best = {}
            for fam, key in (("ours", "metacap-sim (diffrax)"), ("scipy", "scipy solve_ivp")):
                cands = []
                for method in sorted({r["method"] for r in case["runs"] if r["family"] == key}):
                    for timing in ("seconds", "wall_s"):
                        pts = [(r["rtol"], r.get(measure), r[timing]) for r in case["runs"]
                               if r["family"] == key and r["method"] == method
                               and "failure" not in r and r.get(measure) is not None]
                        sec, how = time_at_error(pts, target)
                        if sec is not None:
                            cands.append((timing, sec, method, how))
                for timing in ("seconds", "wall_s"):
                    c = sorted([x for x in cands if x[0] == timing], key=lambda x: x[1])
                    best[(fam, timing)] = ({"method": c[0][2], "seconds": c[0][1],
                                            "how": c[0][3]} if c else None)
            row = {"ours_fastest": best[("ours", "seconds")],
                   "ours_fastest_end_to_end": best[("ours", "wall_s")],
                   "scipy_fastest": best[("scipy", "seconds")]}
            s, o, w = best[("scipy", "seconds")], best[("ours", "seconds")], best[("ours",
                                                                                   "wall_s")]
            row["ratio_scipy_over_ours_solve"] = s["seconds"] / o["seconds"] if s and o else None
            row["ratio_scipy_over_ours_end_to_end"] = (s["seconds"] / w["seconds"]
                                                        if s and w else None)
            out[measure][f"{target:.0e}"] = row
    return out


def plot_case(case):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for measure, label in MEASURES.items():
        fig, ax = plt.subplots(figsize=(7.5, 5.2))
        methods = []
        for r in case["runs"]:
            if (r["family"], r["method"]) not in methods:
                methods.append((r["family"], r["method"]))
        for k, (fam, method) in enumerate(methods):
            rows = [r for r in case["runs"] if r["family"] == fam and r["method"] == method]
            ok = [r for r in rows if "failure" not in r and r.get(measure)]
            fails = len(rows) - len([r for r in rows if "failure" not in r])
            ours = fam.startswith("metacap")
            style = dict(marker="o" if ours else "s", ls="-" if ours else "--",
                         mfc=None if ours else "none", color=f"C{k % 10}")
            lab = f"{method}{'' if ours else ' (scipy)'}" + (f"  [{fails} failed]" if fails
                                                           else "")
            if ok:
                ax.loglog([r["seconds"] for r in ok], [max(r[measure], 1e-16) for r in ok],
                          label=lab, **style)
                for r in ok[:1]:
                    ax.annotate(f"{r['rtol']:.0e}", (r["seconds"], max(r[measure], 1e-16)),
                                fontsize=6, color=style["color"])
            else:
                ax.plot([], [], label=lab, **style)
        for target in TARGETS:
            ax.axhline(target, color="0.7", lw=0.8, ls=":")
        ax.set_xlabel("warm wall time of the solve [s] (median)")
        ax.set_ylabel(label)
        ax.set_title(f"{case['case']}: {label.split(',')[0]}", fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        path = RESULTS / f"wp_{case['case']}_{measure}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path.name)
    return paths


def write_csv(cases):
    keys = ["case", "family", "method", "rtol", "seconds", "wall_s", "repeats", "compile_s",
            "steps", "rejected", "nfev", "snap_time_error", "snap_time_abs_error_s",
            "pressure_error", "n_snaps", "failure"]
    with open(RESULTS / "work_precision.csv", "w", newline="") as handle:
        w = csv.DictWriter(handle, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for case in cases:
            for r in case["runs"]:
                w.writerow({"case": case["case"], **r})


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true",
                    help="the gripper cases only, at rtol " + ", ".join(f"{t:g}" for t in QUICK_TOLS)
                    + " (a few minutes); other cases of the previous JSON are kept")
    ap.add_argument("--cases", default=None, help="comma-separated case names")
    args = ap.parse_args(argv)
    RESULTS.mkdir(exist_ok=True)
    t0 = time.perf_counter()

    def log(msg):
        print(f"{time.perf_counter() - t0:7.1f}s {msg}", flush=True)

    chosen = CASES
    if args.quick:
        chosen = [(c[0], c[1], c[2], c[3], c[4], QUICK_TOLS) for c in CASES
                  if c[0].startswith("gripper")]
    if args.cases:
        chosen = [c for c in chosen if c[0] in args.cases.split(",")]
    cases = []
    previous = RESULTS / "work_precision.json"
    if (args.cases or args.quick) and previous.exists():  # re-run some cases, keep the others
        import json

        keep = {c[0] for c in chosen}
        cases = [c for c in json.loads(previous.read_text())["cases"] if c["case"] not in keep]
    for spec in chosen:
        try:
            case = run_case(*spec, log)
            case["quick"] = bool(args.quick)
            case["measured"] = time.strftime("%Y-%m-%d %H:%M")
        except Exception as err:  # noqa: BLE001
            case = {"case": spec[0], "failure": failure_text(err), "runs": []}
            log(f"[{spec[0]}] CASE FAILED: {case['failure']}")
        if case["runs"]:
            case["charts"] = plot_case(case)
        cases.append(case)
        dump("work_precision.json", {"cases": cases, "tolerances": TOLERANCES,
                                     "atol": "1e-2 rtol", "elapsed_s": time.perf_counter() - t0})
    write_csv(cases)
    if args.quick or args.cases:
        return
    from valve_period import main as valve_main
    valve = valve_main()
    log(f"valve: {valve['summary']}")
    log("done")


if __name__ == "__main__":
    main()
