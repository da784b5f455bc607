"""The 3-D level of the cap model (metacap_sim.laws.cap_3d) where it overlaps the axisymmetric
levels: a plain cap's first pressure maximum, the undeformed volume, dU = P dV along the path,
and one-line refusals."""

import math

import numpy as np
import pytest

from metacap_sim.laws.cap_3d import Cap3DModel, land, negative_eigenvalues, solve_cap_3d
from metacap_sim.laws.cap_sector import SectorMeshError, sector_mesh
from metacap_sim.errors import MetacapError
from metacap_sim.laws.shell import solve_cap
from metacap_sim.laws.shell_geometry import CapGeometry, CompressibleNeoHookean, NeoHookean

R = 0.030


@pytest.fixture(scope="module")
def thin_paths():
    """A thin plain cap (t/R = 0.02, where the Kirchhoff shell is within 0.5 % of a solid):
    the 3-D sector (16 elements pole to edge) and the shell level, to the first peak."""
    g = CapGeometry.plain(thickness=0.02 * R)
    return (solve_cap_3d(g, n_phi=16, n_theta=1, stop_after_first_peak=True),
            solve_cap(g, elements=120, stop_after_first_peak=True))


def test_plain_cap_first_peak_matches_the_shell_level(thin_paths):
    cube, shell = thin_paths
    (v3, p3), (vs, ps) = cube.peaks[0], shell.peaks[0]
    assert p3 == pytest.approx(ps, rel=0.02)
    assert v3 == pytest.approx(vs, rel=0.02)


def test_strain_energy_is_the_work_of_the_pressure(thin_paths):
    """dU = P dV on an equilibrium path: the trapezoid work matches the stored energy."""
    cube, _ = thin_paths
    work = np.concatenate([[0.0], np.cumsum(0.5 * (cube.p[1:] + cube.p[:-1])
                                             * np.diff(cube.dv))])
    assert np.allclose(work, cube.energy, rtol=1e-2, atol=1e-3 * cube.energy.max())


def test_thick_plain_cap_first_peak_matches_the_solid_level():
    """t/R = 0.075 (the paper's thin cap): the shell level is 8 % stiff there, so the 3-D
    level is checked against the axisymmetric solid level (both solids)."""
    g = CapGeometry.plain(thickness=0.075 * R)
    cube = solve_cap_3d(g, n_phi=12, n_theta=1, stop_after_first_peak=True)
    solid = solve_cap(g, model="solid", elements=16, stop_after_first_peak=True)
    assert cube.peaks[0][1] == pytest.approx(solid.peaks[0][1], rel=0.02)


def test_undeformed_volume_is_the_cap_volume():
    g = CapGeometry.metacap()
    m = Cap3DModel(g, NeoHookean(), n_phi=8, n_theta=2)
    assert -m.V0 * R ** 3 == pytest.approx(g.cap_volume, rel=1e-4)
    inside = Cap3DModel(CapGeometry.metacap(ribs_outside=False), NeoHookean(), n_phi=8,
                        n_theta=2)  # ribs on the concave side: no element inverted
    assert inside.V0 == pytest.approx(m.V0, rel=1e-12)
    U, grad, _ = m.energy(m.q0)
    assert U == pytest.approx(0.0, abs=1e-14) and np.abs(grad).max() < 1e-10


def test_sector_mesh_puts_ribs_and_ring_where_the_geometry_says():
    g = CapGeometry.metacap()
    m = sector_mesh(g, n_phi=16, n_theta=3)
    assert m.alpha == pytest.approx(math.pi / 8)
    assert {0, 1, 2} == set(m.kinds.tolist())
    # every rib element lies within the rib's half width of theta = 0
    centres = m.X[m.hexes[m.kinds == 2]].mean(axis=1)
    theta = np.arctan2(centres[:, 1], centres[:, 0])
    assert theta.max() < 0.5 * g.rib_width


def test_refusals_are_one_line():
    with pytest.raises(MetacapError, match="incompressible"):
        Cap3DModel(CapGeometry.plain(), CompressibleNeoHookean(), n_phi=8, n_theta=1)
    with pytest.raises(SectorMeshError, match="rib's half width"):
        sector_mesh(CapGeometry.metacap(rib_width=math.radians(45.0)))
    with pytest.raises(SectorMeshError, match="half rib pitches"):
        sector_mesh(CapGeometry.metacap(), sector=math.pi / 9)
    with pytest.raises(SectorMeshError, match="n_phi"):
        sector_mesh(CapGeometry.plain(), n_phi=2)


def test_cli_refuses_smeared_rib_models_and_compressible_materials_in_one_line(capsys):
    from metacap_sim.cli import main

    for argv, text in ((["cap", "--model", "3d", "--rib-model", "layer"],
                        "meshes them as they are"),
                       (["cap", "--model", "3d", "--plain", "--youngs-modulus", "1MPa",
                         "--poisson", "0.3"], "incompressible")):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and text in err and len(err.strip().splitlines()) == 1


# ---------------------------------------------------------------- stability and branches
def _dense_counts(fe, q, P):
    """Negative eigenvalues per parity class by dense eigenvalues (class SS on the null
    space of the volume gradient)."""
    from scipy.linalg import null_space

    Ks, gv = fe.stiffness_classes(q, P)
    out = {}
    for c, K in Ks.items():
        Kd = K.toarray()
        if c == "SS":
            Z = null_space(gv[None, :])
            Kd = Z.T @ Kd @ Z
        out[c] = int(np.count_nonzero(np.linalg.eigvalsh(Kd) < 0))
    return out


def test_negative_pivots_count_the_negative_eigenvalues():
    """Sylvester's law: the LDL^T pivot count (with the bordering correction at fixed
    volume) equals the dense eigenvalue count, at the undeformed state and a deformed one,
    over pressures that make the classes lose stability one after another."""
    fe = Cap3DModel(CapGeometry.metacap(), NeoHookean(), n_phi=6, n_theta=1)
    from scipy.sparse.linalg import spsolve

    Ks, gv = fe.stiffness_classes(fe.q0, 0.0)
    q1 = spsolve(Ks["SS"], gv)  # the linear inflation, to a deflection of 0.02 R
    q1 *= 0.02 / np.abs(q1).max()
    seen = set()
    for q in (fe.q0, q1):
        for P in (-0.2, 0.0, 0.4, 0.8, 1.6, 3.2):
            counts = negative_eigenvalues(fe, q, P)
            assert counts == _dense_counts(fe, q, P)
            seen.update(c for c, n in counts.items() if n)
    assert seen  # some class has lost stability somewhere in the range


@pytest.mark.parametrize("start", ["rib", "gap"])
def test_full_pitch_holds_the_half_pitch_classes(start):
    """A full pitch [0, 2 alpha] between two mirror planes through rib middles (gap middles)
    holds the fields of the half pitch [0, alpha] symmetric about theta = 0 and either
    symmetric (SS) or antisymmetric (SA) about theta = alpha: the counts add up, class by
    class (Sylvester's law on the block-diagonal stiffness)."""
    g = CapGeometry.metacap()
    half = Cap3DModel(g, NeoHookean(), n_phi=6, n_theta=1, start=start)
    full = Cap3DModel(g, NeoHookean(), n_phi=6, n_theta=1, start=start,
                      sector=2 * math.pi / g.ribs)
    seen = 0
    for P in (0.4, 0.8, 1.6, 3.2):
        h = negative_eigenvalues(half, half.q0, P)
        f = negative_eigenvalues(full, full.q0, P)
        assert f["SS"] == h["SS"] + h["SA"]
        assert f["AA"] == h["AA"] + h["AS"]
        seen += f["SS"] + f["AA"]
    assert seen  # the pressures reach unstable states


def test_no_negative_eigenvalue_before_the_first_peak(thin_paths):
    """Under volume control the plain cap's axisymmetric path is stable up to its first
    pressure maximum: no negative eigenvalue at fixed volume in the traced class."""
    cube, _ = thin_paths
    before = cube.dv < cube.peaks[0][0]
    assert before.sum() > 5
    assert np.all(cube.negative["SS"][before] == 0)


def test_count_changes_where_the_bordered_stiffness_is_singular():
    """Bisect the pressure (at the undeformed state) to where the fixed-volume count in
    class SS first changes: there the eigenvalue of the bordered stiffness nearest zero
    vanishes (relative to the stiffness' scale) and its null vector keeps the volume,
    g . phi = 0, the branch-switching predictor."""
    from metacap_sim.laws.cap_3d import null_vector

    fe = Cap3DModel(CapGeometry.metacap(), NeoHookean(), n_phi=6, n_theta=1)
    lo, hi = 0.4, 0.8
    assert negative_eigenvalues(fe, fe.q0, lo)["SS"] == 0 < negative_eigenvalues(
        fe, fe.q0, hi)["SS"]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if negative_eigenvalues(fe, fe.q0, mid)["SS"] == 0 else (lo, mid)
    lam_far = abs(null_vector(fe, fe.q0, 0.0)[0])
    lam, phi = null_vector(fe, fe.q0, hi)
    _, gv = fe.stiffness_classes(fe.q0, hi)
    assert abs(lam) < 1e-6 * lam_far
    assert abs(gv @ phi) < 1e-6 * np.linalg.norm(gv) * np.linalg.norm(phi)


# ---------------------------------------------------------------- landing after a jump
@pytest.fixture(scope="module")
def fold_landing():
    """A very thin plain cap (t/R = 0.02, 8 elements pole to edge): its volume-controlled path
    turns back at a volume fold (snap-back) and forward again at a second one; traced until
    it goes unstable past the first fold, and landed from there at the same volume."""
    g = CapGeometry.plain(thickness=0.02 * R)
    path = solve_cap_3d(g, n_phi=8, n_theta=1, stop_when_unstable=True)
    return path, land(path.model, path.state)


def test_landing_past_a_volume_maximum_is_a_minimum_at_that_volume(fold_landing):
    """Landed 1 % past the stable branch's volume maximum (no state of that branch there),
    from the state past the fold moved onto that volume without a kick: one minimum, at that
    volume, stable in every class and on the far branch the jump lands on (its pressure a
    few per cent above the jump's landing, a little further along that branch)."""
    path, found = fold_landing
    target = 1.01 * float(path.dv.max())
    (past,) = land(path.model, path.state, dv_m3=target)
    assert past.sign == 0 and math.isnan(past.mode_eigenvalue)
    assert math.isnan(past.energy_drop_j) and math.isfinite(past.energy_j)
    assert past.dv_m3 == pytest.approx(target, rel=1e-9)
    assert all(n == 0 for n in past.negative.values())
    assert past.p_pa == pytest.approx(found[0].p_pa, rel=0.1)


def test_landing_after_a_volume_fold_lies_on_the_far_branch(fold_landing):
    """Past the fold the cap jumps at fixed volume. Its landing (the lowest of the sides of
    the unstable mode) keeps the volume, is stable in every class and has less energy; and
    it lies on the path's own far branch: traced back from the landing, the path runs down
    to the second fold, turns up the unstable middle branch and passes, at the jump's
    volume, the very state the cap jumped from (its pressure and its energy: the energy
    drop is the difference of two states of one path), then returns to the undeformed
    state along the stable start."""
    path, found = fold_landing
    assert path.stop_reason == "unstable" and path.negative["SS"][-1] == 1
    far = found[0]
    assert far.dv_m3 == pytest.approx(path.dv[-1], rel=1e-12)
    assert all(n == 0 for n in far.negative.values())
    assert 0 < far.p_pa < 0.5 * path.p[-1]
    assert far.energy_drop_j > 0.1 * path.energy[-1]
    back = solve_cap_3d(initial=far, direction=-1, max_steps=120)
    assert back.stop_reason == "dv_min"
    unstable = np.flatnonzero(back.negative["SS"] == 1)
    middle = slice(unstable[0], unstable[-1] + 1)
    dv, p, e = back.dv[middle], back.p[middle], back.energy[middle]
    top = int(np.argmax(dv))  # the middle branch rises in volume up to the first fold
    assert dv[top] > far.dv_m3
    order = np.argsort(dv[:top + 1])
    assert np.interp(far.dv_m3, dv[order], p[order]) == pytest.approx(path.p[-1], rel=2e-3)
    assert np.interp(far.dv_m3, dv[order], e[order]) == pytest.approx(
        far.energy_j + far.energy_drop_j, rel=2e-3)
    # the stable start, traced back: the first path's pressures at its volumes
    start = slice(unstable[-1] + 1, None)
    assert np.allclose(np.interp(path.dv[1:-3], back.dv[start][::-1], back.p[start][::-1]),
                       path.p[1:-3], rtol=2e-3)
