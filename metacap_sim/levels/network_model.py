"""The network's equations: one state per node that stays regular at a snap, no root finding
inside the vector field.

Each node j (rigid volume V0, gauge pressure P, absolute p = P0 + P, gas volume V) carries
its **gas content** and the mass of each species:

    C_j = p V^n      [Pa m^(3n)],   n = 1 (isothermal), n = gamma (adiabatic, energy)
    m_j,i            [kg],          i in SPECIES (air, CO2; an ideal mixture)

and, for a node with a cap, the cap sits on its law on a stable branch, so that p = P0 + P(x)
and V = V0 + x + sum_k y_k(P) are functions of the cap volume x alone (y_k: actuators on the
same gas, inverted once by :func:`~metacap_sim.levels.inverse_tables.actuator_inverse`). Along the
branch C(x) rises; it has a maximum at the stability limit x_a (DESIGN.md: C' = V^(n-1)
(P'(x) V + n p V') = 0), where the cap snaps at fixed content to the other branch. The state C
is regular through that fold, while x(t) is not (dx/dt = dC/dt / C'(x) -> infinity), so x is
read from C by a table of the branch in the variable

    w = sqrt(|C_fold - C| / C_ref),

in which x(w) is smooth through the fold (x_a - x ~ w): a Hermite table with the exact slopes
dx/dw = -+2 w C_ref / C'(x) and, at the fold, -+sqrt(2 C_ref / |C''(x_fold)|). A node without
a cap has p from C directly (rigid: p = C / V0^n; a syringe: p = C / V(t)^n with its
plunger's V(t)) or from a monotone table of C(P) (actuators); a node ``held`` (an ideal
pressure source) has its pressure imposed and keeps its content, its masses following the
flows.

A node with **several caps** (hybrid level) moves along its equilibrium curve {P_i(x_i) = P},
which does not depend on V0 or the gas and is tabulated once per structure in its travel s
(:func:`~metacap_sim.levels.inverse_tables.node_curve`); along it

    C(s) = (P0 + P(s)) (V0 + sum_i x_i(s) + sum_k y_k(P(s)))^n

with the parameters traced. C rises wherever every element stiffens, so the node's folds
(dC/ds = 0, i.e. g_N = 0 of :func:`~metacap_sim.physics.content.node_stability`) lie in the caps'
falling legs, one per cap at most, and the cap whose leg holds the fold is the one that
snaps, at fixed content, to where C(s) returns to C_fold rising (the landing of
:func:`~metacap_sim.physics.content.node_landing`, on the same curve). Each cap keeps its branch
index (1 once it has snapped); the node's stretch is the one after its last snapped cap,
read from C by the w tables above with s in place of x (:meth:`NetworkModel.curve_position`).
A leg without a fold (a stiff gas: a small V0) is passed without a snap.

Rates (q > 0 into the node, species fluxes F = q y_up with the mass fractions y_up of the
side the gas leaves; ambient is air at P0 and 293.15 K):

    dm_j,i/dt = sum of F_i over the node's sources and edges
    isothermal:  dC_j/dt = T_j sum_i R_i dm_j,i/dt                 (p V = sum_i m_i R_i T)
    adiabatic / energy:  dC_j/dt = (gamma - 1) V^(gamma - 1) (H_j + hA (T_wall - T_j))
                 for a node of its start gas,
                 H_j = sum of q cp_up T_up (enthalpy carried in and out),
                 T_j = p V / sum_i m_i R_i

(the second from dU/dt = H + Q - p dV/dt with the internal energy of the mixture's species,
U = sum_i m_i cv_i T; n is the start gas's gamma and serves only as the content's coordinate:
see :meth:`NetworkModel.content_rate` for a node whose mixture changes). Every linear
invariant (total mass of each species over nodes, sources and ambient) is kept exactly by the
Runge-Kutta steps.
"""

from __future__ import annotations

import numpy as np

from .._jax import jax_module, jax_numpy
from ..physics.content import content_pressure, gas_content, unstable_interval
from ..errors import SceneError
from ..numerics import jax_root, law_grid
from ..units import T_REF
from ..network.description import SYRINGE_STROKE, with_numbers
from .inverse_tables import (HermiteTable, actuator_inverse, hermite, hermite_uniform, node_curve,
                             on_uniform_knots)

BRANCH_POINTS = 4096  # knots of each branch table (uniform in x)


class NetworkModel:
    """Static structure of a network (laws, topology, gas models) with the functions of its
    parameter dict ``prm`` (:meth:`Network.parameters`, floats or traced values)."""

    def __init__(self, net, level="hybrid", reduced=()):
        from ..physics.species import SPECIES, species_arrays
        from .fast_nodes import neighbours, structural_reason

        self.net = net
        self.level = level
        self.reduced = tuple(sorted(reduced))  # algebraic nodes (levels.fast_nodes)
        for j in self.reduced:
            reason = structural_reason(net, j)
            if reason is not None or set(neighbours(net, j)) & set(self.reduced):
                raise SceneError(f"[components.{net.nodes[j].name}]: not reducible to an "
                                 f"algebraic node ({reason or 'next to a reduced node'})")
        self.around = {j: neighbours(net, j) for j in self.reduced}
        self.species = SPECIES
        self.R, self.gamma_i, self.cp, self.mu = species_arrays()
        self.names = [n.name for n in net.nodes]
        self.caps = []  # (node index, name, law): the snapping elements
        self.snapping_actuators = set()  # names of the actuators among them
        self.actuators = []  # per node: its monotone actuators (name, Actuator)
        self.act_tables = {}  # monotone actuator name -> y(P) table
        for j, node in enumerate(net.nodes):
            for name, cap in node.caps:
                _one_peak(cap.law)
                self.caps.append((j, name, cap.law))
            self.actuators.append([])
            for name, act in node.actuators:
                if not act.law.features().peaks:
                    self.actuators[j].append((name, act))
                    self.act_tables[name] = actuator_inverse(act.law)
                    continue
                if level == "inertial":  # a law with a peak snaps: its motion needs a mass
                    raise SceneError(f"[components.{name}]: actuator law '{act.law.name}' "
                                     "has a pressure peak, so the actuator snaps; the inertial "
                                     "level needs its inertance: give it as a cap, or run "
                                     "model = 'hybrid'")
                _one_peak(act.law)
                self.caps.append((j, name, act.law))  # quasi-static on its law, as a cap
                self.snapping_actuators.add(name)
        on_node = {}
        for k, (j, _, _) in enumerate(self.caps):
            on_node.setdefault(j, []).append(k)
        self.cap_of_node = {j: ks[0] for j, ks in on_node.items() if len(ks) == 1}
        # nodes with several caps: their equilibrium curve (structure) and the caps in the
        # order of their falling legs along it (those the curve never tips last)
        self.curves, self.curve_caps = {}, {}
        for j, ks in on_node.items():
            if len(ks) > 1:
                if level == "inertial":
                    raise SceneError(f"[components.{self.names[j]}]: {len(ks)} caps on one "
                                     "chamber run at the hybrid level only (model = 'hybrid')")
                curve = _node_curve(tuple(self.caps[k][2] for k in ks))
                self.curves[j] = curve
                legs = curve.falling
                self.curve_caps[j] = sorted(ks, key=lambda k: (
                    legs[ks.index(k)] is None, legs[ks.index(k)] or (0.0,)))
        self.grids = {k: law_grid(law, 0.0, law.dv_max, minimum=BRANCH_POINTS)
                      for k, (j, _, law) in enumerate(self.caps) if j in self.cap_of_node}
        self.edges = [(e, net.index(e.a), net.index(e.b)) for e in net.edges]
        self.incident = {j: [(i, 1.0 if b == j else -1.0) for i, (_, a, b) in
                             enumerate(self.edges) if j in (a, b)] for j in self.reduced}
        self.gates = [(i, [n for _, n, _ in self.caps].index(e.gate[0]))
                      for i, e in enumerate(net.edges) if e.gate is not None]
        for e, k in self.gates:
            if self.caps[k][0] in self.curves:
                raise SceneError(f"[components.{net.edges[e].name}] gate: cap "
                                 f"'{self.caps[k][1]}' shares its chamber with other caps; a "
                                 "gate takes a cap alone on its chamber")
        self.feeds = [(f, net.index(f.node), SPECIES.index(getattr(f.device, "species", "air")))
                      for f in net.sources]

    # ---------------------------------------------------------------- node gas
    def exponent(self, j, prm=None):
        """n of the content C = p V^n: 1 (isothermal), the index ``n`` of a polytropic node
        (from ``prm``: a traced number) or the node gas's gamma (adiabatic, energy)."""
        node = self.net.nodes[j]
        if node.gas == "polytropic":
            return prm[f"{node.name}.n"]
        return 1.0 if node.gas == "isothermal" else float(
            self.gamma_i[self.species.index(node.species)])

    def inertial_state(self, j, prm, c, x, xp):
        """(p [Pa abs], V [m^3]) of node j holding the content ``c`` with its inertial cap at
        x [m^3]: p = c / V^n with V = V0 + x + sum_k y_k(p - P0), the actuators on the same
        gas quasi-static on their laws. With actuators p is the root of the increasing

            f(p) = p (V0 + x + y(p - P0))^n - c,   bracketed by c/(V0 + x + y_max)^n <= p
            <= c/(V0 + x)^n   (y_max: the actuators' table ends),

        found by :func:`~metacap_sim.numerics.jax_root` (its derivative the implicit one)."""
        n = self.exponent(j, prm)
        v_cap = prm[f"{self.names[j]}.volume"] + x
        if not self.actuators[j]:
            return content_pressure(c, v_cap, n), v_cap
        y_max = sum(act.law.dv_max for _, act in self.actuators[j])

        def excess(p):
            return gas_content(p, v_cap + self.actuator_volume(j, p - prm["p0"], xp), n) - c

        p = jax_root(excess, content_pressure(c, v_cap + y_max, n),
                     content_pressure(c, v_cap, n))
        return p, v_cap + self.actuator_volume(j, p - prm["p0"], xp)

    def actuator_compliance(self, j, p_gauge):
        """dy/dP [m^3/Pa] of node j's actuators at gauge pressure ``p_gauge``: sum_k
        1/P_a,k'(y_k) (0 below ambient, where they rest on their stops)."""
        jax, jnp = jax_module(), jax_numpy()
        return jax.jvp(lambda q: self.actuator_volume(j, q, jnp), (p_gauge,),
                       (jnp.ones_like(p_gauge),))[1]

    def actuator_volume(self, j, p_gauge, xp):
        """Sum of the actuator volumes y_k(P) [m^3] of node j at gauge pressure P (0 for
        P < 0; at P = 0 the table's branch, so that dy/dP there is 1/P_a'(0))."""
        total = 0.0 * p_gauge
        for name, _ in self.actuators[j]:
            table = HermiteTable(*(xp.asarray(a) for a in self.act_tables[name]))
            total = total + xp.where(p_gauge >= 0, hermite(table, p_gauge, xp), 0.0)
        return total

    def cap_state(self, j, prm, x, xp):
        """(p [Pa abs], V [m^3], C) of cap node j with the cap at x [m^3]."""
        law = self.caps[self.cap_of_node[j]][2]
        p_gauge = law.pressure(x)
        volume = prm[f"{self.names[j]}.volume"] + x + self.actuator_volume(j, p_gauge, xp)
        p = prm["p0"] + p_gauge
        return p, volume, gas_content(p, volume, self.exponent(j, prm))

    def syringe(self, j, prm, t, xp):
        """(V [m^3], dV/dt [m^3/s]) of the syringe node j at time t [s]: the plunger sweeps
        Q = rate until the stroke ends at t_end = stroke / Q,

            V(t) = V0 - Q min(t, t_end),     dV/dt = -Q (t < t_end), 0 after."""
        name = self.names[j]
        rate = prm[f"{name}.rate"]
        stroke = prm.get(f"{name}.stroke", SYRINGE_STROKE * prm[f"{name}.volume"])
        pushing = rate * t < stroke
        volume = prm[f"{name}.volume"] - xp.where(pushing, rate * t, stroke)
        return volume, xp.where(pushing, -rate, 0.0 * rate)

    def pressure_curve(self, j, prm, p_gauge, xp):
        """(V [m^3], C) of a node without a cap at gauge pressure ``p_gauge``."""
        volume = prm[f"{self.names[j]}.volume"] + self.actuator_volume(j, p_gauge, xp)
        return volume, gas_content(prm["p0"] + p_gauge, volume, self.exponent(j, prm))

    # ---------------------------------------------------------------- setup (per prm)
    def setup(self, prm):
        """Everything that depends on ``prm`` but not on time (JAX): per cap its stability
        limits, branch tables and the contents at the folds and gates; per actuator node its
        C -> P table; the initial state and references. Root finding happens here only."""
        jax, jnp = jax_module(), jax_numpy()
        tab = {"caps": [None] * len(self.caps), "nodes": [], "gates": [],
               "curves": [{} for _ in self.net.nodes]}
        for k, (j, name, law) in enumerate(self.caps):
            if j not in self.curves:
                tab["caps"][k] = self._cap_tables(k, j, prm, jax, jnp)
        for j in self.curves:
            tab["curves"][j] = self._curve_tables(j, prm, tab["caps"])
        for j, node in enumerate(self.net.nodes):
            tab["nodes"].append(self._node_reference(j, node, prm, tab, jnp))
        if self.level == "inertial":
            for k, (j, name, law) in enumerate(self.caps):
                tab["caps"][k].update(self._cap_dynamics(k, j, name, law, prm, tab, jnp))
        for e, k in self.gates:
            edge = self.net.edges[e]
            j = self.caps[k][0]
            x_open = prm[f"{edge.name}.opens_above"]
            tab["gates"].append({"x": x_open, "c": self.cap_state(j, prm, x_open, jnp)[2]})
        return tab

    def _cap_tables(self, k, j, prm, jax, jnp):
        grid = jnp.asarray(self.grids[k])
        law = self.caps[k][2]

        def content(x):
            return self.cap_state(j, prm, x, jnp)[2]

        slope_fn = jax.grad(content)
        end = law.dv_max
        x_a, x_b, has_fold, lands = unstable_interval(slope_fn, grid, end, jnp)
        c_ref = content(0.0 * grid[0])
        curvature = jax.grad(slope_fn)

        def branch(lo, hi, fold_end, sign):
            return self._w_table(content, slope_fn, curvature, lo, hi, fold_end, sign, c_ref,
                                 law.dv_max)

        top = jnp.where(has_fold, x_a, end)
        t0, c_top = branch(grid[0], top, top, -1.0)
        t1, c_bottom = branch(x_b, end, x_b, 1.0)
        # the start: the cap in equilibrium with the initial gauge pressure (rising branch)
        p_init = prm[f"{self.names[j]}.pressure"]
        x0 = jax_root(lambda x: law.pressure(x) - p_init, 0.0 * c_ref, top + 0.0 * c_ref)
        return {"x_a": x_a, "x_b": x_b, "fold": has_fold, "lands": lands, "c_top": c_top,
                "c_bottom": c_bottom, "c_ref": c_ref, "tables": (t0, t1), "x0": x0,
                "c_end": content(end + 0.0 * c_ref)}

    def _w_table(self, content, slope_fn, curvature, lo, hi, fold_end, sign, c_ref, span,
                 keep_fold=False):
        """(table, C_fold) of one stable stretch [lo, hi] of a node's equilibrium curve in its
        coordinate u (a cap's volume x, or the travel s of a node with several caps), read
        from the content C through w = sqrt(|C_fold - C| / C_ref) (module docstring):
        ``sign`` = -1: the fold at ``hi`` (w measured down from the top), +1: at ``lo`` (up
        from the bottom); ``content``, ``slope_fn`` = dC/du and ``curvature`` = d2C/du2 are
        JAX scalar functions, ``span`` [u] the coordinate's scale; ``keep_fold``: no Newton step
        of the polish longer than the distance to the fold (near it, Newton on C = C_fold -+
        w^2 C_ref divides by C' ~ 0 and would move the fold's knot)."""
        jax, jnp = jax_module(), jax_numpy()
        x = lo + (hi - lo) * jnp.linspace(0.0, 1.0, BRANCH_POINTS)
        c = jax.vmap(content)(x)
        cp = jax.vmap(slope_fn)(x)
        c_fold = content(fold_end)
        w = jnp.sqrt(jnp.maximum(sign * (c - c_fold), 0.0) / c_ref)
        limit = sign * jnp.sqrt(2.0 / jnp.maximum(jnp.abs(curvature(fold_end)) / c_ref,
                                                  1e-300))

        def slopes(w, cp):  # dx/dw = sign 2 w C_ref / C'(x); the fold's limit
            regular = jnp.abs(cp) * span > 1e-9 * c_ref
            return jnp.where(regular, sign * 2.0 * w * c_ref / jnp.where(regular, cp, 1.0),
                             limit)

        m = slopes(w, cp)
        down = jnp.asarray(sign) < 0  # (sign may be traced: a batch of stretches)
        x, w, m = (jnp.where(down, a[::-1], a) for a in (x, w, m))

        def polish(w, x):  # Newton on C(x) = C_fold + sign w^2 C_ref, steps below a knot
            target, width = c_fold + sign * w**2 * c_ref, (hi - lo) / BRANCH_POINTS
            for _ in range(2):
                cp = jax.vmap(slope_fn)(x)
                step = (jax.vmap(content)(x) - target) / jnp.where(cp != 0, cp, 1.0)
                move = jnp.abs(step) < width
                if keep_fold:  # no step farther than the fold: C' ~ 0 there
                    move = move & (jnp.abs(step) < jnp.abs(x - fold_end))
                x = jnp.clip(jnp.where(move, x - step, x), lo, hi)
            return x, slopes(w, jax.vmap(slope_fn)(x))

        # equal steps in w: the vector field reads x(w) without a search
        return on_uniform_knots(HermiteTable(w, x, m), polish, jnp), c_fold

    def _cap_dynamics(self, k, j, name, law, prm, tab, jnp):
        """Inertance M [Pa s^2/m^3], damping c [Pa s/m^3] and the linear frequency omega
        [1/s] of cap k at its start: c = 2 zeta sqrt(k0 M) unless given, with the stiffness
        against the node's gas and actuators k0 = P'(x0) + 1 / (V0 / (n p0) + sum_k dy_k/dP)
        (see :class:`~metacap_sim.network.scene.Cap`);
        and the quasi-static landings [m^3] from its stability limits (the equilibrium on the
        other branch at the content of the fold), the inertial snap's reference."""
        cap = dict(self.net.nodes[j].caps)[name]
        ref, x0 = tab["nodes"][j], tab["caps"][k]["x0"]
        inertance = prm.get(f"{name}.inertance", cap.default_inertance())
        # the gas (bulk modulus n p) and the actuators are compliances in parallel behind it
        compliance = ref["v0"] / (self.exponent(j, prm) * ref["p0"])
        if self.actuators[j]:
            compliance = compliance + self.actuator_compliance(j, ref["p0"] - prm["p0"])
        stiffness = law.stiffness(x0) + 1.0 / compliance
        stiffness = jnp.maximum(stiffness, 1e-30)
        damping = prm.get(f"{name}.damping", 2.0 * prm[f"{name}.damping_ratio"]
                          * jnp.sqrt(stiffness * inertance))
        ct = tab["caps"][k]
        return {"inertance": inertance, "damping": damping,
                "omega": jnp.sqrt(stiffness / inertance),
                "w_ref": float(np.max(np.abs(law.p))) * law.dv_max,  # scale of the works
                "landing_up": self.branch_volume(ct, ct["c_top"], 1),
                "landing_down": self.branch_volume(ct, ct["c_bottom"], 0)}

    def _node_reference(self, j, node, prm, tab, jnp):
        """The node's initial content, pressure, volume and masses, and (actuator nodes)
        its C -> P table."""
        name = self.names[j]
        p_init = prm[f"{name}.pressure"]
        t0 = prm[f"{name}.temperature"]
        out = {}
        if j in self.cap_of_node:
            p, volume, c0 = self.cap_state(j, prm, tab["caps"][self.cap_of_node[j]]["x0"], jnp)
        elif j in self.curves:
            p, _, volume, c0 = self.curve_state(j, prm, tab["curves"][j]["s0"], jnp)
        else:
            volume, c0 = self.pressure_curve(j, prm, p_init, jnp)
            p = prm["p0"] + p_init
            if self.actuators[j]:
                first = self.actuators[j][0][0]
                top = float(np.min([self.act_tables[a][0][-1] for a, _ in self.actuators[j]]))
                pg = np.unique(np.concatenate([np.asarray(self.act_tables[first][0]),
                                               np.linspace(0.0, top, BRANCH_POINTS)]))
                pg = jnp.asarray(pg[pg <= top])
                jax = jax_module()
                def content(q):
                    return self.pressure_curve(j, prm, q, jnp)[1]

                slope_fn = jax.vmap(jax.grad(content))
                width = top / pg.size

                def polish(c, q):  # Newton on C(P) = c, steps below a knot; dP/dC = 1/C'
                    for _ in range(2):
                        step = (jax.vmap(content)(q) - c) / slope_fn(q)
                        q = jnp.clip(jnp.where(jnp.abs(step) < width, q - step, q), 0.0, top)
                    return q, 1.0 / slope_fn(q)

                table = HermiteTable(jax.vmap(content)(pg), pg, 1.0 / slope_fn(pg))
                out["table"] = on_uniform_knots(table, polish, jnp)  # C -> P without a search
        r0 = float(self.R[self.species.index(node.species)])
        mass = p * volume / (r0 * t0)
        out.update(c0=c0, p0=p, v0=volume, m0=mass, t0=t0)
        return out

    def initial_state(self, prm, tab):
        """Scaled state at t = 0: every content 1, every node full of its own gas."""
        jnp = jax_numpy()
        s = len(self.species)
        masses = []
        for j, node in enumerate(self.net.nodes):
            row = [0.0 * tab["nodes"][j]["m0"]] * s
            row[self.species.index(node.species)] = 1.0 + 0.0 * tab["nodes"][j]["m0"]
            masses.append(jnp.stack(row))
        y = {"c": jnp.ones(len(self.net.nodes)) + 0.0 * prm["p0"], "m": jnp.stack(masses),
             "d": jnp.zeros(len(self.feeds)) + 0.0 * prm["p0"]}
        if self.level == "inertial":  # cap volumes x / dV_max and rates v / (dV_max omega)
            y["x"] = jnp.stack([c["x0"] / law.dv_max
                                for c, (_, _, law) in zip(tab["caps"], self.caps)])
            y["v"] = jnp.zeros(len(self.caps)) + 0.0 * prm["p0"]
            y["w"] = jnp.zeros((len(self.caps), 2)) + 0.0 * prm["p0"]  # see cap_motion
        return y

    def branch_volume(self, ct, c, branch):
        """Cap volume x [m^3] in equilibrium with the content ``c`` on ``branch`` (0: the
        undeformed branch, 1: the everted one), from the branch table ``ct`` of setup."""
        jnp = jax_numpy()
        c_fold = jnp.where(branch == 0, ct["c_top"], ct["c_bottom"])
        sign = jnp.where(branch == 0, -1.0, 1.0)
        w = jnp.sqrt(jnp.maximum(sign * (c - c_fold), 0.0) / ct["c_ref"])
        # both tables read at w and one value kept: two look-ups instead of selecting
        # whole tables (which costs a pass over every knot per call, per lane under vmap)
        top, bottom = ct["tables"]
        return jnp.where(branch == 0, hermite_uniform(top, w, jnp),
                         hermite_uniform(bottom, w, jnp))

    # ---------------------------------------------------------------- several caps on a node
    def curve_state(self, j, prm, s, xp):
        """(p [Pa abs], cap volumes [m^3], V [m^3], C) of node j (several caps) at the travel
        s [m^3] of its equilibrium curve (:func:`~metacap_sim.levels.inverse_tables.node_curve`):
        every cap at the node's gauge pressure P(s) on its piece, the actuators at P,

            C(s) = (P0 + P(s)) (V0 + sum_i x_i(s) + sum_k y_k(P(s)))^n."""
        table = HermiteTable(*(xp.asarray(a) for a in self.curves[j].table))
        row = hermite_uniform(table, s, xp)
        p_gauge, xs = row[0], row[1:]
        volume = (prm[f"{self.names[j]}.volume"] + xp.sum(xs)
                  + self.actuator_volume(j, p_gauge, xp))
        p = prm["p0"] + p_gauge
        return p, xs, volume, gas_content(p, volume, self.exponent(j, prm))

    def _curve_tables(self, j, prm, caps):
        """Setup of node j with several caps (JAX). Along its curve C(s) rises except inside
        falling legs (where every element stiffens, dC/dP = V^(n-1) (V + n p sum 1/P_i') > 0),
        so each fold is a first maximum of C in one cap's falling leg, where

            dC/ds = 0  <=>  g_N = P_k' (V + n p sum_{j != k} 1/P_j') + n p = 0

        (:func:`~metacap_sim.physics.content.node_stability`), and it is that cap k that snaps: at
        fixed content to the first s beyond where C returns to C_fold rising
        (:func:`~metacap_sim.physics.content.node_landing` on the curve), i.e. onto the stable
        stretch after the minimum of C in k's leg. A leg whose C keeps rising (a stiff gas) is
        passed
        without a snap. Fills ``caps`` (per cap: fold, lands, c_top, c_bottom, c_ref, x0) and
        returns the node's stretch tables: ``start`` (s from 0 to the first fold) and per cap
        its stretch after the landing, split at its middle into a table from the minimum
        (w up from C_bottom) and one to the next fold or the curve's end (w down from it)."""
        jax, jnp = jax_module(), jax_numpy()
        curve, ks = self.curves[j], [k for k, c in enumerate(self.caps) if c[0] == j]

        def content(s):
            return self.curve_state(j, prm, s, jnp)[3]

        slope_fn = jax.grad(content)
        curvature = jax.grad(slope_fn)
        s_end = float(curve.table.u[-1])
        c_ref = content(jnp.asarray(0.0) + 0.0 * prm["p0"])

        def table(lo, hi, fold_end, sign):
            return self._w_table(content, slope_fn, curvature, lo, hi, fold_end, sign, c_ref,
                                 s_end, keep_fold=True)

        folds = {k: (s_end + 0.0 * c_ref, s_end + 0.0 * c_ref, jnp.asarray(False))
                 for k in ks}  # a cap without a falling leg
        legs = [(k, leg) for k, leg in zip(ks, curve.falling) if leg is not None]
        if legs:  # the falling legs' unstable intervals in one batch
            grids = jnp.asarray(np.stack([np.linspace(a, b, 1024) for _, (a, b) in legs]))
            ends = jnp.asarray([b for _, (_, b) in legs])
            found = jax.vmap(lambda g, e: unstable_interval(slope_fn, g, e, jnp))(grids, ends)
            for i, (k, _) in enumerate(legs):
                folds[k] = tuple(f[i] for f in found[:3])
        top_s, top_c = s_end + 0.0 * c_ref, content(s_end + 0.0 * c_ref)
        knots, held = jnp.asarray(curve.table.u), jnp.asarray(curve.held)
        c_knots = jax.vmap(content)(knots)
        out, specs, mids = {"after": {}, "c_ref": c_ref}, [], {}
        for k in reversed(self.curve_caps[j]):  # each stretch's top: the next fold, or the end
            s_a, s_b, has = folds[k]
            c_fold, c_bottom = content(s_a), content(s_b)
            mid = 0.5 * (s_b + top_s)
            specs += [(s_b, mid, s_b, 1.0), (mid, top_s, top_s, -1.0)]
            mids[k] = content(mid)
            # the landing: the first knot beyond the minimum back at C_fold, before the next
            # fold, and an equilibrium (no element held off its piece: else a cascade)
            back = (knots > s_b) & (knots <= top_s) & (c_knots >= c_fold)
            lands = jnp.any(back) & ~held[jnp.argmax(back)]
            caps[k] = {"fold": has, "lands": lands, "c_top": c_fold,
                       "c_bottom": c_bottom, "c_end": top_c, "c_ref": c_ref}
            top_s, top_c = jnp.where(has, s_a, top_s), jnp.where(has, c_fold, top_c)
        specs.append((0.0 * c_ref, top_s, top_s, -1.0))
        # every stretch's table in one batch: one copy of the table code to compile, not
        # 2 K + 1 (K caps)
        stretches = list(zip(*_unstack(jax.vmap(table)(*(
            jnp.stack([jnp.asarray(spec[i]) + 0.0 * c_ref for spec in specs])
            for i in range(4))), len(specs), jax)))
        for n, k in enumerate(reversed(self.curve_caps[j])):
            out["after"][str(k)] = {"lower": stretches[2 * n],
                                    "upper": stretches[2 * n + 1], "c_mid": mids[k]}
        out["start"] = stretches[-1]
        # the start: every cap rising, at the initial gauge pressure
        p_init = prm[f"{self.names[j]}.pressure"]
        out["s0"] = jax_root(lambda s: self.curve_state(j, prm, s, jnp)[0] - prm["p0"] - p_init,
                             0.0 * c_ref, curve.s_rise + 0.0 * c_ref)
        xs0 = self.curve_state(j, prm, out["s0"], jnp)[1]
        for i, k in enumerate(ks):
            caps[k]["x0"] = xs0[i]
        return out

    def curve_position(self, j, ct, c, branch):
        """The travel s [m^3] of node j (several caps) holding the content ``c``, on the
        stretch after the last cap (in the curve's order) whose branch is 1 (snapped), or on
        the start stretch: read from the stretch's w tables (one look-up per table, one value
        kept)."""
        jnp = jax_numpy()

        def read(pair, sign):  # the table's coordinate at w = sqrt(|C_fold - c| / C_ref)
            table, c_fold = pair
            return hermite_uniform(table, jnp.sqrt(jnp.maximum(sign * (c - c_fold), 0.0)
                                                   / ct["c_ref"]), jnp)

        s = read(ct["start"], -1.0)
        for k in self.curve_caps[j]:
            part = ct["after"][str(k)]
            here = jnp.where(c < part["c_mid"], read(part["lower"], 1.0),
                             read(part["upper"], -1.0))
            s = jnp.where(branch[k] == 1, here, s)
        return s

    def _curve_fold_value(self, j, k):
        """Event of cap k on node j (several caps): with branch 0, active while the node's
        stretch ends at k's fold: (C_fold,k - C) / C_ref (or, for the last cap in the curve's
        order, the curve's end when no fold is left: its cap then has no fold, and the run
        stops there); with branch 1, active while k is the last snapped cap: (C - C_bottom,k)
        / C_ref (the snap back); 1 otherwise. The order along the curve is static, the folds'
        existence traced."""
        jnp = jax_numpy()
        order = self.curve_caps[j]
        pos = order.index(k)

        def value(t, y, args, **kwargs):
            _, tab, branch, _ = args
            ct = tab["caps"][k]
            c = y["c"][j] * tab["nodes"][j]["c0"]
            snapped = [branch[i] == 1 for i in order]
            later = jnp.asarray(True)  # no cap after k in the order has snapped
            for i in range(pos + 1, len(order)):
                later = later & ~snapped[i]
            clear, blocked = jnp.asarray(True), jnp.asarray(False)
            for i in reversed(range(pos)):  # no fold between the last snapped cap and k
                blocked = blocked | snapped[i]
                clear = clear & (blocked | ~tab["caps"][order[i]]["fold"])
            first = later & clear
            rising = (ct["c_top"] - c) / ct["c_ref"]
            if pos == len(order) - 1:
                rising = jnp.where(ct["fold"], rising, (ct["c_end"] - c) / ct["c_ref"])
            active_up = first & (ct["fold"] | (pos == len(order) - 1)) & ~snapped[pos]
            active_down = snapped[pos] & later
            return jnp.where(active_up, rising,
                             jnp.where(active_down, (c - ct["c_bottom"]) / ct["c_ref"], 1.0))

        return value

    def gates_at(self, prm, tab, xs):
        """Open (1) / shut (0) state of each gated edge for cap volumes ``xs``."""
        jnp = jax_numpy()
        return jnp.stack([(xs[k] > tab["gates"][g]["x"]) * 1.0
                          for g, (_, k) in enumerate(self.gates)]) if self.gates \
            else jnp.zeros(0)

    # ---------------------------------------------------------------- observables
    def observe(self, t, y, prm, tab, branch, gate):
        """Pressures, volumes, temperatures, masses and flows of a scaled state (SI); a
        reduced node's pressure from its mass balance (:meth:`reduced_pressures`)."""
        st, known = self.node_states(t, y, prm, tab, branch), None
        if self.reduced:
            st, known = self.reduced_pressures(t, y, prm, tab, branch, gate, st)
        return self.flows(t, y, prm, tab, gate, st, known)

    def node_states(self, t, y, prm, tab, branch):
        """Per node its pressure [Pa abs], volume [m^3], temperature [K] and species masses
        [kg] (stacked), the cap volumes [m^3] and actuator volumes [m^3] (lists) of a scaled
        state; a reduced node at ambient pressure for now (:meth:`reduced_pressures`)."""
        jnp = jax_numpy()
        n_nodes = len(self.net.nodes)
        p, vol, temp, x, acts = [], [], [], [], []
        masses = y["m"] * jnp.stack([tab["nodes"][j]["m0"] for j in range(n_nodes)])[:, None]
        for j, node in enumerate(self.net.nodes):
            ref = tab["nodes"][j]
            c = y["c"][j] * ref["c0"]
            n = self.exponent(j, prm)
            if node.held or j in self.reduced:  # an ideal pressure source: p imposed,
                # rigid (a reduced node: placeholder, from its mass balance later)
                p_node = (prm["p0"] if j in self.reduced
                          else prm["p0"] + node.held_pressure(prm[f"{node.name}.pressure"], t))
                pj = p_node + 0.0 * c
                vj = prm[f"{node.name}.volume"] + 0.0 * c
            elif j in self.cap_of_node and self.level == "inertial":
                k = self.cap_of_node[j]
                xk = y["x"][k] * self.caps[k][2].dv_max
                pj, vj = self.inertial_state(j, prm, c, xk, jnp)
                x.append(xk)
            elif j in self.curves:
                s = self.curve_position(j, tab["curves"][j], c, branch)
                pj, xs, vj, _ = self.curve_state(j, prm, s, jnp)
                x.extend(xs[i] for i in range(xs.shape[0]))
            elif j in self.cap_of_node:
                xk = self.branch_volume(tab["caps"][self.cap_of_node[j]], c,
                                        branch[self.cap_of_node[j]])
                pj, vj, _ = self.cap_state(j, prm, xk, jnp)
                x.append(xk)
            else:
                v0 = (self.syringe(j, prm, t, jnp)[0] if node.rate is not None
                      else prm[f"{node.name}.volume"])
                rigid = content_pressure(c, v0, n)
                if self.actuators[j]:
                    pg = hermite_uniform(ref["table"], c, jnp)
                    pj = jnp.where(c > ref["table"].u[0], prm["p0"] + pg, rigid)
                    vj = self.pressure_curve(j, prm, pj - prm["p0"], jnp)[0]
                else:
                    pj, vj = rigid, v0 + 0.0 * c
            acts.append(self.actuator_volume(j, pj - prm["p0"], jnp))
            total_r = masses[j] @ jnp.asarray(self.R)
            tj = (prm[f"{node.name}.temperature"] + 0.0 * c if node.gas == "isothermal"
                  else pj * vj / total_r)
            p.append(pj), vol.append(vj), temp.append(tj)
        return {"p": jnp.stack(p), "volume": jnp.stack(vol), "temperature": jnp.stack(temp),
                "masses": masses, "x": x, "actuators": acts}

    def reduced_pressures(self, t, y, prm, tab, branch, gate, st):
        """(``st`` with each reduced node's pressure and mass, the flows of its edges [kg/s])
        from its first-order mass balance (:mod:`~metacap_sim.levels.fast_nodes`): P_j the root
        of sum_e q_e(P_j) = 0 (a bracketed root x0, then one Newton step, whose derivative is the
        implicit-function one), then one Newton step on the storage term,

            p_j = P_j + (V_j / (R T_j)) (dP_j/dt) / (d(sum q)/dp_j),   m_j = p_j V_j / (R T_j),

        dP_j/dt = -sum_e (dq_e/dp_k) dp_k/dt / (d(sum q)/dp_j) with the neighbours' rates
        dp_k/dt of the zeroth-order field (a ``jax.jvp`` of their pressures along it). The
        edge laws are evaluated once, at x0, with both partial derivatives; the flows at p_j
        are q_e(x0) + (dq_e/dp_j)(p_j - x0) (the step is a few Pa at most: round-off)."""
        from .fast_nodes import bracketed_root

        jax, jnp = jax_module(), jax_numpy()
        gas_of = self.gases(st)
        frozen = jax.lax.stop_gradient(st["p"])
        x0 = st["p"]
        for j in self.reduced:
            ambient = prm["p0"] + 0.0 * st["p"][0]
            around = jnp.stack([ambient if k < 0 else frozen[k] for k in self.around[j]])
            x0 = x0.at[j].set(bracketed_root(
                lambda q, j=j: sum(self.edge_flow(e, q, frozen, prm, gas_of, gate)[0] * sign
                                   for e, sign in self.incident[j]),
                jnp.min(around), jnp.max(around)))
        linear = {}  # edge -> (q, dq/dp_a, dq/dp_b) at x0
        for j in self.reduced:
            for e, _ in self.incident[j]:
                linear[e] = self.edge_flow(e, None, x0, prm, gas_of, gate, slopes=True)

        def own(e, sign):  # d(sign q_e)/dp_j and the partial on the edge's other node
            _, a, b = self.edges[e]
            _, dq_a, dq_b = linear[e]
            return (sign * dq_b, sign * dq_a, a) if sign > 0 else (sign * dq_a, sign * dq_b, b)

        zeroth, slopes = x0, {}
        for j in self.reduced:
            value = sum(sign * linear[e][0] for e, sign in self.incident[j])
            slope = sum(own(e, sign)[0] for e, sign in self.incident[j])
            regular = jnp.isfinite(slope) & (slope != 0)
            slopes[j] = (regular, jnp.where(regular, slope, -1.0))
            zeroth = zeroth.at[j].set(x0[j] - jnp.where(regular, value / slopes[j][1], 0.0))

        def flows_at(p):  # the reduced nodes' edge flows, linear about x0
            return {e: linear[e][0] + sign * own(e, sign)[0] * (p[j] - x0[j])
                    for j in self.reduced for e, sign in self.incident[j]}

        st0 = {**st, "p": zeroth}
        rates = self.rates(t, y, prm, tab, self.flows(t, y, prm, tab, gate, st0,
                                                      flows_at(zeroth)))

        def pressures(time, state):
            return self.node_states(time, state, prm, tab, branch)["p"]

        moving = jax.jvp(pressures, (jnp.asarray(t, float) + 0.0 * st["p"][0], y),
                         (jnp.ones_like(st["p"][0]), rates))[1]
        p, masses = zeroth, st["masses"]
        for j in self.reduced:
            push = sum(own(e, sign)[1] * (0.0 if own(e, sign)[2] < 0 else moving[own(e, sign)[2]])
                       for e, sign in self.incident[j])
            regular, slope = slopes[j]
            i = self.species.index(self.net.nodes[j].species)
            capacity = st["volume"][j] / (float(self.R[i]) * st["temperature"][j])
            p = p.at[j].set(zeroth[j] - jnp.where(regular, capacity * push / slope ** 2, 0.0))
            masses = masses.at[j, i].set(p[j] * capacity)
        return {**st, "p": p, "masses": masses}, flows_at(p)

    def edge_flow(self, e, p_j, p, prm, gas_of, gate, slopes=False):
        """(q_e [kg/s] from its node a to its node b, gated) of edge e at the node pressures
        ``p`` [Pa abs] (``p_j``: its reduced node's, replacing p's entry); with ``slopes`` also
        dq/dp_a and dq/dp_b [kg/(s Pa)] (one ``jax.jvp`` over both). ``gas_of``:
        :meth:`gases`."""
        jax, jnp = jax_module(), jax_numpy()
        edge, a, b = self.edges[e]
        if p_j is not None:
            p = p.at[a if a in self.reduced else b].set(p_j)
        gates = {k: g for g, (k, _) in enumerate(self.gates)}
        device = with_numbers(edge.device, edge.name, prm)
        ga = self.ambient_gas(p[0]) if a < 0 else gas_of(a)
        gb = self.ambient_gas(p[0]) if b < 0 else gas_of(b)

        def law(pa, pb):
            q = device.edge_flow(pa, pb, ga, gb)
            return q * gate[gates[e]] if e in gates else q

        pa = prm["p0"] + 0.0 * p[0] if a < 0 else p[a]
        pb = prm["p0"] + 0.0 * p[0] if b < 0 else p[b]
        if not slopes:
            return (law(pa, pb),)
        eye = jnp.eye(2)
        q, dq = jax.vmap(lambda d: jax.jvp(law, (pa, pb), (d[0], d[1])))(eye)
        return q[0], dq[0], dq[1]

    def gases(self, st):
        """The function node index -> GasProperties of the node states ``st``."""
        from ..physics.species import GasProperties, mixture

        jnp = jax_numpy()
        masses = st["masses"]
        gases = mixture(masses / jnp.sum(masses, axis=1, keepdims=True), st["temperature"])
        return lambda i: GasProperties(*(g[i] for g in gases))

    def ambient_gas(self, like):
        """GasProperties of the ambient air (at T_REF) shaped like ``like``."""
        from ..physics.species import mixture

        jnp = jax_numpy()
        air = jnp.zeros(len(self.species)).at[self.species.index("air")].set(1.0)
        return mixture(air, T_REF + 0.0 * like)

    def flows(self, t, y, prm, tab, gate, st, known=None):
        """The observables of :meth:`observe` from the node states ``st``: the flows of the
        edges and feeds (mass, species, enthalpy) at the nodes' pressures; ``known``: edge ->
        its (gated) mass flow [kg/s], given instead of its law's (a reduced node's edges)."""
        from ..physics.species import GasProperties, mixture

        jnp = jax_numpy()
        p, vol, temp, masses = st["p"], st["volume"], st["temperature"], st["masses"]
        x, acts = st["x"], st["actuators"]
        fractions = masses / jnp.sum(masses, axis=1, keepdims=True)
        gases = mixture(fractions, temp)
        air = jnp.zeros(len(self.species)).at[self.species.index("air")].set(1.0)
        ambient_gas = mixture(air, T_REF + 0.0 * p[0])
        cp_nodes = fractions @ jnp.asarray(self.cp)

        def side(i):
            if i < 0:
                return prm["p0"], ambient_gas, air, float(self.cp[self.species.index("air")])
            return p[i], GasProperties(*(g[i] for g in gases)), fractions[i], cp_nodes[i]

        q_edges, f_edges, h_edges = [], [], []
        gate_of = {e: g for g, (e, _) in enumerate(self.gates)}
        for e, (edge, a, b) in enumerate(self.edges):
            pa, ga, ya, cpa = side(a)
            pb, gb, yb, cpb = side(b)
            if known and e in known:
                q = known[e]
            else:
                q = with_numbers(edge.device, edge.name, prm).edge_flow(pa, pb, ga, gb)
                if e in gate_of:
                    q = q * gate[gate_of[e]]
            forward = q > 0
            q_edges.append(q)
            f_edges.append(q * jnp.where(forward, ya, yb))
            h_edges.append(q * jnp.where(forward, cpa * ga.temperature, cpb * gb.temperature))
        q_feeds, f_feeds, h_feeds = [], [], []
        for s, (feed, j, i) in enumerate(self.feeds):
            device = with_numbers(feed.device, feed.name, prm)
            delivered = y["d"][s] * tab["nodes"][j]["m0"]
            q = device.flow_at(t, p[j], temp[j], delivered, prm["p0"])
            own = jnp.zeros(len(self.species)).at[i].set(1.0)
            inflow = q > 0
            q_feeds.append(q)
            f_feeds.append(q * jnp.where(inflow, own, fractions[j]))
            h_feeds.append(q * jnp.where(inflow, float(self.cp[i]) * device.temperature,
                                         cp_nodes[j] * temp[j]))
        out = {}
        if self.level == "inertial":  # cap rates and accelerations (M a = P_gas - P_c - c v);
            # the quasi-static equilibria, both branches
            out["v"] = jnp.stack([y["v"][k] * law.dv_max * tab["caps"][k]["omega"]
                                  for k, (_, _, law) in enumerate(self.caps)])
            out["a"] = jnp.stack([(p[j] - prm["p0"] - law.pressure(x[k])
                                   - tab["caps"][k]["damping"] * out["v"][k])
                                  / tab["caps"][k]["inertance"]
                                  for k, (j, _, law) in enumerate(self.caps)])
            out["x_eq"] = jnp.stack([jnp.stack([self.branch_volume(
                tab["caps"][k], y["c"][j] * tab["nodes"][j]["c0"], b) for b in (0, 1)])
                for k, (j, _, _) in enumerate(self.caps)])
        return {**out, "p": p, "volume": vol, "temperature": temp, "masses": masses,
                "x": jnp.stack(x) if x else jnp.zeros(0),
                "actuators": jnp.stack(acts), "q_edges": _stack(q_edges, jnp),
                "f_edges": _stack(f_edges, jnp, len(self.species)),
                "h_edges": _stack(h_edges, jnp), "q_feeds": _stack(q_feeds, jnp),
                "f_feeds": _stack(f_feeds, jnp, len(self.species)),
                "h_feeds": _stack(h_feeds, jnp)}

    # ---------------------------------------------------------------- equations
    def vector_field(self, t, y, args):
        """d(scaled state)/dt (see the module docstring)."""
        prm, tab, branch, gate = args
        return self.rates(t, y, prm, tab, self.observe(t, y, prm, tab, branch, gate))

    def rates(self, t, y, prm, tab, ob):
        """d(scaled state)/dt from the observables ``ob`` of the state ``y``; a reduced
        node's state stays (its pressure and mass are algebraic)."""
        jnp = jax_numpy()
        n_nodes = len(self.net.nodes)
        dm = [jnp.zeros(len(self.species)) for _ in range(n_nodes)]
        heat = [0.0 * ob["p"][0] for _ in range(n_nodes)]
        for e, (_, a, b) in enumerate(self.edges):
            if a >= 0:
                dm[a] = dm[a] - ob["f_edges"][e]
                heat[a] = heat[a] - ob["h_edges"][e]
            if b >= 0:
                dm[b] = dm[b] + ob["f_edges"][e]
                heat[b] = heat[b] + ob["h_edges"][e]
        for s, (_, j, _) in enumerate(self.feeds):
            dm[j] = dm[j] + ob["f_feeds"][s]
            heat[j] = heat[j] + ob["h_feeds"][s]
        r, cv = jnp.asarray(self.R), jnp.asarray(self.cp - self.R)
        rates = ob["v"] if self.level == "inertial" else None
        dc = []
        for j, node in enumerate(self.net.nodes):
            ref = tab["nodes"][j]
            if node.held or j in self.reduced:  # its content stays: the pressure is
                # imposed, or algebraic
                rate = 0.0 * ref["c0"]
            elif node.gas == "isothermal":
                rate = ob["temperature"][j] * (dm[j] @ r)
            elif node.gas == "polytropic":  # a closed mass: p V^n stays
                rate = 0.0 * ref["c0"]
            else:
                wall = (prm[f"{node.name}.heat_transfer"]
                        * (prm[f"{node.name}.wall_temperature"] - ob["temperature"][j]))
                k = self.cap_of_node.get(j)
                volume_rate = rates[k] if rates is not None and k is not None else None
                if node.rate is not None:
                    volume_rate = self.syringe(j, prm, t, jnp)[1]
                args = (j, ob["p"][j], ob["volume"][j], ob["masses"][j], dm[j], heat[j] + wall)
                if volume_rate is not None and self.actuators[j]:
                    volume_rate = self.inertial_volume_rate(args, volume_rate,
                                                            ob["p"][j] - prm["p0"], r, cv)
                rate = self.content_rate(*args, volume_rate, r, cv)
            dc.append(rate / ref["c0"])
        m0 = jnp.stack([tab["nodes"][j]["m0"] for j in range(n_nodes)])
        d0 = jnp.stack([tab["nodes"][j]["m0"] for _, j, _ in self.feeds]) if self.feeds \
            else jnp.ones(0)
        for j in self.reduced:
            dm[j] = 0.0 * dm[j]
        out = {"c": jnp.stack(dc), "m": jnp.stack(dm) / m0[:, None], "d": ob["q_feeds"] / d0}
        if self.level == "inertial":
            out.update(self.cap_motion(y, ob, prm, tab))
        return out

    def content_rate(self, j, p, volume, masses, mass_rates, heat, volume_rate, r, cv):
        """dC/dt [Pa m^(3n)/s] of an adiabatic or energy node j (C = p V^n, n the start
        gas's gamma) holding the ideal mixture ``masses`` [kg] at ``p`` [Pa] in ``volume``
        [m^3], from its internal energy U = sum_i m_i cv_i T = p V / g, g = sum m_i R_i /
        sum m_i cv_i (so the mixture's own gamma = 1 + g):

            dU/dt = H + Q - p dV/dt                      (``heat`` = H + Q [W])
            d(pV)/dt = g (H + Q - p dV/dt) + p V (dg/dt) / g
            dC/dt = V^(n-1) (d(pV)/dt + (n - 1) p dV/dt)
                  = V^(n-1) (g (H + Q) + p V (dg/dt) / g + (n - 1 - g) p dV/dt),

        with dg/dt / g = sum dm_i R_i / sum m_i R_i - sum dm_i cv_i / sum m_i cv_i.
        ``volume_rate`` dV/dt [m^3/s] is known for an inertial cap and a syringe (its
        plunger, see :meth:`syringe`), and 0 for a rigid node; on a node whose volume follows
        its pressure (a quasi-static cap or an actuator; None) the work term's coefficient
        takes the start gas's n - 1 for the mixture's g (exact while the node holds its start
        gas, as C's branch tables assume)."""
        n = self.exponent(j)
        g = (masses @ r) / (masses @ cv)
        composition = (mass_rates @ r) / (masses @ r) - (mass_rates @ cv) / (masses @ cv)
        rate = g * heat + p * volume * composition
        if volume_rate is not None:
            rate = rate + (n - 1.0 - g) * p * volume_rate
        return volume ** (n - 1.0) * rate

    def inertial_volume_rate(self, args, cap_rate, p_gauge, r, cv):
        """dV/dt [m^3/s] of a node with an inertial cap (rate ``cap_rate`` = dx/dt) and
        actuators on its gas, V = V0 + x + y(P): dV/dt = dx/dt + y'(P) dp/dt, with dp/dt from
        C = p V^n and the content rate, which is linear in dV/dt, dC/dt = A + B dV/dt
        (:meth:`content_rate` of ``args``; ``p_gauge`` = p - P0 [Pa]):

            dC/dt = V^n dp/dt + n p V^(n-1) dV/dt
            =>  dV/dt = (dx/dt + y' A / V^n) / (1 + y' (n p V^(n-1) - B) / V^n)."""
        j, p, volume = args[:3]
        n = self.exponent(j)
        a = self.content_rate(*args, 0.0 * p, r, cv)
        b = self.content_rate(*args, 1.0 + 0.0 * p, r, cv) - a
        comp = self.actuator_compliance(j, p_gauge)
        vn = volume ** n
        return (cap_rate + comp * a / vn) / (1.0 + comp * (n * p * volume ** (n - 1.0) - b) / vn)

    def cap_motion(self, y, ob, prm, tab):
        """Scaled d(x, v, w)/dt of the inertial caps: M dv/dt + c v = (p - P0) - P_c(x), and
        the two works [J] done on each cap, by the gas and against its damping,

            dW_gas/dt = (p - P0) v,   dW_diss/dt = c v^2,

        so that W_gas = E_c(x) + M v^2 / 2 + W_diss along the run (E_c = int P_c dx)."""
        jnp = jax_numpy()
        dx, dv, dw = [], [], []
        for k, (j, _, law) in enumerate(self.caps):
            ct = tab["caps"][k]
            x_ref, omega, v = law.dv_max, ct["omega"], ob["v"][k]
            dx.append(v / x_ref)
            dv.append(ob["a"][k] / (x_ref * omega))
            dw.append(jnp.stack([(ob["p"][j] - prm["p0"]) * v, ct["damping"] * v * v])
                      / ct["w_ref"])
        return {"x": jnp.stack(dx), "v": jnp.stack(dv), "w": jnp.stack(dw)}

    def equilibrium_rates(self, t, y, prm, tab, branch, gate):
        """(caps, 2) rates dx_eq/dt [m^3/s] of the inertial caps' quasi-static equilibria on
        branches 0 and 1: x_eq = X_b(C) moves with the node's content, dx_eq/dt = X_b'(C)
        dC/dt (the branch table's slope; 0 beyond its fold)."""
        jax, jnp = jax_module(), jax_numpy()
        dc = self.vector_field(t, y, (prm, tab, branch, gate))["c"]
        rows = []
        for k, (j, _, _) in enumerate(self.caps):
            c0 = tab["nodes"][j]["c0"]
            rows.append(jnp.stack([jax.jvp(
                lambda c, b=b: self.branch_volume(tab["caps"][k], c, b),
                (y["c"][j] * c0,), (dc[j] * c0,))[1] for b in (0, 1)]))
        return jnp.stack(rows)

    def fold_value(self, k):
        """Event of cap k: > 0 inside its branch, 0 at the branch's end (the stability limit,
        or the end of the table)."""
        j = self.caps[k][0]
        jnp = jax_numpy()
        if j in self.curves:
            return self._curve_fold_value(j, k)

        def value(t, y, args, **kwargs):
            _, tab, branch, _ = args
            ct = tab["caps"][k]
            c = y["c"][j] * tab["nodes"][j]["c0"]
            return jnp.where(branch[k] == 0, ct["c_top"] - c, c - ct["c_bottom"]) / ct["c_ref"]

        return value

    def gate_value(self, g):
        """Event of gate g: > 0 in its current state, 0 where the cap's x crosses x_open (C
        crosses C(x_open): x rises with C on either branch); 1 when x_open is not on the
        cap's current branch."""
        k = self.gates[g][1]
        j = self.caps[k][0]
        jnp = jax_numpy()

        def value(t, y, args, **kwargs):
            _, tab, branch, gate = args
            ct, gt = tab["caps"][k], tab["gates"][g]
            sign = 2.0 * gate[g] - 1.0
            if self.level == "inertial":  # in 1e-3 dV_max: through a snap x moves at up
                # to ~500 dV_max/s, and Newton's |value| < 1e-13 must stay above the float
                # resolution of the value, |d value/dt| eps t (6e-13 at t = 5.6 s unscaled)
                x_ref = self.caps[k][2].dv_max
                return 1e-3 * sign * (y["x"][k] - gt["x"] / x_ref)
            c = y["c"][j] * tab["nodes"][j]["c0"]
            on = jnp.where(branch[k] == 0, gt["x"] < jnp.where(ct["fold"], ct["x_a"], 1e30),
                           gt["x"] > ct["x_b"])
            return jnp.where(on, sign * (c - gt["c"]) / ct["c_ref"], 1.0)

        return value


def _stack(items, jnp, width=None):
    if items:
        return jnp.stack(items)
    return jnp.zeros((0, width) if width else 0)


def _unstack(batch, n, jax):
    """The ``n`` items of a batched pytree (leading axis n), as a tuple per leaf of the
    top level: (tables, contents) of a batch of (table, content) pairs."""
    return tuple(tuple(jax.tree_util.tree_map(lambda a: a[i], part) for i in range(n))
                 for part in batch)


def _one_peak(law):
    """SceneError unless the cap law ``law`` has at most one pressure peak: a cap's two
    branch tables hold one unstable interval."""
    peaks = law.features().peaks
    if len(peaks) > 1:
        raise SceneError(f"law '{law.name}' has {len(peaks)} pressure peaks; a cap of the "
                         "network engine (hybrid or inertial) takes a law with at most one "
                         "(one unstable interval)")


_CURVES: dict = {}


def _node_curve(laws):
    """:func:`~metacap_sim.levels.inverse_tables.node_curve` of the cap laws ``laws``, kept per
    set of laws (a model is built per run; the curve is NumPy work of about a second)."""
    key = tuple((law.name, law.coeffs.tobytes(), law.breaks.tobytes()) for law in laws)
    if key not in _CURVES:
        _CURVES[key] = node_curve(list(laws))
    return _CURVES[key]
