"""Several caps on one network node (hybrid level) against the quasi-static quadrature of the
same physics (metacap_sim.levels.shared_gas.fill_node): the snaps' order, times and landings, the
mass balance, the curve's equilibrium and stability law; and the ideal pressure source."""

import numpy as np
import pytest

from metacap_sim.physics.content import node_stability
from metacap_sim.errors import SceneError
from metacap_sim.physics.flow import ConstantMassFlow, Pump
from metacap_sim.laws.library import get_law
from metacap_sim.network.description import Network, Node, Feed
from metacap_sim.solve.run import simulate_network
from metacap_sim.levels.inverse_tables import node_curve
from metacap_sim.network.scene import Cap
from metacap_sim.levels.shared_gas import fill_node
from metacap_sim.units import P_ATM, R_AIR, T_REF

Q = 1e-5  # the feed [kg/s]
TIGHT = dict(rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module")
def laws():
    return get_law("thin_cap"), get_law("metacap_fig1")


def two_caps(laws, v0, t1):
    thin, fig1 = laws
    return Network(nodes=(Node("ch", v0, caps=(("thin", Cap(thin)), ("fig1", Cap(fig1)))),),
                   sources=(Feed("feed", "ch", ConstantMassFlow(Q)),), t1=t1)


def snaps(result):
    return [e for e in result.events if e["kind"] == "snap"]


@pytest.fixture(scope="module")
def large(laws):
    """50 mL: the lower peak (thin_cap, 23.4 kPa) snaps first, then metacap_fig1."""
    return simulate_network(two_caps(laws, 50e-6, 7.0), **TIGHT)


@pytest.fixture(scope="module")
def small(laws):
    """2 mL: the stiff gas carries thin_cap over its falling branch without a snap, and the
    higher peak (metacap_fig1) snaps first."""
    return simulate_network(two_caps(laws, 2e-6, 4.0), **TIGHT)


@pytest.mark.parametrize("case, v0, t1", [("large", 50e-6, 7.0), ("small", 2e-6, 4.0)])
def test_snaps_in_order_at_the_quadrature_times(request, laws, case, v0, t1):
    result = request.getfixturevalue(case)
    ref = fill_node(list(laws), v0, Q, t1)
    names = ("thin", "fig1")
    got = snaps(result)
    assert [e["element"] for e in got] == [names[s.element] for s in ref.snaps]
    for e, s in zip(got, ref.snaps):
        assert e["t_s"] == pytest.approx(s.t_s, rel=1e-6)
        assert e["p_pa"] == pytest.approx(s.p_before, rel=1e-6)  # the onset, g_N = 0
        # the landing at fixed content, the jumping cap's volume
        assert e["dv_after_m3"] == pytest.approx(s.dv_after[s.element],
                                                 abs=1e-6 * laws[s.element].dv_max)
    if case == "small":
        assert [e["element"] for e in got][0] == "fig1"  # the higher peak first


def test_pump_fed_snaps_at_the_quadrature_times(laws):
    """Fed by a pump's curve q(p): the times are a quadrature along the path (the pressure
    read from the node's tables enters the flow)."""
    pump = Pump(free_flow=1e-5 / 1.185, stall_pressure=80e3)
    thin, fig1 = laws
    net = Network(nodes=(Node("ch", 50e-6, caps=(("thin", Cap(thin)), ("fig1", Cap(fig1)))),),
                  sources=(Feed("pump", "ch", pump),), t1=12.0)
    got = snaps(simulate_network(net, **TIGHT))
    ref = fill_node(list(laws), 50e-6, lambda p: pump.mass_flow(p, T_REF, 0.0, P_ATM), 12.0).snaps
    assert [e["element"] for e in got] == [("thin", "fig1")[s.element] for s in ref] \
        == ["thin", "fig1"]
    for e, s in zip(got, ref):
        assert e["t_s"] == pytest.approx(s.t_s, rel=1e-6)


def test_one_cap_matches_the_quadrature(laws):
    thin = laws[0]
    net = Network(nodes=(Node("ch", 50e-6, caps=(("thin", Cap(thin)),)),),
                  sources=(Feed("feed", "ch", ConstantMassFlow(Q)),), t1=4.0)
    got = snaps(simulate_network(net, **TIGHT))
    ref = fill_node([thin], 50e-6, Q, 4.0).snaps
    assert len(got) == len(ref) == 1
    assert got[0]["t_s"] == pytest.approx(ref[0].t_s, rel=1e-6)
    assert got[0]["dv_after_m3"] == pytest.approx(ref[0].dv_after[0], abs=1e-6 * thin.dv_max)


def test_mass_balance(large):
    """The node holds its start mass plus the feed's, through both snaps."""
    mass = large.nodes["ch"]["mass"].sum(axis=1)
    m0 = P_ATM * 50e-6 / (R_AIR * T_REF)
    assert np.allclose(mass, m0 + Q * large.t, rtol=1e-10, atol=0)
    assert np.allclose(large.flows["feed"]["delivered"], Q * large.t, rtol=1e-10, atol=1e-18)


def test_curve_is_the_equilibrium_and_its_fold_is_g_N_zero(laws):
    """The curve's knots hold every element at the node's pressure (off the held stretches);
    on a 50 mL node the maximum of C(s) in thin_cap's falling leg is where the node's
    stability law g_N (content.node_stability) vanishes."""
    curve = node_curve(list(laws))
    s, row = curve.table.u, curve.table.v
    assert np.all(np.diff(s) > 0)
    free = ~curve.held
    for i, law in enumerate(laws):
        assert np.max(np.abs(law.pressure(np.clip(row[free, 1 + i], 0, None))
                             - row[free, 0])[row[free, 1 + i] >= 0]) < 1e-6 * 4e4
    lo, hi = curve.falling[0]
    on = (s > lo) & (s < hi)
    content = (P_ATM + row[on, 0]) * (50e-6 + row[on, 1:].sum(axis=1))
    i = int(np.argmax(content))
    x = row[on][i - 1:i + 2, 1:]
    p = row[on][i - 1:i + 2, 0]
    g = node_stability(np.stack([law.stiffness(x[:, n]) for n, law in enumerate(laws)], -1),
                       50e-6 + x.sum(axis=1), P_ATM + p)
    assert g[0] > 0 > g[2]  # g_N changes sign across the knots around the maximum


def test_several_caps_refusals(laws):
    net = two_caps(laws, 50e-6, 1.0)
    with pytest.raises(SceneError, match="hybrid level only"):
        simulate_network(net, model="inertial")


# ---------------------------------------------------------------- the ideal pressure source
def test_held_source_fills_a_chamber_with_the_closed_forms():
    """A chamber behind an orifice from a source held at 300 kPa: while the orifice chokes
    (p2 <= b p1) the flow is q = C p1 rho0 (ISO 6358), so the isothermal chamber rises as
    p2 = P0 + q R T t / V; then it equalises to the source's pressure; the source's pressure
    stays, its mass falls by what the chamber gained."""
    from metacap_sim.physics.flow import Orifice
    from metacap_sim.network.description import Edge

    p_s, c, v = 300e3, 1e-9, 50e-6
    net = Network(nodes=(Node("supply", 1e-6, pressure=p_s, held=True), Node("ch", v)),
                  edges=(Edge("inlet", "supply", "ch", Orifice(conductance=c)),), t1=3.0)
    r = simulate_network(net, save_at=np.linspace(0.0, 3.0, 301), **TIGHT)
    t, p2 = r.t, r.nodes["ch"]["p_gauge"] + P_ATM
    q = c * (P_ATM + p_s) * 1.185
    choked = p2 < 0.5 * (P_ATM + p_s) - 1.0
    assert choked.sum() > 5
    assert np.allclose(p2[choked], P_ATM + q * R_AIR * T_REF * t[choked] / v, rtol=1e-9)
    assert np.allclose(r.nodes["supply"]["p_gauge"], p_s, rtol=1e-14)
    assert r.final()["nodes"]["ch"]["p_gauge_pa"] == pytest.approx(p_s, rel=1e-6)
    total = r.nodes["supply"]["mass"].sum(axis=1) + r.nodes["ch"]["mass"].sum(axis=1)
    assert np.allclose(total, total[0], rtol=1e-12)


def test_held_source_refusals():
    with pytest.raises(SceneError, match="pressure source"):
        Node("s", 1e-6, pressure=1e4, held=True, gas="adiabatic")
    with pytest.raises(SceneError, match="pressure source"):
        Node("s", 1e-6, held=True, caps=(("c", Cap(get_law("thin_cap"))),))


def test_scene_file_with_two_caps_on_one_chamber_is_a_network(tmp_path):
    from metacap_sim.network.scene_file import load_scene

    path = tmp_path / "two_caps.toml"
    path.write_text("""
name = "two_caps"
t1 = "1 s"
[components.chamber]
type = "chamber"
volume = "50 mL"
[components.low]
type = "cap"
law = "thin_cap"
[components.high]
type = "cap"
law = "metacap_fig1"
[components.feed]
type = "mass_flow"
rate = "1e-5 kg/s"
[[connections]]
from = "low"
to = "chamber"
[[connections]]
from = "high"
to = "chamber"
[[connections]]
from = "feed"
to = "chamber"
""")
    net = load_scene(path)
    assert isinstance(net, Network)
    assert [name for name, _ in net.node("chamber").caps] == ["low", "high"]


def test_sweep_over_the_volume_flips_the_order_in_one_batch(laws, large, small):
    """The node's curve is built once per structure: one vmapped batch over V0 holds both
    orders, each lane as its own run gives it."""
    from metacap_sim.solve.run import sweep_network

    base = two_caps(laws, 50e-6, 4.0)
    runs = sweep_network([base, base.with_parameter("ch.volume", 2e-6)], **TIGHT)
    for run, alone in zip(runs, (large, small)):
        first = [e for e in snaps(alone) if e["t_s"] <= 4.0]
        got = snaps(run)
        assert [e["element"] for e in got] == [e["element"] for e in first]
        assert [e["t_s"] for e in got] == pytest.approx([e["t_s"] for e in first], rel=1e-9)


def test_gate_on_a_shared_chamber_is_refused(laws):
    from metacap_sim.physics.flow import Orifice
    from metacap_sim.network.description import Edge

    net = two_caps(laws, 50e-6, 1.0)
    net = Network(nodes=net.nodes, sources=net.sources, edges=(
        Edge("vent", "ch", "ambient", Orifice(conductance=1e-9), gate=("thin", 8e-6)),), t1=1.0)
    with pytest.raises(SceneError, match="shares its chamber"):
        simulate_network(net)


def test_held_source_follows_its_waveform_against_scipy():
    """A source ramped from 0 to 300 kPa over 0.2 s: its pressure is the waveform's, and the
    chamber behind the orifice follows the isothermal fill dm/dt = q_ISO6358(p_s(t), p) of a
    scipy integration."""
    from scipy.integrate import solve_ivp

    from metacap_sim.physics.flow import Orifice
    from metacap_sim.network.description import Edge
    from metacap_sim.physics.waveform import Waveform

    ramp = Waveform("ramp", period=0.2)
    orifice, v = Orifice(conductance=1e-9), 50e-6
    net = Network(nodes=(Node("supply", 1e-6, pressure=300e3, held=True, waveform=ramp),
                         Node("ch", v)),
                  edges=(Edge("inlet", "supply", "ch", orifice),), t1=1.0)
    times = np.linspace(0.0, 1.0, 101)
    r = simulate_network(net, save_at=times, **TIGHT)
    on = np.isin(r.t, times)
    assert np.allclose(r.nodes["supply"]["p_gauge"][on], 300e3 * ramp.value(r.t[on]),
                       rtol=1e-13, atol=1e-9)
    rt = R_AIR * T_REF

    def rate(t, m):
        return [orifice.mass_flow(P_ATM + 300e3 * ramp.value(t), m[0] * rt / v)]

    ref = solve_ivp(rate, (0.0, 1.0), [P_ATM * v / rt], method="LSODA", t_eval=r.t[on],
                    rtol=1e-12, atol=1e-18)
    assert np.allclose(r.nodes["ch"]["p_gauge"][on] + P_ATM, ref.y[0] * rt / v, rtol=1e-7)


def test_two_caps_and_an_actuator_on_one_node(laws):
    """An actuator on the same gas is a third element of the node's path (fill_node takes
    its law beside the caps'): the snaps' order and times agree."""
    from metacap_sim.network.scene import Actuator

    act = get_law("bending_actuator")
    thin, fig1 = laws
    net = Network(nodes=(Node("ch", 50e-6, caps=(("thin", Cap(thin)), ("fig1", Cap(fig1))),
                              actuators=(("fin", Actuator(act)),)),),
                  sources=(Feed("feed", "ch", ConstantMassFlow(Q)),), t1=12.0)
    got = snaps(simulate_network(net, **TIGHT))
    ref = fill_node([thin, fig1, act], 50e-6, Q, 12.0).snaps
    assert [e["element"] for e in got] == [("thin", "fig1", "fin")[s.element] for s in ref]
    assert len(got) == 2
    for e, s in zip(got, ref):
        assert e["t_s"] == pytest.approx(s.t_s, rel=1e-6)


def test_an_actuator_with_a_peak_snaps_as_an_element(laws):
    """An actuator whose law has a pressure peak (here thin_cap's law, given as a bending
    actuator) is a snapping element of the node, quasi-static on its law: beside metacap_fig1
    on 50 mL it snaps first, at the time and landing of the quadrature of the same two laws,
    and its column is an actuator's."""
    from metacap_sim.network.scene import Actuator

    thin, fig1 = laws
    net = Network(nodes=(Node("ch", 50e-6, caps=(("fig1", Cap(fig1)),),
                              actuators=(("fin", Actuator(thin)),)),),
                  sources=(Feed("feed", "ch", ConstantMassFlow(Q)),), t1=7.0)
    result = simulate_network(net, **TIGHT)
    got = snaps(result)
    ref = fill_node([fig1, thin], 50e-6, Q, 7.0).snaps
    assert [e["element"] for e in got] == [("fig1", "fin")[s.element] for s in ref] \
        == ["fin", "fig1"]
    for e, s in zip(got, ref):
        assert e["t_s"] == pytest.approx(s.t_s, rel=1e-6)
        assert e["dv_after_m3"] == pytest.approx(s.dv_after[s.element],
                                                 abs=1e-6 * laws[1 - s.element].dv_max)
    assert result.elements["fin"]["kind"] == "actuator"
    assert result.elements["fig1"]["kind"] == "cap"


def test_an_actuator_with_a_peak_is_refused_where_it_cannot_run(laws):
    """The inertial level (an actuator has no mass) and the quadrature (a monotone actuator
    only) refuse a snapping actuator in one line; ``auto`` picks the hybrid level."""
    from metacap_sim import simulate
    from metacap_sim.errors import MetacapError
    from metacap_sim.network.scene import Actuator, Chamber, Scene
    from metacap_sim.solve.simulation import choose_model

    thin, fig1 = laws
    net = Network(nodes=(Node("ch", 50e-6, caps=(("fig1", Cap(fig1)),),
                              actuators=(("fin", Actuator(thin)),)),), t1=1.0)
    with pytest.raises(SceneError, match=r"\[components.fin\].*pressure peak.*inertial"):
        simulate_network(net, model="inertial")
    scene = Scene(chamber=Chamber(volume=50e-6), cap=Cap(fig1), actuator=Actuator(thin),
                  sources={"feed": ConstantMassFlow(Q)}, t1=7.0)
    with pytest.raises(MetacapError, match="actuator law 'thin_cap' has a pressure peak"):
        simulate(scene, model="quasistatic")
    level, reason = choose_model(scene, "auto", False)
    assert level == "hybrid" and "pressure peak" in reason
    with pytest.raises(SceneError, match="below the actuator 'fin''s first peak"):
        Node("ch", 50e-6, pressure=30e3, actuators=(("fin", Actuator(thin)),))


def test_a_cascade_is_refused_in_one_line():
    """A snap whose landing pulls the other cap off its branch (below its valley: it would
    snap back too) is a cascade: the quadrature and the network engine both refuse it, in one
    line naming the two caps, rather than hold that cap at its valley off equilibrium (the
    network engine did: swimmer_cap landed at -7.13 kPa beside thin_cap at its 7.92 kPa
    valley)."""
    from metacap_sim.errors import SolverError

    laws, v0 = [get_law("swimmer_cap"), get_law("thin_cap")], 12e-6
    with pytest.raises(SolverError, match="cascades, and landings"):
        fill_node(laws, v0, Q, 8.0)
    net = Network(nodes=(Node("ch", v0, caps=(("a", Cap(laws[0])), ("b", Cap(laws[1])))),),
                  sources=(Feed("feed", "ch", ConstantMassFlow(Q)),), t1=8.0)
    with pytest.raises(SolverError, match="pulled off its branch.*cascade") as err:
        simulate_network(net)
    assert len(str(err.value).splitlines()) == 1


def test_a_landing_on_a_falling_stretch_is_an_equilibrium():
    """valve_cap beside metacap_fig1 on 12 mL snaps first and lands on its falling stretch
    (11.03 mL, before its valley at 11.48 mL), held stable by the gas; the network engine
    follows it there (every element at the node's pressure along the whole run) where the
    quadrature refuses the leg in one line (its elements sit on their laws' pieces only)."""
    from metacap_sim.errors import SolverError

    fig1, valve = get_law("metacap_fig1"), get_law("valve_cap")
    with pytest.raises(SolverError, match="not modelled"):
        fill_node([fig1, valve], 12e-6, Q, 8.0)
    net = Network(nodes=(Node("ch", 12e-6, caps=(("fig1", Cap(fig1)), ("valve", Cap(valve)))),),
                  sources=(Feed("feed", "ch", ConstantMassFlow(Q)),), t1=8.0)
    r = simulate_network(net)
    first = snaps(r)[0]
    assert first["element"] == "valve"
    assert first["dv_after_m3"] < valve.features().valleys[0].dv
    p = r.nodes["ch"]["p_gauge"]
    for name, law in (("fig1", fig1), ("valve", valve)):
        assert np.allclose(law.pressure(r.elements[name]["dv"]), p, rtol=0, atol=1e-3)
