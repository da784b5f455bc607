"""Fast nodes as algebraic nodes (issue 20): a small node behind wide passages, whose time
constant lies decades below the output resolution, replaced by its mass balance.

A rigid isothermal node j of volume V_j at temperature T_j (gas constant R) with edges e to
its neighbours holds m_j = p_j V_j / (R T_j) and obeys

    (V_j / (R T_j)) dp_j/dt = sum_e q_e(p_j; p_k)           [kg/s]   (q_e > 0 into j)

whose own relaxation rate is G_j R T_j / V_j, G_j = -d(sum_e q_e)/dp_j [kg/(s Pa)]: the
time constant tau_j = V_j / (G_j R T_j) [s] (0.37 us for 0.02 mL behind a 40 mm x 2 mm tube).
On the slow manifold p_j follows its neighbours. To zeroth order in V_j it stores nothing,

    sum_e q_e(P_j; p_k) = 0,        P_j in [min_k p_k, max_k p_k]

(sum_e q_e decreases in p_j: a bracketed root, :func:`bracketed_root`, then a Newton step), an
error O(V_j) in the neighbours: their capacities lose the node's (C_j / C_k = m_j / m_k, 4e-3 for
0.02 mL beside 5 mL). The engine keeps the first-order term, the node's storage at the rate of
the zeroth-order pressure along the slow flow (neighbours' rates dp_k/dt from the zeroth-order
flows, by the implicit-function theorem on the balance):

    sum_e q_e(p_j; p_k) = (V_j / (R T_j)) dP_j/dt,
    dP_j/dt = -sum_k (d(sum q)/dp_k) dp_k/dt / (d(sum q)/dp_j),

by one Newton step from P_j (the step is O(tau_j dP_j/dt): the node lags its quasi-steady
pressure by its time constant; :meth:`~metacap_sim.levels.network_model.NetworkModel.
reduced_pressures`), so the error is O((C_j / C_k)^2) (``benchmarks/fast_nodes.py`` measures
the slope), and so is the error of the node's reported mass p_j V_j / (R T_j) in the balance
of the total mass.

Which nodes (:func:`fast_nodes`): a node is **reducible** when it is a plain isothermal rigid
chamber (no cap, actuator, plunger, feed; not held), of a network that carries one species (its
mixture then never changes), and not next to another reduced node (each root is scalar). It is
**reduced** when, from the exact Jacobian at the start (its diagonal entry for the node's
content: -1 / tau_j),

    tau_j < TAU_FRACTION * resolution     and     C_j / C_k < CAPACITY_FRACTION

for every neighbour k that stores gas (resolution: the smallest spacing of the output times, or
t1 / 2000 without them). The error is set by the content ratio, not by tau:
``benchmarks/fast_nodes.py`` measures 0.37 (C_j / C_k)^2 of the pressure change on the chain
at 2, 0.2, 0.02 and 0.002 mL (slope 2.0), so CAPACITY_FRACTION = 5e-3 keeps it below the 1e-5
of issue 20. The time condition keeps the node's own transient, a layer of a few tau_j after
the start and after each event in which the full node is off its slow manifold (the reduced
one never is), below what the outputs resolve: at 1e-4 of an output spacing it is over within
1e-3 of it; and it reduces only nodes far stiffer than ``auto``'s switch to Kvaerno5
(tau < t1 / 13,500 at the default budget: t1 / 2e7 without output times).
"""

from __future__ import annotations

import numpy as np

TAU_FRACTION = 1e-4  # tau_j below this fraction of the output resolution: reducible in time
CAPACITY_FRACTION = 5e-3  # the node's content below this fraction of each storing neighbour's
UNRESOLVED = 2000  # without output times the resolution is t1 / UNRESOLVED
ROOT_STEPS = 12  # Illinois steps to x0 (then a Newton step): round-off on the chain's tubes


def structural_reason(net, j):
    """Why node ``j`` of the network ``net`` cannot be an algebraic node (a one-line reason),
    or None when it can: an isothermal rigid chamber with no cap, actuator, plunger or feed,
    not held, in a network of one species (module docstring)."""
    node = net.nodes[j]
    if node.held:
        return "held (an ideal pressure source)"
    if node.caps or node.actuators:
        return "it has a cap or an actuator (it stores gas in their volume)"
    if node.rate is not None:
        return "a syringe (its plunger moves its volume)"
    if node.gas != "isothermal":
        return f"gas = '{node.gas}' (only an isothermal node stores no energy)"
    if any(f.node == node.name for f in net.sources):
        return "it has a feed (its pressure is not bracketed by its neighbours')"
    species = {n.species for n in net.nodes}
    species |= {getattr(f.device, "species", "air") for f in net.sources}
    if len(species) > 1:
        return "the network carries more than one species (the node's mixture would change)"
    return None


def neighbours(net, j):
    """Indices of the nodes that share an edge with node ``j`` (-1: ambient)."""
    name = net.nodes[j].name
    out = []
    for e in net.edges:
        if name in (e.a, e.b):
            out.append(net.index(e.b if e.a == name else e.a))
    return out


def content_ratio(net, j, masses):
    """C_j / C_k: the largest ratio of node ``j``'s start mass to a neighbour's that stores gas
    (not held, not ambient; ``masses`` [kg] per node); 0 with none."""
    storing = [k for k in neighbours(net, j) if k >= 0 and not net.nodes[k].held]
    return max((masses[j] / masses[k] for k in storing), default=0.0)


def static_reason(net, j, masses):
    """Why node ``j`` cannot be an algebraic node before its time constant is known (its
    structure, :func:`structural_reason`, or its start content, ``masses`` [kg] per node, not
    below CAPACITY_FRACTION of a storing neighbour's): a one-line reason, or None."""
    reason = structural_reason(net, j)
    ratio = content_ratio(net, j, masses)
    if reason is None and ratio >= CAPACITY_FRACTION:
        reason = f"content {ratio:.3g} of a neighbour's >= {CAPACITY_FRACTION:g}"
    return reason


def resolution(times, t1):
    """The output resolution [s]: the smallest spacing of the output times ``times`` (None or
    fewer than two: t1 / UNRESOLVED)."""
    if times is not None:
        gaps = np.diff(np.unique(np.asarray(times, float)))
        if gaps.size:
            return float(gaps.min())
    return float(t1) / UNRESOLVED


def fast_nodes(net, jacobian, masses, times, t1):
    """(reduced node indices, stats entry) of the network ``net`` from the Jacobian
    ``jacobian`` [1/s] of its full model at the start (flattened scaled state: the contents
    first, so entry (j, j) is d(dc_j/dt)/dc_j = -1 / tau_j; None when no node is
    structurally reducible and small beside its neighbours), the nodes' start masses
    ``masses`` [kg] and the output times ``times`` (None) up to ``t1`` [s]. The stats entry
    names each reduced node with its tau_j [s], capacity ratio and the thresholds, and each
    plain node kept with its reason (module docstring)."""
    threshold = TAU_FRACTION * resolution(times, t1)
    reduced, kept, rows = [], [], []
    for j, node in enumerate(net.nodes):
        if node.caps or node.actuators or node.held or node.rate is not None:
            continue  # not a plain chamber: nothing to say
        reason, rate = static_reason(net, j, masses), np.nan
        ratio = content_ratio(net, j, masses)
        if reason is None and np.all(np.isfinite(jacobian)):  # read for these nodes only
            rate = abs(float(jacobian[j, j]))
        tau = 1.0 / rate if rate > 0 else np.inf
        if reason is None and np.isnan(rate):
            reason = "the Jacobian is not finite at the start"
        if reason is None and tau >= threshold:
            reason = f"time constant {tau:.3g} s >= {threshold:.3g} s"
        if reason is None and any(k in reduced for k in neighbours(net, j)):
            reason = "next to a reduced node"
        row = {"node": node.name, "time_constant_s": float(tau) if np.isfinite(tau) else None,
               "capacity_ratio": float(ratio)}
        if reason is None:
            reduced.append(j)
            rows.append(row)
        else:
            kept.append({**row, "reason": reason})
    return reduced, {"reduced": rows, "kept": kept, "threshold_s": threshold,
                     "capacity_fraction": CAPACITY_FRACTION,
                     "rule": f"tau < {TAU_FRACTION:g} x the output resolution and content < "
                             f"{CAPACITY_FRACTION:g} of each storing neighbour's "
                             "(reduce_fast_nodes=False keeps every node)"}


def bracketed_root(balance, lo, hi):
    """x0 [Pa abs] near the root of ``balance`` (decreasing, its root in [lo, hi]: the
    neighbours' pressures), a constant for the derivatives (the caller's Newton step from x0
    carries them): ROOT_STEPS steps of the Illinois method (regula falsi that halves the
    value kept at an end twice in a row; the root stays bracketed, superlinear), a fixed
    count so that it vmaps."""
    from .._jax import jax_module, jax_numpy

    jax, jnp = jax_module(), jax_numpy()
    lo, hi = jax.lax.stop_gradient((lo, hi))

    def step(_, carry):
        a, b, fa, fb, side = carry
        gap = fb - fa
        c = jnp.where(gap != 0, (a * fb - b * fa) / jnp.where(gap != 0, gap, 1.0), a)
        c = jnp.clip(c, jnp.minimum(a, b), jnp.maximum(a, b))
        fc = balance(c)
        low = fc > 0  # the root lies above c: c replaces the low end a
        fb = jnp.where(low & (side > 0), 0.5 * fb, fb)
        fa = jnp.where(~low & (side < 0), 0.5 * fa, fa)
        a, fa = jnp.where(low, c, a), jnp.where(low, fc, fa)
        b, fb = jnp.where(low, b, c), jnp.where(low, fb, fc)
        return a, b, fa, fb, jnp.where(low, 1.0, -1.0)

    start = (lo, hi, balance(lo), balance(hi), 0.0 * lo)
    a, b, fa, fb, _ = jax.lax.fori_loop(0, ROOT_STEPS, step, jax.lax.stop_gradient(start))
    return jax.lax.stop_gradient(jnp.where(jnp.abs(fa) < jnp.abs(fb), a, b))
