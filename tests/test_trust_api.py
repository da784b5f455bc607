"""Issue 9, "Trust every number", from Python: sweeps validated like scenes (item 3), the
options of the solvers checked (item 10), and what NumPy users pass accepted, the rest refused
with a MetacapError that is also a TypeError or ValueError (item 12).

No test here runs a solver: every error is raised before anything is compiled."""

import numpy as np
import pytest

from metacap_sim import (Cap, Chamber, MetacapError, Orifice, Pump, RegulatedSupply, Scene,
                         SceneError, Valve, couple, get_law, load_scene, predict_snap, simulate, sweep)
from metacap_sim.network.description import Network
from metacap_sim.solve.run import simulate_network
from metacap_sim.errors import InputTypeError
from metacap_sim.physics.gas import IdealGas
from metacap_sim.apps.valve import dynamic_cycle, dynamic_runs, quasistatic_cycle, valve_scene


@pytest.fixture(scope="module")
def gripper():
    return load_scene("gripper_90mL")


@pytest.fixture(scope="module")
def fig1():
    return get_law("metacap_fig1")


def raises(kind, call, *words):
    """Run ``call``; it must raise ``kind`` (a MetacapError) with a one-line message holding
    every word of ``words``. Returns the message."""
    with pytest.raises(kind) as err:
        call()
    message = str(err.value)
    assert isinstance(err.value, MetacapError)
    assert "\n" not in message
    for word in words:
        assert word in message, message
    return message


# ---------------------------------------------------------------------------- item 3: sweeps
@pytest.mark.parametrize("parameter, values, words", [
    ("chamber.volume", [1e-5, 2e-5, 3e-5, -1e-5], ["chamber.volume[3]", "-1e-05", "> 0"]),
    ("chamber.volume", [1e-5, 0.0], ["chamber.volume[1]", "volume"]),
    ("chamber.volume", [np.nan], ["chamber.volume[0]", "nan"]),
    ("v0", [1e-5], ["v0", "valid names", "chamber.volume"]),  # no alias: the scene file key
    ("pump.free_flow", [2e-5, -1e-5], ["pump.free_flow[1]", "free_flow", "> 0"]),
    ("chamber.pressure", [0.0, 1e6], ["chamber.pressure[1]", "first peak"]),
    ("cap.inertance", [1e3, -1.0], ["cap.inertance[1]", "inertance"]),
    ("chamber.n", [1.4, 0.5], ["chamber.n[1]", ">= 1"]),
    ("p0", [0.0], ["p0[0]", "> 0"]),
])
def test_sweep_values_pass_the_scene_checks(gripper, parameter, values, words):
    raises(SceneError, lambda: sweep(gripper, 1.0, parameter, values), *words)


@pytest.mark.parametrize("values, kind, words", [
    ([], SceneError, ["chamber.volume", "at least one"]),
    ([[1e-5, 2e-5]], SceneError, ["chamber.volume", "1-D"]),
    ("10 mL", InputTypeError, ["chamber.volume", "string"]),
    ([1e-5, "x"], InputTypeError, ["chamber.volume", "not a number"]),
])
def test_sweep_values_must_be_numbers(gripper, values, kind, words):
    raises(kind, lambda: sweep(gripper, 1.0, "chamber.volume", values), *words)


def test_sweep_gated_vent_threshold_and_device_orifice(valve):
    scene = valve_scene(valve, 1e-5)
    raises(SceneError, lambda: sweep(scene, 1.0, "aperture.opens_above", [5e-6, 1.0]),
           "aperture.opens_above[1]", "inside the cap's table")
    raises(SceneError, lambda: sweep(scene, 1.0, "aperture.b", [0.3, 1.5]),
           "aperture.b[1]", "[0, 1)")


def test_scene_with_parameter_rebuilds_and_validates(gripper):
    bigger = gripper.with_parameter("chamber.volume", np.float32(2e-5))
    assert bigger.chamber.volume == pytest.approx(2e-5) and type(bigger.chamber.volume) is float
    assert gripper.with_parameter("pump.free_flow", 1e-5).sources["pump"].free_flow == 1e-5
    assert gripper.chamber.volume == pytest.approx(90e-6)  # the original is unchanged
    raises(SceneError, lambda: gripper.with_parameter("pump.free_flow", -1.0), "free_flow")


def test_the_one_chamber_segment_budget_is_gone(gripper):
    """Every ODE-level scene runs on the network engine, which restarts after every event
    without a segment budget: ``max_segments`` is no option of simulate or sweep."""
    from metacap_sim import sweep

    with pytest.raises(TypeError, match="max_segments"):
        simulate(gripper, max_segments=4)
    raises(InputTypeError, lambda: sweep(gripper, None, "chamber.volume", [1e-5],
                                         max_segments=4), "max_segments", "valid options")


# ---------------------------------------------------------------------------- item 10: options
@pytest.mark.parametrize("options, kind, words", [
    ({"max_steps": 0}, SceneError, ["max_steps = 0", ">= 1"]),
    ({"max_steps": -5}, SceneError, ["max_steps = -5", ">= 1"]),
    ({"max_steps": 2.5}, SceneError, ["max_steps", "integer"]),
    ({"max_steps": "100"}, InputTypeError, ["max_steps"]),
    ({"rtol": 0.0}, SceneError, ["rtol", "(0, 1)"]),
    ({"rtol": 2.0}, SceneError, ["rtol", "(0, 1)"]),
    ({"atol": 1.0}, SceneError, ["atol", "(0, 1)"]),
    ({"atol": np.nan}, SceneError, ["atol", "(0, 1)"]),
    ({"t1": "1"}, InputTypeError, ["t1", "string"]),
    ({"solver": 5}, SceneError, ["solver", "choose one of"]),
    ({"model": ""}, SceneError, ["model", "hybrid"]),
])
def test_simulate_options_are_checked(gripper, options, kind, words):
    raises(kind, lambda: simulate(gripper, **options), *words)
    raises(kind, lambda: simulate_network(Network.from_scene(gripper), **options), *words)
    options = {"t1": 1.0, **options}
    t1 = options.pop("t1")
    raises(kind, lambda: sweep(gripper, t1, "chamber.volume", [1e-5], **options), *words)


def test_network_run_checks_tolerances_and_parameters(gripper):
    net = Network.from_scene(gripper)
    raises(SceneError, lambda: simulate_network(net, 0.5, rtol=0.0), "rtol")
    raises(SceneError, lambda: simulate_network(net, 0.5, atol=-1e-9), "atol")
    raises(SceneError, lambda: simulate_network(net, 0.5, params={"chamber.volume": -1e-5}),
           "volume", "> 0")
    raises(SceneError, lambda: simulate_network(net, 0.5, params={"chamber.volum": 1e-5}),
           "chamber.volume")
    assert net.with_parameters({"chamber.volume": 2e-5}).parameters()["chamber.volume"] == 2e-5


def test_simulate_and_sweep_refuse_other_objects(gripper):
    raises(InputTypeError, lambda: simulate("gripper_90mL"), "Scene")
    raises(InputTypeError, lambda: sweep(gripper, 1.0, "chamber.volume", [1e-5], rtl=1e-6),
           "rtl", "rtol")
    with pytest.raises(TypeError):
        sweep(gripper, 1.0, 3, [1e-5])


def test_valve_dynamic_entry_points_check_their_options(valve):
    raises(SceneError, lambda: dynamic_runs(valve, 1e-5, model="quasistatic"), "hybrid")
    raises(SceneError, lambda: dynamic_runs(valve, 1e-5, cycles=0), "cycles", ">= 1")
    raises(SceneError, lambda: dynamic_runs(valve, 1e-5, skip=1.5), "skip", "integer")
    raises(InputTypeError, lambda: dynamic_runs(valve, 1e-5, cycles="4"), "cycles")
    raises(SceneError, lambda: dynamic_runs(valve, 1e-5, max_steps=0), "max_steps")
    raises(InputTypeError, lambda: dynamic_runs(valve, 1e-5, solvr="tsit5"), "solvr")
    raises(SceneError, lambda: dynamic_runs(valve, 1e-5, inertance=-1.0), "inertance")
    raises(SceneError, lambda: dynamic_cycle(valve, 1e-5, canister=0.0), "canister", "> 0")
    raises(InputTypeError, lambda: dynamic_runs("valve", 1e-5), "Valve")
    raises(InputTypeError, lambda: valve_scene(valve, "1e-5"), "inflow", "string")
    raises(InputTypeError, lambda: quasistatic_cycle(valve, "1e-5"), "inflow", "string")
    vacuum = RegulatedSupply(-2e5, Orifice(1e-10))
    raises(SceneError, lambda: quasistatic_cycle(valve, vacuum), "pressure = -200000 Pa",
           "above vacuum")
    co2 = RegulatedSupply(50e3, Orifice(1e-10), species="co2")
    raises(SceneError, lambda: quasistatic_cycle(valve, co2), "delivers co2", "valve's gas")


# ---------------------------------------------------------------------------- item 12: types
def test_predict_snap_takes_names_and_numpy_numbers(fig1):
    ref = predict_snap(fig1, 10e-6, gas=IdealGas(1.4))
    for law, v0, gas in (("metacap_fig1", 10e-6, "polytropic"),
                         (fig1, np.float32(10e-6), IdealGas(1.4)),
                         (fig1, np.array(10e-6), "polytropic")):
        got = predict_snap(law, v0, gas=gas)
        np.testing.assert_allclose(got.de_total, ref.de_total, rtol=1e-6)
        assert got.gas == "polytropic"
    assert predict_snap(fig1, 10e-6, gas="isothermal").gas == "isothermal"


@pytest.mark.parametrize("call, kind, words", [
    (lambda law: predict_snap(law, "10"), InputTypeError, ["V0", "string", "m^3"]),
    (lambda law: predict_snap(law, ["1e-5"]), InputTypeError, ["V0", "m^3"]),
    (lambda law: predict_snap(law, None), InputTypeError, ["V0"]),
    (lambda law: predict_snap(law, True), InputTypeError, ["V0"]),
    (lambda law: predict_snap(law, 1e-5, gas=1.4), InputTypeError, ["gas", "IdealGas"]),
    (lambda law: predict_snap(law, 1e-5, gas="vdw"), SceneError, ["vdw", "isothermal"]),
    (lambda law: predict_snap(3.0, 1e-5), InputTypeError, ["law", "PVLaw"]),
    (lambda law: predict_snap("metacap_fig", 1e-5), MetacapError, ["metacap_fig1"]),
    (lambda law: predict_snap(law, 1e-5, p0="1 bar"), InputTypeError, ["P0"]),
])
def test_predict_snap_refuses_wrong_types(fig1, call, kind, words):
    raises(kind, lambda: call(fig1), *words)


def test_components_take_names_and_numpy_numbers(fig1):
    assert Cap("metacap_fig1").law.name == "metacap_fig1"
    for volume in (np.float32(1e-5), np.array(1e-5), np.int64(1)):
        chamber = Chamber(volume)
        assert type(chamber.volume) is float and chamber.volume == pytest.approx(float(volume))
    pump = Pump(np.float64(2e-5), np.float32(7e4))
    assert type(pump.stall_pressure) is float
    assert type(Orifice(np.float32(2e-9)).conductance) is float
    valve = Valve("valve_cap", np.float32(100e-6), Orifice(2e-9, b=0.3))
    assert valve.law.name == "valve_cap" and type(valve.chamber) is float
    res = couple("swimmer_cap", "bending_actuator", gas_volume=np.float32(20e-6),
                 gas="isothermal")
    assert res.fluid == "gas"


@pytest.mark.parametrize("call, kind, words", [
    (lambda law: Cap(["metacap_fig1"]), InputTypeError, ["[cap] law", "PVLaw"]),
    (lambda law: Cap(law, inertance="1e3"), InputTypeError, ["inertance", "string"]),
    (lambda law: Chamber("10"), InputTypeError, ["[chamber] volume", "string", "m^3"]),
    (lambda law: Chamber([1e-5]), InputTypeError, ["[chamber] volume", "one number"]),
    (lambda law: Chamber(None), InputTypeError, ["[chamber] volume"]),
    (lambda law: Orifice("2e-9"), InputTypeError, ["conductance", "string"]),
    (lambda law: RegulatedSupply(float("nan"), Orifice(2e-9)), SceneError,
     ["supply pressure", "finite"]),
    (lambda law: Valve(law, 100e-6, 2e-9), InputTypeError, ["orifice", "Orifice"]),
    (lambda law: Valve(get_law("valve_cap"), "100 mL", Orifice(2e-9)), InputTypeError,
     ["chamber", "string"]),
    (lambda law: Scene(Chamber(1e-5), law), InputTypeError, ["[scene] cap", "Cap"]),
    (lambda law: Scene("chamber", Cap(law)), InputTypeError, ["[scene] chamber", "Chamber"]),
    (lambda law: Scene(Chamber(1e-5), Cap(law), sources={"pump": 1.0}), InputTypeError,
     ["sources", "Pump"]),
    (lambda law: Scene(Chamber(1e-5), Cap(law), model="inertia"), SceneError, ["inertial"]),
    (lambda law: Scene(Chamber(1e-5), Cap(law), t1="1 s"), InputTypeError, ["t1", "string"]),
    (lambda law: couple(law, 3), InputTypeError, ["actuator", "PVLaw"]),
    (lambda law: couple(law, "bending_actuator", gas_volume="1e-5"), InputTypeError,
     ["gas volume"]),
])
def test_components_refuse_wrong_types(fig1, call, kind, words):
    raises(kind, lambda: call(fig1), *words)


def test_type_errors_are_type_errors_and_value_errors_value_errors(fig1):
    with pytest.raises(TypeError):
        Chamber("10")
    with pytest.raises(ValueError):
        Chamber(-1e-5)
    with pytest.raises(TypeError):
        predict_snap(fig1, "10")


def test_co2_canister_delivers_its_content_and_the_chamber_counts_it_by_its_gas_constant():
    """A 0.05 g canister emptied into a 100 mL chamber closed by a stiff cap: the delivered
    total is 0.05 g of CO2 (not its air equivalent, 1.52x), and the chamber's content obeys
    p V = (m_air R_air + m_CO2 R_CO2) T (isothermal), where a rigid chamber would gain
    R_CO2 m T / V = 27.69 kPa."""
    from metacap_sim import scene_from_dict, simulate
    from metacap_sim.units import P_ATM, R_AIR, R_CO2, T_REF

    doc = {"name": "co2", "model": "hybrid", "t1": "20 s", "components": {
        "can": {"type": "co2_canister", "mass": "0.05 g", "pressure": "100 kPa",
                "conductance": "0.01 dm3/(s*bar)"},
        "chamber": {"type": "chamber", "volume": "100 mL", "gas": "isothermal"},
        "cap": {"type": "cap", "law": "thick_cap"}},
        "connections": [{"from": "can", "to": "chamber"}, {"from": "cap", "to": "chamber"}]}
    res = simulate(scene_from_dict(doc), 20.0)  # the network engine: a mass per species
    chamber = res.nodes["chamber"]
    assert res.flows["can"]["delivered"][-1] == pytest.approx(0.05e-3, rel=1e-6)
    m_air0 = P_ATM * chamber["volume"][0] / (R_AIR * T_REF)
    assert chamber["mass"][-1] == pytest.approx([m_air0, 0.05e-3], rel=1e-6)
    p_end = P_ATM + chamber["p_gauge"][-1]
    assert p_end * chamber["volume"][-1] == pytest.approx(
        (m_air0 * R_AIR + 0.05e-3 * R_CO2) * T_REF, rel=1e-6)
    assert R_CO2 * 0.05e-3 * T_REF / 100e-6 == pytest.approx(27.69e3, rel=1e-3)
