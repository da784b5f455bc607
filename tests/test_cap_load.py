"""Tests of the cap under an apex load (metacap_sim.laws.cap_load): Reissner's point-load stiffness
of a thin shallow sphere with the mesh-convergence order, the solid level against the shell,
the work-energy balance along the large-deflection path (the inverted dimple, passed through
its force maximum), and the `metacap-sim cap --load apex` command."""

import json
import math
import re

import numpy as np
import pytest

from metacap_sim.laws.cap_load import (
    ApexLoadError,
    ModeWatch,
    apex_load_curve,
    apex_weights,
    reissner_stiffness,
)
from metacap_sim.laws.force_law import load_force_law
from metacap_sim.apps.plotting import plot_apex_load
from metacap_sim.laws.shell import (DEG, CapGeometry, CompressibleNeoHookean, NeoHookean,
                                    build_model)

# many bending lengths wide: a / (sqrt(R t) / (12 (1 - nu^2))^(1/4)) = 8.7 (nu = 1/2)
THIN = CapGeometry.plain(radius=0.030, angle=30 * DEG, thickness=0.3e-3)
MATERIALS = [NeoHookean(1e6), CompressibleNeoHookean(3e6, 0.3)]


def test_reissner_incompressible_form():
    mu, t, r = 0.36e6, 0.3e-3, 0.03
    assert reissner_stiffness(3 * mu, 0.5, t, r) == pytest.approx(8 * mu * t * t / r, rel=1e-14)


def initial_stiffness(geometry, material, elements, **options):
    return apex_load_curve(geometry, material, elements=elements, delta_max=1e-6, points=1,
                           **options).initial_stiffness


@pytest.mark.parametrize("material", MATERIALS, ids=["incompressible", "nu=0.3"])
def test_point_load_stiffness_is_reissners_with_its_convergence_order(material):
    """Within 3 % of k = 4 E t^2 / (R sqrt(3 (1 - nu^2))) on three meshes, and the
    Richardson extrapolation too. The observed order is 1.4 on these meshes and rises slowly
    with refinement (1.2, 1.4, 1.5 on the triples from 120 to 1920 segments: the point load's
    logarithmic curvature at the pole, an error ~ h^2 ln h)."""
    k_r = reissner_stiffness(material.youngs, material.poisson, THIN.thickness, THIN.radius)
    k = np.array([initial_stiffness(THIN, material, n) for n in (240, 480, 960)])
    order = math.log2((k[0] - k[1]) / (k[1] - k[2]))
    k_inf = k[2] + (k[2] - k[1]) / (2 ** order - 1)
    assert 1.25 < order < 2.0
    assert np.all(np.abs(k / k_r - 1) < 0.03)
    assert abs(k_inf / k_r - 1) < 0.03


def test_residual_to_reissner_vanishes_as_the_shell_thins():
    """What is left against Reissner at t/R = 0.01 (+1.9 %, incompressible) is the thin-shell
    model's own error, not the mesh's: it falls faster than t/R (+0.75 % at t/R = 0.005)."""
    material = MATERIALS[0]
    gap = []
    for t in (0.3e-3, 0.15e-3):
        cap = CapGeometry.plain(radius=0.030, angle=30 * DEG, thickness=t)
        k_r = reissner_stiffness(material.youngs, material.poisson, t, cap.radius)
        gap.append(initial_stiffness(cap, material, 960) / k_r - 1)
    assert 0 < gap[1] < 0.5 * gap[0]


def test_first_step_follows_the_initial_stiffness():
    """The linear response at delta = 0 (grad delta . K^-1 grad delta) and the secant of the
    first continuation step agree while delta << t."""
    path = apex_load_curve(THIN, MATERIALS[0], elements=60, delta_max=3e-6, points=3)
    secant = path.force[1] / path.delta[1]
    assert secant == pytest.approx(path.initial_stiffness, rel=2e-3)


def test_load_weights_are_a_uniform_pressure_on_the_disc():
    fe = build_model(THIN, MATERIALS[0], 240)
    assert np.array_equal(apex_weights(fe, 0.0), np.eye(fe.n + 1)[0])
    w = apex_weights(fe, 0.05)  # a = 0.05 R on a mesh of 30/240 deg: many segments
    r0, _ = fe.meridian(fe.q0)
    assert w.sum() == pytest.approx(1.0) and np.all(w >= 0)
    assert np.all(w[r0 > 0.051] == 0)
    # the pressure's centroid radius: int r * r dr / int r dr = 2 a / 3 (flat disc limit)
    assert w @ r0 == pytest.approx(2 * 0.05 / 3, rel=5e-3)


def test_solid_level_is_the_shell_softened_by_transverse_shear():
    """Same load disc (a = 2 t) on both levels: the solid, which has the transverse shear the
    Kirchhoff shell omits (compliance ~ ln(l/a)/(2 pi kappa G t), a few % of 1/k here), is
    softer than the shell by 1 to 4 %."""
    material, a = MATERIALS[0], 2 * THIN.thickness
    shell = initial_stiffness(THIN, material, 240, load_radius=a)
    solid = initial_stiffness(THIN, material, 30, load_radius=a, model="solid", layers=1)
    assert 0.01 < 1 - solid / shell < 0.04


class CrossingAt:
    """A stand-in for the mode tracker: mode 3 turns unstable at deflection ``at``, found
    at the first point beyond it (the tracker's own crossing is tested in test_cap_solid)."""

    def __init__(self, at):
        self.at, self.onset, self.pressures = at, None, []

    def check(self, q, pressure, delta):
        self.pressures.append(pressure)
        if delta > self.at and self.onset is None:
            self.onset = (3, self.at, 0.0)
        return self.onset is not None


def test_mode_watch_gives_the_onset_force_between_the_steps():
    watch = ModeWatch(CrossingAt(0.25))
    for delta, force in ((0.0, 0.0), (0.2, 2.0), (0.3, 4.0), (0.4, 9.0)):
        watch(None, force, delta)
    assert watch.tracker.pressures == [0.0, 0.0, 0.0]  # a dead load: no pressure term in S_n
    onset = watch.onset(2.0, 10.0)  # model units -> SI: length x 2, force x 10
    assert onset == {"mode": 3, "delta_m": 0.5, "force_n": pytest.approx(30.0)}


def test_large_deflection_path_balances_work_and_energy():
    """Deflection control passes the inverted dimple's force maximum and minimum (a snap under
    force control); along the path int F d(delta) = U to the trapezoid rule's accuracy."""
    path = apex_load_curve(THIN, MATERIALS[0], elements=40, delta_max=7.5e-3, points=60)
    assert path.stop_reason == "delta_max"
    assert len(path.peaks) == 1 and len(path.valleys) == 1
    (d_peak, f_peak), (d_valley, f_valley) = path.peaks[0], path.valleys[0]
    assert 0 < d_peak < d_valley and f_valley < f_peak
    work, energy = path.energy_check()
    assert np.max(np.abs(work - energy)) < 1e-3 * energy[-1]
    delta, force = path  # unpacks as SI arrays
    assert delta is path.delta and force is path.force


def test_force_limit_ends_the_path():
    path = apex_load_curve(THIN, MATERIALS[0], elements=20, f_max=2e-3, points=20)
    assert path.stop_reason == "f_max"
    assert path.force[-1] > 2e-3 > path.force[-2]


def test_figure_of_the_inverted_dimple(tmp_path):
    path = apex_load_curve(THIN, MATERIALS[0], elements=20, delta_max=2e-3, points=10)
    fig = plot_apex_load(path, reference_stiffness=8.0)
    assert len(fig.axes) == 2 and len(fig.axes[1].lines) == 7
    pytest.importorskip("matplotlib.pyplot").close(fig)
    plot_apex_load(path, tmp_path / "dimple.png")
    assert (tmp_path / "dimple.png").stat().st_size > 0


@pytest.mark.parametrize("options, message", [
    ({"delta_max": 0.05}, "delta_max = 50 mm: must be in (0, 3 H"),
    ({"load_radius": 0.02}, "load_radius = 20 mm: must be in [0, R phi / 2"),
    ({"model": "solid", "load_radius": 0.0}, "a point load) on the solid level"),
    ({"modes": range(2, 4)}, "modes are checked by the solid level"),
])
def test_loads_a_model_cannot_take_are_refused(options, message):
    with pytest.raises(ApexLoadError, match=re.escape(message)):
        apex_load_curve(THIN, MATERIALS[0], elements=20, **options)


CLI_THIN = ["cap", "--plain", "--radius", "30mm", "--thickness", "0.3mm", "--angle", "30deg",
            "--load", "apex"]


def test_cli_writes_the_force_law_and_reports_its_features(run_cli, tmp_path):
    out = tmp_path / "f.csv"
    code, stdout, _ = run_cli(*CLI_THIN, "--elements", "24", "--delta-max", "0.3mm", "-o",
                              str(out), "--json")
    assert code == 0
    report = json.loads(stdout)
    for key in ("initial_stiffness_n_per_m", "peaks", "valleys", "class", "energy_barrier_j"):
        assert key in report
    k_r = reissner_stiffness(3 * 0.36e6, 0.5, 0.3e-3, 0.03)
    assert report["initial_stiffness_n_per_m"] == pytest.approx(k_r, rel=0.05)
    lines = out.read_text().splitlines()
    assert "delta [mm],F [N]" in lines
    law = load_force_law(out)
    assert law.delta[0] == 0 and law.delta_max == pytest.approx(0.3e-3, rel=0.05)
    feats = law.features().to_dict()
    assert feats["class"] == report["class"] == "monotone"  # 0.3 mm: before the peak
    assert feats["initial_stiffness_n_per_m"] == pytest.approx(
        report["initial_stiffness_n_per_m"], rel=1e-6)


@pytest.mark.parametrize("extra, message", [
    (["--dv-max", "3mL"], "--dv-max goes with --load volume"),
    (["--model", "solid", "--load-radius", "0"], "a point load) on the solid level"),
    (["--delta-max", "20mm"], "--delta-max = 20 mm: must be in (0, 3 H"),
    (["--load-radius", "10mm"], "--load-radius = 10 mm: must be in [0, R phi / 2"),
])
def test_cli_refuses_bad_apex_loads_in_one_line(run_cli, extra, message):
    code, _, stderr = run_cli(*CLI_THIN, *extra)
    assert code == 2 and message in stderr and len(stderr.strip().splitlines()) == 1


def test_cli_volume_load_refuses_apex_options(run_cli):
    code, _, stderr = run_cli("cap", "--plain", "--delta-max", "1mm")
    assert code == 2 and "--delta-max goes with --load apex" in stderr


def test_cli_help_gives_the_valid_ranges(run_cli):
    code, stdout, _ = run_cli("cap", "--help")
    text = " ".join(stdout.split())
    assert code == 0
    assert "(0, 3 H]" in text and "[0, R phi/2]" in text
