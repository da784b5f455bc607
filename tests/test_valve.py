"""The quasi-static oscillating valve: limits, closed forms, balances, regimes, JAX, CLI."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import quad

from metacap_sim.errors import SceneError
from metacap_sim.physics.flow import Orifice, RegulatedSupply
from metacap_sim.units import R_AIR, R_CO2, RHO_ISO8778, T_REF
from metacap_sim.apps.valve import (NO_INFLOW, RELIEF, THROTTLES, Valve, valve_inflows,
                                    cycle_trace, inflow_for_frequency, orifice_for_frequency,
                                    period_function, quasistatic_cycle)

KEYS = {"inflow_kg_s", "oscillates", "reason", "frequency_hz", "period_s", "t_charge_s",
        "t_discharge_s", "duty", "open_p_pa", "close_p_pa", "mass_per_cycle_kg", "endurance_s"}


def test_thresholds_follow_the_law(valve):
    th = valve.thresholds
    dv = th.dv
    assert dv["charge_start"] < valve.peak.dv < dv["open_onset"] < valve.open_dv
    assert valve.open_dv < dv["close_onset"] < valve.valley.dv < dv["open_landing"]
    # both snaps conserve the gas mass; the stability limits are mass extrema
    assert th.mass["open_landing"] == pytest.approx(th.mass["open_onset"], rel=1e-12)
    assert th.mass["charge_start"] == pytest.approx(th.mass["close_onset"], rel=1e-12)
    for key in ("open_onset", "close_onset"):
        slope = valve.mass_slope(dv[key])
        assert abs(slope) < 1e-9 * valve.mass(dv[key]) / valve.law.dv_max
    # snap-back just above the valley (the paper: ~3.5 kPa)
    assert valve.valley.p < th.p["close_onset"] < 1.1 * valve.valley.p


def test_low_inflow_limit_is_charge_limited(valve):
    th = valve.thresholds
    dm = th.mass["open_onset"] - th.mass["charge_start"]
    q = np.array([1e-9, 1e-8, 1e-7])
    r = quasistatic_cycle(valve, q)
    assert np.all(r.oscillates)
    np.testing.assert_allclose(r.t_charge, dm / q, rtol=1e-12)
    fraction = r.t_discharge / r.period
    assert np.all(np.diff(fraction) > 0) and fraction[0] < 1e-5
    excess = r.period * q / dm - 1.0  # = t_discharge / t_charge, proportional to q
    assert excess[0] < 1e-5
    np.testing.assert_allclose(excess[1:] / excess[:-1], 10.0, rtol=1e-2)
    np.testing.assert_allclose(r.duty, fraction)  # open exactly while discharging


def test_choked_rigid_chamber_discharge_is_exponential(law):
    """A 5 L chamber at a low ambient pressure, so the aperture is choked all the way:
    dm/dt = -C rho0 p and p V = m R T give, for a rigid V, p = p_f exp(-t/tau) with
    tau = V / (C rho0 R T), so t = tau ln(p_f / p_r) (+ the cap's own volume change dx, which
    adds dx / (C rho0 R T) and, through V = V0 + x, an error below dx / V0)."""
    v0, c = 5e-3, 3e-9
    valve = Valve(law, v0, Orifice(c, b=0.9), p0=20e3)
    th = valve.thresholds
    p_f, p_r = (valve.p0 + th.p[k] for k in ("open_landing", "close_onset"))
    assert valve.p0 / (valve.p0 + valve.valley.p) < 0.9  # choked throughout
    r = quasistatic_cycle(valve, 1e-12)
    x_f, x_r = th.dv["open_landing"], th.dv["close_onset"]
    k = c * RHO_ISO8778 * R_AIR * T_REF
    rigid = (v0 + 0.5 * (x_f + x_r)) / k * math.log(p_f / p_r)
    assert r.t_discharge[0] == pytest.approx(rigid + (x_f - x_r) / k, rel=(x_f - x_r) / v0)
    assert r.t_discharge[0] == pytest.approx(v0 / k * math.log(p_f / p_r), rel=1e-2)


def test_discharge_quadrature_against_adaptive_quad(valve):
    th = valve.thresholds.dv
    q_max = valve.inflow_range()[1]
    for q in (1e-5, 0.9 * q_max, 0.99 * q_max):
        def rate(x):
            return float(valve.mass_slope(x) / (valve.outflow(valve.p0 + valve.law.pressure(x)) - q))

        ref = quad(rate, th["close_onset"], th["open_landing"], points=[valve.valley.dv],
                   epsabs=0, epsrel=1e-12, limit=200)[0]
        assert quasistatic_cycle(valve, q).t_discharge[0] == pytest.approx(ref, rel=1e-9)


def test_mass_balance_per_cycle(valve):
    """What leaves through the aperture (integral of q_out dt while open, computed apart) is
    what came in over the cycle."""
    th = valve.thresholds.dv
    inlet = Orifice(1e-10)
    for source in (3e-5, RegulatedSupply(50e3, inlet)):
        r = quasistatic_cycle(valve, source)
        assert r.oscillates[0]

        def out(x):
            p = valve.p0 + valve.law.pressure(x)
            q_out = valve.outflow(p)
            q_in = valve_inflows(valve, source).mass_flow(p, valve)[0, 0]
            return float(valve.mass_slope(x) * q_out / (q_out - q_in))

        passed = quad(out, th["close_onset"], th["open_landing"], points=[valve.valley.dv],
                      epsrel=1e-11, limit=200)[0]
        assert r.mass_per_cycle[0] == pytest.approx(passed, rel=1e-8)
        assert r.mass_per_cycle[0] == pytest.approx(r.inflow[0] * r.period[0], rel=1e-12)
        assert r.endurance[0] == pytest.approx(12e-3 / r.inflow[0], rel=1e-12)


def test_non_oscillating_regimes_are_reported(law, valve):
    q_min, q_max = valve.inflow_range()
    assert q_min == 0.0
    assert q_max == pytest.approx(float(valve.outflow(valve.p0 + valve.valley.p)), rel=1e-12)
    r = quasistatic_cycle(valve, [0.0, 0.999 * q_max, 1.001 * q_max, 10 * q_max])
    assert list(r.oscillates) == [False, True, False, False]
    assert r.reason[0] == NO_INFLOW and "never closes" in r.reason[2]
    assert r.period[1] > 5 * quasistatic_cycle(valve, 0.5 * q_max).period[0]  # T -> inf
    assert all(v is None for k, v in r.rows()[2].items() if k not in
               ("inflow_kg_s", "oscillates", "reason"))
    # a supply below the peak pressure never opens the valve; a strong one never closes it
    inlet = Orifice(1e-10)
    p_lo, p_hi = valve.supply_range(inlet)
    assert p_lo == pytest.approx(valve.peak.p)
    s = quasistatic_cycle(valve, [RegulatedSupply(p, inlet)
                                  for p in (0.9 * p_lo, 0.5 * (p_lo + p_hi), 1.1 * p_hi)])
    assert list(s.oscillates) == [False, True, False]
    assert "never snaps open" in s.reason[0] and "never closes" in s.reason[2]
    # the membrane shuts before the reverse snap: it throttles instead
    late = Valve(law, 100e-6, Orifice(2e-9, b=0.3), open_dv=0.5 * (valve.thresholds.dv[
        "close_onset"] + valve.valley.dv))
    assert quasistatic_cycle(late, 1e-5).reason[0] == THROTTLES
    # the membrane opens before the snap: an aperture that relieves the inflow at the high
    # opening pressure passes it at the valley too, so no inflow makes this valve oscillate
    early = Valve(law, 100e-6, Orifice(2e-9, b=0.3),
                  open_dv=0.5 * (valve.peak.dv + valve.thresholds.dv["open_onset"]))
    lo, hi = early.inflow_range()
    assert lo > hi == q_max
    assert quasistatic_cycle(early, 0.5 * hi).reason[0] == RELIEF
    assert "never closes" in quasistatic_cycle(early, 1.5 * lo).reason[0]
    # a chamber below the critical volume: no snap at all
    small = quasistatic_cycle(Valve(law, 5e-6, Orifice(2e-9)), 1e-5)
    assert not small.oscillates[0] and "no snap" in small.reason[0]


def test_co2_holds_less_mass_per_cycle(law):
    air = quasistatic_cycle(Valve(law, 100e-6, Orifice(2e-9)), 1e-9)
    co2 = quasistatic_cycle(Valve(law, 100e-6, Orifice(2e-9), gas="co2"), 1e-9)
    assert co2.t_charge[0] == pytest.approx(air.t_charge[0] * R_AIR / R_CO2, rel=1e-9)


def test_cycle_trace_spans_the_period(valve):
    t, p, x = cycle_trace(valve, 1e-5)
    assert t[-1] == pytest.approx(quasistatic_cycle(valve, 1e-5).period[0], rel=1e-3)
    assert p.max() == pytest.approx(valve.peak.p, rel=1e-4)
    assert x[0] == x[-1]


def test_aperture_conversion(law):
    by_size = Valve(law, 100e-6, Orifice.from_aperture(3e-3, 0.7))
    c = 0.7 * math.pi * 3e-3**2 / 4 * 0.6847 / (RHO_ISO8778 * math.sqrt(R_AIR * T_REF))
    assert by_size.orifice.conductance == pytest.approx(c, rel=1e-3)


def test_jax_period_and_gradient(valve, law):
    import jax

    period = period_function(valve)
    base = (100e-6, 2e-9, 1e-5)
    assert float(period(*base)) == pytest.approx(quasistatic_cycle(valve, base[2]).period[0],
                                                 rel=1e-10)
    grad = jax.grad(period, argnums=(0, 1, 2))(*base)

    def numpy_period(v0, c, q):
        return quasistatic_cycle(Valve(law, v0, Orifice(c, b=0.3)), q).period[0]

    for k in range(3):
        h = 1e-5 * base[k]
        up, down = list(base), list(base)
        up[k] += h
        down[k] -= h
        fd = (numpy_period(*up) - numpy_period(*down)) / (2 * h)
        assert float(grad[k]) == pytest.approx(fd, rel=1e-6)
    sweep = jax.vmap(period, in_axes=(None, None, 0))(100e-6, 2e-9, np.array([5e-6, 1e-5]))
    np.testing.assert_allclose(sweep, quasistatic_cycle(valve, [5e-6, 1e-5]).period, rtol=1e-10)


def test_inverse_problems_hit_their_target(valve):
    import jax

    q = inflow_for_frequency(valve, 1.0)
    assert quasistatic_cycle(valve, q).frequency[0] == pytest.approx(1.0, rel=1e-9)
    q_high = inflow_for_frequency(valve, 1.0, branch="high")
    assert q_high > q and quasistatic_cycle(valve, q_high).frequency[0] == pytest.approx(1.0)
    # the gradient agrees: a Newton step on 1/T(q) = f from the root does not move it
    period = period_function(valve)
    freq = jax.jit(lambda v0, c, q: 1.0 / period(v0, c, q))
    slope = jax.grad(freq, argnums=2)(100e-6, 2e-9, q)
    assert abs(float(freq(100e-6, 2e-9, q) - 1.0) / float(slope)) < 1e-9 * q
    c = orifice_for_frequency(valve, 1e-5, 0.4)
    other = Valve(valve.law, 100e-6, Orifice(c, b=0.3))
    assert quasistatic_cycle(other, 1e-5).frequency[0] == pytest.approx(0.4, rel=1e-9)
    with pytest.raises(SceneError, match="at most"):
        inflow_for_frequency(valve, 100.0)



def test_cli_json_schema(run_cli):
    code, out, _ = run_cli("valve", "--inflow", "2e-6,0.5L/min,0,1", "--orifice-c",
                        "0.2dm3/(s*bar)", "--orifice-b", "0.3", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["law"] == "valve_cap" and doc["model"] == "quasistatic"
    rows = doc["results"]
    assert [set(r) for r in rows] == [KEYS] * 4
    assert rows[1]["inflow_kg_s"] == pytest.approx(0.5e-3 / 60 * RHO_ISO8778)
    assert [r["oscillates"] for r in rows] == [True, True, False, False]
    assert rows[0]["frequency_hz"] == pytest.approx(1 / rows[0]["period_s"])
    assert rows[2]["frequency_hz"] is None and rows[3]["reason"]
    assert doc["oscillation_range"]["quantity"] == "inflow_kg_s"


def test_cli_supply_aperture_and_plot(run_cli, tmp_path):
    png = tmp_path / "valve.png"
    code, out, _ = run_cli("valve", "--supply", "20kPa,50kPa", "--inlet-c", "1e-10",
                        "--aperture", "1mm", "--gas", "co2", "--plot", str(png))
    assert code == 0 and png.stat().st_size > 0
    assert "never snaps open" in out and "oscillates for supplies" in out


@pytest.mark.parametrize("argv", [
    ["--inflow", "1e-5"],                                             # no aperture
    ["--orifice-c", "2e-9"],                                          # no inflow
    ["--inflow", "1e-5", "--supply", "5e4", "--orifice-c", "2e-9"],   # both inflows
    ["--supply", "5e4", "--orifice-c", "2e-9"],                       # supply without inlet
    ["--inflow", "1e-5", "--orifice-c", "2e-9", "--aperture", "3mm"],
    ["--inflow", "1e-5", "--orifice-c", "2e-9", "--cd", "0.6"],
    ["--inflow", "fast", "--orifice-c", "2e-9"],
    ["--inflow", "-1e-5", "--orifice-c", "2e-9"],
    ["--inflow", "1e-5kPa", "--orifice-c", "2e-9"],
    ["--inflow", "1e-5", "--orifice-c", "-2e-9"],
    ["--inflow", "1e-5", "--orifice-c", "2e-9", "--open-dv", "1mL"],
    ["--inflow", "1e-5", "--orifice-c", "2e-9", "--inertance", "1e3"],
    ["no_such_law", "--inflow", "1e-5", "--orifice-c", "2e-9"],
    ["bending_actuator", "--inflow", "1e-5", "--orifice-c", "2e-9"],
])
def test_cli_rejects_bad_arguments(run_cli, argv):
    code, _, err = run_cli("valve", *argv)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("metacap-sim: error:")


def test_cli_cold_start_without_jax(tmp_path):
    script = ("import sys\n"
              "from metacap_sim.cli import main\n"
              "try:\n    main(['valve', '--inflow', '2e-6,5e-6,1e-5', '--orifice-c', '2e-9',"
              " '--json'])\nexcept SystemExit:\n    pass\n"
              "heavy = [m for m in ('jax', 'CoolProp', 'diffrax') if m in sys.modules]\n"
              "print('HEAVY', heavy, file=sys.stderr)\n")
    # run outside the source tree, so the installed package is the one imported
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, cwd=tmp_path)
    assert len(json.loads(done.stdout)["results"]) == 3
    assert done.stderr.strip().splitlines()[-1] == "HEAVY []"  # speed: see benchmarks/
