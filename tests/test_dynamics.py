"""Time-domain physics of one chamber on the network engine (the hybrid and inertial levels:
``model`` is given, since ``auto`` would take the quadrature for most of these scenes) against
closed forms, conservation laws and the algebraic snap.

Compiles are the cost here: scenes that share a structure (laws, gas model, device types)
share one compiled solver, so the analytic tests vary only numbers.
"""

import dataclasses
import math

import numpy as np
import pytest

from metacap_sim.solve.simulation import simulate, sweep
from metacap_sim.errors import SceneError, SolverError
from metacap_sim.physics.flow import ConstantMassFlow, Orifice
from metacap_sim.laws.pvlaw import PVLaw
from metacap_sim.network.scene import Cap, Chamber, Scene
from metacap_sim.network.scene_file import load_scene
from metacap_sim.levels.snap import predict_snap
from metacap_sim.units import GAMMA_AIR, P_ATM, R_AIR, RHO_ISO8778, T_REF

RT = R_AIR * T_REF
# an (almost) rigid chamber: a linear "cap" of stiffness 1e19 Pa/m^3 (1 MPa at 1e-13 m^3)
STIFF = PVLaw.from_arrays(np.linspace(0, 1e-13, 8), np.linspace(0, 1e6, 8), name="rigid")
LINEAR_K = 2e9  # Pa/m^3
LINEAR = PVLaw.from_arrays(np.linspace(0, 30e-6, 16), LINEAR_K * np.linspace(0, 30e-6, 16),
                           name="linear")


def rigid_scene(q=0.0, c=1e-30, p_init=0.0, gas="isothermal", model="hybrid", v0=1e-4,
                inertance=None):
    return Scene(chamber=Chamber(volume=v0, gas=gas, pressure=p_init),
                 cap=Cap(STIFF, inertance=inertance),
                 sources={"feed": ConstantMassFlow(q)},
                 vents={"vent": Orifice(c, b=0.5, laminar_ratio=0.999)}, model=model)


def test_rigid_isothermal_fill_is_linear_in_time():
    q, v0 = 1e-5, 1e-4
    res = simulate(rigid_scene(q=q), 1.0)
    s = res.series
    assert s["p_gauge"] == pytest.approx(q * RT * s["t"] / v0, rel=1e-9, abs=1e-6)
    assert not res.events


def test_rigid_choked_discharge_decays_exponentially():
    c, v0, p_init = 1e-8, 1e-4, 5e5  # choked while p > P0/b = 2.03 bar
    res = simulate(rigid_scene(c=c, p_init=p_init), 0.1)
    s = res.series
    tau = v0 / (c * RHO_ISO8778 * RT)  # sqrt(T0/T) = 1 for an isothermal chamber
    p = P_ATM + s["p_gauge"]
    assert p[-1] > P_ATM / 0.5
    assert p == pytest.approx((P_ATM + p_init) * np.exp(-s["t"] / tau), rel=1e-7)


def test_leaving_the_table_raises_solver_error():
    with pytest.raises(SolverError, match="leaves the table"):
        simulate(rigid_scene(q=1e-2), 1.0)


def test_rigid_adiabatic_fill_closed_form():
    """Energy equation, rigid chamber, inflow at T0: U = U0 + c_p T0 q t, so
    p = P0 + gamma R T0 q t / V and T = p V/(m R). (A large inertance keeps the stiff cap's
    frequency at 3e5 rad/s; with the default one, 1e8 rad/s, Kvaerno5 runs out of steps.)"""
    q, v0 = 1e-5, 1e-4
    res = simulate(rigid_scene(q=q, gas="energy", model="inertial", inertance=1e8), 0.5,
                   rtol=1e-9, atol=1e-11)
    s = res.series
    p = P_ATM + GAMMA_AIR * RT * q * s["t"] / v0
    assert P_ATM + s["p_gauge"] == pytest.approx(p, rel=1e-8)
    m = P_ATM * v0 / RT + q * s["t"]
    assert s["temperature"] == pytest.approx(p * v0 / (m * R_AIR), rel=1e-8)
    assert s["temperature"][-1] > T_REF + 3  # filling heats the gas


def test_linear_cap_closed_form():
    """(P0 + k x)(V0 + x) = (m0 + q t) R T: the quadratic in x."""
    q, v0 = 2e-5, 50e-6
    scene = Scene(chamber=Chamber(volume=v0), cap=Cap(LINEAR), sources={"feed": ConstantMassFlow(q)})
    s = simulate(scene, 1.0, model="hybrid").series
    m = P_ATM * v0 / RT + q * s["t"]
    bq = P_ATM + LINEAR_K * v0
    x = (-bq + np.sqrt(bq**2 - 4 * LINEAR_K * (P_ATM * v0 - m * RT))) / (2 * LINEAR_K)
    assert s["cap_dv"] == pytest.approx(x, rel=1e-9, abs=1e-15)
    assert s["p_gauge"] == pytest.approx(LINEAR_K * x, rel=1e-9, abs=1e-6)


@pytest.fixture(scope="module")
def gripper():
    return load_scene("gripper_10mL")


@pytest.fixture(scope="module")
def hybrid_run(gripper):
    return simulate(gripper, 1.0, model="hybrid")


@pytest.fixture(scope="module")
def inertial_run(gripper):
    return simulate(gripper, 1.0, model="inertial")


def _mass_checks(res):
    s = res.series
    delivered = s["delivered"].sum(axis=1)
    change = s["gas_mass"] - s["gas_mass"][0]
    assert change == pytest.approx(delivered, rel=1e-9, abs=1e-9 * s["gas_mass"][0])
    # the gas law holds along the whole trajectory, through the snap
    p = P_ATM + s["p_gauge"]
    assert s["gas_mass"] == pytest.approx(p * s["volume"] / (R_AIR * s["temperature"]), rel=1e-9)


def test_mass_conservation_hybrid(hybrid_run):
    _mass_checks(hybrid_run)


def test_mass_conservation_inertial(inertial_run):
    _mass_checks(inertial_run)


def test_hybrid_jump_is_the_quasi_static_snap(gripper, hybrid_run):
    (event,) = hybrid_run.events
    ref = predict_snap(gripper.cap.law, gripper.chamber.volume, onset="stability")
    assert event["kind"] == "snap"
    assert event["dv_before_m3"] == pytest.approx(ref.onset_dv[0], rel=1e-9)
    assert event["dv_after_m3"] == pytest.approx(ref.post_dv[0], rel=1e-9)
    assert event["p_pa"] == pytest.approx(ref.onset_p[0], rel=1e-8)  # P' dx at the fold
    assert event["p_after_pa"] == pytest.approx(ref.post_p[0], rel=1e-7)
    # the snap time is the fill time to the stability limit's gas mass
    m0 = hybrid_run.series["gas_mass"][0]
    assert event["gas_mass_kg"] == pytest.approx(
        (P_ATM + ref.onset_p[0]) * (gripper.chamber.volume + ref.onset_dv[0]) / RT, rel=1e-9)
    assert event["gas_mass_kg"] > m0


def test_inertial_energy_bookkeeping(gripper, inertial_run):
    """int P_gas dx = dE_cap + M v^2 / 2 + int c v^2 dt along the whole run."""
    s = inertial_run.series
    m_in = gripper.parameters()["cap.inertance"]
    law = gripper.cap.law
    rhs = law.energy(s["cap_dv"]) + 0.5 * m_in * s["cap_rate"] ** 2 + s["work_dissipated"]
    assert s["work_gas"] == pytest.approx(rhs, abs=1e-6 * np.max(s["work_gas"]))
    assert s["work_dissipated"][-1] > 0.01 * s["work_gas"][-1]  # the snap dissipates


def test_inertial_snaps_like_the_hybrid(hybrid_run, inertial_run):
    (ev,) = inertial_run.events
    (hy,) = hybrid_run.events
    assert ev["dv_after_m3"] == pytest.approx(hy["dv_after_m3"], rel=1e-6)
    assert 0 < ev["duration_s"] < 0.02
    assert abs(ev["t_s"] - hy["t_s"]) < 0.02


def test_inertial_tends_to_hybrid_as_inertance_vanishes(gripper, hybrid_run):
    """Slow passage through the fold: the snap delay behind the quasi-static snap shrinks
    like M^(1/3) at a fixed damping ratio (DESIGN.md section 2)."""
    inertances = np.array([1e4, 1e3, 1e2])
    runs = sweep(gripper, 1.0, "cap.inertance", inertances, model="inertial")
    t_hybrid = hybrid_run.events[0]["t_s"]
    delays = np.array([r.events[0]["t10_s"] - t_hybrid for r in runs])
    assert np.all(delays > 0) and np.all(np.diff(delays) < 0)
    slopes = np.diff(np.log(delays)) / np.diff(np.log(inertances))
    assert slopes == pytest.approx([1 / 3, 1 / 3], abs=0.12)
    finals = [r.final()["cap_dv_m3"] for r in runs]
    errors = np.abs(np.array(finals) - hybrid_run.final()["cap_dv_m3"])
    assert np.all(np.diff(errors) < 0)


def test_vmap_over_chamber_volume_equals_single_runs(gripper):
    volumes = [10e-6, 30e-6]
    batch = sweep(gripper, 1.5, "chamber.volume", volumes, model="hybrid")
    for v0, res in zip(volumes, batch):
        single = simulate(dataclasses.replace(
            gripper, chamber=dataclasses.replace(gripper.chamber, volume=v0)), 1.5,
            model="hybrid")
        assert len(res.events) == len(single.events) == 1
        for key in ("t_s", "dv_before_m3", "dv_after_m3"):
            assert res.events[0][key] == pytest.approx(single.events[0][key], rel=1e-10)
        assert res.final()["p_gauge_pa"] == pytest.approx(single.final()["p_gauge_pa"],
                                                          rel=1e-10)


def test_failed_solve_raises_with_a_hint(gripper):
    with pytest.raises(SolverError, match="maximum number of solver steps.*try solver="):
        simulate(gripper, 1.0, max_steps=8)


def test_bad_options_raise_scene_error(gripper):
    with pytest.raises(SceneError, match="kvaerno5"):
        simulate(gripper, 1.0, solver="kvearno5")
    with pytest.raises(SceneError, match="rtol"):
        simulate(gripper, 1.0, rtol=2.0)
    assert math.isfinite(gripper.cap.default_inertance())
