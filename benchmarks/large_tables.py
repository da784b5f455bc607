"""Users' tables at scale: cold CLI time of ``characterize`` and ``energy --v0 10`` on tables
of 1e4 to 1e6 rows (the paper's law printed with 8 significant digits), and where the time
goes in one process (read, interpolate, features, snap); plus the accuracy of ``auto``
against ``cubic`` on the same law printed with 4 digits or with 0.01 % noise.

Run:  python benchmarks/large_tables.py   (results/large_tables.json, results/large_tables.png)
"""

from __future__ import annotations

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


def write_table(path, law, rows, digits=8, noise=0.0):
    dv = np.linspace(0, law.dv_max, rows)
    p = law.pressure(dv) * (1 + noise * np.random.default_rng(0).standard_normal(rows))
    p[0] = 0.0
    np.savetxt(path, np.column_stack((dv * 1e6, p / 1e3)), fmt=f"%.{digits}g", delimiter=",",
               header="dV_mL,P_kPa", comments="")


def cold(args):
    times = []
    for _ in range(REPEAT):
        start = time.perf_counter()
        proc = subprocess.run([CLI, *args], capture_output=True, text=True)
        times.append(time.perf_counter() - start)
        if proc.returncode:
            return {"failure": proc.stderr[-400:]}
    return {"median_s": statistics.median(times), "runs_s": times}


def stages(path):
    from metacap_sim import load_law, predict_snap
    from metacap_sim.loaders import _read_csv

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
    predict_snap(law, 10e-6)
    out["snap_s"] = time.perf_counter() - start
    out.update(interpolation=law.interpolation, law_class=feats.law_class,
               peaks=len(feats.peaks), valleys=len(feats.valleys))
    return out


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
    ax.axhline(5.0, color="grey", ls="--", lw=0.8, label="target 5 s")
    ax.set(xlabel="table rows", ylabel="wall time [s]",
           title="Large tables on this 2-core machine (medians)")
    ax.legend()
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
    dump("large_tables.json", results)
    plot(results, Path(__file__).parent / "results" / "large_tables.png")


if __name__ == "__main__":
    main()
