"""The algebraic snap of a gas chamber on a cap's equilibrium path itself (a
:class:`~metacap_sim.laws.path.FoldingPath`, a :class:`~metacap_sim.laws.shell.CapPath` or a PVLaw).

A cap on a closed chamber of rigid volume V0 holds gas at p = P0 + P(s) in V = V0 + dV(s); the
gas (p V^n = const during the snap) has the content C(s) = p V^n
(:mod:`metacap_sim.physics.content`).
The chamber is stable where C rises along the path; DESIGN.md's ``stability`` onset,
generalised to a path, is the first maximum of C(s) (dC/ds = V^(n-1) (P'(s) V + n p dV'(s))
turns negative). At fixed gas mass the gas meets the path again where C returns to the onset
value; the landing is the first later point where C crosses it rising (a stable state). With
P_gas(V) = (P0 + P_s)(V_s / V)^n - P0:

    dE_air = integral_{V_s}^{V_t} P_gas dV     (n = 1: p_s V_s ln(V_t/V_s) - P0 (V_t - V_s))
    dE_cap = E(s_onset) - E(s_landing)   (along the path, through the fold),  dE = sum.

The gas is softer than volume control (at a volume maximum dC/ds = V^n P'(s) < 0 on a
falling branch), so on a physical path the onset comes before the first volume fold. On a path
that never folds, s is a reparametrisation of dV and the results are those of
:func:`metacap_sim.predict_snap` with ``onset="stability"``; given a PVLaw, ``snap_on_path``
uses the law's own interpolant (s = dV) and agrees with it to the root finder's precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.content import content_slope, gas_content, landing, limit_volume
from ..errors import SceneError
from ..physics.gas import IdealGas
from ..numerics import find_root
from ..laws.path import FoldingPath, _LawCurve
from .snap import SnapResult
from ..units import P_ATM

__all__ = ["PathSnapResult", "snap_on_path"]

NO_MAXIMUM = ("chamber too small: the gas content rises all along the path at this V0 (the "
              "closed chamber never loses stability)")
BEYOND_PATH = "the landing lies beyond the end of the path (no stable state on it)"
DEGENERATE = "the content maximum and its return lie within one scan step (a tiny wiggle)"


@dataclass(frozen=True)
class PathSnapResult(SnapResult):
    """:func:`snap_on_path` for an array of chamber volumes (SI; NaN where there is no snap):
    the fields of :class:`metacap_sim.levels.snap.SnapResult` (``onset`` is ``"stability"``), plus
    ``onset_s`` and ``post_s``, the path parameters of onset and landing."""

    onset_s: np.ndarray = None
    post_s: np.ndarray = None


def _as_curve(path):
    from ..laws.pvlaw import PVLaw
    from ..laws.shell import CapPath

    if isinstance(path, FoldingPath):
        return path
    if isinstance(path, PVLaw):
        return _LawCurve(path)
    if isinstance(path, CapPath):
        return _as_curve(FoldingPath.from_cap(path))
    from ..errors import InputTypeError
    from ..inputs import show

    raise InputTypeError(f"snap_on_path path = {show(path)}: expected a FoldingPath, a "
                         f"CapPath or a PVLaw, got {type(path).__name__}")


def snap_on_path(path, v0, p0=P_ATM, n=1.0, *, chunk_cells=2_000_000) -> PathSnapResult:
    """The algebraic snap of a cap on closed gas chambers of rigid volumes ``v0`` [m^3]
    (scalar or array), on the equilibrium path itself (module docstring): onset at the first
    maximum of the content C(s) = (P0 + P) (V0 + dV)^n along the path, landing where C first
    returns to it rising, dE_air (gauge expansion work of the gas), dE_cap = E(s_onset) -
    E(s_landing) along the path. ``path``: a :class:`FoldingPath`, a
    :class:`~metacap_sim.laws.shell.CapPath` or a PVLaw (read with s = dV); ``p0`` ambient [Pa];
    ``n`` polytropic index (1: isothermal). Vectorised over ``v0``."""
    from .snap import _check_inputs

    curve = _as_curve(path)
    gas = IdealGas(float(n))
    v0, p0 = _check_inputs(v0, "stability", p0)
    grid = curve._grid()
    dv_g, p_g, ddv_g, dp_g = curve.state(grid)
    lowest = float(np.min(p_g))
    if p0 + lowest <= 0:
        raise SceneError(f"path '{curve.name}' reaches P = {lowest / 1e3:.4g} kPa, below "
                         f"vacuum at P0 = {p0 / 1e3:.4g} kPa: no gas can hold the cap there")
    nv = v0.size
    on_s, post_s = np.full(nv, np.nan), np.full(nv, np.nan)
    reason = [None] * nv
    rows_per = max(1, int(chunk_cells // grid.size))
    for start in range(0, nv, rows_per):
        part = slice(start, start + rows_per)
        on_s[part], post_s[part], reason[part] = _snap_rows(
            curve, gas, p0, v0[part], grid, dv_g, p_g, ddv_g, dp_g)
    snaps = np.isfinite(post_s)
    safe_on, safe_post = np.where(snaps, on_s, 0.0), np.where(snaps, post_s, 0.0)
    dv_s, p_s = curve.state(safe_on)[:2]
    dv_t, p_t = curve.state(safe_post)[:2]
    dv_snap = dv_t - dv_s
    de_air = gas.expansion_work(p0 + p_s, v0 + dv_s, dv_snap) - p0 * dv_snap
    de_cap = curve.strain_energy(safe_on) - curve.strain_energy(safe_post)
    mask = np.where(snaps, 1.0, np.nan)
    return PathSnapResult(
        law=curve.name, gas=gas.name, n=gas.n, onset="stability", direction="forward",
        p0=float(p0), v0=v0, snaps=snaps,
        reason=tuple(None if s else r for s, r in zip(snaps, reason)),
        onset_s=on_s * mask, onset_dv=dv_s * mask, onset_p=p_s * mask, post_s=post_s * mask,
        post_dv=dv_t * mask, post_p=p_t * mask, de_air=de_air * mask, de_cap=de_cap * mask,
        critical_v0=_critical_v0(curve, gas, p0, grid, dv_g, p_g, ddv_g, dp_g))


def _snap_rows(curve, gas, p0, v0, grid, dv_g, p_g, ddv_g, dp_g):
    """(onset s, landing s, reasons) for the chamber volumes ``v0`` (one chunk)."""
    nv = v0.size
    vol = v0[:, None] + dv_g[None, :]
    slope = content_slope(p0 + p_g[None, :], vol, dp_g[None, :], ddv_g[None, :], gas.n)
    falls = (slope[:, :-1] > 0) & (slope[:, 1:] <= 0)
    has_on = falls.any(axis=1)
    j = np.argmax(falls, axis=1)
    rows = np.flatnonzero(has_on)
    on_s, post_s = np.full(nv, np.nan), np.full(nv, np.nan)
    reason = [NO_MAXIMUM if not h else None for h in has_on]
    if not rows.size:
        return on_s, post_s, reason

    def dcds(s, r=rows):
        dv, p, ddv, dp = curve.state(s)
        return content_slope(p0 + p, v0[r] + dv, dp, ddv, gas.n)

    on = find_root(dcds, grid[j[rows]], grid[j[rows] + 1])
    on_s[rows] = on
    dv_s, p_s = curve.state(on)[:2]
    c_s = gas_content(p0 + p_s, v0[rows] + dv_s, gas.n)
    content = gas_content(p0 + p_g[None, :], vol[rows], gas.n)
    ahead = grid[None, :] > on[:, None]
    back = ahead & (content >= c_s[:, None])
    found = back.any(axis=1)
    k = np.argmax(back, axis=1)
    left = np.where(k > 0, grid[np.maximum(k - 1, 0)], on)
    left = np.maximum(left, on)
    right = grid[k]

    def content_at(s, sub):
        dv, p = curve.state(s)[:2]
        return gas_content(p0 + p, v0[rows[sub]] + dv, gas.n)

    def excess(s, sub):
        return content_at(s, sub) - c_s[sub]

    # the point left of the crossing must be below the onset content (not the onset itself)
    at_onset = found & (left <= on)
    for i in np.flatnonzero(at_onset):
        trial = on[i] + (right[i] - on[i]) * np.array([1e-3, 1e-2, 0.1, 0.5])
        below = excess(trial, np.full(trial.size, i)) < 0
        if below.any():
            left[i] = trial[np.argmax(below)]
        else:
            found[i] = False
            reason[rows[i]] = DEGENERATE
    sub = np.flatnonzero(found)
    if sub.size:
        post_s[rows[sub]] = landing(lambda s: content_at(s, sub), c_s[sub], left[sub],
                                    right[sub])
    for i in np.flatnonzero(~found):
        if reason[rows[i]] is None:
            reason[rows[i]] = BEYOND_PATH
    return on_s, post_s, reason


def _critical_v0(curve, gas, p0, grid, dv_g, p_g, ddv_g, dp_g):
    """The smallest V0 for which dC/ds < 0 somewhere on the path: min of
    h(s) = -dV - n p dV'/P' where P' < 0 (refined by a bounded search); None if never."""
    from scipy.optimize import minimize_scalar

    def h(dv, p, ddv, dp):
        return limit_volume(dv, dp, gas.n * (p0 + p), ddv)

    values = h(dv_g, p_g, ddv_g, dp_g)
    if not np.isfinite(values).any():
        return None
    k = int(np.argmin(values))
    best = float(values[k])
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    if hi > lo:
        res = minimize_scalar(lambda s: min(float(h(*curve.state(np.array(s)))), 1e300),
                              bounds=(lo, hi),
                              method="bounded", options={"xatol": 1e-12 * curve.length})
        best = min(best, float(res.fun))
    return max(best, 0.0)
