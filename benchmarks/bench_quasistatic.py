"""Speed of the algebraic (quasi-static) level: cold CLI start and warm vectorised sweeps.

Run:  python benchmarks/bench_quasistatic.py   (writes benchmarks/results/quasistatic.json)

Figures are medians of repeated runs measured side by side in this one process; the machine is
noisy, so compare ratios within a run rather than numbers across runs.
"""

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from metacap_sim import PVLaw, get_law, predict_snap

RESULTS = Path(__file__).parent / "results"
CLI = str(Path(sys.executable).parent / "metacap-sim")


def median_time(fn, repeat=7):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def cold_cli(args, repeat=5):
    return median_time(lambda: subprocess.run([CLI, *args], check=True, capture_output=True),
                       repeat)


def main():
    volumes = ",".join(f"{v:.4f}" for v in np.geomspace(5, 200, 100))
    out = {"cold_cli_s": {
        "energy --v0 <100 volumes> --json": cold_cli(["energy", "--v0", volumes, "--json"]),
        "valve --inflow 2e-6,5e-6,1e-5 --orifice-c 2e-9 --json":
            cold_cli(["valve", "--inflow", "2e-6,5e-6,1e-5", "--orifice-c", "2e-9", "--json"]),
        "python -c 'import metacap_sim'": median_time(lambda: subprocess.run(
            [sys.executable, "-c", "import metacap_sim"], check=True), 5),
    }}
    law = get_law("metacap_fig1")
    sweep = {}
    for n in (100, 1_000, 10_000, 100_000):
        v0 = np.geomspace(5e-6, 2e-4, n)
        predict_snap(law, v0)
        sweep[n] = median_time(lambda: predict_snap(law, v0), 5 if n < 100_000 else 7)
    out["warm_predict_snap_s_by_volumes"] = sweep
    table = {}
    v0 = np.geomspace(5e-6, 2e-4, 10_000)
    for m in (100, 400, 1600, 4000):
        grid = np.linspace(0, law.dv_max, m)
        resampled = PVLaw.from_arrays(grid, law.pressure(grid), name=f"fig1_{m}")
        predict_snap(resampled, v0)
        table[m] = median_time(lambda: predict_snap(resampled, v0), 5)
    out["warm_predict_snap_10k_volumes_s_by_table_points"] = table
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "quasistatic.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
