"""Stiff networks run with no solver option (issue 20): the time constants of the Jacobian,
the solver ``auto`` picks from them, a dead node's chain against scipy Radau (the node
algebraic), and the untethered robot with its body channel as its own node."""

import json

import numpy as np
import pytest

from metacap_sim import load_scene
from metacap_sim._jax import jax_module
from metacap_sim.physics.flow import Tube
from metacap_sim.network.description import Edge, Network, Node
from metacap_sim.solve.run import simulate_network
from metacap_sim.levels.network_model import NetworkModel
from metacap_sim.solve.stiffness import choose_solver, jacobian_function, time_constants
from metacap_sim.physics.species import air
from metacap_sim.units import P_ATM

ML = 1e-6
GAS = air()
RT = GAS.gas_constant * GAS.temperature
# two equal rigid nodes behind a friction-law tube: Poiseuille exactly below Re 2300
PAIR_TUBE = Tube(0.1, 0.5e-3, balance="friction")


def pair(volume, dp=1e3, t1=2.0):
    nodes = (Node("a", 10 * ML, pressure=dp), Node("b", volume))
    return Network(nodes=nodes, edges=(Edge("tube", "a", "b", PAIR_TUBE),), name="pair", t1=t1)


def pair_time_constant(va, vb, p_a, p_b):
    """1 / |lambda| [s] of dp/dt = -+ k R T (p_a^2 - p_b^2) / V, q = k (p_a^2 - p_b^2),
    k = pi D^4 / (256 mu L R T): the Jacobian's one non-zero eigenvalue is
    -2 k R T (p_a / V_a + p_b / V_b)."""
    k = np.pi * PAIR_TUBE.diameter ** 4 / (256 * GAS.viscosity * PAIR_TUBE.length * RT)
    return 1.0 / (2 * k * RT * (p_a / va + p_b / vb))


def start_jacobian(net):
    jax = jax_module()
    mdl = NetworkModel(net)
    prm = net.parameters()
    tab = jax.jit(mdl.setup)(prm)
    y0 = mdl.initial_state(prm, tab)
    return jax.jit(jacobian_function(mdl))(prm, tab, 0.0, y0, np.zeros(0, np.int64),
                                           np.zeros(0))


def test_jacobian_time_constant_is_the_analytic_one_and_sets_the_choice():
    p_a = P_ATM + 1e3
    for vb in (10 * ML, 1e-3 * ML):  # the second node: equal, then a 1000x smaller dead node
        jac = start_jacobian(pair(vb))
        tau_min, _ = time_constants(jac)
        assert tau_min == pytest.approx(pair_time_constant(10 * ML, vb, p_a, P_ATM), rel=1e-9)
        solver, choice = choose_solver(jac, 2.0, 4096)
        # an explicit solver needs t1 / (3.3 tau) steps: 36 for 10 mL, 6e4 for 1 uL
        assert solver == ("tsit5" if vb == 10 * ML else "kvaerno5")
        assert choice["explicit_steps"] == pytest.approx(2.0 / (3.3 * tau_min), rel=1e-12)


def test_a_non_stiff_pair_keeps_tsit5_and_decays_as_the_closed_form():
    # equal volumes: p_a + p_b stays, so d(p_a - p_b)/dt = -(p_a - p_b) / tau, exactly
    res = simulate_network(pair(10 * ML, dp=1e3), save_at=np.linspace(0, 2.0, 17))
    choice = res.stats["solver_choice"]
    assert res.solver == "tsit5" and choice["solver"] == "tsit5" and choice["changes"] == []
    tau = pair_time_constant(10 * ML, 10 * ML, P_ATM + 500.0, P_ATM + 500.0)
    assert choice["fastest_time_constant_s"] == pytest.approx(tau, rel=1e-9)
    drop = res.nodes["a"]["p_gauge"] - res.nodes["b"]["p_gauge"]
    # to the solve's tolerance (rtol 1e-8 of the absolute pressures: 1e-3 Pa)
    assert np.max(np.abs(drop - 1e3 * np.exp(-res.t / tau))) < 1e-2


# the chain of issue 20: 100 mL at 50 kPa -> 0.5 m x 0.3 mm -> 0.02 mL -> 40 mm x 2 mm -> 5 mL
LONG, SHORT = Tube(0.5, 0.3e-3), Tube(0.04, 2e-3)
CHAIN_VOLUMES = np.array([100 * ML, 0.02 * ML, 5 * ML])
CHAIN_TIMES = np.linspace(0.0, 20.0, 11)


def chain_reference():
    """Gauge pressures [Pa] at CHAIN_TIMES by scipy Radau on the node masses (the tube law
    in NumPy, the Jacobian by finite differences): an independent stiff solve."""
    from scipy.integrate import solve_ivp

    m0 = (P_ATM + np.array([50e3, 0.0, 0.0])) * CHAIN_VOLUMES / RT

    def rhs(t, m):
        p = m * m0 / CHAIN_VOLUMES * RT
        q1 = LONG.edge_flow(p[0], p[1], GAS, GAS)
        q2 = SHORT.edge_flow(p[1], p[2], GAS, GAS)
        return np.array([-q1, q1 - q2, q2]) / m0

    sol = solve_ivp(rhs, (0.0, 20.0), np.ones(3), method="Radau", t_eval=CHAIN_TIMES,
                    rtol=1e-12, atol=1e-12)
    assert sol.success
    return sol.y.T * m0 / CHAIN_VOLUMES * RT - P_ATM


def test_the_dead_node_chain_runs_with_no_solver_option_and_matches_radau():
    # the 0.02 mL node (tau 0.37 us, 4e-3 of the end's content) runs as an algebraic node
    # (levels.fast_nodes): the rest is not stiff, so auto keeps Tsit5
    nodes = (Node("supply", 100 * ML, pressure=50e3), Node("dead", 0.02 * ML),
             Node("end", 5 * ML))
    edges = (Edge("long", "supply", "dead", LONG), Edge("short", "dead", "end", SHORT))
    res = simulate_network(Network(nodes=nodes, edges=edges, name="chain", t1=20.0),
                           save_at=CHAIN_TIMES)
    choice, fast = res.stats["solver_choice"], res.stats["fast_nodes"]
    assert res.solver == "tsit5" and choice["explicit_steps"] < 4096
    assert [r["node"] for r in fast["reduced"]] == ["dead"]
    assert fast["reduced"][0]["time_constant_s"] < 1e-6
    idx = np.searchsorted(res.t, CHAIN_TIMES)
    p = np.stack([res.nodes[n]["p_gauge"][idx] for n in ("supply", "dead", "end")], axis=1)
    # after t = 0 (the full model's node starts at ambient, off its slow manifold)
    assert np.max(np.abs(p - chain_reference())[1:]) < 1e-5 * 50e3
    # the node's reported mass p V / (R T) keeps the total to the reduction's order,
    # (V_dead / V_end) x its own content: 4e-3 x 2e-4
    mass = sum(res.nodes[n]["mass"].sum(axis=1) for n in ("supply", "dead", "end"))
    assert np.max(np.abs(mass / mass[0] - 1)) < 1e-6


def test_untethered_with_its_body_channel_runs_under_auto():
    scene = load_scene("untethered_channel")
    res = simulate_network(scene)
    assert res.t[-1] == scene.t1 == 4.0
    assert res.stats["solver_choice"]["solver"] == "kvaerno5"
    # its 0.5 mL channel carries the canister's CO2: kept in the state (levels.fast_nodes)
    kept = {r["node"]: r["reason"] for r in res.stats["fast_nodes"]["kept"]}
    assert res.stats["fast_nodes"]["reduced"] == [] and "species" in kept["body_channel"]
    tight = simulate_network(scene, solver="kvaerno5", rtol=1e-9, atol=1e-11)  # no compile

    def snaps(r):
        return [(e["kind"], e["t_s"]) for e in r.events if e["kind"].startswith("snap")]

    assert [k for k, _ in snaps(res)] == [k for k, _ in snaps(tight)] == [
        "snap", "snap_back", "snap"]
    for (_, a), (_, b) in zip(snaps(res), snaps(tight)):
        assert a == pytest.approx(b, abs=1e-5)


def test_a_borderline_estimate_tries_tsit5_and_hands_over_to_kvaerno5():
    # a 5 uL node: the start's time constant asks ~1.2e4 explicit steps over 2 s, three step
    # budgets: Tsit5 on trial. The tube's flow keeps that time constant (the pair relaxes
    # at it to the end), so Tsit5 does run out of steps, and the segment is solved again
    # with Kvaerno5 from the same start: the run is the Kvaerno5 run, number for number
    net = pair(5e-3 * ML)
    res = simulate_network(net, reduce_fast_nodes=False)
    choice = res.stats["solver_choice"]
    assert choice["solver"] == "tsit5" and choice["trial"]
    assert 4096 < choice["explicit_steps"] < 10 * 4096
    assert res.solver == "tsit5+kvaerno5"
    assert [c["solver"] for c in choice["changes"]] == ["kvaerno5"]
    assert "ran out of its 4096 steps" in choice["changes"][0]["reason"]
    json.dumps(choice)  # the stats stay JSON (--json prints them)
    direct = simulate_network(net, solver="kvaerno5", reduce_fast_nodes=False)
    assert res.t == pytest.approx(direct.t, rel=1e-12)
    for node in ("a", "b"):
        assert res.nodes[node]["p_gauge"] == pytest.approx(direct.nodes[node]["p_gauge"],
                                                           rel=1e-12, abs=1e-9)
    # a sweep with one lane on trial that fails and one clearly explicit: the failed lane
    # alone is solved again, and each lane is its single run's
    from metacap_sim.solve.run import sweep_network

    lanes = sweep_network([pair(10 * ML), net], reduce_fast_nodes=False)
    singles = [simulate_network(pair(10 * ML), reduce_fast_nodes=False), res]
    for lane, single in zip(lanes, singles):
        end = single.nodes["b"]["p_gauge"][-1]
        assert lane.nodes["b"]["p_gauge"][-1] == pytest.approx(end, rel=1e-7, abs=1e-6)
    assert lanes[1].stats["solver_choice"]["changes"][0]["solver"] == "kvaerno5"


def test_swimmer_channel_wide_bores_run_tsit5_on_trial():
    # 1.74-1.97 mm bores: the start's estimate (4.7e3-7.8e3 explicit steps) lies just above
    # the budget, where Kvaerno5 was taken before; Tsit5 runs them within it
    from metacap_sim import simulate

    scene = load_scene("swimmer_channel").with_parameter("channel.diameter", 1.97e-3)
    res = simulate(scene)
    choice = res.stats["solver_choice"]
    assert res.solver == "tsit5" and choice["trial"] and choice["explicit_steps"] > 4096
    assert res.stats["steps"] < 4096
    tight = simulate(scene, solver="kvaerno5", rtol=1e-10, atol=1e-12)
    assert res.snap_times[0] == pytest.approx(tight.snap_times[0], rel=1e-6)
