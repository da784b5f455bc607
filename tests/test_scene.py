"""Scenes: TOML parsing, the errors a user can make, and the `simulate` command."""

import json

import pytest
from click.testing import CliRunner

from metacap_sim.cli import _register, cli
from metacap_sim.errors import SceneError
from metacap_sim.laws.library import data_dir
from metacap_sim.network.scene_file import load_scene, scene_from_dict, shipped_scene_names

BASE = {
    "name": "t", "t1": "1 s",
    "components": {
        "pump": {"type": "pump", "free_flow": "1.5 L/min", "stall_pressure": "70 kPa"},
        "chamber": {"type": "chamber", "volume": "90 mL"},
        "cap": {"type": "cap", "law": "metacap_fig1"},
    },
    "connections": [{"from": "pump", "to": "chamber"}, {"from": "cap", "to": "chamber"}],
}


def variant(**changes):
    data = json.loads(json.dumps(BASE))
    for path, value in changes.items():
        *keys, last = path.split("__")
        node = data
        for k in keys:
            node = node[int(k)] if isinstance(node, list) else node[k]
        key = int(last) if isinstance(node, list) else last
        if value is None:
            del node[key]
        else:
            node[key] = value
    return data


def test_shipped_scenes_load_with_si_values():
    assert {"gripper_10mL", "gripper_90mL", "swimmer"} <= set(shipped_scene_names())
    g = load_scene("gripper_90mL")
    assert g.chamber.volume == pytest.approx(90e-6)
    pump = g.sources["pump"]
    assert pump.free_flow == pytest.approx(1.5e-3 / 60)
    assert pump.stall_pressure == pytest.approx(70e3)
    assert g.t1 == 5.0
    s = load_scene(data_dir() / "scenes" / "swimmer.toml")
    assert s.actuator.law.name == "bending_actuator"
    assert scene_from_dict(BASE).parameters()["chamber.volume"] == pytest.approx(90e-6)


@pytest.mark.parametrize("changes, words", [
    ({"components__chamber__volum": "90 mL"}, ["volum", "[components.chamber]", "volume"]),
    ({"components__chamber__volume": None}, ["missing parameter 'volume'"]),
    ({"components__chamber__volume": "-5 mL"}, ["volume", "> 0"]),
    ({"components__pump__stall_pressure": "70 kPaa"}, ["stall_pressure", "kpa"]),
    ({"components__pump__type": "pmp"}, ["pmp", "did you mean 'pump'"]),
    ({"connections__0__to": "chambr"}, ["chambr", "did you mean 'chamber'"]),
    ({"connections__1": {"from": "pump", "to": "cap"}}, ["cannot connect 'pump'"]),
    ({"modle": "hybrid"}, ["modle", "did you mean 'model'"]),
    ({"components__cap__law": "metacap_fig"}, ["metacap_fig1"]),
    ({"components__vent": {"type": "orifice", "conductance": "1 dm3/(s*bar)"}},
     ["vent", "dangling"]),
    ({"components__chamber__gas": "adiabatik"}, ["adiabatik", "isothermal, polytropic, energy"]),
    ({"components__pump__type": [1]}, ["type", "choose one of"]),
    ({"connections": 5}, ["connections", "array of tables"]),
    ({"components__chamber__pressure": "200 kPa"}, ["pressure", "below the cap's first peak"]),
    ({"connections__1": {"from": "chamber", "to": "ambient", "via": "ambient"}},
     ["cannot connect"]),
])
def test_bad_scenes_name_the_key(changes, words):
    with pytest.raises(SceneError) as err:
        scene_from_dict(variant(**changes))
    for word in words:
        assert word.lower() in str(err.value).lower()


def test_vent_through_an_orifice():
    data = variant(components__vent={"type": "orifice", "conductance": "0.5 dm3/(s*bar)"})
    data["connections"].append({"from": "chamber", "to": "ambient", "via": "vent"})
    scene = scene_from_dict(data)
    assert scene.vents["vent"].conductance == pytest.approx(0.5e-8)


def test_unknown_parameter_for_a_sweep():
    with pytest.raises(SceneError, match="chamber.volume"):
        load_scene("gripper_10mL").with_parameter("chamber.volumes", 1e-5)


@pytest.fixture(scope="module")
def runner():
    _register()
    return CliRunner()


def test_cli_simulate_json_by_name(runner, tmp_path):
    out = tmp_path / "g.csv"
    res = runner.invoke(cli, ["simulate", "gripper_10mL", "--t1", "1s", "--json", "-o",
                              str(out), "--plot", str(tmp_path / "g.png")])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert {"scene", "model", "solver", "t1_s", "stats", "events", "final"} <= set(doc)
    (event,) = doc["events"]
    assert {"t_s", "kind", "dv_before_m3", "dv_after_m3", "p_pa"} <= set(event)
    assert doc["stats"]["steps"] > 0
    header = out.read_text().splitlines()[1]
    assert header.startswith("t_s,p_gauge_pa,cap_dv_m3")
    assert (tmp_path / "g.png").stat().st_size > 1000


def test_cli_errors_are_one_line_exit_2(capsys):
    from metacap_sim.cli import main

    with pytest.raises(SystemExit) as code:
        main(["simulate", "gripper_9mL"])
    assert code.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gripper_90mL" in err[0]


def test_ambient_is_one_reservoir_for_every_device():
    """p0 is the network's alone: no device holds a copy, a network lists one path, and a
    pump under another ambient stalls at its stall pressure over that ambient (its flow
    takes the network's p0). The run at p0 = 90 kPa fills to the pump's stall."""
    from metacap_sim.network.description import Network

    scene = load_scene("gripper_90mL").with_parameter("p0", 9.0e4)
    assert not any(hasattr(d, "p0") for _, _, d in scene.devices())
    net = Network.from_scene(scene)
    assert [k for k in net.parameters() if k.endswith("p0")] == ["p0"]
    pump = scene.sources["pump"]
    assert pump.mass_flow(9.0e4 + pump.stall_pressure, 293.15, 0.0, net.p0) == 0.0
    assert pump.mass_flow(9.0e4, 293.15, 0.0, net.p0) > 0.0


# ---------------------------------------------------------------- one name per number
@pytest.mark.parametrize("name", shipped_scene_names())
def test_parameter_paths_are_the_scene_files_keys(name):
    """Every path of parameters() is <component>.<key> of a key its component's type takes in
    the scene schema (or p0), and fit reads a value of it in the schema's unit: one name and
    one unit per number, no alias."""
    import tomllib

    from metacap_sim.apps.fit import parse_parameter_value
    from metacap_sim.network.scene import SCHEMA, TOP_SCHEMA, parameter_unit, unit_scale

    scene = load_scene(name)
    if not hasattr(scene, "parameters"):
        pytest.skip(f"{type(scene).__name__} has no parameter paths")
    doc = tomllib.loads((data_dir() / "scenes" / f"{name}.toml").read_text(encoding="utf-8"))
    types = {c: t["type"] for c, t in doc["components"].items()}
    for path in scene.parameters():
        head, _, key = path.partition(".")
        if not key:
            assert path in TOP_SCHEMA, path
        else:
            assert key.removeprefix("orifice.") in SCHEMA[types[head]], path
        kind, unit = parameter_unit(path, scene)
        text = f"2 {unit}" if unit else "2"
        assert parse_parameter_value(path, text, scene=scene) == pytest.approx(
            2 * unit_scale(kind, unit)[1], rel=1e-12), path


def test_parameter_paths_have_no_alias():
    """The old internal names and field names are refused, naming the scene file's keys."""
    from metacap_sim.apps.fit import FitError, parse_parameter_value

    valve = load_scene("valve")
    for old in ("v0", "aperture.c", "supply.orifice.c", "supply.p0", "inertance"):
        with pytest.raises(SceneError, match=f"parameter '{old}'.*valid names: p0, "):
            valve.with_parameter(old, 1.0)
    with pytest.raises(FitError, match="'c' is not a number"):
        parse_parameter_value("aperture.c", "1 dm3/(s*bar)")
    assert valve.with_parameter("aperture.conductance", 2e-9).vents["aperture"].conductance \
        == 2e-9


def test_family_kinds_agree_with_the_scene_schema():
    """A family coordinate named like a cap's key has the schema's kind; the SI spelling of
    each kind is the units table's own SI unit (factor 1)."""
    from metacap_sim.laws.family import _SI_SPELLING, KNOWN_KINDS
    from metacap_sim.network.scene import SCHEMA
    from metacap_sim.units import unit_factor

    shared = set(KNOWN_KINDS) & set(SCHEMA["cap"])
    assert shared == {"thickness", "radius"}
    assert all(KNOWN_KINDS[k] == SCHEMA["cap"][k][0] for k in shared)
    assert KNOWN_KINDS["chamber"] == SCHEMA["chamber"]["volume"][0]
    assert all(unit_factor(unit, kind) == 1.0 for kind, unit in _SI_SPELLING.items())


def test_tube_balance_is_a_scene_key():
    """A tube's `balance` reaches its law: the Fanno balance (the default) carries less flow
    than the friction-only law at the same pressures (its acceleration term); a wrong name is
    one line naming the key and the choices."""
    import tomllib

    text = (data_dir() / "scenes" / "swimmer_channel.toml").read_text()
    doc = tomllib.loads(text)
    assert "balance" not in doc["components"]["channel"]
    fanno = load_scene("swimmer_channel").edges[0].device
    doc["components"]["channel"]["balance"] = "friction"
    friction = scene_from_dict(doc).edges[0].device
    assert (fanno.balance, friction.balance) == ("fanno", "friction")
    from metacap_sim.physics.species import air

    gas = air()
    q_fanno = fanno.edge_flow(131325.0, 101325.0, gas, gas)
    q_friction = friction.edge_flow(131325.0, 101325.0, gas, gas)
    assert 0 < q_fanno < q_friction
    doc["components"]["channel"]["balance"] = "fano"
    with pytest.raises(SceneError, match=r"\[components.channel\]: tube balance = 'fano'"):
        scene_from_dict(doc)
