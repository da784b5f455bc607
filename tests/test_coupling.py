"""Cap-actuator coupling (paper eq. 3): equilibria, conservation, limits."""

import numpy as np
import pytest

from metacap_sim.levels.coupling import couple, couple_sweep
from metacap_sim.errors import SceneError
from metacap_sim.laws.library import get_law

ML = 1e-6


@pytest.fixture(scope="module")
def laws():
    return get_law("swimmer_cap"), get_law("bending_actuator")


@pytest.mark.parametrize("onset", ["peak", "stability"])
def test_incompressible_points_are_equilibria_at_fixed_volume(laws, onset):
    cap, act = laws
    res = couple(cap, act, onset=onset)
    assert res.snaps
    for k in (0, 1):
        assert act.pressure(res.act_dv[k]) == pytest.approx(res.p[k], rel=1e-9)
        assert cap.pressure(res.cap_dv[k]) == pytest.approx(res.p[k], rel=1e-9)
    assert res.cap_dv[0] + res.act_dv[0] == pytest.approx(res.cap_dv[1] + res.act_dv[1],
                                                          rel=1e-12)
    # II is stable at fixed volume: the total stiffness is positive
    assert cap.stiffness(res.cap_dv[1]) + act.stiffness(res.act_dv[1]) > 0
    # no work enters at fixed volume, so the stored energy can only fall (it is dissipated)
    assert res.de_actuator + res.de_cap > 0


def test_stability_onset_is_where_cap_and_actuator_stiffnesses_cancel(laws):
    cap, act = laws
    res = couple(cap, act, onset="stability")
    total = cap.stiffness(res.cap_dv[0]) + act.stiffness(res.act_dv[0])
    assert abs(total) < 1e-5 * act.stiffness(res.act_dv[0])


def test_gas_coupling_tends_to_incompressible_as_the_gas_stiffens(laws):
    """With P0 -> infinity the gas barely compresses: the incompressible result comes back."""
    cap, act = laws
    ref = couple(cap, act)
    stiff = couple(cap, act, gas_volume=5 * ML, p0=1e13)
    assert stiff.cap_dv[1] == pytest.approx(ref.cap_dv[1], rel=1e-5)
    assert stiff.de_actuator == pytest.approx(ref.de_actuator, rel=1e-5)


def test_more_gas_softens_the_coupling(laws):
    cap, act = laws
    results = couple_sweep(cap, act, np.array([1, 5, 20, 80]) * ML)
    released = [r.de_actuator for r in results]
    assert all(r.snaps for r in results)
    assert np.all(np.diff(released) < 0)  # gas absorbs part of the actuator's release
    for r in results:  # gas mass conserved: p V equal at I and II (isothermal)
        vg = r.gas_volume
        m_i = (101325 + r.p[0]) * (vg + r.cap_dv[0] + r.act_dv[0])
        m_ii = (101325 + r.p[1]) * (vg + r.cap_dv[1] + r.act_dv[1])
        assert m_ii == pytest.approx(m_i, rel=1e-9)


def test_bad_couplings(laws):
    cap, act = laws
    with pytest.raises(SceneError, match="strictly increasing"):
        couple(act, cap)
    with pytest.raises(SceneError, match="gas volume"):
        couple(cap, act, gas_volume=-1.0)
    assert not couple(get_law("thick_cap"), act).snaps
