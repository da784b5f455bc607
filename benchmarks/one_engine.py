"""The network engine's sweep and dense output (issue 19), side by side in one process:

- sweep: 32 swimmer_channel designs over ``channel.diameter`` through the public ``sweep``
  (one ``jax.vmap`` per segment over the designs) against 32 sequential ``simulate`` calls;
  warm medians and their ratio (target <= 0.25), first calls separate, with the default
  solver (auto) and with Tsit5 on both sides; the largest difference of the snap times at
  the default tolerances and at converged ones (rtol 1e-11: target 1e-8 relative), and the
  load average;
- ceiling: what one ``jax.vmap`` can give on this machine, on the engine's own compiled
  segment (swimmer_channel, Tsit5, 0 to 0.7 s, before the snap): the warm time of one lane
  against 32 identical lanes in one batch, so every lane takes the same steps (no lane waits
  for a slower one, no events apart). ``ideal_ratio`` = batch / (32 x one lane) is the best a
  32-design sweep's solve can reach against 32 single solves; the setup, the events between
  segments and the spread of the lanes' step counts only add to it;
- dense output: swimmer_channel with 2,001 output times against the run without (target
  <= 2x), warm medians, compile separate;
- quadrature: 256 gripper_90mL designs over ``chamber.volume`` through the public ``sweep``
  (model auto: the quadrature level, one vectorised pass) against 256 sequential
  ``simulate`` calls and the quadrature's ``opening_times`` (target < 25 ms warm), warm
  medians of interleaved repeats (wall and CPU time: on a loaded machine the wall time is
  mostly waiting) with the first calls separate, the largest difference of the snap times
  and final states against ``simulate``, and the load average.

Run:  python benchmarks/one_engine.py [sweep|ceiling|dense|quadrature]   (results/one_engine.json;
one case: results/one_engine_CASE.json)
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402

from common import dump  # noqa: E402

REPEAT = 5
DESIGNS = 32


def timed(fn, repeat=REPEAT):
    """(first call's seconds, warm median seconds, warm runs, last result)."""
    start = time.perf_counter()
    out = fn()
    first = time.perf_counter() - start
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        runs.append(time.perf_counter() - start)
    return first, statistics.median(runs), runs, out


def sweep_case():
    from metacap_sim import load_scene, simulate, sweep

    net = load_scene("swimmer_channel")
    diameters = np.linspace(1.2e-3, 2.0e-3, DESIGNS)
    designs = [net.with_parameter("channel.diameter", d) for d in diameters]
    out = {"designs": DESIGNS, "parameter": "channel.diameter 1.2-2.0 mm",
           "load_before": os.getloadavg()}
    # the default solver (auto) and the same explicit solver on both sides
    for label, options in (("", {}), ("tsit5_", {"solver": "tsit5"})):
        first_s, seq_s, seq_runs, seq = timed(lambda o=options: [simulate(d, **o)
                                                                 for d in designs], repeat=3)
        first_v, vmap_s, vmap_runs, vm = timed(lambda o=options: sweep(
            net, None, "channel.diameter", diameters, **o), repeat=3 if label else REPEAT)
        out.update({f"{label}sequential_first_s": first_s, f"{label}sequential_median_s": seq_s,
                    f"{label}sequential_runs_s": seq_runs, f"{label}sweep_first_s": first_v,
                    f"{label}sweep_median_s": vmap_s, f"{label}sweep_runs_s": vmap_runs,
                    f"{label}ratio": vmap_s / seq_s,
                    f"{label}sweep_solvers": vm[0].solver,
                    f"{label}sequential_solvers": sorted({s.solver for s in seq}),
                    f"{label}same_snap_count": _same_count(vm, seq),
                    f"{label}max_snap_time_rel_diff": _snap_diff(vm, seq)})
    out["target_ratio"] = 0.25
    # converged on both sides: the lanes' snap times against the single runs' (at the default
    # tolerances both are accurate to ~1e-7 only, so any change of rounding or solver shows)
    tight = {"rtol": 1e-11, "atol": 1e-13}
    seq = [simulate(d, **tight) for d in designs]
    vm = sweep(net, None, "channel.diameter", diameters, **tight)
    out.update({"converged_tolerances": tight, "converged_same_snap_count": _same_count(vm, seq),
                "converged_max_snap_time_rel_diff": _snap_diff(vm, seq),
                "default_vs_converged_max_rel_error": _snap_diff(
                    [simulate(d) for d in designs], seq),
                "target_snap_time_rel_diff": 1e-8, "load_after": os.getloadavg()})
    return out


def _same_count(results, singles):
    return all(len(r.snap_times) == len(s.snap_times) for r, s in zip(results, singles))


def _snap_diff(results, singles):
    """The largest relative difference of the snap times of two lists of runs."""
    return max((abs(a - b) / b for r, s in zip(results, singles)
                for a, b in zip(r.snap_times, s.snap_times)), default=0.0)


def ceiling_case(t_end=0.7, repeat=7):
    import jax

    from metacap_sim import load_scene
    from metacap_sim.solve.run import _plan, _options

    net = load_scene("swimmer_channel")
    solver, rtol, atol, max_steps = _options("hybrid", "tsit5", None, None, None, net.t1)
    prm = {k: np.asarray(v, np.float64) for k, v in net.parameters().items()}
    one = _plan(net, net.t1, "hybrid", solver, max_steps, None)[1]
    many = _plan(net, net.t1, "hybrid", solver, max_steps, None, batch=DESIGNS)[1]
    tab, y0, gate = one.setup(prm)
    branch = np.zeros(len(one.mdl.caps), np.int64)

    def lanes(tree):
        return jax.tree_util.tree_map(
            lambda a: np.broadcast_to(np.asarray(a), (DESIGNS,) + np.shape(a)).copy(), tree)

    batch = tuple(lanes(a) for a in (prm, tab, y0, branch, gate))

    def single():
        return jax.block_until_ready(one.segment(prm, tab, rtol, atol, 0.0, t_end, y0, branch,
                                                 gate, np.zeros(1), np.zeros(0)))

    def batched():
        p, tb, y, b, g = batch
        return jax.block_until_ready(many.segment(p, tb, rtol, atol, np.zeros(DESIGNS), t_end,
                                                  y, b, g, np.zeros((DESIGNS, 1)),
                                                  np.zeros(0)))

    load = os.getloadavg()
    first_one, _, _, out_one = timed(single, 1)
    first_many, _, _, out_many = timed(batched, 1)
    runs = {"single": [], "batch": []}
    for _ in range(repeat):  # interleaved, so that both see the same load
        for name, call in (("single", single), ("batch", batched)):
            start = time.perf_counter()
            call()
            runs[name].append(time.perf_counter() - start)
    one_s, many_s = (statistics.median(runs[k]) for k in ("single", "batch"))
    steps = int(out_one[4]) + int(out_one[5])
    return {"scene": "swimmer_channel", "solver": solver, "t_end_s": t_end, "lanes": DESIGNS,
            "steps_per_lane": steps, "same_steps_every_lane":
            bool(np.all(np.asarray(out_many[4]) == int(out_one[4]))),
            "single_s": one_s, "batch_s": many_s, "single_us_per_step": one_s / steps * 1e6,
            "batch_us_per_step": many_s / steps * 1e6,
            "lanes_per_step_speedup": DESIGNS * one_s / many_s,
            "ideal_ratio": many_s / (DESIGNS * one_s), "target_ratio": 0.25,
            "first_calls_s": {"single": first_one, "batch": first_many},
            "runs_s": runs, "load_before": load, "load_after": os.getloadavg()}


def dense_case():
    from metacap_sim import load_scene, simulate

    net = load_scene("swimmer_channel")
    times = np.linspace(0.0, net.t1, 2001)
    first_n, plain_s, plain_runs, plain = timed(lambda: simulate(net))
    first_d, dense_s, dense_runs, dense = timed(lambda: simulate(net, save_at=times))
    return {"output_times": times.size, "plain_first_s": first_n, "plain_median_s": plain_s,
            "plain_runs_s": plain_runs, "dense_first_s": first_d, "dense_median_s": dense_s,
            "dense_runs_s": dense_runs, "ratio": dense_s / plain_s, "target_ratio": 2.0,
            "plain_solve_s": plain.stats["run_s"], "dense_solve_s": dense.stats["run_s"],
            "dense_observe_s": dense.stats["observe_s"],
            "snap_time_rel_diff": abs(dense.snap_times[0] - plain.snap_times[0])
            / plain.snap_times[0]}


def quadrature_case(repeat=7):
    from metacap_sim import load_scene, simulate, sweep
    from metacap_sim.levels.quasistatic import opening_times

    scene = load_scene("gripper_90mL")
    volumes = np.linspace(30e-6, 200e-6, 256)
    designs = [scene.with_parameter("chamber.volume", v) for v in volumes]
    calls = {"sweep": lambda: sweep(scene, None, "chamber.volume", volumes),
             "simulate_256": lambda: [simulate(d) for d in designs],
             "opening_times": lambda: opening_times(scene, "chamber.volume", volumes)}
    load = os.getloadavg()
    first, runs, cpu, out = {}, {name: [] for name in calls}, {name: [] for name in calls}, {}
    for name, call in calls.items():
        start = time.perf_counter()
        out[name] = call()
        first[name] = time.perf_counter() - start
    for _ in range(repeat):  # interleaved, so that every call sees the same load
        for name, call in calls.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            call()
            runs[name].append(time.perf_counter() - start)
            cpu[name].append(time.process_time() - start_cpu)
    median = {name: statistics.median(r) for name, r in runs.items()}
    cpu = {name: statistics.median(r) for name, r in cpu.items()}
    swept, single = out["sweep"], out["simulate_256"]
    snaps = [(a.snap_times, b.snap_times) for a, b in zip(swept, single)]
    finals = [abs(a.final()[k] - b.final()[k]) / abs(b.final()[k])
              for a, b in zip(swept, single) for k in ("p_gauge_pa", "cap_dv_m3", "gas_mass_kg")]
    return {"designs": volumes.size, "parameter": "chamber.volume 30-200 mL",
            "load_before": load, "load_after": os.getloadavg(),
            **{f"{name}_first_s": first[name] for name in calls},
            **{f"{name}_median_s": median[name] for name in calls},
            **{f"{name}_runs_s": runs[name] for name in calls},
            **{f"{name}_cpu_median_s": cpu[name] for name in calls},
            "target_sweep_s": 0.025,
            "sweep_over_simulate_256": median["sweep"] / median["simulate_256"],
            "sweep_over_opening_times": median["sweep"] / median["opening_times"],
            "snapping_designs": sum(bool(a) for a, _ in snaps),
            "same_snap_count": all(len(a) == len(b) for a, b in snaps),
            "max_snap_time_rel_diff": max((abs(x - y) / y for a, b in snaps
                                           for x, y in zip(a, b)), default=0.0),
            "max_final_rel_diff": max(finals)}


def main():
    cases = {"sweep": sweep_case, "ceiling": ceiling_case, "dense": dense_case, "quadrature": quadrature_case}
    chosen = sys.argv[1:] or list(cases)
    out = {name: cases[name]() for name in chosen}
    dump("one_engine.json" if len(chosen) == len(cases) else f"one_engine_{chosen[0]}.json",
         out)
    for name, case in out.items():
        print(name, {k: v for k, v in case.items() if not k.endswith("runs_s")})


if __name__ == "__main__":
    main()
