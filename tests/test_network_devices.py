"""Gas species, edge devices (gas-aware orifice, tube, check valve) and source waveforms."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from metacap_sim.errors import InputTypeError, SceneError
from metacap_sim.physics.flow import (
    CheckValve,
    CO2Canister,
    ConstantMassFlow,
    Orifice,
    Pump,
    RegulatedSupply,
    Tube,
    gas_factor,
)
from metacap_sim.physics.species import (
    SPECIES,
    GasProperties,
    air,
    mixture,
    pure,
    species_arrays,
)
from metacap_sim.units import R_AIR, R_CO2, T_REF
from metacap_sim.physics.waveform import TableWaveform, Waveform, waveform_from_toml

P0 = 101325.0
AIR, CO2 = pure("air"), pure("co2")


def jax_jnp():
    from metacap_sim._jax import jax_module, jax_numpy

    return jax_module(), jax_numpy()


def approx(value, rel, abs=0.0):
    """pytest.approx without its default absolute tolerance 1e-12 (flows are ~1e-6 kg/s)."""
    return pytest.approx(value, rel=rel, abs=abs)


def psi(gamma):
    return math.sqrt(gamma) * (2 / (gamma + 1)) ** ((gamma + 1) / (2 * (gamma - 1)))


# ------------------------------------------------------------------------------ species

def test_species_constants_match_coolprop():
    from CoolProp.CoolProp import PropsSI

    r, gamma, cp, mu = species_arrays()
    assert SPECIES == ("air", "co2") and r[0] == R_AIR and r[1] == R_CO2
    for i, fluid in enumerate(("Air", "CarbonDioxide")):
        cp0 = PropsSI("Cp0mass", "T", T_REF, "P", P0, fluid)
        r_cp = PropsSI("GAS_CONSTANT", fluid) / PropsSI("M", fluid)
        assert r[i] == approx(r_cp, rel=1e-3)
        assert gamma[i] == approx(cp0 / (cp0 - r_cp), rel=0.02)
        assert cp[i] == approx(cp0, rel=0.02)
        assert mu[i] == approx(PropsSI("V", "T", T_REF, "P", P0, fluid), rel=0.02)
    np.testing.assert_allclose(cp, gamma * r / (gamma - 1), rtol=1e-15)


def test_mixture_limits_and_rules():
    r, gamma, cp, mu = species_arrays()
    for y, i in (([1.0, 0.0], 0), ([0.0, 1.0], 1)):
        gas = mixture(y, 300.0)
        assert gas.temperature == 300.0
        assert gas.gas_constant == approx(r[i], rel=1e-15)
        assert gas.gamma == approx(gamma[i], rel=1e-14)
        assert gas.viscosity == approx(mu[i], rel=1e-14)
    y = np.array([[0.25, 0.75], [0.6, 0.4]])
    gas = mixture(y)
    np.testing.assert_allclose(gas.gas_constant, y @ r, rtol=1e-15)
    np.testing.assert_allclose(gas.gamma, (y @ cp) / (y @ cp - y @ r), rtol=1e-15)
    assert np.all((gas.viscosity > mu.min()) & (gas.viscosity < mu.max()))
    assert air(250.0) == GasProperties(250.0, R_AIR, 1.4, mu[0])


def test_mixture_under_jit_matches_numpy():
    jax, jnp = jax_jnp()
    y = np.array([[0.3, 0.7], [1.0, 0.0]])
    got = jax.jit(mixture)(jnp.asarray(y), jnp.asarray(310.0))
    want = mixture(y, 310.0)
    for a, b in zip(got, want):
        np.testing.assert_allclose(np.asarray(a), b, rtol=1e-14)


def test_unknown_species_is_named():
    with pytest.raises(SceneError, match="species = 'h2'.*air, co2"):
        pure("h2")
    with pytest.raises(SceneError, match="mass flow species"):
        ConstantMassFlow(1e-6, species="helium")


# ------------------------------------------------------------------------------ orifice

def test_gas_factor():
    assert gas_factor(R_AIR, 1.4) == 1.0
    assert gas_factor(R_CO2, CO2.gamma) == approx(
        math.sqrt(R_AIR / R_CO2) * psi(CO2.gamma) / psi(1.4), rel=1e-15)
    assert CO2.gamma == approx(1.29, rel=0, abs=0.005)


def test_orifice_edge_flow_air_is_mass_flow_exactly():
    orifice = Orifice(2e-9, b=0.3)
    p_a = np.array([5e5, 1.5e5, P0 * 1.0005, P0, 1.2e5])
    p_b = np.array([P0, 1.2e5, P0, P0, 3e5])
    got = orifice.edge_flow(p_a, p_b, air(300.0), air(280.0))
    np.testing.assert_array_equal(got, orifice.mass_flow(p_a, p_b, 300.0, 280.0))
    assert orifice.edge_flow(3e5, P0, AIR, AIR) == orifice.mass_flow(3e5, P0)


def test_orifice_edge_flow_co2_and_direction():
    orifice = Orifice(2e-9)
    factor = math.sqrt(287.05 / 188.92) * psi(CO2.gamma) / psi(1.4)
    for p_a, p_b in ((5e5, P0), (1.3e5, 1.2e5), (P0 * 1.0001, P0)):
        air_q = orifice.mass_flow(p_a, p_b)
        assert orifice.edge_flow(p_a, p_b, CO2, AIR) == approx(air_q * factor, rel=1e-14)
        # the flow takes the gas of the side it leaves
        assert orifice.edge_flow(p_b, p_a, CO2, AIR) == approx(-air_q, rel=1e-14)
        assert orifice.edge_flow(p_b, p_a, AIR, CO2) == approx(-air_q * factor,
                                                                       rel=1e-14)


def test_orifice_edge_flow_jit_and_grad():
    jax, jnp = jax_jnp()
    orifice = Orifice(2e-9)

    def q(p_a, y):
        return orifice.edge_flow(p_a, jnp.asarray(P0), mixture(y), AIR)

    y = jnp.array([0.0, 1.0])
    assert float(jax.jit(q)(jnp.asarray(3e5), y)) == approx(
        orifice.edge_flow(3e5, P0, CO2, AIR), rel=1e-13)
    assert np.isfinite(float(jax.grad(q)(jnp.asarray(P0), y)))


# ------------------------------------------------------------------------------ tube

TUBE = Tube(length=1.0, diameter=1e-3)


def poiseuille(tube, p1, p2, gas):
    return (math.pi * tube.diameter**4 * (p1 - p2) * (p1 + p2)
            / (256 * gas.viscosity * tube.length * gas.gas_constant * gas.temperature))


def blasius(tube, p1, p2, gas):
    """Solve (p1^2 - p2^2)/(2 R T) = f (L/D) G^2/2, f = 0.316 Re^-1/4, for q by bisection."""
    from scipy.optimize import brentq

    d, length, mu = tube.diameter, tube.length, gas.viscosity
    lhs = (p1**2 - p2**2) / (2 * gas.gas_constant * gas.temperature)

    def residual(g):
        return 0.316 * (g * d / mu) ** -0.25 * (length / d) * g**2 / 2 - lhs

    g = brentq(residual, 1e-9, 1e7, xtol=1e-14, rtol=1e-14)
    return g * math.pi * d**2 / 4


def test_tube_laminar_limit_is_poiseuille():
    # the friction-only balance is the Poiseuille closed form; the default (Fanno) balance adds
    # the acceleration term G^2 ln(p1/p2), which vanishes with the pressure drop
    friction = Tube(length=TUBE.length, diameter=TUBE.diameter, balance="friction")
    for gas in (AIR, CO2, mixture([0.5, 0.5], 320.0)):
        for dp in (1e-3, 0.1, 1.0):
            q = friction.edge_flow(P0 + dp, P0, gas, AIR if gas is CO2 else CO2)
            assert q == approx(poiseuille(TUBE, P0 + dp, P0, gas), rel=1e-12, abs=0)
            q_fanno = TUBE.edge_flow(P0 + dp, P0, gas, AIR if gas is CO2 else CO2)
            assert q_fanno == approx(q, rel=1e-6, abs=0) and q_fanno <= q
            re = TUBE.reynolds(P0 + dp, P0, gas, AIR)
            assert re == approx(4 * q_fanno / (math.pi * TUBE.diameter * gas.viscosity),
                                rel=1e-15)
            assert re < 0.3


def test_tube_turbulent_limit_is_blasius():
    # the friction-only balance with Blasius friction is the closed form of blasius()
    tube = Tube(length=2.0, diameter=4e-3, balance="friction")
    q = tube.edge_flow(6e5, P0, AIR, AIR)
    assert tube.reynolds(6e5, P0, AIR, AIR) > 4e4
    assert q == approx(blasius(tube, 6e5, P0, AIR), rel=1e-3)
    # in the transition (Re 2300-4000) the friction rises from Poiseuille's towards Blasius':
    # the flow lies between the two laws' flows
    p = P0 + 2e3
    assert 2300 < tube.reynolds(p, P0, AIR, AIR) < 4000
    q = tube.edge_flow(p, P0, AIR, AIR)
    assert blasius(tube, p, P0, AIR) < q < poiseuille(tube, p, P0, AIR)


def test_tube_continuous_and_zero_at_equal_pressure():
    p = P0 + np.linspace(-3e4, 3e4, 20001)
    q = TUBE.edge_flow(p, P0, CO2, AIR)
    assert np.all(np.diff(q) > 0)
    assert np.max(np.abs(np.diff(q))) < 1e-3 * np.max(np.abs(q))
    assert TUBE.edge_flow(P0, P0, CO2, AIR) == 0.0


def test_tube_gradient_at_zero_dp_is_the_laminar_slope():
    jax, jnp = jax_jnp()

    def q(p_a):
        return TUBE.edge_flow(p_a, jnp.asarray(P0), AIR, CO2)

    slope = float(jax.jit(jax.grad(q))(jnp.asarray(P0)))
    assert math.isfinite(slope)
    want = math.pi * TUBE.diameter**4 * 2 * P0 / (256 * AIR.viscosity * TUBE.length
                                                    * R_AIR * T_REF)
    assert slope == approx(want, rel=1e-12)
    grads = jax.grad(lambda d: Tube(1.0, d).edge_flow(jnp.asarray(P0), P0, AIR, AIR))(1e-3)
    assert math.isfinite(float(grads))


@settings(max_examples=200, deadline=None)
@given(p_a=st.floats(2e4, 1e6), p_b=st.floats(2e4, 1e6), y=st.floats(0, 1),
       t=st.floats(250, 350), dp=st.floats(1.0, 1e5))
def test_tube_antisymmetric_and_monotonic(p_a, p_b, y, t, dp):
    gas_a, gas_b = mixture([y, 1 - y], t), AIR
    q = TUBE.edge_flow(p_a, p_b, gas_a, gas_b)
    assert q == -TUBE.edge_flow(p_b, p_a, gas_b, gas_a)
    # raising either side's pressure never lowers the flow from it; raising the upstream one
    # always raises it (a choked tube does not feel its downstream pressure)
    q_up = TUBE.edge_flow(p_a + dp, p_b, gas_a, gas_b)
    assert q_up >= q - 1e-12 * abs(q)  # choked: equal up to rounding
    if p_a >= p_b:
        assert q_up > q
    assert np.sign(q) == np.sign(p_a - p_b)


@pytest.mark.parametrize("kw, name", [({"length": 0.0, "diameter": 1e-3}, "tube length"),
                                      ({"length": 1.0, "diameter": -1.0}, "tube diameter"),
                                      ({"length": math.nan, "diameter": 1e-3}, "tube length")])
def test_tube_bad_geometry(kw, name):
    with pytest.raises(SceneError, match=f"{name} = .*must be > 0 m"):
        Tube(**kw)


# ------------------------------------------------------------------------------ check valve

def test_check_valve():
    valve = CheckValve(cracking_pressure=5e3, conductance=2e-9)
    orifice = Orifice(2e-9)
    assert valve.edge_flow(P0, 2e5, AIR, AIR) == 0.0  # reverse
    assert valve.edge_flow(P0 + 4.9e3, P0, AIR, AIR) == 0.0  # below cracking
    assert valve.edge_flow(P0 + 5e3, P0, AIR, AIR) == 0.0  # at cracking
    for p_a in (P0 + 5.01e3, 1.5e5, 6e5):
        assert valve.edge_flow(p_a, P0, AIR, CO2) == orifice.mass_flow(p_a - 5e3, P0)
        assert valve.edge_flow(p_a, P0, CO2, AIR) == approx(
            orifice.edge_flow(p_a - 5e3, P0, CO2, AIR), rel=1e-15)
    p = P0 + 5e3 + np.linspace(-10, 10, 2001)
    q = valve.edge_flow(p, P0, AIR, AIR)
    assert np.all(np.diff(q) >= 0) and q.min() == 0.0
    assert 0 < valve.edge_flow(P0 + 5e3 + 1e-3, P0, AIR, AIR) < 1e-9  # continuous at cracking


def test_check_valve_jit_and_validation():
    jax, jnp = jax_jnp()
    valve = CheckValve(2e3, 1e-9, b=0.4)
    f = jax.jit(lambda p: valve.edge_flow(p, P0, AIR, AIR))
    assert float(f(jnp.asarray(2e5))) == approx(valve.edge_flow(2e5, P0, AIR, AIR),
                                                       rel=1e-13)
    assert math.isfinite(float(jax.grad(lambda p: valve.edge_flow(p, P0, AIR, AIR))(2e5)))
    with pytest.raises(SceneError, match="check valve cracking_pressure = -1.0: must be >= 0"):
        CheckValve(-1.0, 1e-9)
    with pytest.raises(SceneError, match="check valve conductance"):
        CheckValve(0.0, 0.0)


# ------------------------------------------------------------------------------ waveforms

def test_waveform_shapes():
    sq = Waveform("square", period=1.0, duty=0.3, low=0.2, high=2.0, start=0.5)
    t = np.array([0.0, 0.49, 0.5, 0.79, 0.81, 1.49, 1.5, 1.85])
    np.testing.assert_allclose(sq.factor(t), [0.2, 0.2, 2.0, 2.0, 0.2, 0.2, 2.0, 0.2])
    np.testing.assert_allclose(sq.jump_times(3.0), [0.5, 0.8, 1.5, 1.8, 2.5, 2.8])
    sine = Waveform("sine", period=2.0, start=1.0)
    np.testing.assert_allclose(sine.factor(np.array([0.5, 1.0, 1.5, 2.0, 3.0])),
                               [0.0, 0.0, 0.5, 1.0, 0.0], atol=1e-15)
    assert sine.jump_times(10.0).size == 0
    ramp = Waveform("ramp", period=2.0, start=1.0, low=1.0, high=3.0)
    np.testing.assert_allclose(ramp.factor(np.array([0.0, 1.0, 2.0, 3.0, 9.0])),
                               [1.0, 1.0, 2.0, 3.0, 3.0])
    np.testing.assert_allclose(ramp.jump_times(2.5), [1.0])
    step = Waveform("step", start=0.25, high=0.5)
    assert step.factor(0.2) == 0.0 and step.factor(0.25) == 0.5
    np.testing.assert_allclose(step.jump_times(1.0), [0.25])


def test_waveform_rise_makes_edges_continuous():
    sq = Waveform("square", period=1.0, duty=0.5, rise=0.1)
    np.testing.assert_allclose(sq.factor(np.array([0.0, 0.05, 0.1, 0.5, 0.55, 0.6, 1.05])),
                               [0.0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(sq.jump_times(1.0), [0.1, 0.5, 0.6, 1.0])
    t = np.linspace(0, 3, 30001)
    assert np.max(np.abs(np.diff(sq.factor(t)))) < 2e-3
    with pytest.raises(SceneError, match="waveform rise = 0.6: must be <= "):
        Waveform("square", period=1.0, rise=0.6)


@settings(max_examples=200, deadline=None)
@given(shape=st.sampled_from(["square", "sine", "ramp", "step"]), t=st.floats(-10, 100),
       low=st.floats(-5, 5), span=st.floats(0, 5), duty=st.floats(0.01, 0.99),
       start=st.floats(-3, 3))
def test_waveform_between_low_and_high(shape, t, low, span, duty, start):
    period = None if shape == "step" else 0.7
    w = Waveform(shape, period=period, duty=duty, low=low, high=low + span, start=start)
    assert low - 1e-12 <= w.factor(t) <= low + span + 1e-12


def test_waveform_under_jit():
    jax, jnp = jax_jnp()
    t = np.linspace(-1, 5, 61)
    for w in (Waveform("square", period=1.0, duty=0.3, rise=0.05),
              Waveform("sine", period=1.5), Waveform("ramp", period=2.0, start=1.0),
              Waveform("step", start=1.0)):
        np.testing.assert_allclose(np.asarray(jax.jit(w.factor)(jnp.asarray(t))), w.factor(t),
                                   atol=1e-12)
    slope = jax.grad(Waveform("sine", period=2.0).factor)(jnp.asarray(0.5))
    assert float(slope) == approx(math.pi / 2, rel=1e-12)


@pytest.mark.parametrize("kw, message", [
    ({"shape": "squar", "period": 1.0}, "did you mean 'square'"),
    ({"shape": "sine"}, "period: required"),
    ({"shape": "step", "period": 1.0}, "period: not used"),
    ({"shape": "square", "period": 1.0, "duty": 1.5}, "waveform duty = 1.5"),
    ({"shape": "square", "period": -1.0}, "waveform period = -1"),
    ({"shape": "sine", "period": 1.0, "rise": 0.1}, "waveform rise"),
])
def test_waveform_bad_input(kw, message):
    with pytest.raises(SceneError, match=message):
        Waveform(**kw)


@pytest.mark.parametrize("text, kind, times, values", [
    ("time [s],factor\n0,0\n1,1\n", "factor", [0, 1], [0, 1]),
    ("# a comment\nt_s,rate_g_s\n0,1\n2,3\n", "mass_flow", [0, 2], [1e-3, 3e-3]),
    ("time [ms], rate [g/s]\n0, 1\n500, 2\n", "mass_flow", [0, 0.5], [1e-3, 2e-3]),
    ("t_s,p_set_kPa\n0,10\n1,20\n", "pressure", [0, 1], [1e4, 2e4]),
    ("time (min),flow [L/min]\n0,1\n1,1\n", "mass_flow", [0, 60], [1.185e-3 / 60] * 2),
])
def test_table_waveform_from_csv(tmp_path, text, kind, times, values):
    path = tmp_path / "w.csv"
    path.write_text(text)
    table = TableWaveform.from_csv(path)
    assert table.kind == kind
    np.testing.assert_allclose(table.times, times)
    np.testing.assert_allclose(table.values, values, rtol=1e-15)


def test_table_waveform_interpolates_and_holds():
    jax, jnp = jax_jnp()
    table = TableWaveform([0.0, 1.0, 3.0], [1.0, 3.0, 2.0])
    t = np.array([-1.0, 0.0, 0.5, 2.0, 3.0, 10.0])
    np.testing.assert_allclose(table.value(t), [1.0, 1.0, 2.0, 2.5, 2.0, 2.0])
    np.testing.assert_allclose(np.asarray(jax.jit(table.value)(jnp.asarray(t))), table.value(t))
    np.testing.assert_allclose(table.jump_times(2.0), [1.0])


@pytest.mark.parametrize("text, message", [
    ("t_s,factor\n0,1\n0,2\n", r"w.csv line 3: time 0 s is not after the previous 0 s"),
    ("t_s,factor\n# c\n0,1\n1,nan\n", r"w.csv line 4: .*not a finite number"),
    ("t_s,factor\n0,1\n", "at least 2 rows"),
    ("t_s,factor\n0,1\n1,x\n", "w.csv line 3: cannot read"),
    ("t_s,factor,extra\n", "w.csv line 1: 3 fields"),
    ("t,factor\n0,1\n1,1\n", "w.csv line 1: column 't' needs a time unit"),
    ("t_s,rate\n0,1\n1,1\n", "column 'rate' needs 'factor' or a mass-flow"),
    ("t_s,rate [g/sec]\n0,1\n1,1\n", "column 'rate \\[g/sec\\]'"),
    ("# nothing\n", "no header line"),
])
def test_table_waveform_bad_files(tmp_path, text, message):
    path = tmp_path / "w.csv"
    path.write_text(text)
    with pytest.raises(SceneError, match=message):
        TableWaveform.from_csv(path)


def test_waveform_from_toml(tmp_path, monkeypatch):
    w = waveform_from_toml({"shape": "square", "period": "500 ms", "duty": 0.3}, "[w]", ".")
    assert w == Waveform("square", period=0.5, duty=0.3)
    w = waveform_from_toml({"shape": "ramp", "period": 2, "start": "1 min", "high": "2"},
                           "[w]")
    assert (w.period, w.start, w.high) == (2.0, 60.0, 2.0)
    (tmp_path / "flow.csv").write_text("t_s,rate_g_s\n0,1\n1,2\n")
    table = waveform_from_toml({"table": "flow.csv"}, "[w]", tmp_path)
    assert table.kind == "mass_flow"
    monkeypatch.chdir(tmp_path)
    assert waveform_from_toml({"table": "flow.csv"}, "[w]", "elsewhere").kind == "mass_flow"
    for value, message in (
            ({"shape": "square", "perod": 1}, "unknown key 'perod' \\(did you mean 'period'"),
            ({"period": 1}, "missing 'shape'"),
            ({"table": "nope.csv"}, "table 'nope.csv': no such file"),
            ({"table": "flow.csv", "shape": "step"}, "'table' takes no other keys"),
            ({"shape": "square", "period": "1 kg"}, "\\[w\\] period: unknown time unit"),
            ({"shape": "square", "period": 1, "duty": 2}, "\\[w\\]: waveform duty = 2"),
            ("square", "expected an inline table")):
        with pytest.raises(SceneError, match=message):
            waveform_from_toml(value, "[w]", tmp_path)


# ------------------------------------------------------------------------------ sources

ORIFICE = Orifice(2e-9)


def sources(waveform=None):
    return [ConstantMassFlow(2e-6, waveform=waveform),
            Pump(free_flow=2e-5, stall_pressure=7e4, waveform=waveform),
            RegulatedSupply(pressure=5e4, orifice=ORIFICE, waveform=waveform),
            CO2Canister(pressure=5e4, orifice=ORIFICE, mass=1e-3, saturation_pressure=5.7e6,
                        waveform=waveform)]


def test_flow_at_without_waveform_is_mass_flow():
    p = np.array([P0, 1.2e5, 1.6e5])
    for source in sources():
        for delivered in (0.0, 0.9995e-3):
            np.testing.assert_array_equal(source.flow_at(3.0, p, 300.0, delivered, P0),
                                          source.mass_flow(p, 300.0, delivered, P0))


def test_flow_at_with_factor():
    w = Waveform("square", period=1.0, duty=0.5, low=0.25, high=1.0)
    p, d = 1.2e5, 0.9995e-3
    for t, f in ((0.2, 1.0), (0.7, 0.25)):
        mf, pump, supply, can = sources(w)
        assert mf.flow_at(t, p, T_REF, d, P0) == approx(2e-6 * f, rel=1e-15)
        assert pump.flow_at(t, p, T_REF, d, P0) == approx(pump.mass_flow(p, T_REF, d, P0) * f,
                                                             rel=1e-15)
        assert supply.flow_at(t, p, T_REF, d, P0) == approx(
            RegulatedSupply(5e4 * f, ORIFICE).mass_flow(p, T_REF, d, P0), rel=1e-15)
        assert can.flow_at(t, p, T_REF, d, P0) == approx(
            CO2Canister(5e4 * f, ORIFICE, mass=1e-3, saturation_pressure=5.7e6)
            .mass_flow(p, T_REF, d, P0), rel=1e-15)


def test_flow_at_with_tables():
    rate = TableWaveform([0.0, 1.0], [1e-6, 3e-6], "mass_flow")
    assert ConstantMassFlow(2e-6, waveform=rate).flow_at(0.5, P0, T_REF, 0.0, P0) == approx(
        2e-6, rel=1e-15)
    pressure = TableWaveform([0.0, 1.0], [0.0, 4e4], "pressure")
    supply = RegulatedSupply(5e4, ORIFICE, waveform=pressure)
    assert supply.set_pressure(0.5) == 2e4
    assert supply.flow_at(0.5, 1.1e5, T_REF, 0.0, P0) == approx(
        RegulatedSupply(2e4, ORIFICE).mass_flow(1.1e5, T_REF, 0.0, P0), rel=1e-15)
    with pytest.raises(SceneError, match="pump waveform: a table of mass_flow cannot drive a "
                                         "pump \\(use a table of factor\\)"):
        Pump(2e-5, 7e4, waveform=rate)
    with pytest.raises(SceneError, match="supply waveform: a table of mass_flow"):
        RegulatedSupply(5e4, ORIFICE, waveform=rate)
    with pytest.raises(SceneError, match="mass flow waveform: a table of pressure"):
        ConstantMassFlow(1e-6, waveform=pressure)
    with pytest.raises(InputTypeError, match="waveform = 'square'"):
        ConstantMassFlow(1e-6, waveform="square")


def test_source_species():
    assert ConstantMassFlow(1e-6).gas_constant == R_AIR
    assert ConstantMassFlow(1e-6, species="co2").gas_constant == R_CO2
    can = CO2Canister(5e4, ORIFICE, saturation_pressure=5.7e6)
    assert (can.species, can.gas_constant) == ("co2", R_CO2)
    assert RegulatedSupply(5e4, ORIFICE).species == "air"


def test_flow_at_under_jit():
    jax, jnp = jax_jnp()
    w = Waveform("sine", period=1.0)
    for source in sources(w):
        f = jax.jit(lambda t, p, s=source: s.flow_at(t, p, T_REF, 0.0, P0))
        for t in (0.1, 0.5):
            assert float(f(jnp.asarray(t), jnp.asarray(1.2e5))) == approx(
                source.flow_at(t, 1.2e5, T_REF, 0.0, P0), rel=1e-12, abs=1e-20)


def test_iso6358_gradient_finite_at_equal_pressures():
    """The laminar blend gives a finite slope at r = 1 (no NaN from the unselected branch)."""
    jax, jnp = jax_jnp()
    orifice = Orifice(2e-9)
    slope = float(jax.grad(lambda p: orifice.mass_flow(p, P0))(jnp.asarray(P0)))
    dp = 1e-3
    assert slope == approx(orifice.mass_flow(P0 + dp, P0) / dp, rel=1e-6)


def test_a_run_that_leaves_the_tube_law_warns_once_naming_the_tube():
    """A 50 mL chamber at 400 kPa gauge blown down through a short tube to ambient: the exit
    chokes at the start (p1/p2 ~ 5 across a tube of f L/(2D) ~ 1), so the run warns in one line
    naming the tube and the time (stats['warnings'] and a MetacapWarning); a gentle run through
    the same tube does not warn."""
    from metacap_sim.errors import MetacapWarning
    from metacap_sim.network.description import Edge, Network, Node
    from metacap_sim.solve.run import simulate_network

    tube = Tube(length=0.02, diameter=1e-3)

    def run(pressure):
        net = Network(nodes=(Node("tank", 50e-6, pressure=pressure),),
                      edges=(Edge("nozzle", "tank", "ambient", tube),), name="blowdown", t1=0.2)
        return simulate_network(net)

    with pytest.warns(MetacapWarning, match=r"tube 'nozzle' leaves its law at t = 0 s: the "
                                            r"exit speed .* \(choked exit"):
        res = run(4e5)
    (line,) = res.stats["warnings"]
    assert line.startswith("tube 'nozzle' leaves its law at t = 0 s")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", MetacapWarning)
        assert "warnings" not in run(2e3).stats
