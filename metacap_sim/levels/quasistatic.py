"""The ``quasistatic`` model level: a one-chamber scene in time by quadrature, no ODE solver.

DESIGN.md section 2: where every source depends only on the chamber pressure, the hybrid
model's gas ODE dm/dt = q(p) with the cap on its law is separable. The cap sits on a stable
branch of its law (isothermal gas at the chamber temperature T); along the law the gas content is

    m(x) = (P0 + P(x)) (V0 + x + y(P(x))) / (R T)                                  [kg]
    m'(x) = (P'(x) (V0 + x + y) + (P0 + P(x)) (1 + y'(P) P'(x))) / (R T)            [kg/m^3]

(x the cap volume change [m^3], P its law [Pa gauge], y the actuator volume with P_a(y) = P,
y = 0 for P <= 0, y' = 1/P_a'(y)), and the devices give dm/dt = q(x) = sum_k r_k q_k(p),
p = P0 + P(x) [Pa absolute], r_k = R_k / R for a source of another gas (its content rate:
an isothermal node's dC/dt = T sum R_i dm_i/dt, as in :mod:`metacap_sim.levels.network_model`), each
q_k from the device's own ``mass_flow`` method (a vent's from the chamber to ambient at P0 and
T0, a gated vent counted while x > opens_above). So

    t(x) = t_start + integral_{x_start}^{x} m'(s) / q(s) ds                          [s]

is a quadrature, regular at a fold (m' -> 0 there), and the mass delivered by each device is
D_k(x) = integral q_k m'/q ds [kg]. Branch pieces are cut at the law's break points, at the
pressures where a device law has a kink (choking, laminar blend, pump stall) and at the gate
thresholds, then subdivided; each interval gets a Gauss-Legendre rule (``gauss`` points) and the
sums are cumulative, so t and D are known exactly (to the rule's accuracy) at every node.

Events: at a stability limit (m' = 0: the maximum of m on the rising branch, x_a; its minimum
on the upper branch, x_b) the cap jumps at fixed gas mass to the other branch (where m takes the
same value: the landing of DESIGN.md) and time continues; a gate switches where x crosses its
threshold. Where q changes sign on a branch the state tends to that equilibrium x_e as
t -> infinity: the last stretch is integrated in u = ln(delta_0 / |x_e - x|), in which
dt/du = m' |x_e - x| / |q| stays bounded, until |x_e - x| < 1e-12 dV_max; the state is then held
at x_e (a gate that would chatter at its threshold holds there too, with the Filippov mix of the
two gate states that keeps q = 0). A scene whose branch pieces repeat (a valve) is computed
for one cycle, from a snap landing to the next identical landing, and repeated to t1.

Output at requested times: the node times bracket each request; the cubic Hermite of t(s) on
the interval (dt/ds = m'/|q| exact at both nodes) is inverted and polished by one Newton step on
the exact quadrature from the node, so ``save_at`` values are exact to the quadrature's accuracy.

NumPy and SciPy-free at import (no JAX, no diffrax): the path of ``simulate --json`` for the
gripper and of design sweeps (:func:`opening_times`).
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np

from ..laws import ppoly
from ..physics.content import (ActuatorTable, branch_volume, content_slope, gas_content, landing,
                               unstable_interval)
from ..errors import SceneError, SolverError
from ..physics.flow import CO2Canister, Orifice, Pump
from ..inputs import MAX_POINTS, as_array, as_count, as_positive, as_times
from ..numerics import find_root, law_grid
from ..units import T_REF

POINTS = 200           # minimum number of quadrature intervals (output nodes) per branch piece
GAUSS = 8              # Gauss-Legendre points per interval
SHARED_GAUSS = 4       # the same per law piece on the nodes all designs share (sweeps); on
                       # gripper_90mL its opening times are those of GAUSS to 5e-15
TAIL_PANELS = 120      # intervals of the asymptotic stretch (in u)
TAIL_END = 1e-12       # |x_e - x| / dV_max where the asymptotic stretch ends (then held)
HERMITE_STEPS = 8      # safeguarded Newton steps inverting an interval's Hermite of t(s)
MAX_LEGS = 20000       # branch pieces before giving up (no cycle found)
BLOCK = 65536          # most values of one array in a sweep's evaluations over designs: large
                       # temporaries cost more than the work on them (memory traffic, and page
                       # faults where the allocator hands their memory back: ~9 us each here)
SERIES_KEYS = ("t", "p_gauge", "cap_dv", "cap_rate", "cap_accel", "actuator_dv", "gas_mass",
               "temperature", "flows", "delivered", "volume")
_GL: dict = {}


_FEATURES: dict = {}


def _peaks(law):
    """The law's pressure peaks (features cached per law object)."""
    hit = _FEATURES.get(id(law))
    if hit is None or hit[0] is not law:
        if len(_FEATURES) > 64:
            _FEATURES.clear()
        hit = _FEATURES[id(law)] = (law, law.features().peaks)
    return hit[1]


def _root(f, lo, hi, xtol=1e-15, max_iter=200):
    """Scalar bracketed root of f on [lo, hi] (a sign change or a zero at an end): the
    Illinois variant of regula falsi on Python floats (cheap per iteration)."""
    a, b = float(lo), float(hi)
    fa, fb = float(f(a)), float(f(b))
    if fa == 0:
        return a
    if fb == 0:
        return b
    side = 0
    for _ in range(max_iter):
        c = (a * fb - b * fa) / (fb - fa) if fb != fa else 0.5 * (a + b)
        if not (min(a, b) <= c <= max(a, b)):
            c = 0.5 * (a + b)
        fc = float(f(c))
        if fc == 0 or abs(b - a) <= xtol * max(abs(a), abs(b), 1e-300):
            return c
        if (fc > 0) == (fb > 0):
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        if abs(b - a) <= xtol * max(abs(a), abs(b), 1e-300):
            break
    return b if abs(fb) < abs(fa) else a


def _gauss(n):
    """Gauss-Legendre nodes and weights on [0, 1]."""
    if n not in _GL:
        x, w = np.polynomial.legendre.leggauss(n)
        _GL[n] = (0.5 * (x + 1.0), 0.5 * w)
    return _GL[n]


# ============================================================================ eligibility
def quasistatic_eligible(scene) -> tuple[bool, str]:
    """(True, "") if the quadrature level can run ``scene``, else (False, the reason): one
    chamber with isothermal gas, sources whose flow depends only on the pressure (no finite
    content, no ``waveform``), a cap law with at most one unstable interval of its content."""
    reason = _eligibility(scene)[0]
    return not reason, reason


def _eligibility(scene):
    """(the reason ``scene`` is not eligible, "" if it is; its context, once built) of
    :func:`quasistatic_eligible`."""
    from ..network.scene import Scene

    if not isinstance(scene, Scene):
        return f"expected a Scene, got {type(scene).__name__}", None
    if scene.chamber.gas != "isothermal":
        return (f"chamber gas '{scene.chamber.gas}': the quasi-static level takes an "
                "isothermal gas (use the hybrid model)"), None
    if scene.actuator is not None and scene.actuator.law.features().peaks:
        return (f"actuator law '{scene.actuator.law.name}' has a pressure peak, so "
                "the actuator snaps too: the quasi-static level takes a monotone "
                "actuator (use the hybrid model)"), None
    for name, kind, device in scene.devices():
        if getattr(device, "waveform", None) is not None:
            return (f"source '{name}' has a waveform (a time-dependent flow): use the "
                    "hybrid model"), None
        if isinstance(device, CO2Canister):
            return (f"source '{name}' is a CO2 canister, whose flow depends on the mass "
                    "it has delivered: use the hybrid model"), None
        if not hasattr(device, "mass_flow"):
            return f"device '{name}' has no mass_flow law", None
        if getattr(device, "species", "air") != "air":
            return (f"source '{name}' feeds {device.species}, and the quasi-static "
                    "level holds air only: use the hybrid model"), None
    if len(_peaks(scene.cap.law)) > 1:
        return (f"cap law '{scene.cap.law.name}' has "
                f"{len(_peaks(scene.cap.law))} pressure peaks: the quasi-static "
                "level handles at most one unstable interval"), None
    ctx = _Context(scene, scene.parameters())
    slope = ctx.slope(ctx.grid)
    falling = slope < 0
    runs = int(np.count_nonzero(falling[1:] & ~falling[:-1])) + int(falling[0])
    if runs > 1:
        return (f"the gas content along law '{scene.cap.law.name}' has {runs} unstable "
                "intervals: the quasi-static level handles at most one"), None
    return "", ctx


def _require(scene):
    """The context of an eligible ``scene`` (the one the check built), else SceneError."""
    reason, ctx = _eligibility(scene)
    if reason:
        name = getattr(scene, "name", "scene")
        raise SceneError(f"scene '{name}': not eligible for the quasi-static level: {reason}")
    return ctx


# ============================================================================ physics
class _Context:
    """Content function, its slope and the device flows of a scene for the numbers ``prm``
    (:meth:`Scene.parameters`; values may be arrays of designs, shape (n, 1))."""

    def __init__(self, scene, prm, act=None):
        law = scene.cap.law
        self.scene, self.law = scene, law
        self.breaks, self.coeffs = law.breaks, law.coeffs
        self.dcoeffs = ppoly.derivative(law.coeffs)
        self.dv_max = law.dv_max
        self.grid = law_grid(law, 0.0, law.dv_max, minimum=600)
        self.r = scene.chamber.gas_constant
        self.devices = scene.devices()
        self.names = tuple(n for n, _, _ in self.devices)
        self.kinds = [k for _, k, _ in self.devices]
        self.gate_names = tuple(scene.gates)
        self.gate_index = [self.names.index(n) for n in self.gate_names]
        self.act = act if act is not None or scene.actuator is None else \
            ActuatorTable(scene.actuator.law)
        self._numbers(prm)
        self.grid_law = self.law_at(self.grid)

    def _numbers(self, prm):
        """Take the scene's numbers ``prm`` (the design-dependent attributes)."""
        self.prm, self._grid_slope = prm, None
        # rows of the numbers of a sweep's designs (shape (n, 1)); 0 for one scene's
        self.designs = max((np.shape(v)[0] for v in prm.values() if np.ndim(v) == 2), default=0)
        self.v0, self.p0 = prm["chamber.volume"], prm["p0"]
        self.t0 = prm["chamber.temperature"]
        self.rt = self.r * self.t0
        self.live = [self.scene.device_with(n, prm) for n in self.names]
        self.ratio = [1.0 if k == "vent" else d.gas_constant / self.r
                      for k, d in zip(self.kinds, self.live)]
        self.thresholds = [prm[f"{n}.opens_above"] for n in self.gate_names]

    def rows(self, designs):
        """The context of the designs ``designs`` (a slice) of a sweep's: its numbers of
        shape (n, 1) sliced, the rest shared."""
        part = copy.copy(self)
        part._numbers({k: v[designs] if np.ndim(v) == 2 else v for k, v in self.prm.items()})
        return part

    def by_blocks(self, f, size):
        """f(context) of blocks of designs, each f of at most BLOCK values (``size`` per
        design), stacked; one call when f does not depend on the design (one row)."""
        step = max(1, BLOCK // size)
        out = []
        for j in range(0, max(self.designs, 1), step):
            out.append(f(self.rows(slice(j, j + step))))
            if np.shape(out[0])[0] == 1:
                break
        return np.concatenate(out)

    # ---------------------------------------------------------------- law
    def pressure(self, x):
        """(P, P') of the cap law at x, continued linearly outside the table."""
        b, n = self.breaks, self.breaks.size - 1
        xc = np.minimum(np.maximum(x, b[0]), b[-1])  # (np.clip costs more on small arrays)
        i = np.minimum(np.searchsorted(b, xc, side="right") - 1, n - 1)
        t = xc - b[i]
        c0, c1, c2, c3 = self.coeffs[:, i]
        p = ((c0 * t + c1) * t + c2) * t + c3
        k = (3 * c0 * t + 2 * c1) * t + c2
        return p + k * (x - xc), k

    def actuator(self, p_gauge):
        if self.act is None:
            z = np.zeros(np.shape(p_gauge))
            return z, z
        return self.act(p_gauge)

    def law_at(self, x):
        """(P, P', y, dy/dP) at x: the cap law and the actuator volume at its pressure (the
        same for every design)."""
        p, k = self.pressure(x)
        return (p, k) + tuple(self.actuator(p))

    def _gas(self, x, law=None):
        """(P, P', y, dy/dP, V) at x: :meth:`law_at` (``law``: known already for these x;
        the grid's is kept) and the gas volume V0 + x + y."""
        if law is None:
            law = self.grid_law if x is self.grid else self.law_at(x)
        p, k, y, dy = law
        return p, k, y, dy, self.v0 + (x + y)

    def content(self, x):
        """m(x) = p V / (R T) [kg] (module docstring; :mod:`~metacap_sim.physics.content`)."""
        p, _, _, _, vol = self._gas(x)
        return gas_content(self.p0 + p, vol) / self.rt

    def slope(self, x, law=None):
        """m'(x) [kg/m^3] (:mod:`~metacap_sim.physics.content`; ``law`` as for :meth:`_gas`); on the
        grid, kept (designs, grid) and computed by blocks of designs."""
        if x is self.grid and law is None:
            if self._grid_slope is None:
                self._grid_slope = self.by_blocks(
                    lambda part: np.atleast_2d(part.slope(self.grid, self.grid_law)),
                    self.grid.size)
            return self._grid_slope if self.designs else self._grid_slope[0]
        p, k, _, dy, vol = self._gas(x, law)
        return content_slope(self.p0 + p, vol, k, 1.0 + dy * k) / self.rt

    def state(self, x):
        """(P, m, m', y) at x: the content p V / (R T) and its slope
        (:mod:`~metacap_sim.physics.content`)."""
        p, k, y, dy, vol = self._gas(x)
        return (p, gas_content(self.p0 + p, vol) / self.rt,
                content_slope(self.p0 + p, vol, k, 1.0 + dy * k) / self.rt, y)

    # ---------------------------------------------------------------- flows
    def gates_at(self, x):
        return tuple((np.asarray(x) > th) * 1.0 for th in self.thresholds)

    def flows(self, x, gate=None, p_gauge=None):
        """Device flows [kg/s of each device's gas], shape x.shape + (devices,) (isothermal
        chamber at T0; vents to ambient at P0 and T0; ``gate``: states of the gated vents,
        default from x)."""
        if p_gauge is None:
            p_gauge, _ = self.pressure(x)
        p = self.p0 + p_gauge
        temp = self.t0 + 0.0 * p
        if gate is None:
            gate = self.gates_at(x)
        out = []
        for k, (kind, device) in enumerate(zip(self.kinds, self.live)):
            if kind == "vent":
                q = -device.mass_flow(p, self.p0, temp, T_REF)
                if k in self.gate_index:
                    q = q * gate[self.gate_index.index(k)]
            else:
                q = device.mass_flow(p, temp, 0.0 * p, self.p0)
            out.append(q)
        if not out:
            return np.zeros(np.shape(p) + (0,))
        shape = np.broadcast_shapes(np.shape(p), *(np.shape(q) for q in out))
        return np.stack([np.broadcast_to(q, shape) for q in out], axis=-1)

    def net(self, flows):
        """dm/dt [kg/s of chamber gas] from the device flows."""
        if flows.shape[-1] == 0:
            return np.zeros(flows.shape[:-1])
        return flows @ np.asarray(self.ratio, float) if np.ndim(self.ratio[0]) == 0 else \
            sum(flows[..., k] * self.ratio[k] for k in range(flows.shape[-1]))

    def kink_pressures(self):
        """Gauge pressures [Pa] where a device law has a kink (the quadrature's break points):
        numbers, or arrays over the designs of a sweep (inf where a design has no kink)."""
        out = [0.0] if self.act is not None else []
        for kind, device in zip(self.kinds, self.live):
            if isinstance(device, Pump):
                out.append(device.stall_pressure)
            orifice = device if isinstance(device, Orifice) else getattr(device, "orifice", None)
            if not isinstance(orifice, Orifice):
                continue
            up = self.p0 if kind == "vent" else device.supply_pressure(0.0, self.p0)
            for r in (orifice.b, orifice.laminar_ratio):
                if np.any(np.asarray(r) > 0):
                    with np.errstate(divide="ignore"):
                        out += [r * up - self.p0, np.where(r > 0, up / r, np.inf) - self.p0]
        return out

    # ---------------------------------------------------------------- branches
    def start(self):
        """Cap volume x0 in equilibrium with the initial gauge pressure (below the peak)."""
        p_init = float(self.prm["chamber.pressure"])
        if p_init <= 0:
            return 0.0
        peaks = _peaks(self.law)
        top = peaks[0].dv if peaks else self.dv_max
        return _root(lambda x: self.pressure(x)[0] - p_init, 0.0, top)

    def folds(self):
        """(x_a, x_b) [m^3]: the stability limits, the ends of the first unstable interval of
        the content (dV_max where there is none;
        :func:`metacap_sim.physics.content.unstable_interval`)."""
        return unstable_interval(self.slope, self.grid, self.dv_max)[:2]

    def level(self, m, lo, hi):
        """x in [lo, hi] with m(x) = m (m increasing there): the landing at fixed gas mass."""
        return float(landing(self.content, m, lo, hi))


# ============================================================================ legs
class _Leg:
    """A piece of the path on one branch with fixed gate states.

    kind ``move``: parameter s = d (x - x0) >= 0; ``tail``: s = u = ln(delta0 / delta),
    x = x_e - d delta0 exp(-u); ``hold``: x fixed from t0 on, flows ``hold_flows``.
    Nodes: s, t, dt/ds, D (devices), dD/ds. ``end``: why it ends (``fold``, ``gate``,
    ``continue``, ``table``, ``t1``, None)."""

    def __init__(self, kind, branch, gate, d, x0, t0, d0):
        self.kind, self.branch, self.gate, self.d = kind, branch, gate, d
        self.x0, self.t0, self.D0 = x0, t0, d0
        self.x_e = self.delta0 = None
        self.end = None
        self.hold_flows = None

    def x_of(self, s):
        if self.kind == "move":
            return self.x0 + self.d * s
        if self.kind == "tail":
            return self.x_e - self.d * self.delta0 * np.exp(-s)
        return self.x0 + 0.0 * s

    @property
    def t_end(self):
        return math.inf if self.kind == "hold" else float(self.t[-1])

    @property
    def x_end(self):
        return self.x0 if self.kind == "hold" else float(self.x_of(self.s[-1]))


class _Path:
    """The quasi-static path of a scene from t = 0 to t1: a list of legs, and the cycle."""

    def __init__(self, ctx, t1, points=POINTS, gauss=GAUSS, max_legs=MAX_LEGS):
        self.ctx, self.t1, self.points, self.gauss = ctx, t1, points, gauss
        self.gx, self.gw = _gauss(gauss)
        self.nodes = 0
        self.legs, self.events = [], []
        self.cycle = None  # (first leg index, period, delivered per cycle, closure)
        law = ctx.law
        self.x_a, self.x_b = ctx.folds()
        self.end = ctx.dv_max
        self.has_fold = self.x_a < self.end
        self.m_top = float(ctx.content(self.x_a)) if self.has_fold else math.inf
        self.m_bot = float(ctx.content(self.x_b)) if self.x_b < self.end else -math.inf
        kinks = []
        for level in ctx.kink_pressures():
            kinks.append(ppoly.crossings(law.breaks, law.coeffs, level)[0])
        self.cuts = np.unique(np.concatenate([law.breaks] + kinks + [
            np.asarray(ctx.thresholds, float).ravel()]))
        self.ndev = len(ctx.devices)
        self._build(max_legs)

    # ---------------------------------------------------------------- integrands
    def integrand(self, leg, s):
        """(dt/ds, dD/ds (..., devices), d q) at parameter values s of a leg."""
        ctx = self.ctx
        x = leg.x_of(s)
        p, k = ctx.pressure(x)
        y, dy = ctx.actuator(p)
        mp = np.maximum((k * (ctx.v0 + x + y) + (ctx.p0 + p) * (1.0 + dy * k)) / ctx.rt, 0.0)
        flows = ctx.flows(x, leg.gate, p)
        q = leg.d * ctx.net(flows)
        self.nodes += np.size(s)
        with np.errstate(divide="ignore", invalid="ignore"):
            if leg.kind == "tail":
                tp = mp * (leg.delta0 * np.exp(-s)) / q
            else:
                tp = mp / q
            return tp, flows * tp[..., None], q

    def _fill(self, leg, s_edges):
        """Cumulative quadrature of a leg on the interval edges s_edges (increasing)."""
        h = np.diff(s_edges)
        s_in = s_edges[:-1, None] + h[:, None] * self.gx[None, :]
        tp_in, dp_in, q_in = self.integrand(leg, s_in)
        tp_e, dp_e, q_e = self.integrand(leg, s_edges)
        w = h[:, None] * self.gw[None, :]
        leg.s = s_edges
        leg.t = leg.t0 + np.concatenate(([0.0], np.cumsum(np.sum(w * tp_in, axis=1))))
        leg.D = leg.D0 + np.concatenate((np.zeros((1, self.ndev)),
                                         np.cumsum(np.einsum("kg,kgd->kd", w, dp_in), axis=0)))
        leg.tp, leg.Dp = tp_e, dp_e
        return q_in, q_e

    def _edges(self, length):
        """Interval edges in s on [0, length] for a move leg (cuts and subdivision)."""
        leg_cuts = self._leg_cuts
        a, w = leg_cuts[:-1], np.diff(leg_cuts)
        k = np.maximum(1, np.ceil(w * max(self.points, 1) / length - 1e-9)).astype(int)
        idx = np.repeat(np.arange(k.size), k)
        j = np.arange(idx.size) - np.repeat(np.cumsum(k) - k, k) + 1
        out = np.concatenate(([0.0], a[idx] + w[idx] * j / k[idx]))
        out[-1] = length
        return out

    def _move(self, x, d, branch, gate, target, t, D, kind=None):
        """Legs from x in direction d to ``target`` (or to an equilibrium before it)."""
        leg = _Leg("move", branch, gate, d, x, t, D)
        length = abs(target - x)
        inner = self.cuts[(self.cuts - x) * d > 1e-15 * self.end]
        inner = inner[(target - inner) * d > 1e-15 * self.end]
        self._leg_cuts = np.concatenate(([0.0], np.sort(np.abs(inner - x)), [length]))
        s_edges = self._edges(length)
        q_in, q_e = self._fill(leg, s_edges)
        # first node (edges and interior points in order) where d q <= 0: an equilibrium
        s_all = np.concatenate([s_edges[1:, None],
                                s_edges[:-1, None] + np.diff(s_edges)[:, None] * self.gx]
                               , axis=1)
        q_all = np.concatenate([q_e[1:, None], q_in], axis=1)
        order = np.argsort(s_all, axis=None)
        s_flat, q_flat = s_all.ravel()[order], q_all.ravel()[order]
        bad = np.flatnonzero(q_flat <= 0)
        if not bad.size:
            leg.end = ("gate" if isinstance(kind, tuple) else
                       "fold" if kind in ("fold", "fold_back") else "table")
            return [leg]
        j = bad[0]
        s_hi = s_flat[j]
        s_lo = s_flat[j - 1] if j > 0 else 0.0
        probe = _Leg("move", branch, gate, d, x, t, D)
        if q_flat[j] == 0 and j == 0 and s_hi == 0:
            s_e = 0.0
        else:
            s_e = _root(lambda s: self.integrand(probe, s)[2], s_lo, s_hi)
        x_e = x + d * s_e
        # the tail begins at the last cut before x_e (smooth beyond it), else half-way
        cuts_before = self._leg_cuts[(self._leg_cuts > 0) & (self._leg_cuts < s_e * (1 - 1e-9))]
        s_mid = float(cuts_before[-1]) if cuts_before.size else 0.5 * s_e
        legs = []
        if s_mid > 0:
            first = _Leg("move", branch, gate, d, x, t, D)
            self._leg_cuts = np.concatenate(
                ([0.0], self._leg_cuts[(self._leg_cuts > 0) & (self._leg_cuts < s_mid)], [s_mid]))
            self._fill(first, self._edges(s_mid))
            first.end = "continue"
            legs.append(first)
            t, D = first.t_end, first.D[-1]
        delta0 = s_e - s_mid
        u_max = math.log(max(delta0, 1e-300) / (TAIL_END * self.end))
        if u_max > 0 and s_e > 0:
            tail = _Leg("tail", branch, gate, d, x, t, D)
            tail.x_e, tail.delta0 = x_e, delta0
            self._fill(tail, np.linspace(0.0, u_max, TAIL_PANELS + 1))
            tail.end = "continue"
            legs.append(tail)
            t, D = tail.t_end, tail.D[-1]
        legs.append(self._hold(x_e, branch, gate, t, D))
        return legs

    def _hold(self, x, branch, gate, t, D, flows=None):
        leg = _Leg("hold", branch, gate, 0, x, t, D)
        leg.hold_flows = self.ctx.flows(np.asarray(x), gate) if flows is None else flows
        return leg

    # ---------------------------------------------------------------- the path
    def _direction(self, x, gate):
        q = float(self.ctx.net(self.ctx.flows(np.asarray(x), gate)))
        return 1 if q > 0 else -1 if q < 0 else 0

    def _target(self, x, d, branch):
        """The next stop from x in direction d on the branch, and its kind."""
        if branch == 0:
            hi = self.x_a if self.has_fold else self.end
            hi_kind = "fold" if self.has_fold else "table"
            lo_val, lo_kind = 0.0, "table"
        else:
            hi = self.end
            hi_kind, lo_kind, lo_val = "table", "fold_back", self.x_b
        gates = [(th, j) for j, th in enumerate(self.ctx.thresholds)
                 if (th - x) * d > 0 and lo_val < th < hi]
        if d > 0:
            stop, kind = hi, hi_kind
            for th, j in gates:
                if th < stop:
                    stop, kind = th, ("gate", j)
        else:
            stop, kind = lo_val, lo_kind
            for th, j in gates:
                if th > stop:
                    stop, kind = th, ("gate", j)
        return stop, kind

    def _snap(self, t, x, branch, D):
        """Jump at fixed gas mass to the other branch: (landing x, new branch), or raise."""
        ctx = self.ctx
        if branch == 0:
            m = float(ctx.content(x))
            if self.x_b >= self.end or float(ctx.content(self.end)) < m:
                raise SolverError(self._leaves(t, "the snap lands beyond the end of the table"))
            x_new, kind = ctx.level(m, self.x_b, self.end), "snap"
        else:
            m = float(ctx.content(x))
            if float(ctx.content(0.0)) > m:
                raise SolverError(self._leaves(t, "the snap back lands below dV = 0 (the "
                                                  "chamber empties below the undeformed cap)"))
            x_new, kind = ctx.level(m, 0.0, self.x_a), "snap_back"
        p0, _ = ctx.pressure(x)
        p1, _ = ctx.pressure(x_new)
        self.events.append({"t_s": float(t), "kind": kind, "dv_before_m3": float(x),
                            "dv_after_m3": float(x_new), "p_pa": float(p0),
                            "p_after_pa": float(p1), "gas_mass_kg": m})
        return x_new, 1 - branch

    def _leaves(self, t, why):
        law = self.ctx.law
        return (f"scene '{self.ctx.scene.name}': at t = {t:.6g} s the cap leaves the table of "
                f"law '{law.name}' [0, {law.dv_max * 1e6:.6g}] mL ({why}); extend the law or "
                "change the scene")

    def _gate_event(self, t, x, j, opening):
        p, _ = self.ctx.pressure(x)
        self.events.append({"t_s": float(t), "kind": "vent_open" if opening else "vent_close",
                            "vent": self.ctx.gate_names[j], "p_pa": float(p),
                            "dv_m3": float(x)})

    def _gate_diff(self, old, new, t, x):
        for j, (a, b) in enumerate(zip(old, new)):
            if float(a) != float(b):
                self._gate_event(t, x, j, float(b) > 0)

    def _build(self, max_legs):
        ctx, t1 = self.ctx, self.t1
        x = ctx.start()
        branch, t, D = 0, 0.0, np.zeros(self.ndev)
        gate = tuple(float(g) for g in ctx.gates_at(x))
        landings = []  # (leg index, t, x, branch, D) at each snap landing
        if self.has_fold and x >= self.x_a:  # starts beyond the stability limit: snaps at 0
            x, branch = self._snap(0.0, x, 0, D)
            new = tuple(float(g) for g in ctx.gates_at(x))
            self._gate_diff(gate, new, 0.0, x)
            gate = new
        while True:
            if len(self.legs) > max_legs:
                raise SolverError(f"scene '{ctx.scene.name}': more than {max_legs} branch "
                                  f"pieces before t1 = {t1:g} s without a repeating cycle")
            d = self._direction(x, gate)
            if d == 0:
                self.legs.append(self._hold(x, branch, gate, t, D))
                return
            target, kind = self._target(x, d, branch)
            legs = self._move(x, d, branch, gate, target, t, D, kind)
            self.legs += legs
            last = legs[-1]
            if last.kind == "hold" or last.t_end >= t1:
                return
            t, D, x = last.t_end, last.D[-1], target
            if kind == "table":
                raise SolverError(self._leaves(t, "the net flow drives the cap past the end "
                                                  "of its branch"))
            if isinstance(kind, tuple):  # a gate switches at its threshold
                j = kind[1]
                new = list(gate)
                new[j] = 1.0 - new[j]
                new = tuple(new)
                self._gate_event(t, x, j, new[j] > 0)
                d_new = self._direction(x, new)
                if d_new == -d:  # the gate would chatter: Filippov hold at the threshold
                    fa = ctx.flows(np.asarray(x), gate)
                    fb = ctx.flows(np.asarray(x), new)
                    qa, qb = float(ctx.net(fa)), float(ctx.net(fb))
                    alpha = qa / (qa - qb)
                    self.legs.append(self._hold(x, branch, new, t, D,
                                                (1 - alpha) * fa + alpha * fb))
                    return
                gate = new
                continue
            # a fold: snap (kind "fold" on branch 0, "fold_back" on branch 1)
            x, branch = self._snap(t, x, branch, D)
            new = tuple(float(g) for g in ctx.gates_at(x))
            self._gate_diff(gate, new, t, x)
            gate = new
            for k, tt, xx, bb, DD in landings:
                if bb == branch and abs(xx - x) <= 1e-12 * self.end:
                    self.cycle = (k, t - tt, D - DD, abs(xx - x), tt)
                    return
            landings.append((len(self.legs), t, x, branch, D.copy()))

    # ---------------------------------------------------------------- evaluation
    def _locate(self, t):
        """(leg index, time in the stored legs, cycles added) for times t (array)."""
        t = np.asarray(t, float)
        shift = np.zeros(t.shape)
        if self.cycle is not None:
            _, period, _, _, t_c = self.cycle
            n = np.floor(np.maximum(t - t_c, 0.0) / period)
            beyond = t >= t_c + period
            shift = np.where(beyond, n, 0.0)
            t = t - shift * period
        starts = np.array([leg.t0 for leg in self.legs])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.legs) - 1)
        return idx, t, shift

    def at_times(self, times):
        """Rows of the state at ``times`` (array): x, D, leg index, rate sign, cycles."""
        idx, tl, shift = self._locate(times)
        x = np.empty(tl.shape)
        D = np.empty(tl.shape + (self.ndev,))
        for k in np.unique(idx):
            sel = idx == k
            leg = self.legs[k]
            x[sel], D[sel] = self._invert(leg, tl[sel])
        if self.cycle is not None:
            D = D + shift[:, None] * self.cycle[2]
        return x, D, idx

    def _invert(self, leg, t):
        if leg.kind == "hold":
            return (np.full(t.shape, leg.x0),
                    leg.D0 + (t - leg.t0)[:, None] * leg.hold_flows[None, :])
        s, tn, tp = leg.s, leg.t, leg.tp
        i = np.clip(np.searchsorted(tn, t, side="right") - 1, 0, s.size - 2)
        h = s[i + 1] - s[i]
        t0_, t1_ = tn[i], tn[i + 1]
        d0, d1 = tp[i] * h, tp[i + 1] * h
        d0 = np.where(np.isfinite(d0), d0, 0.0)
        d1 = np.where(np.isfinite(d1), d1, 0.0)
        # the cubic Hermite H(m) of t on the interval, m in [0, 1], inverted by Newton steps
        # kept inside the bracket (a bisection where a step leaves it), from the chord
        lo, hi = np.zeros(t.shape), np.ones(t.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            m = np.clip(np.nan_to_num((t - t0_) / (t1_ - t0_)), 0.0, 1.0)
            for _ in range(HERMITE_STEPS):  # then one Newton step on the exact quadrature
                u = 1.0 - m
                herm = (t0_ * (1 + 2 * m) * u * u + d0 * m * u * u + t1_ * m * m * (3 - 2 * m)
                        - d1 * m * m * u)
                slope = 6 * m * u * (t1_ - t0_) + d0 * u * (1 - 3 * m) + d1 * m * (3 * m - 2)
                below = herm < t
                lo, hi = np.where(below, m, lo), np.where(below, hi, m)
                step = m - (herm - t) / slope
                m = np.where((step > lo) & (step < hi), step, 0.5 * (lo + hi))
        s_star = s[i] + m * h
        # exact quadrature from the node, then one Newton step
        width = s_star - s[i]
        nodes = s[i][:, None] + width[:, None] * self.gx[None, :]
        tp_in, dp_in, _ = self.integrand(leg, nodes)
        w = width[:, None] * self.gw[None, :]
        t_star = tn[i] + np.sum(w * tp_in, axis=1)
        D_star = leg.D[i] + np.einsum("kg,kgd->kd", w, dp_in)
        tp_s, dp_s, _ = self.integrand(leg, s_star)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = (t - t_star) / tp_s
        ok = np.isfinite(step) & (np.abs(step) <= h)
        step = np.where(ok, step, 0.0)
        s_new = np.clip(s_star + step, s[i], s[i + 1])
        step = s_new - s_star
        return leg.x_of(s_new), D_star + step[:, None] * np.where(ok[:, None], dp_s, 0.0)

    def default_rows(self):
        """(t, x, D, leg index) at every node up to t1 (cycles tiled), plus the state at t1."""
        ts, xs, Ds, ks = [], [], [], []
        last = len(self.legs)
        first_cycle = self.cycle[0] if self.cycle else last
        for k, leg in enumerate(self.legs):
            if leg.kind == "hold":
                if k > 0 and self.legs[k - 1].end == "continue":
                    continue
                ts.append(np.array([leg.t0]))
                xs.append(np.array([leg.x0]))
                Ds.append(leg.D0[None, :])
            else:
                start = 1 if k > 0 and self.legs[k - 1].end == "continue" else 0
                ts.append(leg.t[start:])
                xs.append(leg.x_of(leg.s[start:]))
                Ds.append(leg.D[start:])
            ks.append(np.full(ts[-1].size, k))
        t, x = np.concatenate(ts), np.concatenate(xs)
        D, kk = np.concatenate(Ds), np.concatenate(ks)
        if self.cycle is not None:
            _, period, dD, _, t_c = self.cycle
            sel = kk >= first_cycle
            n_rep = math.ceil((self.t1 - t_c) / period) + 1
            reps = np.arange(1, n_rep)
            tc, xc, Dc, kc = t[sel], x[sel], D[sel], kk[sel]
            t = np.concatenate([t] + [tc + r * period for r in reps])
            x = np.concatenate([x] + [xc] * reps.size)
            D = np.concatenate([D] + [Dc + r * dD for r in reps])
            kk = np.concatenate([kk] + [kc] * reps.size)
        keep = t < self.t1
        t, x, D, kk = t[keep], x[keep], D[keep], kk[keep]
        x1, D1, k1 = self.at_times(np.array([self.t1]))
        return (np.concatenate([t, [self.t1]]), np.concatenate([x, x1]),
                np.concatenate([D, D1]), np.concatenate([kk, k1]))

    def event_rows(self):
        """(t, x, D, leg index) before and after each event up to t1 (snaps and gates)."""
        n = len(self.legs)
        k0 = self.cycle[0] if self.cycle is not None else n
        pairs = []  # (before: t, x, D, leg), (after: ...), in cycle
        for k in range(n - 1):
            leg, nxt = self.legs[k], self.legs[k + 1]
            if leg.end == "continue" or leg.kind == "hold":
                continue
            pairs.append(((leg.t_end, leg.x_end, leg.D[-1], k),
                          (nxt.t0, nxt.x0, nxt.D0, k + 1), k >= k0))
        if self.cycle is not None:  # the snap that closes the cycle lands on leg k0
            _, period, dD, _, _ = self.cycle
            leg, first = self.legs[-1], self.legs[k0]
            pairs.append(((leg.t_end, leg.x_end, leg.D[-1], n - 1),
                          (first.t0 + period, first.x0, first.D0 + dD, k0), True))
        rows = []
        reps = 1
        if self.cycle is not None:
            _, period, dD, _, t_c = self.cycle
            reps = math.ceil((self.t1 - t_c) / period) + 1
        for before, after, cyc in pairs:
            for r in range(reps if cyc else 1):
                shift_t = r * self.cycle[1] if cyc else 0.0
                shift_d = r * self.cycle[2] if cyc else 0.0
                for tt, xx, DD, kk in (before, after):
                    rows.append((tt + shift_t, xx, DD + shift_d, kk))
        rows = [row for row in rows if row[0] <= self.t1]
        if not rows:
            return None
        rows.sort(key=lambda row: row[0])  # stable: each (before, after) pair stays in order
        return (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                np.array([r[2] for r in rows]).reshape(len(rows), self.ndev),
                np.array([r[3] for r in rows], int))

    def all_events(self):
        events = [dict(e) for e in self.events]
        if self.cycle is not None:
            _, period, _, _, t_c = self.cycle
            tol = 1e-12 * max(1.0, t_c + period)
            cyc = [e for e in self.events if t_c + tol < e["t_s"] <= t_c + period + tol]
            r = 1
            while t_c + r * period <= self.t1 and cyc:
                events += [{**e, "t_s": e["t_s"] + r * period} for e in cyc]
                r += 1
        return sorted((e for e in events if e["t_s"] <= self.t1), key=lambda e: e["t_s"])


def _check_rows(path, t1, per_cycle_nodes):
    """Refuse, before the cycle of a periodic scene is tiled to t1, more than MAX_POINTS
    output rows (its events, and its nodes when ``per_cycle_nodes``)."""
    if path.cycle is None:
        return
    k0, period, _, _, t_c = path.cycle
    per = 2 * len(path.events) + (sum(1 if leg.kind == "hold" else leg.t.size
                                      for leg in path.legs[k0:]) if per_cycle_nodes else 0)
    rows = (math.ceil((t1 - t_c) / period) + 1) * per
    if rows > MAX_POINTS:
        longest = t_c + period * (MAX_POINTS // per - 1)
        raise SceneError(f"t1 = {t1:g} s repeats the {period:.4g} s cycle to about {rows:,} "
                         f"output rows, more than the limit of {MAX_POINTS:,}; use t1 <= "
                         f"{longest:.4g} s")


# ============================================================================ public API
def simulate_quasistatic(scene, t1=None, save_at=None, *, points=POINTS, gauss=GAUSS):
    """Simulate an eligible one-chamber ``scene`` (:func:`quasistatic_eligible`) from 0 to
    ``t1`` [s] by quadrature (module docstring); a
    :class:`~metacap_sim.result_table.SimulationResult` with ``model="quasistatic"``,
    ``solver="quadrature"`` and the one-chamber series keys.

    Output times: every quadrature node (``points`` intervals at least per branch piece, the
    cycle of a periodic scene repeated to t1) plus t1; or ``save_at`` (times in [0, t1])
    exactly, plus the event points. At a snap both the state at the onset and the landing are
    given at the same time (as the hybrid model does); ``cap_rate`` = q/m' is +-inf at the
    onset (m' = 0 there) and 0 while held at an equilibrium. ``gauss``: Gauss-Legendre points
    per interval. Raises SceneError for an ineligible scene, SolverError if the cap leaves its
    table before t1.
    """
    from ..result_table import LazyMapping, SimulationResult

    start = time.perf_counter()
    ctx = _require(scene)
    t1 = float(scene.t1 if t1 is None else as_positive(t1, "t1", "s"))
    points, gauss = as_count(points, "points"), as_count(gauss, "gauss")
    ts = None if save_at is None else as_times(save_at, t1)
    path = _Path(ctx, t1, points, gauss)
    _check_rows(path, t1, per_cycle_nodes=ts is None)
    ev = path.event_rows()
    if ts is None:
        t, x, D, kk = path.default_rows()  # the event points are nodes already
    else:
        if ev is not None:
            ts = ts[~np.isin(ts, ev[0])]
        x, D, kk = path.at_times(ts)
        t = ts
        if ev is not None:
            t = np.concatenate([t, ev[0]])
            x, D, kk = np.concatenate([x, ev[1]]), np.concatenate([D, ev[2]]), \
                np.concatenate([kk, ev[3]])
            order = np.argsort(t, kind="stable")
            # at equal times keep the event pairs in their (before, after) order
            t, x, D, kk = t[order], x[order], D[order], kk[order]
    series = _series(path, t, x, D, kk)
    _check_table(ctx, series)
    at_t1 = None
    if t[-1] < t1:  # the output times stop short of t1: the state there for ``final``
        at_t1 = _series(path, np.array([t1]), *path.at_times(np.array([t1])))
    events = path.all_events()
    # with the ODE levels' cost keys: the quadrature intervals as its steps, nothing compiled
    stats = {"points": int(t.size), "run_s": time.perf_counter() - start,
             "legs": len(path.legs), "integrand_evaluations": int(path.nodes),
             "gauss": gauss, "min_intervals": points, "steps": int(path.nodes) // gauss,
             "rejected_steps": 0, "compile_s": 0.0}
    if path.cycle is not None:
        stats.update(period_s=float(path.cycle[1]), cycle_closure_m3=float(path.cycle[3]),
                     cycle_start_s=float(path.cycle[4]))
    return SimulationResult(scene=scene.name, model="quasistatic", solver="quadrature", t1=t1,
                            series=series, events=events, stats=stats,
                            folds=LazyMapping(lambda: _folds(path)), device_names=ctx.names,
                            at_t1=at_t1)


def _series(path, t, x, D, kk):
    ctx = path.ctx
    p, m, mp, y = ctx.state(x)
    n = t.size
    gates = np.zeros((n, len(ctx.gate_names)))
    flows = np.empty((n, path.ndev))
    rate = np.empty(n)
    for k in np.unique(kk):
        sel = kk == k
        leg = path.legs[k]
        gates[sel] = np.asarray(leg.gate, float)[None, :] if leg.gate else gates[sel]
        if leg.kind == "hold":
            flows[sel] = leg.hold_flows
            rate[sel] = 0.0
        else:
            flows[sel] = ctx.flows(x[sel], leg.gate, p[sel])
            with np.errstate(divide="ignore", invalid="ignore"):
                rate[sel] = ctx.net(flows[sel]) / mp[sel]
    # the onset of each snap: m' = 0, dx/dt diverges
    for k, leg in enumerate(path.legs):
        if leg.end == "fold":
            at = (kk == k) & (np.abs(x - leg.x_end) <= 1e-13 * ctx.dv_max)
            rate[at] = math.inf * leg.d
    series = {"t": t, "p_gauge": p, "cap_dv": x, "cap_rate": rate, "cap_accel": np.zeros(n),
              "actuator_dv": y, "gas_mass": m, "temperature": np.full(n, float(ctx.t0)),
              "flows": flows, "delivered": D, "volume": ctx.v0 + x + y}
    if ctx.gate_names:
        series["gates"] = gates
    return series


def _check_table(ctx, series):
    act = ctx.scene.actuator
    if act is not None and np.any(series["actuator_dv"] > act.law.dv_max * (1 + 1e-9)):
        k = int(np.flatnonzero(series["actuator_dv"] > act.law.dv_max * (1 + 1e-9))[0])
        raise SolverError(f"scene '{ctx.scene.name}': at t = {series['t'][k]:.6g} s the "
                          f"actuator volume leaves the table of law '{act.law.name}' (max "
                          f"{act.law.dv_max * 1e6:.6g} mL)")


def _folds(path):
    ctx = path.ctx
    m_ref = float(ctx.p0 + ctx.prm["chamber.pressure"]) * float(ctx.v0) / float(ctx.rt)
    up = down = math.nan
    if path.has_fold and path.x_b < path.end and float(ctx.content(path.end)) >= path.m_top:
        up = ctx.level(path.m_top, path.x_b, path.end)
    if path.has_fold and path.x_b < path.end:
        lo = -0.5 * path.end
        if float(ctx.content(lo)) <= path.m_bot:
            down = ctx.level(path.m_bot, lo, path.x_a)
    return {"x_a_m3": path.x_a, "x_b_m3": path.x_b,
            "m_top_kg": path.m_top if path.has_fold else 1e30 * m_ref,
            "m_bottom_kg": path.m_bot if path.x_b < path.end else -1e30 * m_ref,
            "landing_up_m3": up, "landing_down_m3": down}


# ============================================================================ sweeps
def opening_times(scene, parameter=None, values=None, *, gauss=SHARED_GAUSS):
    """First snap times [s] of ``scene`` for each value of ``parameter`` (a name of
    :meth:`Scene.parameters`, e.g. ``"chamber.volume"``; None: the scene itself), as an
    array; inf where the cap never snaps (no unstable interval, or an equilibrium on the
    rising branch, e.g. a pump stalling below the fold pressure).

    Vectorised over the designs: the quadrature nodes are the Gauss-Legendre points of the
    law's pieces, shared by every design, so the law (and actuator) is evaluated once; the
    cumulative sums T(x) = integral_0^x m'/q are then read at each design's start x0 and
    stability limit x_a (a partial Gauss rule on the piece that holds each). Every value is
    validated as a scene (:meth:`Scene.with_parameter`). Gated vents are honoured (the rule is
    split at the thresholds); device kinks inside a piece are not break points here, so a
    kink below the fold (an orifice choking, say) costs accuracy (~1e-8 relative) compared with
    :func:`simulate_quasistatic`.
    """
    _require(scene)
    prm = scene.parameters()
    if parameter is None:
        n = 1
    else:
        vals = _design_values(scene, parameter, np.atleast_1d(
            as_array(values, f"opening_times {parameter}", "SI units")), "opening_times")
        n = vals.size
        prm = dict(prm)
        prm[parameter] = vals[:, None]
    ctx = _Context(scene, prm)
    gx, gw = _gauss(as_count(gauss, "gauss"))
    law = ctx.law
    # ---- start and stability limit per design, shape (n, 1)
    x0 = _starts(ctx, n)
    def slope(x):  # m'(x) of every design, shape (n, ...)
        return np.broadcast_to(ctx.slope(x), np.broadcast_shapes(np.shape(x), (n, 1)))

    x_a, _, has, _ = unstable_interval(slope, ctx.grid, ctx.dv_max)
    # ---- shared nodes on the law's pieces
    b = law.breaks
    h = np.diff(b)
    xn = (b[:-1, None] + h[:, None] * gx[None, :]).ravel()[None, :]
    wn = (h[:, None] * gw[None, :]).ravel()
    law_n = ctx.law_at(xn)
    pn = law_n[0]
    mp_n = ctx.by_blocks(lambda part: np.atleast_2d(part.slope(xn, law_n)), xn.size)
    mp_n = mp_n.reshape(-1, h.size, gx.size)
    th = [np.broadcast_to(np.asarray(t, float), (n, 1)) for t in ctx.thresholds]
    cuts = np.sort(np.concatenate([x0] + [np.clip(t, x0, x_a) for t in th] + [x_a], axis=1),
                   axis=1)
    total = np.zeros(n)
    stuck = np.zeros(n, bool)
    piece = lambda x: np.clip(np.searchsorted(b, x, side="right") - 1, 0, b.size - 2)
    for j in range(cuts.shape[1] - 1):
        c_lo, c_hi = cuts[:, j:j + 1], cuts[:, j + 1:j + 2]
        mid = 0.5 * (c_lo + c_hi)
        gate = tuple((mid > t) * 1.0 for t in th)
        q_n = np.atleast_2d(ctx.net(ctx.flows(xn, gate, pn)))
        if q_n.shape[0] == 1:  # the flows do not depend on the design: cheap checks
            bad_x = xn[0][q_n[0] <= 0]
            k = np.minimum(np.searchsorted(bad_x, c_lo[:, 0]), max(bad_x.size - 1, 0))
            stuck |= (bad_x.size > 0) & (bad_x[k] >= c_lo[:, 0]) & (bad_x[k] <= c_hi[:, 0]) \
                if bad_x.size else False
        else:
            inside = (xn >= c_lo) & (xn <= c_hi)
            stuck |= np.any(inside & (q_n <= 0), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(q_n > 0, wn / q_n, 0.0).reshape(-1, h.size, gx.size)
        f = np.broadcast_to(_piece_sums(mp_n, g), (n, h.size))
        cum = np.concatenate([np.zeros((n, 1)), np.cumsum(f, axis=1)], axis=1)

        def T(x, gate=gate, cum=cum):
            i = piece(x)  # (n, 1)
            left = b[i]
            width = x - left
            nodes = left + width * gx[None, :]
            q = np.broadcast_to(ctx.net(ctx.flows(nodes, gate)), nodes.shape)
            mp = np.broadcast_to(ctx.slope(nodes), nodes.shape)
            bad = np.any(q <= 0, axis=1) & (width[:, 0] > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                part = np.sum(np.where(q > 0, mp / q, 0.0) * gw[None, :], axis=1) * width[:, 0]
            return np.take_along_axis(cum, i, axis=1)[:, 0] + part, bad

        t_hi, bad_hi = T(c_hi)
        t_lo, bad_lo = T(c_lo)
        total += t_hi - t_lo
        stuck |= (bad_hi | bad_lo) & (c_hi[:, 0] > c_lo[:, 0])
    out = np.where(has & ~stuck, total, math.inf)
    return np.where(has & (x0[:, 0] >= x_a[:, 0]), 0.0, out)


def _piece_sums(a, b):
    """sum_k a[d, p, k] b[d, p, k] (designs d, pieces p, Gauss points k), either factor with
    one row for every design, without the product as a temporary."""
    if a.shape[0] == b.shape[0]:
        return np.einsum("dpk,dpk->dp", a, b)
    return np.einsum("dpk,pk->dp", a, b[0]) if b.shape[0] == 1 else \
        np.einsum("pk,dpk->dp", a[0], b)


def _design_values(scene, parameter, vals, caller):
    """The values of a sweep of ``parameter`` (a path of :meth:`Scene.parameters`) as a 1-D
    float array, validated as scenes: every check of a scene's number is an interval
    (a < v < b, the rest fixed), so the scenes of the smallest and largest values
    (:meth:`Scene.with_parameter`) stand for all of them. SceneError naming
    ``parameter[i]`` for a refused value."""
    from ..errors import InputTypeError, MetacapError
    from ..network.scene import check_path

    check_path(parameter, scene.parameters())
    if vals.ndim != 1 or not vals.size:
        raise SceneError(f"{caller} {parameter}: got {vals.size} value(s) of shape "
                         f"{vals.shape}; pass a 1-D sequence of at least one number")
    if not np.all(np.isfinite(vals)):
        i = int(np.flatnonzero(~np.isfinite(vals))[0])
        raise SceneError(f"{caller} {parameter}[{i}] = {vals[i]}: not a finite number")
    for i in sorted({int(np.argmin(vals)), int(np.argmax(vals))}):
        try:
            scene.with_parameter(parameter, float(vals[i]))
        except InputTypeError:
            raise
        except MetacapError as err:
            raise SceneError(f"{caller} {parameter}[{i}] = {vals[i]:g}: {err}") from None
    return vals.astype(float)


def _starts(ctx, n):
    """Start cap volume x0 [m^3] of each of ``n`` designs, shape (n, 1): in equilibrium with
    the initial gauge pressure on the rising branch (0 for P = 0)."""
    p_init = np.broadcast_to(np.asarray(ctx.prm["chamber.pressure"], float), (n, 1))
    if not np.any(p_init > 0):
        return np.zeros((n, 1))
    peaks = _peaks(ctx.law)
    top = peaks[0].dv if peaks else ctx.dv_max
    return find_root(lambda x: ctx.pressure(x)[0] - p_init, np.zeros((n, 1)),
                     np.full((n, 1), top))


class _Quadrature:
    """t(x) = integral m'/q ds of ``n`` designs at once (no gates), on nodes shared by all of
    them: ``gauss`` Gauss-Legendre points on each piece between the law's break points and
    the device kinks common to every design. ``cum`` [s] holds t at the piece ends (rows:
    designs, or one row when the integrand does not depend on the design), ``bad`` the
    pieces with a node where q <= 0 (an equilibrium, outside the quadrature's reach). The
    nodes are evaluated by blocks of designs (:meth:`_Context.by_blocks`)."""

    def __init__(self, ctx, n, cuts, gauss):
        self.ctx, self.n, self.cuts = ctx, n, cuts
        self.gx, self.gw = _gauss(gauss)
        h = np.diff(cuts)
        xn = (cuts[:-1, None] + h[:, None] * self.gx[None, :]).ravel()[None, :]
        wn = (h[:, None] * self.gw[None, :]).ravel()
        law = ctx.law_at(xn)
        slope = ctx.by_blocks(lambda part: np.atleast_2d(part.slope(xn, law)), xn.size)
        q = np.atleast_2d(ctx.net(ctx.flows(xn, (), law[0])))
        with np.errstate(divide="ignore"):
            w = np.where(q > 0, wn / q, 0.0)
        sums = _piece_sums(slope.reshape(-1, h.size, gauss), w.reshape(-1, h.size, gauss))
        bad = ~(q > 0).reshape(-1, h.size, gauss).all(axis=2)
        self.cum = np.concatenate([np.zeros((sums.shape[0], 1)), np.cumsum(sums, axis=1)],
                                  axis=1)
        self.bad = np.concatenate([np.zeros((bad.shape[0], 1), int),
                                   np.cumsum(bad.astype(int), axis=1)], axis=1)

    def rate(self, x):
        """dt/dx = m'/q [s/m^3] at x (designs, ...), 0 where q <= 0."""
        ctx = self.ctx
        q = ctx.net(ctx.flows(x, ()))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.broadcast_to(np.where(q > 0, ctx.slope(x) / np.where(q > 0, q, 1.0), 0.0),
                                   np.broadcast_shapes(np.shape(x), (self.n, 1)))

    def piece(self, x):
        return np.minimum(np.maximum(np.searchsorted(self.cuts, x, side="right") - 1, 0),
                          self.cuts.size - 2)

    def rows(self, table, i):
        """table[design, i] for the index i (designs, m) of each design."""
        return table[np.arange(self.n)[:, None] % table.shape[0], i]

    def t(self, x):
        """(t(x) [s], dt/dx) at the points x (designs, m): the sums to each x's piece and a
        Gauss rule on the rest of it."""
        i = self.piece(x)
        left = self.cuts[i]
        width = x - left
        nodes = (left[..., None] + width[..., None] * self.gx).reshape(self.n, -1)
        rate = self.rate(np.concatenate([nodes, x], axis=1))
        m = x.shape[1]
        part = rate[:, :-m].reshape(self.n, m, self.gx.size) @ self.gw
        return self.rows(self.cum, i) + width * part, rate[:, -m:]

    def clear(self, lo, hi):
        """True where q > 0 on every piece from x = lo to one piece beyond x = hi (n,), so
        that no equilibrium lies in or next to the stretch [lo, hi]."""
        i, j = self.piece(lo), np.minimum(self.piece(hi) + 2, self.cuts.size - 1)
        return self.rows(self.bad, j[:, None])[:, 0] == self.rows(self.bad, i[:, None])[:, 0]

    def solve(self, start, stop, target):
        """x in [start, stop] with t(x) = target (n,), t rising there: the first piece from
        start's on whose end t reaches target (stop's piece if none before it does), then
        Newton steps on the piece's Gauss rule, to a step below 1e-10 dV_max (Newton's
        error after it is of the order of its square)."""
        k = np.arange(self.cuts.size - 1)
        i0, i1 = self.piece(start), self.piece(stop)
        cum = np.broadcast_to(self.cum, (self.n, self.cum.shape[1]))[:, 1:]
        reach = (k >= i0[:, None]) & (k < i1[:, None]) & (cum >= target[:, None])
        i = np.where(reach.any(axis=1), np.argmax(reach, axis=1), i1)
        lo = np.where(i == i0, start, self.cuts[i])
        hi = np.where(i == i1, stop, self.cuts[i + 1])
        t_lo, t_hi = self.t(np.stack([lo, hi], axis=1))[0].T
        with np.errstate(divide="ignore", invalid="ignore"):
            x = lo + (hi - lo) * np.clip(np.nan_to_num((target - t_lo) / (t_hi - t_lo)), 0, 1)
        for _ in range(12):
            t_x, rate = (v[:, 0] for v in self.t(x[:, None]))
            with np.errstate(divide="ignore", invalid="ignore"):
                step = np.nan_to_num((target - t_x) / rate)
            x_new = np.minimum(np.maximum(x + step, lo), hi)
            done = np.all(np.abs(x_new - x) <= 1e-10 * self.ctx.dv_max)
            x = x_new
            if done:
                break
        return x


def _shared_cuts(ctx, n):
    """(cuts, kinks): the law's break points with the device kinks (:meth:`_Context.kink_pressures`)
    that every design shares; ``kinks`` (designs, k) the x [m^3] of the kinks that differ
    between designs (NaN where a design has fewer), which the shared nodes cannot resolve."""
    law = ctx.law
    shared, own = [law.breaks], [[] for _ in range(n)]
    if ctx.act is not None:  # y(P(x)) has a kink where P(x) meets a break of the actuator law
        shared.append(_law_volumes(law, ctx.act.law.pressure(ctx.act.law.breaks)))
    for level in ctx.kink_pressures():
        levels = np.broadcast_to(np.ravel(level), (n,))
        if np.all(levels == levels[0]):
            shared.append(ppoly.crossings(law.breaks, law.coeffs, levels[0])[0])
            continue
        for j, value in enumerate(levels):
            own[j] += list(ppoly.crossings(law.breaks, law.coeffs, value)[0])
    kinks = np.full((n, max(len(k) for k in own)), np.nan)
    for j, k in enumerate(own):
        kinks[j, :len(k)] = k
    return np.unique(np.concatenate(shared)), kinks


def _law_volumes(law, pressures):
    """Every x [m^3] in the table of ``law`` where P(x) equals one of ``pressures`` [Pa]: the
    roots on each monotone piece of the law (:func:`metacap_sim.physics.content.branch_volume`,
    vectorised over the pressures)."""
    ends = np.concatenate(([0.0], ppoly.turns(law.breaks, law.coeffs)[0], [law.dv_max]))
    out = [branch_volume(law, pressures, lo, hi) for lo, hi in zip(ends[:-1], ends[1:])]
    xs = np.concatenate(out)
    return xs[np.isfinite(xs) & (xs >= 0)]


def sweep_quasistatic(scene, t1, parameter, values, save_at=None):
    """:func:`simulate_quasistatic` of ``scene`` with the number at ``parameter`` (a path of
    :meth:`Scene.parameters`) set to each of ``values``, in one vectorised pass; a list of
    :class:`~metacap_sim.result_table.SimulationResult`, one per value, with the events,
    ``folds`` and ``final`` of that value's run, each series built on first use (by that
    value's :func:`simulate_quasistatic`).

    The pass (NumPy arrays over the designs, no gates): each design's start x0, stability
    limits x_a, x_b (:func:`metacap_sim.physics.content.unstable_interval`) and landing at fixed gas
    mass; the time on the branches t(x) = integral m'/q ds on Gauss-Legendre nodes shared by
    every design (the law's pieces, as :func:`opening_times`), so the snap time is
    t(x_a) - t(x0) and the state at t1 the root of t(x) = t(x_t) + t1 - t_snap on the
    upper branch (t(x) = t(x0) + t1 on the rising one when the cap has not snapped by t1).
    A design the pass cannot answer exactly (an equilibrium next to its path, a kink of its
    own inside it, a snap that leaves the table or starts at t = 0, more than one unstable
    interval) and every design of a scene with gated vents run :func:`simulate_quasistatic`
    instead. Values are validated as scenes (:func:`_design_values`)."""
    from ..result_table import LazyMapping, SimulationResult

    start = time.perf_counter()
    _require(scene)
    t1 = float(scene.t1 if t1 is None else as_positive(t1, "t1", "s"))
    ts = None if save_at is None else as_times(save_at, t1)
    vals = _design_values(scene, parameter, as_array(values, f"sweep {parameter}", "SI units"),
                          "sweep")
    n = vals.size

    def single(i):
        return simulate_quasistatic(scene.with_parameter(parameter, float(vals[i])), t1,
                                    save_at=ts)

    if scene.gates:
        return [single(i) for i in range(n)]
    prm = dict(scene.parameters())
    prm[parameter] = vals[:, None]
    ctx = _Context(scene, prm)
    out = _sweep_pass(ctx, n, t1)
    share = (time.perf_counter() - start) / n
    stats = {"run_s": share, "designs": n, "gauss": SHARED_GAUSS, "rejected_steps": 0,
             "compile_s": 0.0}
    columns = {key: value.tolist() for key, value in out.items()}
    results = []
    for i in range(n):
        if not columns["fast"][i]:
            results.append(single(i))
            continue
        row = {key: value[i] for key, value in columns.items()}
        events = [{"t_s": row["t_snap"], "kind": "snap", "dv_before_m3": row["x_a_m3"],
                   "dv_after_m3": row["x_t"], "p_pa": row["p_a"], "p_after_pa": row["p_t"],
                   "gas_mass_kg": row["m_top"]}] if row["snapped"] else []
        at_t1 = {key: (row[name],) for key, name in (
            ("t", "t1"), ("p_gauge", "p1"), ("cap_dv", "x1"), ("actuator_dv", "y1"),
            ("gas_mass", "m1"), ("temperature", "temperature"), ("volume", "volume"))}
        folds = LazyMapping(lambda i=i, row=row: {
            **{key: row[key] for key in FOLD_KEYS},
            "landing_down_m3": _landing_down(ctx.rows(slice(i, i + 1)), row)})
        results.append(SimulationResult(
            scene=scene.name, model="quasistatic", solver="quadrature", t1=t1,
            series=LazyMapping(lambda i=i: single(i).series), events=events, stats=dict(stats),
            folds=folds, device_names=ctx.names, at_t1=at_t1))
    return results


FOLD_KEYS = ("x_a_m3", "x_b_m3", "m_top_kg", "m_bottom_kg", "landing_up_m3")


def _landing_down(ctx, row):
    """The landing of the snap back [m^3] of the one design of ``ctx``: where the content
    returns to its minimum m_bot on the rising branch, in [-dV_max/2, x_a] (NaN where there
    is none), as :func:`_folds` finds it."""
    lo = np.array([-0.5 * ctx.dv_max])
    if not row["has_fold"] or row["x_b_m3"] >= ctx.dv_max or \
            float(ctx.content(lo[:, None])[0, 0]) > row["m_bot"]:
        return math.nan
    return float(landing(lambda x: ctx.content(x[:, None])[:, 0], np.array([row["m_bot"]]), lo,
                         np.array([row["x_a_m3"]]))[0])


def _sweep_pass(ctx, n, t1):
    """The vectorised pass of :func:`sweep_quasistatic` over the ``n`` designs of ``ctx``:
    arrays (n,) of the stability limits and landings (``folds`` keys), the snap (t_snap,
    x_t, p_a, p_t, m_top, snapped), the state at t1 (x1, p1, y1, m1, volume, temperature)
    and ``fast``: the pass answers the design exactly (else it runs one by one)."""
    end = ctx.dv_max

    def per_design(value):  # a number or an array of the designs (n, 1) as (n,)
        return np.broadcast_to(np.ravel(value), (n,))

    def content(x):
        return per_design(ctx.content(x[:, None]))

    x0 = _starts(ctx, n)[:, 0]
    falling = np.atleast_2d(ctx.slope(ctx.grid)) < 0
    runs = np.count_nonzero(falling[:, 1:] & ~falling[:, :-1], axis=1) + falling[:, 0]
    x_a, x_b, has, lands = (per_design(v) for v in unstable_interval(ctx.slope, ctx.grid, end))
    m_top, m_bot = content(x_a), content(x_b)
    up = has & lands & (content(np.full(n, end)) >= m_top)
    x_t = landing(content, m_top, x_b, np.full(n, end))
    # ---- time along the branches: to the fold, then from the landing to t1
    cuts, kinks = _shared_cuts(ctx, n)
    quad = _Quadrature(ctx, n, cuts, SHARED_GAUSS)
    t_x0, t_xa, t_xt, t_end = quad.t(np.stack([x0, x_a, x_t, np.full(n, end)], axis=1))[0].T
    t_snap = np.where(has, t_xa - t_x0, math.inf)
    snapped = has & (t_snap < t1)
    stop = np.where(has & ~snapped, x_a, end)
    target = np.where(snapped, t_xt - t_snap, t_x0) + t1
    x1 = quad.solve(np.where(snapped, x_t, x0), stop, target)
    own_kink = np.zeros(n, bool)
    for k in kinks.T:
        own_kink |= (k >= x0) & (k <= np.where(snapped, x_a, x1))
        own_kink |= snapped & (k >= x_t) & (k <= x1)
    fast = ((runs <= 1) & (np.where(has & ~snapped, t_xa, t_end) >= target) & ~own_kink
            & ~(has & (x0 >= x_a)) & (up | ~snapped)
            & quad.clear(x0, np.where(has, x_a, x1)) & (quad.clear(x_t, x1) | ~snapped))
    p1, m1, _, y1 = (per_design(v) for v in ctx.state(x1[:, None]))
    m_ref = per_design((ctx.p0 + ctx.prm["chamber.pressure"]) * ctx.v0 / ctx.rt)
    return {"fast": fast, "snapped": snapped, "t_snap": t_snap, "x_t": x_t, "m_top": m_top,
            "p_a": per_design(ctx.pressure(x_a[:, None])[0]),
            "p_t": per_design(ctx.pressure(x_t[:, None])[0]),
            "t1": np.full(n, t1), "x1": x1, "p1": p1, "y1": y1, "m1": m1,
            "volume": per_design(ctx.v0) + x1 + y1, "temperature": per_design(ctx.t0),
            "x_a_m3": x_a, "x_b_m3": x_b, "m_top_kg": np.where(has, m_top, 1e30 * m_ref),
            "m_bottom_kg": np.where(has & lands, m_bot, -1e30 * m_ref),
            "landing_up_m3": np.where(up, x_t, math.nan), "has_fold": has, "m_bot": m_bot}
