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
points (refined where the table is coarse), then each root is refined by bisection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SceneError
from .gas import IdealGas
from .numerics import bisect, law_grid
from .units import P_ATM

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
    v0 = np.atleast_1d(np.asarray(v0, dtype=float))
    if v0.ndim != 1 or not np.all(np.isfinite(v0)) or np.any(v0 <= 0):
        bad = v0[~(np.isfinite(v0) & (v0 > 0))]
        raise SceneError(f"chamber volume V0 = {bad[0] if bad.size else v0}: must be a finite "
                         "volume > 0 m^3")
    if onset not in ONSETS:
        raise SceneError(f"onset '{onset}': choose one of {', '.join(ONSETS)}")
    if not (np.isfinite(p0) and p0 > 0):
        raise SceneError(f"ambient pressure P0 = {p0} Pa: must be > 0")
    return v0


def _branch(law, features):
    """(first peak, end of the descending branch after it) in m^3, or None without a peak."""
    if not features.peaks:
        return None
    pk = features.peaks[0].dv
    later = [v.dv for v in features.valleys if v.dv > pk]
    return pk, (later[0] if later else law.dv_max)


def _h(law, gas, p0, dv):
    """h(dV) = -dV - K/P' where P' < 0, +inf elsewhere [m^3]: g < 0  <=>  V0 > h."""
    slope = law.stiffness(dv)
    k = gas.bulk_modulus(p0 + law.pressure(dv))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(slope < 0, -dv - k / np.where(slope < 0, slope, -1.0), np.inf)


def critical_volume(law, gas=IdealGas(), p0=P_ATM, features=None):
    """Critical chamber volume V0* = min over the descending branch of h(dV) [m^3].

    Below V0* the closed chamber never loses stability (no `stability` snap). When the
    descending branch is so steep that h < 0 somewhere, every chamber snaps and V0* = 0.
    None if the law has no peak or its descending branch is never steep enough (no V0 snaps).
    """
    from scipy.optimize import minimize_scalar

    branch = _branch(law, features or law.features())
    if branch is None:
        return None
    grid = law_grid(law, *branch)
    h = _h(law, gas, p0, grid)
    k = int(np.argmin(h))
    if not np.isfinite(h[k]):
        return None
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(lambda x: float(_h(law, gas, p0, x)), bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-12 * law.dv_max})
    return max(float(min(res.fun, h[k])), 0.0)


def predict_snap(law, v0, *, gas=None, onset="stability", p0=P_ATM, direction="forward",
                 chunk=4096) -> SnapResult:
    """Predict the snap of ``law`` on chambers of volumes ``v0`` [m^3] (scalar or array).

    ``gas``: a gas model of :mod:`metacap_sim.gas` (default isothermal ideal gas);
    ``onset``: ``"stability"`` (default) or ``"peak"``; ``p0``: ambient pressure [Pa];
    ``direction``: ``"forward"`` (inflation, undeformed -> everted) or ``"reverse"``.
    """
    gas = gas or IdealGas()
    v0 = _check_inputs(v0, onset, p0)
    if direction not in ("forward", "reverse"):
        raise SceneError(f"direction '{direction}': choose 'forward' or 'reverse'")
    features = law.features()
    critical = critical_volume(law, gas, p0, features)
    branch = _branch(law, features)
    nan = np.full(v0.size, np.nan)
    out = {k: nan.copy() for k in ("onset_dv", "post_dv")}
    reason = [NO_PEAK] * v0.size
    if branch is not None and not (direction == "reverse" and branch[1] >= law.dv_max):
        for start in range(0, v0.size, chunk):
            part = slice(start, start + chunk)
            on, post, why = _snap_chunk(law, gas, p0, v0[part], onset, direction, branch,
                                        critical)
            out["onset_dv"][part], out["post_dv"][part] = on, post
            reason[part] = why
    elif branch is not None:
        reason = [NO_VALLEY] * v0.size
    snaps = np.isfinite(out["post_dv"])
    on, post = out["onset_dv"], out["post_dv"]
    safe_on, safe_post = np.where(snaps, on, 0.0), np.where(snaps, post, 0.0)
    p_on = law.pressure(safe_on)
    v_s, v_t = v0 + safe_on, v0 + safe_post
    de_air = gas.work(p0 + p_on, v_s, v_t) - p0 * (v_t - v_s)
    de_cap = law.energy(safe_on) - law.energy(safe_post)
    mask = np.where(snaps, 1.0, np.nan)
    return SnapResult(
        law=law.name, gas=gas.name, n=getattr(gas, "n", None), onset=onset,
        direction=direction, p0=float(p0), v0=v0, snaps=snaps,
        reason=tuple(None if s else r for s, r in zip(snaps, reason)),
        onset_dv=on * mask, onset_p=p_on * mask, post_dv=post * mask,
        post_p=law.pressure(safe_post) * mask, de_air=de_air * mask, de_cap=de_cap * mask,
        critical_v0=critical)


def _snap_chunk(law, gas, p0, v0, onset, direction, branch, critical):
    """Onset and landing volumes for a chunk of V0 values (NaN and a reason where none)."""
    pk, end = branch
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

        onset_dv = np.where(ok, bisect(lambda x: _h(law, gas, p0, x) - v0, lo, hi), np.nan)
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
    post = np.where(found, bisect(drive, lo, hi), np.nan)
    for i in np.flatnonzero(valid & ~found):
        reason[i] = BEYOND if np.all(positive[i][ahead[i]][-1:]) else TOO_SMALL
    if critical is not None:
        for i in np.flatnonzero(~found):
            if v0[i] <= critical:
                reason[i] = TOO_SMALL
    return onset_dv, post, reason
