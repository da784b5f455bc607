"""Several caps on one gas node, quasi-statically: the reference path as the content rises.

A node of volume V0 [m^3] carries N elements (caps, or actuators of any law shape), each with
its P-V law P_i(x_i) [Pa gauge, x_i m^3]; all sit at the node's gauge pressure P, the gas at
p = P0 + P in V = V0 + sum x_i, with the content C = p V^n [Pa m^(3n)] (DESIGN.md section 1).
Each element is held on a monotone piece of its law (its branch: cut at its peaks and
valleys). Equilibrium and stability (:mod:`metacap_sim.content`):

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
C = m R T = C0 + q R T t, so the time of any state is t = (C - C0) / (q R T)
(:func:`fill_node`). Laws are continued below their tables by their slope at 0 (a cap drawn in
at P < 0). Not modelled: cascades (a snap or a falling leg that pushes another element off its
branch, e.g. an everted cap below its valley pressure: SolverError) and the reverse path
(C falling).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .content import (branch_volume, content_slope, gas_content, node_landing, node_stability,
                      unstable_interval)
from .errors import SceneError, SolverError
from .inputs import as_count, as_positive
from .numerics import find_root, law_grid
from .units import P_ATM, R_AIR, T_REF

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
        """sum_{j != skip} 1/P_j'(x_j) [m^3/Pa]."""
        return sum(1.0 / e.stiffness(x[..., e.index]) for e in self.el if e.index != skip)

    def reduced(self, k, branches, clamp=False):
        """C_k(x) and dC_k/dx of element k at x with the others slaved (module docstring);
        ``clamp``: the others held at their branch ends where P_k(x) lies beyond them (the
        landing's sign test, :func:`content.node_landing`)."""
        law = self.el[k].law

        def state(x):
            p = law.pressure(x)
            xs = self.slaved(p, branches, k, clamp)
            return p, xs, self.v0 + x + xs.sum(axis=-1)

        def content(x):
            p, _, v = state(x)
            return gas_content(self.p0 + p, v, self.n)

        def slope(x):
            p, xs, v = state(x)
            k_x = law.stiffness(x)
            return content_slope(self.p0 + p, v, k_x, 1.0 + k_x * self.compliance(xs, k),
                                 self.n)

        return content, slope, state

    def rising_content(self, p, branches):
        """C [Pa m^(3n)] and volumes at the gauge pressure p with every element slaved."""
        xs = self.slaved(p, branches, -1)
        return gas_content(self.p0 + np.asarray(p), self.v0 + xs.sum(axis=-1), self.n), xs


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
    node = _Node(list(laws), v0, n, p0)
    c_start = p0 * v0 ** n
    if not content_end > c_start:
        raise SceneError(f"content_end = {content_end}: must exceed the start content "
                         f"P0 V0^n = {c_start:.6g} Pa m^(3n)")
    branches = [0] * len(node.el)
    p, xs, c = 0.0, np.zeros(len(node.el)), c_start
    rows_c, rows_p, rows_x, snaps = [np.array([c])], [np.array([p])], [xs[None, :]], []
    for _ in range(MAX_LEGS):
        falling = [e.index for e in node.el if not e.rising[branches[e.index]]]
        if falling:
            k = falling[0]
            done, onset, out = _falling_leg(node, k, branches, xs, content_end, points)
        else:
            done, onset, out = _rising_leg(node, branches, p, content_end, points)
        (cc, pp, xx), after = out
        rows_c.append(cc), rows_p.append(pp), rows_x.append(xx)
        p, xs, c = float(pp[-1]), xx[-1], float(cc[-1])
        if done:
            break
        if onset is None:  # an element passed a peak or valley: next branch
            branches[after] += 1
            continue
        k = onset
        x_t, p_t, xs_t = _land(node, k, branches, xs, c)
        branches[k] = int(np.clip(np.searchsorted(node.el[k].cuts, x_t, "right") - 1, 0,
                                  node.el[k].rising.size - 1))
        snaps.append(NodeSnap(element=k, content=c, p_before=p, p_after=p_t,
                              dv_before=tuple(map(float, xs)), dv_after=tuple(map(float, xs_t))))
        rows_c.append(np.array([c])), rows_p.append(np.array([p_t])), rows_x.append(xs_t[None])
        p, xs = p_t, xs_t
    else:
        raise SolverError(f"follow_node: more than {MAX_LEGS} branch legs before content_end")
    return NodePath(content=np.concatenate(rows_c), p_gauge=np.concatenate(rows_p),
                    dv=np.concatenate(rows_x), snaps=tuple(snaps))


def _rising_leg(node, branches, p, c_end, points):
    """Every element rising: P from p to the lowest branch top, or to C = c_end."""
    tops = [float(e.law.pressure(e.piece(branches[e.index])[1])) for e in node.el]
    p_top = min(tops)
    c_top, _ = node.rising_content(p_top, branches)
    done = c_top >= c_end
    p_end = p_top
    if done:
        p_end = float(find_root(lambda q: node.rising_content(q, branches)[0] - c_end, p, p_top,
                                xtol=1e-15))
    pp = np.linspace(p, p_end, points)[1:]
    cc, xx = node.rising_content(pp, branches)
    if done:
        return True, None, ((cc, pp, xx), None)
    at_top = [i for i, t in enumerate(tops) if t - p_top <= 1e-12 * abs(p_top)]
    for i in at_top:
        e = node.el[i]
        if branches[i] == e.rising.size - 1:
            raise SolverError(f"element {i} (law '{e.law.name}') reaches the end of its table "
                              f"at C = {c_top:.9g} Pa m^(3n) before content_end = {c_end:.9g}")
    if len(at_top) > 1:  # two peaks at one pressure: the antisymmetric mode is unstable
        return False, at_top[0], ((cc, pp, xx), None)
    return False, None, ((cc, pp, xx), at_top[0])


def _falling_leg(node, k, branches, xs, c_end, points):
    """Element k falling, the others slaved: x_k from its volume to its valley, to the first
    maximum of C_k (the onset) or to C = c_end."""
    e = node.el[k]
    lo, hi = xs[k], e.piece(branches[k])[1]
    content, slope, state = node.reduced(k, branches)
    grid = law_grid(e.law, lo, hi, minimum=400)
    with np.errstate(invalid="ignore"):
        off = np.isnan(content(grid))
    if off.any():  # an element leaves its branch at grid[i]: fine if the leg ends before
        i = int(np.argmax(off))
        grid, hi = grid[:i], grid[i - 1]
    x_a, _, has_fold, _ = unstable_interval(slope, grid, hi)
    x_end = x_a if has_fold else hi
    done = content(x_end) >= c_end
    if off.any() and not (has_fold or done):
        _cascade(node, k, branches, grid[-1])
    if done:
        x_end = float(find_root(lambda x: content(x) - c_end, lo, x_end, xtol=1e-15))
    x = np.linspace(lo, x_end, points)[1:]
    p, xx, _ = state(x)
    xx[:, k] = x
    out = (content(x), p, xx)
    if done:
        return True, None, (out, None)
    return False, (k if has_fold else None), (out, k)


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
                      f"branch (P = {float(p):.6g} Pa): cascades are not modelled")


def fill_node(laws, v0, mass_flow, t1, *, temperature=T_REF, gas_constant=R_AIR, p0=P_ATM,
              points=200):
    """The path of an isothermal node of volume ``v0`` [m^3] fed from P = 0 by a constant
    ``mass_flow`` q [kg/s] of gas (``gas_constant`` R [J/(kg K)], ``temperature`` T [K]) up to
    ``t1`` [s]: C = m R T = P0 V0 + q R T t, so every state's time is
    t = (C - P0 V0) / (q R T) [s] (:func:`follow_node` with n = 1); each snap's ``t_s`` is
    its onset's time."""
    q = as_positive(mass_flow, "mass_flow", "kg/s")
    t1 = as_positive(t1, "t1", "s")
    rt = as_positive(gas_constant, "gas_constant", "J/(kg K)") * as_positive(
        temperature, "temperature", "K")
    v0 = as_positive(v0, "node volume V0", "m^3")
    c0 = as_positive(p0, "ambient pressure P0", "Pa") * v0
    path = follow_node(laws, v0, c0 + q * rt * t1, n=1.0, p0=p0, points=points)

    def time(c):
        return (np.asarray(c) - c0) / (q * rt)

    snaps = tuple(replace(s, t_s=float(time(s.content))) for s in path.snaps)
    return NodePath(content=path.content, p_gauge=path.p_gauge, dv=path.dv, snaps=snaps,
                    t=time(path.content))
