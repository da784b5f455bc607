"""Users' real tables: rounded, noisy, huge or absurd numbers, and the answers they must give."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.interpolate import PPoly, make_interp_spline

from metacap_sim import PVLaw, get_law, load_law, predict_snap, shipped_law_names
from metacap_sim.errors import MetacapWarning, PVLawError, SceneError
from metacap_sim.laws.interpolation import NOISE_FACTOR, spurious_extrema, table_noise
from metacap_sim.laws.ppoly import crossings

ML = 1e-6
V0 = np.array([10, 90]) * ML


def resampled(law, n=2000):
    dv = np.linspace(0, law.dv_max, n)
    return dv, law.pressure(dv)


def rounded(values, digits):
    """Values printed with ``digits`` significant digits, as a spreadsheet export does."""
    return np.array([float(f"{v:.{digits - 1}e}") for v in values])


@pytest.fixture(scope="module")
def fig1():
    return get_law("metacap_fig1")


@pytest.fixture(scope="module", params=["rounded", "noisy"])
def user_table(request, fig1, tmp_path_factory):
    """The paper's law as a 2,000-row FE export: 4 significant digits, or 0.01 % noise."""
    dv, p = resampled(fig1)
    if request.param == "rounded":
        p = rounded(p / 1e3, 4) * 1e3
    else:
        p = p * (1 + 1e-4 * np.random.default_rng(3).standard_normal(p.size))
    path = tmp_path_factory.mktemp("tables") / f"{request.param}.csv"
    rows = "\n".join(f"{a:.6g},{b:.10g}" for a, b in zip(dv / ML, p / 1e3))
    path.write_text("dV_mL,P_kPa\n" + rows + "\n")
    return path


def test_the_cubic_spline_of_a_real_table_invents_extrema(user_table):
    with pytest.warns(MetacapWarning, match="extrema smaller than the table's noise"):
        law = load_law(user_table, interpolation="cubic")
    assert len(law.features().peaks) > 1  # what the C2 spline does with rounded digits


@pytest.mark.parametrize("onset", ["peak", "stability"])
def test_auto_interpolation_recovers_the_clean_law(user_table, fig1, onset):
    law = load_law(user_table)
    feats = law.features()
    assert law.interpolation == "smoothing" and "smoothing (auto)" in repr(law)
    assert feats.law_class == "bistable" and len(feats.peaks) == 1 and len(feats.valleys) == 1
    clean = predict_snap(fig1, V0, onset=onset).de_total
    np.testing.assert_allclose(predict_snap(law, V0, onset=onset).de_total, clean, rtol=1e-2)


def test_shipped_laws_are_clean_so_auto_keeps_the_c2_spline():
    for name in shipped_law_names():
        law = get_law(name)
        assert law.interpolation == "cubic", name
        assert law.noise < 1e-5 * np.max(np.abs(law.p)), name


@pytest.mark.parametrize("sigma", [1.0, 30.0, 300.0])
def test_noise_level_is_estimated_from_the_table(fig1, sigma):
    dv, p = resampled(fig1, 3000)
    noisy = p + np.random.default_rng(1).normal(0, sigma, p.size)
    assert table_noise(dv, noisy) == pytest.approx(sigma, rel=0.15)
    assert table_noise(dv, p) < 1e-2 * sigma  # a smooth law leaves only truncation error


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(level=st.floats(1e-5, 0.3), seed=st.integers(0, 2**32 - 1),
       n=st.integers(60, 3000))
def test_smoothing_leaves_no_extremum_smaller_than_the_noise(level, seed, n):
    """Invariant: whatever the noise, the automatic fit keeps no extremum less prominent than
    the noise threshold, and its class agrees with its extrema."""
    law = get_law("metacap_fig1")
    dv = np.linspace(0, law.dv_max, n)
    p = law.pressure(dv) * (1 + level * np.random.default_rng(seed).standard_normal(n))
    p[0] = 0.0
    fit = PVLaw.from_arrays(dv, p)
    assert not spurious_extrema(fit.breaks, fit.coeffs, NOISE_FACTOR * fit.noise).size
    feats = fit.features()
    assert (feats.law_class == "monotone") == (not feats.peaks and not feats.valleys)
    assert (feats.law_class in ("bistable", "monostable", "softening")) == bool(feats.peaks)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), pieces=st.integers(1, 40),
       level=st.floats(-1.0, 1.0))
def test_crossings_of_a_piecewise_cubic_are_exact(seed, pieces, level):
    rng = np.random.default_rng(seed)
    breaks = np.cumsum(np.concatenate(([0.0], rng.uniform(0.1, 1.0, pieces))))
    x = np.linspace(0, breaks[-1], 4 * pieces + 3)
    poly = PPoly.from_spline(make_interp_spline(
        x, rng.standard_normal(x.size), k=3))
    keep = np.flatnonzero(np.diff(poly.x) > 0)
    breaks = np.append(poly.x[keep], poly.x[keep[-1] + 1])
    coeffs = poly.c[:, keep]
    roots, direction = crossings(breaks, coeffs, level)
    ref = PPoly(coeffs, breaks).solve(level, extrapolate=False)
    ref = ref[(ref > breaks[0] + 1e-9 * breaks[-1]) & (ref < breaks[-1] - 1e-9 * breaks[-1])]
    slope = PPoly(coeffs, breaks).derivative()(ref)
    ref = np.unique(np.round(ref[np.abs(slope) > 1e-6], 9))  # crossings, not touchings
    np.testing.assert_allclose(np.round(roots, 9), ref, atol=2e-9)
    np.testing.assert_array_equal(direction, np.sign(PPoly(coeffs, breaks).derivative()(roots)))


def test_a_million_rows_load_and_keep_one_peak(tmp_path, fig1):
    dv = np.linspace(0, fig1.dv_max, 1_000_000)
    path = tmp_path / "big.csv"
    np.savetxt(path, np.column_stack((dv / ML, fig1.pressure(dv) / 1e3)), fmt="%.8g",
               delimiter=",", header="dV_mL,P_kPa", comments="")
    law = load_law(path)
    feats = law.features()
    assert feats.law_class == "bistable" and len(feats.peaks) == len(feats.valleys) == 1
    assert feats.peaks[0].dv == pytest.approx(fig1.features().peaks[0].dv, rel=1e-4)


def test_concrete_jax_arrays_raise_outside_the_table_traced_ones_continue(fig1):
    import jax
    import jax.numpy as jnp

    with pytest.raises(PVLawError, match="outside its table"):
        fig1.pressure(jnp.asarray(1.0))
    inside = float(fig1.pressure(jnp.asarray(5 * ML)))
    assert inside == pytest.approx(float(fig1.pressure(5 * ML)), rel=1e-14)
    beyond = jax.jit(fig1.pressure)(jnp.asarray(fig1.dv_max * 1.01))  # documented continuation
    assert np.isfinite(float(beyond))


def test_de_converges_monotonically_to_the_infinite_chamber_limit(fig1):
    """As V0 -> infinity the gas keeps the onset pressure: dE -> P_s (x_t - x_s) - (E(x_t) -
    E(x_s)), x_t where the law regains P_s beyond its valley. Huge V0 must not lose digits."""
    v0 = np.geomspace(1e-3, 1e300, 60)
    res = predict_snap(fig1, v0, onset="peak")
    pk = fig1.features().peaks[0]
    x_t = max(x for x in crossings(fig1.breaks, fig1.coeffs, pk.p)[0] if x > pk.dv)
    limit = pk.p * (x_t - pk.dv) - (fig1.energy(x_t) - fig1.energy(pk.dv))
    gap = limit - res.de_total
    assert np.all(np.diff(gap) <= 1e-12 * limit) and np.all(gap >= -1e-12 * limit)
    assert res.de_total[-1] == pytest.approx(limit, rel=1e-12)


@pytest.mark.parametrize("scale, pattern", [(1e295, "volumes span"), (1e-310, "volumes span")])
def test_absurd_volume_magnitudes_are_refused_in_one_line(tmp_path, scale, pattern):
    path = tmp_path / "huge.csv"
    path.write_text("dV_m3,P_Pa\n" + "".join(f"{k * scale},{1000 * k * (5 - k)}\n"
                                            for k in range(6)))
    with pytest.raises(PVLawError, match=pattern) as err:
        load_law(path)
    assert "\n" not in str(err.value) and "huge.csv" in str(err.value)


def test_pressures_near_overflow_are_refused(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("dV_mL,P_Pa\n" + "".join(f"{k},{1e300 * k * (5 - k)}\n" for k in range(6)))
    with pytest.raises(PVLawError, match="largest \\|P\\|"):
        load_law(path)


def test_a_valley_below_vacuum_is_named(fig1):
    with pytest.raises(SceneError, match="below vacuum at P0 = 1 kPa"):
        predict_snap(fig1, 10 * ML, p0=1000.0)
