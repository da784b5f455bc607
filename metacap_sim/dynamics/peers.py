"""A scene's equations for peer integrators (``scipy.integrate.solve_ivp`` and others), on flat
NumPy vectors and jitted: :func:`flat_problem` (a :class:`FlatProblem`) and
:func:`vector_field` (a :class:`FlatField`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .._jax import jax_module, jax_numpy
from ..scene import MODELS
from .model import Model


class FlatField(NamedTuple):
    """A scene's scaled vector field on flat NumPy vectors, for ``scipy.integrate.solve_ivp``
    and other peers (see :func:`vector_field`)."""

    f: Callable   # f(t, y, branch=0) -> dy/dt
    y0: np.ndarray
    jac: Callable  # jac(t, y, branch=0) -> d(dy/dt)/dy (forward-mode AD)


class FlatProblem:
    """Everything a peer integrator needs about a scene (:func:`flat_problem`): the flat
    field and Jacobian (jitted), ``y0``, the hybrid branch-event function
    ``event(t, y, branch)`` (> 0 inside the branch), ``pressure(ys, branch)`` (absolute
    pressure [Pa] of flat states, rows), ``x_index`` (the inertial cap volume's index, its
    scale ``prm["x_ref"]``), ``folds`` [SI], ``prm`` (with derived values) and ``model``."""

    def __init__(self, scene, model=None, params=None):
        jax, jnp = jax_module(), jax_numpy()
        from jax.flatten_util import ravel_pytree

        if model is None:  # the scene's level, hybrid for auto or quasistatic (as simulate)
            model = scene.model if scene.model in MODELS else "hybrid"
        mdl = self.mdl = Model(scene, model)
        self.model = model
        prm = mdl.derived(scene.with_parameters(params).parameters())
        folds = mdl.fold_state(prm)
        self.folds = [float(f) for f in folds]
        self.prm = {k: float(v) for k, v in prm.items()}
        y0 = mdl.initial_state(prm)
        flat0, unravel = ravel_pytree(y0)
        self.y0 = np.asarray(flat0, dtype=float)
        self.unravel = unravel
        self.x_index = None
        if "x" in y0:
            probe = {**jax.tree_util.tree_map(jnp.zeros_like, y0), "x": jnp.ones_like(y0["x"])}
            self.x_index = int(np.argmax(np.asarray(ravel_pytree(probe)[0])))
        pvec, unravel_p = ravel_pytree(prm)
        fvec = jnp.stack([jnp.asarray(f, dtype=float) for f in folds])
        gate = jnp.asarray(mdl.gate_at(prm, mdl.phys.start_volumes(prm)[0]))
        args = (pvec, fvec, gate)

        def args_of(branch, pv, fv, g):
            return (unravel_p(pv), branch, tuple(fv[:4]), g)

        def field(t, y, branch, pv, fv, g):
            return ravel_pytree(mdl.vector_field(t, unravel(y), args_of(branch, pv, fv, g)))[0]

        def event(t, y, branch, pv, fv, g):
            return mdl.event_value(t, unravel(y), args_of(branch, pv, fv, g))

        def pressure(ys, branch, pv, fv, g):
            return jax.vmap(lambda y: mdl.observe(unravel_p(pv), unravel(y), branch,
                                                  tuple(fv[:4]), g)["p"])(ys)

        f_j, jac_j = jax.jit(field), jax.jit(jax.jacfwd(field, argnums=1))
        ev_j, p_j = jax.jit(event), jax.jit(pressure)
        self.f = lambda t, y, branch=0: np.asarray(f_j(t, y, branch, *args))
        self.jac = lambda t, y, branch=0: np.asarray(jac_j(t, y, branch, *args))
        self.event = lambda t, y, branch=0: float(ev_j(t, y, branch, *args))

        def pressure_np(ys, branch=0):  # padded to a power of two: few shapes, few compiles
            ys = np.atleast_2d(ys)
            n = ys.shape[0]
            size = 1 << max(4, (n - 1).bit_length())
            pad = np.concatenate([ys, np.repeat(ys[-1:], size - n, axis=0)])
            return np.asarray(p_j(pad, branch, *args))[:n]

        self.pressure = pressure_np


def flat_problem(scene, model=None, params=None) -> FlatProblem:
    """The scene's equations for a peer integrator (see :class:`FlatProblem`). Gated vents
    keep the gate state of the start (a peer must switch it itself)."""
    return FlatProblem(scene, model, params)


def vector_field(scene, model=None, params=None) -> FlatField:
    """``(f, y0, jac)`` of the scene's scaled equations on flat NumPy vectors: ``f(t, y,
    branch=0)``, the initial state, and the Jacobian ``jac(t, y, branch=0)`` (``branch``: the
    hybrid cap's stable branch, 0 before a snap, 1 after). For scipy's ``solve_ivp``."""
    p = flat_problem(scene, model, params)
    return FlatField(p.f, p.y0, p.jac)
