"""The valve's dynamic levels against the quasi-static one: frequency, the M -> 0 limit of the
inertial cap, mass balance per cycle, the gated vent's event, the scene file and the CLI.

Compiles dominate the run time: the runs share the valve scene's structure, and the CLI test
uses the fixture's inflows so that its sweep has the same shape (one compile).
"""

import dataclasses
import json

import numpy as np
import pytest
from scipy.integrate import quad

from metacap_sim.solve.simulation import simulate, sweep
from metacap_sim.physics.flow import Orifice
from metacap_sim.network.scene_file import load_scene
from metacap_sim.apps.valve import (Valve, cycle_from_run, dynamic_cycle,
                                    dynamic_runs, quasistatic_cycle, valve_scene)

INFLOWS = np.array([5e-6, 1e-5, 2e-5])  # kg/s


@pytest.fixture(scope="module")
def hybrid(valve):
    return dynamic_runs(valve, INFLOWS)


def test_hybrid_frequency_matches_quasistatic(valve, hybrid):
    qs, runs = hybrid
    res = dynamic_cycle(valve, INFLOWS)
    assert res.model == "hybrid" and np.all(res.oscillates)
    assert np.all(res.cycles >= 4)
    # the target is 0.5 %; both levels solve the same equations, so they agree to
    # the ODE tolerance (valve.DYNAMIC_TOL; measured: 1e-7 .. 7e-7)
    np.testing.assert_allclose(res.frequency, qs.frequency, rtol=1e-5)
    np.testing.assert_allclose(res.t_discharge, qs.t_discharge, rtol=1e-5)
    np.testing.assert_allclose(res.duty, qs.duty, rtol=1e-5)
    np.testing.assert_allclose(res.open_p, qs.open_p, rtol=1e-7)
    np.testing.assert_allclose(res.close_p, qs.close_p, rtol=1e-7)
    np.testing.assert_allclose(res.mass_per_cycle, qs.mass_per_cycle, rtol=1e-5)
    kinds = [e["kind"] for e in runs[1].events[:4]]
    assert kinds == ["snap", "vent_open", "snap_back", "vent_close"]


def test_mass_balance_per_cycle(hybrid):
    """Over the averaged cycles the gas mass returns to its value, what came in went out, and
    along the whole run the gas mass change is the integral of the flows."""
    for run in hybrid[1]:
        s = run.series
        backs = [e["t_s"] for e in run.events if e["kind"] == "snap_back"]
        a, b = backs[0], backs[-1]

        def at(t, values):
            return np.interp(t, s["t"], values)

        m_in = at(b, s["delivered"][:, 0]) - at(a, s["delivered"][:, 0])
        m_out = -(at(b, s["delivered"][:, 1]) - at(a, s["delivered"][:, 1]))
        assert m_out == pytest.approx(m_in, rel=1e-8)
        assert at(b, s["gas_mass"]) == pytest.approx(at(a, s["gas_mass"]), rel=1e-10)
        np.testing.assert_allclose(s["gas_mass"] - s["gas_mass"][0],
                                   s["delivered"].sum(axis=1), rtol=1e-9,
                                   atol=1e-10 * s["gas_mass"][0])
        assert cycle_from_run(run)["mass"] == pytest.approx(m_in / (len(backs) - 1), rel=1e-12)


def test_inertial_period_tends_to_hybrid_like_m_one_third(valve, hybrid):
    """Slow passage through the folds (DESIGN.md s. 2): at a fixed damping ratio the period
    excess shrinks like M^(1/3); a Richardson step on that law recovers the hybrid period."""
    q = INFLOWS[1]
    t_hybrid = cycle_from_run(hybrid[1][1])["period"]
    inertances = np.array([1e3, 1e2, 1e1])
    scene = valve_scene(valve, q)
    t1 = 4.5 * quasistatic_cycle(valve, q).period[0]
    runs = sweep(scene, t1, "cap.inertance", inertances, model="inertial", max_steps=4096)
    periods = np.array([cycle_from_run(r)["period"] for r in runs])
    excess = periods / t_hybrid - 1
    assert np.all(excess > 0) and np.all(np.diff(excess) < 0)
    assert 0.08 < excess[0] < 0.15  # the delay is physics: ~12 % at M = 1e3 Pa s^2/m^3
    slopes = np.diff(np.log(excess)) / np.diff(np.log(inertances))
    assert slopes == pytest.approx([1 / 3, 1 / 3], abs=0.05)
    r = (inertances[1] / inertances[2]) ** (1 / 3)
    limit = (r * periods[2] - periods[1]) / (r - 1)
    assert limit == pytest.approx(t_hybrid, rel=5e-3)


def test_gate_opening_inside_a_branch_is_an_event(law):
    """A membrane that opens before the snap (x_open between the peak and the stability
    limit) and a weak aperture: the gate opens at m(x_open) = m0 + q t, the cap then climbs
    with dm/dt = q - q_out(p) to the snap, t_snap - t_open = int m'(x)/(q - q_out) dx."""
    valve = Valve(law, 100e-6, Orifice(2e-11, b=0.3), open_dv=4.3e-6)
    q = 1e-5
    x_s = valve.thresholds.dv["open_onset"]
    assert valve.open_dv < x_s
    t_open = float(valve.mass(valve.open_dv) - valve.mass(0.0)) / q

    def rate(x):
        return float(valve.mass_slope(x) / (q - valve.outflow(valve.p0 + law.pressure(x))))

    t_snap = t_open + quad(rate, valve.open_dv, x_s, epsrel=1e-12)[0]
    run = simulate(valve_scene(valve, q), t_snap + 0.05, model="hybrid")
    opened, snap = run.events[:2]
    assert opened["kind"] == "vent_open" and snap["kind"] == "snap"
    assert opened["dv_m3"] == pytest.approx(valve.open_dv, rel=1e-9)
    assert opened["t_s"] == pytest.approx(t_open, rel=1e-9)
    assert snap["t_s"] == pytest.approx(t_snap, rel=1e-7)
    s = run.series
    shut = s["gates"][:, 0] == 0
    assert np.all(s["t"][shut] <= opened["t_s"])
    assert np.all(s["flows"][shut, 1] == 0) and np.all(s["flows"][~shut, 1] < 0)


def test_shipped_valve_scene_is_the_quasistatic_valve(law):
    scene = load_scene("valve")
    vent = scene.vents["aperture"]
    three_mm = Orifice.from_aperture(3e-3, 0.7)
    assert vent.conductance == pytest.approx(three_mm.conductance, rel=1e-9)
    assert vent.b == pytest.approx(three_mm.b)
    supply = scene.sources["supply"]
    valve = Valve(law, scene.chamber.volume, vent)
    assert scene.gates["aperture"] == pytest.approx(valve.open_dv, rel=1e-9)
    qs = quasistatic_cycle(valve, supply)
    assert qs.frequency[0] == pytest.approx(1.0, abs=0.01)
    got = cycle_from_run(simulate(scene, model="hybrid"))
    assert got["cycles"] >= 3
    assert got["period"] == pytest.approx(qs.period[0], rel=1e-5)
    assert got["mass"] == pytest.approx(qs.mass_per_cycle[0], rel=1e-5)


def test_scene_gate_is_validated(law):
    from metacap_sim.errors import SceneError

    scene = valve_scene(Valve(law, 100e-6, Orifice(2e-9)), 1e-5)
    with pytest.raises(SceneError, match="no such vent"):
        dataclasses.replace(scene, gates={"aperturr": 7e-6})
    with pytest.raises(SceneError, match="opens_above"):
        dataclasses.replace(scene, gates={"aperture": 1.0})



def test_cli_hybrid_json(run_cli, hybrid):
    inflows = ",".join(f"{q:g}" for q in INFLOWS) + ",1"
    code, out, _ = run_cli("valve", "--inflow", inflows, "--orifice-c", "2e-9",
                        "--orifice-b", "0.3", "--model", "hybrid", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["model"] == "hybrid"
    rows = doc["results"]
    assert [r["oscillates"] for r in rows] == [True, True, True, False]
    assert "never closes" in rows[3]["reason"] and rows[3]["frequency_hz"] is None
    for row, f in zip(rows, hybrid[0].frequency):
        if row["oscillates"]:
            assert row["frequency_hz"] == pytest.approx(f, rel=1e-5)
            assert row["cycles_averaged"] >= 4


@pytest.mark.parametrize("argv", [
    ["--model", "hybrid", "--cycles", "0"],
    ["--model", "hybrid", "--inertance", "1e3"],
    ["--model", "hybird"],
])
def test_cli_dynamic_rejects_bad_arguments(run_cli, argv):
    code, _, err = run_cli("valve", "--inflow", "1e-5", "--orifice-c", "2e-9", *argv)
    assert code == 2 and err.startswith("metacap-sim: error:")
