"""From the raw outputs of the jitted solve to a :class:`SimulationResult` (:func:`_finish`):
the saved points of the segments joined (:func:`_points`), their observables computed in one
jitted, vmapped pass (:func:`_observe_points`, on the finite saved points only), the checks
(solver failures, the cap's table) and the events (:mod:`.events`).
"""

from __future__ import annotations

import itertools
import operator
import time
from typing import NamedTuple

import numpy as np

from .._jax import jax_module
from ..errors import SolverError
from ..result_table import SimulationResult
from .events import _gate_events, _hybrid_event, _inertial_events
from .model import Model


class RawRun:
    """Raw outputs of the jitted solve(s) of one run (see :func:`make_run`): ``parts``, one
    dict of NumPy arrays per jitted call (``outs``: per-segment times ``ts``, scaled states
    ``ys`` (unused slots are inf), branch, gate, event flags, diffrax result codes and step
    counts, and with output times ``user_ts``, ``user_ys``; ``carry``: the state at the end;
    ``folds``; ``prm`` with the derived values), ``compile_s`` (0 when the executable was
    cached), ``run_s`` (the jitted calls), the tolerances and the output times ``save_at``
    (None: the solver's steps) used."""

    def __init__(self, parts, compile_s, run_s, rtol, atol, save_at=None):
        self.parts, self.compile_s, self.run_s = parts, compile_s, run_s
        self.rtol, self.atol, self.save_at = rtol, atol, save_at


class _Points(NamedTuple):
    """Saved points of one run: times [s], scaled states (leaves with a leading point axis),
    branch and gate states per point."""

    t: np.ndarray
    ys: dict
    branch: np.ndarray
    gate: np.ndarray


def _join(chunks, n_gates):
    """:class:`_Points` of chunks (t, ys, branch, gate), each with one branch and gate."""
    return _Points(np.concatenate([c[0] for c in chunks]),
                   {k: np.concatenate([c[1][k] for c in chunks]) for k in chunks[0][1]},
                   np.concatenate([np.full(c[0].size, c[2], np.int64) for c in chunks]),
                   np.concatenate([np.broadcast_to(c[3], (c[0].size, n_gates))
                                   for c in chunks]))


def _end_point(chunk, last):
    """The first or (``last``) the last point of a chunk, as a chunk."""
    i = slice(-1, None) if last else slice(0, 1)
    return (chunk[0][i], {k: v[i] for k, v in chunk[1].items()}, chunk[2], chunk[3])


def _points(mdl, parts, save_at):
    """The saved points of one run's parts, joined: (steps, events, user, steps count,
    rejected count). ``steps``: the solver's steps (:class:`_Points`, the finite ones) with
    ``events`` the indices of the hybrid snaps in them; ``user``: the states at the output
    times ``save_at`` (None without), each time taken from the segment that contains it
    (t0 <= t < t_end; the last segment also t = t1), with the state just before each hybrid
    snap (the segment's last step) and just after it (the next segment's first point); a
    time exactly at a snap is given by that landing point. ``parts``: [(raw part, lane or
    None)]."""
    steps, user, events = [], [], []
    n_steps = rejected = offset = 0
    n_user = 0 if save_at is None else save_at.size  # the rest is padding (see _padded)
    after_snap = False
    for part, lane in parts:
        o = part["outs"]
        if lane is not None:
            o = jax_module().tree_util.tree_map(operator.itemgetter(lane), o)
        n_steps += int(o["steps"].sum())
        rejected += int(o["rejected"].sum())
        for s in range(o["ts"].shape[0]):
            if not o["active"][s]:
                continue
            ts = o["ts"][s]
            # diffrax saves t1 twice after an event-armed solve that ends without one
            keep = np.isfinite(ts)
            keep[1:] &= ts[1:] != ts[:-1]
            ys = {k: v[s][keep] for k, v in o["ys"].items()}
            chunk = (ts[keep], ys, o["branch"][s], o["gate"][s])
            steps.append(chunk)
            offset += chunk[0].size
            if o["fold"][s]:
                events.append(offset - 1)  # the state at the event; the next is the landing
            if save_at is None:
                continue
            t0, t_end = chunk[0][0], o["t_end"][s]
            inside = ((save_at > t0) if after_snap else (save_at >= t0)) & (
                (save_at < t_end) if o["hit"][s] else (save_at <= t_end))
            inside &= np.isfinite(o["user_ts"][s][:n_user])
            if after_snap:
                user.append(_end_point(chunk, last=False))
            user.append((o["user_ts"][s][:n_user][inside],
                         {k: v[s][:n_user][inside] for k, v in o["user_ys"].items()},
                         o["branch"][s], o["gate"][s]))
            if o["fold"][s]:
                user.append(_end_point(chunk, last=True))
            after_snap = bool(o["fold"][s])
    n_gates = len(mdl.gates)
    return (_join(steps, n_gates), events, _join(user, n_gates) if user else None, n_steps,
            rejected)


def _as_arrays(tree):
    """Arguments as NumPy arrays of fixed dtype (float64, int64, bool), so that the cached
    executable of :class:`_Runner` sees the same signature on every call."""
    jax = jax_module()

    def conv(a):
        if isinstance(a, (bool, np.bool_)):
            return np.asarray(a, bool)
        if isinstance(a, (int, np.integer)):
            return np.asarray(a, np.int64)
        a = np.asarray(a)
        if a.dtype.kind == "f":
            return a.astype(np.float64, copy=False)
        if a.dtype.kind in "iu":
            return a.astype(np.int64, copy=False)
        return a

    return jax.tree_util.tree_map(conv, tree)


_OBSERVERS: dict = {}


def _observe_points(model: Model, prm, folds, ys, branch, gate, per_point):
    """Observables of the saved points only, in one jitted, vmapped pass (NumPy in and out);
    for the inertial model also the moving equilibria of :meth:`Model.equilibria`.

    ``ys`` (leaves with a leading point axis), ``branch`` and ``gate`` per point; ``prm`` and
    ``folds`` shared by every point, or (``per_point``) with the same leading axis. The points
    are padded to a power of four (>= 64), so that few shapes are ever compiled."""
    jax = jax_module()
    key = (model.scene.structure_key(), model.model, per_point)
    if key not in _OBSERVERS:
        axis = 0 if per_point else None

        def point(p, f, y, b, g):
            ob = model.observe(p, y, b, f, g)
            if model.model == "inertial":
                ob.update(model.equilibria(p, ob, f))
            return ob

        def obs(prm_, folds_, ys_, branch_, gate_):
            return jax.vmap(point, in_axes=(axis, axis, 0, 0, 0))(prm_, folds_, ys_, branch_,
                                                                  gate_)

        _OBSERVERS[key] = jax.jit(obs)
    n = branch.shape[0]
    size = 1 << max(6, 2 * (((n - 1).bit_length() + 1) // 2))  # 64, 256, 1024, ...

    def pad(a):
        a = np.asarray(a)
        return np.concatenate([a, np.repeat(a[-1:], size - n, axis=0)]) if size > n else a

    args = (prm, folds, ys, branch, gate)
    if per_point:
        args = jax.tree_util.tree_map(pad, args)
    else:
        args = (prm, folds) + jax.tree_util.tree_map(pad, (ys, branch, gate))
    out = _OBSERVERS[key](*_as_arrays(args))
    return {k: np.asarray(v)[:n] for k, v in out.items() if v is not None}


def _series(mdl, prm, pts, ob):
    """The time series (SI) of points ``pts`` with their observables ``ob``."""
    series = {"t": pts.t, "p_gauge": ob["p"] - prm["p0"], "cap_dv": ob["x"],
              "cap_rate": ob["v"], "cap_accel": ob["a"], "actuator_dv": ob["y"],
              "gas_mass": ob["m"], "temperature": ob["temperature"], "flows": ob["q"],
              "delivered": ob["delivered"], "volume": ob["volume"]}
    if mdl.gates:
        series["gates"] = np.ascontiguousarray(pts.gate)
    if "u" in ob:
        series["internal_energy"] = ob["u"]
    if mdl.model == "inertial":
        series["work_gas"] = pts.ys["w"][:, 0] * prm["w_ref"]
        series["work_dissipated"] = pts.ys["w"][:, 1] * prm["w_ref"]
    return series


def _check_part(cfg, name, t1, outs):
    import diffrax as dfx

    bad = np.flatnonzero(outs["active"] & ~outs["ok"])
    if bad.size:
        s = bad[0]
        code = int(outs["result"][s])
        message = dfx.RESULTS._index_to_message[code].split("\n")[0] or f"code {code}"
        raise SolverError(_failure_message(cfg, name, float(outs["t_end"][s]), t1, code,
                                           message))


def _failure_message(cfg, name, t_reached, t1, code, message):
    other = "kvaerno5" if cfg.solver != "kvaerno5" else "tsit5"
    hint = (f"try another solver (--solver {other}), looser tolerances (rtol {cfg.rtol:g} -> "
            f"{cfg.rtol * 100:g}), a larger max_steps (now {cfg.max_steps})")
    if cfg.model == "inertial":
        hint += ", or the hybrid model"
    return (f"scene '{name}': the {cfg.model} solve with {cfg.solver} failed at t = "
            f"{t_reached:.6g} s of {t1:g} s (diffrax: {message}); {hint}")


def _check_table(mdl, series, name):
    law = mdl.scene.cap.law
    x = series["cap_dv"]
    pad = 1e-9 * law.dv_max
    if np.any(x < -pad) or np.any(x > law.dv_max + pad) or not np.all(np.isfinite(x)):
        k = np.flatnonzero((x < -pad) | (x > law.dv_max + pad) | ~np.isfinite(x))[0]
        raise SolverError(f"scene '{name}': at t = {series['t'][k]:.6g} s the cap volume "
                          f"{x[k] * 1e6:.6g} mL leaves the table of law '{law.name}' "
                          f"[0, {law.dv_max * 1e6:.6g}] mL (a snap with no landing inside "
                          "it, or a chamber emptied below ambient); extend the law or "
                          "change the scene")
    act = mdl.scene.actuator
    if act is not None and np.any(series["actuator_dv"] > act.law.dv_max * (1 + 1e-9)):
        raise SolverError(f"scene '{name}': the actuator volume leaves the table of law "
                          f"'{act.law.name}' (max {act.law.dv_max * 1e6:.6g} mL)")


def _finish(mdl, cfg, runs, name, t1, compile_time, run_time, save_at=None):
    """Results of one or more runs (a sweep's lanes): ``runs`` = [[(raw part, lane), ...]].
    Checks the solves, computes the observables of every saved point (steps and output
    times) in one pass, joins the segments, finds the events on the steps; the series are
    given at the output times ``save_at`` if set, else at the steps."""
    for parts in runs:
        for part, lane in parts:
            o = part["outs"]
            _check_part(cfg, name, t1, {k: o[k] if lane is None else o[k][lane]
                                        for k in ("active", "ok", "result", "t_end")})
    pts = [_points(mdl, parts, save_at) for parts in runs]
    sets = [p for run in pts for p in (run[0], run[2]) if p is not None]
    counts = [p.t.size for p in sets]
    ys = {k: np.concatenate([p.ys[k] for p in sets]) for k in sets[0].ys}
    branch = np.concatenate([p.branch for p in sets])
    gate = np.concatenate([p.gate for p in sets])
    first, lane0 = runs[0][0]
    start = time.perf_counter()
    if lane0 is None:  # one run (all its parts share prm and folds)
        prm_all, folds_all = first["prm"], tuple(first["folds"])
        obs = _observe_points(mdl, prm_all, folds_all, ys, branch, gate, per_point=False)
    else:  # lanes of one sweep call: parameters per point
        per_set = [parts[0][1] for parts, run in zip(runs, pts)
                   for p in (run[0], run[2]) if p is not None]
        idx = np.repeat(per_set, counts)
        prm_all = {k: np.asarray(v)[idx] for k, v in first["prm"].items()}
        folds_all = tuple(np.asarray(f)[idx] for f in first["folds"])
        obs = _observe_points(mdl, prm_all, folds_all, ys, branch, gate, per_point=True)
    observe_time = time.perf_counter() - start
    bounds = np.cumsum([0] + counts)
    obs_sets = [{k: v[lo:hi] for k, v in obs.items()} for lo, hi in itertools.pairwise(bounds)]
    results = []
    for parts, (step_pts, evs, user_pts, steps, rejected) in zip(runs, pts):
        part, lane = parts[0]
        prm = {k: float(np.asarray(v) if lane is None else np.asarray(v)[lane])
               for k, v in part["prm"].items()}
        folds = [float(np.asarray(f) if lane is None else np.asarray(f)[lane])
                 for f in part["folds"]]
        ob = obs_sets.pop(0)
        series = _series(mdl, prm, step_pts, ob)
        names = ("x_a_m3", "x_b_m3", "m_top_kg", "m_bottom_kg", "landing_up_m3",
                 "landing_down_m3")
        fold = dict(zip(names, folds))
        events = [_hybrid_event(series, i) for i in evs]
        if series["t"][-1] < t1 * (1 - 1e-12):
            raise SolverError(_failure_message(cfg, name, float(series["t"][-1]), t1, None,
                                               "stopped early"))
        _check_table(mdl, series, name)
        if cfg.model == "inertial":
            events = _inertial_events(series, fold, mdl.scene.cap.law.dv_max,
                                      ob["x_eq"], ob["x_eq_rate"])
        if mdl.gates:
            events = sorted(events + _gate_events(series, tuple(mdl.scene.gates)),
                            key=lambda e: e["t_s"])
        at_t1 = None
        if user_pts is not None:  # the steps end at t1: keep that state for ``final``
            at_t1 = {k: v[-1:] for k, v in series.items()}
            series = _series(mdl, prm, user_pts, obs_sets.pop(0))
        stats = {"steps": steps, "rejected_steps": rejected, "compile_s": compile_time,
                 "run_s": run_time, "observe_s": observe_time, "rtol": cfg.rtol,
                 "atol": cfg.atol, "max_steps": cfg.max_steps,
                 "points": int(series["t"].size)}
        results.append(SimulationResult(scene=name, model=cfg.model, solver=cfg.solver, t1=t1,
                                        series=series, events=events, stats=stats, folds=fold,
                                        device_names=tuple(n for n, _, _ in mdl.devices),
                                        at_t1=at_t1))
    return results
