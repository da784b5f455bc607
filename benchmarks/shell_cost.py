"""Accuracy against cost of the cap shell model (metacap_sim.laws.shell): the first pressure peak
against the number of segments along the meridian, the time of one curve, and issue 11's
speed target (one curve of the paper's metacap < 10 s cold, < 2 s warm).

Cases (incompressible neo-Hookean, mu = 0.36 MPa, R = 30 mm):
- ``thin``: the paper's thin cap t/R = 0.075, traced to a few steps past its first peak;
- ``metacap_layer``: the paper's metacap with the default rib model (bonded layer), the whole
  curve (its only pressure maximum lies past eversion, so the whole curve is the cost);
- ``metacap_beam``: the same with rib_model="beam" (a snap near dV = 6.4 mL), to the peak.
Reference: Richardson extrapolation of 240 and 480 segments with the order observed on
120/240/480 (2.0 for the plain cap; about 1 for the ribbed ones, whose stiffness jumps at the
rib edges). Error = |P_peak -
P_ref| / P_ref; the observed order is the log-log slope between successive meshes.

Times: warm = median of 3 in-process calls of ``solve_cap`` (after one call), cold = a fresh
``python`` process that imports the library and solves one curve (median of 3), and a fresh
``metacap-sim cap --json`` (median of 3). Each warm curve time of the sweep is one call.

Run:  python benchmarks/shell_cost.py   (results/shell_cost.json, results/shell_cost.png; about
3 min; ``--plot-only`` redraws the figure from the JSON)

Measured (2 shared cores): first-peak error at the default 120 segments 6.0e-4 (thin),
2.5e-3 (metacap, layer ribs), 4.4e-3 (metacap, beam ribs); observed orders 2.00, 1.33, 0.89;
one metacap curve 1.45 s warm, 1.96 s in a fresh python process, 2.11 s for a fresh
``metacap-sim cap --json``: the issue's target (< 10 s cold, < 2 s warm) is met.
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import RESULTS, dump

from metacap_sim.laws.shell import CapGeometry, NeoHookean, solve_cap

ELEMENTS = [20, 30, 40, 60, 80, 120, 160, 240, 320, 480]
CASES = {
    "thin": (CapGeometry.plain(), {"stop_after_first_peak": True}),
    "metacap_layer": (CapGeometry(), {}),
    "metacap_beam": (CapGeometry(), {"rib_model": "beam", "stop_after_first_peak": True}),
}
CLI = str(Path(sys.executable).parent / "metacap-sim")
COLD_SCRIPT = ("import time; t = time.perf_counter(); "
               "from metacap_sim.laws.shell import CapGeometry, NeoHookean, solve_cap; "
               "p = solve_cap(CapGeometry(), NeoHookean()); "
               "print(time.perf_counter() - t, p.solve_s)")


def sweep(geometry, options):
    rows = []
    for n in ELEMENTS:
        start = time.perf_counter()
        path = solve_cap(geometry, NeoHookean(), elements=n, **options)
        wall = time.perf_counter() - start
        dv, p = path.peaks[0]
        rows.append({"elements": path.elements, "requested": n, "peak_dv_m3": dv,
                     "peak_p_pa": p, "time_s": wall, "steps": path.steps})
        print(f"  {n:4d} segments  P_peak = {p:12.6f} Pa  dV = {dv * 1e6:9.6f} mL  "
              f"{wall:6.2f} s", flush=True)
    # observed order from 120, 240, 480 segments (ratio 2), then Richardson with that order
    f = {r["requested"]: (r["peak_p_pa"], r["peak_dv_m3"]) for r in rows}
    order = math.log2(abs(f[120][0] - f[240][0]) / abs(f[240][0] - f[480][0]))
    order_v = math.log2(abs(f[120][1] - f[240][1]) / abs(f[240][1] - f[480][1]))
    p_ref = f[480][0] + (f[480][0] - f[240][0]) / (2 ** order - 1)
    v_ref = f[480][1] + (f[480][1] - f[240][1]) / (2 ** order_v - 1)
    for r in rows:
        r["p_error"] = abs(r["peak_p_pa"] - p_ref) / abs(p_ref)
        r["dv_error"] = abs(r["peak_dv_m3"] - v_ref) / abs(v_ref)
    orders = [math.log(rows[k]["p_error"] / rows[k + 1]["p_error"])
              / math.log(rows[k + 1]["elements"] / rows[k]["elements"])
              for k in range(len(rows) - 2)]
    print(f"  observed order (120/240/480): P {order:.2f}, dV {order_v:.2f}", flush=True)
    return {"rows": rows, "p_ref_pa": p_ref, "dv_ref_m3": v_ref, "order_p": order,
            "order_dv": order_v, "local_orders_p": orders}


def warm_time(repeat=3):
    solve_cap(CapGeometry(), NeoHookean(), elements=40)
    times, steps = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        path = solve_cap(CapGeometry(), NeoHookean())
        times.append(time.perf_counter() - start)
        steps = path.steps
    return {"median_s": statistics.median(times), "runs_s": times, "elements": path.elements,
            "steps": steps}


def cold_times(repeat=3):
    py, cli = [], []
    inner = []
    for _ in range(repeat):
        start = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", COLD_SCRIPT], capture_output=True,
                             text=True, check=True, env=os.environ)
        py.append(time.perf_counter() - start)
        inner.append([float(x) for x in out.stdout.split()])
        start = time.perf_counter()
        subprocess.run([CLI, "cap", "--json"], capture_output=True, text=True, check=True)
        cli.append(time.perf_counter() - start)
    return {"python_process_s": statistics.median(py), "python_runs_s": py,
            "import_and_solve_in_process_s": statistics.median([a for a, _ in inner]),
            "cli_cap_json_s": statistics.median(cli), "cli_runs_s": cli}


def plot(results, filename):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.3))
    for name, res in results["cases"].items():
        rows = res["rows"][:-1]
        n = [r["elements"] for r in rows]
        ax.loglog(n, [r["p_error"] for r in rows], "o-", label=name)
        ax2.loglog([r["time_s"] for r in rows], [r["p_error"] for r in rows], "o-", label=name)
    n = [20, 480]
    ax.loglog(n, [1e-2 * (20 / x) ** 2 for x in n], "k:", label="slope -2")
    ax.loglog(n, [1e-2 * (20 / x) for x in n], "k-.", lw=0.8, label="slope -1")
    ax.set(xlabel="segments along the meridian", ylabel="relative error of the first peak P",
           title="mesh convergence (reference: Richardson)")
    ax2.axvline(2.0, color="tab:red", lw=0.8, ls="--", label="warm target 2 s")
    ax2.set(xlabel="time of one curve [s] (warm)", ylabel="relative error of the first peak P",
            title="accuracy against cost")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    ax.set_xticks([20, 40, 80, 160, 320])
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax2.xaxis.set_minor_formatter(NullFormatter())
    for a in (ax, ax2):
        a.legend(fontsize=8)
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(filename, dpi=120)
    plt.close(fig)


def main():
    results = {"machine_cpus": os.cpu_count(), "cases": {}}
    for name, (geometry, options) in CASES.items():
        print(name, flush=True)
        results["cases"][name] = sweep(geometry, options)
    results["warm_metacap_default"] = warm_time()
    results["cold_metacap_default"] = cold_times()
    warm = results["warm_metacap_default"]["median_s"]
    cold = results["cold_metacap_default"]
    results["target"] = {"cold_limit_s": 10.0, "warm_limit_s": 2.0,
                         "cold_s": cold["cli_cap_json_s"], "warm_s": warm,
                         "met": cold["cli_cap_json_s"] < 10.0 and warm < 2.0}
    print(f"warm metacap curve (120 segments): {warm:.2f} s; cold: python "
          f"{cold['python_process_s']:.2f} s, "
          f"metacap-sim cap --json {cold['cli_cap_json_s']:.2f} s", flush=True)
    dump("shell_cost.json", results)
    plot(results, RESULTS / "shell_cost.png")


if __name__ == "__main__":
    if "--plot-only" in sys.argv:  # redraw from results/shell_cost.json
        import json

        plot(json.loads((RESULTS / "shell_cost.json").read_text()), RESULTS / "shell_cost.png")
    else:
        main()
