"""Flow devices: ISO 6358 orifice values and the source laws."""

import math

import numpy as np
import pytest

from metacap_sim.errors import SceneError
from metacap_sim.physics.flow import (CO2Canister, ConstantMassFlow, Orifice, Pump,
                                      RegulatedSupply, co2_saturation_pressure, iso6358_mass_flow)

RHO0, T0 = 1.185, 293.15
C = 1e-8  # 1 dm^3/(s bar)


def test_choked_flow_is_c_p1_rho0():
    q = iso6358_mass_flow(6e5, 1e5, C, b=0.5, laminar_ratio=None)
    assert q == pytest.approx(C * 6e5 * RHO0, rel=1e-14)
    hot = iso6358_mass_flow(6e5, 1e5, C, b=0.5, temperature=2 * T0, laminar_ratio=None)
    assert hot == pytest.approx(q / math.sqrt(2.0), rel=1e-14)


def test_subsonic_flow_matches_the_ellipse():
    p1, r, b = 2e5, 0.8, 0.4
    expected = C * p1 * RHO0 * math.sqrt(1 - ((r - b) / (1 - b)) ** 2)
    assert iso6358_mass_flow(p1, r * p1, C, b=b, laminar_ratio=None) == pytest.approx(
        expected, rel=1e-14)
    m = 0.65  # ISO 6358-1:2013 subsonic index
    expected = C * p1 * RHO0 * (1 - ((r - b) / (1 - b)) ** 2) ** m
    assert iso6358_mass_flow(p1, r * p1, C, b=b, m=m, laminar_ratio=None) == pytest.approx(
        expected, rel=1e-14)


def test_continuous_at_the_critical_ratio_and_zero_at_equal_pressures():
    b, p1 = 0.45, 3e5
    below = iso6358_mass_flow(p1, (b - 1e-9) * p1, C, b=b, laminar_ratio=None)
    above = iso6358_mass_flow(p1, (b + 1e-9) * p1, C, b=b, laminar_ratio=None)
    assert above == pytest.approx(below, rel=1e-8)
    assert iso6358_mass_flow(p1, p1, C, b=b, laminar_ratio=None) == 0.0


def test_laminar_blend_on_and_off():
    p1, b = 2e5, 0.5
    r = np.array([0.9995, 0.9999])
    pure = iso6358_mass_flow(p1, r * p1, C, b=b, laminar_ratio=None)
    blended = iso6358_mass_flow(p1, r * p1, C, b=b, laminar_ratio=0.999)
    at_edge = iso6358_mass_flow(p1, 0.999 * p1, C, b=b, laminar_ratio=None)
    # blended: the straight line from the law's value at r = 0.999 to zero at r = 1
    assert blended == pytest.approx(at_edge * (1 - r) / 1e-3, rel=1e-12)
    assert np.all(blended < pure)  # the pure law has an infinite slope at r -> 1
    assert iso6358_mass_flow(p1, 0.9 * p1, C, b=b) == iso6358_mass_flow(
        p1, 0.9 * p1, C, b=b, laminar_ratio=None)


def test_flow_reverses_with_the_pressure_difference():
    for p2 in (1e5, 1.9e5, 1.9999e5):
        assert iso6358_mass_flow(p2, 2e5, C) == -iso6358_mass_flow(2e5, p2, C)


def test_standard_flow_and_constant_mass_flow():
    standard = ConstantMassFlow.from_standard_flow(1e-3 / 60)  # 1 L/min
    assert standard.mass_flow(2e5, T0, 0.0, 101325.0) == pytest.approx(1.975e-5, rel=1e-12)
    assert ConstantMassFlow(2e-6).mass_flow(5e5, T0, 1.0, 101325.0) == 2e-6


def test_pump_curve_is_linear_between_free_flow_and_stall():
    pump = Pump(free_flow=1.5e-3 / 60, stall_pressure=70e3)
    free = RHO0 * 1.5e-3 / 60
    gauge = np.array([0.0, 35e3, 70e3, 90e3])
    q = pump.mass_flow(101325.0 + gauge, T0, 0.0, 101325.0)
    assert q == pytest.approx([free, free / 2, 0.0, 0.0], rel=1e-12, abs=1e-20)
    with pytest.raises(SceneError, match="stall_pressure"):
        Pump(free_flow=1e-5, stall_pressure=-1.0)


def test_regulated_supply_flows_both_ways_through_its_orifice():
    supply = RegulatedSupply(pressure=50e3, orifice=Orifice(C, b=0.5, laminar_ratio=None))
    p_set = 101325.0 + 50e3
    assert supply.mass_flow(p_set, T0, 0.0, 101325.0) == 0.0
    assert supply.mass_flow(101325.0, T0, 0.0, 101325.0) == pytest.approx(
        iso6358_mass_flow(p_set, 101325.0, C, laminar_ratio=None), rel=1e-14)
    assert supply.mass_flow(p_set + 20e3, T0, 0.0, 101325.0) < 0  # a relieving regulator


def test_co2_canister_saturation_and_finite_content():
    p_sat = co2_saturation_pressure(T0)
    assert p_sat == pytest.approx(5.73e6, rel=5e-3)  # CO2 vapour pressure at 20 C
    can = CO2Canister(pressure=50e3, orifice=Orifice(C), mass=0.016)
    q0 = can.mass_flow(101325.0, T0, 0.0, 101325.0)
    assert q0 > 0
    assert can.mass_flow(101325.0, T0, 0.016, 101325.0) == 0.0
    assert can.mass_flow(101325.0, T0, 0.016 * 0.995, 101325.0) == pytest.approx(q0 / 2, rel=1e-9)
    wide_open = CO2Canister(pressure=10e6, orifice=Orifice(C), mass=0.016)
    assert wide_open.supply_pressure(0.0, 101325.0) == pytest.approx(p_sat)
    with pytest.raises(SceneError, match="critical point"):
        co2_saturation_pressure(310.0)


def test_orifice_flow_takes_the_temperature_of_the_side_it_leaves():
    """ISO 6358's T1 is the upstream temperature in either direction: backflow from ambient
    into a hot chamber arrives at the ambient temperature, not the chamber's."""
    o = Orifice(C)
    hot, ambient = 400.0, T0
    out = o.mass_flow(2e5, 1e5, hot, ambient)
    back = o.mass_flow(1e5, 2e5, hot, ambient)
    assert out == pytest.approx(iso6358_mass_flow(2e5, 1e5, C, temperature=hot))
    assert back == pytest.approx(-iso6358_mass_flow(2e5, 1e5, C, temperature=ambient))
    assert -back / out == pytest.approx(np.sqrt(hot / ambient))
