"""The valve's period: accuracy against time of the quasi-static cycle (quadrature).

The valve's time-domain level (gated aperture, hybrid/inertial) was not shipped as a scene when
this benchmark was written, so the metric is the quasi-static period T (DESIGN.md section 2:
charge time a mass difference over the inflow, discharge time a 1-D quadrature), over 10 s
(about 2.7 cycles of the design below). If a shipped scene named ``valve*`` exists, its hybrid
model is also run over 10 s and its mean period compared with the quasi-static one.

Methods: ``quasistatic_cycle`` (NumPy, composite Gauss-Legendre, PANELS x 8 nodes; the panel
count is varied here in-process), ``period_function`` (the same quadrature jitted in JAX, warm),
and the peer ``scipy.integrate.quad`` (adaptive QUADPACK) on the same integrand at epsrel
1e-3 ... 1e-10. Reference: quad at epsrel 1e-13 cross-checked by 1024 panels.

Run:  python benchmarks/valve_period.py   (results/valve_period.json, wp_valve_period.png)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402

from common import RESULTS, dump, failure_text, median_time  # noqa: E402
from metacap_sim import Orifice, get_law  # noqa: E402
from metacap_sim.apps import valve as valve_mod  # noqa: E402

CHAMBER, ORIFICE_C, INFLOW = 100e-6, 2e-9, 5e-6   # the CLI's example design


def quad_period(valve, q_in, epsrel):
    """T by scipy quad on the same pieces as quasistatic_cycle (constant inflow)."""
    from scipy.integrate import quad

    th = valve.thresholds
    dv, x_open = th.dv, valve.open_dv
    opens_at, shuts_at = min(x_open, dv["open_onset"]), max(x_open, dv["close_onset"])

    def rate(x, is_open, charging):
        p = valve.p0 + valve.law.pressure(x)
        net = q_in - (valve.outflow(p) if is_open else 0.0)
        return float(valve.mass_slope(x) / (net if charging else -net))

    t_shut = (valve.mass(opens_at) - th.mass["charge_start"]) / q_in
    kw = dict(epsabs=0.0, epsrel=epsrel, limit=200)
    t_early = quad(rate, opens_at, dv["open_onset"], args=(True, True), **kw)[0] \
        if dv["open_onset"] > opens_at else 0.0
    t_dis = quad(rate, shuts_at, dv["open_landing"], args=(True, False), **kw)[0]
    return float(t_shut + t_early + t_dis)


def ours_period(valve, panels):
    saved = valve_mod.PANELS
    valve_mod.PANELS = panels
    try:
        return float(valve_mod.quasistatic_cycle(valve, [INFLOW]).period[0])
    finally:
        valve_mod.PANELS = saved


def main():
    valve = valve_mod.Valve(get_law("valve_cap"), CHAMBER, Orifice(ORIFICE_C))
    t_ref = quad_period(valve, INFLOW, 1e-13)
    t_gl = ours_period(valve, 1024)
    out = {"design": {"law": "valve_cap", "chamber_m3": CHAMBER, "orifice_c": ORIFICE_C,
                      "inflow_kg_s": INFLOW},
           "metric": "quasi-static period (the valve's dynamic level not shipped as a scene)",
           "reference": {"period_s": t_ref, "method": "scipy quad epsrel 1e-13",
                         "cross_check_gauss_legendre_1024_panels_rel_diff":
                             abs(t_gl - t_ref) / t_ref},
           "runs": []}
    for panels in (1, 2, 4, 8, 16, 32, 64):
        valve_mod.quasistatic_cycle  # noqa: B018
        ours_period(valve, panels)
        sec, per = median_time(lambda: ours_period(valve, panels), 7)
        out["runs"].append({"method": f"quasistatic_cycle ({panels} panels)", "family": "ours",
                            "panels": panels, "seconds": sec, "period_s": per,
                            "period_error": abs(per - t_ref) / t_ref})
    try:
        fn = valve_mod.period_function(valve)
        start = time.perf_counter()
        fn(CHAMBER, ORIFICE_C, INFLOW).block_until_ready()
        first = time.perf_counter() - start
        sec, per = median_time(lambda: fn(CHAMBER, ORIFICE_C, INFLOW).block_until_ready(), 7)
        out["runs"].append({"method": f"period_function (JAX, {valve_mod.PANELS} panels)",
                            "family": "ours", "seconds": sec, "compile_s": first - sec,
                            "period_s": float(per),
                            "period_error": abs(float(per) - t_ref) / t_ref})
    except Exception as err:  # noqa: BLE001
        out["runs"].append({"method": "period_function", "failure": failure_text(err)})
    for eps in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
        sec, per = median_time(lambda: quad_period(valve, INFLOW, eps), 5)
        out["runs"].append({"method": "scipy quad", "family": "scipy", "epsrel": eps,
                            "seconds": sec, "period_s": per,
                            "period_error": abs(per - t_ref) / t_ref})
    out["dynamic_level"] = dynamic_valve()
    for target in (1e-3, 1e-6):
        best = {}
        for fam in ("ours", "scipy"):
            ok = [r for r in out["runs"] if r.get("family") == fam
                  and r["period_error"] <= target]
            best[fam] = min(ok, key=lambda r: r["seconds"]) if ok else None
        o, s = best["ours"], best["scipy"]
        out.setdefault("targets", {})[f"{target:.0e}"] = {
            "ours_fastest": o and {"method": o["method"], "seconds": o["seconds"]},
            "scipy_fastest": s and {"method": s["method"], "seconds": s["seconds"]},
            "ratio_scipy_over_ours": s["seconds"] / o["seconds"] if o and s else None}
    out["summary"] = {k: (v["ours_fastest"], v["ratio_scipy_over_ours"])
                      for k, v in out["targets"].items()}
    dump("valve_period.json", out)
    plot(out)
    return out


def scene_quasistatic_period(scene):
    """Quasi-static period [s] of the valve a scene describes (its own supply, inlet, aperture
    and membrane threshold), the reference of its hybrid run."""
    from metacap_sim.apps.valve import Valve, quasistatic_cycle

    vent, x_open = next(iter(scene.gates.items()))
    supply = next(iter(scene.sources.values()))
    valve = Valve(scene.cap.law, scene.chamber.volume, scene.vents[vent], open_dv=x_open,
                  p0=scene.p0)
    return float(quasistatic_cycle(valve, supply).period[0])


def dynamic_valve():
    """Hybrid time-domain valve over 10 s, if a valve scene is shipped, against the
    quasi-static period of the same design."""
    from metacap_sim import simulate
    from metacap_sim.network.scene_file import load_scene, shipped_scene_names

    names = [n for n in shipped_scene_names() if n.startswith("valve")]
    if not names:
        return {"status": "no valve scene shipped (data/scenes/valve*.toml); "
                          "quasi-static period used as the metric"}
    rows = []
    for name in names:
        scene = load_scene(name)
        t_ref = scene_quasistatic_period(scene)
        for solver in ("tsit5", "kvaerno5"):
            for tol in (1e-4, 1e-6, 1e-8):
                row = {"scene": name, "solver": solver, "rtol": tol}
                try:
                    simulate(scene, 10.0, model="hybrid", solver=solver, rtol=tol,
                             atol=1e-2 * tol)
                    res = simulate(scene, 10.0, model="hybrid", solver=solver, rtol=tol,
                                   atol=1e-2 * tol)
                    snaps = [e["t_s"] for e in res.events if e["kind"] == "snap"]
                    row.update(seconds=res.stats["run_s"], snaps=len(snaps))
                    if len(snaps) >= 2:
                        per = float(np.mean(np.diff(snaps)))
                        row.update(period_s=per, vs_quasistatic=per / t_ref - 1.0)
                except Exception as err:  # noqa: BLE001
                    row["failure"] = failure_text(err)
                rows.append(row)
    return {"status": "ran", "runs": rows,
            "note": "vs_quasistatic: relative to the quasi-static period of the scene's design"}


def plot(out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.8))
    for fam, style in (("ours", dict(marker="o", ls="-", color="C0")),
                       ("scipy", dict(marker="s", ls="--", color="C3", mfc="none"))):
        rows = [r for r in out["runs"] if r.get("family") == fam and "quasistatic" in
                r["method"] or (fam == "scipy" and r.get("family") == "scipy")]
        rows = [r for r in rows if r.get("family") == fam]
        ax.loglog([r["seconds"] for r in rows], [max(r["period_error"], 1e-16) for r in rows],
                  label="quasistatic_cycle (GL panels)" if fam == "ours" else "scipy quad",
                  **style)
    pf = [r for r in out["runs"] if r["method"].startswith("period_function") and
          "seconds" in r]
    for r in pf:
        ax.loglog([r["seconds"]], [max(r["period_error"], 1e-16)], "D", color="C2",
                  label=r["method"] + " warm")
    for t in (1e-3, 1e-6):
        ax.axhline(t, color="0.7", lw=0.8, ls=":")
    ax.set_xlabel("warm wall time [s] (median)")
    ax.set_ylabel("period error |T - T_ref| / T_ref")
    ax.set_title("valve (quasi-static level): period", fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / "wp_valve_period.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    import json

    print(json.dumps(main()["summary"], indent=1, default=str))
