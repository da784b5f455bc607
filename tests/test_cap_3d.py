"""The 3-D level of the cap model (metacap_sim.cap_3d) where it overlaps the axisymmetric
levels: a plain cap's first pressure maximum, the undeformed volume, dU = P dV along the path,
and one-line refusals."""

import math

import numpy as np
import pytest

from metacap_sim.cap_3d import Cap3DModel, solve_cap_3d
from metacap_sim.cap_sector import SectorMeshError, sector_mesh
from metacap_sim.errors import MetacapError
from metacap_sim.shell import solve_cap
from metacap_sim.shell_geometry import CapGeometry, CompressibleNeoHookean, NeoHookean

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
        sector_mesh(CapGeometry.metacap(rib_width=math.radians(44.9)), sector=math.pi / 9)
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
