"""The equations of a one-chamber scene for one cap model: :class:`Model` (vector field, event
functions, observables, stability limits) and the diffrax solvers by name (:func:`make_solver`).

Gated vents (``Scene.gates``, the valve's aperture): a vent open only while the cap volume
x > x_open. The gate state g (0 shut, 1 open) is a discrete state like the branch, constant
within a segment; an event at x = x_open ends the segment where the gate switches inside a
branch, so no step integrates across the jump of the vent flow; after a snap g is reset from
the landing volume. Both models use it (the inertial one then runs in segments too).

Every state is scaled by a reference value (m by the initial mass, x by the table length, ...),
so the tolerances are relative to the physics' natural sizes.
"""

from __future__ import annotations

import numpy as np

from .._jax import jax_module, jax_numpy
from ..chamber import ChamberPhysics, check_law_for_hybrid
from ..errors import SceneError
from ..inputs import as_choice
from ..scene import MODELS
from ..units import T_REF

SOLVERS = ("tsit5", "dopri5", "dopri8", "kvaerno5", "kvaerno5-chord", "kvaerno3")
DEFAULT_SOLVER = {"hybrid": "tsit5", "inertial": "kvaerno5"}
DEFAULT_TOL = {"hybrid": (1e-8, 1e-10), "inertial": (1e-7, 1e-9)}


def make_solver(name, rtol, atol):
    """A diffrax solver by name; ``kvaerno*`` use a Newton root finder (``-chord``: diffrax's
    default VeryChord, kept for comparisons)."""
    import diffrax as dfx
    import optimistix as optx

    as_choice(name, SOLVERS, "solver")
    newton = optx.Newton(rtol=rtol, atol=atol)
    return {"tsit5": lambda: dfx.Tsit5(), "dopri5": lambda: dfx.Dopri5(),
            "dopri8": lambda: dfx.Dopri8(),
            "kvaerno5": lambda: dfx.Kvaerno5(root_finder=newton),
            "kvaerno5-chord": lambda: dfx.Kvaerno5(),
            "kvaerno3": lambda: dfx.Kvaerno3(root_finder=newton)}[name]()


class Model:
    """Vector field, events and observables of a scene for one cap model (static part).

    The numbers live in the parameter dict ``prm`` (see :meth:`Scene.parameters`), so that a
    sweep can vmap over any of them.
    """

    def __init__(self, scene, model):
        as_choice(model, MODELS, "model")
        gas = scene.chamber.gas
        if gas == "polytropic" and (scene.sources or scene.vents):
            devices = ", ".join([*scene.sources, *scene.vents])
            raise SceneError(f"chamber gas 'polytropic' with sources or vents ({devices}): the "
                             "polytropic law is for a closed mass of gas (the algebraic snap, "
                             "`metacap-sim energy --gas polytropic`) and would give the gas "
                             "flowing in the chamber's compressed temperature; use gas "
                             "'isothermal', or 'energy' (the energy equation, at every model "
                             "level of metacap_sim.simulate)")
        modulated = [n for n, d in scene.sources.items() if getattr(d, "waveform", None)]
        if modulated:
            raise SceneError(f"source '{modulated[0]}' has a waveform, which this one-chamber "
                             "engine does not follow; run the scene with "
                             "metacap_sim.simulate (it takes the network engine) or "
                             "simulate_network(Network.from_scene(scene))")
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
        """Parameters plus derived values: the chamber gas's R and gamma, default inertance and
        damping, state scales."""
        jnp = jax_numpy()
        ch = self.scene.chamber
        prm = {"chamber.gas_constant": ch.gas_constant, "chamber.gamma": ch.gamma, **prm}
        prm["m_ref"] = self.phys.rho_ref(prm) * prm["chamber.volume"]
        prm["x_ref"] = self.scene.cap.law.dv_max
        if self.model == "inertial":
            k = jnp.maximum(self.phys.start_stiffness(prm), 1e-30)
            prm["c"] = jnp.where(prm["cap.damping"] >= 0, prm["cap.damping"],
                                 2.0 * prm["cap.damping_ratio"]
                                 * jnp.sqrt(k * prm["cap.inertance"]))
            prm["omega"] = jnp.sqrt(k / prm["cap.inertance"])
            prm["w_ref"] = float(np.max(np.abs(self.scene.cap.law.p))) * prm["x_ref"]
        return prm

    def initial_state(self, prm):
        """Gas at rest at the initial pressure P0 + P_init and T0, the cap and actuator in
        equilibrium with it (scaled state; ``prm`` with the derived values)."""
        jnp = jax_numpy()
        x0, y0 = self.phys.start_volumes(prm)
        y = {"m": (prm["chamber.volume"] + x0 + y0) / prm["chamber.volume"],
             "q": jnp.zeros(len(self.devices)) + 0.0 * prm["chamber.volume"]}
        if self.model == "inertial":
            zero = 0.0 * prm["chamber.volume"]
            y.update(x=x0 / prm["x_ref"], v=zero, w=jnp.zeros(2) + zero)
            if self.phys.gas == "energy":
                y["u"] = y["m"]  # U0 = m0 c_v T0
        return y

    def zero_state(self):
        """A (scaled) state of zeros with the structure of :meth:`initial_state` (NumPy): the
        placeholder ``y0`` of a fresh run, whose initial state is computed inside the jit."""
        y = {"m": np.zeros(()), "q": np.zeros(len(self.devices))}
        if self.model == "inertial":
            y.update(x=np.zeros(()), v=np.zeros(()), w=np.zeros(2))
            if self.phys.gas == "energy":
                y["u"] = np.zeros(())
        return y

    def u_ref(self, prm):
        """Initial internal energy m0 c_v T0 [J] (scale of U)."""
        return (prm["m_ref"] * prm["chamber.gas_constant"] / (prm["chamber.gamma"] - 1.0)
                * prm["chamber.temperature"])

    # ---------------------------------------------------------------- physics
    def gate_at(self, prm, x):
        """Gate states g_j = 1 if x > x_open_j else 0 of the gated vents at cap volume x."""
        jnp = jax_numpy()
        return jnp.stack([(x > prm[k]) * 1.0 for k in self.gate_keys]) if self.gates \
            else jnp.zeros(0)

    def flows(self, prm, p, temperature, delivered, gate=None):
        """Mass flow of each device into the chamber [kg/s of the device's own gas: a CO2
        canister's in kg of CO2, so that ``delivered`` is comparable with its content]; a gated
        vent's flow is multiplied by its gate state g_j (0 or 1)."""
        jnp = jax_numpy()
        out = []
        for k, (name, kind, device) in enumerate(self.devices):
            device = self.scene.device_with(name, prm)
            if kind == "vent":
                # backflow from ambient arrives at the ambient (reference) temperature
                q = -device.mass_flow(p, prm["p0"], temperature, T_REF)
                if k in self.gates:
                    q = q * gate[self.gates.index(k)]
            else:
                q = device.mass_flow(p, temperature, delivered[k])
            out.append(q)
        return jnp.stack(out) if out else jnp.zeros(0)

    def content_flows(self, prm, q):
        """The flows ``q`` in the chamber's content units [kg/s of chamber gas]:
        q R_device / R_chamber, the mass of chamber gas with the same pressure contribution
        (m R T / V), so a CO2 source counts by what it adds to the chamber's pressure."""
        jnp = jax_numpy()
        ratio = [1.0 if kind == "vent" else
                 self.scene.device_with(name, prm).gas_constant / prm["chamber.gas_constant"]
                 for name, kind, _ in self.devices]
        return q * jnp.stack(ratio) if ratio else q

    def supply_temperatures(self, prm, temperature, q):
        """Temperature of the gas each device moves [K]: its own for inflow, the chamber's
        for outflow."""
        jnp = jax_numpy()
        temps = [self.scene.device_with(name, prm).temperature if kind != "vent" else
                 temperature for name, kind, _ in self.devices]
        return jnp.where(q > 0, jnp.stack(temps) + 0.0 * q, temperature)

    def observe(self, prm, y, branch, folds, gate=None):
        """Physical quantities of a (scaled) state: dict of scalars (SI); ``a`` is the cap's
        acceleration d^2x/dt^2 [m^3/s^2] (inertial; 0 for the hybrid model). ``gate``: states
        of the gated vents (default: from the cap volume)."""
        phys = self.phys
        m = y["m"] * prm["m_ref"]
        if self.model == "hybrid":
            x = phys.cap_volume(prm, m, branch, folds)
            p_gauge = phys.cap.pressure(x)
            act = phys.actuator_volume(p_gauge)
            p = prm["p0"] + p_gauge
            v = 0.0 * x
            a = 0.0 * x
            u = None
        else:
            x = y["x"] * prm["x_ref"]
            v = y["v"] * prm["x_ref"] * prm["omega"]
            u = y["u"] * self.u_ref(prm) if phys.gas == "energy" else None
            act = phys.actuator_volume_at_mass(prm, m, x, u)
            p = phys.pressure(prm, m, prm["chamber.volume"] + x + act, u)
            a = (p - prm["p0"] - phys.cap.pressure(x) - prm["c"] * v) / prm["cap.inertance"]
        volume = prm["chamber.volume"] + x + act
        temperature = phys.temperature(prm, m, volume, p)
        delivered = y["q"] * prm["m_ref"]
        if gate is None:
            gate = self.gate_at(prm, x)
        q = self.flows(prm, p, temperature, delivered, gate)
        return {"m": m, "x": x, "v": v, "a": a, "y": act, "p": p, "volume": volume, "u": u,
                "temperature": temperature, "q": q, "delivered": delivered}

    def vector_field(self, t, y, args):
        prm, branch, folds, *gate = args  # (prm, branch, folds[, gate states])
        jax, jnp = jax_module(), jax_numpy()
        ob = self.observe(prm, y, branch, folds, gate[0] if gate else None)
        q = self.content_flows(prm, ob["q"])
        dm = jnp.sum(q)
        out = {"m": dm / prm["m_ref"], "q": ob["q"] / prm["m_ref"]}
        if self.model == "hybrid":
            return out
        phys = self.phys
        x, v, p = ob["x"], ob["v"], ob["p"]
        p_gas = p - prm["p0"]
        dv = ob["a"]  # (P_gas - P_c(x) - c v) / M
        out.update(x=v / prm["x_ref"], v=dv / (prm["x_ref"] * prm["omega"]),
                   w=jnp.stack([p_gas * v, prm["c"] * v * v]) / prm["w_ref"])
        if phys.gas == "energy":
            # enthalpy inflow h = cp T q with the chamber gas's cp = R gamma/(gamma - 1): a
            # source of another gas (CO2) is counted in chamber-gas units (see `flows`), so its
            # own cp is not used (an approximation of ~27 % on that term for CO2 into air)
            cp = prm["chamber.gas_constant"] * prm["chamber.gamma"] / (prm["chamber.gamma"] - 1.0)
            heat = prm["chamber.heat_transfer"] * (prm["chamber.wall_temperature"]
                                                   - ob["temperature"])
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

    def equilibria(self, prm, ob, folds):
        """The quasi-static equilibria of the cap for the gas mass of an observed state ``ob``
        (see :meth:`observe`), on both stable branches, and how fast they move:

            x_eq,b = F^-1(m) on branch b [m^3],   dx_eq,b/dt = (dm/dt) / F'(x_eq,b) [m^3/s]

        F the content function (:meth:`ChamberPhysics.content`), dm/dt the content flow
        sum_k q_k R_k/R. Arrays of shape (2,) (branches 0 and 1) under ``x_eq`` and
        ``x_eq_rate``; beyond a branch's fold x_eq is held there (rate 0)."""
        jax, jnp = jax_module(), jax_numpy()
        dm = jnp.sum(self.content_flows(prm, ob["q"]))

        def moving(branch):
            return jax.jvp(lambda m: self.phys.cap_volume(prm, m, branch, folds), (ob["m"],),
                           (dm,))

        pairs = [moving(0), moving(1)]
        return {"x_eq": jnp.stack([x for x, _ in pairs]),
                "x_eq_rate": jnp.stack([r for _, r in pairs])}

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
