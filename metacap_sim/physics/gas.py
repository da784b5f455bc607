"""Gas laws for a fixed mass of gas in a chamber: ideal polytropic and real-gas isothermal.

All pressures here are absolute [Pa], volumes [m^3]. A gas model answers three questions for a
fixed gas mass that starts at the state (p_s, V_s):

- ``pressure(p_s, V_s, V)``: the absolute pressure at volume V;
- ``bulk_modulus(p)``: K = -V (dp/dV) at fixed mass [Pa] (the gas stiffness);
- ``expansion_work(p_s, V_s, dV)``: the work W = integral_{V_s}^{V_s + dV} p dV  [J], taken
  from the volume change dV itself so that it keeps its precision however large V_s is
  (W = p_s dV + p_s V_s psi(dV/V_s), psi = O(x^2) evaluated by its series for small x).

CoolProp is imported only when a real-gas model is built (its import alone takes seconds).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .content import fixed_content_pressure
from ..errors import InputTypeError, SceneError
from ..inputs import as_instance, as_number, as_positive, show
from ..units import GAMMA_AIR, T_REF

GAS_KINDS = ("isothermal", "polytropic", "real")


@dataclass(frozen=True)
class IdealGas:
    """Ideal gas on the polytropic path p V^n = const (n = 1: Boyle, n = gamma: adiabatic).

    p = p_s (V_s/V)^n ;  K = n p ;  with x = dV/V_s:
    W = p_s V_s ln(1 + x)                           for n = 1,
    W = p_s V_s (1 - (1 + x)^(1-n)) / (n - 1)       for n > 1,
    both written W = p_s dV + p_s V_s psi(x), psi(x) = sum_{j>=2} a_j x^j with
    a_j = (-1)^(j+1) prod_{i=1}^{j-1} (n - 1 + i) / j!  (the series for |x| < 1e-2).
    """

    n: float = 1.0

    def __post_init__(self):
        n = as_number(self.n, "polytropic index n")
        if not (np.isfinite(n) and n >= 1.0):
            raise SceneError(f"polytropic index n = {n}: must be >= 1 (1 = isothermal, "
                             f"{GAMMA_AIR} = adiabatic air)")
        object.__setattr__(self, "n", n)

    @property
    def name(self):
        return "isothermal" if self.n == 1.0 else "polytropic"

    def pressure(self, p_s, v_s, v):
        """p = p_s (V_s / V)^n [Pa]
        (:func:`~metacap_sim.physics.content.fixed_content_pressure`)."""
        return fixed_content_pressure(p_s, v_s, v, self.n)

    def bulk_modulus(self, p):
        return self.n * p

    def expansion_work(self, p_s, v_s, dv):
        x = np.asarray(dv / v_s, dtype=float)
        return p_s * dv + p_s * v_s * _psi(x, self.n)


def _psi(x, n):
    """psi(x) = W/(p_s V_s) - x of the polytropic path (see :class:`IdealGas`), O(x^2)."""
    small = np.abs(x) < 1e-2
    term = -n * x**2 / 2  # a_2 x^2; then a_(j+1) = -a_j (n - 1 + j) / (j + 1)
    series = term
    for j in range(2, 9):
        term = -term * x * (n - 1 + j) / (j + 1)
        series = series + term
    safe = np.where(small, 0.0, x)
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = (np.log1p(safe) if n == 1.0
                  else -np.expm1((1.0 - n) * np.log1p(safe)) / (n - 1.0)) - safe
    return np.where(small, series, closed)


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

        as_instance(self.fluid, str, "fluid")
        object.__setattr__(self, "temperature", as_positive(self.temperature, "temperature", "K"))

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

    def expansion_work(self, p_s, v_s, dv):
        """W = m (f(rho_s) - f(rho_t)), f the antiderivative of p/rho^2; for |dV/V_s| < 1e-4
        the second-order form p_s dV - K dV^2 / (2 V_s), free of the cancellation."""
        x = np.asarray(dv / v_s, dtype=float)
        rho_s = self._rho(p_s)
        f = self._table["f"]
        exact = rho_s * v_s * (f(rho_s) - f(rho_s / (1.0 + np.where(np.abs(x) < 1e-4, 0.0, x))))
        second_order = p_s * dv - self.bulk_modulus(p_s) * dv * x / 2
        return np.where(np.abs(x) < 1e-4, second_order, exact)


def make_gas(kind="isothermal", n=None, fluid="Air", temperature=T_REF):
    """Build a gas model from its name: ``isothermal``, ``polytropic`` (index ``n``, default
    gamma = 1.4) or ``real`` (CoolProp ``fluid`` along the isotherm ``temperature`` [K]).
    A wrong type raises InputTypeError, an impossible value SceneError, naming the argument."""
    if not (isinstance(kind, str) and kind in GAS_KINDS):
        raise SceneError(f"unknown gas model {show(kind)}; choose one of {', '.join(GAS_KINDS)}")
    if kind == "isothermal":
        return IdealGas(1.0)
    if kind == "polytropic":
        return IdealGas(GAMMA_AIR if n is None else n)
    return RealGasIsotherm(fluid, temperature)


def as_gas(obj, where):
    """A gas model of this module, or the one of that name (``isothermal``, ``polytropic``,
    ``real``: :func:`make_gas`); InputTypeError naming ``where`` otherwise."""
    if isinstance(obj, (IdealGas, RealGasIsotherm)):
        return obj
    if isinstance(obj, str):
        return make_gas(obj)
    raise InputTypeError(f"{where} = {show(obj)}: expected a gas model (IdealGas, "
                         f"RealGasIsotherm) or its name, got {type(obj).__name__}")
