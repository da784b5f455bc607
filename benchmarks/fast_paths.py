"""Fast paths: 256 gripper designs under jax.vmap (the public ``sweep`` at the hybrid level)
against 256 sequential ``simulate`` runs; cold CLI start of ``simulate`` with a warm persistent compilation cache and
with the cache off; cold CLI start of the quasi-static valve (and whether it imports JAX).

Run:  python benchmarks/fast_paths.py   (results/fast_paths.json)
This process uses the library as shipped (public API only).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402

from common import dump, failure_text  # noqa: E402

CLI = str(Path(sys.executable).parent / "metacap-sim")
N = 256
VALVE_ARGS = ["valve", "--model", "quasistatic", "--inflow", "5e-6", "--orifice-c", "2e-9",
              "--json"]


def cold(args, repeat, env=None):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        proc = subprocess.run(args, capture_output=True, text=True,
                              env={**os.environ, **(env or {})})
        times.append(time.perf_counter() - start)
        if proc.returncode:
            return {"failure": proc.stderr[-400:]}
    return {"median_s": statistics.median(times), "runs_s": times}


def vmap_designs():
    from metacap_sim import simulate, sweep
    from metacap_sim.network.scene_file import load_scene
    from metacap_sim.solve.run import DEFAULT_SOLVER

    scene = load_scene("gripper_90mL")
    v0 = np.linspace(30e-6, 120e-6, N)
    out = {"designs": N, "parameter": "chamber.volume 30-120 mL", "model": "hybrid",
           "solver": DEFAULT_SOLVER["hybrid"], "t1_s": 5.0}
    try:
        start = time.perf_counter()
        first = sweep(scene, 5.0, "chamber.volume", v0, model="hybrid")
        out["first_call_s"] = time.perf_counter() - start
        out["compile_s"] = first[0].stats["compile_s"]
        runs, walls = [], []
        for _ in range(3):
            start = time.perf_counter()
            res = sweep(scene, 5.0, "chamber.volume", v0, model="hybrid")
            walls.append(time.perf_counter() - start)
            runs.append(res[0].stats["run_s"])
        out["warm_vmapped_solve_s"] = statistics.median(runs)
        out["warm_sweep_call_s"] = statistics.median(walls)
        snaps_v = [r.snap_times[0] if r.snap_times else None for r in res]
    except Exception as err:  # noqa: BLE001
        out["vmap_failure"] = failure_text(err)
        snaps_v = None
    # sequential: one compile, then 256 warm simulate() calls
    simulate(scene.with_parameter("chamber.volume", v0[0]), 5.0, model="hybrid")
    solve, start, snaps_s = 0.0, time.perf_counter(), []
    for v in v0:
        r = simulate(scene.with_parameter("chamber.volume", v), 5.0, model="hybrid")
        solve += r.stats["run_s"]
        snaps_s.append(r.snap_times[0] if r.snap_times else None)
    out["sequential_simulate_wall_s"] = time.perf_counter() - start
    out["sequential_solve_sum_s"] = solve
    if snaps_v is not None:
        diffs = [abs(a - b) for a, b in zip(snaps_v, snaps_s) if a is not None and b is not None]
        out["max_snap_time_diff_vmap_vs_sequential_s"] = max(diffs) if diffs else None
        out["snapping_designs"] = sum(s is not None for s in snaps_s)
        if "warm_vmapped_solve_s" in out:
            out["speedup_solve"] = out["sequential_solve_sum_s"] / out["warm_vmapped_solve_s"]
            out["speedup_end_to_end"] = (out["sequential_simulate_wall_s"]
                                         / out["warm_sweep_call_s"])
    return out


def imports_of_valve_cli():
    code = ("import sys\nfrom metacap_sim.cli import main\ntry:\n    main(%r)\n"
            "except SystemExit:\n    pass\nprint('IMPORTS', 'jax' in sys.modules, "
            "'CoolProp' in sys.modules, 'diffrax' in sys.modules, file=sys.stderr)"
            % (VALVE_ARGS,))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    line = [x for x in proc.stderr.splitlines() if x.startswith("IMPORTS")]
    if not line:
        return {"failure": proc.stderr[-300:]}
    _, jax, coolprop, diffrax = line[0].split()
    return {"jax": jax == "True", "CoolProp": coolprop == "True", "diffrax": diffrax == "True"}


def main(log=print):
    out = {}
    out["vmap"] = vmap_designs()
    log(f"vmap: {out['vmap']}")
    sim = [CLI, "simulate", "gripper_90mL"]
    cold(sim, 1)  # fills the persistent cache for this command
    out["cli_simulate_warm_cache"] = cold(sim, 3)
    out["cli_simulate_cache_off"] = cold(sim, 2, env={"METACAP_SIM_CACHE_DIR": "off"})
    out["cli_valve_quasistatic_json"] = cold([CLI, *VALVE_ARGS], 5)
    out["cli_valve_quasistatic_imports"] = imports_of_valve_cli()
    out["targets"] = {
        "vmap_256_under_100ms_warm": out["vmap"].get("warm_vmapped_solve_s"),
        "valve_cli_cold_under_1s": out["cli_valve_quasistatic_json"].get("median_s"),
        "simulate_cli_cold_warm_cache_under_5s": out["cli_simulate_warm_cache"].get("median_s"),
    }
    log(f"cli: {out['targets']}, cache off {out['cli_simulate_cache_off']}")
    dump("fast_paths.json", out)
    return out


if __name__ == "__main__":
    main()
