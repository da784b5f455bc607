"""Results of a network run: time series per node, element, edge and source (SI), events."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..result_table import TableResult
from .events import inertial_snaps
from ..levels.inverse_tables import hermite


@dataclass
class NetworkResult(TableResult):
    """``t`` [s]; ``nodes[NAME]``: ``p_gauge`` [Pa], ``temperature`` [K], ``volume`` [m^3],
    ``mass`` [kg] per species (columns in ``species`` order); ``elements[NAME]``: ``dv``
    [m^3] of each cap and actuator (inertial caps also ``rate`` [m^3/s], ``accel``
    [m^3/s^2], ``work_gas`` and ``work_dissipated`` [J]); ``flows[NAME]``: ``q`` [kg/s] of
    each edge (a -> b) and source (into its node), and ``delivered`` [kg] of each source;
    ``events`` (a snap's also ``gas_mass_kg``, its node's gas); ``stats``."""

    scene: str
    model: str
    solver: str
    t1: float
    t: np.ndarray
    nodes: dict
    elements: dict
    flows: dict
    events: list
    stats: dict
    species: tuple
    element_nodes: dict
    at_t1: dict  # the state at t1 (``final``), whether or not t1 is an output time
    gates: np.ndarray | None = None  # (points, gated edges) open (1) / shut (0)
    folds: dict | None = None  # the first cap's stability limits (and landings) [m^3]

    @classmethod
    def from_pieces(cls, net, mdl, fns, prm, tab, pieces, events, solver, t1, step_pieces,
                    stats, end):
        """Observables of the saved points of every segment, in one jitted pass;
        ``step_pieces``: the solver's steps when the output is on the user's times (the
        inertial snaps are found on them); ``end``: the piece of the one state at t1."""
        start = time.perf_counter()
        ts, ys, ob = _observed(fns, prm, tab, pieces + [end])
        gates = np.concatenate([np.broadcast_to(p[3], (p[0].size, p[3].size))
                                for p in pieces])
        folds = None
        if mdl.caps:
            folds = {f"{key}_m3": float(tab["caps"][0][key]) for key in
                     ("x_a", "x_b", "landing_up", "landing_down") if key in tab["caps"][0]}
        p0 = prm["p0"]
        nodes = {node.name: {"p_gauge": ob["p"][:, j] - p0, "temperature": ob["temperature"][:, j],
                             "volume": ob["volume"][:, j], "mass": ob["masses"][:, j, :]}
                 for j, node in enumerate(net.nodes)}
        elements, element_nodes = {}, {}
        for k, (j, name, _) in enumerate(mdl.caps):
            elements[name] = {"dv": ob["x"][:, k],
                              "kind": "actuator" if name in mdl.snapping_actuators else "cap"}
            element_nodes[name] = net.nodes[j].name
        for j, node in enumerate(net.nodes):
            for name, _ in mdl.actuators[j]:
                table = mdl.act_tables[name]
                pg = nodes[node.name]["p_gauge"]
                elements[name] = {"dv": np.where(pg > 0, hermite(table, pg, np), 0.0),
                                 "kind": "actuator"}
                element_nodes[name] = node.name
        # the last row is the state at t1 (``final``); the series are the rows before it
        final = {"t_s": float(t1),
                 "nodes": {name: {"p_gauge_pa": float(n["p_gauge"][-1]),
                                  "temperature_k": float(n["temperature"][-1]),
                                  "mass_kg": {s: float(n["mass"][-1, i])
                                              for i, s in enumerate(mdl.species)}}
                           for name, n in nodes.items()},
                 "elements": {name: {"dv_m3": float(e["dv"][-1])}
                              for name, e in elements.items()}}
        n = ts.size - 1
        ts, ys, ob = ts[:n], {k: v[:n] for k, v in ys.items()}, {k: v[:n] for k, v in ob.items()}
        nodes = {name: {k: v[:n] for k, v in node.items()} for name, node in nodes.items()}
        for e in elements.values():
            e["dv"] = e["dv"][:n]
        if mdl.level == "inertial":  # the caps' rates and accelerations at the points
            for k, (_, name, _) in enumerate(mdl.caps):
                w_ref = float(tab["caps"][k]["w_ref"])
                elements[name].update(rate=ob["v"][:, k], accel=ob["a"][:, k],
                                      work_gas=ys["w"][:, k, 0] * w_ref,
                                      work_dissipated=ys["w"][:, k, 1] * w_ref)
        flows = {}
        for e, edge in enumerate(net.edges):
            flows[edge.name] = {"q": ob["q_edges"][:, e]}
        for s, feed in enumerate(net.sources):
            j = net.index(feed.node)
            flows[feed.name] = {"q": ob["q_feeds"][:, s],
                                "delivered": ys["d"][:, s] * float(tab["nodes"][j]["m0"])}
        if mdl.level == "inertial":
            t_st, _, ob_st = _observed(fns, prm, tab, step_pieces) if step_pieces else (ts, ys,
                                                                                         ob)
            for k, (j, name, law) in enumerate(mdl.caps):
                ct = tab["caps"][k]
                if bool(ct["fold"]):
                    steps = {"t": t_st, "x": ob_st["x"][:, k], "v": ob_st["v"][:, k],
                             "a": ob_st["a"][:, k], "x_eq": ob_st["x_eq"][:, k],
                             "x_eq_rate": ob_st["x_eq_rate"][:, k],
                             "p": ob_st["p"][:, j] - p0}
                    fold = {key: float(ct[key]) for key in ("x_a", "x_b", "landing_up",
                                                             "landing_down")}
                    events += inertial_snaps(steps, fold, name, net.nodes[j].name)
            events.sort(key=lambda e: e["t_s"])
        for ev in (e for e in events if "p_pa" not in e):
            i = int(np.searchsorted(ts, ev["t_s"], side="left"))
            node = nodes[ev["node"]]
            ev["p_pa"] = float(node["p_gauge"][min(i, n - 1)])
            if ev["kind"].startswith("snap"):
                ev["p_after_pa"] = float(node["p_gauge"][min(i + 1, n - 1)])
        for ev in (e for e in events if e["kind"].startswith("snap")):  # the mass is
            # continuous through a snap: the node's at the snap time
            ev["gas_mass_kg"] = float(np.interp(ev["t_s"], ts,
                                                nodes[ev["node"]]["mass"].sum(axis=1)))
        stats = {**stats, "observe_s": time.perf_counter() - start, "points": n}
        tube_warnings = _tube_warnings(net, ts, nodes, flows, p0)
        if tube_warnings:
            stats["warnings"] = tube_warnings
        for k, (j, name, law) in enumerate(mdl.caps):
            x = elements[name]["dv"]
            pad_x = 1e-9 * law.dv_max
            bad = (x < -pad_x) | (x > law.dv_max + pad_x) | ~np.isfinite(x)
            if bad.any():
                from ..errors import SolverError

                i = int(np.flatnonzero(bad)[0])
                raise SolverError(f"network '{net.name}': at t = {ts[i]:.6g} s the cap '{name}' "
                                  f"volume {x[i] * 1e6:.6g} mL leaves the table of law "
                                  f"'{law.name}' [0, {law.dv_max * 1e6:.6g}] mL; extend the "
                                  "law or change the scene")
        return cls(scene=net.name, model=mdl.level, solver=solver, t1=t1, t=ts, nodes=nodes,
                   elements=elements, flows=flows, events=events, stats=stats,
                   species=tuple(mdl.species), element_nodes=element_nodes, at_t1=final,
                   gates=gates, folds=folds)

    # ------------------------------------------------------------------ outputs
    def series_of(self, name):
        """The time series of the node, element or flow ``name`` (dict of arrays, SI)."""
        for group in (self.nodes, self.elements, self.flows):
            if name in group:
                return group[name]
        raise KeyError(name)

    def final(self):
        """The state at t1 (also when t1 is not one of the output times): per node gauge
        pressure, temperature and species masses, per element its volume change (SI); a
        one-chamber network also keeps the top-level keys of the one-chamber result."""
        out = {"t_s": self.at_t1["t_s"],
               "nodes": {k: dict(v) for k, v in self.at_t1["nodes"].items()},
               "elements": {k: dict(v) for k, v in self.at_t1["elements"].items()}}
        if len(self.nodes) == 1:
            (node,) = out["nodes"].values()
            caps = [k for k, e in self.elements.items() if e["kind"] == "cap"]
            acts = [k for k, e in self.elements.items() if e["kind"] == "actuator"]
            out.update(p_gauge_pa=node["p_gauge_pa"], temperature_k=node["temperature_k"],
                       gas_mass_kg=sum(node["mass_kg"].values()))
            if caps:
                out["cap_dv_m3"] = out["elements"][caps[0]]["dv_m3"]
            out["actuator_dv_m3"] = sum(out["elements"][a]["dv_m3"] for a in acts)
        return out

    @property
    def device_names(self):
        """The flow devices of a one-chamber network: its sources, then its edges (vents)."""
        return tuple(name for name, f in self.flows.items() if "delivered" in f) + tuple(
            name for name, f in self.flows.items() if "delivered" not in f)

    @property
    def series(self):
        """The time series of a one-chamber network (one node, as
        :meth:`Network.from_scene` builds it) under the one-chamber keys (SI): ``t``,
        ``p_gauge``, ``cap_dv``, ``cap_rate`` and ``cap_accel`` (the inertial cap's; 0 for a
        quasi-static one), ``actuator_dv`` (the sum), ``gas_mass`` (every species),
        ``temperature``, ``volume``, ``work_gas`` and ``work_dissipated`` (the inertial
        cap's works [J], see :meth:`NetworkModel.cap_motion`), ``flows`` and ``delivered``
        (points, devices) into the
        chamber in :attr:`device_names` order (a vent's delivered mass by the mass balance
        m(t) - m(0) = sum of the deliveries, so for one vent at most), ``gates`` (points,
        gated vents)."""
        from ..errors import SceneError

        if len(self.nodes) != 1:
            raise SceneError(f"series: '{self.scene}' has {len(self.nodes)} chambers; the "
                             "one-chamber series need one (see nodes, elements, flows)")
        (node,) = self.nodes.values()
        zeros = np.zeros(self.t.size)
        caps = [e for e in self.elements.values() if e["kind"] == "cap"]
        acts = [e["dv"] for e in self.elements.values() if e["kind"] == "actuator"]
        mass = node["mass"].sum(axis=1)
        sources = [f for f in self.flows.values() if "delivered" in f]
        vents = [f for f in self.flows.values() if "delivered" not in f]
        if len(vents) > 1:
            raise SceneError(f"series: '{self.scene}' has {len(vents)} vents; the delivered "
                             "mass of each follows from the mass balance for one vent only")
        delivered = [f["delivered"] for f in sources]
        delivered += [mass - mass[0] - sum(delivered, zeros)] if vents else []
        flows = [f["q"] for f in sources] + [-f["q"] for f in vents]
        out = {"t": self.t, "p_gauge": node["p_gauge"], "temperature": node["temperature"],
               "volume": node["volume"], "gas_mass": mass,
               "cap_dv": caps[0]["dv"] if caps else zeros,
               "cap_rate": caps[0].get("rate", zeros) if caps else zeros,
               "cap_accel": caps[0].get("accel", zeros) if caps else zeros,
               "actuator_dv": sum(acts, zeros),
               "flows": np.stack(flows, axis=1) if flows else np.zeros((self.t.size, 0)),
               "delivered": (np.stack(delivered, axis=1) if delivered
                             else np.zeros((self.t.size, 0)))}
        if caps and "work_gas" in caps[0]:
            out.update(work_gas=caps[0]["work_gas"], work_dissipated=caps[0]["work_dissipated"])
        if self.gates is not None and self.gates.shape[1]:
            out["gates"] = self.gates
        return out

    def to_dict(self):
        """The JSON of ``metacap-sim simulate --json`` for a network (SI)."""
        return {"scene": self.scene, "model": self.model, "solver": self.solver,
                "t1_s": self.t1, "stats": self.stats, "events": self.events,
                "final": self.final()}

    def columns(self):
        """(header, array) pairs, each header ``NAME.quantity_unit`` (SI)."""
        cols = [("t_s", self.t)]
        for name, n in self.nodes.items():
            cols += [(f"{name}.p_gauge_pa", n["p_gauge"]), (f"{name}.temperature_k",
                                                            n["temperature"])]
            cols += [(f"{name}.mass_{s}_kg", n["mass"][:, k]) for k, s in enumerate(self.species)]
        cols += [(f"{name}.dv_m3", e["dv"]) for name, e in self.elements.items()]
        for name, f in self.flows.items():
            cols.append((f"{name}.q_kg_s", f["q"]))
            if "delivered" in f:
                cols.append((f"{name}.delivered_kg", f["delivered"]))
        return cols

    @property
    def snap_times(self):
        return [e["t_s"] for e in self.events if e["kind"].startswith("snap")]

    def plot(self, path):
        """Node pressures and element volumes against time, events marked."""
        import matplotlib.pyplot as plt

        fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        for name, n in self.nodes.items():
            top.plot(self.t, n["p_gauge"] / 1e3, label=name)
        for name, e in self.elements.items():
            bottom.plot(self.t, e["dv"] * 1e6, label=name)
        kinds = ", ".join(dict.fromkeys(str(ev.get("kind", "event")) for ev in self.events))
        for k, ev in enumerate(self.events):
            for ax in (top, bottom):  # one legend entry for all the event lines
                ax.axvline(ev["t_s"], color="0.6", lw=0.8, ls="--",
                           label=f"events ({kinds})" if k == 0 and ax is top else None)
        top.set_ylabel("gauge pressure [kPa]")
        bottom.set_ylabel("volume change [mL]")
        bottom.set_xlabel("time [s]")
        top.legend(fontsize=9), bottom.legend(fontsize=9)
        top.set_title(f"{self.scene} ({self.model})")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)


def _tube_warnings(net, ts, nodes, flows, p0):
    """One line per tube edge whose law a run's saved points leave (:meth:`Tube.validity`:
    a choked exit, Re beyond Blasius' range, or the friction-only law's acceleration term),
    naming the tube and the time; each is also issued as a :class:`MetacapWarning` (the CLI
    prints it as one line). Each side's gas is its node's mixture at its temperature; ambient
    is air at p0 and 293.15 K."""
    import warnings

    from ..errors import MetacapWarning
    from ..physics.flow import Tube
    from ..physics.species import air, mixture
    from ..network.description import AMBIENT

    def side(name):
        if name == AMBIENT:
            return np.full(ts.shape, float(p0)), air()
        node = nodes[name]
        masses = node["mass"]
        return p0 + node["p_gauge"], mixture(masses / masses.sum(axis=1, keepdims=True),
                                             node["temperature"])

    lines = []
    for edge in net.edges:
        if not isinstance(edge.device, Tube) or ts.size == 0:
            continue
        (p_a, gas_a), (p_b, gas_b) = side(edge.a), side(edge.b)
        hit = edge.device.validity(ts, p_a, p_b, flows[edge.name]["q"], gas_a, gas_b,
                                   name=edge.name)
        if hit is not None:
            lines.append(hit[1])
            warnings.warn(hit[1], MetacapWarning, stacklevel=2)
    return lines


def _observed(fns, prm, tab, pieces):
    """(t, states, observables) of the joined pieces, observed in one jitted pass; the
    points are padded to a power of four (>= 64), so that few shapes are compiled."""
    ts = np.concatenate([p[0] for p in pieces])
    ys = {k: np.concatenate([p[1][k] for p in pieces]) for k in pieces[0][1]}
    branch = np.concatenate([np.broadcast_to(p[2], (p[0].size, p[2].size)) for p in pieces])
    gate = np.concatenate([np.broadcast_to(p[3], (p[0].size, p[3].size)) for p in pieces])
    n = ts.size
    size = 1 << max(6, 2 * (((n - 1).bit_length() + 1) // 2))

    def pad(a):
        return np.concatenate([a, np.repeat(a[-1:], size - n, axis=0)]) if size > n else a

    ob = fns.observe(prm, tab, pad(ts), {k: pad(v) for k, v in ys.items()}, pad(branch),
                     pad(gate))
    return ts, ys, {k: np.asarray(v)[:n] for k, v in ob.items()}
