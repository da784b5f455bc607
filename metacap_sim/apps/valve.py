"""Oscillating valve: a monostable cap whose aperture a membrane seals until the cap everts.

Quasi-static model (DESIGN.md, "Oscillating valve (quasi-static form)"), SI units throughout:

- the cap sits on its law P(x), x = cap volume change [m^3]; the chamber gas of volume V0 + x
  is isothermal at T, so the gas mass along the law is
      m(x) = (P0 + P(x)) (V0 + x) / (R T)                                        [kg];
- the aperture is shut while x < x_open and open while x > x_open (default: midway between
  the law's peak and valley volumes);
- charging climbs the undeformed branch from the reverse landing x_b to the mass maximum x_s
  (forward stability limit), the cap jumps at fixed mass to the forward landing x_f on the
  everted branch; discharging follows the everted branch down to the mass minimum x_r
  (reverse stability limit), and the cap jumps back at fixed mass to x_b;
- along a branch dm/dt = q_in(p) - o(x) q_out(p), o = 1 when open, p = P0 + P(x), so the time
  spent between two volumes is
      t = integral m'(x) / |q_in - o q_out| dx ,  m'(x) = (P'(x)(V0 + x) + P0 + P(x)) / (R T).
  With a constant inflow and a shut aperture this is the mass difference over the inflow.
  The other integrals use composite Gauss-Legendre quadrature (``PANELS`` x 8 nodes).
- q_out is the ISO 6358 flow of :mod:`metacap_sim.physics.flow` from the chamber to ambient.
  C and b are air values; another gas of constant R and ratio gamma passes
  s = sqrt(R_air / R) psi(gamma) / psi(gamma_air) times the air mass flow
  (:attr:`Valve.flow_scale`, :func:`~metacap_sim.physics.flow.gas_factor`, as the network
  engine's edges). The same factor applies to a supply through an inlet orifice.

The cycle exists when every branch is travelled in its direction: the net flow must stay
positive while charging (else nothing opens: no inflow, or a supply below the peak pressure)
and negative while discharging (else the open valve passes the whole inflow and never
closes). :func:`quasistatic_cycle` is vectorised over the inflow; :func:`period_function`
gives the same period as a jit-compiled, differentiable JAX function of (V0, C, q_in).

An actuator on the same gas (the untethered swimmer's fins) adds its volume y(P), with
P_a(y) = P, to the gas volume: m(x) = (P0 + P(x)) (V0 + x + y(P(x))) / (R T); the stability
limits are then the extrema of this m(x) and the landings its level crossings.

Dynamic levels (:func:`dynamic_cycle`): the same valve as a one-chamber scene on the network
engine (``hybrid`` or ``inertial``), run over several cycles; the
period, charge and open times are read from the events after the start-up cycle(s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..physics.content import (actuator_volume, content_slope, gas_content, landing, stability,
                               unstable_interval)
from ..errors import SceneError, SolverError
from ..physics.flow import Orifice, RegulatedSupply, check_ambient, iso6358_mass_flow
from ..inputs import as_array, as_choice, as_count, as_instance, as_number, as_positive, show
from ..laws.library import as_law
from ..numerics import jax_root
from ..network.scene import MODELS
from ..units import P_ATM, R_AIR, R_CO2, T_REF

GASES = {"air": R_AIR, "co2": R_CO2}
CANISTER_MASS = 12e-3  # a standard CO2 cartridge [kg]
PANELS = 32
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)

NO_INFLOW = "no inflow: the chamber never charges, so the valve stays shut"
STALLS_OPEN = ("the open aperture passes the whole inflow before the cap reaches its reverse "
               "snap (at most {q:.3g} kg/s at the branch's lowest pressure, {p:.3g} kPa): the "
               "valve opens once and never closes")
RELIEF = ("the membrane opens at the threshold before the snap and the aperture passes the "
          "whole inflow there: the valve settles open as a relief valve")
THROTTLES = ("the membrane shuts at the opening threshold before the reverse snap: the valve "
             "throttles at the threshold instead of oscillating")


def _supply_reason(p_supply, p_peak):
    return (f"supply pressure {p_supply / 1e3:.3g} kPa does not exceed the opening (peak) "
            f"pressure {p_peak / 1e3:.3g} kPa: the cap never snaps open")


# ---------------------------------------------------------------------------- inflows
@dataclass(frozen=True)
class _Inflows:
    """The inflows of a valve sweep as the network engine's flow sources, all of one kind:
    constant mass flows q_in [kg/s] (:class:`~metacap_sim.physics.flow.ConstantMassFlow`) or
    regulated supplies at gauge P_s [Pa] through an inlet orifice
    (:class:`~metacap_sim.physics.flow.RegulatedSupply`), each built for the valve's gas,
    temperature and ambient, so the quasi-static cycle and the ODE levels evaluate one law."""

    sources: tuple
    supply: bool  # True: regulated supplies; False: constant mass flows

    @property
    def size(self):
        return len(self.sources)

    @property
    def values(self):
        """The swept numbers: the mass flows [kg/s] or the supplies' gauge pressures [Pa]."""
        return np.array([s.pressure if self.supply else s.rate for s in self.sources], float)

    @property
    def inlet(self):
        """The supplies' inlet orifice (one for the sweep)."""
        return self.sources[0].orifice

    def take(self, index):
        """The inflows at ``index``."""
        return _Inflows(tuple(self.sources[i] for i in np.atleast_1d(index)), self.supply)

    def mass_flow(self, p, valve):
        """q_in [kg/s], shape (inflows, pressures), at chamber pressures p [Pa absolute]:
        each source's own ``mass_flow`` law (a supply's ISO 6358 inlet, scaled by the gas
        factor of the valve's gas)."""
        p = np.atleast_1d(np.asarray(p, float))
        return np.array([np.broadcast_to(s.mass_flow(p, valve.temperature, 0.0, valve.p0),
                                         p.shape)
                         for s in self.sources]).reshape(self.size, p.size)


def valve_inflows(valve, inflow) -> _Inflows:
    """The inflows of ``valve`` from ``inflow``: mass flows [kg/s] (a number or an array of
    them), one flow source (``ConstantMassFlow`` or ``RegulatedSupply``), or a sequence of
    sources of one kind. A supply keeps its pressure and inlet orifice, over the valve's
    ambient; its delivery temperature and species must be the valve's (one isothermal gas),
    else a one-line SceneError."""
    from ..physics.flow import ConstantMassFlow

    if isinstance(inflow, _Inflows):
        return inflow
    r, t, gas = valve.gas_constant, valve.temperature, valve.gas
    items = inflow if isinstance(inflow, (list, tuple)) else [inflow]
    if items and all(isinstance(s, (ConstantMassFlow, RegulatedSupply)) for s in items):
        kinds = {isinstance(s, RegulatedSupply) for s in items}
        if len(kinds) > 1:
            raise SceneError("valve inflow: a sweep takes sources of one kind (mass flows or "
                             "supplies), not both")
        for k, s in enumerate(items):
            where = f"valve inflow #{k + 1}"
            check_ambient(s, valve.p0, where)
            if s.species != gas or s.temperature != t:
                raise SceneError(f"{where}: delivers {s.species} at {s.temperature:.6g} K; the "
                                 f"valve's gas is {gas} at {t:.6g} K (one isothermal gas)")
        if kinds == {True}:
            return _Inflows(tuple(RegulatedSupply(s.pressure, s.orifice, temperature=t,
                                                  gas_constant=r, species=gas)
                                  for s in items), True)
        inflow = [s.rate for s in items]
    rate = np.atleast_1d(as_array(inflow, "inflow", "kg/s"))
    if rate.ndim != 1 or not np.all(np.isfinite(rate)) or np.any(rate < 0):
        raise SceneError(f"inflow {show(inflow)}: must be finite mass flows >= 0 kg/s, or "
                         "flow sources (ConstantMassFlow, RegulatedSupply)")
    return _Inflows(tuple(ConstantMassFlow(float(q), temperature=t, gas_constant=r,
                                           species=gas) for q in rate), False)


# ---------------------------------------------------------------------------- the valve
@dataclass(frozen=True)
class Thresholds:
    """The four states of the quasi-static cycle (volumes [m^3], gauge pressures [Pa], gas
    masses [kg]): charge start = reverse landing, open onset = forward stability limit, open
    landing = forward landing, close onset = reverse stability limit. ``reason`` is None when
    both snaps exist."""

    reason: str | None
    dv: dict = field(default_factory=dict)
    p: dict = field(default_factory=dict)
    mass: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Valve:
    """A monostable cap ``law`` on a chamber of volume ``chamber`` [m^3] with an aperture
    ``orifice`` (:class:`~metacap_sim.physics.flow.Orifice`, ISO 6358 air values) to ambient.

    ``gas``: ``"air"`` or ``"co2"``; ``open_dv``: the opening threshold x_open [m^3] (strictly
    between the law's first peak and the valley after it; default midway); ``p0`` ambient [Pa];
    ``temperature`` [K]; ``actuator``: a monotone P-V law on the same gas (None: none).
    """

    law: object
    chamber: float
    orifice: Orifice
    gas: str = "air"
    open_dv: float | None = None
    p0: float = P_ATM
    temperature: float = T_REF
    actuator: object = None

    def __post_init__(self):
        object.__setattr__(self, "law", as_law(self.law, "valve law"))
        object.__setattr__(self, "chamber", as_positive(self.chamber, "valve chamber", "m^3"))
        as_instance(self.orifice, Orifice, "valve orifice")
        as_choice(self.gas, tuple(GASES), "valve gas")
        object.__setattr__(self, "p0", as_positive(self.p0, "valve p0", "Pa"))
        object.__setattr__(self, "temperature",
                           as_positive(self.temperature, "valve temperature", "K"))
        if self.actuator is not None:
            object.__setattr__(self, "actuator", as_law(self.actuator, "valve actuator"))
        if self.open_dv is not None:
            object.__setattr__(self, "open_dv", as_number(self.open_dv, "valve open_dv", "m^3"))
        feats = self.law.features()
        later = [v for v in feats.valleys
                 if feats.peaks and v.dv > feats.peaks[0].dv and v.p > 0]
        if not later or feats.law_class != "monostable":
            raise SceneError(f"law '{self.law.name}' is {feats.law_class}: a valve needs a "
                             "monostable cap (a pressure peak, then a valley above zero)")
        peak, valley = feats.peaks[0], later[0]
        object.__setattr__(self, "_peak", peak)
        object.__setattr__(self, "_valley", valley)
        if self.open_dv is None:
            object.__setattr__(self, "open_dv", 0.5 * (peak.dv + valley.dv))
        elif not (peak.dv < self.open_dv < valley.dv):
            raise SceneError(f"opening threshold {self.open_dv * 1e6:.4g} mL: must lie between "
                             f"the peak ({peak.dv * 1e6:.4g} mL) and the valley "
                             f"({valley.dv * 1e6:.4g} mL) of law '{self.law.name}'")

    @property
    def gas_constant(self):
        """Specific gas constant R [J/(kg K)]."""
        return GASES[self.gas]

    @property
    def flow_scale(self):
        """s = sqrt(R_air / R) psi(gamma)/psi(gamma_air): mass flow of this gas over that of
        air through an ISO 6358 orifice at the same pressures [-] (:func:`flow.gas_factor`)."""
        from ..physics.flow import gas_factor
        from ..physics.species import pure

        gas = pure(self.gas)
        return gas_factor(gas.gas_constant, gas.gamma)

    @property
    def peak(self):
        """First pressure peak of the law (the opening side)."""
        return self._peak

    @property
    def valley(self):
        """The valley after the peak (about the snap-back pressure)."""
        return self._valley

    def actuator_dv(self, p_gauge):
        """Actuator volume y(P) [m^3] with P_a(y) = P (0 for P <= 0 or without actuator)."""
        if self.actuator is None:
            return 0.0 * p_gauge
        return actuator_volume(self.actuator, np.maximum(p_gauge, 0.0))

    def mass(self, dv, chamber=None):
        """Gas mass along the law m = (P0 + P(dv)) (V0 + dv + y(P)) / (R T) [kg], dv [m^3]."""
        v0 = self.chamber if chamber is None else chamber
        p = self.law.pressure(dv)
        return gas_content(self.p0 + p, v0 + dv + self.actuator_dv(p)) / (
            self.gas_constant * self.temperature)

    def mass_slope(self, dv, chamber=None):
        """dm/d(dv) = (P'(dv)(V0 + dv + y) + (P0 + P(dv))(1 + y'(P) P'(dv))) / (R T)
        [kg/m^3], y'(P) = 1 / P_a'(y)."""
        v0 = self.chamber if chamber is None else chamber
        law = self.law
        p, k = law.pressure(dv), law.stiffness(dv)
        y = self.actuator_dv(p)
        dy = 0.0 if self.actuator is None else np.where(p > 0, 1.0 / self.actuator.stiffness(y),
                                                         0.0)
        return content_slope(self.p0 + p, v0 + dv + y, k, 1.0 + dy * k) / (
            self.gas_constant * self.temperature)

    def outflow(self, p, c=None):
        """Mass flow out of the open aperture q_out = s ISO6358(p -> P0) [kg/s], p absolute
        [Pa]; ``c`` overrides the conductance [m^3/(s Pa)] (for the JAX version)."""
        o = self.orifice
        c = o.conductance if c is None else c
        return self.flow_scale * iso6358_mass_flow(p, self.p0, c, o.b, o.m, self.temperature,
                                                   o.laminar_ratio)

    @cached_property
    def thresholds(self) -> Thresholds:
        """Onsets and landings of both snaps, from :func:`metacap_sim.levels.snap.predict_snap`."""
        from ..physics.gas import IdealGas
        from ..levels.snap import predict_snap

        if self.actuator is not None:
            return _content_thresholds(self)
        fwd = predict_snap(self.law, self.chamber, gas=IdealGas(), p0=self.p0)
        rev = predict_snap(self.law, self.chamber, gas=IdealGas(), p0=self.p0,
                           direction="reverse")
        if not (fwd.snaps[0] and rev.snaps[0]):
            why = fwd.reason[0] or rev.reason[0]
            return Thresholds(reason=f"no snap at V0 = {self.chamber * 1e6:.4g} mL: {why}")
        dv = {"charge_start": float(rev.post_dv[0]), "open_onset": float(fwd.onset_dv[0]),
              "open_landing": float(fwd.post_dv[0]), "close_onset": float(rev.onset_dv[0])}
        return Thresholds(reason=None, dv=dv,
                          p={k: float(self.law.pressure(x)) for k, x in dv.items()},
                          mass={k: float(self.mass(x)) for k, x in dv.items()})

    def inflow_range(self):
        """(q_min, q_max) [kg/s]: the constant mass inflows for which the valve oscillates
        (exclusive bounds), or None when the cap does not snap on this chamber.

        q_min = q_out(P(x_open)) when the threshold lies before the forward stability limit
        (else 0); q_max = min of q_out along the open part of the everted branch (its pressure
        minimum, the valley), 0 when the membrane shuts before the reverse snap.
        """
        th = self.thresholds
        if th.reason:
            return None
        x_open, dv = self.open_dv, th.dv
        q_min = float(self.outflow(self.p0 + self.law.pressure(x_open))) \
            if x_open < dv["open_onset"] else 0.0
        if x_open > dv["close_onset"]:
            return q_min, 0.0
        _, p_min = _branch_minimum(self, dv["close_onset"], dv["open_landing"])
        return q_min, float(self.outflow(self.p0 + p_min))

    def supply_range(self, inlet):
        """(P_min, P_max) [Pa gauge]: supply pressures through the ``inlet`` orifice for which
        the valve oscillates; P_min is the peak pressure, P_max solves q_in = q_out at the
        everted branch's pressure minimum. None when the cap does not snap."""
        from scipy.optimize import brentq

        th = self.thresholds
        if th.reason:
            return None
        _, p_min = _branch_minimum(self, max(self.open_dv, th.dv["close_onset"]),
                                   th.dv["open_landing"])
        p_min += self.p0
        q_out = float(self.outflow(p_min))

        def excess(ps):
            supply = RegulatedSupply(ps, inlet, temperature=self.temperature,
                                     gas_constant=self.gas_constant, species=self.gas)
            return float(valve_inflows(self, supply).mass_flow(p_min, self)[0, 0]) - q_out

        hi = max(2.0 * self.peak.p, 1e4)
        while excess(hi) < 0:
            hi *= 2.0
            if hi > 1e9:
                return self.peak.p, math.inf
        return self.peak.p, float(brentq(excess, p_min - self.p0, hi, xtol=1e-6))


def _content_thresholds(valve):
    """Thresholds from the gas content m(x) along the law (with an actuator): the stability
    limits are the ends x_s, x_r of its unstable interval, the landings the roots of
    m(x) = m(x_s) beyond x_r and m(x) = m(x_r) below x_s (:mod:`metacap_sim.physics.content`)."""
    from ..numerics import law_grid

    law = valve.law
    grid = law_grid(law, 0.0, law.dv_max, minimum=2000)
    x_s, x_r, has_fold, lands = unstable_interval(valve.mass_slope, grid, law.dv_max)
    if not has_fold:
        return Thresholds(reason=f"no snap at V0 = {valve.chamber * 1e6:.4g} mL: the gas "
                          "content rises all along the law (the chamber and actuator are too "
                          "small for the cap to snap)")
    if not lands:
        return Thresholds(reason="no snap-back: the gas content falls to the end of the table")
    m_s, m_r = float(valve.mass(x_s)), float(valve.mass(x_r))
    if valve.mass(law.dv_max) < m_s:
        return Thresholds(reason="the forward snap would land beyond the cap's table")
    x_f = float(landing(valve.mass, m_s, x_r, law.dv_max))
    x_b = float(landing(valve.mass, m_r, 0.0, x_s))
    dv = {"charge_start": x_b, "open_onset": x_s, "open_landing": x_f, "close_onset": x_r}
    return Thresholds(reason=None, dv=dv,
                      p={key: float(law.pressure(x)) for key, x in dv.items()},
                      mass={key: float(valve.mass(x)) for key, x in dv.items()})


def _branch_minimum(valve, a, b):
    """(volume [m^3], gauge pressure [Pa]) of the law's lowest pressure on [a, b] on the
    everted side: the valley when it lies inside, else an end."""
    xv = valve.valley.dv
    candidates = [a, b] + ([xv] if a < xv < b else [])
    return min(((x, float(valve.law.pressure(x))) for x in candidates), key=lambda c: c[1])


def _nodes(xp, a, b):
    """Composite Gauss-Legendre nodes and weights on [a, b]: PANELS panels of 8 points."""
    h = (b - a) / PANELS
    left = a + h * xp.arange(PANELS)
    x = (left[:, None] + 0.5 * h * (1.0 + xp.asarray(_GL_X))[None, :]).ravel()
    w = xp.tile(0.5 * h * xp.asarray(_GL_W), PANELS)
    return x, w


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ValveResult:
    """Cycle of a valve at each inflow of a sweep (SI; NaN where it does not oscillate).

    Any model level fills it: ``model`` names which. ``inflow`` [kg/s] is the given mass flow
    or, for a supply, the cycle-mean inflow; ``supply_p`` [Pa gauge] for supply sweeps.
    ``open_p`` / ``close_p`` [Pa gauge]: chamber pressure when the aperture opens / shuts.
    ``mass_per_cycle`` [kg]: gas in (= out) per cycle; ``endurance`` [s]: a canister of
    ``canister`` kg at that consumption. ``cycles``: for the dynamic levels, how many cycles
    after the start-up were averaged (None for the quasi-static level).
    """

    law: str
    model: str
    inflow: np.ndarray
    oscillates: np.ndarray
    reason: tuple
    t_charge: np.ndarray
    t_discharge: np.ndarray
    t_open: np.ndarray
    open_p: np.ndarray
    close_p: np.ndarray
    mass_per_cycle: np.ndarray
    canister: float = CANISTER_MASS
    supply_p: np.ndarray | None = None
    cycles: np.ndarray | None = None

    @property
    def period(self):
        return self.t_charge + self.t_discharge

    @property
    def frequency(self):
        return 1.0 / self.period

    @property
    def duty(self):
        return self.t_open / self.period

    @property
    def endurance(self):
        return self.canister / self.mass_per_cycle * self.period

    def rows(self):
        """One dict per inflow with the keys of the CLI's JSON contract (None where n/a)."""
        def val(a, i):
            x = float(a[i])
            return x if self.oscillates[i] and math.isfinite(x) else None

        rows = []
        for i in range(self.oscillates.size):
            row = {"inflow_kg_s": val(self.inflow, i) if self.supply_p is not None
                   else float(self.inflow[i]),
                   "oscillates": bool(self.oscillates[i]), "reason": self.reason[i]}
            if self.supply_p is not None:
                row["supply_p_pa"] = float(self.supply_p[i])
            for key, arr in (("frequency_hz", self.frequency), ("period_s", self.period),
                             ("t_charge_s", self.t_charge), ("t_discharge_s", self.t_discharge),
                             ("duty", self.duty), ("open_p_pa", self.open_p),
                             ("close_p_pa", self.close_p),
                             ("mass_per_cycle_kg", self.mass_per_cycle),
                             ("endurance_s", self.endurance)):
                row[key] = val(arr, i)
            if self.cycles is not None:
                row["cycles_averaged"] = int(self.cycles[i])
            rows.append(row)
        return rows


def _segment(valve, inflow, a, b, is_open, charging):
    """Time [s] and inflow mass [kg] on the branch piece [a, b], per inflow (arrays).

    t = sum_k w_k m'(x_k) / |net(x_k)|, net = q_in - o q_out (> 0 charging, < 0 discharging);
    M_in = sum_k w_k m'(x_k) q_in(x_k) / |net(x_k)|.
    """
    n = inflow.size
    if b <= a:
        return np.zeros(n), np.zeros(n)
    x, w = _nodes(np, a, b)
    p = valve.p0 + valve.law.pressure(x)
    q_in = inflow.mass_flow(p, valve)
    net = q_in - (valve.outflow(p)[None, :] if is_open else 0.0)
    net = net if charging else -net
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.where(net > 0, w * valve.mass_slope(x) / net, np.inf)
    return dt.sum(axis=1), (dt * q_in).sum(axis=1)


def quasistatic_cycle(valve: Valve, inflow, canister=CANISTER_MASS) -> ValveResult:
    """The quasi-static cycle of ``valve`` for each inflow of ``inflow`` (mass flows [kg/s],
    or flow sources: :func:`valve_inflows`).

    t_charge = time from x_b to x_s, t_discharge = from x_f to x_r (module docstring), period
    T = t_charge + t_discharge, duty = t_open / T, gas per cycle = integral of q_in over T.
    """
    as_instance(valve, Valve, "valve")
    inflow = valve_inflows(valve, inflow)
    canister = as_positive(canister, "canister mass", "kg")
    n = inflow.size
    nan = np.full(n, np.nan)
    supply = inflow.values if inflow.supply else None
    th = valve.thresholds
    if th.reason:
        return ValveResult(valve.law.name, "quasistatic",
                           inflow.values if supply is None else nan, np.zeros(n, bool),
                           (th.reason,) * n, nan, nan, nan, nan, nan, nan, canister, supply)
    law, dv, x_open = valve.law, th.dv, valve.open_dv
    opens_at = min(x_open, dv["open_onset"])   # the aperture opens here while charging
    shuts_at = max(x_open, dv["close_onset"])  # and shuts here while discharging

    # ---- regimes: the net flow must keep its sign on each piece (worst point in brackets)
    def q_in(x):
        return inflow.mass_flow(valve.p0 + law.pressure(x), valve)[:, 0]

    reason = [None] * n
    stalled = q_in(valve.peak.dv) <= 0  # the highest pressure of the charge
    opens_early = x_open < dv["open_onset"]
    relief = opens_early & (q_in(x_open) <= valve.outflow(valve.p0 + law.pressure(x_open)))
    x_low, p_low = _branch_minimum(valve, shuts_at, dv["open_landing"])
    never_closes = q_in(x_low) >= valve.outflow(valve.p0 + p_low)
    throttles = x_open > dv["close_onset"]
    for i in range(n):
        if stalled[i]:
            reason[i] = NO_INFLOW if supply is None else _supply_reason(supply[i], valve.peak.p)
        elif relief[i]:
            reason[i] = RELIEF
        elif throttles:
            reason[i] = THROTTLES
        elif never_closes[i]:
            reason[i] = STALLS_OPEN.format(q=float(valve.outflow(valve.p0 + p_low)),
                                           p=p_low / 1e3)
    ok = np.array([r is None for r in reason])

    # ---- times and inflow mass on each piece, for the oscillating inflows only
    idx = np.flatnonzero(ok)
    live = inflow.take(idx)
    if supply is None:
        m_shut = np.full(idx.size, valve.mass(opens_at) - th.mass["charge_start"])
        t_shut = m_shut / live.values
    else:
        t_shut, m_shut = _segment(valve, live, dv["charge_start"], opens_at, False, True)
    t_early, m_early = _segment(valve, live, opens_at, dv["open_onset"], True, True)
    t_dis, m_dis = _segment(valve, live, shuts_at, dv["open_landing"], True, False)
    t_charge, t_discharge, t_open, mass = (nan.copy() for _ in range(4))
    t_charge[idx], t_discharge[idx] = t_shut + t_early, t_dis
    t_open[idx], mass[idx] = t_early + t_dis, m_shut + m_early + m_dis
    mean_inflow = inflow.values if supply is None else mass / (t_charge + t_discharge)
    mask = np.where(ok, 1.0, np.nan)
    return ValveResult(law.name, "quasistatic", mean_inflow, ok, tuple(reason), t_charge,
                       t_discharge, t_open, law.pressure(opens_at) * mask,
                       law.pressure(shuts_at) * mask, mass, canister, supply)


def cycle_trace(valve: Valve, inflow, points=200):
    """One quasi-static cycle for plotting: (t [s], P [Pa gauge], dv [m^3]) from the reverse
    landing through both snaps and back. ``inflow``: one mass flow [kg/s] or one flow source
    (:func:`valve_inflows`). Time by the trapezoidal rule of dt = m'(x) dx / |q_in - o q_out|
    on ``points`` volumes per branch."""
    inflow = valve_inflows(valve, inflow)
    result = quasistatic_cycle(valve, inflow)
    if inflow.size != 1 or not result.oscillates[0]:
        raise SceneError(f"cycle_trace needs one oscillating inflow: {result.reason[0]}")
    dv = valve.thresholds.dv
    t0, times, volumes = 0.0, [], []
    for a, b in ((dv["charge_start"], dv["open_onset"]), (dv["open_landing"], dv["close_onset"])):
        xs = np.linspace(a, b, points)
        p = valve.p0 + valve.law.pressure(xs)
        net = inflow.mass_flow(p, valve)[0] - valve.outflow(p) * (xs > valve.open_dv)
        rate = valve.mass_slope(xs) / np.abs(net)
        steps = 0.5 * (rate[1:] + rate[:-1]) * np.abs(np.diff(xs))
        times.append(t0 + np.concatenate(([0.0], np.cumsum(steps))))
        volumes.append(xs)
        t0 = times[-1][-1]
    t = np.concatenate(times + [[t0]])
    x = np.concatenate(volumes + [[dv["charge_start"]]])
    return t, valve.law.pressure(x), x


# ---------------------------------------------------------------------------- JAX version
def _fold_split(valve):
    """x_h = argmin of h(x) = -x - (P0 + P)/P' between peak and valley [m^3]: the volume that
    separates the forward and reverse stability limits for every V0 > V0* (it does not depend
    on V0); the isothermal branch analysis of :mod:`metacap_sim.levels.snap` provides it."""
    from ..physics.gas import IdealGas
    from ..levels.snap import _branch_of

    return _branch_of(valve.law, IdealGas(), valve.p0, valve.law.features()).x_star


def period_function(valve: Valve):
    """A jit-compiled JAX function ``period(chamber [m^3], orifice_c [m^3/(s Pa)],
    inflow [kg/s]) -> T [s]`` of the quasi-static cycle with a constant inflow, differentiable
    in all three (``jax.grad``, ``jax.vmap``).

    The four cycle volumes are found by bisection refined by a Newton step (gradients by the
    implicit function theorem): the stability limits as the roots of
    g(x) = P'(x)(V0 + x) + P0 + P(x) on [x_peak, x_h] and [x_h, x_valley], the landings as the
    roots of m(x) - m(onset) on [x_r, dv_max] and [0, x_s]. It assumes the oscillating regime
    with the threshold inside the snap window (x_s < x_open < x_r); outside it the value is
    meaningless, so check with :func:`quasistatic_cycle` first. Not for a valve with an
    actuator.
    """
    from .._jax import jax_module

    if valve.actuator is not None:
        raise SceneError("period_function handles a bare valve; with an actuator use "
                         "quasistatic_cycle")

    jax = jax_module()
    jnp = jax.numpy
    law, p0 = valve.law, valve.p0
    x_pk, x_v, x_h, x_max = valve.peak.dv, valve.valley.dv, _fold_split(valve), law.dv_max

    def period(chamber, orifice_c, inflow):
        chamber, orifice_c, inflow = (jnp.asarray(v, dtype=float)
                                      for v in (chamber, orifice_c, inflow))

        def g(x):  # the isothermal stability law, K = p
            return stability(law.stiffness(x), chamber + x, p0 + law.pressure(x))

        def m(x):
            return valve.mass(x, chamber)

        x_s = jax_root(g, jnp.asarray(x_pk), jnp.asarray(x_h), increasing=False,
                       iterations=64)
        x_r = jax_root(g, jnp.asarray(x_h), jnp.asarray(x_v), iterations=64)
        m_s, m_r = m(x_s), m(x_r)
        x_f = landing(m, m_s, x_r, jnp.asarray(x_max), xp=jnp)
        x_b = landing(m, m_r, jnp.asarray(0.0), x_s, xp=jnp)
        t_charge = (m_s - m(x_b)) / inflow
        x, w = _nodes(jnp, x_r, x_f)
        q_out = valve.outflow(p0 + law.pressure(x), orifice_c)
        t_discharge = jnp.sum(w * valve.mass_slope(x, chamber) / (q_out - inflow))
        return t_charge + t_discharge

    return jax.jit(period)


# ---------------------------------------------------------------------------- inverse problems
def _frequency(valve, inflow):
    r = quasistatic_cycle(valve, inflow)
    return np.where(r.oscillates, r.frequency, 0.0)


def inflow_for_frequency(valve: Valve, frequency: float, branch="low", grid=400):
    """The constant inflow [kg/s] at which ``valve`` oscillates at ``frequency`` [Hz].

    f(q) rises from 0 (charge-limited, f ~ q / (m_s - m_b)) to a maximum and falls back to 0
    at q_max (the discharge stalls), so a target below the maximum has two inflows:
    ``branch="low"`` (default) or ``"high"``. Root by Brent's method on the NumPy model.
    """
    from scipy.optimize import brentq

    if branch not in ("low", "high"):
        raise SceneError(f"branch '{branch}': choose 'low' or 'high'")
    limits = valve.inflow_range()
    if not limits or limits[1] <= limits[0]:
        raise SceneError("this valve does not oscillate at any constant inflow")
    q = np.linspace(*limits, grid + 2)[1:-1]
    f = _frequency(valve, q)
    k = int(np.argmax(f))
    if not (0 < frequency < f[k]):
        raise SceneError(f"target {frequency:g} Hz: this valve reaches at most "
                         f"{f[k]:.4g} Hz (at {q[k]:.4g} kg/s)")
    lo, hi = (limits[0], q[k]) if branch == "low" else (q[k], limits[1])
    return float(brentq(lambda x: float(_frequency(valve, x)[0]) - frequency,
                        lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo), xtol=1e-16, rtol=1e-12))


def orifice_for_frequency(valve: Valve, inflow: float, frequency: float):
    """The aperture conductance C [m^3/(s Pa)] (b, m of ``valve.orifice`` kept) at which
    ``valve`` oscillates at ``frequency`` [Hz] with a constant ``inflow`` [kg/s].

    f rises monotonically with C, from 0 where the open aperture just passes the inflow at the
    branch's pressure minimum, toward the charge-limited q / (m_s - m_b). Brent's method.
    """
    from dataclasses import replace

    from scipy.optimize import brentq

    def with_c(c):
        return replace(valve, orifice=replace(valve.orifice, conductance=c))

    q_max = valve.inflow_range()
    if q_max is None:
        raise SceneError(valve.thresholds.reason)
    c_min = valve.orifice.conductance * inflow / q_max[1]  # q_out is proportional to C
    th = valve.thresholds
    f_top = inflow / (th.mass["open_onset"] - th.mass["charge_start"])
    if not (0 < frequency < f_top):
        raise SceneError(f"target {frequency:g} Hz: at {inflow:g} kg/s the valve stays below "
                         f"its charge-limited {f_top:.4g} Hz whatever the aperture")
    hi = 2.0 * c_min
    while _frequency(with_c(hi), inflow)[0] < frequency:
        hi *= 2.0
    return float(brentq(lambda c: float(_frequency(with_c(c), inflow)[0]) - frequency,
                        c_min * (1 + 1e-9), hi, xtol=1e-14 * c_min, rtol=1e-12))


# ---------------------------------------------------------------------------- dynamic levels
# The cycle figures are differences of event times (t_discharge is 5-20 % of a period that
# starts several periods into the run), so the runs take a tolerance 10x below the hybrid
# default: at rtol 1e-8 the discharge time is off by 1.3e-5, at 1e-9 by 7e-7, for +10-30 %
# run time (the reference valve at 5e-6 .. 2e-5 kg/s, against the quasi-static cycle)
DYNAMIC_TOL = {"hybrid": (1e-9, 1e-11), "inertial": (1e-8, 1e-10)}
SHORT_RUN = "the {model} run completed {n} cycle(s) after the start-up, fewer than {want}"


def valve_scene(valve: Valve, inflow, *, inertance=None, damping_ratio=1.0, name="valve"):
    """The valve as a one-chamber :class:`~metacap_sim.network.scene.Scene` for the ODE levels: the
    chamber (isothermal, gas constant of ``valve.gas``), the cap with ``inertance`` [Pa s^2/m^3]
    and ``damping_ratio`` (inertial model), the actuator if any, a source ``feed`` (a constant
    mass flow [kg/s] or one flow source, as :func:`valve_inflows` builds it) and the vent
    ``aperture``, gated open while x > x_open.

    The conductances stay the air-rated ones: the engine scales each flow by the gas factor
    of the gas it carries (:func:`~metacap_sim.physics.flow.gas_factor`, the quasi-static model's
    :attr:`Valve.flow_scale`).
    """
    from ..network.scene import Actuator, Cap, Chamber, Scene

    as_instance(valve, Valve, "valve")
    r = valve.gas_constant
    feeds = valve_inflows(valve, inflow)
    if feeds.size != 1:
        raise SceneError(f"valve_scene takes one inflow, got {feeds.size}")
    feed = feeds.sources[0]
    return Scene(chamber=Chamber(volume=valve.chamber, temperature=valve.temperature,
                                 wall_temperature=valve.temperature, gas_constant=r),
                 cap=Cap(valve.law, inertance=inertance, damping_ratio=damping_ratio),
                 sources={"feed": feed}, vents={"aperture": valve.orifice},
                 actuator=Actuator(valve.actuator) if valve.actuator is not None else None,
                 gates={"aperture": valve.open_dv}, name=name, p0=valve.p0)


def cycle_from_run(run, skip=1):
    """Cycle figures of a dynamic valve run (the
    :class:`~metacap_sim.solve.results.NetworkResult` of a :func:`valve_scene`), averaged over the n
    complete cycles after ``skip`` start-up cycles. A cycle runs from one snap-back to the next
    (t_b,j-1 .. t_b,j), so

        T = (t_b,last - t_b,skip-1) / n,   t_discharge = mean(t_b,j - t_s,j)  (snap t_s,j),
        t_open = (1/n) integral g dt (g the aperture's gate),  M = (1/n) [D_feed]  (delivered),

    all in s and kg; open/close pressures are the means at the gate's switches [Pa gauge].
    Returns a dict with those keys and ``cycles`` = n (0 and NaNs when n < 1).
    """
    skip = as_count(skip, "skip")
    snaps = np.array([e["t_s"] for e in run.events if e["kind"] == "snap"])
    backs = np.array([e["t_s"] for e in run.events if e["kind"] == "snap_back"])
    n = backs.size - skip
    out = {key: math.nan for key in ("period", "t_discharge", "t_open", "open_p", "close_p",
                                     "mass")}
    if n < 1:
        return {**out, "cycles": max(n, 0)}
    a, b = backs[skip - 1], backs[-1]
    inside = snaps[(snaps > a) & (snaps <= b)]
    if inside.size != n:
        raise SolverError(f"valve run: {inside.size} snaps between {n + 1} snap-backs after the "
                          "start-up; the cycle is not periodic (try more --cycles or the "
                          "hybrid model)")
    s = run.series
    t, gate = s["t"], s["gates"][:, 0]
    span = (t[:-1] >= a) & (t[1:] <= b)
    opened = [e["p_pa"] for e in run.events
              if e["kind"] == "vent_open" and a < e["t_s"] <= b]
    shut = [e["p_pa"] for e in run.events if e["kind"] == "vent_close" and a < e["t_s"] <= b]
    fed = s["delivered"][:, 0]
    return {"period": (b - a) / n, "t_discharge": float(np.sum(backs[skip:] - inside)) / n,
            "t_open": float(np.sum(np.diff(t) * gate[:-1] * span)) / n,
            "open_p": float(np.mean(opened)) if opened else math.nan,
            "close_p": float(np.mean(shut)) if shut else math.nan,
            "mass": float(np.interp(b, t, fed) - np.interp(a, t, fed)) / n, "cycles": n}


def dynamic_runs(valve: Valve, inflow, *, model="hybrid", cycles=4, skip=1,
                 inertance=None, damping_ratio=1.0, **options):
    """Time-domain runs of the valve at each inflow, all in one vmapped
    :func:`metacap_sim.solve.simulation.sweep` of ``model`` (``"hybrid"`` or ``"inertial"``) over
    the feed's rate (or supply pressure).

    The quasi-static cycle sets the horizon t1 = 1.25 (skip + cycles + 1) T_qs (the first
    charge starts from ambient) and the regime: an inflow for which it does not oscillate is
    not simulated. Returns (quasi-static :class:`ValveResult`, list of
    :class:`~metacap_sim.solve.results.NetworkResult` or None per inflow). ``options`` go
    to the sweep (solver, rtol, atol, max_steps; the tolerances default to
    :data:`DYNAMIC_TOL`).
    """
    from ..solve.simulation import sweep

    as_instance(valve, Valve, "valve")
    as_choice(model, MODELS, "model")
    cycles, skip = as_count(cycles, "cycles"), as_count(skip, "skip")
    inflow = valve_inflows(valve, inflow)
    qs = quasistatic_cycle(valve, inflow.sources)
    runs = [None] * inflow.size
    idx = np.flatnonzero(qs.oscillates)
    if not idx.size:
        return qs, runs
    t1 = 1.25 * (skip + cycles + 1) * float(np.max(qs.period[idx]))
    values = inflow.values[idx]
    scene = valve_scene(valve, inflow.take(idx[:1]).sources, inertance=inertance,
                        damping_ratio=damping_ratio)
    if options.get("rtol") is None and options.get("atol") is None:
        options = {**options, "rtol": DYNAMIC_TOL[model][0], "atol": DYNAMIC_TOL[model][1]}
    done = sweep(scene, t1, "feed.pressure" if inflow.supply else "feed.rate", values, model=model,
                 **options)
    for i, run in zip(idx, done):
        runs[i] = run
    return qs, runs


def dynamic_cycle(valve: Valve, inflow, *, model="hybrid", cycles=4, skip=1,
                  canister=CANISTER_MASS, **options) -> ValveResult:
    """The valve's cycle at each inflow from the time-domain runs of :func:`dynamic_runs`
    (``model`` ``"hybrid"`` or ``"inertial"``; ``options``: ``inertance``, ``damping_ratio``
    and the sweep's). At least ``cycles`` complete cycles after ``skip`` start-up cycles are
    averaged (:func:`cycle_from_run`); an inflow that is not simulated keeps the quasi-static
    reason.
    """
    inflow = valve_inflows(valve, inflow)
    canister = as_positive(canister, "canister mass", "kg")
    cycles = as_count(cycles, "cycles")
    qs, runs = dynamic_runs(valve, inflow.sources, model=model, cycles=cycles, skip=skip, **options)
    n = inflow.size
    keys = ("period", "t_discharge", "t_open", "open_p", "close_p", "mass")
    fields = {key: np.full(n, np.nan) for key in keys}
    counts, reason, ok = np.zeros(n, int), list(qs.reason), qs.oscillates.copy()
    for i, run in enumerate(runs):
        if run is None:
            continue
        got = cycle_from_run(run, skip)
        counts[i] = got["cycles"]
        if got["cycles"] < cycles:
            ok[i] = False
            reason[i] = SHORT_RUN.format(model=model, n=got["cycles"], want=cycles)
            continue
        for key in keys:
            fields[key][i] = got[key]
    mask = np.where(ok, 1.0, np.nan)
    period, t_dis = fields["period"] * mask, fields["t_discharge"] * mask
    supply = inflow.supply
    mean_inflow = fields["mass"] * mask / period if supply else inflow.values
    return ValveResult(valve.law.name, model, mean_inflow, ok, tuple(reason), period - t_dis,
                       t_dis, fields["t_open"] * mask, fields["open_p"] * mask,
                       fields["close_p"] * mask, fields["mass"] * mask, canister,
                       inflow.values if supply else None, counts)
