"""Several caps on one gas node, quasi-statically: the reference path as the content rises.

A node of volume V0 [m^3] carries N elements (caps, or actuators of any law shape), each with
its P-V law P_i(x_i) [Pa gauge, x_i m^3]; all sit at the node's gauge pressure P, the gas at
p = P0 + P in V = V0 + sum x_i, with the content C = p V^n [Pa m^(3n)] (DESIGN.md section 1).
Each element is held on a monotone piece of its law (its branch: cut at its peaks and
valleys). Equilibrium and stability (:mod:`metacap_sim.physics.content`):

    P_i(x_i) = P  (all i),    (P0 + P) (V0 + sum x_i)^n = C,
    stable  <=>  g_N = P_k' (V + n p sum_{j != k} 1/P_j') + n p > 0, at most one P_i' <= 0.

The path in C (fed slowly, C rising):

- while every element rises, P rises with C (dC/dP = V^(n-1) (V + n p sum 1/P_i') > 0): the
  leg runs in P up to the lowest top (peak) of the elements' branches; the element that
  reaches its peak first goes on to its falling branch, stable there (g_N = n p at the peak);
  two or more reaching their peaks at the same pressure are unstable at once (the mode
  x_i - x_j has zero stiffness there and a negative one beyond): the first of them snaps;
- while one element k falls, the leg runs in x_k: the reduced content C_k(x_k) (the others
  on their branches at P_k(x_k)) rises while g_N > 0; the node snaps at the first maximum of
  C_k (g_N = 0), or k reaches its valley and rises again;
- a snap of k at fixed content C_s: k jumps to the first x beyond the onset where C_k returns
  to C_s rising (:func:`content.node_landing`); the others follow the pressure on their
  branches (P drops: they deflate).

So the first element to reach a peak is the one with the lowest peak pressure, but it snaps
only if g_N reaches 0 on its falling branch; where the stiff gas of a small V0 keeps g_N > 0
along all of it (against the other elements' compliance, which enlarges the effective volume),
it crosses it without a snap and a higher-peak element snaps first; this is the only way a
higher peak snaps first. An isothermal node fed by a constant mass flow q [kg/s] has
C = m R T = C0 + q R T t, so the time of any state is t = (C - C0) / (q R T); fed by a source
q(p) (a pump's curve), t = integral dC / (R T q(p)) is a quadrature along the path, in the
leading element's volume on each leg, by Gauss-Legendre between the laws' break points
(:func:`fill_node`). The path in content does not depend on the feed.

Laws are continued below their tables by their slope at 0 (a cap drawn in at P < 0). Not
modelled: cascades (a snap or a falling leg that pushes another element off its branch, e.g.
an everted cap below its valley pressure: SolverError), the reverse path (C falling) and the
approach to a stalled source's equilibrium (SolverError if it comes before t1).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..physics.content import (branch_volume, content_slope, gas_content, node_landing,
                               unstable_interval)
from ..errors import SceneError, SolverError
from ..inputs import as_count, as_positive
from ..numerics import find_root, law_grid
from ..units import P_ATM, R_AIR, T_REF

MAX_LEGS = 200


@dataclass(frozen=True)
class NodeSnap:
    """One snap of the node (SI): ``element`` the index of the law that jumps, ``content`` C_s
    [Pa m^(3n)] at the onset, gauge pressures ``p_before``, ``p_after`` [Pa], every element's
    volume ``dv_before``, ``dv_after`` [m^3]; ``t_s`` [s] for a fed isothermal node."""

    element: int
    content: float
    p_before: float
    p_after: float
    dv_before: tuple
    dv_after: tuple
    t_s: float | None = None


@dataclass(frozen=True)
class NodePath:
    """The quasi-static path of a node: ``content`` [Pa m^(3n)], ``p_gauge`` [Pa], ``dv``
    [m^3] (rows: states, columns: elements) with each snap as two rows at one content
    (onset, landing); ``snaps`` the :class:`NodeSnap` events in order; ``t`` [s] or None."""

    content: np.ndarray
    p_gauge: np.ndarray
    dv: np.ndarray
    snaps: tuple
    t: np.ndarray | None = None


class _Element:
    """One law and its branches: the monotone pieces [cuts[j], cuts[j+1]] of P(x)."""

    def __init__(self, law, index):
        self.law, self.index = law, index
        f = law.features()
        cuts = sorted({0.0, law.dv_max, *(e.dv for e in (*f.peaks, *f.valleys))})
        self.cuts = np.array(cuts)
        self.rising = np.diff(law.pressure(self.cuts)) > 0
        if not self.rising[0]:
            raise SceneError(f"element {index} (law '{law.name}'): its law falls from dV = 0; "
                             "a node element must start on a rising branch")

    def piece(self, b):
        return float(self.cuts[b]), float(self.cuts[b + 1])

    def volume(self, p, b, clamp=False):
        """x(P) on branch b [m^3]; off it NaN, or (``clamp``) the branch's end nearest in P."""
        lo, hi = self.piece(b)
        x = branch_volume(self.law, p, lo, hi)
        if not clamp:
            return x
        p_lo = self.law.pressure(lo)
        near_lo = np.abs(np.asarray(p) - p_lo) < np.abs(np.asarray(p) - self.law.pressure(hi))
        return np.where(np.isnan(x), np.where(near_lo, lo, hi), x)

    def pressure(self, x):
        """P(x) [Pa], continued below the table by its slope at 0."""
        x = np.asarray(x, float)
        inside = self.law.pressure(np.clip(x, 0.0, self.law.dv_max))
        return np.where(x < 0, self.law.pressure(0.0) + self.law.stiffness(0.0) * x, inside)

    def stiffness(self, x):
        """P'(x) [Pa/m^3], the slope at 0 below the table."""
        return self.law.stiffness(np.clip(x, 0.0, self.law.dv_max))


class _Node:
    def __init__(self, laws, v0, n, p0):
        self.el = [_Element(law, i) for i, law in enumerate(laws)]
        self.v0, self.n, self.p0 = v0, n, p0

    def slaved(self, p, branches, skip, clamp=False):
        """Volumes [m^3] (shape p.shape + (N,)) of all elements but ``skip`` on their
        branches at the gauge pressure ``p``; column ``skip`` zero."""
        p = np.asarray(p, float)
        cols = [np.zeros(p.shape) if e.index == skip else
                e.volume(p, branches[e.index], clamp) for e in self.el]
        return np.stack(cols, axis=-1)

    def compliance(self, x, skip):
        """sum_{j != skip} 1/P_j'(x_j) [m^3/Pa] of elements held on rising branches (P_j' >= 0:
        one at the foot of its branch, a valley, counts as infinitely compliant)."""
        return sum(1.0 / np.maximum(e.stiffness(x[..., e.index]), 1e-30) for e in self.el
                   if e.index != skip)

    def reduced(self, k, branches, clamp=False):
        """C_k(x) and dC_k/dx of element k at x with the others slaved (module docstring);
        ``clamp``: the others held at their branch ends where P_k(x) lies beyond them (the
        landing's sign test, :func:`content.node_landing`)."""
        lead = self.el[k]

        def state(x):
            p = lead.pressure(x)
            xs = self.slaved(p, branches, k, clamp)
            return p, xs, self.v0 + x + xs.sum(axis=-1)

        def content(x):
            p, _, v = state(x)
            return gas_content(self.p0 + p, v, self.n)

        def slope(x):
            p, xs, v = state(x)
            k_x = lead.stiffness(x)
            return content_slope(self.p0 + p, v, k_x, 1.0 + k_x * self.compliance(xs, k),
                                 self.n)

        return content, slope, state


def _check(laws, v0, n, p0):
    if not isinstance(laws, (list, tuple)) or not laws:
        raise SceneError(f"laws: got {laws!r}; pass a list of one or more P-V laws")
    v0 = as_positive(v0, "node volume V0", "m^3")
    n = as_positive(n, "polytropic index n", "")
    p0 = as_positive(p0, "ambient pressure P0", "Pa")
    return v0, n, p0


def follow_node(laws, v0, content_end, *, n=1.0, p0=P_ATM, points=200):
    """The quasi-static path (:class:`NodePath`) of a node of volume ``v0`` [m^3] carrying
    elements of ``laws`` (a list of P-V laws), from P = 0 with every element undeformed
    (C0 = P0 V0^n) to the content ``content_end`` [Pa m^(3n)], the gas following p V^n = C
    during each snap (module docstring). ``points``: states per leg. SolverError where an
    element leaves its table or its branch (a cascade) before ``content_end``."""
    v0, n, p0 = _check(laws, v0, n, p0)
    points = as_count(points, "points", low=2)
    c_start = p0 * v0 ** n
    if not content_end > c_start:
        raise SceneError(f"content_end = {content_end}: must exceed the start content "
                         f"P0 V0^n = {c_start:.6g} Pa m^(3n)")
    return _follow(_Node(list(laws), v0, n, p0), content_end, points)


def _follow(node, c_end, points, clock=None):
    """The path to the content ``c_end``; with ``clock`` = (q(p_abs) [kg/s], R T [J/kg], t1
    [s]) also the time of every state, t = integral dC / (R T q(p)), and the path ends at t1."""
    branches = [0] * len(node.el)
    p, xs, c, t = 0.0, np.zeros(len(node.el)), node.p0 * node.v0 ** node.n, 0.0
    rows = [(np.array([c]), np.array([p]), xs[None, :], np.array([t]))]
    snaps = []
    for _ in range(MAX_LEGS):
        falling = [e.index for e in node.el if not e.rising[branches[e.index]]]
        tops = [float(e.pressure(e.piece(branches[e.index])[1])) for e in node.el]
        k = falling[0] if falling else int(np.argmin(tops))
        leg = _Leg(node, k, branches, xs, c_end, points)
        if clock:
            leg.before_stall(clock[0], t)
        done, onset = leg.done, leg.onset
        times = t + leg.times(*clock[:2]) if clock else np.full(leg.x.size, np.nan)
        if clock and times[-1] >= clock[2]:
            leg.stop_at(clock, t)
            times, done = t + leg.times(*clock[:2]), True
        elif clock and leg.stalled:  # cut before the source stalls, t1 not reached
            raise SolverError(f"the source stalls near P = {leg.at(leg.x[-1:])[1][0]:.6g} Pa "
                              f"at t = {times[-1]:.6g} s, before t1 = {clock[2]:.6g} s: the "
                              "approach to that equilibrium is not modelled here")
        rows.append((*leg.rows(), times[1:]))
        c, p, xx = leg.at(leg.x[-1:])
        c, p, xs, t = float(c[0]), float(p[0]), xx[0], float(times[-1])
        if done:
            break
        if not falling:  # k at the top of its rising branch
            at_top = [i for i, top in enumerate(tops) if top - tops[k] <= 1e-12 * abs(tops[k])]
            for i in at_top:
                if branches[i] == node.el[i].rising.size - 1:
                    raise SolverError(f"element {i} (law '{node.el[i].law.name}') reaches the "
                                      f"end of its table at C = {c:.9g} Pa m^(3n)")
            if len(at_top) > 1:  # equal peaks: the mode x_i - x_j is unstable beyond
                onset = True
        if not onset:  # k passed a peak or a valley: its next branch
            branches[k] += 1
            continue
        x_t, p_t, xs_t = _land(node, k, branches, xs, c)
        branches[k] = int(np.clip(np.searchsorted(node.el[k].cuts, x_t, "right") - 1, 0,
                                  node.el[k].rising.size - 1))
        snaps.append(NodeSnap(element=k, content=c, p_before=p, p_after=p_t,
                              dv_before=tuple(map(float, xs)), dv_after=tuple(map(float, xs_t)),
                              t_s=t if clock else None))
        rows.append((np.array([c]), np.array([p_t]), xs_t[None], np.array([t])))
        p, xs = p_t, xs_t
    else:
        raise SolverError(f"follow_node: more than {MAX_LEGS} branch legs before the end")
    cc, pp, xx, tt = (np.concatenate(col) for col in zip(*rows))
    return NodePath(content=cc, p_gauge=pp, dv=xx, snaps=tuple(snaps),
                    t=tt if clock else None)


class _Leg:
    """A stretch on fixed branches, run in the volume x_k of the leading element k (the one
    that falls, or else the one whose branch tops out first; every other volume is regular in
    it): from x_k to the end of k's branch, to the first maximum of C_k (the onset, only
    where k falls) or to C = c_end. ``x`` its volumes x_k (:meth:`grid`), start included."""

    def __init__(self, node, k, branches, xs, c_end, points):
        self.node, self.k, self.branches, self.points = node, k, branches, points
        e = node.el[k]
        lo, hi = xs[k], e.piece(branches[k])[1]
        self.content, self.slope, self.state = node.reduced(k, branches)
        grid = law_grid(e.law, lo, hi, minimum=400)
        with np.errstate(invalid="ignore"):
            off = np.isnan(self.content(grid))
        if off.any():  # an element leaves its branch at grid[i]: fine if the leg ends before
            i = int(np.argmax(off))
            if i == 0:  # off its branch from the leg's start (a landing): a cascade at once
                _cascade(node, k, branches, lo)
            grid, hi = grid[:i], grid[i - 1]
        x_a, _, has_fold, _ = unstable_interval(self.slope, grid, hi)
        x_end = x_a if has_fold else hi
        self.done = self.content(x_end) >= c_end
        if off.any() and not (has_fold or self.done):
            _cascade(node, k, branches, grid[-1])
        if self.done:
            x_end = float(find_root(lambda x: self.content(x) - c_end, lo, x_end, xtol=1e-15))
        self.onset, self.stalled = has_fold and not self.done, False
        self.x = self.grid(lo, x_end)

    def grid(self, lo, hi):
        """``points`` volumes x_k on [lo, hi] and every break of a law on the way (the lead's,
        and the others' mapped through their pressures), where the integrands have kinks."""
        lead = self.node.el[self.k]
        piece = lead.piece(self.branches[self.k])
        marks = [np.linspace(lo, hi, self.points), lead.law.breaks]
        for e in self.node.el:
            if e.index != self.k:
                b_lo, b_hi = e.piece(self.branches[e.index])
                inside = e.law.breaks[(e.law.breaks > b_lo) & (e.law.breaks < b_hi)]
                with np.errstate(invalid="ignore"):
                    marks.append(branch_volume(lead.law, e.law.pressure(inside), *piece))
        x = np.concatenate(marks)
        return np.unique(np.concatenate(([lo, hi], x[(x > lo) & (x < hi)])))

    def at(self, x):
        """(C, P, every volume) at the leading volumes ``x``."""
        p, xx, _ = self.state(x)
        xx[:, self.k] = x
        return self.content(x), p, xx

    def rows(self):
        return self.at(self.x[1:])

    def rate(self, x, flow, rt):
        """dt/dx_k = (dC_k/dx_k) / (R T q(p)) [s/m^3] (isothermal: C = m R T)."""
        p = self.node.p0 + self.node.el[self.k].pressure(x)
        q = flow(p)
        if np.any(q <= 0):
            raise SolverError(f"the source's flow is {np.min(q):.6g} kg/s <= 0 at "
                              f"P = {float(p.flat[np.argmin(q)]) - self.node.p0:.6g} Pa: "
                              "the node's approach to that equilibrium is not modelled here")
        return self.slope(x) / (rt * q)

    def before_stall(self, flow, t_start):
        """Keep the volumes where the source still flows (q > 0): the state tends to the
        equilibrium q = 0 only as t -> infinity, so t1 must come before it."""
        q = flow(self.node.p0 + self.node.el[self.k].pressure(self.x))
        if np.all(q > 0):
            return
        i = int(np.argmax(q <= 0))
        if i < 2:
            raise SolverError(f"the source stalls at P = {self.at(self.x[:1])[1][0]:.6g} Pa "
                              f"(t = {t_start:.6g} s) before t1: the approach to that "
                              "equilibrium is not modelled here")
        self.x, self.done, self.onset, self.stalled = self.x[:i], False, False, True

    def times(self, flow, rt):
        """Time from the leg's start to each of its volumes [s] (Gauss-Legendre, 8 points on
        each interval)."""
        return np.concatenate(([0.0], np.cumsum(_gauss(lambda x: self.rate(x, flow, rt),
                                                       self.x[:-1], self.x[1:]))))

    def stop_at(self, clock, t_start):
        """Cut the leg where the time reaches t1 (a bracketed root of the quadrature)."""
        flow, rt, t1 = clock
        times = t_start + self.times(flow, rt)
        i = int(np.argmax(times >= t1))
        a = self.x[i - 1]
        x_t = float(find_root(lambda x: times[i - 1] + _gauss(
            lambda s: self.rate(s, flow, rt), np.full_like(x, a), x) - t1, a, self.x[i],
            xtol=1e-15))
        self.x = self.grid(self.x[0], x_t)


def _gauss(f, a, b, points=8):
    """integral_a^b f [f's unit times a's] on each interval (arrays a, b), Gauss-Legendre."""
    u, w = np.polynomial.legendre.leggauss(points)
    a, b = np.asarray(a, float), np.asarray(b, float)
    h = 0.5 * (b - a)
    s = 0.5 * (a + b)[..., None] + h[..., None] * u
    return h * (f(s.reshape(-1)).reshape(s.shape) @ w)


def _land(node, k, branches, xs, c_s):
    """Element k jumps at the content c_s: (x_k, P, every volume) of the landing."""
    e = node.el[k]
    content, _, state = node.reduced(k, branches, clamp=True)
    grid = law_grid(e.law, xs[k], e.law.dv_max, minimum=2000)
    x_t = node_landing(content, c_s, grid)
    if not np.isfinite(x_t):
        raise SolverError(f"element {k} (law '{e.law.name}') snaps at C = {c_s:.9g} Pa m^(3n) "
                          "and lands beyond its table")
    p_t, xx, _ = state(np.array([x_t]))
    xx = xx[0]
    # the gas pressure falls all along the jump, so it is lowest at the landing
    if np.isnan(node.slaved(p_t, branches, k)).any():
        _cascade(node, k, branches, x_t)
    xx[k] = x_t
    return x_t, float(p_t[0]), xx


def _cascade(node, k, branches, x):
    p = np.array(float(node.el[k].law.pressure(x)))
    gone = [e.index for e in node.el if e.index != k
            and np.isnan(e.volume(np.array(p), branches[e.index]))]
    raise SolverError(f"element {k} at dV = {x:.6g} m^3 pushes element(s) {gone} off their "
                      f"branch (P = {float(p):.6g} Pa): cascades, and landings on a "
                      "falling stretch that the gas holds stable, are not modelled here "
                      "(the network engine follows the latter)")


def fill_node(laws, v0, mass_flow, t1, *, temperature=T_REF, gas_constant=R_AIR, p0=P_ATM,
              points=200):
    """The path of an isothermal node of volume ``v0`` [m^3] fed from P = 0 by a source of
    gas (``gas_constant`` R [J/(kg K)], ``temperature`` T [K]) up to ``t1`` [s], with the time
    of every state: C = m R T, so dt = dC / (R T q(p)).

    ``mass_flow``: a constant q [kg/s], then t = (C - P0 V0) / (q R T) exactly; or a function
    q(p) [kg/s] of the absolute pressure p [Pa] (a pump's curve), > 0 along the path, then t is
    a quadrature along the path (Gauss-Legendre on every interval). Each snap's ``t_s`` is its
    onset's time."""
    t1 = as_positive(t1, "t1", "s")
    rt = as_positive(gas_constant, "gas_constant", "J/(kg K)") * as_positive(
        temperature, "temperature", "K")
    v0, _, p0 = _check(laws, v0, 1.0, p0)
    points = as_count(points, "points", low=2)
    node = _Node(list(laws), v0, 1.0, p0)
    if callable(mass_flow):
        return _follow(node, np.inf, points, clock=(mass_flow, rt, t1))
    q = as_positive(mass_flow, "mass_flow", "kg/s")
    c0 = p0 * v0
    path = _follow(node, c0 + q * rt * t1, points)

    def time(c):
        return (np.asarray(c) - c0) / (q * rt)

    snaps = tuple(replace(s, t_s=float(time(s.content))) for s in path.snaps)
    return replace(path, snaps=snaps, t=time(path.content))
