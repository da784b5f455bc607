"""Stiffness of a network with a dead volume: solver x dead-node volume x tolerance (issue 20).

The network (isothermal air, rigid nodes): a 100 mL chamber at 50 kPa gauge -> a 0.5 m x
0.3 mm tube -> a dead node of volume V_d at ambient -> a 40 mm x 2 mm tube -> a 5 mL chamber
at ambient, run to t1 = 20 s. The long tube and the chambers set time constants of 1-30 s;
the dead node behind the wide short tube one of about 15 us per mL of V_d (0.3 us at
0.02 mL), so the stiffness ratio grows as 1/V_d.

For V_d in {2, 0.2, 0.02, 0.002} mL, every solver of the network's table
(``metacap_sim.solve.run.SOLVERS``) and ``auto`` (the hybrid default: Tsit5 or Kvaerno5
from the Jacobian's time constants; its row also gives the choice) and two tolerances (rtol 1e-5 / atol 1e-7 and the
hybrid default rtol 1e-8 / atol 1e-10, the default step budget): accepted and rejected steps,
the error of the node pressures at 21 output times against a scipy Radau reference (the same
equations written here in NumPy with the package's ``Tube.edge_flow``: node masses as the
state, rtol 1e-12, atol 1e-12 of the initial masses, the Jacobian by finite differences),
error = max |P - P_ref| / 50 kPa over the three nodes, and wall time: the first call per
solver (trace, compile and run: ``first_call_s``) apart from the warm runs (median of up to
``WARM`` calls, every V_d and tolerance reusing the one compiled program). Only the public
API is used: ``Network``, ``Node``, ``Edge``, ``simulate_network``, ``load_scene``. Every run
keeps the dead node in the state (``reduce_fast_nodes=False``): this benchmark measures the
full stiff model; ``benchmarks/fast_nodes.py`` the dead node as an algebraic node.

Then the untethered robot with its body channel as its own 0.5 mL node
(``untethered_channel``) under ``auto``: steps, rejections, warm time (median of ``WARM``),
its snap times against a tight run of the same scene (Kvaerno5, rtol 1e-9, atol 1e-11) and
against the shipped ``untethered`` scene, which lumps the channel into the fin chamber.

Last, the cost of ``auto`` on non-stiff shipped scenes (``OVERHEAD_SCENES``): each run with
``solver="tsit5"`` first (its compile) and then ``auto`` (whose first call compiles only the
Jacobian), then warm runs alternated, medians side by side.

Run:  python benchmarks/network_stiffness.py      (about 6-8 minutes on the 2-core machine)
Writes results/network_stiffness.json and results/network_stiffness.png; ``--plot-only``
redraws the figure from the JSON. Not run by the tests.

``--root-finders`` (an experiment on the engine's internals, not the default run; about
3 compiles): Kvaerno5 at V_d = 0.02 mL with three root finders for its stages, put in place
of ``solve.run._solver`` for the run: ``chord`` (diffrax's VeryChord, the engine's choice
for the hybrid level before issue 20), ``newton`` (``optx.Newton(rtol, atol)``: its default Cauchy test asks
|residual| < atol in f-space, below the round-off floor ||J|| eps |y| once a node's time
constant is under eps |y| / atol ~ 2 us) and ``newton_rate`` (the same Newton stopped by its
rate of convergence, ``cauchy_termination=False``: the engine's Kvaerno5 now). Writes
results/network_stiffness_root_finders.json.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from metacap_sim import load_scene
from metacap_sim.errors import SolverError
from metacap_sim.physics.flow import Tube
from metacap_sim.network.description import Edge, Network, Node
from metacap_sim.solve.run import simulate_network
from metacap_sim.solve.run import SOLVERS
from metacap_sim.physics.species import air
from metacap_sim.units import P_ATM

RESULTS = Path(__file__).parent / "results"
ML = 1e-6
T1 = 20.0
P_START = 50e3  # gauge, in the 100 mL chamber
DEAD_VOLUMES = [2.0 * ML, 0.2 * ML, 0.02 * ML, 0.002 * ML]
TOLERANCES = [(1e-5, 1e-7), (1e-8, 1e-10)]
TIMES = np.linspace(0.0, T1, 21)
WARM = 3
RUN_SOLVERS = SOLVERS + ("auto",)
OVERHEAD_SCENES = ("valve", "swimmer_channel", "untethered")
LONG, SHORT = Tube(0.5, 0.3e-3), Tube(0.04, 2e-3)
VOLUMES = (100 * ML, None, 5 * ML)  # the dead node's is the swept one


def network(dead_volume):
    nodes = (Node("supply", VOLUMES[0], pressure=P_START), Node("dead", dead_volume),
             Node("end", VOLUMES[2]))
    edges = (Edge("long", "supply", "dead", LONG), Edge("short", "dead", "end", SHORT))
    return Network(nodes=nodes, edges=edges, name="dead_volume", t1=T1)


def reference(dead_volume):
    """Gauge pressures [Pa] of the three nodes at TIMES by scipy Radau on the node masses."""
    from scipy.integrate import solve_ivp

    gas = air()
    rt = gas.gas_constant * gas.temperature
    volumes = np.array([VOLUMES[0], dead_volume, VOLUMES[2]])
    m0 = (P_ATM + np.array([P_START, 0.0, 0.0])) * volumes / rt

    def rhs(t, m):
        p = m * m0 / volumes * rt
        q1 = LONG.edge_flow(p[0], p[1], gas, gas)
        q2 = SHORT.edge_flow(p[1], p[2], gas, gas)
        return np.array([-q1, q1 - q2, q2]) / m0

    sol = solve_ivp(rhs, (0.0, T1), np.ones(3), method="Radau", t_eval=TIMES, rtol=1e-12,
                    atol=1e-12)
    assert sol.success, sol.message
    return sol.y.T * m0 / volumes * rt - P_ATM, int(sol.nfev)


def one_run(net, solver, rtol, atol):
    start = time.perf_counter()
    try:
        res = simulate_network(net, solver=solver, rtol=rtol, atol=atol, save_at=TIMES,
                               reduce_fast_nodes=False)
    except SolverError as err:
        return {"ok": False, "error": str(err), "wall_s": time.perf_counter() - start}
    p = np.stack([res.nodes[n]["p_gauge"] for n in ("supply", "dead", "end")], axis=1)
    idx = np.searchsorted(res.t, TIMES)
    return {"ok": True, "p": p[idx], "steps": res.stats["steps"],
            "rejected": res.stats["rejected_steps"], "compile_s": res.stats["compile_s"],
            "wall_s": time.perf_counter() - start, "used": res.solver}


def main(log=print):
    refs = {}
    for vd in DEAD_VOLUMES:
        start = time.perf_counter()
        refs[vd], nfev = reference(vd)
        log(f"reference V_d = {vd / ML:g} mL: Radau {nfev} evaluations, "
            f"{time.perf_counter() - start:.1f} s")
    rows = []
    for solver in RUN_SOLVERS:
        first = None
        for vd in DEAD_VOLUMES:
            net = network(vd)
            for rtol, atol in TOLERANCES:
                runs = [one_run(net, solver, rtol, atol)]
                if first is None:  # the call that traced and compiled
                    first = runs[0]
                    runs.append(one_run(net, solver, rtol, atol))
                warm = runs[1:] if len(runs) > 1 else runs
                while len(warm) < WARM and warm[-1]["ok"]:  # a failure is timed once
                    warm.append(one_run(net, solver, rtol, atol))
                r = warm[-1]
                row = {"solver": solver, "dead_volume_ml": vd / ML, "rtol": rtol,
                       "atol": atol, "ok": r["ok"],
                       "warm_s": float(np.median([w["wall_s"] for w in warm])),
                       "first_call_s": first["wall_s"]}
                if r["ok"]:
                    err = np.max(np.abs(r["p"] - refs[vd])) / P_START
                    row.update(steps=r["steps"], rejected=r["rejected"], error=float(err),
                               used=r["used"])
                else:
                    row["error_message"] = r["error"].split("(diffrax")[0].strip()
                    reached = re.search(r"failed at t = ([0-9.eE+-]+) s", r["error"])
                    row["t_failed_s"] = float(reached.group(1)) if reached else None
                rows.append(row)
                log(f"{solver:9s} V_d {vd / ML:6g} mL rtol {rtol:g}: "
                    + (f"{row['steps']:6d} steps ({row['rejected']:5d} rejected), error "
                       f"{row['error']:.1e}, warm {row['warm_s'] * 1e3:8.1f} ms"
                       if r["ok"] else f"failed: {row['error_message']}"))
        log(f"{solver}: first call (trace, compile and run) {first['wall_s']:.1f} s")
    out = {"network": "100 mL at 50 kPa -> 0.5 m x 0.3 mm tube -> V_d -> 40 mm x 2 mm tube "
                      "-> 5 mL, isothermal air, t1 = 20 s",
           "error": "max over 21 output times and the 3 nodes of |P - P_ref| / 50 kPa; "
                    "P_ref: scipy Radau at rtol 1e-12 on the same equations",
           "rows": rows, "untethered_channel": untethered_channel(log),
           "auto_overhead": auto_overhead(log)}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "network_stiffness.json").write_text(json.dumps(out, indent=1))
    plot(out)


def snap_times(res):
    return [[e["kind"], e["t_s"]] for e in res.events if e["kind"].startswith("snap")]


def untethered_channel(log=print):
    """The untethered robot with its body channel as its own node under ``auto`` (see the
    module docstring); the snaps of a tight run and of the lumped scene beside it."""
    scene = load_scene("untethered_channel")
    start = time.perf_counter()
    res = simulate_network(scene)
    first = time.perf_counter() - start
    warm = []
    for _ in range(WARM):
        start = time.perf_counter()
        res = simulate_network(scene)
        warm.append(time.perf_counter() - start)
    tight = simulate_network(scene, solver="kvaerno5", rtol=1e-9, atol=1e-11)
    lumped = simulate_network(load_scene("untethered"))
    ours, ref, lump = snap_times(res), snap_times(tight), snap_times(lumped)
    row = {"solver": res.solver, "choice": res.stats["solver_choice"],
           "steps": res.stats["steps"], "rejected": res.stats["rejected_steps"],
           "first_call_s": first, "warm_s": float(np.median(warm)), "snaps": ours,
           "tight_snaps": ref, "tight_steps": tight.stats["steps"],
           "lumped_solver": lumped.solver, "lumped_snaps": lump,
           "snap_error_s": float(max(abs(a[1] - b[1]) for a, b in zip(ours, ref))),
           "channel_minus_lumped_s": [a[1] - b[1] for a, b in zip(ours, lump)]}
    log(f"untethered_channel auto ({res.solver}): {row['steps']} steps ({row['rejected']} "
        f"rejected), warm {row['warm_s']:.2f} s, first call {first:.1f} s; snaps {ours}; "
        f"against the tight run {row['snap_error_s']:.1e} s; channel - lumped "
        f"{row['channel_minus_lumped_s']}")
    return row


def auto_overhead(log=print):
    """Warm medians of ``auto`` and ``tsit5`` side by side on the non-stiff OVERHEAD_SCENES,
    and the first call of ``auto`` after Tsit5's (the Jacobian's trace and compile)."""
    from metacap_sim.network.description import Network

    rows = []
    for name in OVERHEAD_SCENES:
        scene = load_scene(name)
        net = scene if isinstance(scene, Network) else Network.from_scene(scene)
        first = {s: simulate_network(net, solver=s).stats["compile_s"] for s in ("tsit5", "auto")}
        warm = {"tsit5": [], "auto": []}
        for _ in range(2 * WARM):
            for solver in warm:
                start = time.perf_counter()
                res = simulate_network(net, solver=solver)
                warm[solver].append(time.perf_counter() - start)
                if solver == "auto":
                    used, events = res.solver, len(res.events)
        row = {"scene": name, "auto_solver": used, "events": events,
               "tsit5_compile_s": first["tsit5"], "jacobian_compile_s": first["auto"],
               "tsit5_warm_s": float(np.median(warm["tsit5"])),
               "auto_warm_s": float(np.median(warm["auto"]))}
        rows.append(row)
        log(f"{name}: auto -> {used} ({events} events), warm {row['auto_warm_s'] * 1e3:.1f} ms "
            f"against tsit5 {row['tsit5_warm_s'] * 1e3:.1f} ms; Jacobian compile "
            f"{row['jacobian_compile_s']:.2f} s (tsit5's {row['tsit5_compile_s']:.1f} s)")
    return rows


def root_finders(log=print):
    """Kvaerno5 with each stage root finder on the 0.02 mL chain (see the module docstring)."""
    import os

    os.environ["METACAP_SIM_CACHE_DIR"] = "off"  # one program per root finder, not a kept one
    import diffrax as dfx
    import optimistix as optx

    from metacap_sim.solve import run as solve

    finders = {"chord": lambda rtol, atol: None,
               "newton": lambda rtol, atol: optx.Newton(rtol=rtol, atol=atol),
               "newton_rate": lambda rtol, atol: optx.Newton(rtol=rtol, atol=atol,
                                                             cauchy_termination=False)}
    vd = 0.02 * ML
    ref = reference(vd)[0]
    rows, engine_solver = [], solve._solver
    try:
        for name, finder in finders.items():
            def make(solver, rtol, atol, finder=finder):
                rf = finder(rtol, atol)
                return dfx.Kvaerno5() if rf is None else dfx.Kvaerno5(root_finder=rf)

            solve._solver = make
            solve._COMPILED.clear()
            for rtol, atol in TOLERANCES:
                r = one_run(network(vd), "kvaerno5", rtol, atol)
                row = {"root_finder": name, "rtol": rtol, "ok": r["ok"]}
                if r["ok"]:
                    row.update(steps=r["steps"], rejected=r["rejected"],
                               error=float(np.max(np.abs(r["p"] - ref)) / P_START))
                else:
                    row["error_message"] = r["error"].split("(diffrax")[0].strip()
                rows.append(row)
                log(row)
    finally:
        solve._solver = engine_solver
    (RESULTS / "network_stiffness_root_finders.json").write_text(json.dumps(rows, indent=1))


def plot(out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 4, figsize=(17, 4.2))
    for k, solver in enumerate(RUN_SOLVERS):
        for rtol, ls in ((1e-5, "--"), (1e-8, "-")):
            rows = [r for r in out["rows"] if r["solver"] == solver and r["rtol"] == rtol]
            vd = np.array([r["dead_volume_ml"] for r in rows])
            ok = np.array([r["ok"] for r in rows])
            label = f"{solver} rtol {rtol:g}"
            for a, key in zip(ax, ("steps", "error", "warm_s", "t_failed_s")):
                y = np.array([r.get(key) or np.nan for r in rows], float)
                a.plot(vd, y, ls, marker="o" if key != "t_failed_s" else "x", color=f"C{k}",
                       label=label)
    names = ("accepted steps", "error / 50 kPa", "warm wall time [s] (failed: to the failure)",
             "t reached before max_steps [s]")
    for a, name in zip(ax, names):
        a.set(xscale="log", yscale="log", xlabel="dead volume V_d [mL]", ylabel=name)
    ax[3].set_title(f"failed runs (t1 = {T1:g} s, 4096 steps)")
    ax[3].legend(fontsize=7)
    fig.suptitle("100 mL -> 0.5 m x 0.3 mm -> V_d -> 40 mm x 2 mm -> 5 mL, t1 = 20 s")
    fig.tight_layout()
    fig.savefig(RESULTS / "network_stiffness.png", dpi=120)


if __name__ == "__main__":
    if "--root-finders" in sys.argv:
        root_finders()
    elif "--plot-only" in sys.argv:
        plot(json.loads((RESULTS / "network_stiffness.json").read_text()))
    else:
        main()
