"""The syringe pump: a network node whose rigid volume shrinks at a set rate,
V(t) = V0 - Q min(t, stroke / Q), holding its own gas.

Closed forms on one network (one compile) of four independent parts:
- ``alone``: an isothermal closed syringe, p V = p0 V0;
- ``adiabatic``: an adiabatic closed syringe, p V^gamma = p0 V0^gamma;
- ``push`` -> ``box``: a syringe on a rigid chamber through a wide orifice, pushed slowly:
  equal pressures and p (V_s + V_c) = p0 (V_s0 + V_c);
- ``driver`` -> ``gripper``: a syringe on the shipped gripper cap's 90 mL chamber, which snaps
  at its stability limit (DESIGN.md section 1) with the chamber's own gas.
Then the guide's device (data/scenes/own_device.toml and the Python of
docs/guide/own_device.md, one structure) and the refusals of bad inputs (no compile).
"""

import re
from pathlib import Path

import numpy as np
import pytest

import metacap_sim as m
from metacap_sim.errors import SceneError
from metacap_sim.physics.flow import Orifice
from metacap_sim.solve.run import jump_times
from metacap_sim.network.scene_file import scene_from_dict
from metacap_sim.units import GAMMA_AIR, P_ATM, R_AIR, T_REF

ROOT = Path(__file__).resolve().parent.parent
LAW = m.get_law("metacap_fig1")
ML = 1e-6
T1 = 50.0
V_C = 90 * ML  # the gripper's chamber
DRIVER = dict(volume=60 * ML, rate=1 * ML, stroke=49 * ML)


def closed_forms_network():
    wide = Orifice(conductance=1e-7)  # 10 dm^3/(s bar): the two volumes equalise in ~0.1 ms
    return m.Network(nodes=(
        m.Node("alone", 20 * ML, rate=0.4 * ML, stroke=15 * ML),
        m.Node("adiabatic", 20 * ML, gas="adiabatic", rate=0.4 * ML, stroke=10 * ML),
        m.Node("push", 20 * ML, rate=0.4 * ML, stroke=10 * ML),
        m.Node("box", 20 * ML),
        m.Node("driver", **DRIVER),
        m.Node("gripper", V_C, caps=(("cap", m.Cap(LAW)),)),
    ), edges=(m.Edge("o1", "push", "box", wide), m.Edge("o2", "driver", "gripper", wide)),
        t1=T1, name="syringe_closed_forms")


@pytest.fixture(scope="module")
def closed():
    # kvaerno5: the wide orifices make the system stiff (tsit5 would need ~1e5 steps)
    return m.simulate_network(closed_forms_network(), solver="kvaerno5", max_steps=20_000)


def absolute(res, name):
    return res.nodes[name]["p_gauge"] + P_ATM


def test_isothermal_closed_syringe(closed):
    p, v = absolute(closed, "alone"), closed.nodes["alone"]["volume"]
    expected_v = 20 * ML - 0.4 * ML * np.minimum(closed.t, 15 / 0.4)
    assert np.max(np.abs(v / expected_v - 1)) < 1e-12
    assert np.max(np.abs(p * v / (P_ATM * 20 * ML) - 1)) < 1e-9
    assert closed.t[-1] == T1 and v[-1] == pytest.approx(5 * ML, rel=1e-12)  # stroke's end


def test_adiabatic_closed_syringe(closed):
    p, v = absolute(closed, "adiabatic"), closed.nodes["adiabatic"]["volume"]
    assert np.max(np.abs(p * v**GAMMA_AIR / (P_ATM * (20 * ML) ** GAMMA_AIR) - 1)) < 1e-8
    t = closed.nodes["adiabatic"]["temperature"]  # T V^(gamma - 1) = const too
    assert np.max(np.abs(t * v ** (GAMMA_AIR - 1) / (T_REF * (20 * ML) ** (GAMMA_AIR - 1))
                         - 1)) < 1e-8


def test_slow_push_into_rigid_chamber(closed):
    ps, pc = absolute(closed, "push"), absolute(closed, "box")
    vs = closed.nodes["push"]["volume"]
    assert np.max(np.abs(ps / pc - 1)) < 1e-6
    assert np.max(np.abs(pc * (vs + 20 * ML) / (P_ATM * 40 * ML) - 1)) < 1e-6
    assert pc[-1] == pytest.approx(P_ATM * 40 / 30, rel=1e-6)  # after the 10 mL stroke


def test_mass_conserved_over_nodes(closed):
    per_node = {n: closed.nodes[n]["mass"].sum(axis=1) for n in closed.nodes}
    m0 = {n: v[0] for n, v in per_node.items()}
    for pair in (("alone",), ("adiabatic",), ("push", "box"), ("driver", "gripper")):
        total = sum(per_node[n] for n in pair)
        assert np.max(np.abs(total / sum(m0[n] for n in pair) - 1)) < 1e-12, pair
    assert m0["driver"] == pytest.approx(P_ATM * DRIVER["volume"] / (R_AIR * T_REF), rel=1e-12)


def test_syringe_snaps_the_gripper_cap(closed):
    """The cap snaps at the stability limit of its own chamber (the hybrid model: a cap is
    quasi-static, so during its snap the gas behind an edge cannot follow), at the closed
    chamber's onset and landing, and when the closed form of the whole gas says."""
    (snap,) = closed.events
    assert snap["kind"] == "snap" and snap["node"] == "gripper"
    own = m.predict_snap(LAW, V_C)
    assert snap["p_pa"] == pytest.approx(own.onset_p[0], rel=1e-4)
    assert snap["dv_before_m3"] == pytest.approx(own.onset_dv[0], rel=1e-4)
    assert snap["dv_after_m3"] == pytest.approx(own.post_dv[0], rel=1e-4)
    # the whole gas at the snap: p_s V_s(t) + p (V_c + x) = p0 (V_s0 + V_c), with the
    # syringe a little ahead of the chamber: the orifice's lag, ~5e-6 of p on the way and
    # 4e-5 at the fold, where the cap's compliance grows without bound and draws more flow
    k = np.flatnonzero(closed.t == snap["t_s"])[0]
    p, p_s = P_ATM + snap["p_pa"], absolute(closed, "driver")[k]
    v_s = closed.nodes["driver"]["volume"][k]
    assert 0 < p_s / p - 1 < 1e-4
    assert p_s * v_s + p * (V_C + snap["dv_before_m3"]) == pytest.approx(
        P_ATM * (DRIVER["volume"] + V_C), rel=1e-12)
    # ... and one pressure in the closed form puts the snap time within that lag
    v_s = P_ATM * (DRIVER["volume"] + V_C) / p - V_C - own.onset_dv[0]
    assert snap["t_s"] == pytest.approx((DRIVER["volume"] - v_s) / DRIVER["rate"], rel=2e-5)
    # the onset of the combined volume differs by more than the tolerance: the test tells
    combined = m.predict_snap(LAW, V_C + v_s).onset_p[0]
    assert abs(combined / own.onset_p[0] - 1) > 1e-4


def test_stroke_ends_are_jump_times():
    net = closed_forms_network()
    assert jump_times(net, T1).tolist() == pytest.approx([25.0, 37.5, 49.0])
    assert jump_times(net, 30.0).tolist() == pytest.approx([25.0])
    # a default stroke follows the volume: 99 % of it
    free = m.Network(nodes=(m.Node("s", 20 * ML, rate=1 * ML),))
    assert jump_times(free, 100.0).tolist() == pytest.approx([19.8])
    assert free.with_parameter("s.volume", 10 * ML).node("s").syringe_stroke == \
        pytest.approx(9.9 * ML)


def test_parameters_of_a_syringe():
    net = closed_forms_network()
    prm = net.parameters()
    assert prm["driver.rate"] == DRIVER["rate"] and prm["driver.stroke"] == DRIVER["stroke"]
    faster = net.with_parameter("driver.rate", 2 * ML)
    assert faster.node("driver").rate == 2 * ML
    assert faster.structure_key() == net.structure_key()  # a sweep of the rate: no compile
    assert "box.rate" not in prm  # a chamber is no syringe


# ------------------------------------------------------------------ the guide's device
GUIDE = ROOT / "docs" / "guide" / "own_device.md"


@pytest.fixture(scope="module")
def device():
    return m.load_scene("own_device")


@pytest.fixture(scope="module")
def device_run(device):
    return m.simulate(device)


def test_own_device_scene_snaps(device_run):
    snaps = [e for e in device_run.events if e["kind"] == "snap"]
    assert len(snaps) == 1 and snaps[0]["element"] == "cap"
    own = m.predict_snap(LAW, 30 * ML)
    assert snaps[0]["p_pa"] == pytest.approx(own.onset_p[0], rel=1e-4)
    assert 10.0 < snaps[0]["t_s"] < 20.0  # before the stroke ends
    final = [device_run.final()["nodes"][n]["p_gauge_pa"] for n in ("syringe", "chamber",
                                                                   "finger")]
    assert np.ptp(final) < 1.0  # at rest after the stroke: one pressure
    mass = sum(device_run.nodes[n]["mass"].sum(axis=1) for n in device_run.nodes)
    assert np.max(np.abs(mass / mass[0] - 1)) < 1e-12


def _guide_python():
    """The guide's Python blocks that build and run the device, in order."""
    blocks = re.findall(r"```python\n(.*?)```", GUIDE.read_text(encoding="utf-8"), re.S)
    assert blocks, "docs/guide/own_device.md has no Python block"
    return blocks


def test_guide_shows_the_scene_file():
    shown = re.search(r"`data/scenes/own_device.toml`:\n\n```toml\n(.*?)```",
                      GUIDE.read_text(encoding="utf-8"), re.S)
    text = (ROOT / "data" / "scenes" / "own_device.toml").read_text(encoding="utf-8")
    assert shown and text.endswith(shown.group(1))  # the file: its header comment, then this


def test_guide_python_builds_the_scene_file(device, device_run, tmp_path, monkeypatch):
    """The guide's hand-built Network is the scene file's network (same numbers, same
    structure: so the same compiled program, and its run repeats the scene's)."""
    monkeypatch.chdir(tmp_path)
    space = {}
    for block in _guide_python():
        exec(compile(block, str(GUIDE), "exec"), space)  # noqa: S102 - the docs' own code
    net = space["net"]
    assert net.parameters() == device.parameters()
    assert net.structure_key() == device.structure_key()
    res = space["res"]
    assert [e["t_s"] for e in res.events] == pytest.approx(
        [e["t_s"] for e in device_run.events], rel=1e-9)
    assert (tmp_path / "own_device_snap.png").is_file()
    faster = m.simulate(net.with_parameter("syringe.rate", 3 * ML))  # as the guide says
    assert faster.stats["compile_s"] == 0.0
    assert faster.events[0]["t_s"] < 40 / 3 < device_run.events[0]["t_s"]


# ------------------------------------------------------------------ refusals
def one_line(err):
    return "\n" not in str(err.value)


@pytest.mark.parametrize("kwargs, words", [
    ({"rate": -1 * ML}, ("rate", ">= 0")),
    ({"rate": 1 * ML, "stroke": 25 * ML}, ("stroke", "between 0 and", "20 mL")),
    ({"rate": 1 * ML, "stroke": 20 * ML}, ("stroke", "between 0 and")),
    ({"rate": 1 * ML, "stroke": 0.0}, ("stroke", "between 0 and")),
    ({"stroke": 5 * ML}, ("stroke", "rate")),
    ({"rate": 1 * ML, "caps": (("cap", m.Cap(LAW)),)}, ("syringe", "no cap", "'cap'")),
    ({"rate": float("nan")}, ("rate",)),
])
def test_bad_python_syringe(kwargs, words):
    with pytest.raises(SceneError) as err:
        m.Node("syringe", 20 * ML, **kwargs)
    assert one_line(err) and "[components.syringe]" in str(err.value)
    for word in words:
        assert word in str(err.value)


def test_bad_parameter_value_refused():
    net = m.Network(nodes=(m.Node("s", 20 * ML, rate=1 * ML),))
    with pytest.raises(SceneError, match=r"\[components.s\] rate .* must be >= 0"):
        net.with_parameter("s.rate", -1 * ML)


def toml_doc(**syringe):
    return {"components": {
        "syringe": {"type": "syringe_pump", "volume": "20 mL", "rate": "1 mL/s", **syringe},
        "chamber": {"type": "chamber", "volume": "90 mL"},
        "cap": {"type": "cap", "law": "metacap_fig1"},
        "needle": {"type": "orifice", "conductance": "1 dm3/(s*bar)"}},
        "connections": [{"from": "syringe", "to": "chamber", "via": "needle"},
                        {"from": "cap", "to": "chamber"}]}


def test_scene_file_syringe():
    net = scene_from_dict(toml_doc(rate="60 mL/min", stroke="5 mL"))
    syringe = net.node("syringe")
    assert syringe.rate == pytest.approx(1e-6) and syringe.stroke == pytest.approx(5e-6)
    assert net.edges[0].a == "syringe" and net.node("chamber").cap[0] == "cap"
    bare = scene_from_dict(toml_doc(rate=30))  # a bare number: mL/min
    assert bare.node("syringe").rate == pytest.approx(0.5e-6) and bare.node("syringe").stroke \
        is None


@pytest.mark.parametrize("change, words", [
    ({"rate": "-1 mL/s"}, ("[components.syringe] rate", ">= 0")),
    ({"stroke": "30 mL"}, ("[components.syringe] stroke", "between 0 and", "20 mL")),
    ({"rate": "1 g/s"}, ("[components.syringe] rate", "volume_rate unit", "mL/min")),
    ({"rate": "1 L/min", "speed": 1}, ("unknown key 'speed'", "syringe_pump")),
])
def test_bad_scene_file_syringe(change, words):
    with pytest.raises(SceneError) as err:
        scene_from_dict(toml_doc(**change))
    assert one_line(err)
    for word in words:
        assert word in str(err.value)


def test_scene_file_cap_on_syringe_refused():
    doc = toml_doc()
    doc["connections"][1] = {"from": "cap", "to": "syringe"}
    doc["components"]["chamber"] = {"type": "chamber", "volume": "90 mL"}
    with pytest.raises(SceneError) as err:
        scene_from_dict(doc)
    assert one_line(err) and "[components.syringe]" in str(err.value)
    assert "no cap" in str(err.value)
