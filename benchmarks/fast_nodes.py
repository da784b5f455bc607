"""Fast nodes as algebraic nodes (issue 20): the error of the reduction against the full stiff
solve, its order in the node's volume, and what it saves.

The chain of ``benchmarks/network_stiffness.py``: 100 mL at 50 kPa gauge -> 0.5 m x 0.3 mm
tube -> a dead node of volume V_d -> 40 mm x 2 mm tube -> 5 mL, isothermal air, t1 = 20 s.
For V_d in {2, 0.2, 0.02, 0.002} mL the dead node runs as an algebraic node
(:mod:`metacap_sim.levels.fast_nodes`; here its capacity limit is lifted so that all four are
reduced: by default the 2 and 0.2 mL nodes, 0.4 and 0.04 of the end's content, stay in the
state). The full stiff solve is the scipy Radau reference of ``network_stiffness.reference``
(rtol 1e-12 on the full model's equations); beside it the full model in the engine with
``reduce_fast_nodes=False``: Kvaerno5 at rtol 1e-10, atol 1e-12 with a budget of 1e5 steps
(a cross-check: at 0.002 mL its Newton stalls on round-off and it fails; at 1e-8 its own error
is 6e-7) and under ``auto`` at the default tolerances (its cost). Errors at the 20 output
times after t = 0 (at t = 0 the full model's node starts at ambient, off its slow manifold: a
layer of a few tau) and at t = 20 s, max over the three nodes of |P - P_full| / 50 kPa; the
slope of log(error) against log(V_d) over the three smallest volumes. Wall times: warm medians of
``WARM`` calls side by side; the first calls (trace, compile, run) apart.

Then cold starts of the 0.02 mL chain in fresh processes, wall and CPU time with the load
averages: ``metacap-sim simulate <chain.toml> --json`` (its node reduced) and
``simulate_network`` with ``reduce_fast_nodes`` True and False (Kvaerno5), each first with an
empty cache folder (``METACAP_SIM_CACHE_DIR`` a new temporary folder: every program traced and
compiled), then ``WARM`` times with that folder filled (the house's cold start: a new process,
caches warm).

Run:  python benchmarks/fast_nodes.py   (about 5-8 minutes on the 2-core machine)
Writes results/fast_nodes.json. Not run by the tests.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from network_stiffness import P_START, TIMES, network, reference  # noqa: E402

from metacap_sim.errors import SolverError  # noqa: E402
from metacap_sim.levels import fast_nodes  # noqa: E402
from metacap_sim.solve.run import simulate_network  # noqa: E402

RESULTS = Path(__file__).parent / "results"
ML = 1e-6
DEAD_VOLUMES = [2.0 * ML, 0.2 * ML, 0.02 * ML, 0.002 * ML]
WARM = 3
TIGHT_STEPS = 100_000  # the reference's step budget (0.002 mL at rtol 1e-10 needs > 4096)
NODES = ("supply", "dead", "end")
CLI = str(Path(sys.executable).parent / "metacap-sim")
CHAIN_TOML = """name = "dead_chain"
t1 = "20 s"
[components.supply]
type = "chamber"
volume = "100 mL"
pressure = "50 kPa"
[components.long]
type = "tube"
length = "0.5 m"
diameter = "0.3 mm"
[components.dead]
type = "chamber"
volume = "0.02 mL"
[components.short]
type = "tube"
length = "40 mm"
diameter = "2 mm"
[components.end]
type = "chamber"
volume = "5 mL"
[[connections]]
from = "supply"
to = "dead"
via = "long"
[[connections]]
from = "dead"
to = "end"
via = "short"
"""


def pressures(res):
    idx = np.searchsorted(res.t, TIMES)
    return np.stack([res.nodes[n]["p_gauge"][idx] for n in NODES], axis=1)


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def warm_median(fn):
    """(wall, CPU) medians [s] of WARM calls of ``fn`` (the CPU time of every thread: on a
    loaded machine the wall time is mostly waiting)."""
    walls, cpus = [], []
    for _ in range(WARM):
        cpu = time.process_time()
        walls.append(timed(fn)[1])
        cpus.append(time.process_time() - cpu)
    return float(np.median(walls)), float(np.median(cpus))


def errors(p, p_ref):
    gap = np.abs(p - p_ref) / P_START
    return float(gap[1:].max()), float(gap[-1].max())


def volumes(log=print):
    rows = []
    for vd in DEAD_VOLUMES:
        net = network(vd)

        def reduced():
            return simulate_network(net, save_at=TIMES)

        def full_auto():
            return simulate_network(net, save_at=TIMES, reduce_fast_nodes=False)

        try:
            full, full_first = timed(lambda: simulate_network(
                net, save_at=TIMES, solver="kvaerno5", rtol=1e-10, atol=1e-12,
                max_steps=TIGHT_STEPS, reduce_fast_nodes=False))
        except SolverError as err:  # at 0.002 mL: its Newton stalls on round-off
            full, full_first = None, str(err).split("(diffrax")[0].strip()
        red, red_first = timed(reduced)
        auto, auto_first = timed(full_auto)
        radau = reference(vd)[0]
        p_red = pressures(red)
        row = {"dead_volume_ml": vd / ML, "reduced": red.stats["fast_nodes"]["reduced"],
               "reduced_solver": red.solver, "reduced_steps": red.stats["steps"],
               "reduced_rejected": red.stats["rejected_steps"],
               "error": errors(p_red, radau)[0], "error_t20": errors(p_red, radau)[1],
               "error_vs_kvaerno5": None if full is None else errors(p_red, pressures(full))[0],
               "kvaerno5_tight_vs_radau": None if full is None else errors(pressures(full),
                                                                           radau)[0],
               "full_auto_solver": auto.solver, "full_auto_steps": auto.stats["steps"],
               "full_auto_vs_radau": errors(pressures(auto), radau)[0],
               "first_call_s": {"kvaerno5_tight": full_first, "reduced": red_first,
                                "full_auto": auto_first},
               "reduced_stats_s": {k: red.stats[k] for k in ("setup_s", "run_s", "observe_s")},
               "load": os.getloadavg()}
        row["reduced_warm_s"], row["reduced_warm_cpu_s"] = warm_median(reduced)
        row["full_auto_warm_s"], row["full_auto_warm_cpu_s"] = warm_median(full_auto)
        rows.append(row)
        log(f"V_d {vd / ML:6g} mL: reduced ({row['reduced_solver']}, {row['reduced_steps']} "
            f"steps) error {row['error']:.2e} vs the full solve (t = 20 s: "
            f"{row['error_t20']:.2e}), {row['error_vs_kvaerno5']} vs Kvaerno5 tight; warm "
            f"{row['reduced_warm_s'] * 1e3:.1f} ms (CPU {row['reduced_warm_cpu_s'] * 1e3:.1f}) "
            f"against the full model's {row['full_auto_warm_s'] * 1e3:.1f} ms (CPU "
            f"{row['full_auto_warm_cpu_s'] * 1e3:.1f}; {row['full_auto_solver']}, "
            f"{row['full_auto_steps']} steps); load {row['load'][0]:.1f}")
    small = rows[1:]
    slope = np.polyfit(np.log([r["dead_volume_ml"] for r in small]),
                       np.log([r["error"] for r in small]), 1)[0]
    log(f"slope of log(error) on log(V_d), 0.2 to 0.002 mL: {slope:.2f}")
    return rows, float(slope)


PYTHON_RUN = ("import sys; sys.path.insert(0, {bench!r}); from network_stiffness import network; "
              "from metacap_sim import simulate_network; "
              "simulate_network(network(0.02e-6), reduce_fast_nodes={reduce})")


def fresh(command, env):
    """(wall, CPU of the child) [s] and the load of one run of ``command`` in a new process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode:
        raise RuntimeError(done.stderr[-2000:])
    return {"wall_s": wall, "cpu_s": cpu, "load": os.getloadavg()}, done.stdout


def cold(command, folder, log, name):
    """The runs of ``command`` in fresh processes: the first with an empty cache folder
    (``METACAP_SIM_CACHE_DIR`` a new folder: every program traced and compiled), then WARM
    with it filled (the house's cold start: a new process, caches warm)."""
    env = {**os.environ, "METACAP_SIM_CACHE_DIR": str(Path(folder) / name)}
    runs = [fresh(command, env) for _ in range(1 + WARM)]
    row = {"empty_cache": runs[0][0], "warm_cache": [r[0] for r in runs[1:]],
           "warm_cache_median_s": float(np.median([r[0]["wall_s"] for r in runs[1:]])),
           "warm_cache_median_cpu_s": float(np.median([r[0]["cpu_s"] for r in runs[1:]]))}
    log(f"{name}: empty cache {row['empty_cache']['wall_s']:.1f} s (CPU "
        f"{row['empty_cache']['cpu_s']:.1f} s, load {row['empty_cache']['load'][0]:.1f}), "
        f"caches warm {row['warm_cache_median_s']:.1f} s (CPU "
        f"{row['warm_cache_median_cpu_s']:.1f} s)")
    return row, runs[-1][1]


def cold_cli(log=print):
    """The 0.02 mL chain in fresh processes (module docstring): the CLI (its node reduced),
    and simulate_network with and without the reduction."""
    bench = str(Path(__file__).parent)
    with tempfile.TemporaryDirectory() as folder:
        scene = Path(folder) / "chain.toml"
        scene.write_text(CHAIN_TOML)
        cli, out = cold([CLI, "simulate", str(scene), "--json"], folder, log, "cli")
        cli["solver"] = json.loads(out).get("solver")
        rows = {"cli": cli}
        for reduce in (True, False):
            code = PYTHON_RUN.format(bench=bench, reduce=reduce)
            rows[f"python_reduce_{reduce}"] = cold([sys.executable, "-c", code], folder, log,
                                                   f"python_reduce_{reduce}")[0]
    return rows


def main(log=print):
    capacity = fast_nodes.CAPACITY_FRACTION
    fast_nodes.CAPACITY_FRACTION = 1.0  # every volume of the sweep reduced (docstring)
    try:
        rows, slope = volumes(log)
    finally:
        fast_nodes.CAPACITY_FRACTION = capacity
    out = {"network": "100 mL at 50 kPa -> 0.5 m x 0.3 mm tube -> V_d -> 40 mm x 2 mm tube "
                      "-> 5 mL, isothermal air, t1 = 20 s",
           "error": "max over the 20 output times after t = 0 and the 3 nodes of |P - P_full| "
                    "/ 50 kPa; P_full: scipy Radau at rtol 1e-12 on the full model",
           "rows": rows, "slope": slope, "cold_cli": cold_cli(log)}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "fast_nodes.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
