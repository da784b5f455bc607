"""The quasi-static level (quadrature) against time integration, on the gripper's opening time.

Three ways to the first snap time of gripper_90mL, measured side by side in this one run:

- quadrature: ``metacap_sim.levels.quasistatic.opening_times`` (t = integral m'/q dx to the
  fold) and ``simulate_quasistatic`` (the whole run to t1, with series and events);
- the hybrid model: the network engine (diffrax, jitted, tolerances traced), over rtol;
- the textbook formulation with scipy ``solve_ivp``: state = gas mass m, the cap volume by
  ``scipy.optimize.brentq`` on its branch at every call (m(x) = m), dm/dt = q(p(x)), a terminal
  event at m = m(x_a); LSODA, Radau and RK45 over rtol.

Errors are relative to the quadrature at 800 intervals and 8 Gauss points (checked against the
hybrid model at rtol 1e-12). Each method's time at error <= 1e-6 is read off its
work-precision curve (``common.time_at_error``). The headline (the target: >= 20x) is the
public ``simulate(load_scene("gripper_90mL"))`` against the best scipy model at its loosest
rtol with error <= 1e-6, in interleaved warm repeats, with the load average. Plus the
256-design sweep of the opening time over the chamber volume (quadrature, and the hybrid
model's vmapped public ``sweep``).

Run:  python benchmarks/quasistatic_level.py [--quick]
Writes results/quasistatic_level.json and results/quasistatic_level.png.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np
from common import RESULTS, OurRunner, dump, median_time, time_at_error

from metacap_sim import simulate
from metacap_sim import sweep as sweep_designs
from metacap_sim.levels.quasistatic import _Context, opening_times, simulate_quasistatic
from metacap_sim.network.scene_file import load_scene

TARGET = 1e-6
TOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
SCIPY = ("LSODA", "Radau", "RK45")


def textbook(scene):
    """solve_ivp on m with x = brentq(m(x) - m) on [0, x_a] at each call; returns run(method,
    rtol) -> (snap time, nfev)."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    ctx = _Context(scene, scene.parameters())
    x_a, _ = ctx.folds()
    m_top = float(ctx.content(x_a))
    m0 = float(ctx.content(0.0))

    def cap(m):
        if m >= m_top:
            return x_a
        return brentq(lambda x: float(ctx.content(x)) - m, 0.0, x_a, xtol=1e-16, rtol=1e-14)

    def rhs(t, y):
        x = cap(y[0] * m0)
        return [float(ctx.net(ctx.flows(np.asarray(x)))) / m0]

    def event(t, y):
        return m_top / m0 - y[0]
    event.terminal, event.direction = True, -1

    def run(method, rtol):
        sol = solve_ivp(rhs, (0.0, 10.0), [1.0], method=method, rtol=rtol, atol=1e-2 * rtol,
                        events=event)
        return float(sol.t_events[0][0]), int(sol.nfev)

    return run


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer tolerances, no hybrid sweep")
    args = ap.parse_args()
    tols = TOLS[::2] if args.quick else TOLS
    scene = load_scene("gripper_90mL")
    out = {"scene": "gripper_90mL", "quantity": "first snap (opening) time", "target": TARGET}

    # ---------------------------------------------------------------- reference
    ref = simulate_quasistatic(scene, t1=3.0, points=800, gauss=8).events[0]["t_s"]
    hyb = OurRunner(scene, "hybrid", "tsit5", 5.0)
    hyb_tight = hyb.run(1e-12)[0].events[0]["t_s"]
    out["reference"] = {"method": "quadrature, 800 intervals, 8 Gauss points", "t_snap_s": ref,
                        "hybrid_rtol_1e-12_s": hyb_tight,
                        "hybrid_rel_diff": abs(hyb_tight - ref) / ref}
    print("reference", out["reference"])

    # ---------------------------------------------------------------- quadrature
    quad = {}
    opening_times(scene)
    sec, val = median_time(lambda: opening_times(scene)[0], 21)
    quad["opening_times"] = {"seconds": sec, "t_snap_s": float(val),
                             "error": abs(val - ref) / ref}
    simulate_quasistatic(scene)
    sec, res = median_time(lambda: simulate_quasistatic(scene), 11)
    t_sim = res.events[0]["t_s"]
    quad["simulate_quasistatic"] = {"seconds": sec, "t_snap_s": t_sim,
                                    "error": abs(t_sim - ref) / ref, "points": res.stats["points"]}
    curve = []
    for points, gauss in ((50, 1), (100, 1), (400, 1), (400, 2), (800, 2), (200, 4), (200, 8)):
        simulate_quasistatic(scene, t1=3.0, points=points, gauss=gauss)
        sec, r = median_time(lambda p=points, g=gauss: simulate_quasistatic(
            scene, t1=3.0, points=p, gauss=g), 5)
        err = abs(r.events[0]["t_s"] - ref) / ref
        curve.append({"points": points, "gauss": gauss, "seconds": sec, "error": err})
    quad["simulate_curve"] = curve
    out["quadrature"] = quad
    print("quadrature", quad["opening_times"], quad["simulate_quasistatic"])

    # ---------------------------------------------------------------- hybrid (diffrax)
    rows = []
    for tol in tols:
        hyb.run(tol)  # warm at this tolerance (no recompilation: tolerances are traced)
        sec, (r, solve_s, _) = median_time(lambda tol=tol: hyb.run(tol), 5)
        t = r.events[0]["t_s"]
        rows.append({"rtol": tol, "seconds": sec, "solve_s": solve_s, "t_snap_s": t,
                     "error": abs(t - ref) / ref, "steps": r.stats["steps"]})
    out["hybrid"] = {"solver": "tsit5", "t1_s": 5.0, "runs": rows}
    print("hybrid", [(r["rtol"], r["error"], r["seconds"]) for r in rows])

    # ---------------------------------------------------------------- scipy textbook
    run = textbook(scene)
    peers = {}
    for method in SCIPY:
        rows = []
        for tol in tols:
            try:
                sec, (t, nfev) = median_time(lambda m=method, tol=tol: run(m, tol), 3)
                rows.append({"rtol": tol, "seconds": sec, "t_snap_s": t,
                             "error": abs(t - ref) / ref, "nfev": nfev})
            except Exception as err:  # noqa: BLE001
                rows.append({"rtol": tol, "failure": str(err)[:200]})
        peers[method] = rows
        print(method, [(r["rtol"], r.get("error"), r.get("seconds")) for r in rows])
    out["scipy_textbook"] = peers

    # ---------------------------------------------------------------- matched error
    def at_target(rows):
        return time_at_error([(r["rtol"], r.get("error"), r.get("seconds")) for r in rows
                              if "error" in r], TARGET)

    matched = {"quadrature opening_times": (quad["opening_times"]["seconds"], "measured")}
    matched["quadrature simulate_quasistatic"] = (quad["simulate_quasistatic"]["seconds"],
                                                  "measured")
    matched["hybrid tsit5 (network engine)"] = at_target(out["hybrid"]["runs"])
    best = None
    for method, rows in peers.items():
        matched[f"scipy {method}"] = at_target(rows)
        sec = matched[f"scipy {method}"][0]
        if sec is not None and (best is None or sec < best[1]):
            best = (method, sec)
    base = quad["opening_times"]["seconds"]
    out["at_error_1e-6"] = {k: {"seconds": v[0], "how": v[1],
                                "ratio_to_opening_times": None if v[0] is None else v[0] / base}
                            for k, v in matched.items()}
    out["best_scipy"] = best
    print("at 1e-6", out["at_error_1e-6"])
    out["headline"] = headline(scene, ref, run, peers)
    print("headline", out["headline"])

    # ---------------------------------------------------------------- 256-design sweep
    volumes = np.linspace(20e-6, 200e-6, 256)
    opening_times(scene, "chamber.volume", volumes)
    sec, times = median_time(lambda: opening_times(scene, "chamber.volume", volumes), 11)
    sweep = {"designs": 256, "parameter": "chamber.volume", "range_m3": [20e-6, 200e-6],
             "quadrature_s": sec, "t_min_s": float(times.min()), "t_max_s": float(times.max())}
    if not args.quick:
        start = time.perf_counter()
        first = sweep_designs(scene, 6.0, "chamber.volume", volumes, model="hybrid",
                              rtol=1e-8, atol=1e-10)
        sweep["hybrid_first_call_s"] = time.perf_counter() - start
        start = time.perf_counter()
        runs = sweep_designs(scene, 6.0, "chamber.volume", volumes, model="hybrid",
                             rtol=1e-8, atol=1e-10)
        sweep["hybrid_warm_s"] = time.perf_counter() - start
        t_h = np.array([r.events[0]["t_s"] if r.events else np.inf for r in runs])
        finite = np.isfinite(t_h) & np.isfinite(times)
        sweep["hybrid_rtol"] = 1e-8
        sweep["max_rel_diff_vs_hybrid"] = float(np.max(np.abs(t_h[finite] / times[finite] - 1)))
        sweep["ratio_hybrid_to_quadrature"] = sweep["hybrid_warm_s"] / sec
        del first
    out["sweep_256"] = sweep
    print("sweep", sweep)
    path = dump("quasistatic_level.json", out)
    plot(out)
    print("wrote", path)


def headline(scene, ref, run, peers, repeat=11):
    """The target's figure: the public ``simulate(load_scene("gripper_90mL"))`` (the level
    ``auto`` picks, the quadrature, with its series) against the best scipy textbook model at
    its loosest measured rtol with error <= 1e-6, interleaved warm repeats (every call sees
    the same load), with the quadrature's ``opening_times`` and ``simulate_quasistatic``."""
    best = None
    for method, rows in peers.items():
        ok = [r for r in rows if r.get("error") is not None and r["error"] <= TARGET]
        if ok:
            row = max(ok, key=lambda r: r["rtol"])
            if best is None or row["seconds"] < best[2]:
                best = (method, row["rtol"], row["seconds"])
    calls = {"simulate": lambda: simulate(scene),
             "opening_times": lambda: opening_times(scene),
             "simulate_quasistatic": lambda: simulate_quasistatic(scene)}
    if best is not None:
        calls[f"scipy {best[0]}"] = lambda: run(best[0], best[1])
    load = os.getloadavg()
    runs = {name: [] for name in calls}
    for name, call in calls.items():
        call()
    for _ in range(repeat):
        for name, call in calls.items():
            start = time.perf_counter()
            call()
            runs[name].append(time.perf_counter() - start)
    median = {name: statistics.median(r) for name, r in runs.items()}
    t_snap = simulate(scene).events[0]["t_s"]
    out = {"simulate_s": median["simulate"], "simulate_error": abs(t_snap - ref) / ref,
           "opening_times_s": median["opening_times"],
           "simulate_quasistatic_s": median["simulate_quasistatic"], "target_ratio": 20.0,
           "load_before": load, "load_after": os.getloadavg(), "repeats": repeat}
    if best is not None:
        out.update({"best_scipy": best[0], "best_scipy_rtol": best[1],
                    "best_scipy_s": median[f"scipy {best[0]}"],
                    "ratio_scipy_to_simulate": median[f"scipy {best[0]}"] / median["simulate"],
                    "ratio_scipy_to_opening_times": median[f"scipy {best[0]}"]
                    / median["opening_times"]})
    return out


def plot(out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.6))

    def curve(rows, label, marker):
        pts = [(r["error"], r["seconds"]) for r in rows if "error" in r and r["error"] > 0]
        if pts:
            e, s = zip(*pts)
            ax.loglog(e, s, marker=marker, label=label)

    curve(out["quadrature"]["simulate_curve"], "quadrature: simulate_quasistatic", "o")
    q = out["quadrature"]["opening_times"]
    ax.loglog([max(q["error"], 1e-16)], [q["seconds"]], "k*", ms=12,
              label="quadrature: opening_times")
    curve(out["hybrid"]["runs"], "hybrid model (diffrax tsit5)", "s")
    for method, rows in out["scipy_textbook"].items():
        curve(rows, f"solve_ivp {method} (m state, brentq)", "^")
    ax.axvline(out["target"], color="grey", ls=":")
    ax.set_xlabel("relative error of the opening time")
    ax.set_ylabel("warm wall time [s]")
    ax.set_title("gripper_90mL: first snap time")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RESULTS / "quasistatic_level.png", dpi=120)


if __name__ == "__main__":
    main()
