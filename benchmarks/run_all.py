"""Regenerate every benchmark result and chart (about 10 minutes on 2 cores):

    python benchmarks/run_all.py            # everything
    python benchmarks/run_all.py --quick    # gripper cases + fast paths (~6 min)

Runs, each in its own process so that one's JIT caches do not flatter another's timings:
bench_quasistatic.py, work_precision.py (which also runs valve_period.py), stability_map.py,
fast_paths.py, quasistatic_level.py (the quadrature level against the hybrid model and scipy),
network_speed.py (the channel swimmer network against scipy), large_tables.py; then writes
results/summary.json and results/summary.md (the tables quoted in README.md).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
RESULTS = HERE / "results"
STEPS = ["bench_quasistatic.py", "work_precision.py", "stability_map.py", "fast_paths.py",
         "quasistatic_level.py", "network_speed.py", "large_tables.py", "shell_cost.py"]


QUICK_STEPS = [["work_precision.py", "--quick"], ["fast_paths.py"]]


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true",
                    help="only the gripper work-precision cases (4 tolerances) and the fast "
                         "paths (~6 min); the other results are kept from the last full run")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    status = {}
    for step in (QUICK_STEPS if args.quick else [[s] for s in STEPS]):
        script = " ".join(step)
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, str(HERE / step[0]), *step[1:]])
        status[script] = {"returncode": proc.returncode, "seconds": time.perf_counter() - start}
        print(f"== {script}: rc {proc.returncode} in {status[script]['seconds']:.0f} s",
              flush=True)
    summary = summarize()
    summary["run_all"] = {"steps": status, "total_s": time.perf_counter() - t0}
    (RESULTS / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    (RESULTS / "summary.md").write_text(markdown(summary))
    print(markdown(summary))


def load(name):
    path = RESULTS / name
    return json.loads(path.read_text()) if path.exists() else None


def summarize():
    out = {}
    wp = load("work_precision.json")
    if wp:
        out["work_precision"] = {}
        for case in wp["cases"]:
            out["work_precision"][case["case"]] = {
                "quick": case.get("quick", False), "measured": case.get("measured"),
                "targets": case.get("targets"), "compile_s": case.get("compile_s"),
                "reference": case.get("reference"), "failure": case.get("failure"),
                "failed_runs": [(r["method"], r["rtol"], r["failure"]) for r in case["runs"]
                                if "failure" in r]}
    out["valve_period"] = (load("valve_period.json") or {}).get("targets")
    sm = load("stability_map.json")
    if sm:
        out["stability_map"] = {"boundaries": sm["boundaries"],
                                "stiffness_ratio_by_M": sm["stiffness_ratio_by_M"]}
    out["fast_paths"] = load("fast_paths.json")
    return out


def _fmt_s(x):
    return "-" if x is None else f"{x * 1e3:.3g} ms" if x < 1 else f"{x:.3g} s"


def markdown(s):
    lines = ["| case | measure | error | ours fastest (solve) | ours end-to-end | "
             "scipy fastest | ratio scipy/ours (solve) | ratio (end-to-end) |",
             "|---|---|---|---|---|---|---|---|"]
    for case, c in (s.get("work_precision") or {}).items():
        when = c.get("measured") or "older full run"
        label = f"{case} ({'quick run, ' if c.get('quick') else ''}{when})"
        for measure, per in (c.get("targets") or {}).items():
            for err, row in per.items():
                o, w, p = row["ours_fastest"], row["ours_fastest_end_to_end"], row["scipy_fastest"]

                def cell(x):
                    if not x:
                        return "not reached"
                    tag = " (<=)" if x["how"] == "loosest" else ""
                    return f"{x['method']} {_fmt_s(x['seconds'])}{tag}"

                r1, r2 = row["ratio_scipy_over_ours_solve"], row["ratio_scipy_over_ours_end_to_end"]
                lines.append(f"| {label} | {measure} | {err} | {cell(o)} | {cell(w)} | {cell(p)} | "
                             f"{'-' if r1 is None else f'{r1:.2g}'} | "
                             f"{'-' if r2 is None else f'{r2:.2g}'} |")
    v = s.get("valve_period")
    if v:
        for err, row in v.items():
            o, p = row["ours_fastest"], row["scipy_fastest"]
            lines.append(f"| valve (quasi-static) | period | {err} | "
                         f"{o['method']} {_fmt_s(o['seconds'])} | - | "
                         f"{p['method']} {_fmt_s(p['seconds'])} | "
                         f"{row['ratio_scipy_over_ours']:.2g} | - |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
