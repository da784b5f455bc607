"""Solving a scene: the options, the jitted run in segments and its cache of compiled
executables, and the entry points :func:`simulate`, :func:`make_run` (a reusable :class:`Run`)
and :func:`sweep`.

Restarts: the jitted run is a ``lax.scan`` over a fixed number of segments (``max_segments``),
each one ``diffrax.diffeqsolve`` from the previous end to t1 with the branch event; once a
segment ends without an event the remaining ones are empty solves (t0 = t1). This works under
``jax.vmap`` (see :func:`sweep`). A single run that used every segment continues from its last
state in a Python loop, so it has no limit on the number of snaps.

Cost: the jitted run returns the raw saved states only; the observables (pressure, cap volume,
flows, ...) are computed afterwards on the finite saved points (:mod:`.results`). Tolerances
and parameters are traced arguments, and the compiled executables are cached per scene
structure, model, solver and budgets (:func:`make_run`), so a repeat call neither traces nor
compiles.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from .._jax import compiling, jax_module, jax_numpy
from ..errors import InputTypeError, SceneError, SolverError
from ..inputs import as_choice, as_count, as_number, as_positive, as_times, show
from ..scene import MODELS, Scene, designs_of
from .model import DEFAULT_SOLVER, DEFAULT_TOL, SOLVERS, Model, make_solver
from .results import RawRun, SimulationResult, _as_arrays, _finish


@dataclass(frozen=True)
class RunConfig:
    """Options of one solve. Only :meth:`static` (model, solver, step and segment budgets)
    shapes the compiled code; the tolerances are traced arguments of it."""

    model: str
    solver: str
    rtol: float
    atol: float
    max_steps: int
    max_segments: int

    def static(self):
        return (self.model, self.solver, self.max_steps, self.max_segments)


def default_max_steps(model, t1):
    """Steps budget for the horizon: 4096 per segment for the hybrid model; for the inertial
    one, 4096 plus 2000 per second of horizon (measured: ~250 steps for a pump-driven snap)."""
    return 4096 if model == "hybrid" else 4096 + int(2000 * t1)


def _tolerances(model, rtol, atol):
    """(rtol, atol), the model's defaults for None, each checked in (0, 1)."""
    out = []
    for name, value, default in zip(("rtol", "atol"), (rtol, atol), DEFAULT_TOL[model]):
        x = as_number(default if value is None else value, name)
        if not 0 < x < 1:
            raise SceneError(f"{name} = {x:g}: must be in (0, 1)")
        out.append(x)
    return tuple(out)


def _config(scene, t1, model, solver, rtol, atol, max_steps, max_segments):
    """The validated options of a solve: (RunConfig, Model, t1)."""
    if not isinstance(scene, Scene):
        raise InputTypeError(f"scene = {show(scene)}: expected a Scene (load_scene(name) or "
                             f"Scene(...)), got {type(scene).__name__}")
    if model is None:  # a scene's "auto" or "quasistatic" runs here as the hybrid level
        model = scene.model if scene.model in MODELS else "hybrid"
    model = as_choice(model, MODELS, "model")
    t1 = scene.t1 if t1 is None else as_positive(t1, "t1", "s")
    solver = DEFAULT_SOLVER[model] if solver is None else as_choice(solver, SOLVERS, "solver")
    rtol, atol = _tolerances(model, rtol, atol)
    max_steps = (default_max_steps(model, t1) if max_steps is None
                 else as_count(max_steps, "max_steps"))
    max_segments = as_count(max_segments, "max_segments")
    segments = max_segments if model == "hybrid" or scene.gates else 1
    cfg = RunConfig(model, solver, rtol, atol, max_steps, segments)
    return cfg, Model(scene, model), t1


def _save_times(save_at, t1):
    """The output times ``save_at`` [s] checked by the one check of every level
    (:func:`~metacap_sim.inputs.as_times`); None stays None."""
    return None if save_at is None else as_times(save_at, t1)


def _padded(save_at, t1):
    """The output times as the jitted solve takes them: padded with t1 to a power of two
    (>= 8), so that few lengths, hence few executables, are ever compiled (the padding is
    dropped in :func:`_points`); length 0 for none."""
    if save_at is None:
        return np.zeros(0)
    size = 1 << max(3, (save_at.size - 1).bit_length())
    return np.concatenate([save_at, np.full(size - save_at.size, t1)])


def _segments_fn(model: Model, cfg: RunConfig):
    """The pure function (prm, rtol, atol, t_start, t1, y0, branch0, gate0, fresh, save_at)
    -> raw per-segment outputs (no observables: those are computed afterwards on the saved
    points only, see :func:`_observe_points`). ``fresh``: start from the initial state
    computed from ``prm`` inside the jit (``y0`` is then only a placeholder of the right
    shape).

    Every segment saves its start and its steps (``ts``, ``ys``: the events are located on
    them). ``save_at`` (times in [0, t1], traced: only its length shapes the executable; of
    length 0 for none; see :func:`_padded`) adds the states at those times (``user_ts``, ``user_ys``), from the
    solver's dense interpolation: each segment gets the times clipped to [t0, t1] (diffrax
    requires them inside the solve) and, after an event, inf for the times beyond it. Which
    of them belong to the segment is decided afterwards (:func:`_points`)."""
    import diffrax as dfx
    import optimistix as optx

    jax, jnp = jax_module(), jax_numpy()
    term = dfx.ODETerm(model.vector_field)
    hybrid = cfg.model == "hybrid"
    # diffrax reports the first listed condition that changed sign within a step, not the
    # earliest: the gates come first, since inside a branch a gate always switches before the
    # branch's fold (with several gates crossing in one step, the first listed wins)
    n_gates = len(model.gates)
    conds = tuple(model.gate_value(j) for j in range(n_gates)) + (
        (model.event_value,) if hybrid else ())
    directions = (False,) * n_gates + ((None,) if hybrid else ())
    # Newton must bring |event value| below atol: a gate's value moves at ~30/s through an
    # inertial snap, so 1e-14 would ask for an event time below float resolution
    atol_ev = 1e-12 if model.gates else 1e-14
    event = (dfx.Event(conds, root_finder=optx.Newton(rtol=1e-12, atol=atol_ev),
                       direction=directions) if conds else None)

    def run(prm, rtol, atol, t_start, t1, y0, branch0, gate0, fresh, save_at):
        solver = make_solver(cfg.solver, rtol, atol)
        controller = dfx.PIDController(rtol=rtol, atol=atol)
        user = save_at.shape[0] > 0  # static: the length is part of the signature
        prm = model.derived(prm)
        folds = model.fold_state(prm)
        y_start = model.initial_state(prm)
        y0 = jax.tree_util.tree_map(lambda a, b: jnp.where(fresh, a, b), y_start, y0)
        x_start = model.phys.start_volumes(prm)[0]
        gate0 = jnp.where(fresh, model.gate_at(prm, x_start), gate0)

        def segment(carry, _):
            t0, y, branch, gate, done = carry
            t0 = jnp.where(done, t1, t0)
            steps = dfx.SubSaveAt(t0=True, steps=True)
            subs = [steps, dfx.SubSaveAt(ts=jnp.clip(save_at, t0, t1))] if user else [steps]
            sol = dfx.diffeqsolve(term, solver, t0, t1, None, y,
                                  args=(prm, branch, folds, gate),
                                  saveat=dfx.SaveAt(subs=subs),
                                  stepsize_controller=controller, event=event,
                                  max_steps=cfg.max_steps, throw=False)
            ts, ys = sol.ts[0], sol.ys[0]
            finite = jnp.isfinite(ts)
            last = jnp.max(jnp.where(finite, jnp.arange(ts.size), 0))
            t_end = ts[last]
            y_end = jax.tree_util.tree_map(lambda a: a[last], ys)
            hit = (sol.result == dfx.RESULTS.event_occurred) & ~done
            ok = (sol.result == dfx.RESULTS.successful) | hit | done
            mask = sol.event_mask if conds else ()
            fold = hit & mask[n_gates] if hybrid else hit & False
            switched = jnp.stack([hit & mk for mk in mask[:n_gates]]) if n_gates \
                else jnp.zeros(0, bool)
            new_branch = jnp.where(fold, 1 - branch, branch)
            landed = model.gate_at(prm, model.cap_volume_of(prm, y_end, new_branch, folds))
            new_gate = jnp.where(fold, landed, jnp.where(switched, 1.0 - gate, gate))
            new = (t_end, y_end, new_branch, new_gate, done | ~hit)
            out = {"ts": ts, "ys": ys, "branch": branch, "gate": gate, "hit": hit,
                   "fold": fold, "ok": ok,
                   "active": ~done, "t_end": t_end,
                   "steps": jnp.where(done, 0, sol.stats["num_steps"]),
                   "rejected": jnp.where(done, 0, sol.stats["num_rejected_steps"]),
                   "result": jnp.asarray(sol.result._value)}
            if user:
                out.update(user_ts=sol.ts[1], user_ys=sol.ys[1])
            return new, out

        carry = (t_start + 0.0 * prm["chamber.volume"], y0, branch0, gate0, jnp.zeros((), bool))
        carry, outs = jax.lax.scan(segment, carry, None, length=cfg.max_segments)
        return {"outs": outs, "carry": carry, "folds": folds, "prm": prm}

    return run


def _signature(tree):
    jax = jax_module()
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((np.shape(a), np.asarray(a).dtype.str) for a in leaves)


class _Runner:
    """One jitted solve (optionally vmapped over named parameters) with its compiled
    executables per argument signature: a repeat call neither traces, lowers nor compiles."""

    def __init__(self, model: Model, cfg: RunConfig, batched: tuple | None):
        jax = jax_module()
        self.model, self.cfg, self.batched = model, cfg, batched
        run = _segments_fn(model, cfg)
        if batched is None:
            self.jitted = jax.jit(run)
        else:
            def vrun(values, prm, *rest):
                return jax.vmap(lambda v: run({**prm, **dict(zip(batched, v))}, *rest))(values)
            self.jitted = jax.jit(vrun)
        self.executables = {}

    def __call__(self, *args):
        """(raw outputs, compile seconds (0 if cached), run seconds)."""
        args = _as_arrays(args)
        sig = _signature(args)
        exe = self.executables.get(sig)
        compile_s = 0.0
        if exe is None:
            start = time.perf_counter()
            with compiling("one-chamber solve"):
                exe = self.executables[sig] = self.jitted.lower(*args).compile()
            compile_s = time.perf_counter() - start
        start = time.perf_counter()
        out = exe(*args)
        out["outs"]["ts"].block_until_ready()
        return out, compile_s, time.perf_counter() - start


_RUNNERS: dict = {}


def _runner(model: Model, cfg: RunConfig, batched: tuple | None) -> _Runner:
    """The cached :class:`_Runner` of a scene structure, model, solver and budgets."""
    key = (model.scene.structure_key(), cfg.static(), batched)
    if key not in _RUNNERS:
        _RUNNERS[key] = _Runner(model, cfg, batched)
    return _RUNNERS[key]


def _to_numpy(tree):
    return jax_module().tree_util.tree_map(np.asarray, tree)


class Run:
    """A scene's solve, compiled once per (scene structure, model, solver, budgets) and reused
    for every parameter set and tolerance: ``run(params=None, rtol=None, atol=None,
    save_at=None)`` returns a :class:`RawRun` (the jitted solve, restarted in Python if it
    used every segment); ``run.result(raw)`` turns it into a :class:`SimulationResult`;
    ``run.simulate(...)`` does both. ``params``: overrides by name (``"chamber.volume"``,
    ``"pump.free_flow"``, or a key of :meth:`Scene.parameters`); ``save_at``: output times
    (see :func:`simulate`; default the ones given to the constructor), traced like the
    parameters, so only their number shapes the executable. Made by :func:`make_run`."""

    def __init__(self, scene, t1=None, *, model=None, solver=None, max_steps=None,
                 max_segments=4, save_at=None):
        self.cfg, self.mdl, self.t1 = _config(scene, t1, model, solver, None, None, max_steps,
                                              max_segments)
        self.save_at = _save_times(save_at, self.t1)
        self.scene = scene
        self._base = scene.parameters()
        self._runner = _runner(self.mdl, self.cfg, None)

    @property
    def model(self):
        return self.cfg.model

    @property
    def solver(self):
        return self.cfg.solver

    def parameters(self, params=None):
        """The solver's ``prm`` with the overrides ``params``, validated as a scene's."""
        return self.scene.with_parameters(params).parameters() if params else dict(self._base)

    def __call__(self, params=None, rtol=None, atol=None, save_at=None) -> RawRun:
        rtol, atol = _tolerances(self.cfg.model, rtol, atol)
        save_at = self.save_at if save_at is None else _save_times(save_at, self.t1)
        prm = self.parameters(params)
        mdl = self.mdl
        y0, branch, gate0 = mdl.zero_state(), 0, np.zeros(len(mdl.gates))
        parts, t_start, compile_s, run_s = [], 0.0, 0.0, 0.0
        while True:
            out, c, r = self._runner(prm, rtol, atol, t_start, self.t1, y0, branch, gate0,
                                     not parts, _padded(save_at, self.t1))
            out = _to_numpy(out)
            compile_s, run_s = compile_s + c, run_s + r
            parts.append(out)
            if not out["outs"]["hit"].all():
                break
            carry = out["carry"]
            t_start, y0, branch, gate0 = float(carry[0]), carry[1], int(carry[2]), carry[3]
        return RawRun(parts, compile_s, run_s, rtol, atol, save_at)

    def result(self, raw: RawRun) -> SimulationResult:
        cfg = dataclasses.replace(self.cfg, rtol=raw.rtol, atol=raw.atol)
        return _finish(self.mdl, cfg, [[(p, None) for p in raw.parts]], self.scene.name,
                       self.t1, raw.compile_s, raw.run_s, raw.save_at)[0]

    def simulate(self, params=None, rtol=None, atol=None, save_at=None) -> SimulationResult:
        return self.result(self(params, rtol, atol, save_at))


def make_run(scene, t1=None, *, model=None, solver=None, max_steps=None,
             max_segments=4, save_at=None) -> Run:
    """The compiled solve of ``scene`` as a reusable :class:`Run` (the public hook behind
    :func:`simulate`, e.g. for benchmarks): ``run = make_run(scene, 5.0, solver="dopri5")``,
    then ``raw = run(params, rtol, atol)`` (raw arrays, times in ``raw.run_s``) and
    ``run.result(raw)``. Tolerances, parameters and the values of ``save_at`` are traced: no
    call recompiles (only a new number of output times does)."""
    return Run(scene, t1, model=model, solver=solver, max_steps=max_steps,
               max_segments=max_segments, save_at=save_at)


def simulate(scene, t1=None, *, model=None, solver=None, rtol=None, atol=None,
             max_steps=None, max_segments=4, save_at=None) -> SimulationResult:
    """Simulate ``scene`` (a :class:`metacap_sim.scene.Scene`) from t = 0 to ``t1`` [s].

    ``model``: ``"hybrid"`` (quasi-static cap with snap events) or ``"inertial"`` (None: the
    scene's, with its ``"auto"`` or ``"quasistatic"`` run as ``"hybrid"``; the level choice
    is :func:`metacap_sim.simulation.simulate`'s);
    ``solver``: a name of :data:`SOLVERS` (default per model: ``DEFAULT_SOLVER``);
    ``rtol``/``atol``: step-size control on the scaled states; ``max_steps`` per segment
    (default :func:`default_max_steps`); ``max_segments`` per jitted call.
    ``save_at``: output times [s] (finite, non-decreasing, in [0, t1]); the series are then
    the solution at exactly these times (the solver's dense interpolation, no extra steps)
    plus, at each hybrid snap, the states just before and after it, sorted by time. Without
    it the series are the solver's steps. Events are located on the steps either way, so
    they do not depend on the output times.
    The compiled solve is cached per scene structure, model, solver and budgets (not per
    tolerance, parameter value or output times: only their number, rounded up to a power of
    two), so a repeat call neither traces nor compiles.
    Raises :class:`SolverError` if the solve fails or leaves the cap's table.
    """
    run = make_run(scene, t1, model=model, solver=solver, max_steps=max_steps,
                   max_segments=max_segments, save_at=save_at)
    return run.simulate(rtol=rtol, atol=atol)


def sweep(scene, t1, parameter, values, **options) -> list[SimulationResult]:
    """Simulate ``scene`` once per value of ``parameter`` (a key of
    :meth:`Scene.parameters`, e.g. ``"chamber.volume"``), vmapped in one call.

    Each lane must finish within ``max_segments`` snaps (default 4), else SolverError.
    ``options``: those of :func:`simulate` (``model``, ``solver``, ``rtol``, ``atol``,
    ``max_steps``, ``max_segments``, ``save_at``: the same output times for every lane).
    The vmapped solve is compiled once per scene structure, model, solver, budgets, number
    of values and number of output times (tolerances, values and times are traced).
    """
    opts = {"model": None, "solver": None, "rtol": None, "atol": None, "max_steps": None,
            "max_segments": 4, "save_at": None}
    unknown = sorted(set(options) - set(opts))
    if unknown:
        raise InputTypeError(f"sweep: unknown option(s) {', '.join(unknown)}; valid options: "
                             f"{', '.join(opts)}")
    opts.update(options)
    cfg, mdl, t1 = _config(scene, t1, opts["model"], opts["solver"], opts["rtol"],
                           opts["atol"], opts["max_steps"], opts["max_segments"])
    prm = scene.parameters()
    values, _ = designs_of(scene, parameter, values)
    save_at = _save_times(opts["save_at"], t1)
    values = values[:, None]
    run = _runner(mdl, cfg, (parameter,))
    out, compile_time, run_time = run(values, prm, cfg.rtol, cfg.atol, 0.0, t1,
                                      mdl.zero_state(), 0, np.zeros(len(mdl.gates)), True,
                                      _padded(save_at, t1))
    out = _to_numpy(out)
    hits = out["outs"]["hit"]
    for lane in range(values.shape[0]):
        if bool(hits[lane].all()):
            raise SolverError(f"sweep lane {lane}: more than {cfg.max_segments} snaps; "
                              "raise max_segments")
    return _finish(mdl, cfg, [[(out, lane)] for lane in range(values.shape[0])], scene.name,
                   t1, compile_time, run_time, save_at)
