"""The impact level: the energy balance that decides a catch, against diffrax runs and an
independent scipy integration of the same mechanics; the ledger of energy; refusals.

All runs share one force table size (one compiled program for the rigid contact, one for the
penalty contact).
"""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from metacap_sim.errors import MetacapError, SceneError
from metacap_sim.laws.force_law import ForceLaw
from metacap_sim.levels.impact import simulate_impact, snap_time_quadrature, threshold_speed
from metacap_sim.network.impact_scene import (ForceCap, ImpactScene, Impactor, LinearActuator,
                                              impact_scene_from_dict)

K, A, B = 2000.0, 4e-3, 8e-3  # a bistable cubic F = k d (1 - d/a)(1 - d/b): E_b = k a^2 / 8
E_B = K * A**2 * (1 / 6 - A / (12 * B))
M = 0.05  # the 50 g impactor


def cubic(d):
    return K * d * (1 - d / A) * (1 - d / B)


@pytest.fixture(scope="module")
def law():
    d = np.linspace(0.0, 12e-3, 81)
    return ForceLaw.from_arrays(d, cubic(d), name="cubic")


def scene(law, speed, mass=0.0, damping=0.0, t1=0.03, **hit):
    return ImpactScene(ForceCap(law, mass=mass, damping=damping), Impactor(M, speed, **hit),
                       t1=t1)


def reference_snap(speed, mass=0.0, damping=0.0, t1=0.03):
    """The snap time of a rigid impact by scipy (DOP853) on the polynomial itself: after the
    plastic collision, (m + mc) u' = -F(d) - c u until d = a; None if it turns back first."""
    total = M + mass

    def rhs(t, y):
        return [y[1], (-cubic(y[0]) - damping * y[1]) / total]

    def at_a(t, y):
        return y[0] - A
    at_a.terminal, at_a.direction = True, 1

    def back(t, y):
        return y[1]
    back.terminal, back.direction = True, -1
    sol = solve_ivp(rhs, (0, t1), [0.0, M * speed / total], method="DOP853", rtol=1e-12,
                    atol=1e-15, events=(at_a, back))
    return sol.t_events[0][0] if sol.t_events[0].size else None


def test_massless_undamped_cap_snaps_iff_the_energy_clears_the_barrier(law):
    """m v^2/2 > E_b: 1.02 x sqrt(2 E_b / m) snaps, 0.98 x does not; at 1.5 x the snap time is
    scipy's and the quadrature's; the massless cap then jumps to its everted state."""
    v_star = float(threshold_speed(law.features().energy_barrier, M))
    assert v_star == pytest.approx(np.sqrt(2 * E_B / M), rel=1e-12)
    assert not simulate_impact(scene(law, 0.98 * v_star)).snapped
    assert simulate_impact(scene(law, 1.02 * v_star)).snapped
    run = simulate_impact(scene(law, 1.5 * v_star))
    t_snap = run.event_time("snap")
    reference = reference_snap(1.5 * v_star)
    assert abs(t_snap - reference) < 1e-4 * reference
    assert t_snap == pytest.approx(snap_time_quadrature(law, M, 1.5 * v_star), rel=1e-6)
    assert run.event_time("closed") == pytest.approx(t_snap, abs=1e-12)
    assert [e["kind"] for e in run.events][:4] == ["contact", "snap", "separation", "closed"]
    # the impactor leaves with the energy the barrier did not take
    v_out = run.events[2]["impactor_speed_m_s"]
    assert 0.5 * M * v_out**2 == pytest.approx(0.5 * M * (1.5 * v_star)**2 - E_B, rel=1e-6)


def test_cap_mass_raises_the_threshold_by_the_collision(law):
    """Rigid, undamped, mc = m/2: v* = sqrt(2 E_b (m + mc)) / m, and the time to snap is the
    quadrature's with u0 = m v0 / (m + mc); the energy ledger closes."""
    mc = M / 2
    v_star = float(threshold_speed(E_B, M, mc))
    assert v_star == pytest.approx(np.sqrt(2 * E_B / M) * np.sqrt(1.5), rel=1e-12)
    assert not simulate_impact(scene(law, 0.98 * v_star, mass=mc)).snapped
    run = simulate_impact(scene(law, 1.02 * v_star, mass=mc, t1=0.06))
    assert run.snapped and run.stats["closed"]
    assert run.event_time("snap") == pytest.approx(
        snap_time_quadrature(law, M, 1.02 * v_star, mc), rel=1e-6)
    assert run.event_time("snap") == pytest.approx(
        reference_snap(1.02 * v_star, mass=mc), rel=1e-6)
    assert run.stats["energy_error_j"] < 1e-9 * E_B
    # the cap runs ahead of the impactor into the everted state: the time to close is the
    # snap time plus the cap's own run from z_down (F < 0 there pulls it on) to z_e
    kinds = [e["kind"] for e in run.events]
    assert kinds.index("separation") < kinds.index("closed")
    t_snap = reference_snap(1.02 * v_star, mass=mc)
    u_snap = run.events[kinds.index("snap")]["speed_m_s"]

    def at_b(t, y):
        return y[0] - B
    at_b.terminal, at_b.direction = True, 1
    alone = solve_ivp(lambda t, y: [y[1], -cubic(y[0]) / mc], (0, 0.05), [A, u_snap],
                      method="DOP853", rtol=1e-12, atol=1e-15, events=at_b)
    assert run.event_time("closed") == pytest.approx(t_snap + alone.t_events[0][0], rel=1e-6)


def test_damping_moves_the_threshold_as_scipy_says(law):
    """c > 0: no closed form. The threshold speed found by bisection on diffrax runs is the
    one found on scipy's integration, and above the undamped one."""
    mc, c = 0.01, 1.5
    v_undamped = float(threshold_speed(E_B, M, mc))

    def bisect(snaps, lo, hi):
        for _ in range(18):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if snaps(mid) else (mid, hi)
        return 0.5 * (lo + hi)

    ours = bisect(lambda v: simulate_impact(scene(law, v, mc, c)).snapped,
                  v_undamped, 2 * v_undamped)
    theirs = bisect(lambda v: reference_snap(v, mc, c) is not None, v_undamped, 2 * v_undamped)
    assert ours == pytest.approx(theirs, rel=2e-5)
    assert ours > 1.05 * v_undamped
    run = simulate_impact(scene(law, 1.3 * ours, mc, c))
    assert run.event_time("snap") == pytest.approx(reference_snap(1.3 * ours, mc, c), rel=1e-6)
    assert run.stats["energy_error_j"] < 1e-8 * E_B  # the dashpot's work is in the ledger


def test_threshold_speed_is_vectorised_and_inf_when_the_cap_cannot_snap():
    barrier = np.linspace(0.01, 0.3, 256)
    mass = np.full(256, 0.03)
    v = threshold_speed(barrier, mass, 0.003)
    np.testing.assert_allclose(v, np.sqrt(2 * barrier * 0.033) / 0.03)
    assert threshold_speed(None, 0.05) == np.inf
    with pytest.raises(SceneError, match="impactor_mass"):
        threshold_speed(0.1, -0.05)


def test_a_law_that_never_returns_to_zero_cannot_snap(law):
    d = law.delta
    mono = ForceLaw.from_arrays(d, cubic(d) + 6.0 * d / d[-1] * 2, name="mono")
    run = simulate_impact(ImpactScene(ForceCap(mono), Impactor(M, 0.5), t1=0.02))
    assert not run.snapped and not run.stats["can_snap"]
    assert run.stats["verdict"].startswith("cannot snap")
    assert run.stats["threshold_speed_m_s"] is None


def test_penalty_contact_conserves_energy_and_bounces(law):
    """A spring contact on a cap with mass and no damping: the impactor may leave before the
    cap turns; every joule is kinetic, strain or spring energy."""
    run = simulate_impact(scene(law, 0.5, mass=0.01, contact_stiffness=2e5, t1=0.02))
    assert run.stats["energy_error_j"] < 1e-8 * 0.5 * M * 0.5**2
    assert run.events[0]["kind"] == "contact" and "separation" in [e["kind"] for e in run.events]


def test_actuator_reopens_an_everted_cap(law):
    """From the everted state, a push larger than the valley's |F| brings the cap back over
    z_down; a smaller one leaves it near the everted state."""
    valley = -law.features().valleys[0].y
    for force, reopens in ((1.5 * valley, True), (0.5 * valley, False)):
        cap = ForceCap(law, mass=0.01, damping=2.0, start="everted")
        run = simulate_impact(ImpactScene(cap, actuator=LinearActuator(force=force), t1=0.05))
        assert (run.final()["delta_m"] < A) is reopens
        assert run.stats["energy_error_j"] < 1e-8


@pytest.mark.parametrize("table, match", [
    ({"ball": {"type": "impactor", "mass": "-5 g", "speed": "1 m/s"}},
     r"\[impactor\] mass = -0.005: must be a finite number > 0"),
    ({"ball": {"type": "impactor", "mass": "5 g", "speed": "-1 m/s"}},
     r"\[impactor\] speed = -1: must be a finite number >= 0"),
    ({"ball": {"type": "impactor", "mass": "5 g", "speed": "1 m/s", "sped": 1}},
     r"unknown key 'sped'"),
    ({"ball": {"type": "impactor", "mass": "5 g"}}, r"missing 'speed'"),
    ({"ball": {"type": "impactor", "mass": "5 g", "speed": "1 km/s"}},
     r"unknown speed unit 'km/s'"),
])
def test_bad_impact_scenes_fail_in_one_line(table, match):
    comps = {"cap": {"type": "cap", "force_law": "passive_gripper_flex80"}, **table}
    with pytest.raises(MetacapError, match=match) as info:
        impact_scene_from_dict({"components": comps})
    assert "\n" not in str(info.value)


def test_bad_force_table_in_a_scene_names_the_file(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("delta [mm],F [N]\n0,0\n1,1\n1,2\n3,1\n")
    comps = {"cap": {"type": "cap", "force_law": "bad.csv"},
             "ball": {"type": "impactor", "mass": "5 g", "speed": "1 m/s"}}
    with pytest.raises(SceneError, match=r"bad.csv line 4: delta = 0.001 m after"):
        impact_scene_from_dict({"components": comps}, folder=tmp_path)


def test_displacement_actuator_needs_the_valley_force_to_reopen(law):
    """A slow imposed stroke from the everted state back to the undeformed one: the push it
    takes peaks at the law's |valley| (quasi-static, plus a small dashpot force)."""
    from metacap_sim.physics.waveform import Waveform

    stroke = LinearActuator(displacement=B, waveform=Waveform("ramp", period=1.0))
    cap = ForceCap(law, mass=0.01, damping=0.01, start="everted")
    run = simulate_impact(ImpactScene(cap, actuator=stroke, t1=1.0))
    valley = -law.features().valleys[0].y
    assert run.stats["max_actuator_force_n"] == pytest.approx(valley, rel=1e-3)
    assert run.final()["delta_m"] == pytest.approx(0.0, abs=1e-12)


def test_shipped_scene_runs_from_the_command_line(run_cli, tmp_path):
    """passive_gripper (Fig. 2c): the ball snaps the Flex 80 cap, JSON like every scene."""
    out_csv = tmp_path / "g.csv"
    code, out, err = run_cli("simulate", "passive_gripper", "--json", "-o", str(out_csv))
    assert code == 0, err
    doc = json.loads(out)
    assert doc["model"] == "impact" and doc["stats"]["snapped"]
    assert [e["kind"] for e in doc["events"]][:2] == ["contact", "snap"]
    assert 2e-3 < doc["events"][1]["t_s"] < 6e-3
    assert doc["final"]["t_s"] == pytest.approx(8e-3)
    assert out_csv.read_text().splitlines()[1].startswith("t_s,delta_m,speed_m_s")
    code, _, err = run_cli("simulate", "passive_gripper", "--model", "hybrid")
    assert code == 2 and "impact" in err and err.count("\n") == 1


@st.composite
def impact_documents(draw):
    """Impact scene documents with keys from the schema, some misspelt, and values with
    units, bare numbers, negative numbers, wrong units and wrong types."""
    value = st.one_of(st.sampled_from(["30 g", "-2 g", "5.8 m/s", "1 N*s/m", "2e5 N/m",
                                       "3 mm", "4 N", "1 km/s", "x", "0"]),
                      st.floats(-10, 10), st.integers(-3, 3), st.booleans(), st.none())
    comps = {"cap": {"type": "cap", "force_law": draw(st.sampled_from(
        ["passive_gripper_flex80", "passive_gripper_elite32", "passive_gripper_flex80",
         "missing.csv", "passive"]))}}
    for key in draw(st.lists(st.sampled_from(["mass", "damping", "start", "mass", "damping", "masss"]),
                             max_size=3, unique=True)):
        comps["cap"][key] = draw(st.sampled_from(["everted", "undeformed"]) if key == "start"
                                 else value)
    for name, ctype in (("ball", "impactor"), ("rod", "linear_actuator")):
        if draw(st.booleans()):
            keys = {"impactor": ["mass", "speed", "contact_stiffness", "sped"],
                    "linear_actuator": ["force", "displacement", "waveform"]}[ctype]
            table = {"type": ctype}
            for key in draw(st.lists(st.sampled_from(keys), max_size=3, unique=True)):
                table[key] = ({"shape": "step"} if key == "waveform" and draw(st.booleans())
                              else draw(value))
            comps[name] = table
    doc = {"components": comps}
    if draw(st.booleans()):
        doc["t1"] = draw(value)
    return doc


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=impact_documents())
def test_any_impact_document_loads_or_fails_in_one_line(doc):
    try:
        scene = impact_scene_from_dict(doc)
    except Exception as err:  # noqa: BLE001 - the property: only one-line MetacapErrors
        assert isinstance(err, MetacapError), repr(err)
        assert "\n" not in str(err)
        return
    assert isinstance(scene, ImpactScene) and scene.t1 > 0
