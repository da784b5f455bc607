"""Tests of the axisymmetric cap shell model (metacap_sim.laws.shell): derivatives, classical
linear and buckling results, mesh convergence, energy consistency, the paper's thin and thick
caps, the paper's statements about the metacap's class, and the `metacap-sim cap` command."""

import json
import math

import numpy as np
import pytest

from metacap_sim import MetacapError, load_law
from metacap_sim.laws.shell import (
    RIB_MODELS,
    CapGeometry,
    CompressibleNeoHookean,
    NeoHookean,
    _Model,
    classical_pressure,
    shallow_lambda,
    solve_cap,
)


@pytest.mark.parametrize("material", [NeoHookean(), CompressibleNeoHookean(1e6, 0.3)])
def test_gradient_and_hessian_match_finite_differences(material):
    model = _Model(CapGeometry(), material, 16)
    rng = np.random.default_rng(1)
    q = model.q0.copy()
    q[model.free] += 1e-3 * rng.standard_normal(model.free.size)
    _, g, H = model.energy(q)
    _, gv, _ = model.volume(q, derivatives=True)
    h = 1e-6
    eye = np.eye(q.size)
    g_fd = np.array([(model.energy(q + h * eye[k], False)[0]
                      - model.energy(q - h * eye[k], False)[0]) / (2 * h) for k in range(q.size)])
    H_fd = np.array([(model.energy(q + h * eye[k])[1] - model.energy(q - h * eye[k])[1]) / (2 * h)
                     for k in range(q.size)])
    v_fd = np.array([(model.volume(q + h * eye[k])[0] - model.volume(q - h * eye[k])[0]) / (2 * h)
                     for k in range(q.size)])
    assert np.max(np.abs(g - g_fd)) < 1e-5 * np.max(np.abs(g))
    assert np.max(np.abs(H.toarray() - H_fd)) < 1e-5 * np.max(np.abs(H_fd))
    assert np.max(np.abs(gv - v_fd)) < 1e-8
    # the reference state is stress free
    _, g0, _ = model.energy(model.q0)
    assert np.max(np.abs(g0[model.free])) < 1e-12


def test_small_strain_moduli_of_the_materials():
    nh = NeoHookean(1.0)
    _, _, _, w11, w12, w22 = nh.membrane(np.array(1.0), np.array(1.0))
    assert (w11, w12, w22) == pytest.approx((4.0, 2.0, 4.0))  # E/(1-nu^2), nu E/(1-nu^2)
    cm = CompressibleNeoHookean(1.0, 0.3)
    mu = cm.scale
    _, _, _, w11, w12, _ = cm.membrane(np.array([1.0]), np.array([1.0]), mu=1.0)
    assert w11[0] * mu == pytest.approx(1 / (1 - 0.09))
    assert w12[0] * mu == pytest.approx(0.3 / (1 - 0.09))


def plate_cap(elements):
    # a very flat cap: lambda = 0.08, i.e. a clamped plate of radius a = 10 mm, t = 0.5 mm
    a, t, E, nu = 0.01, 0.0005, 1e6, 0.3
    g = CapGeometry.plain(radius=100.0, angle=math.asin(a / 100.0), thickness=t)
    path = solve_cap(g, CompressibleNeoHookean(E, nu), elements=elements,
                     dv_max=1e-3 * math.pi * a * a * t / 3, points=10)
    D = E * t ** 3 / (12 * (1 - nu * nu))
    # Timoshenko: w0 = p a^4/(64 D), w = w0 (1 - r^2/a^2)^2, volume = pi w0 a^2/3
    dv_plate = math.pi * path.p[1] * a ** 6 / (192 * D)
    return path.dv[1] / dv_plate - 1.0


def test_clamped_plate_limit_and_its_order_of_convergence():
    errors = [plate_cap(n) for n in (60, 120, 240)]
    assert abs(errors[1]) < 1e-3  # measured: 1.3e-3, 3.2e-4, 6.7e-5
    order = math.log2(abs(errors[0] / errors[1]))
    assert order > 1.8


# Budiansky (1959), axisymmetric snap-through of clamped shallow spherical caps under
# pressure, nu = 0.3: p/p_cl = 0.578, 0.629, 0.995 at lambda = 4, 5, 6 (as quoted in issue 11),
# lambda = (12(1-nu^2))^(1/4) a/sqrt(R t), p_cl = 2E(t/R)^2/sqrt(3(1-nu^2)).
# This model (exact sphere, t/R = 0.002, 80 segments): 0.565, 0.619, 0.979 (-1.6 to -2.2 %).
@pytest.mark.parametrize("lam, ratio", [(4, 0.578), (5, 0.629), (6, 0.995)])
def test_budiansky_axisymmetric_snap_pressure_of_shallow_caps(lam, ratio):
    E, nu, R = 1e6, 0.3, 1.0
    t = 0.002 * R
    a = lam * math.sqrt(R * t) / (12 * (1 - nu * nu)) ** 0.25
    g = CapGeometry.plain(radius=R, angle=math.asin(a / R), thickness=t)
    assert shallow_lambda(g, nu) == pytest.approx(lam)
    path = solve_cap(g, CompressibleNeoHookean(E, nu), elements=80, stop_after_first_peak=True)
    p_first = path.peaks[0][1]
    assert p_first / classical_pressure(E, nu, t, R) == pytest.approx(ratio, rel=0.03)


def budiansky_cap(lam, nu=0.3, t=0.002):
    R = 1.0
    a = lam * math.sqrt(R * t) / (12 * (1 - nu * nu)) ** 0.25
    return CapGeometry.plain(radius=R, angle=math.asin(a / R), thickness=t)


# Between lambda = 5 and 6, and near 8, the axisymmetric snap mode changes (the first limit
# point moves from the pole to a ring) and the first peak is mesh-sensitive. Measured
# p/p_cl at 40/80/160/320 segments: lambda 5.5: 0.75644 0.75530 0.75500 0.75491;
# lambda 6: 0.97729 0.97869 0.97904 0.97913; lambda 8: 1.11381 1.11823 1.11933 1.11961:
# converged to 0.1 % at 80 segments, order 2 (a second-order Kirchhoff discretisation).
@pytest.mark.parametrize("lam", [5.5, 6, 8])
def test_budiansky_first_peak_is_mesh_converged_where_the_snap_mode_changes(lam):
    E, nu = 1e6, 0.3
    g = budiansky_cap(lam)
    p = np.array([solve_cap(g, CompressibleNeoHookean(E, nu), elements=n,
                            stop_after_first_peak=True).peaks[0][1] for n in (40, 80, 160)])
    assert abs(p[2] - p[1]) < 1e-3 * p[2]
    order = math.log2(abs(p[1] - p[0]) / abs(p[2] - p[1]))
    assert 1.6 < order < 2.6  # measured: 2.0 (5.5: 1.9)


def test_first_peak_converges_under_mesh_refinement():
    g = CapGeometry.plain()  # the paper's thin cap, t/R = 0.075
    peaks = [solve_cap(g, NeoHookean(), elements=n, stop_after_first_peak=True).peaks[0]
             for n in (40, 80, 160)]
    # measured: P = 12338.7, 12389.3, 12402.0 Pa; dV = 3.8256, 3.8506, 3.8569 mL
    p = np.array([pk[1] for pk in peaks])
    assert abs(p[2] - p[1]) < 0.002 * p[2]
    order = math.log2(abs(p[1] - p[0]) / abs(p[2] - p[1]))
    assert 1.8 < order < 2.2  # measured: 2.00
    v = np.array([pk[0] for pk in peaks])
    assert abs(v[2] - v[1]) < 0.002 * v[2]
    order_v = math.log2(abs(v[1] - v[0]) / abs(v[2] - v[1]))
    assert 1.8 < order_v < 2.2  # measured: 1.98


def test_ribbed_cap_first_peak_converges_at_first_order():
    # the metacap with beam ribs snaps at ~69 kPa; the section (and the coupling of the
    # off-set ribs) jumps at the rib and ring edges, and the first peak converges at first
    # order only: measured P = 69157.5, 69018.8, 68944.2 Pa at 120/240/480 segments
    # (order 0.90; benchmarks/shell_cost.py)
    g = CapGeometry()
    p = [solve_cap(g, NeoHookean(), elements=n, rib_model="beam",
                   stop_after_first_peak=True).peaks[0][1] for n in (60, 120, 240)]
    assert abs(p[2] - p[1]) < 0.003 * p[2]
    order = math.log2(abs(p[1] - p[0]) / abs(p[2] - p[1]))
    assert 0.5 < order < 1.4  # measured 60/120/240: 0.74


def test_first_peak_converges_under_continuation_refinement():
    # the peak is located by cubic Hermite interpolation between continuation steps: the step
    # size (set by `points`) changes it by 2e-5 (150 -> 600 points, 35 -> 65 steps)
    g = CapGeometry.plain()
    p = [solve_cap(g, NeoHookean(), elements=80, stop_after_first_peak=True,
                   points=k).peaks[0] for k in (150, 600)]
    assert p[0][1] == pytest.approx(p[1][1], rel=1e-4)
    assert p[0][0] == pytest.approx(p[1][0], rel=1e-3)


@pytest.fixture(scope="module")
def thin_path():
    return solve_cap(CapGeometry.plain(), NeoHookean(0.36e6), elements=60)  # as test_path's


def test_energy_of_the_path_is_the_work_of_the_pressure(thin_path):
    work, energy = thin_path.energy_check()
    assert thin_path.stop_reason == "dv_max"
    assert np.max(np.abs(work - energy)) < 1e-3 * energy[-1]


def test_paper_thin_cap_snaps_folds_in_volume_and_is_monostable(thin_path):
    assert thin_path.peaks and thin_path.volume_folds
    assert np.all(thin_path.p >= -1e-6 * np.max(thin_path.p))
    law = thin_path.law()
    assert np.all(np.diff(law.dv) > 0)
    assert law.features().law_class == "monostable"


def test_paper_thick_cap_has_no_volume_fold():
    path = solve_cap(CapGeometry.plain(thickness=4.5e-3), NeoHookean(), elements=60)
    assert path.volume_folds == []


# ---------------------------------------------------------------- the paper's metacaps
# Paper (Fig. 1d, 1f-g): the metacap (t_c/R = 0.133, t_r/R = 0.267) is bistable; it is
# always monostable when t_c/R >= 0.2 or t_r/R <= 0.067. Measured with 60 segments
# (P/mu = P / 0.36 MPa; valley = the pressure minimum after the snap):
#   rib_model   metacap                      t_c/R = 0.25               t_r/R = 0.05
#   layer       softening, no snap: one      monostable, peak 0.277,    monostable, peak 0.057,
#               peak 0.459 at dV/R^3 1.22    valley 0.219               valley 0.012
#               (after eversion: the
#               inflated balloon's limit)
#   beam        monostable, peak 0.193,      monostable, peak 0.236,    monostable, peak 0.042,
#               valley 0.061                 valley 0.133               valley 0.0065
# (the layer metacap with 120 segments: peak 164.7 kPa at 32.85 mL, no valley). The model
# reproduces the two "not bistable" statements but not the metacap's bistability.
def metacap_path(rib_model="layer", **changes):
    return solve_cap(CapGeometry.metacap(**changes), NeoHookean(0.36e6), elements=60,
                     rib_model=rib_model)


@pytest.mark.parametrize("rib_model", RIB_MODELS)
@pytest.mark.xfail(strict=True, reason="the reduced model disagrees with the paper: its "
                   "metacap never reaches zero pressure after the snap (rib_model layer: no "
                   "snap at all, one pressure maximum 0.459 mu past eversion; beam: peak "
                   "0.193 mu, valley +0.061 mu), so it is not bistable")
def test_paper_metacap_is_bistable(rib_model):
    path = metacap_path(rib_model)
    feats = path.law().features()
    assert np.min(path.p) < 0
    assert feats.law_class == "bistable"
    assert feats.everted_dv is not None


@pytest.mark.parametrize("changes", [{"ring_thickness": 0.25 * 0.030},
                                     {"rib_thickness": 0.05 * 0.030}],
                         ids=["t_c/R=0.25", "t_r/R=0.05"])
def test_paper_metacaps_with_a_thick_ring_or_thin_ribs_are_not_bistable(changes):
    path = metacap_path(**changes)
    assert path.peaks  # they snap
    assert path.law().features().law_class == "monostable"
    assert np.all(path.p > -1e-6 * np.max(path.p))


def test_volume_folded_law_does_not_overshoot_below_zero():
    # a cubic spline through the jump of the volume-controlled law at the fold dips to
    # -0.08 mu here, which read as "bistable"; the pchip law of CapPath.law() does not
    path = metacap_path(ring_thickness=0.067 * 0.030, rib_thickness=0.05 * 0.030)
    assert path.volume_folds and np.min(path.p) >= 0
    law = path.law()
    assert law.interpolation == "pchip"
    dv = np.linspace(0, law.dv_max, 20001)
    assert np.min(law.pressure(dv)) >= 0
    assert law.features().law_class == "monostable"


def test_geometry_validation_and_metadata():
    g = CapGeometry()
    assert g.rib_fraction == pytest.approx(8 * 35 / 360)
    assert np.allclose(np.degrees(g.breakpoints()), [0, 5, 10, 13, 57.85])
    with pytest.raises(MetacapError):
        CapGeometry(ring_start=math.radians(55))
    meta = g.to_metadata()
    assert meta["thickness"] == "2.25 mm" and meta["angle"] == "57.85 deg"


def test_cli_writes_a_law_that_loads_back(tmp_path):
    from click.testing import CliRunner

    from metacap_sim.cli import _register, cli

    _register()
    out = tmp_path / "law.csv"
    geo = tmp_path / "geometry.png"
    result = CliRunner().invoke(cli, ["shell", "--plain", "--elements", "40", "--thickness",
                                      "2.25mm", "-o", str(out), "--plot-geometry", str(geo)])
    assert result.exit_code == 0, result.output
    law = load_law(out)
    assert law.metadata["thickness"] == "2.25 mm"
    assert law.metadata["radius"] == "0.03 m"
    assert law.features().law_class == "monostable"
    assert geo.stat().st_size > 0
    result = CliRunner().invoke(cli, ["shell", "--plain", "--elements", "40", "--normalised",
                                      "--json", "-o", str(tmp_path / "n.csv")])
    assert result.exit_code == 0, result.output
    norm = load_law(tmp_path / "n.csv")
    assert norm.dv_max == pytest.approx(law.dv_max, rel=1e-6)


CHARACTERIZE = {"law", "class", "peaks", "valleys", "zeros_m3", "everted_dv_m3",
                "energy_barrier_j", "stored_energy_j", "loop_energy_j", "range_m3",
                "interpolation", "noise_pa"}


def test_cap_json_contract(run_cli):
    code, out, err = run_cli("cap", "--plain", "--elements", "40", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert CHARACTERIZE | {"geometry", "model", "mesh", "solve_s", "volume_folds"} <= set(data)
    assert data["class"] == "monostable"  # the thin cap
    assert data["geometry"]["thickness"] == pytest.approx(2.25e-3)
    assert data["mesh"]["segments"] == 40
    assert data["model"]["rib_model"] == "layer"
    assert len(data["volume_folds"]) == 1
    assert set(data["volume_folds"][0]) == {"dv_m3", "p_pa"}
    code, out, err = run_cli("shell", "--plain", "--thickness", "4.5mm", "--elements", "30",
                             "--json")  # the alias
    assert code == 0, err
    assert json.loads(out)["volume_folds"] == []


def test_cap_and_shell_are_the_same_command():
    from metacap_sim.cli import _register, cli

    _register()
    assert cli.commands["cap"] is cli.commands["shell"]


@pytest.mark.parametrize("argv, words", [
    (["--ring-start", "55deg"], ["--ring-start", "--ring-angle", "<= --angle = 57.85 deg"]),
    (["--thickness", "-1mm"], ["--thickness = -1 mm", "> 0 and below --radius"]),
    (["--rib-angle", "60deg"], ["--rib-angle = 60 deg", "[0, --angle = 57.85 deg]"]),
    (["--rib-width", "50deg"], ["--rib-width = 50 deg", "<= 360 deg / --ribs = 45 deg"]),
    (["--angle", "190deg"], ["--angle = 190 deg", "(0, 180) deg"]),
    (["--ring-thickness", "-2mm"], ["--ring-thickness = -2 mm", ">= 0"]),
    (["--rib-model", "solid"], ["--rib-model"]),
])
def test_cap_bad_geometry_is_one_line_naming_the_option(run_cli, argv, words):
    code, out, err = run_cli("cap", *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("metacap-sim: error:")
    for word in words:
        assert word in err
