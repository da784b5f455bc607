"""Users' tables at scale: cold CLI time of ``characterize`` and ``energy --v0 10`` on tables
of 1e4 to 1e6 rows (the paper's law printed with 8 significant digits), and where the time
goes in one process (read, interpolate, features, snap); plus the accuracy of ``auto``
against ``cubic`` on the same law printed with 4 digits or with 0.01 % noise.

Every 1e6-row table must meet the 5 s target, not only a clean one: ``MILLION`` are the
paper's law at 1e6 rows as users' exports come (issue 23, where one such table took 472 s in
``energy``): pressures with 12 significant digits (``auto`` keeps the C2 spline, whose slope
wiggles at thousands of places along the descending branch), rounded to 0.01 kPa (a
staircase: ~60 rows share each value), with 0.01 % noise, and volumes printed with 7 digits
(their rounding is noise on the slope). Each gets the cold ``characterize`` and
``energy --v0 10,90`` with wall and CPU time, and the in-process stages.

Run:  python benchmarks/large_tables.py            (results/large_tables.json and .png)
      python benchmarks/large_tables.py --profile "0.01 kPa"   (cProfile of one table's
      load, features and snap: where the time goes)
"""

from __future__ import annotations

import cProfile
import pstats
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402

from common import dump  # noqa: E402

CLI = str(Path(sys.executable).parent / "metacap-sim")
ROWS = (10_000, 100_000, 1_000_000)
REPEAT = 3


# name: (significant digits of P in kPa, of dV in mL, relative noise, rounding step in kPa)
MILLION = {"12 digits": (12, 10, 0.0, None), "0.01 kPa": (10, 10, 0.0, 0.01),
           "0.01 % noise": (10, 10, 1e-4, None), "dV with 7 digits": (10, 7, 0.0, None)}


def write_table(path, law, rows, digits=8, noise=0.0, dv_digits=None, step=None):
    dv = np.linspace(0, law.dv_max, rows)
    p = law.pressure(dv) * (1 + noise * np.random.default_rng(0).standard_normal(rows))
    p[0] = 0.0
    p_kpa = p / 1e3 if step is None else np.round(p / 1e3 / step) * step
    fmt = (f"%.{dv_digits or digits}g", f"%.{digits}g")
    np.savetxt(path, np.column_stack((dv * 1e6, p_kpa)), fmt=fmt, delimiter=",",
               header="dV_mL,P_kPa", comments="")


def cold(args, repeat=REPEAT):
    """Median wall time of ``repeat`` runs of the CLI, and the CPU time (user + system) of the
    children, which a loaded machine inflates less than the wall time."""
    times, cpu = [], []
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        proc = subprocess.run([CLI, *args], capture_output=True, text=True)
        times.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
        if proc.returncode:
            return {"failure": proc.stderr[-400:]}
    return {"median_s": statistics.median(times), "runs_s": times,
            "median_cpu_s": statistics.median(cpu)}


def stages(path):
    from metacap_sim import load_law, predict_snap
    from metacap_sim.laws.loaders import _read_csv

    out = {}
    start = time.perf_counter()
    _read_csv(path, path.read_text())
    out["read_s"] = time.perf_counter() - start
    start = time.perf_counter()
    law = load_law(path)
    out["read_and_interpolate_s"] = time.perf_counter() - start
    start = time.perf_counter()
    feats = law.features()
    out["features_s"] = time.perf_counter() - start
    start = time.perf_counter()
    snap = predict_snap(law, [10e-6, 90e-6])
    out["snap_s"] = time.perf_counter() - start
    out.update(interpolation=law.interpolation, noise_pa=law.noise, law_class=feats.law_class,
               peaks=len(feats.peaks), valleys=len(feats.valleys),
               de_total_j=[float(x) for x in snap.de_total])
    return out


def million(folder, law):
    """The 1e6-row tables of MILLION: cold CLI (once each: they are the slow ones) and the
    in-process stages, with dE against the clean law's."""
    from metacap_sim import predict_snap

    clean = predict_snap(law, [10e-6, 90e-6]).de_total
    out = {}
    for name, (digits, dv_digits, noise, step) in MILLION.items():
        path = folder / "million.csv"
        write_table(path, law, 1_000_000, digits, noise, dv_digits, step)
        entry = {"characterize": cold(["characterize", str(path), "--json"], repeat=1),
                 "energy": cold(["energy", str(path), "--v0", "10,90", "--json"], repeat=1),
                 "in_process": stages(path)}
        entry["de_rel_error"] = [abs(a / b - 1) for a, b in
                                 zip(entry["in_process"]["de_total_j"], clean)]
        out[name] = entry
        print(name, entry["characterize"].get("median_s"), entry["energy"].get("median_s"),
              flush=True)
    return out


def profile(name):
    """cProfile of load, features and snap of one MILLION table: the 15 costliest calls."""
    from metacap_sim import get_law, load_law, predict_snap

    law = get_law("metacap_fig1")
    digits, dv_digits, noise, step = MILLION[name]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "million.csv"
        write_table(path, law, 1_000_000, digits, noise, dv_digits, step)
        prof = cProfile.Profile()
        prof.enable()
        predict_snap(load_law(path), [10e-6, 90e-6])
        prof.disable()
    pstats.Stats(prof).sort_stats("cumulative").print_stats(15)


def accuracy(folder, law):
    from metacap_sim import load_law, predict_snap

    v0 = np.array([10e-6, 90e-6])
    clean = predict_snap(law, v0).de_total
    out = {}
    for label, digits, noise in (("4 digits", 4, 0.0), ("0.01 % noise", 12, 1e-4)):
        path = folder / f"acc_{digits}.csv"
        write_table(path, law, 2000, digits=digits, noise=noise)
        for interpolation in ("auto", "cubic"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fit = load_law(path, interpolation=interpolation)
            res = predict_snap(fit, v0)
            err = [None if not s else float(abs(d / c - 1)) for s, d, c in
                   zip(res.snaps, res.de_total, clean)]
            out[f"{label}, {interpolation}"] = {
                "peaks": len(fit.features().peaks), "used": fit.interpolation,
                "de_rel_error_10mL_90mL": err, "critical_v0_m3": res.critical_v0}
    return out


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    rows = [r["rows"] for r in results["tables"]]
    for key, label in (("characterize", "characterize (cold CLI)"),
                       ("energy", "energy --v0 10 (cold CLI)")):
        ax.loglog(rows, [r[key].get("median_s", np.nan) for r in results["tables"]], "o-",
                  label=label)
    for k, (name, entry) in enumerate(results.get("million", {}).items()):
        ax.plot([1e6], [entry["energy"].get("median_s", np.nan)], "x", color=f"C{k + 2}",
                label=f"energy --v0 10,90, 1e6 rows, {name}")
    ax.axhline(5.0, color="grey", ls="--", lw=0.8, label="target 5 s")
    ax.set(xlabel="table rows", ylabel="wall time [s]",
           title="Large tables on this 2-core machine (medians)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    from metacap_sim import get_law

    law = get_law("metacap_fig1")
    results = {"repeat": REPEAT, "tables": []}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for rows in ROWS:
            path = folder / f"table_{rows}.csv"
            write_table(path, law, rows)
            entry = {"rows": rows, "characterize": cold(["characterize", str(path), "--json"]),
                     "energy": cold(["energy", str(path), "--v0", "10", "--json"]),
                     "in_process": stages(path)}
            results["tables"].append(entry)
            print(rows, entry["characterize"].get("median_s"), entry["energy"].get("median_s"),
                  flush=True)
        results["accuracy"] = accuracy(folder, law)
        results["million"] = million(folder, law)
    dump("large_tables.json", results)
    plot(results, Path(__file__).parent / "results" / "large_tables.png")


if __name__ == "__main__":
    if "--profile" in sys.argv:
        profile(sys.argv[sys.argv.index("--profile") + 1])
    else:
        main()
