"""Tests of the axisymmetric solid level of the cap model (metacap_sim.laws.cap_solid): exact
derivatives, a stress-free reference, the energy as the work of the pressure, the order of
convergence of the first peak, agreement with the shell level where the shell is valid, and
the paper's thick cap."""

import json

import numpy as np
import pytest

from metacap_sim import MetacapError
from metacap_sim.laws.cap_solid import SolidModel
from metacap_sim.laws.shell import CapGeometry, CompressibleNeoHookean, NeoHookean, solve_cap

MU = 0.36e6
THIN = CapGeometry.plain(thickness=0.6e-3)  # t/R = 0.02: a shell theory holds


@pytest.mark.parametrize("rib_model, material", [("slotted", NeoHookean()),
                                                  ("bonded", NeoHookean()),
                                                  ("slotted", CompressibleNeoHookean(1e6, 0.3))])
def test_solid_derivatives_match_finite_differences(rib_model, material):
    model = SolidModel(CapGeometry(), material, 4, rib_model, layers=1)
    rng = np.random.default_rng(3)
    q = model.q0.copy()
    q[model.free] += 2e-3 * rng.standard_normal(model.free.size)
    _, g, H = model.energy(q)
    h = 1e-6
    for _ in range(3):
        v = np.zeros(q.size)
        v[model.free] = rng.standard_normal(model.free.size)
        du = (model.energy(q + h * v, False)[0] - model.energy(q - h * v, False)[0]) / (2 * h)
        dg = (model.energy(q + h * v)[1] - model.energy(q - h * v)[1]) / (2 * h)
        assert du == pytest.approx(g @ v, rel=2e-5)  # the 1000 mu bulk term: FD roundoff
        assert np.max(np.abs(dg - H @ v)) < 1e-5 * np.max(np.abs(H @ v))
    # the reference state is stress free
    _, g0, _ = model.energy(model.q0)
    assert np.max(np.abs(g0[model.free])) < 1e-10


@pytest.fixture(scope="module")
def thin_peaks():
    """First pressure maxima [Pa] of the thin cap at 20, 40 and 80 elements along, and the
    40-element path."""
    paths = {n: solve_cap(THIN, NeoHookean(MU), elements=n, model="solid",
                          stop_after_first_peak=True) for n in (20, 40, 80)}
    return paths


def test_solid_first_peak_converges_at_high_order(thin_peaks):
    # measured: 1.63522e-3, 1.62837e-3, 1.62789e-3 mu; differences 6.9e-6, 4.8e-7: order 3.8
    p = [thin_peaks[n].peaks[0][1] for n in (20, 40, 80)]
    order = np.log2((p[0] - p[1]) / (p[1] - p[2]))
    assert order > 3.0


def test_solid_agrees_with_the_shell_where_the_shell_holds(thin_peaks):
    # t/R = 0.02: the Kirchhoff shell (no transverse shear) is 0.44 % stiffer at its first peak
    shell = solve_cap(THIN, NeoHookean(MU), elements=240, stop_after_first_peak=True)
    (v_sh, p_sh), (v_so, p_so) = shell.peaks[0], thin_peaks[80].peaks[0]
    assert 0 < p_sh / p_so - 1 < 0.01
    assert abs(v_sh / v_so - 1) < 0.02


def test_solid_energy_is_the_work_of_the_pressure(thin_peaks):
    path = thin_peaks[40]
    work = np.concatenate([[0.0], np.cumsum(0.5 * (path.p[1:] + path.p[:-1])
                                            * np.diff(path.dv))])
    assert np.max(np.abs(work - path.energy)) < 2e-3 * np.max(path.energy)


@pytest.mark.parametrize("thickness, low, high", [(2.25e-3, 0.03, 0.15), (4.5e-3, 0.02, 0.10)])
def test_shell_overestimates_the_paper_caps_first_peak(thickness, low, high):
    # t/R = 0.075 and 0.15 (the paper's thin and thick caps) are thick shells: the Kirchhoff
    # shell omits transverse shear and thinning. Measured: shell 0.0344 / 0.0786 mu against
    # the solid's 0.0318 / 0.0749 mu (+8 % / +5 %)
    geometry = CapGeometry.plain(thickness=thickness)
    shell = solve_cap(geometry, NeoHookean(MU), elements=120, stop_after_first_peak=True)
    solid = solve_cap(geometry, NeoHookean(MU), elements=24, model="solid",
                      stop_after_first_peak=True)
    assert low < shell.peaks[0][1] / solid.peaks[0][1] - 1 < high


def test_cap_command_runs_the_solid_level(run_cli):
    code, out, _ = run_cli("cap", "--plain", "--thickness", "0.6mm", "--model", "solid",
                           "--elements", "10", "--dv-max", "0.8mL", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["model"]["level"] == "solid"
    assert data["model"]["rib_model"] == "slotted"
    assert "Q9" in data["mesh"]["description"]
    assert data["pressure_maxima"] and data["volume_folds"]
    assert data["nonaxisymmetric_onset"] is None and data["modes_checked"] == []


def test_cap_command_reports_the_nonaxisymmetric_onset(run_cli):
    code, out, _ = run_cli("cap", "--plain", "--model", "solid", "--elements", "8", "--modes",
                           "3", "--dv-max", "1.9mL", "--json")  # just past the onset
    assert code == 0
    onset = json.loads(out)["nonaxisymmetric_onset"]
    assert onset["mode"] == 2 and 1.5e-6 < onset["dv_m3"] < 1.8e-6
    code, _, err = run_cli("cap", "--modes", "4")
    assert code == 2 and "--modes needs --model solid" in err


def test_cap_command_refuses_a_rib_model_of_the_other_level(run_cli):
    code, _, err = run_cli("cap", "--model", "solid", "--rib-model", "beam")
    assert code == 2
    assert "not a rib model of --model solid" in err
    assert "Traceback" not in err


def test_solid_options_are_checked_in_one_line():
    with pytest.raises(MetacapError, match="solid rib model"):
        solve_cap(THIN, NeoHookean(MU), model="solid", rib_model="layer", elements=8)
    with pytest.raises(MetacapError, match="cap model"):
        solve_cap(THIN, NeoHookean(MU), model="membrane")
    with pytest.raises(MetacapError, match="layers"):
        solve_cap(THIN, NeoHookean(MU), model="solid", layers=0, elements=8)


# --------------------------------------------------------------------- non-axisymmetric modes
def test_mode_zero_stiffness_is_the_axisymmetric_hessian():
    from metacap_sim.laws.cap_modes import ModeStability
    from metacap_sim.laws.shell import meridian_volume

    model = SolidModel(CapGeometry(), NeoHookean(), 4, "slotted", layers=1)
    modes = ModeStability(model)
    rng = np.random.default_rng(0)
    q = model.q0.copy()
    q[model.free] += 2e-3 * rng.standard_normal(model.free.size)
    # n = 0 has no sin(n theta) part: twice the (cos) sample is the whole turn
    K3, HV3 = (2 * M.toarray() for M in modes.hessians(q, 0))
    nodes = model.X.shape[0]
    rz = np.stack([3 * np.arange(nodes), 3 * np.arange(nodes) + 2], axis=1).ravel()
    H = model.energy(q)[2].toarray()
    assert np.max(np.abs(K3[np.ix_(rz, rz)] - H)) < 1e-12 * np.max(np.abs(H))
    r, z = model.meridian(q)
    HV = meridian_volume(r, z, True)[2].toarray()
    inner = np.arange(1, r.size - 1)  # the pole and the clamped edge are fixed: the two
    # formulas close the surface differently there
    order = np.concatenate([inner, r.size + inner])
    mid_rz = np.concatenate([3 * model.mid[inner], 3 * model.mid[inner] + 2])
    assert np.max(np.abs(HV3[np.ix_(mid_rz, mid_rz)] - HV[np.ix_(order, order)])) < 1e-12


def test_thin_cap_turns_asymmetric_before_its_axisymmetric_peak_and_thick_does_not():
    # the paper's Fig. 1a/1b: the thin cap (t/R = 0.075) snaps asymmetrically, the thick one
    # (t/R = 0.15) deforms symmetrically. Measured (12 elements; 24 give 0.13 % less): thin,
    # mode 2 at dV = 1.659 mL, P = 7.55 kPa = 0.66 of its axisymmetric peak (11.46 kPa); thick,
    # no mode unstable to its peak (mode 2 only at 1.5 cap volumes, past eversion)
    thin = solve_cap(CapGeometry.plain(thickness=2.25e-3), NeoHookean(MU), elements=12,
                     model="solid", modes=range(2, 6), stop_after_first_peak=True)
    onset = thin.asymmetric_onset
    assert onset["mode"] == 2
    assert 0.5 < onset["p_pa"] / thin.peaks[0][1] < 0.8
    assert 0 < onset["dv_m3"] < thin.peaks[0][0]
    thick = solve_cap(CapGeometry.plain(thickness=4.5e-3), NeoHookean(MU), elements=12,
                      model="solid", modes=range(2, 6), stop_after_first_peak=True)
    assert thick.asymmetric_onset is None


def test_nearly_complete_sphere_bifurcates_near_the_classical_pressure():
    # a 170 deg cap, t/R = 0.02, nu = 0.3 under external pressure: the complete sphere's
    # modes all bifurcate at p_cl = 2E(t/R)^2/sqrt(3(1 - nu^2)). Measured (48 elements):
    # axisymmetric maximum 0.965 p_cl, first non-axisymmetric mode (n = 4) at 0.911 p_cl
    from metacap_sim.laws.shell import classical_pressure

    g = CapGeometry.plain(radius=1.0, angle=np.radians(170.0), thickness=0.02)
    path = solve_cap(g, CompressibleNeoHookean(1.0, 0.3), elements=48, model="solid",
                     modes=range(2, 9), stop_after_first_peak=True)
    p_cl = classical_pressure(1.0, 0.3, 0.02, 1.0)
    assert 0.93 < path.peaks[0][1] / p_cl < 1.0
    assert 0.85 < path.asymmetric_onset["p_pa"] / p_cl < path.peaks[0][1] / p_cl
