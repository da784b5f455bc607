"""Fast nodes as algebraic nodes (issue 20): a dead node's pressure from its mass balance, the
error of the reduction against an independent stiff solve (second order in the volume),
which nodes are reduced and what ``stats`` says."""

import numpy as np
import pytest
from scipy.optimize import brentq

from metacap_sim import load_scene
from metacap_sim.errors import SceneError
from metacap_sim.levels.fast_nodes import TAU_FRACTION, structural_reason
from metacap_sim.levels.network_model import NetworkModel
from metacap_sim.network.description import Edge, Network, Node
from metacap_sim.physics.flow import Tube
from metacap_sim.physics.species import air
from metacap_sim.solve.run import simulate_network
from metacap_sim.units import P_ATM

ML = 1e-6
GAS = air()
RT = GAS.gas_constant * GAS.temperature
LONG, SHORT = Tube(0.5, 0.3e-3), Tube(0.04, 2e-3)
TIMES = np.linspace(0.0, 20.0, 11)  # as tests/test_network_stiffness.py: one compiled program


def chain(dead):
    nodes = (Node("supply", 100 * ML, pressure=50e3), Node("dead", dead), Node("end", 5 * ML))
    edges = (Edge("long", "supply", "dead", LONG), Edge("short", "dead", "end", SHORT))
    return Network(nodes=nodes, edges=edges, name="chain", t1=20.0)


def radau(dead):
    """Gauge pressures [Pa] of the full chain at TIMES by scipy Radau (node masses)."""
    from scipy.integrate import solve_ivp

    volumes = np.array([100 * ML, dead, 5 * ML])
    m0 = (P_ATM + np.array([50e3, 0.0, 0.0])) * volumes / RT

    def rhs(t, m):
        p = m * m0 / volumes * RT
        q1, q2 = LONG.edge_flow(p[0], p[1], GAS, GAS), SHORT.edge_flow(p[1], p[2], GAS, GAS)
        return np.array([-q1, q1 - q2, q2]) / m0

    sol = solve_ivp(rhs, (0.0, 20.0), np.ones(3), method="Radau", t_eval=TIMES, rtol=1e-12,
                    atol=1e-12)
    assert sol.success
    return sol.y.T * m0 / volumes * RT - P_ATM


def test_a_dead_node_between_held_pressures_balances_its_edges_to_round_off():
    # both neighbours held: nothing moves, so the node stores nothing and q_long = q_short
    nodes = (Node("a", 1 * ML, pressure=50e3, held=True), Node("dead", 0.02 * ML),
             Node("b", 1 * ML, pressure=10e3, held=True))
    edges = (Edge("long", "a", "dead", LONG), Edge("short", "dead", "b", SHORT))
    res = simulate_network(Network(nodes=nodes, edges=edges, name="held", t1=1.0),
                           save_at=np.linspace(0.0, 1.0, 5))
    assert [r["node"] for r in res.stats["fast_nodes"]["reduced"]] == ["dead"]
    p = P_ATM + res.nodes["dead"]["p_gauge"]
    pa, pb = P_ATM + 50e3, P_ATM + 10e3

    def balance(x):
        return LONG.edge_flow(pa, x, GAS, GAS) - SHORT.edge_flow(x, pb, GAS, GAS)

    root = brentq(balance, pb, pa, xtol=1e-12, rtol=1e-15)
    assert np.max(np.abs(p - root)) < 1e-9 * root
    q = LONG.edge_flow(pa, root, GAS, GAS)
    assert np.max(np.abs(balance(p))) < 1e-12 * q
    assert np.max(np.abs(res.flows["long"]["q"] - res.flows["short"]["q"])) < 1e-12 * q
    assert res.nodes["dead"]["mass"][:, 0] == pytest.approx(p * 0.02 * ML / RT, rel=1e-14)


def test_the_reduction_error_falls_as_the_square_of_the_volume():
    # the first-order storage term leaves an error O((V_dead / V_end)^2): 100x per decade
    errors = []
    for dead in (0.02 * ML, 0.002 * ML):
        res = simulate_network(chain(dead), save_at=TIMES)
        fast = res.stats["fast_nodes"]
        assert res.solver == "tsit5" and [r["node"] for r in fast["reduced"]] == ["dead"]
        assert fast["reduced"][0]["time_constant_s"] < fast["threshold_s"] == pytest.approx(
            TAU_FRACTION * 2.0)
        assert "dead" in res.stats["solver_choice"]["reason"]
        idx = np.searchsorted(res.t, TIMES)
        p = np.stack([res.nodes[n]["p_gauge"][idx] for n in ("supply", "dead", "end")], 1)
        # t > 0: at t = 0 the full model's node starts at ambient, off its slow manifold
        errors.append(np.max(np.abs(p - radau(dead))[1:]) / 50e3)
    assert errors[0] < 1e-5
    assert 50 < errors[0] / errors[1] < 200


def test_which_nodes_are_reducible():
    scene = load_scene("untethered_channel")
    net = scene if isinstance(scene, Network) else Network.from_scene(scene)
    reasons = {n.name: structural_reason(net, j) for j, n in enumerate(net.nodes)}
    assert "cap" in reasons["valve_chamber"]
    assert "species" in reasons["body_channel"]  # CO2 from the canister mixes in
    with pytest.raises(SceneError, match="valve_chamber"):
        NetworkModel(net, reduced=(net.index("valve_chamber"),))
    held = Network(nodes=(Node("a", 1 * ML, held=True), Node("b", 1 * ML)),
                   edges=(Edge("t", "a", "b", SHORT),), name="held", t1=1.0)
    assert "held" in structural_reason(held, 0) and structural_reason(held, 1) is None
