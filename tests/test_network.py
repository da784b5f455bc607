"""Physics of the network engine (metacap_sim.network): closed forms, conservation, limits.

Every JAX compile costs seconds, so the tests share a few network structures (module-scoped
fixtures), each holding several independent sub-systems:

- ``bench``: no sources. Two rigid chambers joined by a laminar tube (closed form of the
  equalisation), a rigid chamber venting choked to ambient (exponential decay), and two
  check valves (one pointing into its chamber, one out of it).
- ``fed``: constant mass flows into an isothermal and an adiabatic rigid chamber (closed forms
  of the open-system energy balance), a 0.05 g CO2 pulse into a 100 mL chamber of air, and a
  CO2 injection into a closed pair of chambers joined by a tube (species conservation).
- the shipped one-chamber scenes ``gripper_90mL`` and ``valve`` (against the one-chamber
  hybrid and quasi-static engines) and the network scene ``swimmer_channel``.
"""

import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from metacap_sim.errors import SceneError
from metacap_sim.physics.flow import CheckValve, ConstantMassFlow, Orifice, Tube
from metacap_sim.network.description import AMBIENT, Edge, Feed, Network, Node
from metacap_sim.solve.run import simulate_network
from metacap_sim.solve import run as network_solve
from metacap_sim.network.scene_file import load_scene, scene_from_dict
from metacap_sim.physics.species import species_arrays
from metacap_sim.units import GAMMA_AIR, P_ATM, R_AIR, R_CO2, RHO_ISO8778, T_REF
from metacap_sim.physics.waveform import Waveform

RT = R_AIR * T_REF
MU_AIR = float(species_arrays()[3][0])
TIGHT = {"rtol": 1e-10, "atol": 1e-12}


def rel(value, rel, abs=0.0):
    """pytest.approx without its default absolute tolerance of 1e-12."""
    return pytest.approx(value, rel=rel, abs=abs)


def rel_err(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def first_index(t, times):
    """Index of the first saved point at each requested time (t is sorted)."""
    idx = np.searchsorted(t, times, side="left")
    assert np.array_equal(t[idx], times), "a requested output time is missing"
    return idx


# ============================================================================ bench network
# tube pair: laminar (Re < 4, where the laminar/turbulent blend departs < 1e-9 from Poiseuille)
VA, VB, PA = 0.1e-6, 0.05e-6, 30e3
# (the friction balance: the closed form below is Poiseuille's without the acceleration term
# ln(p1/p2) of the default Fanno balance, which moves these pressures by 1e-7)
TUBE = Tube(length=1.0, diameter=0.1e-3, balance="friction")
# choked vent: tau = V / (C rho0 R T) ~ 1.0 s; choked while P0/p <= b, i.e. t < 1.09 s
V_VENT, P_VENT = 100e-6, 500e3
NOZZLE = Orifice(conductance=1e-9, b=0.5)
# check valves
V_CV, P_CV, CRACK = 50e-6, 50e3, 10e3
BENCH_T1 = 40.0
BENCH_TIMES = np.r_[np.linspace(0.0, 1.0, 11), 2.0, 4.0, 8.0, 12.0, 16.0, 20.0, 30.0, 40.0]


def bench_network():
    nodes = (Node("a", VA, pressure=PA), Node("b", VB),
             Node("vent", V_VENT, pressure=P_VENT),
             Node("cv_in", V_CV, pressure=P_CV), Node("cv_out", V_CV, pressure=P_CV))
    edges = (Edge("tube", "a", "b", TUBE),
             Edge("nozzle", "vent", AMBIENT, NOZZLE),
             Edge("cv_into", AMBIENT, "cv_in",
                  CheckValve(cracking_pressure=CRACK, conductance=1e-9)),
             Edge("cv_outof", "cv_out", AMBIENT,
                  CheckValve(cracking_pressure=CRACK, conductance=1e-9)))
    return Network(nodes=nodes, edges=edges, name="bench", t1=BENCH_T1)


@pytest.fixture(scope="module")
def bench():
    net = bench_network()
    return net, simulate_network(net, save_at=BENCH_TIMES, **TIGHT)


def tube_pair_closed_form(t):
    """Absolute pressures (p1, p2) of two rigid isothermal chambers joined by a Poiseuille
    tube, q = k (p1^2 - p2^2), k = pi D^4 / (256 mu L R T).

    With S = p1 V1 + p2 V2 conserved, pf = S/(V1 + V2) and d = p1 - p2:
    p1 + p2 = 2 pf + c d, c = (V2 - V1)/(V1 + V2), so d' = -a d (2 pf + c d) with
    a = R T k (1/V1 + 1/V2): a Bernoulli equation, 1/d = (1/d0 + b/al) e^(al t) - b/al with
    al = 2 a pf, b = a c."""
    p1, p2 = P_ATM + PA, P_ATM
    pf = (p1 * VA + p2 * VB) / (VA + VB)
    a = math.pi * TUBE.diameter**4 * (1 / VA + 1 / VB) / (256 * MU_AIR * TUBE.length)
    al, b = 2 * a * pf, a * (VB - VA) / (VA + VB)
    d = 1.0 / ((1.0 / (p1 - p2) + b / al) * np.exp(al * np.asarray(t)) - b / al)
    return pf + d * VB / (VA + VB), pf - d * VA / (VA + VB), pf


def poiseuille(p1, p2, temperature=T_REF):
    return (math.pi * TUBE.diameter**4 * (p1**2 - p2**2)
            / (256 * MU_AIR * TUBE.length * R_AIR * temperature))


def test_tube_closed_form_is_the_two_line_ode():
    """The reference itself: the closed form against solve_ivp of V1 p1' = -R T q,
    V2 p2' = R T q at rtol 1e-12 (no JAX)."""
    from scipy.integrate import solve_ivp

    def rhs(t, p):
        q = poiseuille(p[0], p[1])
        return [-RT * q / VA, RT * q / VB]

    sol = solve_ivp(rhs, (0, BENCH_T1), [P_ATM + PA, P_ATM], t_eval=BENCH_TIMES, method="DOP853",
                    rtol=1e-13, atol=1e-9)
    p1, p2, _ = tube_pair_closed_form(BENCH_TIMES)
    assert sol.y[0] == rel(p1, 1e-11) and sol.y[1] == rel(p2, 1e-11)


def test_two_chambers_equalise_through_a_laminar_tube(bench):
    _, res = bench
    i = first_index(res.t, BENCH_TIMES)
    p1 = res.nodes["a"]["p_gauge"][i] + P_ATM
    p2 = res.nodes["b"]["p_gauge"][i] + P_ATM
    ref1, ref2, pf = tube_pair_closed_form(BENCH_TIMES)
    assert p1 == rel(ref1, 1e-7) and p2 == rel(ref2, 1e-7)
    # the pressure difference itself, not only the absolute pressures
    d0 = PA
    assert np.max(np.abs((p1 - p2) - (ref1 - ref2))) < 1e-6 * d0
    # the tube stays laminar: Re = 4 q / (pi D mu) < 4 throughout
    q = res.flows["tube"]["q"]
    assert np.max(4 * np.abs(q) / (math.pi * TUBE.diameter * MU_AIR)) < 4.0
    # the end state: both at (p1 V1 + p2 V2)/(V1 + V2) (e^-19.5 of the difference left)
    assert p1[-1] == rel(pf, 1e-8) and p2[-1] == rel(pf, 1e-8)
    # the gas moved from a to b and its total mass stayed
    m = res.nodes["a"]["mass"][:, 0] + res.nodes["b"]["mass"][:, 0]
    assert m == rel(np.full_like(m, m[0]), 1e-12)
    assert res.nodes["a"]["mass"][:, 1].max() == 0.0  # no CO2 anywhere


def test_tube_flow_is_poiseuille_at_the_network_pressures(bench):
    """q of the edge at the saved pressure pairs (the first: exactly 30 kPa and 0 gauge) equals
    pi D^4 (p1^2 - p2^2) / (256 mu L R T)."""
    _, res = bench
    p1 = res.nodes["a"]["p_gauge"] + P_ATM
    p2 = res.nodes["b"]["p_gauge"] + P_ATM
    q = res.flows["tube"]["q"]
    assert q[0] == rel(poiseuille(P_ATM + PA, P_ATM), 1e-9)
    big = np.abs(p1 - p2) > 1.0  # skip the equalised tail (a difference of round-offs)
    assert q[big] == rel(poiseuille(p1[big], p2[big]), 1e-8)


def test_choked_vent_decays_exponentially(bench):
    """While P0/p <= b the vent passes q = C p rho0 sqrt(T0/T): p(t) = p(0) exp(-t/tau),
    tau = V / (C rho0 sqrt(T0/T) R T)."""
    _, res = bench
    tau = V_VENT / (NOZZLE.conductance * RHO_ISO8778 * RT)
    times = BENCH_TIMES[BENCH_TIMES <= 1.0]
    p_ref = (P_ATM + P_VENT) * np.exp(-times / tau)
    assert np.all(P_ATM / p_ref <= NOZZLE.b)  # all choked
    i = first_index(res.t, times)
    p = res.nodes["vent"]["p_gauge"][i] + P_ATM
    assert p == rel(p_ref, 1e-7)
    assert res.flows["nozzle"]["q"][i] == rel(NOZZLE.conductance * p_ref * RHO_ISO8778, 1e-7)
    # and it ends at ambient
    assert abs(res.nodes["vent"]["p_gauge"][-1]) < 1e-3


def test_check_valves_pass_one_way_down_to_the_cracking_pressure(bench):
    _, res = bench
    # pointing into the chamber: nothing leaves, the pressure stays exactly
    assert np.all(res.flows["cv_into"]["q"] == 0.0)
    assert res.nodes["cv_in"]["p_gauge"] == rel(np.full(res.t.size, P_CV), 1e-13)
    # pointing out: it empties down to the cracking pressure, never below
    p = res.nodes["cv_out"]["p_gauge"]
    assert np.all(np.diff(p) <= 1e-9 * P_CV)
    assert np.all(res.flows["cv_outof"]["q"] >= 0.0)
    assert p.min() >= CRACK * (1 - 1e-9)
    assert p[-1] == rel(CRACK, 1e-7)
    assert p[first_index(res.t, [1.0])[0]] < 0.5 * P_CV  # it did empty, in about a second


# ============================================================================ fed network
Q_FILL = 2e-6          # kg/s into the isothermal and the adiabatic chamber
V_FILL = 100e-6
M_PULSE, V_BOX = 0.05e-3, 100e-6     # 0.05 g of CO2 into 100 mL of air, in 1 s
Q_INJECT, VA5, VB5 = 2e-5, 50e-6, 30e-6
FED_T1 = 3.0
FED_TIMES = np.linspace(0.0, FED_T1, 13)


def fed_network(fill_species="air"):
    nodes = (Node("iso", V_FILL), Node("adia", V_FILL, gas="adiabatic"), Node("box", V_BOX),
             Node("a", VA5), Node("b", VB5))
    sources = (Feed("fill_iso", "iso", ConstantMassFlow(Q_FILL, species=fill_species)),
               Feed("fill_adia", "adia", ConstantMassFlow(Q_FILL, temperature=T_REF)),
               # square: on for 1 s of its 4 s period, so one pulse before t1 = 3 s
               Feed("co2_pulse", "box", ConstantMassFlow(
                   M_PULSE / 1.0, species="co2",
                   waveform=Waveform("square", period=4.0, duty=0.25))),
               # on 0-1 s and 2-3 s
               Feed("inject", "a", ConstantMassFlow(
                   Q_INJECT, species="co2", waveform=Waveform("square", period=2.0, duty=0.5))))
    edges = (Edge("channel", "a", "b", Tube(length=0.05, diameter=0.5e-3)),)
    return Network(nodes=nodes, edges=edges, sources=sources, name="fed", t1=FED_T1)


@pytest.fixture(scope="module")
def fed():
    net = fed_network()
    return net, simulate_network(net, save_at=FED_TIMES, **TIGHT)


def test_isothermal_fill_closed_form(fed):
    """p = p0 + R T q t / V, m = m0 + q t."""
    _, res = fed
    i = first_index(res.t, FED_TIMES)
    node = res.nodes["iso"]
    p = node["p_gauge"][i] + P_ATM
    assert p == rel(P_ATM + RT * Q_FILL * FED_TIMES / V_FILL, 1e-9)
    m0 = P_ATM * V_FILL / RT
    assert node["mass"][i, 0] == rel(m0 + Q_FILL * FED_TIMES, 1e-9)
    assert node["temperature"] == rel(np.full(res.t.size, T_REF), 1e-15)


def test_adiabatic_fill_closed_form(fed):
    """Open rigid adiabatic chamber, U = m cv T, dU/dt = cp T_in q:
    p = p0 + gamma R T_in q t / V, m = m0 + q t, T = p V / (m R)."""
    _, res = fed
    i = first_index(res.t, FED_TIMES)
    node = res.nodes["adia"]
    p = node["p_gauge"][i] + P_ATM
    p_ref = P_ATM + GAMMA_AIR * RT * Q_FILL * FED_TIMES / V_FILL
    m_ref = P_ATM * V_FILL / RT + Q_FILL * FED_TIMES
    assert p == rel(p_ref, 1e-9)
    assert node["p_gauge"][i][1:] == rel(p_ref[1:] - P_ATM, 1e-7)
    assert node["mass"][i, 0] == rel(m_ref, 1e-9)
    t_ref = p_ref * V_FILL / (m_ref * R_AIR)
    assert node["temperature"][i] == rel(t_ref, 1e-9)
    assert t_ref[-1] > T_REF + 5  # compression heating is visible (about 5.9 K)
    # the adiabatic chamber ends above the isothermal one by the factor gamma on the rise
    rise_iso = res.nodes["iso"]["p_gauge"][-1]
    assert node["p_gauge"][-1] == rel(GAMMA_AIR * rise_iso, 1e-8)


def test_co2_pulse_raises_a_100ml_chamber_by_27_69_kpa(fed):
    """0.05 g of CO2 into 100 mL of air at 293.15 K (isothermal): dP = R_CO2 m T / V."""
    _, res = fed
    rise = R_CO2 * M_PULSE * T_REF / V_BOX
    assert rise == rel(27.69e3, 1e-3)
    box = res.nodes["box"]
    assert res.flows["co2_pulse"]["delivered"][-1] == rel(M_PULSE, 1e-9)
    assert box["mass"][-1, 1] == rel(M_PULSE, 1e-9)
    assert box["p_gauge"][-1] == rel(rise, 1e-9)
    # the air stays, and the pulse ended at 1 s: flat from there on
    assert box["mass"][:, 0] == rel(np.full(res.t.size, P_ATM * V_BOX / RT), 1e-12)
    late = res.t >= 1.0
    assert box["p_gauge"][late] == rel(np.full(late.sum(), rise), 1e-9)
    mid = first_index(res.t, [0.5])[0]
    assert box["p_gauge"][mid] == rel(rise / 2, 1e-9)


def test_species_are_conserved_in_a_closed_pair(fed):
    """CO2 injected into 'a' spreads through the channel into 'b': the CO2 over both nodes
    equals what the source delivered, the air over both stays, at every saved time."""
    _, res = fed
    a, b = res.nodes["a"], res.nodes["b"]
    delivered = res.flows["inject"]["delivered"]
    co2 = a["mass"][:, 1] + b["mass"][:, 1]
    air = a["mass"][:, 0] + b["mass"][:, 0]
    assert delivered[-1] == rel(2 * Q_INJECT * 1.0, 1e-8)  # two 1 s pulses (see below)
    tail = delivered > 1e-3 * delivered[-1]
    assert co2[tail] == rel(delivered[tail], 1e-9)
    assert np.max(np.abs(co2 - delivered)) < 1e-9 * delivered[-1]
    assert air == rel(np.full_like(air, P_ATM * (VA5 + VB5) / RT), 1e-9)
    # the mixture really did flow: b holds CO2, a lost air to b
    assert b["mass"][-1, 1] > 0.05 * delivered[-1]
    assert a["mass"][-1, 0] < P_ATM * VA5 / RT * (1 - 1e-3)


def test_ideal_mixture_pressure_of_every_node(fed):
    """p V = T sum_i m_i R_i in each isothermal node, with the species masses reported."""
    _, res = fed
    r = np.array([R_AIR, R_CO2])
    for name, volume in (("iso", V_FILL), ("box", V_BOX), ("a", VA5), ("b", VB5)):
        node = res.nodes[name]
        p = node["p_gauge"] + P_ATM
        assert p * volume == rel(T_REF * node["mass"] @ r, 1e-12), name


def test_a_waveform_edge_at_t1_does_not_change_the_delivered_mass(fed):
    """'inject' is on 0-1 s and 2-3 s, t1 = 3 s: it delivers 2 q exactly (a constant-rate
    integral; with the edge inside (0, t1), as for 'co2_pulse', the error is round-off)."""
    _, res = fed
    assert res.flows["co2_pulse"]["delivered"][-1] == rel(M_PULSE, 1e-12)
    assert res.flows["inject"]["delivered"][-1] == rel(2 * Q_INJECT, 1e-12)


def test_source_species_is_part_of_the_compiled_structure(fed):
    """The fed network again with CO2 instead of air in 'fill_iso': that chamber must receive
    CO2 (R_CO2 T q t / V), whatever ran before."""
    net = fed_network(fill_species="co2")
    assert net.structure_key() != fed[0].structure_key()
    res = simulate_network(net, save_at=FED_TIMES, **TIGHT)
    node = res.nodes["iso"]
    assert node["mass"][-1, 1] == rel(Q_FILL * FED_T1, 1e-9)
    assert node["p_gauge"][-1] == rel(R_CO2 * T_REF * Q_FILL * FED_T1 / V_FILL, 1e-9)


# ============================================================================ one-chamber scenes
@pytest.fixture(scope="module")
def gripper():
    scene = load_scene("gripper_90mL")
    return scene, Network.from_scene(scene)


@pytest.fixture(scope="module")
def gripper_network_run(gripper):
    return simulate_network(gripper[1], **TIGHT)


def test_a_one_chamber_scene_keeps_its_gas_on_the_network():
    """Network.from_scene takes the chamber's gas constant as its species (a CO2 valve's
    chamber holds CO2, and so does a feed given by its gas constant); another gas constant
    is refused in one line naming the engine's gases."""
    import dataclasses

    from metacap_sim.network.scene import Chamber, Scene

    scene = load_scene("gripper_10mL")
    co2 = Scene(chamber=Chamber(volume=10e-6, gas_constant=R_CO2), cap=scene.cap,
                sources={"feed": ConstantMassFlow(1e-6, gas_constant=R_CO2)})
    net = Network.from_scene(co2)
    assert net.nodes[0].species == "co2" and net.sources[0].device.species == "co2"
    assert Network.from_scene(scene).nodes[0].species == "air"
    helium = dataclasses.replace(co2, chamber=Chamber(volume=10e-6, gas_constant=2077.1))
    with pytest.raises(SceneError, match=r"\[chamber\] gas_constant = 2077.1.*air.*co2"):
        Network.from_scene(helium)


# the one-chamber hybrid engine's runs at rtol 1e-10, atol 1e-12 (recorded before that engine
# was retired): gripper_90mL's snap (time, onset and landing volumes, pressure), the valve's
# first three snaps
HYBRID_GRIPPER_SNAP = {"t_s": 2.614286456804623, "dv_before_m3": 5.051169353957737e-06,
                       "dv_after_m3": 1.6554652194555704e-05, "p_pa": 39963.52579087397}
HYBRID_VALVE_SNAPS = [("snap", 1.8378138814817846), ("snap_back", 1.8661334642175373),
                      ("snap", 2.835794915984508)]


def test_gripper_snap_agrees_with_the_one_chamber_engines(gripper, gripper_network_run):
    from metacap_sim.levels.quasistatic import simulate_quasistatic

    scene, net = gripper
    (t_net,) = gripper_network_run.snap_times
    hev = HYBRID_GRIPPER_SNAP
    t_hyb = hev["t_s"]
    quasi = simulate_quasistatic(scene)
    (t_qs,) = [e["t_s"] for e in quasi.events if e["kind"] == "snap"]
    assert t_net == rel(t_hyb, 1e-8)
    # tighter tolerances (traced: no recompile) converge onto the quadrature (at rtol 1e-10
    # the network's Tsit5 snap time is 8e-9 early)
    t_tight = simulate_network(net, rtol=1e-12, atol=1e-14).snap_times[0]
    assert t_tight == rel(t_qs, 1e-9)
    # the state at the snap: same onset and landing volumes and pressures
    (ev,) = gripper_network_run.events
    assert ev["dv_before_m3"] == rel(hev["dv_before_m3"], 1e-7)
    assert ev["dv_after_m3"] == rel(hev["dv_after_m3"], 1e-7)
    assert ev["p_pa"] == rel(hev["p_pa"], 1e-7)


def test_valve_scene_cycles_agree_with_the_one_chamber_engines():
    from metacap_sim.levels.quasistatic import simulate_quasistatic

    scene = load_scene("valve")
    t1 = 3.0  # three snaps and snap-backs: 1.84, 1.87, 2.84 s

    def snaps(events):
        return [(e["kind"], e["t_s"]) for e in events if e["kind"].startswith("snap")][:3]

    net = snaps(simulate_network(Network.from_scene(scene), t1, **TIGHT).events)
    hyb = HYBRID_VALVE_SNAPS
    qs = snaps(simulate_quasistatic(scene, t1).events)
    assert [k for k, _ in net] == ["snap", "snap_back", "snap"]
    assert [k for k, _ in hyb] == [k for k, _ in net] == [k for k, _ in qs]
    for (_, a), (_, b), (_, c) in zip(net, hyb, qs):
        assert a == rel(b, 1e-7) and a == rel(c, 1e-7)


# one-chamber engine's inertial snap of gripper_10mL at damping ratio 0.3 (default
# tolerances, recorded before that engine was retired): onset, landing, rise, overshoot;
# t_s, t10_s and t90_s re-recorded on the network engine when Kvaerno5's Newton came to stop
# on its rate of convergence (1.2e-9 .. 3.7e-9 from the retired engine's, rtol 1e-7)
INERTIAL_SNAP_10ML = {"t_s": 0.7259759352114702, "dv_before_m3": 5.217098097928992e-06,
                      "dv_after_m3": 1.2832203397436474e-05, "t10_s": 0.7286799067074801,
                      "t90_s": 0.7298309674935655, "duration_s": 0.0011510608411776646,
                      "overshoot_m3": 6.360837745299201e-07}


def test_inertial_snap_is_timed_on_the_dense_output():
    """An underdamped inertial cap: the crossing of the fold and the 10/90 % levels come from
    the quintic Hermite of (x, v, a) between steps, the landing from the fold's content, the
    overshoot past the moving equilibrium; all as the one-chamber engine found them."""
    scene = load_scene("gripper_10mL").with_parameter("cap.damping_ratio", 0.3)
    (ev,) = simulate_network(Network.from_scene(scene), 1.0, model="inertial").events
    ref = INERTIAL_SNAP_10ML
    for key in ("t_s", "t10_s", "t90_s"):
        assert ev[key] == rel(ref[key], 1e-9)
    assert ev["dv_before_m3"] == rel(ref["dv_before_m3"], 1e-12)
    assert ev["dv_after_m3"] == rel(ref["dv_after_m3"], 1e-9)
    assert ev["duration_s"] == rel(ref["duration_s"], 1e-6)
    assert ev["overshoot_m3"] == rel(ref["overshoot_m3"], 1e-5)


# one-chamber engine's inertial snap of the swimmer (cap and fins on one chamber of air under
# the energy equation, t1 = 1.6 s, default tolerances), recorded before that engine was retired
INERTIAL_SWIMMER_ENERGY = {"t_s": 1.443181144008907, "dv_before_m3": 4.439841402901718e-06,
                           "dv_after_m3": 1.6160568877733726e-05, "t10_s": 1.4611635093103446,
                           "t90_s": 1.4691752002036111, "p_gauge_pa": 17013.725841607826,
                           "cap_dv_m3": 1.6427867407191132e-05,
                           "actuator_dv_m3": 5.695614841926921e-06,
                           "temperature_k": 298.29233189807985}


def test_inertial_cap_with_an_actuator_on_its_gas():
    """An inertial cap and the fins on one chamber: the pressure is the root of
    p (V0 + x + y(p - P0))^gamma = C, the volume rate dx/dt + y' dp/dt enters the energy
    balance; the snap and the state at t1 as the one-chamber engine found them (to the
    tolerances of two Kvaerno5 solves at rtol 1e-7)."""
    import dataclasses

    scene = load_scene("swimmer")
    scene = dataclasses.replace(scene, chamber=dataclasses.replace(scene.chamber, gas="energy"))
    res = simulate_network(Network.from_scene(scene), 1.6, model="inertial")
    (ev,) = res.events
    ref = INERTIAL_SWIMMER_ENERGY
    for key in ("t_s", "t10_s", "t90_s"):
        assert ev[key] == rel(ref[key], 1e-5)
    assert ev["dv_before_m3"] == rel(ref["dv_before_m3"], 1e-9)
    assert ev["dv_after_m3"] == rel(ref["dv_after_m3"], 1e-9)
    final = res.final()
    for key in ("p_gauge_pa", "cap_dv_m3", "actuator_dv_m3", "temperature_k"):
        assert final[key] == rel(ref[key], 1e-5)
    # the actuator sits on its law at the gas pressure, the gas at its content
    fins = res.elements["actuator"]["dv"]
    assert scene.actuator.law.pressure(fins[-1]) == rel(res.nodes["chamber"]["p_gauge"][-1],
                                                        1e-6)


def test_polytropic_node_is_a_closed_mass_with_the_algebraic_snap():
    """A polytropic node (p V^n fixed, n = 1.4): its branch tables put the stability limit
    and the landing where the algebraic snap of the same gas does; a flow into it is
    refused in one line naming the remedies."""
    import dataclasses

    from metacap_sim.physics.gas import make_gas
    from metacap_sim.levels.network_model import NetworkModel
    from metacap_sim.levels.snap import predict_snap

    scene = load_scene("gripper_10mL")
    poly = dataclasses.replace(scene, chamber=dataclasses.replace(scene.chamber,
                                                                   gas="polytropic", n=1.4))
    with pytest.raises(SceneError) as err:
        Network.from_scene(poly)
    message = str(err.value)
    assert "\n" not in message and "pump" in message and "closed" in message
    assert "'isothermal'" in message and "'energy'" in message
    net = Network.from_scene(dataclasses.replace(poly, sources={}))
    assert net.parameters()["chamber.n"] == 1.4
    mdl = NetworkModel(net)
    (cap,) = mdl.setup(net.parameters())["caps"]
    ref = predict_snap(scene.cap.law, scene.chamber.volume, gas=make_gas("polytropic", n=1.4))
    assert float(cap["x_a"]) == rel(ref.onset_dv[0], 1e-10)
    assert float(mdl.branch_volume(cap, cap["c_top"], 1)) == rel(ref.post_dv[0], 1e-10)


def test_scipy_peer_on_the_network_equations_finds_the_quadrature_snap():
    """solve_ivp (DOP853) on the flat network equations of gripper_90mL (levels/network_peers.py),
    stopped by the fold event, snaps when the quadrature level does; the pressure at the
    event is the stability limit's."""
    from scipy.integrate import solve_ivp

    from metacap_sim.levels.network_peers import flat_problem
    from metacap_sim.levels.quasistatic import simulate_quasistatic

    scene = load_scene("gripper_90mL")
    prob = flat_problem(scene)
    assert prob.model == "hybrid" and prob.x_index is None

    def fold(t, y):
        return prob.event(t, y, 0)

    fold.terminal, fold.direction = True, -1
    sol = solve_ivp(lambda t, y: prob.f(t, y, 0), (0.0, scene.t1), prob.y0, method="DOP853",
                    rtol=1e-11, atol=1e-13, events=fold)
    (snap,) = [e for e in simulate_quasistatic(scene).events if e["kind"] == "snap"]
    assert sol.status == 1 and sol.t_events[0][0] == rel(snap["t_s"], 1e-8)
    p_event = prob.pressure(sol.y_events[0])[0] - prob.prm["p0"]
    assert p_event == rel(snap["p_pa"], 1e-7)


# ============================================================================ output times
def test_save_at_keeps_the_snap_and_does_not_recompile(gripper, gripper_network_run):
    _, net = gripper
    (t_snap,) = gripper_network_run.snap_times
    times = np.linspace(0.0, net.t1, 6)
    coarse = simulate_network(net, save_at=times, **TIGHT)
    assert coarse.snap_times == [rel(t_snap, 1e-12)]
    for t in times:
        assert t in coarse.t
    # before the snap the cap volume at the requested times lies on the steps' solution
    steps = gripper_network_run
    before = steps.t < t_snap
    i = first_index(coarse.t, times[times < t_snap])
    x_ref = np.interp(times[times < t_snap], steps.t[before], steps.elements["cap"]["dv"][before])
    assert coarse.elements["cap"]["dv"][i] == rel(x_ref, 1e-4, abs=1e-12)
    # another grid of the same count: nothing new is traced or compiled
    # (a compile of this structure takes seconds here; the solve itself milliseconds)
    structures = len(network_solve._COMPILED)
    again = simulate_network(net, save_at=times**2 / net.t1, **TIGHT)
    assert len(network_solve._COMPILED) == structures
    assert again.stats.get("compile_s", 0.0) == 0.0
    assert again.snap_times == [rel(t_snap, 1e-12)]
    first = first_index(again.t, times**2 / net.t1)
    assert abs(again.nodes["chamber"]["p_gauge"][first[0]]) < 1e-6  # t = 0: the start


def test_one_chamber_series_are_the_quadrature_levels(gripper):
    """A one-chamber network's ``series`` carries the one-chamber keys (the SimulationResult
    interface): at the same output times they are the quadrature level's (gas mass,
    pressure, cap volume, the pump's flow and delivered mass, the chamber volume)."""
    from metacap_sim.levels.quasistatic import simulate_quasistatic

    scene, net = gripper
    times = np.linspace(0.0, net.t1, 6)
    ours = simulate_network(net, save_at=times, **TIGHT)
    quad = simulate_quasistatic(scene, save_at=times)
    assert ours.device_names == ("pump",)
    i, j = first_index(ours.t, times), first_index(quad.series["t"], times)  # not the snap
    s = {k: v[i] for k, v in ours.series.items()}
    q = {k: v[j] for k, v in quad.series.items()}
    for key in ("gas_mass", "volume", "flows"):
        assert s[key] == rel(q[key], 1e-8)
    assert s["delivered"] == rel(q["delivered"], 1e-8, abs=1e-20)
    assert s["p_gauge"] == rel(q["p_gauge"], 1e-7, abs=1e-6)
    assert s["cap_dv"] == rel(q["cap_dv"], 1e-7, abs=1e-15)
    assert not s["cap_rate"].any() and "gates" not in s
    assert s["gas_mass"] - s["gas_mass"][0] == rel(s["delivered"][:, 0], 1e-9, abs=1e-15)
    assert ours.folds["x_a_m3"] == rel(quad.folds["x_a_m3"], 1e-9)


def test_save_at_gives_exactly_the_requested_times_plus_the_event_points(bench, gripper):
    _, res = bench
    assert np.array_equal(res.t, BENCH_TIMES)
    _, net = gripper
    times = np.linspace(0.5, 4.5, 6)  # neither 0 nor t1 requested
    r = simulate_network(net, save_at=times, **TIGHT)
    (t_snap,) = r.snap_times
    assert np.array_equal(r.t, np.sort(np.r_[times, t_snap, t_snap]))


# ============================================================================ network scenes
def fin_delay(res):
    """(delay [s], trough time [s]): the snap drops the cap chamber below ambient, the fins
    deflate through the channel and bottom out when the channel flow turns back (q: - -> +);
    the delay is that time after the snap (q interpolated linearly between saved points)."""
    (t_snap,) = res.snap_times
    q = res.flows["channel"]["q"]
    after = np.flatnonzero(res.t > t_snap)
    k = after[np.argmax(q[after] > 0)]
    assert q[k] > 0 and q[k - 1] <= 0 and res.t[k - 1] >= t_snap
    t0, t1 = res.t[k - 1], res.t[k]
    t_cross = t0 + (t1 - t0) * (-q[k - 1]) / (q[k] - q[k - 1])
    fin = res.elements["fins"]["dv"][after]
    t_min = res.t[after][np.argmin(fin)]
    assert res.t[k - 2] <= t_min <= res.t[k + 1]  # the fin volume's trough is there
    return t_cross - t_snap


def test_swimmer_channel_fin_lags_the_snap_more_through_a_narrower_channel():
    """Three channel bores in one vmapped sweep (network_solve.sweep_network): each design's
    run is the one simulate_network gives it alone (snap to 1e-8), and the fin lags the snap
    more through a narrower channel."""
    net = load_scene("swimmer_channel")
    assert isinstance(net, Network)
    assert {n.name for n in net.nodes} == {"cap_chamber", "fin_chamber"}
    bores = (1.5e-3, 1.0e-3, 0.7e-3)
    runs = network_solve.sweep_network([net.with_parameter("channel.diameter", d)
                                        for d in bores], **TIGHT)
    alone = simulate_network(net.with_parameter("channel.diameter", bores[1]), **TIGHT)
    assert runs[1].snap_times == [rel(alone.snap_times[0], 1e-8)]
    assert runs[1].final()["nodes"]["fin_chamber"]["p_gauge_pa"] == rel(
        alone.final()["nodes"]["fin_chamber"]["p_gauge_pa"], 1e-6)
    delays = []
    for res in runs:
        (ev,) = [e for e in res.events if e["kind"] == "snap"]
        assert ev["node"] == "cap_chamber" and ev["p_after_pa"] < 0 < ev["p_pa"]
        delays.append(fin_delay(res))
    assert all(0.01 < d < 0.5 for d in delays), delays
    assert delays[0] < delays[1] < delays[2], delays


BASE_TOML = '''
name = "pair"
t1 = "1 s"
[components.pump]
type = "pump"
free_flow = "1.5 L/min"
stall_pressure = "70 kPa"
[components.left]
type = "chamber"
volume = "15 mL"
[components.cap]
type = "cap"
law = "swimmer_cap"
[components.right]
type = "chamber"
volume = "5 mL"
[components.channel]
type = "tube"
length = "60 mm"
diameter = "1.5 mm"
[[connections]]
from = "pump"
to = "left"
[[connections]]
from = "cap"
to = "left"
[[connections]]
from = "left"
to = "right"
via = "channel"
'''


def test_inertial_network_tends_to_the_hybrid_one_as_the_inertance_falls():
    """swimmer_channel with an inertial cap: the snap comes later than the hybrid model's (a
    cap with inertia passes its fold late) by a delay that shrinks steadily with M, about
    like M^(1/3)..M^(1/2) (DESIGN.md: a slow passage through a saddle-node); measured
    0.066 / 0.026 / 0.010 s at M = 1e4 / 1e3 / 1e2 Pa s^2/m^3."""
    import dataclasses

    net = load_scene("swimmer_channel")
    hybrid = simulate_network(net, rtol=1e-10, atol=1e-12).snap_times[0]

    def with_inertance(m):
        node = net.nodes[0]
        cap = dataclasses.replace(node.caps[0][1], inertance=m)
        return dataclasses.replace(net, nodes=(dataclasses.replace(node, caps=(("cap", cap),)),)
                                   + net.nodes[1:])

    delays = np.array([simulate_network(with_inertance(m), model="inertial").snap_times[0]
                       - hybrid for m in (1e4, 1e3, 1e2)])
    assert np.all(delays > 0) and np.all(np.diff(delays) < 0)
    orders = np.log10(delays[:-1] / delays[1:])  # per decade of M
    assert np.all((orders > 0.25) & (orders < 0.6)), orders
    assert delays[-1] < 0.01 * hybrid


def _unknown_chamber(d):
    d["connections"][2]["to"] = "nowhere"


def _negative_tube(d):
    d["components"]["channel"]["length"] = "-60 mm"


def _gate_without_cap(d):
    d["components"]["vent"] = {"type": "orifice", "conductance": "0.1 dm3/(s*bar)",
                               "opens_above": "5 mL"}
    d["connections"].append({"from": "right", "to": "ambient", "via": "vent"})


def _gate_unknown_cap(d):
    _gate_without_cap(d)
    d["components"]["vent"]["gate"] = "lid"


def test_network_toml_builds():
    net = scene_from_dict(tomllib.loads(BASE_TOML), name="pair")
    assert isinstance(net, Network)
    assert [e.name for e in net.edges] == ["channel"] and net.edges[0].device == \
        Tube(length=0.06, diameter=1.5e-3)
    assert net.node("left").cap[0] == "cap" and net.node("right").caps == ()


@pytest.mark.parametrize("mutate, names", [
    (_unknown_chamber, ("nowhere",)),
    (_negative_tube, ("channel", "length")),
    (_gate_without_cap, ("vent", "opens_above")),
    (_gate_unknown_cap, ("vent", "lid")),
])
def test_bad_network_toml_is_one_line_naming_the_component(mutate, names):
    data = tomllib.loads(BASE_TOML)
    mutate(data)
    with pytest.raises(SceneError) as err:
        scene_from_dict(data, name="pair")
    message = str(err.value)
    assert "\n" not in message
    for name in names:
        assert name in message, message


# ============================================================================ parameters
BENCH_PATHS = [k for k in bench_network().parameters() if k.endswith(
    (".volume", ".length", ".diameter", ".conductance",
     ".cracking_pressure"))]


@settings(max_examples=40, deadline=None)
@given(path=st.sampled_from(BENCH_PATHS),
       value=st.floats(1e-9, 1e3, allow_nan=False, allow_infinity=False))
def test_with_parameter_sets_one_number_and_revalidates(path, value):
    """No JAX: with_parameter changes exactly the one number; a negative one is rejected by
    the device's own check, naming it."""
    net = bench_network()
    before = net.parameters()
    after = net.with_parameter(path, value).parameters()
    assert after[path] == value
    assert {k: v for k, v in after.items() if k != path} == \
        {k: v for k, v in before.items() if k != path}
    with pytest.raises(SceneError):
        net.with_parameter(path, -value)
