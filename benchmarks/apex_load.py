"""The cap under an apex load (metacap_sim.laws.cap_load): the cost of one F-delta curve on each
cap level, and the two levels' force maximum side by side.

Case: the thin cap of the Reissner check (plain, R = 30 mm, t = 0.3 mm, phi = 30 deg,
incompressible neo-Hookean mu = 0.36 MPa), pushed at its apex to delta = 2 H (8.04 mm, the
apex at the mirror image of its start): through the inverted dimple's force maximum and
minimum. Shell: 120 segments, a point load. Solid: 30 Q9 elements along, 2 through the
thickness, the load on a disc of radius t (a solid cannot carry a point load).

Times: the first call of each level (the solid's includes its JAX compilation of that mesh)
and the median of 3 warm calls, in one process, one level after the other; compile_s = first
call minus the warm median. Wall and CPU time of the process both: on a shared machine the
wall time grows with the load, the CPU time much less.

Run:  python benchmarks/apex_load.py   (results/apex_load.json; about 2 min on 2 cores)

Measured (2 cores, load average ~14 from other work: wall times 3-4 x the CPU times):
shell, 166 steps: first call 10.0 s wall / 2.8 s CPU, warm median 9.0 s wall / 2.7 s CPU
(16 ms CPU per step); solid, 189 steps: first call 40.9 s / 10.6 s CPU, warm median
34.4 s / 8.4 s CPU (44 ms CPU per step; compilation ~2.2 s CPU). Initial stiffness 1.0212
(shell, point load) and 1.0149 (solid, a = t) of Reissner's; force maximum 12.322 mN at
6.270 mm (shell) and 12.325 mN at 6.278 mm (solid).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import dump

from metacap_sim.laws.cap_load import apex_load_curve, reissner_stiffness
from metacap_sim.laws.shell import DEG, CapGeometry, NeoHookean

MU = 0.36e6
CAP = CapGeometry.plain(radius=0.030, angle=30 * DEG, thickness=0.3e-3)
LEVELS = {"shell": {"model": "shell", "elements": 120},
          "solid": {"model": "solid", "elements": 30, "layers": 2}}
REPEATS = 3


def curve(options):
    """(wall time [s], CPU time of this process [s], the path) of one F-delta curve."""
    start, cpu = time.perf_counter(), time.process_time()
    path = apex_load_curve(CAP, NeoHookean(MU), **options)
    return time.perf_counter() - start, time.process_time() - cpu, path


def main():
    k_r = reissner_stiffness(3 * MU, 0.5, CAP.thickness, CAP.radius)
    out = {"case": "plain cap R = 30 mm, t = 0.3 mm, phi = 30 deg, mu = 0.36 MPa, "
                   "delta to 2 H", "reissner_stiffness_n_per_m": k_r, "levels": {}}
    for name, options in LEVELS.items():
        first, first_cpu, path = curve(options)
        runs = [curve(options)[:2] for _ in range(REPEATS)]
        warm = statistics.median(r[0] for r in runs)
        warm_cpu = statistics.median(r[1] for r in runs)
        (d_peak, f_peak), = path.peaks[:1] or [(None, None)]
        row = {"mesh": path.metadata["mesh"], "load_radius_m": path.load_radius,
               "steps": path.steps, "first_call_s": first, "warm_median_s": warm,
               "compile_s": first - warm, "ms_per_step": 1e3 * warm / path.steps,
               "first_call_cpu_s": first_cpu, "warm_median_cpu_s": warm_cpu,
               "compile_cpu_s": first_cpu - warm_cpu,
               "initial_stiffness_n_per_m": path.initial_stiffness,
               "stiffness_over_reissner": path.initial_stiffness / k_r,
               "force_peak": {"delta_m": d_peak, "force_n": f_peak},
               "force_valleys": [{"delta_m": d, "force_n": f} for d, f in path.valleys]}
        out["levels"][name] = row
        print(f"{name}: {row['mesh']}, {path.steps} steps, first {first:.2f} s, warm median "
              f"{warm:.2f} s ({row['ms_per_step']:.0f} ms/step; CPU {first_cpu:.2f} s, "
              f"{warm_cpu:.2f} s); k/k_Reissner = "
              f"{row['stiffness_over_reissner']:.4f}; peak F = {f_peak:.5g} N at "
              f"{d_peak * 1e3:.4g} mm", flush=True)
    dump("apex_load.json", out)


if __name__ == "__main__":
    main()
