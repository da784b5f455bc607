"""How stiff a network is at a state, and the solver that suits it (issue 20).

The network's scaled state y (contents C/C0, masses m/m0, delivered masses; cap volumes and
rates on the inertial level) obeys dy/dt = f(t, y). Linearised about a state (t0, y0),

    d(dy)/dt = J dy,      J = df/dy (t0, y0)      [1/s]   (exact: ``jax.jacfwd``),

and each eigenvalue lambda_i of J is a rate: a time constant tau_i = 1 / |lambda_i| [s]. The
zero eigenvalues (|lambda| below 1e-9 of the largest) are the invariants (the conserved masses,
a closed node) and set no time scale. A small node behind a wide passage has a tiny tau: a
node of volume V behind a conductance G = dq/dp [kg/(s Pa)] relaxes at tau = V / (G R T).

An explicit Runge-Kutta pair (Tsit5) is stable only for steps h with h |lambda| inside its
stability region, which reaches about |h lambda| = 3.3 on the negative real axis. Over the
horizon t1 - t0 it needs at least

    N_explicit = (t1 - t0) / (3.3 tau_min)                     [steps]

however smooth the solution is; an implicit, L-stable method (Kvaerno5 with a Newton
iteration on the exact Jacobian) takes the steps the accuracy asks for, each about ten times
dearer, and its first call compiles for ten times longer. :func:`choose_solver` takes Tsit5
when N_explicit is within the segment's step budget, Kvaerno5 when it exceeds the budget
TRIAL_BAND times or more (the explicit solve would run out of steps: the failure of issue
20), and in between Tsit5 **on trial**: N_explicit holds tau_min of the start over the whole
horizon, while the segment may end at an event first and the fastest mode may slow down, so
an estimate near the budget overstates the need (swimmer_channel with a 2 mm bore: 7,800
estimated at the start, 1,900 taken over the whole run). A trial that runs out of steps
costs one budget of explicit steps; the run then solves that segment again with Kvaerno5
(:mod:`metacap_sim.solve.run`). The shipped scenes sit below the budget (swimmer_channel
2,600 and untethered 2,300 of 4,096 at their starts; Tsit5 runs them in 940 and 1,500
steps); a 2 mL dead node in the chain of ``benchmarks/network_stiffness.py`` asks 2e5, a
0.02 mL one 2e7, untethered_channel's CO2 body node 2.3e6.
"""

from __future__ import annotations

import numpy as np

REAL_AXIS_STABILITY = 3.3  # |h lambda| at the edge of Tsit5's stability region (real axis)
TRIAL_BAND = 10.0  # estimates up to this many step budgets try Tsit5 before Kvaerno5
ZERO_RATE = 1e-9  # eigenvalues below this fraction of the largest: invariants, no time scale


def jacobian_function(mdl):
    """The function (prm, tab, t, y, branch, gate) -> J [1/s] (JAX, to be jitted): the exact
    Jacobian df/dy of the network model ``mdl``'s vector field in its flattened scaled state
    (``jax.flatten_util.ravel_pytree`` order)."""
    from jax.flatten_util import ravel_pytree

    from .._jax import jax_module

    jax = jax_module()

    def jacobian(prm, tab, t, y, branch, gate):
        flat, unravel = ravel_pytree(y)

        def field(z):
            return ravel_pytree(mdl.vector_field(t, unravel(z), (prm, tab, branch, gate)))[0]

        return jax.jacfwd(field)(flat)

    return jacobian


def slow_jacobian(jacobian, fast):
    """The Jacobian [1/s] of the slow variables once the state entries ``fast`` (indices) are
    algebraic (their rates held at zero, :mod:`~metacap_sim.levels.fast_nodes`): the Schur
    complement

        J_slow = J_ss - J_sf J_ff^(-1) J_fs,

    the exact linearisation of the reduced model to zeroth order in the fast nodes' volumes
    (the fast entries' rows and columns removed). ``jacobian`` unchanged for no ``fast``."""
    jacobian = np.asarray(jacobian, float)
    fast = list(fast)
    if not fast:
        return jacobian
    slow = [i for i in range(jacobian.shape[0]) if i not in fast]
    j_ff = jacobian[np.ix_(fast, fast)]
    coupling = np.linalg.solve(j_ff, jacobian[np.ix_(fast, slow)])
    return jacobian[np.ix_(slow, slow)] - jacobian[np.ix_(slow, fast)] @ coupling


def time_constants(jacobian):
    """(tau_min, tau_max) [s]: the fastest and slowest time constants 1/|lambda| of the
    Jacobian ``jacobian`` [1/s] (NumPy eigenvalues), its zero eigenvalues left out;
    (inf, inf) for a state with no dynamics, (nan, nan) where the Jacobian is not finite (a
    law with an infinite slope at this state, such as ISO 6358 at zero pressure drop)."""
    jacobian = np.asarray(jacobian, float)
    if not np.all(np.isfinite(jacobian)):
        return np.nan, np.nan
    rates = np.abs(np.linalg.eigvals(jacobian))
    if rates.max(initial=0.0) == 0.0:
        return np.inf, np.inf
    rates = rates[rates > ZERO_RATE * rates.max()]
    return 1.0 / rates.max(), 1.0 / rates.min()


def choose_solver(jacobian, horizon, max_steps):
    """(solver name, choice) for a solve over ``horizon`` [s] from a state whose Jacobian is
    ``jacobian`` [1/s]: ``tsit5`` when an explicit solver needs at most its step budget
    ``max_steps`` for stability alone (N_explicit = horizon / (3.3 tau_min)), ``kvaerno5``
    when it needs TRIAL_BAND budgets or more, and in between ``tsit5`` on trial (``trial``
    True: Kvaerno5 takes over if it runs out of steps; module docstring). ``choice`` is a
    JSON-ready dict: the solver, the fastest and slowest time constants [s], the stiffness
    ratio horizon / tau_min, N_explicit, ``trial`` and a one-line reason."""
    tau_min, tau_max = time_constants(jacobian)
    if np.isnan(tau_min):
        return "tsit5", {"solver": "tsit5", "reason": "the Jacobian is not finite here (a law "
                         "with an infinite slope): the explicit solver, which needs none",
                         "fastest_time_constant_s": None, "slowest_time_constant_s": None,
                         "stiffness_ratio": None, "explicit_steps": 0.0, "trial": False}
    ratio = horizon / tau_min
    steps = ratio / REAL_AXIS_STABILITY
    trial = bool(max_steps < steps < TRIAL_BAND * max_steps)
    solver = "kvaerno5" if steps >= TRIAL_BAND * max_steps else "tsit5"
    if trial:
        verdict = (f"within {TRIAL_BAND:g} times its budget of {max_steps} steps: Tsit5 on "
                   "trial (Kvaerno5 if it runs out of steps)")
    elif solver == "kvaerno5":
        verdict = f"more than {TRIAL_BAND:g} times its budget of {max_steps} steps"
    else:
        verdict = f"not more than its budget of {max_steps} steps"
    reason = (f"fastest time constant {tau_min:.3g} s against a horizon of {horizon:.3g} s "
              f"(ratio {ratio:.3g}): an explicit solver would need >= {steps:.3g} steps for "
              f"stability if that time constant held throughout, {verdict}")
    return solver, {"solver": solver, "reason": reason,
                    "fastest_time_constant_s": _finite(tau_min),
                    "slowest_time_constant_s": _finite(tau_max),
                    "stiffness_ratio": float(ratio), "explicit_steps": float(steps),
                    "trial": trial}


def _finite(value):
    """``value`` as a float, None where it is infinite (JSON has no infinity)."""
    return float(value) if np.isfinite(value) else None
