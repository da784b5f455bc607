"""Shared machinery of the speed/accuracy benchmarks (not part of the test suite).

Two kinds of runner solve THE SAME equations, the scaled JAX vector field of
:class:`metacap_sim.levels.network_model.NetworkModel` (a one-chamber scene as its one-node
network, ``Network.from_scene``):

- :class:`OurRunner`: the network engine's ``simulate_network`` (what ``simulate`` runs for
  the ODE levels): tolerances are traced arguments of the jitted solve, so one compilation
  serves every tolerance of a sweep; results go through the engine's own finishing (events,
  checks, ``SolverError``). ``check_against_simulate`` verifies that it reproduces
  ``simulate``.
- :class:`ScipyRunner`: ``scipy.integrate.solve_ivp`` on the public
  ``levels.network_peers.flat_problem`` (``NetworkModel.vector_field`` flattened to a vector and
  jitted, with the analytic Jacobian ``jax.jacfwd`` of it, for Radau/BDF/LSODA); the
  hybrid model's snaps are terminal ``solve_ivp`` events on the cap's fold value followed by a
  restart on the other branch at the same state (the jump is a change of branch at fixed gas
  content), the inertial model's snap time the crossing of the stability limit x_a (an
  event).

Times: ``median_time`` of warm repeats; compile time = first call minus the warm median.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from metacap_sim import simulate
from metacap_sim.network.description import Network
from metacap_sim.solve.run import simulate_network
from metacap_sim.levels.network_peers import flat_problem

RESULTS = Path(__file__).parent / "results"
TOLERANCES = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10]
ATOL_RATIO = 1e-2           # atol = 1e-2 rtol on the scaled (order-one) states, for every method
SCIPY_METHODS = ("RK45", "DOP853", "Radau", "BDF", "LSODA")
SCIPY_IMPLICIT = ("Radau", "BDF", "LSODA")
SCIPY_MAX_NFEV = 100_000    # evaluation budget of a scipy run (its analogue of max_steps)


class BudgetExceeded(RuntimeError):
    pass


def median_time(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def repeats_for(seconds):
    """Warm repeats: 5 for fast runs, 3 for runs over 0.3 s (the run must stay ~10 min)."""
    return 5 if seconds < 0.3 else 3


# ============================================================================ our solvers
class OurRunner:
    """One (scene, model, solver) of the library through the network engine's
    ``simulate_network`` (compiled once per structure: tolerances are traced arguments), each
    ``run(rtol)`` one solve plus the engine's own finishing (observables, events, checks,
    ``SolverError``), exactly what ``simulate`` does for the ODE levels."""

    def __init__(self, scene, model, solver, t1, prm_overrides=None, max_steps=None):
        self.model, self.solver, self.t1 = model, solver, float(t1)
        self.max_steps = max_steps
        self.scene = scene if not prm_overrides else with_parameters(scene, prm_overrides)
        self.net = (self.scene if isinstance(self.scene, Network)
                    else Network.from_scene(self.scene))

    def run(self, rtol):
        """(result, solve seconds, wall seconds of the whole call: solve + observables +
        events, as ``simulate``)."""
        start = time.perf_counter()
        res = simulate_network(self.net, self.t1, model=self.model, solver=self.solver,
                               rtol=rtol, atol=ATOL_RATIO * rtol, max_steps=self.max_steps)
        wall = time.perf_counter() - start
        return res, res.stats["run_s"], wall


def with_parameters(scene, overrides):
    """The scene with cap.inertance / cap.damping_ratio replaced (public dataclasses)."""
    cap = scene.cap
    fields = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("cap.")}
    chamber = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("chamber.")}
    new = dataclasses.replace(scene, cap=dataclasses.replace(cap, **fields))
    if chamber:
        new = dataclasses.replace(new, chamber=dataclasses.replace(scene.chamber, **chamber))
    return new


def check_against_simulate(scene, model, solver, t1, rtol):
    """Snap times of the benchmark's runner (compiled at another tolerance first) against a
    plain ``simulate`` call at the same tolerance: must be identical."""
    runner = OurRunner(scene, model, solver, t1)
    runner.run(rtol * 10)  # compile at another tolerance, then reuse
    ours = runner.run(rtol)[0]
    pub = simulate(scene, t1, model=model, solver=solver, rtol=rtol, atol=ATOL_RATIO * rtol)
    a, b = ours.snap_times, pub.snap_times
    return {"runner_snaps_s": a, "simulate_snaps_s": b,
            "recompiled_for_second_tolerance": ours.stats["compile_s"] > 0,
            "max_abs_diff_s": max((abs(x - y) for x, y in zip(a, b)), default=0.0)
            if len(a) == len(b) else None}


# ============================================================================ scipy peers
class ScipyRunner:
    """solve_ivp on the model's JAX vector field (``levels.network_peers.flat_problem``: jitted,
    with the Jacobian by jax.jacfwd)."""

    def __init__(self, scene, model, t1, prm_overrides=None):
        self.model, self.t1 = model, float(t1)
        if prm_overrides:
            scene = with_parameters(scene, prm_overrides)
        if scene.gates:
            raise NotImplementedError("scipy peer: gated vents (valve) not wired")
        prob = self.problem = flat_problem(scene, model)
        self.folds, self.prm, self.y0, self.ix = prob.folds, prob.prm, prob.y0, prob.x_index
        self.nfev, self.budget = 0, SCIPY_MAX_NFEV

        def f(t, y, branch):
            self.nfev += 1
            if self.nfev > self.budget:
                raise BudgetExceeded(f"more than {self.budget} right-hand-side evaluations "
                                     "(the scipy analogue of max_steps)")
            return prob.f(t, y, branch)

        self.f = f
        self.jac = prob.jac
        self.ev = prob.event
        self.pressure = prob.pressure
        # warm the jits (their compile time is reported as the scipy "compile" time)
        start = time.perf_counter()
        for b in (0, 1):
            self.f(0.0, self.y0, b), self.jac(0.0, self.y0, b), self.ev(0.0, self.y0, b)
            self.pressure(self.y0, b)
        self.compile_s = time.perf_counter() - start

    def run(self, method, rtol, atol=None, dense=False, max_segments=8, budget=SCIPY_MAX_NFEV):
        """dict(t, p, branch, snaps, steps, nfev, seconds, dense) or raises. ``seconds``
        times the solve_ivp calls only (not the pressure evaluation afterwards)."""
        from scipy.integrate import solve_ivp

        atol = ATOL_RATIO * rtol if atol is None else atol
        self.nfev, self.budget, seconds = 0, budget, 0.0
        raw = []
        t0, y, branch = 0.0, self.y0.copy(), 0
        ts, ps, bs, snaps, sols, steps = [], [], [], [], [], 0
        jac_kw = {}
        for _ in range(max_segments):
            b = branch
            if method in SCIPY_IMPLICIT:
                jac_kw = {"jac": lambda t, yy, b=b: self.jac(t, yy, b)}
            if self.model == "hybrid":
                def ev(t, yy, b=b):
                    return self.ev(t, yy, b)
                ev.terminal, ev.direction = True, -1
            else:
                x_a = self.folds[0] / self.prm["x_ref"]
                ix = self.ix

                def ev(t, yy):
                    return yy[ix] - x_a
                ev.terminal, ev.direction = False, 1
            start = time.perf_counter()
            sol = solve_ivp(lambda t, yy, b=b: self.f(t, yy, b), (t0, self.t1), y, method=method,
                            rtol=rtol, atol=atol, events=ev, dense_output=dense, **jac_kw)
            seconds += time.perf_counter() - start
            if sol.status < 0:
                raise RuntimeError(f"solve_ivp {method}: {sol.message}")
            steps += sol.t.size - 1
            ts.append(sol.t)
            raw.append((sol.y.T, b))
            bs.append(np.full(sol.t.size, b))
            if dense:
                sols.append((sol.sol, b))
            if self.model == "inertial":
                snaps += list(sol.t_events[0])
                break
            if sol.status == 1:  # terminal event: snap, restart on the other branch
                t_ev, y_ev = float(sol.t_events[0][0]), sol.y_events[0][0]
                snaps.append(t_ev)
                t0, y, branch = t_ev, y_ev, 1 - branch
                continue
            break
        ps = [self.pressure(ys, b) - self.prm["p0"] for ys, b in raw]
        return {"t": np.concatenate(ts), "p": np.concatenate(ps), "branch": np.concatenate(bs),
                "snaps": snaps, "steps": steps, "nfev": self.nfev, "dense": sols,
                "seconds": seconds, "final_x": float(raw[-1][0][-1][self.ix]
                                                     * self.prm["x_ref"])
                if self.model == "inertial" else None}


# ============================================================================ errors
class Reference:
    """Dense reference: scipy DOP853 at rtol 1e-12 (atol 1e-14), piecewise per branch."""

    def __init__(self, runner: ScipyRunner, method="DOP853", rtol=1e-12, atol=1e-14):
        start = time.perf_counter()
        out = runner.run(method, rtol, atol=atol, dense=True, budget=3_000_000)
        self.seconds = time.perf_counter() - start
        self.runner, self.method = runner, method
        self.snaps = out["snaps"]
        self.pieces = out["dense"]  # [(OdeSolution, branch)]
        self.t, self.p = out["t"], out["p"]
        self.p_scale = float(np.max(np.abs(out["p"])))

    def pressure(self, t, branch):
        """Reference gauge pressure at times t on the given branch (hybrid: the piece of that
        branch nearest in time)."""
        t = np.asarray(t, float)
        out = np.empty_like(t)
        for b in np.unique(branch):
            sel = branch == b
            cands = [(k, s) for k, (s, bb) in enumerate(self.pieces) if bb == b]
            if not cands:
                out[sel] = np.nan
                continue
            tt = t[sel]
            best = np.full(tt.size, np.inf)
            vals = np.full(tt.size, np.nan)
            for _, s in cands:
                dist = np.maximum(s.t_min - tt, 0) + np.maximum(tt - s.t_max, 0)
                use = dist < best
                if use.any():  # clipped to the piece: before/after a snap the reference
                    # holds its state at the fold/landing (the time offset is the snap-time
                    # error, measured separately; extrapolating past a fold is meaningless)
                    ys = s(np.clip(tt[use], s.t_min, s.t_max))
                    vals[use] = self.runner.pressure(ys.T, int(b)) - self.runner.prm["p0"]
                    best[use] = dist[use]
            out[sel] = vals
        return out


def errors(ref: Reference, t, p, branch, snaps, window):
    """Snap-time error (relative to the reference snap time), pressure error in the snap window
    (max |dp| at the method's own output points / reference pressure scale), snap count."""
    out = {"n_snaps": len(snaps), "n_snaps_ref": len(ref.snaps)}
    if len(snaps) != len(ref.snaps) or not snaps:
        out["failure"] = (f"{len(snaps)} snaps, reference {len(ref.snaps)} (wrong branch or "
                          "missed snap)")
        return out
    out["snap_time_error"] = max(abs(a - b) / b for a, b in zip(snaps, ref.snaps))
    out["snap_time_abs_error_s"] = max(abs(a - b) for a, b in zip(snaps, ref.snaps))
    lo, hi = ref.snaps[0] - window, ref.snaps[0] + window
    idx = np.flatnonzero((t >= lo) & (t <= hi))
    before, after = np.flatnonzero(t < lo), np.flatnonzero(t > hi)
    idx = np.concatenate([before[-1:], idx, after[:1]]).astype(int)
    pr = ref.pressure(t[idx], branch[idx])
    out["pressure_error"] = float(np.max(np.abs(p[idx] - pr)) / ref.p_scale)
    out["pressure_points"] = int(idx.size)
    return out


def our_series(res):
    """(t, p_gauge, branch, snap times) of a SimulationResult; branch from the hybrid events."""
    s = res.series
    t = s["t"]
    branch = np.zeros(t.size, int)
    if res.model == "hybrid":
        b = 0
        # each event: point i is at the event, the landing (point i + 1) begins the next branch
        idx = np.searchsorted(t, [e["t_s"] for e in res.events], side="left") + 1
        for e, i in zip(res.events, idx):
            b = 1 if e["kind"] == "snap" else 0
            branch[i:] = b
    snaps = [e["t_s"] for e in res.events if e["kind"] == "snap"] if res.model == "inertial" \
        else [e["t_s"] for e in res.events]
    return t, s["p_gauge"], branch, snaps


# ============================================================================ curves
def time_at_error(points, target):
    """Seconds a method needs to reach error <= target, interpolated in log-log along its
    work-precision curve (points: [(tol, err, seconds)] of successful runs, any order).
    Returns (seconds, how): 'interp', 'loosest' (already met at the loosest tolerance: an upper
    bound) or (None, 'not reached')."""
    pts = sorted([p for p in points if p[1] is not None and p[1] > 0 and np.isfinite(p[1])],
                 key=lambda p: -p[0])
    if not pts:
        return None, "no data"
    # monotone envelope: best error reached so far as tolerance tightens
    env, best = [], math.inf
    for tol, err, sec in pts:
        best = min(best, err)
        env.append((best, sec))
    if env[0][0] <= target:
        return env[0][1], "loosest"
    for (e1, s1), (e2, s2) in zip(env, env[1:]):
        if e1 > target >= e2:
            if e1 == e2:
                return s2, "interp"
            f = (math.log(target) - math.log(e1)) / (math.log(e2) - math.log(e1))
            return math.exp(math.log(s1) + f * (math.log(s2) - math.log(s1))), "interp"
    return None, "not reached"


def dump(name, data):
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / name
    path.write_text(json.dumps(data, indent=1, default=_json_default, allow_nan=True))
    return path


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def failure_text(err):
    text = str(err).split("\n")[0]
    kind = type(err).__name__
    return f"{kind}: {text}"[:400]
