"""Cold starts: the wall time of fresh processes for the README's cold-start figures, measured
side by side in one run (medians of repeats, with the machine's load recorded).

Each command runs once first, so the persistent caches (JAX's compilation cache and the kept
traced programs) are warm, then ``REPEATS`` times; a compile that does happen is in the wall
time. The quasi-static commands import no JAX, which is also recorded.

Run:  python benchmarks/cold_start.py   (results/cold_start.json; about 2-5 minutes)
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import dump  # noqa: E402

CLI = str(Path(sys.executable).parent / "metacap-sim")
REPEATS = 5
VOLUMES = ",".join(f"{v:.4g}" for v in [5 + 2 * i for i in range(100)])
COMMANDS = {  # the first three are this machine's floor: Python, numpy, JAX with diffrax
    "python -c pass": [sys.executable, "-c", "pass"],
    "import numpy": [sys.executable, "-c", "import numpy"],
    "import jax, diffrax": [sys.executable, "-c", "import jax, diffrax"],
    "import metacap_sim": [sys.executable, "-c", "import metacap_sim"],
    "simulate gripper_90mL --json (quasistatic)": [CLI, "simulate", "gripper_90mL", "--json"],
    "energy --v0 <100 volumes> --json": [CLI, "energy", "--v0", VOLUMES, "--json"],
    "valve --inflow 2e-6,5e-6,1e-5 --orifice-c 2e-9 --json":
        [CLI, "valve", "--inflow", "2e-6,5e-6,1e-5", "--orifice-c", "2e-9", "--json"],
    "simulate swimmer_channel --json (network, warm caches)":
        [CLI, "simulate", "swimmer_channel", "--json"],
    "simulate swimmer_channel --dt 10ms --json (network, warm caches)":
        [CLI, "simulate", "swimmer_channel", "--dt", "10ms", "--json"],
}


def wall(args):
    """Seconds of one fresh process running ``args`` (it must exit 0)."""
    start = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if proc.returncode:
        raise RuntimeError(f"{' '.join(args[:3])}: exit {proc.returncode}: {proc.stderr[-300:]}")
    return elapsed


def main(log=print):
    out = {"conditions": {"cpus": os.cpu_count(), "load_before": os.getloadavg(),
                          "python": platform.python_version(), "repeats": REPEATS},
           "commands": {}}
    for name, args in COMMANDS.items():
        first = wall(args)  # fills the caches for this command
        runs = [wall(args) for _ in range(REPEATS)]
        out["commands"][name] = {"first_s": first, "median_s": statistics.median(runs),
                                 "min_s": min(runs), "max_s": max(runs)}
        log(f"{name}: median {statistics.median(runs):.3f} s "
            f"({min(runs):.3f}-{max(runs):.3f}), first {first:.2f} s")
    out["conditions"]["load_after"] = os.getloadavg()
    dump("cold_start.json", out)
    return out


if __name__ == "__main__":
    main()
