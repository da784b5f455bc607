"""Output on the user's time grid (``save_at``), the overshoot of inertial snaps against the
moving equilibrium, and the polytropic gas kept to closed chambers: one-chamber scenes on the
network engine (the ODE levels of ``metacap_sim.simulate``).

The output times are traced: only their number shapes the compiled solve. Events are located
on the solver's steps, so they must not move with the output grid.
"""

import dataclasses

import numpy as np
import pytest

import metacap_sim
from metacap_sim._jax import jax_module
from metacap_sim.errors import InputTypeError, SceneError
from metacap_sim.physics.flow import CO2Canister, ConstantMassFlow, Orifice
from metacap_sim.laws.pvlaw import PVLaw
from metacap_sim.network.scene import Cap, Chamber, Scene
from metacap_sim.network.description import Network
from metacap_sim.solve.run import simulate_network
from metacap_sim.solve import run as network_solve
from metacap_sim.solve.events import quintic_hermite
from metacap_sim.levels.network_model import NetworkModel
from metacap_sim.network.scene_file import load_scene
from metacap_sim.physics.species import species_arrays
from metacap_sim.units import P_ATM, R_AIR, T_REF

RT = R_AIR * T_REF
LINEAR_K = 2e9  # Pa/m^3
LINEAR = PVLaw.from_arrays(np.linspace(0, 30e-6, 16), LINEAR_K * np.linspace(0, 30e-6, 16),
                           name="linear")


def _ode_level(scene, model):
    """``model``, else the scene's ODE level (hybrid for ``auto``, which would take the
    quadrature)."""
    return model or (scene.model if scene.model in ("hybrid", "inertial") else "hybrid")


def simulate(scene, t1, *, model=None, **options):
    """The public simulate at an ODE level (:func:`_ode_level`)."""
    return metacap_sim.simulate(scene, t1, model=_ode_level(scene, model), **options)


def sweep(scene, t1, path, values, *, model=None, **options):
    """The public sweep at an ODE level (one vmapped network batch)."""
    return metacap_sim.sweep(scene, t1, path, values, model=_ode_level(scene, model),
                             **options)


@pytest.fixture(scope="module")
def gripper():
    return load_scene("gripper_10mL")


@pytest.fixture(scope="module")
def hybrid_steps(gripper):
    return simulate(gripper, 1.0)


@pytest.fixture(scope="module")
def inertial_steps(gripper):
    return simulate(gripper, 1.0, model="inertial")


# ---------------------------------------------------------------------------- save_at
def test_series_at_the_requested_times_follow_the_closed_form():
    """(P0 + k x)(V0 + x) = (m0 + q t) R T at irregular output times, from the dense
    interpolation (the steps are far coarser than these times near t = 0)."""
    q, v0 = 2e-5, 50e-6
    scene = Scene(chamber=Chamber(volume=v0), cap=Cap(LINEAR),
                  sources={"feed": ConstantMassFlow(q)})
    times = np.r_[0.0, 0.013, 0.05, 0.2, 0.41, 0.77, 1.0]
    s = simulate(scene, 1.0, save_at=times).series
    assert np.array_equal(s["t"], times)
    m = P_ATM * v0 / RT + q * times
    bq = P_ATM + LINEAR_K * v0
    x = (-bq + np.sqrt(bq**2 - 4 * LINEAR_K * (P_ATM * v0 - m * RT))) / (2 * LINEAR_K)
    assert s["gas_mass"] == pytest.approx(m, rel=1e-12)
    assert s["cap_dv"] == pytest.approx(x, rel=1e-7, abs=1e-15)


def test_hybrid_output_keeps_the_snap_and_its_time(gripper, hybrid_steps):
    (ref,) = hybrid_steps.events
    times = np.linspace(0.0, 1.0, 6)
    res = simulate(gripper, 1.0, save_at=times)
    (ev,) = res.events
    assert ev["t_s"] == pytest.approx(ref["t_s"], rel=1e-9)
    t = res.series["t"]
    assert np.array_equal(t, np.sort(np.r_[times, ev["t_s"], ev["t_s"]]))
    i = int(np.searchsorted(t, ev["t_s"]))
    assert res.series["cap_dv"][i] == pytest.approx(ev["dv_before_m3"], rel=1e-12)
    assert res.series["cap_dv"][i + 1] == pytest.approx(ev["dv_after_m3"], rel=1e-12)
    # a requested time exactly at the snap is given by the snap's two points, not a third
    again = simulate(gripper, 1.0, save_at=np.r_[0.5, ev["t_s"], 0.9])
    assert np.array_equal(again.series["t"], [0.5, ev["t_s"], ev["t_s"], 0.9])
    assert again.series["cap_dv"][2] == pytest.approx(ev["dv_after_m3"], rel=1e-12)


def test_other_times_of_the_same_length_do_not_recompile(gripper):
    net = Network.from_scene(gripper)
    first = simulate_network(net, 1.0, save_at=np.linspace(0.0, 1.0, 9))
    compiled = len(network_solve._COMPILED)
    second = simulate_network(net, 1.0, save_at=np.linspace(0.0, 1.0, 9) ** 2)
    assert len(network_solve._COMPILED) == compiled
    assert second.stats["compile_s"] == 0.0
    assert first.events[0]["t_s"] == pytest.approx(second.events[0]["t_s"], rel=1e-12)
    assert np.array_equal(second.series["t"][[0, 1, -1]], [0.0, 1.0 / 64, 1.0])
    # lengths are padded to a power of two: 12 times share the program of 9
    third = simulate_network(net, 1.0, save_at=np.linspace(0.0, 1.0, 12))
    assert len(network_solve._COMPILED) == compiled and third.stats["compile_s"] == 0.0
    assert third.series["t"].size == 12 + 2  # and the snap's two points


def test_inertial_events_do_not_depend_on_the_output_grid(gripper, inertial_steps):
    (ref,) = inertial_steps.events
    res = simulate(gripper, 1.0, model="inertial", save_at=np.linspace(0.0, 1.0, 5))
    (ev,) = res.events
    for key in ("t_s", "t10_s", "t90_s", "duration_s"):
        assert ev[key] == pytest.approx(ref[key], rel=1e-9)
    assert ev["overshoot_m3"] == pytest.approx(ref["overshoot_m3"], rel=1e-9, abs=1e-18)
    s = res.series
    assert np.array_equal(s["t"], np.linspace(0.0, 1.0, 5))
    # linear invariants survive the dense interpolation: mass balance and the gas law
    change = s["gas_mass"] - s["gas_mass"][0]
    assert change == pytest.approx(s["delivered"].sum(axis=1), rel=1e-9, abs=1e-15)
    p = P_ATM + s["p_gauge"]
    assert s["gas_mass"] == pytest.approx(p * s["volume"] / (R_AIR * s["temperature"]),
                                          rel=1e-9)


def test_sweep_lanes_share_the_output_times(gripper):
    volumes, times = [10e-6, 30e-6], np.linspace(0.0, 1.5, 4)
    batch = sweep(gripper, 1.5, "chamber.volume", volumes, save_at=times, model="hybrid")
    for v0, res in zip(volumes, batch):
        single = simulate(dataclasses.replace(
            gripper, chamber=dataclasses.replace(gripper.chamber, volume=v0)), 1.5,
            save_at=times, model="hybrid")
        assert res.series["t"] == pytest.approx(single.series["t"], rel=1e-10)
        assert res.series["p_gauge"] == pytest.approx(single.series["p_gauge"], rel=1e-10)
        assert res.events[0]["t_s"] == pytest.approx(single.events[0]["t_s"], rel=1e-10)


@pytest.mark.parametrize("times, words", [
    ([0.0, np.nan], ["save_at[1] = nan", "[0, 1] s"]),
    ([0.0, 1.5], ["save_at[1] = 1.5", "[0, 1] s"]),
    ([-0.1, 0.5], ["save_at[0] = -0.1"]),
    ([0.0, 0.6, 0.5], ["save_at[2] = 0.5", "not after save_at[1]", "strictly increasing"]),
    ([0.5, 0.5], ["save_at[1] = 0.5", "not after save_at[0]"]),
    ([], ["save_at", "at least one"]),
    ([[0.0, 0.5]], ["save_at", "1-D"]),
])
def test_bad_output_times_raise_one_line(gripper, times, words):
    with pytest.raises(SceneError) as err:
        simulate(gripper, 1.0, save_at=times)
    message = str(err.value)
    assert "\n" not in message
    for word in words:
        assert word in message
    with pytest.raises(InputTypeError, match="save_at"):
        simulate(gripper, 1.0, save_at="0.5 s")


# ---------------------------------------------------------------------------- overshoot
def _fixed_landing_overshoot(res, ev, target):
    """The old definition: max of x - target over [t_on, t90 + 10 (t90 - t10)], on the saved
    points and on the quintic dense output (sampled at 400 points per step)."""
    s, t = res.series, res.series["t"]
    stop = ev["t90_s"] + 10 * ev["duration_s"]
    window = (t >= ev["t_s"]) & (t <= stop)
    points = np.max(s["cap_dv"][window]) - target
    k = np.flatnonzero((t[1:] > ev["t_s"]) & (t[:-1] < stop) & (t[1:] > t[:-1])) + 1
    c = quintic_hermite(t, s["cap_dv"], s["cap_rate"], s["cap_accel"], k)
    u = np.linspace(0.0, 1.0, 401)[:, None]
    x = sum(c[i] * u**i for i in range(6))
    tu = t[k - 1] + u * (t[k] - t[k - 1])
    dense = np.max(np.where((tu >= ev["t_s"]) & (tu <= stop), x, -np.inf)) - target
    return points, dense


def _cap_tables(scene):
    """(model, the cap's tables) of the scene's one-node network (its setup: no solve)."""
    net = Network.from_scene(scene)
    mdl = NetworkModel(net, "inertial")
    return mdl, jax_module().jit(mdl.setup)(net.parameters())["caps"][0]


def _landing_at(scene, contents):
    """x on the landing branch [m^3] in equilibrium with the gas contents p V = T sum m_i R_i
    [J] (the branch table of the network model, independent of the solver's observables)."""
    jax = jax_module()
    mdl, cap = _cap_tables(scene)
    return np.asarray(jax.vmap(lambda c: mdl.branch_volume(cap, c, 1))(
        np.asarray(contents, float)))


def _contents(res):
    """p V = T sum_i m_i R_i [J] of the chamber at the saved points."""
    (node,) = res.nodes.values()
    return node["temperature"] * (node["mass"] @ species_arrays()[0])


def test_overshoot_in_a_closed_chamber_is_the_fixed_mass_one(gripper):
    """A CO2 canister that runs dry just past the fold's gas mass: the chamber is closed
    through the snap, so the moving equilibrium is the fixed-mass landing."""
    c0 = P_ATM * gripper.chamber.volume
    need = (float(_cap_tables(gripper)[1]["c_top"]) - c0) / (188.92 * T_REF)  # kg of CO2

    scene = Scene(chamber=Chamber(volume=gripper.chamber.volume),
                  cap=Cap(gripper.cap.law, damping_ratio=0.3),
                  sources={"can": CO2Canister(pressure=100e3, orifice=Orifice(2e-10),
                                              mass=need * (1 + 1e-5))}, model="inertial")
    res = simulate(scene, 0.8)
    (ev,) = res.events
    s = res.series
    i = int(np.searchsorted(s["t"], ev["t_s"]))
    assert s["flows"][i, 0] < 1e-5 * np.max(s["flows"])  # the canister is empty
    target = float(_landing_at(scene, [_contents(res)[i]])[0])  # landing at that content
    points, dense = _fixed_landing_overshoot(res, ev, target)
    assert ev["overshoot_m3"] > 0.04 * target
    assert ev["overshoot_m3"] == pytest.approx(dense, rel=1e-6)
    assert ev["overshoot_m3"] >= points
    # the fold's landing differs only by the 1e-5 excess of content past the fold
    assert ev["overshoot_m3"] == pytest.approx(
        _fixed_landing_overshoot(res, ev, ev["dv_after_m3"])[1], rel=1e-3)


def test_overshoot_under_inflow_is_measured_from_the_moving_equilibrium(gripper):
    """The pump keeps filling through the snap: the fixed-mass landing lags the equilibrium,
    so the old definition reads the drift as overshoot; critically damped and overdamped
    caps never pass the moving equilibrium."""
    ratios = [0.3, 1.0, 3.0]
    runs = sweep(gripper, 1.0, "cap.damping_ratio", ratios, model="inertial")
    for ratio, res in zip(ratios, runs):
        (ev,) = res.events
        s, t = res.series, res.series["t"]
        old, _ = _fixed_landing_overshoot(res, ev, ev["dv_after_m3"])
        window = (t >= ev["t_s"]) & (t <= ev["t90_s"] + 10 * ev["duration_s"])
        moving = np.max((s["cap_dv"] - _landing_at(gripper, _contents(res)))[window])
        new = ev["overshoot_m3"]
        if ratio < 1:  # measured: new 0.636 uL, old 0.670 uL
            assert new > 0.04 * ev["dv_after_m3"]
            # the one-chamber engine's number; the saved steps' maximum lies below the dense
            # output's by their spacing (0.3 % on the network engine's steps)
            assert new == pytest.approx(6.360837745299201e-07, rel=1e-5)
            assert new == pytest.approx(moving, rel=5e-3)
            assert new >= moving
            assert old > 1.03 * new
        else:  # measured: old 0.380 uL (zeta 1), 0.999 uL (zeta 3): all drift
            assert moving < 0 and new == 0.0
            assert old > 0.02 * ev["dv_after_m3"]


# ---------------------------------------------------------------------------- gas models
def test_polytropic_gas_is_for_closed_chambers(gripper):
    fed = dataclasses.replace(gripper, chamber=dataclasses.replace(gripper.chamber,
                                                                   gas="polytropic"))
    with pytest.raises(SceneError) as err:
        simulate(fed, 1.0)
    message = str(err.value)
    assert "\n" not in message
    for word in ("'polytropic'", "pump", "closed", "isothermal", "energy", "every model level"):
        assert word in message
    assert "model='inertial'" not in message  # the energy equation runs at every level
    closed = dataclasses.replace(fed, sources={})
    res = simulate(closed, 0.1)
    assert res.series["p_gauge"] == pytest.approx(0.0, abs=1e-6)
    assert not res.events
