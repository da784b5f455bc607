"""Flow devices: stateless laws giving a mass flow [kg/s] from the pressures around them.

ISO 6358 orifice (DESIGN.md section 1), absolute pressures p1 > p2, r = p2/p1:

    q_m = C p1 rho0 sqrt(T0/T1)                                   r <= b   (choked)
    q_m = C p1 rho0 sqrt(T0/T1) (1 - ((r - b)/(1 - b))^2)^m       b < r <= 1

with the sonic conductance C [m^3/(s Pa)] (1 dm^3/(s bar) = 1e-8 m^3/(s Pa)), the critical
pressure ratio b [-], the subsonic index m (0.5 in the 1989 standard, the default), the ISO 8778
reference rho0 = 1.185 kg/m^3, T0 = 293.15 K. Flow reverses with the pressure difference.

For m = 0.5 the law has an infinite slope dq/dp at r -> 1, which stalls implicit solvers as a
chamber empties to ambient. ``laminar_ratio`` (default 0.999) replaces the law above that
ratio by the straight line through its value at r = laminar_ratio and zero at r = 1
(continuous, finite slope; below 0.1 % of pressure difference, where real orifices are laminar
anyway). Pass ``laminar_ratio=None`` to use the pure standard law.

The functions work on floats, NumPy arrays and JAX arrays (inside ``jax.jit`` too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jax import is_jax_array
from .errors import SceneError
from .units import GAMMA_AIR, R_AIR, RHO_ISO8778, T_REF


def _xp(*values):
    if any(is_jax_array(v) for v in values):
        from ._jax import jax_numpy

        return jax_numpy()
    return np


@dataclass(frozen=True)
class Orifice:
    """ISO 6358 flow device with sonic conductance ``c`` [m^3/(s Pa)], critical ratio ``b``,
    subsonic index ``m`` and the laminar blend ratio (None: off)."""

    c: float
    b: float = 0.5
    m: float = 0.5
    laminar_ratio: float | None = 0.999

    def __post_init__(self):
        if not (math.isfinite(self.c) and self.c > 0):
            raise SceneError(f"orifice conductance C = {self.c}: must be > 0 m^3/(s Pa) "
                             "(1 dm3/(s*bar) = 1e-8)")
        if not (0.0 <= self.b < 1.0):
            raise SceneError(f"orifice critical ratio b = {self.b}: must be in [0, 1)")
        if not (0.0 < self.m <= 1.0):
            raise SceneError(f"orifice subsonic index m = {self.m}: must be in (0, 1]")
        if self.laminar_ratio is not None and not (self.b < self.laminar_ratio < 1.0):
            raise SceneError(f"laminar_ratio = {self.laminar_ratio}: must be in (b, 1) or None")

    @classmethod
    def from_aperture(cls, diameter, cd=0.7, gas_constant=R_AIR, gamma=GAMMA_AIR, **kw):
        """Orifice of a round aperture of ``diameter`` [m] and discharge coefficient ``cd``.

        A choked ideal nozzle of area A = cd pi d^2 / 4 passes
        q_m = A p1 psi / sqrt(R T1),  psi = sqrt(gamma) (2/(gamma+1))^((gamma+1)/(2(gamma-1))),
        so C = A psi / (rho0 sqrt(R T0)), with b = (2/(gamma+1))^(gamma/(gamma-1)) (0.528 for
        air) unless given.
        """
        if not (math.isfinite(diameter) and diameter > 0):
            raise SceneError(f"aperture diameter {diameter} m: must be > 0")
        if not (0.0 < cd <= 1.0):
            raise SceneError(f"discharge coefficient cd = {cd}: must be in (0, 1]")
        area = cd * math.pi * diameter**2 / 4.0
        psi = math.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))
        c = area * psi / (RHO_ISO8778 * math.sqrt(gas_constant * T_REF))
        kw.setdefault("b", (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0)))
        return cls(c=c, **kw)

    def mass_flow(self, p_up, p_down, temperature=T_REF):
        """Mass flow [kg/s] from the side at ``p_up`` to the side at ``p_down`` (absolute Pa;
        negative when p_down > p_up), upstream temperature [K]."""
        return iso6358_mass_flow(p_up, p_down, self.c, self.b, self.m, temperature,
                                 self.laminar_ratio)


def _subsonic_factor(xp, r, b, m):
    x = xp.clip((r - b) / (1.0 - b), 0.0, 1.0)
    return xp.where(r <= b, 1.0, (xp.maximum(1.0 - x * x, 0.0)) ** m)


def iso6358_mass_flow(p_up, p_down, c, b=0.5, m=0.5, temperature=T_REF, laminar_ratio=0.999):
    """ISO 6358 mass flow [kg/s] (see the module docstring), signed, in either direction."""
    xp = _xp(p_up, p_down, c, b, m, temperature)
    hi = xp.maximum(p_up, p_down)
    lo = xp.minimum(p_up, p_down)
    r = lo / hi
    phi = _subsonic_factor(xp, r, b, m)
    if laminar_ratio is not None:
        phi_l = _subsonic_factor(xp, xp.asarray(laminar_ratio), b, m)
        phi = xp.where(r > laminar_ratio, phi_l * (1.0 - r) / (1.0 - laminar_ratio), phi)
    q = c * hi * RHO_ISO8778 * xp.sqrt(T_REF / temperature) * phi
    return xp.where(p_up >= p_down, q, -q)
