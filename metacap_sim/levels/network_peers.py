"""A network's equations for peer integrators (``scipy.integrate.solve_ivp`` and others), on
flat NumPy vectors and jitted: :func:`flat_problem` (a :class:`FlatProblem`) and
:func:`vector_field` (a :class:`FlatField`). The benchmarks compare the library's solves with
these peers on the very same equations (:mod:`metacap_sim.levels.network_model`).

The state is the model's scaled one (each node's content C / C0 and species masses, the
sources' delivered masses; with inertial caps their volumes x / dV_max and rates), flattened
in the order of ``jax.flatten_util.ravel_pytree``. ``branch`` is the stable branch of every
cap (0 before a snap, 1 after); gated edges keep the gate state of the start (a peer must
switch them itself).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .._jax import jax_module, jax_numpy
from ..network.description import Network
from .network_model import NetworkModel


class FlatField(NamedTuple):
    """A network's scaled vector field on flat NumPy vectors (see :func:`vector_field`)."""

    f: Callable   # f(t, y, branch=0) -> dy/dt
    y0: np.ndarray
    jac: Callable  # jac(t, y, branch=0) -> d(dy/dt)/dy (forward-mode AD)


class FlatProblem:
    """Everything a peer integrator needs about a network or one-chamber scene
    (:func:`flat_problem`): the flat field ``f(t, y, branch)`` and Jacobian ``jac`` (jitted),
    ``y0``, the hybrid fold event ``event(t, y, branch)`` of the first cap (> 0 inside its
    branch, 0 at its stability limit), ``pressure(ys, branch)`` (absolute pressure [Pa] of the
    first node for flat states, rows), ``x_index`` (the first inertial cap's volume in the
    flat state, scaled by ``prm["x_ref"]`` [m^3]), ``folds`` = [x_a, x_b] of the first cap
    [m^3], ``prm`` (``p0`` [Pa], ``x_ref``), ``model`` and the network ``net``."""

    def __init__(self, scene, model=None, params=None):
        jax, jnp = jax_module(), jax_numpy()
        from jax.flatten_util import ravel_pytree

        net = scene if isinstance(scene, Network) else Network.from_scene(scene)
        net = net.with_parameters(params)
        if model is None:  # the scene's level; auto and quasistatic run as hybrid (simulate)
            model = scene.model if scene.model in ("hybrid", "inertial") else "hybrid"
        self.net, self.model = net, model
        mdl = NetworkModel(net, model)
        prm = net.parameters()
        tab = jax.jit(mdl.setup)(prm)
        y0 = mdl.initial_state(prm, tab)
        x0 = jnp.stack([c["x0"] for c in tab["caps"]]) if mdl.caps else jnp.zeros(0)
        gate = mdl.gates_at(prm, tab, x0)
        flat0, unravel = ravel_pytree(y0)
        self.y0 = np.asarray(flat0, dtype=float)
        law = mdl.caps[0][2] if mdl.caps else None
        self.prm = {"p0": float(prm["p0"]), "x_ref": law.dv_max if law else 1.0}
        self.folds = ([float(tab["caps"][0]["x_a"]), float(tab["caps"][0]["x_b"])]
                      if mdl.caps else [])
        self.x_index = None
        if "x" in y0 and mdl.caps:
            probe = {k: jnp.zeros_like(v) for k, v in y0.items()}
            probe["x"] = probe["x"].at[0].set(1.0)
            self.x_index = int(np.argmax(np.asarray(ravel_pytree(probe)[0])))

        def args(branch):
            return (prm, tab, jnp.full(len(mdl.caps), branch), gate)

        def field(t, y, branch):
            return ravel_pytree(mdl.vector_field(t, unravel(y), args(branch)))[0]

        fold = mdl.fold_value(0) if mdl.caps else None

        def event(t, y, branch):
            return fold(t, unravel(y), args(branch))

        def pressure(ys, branch):
            return jax.vmap(lambda y: mdl.observe(0.0, unravel(y), *args(branch))["p"][0])(ys)

        f_j, jac_j = jax.jit(field), jax.jit(jax.jacfwd(field, argnums=1))
        ev_j, p_j = jax.jit(event), jax.jit(pressure)
        self.f = lambda t, y, branch=0: np.asarray(f_j(t, y, branch))
        self.jac = lambda t, y, branch=0: np.asarray(jac_j(t, y, branch))
        self.event = lambda t, y, branch=0: float(ev_j(t, y, branch))

        def pressure_np(ys, branch=0):  # padded to a power of two: few shapes, few compiles
            ys = np.atleast_2d(ys)
            n = ys.shape[0]
            size = 1 << max(4, (n - 1).bit_length())
            pad = np.concatenate([ys, np.repeat(ys[-1:], size - n, axis=0)])
            return np.asarray(p_j(pad, branch))[:n]

        self.pressure = pressure_np


def flat_problem(scene, model=None, params=None) -> FlatProblem:
    """The equations of ``scene`` (a :class:`Network` or a one-chamber
    :class:`~metacap_sim.network.scene.Scene`) at the level ``model`` (None: the scene's) with the
    parameter overrides ``params``, for a peer integrator (see :class:`FlatProblem`)."""
    return FlatProblem(scene, model, params)


def vector_field(scene, model=None, params=None) -> FlatField:
    """``(f, y0, jac)`` of the scene's scaled equations on flat NumPy vectors: ``f(t, y,
    branch=0)``, the initial state, and the Jacobian ``jac(t, y, branch=0)``. For scipy's
    ``solve_ivp``."""
    p = flat_problem(scene, model, params)
    return FlatField(p.f, p.y0, p.jac)
