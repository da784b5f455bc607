"""Flow devices: stateless laws giving a mass flow [kg/s] from the pressures around them.

ISO 6358 orifice (DESIGN.md section 1), absolute pressures p1 > p2, r = p2/p1:

    q_m = C p1 rho0 sqrt(T0/T1)                                   r <= b   (choked)
    q_m = C p1 rho0 sqrt(T0/T1) (1 - ((r - b)/(1 - b))^2)^m       b < r <= 1

with the sonic conductance C [m^3/(s Pa)] (1 dm^3/(s bar) = 1e-8 m^3/(s Pa)), the critical
pressure ratio b [-], the subsonic index m (0.5 in the 1989 standard, the default), the ISO 8778
reference rho0 = 1.185 kg/m^3, T0 = 293.15 K. Flow reverses with the pressure difference.

Zero flow. For m < 1 the law has an infinite slope dq/dp at r -> 1: two volumes joined by it
reach equal pressures in a finite time, and then no solver can hold them there (explicit steps
chatter across r = 1 with step sizes ~ sqrt(atol); Newton has no finite Jacobian), so a run
fails soon after the pressures meet. Two formulations, both continuous and monotone:

- ``laminar_ratio`` (default 0.999) replaces the law above that ratio by the straight line
  through its value at r = laminar_ratio and zero at r = 1 (finite slope; below 0.1 % of
  pressure difference, where real orifices are laminar anyway). The pressures then meet
  exponentially, with the time constant of that line's conductance.
- ``laminar_ratio=None`` keeps the standard law exactly for 1 - r >= 2 eps, eps = 5e-7
  (``ZERO_FLOW_BAND``), and lands it at zero flow at 1 - r = eps: between the two it is the
  law at 1 - r' = 2 (1 - r - eps), and q = 0 for 1 - r <= eps. The pressures meet in finite
  time as the standard law says and then stay within 2 eps p = 1e-6 p of each other (0.1 Pa
  at 1 bar): a state inside the band has no flow to push it out, so no solver chatters
  there, and one beyond 2 eps is pushed back by the full law.

Gases other than air (``edge_flow`` of the devices, with the GasProperties of
:mod:`metacap_sim.physics.species` on each side): C is an air figure. An ideal nozzle chokes at
q_m = A p1 psi(gamma) / sqrt(R T1), psi(gamma) = sqrt(gamma) (2/(gamma+1))^((gamma+1)/(2(gamma-1))),
so another gas passes the air law times

    gas_factor(R, gamma) = sqrt(R_air / R) psi(gamma) / psi(gamma_air)     (1 for air)

with b and m kept as given. Edge devices (Orifice, Tube, CheckValve) give the signed mass flow
from node a to node b; the flow takes the gas of the side it leaves.

The functions work on floats, NumPy arrays and JAX arrays (inside ``jax.jit`` too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._jax import is_jax_array
from ..errors import InputTypeError, SceneError
from ..inputs import as_number, show
from .species import GasProperties, pure, species_index
from ..units import GAMMA_AIR, R_AIR, RHO_ISO8778, T_REF
from .waveform import TableWaveform, Waveform


ZERO_FLOW_BAND = 5e-7  # eps of the pure ISO 6358 law (laminar_ratio=None): q = 0 for 1 - r <= eps


def _xp(*values):
    if any(is_jax_array(v) for v in values):
        from .._jax import jax_numpy

        return jax_numpy()
    return np


@dataclass(frozen=True)
class Orifice:
    """ISO 6358 flow device with sonic conductance ``conductance`` C [m^3/(s Pa)], critical
    ratio ``b``, subsonic index ``m`` and the laminar blend ratio (None: the standard law
    with its landing at zero flow; see the module docstring). The field names
    are the scene file's keys (``[components.<name>] conductance = ...``)."""

    conductance: float
    b: float = 0.5
    m: float = 0.5
    laminar_ratio: float | None = 0.999

    def __post_init__(self):
        _check_iso6358(self, "orifice", "laminar_ratio")

    @classmethod
    def from_aperture(cls, diameter, cd=0.7, gas_constant=R_AIR, gamma=GAMMA_AIR, **kw):
        """Orifice of a round aperture of ``diameter`` [m] and discharge coefficient ``cd``.

        A choked ideal nozzle of area A = cd pi d^2 / 4 passes
        q_m = A p1 psi / sqrt(R T1),  psi = sqrt(gamma) (2/(gamma+1))^((gamma+1)/(2(gamma-1))),
        so C = A psi / (rho0 sqrt(R T0)), with b = (2/(gamma+1))^(gamma/(gamma-1)) (0.528 for
        air) unless given.
        """
        diameter = as_number(diameter, "aperture diameter", "m")
        cd = as_number(cd, "discharge coefficient cd")
        if not (math.isfinite(diameter) and diameter > 0):
            raise SceneError(f"aperture diameter {diameter} m: must be > 0")
        if not (0.0 < cd <= 1.0):
            raise SceneError(f"discharge coefficient cd = {cd}: must be in (0, 1]")
        area = cd * math.pi * diameter**2 / 4.0
        psi = math.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))
        c = area * psi / (RHO_ISO8778 * math.sqrt(gas_constant * T_REF))
        kw.setdefault("b", (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0)))
        return cls(conductance=c, **kw)

    def mass_flow(self, p_up, p_down, temperature=T_REF, temperature_down=None):
        """Mass flow [kg/s] from the side at ``p_up`` to the side at ``p_down`` (absolute Pa;
        negative when p_down > p_up). ``temperature`` [K] is the gas's on the ``p_up`` side,
        ``temperature_down`` on the other (None: the same); the flow takes the temperature of
        the side it leaves, T1 of the ISO 6358 law, in either direction."""
        if temperature_down is not None:
            temperature = _xp(p_up, p_down, temperature).where(p_up >= p_down, temperature,
                                                               temperature_down)
        return iso6358_mass_flow(p_up, p_down, self.conductance, self.b, self.m, temperature,
                                 self.laminar_ratio)

    def edge_flow(self, p_a, p_b, gas_a, gas_b):
        """Signed mass flow [kg/s] from node a to node b (absolute Pa; GasProperties of each
        side): q = gas_factor(R1, gamma1) q_ISO6358(p_a, p_b; T1), with T1, R1, gamma1 those of
        the side the flow leaves. Equals :meth:`mass_flow` for air."""
        xp = _xp(p_a, p_b, *gas_a, *gas_b)
        up = _upstream(xp, p_a >= p_b, gas_a, gas_b)
        q = iso6358_mass_flow(p_a, p_b, self.conductance, self.b, self.m, up.temperature,
                              self.laminar_ratio)
        return q * gas_factor(up.gas_constant, up.gamma)


def _upstream(xp, forward, gas_a, gas_b):
    """GasProperties of side a where ``forward``, else of side b."""
    return GasProperties(*(xp.where(forward, a, b) for a, b in zip(gas_a, gas_b)))


def _psi(xp, gamma):
    return xp.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))


def gas_factor(gas_constant, gamma):
    """Factor [-] on an ISO 6358 air flow for a gas of R [J/(kg K)] and gamma [-]:
    sqrt(R_air / R) psi(gamma) / psi(gamma_air) (module docstring); 1 for air."""
    xp = _xp(gas_constant, gamma)
    return xp.sqrt(R_AIR / gas_constant) * _psi(xp, gamma) / _psi(np, GAMMA_AIR)


def _subsonic_factor(xp, r, b, m):
    x = xp.clip((r - b) / (1.0 - b), 0.0, 1.0)
    return xp.where(r <= b, 1.0, (xp.maximum(1.0 - x * x, 0.0)) ** m)


def iso6358_mass_flow(p_up, p_down, c, b=0.5, m=0.5, temperature=T_REF, laminar_ratio=0.999):
    """ISO 6358 mass flow [kg/s] (see the module docstring), signed, in either direction."""
    xp = _xp(p_up, p_down, c, b, m, temperature)
    forward = p_up >= p_down
    # upstream and downstream by one predicate (not max/min, whose tie at equal pressures
    # splits the gradient and gives a zero slope there)
    hi = xp.where(forward, p_up, p_down)
    lo = xp.where(forward, p_down, p_up)
    r = lo / hi
    if laminar_ratio is None:  # the landing band of the module docstring
        u = 1.0 - r
        band = u <= ZERO_FLOW_BAND
        landing = 1.0 - 2.0 * (u - ZERO_FLOW_BAND)
        # states in the band read the law at r = 0 (no NaN of the singular slope at r = 1
        # reaches a gradient through the branch not taken)
        r_law = xp.where(band, 0.0, xp.where(u >= 2.0 * ZERO_FLOW_BAND, r, landing))
        phi = xp.where(band, 0.0, _subsonic_factor(xp, r_law, b, m))
    else:
        # the standard law only up to laminar_ratio, so that its infinite slope at r = 1
        # cannot leak a NaN into the gradient through the unselected branch
        phi = _subsonic_factor(xp, xp.minimum(r, laminar_ratio), b, m)
        phi_l = _subsonic_factor(xp, xp.asarray(laminar_ratio), b, m)
        phi = xp.where(r > laminar_ratio, phi_l * (1.0 - r) / (1.0 - laminar_ratio), phi)
    q = c * hi * RHO_ISO8778 * xp.sqrt(T_REF / temperature) * phi
    return xp.where(forward, q, -q)


TUBE_BALANCES = ("fanno", "friction")
RE_LAMINAR = 2300.0  # Poiseuille friction up to here
RE_TURBULENT = 4000.0  # Blasius friction from here
RE_BLASIUS_MAX = 1e5  # the top of Blasius' range (Tube.validity)
BLASIUS = 0.3164  # f = 0.3164 Re^(-1/4)
ACCELERATION_SHARE = 0.01  # Tube.validity of "friction": largest ln(p1/p2) / (f L/(2D))
_F_LAMINAR = 64.0 / RE_LAMINAR
_SLOPE_TRANSITION = (math.log(BLASIUS * RE_TURBULENT**-0.25 / _F_LAMINAR)
                     / math.log(RE_TURBULENT / RE_LAMINAR))
# the pieces of the friction law as ln f = ln f0 + sigma ln Re: (ln f0, sigma) of Poiseuille,
# the transition and Blasius
_FRICTION_PIECES = ((math.log(64.0), -1.0),
                    (math.log(_F_LAMINAR) - _SLOPE_TRANSITION * math.log(RE_LAMINAR),
                     _SLOPE_TRANSITION),
                    (math.log(BLASIUS), -0.25))
_NEWTON_STEPS = 3  # Tube's clipped Newton steps on ln G before its last (tests hold the root)


def darcy_friction(reynolds):
    """Darcy friction factor f [-] of a smooth round tube at the Reynolds number Re [-], and
    its log slope sigma = d ln f / d ln Re [-]: Poiseuille f = 64/Re up to Re = 2300,
    Blasius f = 0.3164 Re^(-1/4) from Re = 4000, and between them the straight line in
    log-log from 64/2300 = 0.0278 to 0.0398 (sigma = 0.646: the friction rises through the
    intermittent range, as measured transitions do). Returns (f, sigma)."""
    xp = _xp(reynolds)
    laminar, turbulent = reynolds <= RE_LAMINAR, reynolds >= RE_TURBULENT
    f = xp.where(laminar, 64.0 / xp.maximum(reynolds, 1e-300),
                 xp.where(turbulent, BLASIUS * xp.maximum(reynolds, RE_TURBULENT) ** -0.25,
                          _F_LAMINAR * (xp.clip(reynolds, RE_LAMINAR, RE_TURBULENT)
                                        / RE_LAMINAR) ** _SLOPE_TRANSITION))
    return f, xp.where(laminar, -1.0, xp.where(turbulent, -0.25, _SLOPE_TRANSITION))


def _log_friction(ln_reynolds, xp):
    """:func:`darcy_friction` in logarithms: (ln f, sigma) at ln Re, ln f = ln f0 + sigma ln Re
    on each piece (ln f0 = ln 64, sigma = -1 up to Re 2300; ln 0.3164, -1/4 from 4000; the
    log-linear join between), so that a Newton step on ln G needs no power."""
    laminar = ln_reynolds <= math.log(RE_LAMINAR)
    turbulent = ln_reynolds >= math.log(RE_TURBULENT)
    (f_lam, s_lam), (f_mid, s_mid), (f_turb, s_turb) = _FRICTION_PIECES
    sigma = xp.where(laminar, s_lam, xp.where(turbulent, s_turb, s_mid))
    return xp.where(laminar, f_lam, xp.where(turbulent, f_turb, f_mid)) + sigma * ln_reynolds, \
        sigma


@dataclass(frozen=True)
class Tube:
    """A round tube of ``length`` L [m] and inner ``diameter`` D [m] between two volumes:
    isothermal compressible flow of the upstream gas (T, R, mu), smooth wall, mass flux
    G = 4 q / (pi D^2) [kg/(m^2 s)], Re = G D / mu, isothermal sound speed a = sqrt(R T).

    Momentum along the tube at constant G (rho = p / (R T), u = G / rho):
        dp/dx + G du/dx = -f G^2 / (2 D rho)
    so that dp/dx = -(f G^2 R T / (2 D p)) / (1 - (G a / p)^2); from p1 at the inlet to p2 at
    the exit this integrates to the isothermal Fanno balance (``balance = "fanno"``):

        (p1^2 - p2^2) / (2 R T) = G^2 (f L / (2 D) + ln(p1 / p2))

    with the Darcy friction factor f(Re) of :func:`darcy_friction` (Poiseuille up to
    Re 2300, Blasius from 4000, log-linear between). Laminar flow, f = 64/Re, gives the
    quadratic G/k + G^2 ln(p1/p2) = s, s = (p1^2 - p2^2)/(2 R T), k = D^2/(32 mu L):
        G = 2 k s / (1 + sqrt(1 + 4 k^2 s ln(p1/p2)))
    which is exact Poiseuille, q = pi D^4 (p1^2 - p2^2) / (256 mu L R T) [kg/s], where the
    acceleration term ln(p1/p2) is small against f L/(2D). Above Re 2300 the balance is
    solved by four Newton steps on ln G (its residual rises with slope >= 1 in ln G) from a
    closed-form start (:meth:`_start`: the friction-only balance is linear in ln G on each
    piece of f), with implicit-function derivatives under JAX; without the acceleration term
    the start is the root.

    Choking: dp/dx is singular where the speed reaches a (G a = p), so the exit pressure is
    p_e = max(p2, G a): below p2* = G a the flow is held at the choked value, where the
    balance with p2 = p_e = G a reads f L / D = (1 - M1^2)/M1^2 + ln M1^2, M1 = G a / p1
    (isothermal Fanno). q is continuous and, since dG/dp2 = 0 there, smooth at the onset.

    ``balance = "friction"`` drops ln(p1/p2) (the long-tube law, valid while
    f L/(2D) >> ln(p1/p2); no choked limit). The inlet's dynamic head (an entrance loss of
    order G^2/(2 rho)) is not modelled. :meth:`validity` reports where a run leaves the law.
    """

    length: float
    diameter: float
    balance: str = "fanno"

    def __post_init__(self):
        _check(self, "length", "tube length", lambda v: v > 0, "must be > 0 m")
        _check(self, "diameter", "tube diameter", lambda v: v > 0, "must be > 0 m")
        if self.balance not in TUBE_BALANCES:
            raise SceneError(f"tube balance = {show(self.balance)}: choose 'fanno' (with the "
                             "acceleration term) or 'friction'")

    def edge_flow(self, p_a, p_b, gas_a, gas_b):
        """Signed mass flow [kg/s] from node a to node b (absolute Pa; GasProperties of each
        side, the upstream one used) by the law of the class docstring."""
        xp = _xp(p_a, p_b, *gas_a, *gas_b, self.length, self.diameter)
        forward = p_a >= p_b
        up = _upstream(xp, forward, gas_a, gas_b)
        hi, lo = xp.where(forward, p_a, p_b), xp.where(forward, p_b, p_a)
        q = self.mass_flux(hi, lo, up.gas_constant * up.temperature, up.viscosity) \
            * (np.pi * self.diameter**2 / 4.0)
        return xp.where(forward, q, -q)

    def mass_flux(self, p1, p2, rt, viscosity):
        """Mass flux G [kg/(m^2 s)] >= 0 from the inlet at ``p1`` to the exit side at ``p2``
        (absolute Pa, p1 >= p2 > 0) of a gas of R T = ``rt`` [J/kg] and ``viscosity`` [Pa s],
        by the class docstring's balance."""
        xp = _xp(p1, p2, rt, viscosity, self.length, self.diameter)
        d, mu = self.diameter, viscosity
        fanno = self.balance == "fanno"
        k = d * d / (32.0 * mu * self.length)
        g_lam = self._laminar(xp, p1, p2, rt, k, fanno)
        laminar = g_lam * d / mu <= RE_LAMINAR
        if fanno:
            laminar = laminar & (g_lam * xp.sqrt(rt) <= p2)
        if xp is np and np.all(laminar):
            return g_lam
        # the other states by Newton; laminar ones solve a stand-in (p1 = 2 p2), so no NaN
        # of theirs reaches a gradient through the branch not taken
        hi = xp.where(laminar, 2.0 * p2, p1)
        x = self._start(xp, hi, p2, rt, mu, fanno)
        if fanno:  # (the friction balance's start is its root)
            for _ in range(_NEWTON_STEPS):
                r, slope = self._residual(xp, x, hi, p2, rt, mu, fanno)
                x = x - xp.clip(r / slope, -1.0, 1.0)
            if xp is not np:  # the last step also gives the implicit-function derivative,
                # x* - r(x*)/r'(x*) with r' held
                from .._jax import jax_module

                lax = jax_module().lax
                x = lax.stop_gradient(x)
            r, slope = self._residual(xp, x, hi, p2, rt, mu, fanno)
            x = x - r / (slope if xp is np else lax.stop_gradient(slope))
        return xp.where(laminar, g_lam, xp.exp(x))

    def _laminar(self, xp, p1, p2, rt, k, fanno):
        """G [kg/(m^2 s)] of Poiseuille friction with (``fanno``) or without the acceleration
        term: the root 2 k s / (1 + sqrt(1 + 4 k^2 s ln(p1/p2))) of G/k + G^2 ln(p1/p2) = s."""
        s = (p1 - p2) * (p1 + p2) / (2.0 * rt)
        if not fanno:
            return k * s
        return 2.0 * k * s / (1.0 + xp.sqrt(1.0 + 4.0 * k * k * s * xp.log(p1 / p2)))

    def _start(self, xp, p1, p2, rt, mu, fanno):
        """x = ln G [ln(kg/(m^2 s))] to start the Newton steps from (p1 > p2). Without the
        acceleration term the balance G^2 f L/(2D) = s, s = (p1^2 - p2^2)/(2 R T), is linear
        in x on each piece of f (ln f = ln f0 + sigma ln Re):
            x_F = (ln s - ln(f0 L/(2D)) - sigma ln(D/mu)) / (2 + sigma)
        on the piece whose joins bracket the root (the residual rises with x), its exact root.
        With it (``fanno``), the friction held at s / G_F^2: G_u^2 (s / G_F^2 + ln(p1/p2)) = s;
        and where p2 lies below the choked exit pressure G_c a (a = sqrt(R T), where G_u
        peaks), the choked root of (1 - M1^2)/M1^2 + ln M1^2 = K = f L/D, M1 = G_c a / p1:
        in v = -ln M1^2 it reads e^v - 1 - v = K, from v = ln(1 + K + sqrt(2 K)) (7 % at
        worst) with K at G_F, and one Newton step with K at that G_c."""
        ln_s = xp.log((p1 - p2) * (p1 + p2) / (2.0 * rt))
        ln_d_mu = xp.log(self.diameter / mu)
        ln_c = xp.log(self.length / (2.0 * self.diameter))
        roots = [(ln_s - ln_c - ln_f0 - sigma * ln_d_mu) / (2.0 + sigma)
                 for ln_f0, sigma in _FRICTION_PIECES]
        # the root is below a join (Re 2300, 4000) where the friction balance's residual
        # 2 x + ln(c f) - ln s is >= 0 there
        below = [2.0 * (math.log(re) - ln_d_mu) + ln_c + _log_friction(math.log(re), np)[0]
                 >= ln_s for re in (RE_LAMINAR, RE_TURBULENT)]
        x = xp.where(below[0], roots[0], xp.where(below[1], roots[1], roots[2]))
        if not fanno:
            return x
        ln_sound = 0.5 * xp.log(rt)
        ln_p1_a = xp.log(p1) - ln_sound
        friction = xp.exp(ln_s - 2.0 * x)  # f L/(2D) at G_F
        x_u = 0.5 * (ln_s - xp.log(friction + xp.log(p1 / p2)))
        # the choked root in v = -ln M1^2: e^v - 1 - v = K, v ~ ln(1 + K + sqrt(2 K))
        v = xp.log1p(2.0 * friction + xp.sqrt(4.0 * friction))
        k = 2.0 * xp.exp(_log_friction(ln_p1_a - 0.5 * v + ln_d_mu, xp)[0] + ln_c)
        v = v - (xp.expm1(v) - v - k) / xp.expm1(v)
        x_c = ln_p1_a - 0.5 * v
        x = xp.where(x_c + ln_sound > xp.log(p2), x_c, x_u)
        return xp.minimum(x, math.log(0.999) + ln_p1_a)

    def _residual(self, xp, x, p1, p2, rt, mu, fanno):
        """(r, dr/dx) of the balance in x = ln G: r = ln(G^2 (f L/(2D) + ln(p1/p_e)))
        - ln((p1^2 - p_e^2)/(2 R T)), exit pressure p_e = max(p2, G a) (``fanno``) or p2."""
        ln_f, sigma = _log_friction(x + xp.log(self.diameter / mu), xp)
        cf = xp.exp(ln_f) * (self.length / (2.0 * self.diameter))
        if fanno:
            sound = xp.sqrt(rt)
            sonic = xp.exp(x) * sound
            choked = sonic > p2
            p_e = xp.where(choked, sonic, p2)
            accel = xp.where(choked, xp.log(p1 / sound) - x, xp.log(p1 / p2))
            accel_slope = xp.where(choked, -1.0, 0.0)
        else:
            choked, p_e, accel, accel_slope = False, p2, 0.0, 0.0
        gap = (p1 - p_e) * (p1 + p_e)
        r = 2.0 * x + xp.log(cf + accel) - xp.log(gap / (2.0 * rt))
        slope = (2.0 + (cf * sigma + accel_slope) / (cf + accel)
                 + xp.where(choked, 2.0 * p_e * p_e / gap, 0.0))
        return r, slope

    def reynolds(self, p_a, p_b, gas_a, gas_b):
        """Reynolds number Re = 4 |q| / (pi D mu) [-] of the flow, mu of the upstream side."""
        xp = _xp(p_a, p_b, *gas_a, *gas_b, self.length, self.diameter)
        mu = _upstream(xp, p_a >= p_b, gas_a, gas_b).viscosity
        return 4.0 * xp.abs(self.edge_flow(p_a, p_b, gas_a, gas_b)) / (np.pi * self.diameter
                                                                        * mu)

    def validity(self, t, p_a, p_b, q, gas_a, gas_b, name="tube"):
        """The first state of a run outside this law's validity, or None. ``t`` [s], the
        absolute pressures ``p_a``, ``p_b`` [Pa] of the tube's two ends and its signed mass
        flow ``q`` [kg/s] (a to b) are arrays over the run's saved points; ``gas_a``,
        ``gas_b`` GasProperties of the two sides (scalars or arrays like ``t``). A state is
        outside when

        - the exit speed reaches the isothermal sound speed, G R T / p_e >= sqrt(R T): the
          exit is choked, where real flow is no longer isothermal;
        - Re > 1e5, above Blasius' range;
        - (``balance = "friction"``) ln(p1/p2) > 0.01 f L/(2D): the acceleration term the
          long-tube law drops changes the flow by more than about 1 %.

        Returns (t_s, reason): the earliest such time and a one-line reason that names the
        tube ``name``, the condition and the state (NumPy; the engine turns it into a
        warning)."""
        t, p_a, p_b, q = (np.atleast_1d(np.asarray(v, float)) for v in (t, p_a, p_b, q))
        forward = q >= 0
        up = _upstream(np, forward, GasProperties(*(np.asarray(v, float) for v in gas_a)),
                       GasProperties(*(np.asarray(v, float) for v in gas_b)))
        p1, p2 = np.where(forward, p_a, p_b), np.where(forward, p_b, p_a)
        g = np.abs(q) / (np.pi * self.diameter**2 / 4.0)
        rt = up.gas_constant * up.temperature
        re = g * self.diameter / up.viscosity
        mach = g * np.sqrt(rt) / p2
        if self.balance == "fanno":
            mach = np.minimum(mach, 1.0)  # the exit at the sonic pressure once choked
        cf = darcy_friction(re)[0] * self.length / (2.0 * self.diameter)
        share = np.log(p1 / p2) / cf
        limit = ("choked exit" if self.balance == "fanno" else
                 "the long-tube law has no choked limit: use balance 'fanno'")
        checks = [(mach >= 1.0 - 1e-9, lambda i: f"the exit speed G R T / p reaches the "
                   f"isothermal sound speed sqrt(R T) ({limit}; p1 = {p1[i]:.6g} Pa, "
                   f"p2 = {p2[i]:.6g} Pa, G sqrt(R T) = {g[i] * np.sqrt(rt[i]):.6g} Pa)"),
                  (re > RE_BLASIUS_MAX, lambda i: f"Re = {re[i]:.3g} beyond Blasius' range "
                   f"(Re <= {RE_BLASIUS_MAX:.0e})")]
        if self.balance == "friction":
            checks.append((share > ACCELERATION_SHARE, lambda i: f"ln(p1/p2) = "
                           f"{np.log(p1[i] / p2[i]):.3g} against f L/(2D) = {cf[i]:.3g}: the "
                           "long-tube law needs f L/(2D) >> ln(p1/p2) (use balance 'fanno')"))
        first = None
        for bad, why in checks:
            hits = np.flatnonzero(bad)
            if hits.size and (first is None or t[hits[0]] < t[first[0]]):
                first = (hits[0], why)
        if first is None:
            return None
        i, why = first
        return float(t[i]), f"tube '{name}' leaves its law at t = {t[i]:.6g} s: {why(i)}"


@dataclass(frozen=True)
class CheckValve:
    """A check valve: flow only from node a to node b, through an ISO 6358 conductance
    ``conductance`` (``b``, ``m``, ``laminar_ratio`` as for :class:`Orifice`) once the
    pressure difference exceeds the ``cracking_pressure`` P_c [Pa]:

        q = gas_factor(R_a, gamma_a) q_ISO6358(p_a - P_c, p_b; T_a)   for p_a - P_c > p_b
        q = 0                                                        otherwise

    continuous at cracking (the ISO law is zero at equal pressures).
    """

    cracking_pressure: float
    conductance: float
    b: float = 0.5
    m: float = 0.5
    laminar_ratio: float | None = 0.999

    def __post_init__(self):
        _check(self, "cracking_pressure", "check valve cracking_pressure", lambda v: v >= 0,
               "must be >= 0 Pa")
        _check_iso6358(self, "check valve", "check valve laminar_ratio")

    def edge_flow(self, p_a, p_b, gas_a, gas_b):
        """Mass flow [kg/s] from node a to node b (absolute Pa), >= 0; see the class."""
        xp = _xp(p_a, p_b, *gas_a, self.cracking_pressure)
        p_up = xp.maximum(p_a - self.cracking_pressure, p_b)
        q = iso6358_mass_flow(p_up, p_b, self.conductance, self.b, self.m, gas_a.temperature,
                              self.laminar_ratio)
        return q * gas_factor(gas_a.gas_constant, gas_a.gamma)


# --------------------------------------------------------------------------- sources
#
# A source feeds a chamber. Its law ``mass_flow(p, temperature, delivered, p0)`` gives the mass
# flow q [kg/s] into the chamber from the chamber's absolute pressure p [Pa], the chamber
# temperature T [K] (for flow reversing through an orifice), the mass it has delivered so far
# [kg] (for sources of finite content) and the network's ambient p0 [Pa] (a source holds no
# ambient of its own: set pressures and pump curves are gauge, over that p0). Numbers
# may be floats or JAX values (so a sweep can vmap over them); checks skip traced values.
# ``temperature`` is the temperature of the gas the source delivers (used by the energy
# equation), ``gas_constant`` its R [J/(kg K)] (None: that of ``species``, one of
# species.SPECIES). ``waveform`` (None, a Waveform or a TableWaveform) modulates the source in
# time: ``flow_at(t, p, temperature, delivered, p0)`` is ``mass_flow`` with the modulation applied
# (equal to it without a waveform); ``waveform.jump_times`` gives the solver its stops.


def _check(obj, key, name, ok, rule):
    """Coerce the field ``key`` of the frozen device ``obj`` to a float and check it is
    finite with ``ok(value)``, else SceneError ``name = value: rule`` (JAX values pass)."""
    value = getattr(obj, key)
    if is_jax_array(value):
        return
    value = as_number(value, name)
    object.__setattr__(obj, key, value)
    if not (math.isfinite(value) and ok(value)):
        raise SceneError(f"{name} = {value}: {rule}")


def _check_iso6358(obj, kind, laminar_name):
    """The checks of an ISO 6358 device's fields conductance > 0, 0 <= b < 1, 0 < m <= 1 and
    b < laminar_ratio < 1 (or None); messages name the device ``kind``."""
    _check(obj, "conductance", f"{kind} conductance", lambda v: v > 0,
           "must be > 0 m^3/(s Pa) (1 dm3/(s*bar) = 1e-8)")
    _check(obj, "b", f"{kind} critical ratio b", lambda v: 0.0 <= v < 1.0, "must be in [0, 1)")
    _check(obj, "m", f"{kind} subsonic index m", lambda v: 0.0 < v <= 1.0, "must be in (0, 1]")
    if obj.laminar_ratio is not None:
        _check(obj, "laminar_ratio", laminar_name, lambda v: obj.b < v < 1.0,
               "must be in (b, 1) or None")


def _check_gas(obj, kind, table_kinds=("factor",)):
    """The checks every source shares: species, delivery temperature and gas constant > 0,
    a waveform whose kind is one of ``table_kinds``."""
    species_index(obj.species, f"{kind} species")
    if obj.gas_constant is None:
        object.__setattr__(obj, "gas_constant", pure(obj.species).gas_constant)
    waveform = obj.waveform
    if waveform is not None and not isinstance(waveform, (Waveform, TableWaveform)):
        raise InputTypeError(f"{kind} waveform = {show(waveform)}: expected a Waveform or a "
                             f"TableWaveform, got {type(waveform).__name__}")
    if waveform is not None and waveform.kind not in table_kinds:
        raise SceneError(f"{kind} waveform: a table of {waveform.kind} cannot drive a {kind} "
                         f"(use a table of {' or '.join(table_kinds)})")
    _check(obj, "temperature", f"{kind} temperature", lambda v: v > 0, "must be > 0 K")
    _check(obj, "gas_constant", f"{kind} gas_constant", lambda v: v > 0,
           "must be > 0 J/(kg K)")


@dataclass(frozen=True)
class ConstantMassFlow:
    """Constant mass flow:  q = q_m  [kg/s], the field ``rate`` (the scene file's key)."""

    rate: float
    temperature: float = T_REF
    gas_constant: float | None = None
    waveform: object = None
    species: str = "air"

    def __post_init__(self):
        _check(self, "rate", "mass_flow rate", lambda v: True, "must be a finite number in kg/s")
        _check_gas(self, "mass flow", ("factor", "mass_flow"))

    @classmethod
    def from_standard_flow(cls, q_standard, **kw):
        """A constant standard volumetric flow Q_n [m^3/s] at the ISO 8778 reference:
        q = rho0 Q_n [kg/s], rho0 = 1.185 kg/m^3 (1 L/min = 1.975e-5 kg/s)."""
        q_standard = as_number(q_standard, "standard flow", "m^3/s")
        return cls(RHO_ISO8778 * q_standard, **kw)

    def mass_flow(self, p, temperature, delivered, p0):
        """q_m [kg/s], whatever the pressures."""
        return self.rate + 0.0 * p

    def flow_at(self, t, p, temperature, delivered, p0):
        """q_m w(t), or the table's mass flow at ``t`` [kg/s]."""
        if self.waveform is None:
            return self.mass_flow(p, temperature, delivered, p0)
        return _modulated(self.waveform, self.rate, t) + 0.0 * p


def _modulated(waveform, nominal, t):
    """``nominal`` (SI) at time ``t``: itself without a waveform, times a factor waveform, or
    the value of a table of the quantity itself."""
    if waveform is None:
        return nominal
    if waveform.kind == "factor":
        return nominal * waveform.value(t)
    return waveform.value(t)


@dataclass(frozen=True)
class Pump:
    """Pump with a linear pressure-flow curve between free flow and stall:

        q = rho0 Q_free max(0, 1 - (p - P0)/P_stall)   [kg/s]

    Q_free [m^3/s] is the free (standard, ISO 8778) flow at zero gauge pressure, P_stall [Pa]
    the gauge pressure at which the flow stops; the pump does not run backwards. P0 [Pa] is
    the ambient of the network it feeds (an argument of the flow, not a number of the pump).
    """

    free_flow: float
    stall_pressure: float
    temperature: float = T_REF
    gas_constant: float | None = None
    waveform: object = None
    species: str = "air"

    def __post_init__(self):
        _check(self, "free_flow", "pump free_flow", lambda v: v > 0, "must be > 0 m^3/s")
        _check(self, "stall_pressure", "pump stall_pressure", lambda v: v > 0, "must be > 0 Pa")
        _check_gas(self, "pump")

    def mass_flow(self, p, temperature, delivered, p0):
        """q [kg/s] into a chamber at absolute pressure ``p`` [Pa], ambient ``p0`` [Pa]."""
        xp = _xp(p, self.free_flow, self.stall_pressure)
        return RHO_ISO8778 * self.free_flow * xp.maximum(
            0.0, 1.0 - (p - p0) / self.stall_pressure)

    def flow_at(self, t, p, temperature, delivered, p0):
        """The pump's flow with its free flow scaled by the factor w(t) [kg/s]."""
        q = self.mass_flow(p, temperature, delivered, p0)
        return q if self.waveform is None else q * self.waveform.value(t)


@dataclass(frozen=True)
class RegulatedSupply:
    """Supply held at the gauge pressure P_set by a (relieving) regulator, feeding through an
    ISO 6358 inlet orifice:

        q = q_ISO6358(P0 + P_set, p; C, b, m, T_up)   [kg/s]

    with T_up the supply temperature for inflow and the chamber's for backflow (the relieving
    regulator takes gas back when the chamber is above the set pressure). Inflow of a gas
    other than air is scaled by :func:`gas_factor` (the conductance is an air figure). P0
    [Pa] is the ambient of the network it feeds (an argument, not a number of the supply).
    """

    pressure: float
    orifice: Orifice
    temperature: float = T_REF
    gas_constant: float | None = None
    waveform: object = None
    species: str = "air"

    def __post_init__(self):
        if not isinstance(self.orifice, Orifice):
            raise InputTypeError(f"supply orifice = {show(self.orifice)}: expected an Orifice, "
                                 f"got {type(self.orifice).__name__}")
        _check(self, "pressure", "supply pressure", lambda v: True,
               "must be a finite gauge pressure in Pa")
        _check_gas(self, "supply", ("factor", "pressure"))

    def set_pressure(self, t):
        """Gauge set pressure at time ``t`` [Pa]: ``pressure``, times a factor waveform, or a
        table's (gauge) pressure."""
        return _modulated(self.waveform, self.pressure, t)

    def supply_pressure(self, delivered, p0, gauge=None):
        """Absolute pressure upstream of the orifice [Pa] for the set gauge pressure ``gauge``
        (None: ``pressure``) over the ambient ``p0`` [Pa]."""
        return p0 + (self.pressure if gauge is None else gauge)

    def mass_flow(self, p, temperature, delivered, p0):
        return self._flow(p, temperature, delivered, self.supply_pressure(delivered, p0))

    def flow_at(self, t, p, temperature, delivered, p0):
        """The flow [kg/s] with the set pressure of :meth:`set_pressure` at ``t``."""
        if self.waveform is None:
            return self.mass_flow(p, temperature, delivered, p0)
        p_up = self.supply_pressure(delivered, p0, self.set_pressure(t))
        return self._flow(p, temperature, delivered, p_up)

    def _flow(self, p, temperature, delivered, p_up):
        xp = _xp(p, temperature, p_up)
        p_up = p_up + 0.0 * p
        t_up = xp.where(p_up >= p, self.temperature, temperature)
        o = self.orifice
        q = iso6358_mass_flow(p_up, p, o.conductance, o.b, o.m, t_up, o.laminar_ratio)
        own = pure(self.species)  # the inflow is the source's gas (gas_factor: 1 for air)
        return xp.where(p_up >= p, q * gas_factor(own.gas_constant, own.gamma), q)


@dataclass(frozen=True)
class CO2Canister(RegulatedSupply):
    """A CO2 canister of finite content ``mass`` [kg] behind a regulator and an inlet orifice.

    While liquid remains the canister sits at the saturation pressure p_sat(T) (CoolProp,
    evaluated once when the source is built); the regulator delivers
        p_up = min(P0 + P_set, p_sat)
    and the flow is that of :class:`RegulatedSupply` times a cut-off that ramps from 1 to 0 over
    the last 1 % of the content, q -> q clip((mass - delivered)/(0.01 mass), 0, 1), so the
    supply ends when the content is used up (the short vapour-only tail is neglected).
    R = 188.92 J/(kg K); a chamber of air counts the CO2 by its content m R (see chamber).
    """

    mass: float = 0.016
    saturation_pressure: float | None = None
    gas_constant: float = 188.92
    species: str = "co2"

    def __post_init__(self):
        super().__post_init__()
        _check(self, "mass", "canister mass", lambda v: v > 0, "must be > 0 kg")
        if self.saturation_pressure is None:
            object.__setattr__(self, "saturation_pressure",
                               co2_saturation_pressure(self.temperature))
        _check(self, "saturation_pressure", "canister saturation_pressure", lambda v: v > 0,
               "must be > 0 Pa")

    def supply_pressure(self, delivered, p0, gauge=None):
        xp = _xp(delivered, self.pressure, gauge)
        return xp.minimum(super().supply_pressure(delivered, p0, gauge),
                          self.saturation_pressure)

    def _flow(self, p, temperature, delivered, p_up):
        xp = _xp(p, delivered)
        left = xp.clip((self.mass - delivered) / (0.01 * self.mass), 0.0, 1.0)
        return super()._flow(p, temperature, delivered, p_up) * left


def check_ambient(device, p0, where):
    """SceneError unless the source ``device``'s set pressure lies above vacuum at the
    network's ambient ``p0`` [Pa]: P_set > -P0 (a regulated supply or canister)."""
    if isinstance(device, RegulatedSupply) and not device.pressure > -p0:
        raise SceneError(f"{where} pressure = {device.pressure:.6g} Pa: a set gauge pressure "
                         f"must lie above vacuum, > -p0 = {-p0:.6g} Pa")


def co2_saturation_pressure(temperature=T_REF):
    """Vapour pressure of CO2 [Pa] at ``temperature`` [K] (CoolProp; below 304.13 K)."""
    if not (216.6 < float(temperature) < 304.13):
        raise SceneError(f"CO2 canister temperature {temperature} K: must be between the "
                         "triple point 216.6 K and the critical point 304.1 K")
    from CoolProp.CoolProp import PropsSI

    return float(PropsSI("P", "T", float(temperature), "Q", 0, "CarbonDioxide"))
