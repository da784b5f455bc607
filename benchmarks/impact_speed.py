"""The impact level's speed (issue 21 targets: one impact run < 50 ms warm; the threshold
speed of 256 designs < 10 ms, vectorised, no ODE), and its accuracy against scipy.

1. One run of the shipped scene ``passive_gripper`` (a 30 g ball at 5.8 m/s on the Flex 80
   cap: contact, snap, separation, closed): the first call (compile, or the persistent cache)
   and the median of 20 warm calls of ``simulate_impact``.
2. The threshold speed v* = sqrt(2 E_b (m + mc)) / m of 256 designs (16 cap thicknesses x 16
   ball masses, E_b proportional to mu t^2 as in notebooks/passive_gripper.ipynb): one
   vectorised ``threshold_speed`` call, median of 200; and, apart, the cost of the barriers
   themselves from 256 force tables (``features()`` of each: exact roots on the interpolant).
3. The snap time at 1.5 x the threshold of a 50 g impactor on a bistable cubic against scipy
   DOP853 on the polynomial (rtol 1e-12), and the wall time of that scipy run.

Run: python benchmarks/impact_speed.py  (writes benchmarks/results/impact_speed.json)
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from metacap_sim.laws.force_law import ForceLaw, get_force_law
from metacap_sim.levels.impact import simulate_impact, threshold_speed
from metacap_sim.network.impact_scene import ForceCap, ImpactScene, Impactor
from metacap_sim.network.scene_file import load_scene

sys.path.insert(0, str(Path(__file__).parent))
from common import RESULTS, median_time  # noqa: E402


def one_run():
    scene = load_scene("passive_gripper")
    start = time.perf_counter()
    run = simulate_impact(scene)
    first = time.perf_counter() - start
    warm, _ = median_time(lambda: simulate_impact(scene), 20)
    return {"first_call_s": first, "warm_median_s": warm, "target_s": 0.05,
            "events": [(e["kind"], e["t_s"]) for e in run.events],
            "steps": run.stats["steps"]}


def thresholds():
    base = get_force_law("passive_gripper_flex80").features().energy_barrier
    t = np.linspace(1.5e-3, 3e-3, 16)
    m = np.linspace(0.01, 0.2, 16)
    tt, mm = np.meshgrid(t, m, indexing="ij")
    barrier = (base * (tt / 2.25e-3) ** 2).ravel()
    masses = mm.ravel()
    vectorised, _ = median_time(lambda: threshold_speed(barrier, masses, 0.003), 200)
    d = np.linspace(0.0, 12e-3, 81)
    laws = [ForceLaw.from_arrays(d, k * d * (1 - d / 4e-3) * (1 - d / 8e-3))
            for k in np.linspace(1e3, 1e4, 256)]
    start = time.perf_counter()
    barriers = [law.features().energy_barrier for law in laws]
    features = time.perf_counter() - start
    assert all(b is not None for b in barriers)
    return {"designs": 256, "threshold_speed_median_s": vectorised, "target_s": 0.01,
            "features_of_256_tables_s": features}


def snap_time_against_scipy():
    k, a, b, m = 2000.0, 4e-3, 8e-3, 0.05
    d = np.linspace(0.0, 12e-3, 81)
    law = ForceLaw.from_arrays(d, k * d * (1 - d / a) * (1 - d / b))
    v = 1.5 * float(threshold_speed(law.features().energy_barrier, m))
    ours = simulate_impact(ImpactScene(ForceCap(law), Impactor(m, v), t1=0.03))

    def rhs(t, y):
        return [y[1], -k * y[0] * (1 - y[0] / a) * (1 - y[0] / b) / m]

    def hit(t, y):
        return y[0] - a
    hit.terminal, hit.direction = True, 1
    start = time.perf_counter()
    sol = solve_ivp(rhs, (0, 0.03), [0.0, v], method="DOP853", rtol=1e-12, atol=1e-15,
                    events=hit)
    scipy_s = time.perf_counter() - start
    t_ref = float(sol.t_events[0][0])
    t_ours = ours.event_time("snap")
    return {"snap_time_s": t_ours, "scipy_snap_time_s": t_ref,
            "relative_difference": abs(t_ours - t_ref) / t_ref, "target": 1e-4,
            "scipy_run_s": scipy_s, "ours_run_s": ours.stats["run_s"]}


def main():
    out = {"one_run": one_run(), "threshold_256": thresholds(),
           "snap_time_vs_scipy": snap_time_against_scipy()}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "impact_speed.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
