"""Time-domain simulation of a scene: diffrax vector fields, snap events, restarts, results.

Two cap models (DESIGN.md section 2), on one chamber (see :mod:`metacap_sim.chamber`) fed by
sources and vented by ISO 6358 orifices (:mod:`metacap_sim.flow`):

- ``hybrid``: state = gas mass m [kg] (plus the delivered mass of every flow device). The cap
  follows its law on a stable branch, x = F^-1(m); dm/dt = sum_k q_k(p). When m reaches the
  top of its branch (the stability limit) an event stops the solve; the jump is a change of
  branch at fixed m (the landing of DESIGN.md section 1, as :func:`snap.predict_snap`
  computes it), and the solve restarts. Gas: isothermal or polytropic.
- ``inertial``: states m, x, v = dx/dt (and U for the energy equation), with
      M dv/dt + c v = P_gas - P_c(x),   P_gas = p - P0   (gauge, Pa)
  M the inertance [Pa s^2/m^3], c the damping [Pa s/m^3]. Two work integrals are carried:
  W_gas = int P_gas v dt and W_diss = int c v^2 dt, so W_gas = dE_c + M v^2/2 + W_diss.

Gated vents (``Scene.gates``, the valve's aperture): a vent open only while the cap volume
x > x_open. The gate state g (0 shut, 1 open) is a discrete state like the branch, constant
within a segment; an event at x = x_open ends the segment where the gate switches inside a
branch, so no step integrates across the jump of the vent flow; after a snap g is reset from
the landing volume. Both models use it (the inertial one then runs in segments too).

Restarts: the jitted run is a ``lax.scan`` over a fixed number of segments (``max_segments``),
each one ``diffrax.diffeqsolve`` from the previous end to t1 with the branch event; once a
segment ends without an event the remaining ones are empty solves (t0 = t1). This works under
``jax.vmap`` (see :func:`sweep`). A single run that used every segment continues from its last
state in a Python loop, so it has no limit on the number of snaps.

Every state is scaled by a reference value (m by the initial mass, x by the table length, ...),
so the tolerances are relative to the physics' natural sizes.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, field

import numpy as np

from ._jax import jax_module, jax_numpy
from .chamber import ChamberPhysics, check_law_for_hybrid
from .errors import SceneError, SolverError

MODELS = ("hybrid", "inertial")
SOLVERS = ("tsit5", "dopri5", "dopri8", "kvaerno5", "kvaerno5-chord", "kvaerno3")
DEFAULT_SOLVER = {"hybrid": "tsit5", "inertial": "kvaerno5"}
DEFAULT_TOL = {"hybrid": (1e-8, 1e-10), "inertial": (1e-7, 1e-9)}


def make_solver(name, rtol, atol):
    """A diffrax solver by name; ``kvaerno*`` use a Newton root finder (``-chord``: diffrax's
    default VeryChord, kept for comparisons)."""
    import diffrax as dfx
    import optimistix as optx

    if name not in SOLVERS:
        import difflib

        close = difflib.get_close_matches(name, SOLVERS, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise SceneError(f"solver '{name}'{hint}: choose one of {', '.join(SOLVERS)}")
    newton = optx.Newton(rtol=rtol, atol=atol)
    return {"tsit5": lambda: dfx.Tsit5(), "dopri5": lambda: dfx.Dopri5(),
            "dopri8": lambda: dfx.Dopri8(),
            "kvaerno5": lambda: dfx.Kvaerno5(root_finder=newton),
            "kvaerno5-chord": lambda: dfx.Kvaerno5(),
            "kvaerno3": lambda: dfx.Kvaerno3(root_finder=newton)}[name]()


# ============================================================================ the model
class Model:
    """Vector field, events and observables of a scene for one cap model (static part).

    The numbers live in the parameter dict ``prm`` (see :meth:`Scene.parameters`), so that a
    sweep can vmap over any of them.
    """

    def __init__(self, scene, model):
        if model not in MODELS:
            raise SceneError(f"model '{model}': choose one of {', '.join(MODELS)}")
        gas = scene.chamber.gas
        if model == "hybrid":
            if gas == "energy":
                raise SceneError("chamber gas 'energy' (energy equation) needs "
                                 "model='inertial'; the hybrid model takes 'isothermal' or "
                                 "'polytropic'")
            check_law_for_hybrid(scene.cap.law)
        self.scene = scene
        self.model = model
        self.phys = ChamberPhysics(scene.cap.law, gas,
                                   scene.actuator.law if scene.actuator else None)
        self.devices = scene.devices()  # [(name, kind, device)]
        names = [name for name, _, _ in self.devices]
        self.gates = tuple(names.index(name) for name in scene.gates)  # gated device indices
        self.gate_keys = tuple(f"{name}.opens_above" for name in scene.gates)

    # ---------------------------------------------------------------- parameters
    def derived(self, prm):
        """Parameters plus derived values: default inertance and damping, state scales."""
        jnp = jax_numpy()
        prm = dict(prm)
        prm["m_ref"] = self.phys.rho_ref(prm) * prm["v0"]
        prm["x_ref"] = self.scene.cap.law.dv_max
        if self.model == "inertial":
            k = jnp.maximum(self.phys.start_stiffness(prm), 1e-30)
            prm["c"] = jnp.where(prm["damping"] >= 0, prm["damping"],
                                 2.0 * prm["damping_ratio"] * jnp.sqrt(k * prm["inertance"]))
            prm["omega"] = jnp.sqrt(k / prm["inertance"])
            prm["w_ref"] = float(np.max(np.abs(self.scene.cap.law.p))) * prm["x_ref"]
        return prm

    def initial_state(self, prm):
        """Gas at rest at the initial pressure P0 + P_init and T0, the cap and actuator in
        equilibrium with it (scaled state; ``prm`` with the derived values)."""
        jnp = jax_numpy()
        x0, y0 = self.phys.start_volumes(prm)
        y = {"m": (prm["v0"] + x0 + y0) / prm["v0"],
             "q": jnp.zeros(len(self.devices)) + 0.0 * prm["v0"]}
        if self.model == "inertial":
            y.update(x=x0 / prm["x_ref"], v=0.0 * prm["v0"], w=jnp.zeros(2) + 0.0 * prm["v0"])
            if self.phys.gas == "energy":
                y["u"] = y["m"]  # U0 = m0 c_v T0
        return y

    def u_ref(self, prm):
        """Initial internal energy m0 c_v T0 [J] (scale of U)."""
        return prm["m_ref"] * prm["r"] / (prm["gamma"] - 1.0) * prm["t0"]

    # ---------------------------------------------------------------- physics
    def gate_at(self, prm, x):
        """Gate states g_j = 1 if x > x_open_j else 0 of the gated vents at cap volume x."""
        jnp = jax_numpy()
        return jnp.stack([(x > prm[k]) * 1.0 for k in self.gate_keys]) if self.gates \
            else jnp.zeros(0)

    def flows(self, prm, p, temperature, delivered, gate=None):
        """Mass flow of each device into the chamber [kg/s], in the chamber's content units
        (m R_device / R_chamber, so a CO2 source counts by its pressure contribution); a gated
        vent's flow is multiplied by its gate state g_j (0 or 1)."""
        jnp = jax_numpy()
        out = []
        for k, (name, kind, device) in enumerate(self.devices):
            device = self.scene.device_with(name, prm)
            if kind == "vent":
                q = -device.mass_flow(p, prm["p0"], temperature)
                if k in self.gates:
                    q = q * gate[self.gates.index(k)]
            else:
                q = device.mass_flow(p, temperature, delivered[k]) * (
                    device.gas_constant / prm["r"])
            out.append(q)
        return jnp.stack(out) if out else jnp.zeros(0)

    def supply_temperatures(self, prm, temperature, q):
        """Temperature of the gas each device moves [K]: its own for inflow, the chamber's
        for outflow."""
        jnp = jax_numpy()
        temps = [self.scene.device_with(name, prm).temperature if kind != "vent" else
                 temperature for name, kind, _ in self.devices]
        return jnp.where(q > 0, jnp.stack(temps) + 0.0 * q, temperature)

    def observe(self, prm, y, branch, folds, gate=None):
        """Physical quantities of a (scaled) state: dict of scalars (SI). ``gate``: states of
        the gated vents (default: from the cap volume)."""
        phys = self.phys
        m = y["m"] * prm["m_ref"]
        if self.model == "hybrid":
            x = phys.cap_volume(prm, m, branch, folds)
            p_gauge = phys.cap.pressure(x)
            act = phys.actuator_volume(p_gauge)
            p = prm["p0"] + p_gauge
            v = 0.0 * x
            u = None
        else:
            x = y["x"] * prm["x_ref"]
            v = y["v"] * prm["x_ref"] * prm["omega"]
            u = y["u"] * self.u_ref(prm) if phys.gas == "energy" else None
            act = phys.actuator_volume_at_mass(prm, m, x, u)
            p = phys.pressure(prm, m, prm["v0"] + x + act, u)
        volume = prm["v0"] + x + act
        temperature = phys.temperature(prm, m, volume, p)
        delivered = y["q"] * prm["m_ref"]
        if gate is None:
            gate = self.gate_at(prm, x)
        q = self.flows(prm, p, temperature, delivered, gate)
        return {"m": m, "x": x, "v": v, "y": act, "p": p, "volume": volume, "u": u,
                "temperature": temperature, "q": q, "delivered": delivered}

    def vector_field(self, t, y, args):
        prm, branch, folds, *gate = args  # (prm, branch, folds[, gate states])
        jax, jnp = jax_module(), jax_numpy()
        ob = self.observe(prm, y, branch, folds, gate[0] if gate else None)
        q = ob["q"]
        dm = jnp.sum(q)
        out = {"m": dm / prm["m_ref"], "q": q / prm["m_ref"]}
        if self.model == "hybrid":
            return out
        phys = self.phys
        x, v, p = ob["x"], ob["v"], ob["p"]
        p_gas = p - prm["p0"]
        dv = (p_gas - phys.cap.pressure(x) - prm["c"] * v) / prm["inertance"]
        out.update(x=v / prm["x_ref"], v=dv / (prm["x_ref"] * prm["omega"]),
                   w=jnp.stack([p_gas * v, prm["c"] * v * v]) / prm["w_ref"])
        if phys.gas == "energy":
            cp = prm["r"] * prm["gamma"] / (prm["gamma"] - 1.0)
            heat = prm["ha"] * (prm["t_wall"] - ob["temperature"])
            enthalpy = jnp.sum(cp * self.supply_temperatures(prm, ob["temperature"], q) * q)
            drive = enthalpy + heat
            if phys.act is None:
                dy = 0.0
            else:  # dy/dt from y(m, x, U) with dU/dt = drive - p (v + dy/dt)
                m, u = ob["m"], ob["u"]

                def yfun(m_, x_, u_):
                    return phys.actuator_volume_at_mass(prm, m_, x_, u_)

                _, lin = jax.jvp(yfun, (m, x, u), (dm, v, drive - p * v))
                _, y_u = jax.jvp(yfun, (m, x, u), (0.0 * m, 0.0 * x, jnp.ones_like(u)))
                dy = lin / (1.0 + p * y_u)
            out["u"] = (drive - p * (v + dy)) / self.u_ref(prm)
        return out

    def event_value(self, t, y, args, **kwargs):
        """Hybrid: > 0 inside the current branch, crossing 0 at its stability limit."""
        prm, branch, folds = args[:3]
        jnp = jax_numpy()
        m = y["m"] * prm["m_ref"]
        return jnp.where(branch == 0, folds[2] - m, m - folds[3]) / prm["m_ref"]

    def cap_volume_of(self, prm, y, branch, folds):
        """Cap volume x [m^3] of a scaled state (on ``branch`` for the hybrid model)."""
        if self.model == "hybrid":
            return self.phys.cap_volume(prm, y["m"] * prm["m_ref"], branch, folds)
        return y["x"] * prm["x_ref"]

    def gate_value(self, j):
        """Event function of gate j, signed to be > 0 in the current gate state so that it
        falls through 0 where the gate switches (a downward-crossing event).

        Inertial: (x - x_open)/x_ref. Hybrid: x = F^-1(m) rises with m on a branch, so the
        switch is where m crosses F(x_open): (m - F(x_open))/m_ref, smooth in t (x itself is
        clamped beyond the fold); 1 (no switch) when x_open is not on the current branch.
        """
        jnp = jax_numpy()

        def value(t, y, args, **kwargs):
            prm, branch, folds, gate = args
            sign = 2.0 * gate[j] - 1.0
            x_open = prm[self.gate_keys[j]]
            if self.model == "inertial":
                return sign * (y["x"] * prm["x_ref"] - x_open) / prm["x_ref"]
            on_branch = jnp.where(branch == 0, x_open < folds[0], x_open > folds[1])
            gap = (y["m"] * prm["m_ref"] - self.phys.content(prm, x_open)) / prm["m_ref"]
            return jnp.where(on_branch, sign * gap, 1.0)

        return value

    def fold_state(self, prm):
        """(x_a, x_b, m_top, m_bottom, landing_up, landing_down): stability limits [m^3], the
        gas masses there [kg] (m_top = +huge without a fold, so no event fires) and the
        quasi-static landings from them [m^3]."""
        jnp = jax_numpy()
        x_a, x_b = self.phys.folds(prm)
        end = self.scene.cap.law.dv_max
        huge = 1e30 * prm["m_ref"]
        m_top = jnp.where(x_a < end, self.phys.content(prm, x_a), huge)
        m_bot = jnp.where(x_b < end, self.phys.content(prm, x_b), -huge)
        folds = (x_a, x_b, m_top, m_bot)
        land_up = self.phys.cap_volume(prm, jnp.minimum(m_top, 1e3 * prm["m_ref"]), 1, folds)
        land_down = self.phys.cap_volume(prm, jnp.maximum(m_bot, 0.0), 0, folds)
        return folds + (land_up, land_down)


# ============================================================================ running
@dataclass(frozen=True)
class RunConfig:
    model: str
    solver: str
    rtol: float
    atol: float
    max_steps: int
    max_segments: int


def _segments_fn(model: Model, cfg: RunConfig):
    """The pure function (prm, t_start, t1, y0, branch0) -> per-segment outputs."""
    import diffrax as dfx
    import optimistix as optx

    jax, jnp = jax_module(), jax_numpy()
    solver = make_solver(cfg.solver, cfg.rtol, cfg.atol)
    term = dfx.ODETerm(model.vector_field)
    controller = dfx.PIDController(rtol=cfg.rtol, atol=cfg.atol)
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
    atol = 1e-12 if model.gates else 1e-14
    event = (dfx.Event(conds, root_finder=optx.Newton(rtol=1e-12, atol=atol),
                       direction=directions) if conds else None)

    def run(prm, t_start, t1, y0, branch0, gate0, fresh):
        prm = model.derived(prm)
        folds = model.fold_state(prm)
        y_start = model.initial_state(prm)
        y0 = jax.tree_util.tree_map(lambda a, b: jnp.where(fresh, a, b), y_start, y0)
        x_start = model.phys.start_volumes(prm)[0]
        gate0 = jnp.where(fresh, model.gate_at(prm, x_start), gate0)

        def segment(carry, _):
            t0, y, branch, gate, done = carry
            t0 = jnp.where(done, t1, t0)
            sol = dfx.diffeqsolve(term, solver, t0, t1, None, y,
                                  args=(prm, branch, folds, gate),
                                  saveat=dfx.SaveAt(t0=True, steps=True),
                                  stepsize_controller=controller, event=event,
                                  max_steps=cfg.max_steps, throw=False)
            finite = jnp.isfinite(sol.ts)
            last = jnp.max(jnp.where(finite, jnp.arange(sol.ts.size), 0))
            t_end = sol.ts[last]
            y_end = jax.tree_util.tree_map(lambda a: a[last], sol.ys)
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
            out = {"ts": sol.ts, "ys": sol.ys, "branch": branch, "gate": gate, "hit": hit,
                   "fold": fold, "ok": ok,
                   "active": ~done, "t_end": t_end,
                   "steps": jnp.where(done, 0, sol.stats["num_steps"]),
                   "rejected": jnp.where(done, 0, sol.stats["num_rejected_steps"]),
                   "result": jnp.asarray(sol.result._value)}
            return new, out

        carry = (t_start + 0.0 * prm["v0"], y0, branch0, gate0, jnp.zeros((), bool))
        carry, outs = jax.lax.scan(segment, carry, None, length=cfg.max_segments)
        obs = jax.vmap(jax.vmap(lambda y, b, g: model.observe(prm, y, b, folds, g),
                                in_axes=(0, None, None)))(outs["ys"], outs["branch"],
                                                          outs["gate"])
        return outs, obs, carry, folds, prm

    return run


_COMPILED: dict = {}


def _compiled(model: Model, cfg: RunConfig, batched: tuple | None):
    """A jitted (optionally vmapped over the named parameters) run, cached per structure."""
    jax = jax_module()
    key = (model.scene.structure_key(), cfg, batched)
    if key not in _COMPILED:
        run = _segments_fn(model, cfg)
        if batched is not None:
            def vrun(values, prm, t_start, t1, y0, branch0, gate0, fresh):
                return jax.vmap(lambda v: run({**prm, **dict(zip(batched, v))}, t_start, t1,
                                              y0, branch0, gate0, fresh))(values)
            _COMPILED[key] = jax.jit(vrun)
        else:
            _COMPILED[key] = jax.jit(run)
    return _COMPILED[key]


def default_max_steps(model, t1):
    """Steps budget for the horizon: 4096 per segment for the hybrid model; for the inertial
    one, 4096 plus 2000 per second of horizon (measured: ~250 steps for a pump-driven snap)."""
    return 4096 if model == "hybrid" else 4096 + int(2000 * t1)


# ============================================================================ results
@dataclass
class SimulationResult:
    """Time series (SI), events and solver statistics of one run."""

    scene: str
    model: str
    solver: str
    t1: float
    series: dict
    events: list
    stats: dict
    folds: dict = field(default_factory=dict)
    device_names: tuple = ()

    COLUMNS = (("t", "t_s"), ("p_gauge", "p_gauge_pa"), ("cap_dv", "cap_dv_m3"),
               ("cap_rate", "cap_rate_m3_s"), ("actuator_dv", "actuator_dv_m3"),
               ("gas_mass", "gas_mass_kg"), ("temperature", "temperature_k"))

    def columns(self):
        """(header, array) pairs: the fixed columns, then one flow and one delivered-mass
        column per device."""
        cols = [(head, self.series[key]) for key, head in self.COLUMNS]
        for k, name in enumerate(self.device_names):
            cols.append((f"q_{name}_kg_s", self.series["flows"][:, k]))
        for k, name in enumerate(self.device_names):
            cols.append((f"delivered_{name}_kg", self.series["delivered"][:, k]))
        return cols

    def to_csv(self, path):
        """Write the time series as CSV; each header names its unit (SI)."""
        cols = self.columns()
        with open(path, "w", newline="") as handle:
            handle.write(f"# scene: {self.scene}; model: {self.model}; solver: {self.solver}\n")
            writer = csv.writer(handle)
            writer.writerow([h for h, _ in cols])
            for row in zip(*(c for _, c in cols)):
                writer.writerow([f"{v:.12g}" for v in row])

    def final(self):
        """The state at t1 (SI)."""
        s = self.series
        return {"t_s": float(s["t"][-1]), "p_gauge_pa": float(s["p_gauge"][-1]),
                "cap_dv_m3": float(s["cap_dv"][-1]), "actuator_dv_m3": float(s["actuator_dv"][-1]),
                "gas_mass_kg": float(s["gas_mass"][-1]),
                "temperature_k": float(s["temperature"][-1])}

    def to_dict(self):
        """The JSON contract of ``metacap-sim simulate --json`` (SI)."""
        return {"scene": self.scene, "model": self.model, "solver": self.solver,
                "t1_s": self.t1, "stats": self.stats, "events": self.events,
                "final": self.final()}

    @property
    def snap_times(self):
        return [e["t_s"] for e in self.events]


def _assemble(model, outs, obs, folds, prm):
    """Concatenate the segments of one run into series and events (NumPy)."""
    o = {k: np.asarray(v) for k, v in outs.items() if k != "ys"}
    ob = {k: np.asarray(v) for k, v in obs.items() if v is not None}
    pieces, events, offset = [], [], 0
    for s in range(o["ts"].shape[0]):
        if not o["active"][s]:
            continue
        keep = np.isfinite(o["ts"][s])
        pieces.append((s, keep))
        offset += int(keep.sum())
        if o["fold"][s]:
            events.append(offset - 1)  # index of the state at the event; the next is the landing
    t = np.concatenate([o["ts"][s][k] for s, k in pieces])

    def cat(key):
        return np.concatenate([ob[key][s][k] for s, k in pieces])

    series = {"t": t, "p_gauge": cat("p") - float(prm["p0"]), "cap_dv": cat("x"),
              "cap_rate": cat("v"), "actuator_dv": cat("y"), "gas_mass": cat("m"),
              "temperature": cat("temperature"), "flows": cat("q"),
              "delivered": cat("delivered"), "volume": cat("volume")}
    if model.gates:
        series["gates"] = np.concatenate([np.broadcast_to(o["gate"][s], (int(k.sum()),
                                                                         len(model.gates)))
                                          for s, k in pieces])
    if "u" in ob:
        series["internal_energy"] = cat("u")
    if model.model == "inertial":
        w = np.concatenate([np.asarray(outs["ys"]["w"])[s][k] for s, k in pieces])
        series["work_gas"] = w[:, 0] * float(prm["w_ref"])
        series["work_dissipated"] = w[:, 1] * float(prm["w_ref"])
    names = ("x_a_m3", "x_b_m3", "m_top_kg", "m_bottom_kg", "landing_up_m3", "landing_down_m3")
    fold = {k: float(v) for k, v in zip(names, folds)}
    return series, events, fold


class _Partial:
    """Outputs of one jitted call, kept for the Python continuation."""

    def __init__(self, outs, obs, carry, folds, prm):
        self.outs, self.obs, self.carry, self.folds, self.prm = outs, obs, carry, folds, prm


def simulate(scene, t1=None, *, model=None, solver=None, rtol=None, atol=None,
             max_steps=None, max_segments=4) -> SimulationResult:
    """Simulate ``scene`` (a :class:`metacap_sim.scene.Scene`) from t = 0 to ``t1`` [s].

    ``model``: ``"hybrid"`` (quasi-static cap with snap events) or ``"inertial"``;
    ``solver``: a name of :data:`SOLVERS` (default per model: ``DEFAULT_SOLVER``);
    ``rtol``/``atol``: step-size control on the scaled states; ``max_steps`` per segment
    (default :func:`default_max_steps`); ``max_segments`` per jitted call.
    Raises :class:`SolverError` if the solve fails or leaves the cap's table.
    """
    jnp = jax_numpy()
    cfg, mdl, t1 = _config(scene, t1, model, solver, rtol, atol, max_steps, max_segments)
    prm = scene.parameters()
    fn = _compiled(mdl, cfg, None)
    y0 = mdl.initial_state(mdl.derived(prm))
    gate0 = jnp.zeros(len(mdl.gates))
    args = (prm, 0.0, t1, y0, jnp.zeros((), int), gate0, True)
    start = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_time = time.perf_counter() - start
    parts, t_start, branch = [], 0.0, 0
    start = time.perf_counter()
    while True:
        res = compiled(prm, t_start, t1, y0, jnp.asarray(branch), gate0, not parts)
        outs, obs, carry, folds, prm_d = res
        outs["ts"].block_until_ready()
        parts.append(_Partial(*res))
        hits = np.asarray(outs["hit"])
        if not hits.all():
            break
        t_start, y0, branch, gate0 = float(carry[0]), carry[1], int(carry[2]), carry[3]
    run_time = time.perf_counter() - start
    return _finish(mdl, cfg, parts, scene.name, t1, compile_time, run_time)


def _config(scene, t1, model, solver, rtol, atol, max_steps, max_segments):
    model = model or scene.model
    if model not in MODELS:
        raise SceneError(f"model '{model}': choose one of {', '.join(MODELS)}")
    t1 = float(scene.t1 if t1 is None else t1)
    if not (np.isfinite(t1) and t1 > 0):
        raise SceneError(f"t1 = {t1} s: must be > 0")
    solver = solver or DEFAULT_SOLVER[model]
    make_solver(solver, 1e-6, 1e-9)  # validates the name
    r_def, a_def = DEFAULT_TOL[model]
    rtol = float(r_def if rtol is None else rtol)
    atol = float(a_def if atol is None else atol)
    if not (0 < rtol < 1 and 0 < atol):
        raise SceneError(f"tolerances rtol = {rtol}, atol = {atol}: need 0 < rtol < 1, atol > 0")
    max_steps = int(max_steps or default_max_steps(model, t1))
    segments = max_segments if model == "hybrid" or scene.gates else 1
    cfg = RunConfig(model, solver, rtol, atol, max_steps, segments)
    return cfg, Model(scene, model), t1


def _finish(mdl, cfg, parts, name, t1, compile_time, run_time, lane=None):
    """Check the segments, join them, and build the result."""
    import diffrax as dfx

    def pick(tree):
        return {k: (None if v is None else np.asarray(v) if lane is None else np.asarray(v)[lane])
                for k, v in tree.items()}

    all_series, events, steps, rejected, offset = [], [], 0, 0, 0
    for part in parts:
        outs = pick({k: v for k, v in part.outs.items() if k != "ys"})
        outs["ys"] = {k: (np.asarray(v) if lane is None else np.asarray(v)[lane])
                      for k, v in part.outs["ys"].items()}
        obs = pick(part.obs)
        folds = [np.asarray(f) if lane is None else np.asarray(f)[lane] for f in part.folds]
        prm = {k: np.asarray(v) if lane is None else np.asarray(v)[lane]
               for k, v in part.prm.items()}
        steps += int(outs["steps"].sum())
        rejected += int(outs["rejected"].sum())
        bad = np.flatnonzero(outs["active"] & ~outs["ok"])
        if bad.size:
            s = bad[0]
            code = int(outs["result"][s])
            message = dfx.RESULTS._index_to_message[code].split("\n")[0] or f"code {code}"
            raise SolverError(_failure_message(cfg, name, float(outs["t_end"][s]), t1,
                                               code, message))
        series, evs, fold = _assemble(mdl, outs, obs, folds, prm)
        events += [offset + i for i in evs]
        offset += series["t"].size
        all_series.append(series)
    series = {k: np.concatenate([s[k] for s in all_series]) for k in all_series[0]}
    events = [_hybrid_event(series, i) for i in events]
    if series["t"][-1] < t1 * (1 - 1e-12):
        raise SolverError(_failure_message(cfg, name, float(series["t"][-1]), t1, None,
                                           "stopped early"))
    _check_table(mdl, series, name)
    if cfg.model == "inertial":
        events = _inertial_events(series, fold, mdl.scene.cap.law.dv_max)
    if mdl.gates:
        events = sorted(events + _gate_events(series, tuple(mdl.scene.gates)),
                        key=lambda e: e["t_s"])
    stats = {"steps": steps, "rejected_steps": rejected, "compile_s": compile_time,
             "run_s": run_time, "rtol": cfg.rtol, "atol": cfg.atol,
             "max_steps": cfg.max_steps, "points": int(series["t"].size)}
    return SimulationResult(scene=name, model=cfg.model, solver=cfg.solver, t1=t1,
                            series=series, events=events, stats=stats, folds=fold,
                            device_names=tuple(n for n, _, _ in mdl.devices))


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


def _hybrid_event(series, i):
    """A snap of the hybrid model: point i is the state at the event, point i + 1 the landing
    at the same gas mass (the first point of the next segment)."""
    x_before, x_after = series["cap_dv"][i], series["cap_dv"][i + 1]
    return {"t_s": float(series["t"][i]), "kind": "snap" if x_after > x_before else "snap_back",
            "dv_before_m3": float(x_before), "dv_after_m3": float(x_after),
            "p_pa": float(series["p_gauge"][i]), "p_after_pa": float(series["p_gauge"][i + 1]),
            "gas_mass_kg": float(series["gas_mass"][i])}


def _gate_events(series, names):
    """Switches of the gated vents: ``vent_open`` / ``vent_close`` at the last point before
    the gate state changes (the pressure and cap volume just before the switch)."""
    events = []
    gates = series["gates"]
    for j, name in enumerate(names):
        for i in np.flatnonzero(np.diff(gates[:, j]) != 0):
            events.append({"t_s": float(series["t"][i]),
                           "kind": "vent_open" if gates[i + 1, j] > 0 else "vent_close",
                           "vent": name, "p_pa": float(series["p_gauge"][i]),
                           "dv_m3": float(series["cap_dv"][i])})
    return events


def _inertial_events(series, fold, dv_max):
    """Snaps of the inertial cap: crossings of the stability limits (x_a upward, x_b
    downward). ``dv_after`` is the quasi-static landing x_t from that limit (at the same gas
    mass); ``duration_s`` the 10-90 % rise time of x between x_a and x_t; ``overshoot_m3`` the
    largest excursion beyond x_t within ten rise times."""
    t, x = series["t"], series["cap_dv"]
    events = []
    for level, target, sign, kind in (
            (fold["x_a_m3"], fold["landing_up_m3"], 1, "snap"),
            (fold["x_b_m3"], fold["landing_down_m3"], -1, "snap_back")):
        if level >= dv_max:  # no unstable interval
            continue
        s = sign * x
        for k in np.flatnonzero((s[:-1] <= sign * level) & (s[1:] > sign * level)) + 1:
            def crossing(value, start):
                later = np.flatnonzero(s[start:] >= sign * value)
                if not later.size:
                    return float("nan")
                j = start + later[0]
                return float(np.interp(sign * value, s[j - 1:j + 1], t[j - 1:j + 1]))

            t_on = crossing(level, k - 1)
            t10 = crossing(level + 0.1 * (target - level), k - 1)
            t90 = crossing(level + 0.9 * (target - level), k - 1)
            window = (t >= t_on) & (t <= t90 + 10 * (t90 - t10))
            overshoot = float(np.max(s[window]) - sign * target) if np.isfinite(t90) else 0.0
            events.append({"t_s": t_on, "kind": kind, "dv_before_m3": float(level),
                           "dv_after_m3": float(target),
                           "p_pa": float(np.interp(t_on, t, series["p_gauge"])),
                           "t10_s": t10, "t90_s": t90, "duration_s": t90 - t10,
                           "overshoot_m3": max(overshoot, 0.0)})
    return sorted(events, key=lambda e: e["t_s"])


# ============================================================================ sweeps
def sweep(scene, t1, parameter, values, **options) -> list[SimulationResult]:
    """Simulate ``scene`` once per value of ``parameter`` (a key of
    :meth:`Scene.parameters`, e.g. ``"chamber.volume"`` or ``"v0"``), vmapped in one call.

    Each lane must finish within ``max_segments`` snaps (default 4), else SolverError.
    """
    jnp = jax_numpy()
    opts = {"model": None, "solver": None, "rtol": None, "atol": None, "max_steps": None,
            "max_segments": 4, **options}
    cfg, mdl, t1 = _config(scene, t1, opts["model"], opts["solver"], opts["rtol"],
                           opts["atol"], opts["max_steps"], opts["max_segments"])
    prm = scene.parameters()
    key = scene.parameter_key(parameter)
    values = jnp.asarray(np.asarray(values, dtype=float))[:, None]
    fn = _compiled(mdl, cfg, (key,))
    y0 = mdl.initial_state(mdl.derived(prm))
    args = (values, prm, 0.0, t1, y0, jnp.zeros((), int), jnp.zeros(len(mdl.gates)), True)
    start = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_time = time.perf_counter() - start
    start = time.perf_counter()
    outs, obs, carry, folds, prm_d = compiled(*args)
    outs["ts"].block_until_ready()
    run_time = time.perf_counter() - start
    results = []
    for lane in range(values.shape[0]):
        if bool(np.asarray(outs["hit"])[lane].all()):
            raise SolverError(f"sweep lane {lane}: more than {cfg.max_segments} snaps; "
                              "raise max_segments")
        part = _Partial(outs, obs, None, folds, prm_d)
        results.append(_finish(mdl, cfg, [part], scene.name, t1, compile_time, run_time,
                               lane=lane))
    return results
