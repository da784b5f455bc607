"""Cold starts: the wall time of fresh processes for the README's cold-start figures, measured
side by side in one run (medians of repeats, with the machine's load recorded).

Each command runs once first, so the persistent caches (JAX's compilation cache and the kept
traced programs) are warm, then ``REPEATS`` times; a compile that does happen is in the wall
time. The CPU time of each run is recorded beside its wall time (on a loaded machine the
wall time is mostly waiting). The quasi-static commands import no JAX, which is also
recorded.

The phases of a warm-cache network run (import jax, import diffrax, import metacap_sim,
load, simulate) are timed inside fresh processes (word ``phases``), with and without the
explicit diffrax import, recording whether the run imports diffrax and equinox anyway.

Run:  python benchmarks/cold_start.py [WORD ...]   (results/cold_start.json; about 2-5
minutes; with words, only the commands whose name holds one of them, into
results/cold_start_WORD.json)
"""

from __future__ import annotations

import os
import platform
import resource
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
    "import jax": [sys.executable, "-c", "import jax"],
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


# the phases of a warm-cache network run in one fresh process: import jax, import diffrax
# (with equinox and optimistix), import metacap_sim, load the scene, simulate; and the same
# without the explicit diffrax import, recording whether the run imports it anyway
PHASES = """
import json, sys, time
marks = [("start", time.perf_counter())]
import jax
marks.append(("import jax", time.perf_counter()))
if {diffrax}:
    import diffrax
    marks.append(("import diffrax", time.perf_counter()))
import metacap_sim
marks.append(("import metacap_sim", time.perf_counter()))
scene = metacap_sim.load_scene("swimmer_channel")
marks.append(("load_scene", time.perf_counter()))
metacap_sim.simulate(scene)
marks.append(("simulate", time.perf_counter()))
print(json.dumps({{"phases": {{b[0]: b[1] - a[1] for a, b in zip(marks, marks[1:])}},
                  "diffrax_loaded": "diffrax" in sys.modules,
                  "equinox_loaded": "equinox" in sys.modules}}))
"""


def phases():
    """Median seconds of each phase of :data:`PHASES` over REPEATS fresh processes (after one
    that fills the caches), with and without the explicit diffrax import."""
    import json

    out = {}
    for label, explicit in (("with import diffrax", True), ("without", False)):
        code = PHASES.format(diffrax=explicit)
        subprocess.run([sys.executable, "-c", code], capture_output=True, check=True)
        runs = [json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                          text=True, check=True).stdout)
                for _ in range(REPEATS)]
        out[label] = {"median_s": {k: statistics.median(r["phases"][k] for r in runs)
                                   for k in runs[0]["phases"]},
                      "diffrax_loaded": runs[0]["diffrax_loaded"],
                      "equinox_loaded": runs[0]["equinox_loaded"]}
    return out


LANDSCAPE_LAWS, LANDSCAPE_V0 = 10, 1000  # 10,000 (law, V0) snap points


def family(folder):
    """A family of LANDSCAPE_LAWS laws: the shipped metacap law with its pressures scaled by
    1 + 0.05 k, each file with its coordinate line ``# t_c: k mm``."""
    from metacap_sim.laws.library import data_dir

    rows = (data_dir() / "pv_curves" / "metacap_fig1.csv").read_text().splitlines()
    table = [r for r in rows if not r.startswith("#")]
    folder.mkdir()
    for k in range(LANDSCAPE_LAWS):
        scaled = [table[0]] + [f"{a},{float(b) * (1 + 0.05 * k)!r}"
                               for a, b in (r.split(",") for r in table[1:])]
        (folder / f"cap_{k}.csv").write_text(f"# t_c: {k + 1} mm\n" + "\n".join(scaled) + "\n")
    return folder


def landscape_commands(folder):
    """The README's landscape figures: serial and on a 2-worker local cluster (its start-up
    included), each writing a new store (--overwrite)."""
    base = [CLI, "landscape", str(family(folder / "caps")), "--measure", "de_total_j",
            "--v0", f"10mL:200mL:{LANDSCAPE_V0}", "--overwrite"]
    return {"landscape 10,000 points, serial": base + ["-o", str(folder / "serial.zarr")],
            "landscape 10,000 points, --workers 2": base + ["-o", str(folder / "two.zarr"),
                                                            "--workers", "2"]}


def wall(args):
    """(wall seconds, CPU seconds) of one fresh process running ``args`` (it must exit 0);
    the CPU time (user + system, of the process and its children) tells the work from the
    wait on a loaded machine."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        raise RuntimeError(f"{' '.join(args[:3])}: exit {proc.returncode}: {proc.stderr[-300:]}")
    return elapsed, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(words=(), log=print):
    out = {"conditions": {"cpus": os.cpu_count(), "load_before": os.getloadavg(),
                          "python": platform.python_version(), "repeats": REPEATS},
           "commands": {}}
    import tempfile

    folder = Path(tempfile.mkdtemp())
    commands = {**COMMANDS, **landscape_commands(folder)}
    for name, args in commands.items():
        if words and not any(word in name for word in words):
            continue
        first, _ = wall(args)  # fills the caches for this command
        runs, cpu = zip(*(wall(args) for _ in range(REPEATS)))
        out["commands"][name] = {"first_s": first, "median_s": statistics.median(runs),
                                 "min_s": min(runs), "max_s": max(runs),
                                 "cpu_median_s": statistics.median(cpu)}
        log(f"{name}: median {statistics.median(runs):.3f} s "
            f"({min(runs):.3f}-{max(runs):.3f}), CPU {statistics.median(cpu):.3f} s, "
            f"first {first:.2f} s")
    if not words or "phases" in words:
        out["phases"] = phases()
        log(f"phases: {out['phases']}")
    out["conditions"]["load_after"] = os.getloadavg()
    dump(f"cold_start_{'_'.join(words)}.json" if words else "cold_start.json", out)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
