"""The ideal pressure source as a scene-file component (``type = "pressure_source"``): a node
held at its gauge pressure, constant, square-waved or from a pressure table, against scipy
integrations of the isothermal fill dm/dt = q_ISO6358(p_s(t), p) behind its orifice."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from metacap_sim.errors import SceneError
from metacap_sim.network.description import Network
from metacap_sim.network.scene import component_types
from metacap_sim.network.scene_file import load_scene
from metacap_sim.solve.run import jump_times, simulate_network
from metacap_sim.units import P_ATM, R_AIR, T_REF

TIGHT = dict(rtol=1e-10, atol=1e-12)
SCENE = """
name = "held_line"
t1 = "1 s"
[components.line]
type = "pressure_source"
pressure = "200 kPa"
{modulation}
[components.inlet]
type = "orifice"
conductance = "0.05 dm3/(s*bar)"
[components.box]
type = "chamber"
volume = "20 mL"
[[connections]]
from = "line"
to = "box"
via = "inlet"
"""


def scene(tmp_path, modulation=""):
    path = tmp_path / "held_line.toml"
    path.write_text(SCENE.format(modulation=modulation))
    return load_scene(path)


def scipy_fill(net, times, source_pressure, edges):
    """The box's absolute pressure [Pa] at ``times`` by LSODA on dm/dt = q(P0 + P_s(t), p),
    p = m R T / V, restarted at the source's ``edges`` [s]."""
    orifice, volume = net.edges[0].device, net.node("box").volume
    rt = R_AIR * T_REF

    def rate(t, m):
        return [orifice.mass_flow(P_ATM + source_pressure(t), m[0] * rt / volume)]

    m, out = P_ATM * volume / rt, {}
    bounds = [0.0, *edges[edges < times[-1]], times[-1]]
    for a, b in zip(bounds[:-1], bounds[1:]):
        inside = times[(times >= a) & (times <= b)]
        sol = solve_ivp(rate, (a, b), [m], method="LSODA", rtol=1e-12, atol=1e-18,
                        t_eval=np.union1d(inside, [b]), first_step=1e-9)
        out.update(zip(sol.t, sol.y[0]))  # the mass is continuous at an edge
        m = sol.y[0, -1]
    out = [out[t] for t in times]
    return np.asarray(out) * rt / volume


def test_scene_file_pressure_source_is_a_held_network_node(tmp_path):
    net = scene(tmp_path)
    assert isinstance(net, Network)
    line = net.node("line")
    assert line.held and line.pressure == pytest.approx(200e3)
    assert component_types(net)["line"] == "pressure_source"
    assert "line.pressure" in net.parameters()
    r = simulate_network(net.with_parameter("line.pressure", 100e3),
                         save_at=np.linspace(0, 1, 11), **TIGHT)
    assert np.allclose(r.nodes["line"]["p_gauge"], 100e3, rtol=1e-14)
    assert r.final()["nodes"]["box"]["p_gauge_pa"] == pytest.approx(100e3, rel=1e-6)


def test_square_waved_source_fills_and_vents_the_box_as_scipy(tmp_path):
    """On for 0.2 s of every 0.4 s: the box fills towards 200 kPa, then empties back into the
    source at 0 kPa gauge; the engine stops at the waveform's edges (jump_times), so the
    source reads its level exactly on either side of each edge."""
    net = scene(tmp_path, 'waveform = { shape = "square", period = "0.4 s", duty = 0.5 }')
    edges = jump_times(net, 1.0)
    assert edges == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    times = np.linspace(0.0, 1.0, 101)
    r = simulate_network(net, save_at=times, **TIGHT)
    on = np.isin(r.t, times)
    wave = net.node("line").waveform
    assert np.array_equal(r.nodes["line"]["p_gauge"][on], 200e3 * wave.value(r.t[on]))
    ref = scipy_fill(net, r.t[on], lambda t: 200e3 * wave.value(t), edges)
    box = r.nodes["box"]["p_gauge"][on] + P_ATM
    assert np.abs(box - ref).max() < 1e-7 * 200e3
    at = {round(t, 6): p for t, p in zip(r.t[on], box)}
    assert at[0.2] > at[0.1] > at[0.0] and at[0.4] < at[0.3] < at[0.2]  # fills, then vents


def test_pressure_table_source(tmp_path):
    """A CSV of the gauge pressure itself (kind 'pressure'): the source follows the table
    (linear between its rows, held after), the box follows scipy."""
    (tmp_path / "line.csv").write_text("time [s],pressure [kPa]\n0,0\n0.3,150\n0.6,50\n")
    net = scene(tmp_path, 'table = "line.csv"')
    table = net.node("line").waveform
    assert table.kind == "pressure"
    times = np.linspace(0.0, 1.0, 51)
    r = simulate_network(net, save_at=times, **TIGHT)
    on = np.isin(r.t, times)
    assert np.allclose(r.nodes["line"]["p_gauge"][on], table.value(r.t[on]), rtol=1e-13,
                       atol=1e-9)
    ref = scipy_fill(net, r.t[on], table.value, jump_times(net, 1.0))
    assert np.abs(r.nodes["box"]["p_gauge"][on] + P_ATM - ref).max() < 1e-7 * 150e3


@pytest.mark.parametrize("extra, match", [
    ('[components.c]\ntype = "cap"\nlaw = "thin_cap"\n[[connections]]\nfrom = "c"\n'
     'to = "line"\n', r"\[components.line\] held: a pressure source"),
    ('', r"\[components.line\] waveform: only a held chamber"),
])
def test_pressure_source_refusals(tmp_path, extra, match):
    (tmp_path / "flow.csv").write_text("time [s],rate [g/s]\n0,0\n1,1\n")
    modulation = 'table = "flow.csv"' if not extra else ""
    path = tmp_path / "bad.toml"
    path.write_text(SCENE.format(modulation=modulation) + extra)
    with pytest.raises(SceneError, match=match):
        load_scene(path)
