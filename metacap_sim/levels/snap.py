"""Quasi-static snap of a cap on a closed gas chamber (DESIGN.md section 1).

The chamber holds gas of volume V = V0 + dV around a cap with law P(dV) (gauge, Pa). During the
snap the gas mass is fixed and the gas follows its gas model (p = absolute pressure):

- onset ``peak``: the first pressure maximum of P(dV) (the paper's choice);
- onset ``stability`` (exact for a closed chamber): the first dV where
      g(dV) = P'(dV) (V0 + dV) + K(P0 + P(dV)) < 0,
  K the gas bulk modulus (n p for p V^n = const): the cap softens faster than the gas stiffens.
  Writing g < 0 as V0 > h(dV) = -dV - K/P' (where P' < 0) shows that the snap exists only for
  V0 > V0* = min h, the critical chamber volume;
- landing: the first dV beyond the onset where D = P_gas(dV) - P(dV) goes from + to -,
  P_gas(dV) = p_gas(V0 + dV) - P0 the gauge pressure of the expanded gas;
- dE_air = W_gas(V_s -> V_t) - P0 (V_t - V_s)  [J]  (the atmosphere takes back P0 dV),
  dE_cap = E(dV_s) - E(dV_t), dE = dE_air + dE_cap.

The reverse snap (everted back toward the undeformed state, as gas leaves the chamber) uses
the same conditions read in the other direction: onset at the last dV before the first valley
where g < 0, landing at the first dV below it where D goes from - to +.

Everything is vectorised over V0: the sign structure of D is found on a grid of the law's break
points (refined where the table is coarse), then each root is refined by a bracketed
root finder (Illinois). For laws with one peak and one valley a faster path needs only
bracketed roots per V0 (see ``_snap_simple``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.content import limit_volume, stability
from ..errors import SceneError
from ..physics.gas import IdealGas, as_gas
from ..inputs import as_array, as_choice, as_number
from ..laws.library import as_law
from ..numerics import find_root, law_grid, narrow_bracket
from ..units import P_ATM

ONSETS = ("stability", "peak")
NO_PEAK = "the law has no pressure peak, so nothing snaps"
TOO_SMALL = "chamber too small: the cap is stable all along its law at this V0 (V0 <= V0*)"
BEYOND = "the landing lies outside the table (no stable state inside it)"
NO_VALLEY = "the law has no valley after its peak, so there is no reverse snap"


@dataclass(frozen=True)
class SnapResult:
    """Snap predictions for an array of chamber volumes (SI; NaN where there is no snap)."""

    law: str
    gas: str
    n: float | None
    onset: str
    direction: str
    p0: float
    v0: np.ndarray
    snaps: np.ndarray
    reason: tuple
    onset_dv: np.ndarray
    onset_p: np.ndarray
    post_dv: np.ndarray
    post_p: np.ndarray
    de_air: np.ndarray
    de_cap: np.ndarray
    critical_v0: float | None

    @property
    def de_total(self):
        return self.de_air + self.de_cap

    def rows(self):
        """One dict per V0 with the keys of the CLI's JSON contract (None where no snap)."""
        def val(a, i):
            return float(a[i]) if self.snaps[i] else None

        return [{"v0_m3": float(self.v0[i]), "snaps": bool(self.snaps[i]),
                 "reason": self.reason[i], "onset_dv_m3": val(self.onset_dv, i),
                 "onset_p_pa": val(self.onset_p, i), "post_dv_m3": val(self.post_dv, i),
                 "post_p_pa": val(self.post_p, i), "de_air_j": val(self.de_air, i),
                 "de_cap_j": val(self.de_cap, i), "de_total_j": val(self.de_total, i)}
                for i in range(self.v0.size)]


def _check_inputs(v0, onset, p0):
    """The checked V0 (a 1-D float array) and P0 (a float); the onset must be in ONSETS."""
    v0 = np.atleast_1d(as_array(v0, "chamber volume V0", "m^3"))
    if v0.ndim != 1:
        raise SceneError(f"chamber volume V0: got shape {v0.shape}; pass one volume or a "
                         "1-D array of volumes in m^3")
    if not np.all(np.isfinite(v0)) or np.any(v0 <= 0):
        bad = v0[~(np.isfinite(v0) & (v0 > 0))]
        raise SceneError(f"chamber volume V0 = {bad[0]}: must be a finite volume > 0 m^3")
    as_choice(onset, ONSETS, "onset")
    p0 = as_number(p0, "ambient pressure P0", "Pa")
    if not (np.isfinite(p0) and p0 > 0):
        raise SceneError(f"ambient pressure P0 = {p0} Pa: must be > 0")
    return v0, p0


def _check_vacuum(law, features, p0):
    """Refuse a law that dips below vacuum at this P0 (P0 + P < 0): no gas holds the cap there,
    and the gas stiffness K(P0 + P) that the stability limit weighs would be negative."""
    lowest = min([law.pressure(law.dv_max)] + [v.p for v in features.valleys])
    if p0 + lowest <= 0:
        raise SceneError(f"law '{law.name}' reaches P = {lowest / 1e3:.4g} kPa, below vacuum at "
                         f"P0 = {p0 / 1e3:.4g} kPa (absolute pressure {(p0 + lowest) / 1e3:.4g} "
                         f"kPa): no gas can hold the cap there; P0 must exceed "
                         f"{-lowest / 1e3:.4g} kPa (or check the law's pressure unit)")


def _h(law, gas, p0, dv):
    """h(dV) = -dV - K/P' where P' < 0, +inf elsewhere [m^3]: g < 0  <=>  V0 > h."""
    p, slope = law.pressure_and_stiffness(dv)
    return limit_volume(dv, slope, gas.bulk_modulus(p0 + p))


def _g(law, gas, p0, v0, dv):
    """g = P'(dV)(V0 + dV) + K(P0 + P(dV)) [Pa]: the closed chamber is stable where g > 0."""
    p, slope = law.pressure_and_stiffness(dv)
    return stability(slope, v0 + dv, gas.bulk_modulus(p0 + p))


@dataclass(frozen=True)
class _Branch:
    """The descending branch of a law seen by a gas: h(dV) cut into monotone pieces.

    On each piece h = V0 has at most one root; between consecutive roots g keeps its sign and
    the drive D = P_gas - P is monotone (D' = -g/V). For laws with one peak and no second one
    (``simple``), each V0 then needs only bracketed roots (see ``_snap_simple``).
    """

    pk: float
    end: float
    v0_star: float
    x_star: float  # where h reaches V0*
    pieces: tuple  # ((x ascending, h monotone), ...)
    simple: bool


def _branch_of(law, gas, p0, features):
    """The :class:`_Branch` of ``law`` for ``gas`` at ambient ``p0``; None without a peak."""
    from scipy.optimize.elementwise import find_minimum

    if not features.peaks:
        return None
    pk = features.peaks[0].dv
    later = [v.dv for v in features.valleys if v.dv > pk]
    end = later[0] if later else law.dv_max
    x = law_grid(law, pk, end, minimum=800)[1:-1]  # h = +inf at both ends (P' = 0)
    h = _h(law, gas, p0, x)
    x, h = x[np.isfinite(h)], h[np.isfinite(h)]
    if x.size < 3:
        return _Branch(pk, end, np.inf, np.nan, (), False)
    # split h at its extrema, all refined at once by a bracketed minimisation of sign * h
    turns = np.flatnonzero(np.diff(np.sign(np.diff(h))) != 0) + 1
    sign = np.where(h[turns] < h[turns - 1], 1.0, -1.0)  # +1 at a minimum, -1 at a maximum
    cut_x, cut_h = x[turns], h[turns]
    if turns.size:
        res = find_minimum(lambda v, s: s * _h(law, gas, p0, v),
                           (x[turns - 1], x[turns], x[turns + 1]), args=(sign,),
                           tolerances={"xatol": 1e-12 * law.dv_max, "xrtol": 0.0})
        better = sign * res.f_x < sign * cut_h  # False where a bracket was not valid (NaN)
        cut_x, cut_h = np.where(better, res.x, cut_x), np.where(better, sign * res.f_x, cut_h)
    cuts = list(zip(cut_x.tolist(), cut_h.tolist()))
    starts, stops = [(pk, np.inf)] + cuts, cuts + [(end, np.inf)]
    first = np.searchsorted(x, [a for a, _ in starts], "right")  # x strictly inside each
    last = np.searchsorted(x, [b for b, _ in stops])
    pieces = [(np.concatenate(([a[0]], x[i:j], [b[0]])),
               np.concatenate(([a[1]], h[i:j], [b[1]])))
              for a, b, i, j in zip(starts, stops, first, last)]
    x_star, v0_star = min(cuts + [(x[np.argmin(h)], np.min(h))], key=lambda c: c[1])
    simple = (len(features.peaks) == 1 and len(features.valleys) <= 1
              and all(v.dv > pk for v in features.valleys))
    return _Branch(pk, end, float(v0_star), float(x_star), tuple(pieces), simple)


def critical_volume(law, gas=None, p0=P_ATM, features=None):
    """Critical chamber volume V0* = min over the descending branch of h(dV) [m^3].

    Below V0* the closed chamber never loses stability (no `stability` snap). When the
    descending branch is so steep that h < 0 somewhere, every chamber snaps and V0* = 0.
    None if the law has no peak or its descending branch is never steep enough (no V0 snaps).
    """
    return _critical(_branch_of(law, gas or IdealGas(), p0, features or law.features()))


def _critical(br):
    return None if br is None or not np.isfinite(br.v0_star) else max(br.v0_star, 0.0)


def _stability_roots(law, gas, p0, v0, br):
    """Roots of h(dV) = V0 on each monotone piece of h [m^3], shape (V0, pieces), NaN where a
    piece has none: the volumes where the closed chamber gains or loses stability."""
    roots = np.full((v0.size, len(br.pieces)), np.nan)
    ends = np.array([(h[0], h[-1]) for _, h in br.pieces]).reshape(-1, 2)
    lo_h, hi_h = ends.min(axis=1), ends.max(axis=1)
    hits = (v0[:, None] > lo_h) & (v0[:, None] < hi_h)  # (V0, pieces): a root inside
    for col in np.flatnonzero(hits.any(axis=0)):
        x, h = br.pieces[col]
        rising = h[-1] > h[0]
        rows = np.flatnonzero(hits[:, col])
        v = v0[rows]
        key = h if rising else -h
        j = np.clip(np.searchsorted(key, v if rising else -v), 1, x.size - 1)
        roots[rows, col] = find_root(lambda d: _g(law, gas, p0, v, d), x[j - 1], x[j])
    return roots


def _snap_simple(law, gas, p0, v0, onset, direction, br):
    """Onset and landing on a law with a single peak. The stability roots cut the volume axis
    into pieces on which D = P_gas - P is monotone, so the landing (the first + to - change
    of D in the snap direction) lies in the first piece whose ends have D > 0 and D <= 0."""
    n = v0.size
    roots = _stability_roots(law, gas, p0, v0, br)
    has_root = np.isfinite(roots).any(axis=1)
    if direction == "forward":
        start = np.full(n, br.pk) if onset == "peak" else np.nanmin(
            np.where(has_root[:, None], roots, np.inf), axis=1)
        ends = np.column_stack((roots, np.full(n, law.dv_max)))
        ends = np.where(ends > start[:, None], ends, np.inf)
        pts = np.sort(np.column_stack((start, ends)), axis=1)
        sign = 1.0
    else:
        start = np.nanmax(np.where(has_root[:, None], roots, -np.inf), axis=1)
        ends = np.column_stack((roots, np.zeros(n)))
        ends = np.where(ends < start[:, None], ends, -np.inf)
        pts = -np.sort(-np.column_stack((start, ends)), axis=1)
        sign = -1.0
    valid = has_root & np.isfinite(start)
    start = np.where(valid, start, br.pk)
    p_s, v_s = p0 + law.pressure(start), v0 + start

    def drive(x, rows=slice(None), p_cap=None):
        """sign (P_gas - P) [Pa]: > 0 pushes the cap on in the snap direction."""
        p_cap = law.pressure(x) if p_cap is None else p_cap
        return sign * (gas.pressure(p_s[rows], v_s[rows], v0[rows] + x) - p0 - p_cap)

    finite = np.isfinite(pts)
    d = np.where(finite, drive(np.where(finite, pts, start[:, None]).T).T, np.nan)
    # D vanishes at the onset itself; a rounding error there must not count as a push
    threshold = np.zeros(pts.shape[1] - 1)
    threshold[0] = 1e-9 * (p0 + np.abs(law.p).max())
    crossing = (d[:, :-1] > threshold) & (d[:, 1:] <= 0) & finite[:, 1:]
    found = valid & crossing.any(axis=1)
    k = np.argmax(crossing, axis=1)
    rows = np.flatnonzero(found)
    post = np.full(n, np.nan)
    if rows.size:
        ends = pts[rows, k[rows]], pts[rows, k[rows] + 1]
        left, right = np.minimum(*ends), np.maximum(*ends)
        p_breaks = law.pressure(law.breaks)
        left, right = narrow_bracket(
            lambda i: drive(law.breaks[i], rows, p_breaks[i]), law.breaks, left, right,
            np.sign(drive(left, rows)))
        post[rows] = find_root(lambda x: drive(x, rows), left, right)
    last = np.where(finite, d, -np.inf).max(axis=1, initial=-np.inf)
    d_end = np.take_along_axis(d, (finite.sum(axis=1) - 1)[:, None], axis=1)[:, 0]
    reason = [None if found[i] else (BEYOND if valid[i] and d_end[i] > 0 and last[i] > 0
                                     else TOO_SMALL) for i in range(n)]
    return np.where(valid, start, np.nan), post, reason


def predict_snap(law, v0, *, gas=None, onset="stability", p0=P_ATM, direction="forward",
                 chunk=4096) -> SnapResult:
    """Predict the snap of ``law`` on chambers of volumes ``v0`` [m^3] (scalar or array).

    ``gas``: a gas model of :mod:`metacap_sim.physics.gas` (default isothermal ideal gas);
    ``onset``: ``"stability"`` (default) or ``"peak"``; ``p0``: ambient pressure [Pa];
    ``direction``: ``"forward"`` (inflation, undeformed -> everted) or ``"reverse"``.
    """
    law = as_law(law, "predict_snap law")
    gas = IdealGas() if gas is None else as_gas(gas, "predict_snap gas")
    v0, p0 = _check_inputs(v0, onset, p0)
    as_choice(direction, ("forward", "reverse"), "direction")
    features = law.features()
    _check_vacuum(law, features, p0)
    br = _branch_of(law, gas, p0, features)
    on = np.full(v0.size, np.nan)
    post = on.copy()
    if br is None:
        reason = [NO_PEAK] * v0.size
    elif direction == "reverse" and br.end >= law.dv_max:
        reason = [NO_VALLEY] * v0.size
    elif br.simple:
        on, post, reason = _snap_simple(law, gas, p0, v0, onset, direction, br)
    else:
        reason = [None] * v0.size
        for start in range(0, v0.size, chunk):
            part = slice(start, start + chunk)
            on[part], post[part], reason[part] = _snap_general(law, gas, p0, v0[part], onset,
                                                               direction, br)
    snaps = np.isfinite(post)
    safe_on, safe_post = np.where(snaps, on, 0.0), np.where(snaps, post, 0.0)
    p_on = law.pressure(safe_on)
    dv_snap = safe_post - safe_on
    de_air = gas.expansion_work(p0 + p_on, v0 + safe_on, dv_snap) - p0 * dv_snap
    de_cap = law.energy(safe_on) - law.energy(safe_post)
    mask = np.where(snaps, 1.0, np.nan)
    return SnapResult(
        law=law.name, gas=gas.name, n=getattr(gas, "n", None), onset=onset,
        direction=direction, p0=float(p0), v0=v0, snaps=snaps,
        reason=tuple(None if s else r for s, r in zip(snaps, reason)),
        onset_dv=on * mask, onset_p=p_on * mask, post_dv=post * mask,
        post_p=law.pressure(safe_post) * mask, de_air=de_air * mask, de_cap=de_cap * mask,
        critical_v0=_critical(br))


def _snap_general(law, gas, p0, v0, onset, direction, br):
    """Onset and landing for any law, by scanning the sign of D on a grid (for laws with
    several peaks or valleys): slower than :func:`_snap_simple`, which it checks in the tests."""
    pk, end = br.pk, br.end
    n = v0.size
    reason = [None] * n
    onset_dv = np.full(n, np.nan)
    # ---- onset
    if onset == "peak" and direction == "forward":
        onset_dv[:] = pk
    else:
        grid = law_grid(law, pk, end)
        h = _h(law, gas, p0, grid)
        if direction == "reverse":  # scan from the valley back toward the peak
            grid, h = grid[::-1], h[::-1]
        running = np.minimum.accumulate(h)  # non-increasing along the scan
        k = np.searchsorted(-running, -v0, side="right")  # first index with running < v0
        ok = k < grid.size
        k = np.clip(k, 1, grid.size - 1)
        lo, hi = grid[k - 1], grid[k]
        onset_dv = np.where(ok, find_root(lambda x: _g(law, gas, p0, v0, x), lo, hi), np.nan)
        for i in np.flatnonzero(~ok):
            reason[i] = TOO_SMALL
    # ---- landing: first sign change of D beyond the onset in the snap direction
    valid = np.isfinite(onset_dv)
    if not np.any(valid):
        return onset_dv, np.full(n, np.nan), reason
    start = np.where(valid, onset_dv, pk)
    p_s = p0 + law.pressure(start)
    v_s = v0 + start
    if direction == "forward":
        grid = law_grid(law, pk, law.dv_max)
    else:
        grid = law_grid(law, 0.0, end)[::-1]
    sign = -1.0 if direction == "reverse" else 1.0  # D > 0 drives the cap in the direction

    def drive(x):
        """sign * (P_gas - P): > 0 pushes the cap on in the snap direction."""
        col = (slice(None), None) if x.ndim == 2 else slice(None)
        return sign * (gas.pressure(p_s[col], v_s[col], v0[col] + x) - p0 - law.pressure(x))

    ahead = sign * (grid[None, :] - start[:, None]) > 0
    d = drive(np.broadcast_to(grid, (n, grid.size)))
    positive = np.where(ahead, d > 0, False)
    # the state just beyond the onset: pushed forward (D > 0) at a stability onset
    first_ahead = np.argmax(ahead, axis=1)
    pushed = np.full(n, onset == "stability" or direction == "reverse")
    prev = np.concatenate((pushed[:, None], positive[:, :-1]), axis=1)
    prev = np.where(np.arange(grid.size)[None, :] == first_ahead[:, None], pushed[:, None], prev)
    landing = ahead & prev & ~positive
    found = landing.any(axis=1) & valid
    k = np.argmax(landing, axis=1)
    lo = np.where(k == first_ahead, start, grid[np.maximum(k - 1, 0)])
    hi = grid[k]
    post = np.where(found, find_root(drive, lo, hi), np.nan)
    for i in np.flatnonzero(valid & ~found):
        reason[i] = BEYOND if np.all(positive[i][ahead[i]][-1:]) else TOO_SMALL
    for i in np.flatnonzero(~found & (v0 <= br.v0_star)):
        reason[i] = TOO_SMALL
    return onset_dv, post, reason
