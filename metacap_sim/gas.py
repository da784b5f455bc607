"""Gas laws for a fixed mass of gas in a chamber: ideal polytropic and real-gas isothermal.

All pressures here are absolute [Pa], volumes [m^3]. A gas model answers three questions for a
fixed gas mass that starts at the state (p_s, V_s):

- ``pressure(p_s, V_s, V)``: the absolute pressure at volume V;
- ``bulk_modulus(p)``: K = -V (dp/dV) at fixed mass [Pa] (the gas stiffness);
- ``work(p_s, V_s, V_t)``: the expansion work  W = integral_{V_s}^{V_t} p dV  [J].

CoolProp is imported only when a real-gas model is built (its import alone takes seconds).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import SceneError
from .units import GAMMA_AIR, T_REF

GAS_KINDS = ("isothermal", "polytropic", "real")


@dataclass(frozen=True)
class IdealGas:
    """Ideal gas on the polytropic path p V^n = const (n = 1: Boyle, n = gamma: adiabatic).

    p = p_s (V_s/V)^n ;  K = n p ;
    W = p_s V_s ln(V_t/V_s)                         for n = 1,
    W = p_s V_s (1 - (V_s/V_t)^(n-1)) / (n - 1)     for n > 1.
    """

    n: float = 1.0

    def __post_init__(self):
        if not (np.isfinite(self.n) and self.n >= 1.0):
            raise SceneError(f"polytropic index n = {self.n}: must be >= 1 (1 = isothermal, "
                             f"{GAMMA_AIR} = adiabatic air)")

    @property
    def name(self):
        return "isothermal" if self.n == 1.0 else "polytropic"

    def pressure(self, p_s, v_s, v):
        return p_s * (v_s / v) ** self.n

    def bulk_modulus(self, p):
        return self.n * p

    def work(self, p_s, v_s, v_t):
        if self.n == 1.0:
            return p_s * v_s * np.log(v_t / v_s)
        return p_s * v_s * (1.0 - (v_s / v_t) ** (self.n - 1.0)) / (self.n - 1.0)


@dataclass(frozen=True)
class RealGasIsotherm:
    """Real gas along the isotherm T, with p(rho, T) from CoolProp's equation of state.

    With rho = m/V:  p = p(rho_s V_s / V) ;  K = rho (dp/drho)_T ;
    W = integral p dV = m integral_{rho_t}^{rho_s} p(rho)/rho^2 drho,  m = rho_s V_s.
    The isotherm is tabulated once from 0.05 to 30 bar (absolute) and interpolated by cubic
    splines; states outside that range raise SceneError.
    """

    fluid: str = "Air"
    temperature: float = T_REF
    p_range: tuple = (5e3, 3e6)
    _table: dict = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        from scipy.interpolate import CubicSpline

        try:
            from CoolProp.CoolProp import PropsSI
        except ImportError as err:  # pragma: no cover - CoolProp is a dependency
            raise SceneError(f"the real-gas model needs CoolProp ({err})") from None
        try:
            rho_lo, rho_hi = (PropsSI("D", "T", self.temperature, "P", p, self.fluid)
                              for p in self.p_range)
        except ValueError as err:
            raise SceneError(f"fluid '{self.fluid}' at T = {self.temperature} K: CoolProp "
                             f"says {err}; use e.g. 'Air' or 'CarbonDioxide'") from None
        # a gas compresses roughly in proportion: a liquid (or a path through saturation) not
        ratio = (rho_hi / rho_lo) / (self.p_range[1] / self.p_range[0])
        if not 0.5 < ratio < 2.0:
            raise SceneError(f"fluid '{self.fluid}' is not a gas between {self.p_range[0]:g} "
                             f"and {self.p_range[1]:g} Pa at T = {self.temperature} K; use e.g. "
                             "'Air' or 'CarbonDioxide'")
        rho = np.geomspace(rho_lo, rho_hi, 240)
        p = np.asarray(PropsSI("P", "T", self.temperature, "D", rho, self.fluid))
        p_of_rho = CubicSpline(rho, p)
        table = {"p_of_rho": p_of_rho, "dp_drho": p_of_rho.derivative(),
                 "rho_of_p": CubicSpline(p, rho),
                 "f": CubicSpline(rho, p / rho**2).antiderivative()}
        object.__setattr__(self, "_table", table)

    name = "real"

    def _rho(self, p):
        lo, hi = self.p_range
        if np.any((np.asarray(p) < lo) | (np.asarray(p) > hi)):
            raise SceneError(f"real gas: a pressure leaves the tabulated range "
                             f"[{lo:g}, {hi:g}] Pa absolute")
        return self._table["rho_of_p"](p)

    def pressure(self, p_s, v_s, v):
        return self._p_of_rho(self._rho(p_s) * v_s / v)

    def _p_of_rho(self, rho):
        spline = self._table["p_of_rho"]
        if np.any((np.asarray(rho) < spline.x[0]) | (np.asarray(rho) > spline.x[-1])):
            lo, hi = self.p_range
            raise SceneError(f"real gas: a state leaves the tabulated range "
                             f"[{lo:g}, {hi:g}] Pa absolute")
        return spline(rho)

    def bulk_modulus(self, p):
        rho = self._rho(p)
        return rho * self._table["dp_drho"](rho)

    def work(self, p_s, v_s, v_t):
        rho_s = self._rho(p_s)
        rho_t = rho_s * v_s / v_t
        f = self._table["f"]
        return rho_s * v_s * (f(rho_s) - f(rho_t))


def make_gas(kind="isothermal", n=None, fluid="Air", temperature=T_REF):
    """Build a gas model from its name: ``isothermal``, ``polytropic`` (index ``n``, default
    gamma = 1.4) or ``real`` (CoolProp ``fluid`` along the isotherm ``temperature`` [K])."""
    if kind == "isothermal":
        return IdealGas(1.0)
    if kind == "polytropic":
        return IdealGas(GAMMA_AIR if n is None else float(n))
    if kind == "real":
        return RealGasIsotherm(fluid, temperature)
    raise SceneError(f"unknown gas model '{kind}'; choose one of {', '.join(GAS_KINDS)}")
