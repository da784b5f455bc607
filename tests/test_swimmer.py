"""The swimmer: stroke energy of the tethered robot, the untethered valve with the actuator on
its gas (quasi-static against hybrid)."""

import numpy as np
import pytest

from metacap_sim import simulate
from metacap_sim.laws.library import get_law
from metacap_sim.network.scene_file import load_scene
from metacap_sim.apps.swimmer import (stroke_energies, tethered_stroke_energy, untethered_valve,
                                      valve_stroke_energy)
from metacap_sim.units import P_ATM, R_CO2, T_REF
from metacap_sim.apps.valve import dynamic_cycle, quasistatic_cycle


@pytest.fixture(scope="module")
def untethered():
    return untethered_valve(get_law("valve_cap"), get_law("bending_actuator"))


def test_tethered_stroke_energy_hybrid_equals_coupled_snap():
    scene = load_scene("swimmer")
    run = simulate(scene, 1.6, model="hybrid", max_steps=256)
    (energy,) = stroke_energies(run, scene.actuator.law)
    expected = tethered_stroke_energy(scene.cap.law, scene.actuator.law, scene.chamber.volume)
    assert energy == pytest.approx(expected[0], rel=1e-6)
    assert 0.1 < energy < 0.3  # J: the fins' spring-back (~0.17 J)


def test_valve_gas_content_includes_the_actuator(untethered):
    v = untethered
    x = np.linspace(0.5e-6, 14e-6, 5)
    p = v.law.pressure(x)
    y = v.actuator_dv(p)
    np.testing.assert_allclose(v.actuator.pressure(y), p, rtol=1e-9)
    np.testing.assert_allclose(v.mass(x), (P_ATM + p) * (100e-6 + x + y) / (R_CO2 * T_REF),
                               rtol=1e-12)
    h = 1e-10
    np.testing.assert_allclose(v.mass_slope(x), (v.mass(x + h) - v.mass(x - h)) / (2 * h),
                               rtol=1e-6)
    th = v.thresholds
    assert th.mass["open_landing"] == pytest.approx(th.mass["open_onset"], rel=1e-12)
    assert valve_stroke_energy(v) > 0


def test_untethered_hybrid_matches_quasistatic(untethered):
    q = 2e-5
    qs = quasistatic_cycle(untethered, q)
    hy = dynamic_cycle(untethered, q, cycles=2)
    assert hy.oscillates[0] and hy.cycles[0] >= 2
    assert hy.frequency[0] == pytest.approx(qs.frequency[0], rel=1e-5)
    assert hy.mass_per_cycle[0] == pytest.approx(qs.mass_per_cycle[0], rel=1e-5)
