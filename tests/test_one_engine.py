"""Issue 19, "one engine, one law, one name": the defects the two engines' drift caused.

- A mixture's internal energy is that of its species, U = sum_i m_i cv_i T.
- ``final`` is the state at t1, also when the output times stop short of it.
- A one-chamber scene fed CO2 counts its CO2 as CO2.
- ``sweep`` follows the levels: the quadrature's sweep is one vectorised pass whose results
  are those of ``simulate`` value by value.
"""

import numpy as np
import pytest
from pytest import approx as rel

from metacap_sim import simulate, sweep
from metacap_sim.physics.flow import CO2Canister, ConstantMassFlow, Orifice
from metacap_sim.network.description import Feed, Network, Node
from metacap_sim.solve.run import simulate_network
from metacap_sim.network.scene import Cap, Chamber, Scene
from metacap_sim.network.scene_file import load_scene
from metacap_sim.physics.species import species_arrays
from metacap_sim.units import P_ATM, R_AIR, T_REF

TIGHT = {"rtol": 1e-10, "atol": 1e-12}
Q_CO2, V_BOX, T1 = 1e-4, 100e-6, 1.0  # 0.1 g/s of CO2 into 100 mL of air for 1 s


def co2_fill():
    """A rigid adiabatic box of air fed CO2 at T_REF."""
    return Network(nodes=(Node("box", V_BOX, gas="adiabatic"),),
                   sources=(Feed("co2", "box", ConstantMassFlow(Q_CO2, species="co2",
                                                                temperature=T_REF)),),
                   name="co2_fill", t1=T1)


@pytest.fixture(scope="module")
def co2_into_adiabatic_air():
    times = np.linspace(0.0, T1, 11)
    return times, simulate_network(co2_fill(), save_at=times, **TIGHT)


def test_co2_into_adiabatic_air_follows_the_ideal_mixture_energy(co2_into_adiabatic_air):
    """A rigid adiabatic box of air fed CO2 at T_in: U = U0 + cp_CO2 T_in q t with
    U = (m_air cv_air + m_CO2 cv_CO2) T and p V = (m_air R_air + m_CO2 R_CO2) T."""
    times, res = co2_into_adiabatic_air
    r, gamma, cp, _ = species_arrays()
    cv = cp - r
    m_air = P_ATM * V_BOX / (R_AIR * T_REF)
    m_co2 = Q_CO2 * times
    energy = m_air * cv[0] * T_REF + cp[1] * T_REF * m_co2
    temperature = energy / (m_air * cv[0] + m_co2 * cv[1])
    pressure = (m_air * r[0] + m_co2 * r[1]) * temperature / V_BOX
    box = res.nodes["box"]
    i = np.searchsorted(res.t, times)
    assert box["mass"][i, 1] == rel(m_co2, rel=1e-9, abs=1e-15)
    assert box["temperature"][i] == rel(temperature, rel=1e-8)
    assert box["p_gauge"][i] + P_ATM == rel(pressure, rel=1e-8)
    # the start gas's gamma kept in U (the old model) would read far higher: the test can
    # tell the two apart
    wrong = P_ATM + (gamma[0] - 1.0) * cp[1] * T_REF * Q_CO2 * T1 / V_BOX
    assert abs(wrong / pressure[-1] - 1.0) > 0.05


def test_final_is_the_state_at_t1_when_the_times_stop_short(co2_into_adiabatic_air):
    """Output times up to 0.5 s of a 1 s run: ``final`` is still the state at t1."""
    _, full = co2_into_adiabatic_air
    short = simulate_network(co2_fill(), save_at=np.linspace(0.0, 0.5, 6), **TIGHT)
    assert short.t[-1] == rel(0.5)
    fin, ref = short.final(), full.final()
    assert fin["t_s"] == T1
    assert fin["p_gauge_pa"] == rel(ref["p_gauge_pa"], rel=1e-9)
    assert fin["p_gauge_pa"] == rel(full.nodes["box"]["p_gauge"][-1], rel=1e-9)
    assert fin["nodes"]["box"]["mass_kg"]["co2"] == rel(Q_CO2 * T1, rel=1e-9)
    assert short.to_dict()["final"]["t_s"] == T1


def test_final_of_a_cap_scene_at_t1_with_short_times():
    """The gripper with output times before its end: ``final`` is the state at t1 (its cap
    volume the run's last one) and the series end where the user asked."""
    scene = load_scene("gripper_10mL")
    net = Network.from_scene(scene)
    full = simulate_network(net)
    short = simulate_network(net, save_at=np.linspace(0.0, 0.6 * net.t1, 4))
    assert short.t[-1] < net.t1
    assert short.final()["t_s"] == net.t1
    assert short.final()["cap_dv_m3"] == rel(full.final()["cap_dv_m3"], rel=1e-7)
    assert short.final()["p_gauge_pa"] == rel(full.nodes["chamber"]["p_gauge"][-1], rel=1e-7)


def test_one_chamber_co2_canister_counts_its_co2():
    """A chamber with a cap fed by a CO2 canister: the CO2 is reported as CO2 and the air
    keeps its start mass (the one-chamber engine counted the CO2 as air)."""
    law = load_scene("gripper_10mL").cap.law
    scene = Scene(chamber=Chamber(volume=50e-6), cap=Cap(law),
                  sources={"canister": CO2Canister(pressure=60e3,
                                                   orifice=Orifice(conductance=2e-10))},
                  t1=0.5, model="auto")
    res = simulate(scene)
    fin = res.final()
    masses = fin["nodes"]["chamber"]["mass_kg"]
    air0 = P_ATM * 50e-6 / (R_AIR * T_REF)
    assert masses["air"] == rel(air0, rel=1e-9)
    assert masses["co2"] > 0.05 * air0
    assert fin["gas_mass_kg"] == rel(masses["air"] + masses["co2"], rel=1e-12)


def test_a_run_that_ends_before_the_snap_says_how_close_it_came(run_cli):
    """gripper_90mL stopped at 1 s: the line names the pressure reached, the stability-onset
    pressure of the algebraic snap on 90 mL, and a time estimate beyond t1."""
    from metacap_sim.levels.snap import predict_snap

    code, out, err = run_cli("simulate", "gripper_90mL", "--t1", "1s")
    assert code == 0, err
    scene = load_scene("gripper_90mL")
    need = predict_snap(scene.cap.law, scene.chamber.volume).onset_p[0]
    line = next(li for li in out.splitlines() if "no snap" in li)
    assert f"of the {need / 1e3:.4g} kPa needed" in line
    reached = float(line.split("P reached ")[1].split(" ")[0])
    assert 0 < reached < need / 1e3
    estimate = float(line.split("near t = ")[1].split(" ")[0])
    assert 1.0 < estimate < scene.t1  # it does snap before the scene's own t1 (2.61 s)


def test_the_energy_gas_the_polytropic_refusal_names_runs_on_the_hybrid_level():
    """The refusal of polytropic gas with flows names the energy equation; that remedy runs
    through metacap_sim.simulate at the hybrid level (the network engine), warming the gas
    a pump compresses into a chamber without heat transfer."""
    import dataclasses

    scene = load_scene("gripper_10mL")
    energy = dataclasses.replace(scene, chamber=dataclasses.replace(scene.chamber, gas="energy"))
    res = simulate(energy, 0.2, model="hybrid")
    assert res.model == "hybrid"
    assert res.final()["temperature_k"] > T_REF + 1.0


def test_quadrature_final_is_the_state_at_t1_when_the_times_stop_short():
    """The quadrature level with output times up to 3 s of 5 s: ``final`` is still the
    state at t1, equal to that of the run without output times."""
    scene = load_scene("gripper_90mL")
    full = simulate(scene)
    short = simulate(scene, save_at=[1.0, 2.0, 3.0])
    assert short.model == full.model == "quasistatic"
    assert short.series["t"][-1] == 3.0
    for key, value in full.final().items():
        if isinstance(value, float):
            assert short.final()[key] == rel(value, rel=1e-12), key
    assert short.final()["t_s"] == scene.t1


def test_json_carries_the_requested_series(run_cli):
    """``--times ... --json``: the series at those times (plus the snap's two points), every
    column, and ``final`` at t1."""
    import json

    code, out, err = run_cli("simulate", "gripper_90mL", "--times", "1s,2s,3s", "--json")
    assert code == 0, err
    doc = json.loads(out)
    series = doc["series"]
    (t_snap,) = [e["t_s"] for e in doc["events"] if e["kind"] == "snap"]
    assert series["t_s"] == rel([1.0, 2.0, t_snap, t_snap, 3.0])
    assert {"p_gauge_pa", "cap_dv_m3", "gas_mass_kg"} <= set(series)
    assert all(len(v) == 5 for v in series.values())
    assert doc["final"]["t_s"] == 5.0


def test_sweep_of_a_network_gives_simulate_value_by_value(co2_into_adiabatic_air):
    """``sweep`` takes networks: each value's result is that of ``simulate`` on the network
    with that value, and the physics of each holds (energy balance of the box at t1)."""
    net = co2_fill()
    volumes = [50e-6, 100e-6, 200e-6]
    runs = sweep(net, None, "box.volume", volumes, **TIGHT)
    assert len(runs) == 3
    r, _, cp, _ = species_arrays()
    for volume, run in zip(volumes, runs):
        one = simulate(net.with_parameter("box.volume", volume), **TIGHT)
        assert run.events == one.events
        assert run.final()["p_gauge_pa"] == rel(one.final()["p_gauge_pa"], rel=1e-12)
        m_air = P_ATM * volume / (R_AIR * T_REF)
        u = m_air * (cp[0] - r[0]) * T_REF + cp[1] * T_REF * Q_CO2 * T1
        temperature = u / (m_air * (cp[0] - r[0]) + Q_CO2 * T1 * (cp[1] - r[1]))
        p = (m_air * r[0] + Q_CO2 * T1 * r[1]) * temperature / volume
        assert run.final()["p_gauge_pa"] + P_ATM == rel(p, rel=1e-8)


def test_sweep_follows_the_levels_to_the_quadrature():
    """An eligible scene sweeps on the quadrature level (model ``auto``), with each value's
    snap time that of ``simulate`` and of the vectorised ``opening_times``."""
    from metacap_sim.levels.quasistatic import opening_times

    scene = load_scene("gripper_90mL")
    volumes = [60e-6, 90e-6, 120e-6]
    runs = sweep(scene, None, "chamber.volume", volumes)
    expected = opening_times(scene, "chamber.volume", volumes)
    for volume, run, t_open in zip(volumes, runs, expected):
        assert run.model == "quasistatic"
        one = simulate(scene.with_parameter("chamber.volume", volume))
        assert run.snap_times == rel(one.snap_times, rel=1e-12)
        assert run.snap_times[0] == rel(t_open, rel=1e-12)


@pytest.mark.parametrize("name, parameter, values", [
    # 400 mL: no snap before t1; 20 mL: below the critical volume, the pump stalls first
    ("gripper_90mL", "chamber.volume", [20e-6, 60e-6, 90e-6, 400e-6]),
    # 1e-5 m^3/s: too slow to snap by t1
    ("gripper_90mL", "pump.free_flow", [1e-5, 5e-5]),
    # 30 kPa: the pump stalls below the fold pressure, the cap holds at that equilibrium
    ("gripper_90mL", "pump.stall_pressure", [30e3, 70e3]),
    # an actuator on the chamber (its law's breaks are kinks of the content); 300 mL: no
    # snap before t1
    ("swimmer", "chamber.volume", [20e-6, 300e-6]),
])
def test_quadrature_sweep_in_one_pass_equals_simulate(name, parameter, values):
    """The quadrature's sweep (one vectorised pass over the designs) gives each value the
    events, final state, folds and series of ``simulate`` on that value: snap at the
    stability limit at fixed gas mass, the state at t1 on the branch the cap is on."""
    scene = load_scene(name)
    times = np.array([0.1, 0.4, 0.9]) * scene.t1
    runs = sweep(scene, None, parameter, values, save_at=times)
    snaps = 0
    for value, run in zip(values, runs):
        one = simulate(scene.with_parameter(parameter, value), save_at=times)
        assert [e["kind"] for e in run.events] == [e["kind"] for e in one.events]
        for ev, ref in zip(run.events, one.events):
            for key, number in ref.items():
                if key != "kind":
                    assert ev[key] == rel(number, rel=1e-10), key
            # the snap keeps the gas mass: the landing holds the onset's content
            assert ev["gas_mass_kg"] == rel(run.folds["m_top_kg"], rel=1e-12)
        snaps += len(run.events)
        fin, ref = run.final(), one.final()
        for key in ("t_s", "p_gauge_pa", "cap_dv_m3", "actuator_dv_m3", "gas_mass_kg",
                    "temperature_k"):
            assert fin[key] == rel(ref[key], rel=1e-10), key
        for key, number in one.folds.items():
            assert run.folds[key] == rel(number, rel=1e-12, nan_ok=True), key
        for key in ("t", "p_gauge", "cap_dv", "gas_mass"):
            assert run.series[key] == rel(one.series[key], rel=1e-10), key
    assert 0 < snaps < len(values)  # snapping and non-snapping designs in each sweep


def test_results_of_every_level_share_one_table(tmp_path):
    """The quadrature and the network results give the same table three ways: ``columns()``,
    the CSV and ``to_xarray()`` (t_s as the coordinate of the saved points)."""
    res = simulate(load_scene("gripper_90mL"), save_at=[1.0, 2.0, 3.0])
    ds = res.to_xarray()
    cols = dict(res.columns())
    assert list(ds.data_vars) == [h for h, _ in res.columns()][1:]
    assert ds["t_s"].values == rel(cols["t_s"])
    assert ds["p_gauge_pa"].values == rel(cols["p_gauge_pa"])
    res.to_csv(tmp_path / "g.csv")
    table = np.loadtxt(tmp_path / "g.csv", delimiter=",", skiprows=2)
    assert table[:, 1] == rel(cols["p_gauge_pa"], rel=1e-11)
    net = simulate_network(co2_fill(), save_at=[0.0, 0.5, 1.0], **TIGHT)
    nds = net.to_xarray()
    assert nds.attrs["model"] == "hybrid"
    assert nds["box.mass_co2_kg"].values == rel([0.0, 0.5 * Q_CO2, Q_CO2], abs=1e-15)


def test_a_cap_law_with_two_peaks_is_refused_in_one_line():
    """The network engine's branch tables hold one unstable interval: a law with two pressure
    peaks is refused at either ODE level, by name, before any compile."""
    from metacap_sim.errors import SceneError
    from metacap_sim.laws.pvlaw import PVLaw

    dv = np.linspace(0.0, 20e-6, 41)
    p = 20e3 * np.sin(2 * np.pi * dv / 10e-6 - np.pi / 2) + 20e3 + 2e9 * dv  # two humps
    law = PVLaw.from_arrays(dv, p, name="two_humps")
    assert len(law.features().peaks) == 2
    scene = Scene(chamber=Chamber(volume=30e-6), cap=Cap(law),
                  sources={"feed": ConstantMassFlow(1e-6)})
    for model in ("hybrid", "inertial"):
        with pytest.raises(SceneError, match="two_humps' has 2 pressure peaks.*at most one"):
            simulate(scene, 1.0, model=model)
