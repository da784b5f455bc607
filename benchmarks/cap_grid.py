"""The cap-model landscape of the paper's Fig. 1f/1g: class, E_r and E_b of the metacap over
t_c/R x t_r/R = [0, 0.33]^2 (5 x 5), every point solved by the shell level from its geometry
(the paper's fixed dimensions: R = 30 mm, phi = 57.85 deg, t/R = 0.075, phi_o = 5 deg,
phi_c = 8 deg, N = 8 ribs, phi_r = 47.85 deg, theta_r = 35 deg; neo-Hookean, mu = 0.36 MPa;
120 segments), once serially and once on a local Dask cluster of 2 workers. The two runs must
agree bit for bit.

The same map from the command line:

    metacap-sim landscape --grid t_c=0:0.33:5,t_r=0:0.33:5 -o caps.zarr --plot caps.png

Run:  python benchmarks/cap_grid.py   (results/cap_grid.json, results/cap_grid.png; about
4 min serial and 2-3 min on 2 workers on a 2-core machine).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402

from common import RESULTS, dump  # noqa: E402
from metacap_sim.apps.cap_landscape import MEASURES, cap_landscape  # noqa: E402
from metacap_sim.apps.landscape import plot_landscape  # noqa: E402

R = 0.030
RATIOS = np.linspace(0.0, 0.33, 5)  # t_c/R and t_r/R, as --grid t_c=0:0.33:5 gives them
PAPER = "monostable when t_c/R >= 0.2 or t_r/R <= 0.067 (Fig. 1f)"


def run(store, workers):
    start = time.perf_counter()
    ds = cap_landscape(t_c=RATIOS * R, t_r=RATIOS * R, store=store, workers=workers,
                       progress=False)
    return ds, time.perf_counter() - start


def table(ds, name, scale=1.0):
    """Rows t_c/R, columns t_r/R; None where the value does not exist."""
    arr = ds[name].transpose("t_c", "t_r").values
    if arr.dtype.kind in "US":
        return [[str(x) for x in row] for row in arr]
    return [[None if not np.isfinite(x) else float(x) * scale for x in row] for row in arr]


def main():
    load = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as tmp:
        serial, t_serial = run(Path(tmp) / "serial.zarr", None)
        load.append(os.getloadavg()[0])
        dask, t_dask = run(Path(tmp) / "dask.zarr", 2)
    load.append(os.getloadavg()[0])
    same = all(np.array_equal(serial[m].values, dask[m].values,
                              equal_nan=serial[m].dtype.kind == "f")
               for m in MEASURES)
    cls = table(serial, "class")
    paper = [["monostable" if (tc >= 0.2 - 1e-12 or tr <= 0.067) else "bistable"
              for tr in RATIOS] for tc in RATIOS]
    data = {
        "conditions": "shell level, 120 segments, neo-Hookean mu = 0.36 MPa, the paper's "
                      "fixed metacap dimensions; rows t_c/R, columns t_r/R",
        "t_c_over_R": RATIOS.tolist(), "t_r_over_R": RATIOS.tolist(),
        "class": cls,
        "paper_class": paper, "paper_statement": PAPER,
        "agrees_with_paper": int(sum(a == b for ra, rb in zip(cls, paper)
                                     for a, b in zip(ra, rb))),
        "stored_energy_mj": table(serial, "stored_energy_j", 1e3),
        "energy_barrier_mj": table(serial, "energy_barrier_j", 1e3),
        "peak_p_kpa": table(serial, "peak_p_pa", 1e-3),
        "valley_p_kpa": table(serial, "valley_p_pa", 1e-3),
        "failed": [str(e) for e in serial["error"].values.ravel() if e],
        "serial_s": round(t_serial, 1), "dask_2_workers_s": round(t_dask, 1),
        "load_average_1min": [round(x, 1) for x in load],  # at start, between, at the end
        "serial_equals_dask": bool(same),
    }
    dump("cap_grid.json", data)
    plot_landscape(serial, RESULTS / "cap_grid.png",
                   ["class", "stored_energy_j", "energy_barrier_j", "peak_p_pa",
                    "valley_p_pa"])
    print(f"serial {t_serial:.1f} s, 2 workers {t_dask:.1f} s, identical: {same}")
    for tc, row in zip(RATIOS, cls):
        print(f"t_c/R = {tc:.4f}: " + "  ".join(f"{c:10s}" for c in row))


if __name__ == "__main__":
    main()
