"""The network engine against scipy on a two-chamber network, and its cold start.

Measured side by side in this one run (medians of warm runs; compile / first-call times are
separate figures):

1. Reference: ``simulate_network`` on ``swimmer_channel`` (pump -> 15 mL cap chamber ->
   60 mm x 1.5 mm tube -> 5 mL fin chamber with the bending actuator; isothermal air) with
   dopri8 at rtol 1e-12, atol 1e-14: the cap's first snap time and the fin chamber's gauge
   pressure at the fixed times ``TIMES`` (``save_at``). Cross-checked by the scipy textbook
   formulation (3) with DOP853 at the same tolerances.
2. The network engine (tsit5, dopri8) over rtol 1e-5 ... 1e-11 (atol = 1e-2 rtol on its
   scaled, order-one states): warm wall time of the whole ``simulate_network`` call (one
   untimed call per setting, then 5 timed: the median) against the snap-time error
   |t - t_ref| / t_ref and the fin-pressure error max_i |P(t_i) - P_ref(t_i)| / max_i |P_ref|.
3. The scipy peer on the textbook formulation, in plain NumPy/SciPy here: state = gas mass of
   each chamber (m1, m2, scaled by their initial values; atol = 1e-2 rtol as above); at every
   right-hand-side call the cap volume x by ``brentq`` on its stable branch from
   m1 = (P0 + P_c(x)) (V1 + x) / (R T) (``law.pressure`` on floats), the actuator volume y by
   ``brentq`` from m2 = (P0 + P_a(y)) (V2 + y) / (R T) (y = 0 for m2 <= P0 V2 / (R T)); the
   pump's and the tube's flows from the scene's own devices (``mass_flow``, ``edge_flow``
   with ``species.air(T)``). The snap is a terminal event at m1 = m1(x_a), then a restart on
   the upper branch [x_b, dv_max] at the same m1. LSODA, Radau, BDF, RK45 (finite-difference
   Jacobians) over rtol 1e-4 ... 1e-10; a method's ladder stops once one run exceeds
   ``SCIPY_RUN_BUDGET_S``. The fixed-time pressures come from solve_ivp's ``t_eval`` (its
   dense interpolation), as the engine's come from its ``save_at`` interpolation.
4. Time at matched error <= 1e-6 (``common.time_at_error``: log-log interpolation along each
   curve's monotone envelope) per method and error measure, the ratio best scipy / engine
   (issue target >= 10x), and the engine's cold first call in fresh subprocesses
   (``python -c`` import + load + one default ``simulate_network``, timed as a whole from
   outside) with ``METACAP_SIM_CACHE_DIR=off`` and with the default cache warm (issue target:
   < 3 s with a warm compile cache).
5. gripper_90mL: the first snap time by the network engine (``Network.from_scene``) and the
   quasi-static level (``simulate_quasistatic``): warm medians, ratios, and their snap times
   against the quadrature at 800 intervals x 8 Gauss points.

Run:  python benchmarks/network_speed.py     (~2-3 minutes on the 2-core machine)
Writes results/network_speed.json and results/network_speed.png; ``--plot-only`` redraws
the figure from the JSON.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np
from common import RESULTS, dump, time_at_error

from metacap_sim import load_scene
from metacap_sim.network.description import Network
from metacap_sim.solve.run import simulate_network
from metacap_sim.numerics import law_grid
from metacap_sim.physics.species import air

SCENE = "swimmer_channel"
TIMES = np.array([0.5, 1.0, 1.5, 1.58, 1.6, 1.65, 2.0, 3.0])  # fixed output times [s]
FIN, CAP = "fin_chamber", "cap"
TARGET = 1e-6
ATOL_RATIO = 1e-2
NET_TOLS = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)
NET_SOLVERS = ("tsit5", "dopri8")
SCIPY_TOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
SCIPY_METHODS = ("LSODA", "Radau", "BDF", "RK45")
SCIPY_RUN_BUDGET_S = 3.0   # a method's ladder stops after a run longer than this
MAX_STEPS = 16384          # per segment, every engine run here (one compilation per solver)
REF = {"solver": "dopri8", "rtol": 1e-12, "atol": 1e-14}


def warm_median(fn, first=None):
    """(median seconds, last output, repeats): one untimed call, then 5 timed (3 when a call
    takes over 0.5 s, 1 over 2 s: the run must stay ~3 min)."""
    out = fn() if first is None else first
    start = time.perf_counter()
    out = fn()
    times = [time.perf_counter() - start]
    repeats = 5 if times[0] < 0.5 else 3 if times[0] < 2.0 else 1
    for _ in range(repeats - 1):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out, repeats


def median_runs(fn):
    """(median seconds, last output, repeats) of 5 calls (3 when one takes over 0.3 s, 1 over
    1.5 s), every call timed (for code with nothing to compile or warm)."""
    start = time.perf_counter()
    out = fn()
    times = [time.perf_counter() - start]
    repeats = 5 if times[0] < 0.3 else 3 if times[0] < 1.5 else 1
    for _ in range(repeats - 1):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out, repeats


def errors(snap, p_fin, ref):
    """Snap-time and fin-pressure errors (relative) of one run against the reference."""
    if snap is None or p_fin is None or not np.all(np.isfinite(p_fin)):
        return {"failure": "no snap or no fin pressure"}
    e_t = abs(snap - ref["t_snap_s"]) / ref["t_snap_s"]
    p_ref = np.asarray(ref["p_fin_pa"])
    e_p = float(np.max(np.abs(np.asarray(p_fin) - p_ref)) / np.max(np.abs(p_ref)))
    return {"snap_time_error": e_t, "pressure_error": e_p, "max_error": max(e_t, e_p)}


# ============================================================================ the engine
def engine_run(net, solver, rtol, atol, max_steps=MAX_STEPS):
    """(first snap time of the cap, fin gauge pressure at TIMES, result)."""
    r = simulate_network(net, solver=solver, rtol=rtol, atol=atol, max_steps=max_steps,
                         save_at=TIMES)
    snaps = [e["t_s"] for e in r.events if e["kind"] == "snap" and e["element"] == CAP]
    idx = [int(np.argmin(np.abs(r.t - s))) for s in TIMES]
    if max(abs(r.t[i] - s) for i, s in zip(idx, TIMES)) > 1e-12:
        raise RuntimeError("save_at times missing from the result")
    return (snaps[0] if snaps else None), r.nodes[FIN]["p_gauge"][idx], r


# ============================================================================ scipy peer
class Textbook:
    """The network as a textbook ODE in the chambers' gas masses (module docstring, 3)."""

    def __init__(self, net):
        from scipy.optimize import brentq

        self.brentq = brentq
        (n1, n2), (edge,), (feed,) = net.nodes, net.edges, net.sources
        assert not n1.actuators and not n2.caps and n1.gas == n2.gas == "isothermal"
        self.law_c, self.law_a = n1.caps[0][1].law, n2.actuators[0][1].law
        self.p0, self.v1, self.v2 = net.p0, n1.volume, n2.volume
        self.temp = n1.temperature
        assert n2.temperature == self.temp
        self.gas = air(self.temp)
        self.rt = self.gas.gas_constant * self.temp
        self.pump, self.tube = feed.device, edge.device
        law = self.law_c
        # stable branches of the cap: x_a (first maximum of m1(x)), x_b (the next minimum)
        grid = law_grid(law, 0.0, law.dv_max, minimum=4096)
        content = (self.p0 + law.pressure(grid)) * (self.v1 + grid) / self.rt
        falling = np.flatnonzero(np.diff(content) < 0)
        ia = int(falling[0])                       # content[ia] is the first local maximum
        rising = np.flatnonzero(np.diff(content[ia:]) > 0)
        ib = ia + int(rising[0])                   # the next local minimum
        self.x_a = brentq(self.slope, grid[max(ia - 1, 0)], grid[ia + 1], xtol=1e-18,
                          rtol=1e-15)
        self.x_b = brentq(self.slope, grid[ib - 1], grid[ib + 1], xtol=1e-18, rtol=1e-15)
        self.m_top, self.m_bottom = self.content(self.x_a), self.content(self.x_b)
        self.m_zero = self.content(0.0)
        p_init = n1.pressure
        x0 = 0.0 if abs(float(law.pressure(0.0)) - p_init) == 0 else brentq(
            lambda x: float(law.pressure(x)) - p_init, 0.0, self.x_a, xtol=1e-18)
        self.m1_0 = self.content(x0)
        self.m2_rest = self.p0 * self.v2 / self.rt     # the actuator rests on its stop
        self.m2_0 = (self.p0 + n2.pressure) * self.v2 / self.rt
        assert n2.pressure == 0.0
        self.m2_top = self.act_content(self.law_a.dv_max)
        self.nfev = 0

    # ---------------------------------------------------------------- contents
    def content(self, x):
        return (self.p0 + float(self.law_c.pressure(x))) * (self.v1 + x) / self.rt

    def slope(self, x):
        p, dp = self.law_c.pressure_and_stiffness(x)
        return (float(dp) * (self.v1 + x) + self.p0 + float(p)) / self.rt

    def act_content(self, y):
        return (self.p0 + float(self.law_a.pressure(y))) * (self.v2 + y) / self.rt

    def cap_x(self, m1, branch):
        """x on the branch (0: [0, x_a], 1: [x_b, dv_max]) with m1(x) = m1, clamped at the
        branch's ends (a step may overshoot the fold before the event is located)."""
        if branch == 0:
            if m1 >= self.m_top:
                return self.x_a
            if m1 <= self.m_zero:  # (a trial step below the start: the cap on its stop)
                return 0.0
            return self.brentq(lambda x: self.content(x) - m1, 0.0, self.x_a, xtol=1e-18,
                               rtol=1e-14)
        if m1 <= self.m_bottom:
            return self.x_b
        return self.brentq(lambda x: self.content(x) - m1, self.x_b, self.law_c.dv_max,
                           xtol=1e-18, rtol=1e-14)

    def fin_pressure(self, m2):
        """Absolute pressure of the fin chamber of gas mass m2."""
        if m2 <= self.m2_rest:
            return m2 * self.rt / self.v2
        y = self.brentq(lambda y: self.act_content(y) - m2, 0.0, self.law_a.dv_max,
                        xtol=1e-18, rtol=1e-14)
        return self.p0 + float(self.law_a.pressure(y))

    # ---------------------------------------------------------------- ODE
    def rhs(self, t, s, branch):
        self.nfev += 1
        m1, m2 = s[0] * self.m1_0, s[1] * self.m2_0
        p1 = self.p0 + float(self.law_c.pressure(self.cap_x(m1, branch)))
        p2 = self.fin_pressure(m2)
        q_pump = float(self.pump.mass_flow(p1, self.temp, 0.0, self.p0))
        q_tube = float(self.tube.edge_flow(p1, p2, self.gas, self.gas))
        return np.array([(q_pump - q_tube) / self.m1_0, q_tube / self.m2_0])

    def run(self, method, rtol, atol=None, t1=3.0, max_segments=4):
        """(first snap time, fin gauge pressure at TIMES, info) with solve_ivp."""
        from scipy.integrate import solve_ivp

        atol = ATOL_RATIO * rtol if atol is None else atol
        self.nfev = 0
        t0, s, branch = 0.0, np.array([1.0, 1.0]), 0
        t_out, m2_out, snaps = [], [], []
        for _ in range(max_segments):
            b = branch

            def event(t, y, b=b):
                return (self.m_top / self.m1_0 - y[0]) if b == 0 else \
                    (y[0] - self.m_bottom / self.m1_0)
            event.terminal, event.direction = True, -1
            t_eval = TIMES[(TIMES > t0) | ((TIMES == t0) & (t0 == 0.0))]
            sol = solve_ivp(lambda t, y, b=b: self.rhs(t, y, b), (t0, t1), s, method=method,
                            rtol=rtol, atol=atol, events=event, t_eval=t_eval)
            if sol.status < 0:
                raise RuntimeError(f"solve_ivp {method}: {sol.message}")
            t_out.append(sol.t)
            m2_out.append(sol.y[1] * self.m2_0)
            if sol.status == 1:
                t_ev = float(sol.t_events[0][0])
                if b == 0:
                    snaps.append(t_ev)
                t0, s, branch = t_ev, sol.y_events[0][0], 1 - b
                continue
            break
        t_all, m2_all = np.concatenate(t_out), np.concatenate(m2_out)
        if t_all.size != TIMES.size or np.max(np.abs(t_all - TIMES)) > 0:
            return (snaps[0] if snaps else None), None, {"nfev": self.nfev}
        p_fin = np.array([self.fin_pressure(m) for m in m2_all]) - self.p0
        return (snaps[0] if snaps else None), p_fin, {"nfev": self.nfev,
                                                      "segments": len(t_out)}


# ============================================================================ cold start
COLD_CODE = ("import time, json; t0 = time.perf_counter(); "
             "from metacap_sim import load_scene; "
             "from metacap_sim.solve.run import simulate_network; "
             "t_imp = time.perf_counter(); "
             f"net = load_scene('{SCENE}'); "
             "t_load = time.perf_counter(); "
             "r = simulate_network(net); "
             "t_end = time.perf_counter(); "
             "print(json.dumps({'inside_s': t_end - t0, 'import_s': t_imp - t0, "
             "'load_scene_s': t_load - t_imp, 'simulate_network_s': t_end - t_load, "
             "'setup_s': r.stats['setup_s'], 'run_s': r.stats['run_s'], "
             "'observe_s': r.stats['observe_s'], 'snaps': r.snap_times}))")
# how much of a cold call is importing the solver stack (imported inside the first call)
IMPORT_CODE = ("import time, json; t0 = time.perf_counter(); import metacap_sim; "
               "t1 = time.perf_counter(); import jax, diffrax, optimistix; "
               "print(json.dumps({'metacap_sim_s': t1 - t0, "
               "'jax_diffrax_optimistix_s': time.perf_counter() - t1}))")


def cold_call(cache, code=COLD_CODE):
    """A fresh interpreter running ``code``, timed as a whole from outside."""
    env = dict(os.environ)
    if cache == "off":
        env["METACAP_SIM_CACHE_DIR"] = "off"
    else:
        env.pop("METACAP_SIM_CACHE_DIR", None)
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, check=False, cwd=Path(__file__).parent.parent)
    wall = time.perf_counter() - start
    if proc.returncode:
        return {"wall_s": wall, "failure": proc.stderr.strip().splitlines()[-1][:300]}
    inside = json.loads(proc.stdout.strip().splitlines()[-1])
    if "setup_s" in inside:
        inside["first_call_s"] = inside["setup_s"] + inside["run_s"] + inside["observe_s"]
    return {"wall_s": wall, **inside}


# ============================================================================ main
def main():
    t_start = time.perf_counter()
    net = load_scene(SCENE)
    out = {"scene": SCENE, "description": net.description, "target_error": TARGET,
           "fixed_times_s": TIMES, "atol_ratio": ATOL_RATIO,
           "machine": {"platform": platform.platform(), "python": platform.python_version(),
                       "processor": platform.processor() or platform.machine(),
                       "cpus": os.cpu_count()}}
    try:
        import jax
        import scipy

        out["machine"].update(jax=jax.__version__, scipy=scipy.__version__,
                              numpy=np.__version__)
    except ImportError:
        pass

    # ---------------------------------------------------------------- 1. reference
    compile_s = {}
    start = time.perf_counter()
    engine_run(net, REF["solver"], 1e-8, 1e-10)      # compiles dopri8 (dense output)
    compile_s["dopri8"] = time.perf_counter() - start
    start = time.perf_counter()
    t_ref, p_ref, r = engine_run(net, REF["solver"], REF["rtol"], REF["atol"])
    ref = {**REF, "max_steps": MAX_STEPS, "t_snap_s": t_ref, "p_fin_pa": p_ref,
           "seconds": time.perf_counter() - start, "steps": r.stats["steps"]}
    out["reference"] = ref
    print(f"reference: t_snap = {t_ref:.12f} s, fin p = {np.round(p_ref, 3)} Pa "
          f"({ref['steps']} steps)")

    # ---------------------------------------------------------------- 2. the engine
    engine = {}
    for solver in NET_SOLVERS:
        if solver not in compile_s:
            start = time.perf_counter()
            engine_run(net, solver, 1e-8, 1e-10)
            compile_s[solver] = time.perf_counter() - start
        rows = []
        for tol in NET_TOLS:
            try:
                run_s = []

                def call(tol=tol, solver=solver, run_s=run_s):
                    result = engine_run(net, solver, tol, ATOL_RATIO * tol)
                    run_s.append(result[2].stats["run_s"])
                    return result
                sec, (snap, p_fin, res), reps = warm_median(call)
                rows.append({"rtol": tol, "atol": ATOL_RATIO * tol, "seconds": sec,
                             "run_s": statistics.median(run_s[1:]),
                             "setup_s": res.stats["setup_s"],
                             "observe_s": res.stats["observe_s"], "steps": res.stats["steps"],
                             "repeats": reps, "t_snap_s": snap,
                             **errors(snap, p_fin, ref)})
            except Exception as err:  # noqa: BLE001
                rows.append({"rtol": tol, "failure": f"{type(err).__name__}: {err}"[:300]})
        engine[solver] = rows
        print(solver, [(r["rtol"], f"{r.get('max_error', np.nan):.1e}",
                        f"{r.get('seconds', np.nan) * 1e3:.1f} ms") for r in rows])
    out["engine"] = {"first_call_s_in_process": compile_s,
                     "note": "first call at rtol 1e-8 in this process (tracing + compilation "
                             "or the persistent cache's load), dense output, max_steps "
                             f"{MAX_STEPS}; 'seconds' = warm wall of the whole "
                             "simulate_network call, run_s = its segment loop", "runs": engine}

    # ---------------------------------------------------------------- 3. scipy textbook
    tb = Textbook(net)
    start = time.perf_counter()
    for _ in range(200):
        float(tb.law_c.pressure(1e-6))
    law_us = (time.perf_counter() - start) / 200 * 1e6
    start = time.perf_counter()
    for _ in range(200):
        tb.rhs(0.0, np.array([1.05, 1.05]), 0)
    rhs_us = (time.perf_counter() - start) / 200 * 1e6
    start = time.perf_counter()
    t_x, p_x, info = tb.run("DOP853", REF["rtol"], REF["atol"])
    cross = {"method": "scipy DOP853 (textbook formulation)", "rtol": REF["rtol"],
             "atol": REF["atol"], "seconds": time.perf_counter() - start, "t_snap_s": t_x,
             "p_fin_pa": p_x, **errors(t_x, p_x, ref), **info}
    ref["cross_check"] = cross
    own_ref = {"t_snap_s": t_x, "p_fin_pa": p_x}
    print(f"cross-check DOP853 textbook: snap {t_x:.12f} s, errors vs reference "
          f"{cross.get('snap_time_error', np.nan):.2e} (snap) "
          f"{cross.get('pressure_error', np.nan):.2e} (fin p)")
    peers = {}
    for method in SCIPY_METHODS:
        rows = []
        for tol in SCIPY_TOLS:
            if any(r.get("seconds", 0) > SCIPY_RUN_BUDGET_S or "skipped" in r.get("failure", "")
                   for r in rows):
                rows.append({"rtol": tol, "failure": "skipped: a looser run exceeded "
                             f"{SCIPY_RUN_BUDGET_S} s (time budget)"})
                continue
            try:  # nothing to compile: the first call is one of the timed samples
                sec, res, reps = median_runs(lambda m=method, tol=tol: tb.run(m, tol))
                snap, p_fin, info = res
                rows.append({"rtol": tol, "atol": ATOL_RATIO * tol, "seconds": sec,
                             "repeats": reps, "t_snap_s": snap, **info,
                             **errors(snap, p_fin, ref),
                             **{f"{k}_own": v for k, v in errors(snap, p_fin, own_ref).items()}})
            except Exception as err:  # noqa: BLE001
                rows.append({"rtol": tol, "failure": f"{type(err).__name__}: {err}"[:300]})
        peers[method] = rows
        print(method, [(r["rtol"], f"{r.get('max_error', np.nan):.1e}",
                        f"{r.get('seconds', np.nan) * 1e3:.0f} ms") for r in rows])
    out["scipy_textbook"] = {"law_pressure_call_us": law_us, "rhs_call_us": rhs_us,
                             "x_a_m3": tb.x_a, "x_b_m3": tb.x_b,
                             "note": "times = wall of the whole run (solve_ivp segments, "
                                     "restart, fin pressures at TIMES)", "runs": peers}

    # ---------------------------------------------------------------- 4. matched error
    def at(rows, key):
        return time_at_error([(r["rtol"], r.get(key), r.get("seconds")) for r in rows
                              if key in r], TARGET)

    def matched_table(suffix):
        """Per measure: each method's time at error <= TARGET, the best of each side and
        their ratio; scipy errors against the engine's reference (suffix "") or against the
        textbook's own converged solution (suffix "_own")."""
        result = {}
        for key in ("snap_time_error", "pressure_error", "max_error"):
            table = {}
            for solver, rows in engine.items():
                table[f"engine {solver}"] = at(rows, key)
            for method, rows in peers.items():
                table[f"scipy {method}"] = at(rows, key + suffix)

            def best(prefix, table=table):
                cands = [(k, v[0]) for k, v in table.items() if k.startswith(prefix)
                         and v[0] is not None]
                return min(cands, key=lambda kv: kv[1]) if cands else (None, None)

            b_eng, b_sci = best("engine"), best("scipy")
            result[key] = {"per_method": {k: {"seconds": v[0], "how": v[1]}
                                          for k, v in table.items()},
                           "best_engine": b_eng, "best_scipy": b_sci,
                           "ratio_best_scipy_to_best_engine":
                               None if None in (b_eng[1], b_sci[1]) else b_sci[1] / b_eng[1]}
        return result

    matched = matched_table("")
    out["at_error_1e-6_own_reference"] = matched_table("_own")
    out["at_error_1e-6_note"] = (
        "at_error_1e-6: every error against the engine's reference (dopri8 rtol 1e-12), as "
        "specified; at_error_1e-6_own_reference: scipy errors against the textbook's own "
        "converged solution (DOP853 rtol 1e-12, reference.cross_check), i.e. solver error "
        "only. The two references differ by reference.cross_check's errors (a formulation "
        "difference, not a solver error); when that is near the target, only the second "
        "compares the solvers.")
    out["at_error_1e-6"] = matched
    out["target_ratio"] = 10.0

    # cold first call in fresh subprocesses
    cold = {"code": COLD_CODE}
    cold["cache_off"] = cold_call("off")
    cold["cache_fill"] = cold_call("default")     # fills the default cache if it was empty
    warm_runs = [cold_call("default") for _ in range(2)]
    cold["cache_warm_runs"] = warm_runs
    ok = [w["wall_s"] for w in warm_runs if "failure" not in w]
    cold["cache_warm_wall_s_median"] = statistics.median(ok) if ok else None
    cold["target_s"] = 3.0
    cold["imports_only"] = cold_call("default", IMPORT_CODE)
    cold["note"] = ("wall_s: the whole subprocess (interpreter start to exit); first_call_s = "
                    "setup_s + run_s + observe_s of simulate_network's stats (setup_s includes "
                    "importing diffrax/optimistix and the setup's trace + compile or cache "
                    "load); imports_only: a separate process importing the solver stack")
    out["cold_start"] = cold
    print("cold:", {k: round(v["wall_s"], 2) for k, v in cold.items()
                    if isinstance(v, dict) and "wall_s" in v},
          "warm-cache walls", [round(w["wall_s"], 2) for w in warm_runs])

    # ---------------------------------------------------------------- 5. gripper_90mL
    out["gripper_90mL"] = gripper()
    out["total_s"] = time.perf_counter() - t_start
    path = dump("network_speed.json", out)
    plot(out)
    summary(out)
    print("wrote", path, "and", RESULTS / "network_speed.png",
          f"({out['total_s']:.0f} s)")


def gripper():
    from metacap_sim.levels.quasistatic import simulate_quasistatic

    scene = load_scene("gripper_90mL")
    t1 = float(scene.t1)
    net = Network.from_scene(scene)
    ref = simulate_quasistatic(scene, t1=t1, points=800, gauss=8).events[0]["t_s"]
    res = {"t1_s": t1, "reference": {"method": "quadrature, 800 intervals, 8 Gauss points",
                                     "t_snap_s": ref}}
    tol = (1e-8, 1e-10)

    def first_snap(events):
        return next(e["t_s"] for e in events if e["kind"] == "snap")

    def network():
        return first_snap(simulate_network(net, t1, solver="tsit5", rtol=tol[0],
                                           atol=tol[1]).events)

    def quasistatic():
        return first_snap(simulate_quasistatic(scene, t1=t1).events)

    for name, fn, how in (("network tsit5", network,
                           f"simulate_network rtol {tol[0]:g}, atol {tol[1]:g}"),
                          ("quasistatic", quasistatic, "simulate_quasistatic defaults")):
        start = time.perf_counter()
        first = fn()
        first_s = time.perf_counter() - start
        sec, t, reps = warm_median(fn, first=first)
        res[name] = {"how": how, "first_call_s": first_s, "seconds": sec, "repeats": reps,
                     "t_snap_s": t, "error": abs(t - ref) / ref}
    base = res["quasistatic"]["seconds"]
    for name in ("network tsit5", "quasistatic"):
        res[name]["ratio_to_quasistatic"] = res[name]["seconds"] / base
    print("gripper_90mL:", {k: (f"{v['seconds'] * 1e3:.2f} ms", f"{v['error']:.1e}")
                            for k, v in res.items() if isinstance(v, dict) and "seconds" in v})
    return res


def plot(out, path=None):
    """Draw ``out`` (as main() builds it, or read back from network_speed.json) into ``path``
    (default results/network_speed.png): the two work-precision panels stacked, with one key
    below them, sized for the docs' page width (text of 10.5 pt or more)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 11), sharey=True, layout="constrained")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, key, label in zip(axes, ("snap_time_error", "pressure_error"),
                              ("relative error of the first snap time",
                               "fin-pressure error at the fixed times (relative to max |P|)")):
        c = iter(colours)
        for solver, rows in out["engine"]["runs"].items():
            pts = [(max(r[key], 1e-16), r["seconds"]) for r in rows if key in r]
            if pts:
                ax.loglog(*zip(*pts), "o-", color=next(c), label=f"network engine {solver}")
        for method, rows in out["scipy_textbook"]["runs"].items():
            colour = next(c)
            for suffix, style, extra in (("", "^--", "error vs engine ref."),
                                         ("_own", "v:", "error vs own ref.")):
                pts = [(max(r[key + suffix], 1e-16), r["seconds"]) for r in rows
                       if key + suffix in r]
                if pts:
                    ax.loglog(*zip(*pts), style, color=colour, mfc="none",
                              alpha=1.0 if not suffix else 0.6,
                              label=f"scipy {method}, {extra}")
        floor = out["reference"]["cross_check"].get(key)
        if floor:
            ax.axvline(floor, color="tab:red", ls="-.", lw=0.9,
                       label="gap between the two references")
        ax.axvline(out["target_error"], color="grey", ls=":", lw=1.2,
                   label=f"target error {out['target_error']:g}")
        ax.set_xlabel(label, fontsize=11.5)
        ax.set_ylabel("warm wall time per run [s]", fontsize=11.5)
        ax.tick_params(labelsize=10.5)
        ax.grid(True, which="major", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=10.5)
    fig.suptitle(f"{out['scene']}: work-precision of the network engine and of scipy's "
                 "solve_ivp on the textbook ODE\n(engine reference: dopri8 rtol 1e-12; own "
                 "reference: scipy DOP853 rtol 1e-12)", fontsize=11.5)
    fig.savefig(RESULTS / "network_speed.png" if path is None else path, dpi=120)
    plt.close(fig)


def summary(out):
    def ms(s):
        return "-" if s is None else f"{s * 1e3:.3g} ms"

    def cell(v):
        if v["seconds"] is None:
            return v["how"]
        return ms(v["seconds"]) + (" (<=)" if v["how"] == "loosest" else "")

    cross = out["reference"]["cross_check"]
    print(f"\nreference check: textbook DOP853 rtol 1e-12 vs engine dopri8 rtol 1e-12: snap "
          f"{cross.get('snap_time_error', np.nan):.2e}, fin pressure "
          f"{cross.get('pressure_error', np.nan):.2e}")
    for title, m in (("errors vs the engine reference", out["at_error_1e-6"]),
                     ("scipy errors vs its own converged reference",
                      out["at_error_1e-6_own_reference"])):
        print(f"\n=== swimmer_channel: time at error <= 1e-6 (warm wall, median); {title} ===")
        keys = list(m["max_error"]["per_method"])
        print(f"{'method':<20}" + "".join(f"{k:>20}" for k in m))
        for k in keys:
            print(f"{k:<20}" + "".join(f"{cell(m[key]['per_method'][k]):>20}" for key in m))
        for key, v in m.items():
            r = v["ratio_best_scipy_to_best_engine"]
            print(f"  {key}: best engine {v['best_engine'][0]} {ms(v['best_engine'][1])}, best "
                  f"scipy {v['best_scipy'][0]} {ms(v['best_scipy'][1])}, ratio "
                  f"{'-' if r is None else f'{r:.2f}'}x (target >= 10x)")
    cold = out["cold_start"]

    def cold_text(c):
        if "failure" in c:
            return f"{c['wall_s']:.2f} s (failed: {c['failure']})"
        return (f"{c['wall_s']:.2f} s [import {c['import_s']:.2f}, load {c['load_scene_s']:.2f},"
                f" simulate_network {c['simulate_network_s']:.2f} (setup {c['setup_s']:.2f},"
                f" run {c['run_s']:.2f}, observe {c['observe_s']:.2f})]")

    print("\ncold first call, fresh subprocess wall (target < 3 s with a warm cache):")
    print("  cache off:   " + cold_text(cold["cache_off"]))
    print("  cache fill:  " + cold_text(cold["cache_fill"]))
    for w in cold["cache_warm_runs"]:
        print("  cache warm:  " + cold_text(w))
    imp = cold.get("imports_only", {})
    if "jax_diffrax_optimistix_s" in imp:
        print(f"  (imports alone: metacap_sim {imp['metacap_sim_s']:.2f} s, jax + diffrax + "
              f"optimistix {imp['jax_diffrax_optimistix_s']:.2f} s)")
    g = out["gripper_90mL"]
    print("\ngripper_90mL first snap (warm median; error vs quadrature 800 x 8):")
    for k in ("network tsit5", "quasistatic"):
        v = g[k]
        print(f"  {k:<26} {ms(v['seconds']):>10}  error {v['error']:.1e}  "
              f"{v['ratio_to_quasistatic']:.2f}x the quasistatic time  (first call "
              f"{v['first_call_s']:.2f} s)")


if __name__ == "__main__":
    if "--plot-only" in sys.argv:  # redraw from results/network_speed.json (no runs)
        plot(json.loads((RESULTS / "network_speed.json").read_text()))
    else:
        main()
