"""The quasi-static level (quadrature along the law): physics checks against closed forms, the
hybrid model, the valve's quasi-static cycle, and the quadrature's convergence order."""

import subprocess
import sys

import numpy as np
import pytest

from metacap_sim import get_law
from metacap_sim.errors import SceneError
from metacap_sim.physics.flow import CO2Canister, ConstantMassFlow, Orifice, Pump
from metacap_sim.levels.quasistatic import (
    opening_times,
    quasistatic_eligible,
    simulate_quasistatic,
)
from metacap_sim.network.scene import Cap, Chamber, Scene
from metacap_sim.network.scene_file import load_scene
from metacap_sim.units import P_ATM, R_AIR, T_REF


@pytest.fixture(scope="module")
def hybrid():
    """Tight hybrid reference runs (JAX, the network engine; each compiles once), cached per
    scene name."""
    from metacap_sim.solve.simulation import simulate

    cache = {}

    def run(name):
        if name not in cache:
            cache[name] = simulate(load_scene(name), model="hybrid", rtol=1e-10, atol=1e-12)
        return cache[name]

    return run


def _snaps(res):
    return [e for e in res.events if e["kind"] in ("snap", "snap_back")]


@pytest.mark.parametrize("name", ["gripper_90mL", "swimmer"])
def test_first_snap_matches_hybrid(hybrid, name):
    ref = _snaps(hybrid(name))[0]
    res = simulate_quasistatic(load_scene(name))
    ev = _snaps(res)[0]
    assert res.model == "quasistatic" and res.solver == "quadrature"
    assert ev["kind"] == ref["kind"] == "snap"
    assert ev["t_s"] == pytest.approx(ref["t_s"], rel=1e-6)
    for key in ("dv_before_m3", "dv_after_m3", "gas_mass_kg"):
        assert ev[key] == pytest.approx(ref[key], rel=1e-9)
    for key in ("p_pa", "p_after_pa"):
        assert ev[key] == pytest.approx(ref[key], rel=1e-9, abs=1e-6)
    # the state at t1 (the pump still inflating the everted cap)
    for key, value in hybrid(name).final().items():
        if not isinstance(value, dict):  # the nested nodes/elements repeat the same numbers
            assert res.final()[key] == pytest.approx(value, rel=1e-6)
    # the opening time of the vectorised sweep path is the same number
    assert opening_times(load_scene(name))[0] == pytest.approx(ev["t_s"], rel=1e-10)


def test_series_contract(hybrid):
    ref = hybrid("gripper_90mL")
    res = simulate_quasistatic(load_scene("gripper_90mL"))
    assert set(res.series) == set(ref.series)
    s = res.series
    n = s["t"].size
    assert s["flows"].shape == (n, 1) and s["delivered"].shape == (n, 1)
    assert np.all(np.diff(s["t"]) >= 0) and s["t"][-1] == 5.0
    i = int(np.searchsorted(s["t"], res.events[0]["t_s"]))
    assert s["t"][i] == s["t"][i + 1]  # onset and landing at the same time
    assert s["cap_dv"][i] == res.events[0]["dv_before_m3"]
    assert s["cap_dv"][i + 1] == res.events[0]["dv_after_m3"]
    assert s["gas_mass"][i] == pytest.approx(s["gas_mass"][i + 1], rel=1e-13)
    # conservation: gas mass gained = mass delivered (one air source)
    assert s["gas_mass"] - s["gas_mass"][0] == pytest.approx(s["delivered"][:, 0], rel=1e-9,
                                                             abs=1e-15)


def _constant_flow_scene(q=2e-5, v0=50e-6):
    return Scene(chamber=Chamber(volume=v0), cap=Cap(get_law("metacap_fig1")),
                 sources={"feed": ConstantMassFlow(rate=q)}, t1=3.0, name="constant")


def test_constant_mass_flow_closed_form():
    q, v0 = 2e-5, 50e-6
    scene = _constant_flow_scene(q, v0)
    res = simulate_quasistatic(scene)
    law = scene.cap.law
    x_a = res.folds["x_a_m3"]
    m0 = P_ATM * v0 / (R_AIR * T_REF)
    m_a = (P_ATM + float(law.pressure(x_a))) * (v0 + x_a) / (R_AIR * T_REF)
    assert res.events[0]["t_s"] == pytest.approx((m_a - m0) / q, rel=1e-12)
    # at any requested time the gas mass is m0 + q t
    ts = np.linspace(0.0, 3.0, 37)
    out = simulate_quasistatic(scene, save_at=ts)
    assert out.series["gas_mass"] == pytest.approx(m0 + q * out.series["t"], rel=1e-12)
    assert out.series["delivered"][:, 0] == pytest.approx(q * out.series["t"], rel=1e-12,
                                                          abs=1e-18)
    assert set(ts) <= set(out.series["t"])


def test_save_at_reproduces_the_nodes():
    scene = load_scene("gripper_90mL")
    full = simulate_quasistatic(scene)
    s = full.series
    pick = np.unique(s["t"][5:-5:7])
    pick = pick[~np.isin(pick, [e["t_s"] for e in full.events])]
    out = simulate_quasistatic(scene, save_at=pick)
    keep = np.isin(out.series["t"], pick)
    idx = np.searchsorted(s["t"], out.series["t"][keep])
    for key in ("cap_dv", "p_gauge", "gas_mass"):
        assert out.series[key][keep] == pytest.approx(s[key][idx], rel=1e-10, abs=1e-15)
    assert out.series["delivered"][keep, 0] == pytest.approx(s["delivered"][idx, 0], rel=1e-9)


def test_valve_period(hybrid):
    from metacap_sim.physics.flow import RegulatedSupply
    from metacap_sim.apps.valve import Valve, quasistatic_cycle

    scene = load_scene("valve")
    res = simulate_quasistatic(scene)
    snaps = [e["t_s"] for e in res.events if e["kind"] == "snap"]
    period = res.stats["period_s"]
    assert res.stats["cycle_closure_m3"] <= 1e-12 * scene.cap.law.dv_max
    assert np.diff(snaps) == pytest.approx(period, rel=1e-12)
    ref = [e["t_s"] for e in hybrid("valve").events if e["kind"] == "snap"]
    assert len(snaps) == len(ref)
    assert snaps[1] - snaps[0] == pytest.approx(ref[1] - ref[0], rel=1e-6)
    # metacap_sim.apps.valve's cycle of the same valve (supply through the inlet orifice)
    supply = scene.sources["supply"]
    assert isinstance(supply, RegulatedSupply)
    valve = Valve(scene.cap.law, scene.chamber.volume, scene.vents["aperture"],
                  open_dv=scene.gates["aperture"])
    cyc = quasistatic_cycle(valve, supply)
    assert cyc.oscillates[0]
    assert period == pytest.approx(cyc.period[0], rel=1e-6)
    opened = [e for e in res.events if e["kind"] == "vent_open"]
    assert len(opened) == len(snaps)


def test_quadrature_converges_with_its_order():
    scene = load_scene("gripper_90mL")

    def t_snap(points, gauss):
        return simulate_quasistatic(scene, t1=3.0, points=points, gauss=gauss).events[0]["t_s"]

    exact = t_snap(800, 8)
    for gauss, order in ((1, 2), (2, 4)):
        errs = [abs(t_snap(p, gauss) - exact) for p in (800, 1600, 3200)]
        rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        assert np.all(rates > order - 0.5), (gauss, errs, rates)


def test_stalled_pump_holds_at_its_equilibrium():
    base = load_scene("gripper_90mL")
    stall = 20e3
    scene = Scene(chamber=base.chamber, cap=base.cap, t1=60.0, name="stalled",
                  sources={"pump": Pump(free_flow=2.5e-5, stall_pressure=stall)})
    res = simulate_quasistatic(scene)
    assert not res.events
    assert res.final()["p_gauge_pa"] == pytest.approx(stall, rel=1e-9)
    assert opening_times(scene)[0] == np.inf
    p = res.series["p_gauge"]
    assert np.all(np.diff(p) >= -1e-9)  # approaches from below, never overshoots


def test_vented_chamber_empties_to_ambient():
    scene = Scene(chamber=Chamber(volume=50e-6, pressure=20e3), cap=Cap(get_law("metacap_fig1")),
                  vents={"leak": Orifice(conductance=2e-10)}, t1=30.0, name="leak")
    res = simulate_quasistatic(scene, save_at=[0.0, 1.0, 30.0])
    p = res.series["p_gauge"]
    assert p[0] == pytest.approx(20e3, rel=1e-9)
    assert 0 < p[1] < 20e3 and abs(p[2]) < 1.0
    assert res.series["delivered"][-1, 0] == pytest.approx(
        res.series["gas_mass"][-1] - res.series["gas_mass"][0], rel=1e-6)


def test_opening_times_sweep_matches_single_runs():
    scene = load_scene("gripper_90mL")
    volumes = np.linspace(20e-6, 160e-6, 9)
    times = opening_times(scene, "chamber.volume", volumes)
    for v, t in zip(volumes[::4], times[::4]):
        one = simulate_quasistatic(scene.with_parameter("chamber.volume", v))
        assert t == pytest.approx(one.events[0]["t_s"], rel=1e-10)
    assert np.all(np.diff(times) > 0)
    with pytest.raises(SceneError, match="chamber.volume"):
        opening_times(scene, "chamber.volume", [-1e-6, 1e-5])


def test_ineligible_scenes_are_named():
    base = load_scene("gripper_90mL")
    poly = Scene(chamber=Chamber(volume=90e-6, gas="polytropic"), cap=base.cap,
                 sources=base.sources, name="poly")
    ok, reason = quasistatic_eligible(poly)
    assert not ok and "isothermal" in reason
    with pytest.raises(SceneError, match="not eligible for the quasi-static level.*isothermal"):
        simulate_quasistatic(poly)
    co2 = Scene(chamber=base.chamber, cap=base.cap, name="co2",
                sources={"can": CO2Canister(pressure=50e3, orifice=Orifice(conductance=1e-10),
                                            saturation_pressure=5.7e6)})
    with pytest.raises(SceneError, match="CO2 canister"):
        simulate_quasistatic(co2)
    assert quasistatic_eligible(base) == (True, "")


def test_import_does_not_load_jax(tmp_path):
    code = ("import sys; import metacap_sim.levels.quasistatic as q; "
            "from metacap_sim.network.scene_file import load_scene; "
            "r = q.simulate_quasistatic(load_scene('gripper_90mL')); "
            "q.opening_times(load_scene('gripper_90mL'), 'chamber.volume', [5e-5, 9e-5]); "
            "bad = [m for m in ('jax', 'diffrax', 'equinox', 'optimistix') if m in sys.modules]; "
            "assert not bad, bad; print(r.events[0]['t_s'])")
    # run away from the source tree, so that the installed package is the one imported
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=False, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) > 0
