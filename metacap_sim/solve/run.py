"""Solving a network: diffrax segments between events, restarts in Python, output times.

The hybrid network model (:mod:`metacap_sim.levels.network_model`) runs as segments: each one a
``diffrax.diffeqsolve`` from the last event to t1, stopped by the first event: a cap reaching
its stability limit (it snaps: its branch changes, the contents stay) or a gate switching.
Between events the vector field is smooth; waveform edges and syringe stroke ends are passed
to the step-size controller as jump times, so no step straddles a discontinuity.

Compiled once per network structure, solver, budgets and number of output times: the
parameters, tolerances, times and branch/gate states are traced arguments, so a repeat call
(another chamber volume, other output times of the same count) neither traces nor compiles.

The solver ``auto`` (the hybrid level's default) picks Tsit5 or Kvaerno5 for each segment from
the network's time constants at the segment's start (:mod:`metacap_sim.solve.stiffness`:
the eigenvalues of the exact Jacobian of the vector field, one compiled ``jacfwd`` per
structure); the choice and its reason are in ``result.stats["solver_choice"]``.

Before that, a fast plain node (its time constant decades below the output resolution, its
content a small fraction of its neighbours') becomes an algebraic node
(:mod:`metacap_sim.levels.fast_nodes`): the run takes the reduced model, ``auto`` chooses on
the full model's Jacobian with those nodes eliminated (its Schur complement), and
``result.stats["fast_nodes"]`` names them and why (``reduce_fast_nodes=False``: none).
"""

from __future__ import annotations

import functools
import os
import time

import numpy as np

from .._jax import compiling, jax_module, jax_numpy
from ..errors import SceneError, SolverError
from ..inputs import NETWORK_POINTS, as_choice, as_count, as_number, as_positive, as_times
from ..network.description import Network
from ..levels.network_model import NetworkModel
from .results import NetworkResult
from ..levels.fast_nodes import fast_nodes, static_reason
from .stiffness import TRIAL_BAND, choose_solver, jacobian_function, slow_jacobian

SOLVERS = ("tsit5", "dopri5", "dopri8", "kvaerno5")
AUTO = "auto"  # Tsit5 or Kvaerno5 per segment, from the Jacobian's time constants
LEVELS = ("hybrid", "inertial")
DEFAULT_SOLVER = {"hybrid": AUTO, "inertial": "kvaerno5"}
CLEAR_CHOICE = TRIAL_BAND  # auto keeps a choice this far from the step budget for its branches
# and gates: beyond the band of Tsit5 on trial, whose picks are made again every segment
FOLD_MARGIN = 1e-10  # an implicit solve's fold event fires this far from the fold [C_ref]
DEFAULT_TOL = {"hybrid": (1e-8, 1e-10), "inertial": (1e-7, 1e-9)}
_COMPILED: dict = {}


def _solver(name, rtol, atol):
    """A diffrax solver by name. Kvaerno5 solves its stages by Newton's method on the exact
    (``jacfwd``) Jacobian, stopped by its rate of convergence (``cauchy_termination=False``):
    optimistix's default test asks |residual| < atol, below the round-off floor
    eps ||J|| |y| of a stiff node (a 0.02 mL node: 6e-10 against atol 1e-10), so it never
    stops; diffrax's chord iteration converges there but takes 4x the steps (issue 20)."""
    import diffrax as dfx
    import optimistix as optx

    if name == "kvaerno5":
        return dfx.Kvaerno5(root_finder=optx.Newton(rtol=rtol, atol=atol,
                                                    cauchy_termination=False))
    return {"tsit5": dfx.Tsit5, "dopri5": dfx.Dopri5, "dopri8": dfx.Dopri8}[name]()


def _early(value, margin):
    """The fold event ``value`` (0 at the fold, in units of C_ref) moved ``margin`` inside
    the branch. Kvaerno5 takes FOLD_MARGIN: its cap snaps at C = C_fold -+ 1e-10 C_ref, so
    that the step which ends at the event has its Newton iterates short of the fold, where
    x(C) has a square-root singularity (dx/dC infinite: Newton fails right after the snap).
    The snap comes earlier by dt = 1e-10 C_ref / (dC/dt) (about a nanosecond) at a cap volume
    short of the fold's by x_a - x = sqrt(2 C_ref 1e-10 / |C''(x_a)|) (3e-6 of it on
    gripper_10mL; 3e-4 with a margin of 1e-6, 3e-7 with 1e-12 at 5 % more rejected steps).
    The explicit solvers take no margin (they read no Jacobian): their snaps are at the
    fold."""
    def early(t, y, args, **kwargs):
        return value(t, y, args, **kwargs) - margin

    return early


class _Compiled:
    """The jitted pieces of one network structure: setup, segment, landing, observe; with
    ``batch`` (the lanes of a sweep), setup and segment vmapped over the parameters, the
    tables, the start times, states, branches, gates and output times of the lanes."""

    def __init__(self, mdl: NetworkModel, solver, max_steps, dense, n_jumps, batch=None):
        import diffrax as dfx
        import optimistix as optx

        jax, jnp = jax_module(), jax_numpy()
        self.mdl, self.solver = mdl, solver
        term = dfx.ODETerm(mdl.vector_field)
        conds = tuple(mdl.gate_value(g) for g in range(len(mdl.gates)))
        if mdl.level == "hybrid":  # inertial caps pass their folds: no branch events
            margin = FOLD_MARGIN if solver == "kvaerno5" else 0.0
            conds += tuple(_early(mdl.fold_value(k), margin) for k in range(len(mdl.caps)))
        # every condition is > 0 while its gate or branch holds: only a downward crossing is
        # an event (a segment that starts on a gate's threshold, just switched, would
        # otherwise stop again at once: an inertial cap ringing on it made 1e5 empty segments).
        # (Newton stops at |value| < 1e-13: see NetworkModel.gate_value for the inertial
        # gates, whose values are scaled to keep that above the float resolution of t)
        event = (dfx.Event(conds, root_finder=optx.Newton(rtol=1e-12, atol=1e-13),
                           direction=(False,) * len(conds)) if conds else None)

        def setup(prm):
            tab = mdl.setup(prm)
            y0 = mdl.initial_state(prm, tab)
            x0 = jnp.stack([c["x0"] for c in tab["caps"]]) if mdl.caps else jnp.zeros(0)
            return tab, y0, mdl.gates_at(prm, tab, x0)

        def segment(prm, tab, rtol, atol, t0, t1, y0, branch, gate, ts, jumps):
            # the steps (the inertial caps' events are found on them), or with output times
            # the start, the end and the solver's dense interpolants, evaluated at the times
            # in one vectorised pass after the solve (not inside its step loop)
            inertial = mdl.level == "inertial"
            saveat = dfx.SaveAt(t0=True, steps=True)
            if dense is not None:
                saveat = dfx.SaveAt(t0=True, t1=not inertial, steps=inertial, dense=True)
            controller = dfx.PIDController(rtol=rtol, atol=atol,
                                           jump_ts=jumps if n_jumps else None)
            sol = dfx.diffeqsolve(term, _solver(solver, rtol, atol), t0, t1, None, y0,
                                  args=(prm, tab, branch, gate), saveat=saveat,
                                  stepsize_controller=controller, event=event,
                                  max_steps=max_steps, throw=False)
            mask = jnp.stack(sol.event_mask) if conds else jnp.zeros(0, bool)
            out_ts, out_ys = sol.ts, sol.ys
            if dense is not None:
                out_ts, out_ys = _on_times(sol, ts, inertial)
            return (out_ts, out_ys, jnp.asarray(sol.result._value), mask,
                    sol.stats["num_steps"], sol.stats["num_rejected_steps"])

        def cap_volumes(prm, tab, y, branch, gate):
            return mdl.observe(0.0, y, prm, tab, branch, gate)["x"]

        def observe_point(prm, tab, t, y, b, g):
            ob = mdl.observe(t, y, prm, tab, b, g)
            if mdl.level == "inertial" and mdl.caps:  # the moving equilibria (snap events)
                ob["x_eq_rate"] = mdl.equilibrium_rates(t, y, prm, tab, b, g)
            return ob

        def observe(prm, tab, ts, ys, branch, gate):
            return jax.vmap(lambda t, y, b, g: observe_point(prm, tab, t, y, b, g))(
                ts, ys, branch, gate)

        key = repr((mdl.net.structure_key(), mdl.level, mdl.reduced, solver, max_steps, dense,
                    n_jumps, batch))
        self.compile_s = 0.0
        if batch is not None:
            setup = jax.vmap(setup)
            segment = jax.vmap(segment, in_axes=(0, 0, None, None, 0, None, 0, 0, 0, 0, None))
        self.setup = _Traced(setup, "setup", key, self)
        self.segment = _Traced(segment, "segment", key, self)
        self.cap_volumes = _Traced(cap_volumes, "cap_volumes", key, self)
        self.observe = _Traced(observe, "observe", key, self)
        self.jacobian = _Traced(jacobian_function(mdl), "jacobian", key, self)


def _on_times(sol, ts, inertial):
    """(times, states) of a segment at the output times ``ts`` (clipped to the segment's span
    [t0, t_end], t_end its event or its end): the start, the times, the end, as
    ``SaveAt(t0, ts, t1)`` would save them, the states read from the solver's dense
    interpolants in one vectorised pass; an inertial segment also returns its steps
    ((times, steps) pairs)."""
    jax, jnp = jax_module(), jax_numpy()
    if inertial:  # saved: t0 and the steps (non-finite past the last)
        steps_t = sol.ts
        last = jnp.max(jnp.where(jnp.isfinite(steps_t), jnp.arange(steps_t.size), 0))
        t0, t_end = steps_t[0], steps_t[last]
        y0 = jax.tree_util.tree_map(lambda a: a[0], sol.ys)
        y_end = jax.tree_util.tree_map(lambda a: a[last], sol.ys)
    else:  # saved: t0 and the end
        t0, t_end = sol.ts[0], sol.ts[1]
        y0, y_end = (jax.tree_util.tree_map(lambda a, i=i: a[i], sol.ys) for i in (0, 1))
    inside = jnp.clip(ts, t0, t_end)
    at = jax.vmap(sol.evaluate)(inside)
    times = jnp.concatenate([t0[None], inside, t_end[None]])
    states = jax.tree_util.tree_map(lambda a, b, c: jnp.concatenate([a[None], b, c[None]]),
                                    y0, at, y_end)
    if inertial:
        return (times, sol.ts), (states, sol.ys)
    return times, states


class _Traced:
    """A jitted function whose traced program is kept on disk (``jax.export``, in the cache
    folder of :func:`~metacap_sim._jax.cache_dir`), per structure and argument shapes: a new
    process then skips tracing diffrax and the model (about 2-4 s of a cold run) and loads
    the program; XLA's persistent cache skips its compilation. The seconds of the first call
    per shape (trace or load, and compile) go to ``owner.compile_s``."""

    def __init__(self, fn, name, key, owner):
        self.fn, self.name, self.key, self.owner = fn, name, key, owner
        self.calls = {}

    def __call__(self, *args):
        jax = jax_module()
        leaves, tree = jax.tree_util.tree_flatten(args)
        shapes = (str(tree), tuple((np.shape(a), np.asarray(a).dtype.str) for a in leaves))
        call = self.calls.get(shapes)
        if call is None:
            start = time.perf_counter()
            with compiling(self.name):
                call = self.calls[shapes] = jax.jit(self._program(args, shapes).call)
                out = call(*args)
                jax.block_until_ready(out)
            self.owner.compile_s += time.perf_counter() - start
            return out
        return call(*args)

    def _program(self, args, shapes):
        """The exported program of ``fn`` for these argument shapes: loaded from the cache
        folder, or traced and stored there."""
        import hashlib

        from jax import export

        from .._version import __version__
        from .._jax import cache_dir

        jax = jax_module()
        _register_export_types()
        folder = cache_dir()
        digest = hashlib.sha256(repr((self.key, self.name, shapes, jax.__version__,
                                      __version__, _source_digest())).encode()).hexdigest()[:32]
        path = None if folder is None else folder / "export" / f"{self.name}-{digest}.bin"
        if path is not None and path.is_file():
            try:
                return export.deserialize(bytearray(path.read_bytes()))
            except (ValueError, TypeError, RuntimeError):  # a damaged entry: trace again
                pass
        try:
            program = export.export(jax.jit(self.fn))(*args)
        except (NotImplementedError, ValueError):  # host callbacks, LAPACK calls: plain jit
            return _Plain(jax.jit(self.fn))
        if path is not None:
            try:
                path.parent.mkdir(exist_ok=True)
                part = path.with_suffix(f".{os.getpid()}.part")
                part.write_bytes(program.serialize())
                part.replace(path)  # atomic: a concurrent reader sees all or nothing
            except OSError:
                pass
        return program


@functools.lru_cache(maxsize=1)
def _source_digest():
    """A hash of the package's source files: a kept program is reused only by the code that
    traced it (an edited or upgraded package traces again)."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.parent.rglob("*.py")):
        h.update(path.read_bytes())
    return h.hexdigest()


class _Plain:
    """A jitted function with the ``call`` of an exported program."""

    def __init__(self, call):
        self.call = call


def _register_export_types():
    """Let jax.export serialise the NamedTuples in the programs' arguments and results."""
    from jax import export

    from ..physics.species import GasProperties
    from ..levels.inverse_tables import HermiteTable

    for cls in (HermiteTable, GasProperties):
        try:
            export.register_namedtuple_serialization(
                cls, serialized_name=f"metacap_sim.{cls.__name__}")
        except ValueError:
            pass  # registered already


def _compiled(mdl, solver, max_steps, dense, n_jumps, batch=None):
    key = (mdl.net.structure_key(), mdl.level, mdl.reduced, solver, max_steps, dense, n_jumps,
           batch)
    if key not in _COMPILED:
        _COMPILED[key] = _Compiled(mdl, solver, max_steps, dense, n_jumps, batch)
    return _COMPILED[key]


def output_times(save_at, t1, limit=NETWORK_POINTS):
    """``save_at`` checked by the one check of every level
    (:func:`~metacap_sim.inputs.as_times`), at most ``limit`` times."""
    return as_times(save_at, t1, limit=limit)


def jump_times(net, t1):
    """Discontinuity times in (0, t1] [s], sorted: the waveform edges of the sources and of
    the held nodes (pressure sources), and the syringes' stroke ends t_end = stroke / rate
    (where dV/dt jumps from -rate to 0)."""
    waveforms = [getattr(f.device, "waveform", None) for f in net.sources]
    waveforms += [n.waveform for n in net.nodes if n.held]
    jumps = [np.asarray(w.jump_times(t1), float) for w in waveforms if w is not None]
    jumps += [np.array([n.syringe_stroke / n.rate]) for n in net.nodes if n.rate]
    jumps = np.unique(np.concatenate(jumps)) if jumps else np.zeros(0)
    return jumps[(jumps > 0) & (jumps <= t1)]


def default_max_steps(model, t1):
    """The step budget of a segment: 4096 for the hybrid model; for the inertial one 4096
    plus 2000 per second of horizon ``t1`` [s] (a pump-driven snap takes ~250 steps)."""
    return 4096 if model == "hybrid" else 4096 + int(2000 * t1)


def _options(model, solver, rtol, atol, max_steps, t1):
    """(solver, rtol, atol, max_steps) of a run at the level ``model``, defaults filled in and
    checked."""
    as_choice(model, LEVELS, "model")
    solver = (DEFAULT_SOLVER[model] if solver is None
              else as_choice(solver, SOLVERS + (AUTO,), "solver"))
    rtol = as_number(DEFAULT_TOL[model][0] if rtol is None else rtol, "rtol")
    atol = as_number(DEFAULT_TOL[model][1] if atol is None else atol, "atol")
    if max_steps is None:
        max_steps = default_max_steps(model, t1)
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not 0 < value < 1:
            raise SceneError(f"{name} = {value:g}: must be in (0, 1)")
    return solver, rtol, atol, as_count(max_steps, "max_steps")


class _Lane:
    """One run's progress through its segments: the saved pieces, events and step counts,
    and the state the next segment starts from (time ``t``, state ``y``, cap branches,
    gates); ``y_end`` once the run reached t1."""

    def __init__(self, net, y, gate, n_caps):
        self.net, self.y, self.gate = net, y, np.asarray(gate)
        self.branch = np.zeros(n_caps, np.int64)
        self.t, self.y_end = 0.0, None
        self.pieces, self.step_pieces, self.events = [], [], []
        self.steps = self.rejected = 0

    def take(self, mdl, fns, prm, tab, out, times, t1, t_stop, options):
        """Add the segment ``out`` (the outputs of ``fns.segment`` for this run) and move on:
        past a snap or gate switch (:func:`_after_event`), or to the end at t1; SolverError
        for a failed solve."""
        import diffrax as dfx

        ts, ys, code, mask, n_steps, n_rej = out
        code, mask = int(code), np.asarray(mask)
        self.steps, self.rejected = self.steps + int(n_steps), self.rejected + int(n_rej)
        ended = code == dfx.RESULTS.event_occurred._value
        branch, gate = self.branch.copy(), self.gate.copy()
        if isinstance(ts, (list, tuple)):  # inertial with output times: (times, steps)
            self.step_pieces.append(_saved(ts[1], ys[1], None, self.t, True, True)[:2]
                                    + (branch, gate))
            ts, ys = ts[0], ys[0]
        # with output times, a segment keeps its start only as a snap's landing (and its
        # end only as the state at the event), unless they were asked for
        *piece, (t_end, last) = _saved(ts, ys, None if times is None else
                                       np.minimum(times, t_stop), self.t, bool(self.pieces),
                                       ended)
        self.pieces.append(tuple(piece) + (branch, gate))
        if code == dfx.RESULTS.successful._value:
            self.y_end = last  # the state at t_stop (t1, or one ulp before a waveform edge)
            return
        if not ended:
            solver, rtol, max_steps = options
            message = dfx.RESULTS._index_to_message[code].split("\n")[0]
            raise SolverError(f"network '{self.net.name}': the solve failed at t = "
                              f"{t_end:.6g} s of {t1:g} s (diffrax: {message}); try "
                              + ("" if solver == "kvaerno5" else "solver='kvaerno5', ")
                              + f"looser tolerances (rtol {rtol:g}) or a larger max_steps "
                              f"(now {max_steps})")
        self.branch, self.gate, new = _after_event(self.net, mdl, fns, prm, tab, t_end, last,
                                                   mask, self.branch, self.gate)
        self.events += new
        self.t, self.y = t_end, last

    def result(self, mdl, fns, prm, tab, solver, t1, t_stop, stats):
        """The :class:`NetworkResult` of the finished run."""
        pieces = list(self.pieces)
        if t_stop != t1:  # report the end as t1
            pieces[-1] = (np.where(pieces[-1][0] == t_stop, t1, pieces[-1][0]),) + pieces[-1][1:]
        end = (np.array([t1]), {k: np.asarray(v)[None] for k, v in self.y_end.items()},
               self.branch.copy(), self.gate.copy())
        return NetworkResult.from_pieces(self.net, mdl, fns, prm, tab, pieces, self.events,
                                         solver, t1, self.step_pieces or None,
                                         {"steps": self.steps, "rejected_steps": self.rejected,
                                          **stats}, end)


def _plan(net, t1, model, solver, max_steps, save_at, batch=None, limit=NETWORK_POINTS):
    """(model, compiled functions, output times, their padded copy, jump times, t_stop) of
    a run of ``net`` to ``t1``; ``batch``: the number of lanes of a vmapped sweep; ``limit``:
    the most output times."""
    times = None if save_at is None else output_times(save_at, t1, limit)
    padded = None
    if times is not None:  # padded to a power of two (>= 8): few shapes, few compiles
        size = 1 << max(3, (times.size - 1).bit_length())
        padded = np.concatenate([times, np.full(size - times.size, times[-1])])
    mdl = NetworkModel(net, model)
    jumps = jump_times(net, t1)
    # a waveform edge at t1: stop one ulp before it, so no stage reads the far side
    t_stop = float(np.nextafter(t1, 0.0)) if jumps.size and jumps[-1] == t1 else t1
    jumps = jumps[jumps < t_stop]
    fns = _compiled(mdl, "tsit5" if solver == AUTO else solver, max_steps,
                    None if times is None else padded.size, jumps.size, batch)
    return mdl, fns, times, padded, jumps, t_stop


class _Choice:
    """The solver of each segment of a run (or of a sweep's batch): the requested one, or
    with ``auto`` the one :func:`~metacap_sim.solve.stiffness.choose_solver` picks from the
    Jacobian at the segment's start (the stiffest lane's in a batch). A clear choice (an
    explicit step count CLEAR_CHOICE times below or above the budget) is kept for the lane's
    cap branches and gate states that made it, so a valve cycling through the same states
    computes its Jacobian once per state, not once per event. Keeps the compiled functions
    of the solvers used, the seconds they spent compiling, and the choices for
    ``stats["solver_choice"]``: the first, and each later one that changed the solver. A
    lane whose Tsit5 segment on trial (:func:`~metacap_sim.solve.stiffness.choose_solver`)
    ran out of steps solves it again with Kvaerno5 (:meth:`out_of_steps`)."""

    def __init__(self, mdl, fns, solver, model, max_steps, dense, n_jumps, batch=None):
        self.mdl, self.solver, self.max_steps = mdl, solver, max_steps
        self.shape = (dense, n_jumps, batch)
        self.used, self.before = {fns.solver: fns}, {}
        self.watch(fns)
        self.names, self.choices, self.clear = [], [], {}
        self.trials = {}  # lane -> its pick, for the lanes of the last segment on trial
        self.full = None  # the full model's compiled functions, once nodes are reduced
        if solver != AUTO:
            reason = "requested" if model != "inertial" or solver != "kvaerno5" else \
                "the inertial level's default (its caps' inertance is stiff)"
            self.choices.append({"solver": solver, "reason": reason})

    def segment(self, single, runs, t_stop):
        """The compiled functions for the next segment; ``single``: the unbatched compiled
        functions (their ``jacobian``), ``runs``: (lane, prm, tab, t, y, branch, gate) per
        active lane."""
        name, self.trials = self.solver, {}
        if name == AUTO:
            picks = {run[0]: self._pick(single, run, t_stop) for run in runs}
            name, choice = max(picks.values(), key=lambda pick: pick[1]["explicit_steps"])
            if name == "tsit5":
                self.trials = {lane: pick for lane, pick in picks.items() if pick[1]["trial"]}
            if not self.choices or self.choices[-1]["solver"] != name:
                self.choices.append({**choice, "t_s": float(runs[0][3])})
        if name not in self.used:
            fns = _compiled(self.mdl, name, self.max_steps, *self.shape)
            self.used[name] = fns
            self.watch(fns)
        if name not in self.names:
            self.names.append(name)
        return self.used[name]

    def _pick(self, single, run, t_stop):
        """(solver, choice) of one lane's next segment: a kept clear choice for its branches
        and gates, or :func:`choose_solver` on the Jacobian at its start."""
        lane, prm, tab, t, y, branch, gate = run
        key = self._key(run)
        if key in self.clear:
            return self.clear[key]
        # with algebraic nodes: the full model's Jacobian, their contents (the first entries
        # of the flattened state) eliminated (stiffness.slow_jacobian): no second compile
        jac = (self.full or single).jacobian(prm, tab, np.float64(t), y, branch, gate)
        pick = choose_solver(slow_jacobian(jac, self.mdl.reduced), t_stop - t, self.max_steps)
        steps = pick[1]["explicit_steps"]
        if not CLEAR_CHOICE * self.max_steps >= steps >= self.max_steps / CLEAR_CHOICE:
            self.clear[key] = pick
        return pick

    @staticmethod
    def _key(run):
        lane, _, _, _, _, branch, gate = run
        return lane, np.asarray(branch).tobytes(), np.asarray(gate).tobytes()

    def out_of_steps(self, runs, codes):
        """The lanes of ``runs`` (as for :meth:`segment`) whose Tsit5 segment on trial ended
        with the result ``codes`` (per run) of running out of steps: each is to solve that
        segment again, from the same start, with Kvaerno5 (kept for its branches and gates)."""
        import diffrax as dfx

        failed = set()
        for run, code in zip(runs, codes):
            if run[0] in self.trials and code == dfx.RESULTS.max_steps_reached._value:
                _, choice = self.trials[run[0]]
                reason = (f"Tsit5 on trial ran out of its {self.max_steps} steps from "
                          f"t = {float(run[3]):.6g} s: the segment again with Kvaerno5 ("
                          + choice["reason"] + ")")
                self.clear[self._key(run)] = ("kvaerno5", {**choice, "solver": "kvaerno5",
                                                           "trial": False, "reason": reason})
                failed.add(run[0])
        return failed

    def reduce(self, mdl, full):
        """Run the model ``mdl`` (the same network with algebraic nodes) from now on: the
        compiled functions of its first solver, which are returned; ``full``: the full
        model's unbatched compiled functions (their Jacobian chooses the solver)."""
        self.mdl, self.full = mdl, full
        fns = _compiled(mdl, full.solver, self.max_steps, *self.shape)
        self.used = {fns.solver: fns}
        self.watch(fns)
        return fns

    def watch(self, fns):
        """Count the compile seconds of ``fns`` from now on in :meth:`compile_s`."""
        self.before.setdefault(id(fns), (fns, fns.compile_s))

    def compile_s(self):
        """Seconds spent compiling by the watched functions since the run began."""
        return sum(f.compile_s - s for f, s in self.before.values())

    def stats(self):
        """``solver_choice`` for the stats: the first choice and the later changes (and the
        algebraic nodes behind the choice, if any)."""
        first = dict(self.choices[0])
        if self.mdl.reduced:
            names = ", ".join(self.mdl.net.nodes[j].name for j in self.mdl.reduced)
            first["reason"] += (f"; fast nodes algebraic: {names} (stats['fast_nodes']; "
                                "reduce_fast_nodes=False keeps them)")
        return {**first, "changes": self.choices[1:]}

    def label(self):
        """The solvers used, in order of first use (``tsit5+kvaerno5``)."""
        return "+".join(self.names)


def simulate_network(net, t1=None, *, model="hybrid", solver=None, rtol=None, atol=None,
                     max_steps=None, save_at=None, params=None, max_events=100_000,
                     limit=NETWORK_POINTS, reduce_fast_nodes=True) -> NetworkResult:
    """Simulate the network ``net`` (:class:`~metacap_sim.network.description.Network`) from 0
    to ``t1`` [s]. ``model``: ``hybrid`` (caps quasi-static on their laws, snapping at their
    stability limits) or ``inertial`` (each cap with its inertance and damping, for snap
    durations and overshoot; see :class:`~metacap_sim.network.scene.Cap`); ``solver``: one of
    :data:`SOLVERS` or ``auto`` (the hybrid level's default; the inertial level's is Kvaerno5):
    per segment
    Tsit5, or Kvaerno5 where an explicit solver would need more than ``max_steps`` steps for
    stability alone (:mod:`~metacap_sim.solve.stiffness`), the choice and its reason in
    ``stats["solver_choice"]``; ``save_at``: output times [s] (dense
    output; the event points are always added); ``params``: overrides by path
    (``{"chamber.volume": 50e-6}``); ``limit``: the most output times
    (:data:`~metacap_sim.inputs.MAX_POINTS` for a one-chamber scene through
    :func:`metacap_sim.simulate`); ``reduce_fast_nodes``: a plain node whose time constant
    lies decades below the output resolution runs as an algebraic node, its pressure from its
    mass balance (:mod:`~metacap_sim.levels.fast_nodes`; an approximation of order (its content
    / its neighbours')^2, the nodes so reduced and why in ``stats["fast_nodes"]``); False keeps
    every node in the state. Raises SolverError when a solve fails or a cap leaves its
    table."""
    if not isinstance(net, Network):
        raise SceneError(f"network: expected a Network, got {type(net).__name__}")
    net = net.with_parameters(params)
    t1 = net.t1 if t1 is None else as_positive(t1, "t1", "s")
    solver, rtol, atol, max_steps = _options(model, solver, rtol, atol, max_steps, t1)
    start = time.perf_counter()
    mdl, fns, times, padded, jumps, t_stop = _plan(net, t1, model, solver, max_steps, save_at,
                                                    limit=limit)
    choice = _Choice(mdl, fns, solver, model, max_steps,
                     None if times is None else padded.size, jumps.size)
    prm = net.parameters()
    tab, y, gate = fns.setup(prm)
    fast = {"reduced": [], "rule": "reduce_fast_nodes=False: every node in the state"}
    if reduce_fast_nodes:
        mdl, fast = _fast_nodes(net, mdl, fns, prm, tab, y, gate, times, t1)
        if mdl.reduced:
            fns = choice.reduce(mdl, fns)
    setup_s = time.perf_counter() - start
    compiled_in_setup = choice.compile_s()
    lane = _Lane(net, y, gate, len(mdl.caps))
    run_start = time.perf_counter()
    for _ in range(max_events):
        ts_arg = np.zeros(1) if times is None else np.clip(padded, lane.t, t_stop)
        y = {k: np.asarray(v, np.float64) for k, v in lane.y.items()}
        run = (0, prm, tab, lane.t, y, lane.branch, lane.gate)
        seg = choice.segment(fns, [run], t_stop)
        out = seg.segment(prm, tab, rtol, atol, np.float64(lane.t), t_stop, y, lane.branch,
                          lane.gate, ts_arg, jumps)
        if choice.out_of_steps([run], [int(out[2])]):
            continue
        lane.take(mdl, fns, prm, tab, out, times, t1, t_stop, (seg.solver, rtol, max_steps))
        if lane.y_end is not None:
            break
    else:
        raise SolverError(f"network '{net.name}': more than {max_events} events before t1 = "
                          f"{t1:g} s")
    compile_s = choice.compile_s()
    run_s = time.perf_counter() - run_start - (compile_s - compiled_in_setup)
    return lane.result(mdl, fns, prm, tab, choice.label(), t1, t_stop,
                       {"setup_s": setup_s, "compile_s": compile_s, "run_s": run_s,
                        "rtol": rtol, "atol": atol, "max_steps": max_steps,
                        "solver_choice": choice.stats(), "fast_nodes": fast})


def _fast_nodes(net, mdl, fns, prm, tab, y, gate, times, t1):
    """(model, ``stats["fast_nodes"]``) of a run of ``net``: the model ``mdl`` with its fast
    nodes algebraic (:func:`~metacap_sim.levels.fast_nodes.fast_nodes` on the full model's
    Jacobian at the start, computed only when a node is structurally reducible and small
    beside its neighbours)."""
    masses = [float(np.sum(tab["nodes"][j]["m0"])) for j in range(len(net.nodes))]
    jac = None
    if any(static_reason(net, j, masses) is None for j in range(len(net.nodes))):
        state = {k: np.asarray(v, np.float64) for k, v in y.items()}
        jac = fns.jacobian(prm, tab, np.float64(0.0), state,
                           np.zeros(len(mdl.caps), np.int64), gate)
    reduced, fast = fast_nodes(net, jac, masses, times, t1)
    return (NetworkModel(net, mdl.level, reduced) if reduced else mdl), fast


def sweep_network(nets, t1=None, *, model="hybrid", solver=None, rtol=None, atol=None,
                  max_steps=None, save_at=None, max_events=100_000,
                  limit=NETWORK_POINTS, reduce_fast_nodes=True) -> list:
    """Simulate the networks ``nets`` (:class:`~metacap_sim.network.description.Network`,
    the designs of one sweep: the same structure, other numbers) from 0 to ``t1`` [s] (None:
    the first's),
    all in one ``jax.vmap`` over their parameters: every segment is one batched solve of
    the runs not yet at t1 (the finished ones take empty solves, t0 = t1), and the events
    are handled per run between segments, as :func:`simulate_network` does. Compiled once per
    structure and number of designs (the numbers are traced). Returns one
    :class:`NetworkResult` per design, as :func:`simulate_network` gives it (the stats
    ``setup_s``, ``compile_s`` and ``run_s`` are the whole batch's, ``lanes`` its size).

    Designs whose structures, parameter names or discontinuity times differ cannot share a
    batch: they run one after the other. ``reduce_fast_nodes``: as for
    :func:`simulate_network`, a node algebraic where it qualifies in every design (the
    entry ``stats["fast_nodes"]``: the first design's)."""
    import jax

    nets = list(nets)
    if not nets or not all(isinstance(n, Network) for n in nets):
        raise SceneError("sweep: expected a non-empty list of Networks")
    t1 = nets[0].t1 if t1 is None else as_positive(t1, "t1", "s")
    solver, rtol, atol, max_steps = _options(model, solver, rtol, atol, max_steps, t1)
    prms = [n.parameters() for n in nets]
    one = dict(model=model, solver=solver, rtol=rtol, atol=atol, max_steps=max_steps,
               save_at=save_at, max_events=max_events, limit=limit,
               reduce_fast_nodes=reduce_fast_nodes)
    shared = (len({repr(n.structure_key()) for n in nets}) == 1
              and all(p.keys() == prms[0].keys() for p in prms)
              and all(np.array_equal(jump_times(n, t1), jump_times(nets[0], t1)) for n in nets)
              and all(np.shape(p[k]) == np.shape(prms[0][k]) for p in prms for k in p))
    if len(nets) == 1 or not shared:
        return [simulate_network(n, t1, **one) for n in nets]
    start = time.perf_counter()
    size = len(nets)
    mdl, fns, times, padded, jumps, t_stop = _plan(nets[0], t1, model, solver, max_steps,
                                                    save_at, batch=size, limit=limit)
    choice = _Choice(mdl, fns, solver, model, max_steps,
                     None if times is None else padded.size, jumps.size, size)
    prm = {k: np.stack([np.asarray(p[k], np.float64) for p in prms]) for k in prms[0]}
    tabs, ys, gates = fns.setup(prm)
    setup_s = time.perf_counter() - start
    compiled_in_setup = choice.compile_s()
    tabs, ys, gates = (jax.tree_util.tree_map(np.asarray, a) for a in (tabs, ys, gates))

    def lane_of(tree, i):
        return jax.tree_util.tree_map(lambda a: a[i], tree)

    lanes = [_Lane(n, lane_of(ys, i), gates[i], len(mdl.caps)) for i, n in enumerate(nets)]
    tab_of = [lane_of(tabs, i) for i in range(size)]
    single = _compiled(mdl, fns.solver, max_steps, None if times is None else padded.size,
                       jumps.size)  # the events' cap volumes, the observables, the Jacobian
    choice.watch(single)
    fast = {"reduced": [], "rule": "reduce_fast_nodes=False: every node in the state"}
    if reduce_fast_nodes:  # a node algebraic where it is fast in every lane
        picks = [_fast_nodes(n, mdl, single, prms[i], tab_of[i], lane_of(ys, i), gates[i],
                             times, t1) for i, n in enumerate(nets)]
        common = set.intersection(*(set(m.reduced) for m, _ in picks))
        fast = {**picks[0][1], "reduced": [r for r in picks[0][1]["reduced"]
                                           if nets[0].index(r["node"]) in common]}
        if common:
            fns = choice.reduce(NetworkModel(nets[0], model, common), single)
            mdl, single = fns.mdl, _compiled(fns.mdl, fns.solver, max_steps, *choice.shape[:2])
            choice.watch(single)
    run_start = time.perf_counter()
    for _ in range(max_events):
        active = [lane.y_end is None for lane in lanes]
        t0 = np.array([lane.t if on else t_stop for lane, on in zip(lanes, active)])
        ts_arg = (np.zeros((size, 1)) if times is None
                  else np.clip(padded[None, :], t0[:, None], t_stop))
        y = {k: np.stack([np.asarray(lane.y[k], np.float64) for lane in lanes])
             for k in lanes[0].y}
        runs = [(i, prms[i], tab_of[i], lane.t, lane_of(y, i), lane.branch, lane.gate)
                for i, lane in enumerate(lanes) if active[i]]
        seg = choice.segment(single, runs, t_stop)
        out = seg.segment(prm, tabs, rtol, atol, t0, t_stop, y,
                          np.stack([lane.branch for lane in lanes]),
                          np.stack([lane.gate for lane in lanes]), ts_arg, jumps)
        out = jax.tree_util.tree_map(np.asarray, out)
        again = choice.out_of_steps(runs, [int(out[2][run[0]]) for run in runs])
        for i, lane in enumerate(lanes):
            if active[i] and i not in again:
                lane.take(mdl, single, prms[i], tab_of[i], lane_of(out, i), times, t1,
                          t_stop, (seg.solver, rtol, max_steps))
        if all(lane.y_end is not None for lane in lanes):
            break
    else:
        raise SolverError(f"sweep of network '{nets[0].name}': more than {max_events} events "
                          f"before t1 = {t1:g} s")
    compile_s = choice.compile_s()
    stats = {"setup_s": setup_s, "compile_s": compile_s,
             "run_s": time.perf_counter() - run_start - (compile_s - compiled_in_setup),
             "rtol": rtol, "atol": atol, "max_steps": max_steps, "lanes": size,
             "solver_choice": choice.stats(), "fast_nodes": fast}
    return [lane.result(mdl, single, prms[i], tab_of[i], choice.label(), t1, t_stop, stats)
            for i, lane in enumerate(lanes)]


def _after_event(net, mdl, fns, prm, tab, t_end, last, mask, branch, gate):
    """(branch, gate, events) after a segment stopped by the event ``mask``: gates flip,
    snapping caps change branch (the content stays; the gates follow the landing), or a cap
    that would leave its table raises SolverError."""
    events = []
    n_g = len(mdl.gates)
    x_before = np.asarray(fns.cap_volumes(prm, tab, last, branch, gate))
    switched = np.zeros(n_g, bool)
    switched[mask[:n_g]] = True
    gate = np.where(switched, 1.0 - gate, gate)
    for k in np.flatnonzero(mask[n_g:]):
        j, cap, law = mdl.caps[k]
        ct = tab["caps"][k]
        if not bool(ct["fold"]) or (branch[k] == 0 and not bool(ct["lands"])):
            raise SolverError(f"network '{net.name}': at t = {t_end:.6g} s the cap '{cap}' "
                              f"leaves the table of law '{law.name}' [0, "
                              f"{law.dv_max * 1e6:.6g}] mL (a snap with no landing inside "
                              "it); extend the law or change the scene")
        branch = branch.copy()
        branch[k] = 1 - branch[k]
        x_after = np.asarray(fns.cap_volumes(prm, tab, last, branch, gate))
        _check_cascade(net, mdl, j, k, x_after, t_end)
        events.append({"t_s": t_end, "kind": "snap" if branch[k] else "snap_back",
                       "element": cap, "node": net.nodes[j].name,
                       "dv_before_m3": float(x_before[k]), "dv_after_m3": float(x_after[k])})
        landed = _gates_for(tab, x_after, mdl)
        switched |= landed != gate
        gate = landed
    for g in np.flatnonzero(switched):
        edge = net.edges[mdl.gates[g][0]]
        events.append({"t_s": t_end, "kind": "vent_open" if gate[g] else "vent_close",
                       "element": edge.name, "vent": edge.name,
                       "node": edge.a if edge.a != "ambient" else edge.b,
                       "dv_m3": float(x_before[mdl.gates[g][1]])})
    return branch, gate, events


def _check_cascade(net, mdl, j, k, xs, t):
    """SolverError unless the landing ``xs`` [m^3] of cap k's snap at ``t`` [s] is an
    equilibrium of node j: every element on it at one pressure, P_i(x_i) = P_k(x_k) (to
    1e-6 of the laws' pressure scale). Elsewhere an element was pulled off its branch and
    would snap too: a cascade, which the hybrid level does not follow."""
    on_node = [i for i, c in enumerate(mdl.caps) if c[0] == j]
    if len(on_node) < 2:
        return
    p = {i: float(mdl.caps[i][2].pressure(xs[i])) for i in on_node}
    scale = max(float(np.max(np.abs(mdl.caps[i][2].p))) for i in on_node)
    off = [i for i in on_node if abs(p[i] - p[k]) > 1e-6 * scale]
    if off:
        i = off[0]
        raise SolverError(f"network '{net.name}': at t = {t:.6g} s the snap of "
                          f"'{mdl.caps[k][1]}' on chamber '{net.nodes[j].name}' lands at "
                          f"{p[k] / 1e3:.6g} kPa, "
                          f"where '{mdl.caps[i][1]}' is pulled off its branch (its law gives "
                          f"{p[i] / 1e3:.6g} kPa there): it would snap too, a cascade the "
                          "hybrid level does not follow; change the chamber volume or the laws")


def _saved(ts, ys, times, t_start, landing, event):
    """(times, states, (t_end, state at the end)) of one segment, as NumPy: the finite step
    points; with output ``times``, the user's times inside the segment, its start if it is a
    snap's ``landing`` and its end if it is an ``event`` (or if they were asked for)."""
    ts = np.asarray(ts)
    ys = {k: np.asarray(v) for k, v in ys.items()}
    keep = np.isfinite(ts)
    last = np.flatnonzero(keep)[-1]
    end = (float(ts[last]), {k: v[last] for k, v in ys.items()})
    if times is not None:  # finite entries: t0, the times before the end, the end
        inner = (ts > t_start) & (ts < ts[last])
        inner[1:] &= ts[1:] != ts[:-1]  # the padding repeats the last time
        keep = inner
        keep[0] = landing or bool(np.any(times == t_start))
        keep[last] = event or bool(np.any(times == ts[last]))
    return ts[keep], {k: v[keep] for k, v in ys.items()}, end


def _gates_for(tab, xs, mdl):
    """Gate states for the cap volumes ``xs`` (after a snap the gates follow the landing)."""
    return np.array([float(xs[k] > float(tab["gates"][g]["x"]))
                     for g, (_, k) in enumerate(mdl.gates)])
