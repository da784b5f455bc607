"""A cap coupled to a bending actuator through a shared fluid (the paper's eq. 3).

Both sit at one pressure at equilibrium: P_cap(x) = P_act(y), x and y their volume changes
[m^3]. During a snap one quantity is conserved:

- incompressible fluid: the injected volume dV = x + y;
- gas of volume Vg + x + y on p V^n = const: the gas content C = p (Vg + x + y)^n
  (:mod:`metacap_sim.physics.content`).

Before the snap the system follows its equilibrium path, parametrised by x with
y(x) = P_act^-1(P_cap(x)) (a monotone actuator). Point I (onset) is the cap's first pressure
peak (``peak``) or the first maximum of the conserved quantity along that path (``stability``;
incompressible: P_cap' + P_act' < 0, the cap softens faster than the actuator stiffens). The
actuator's volume y(P) is the content module's actuator inverse.

During the jump the actuator and gas follow the cap: at cap volume x the fluid pressure is
P_f(x) = P_act(dV - x) (incompressible), or the root y of P_act(y) = P_gas(Vg + x + y) at fixed
gas content, P_gas(V) = p_s (V_s/V)^n - P0 (gas), and the cap is driven by
D(x) = P_f(x) - P_cap(x). Point II (landing) is the first x beyond I where D goes from + to -:
the first stable equilibrium. The actuator releases dE_act = E_act(y_I) - E_act(y_II) [J].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.content import actuator_volume, fixed_content_pressure, gas_content
from ..errors import SceneError
from ..physics.gas import IdealGas, as_gas
from ..inputs import as_array, as_choice, as_positive
from ..laws.library import as_law
from ..numerics import find_root, law_grid
from .snap import NO_PEAK, ONSETS
from ..units import P_ATM

LEAVES_ACTUATOR = ("the coupled path leaves the actuator's table (the cap pressure is outside "
                   "the actuator's pressure range) before a landing is found")
NO_LANDING = "no stable landing inside the cap's table"
NO_INSTABILITY = "the coupled system stays stable along the whole path (nothing snaps)"


@dataclass(frozen=True)
class CouplingResult:
    """Points I and II of a coupled snap (SI); None fields where there is no snap."""

    snaps: bool
    reason: str | None
    fluid: str
    gas_volume: float | None
    cap_dv: tuple = (None, None)  # (I, II)
    act_dv: tuple = (None, None)
    p: tuple = (None, None)
    de_actuator: float | None = None
    de_cap: float | None = None

    def to_dict(self):
        """The JSON contract of ``metacap-sim couple --json``."""
        def point(k):
            if not self.snaps:
                return None
            return {"cap_dv_m3": self.cap_dv[k], "act_dv_m3": self.act_dv[k], "p_pa": self.p[k]}

        total = self.cap_dv[0] + self.act_dv[0] if self.snaps else None
        return {"snaps": self.snaps, "reason": self.reason, "fluid": self.fluid,
                "gas_volume_m3": self.gas_volume, "total_dv_m3": total, "I": point(0),
                "II": point(1), "de_actuator_j": self.de_actuator, "de_cap_j": self.de_cap}


def couple(cap, actuator, *, gas_volume=None, gas=None, onset="peak", p0=P_ATM):
    """Snap of ``cap`` coupled to ``actuator``: incompressible fluid when ``gas_volume`` is
    None, else gas of volume ``gas_volume`` [m^3] (at the undeformed state) on ``gas``."""
    cap, actuator = as_law(cap, "couple cap"), as_law(actuator, "couple actuator")
    as_choice(onset, ONSETS, "onset")
    p0 = as_positive(p0, "ambient pressure P0", "Pa")
    gas = IdealGas() if gas is None else as_gas(gas, "couple gas")
    if not isinstance(gas, IdealGas):
        raise SceneError("couple: the gas must be an IdealGas (isothermal or polytropic)")
    if gas_volume is not None:
        gas_volume = as_positive(gas_volume, "gas volume", "m^3")
    act_feats = actuator.features()
    if act_feats.law_class != "monotone" or np.any(actuator.stiffness(actuator.dv) <= 0):
        raise SceneError(f"actuator '{actuator.name}' must have a strictly increasing law "
                         f"(it is {act_feats.law_class})")
    fluid = "incompressible" if gas_volume is None else "gas"
    empty = CouplingResult(False, None, fluid, gas_volume)
    feats = cap.features()
    if not feats.peaks:
        return _replace(empty, NO_PEAK)
    x_pk = feats.peaks[0].dv
    grid = law_grid(cap, 0.0, cap.dv_max, minimum=2000)

    def phi(x):
        """The quantity the snap conserves: x + y, or the gas content p (Vg + x + y)^n."""
        y = actuator_volume(actuator, cap.pressure(x))
        if gas_volume is None:
            return x + y
        return gas_content(p0 + cap.pressure(x), gas_volume + x + y, gas.n)

    values = phi(grid)
    if onset == "peak":
        x_on = x_pk
    else:
        falling = np.flatnonzero((grid > x_pk) & (np.diff(values, append=np.inf) < 0))
        if not falling.size:
            return _replace(empty, NO_INSTABILITY)
        k = falling[0]
        from scipy.optimize import minimize_scalar

        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        x_on = minimize_scalar(lambda x: -float(phi(x)), bounds=(lo, hi), method="bounded",
                               options={"xatol": 1e-13}).x
    p_on = float(cap.pressure(x_on))
    y_on = float(actuator_volume(actuator, p_on))
    fluid_volume = _follower(actuator, gas, p0, gas_volume, x_on, y_on, p_on)

    def drive(x):
        """D = P_fluid - P_cap [Pa] at cap volume x during the jump (NaN: outside a table)."""
        y = fluid_volume(x)
        d = actuator.pressure(np.nan_to_num(y)) - cap.pressure(x)
        return np.where(np.isnan(y), np.nan, d)

    ahead = grid[grid > x_on]
    d = drive(ahead)
    positive = d > 0
    before = np.concatenate(([onset == "stability"], positive[:-1]))
    landing = before & ~positive & ~np.isnan(d)
    lost = np.isnan(d)
    if not landing.any():
        return _replace(empty, LEAVES_ACTUATOR if lost.any() else NO_LANDING)
    k = int(np.argmax(landing))
    if lost[:k].any():
        return _replace(empty, LEAVES_ACTUATOR)
    lo = np.array(x_on if k == 0 else ahead[k - 1])
    x_land = float(find_root(drive, lo, np.array(ahead[k])))
    xs = np.array([x_on, x_land])
    ys = np.array([y_on, float(fluid_volume(np.array(x_land)))])
    ps = cap.pressure(xs)
    return CouplingResult(
        snaps=True, reason=None, fluid=fluid, gas_volume=gas_volume,
        cap_dv=tuple(map(float, xs)), act_dv=tuple(map(float, ys)), p=tuple(map(float, ps)),
        de_actuator=float(actuator.energy(ys[0]) - actuator.energy(ys[1])),
        de_cap=float(cap.energy(xs[0]) - cap.energy(xs[1])))


def _follower(actuator, gas, p0, gas_volume, x_on, y_on, p_on):
    """y(x) [m^3]: the actuator volume while the cap jumps, at fixed volume or gas mass."""
    if gas_volume is None:
        total = x_on + y_on

        def incompressible(x):
            y = total - x
            return np.where((y >= 0) & (y <= actuator.dv_max), y, np.nan)

        return incompressible
    p_s, v_s = p0 + p_on, gas_volume + x_on + y_on

    def balance(x, y):
        return actuator.pressure(y) - (fixed_content_pressure(p_s, v_s, gas_volume + x + y,
                                                              gas.n) - p0)

    def with_gas(x):
        x = np.asarray(x, dtype=float)
        lo, hi = np.zeros_like(x), np.full_like(x, actuator.dv_max)
        ok = (balance(x, lo) <= 0) & (balance(x, hi) >= 0)
        return np.where(ok, find_root(lambda y: balance(x, y), lo, hi), np.nan)

    return with_gas


def _replace(result, reason):
    return CouplingResult(False, reason, result.fluid, result.gas_volume)


def couple_sweep(cap, actuator, gas_volumes, **options):
    """:func:`couple` for each gas volume [m^3] in ``gas_volumes``; a list of results."""
    cap, actuator = as_law(cap, "couple cap"), as_law(actuator, "couple actuator")
    volumes = np.atleast_1d(as_array(gas_volumes, "gas volumes", "m^3"))
    return [couple(cap, actuator, gas_volume=vg, **options) for vg in volumes.ravel()]
