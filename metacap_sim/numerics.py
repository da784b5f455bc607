"""Small numerical helpers shared by the models: bracketed roots (NumPy and JAX), grids."""

import numpy as np


def law_grid(law, lo, hi, minimum=400):
    """The law's break points in [lo, hi] [m^3]; a uniform grid of ``minimum`` points is added
    when the table has fewer break points than that in the interval."""
    pts = law.breaks[(law.breaks > lo) & (law.breaks < hi)]
    extra = np.linspace(lo, hi, minimum) if pts.size < minimum else []
    return np.unique(np.concatenate(([lo, hi], pts, extra)))


def find_root(f, lo, hi, xtol=1e-14, max_iter=100):
    """Vectorised bracketed root of f on [lo, hi] (f(lo), f(hi) of opposite signs or zero).

    The Illinois variant of regula falsi: superlinear on smooth functions, and the bracket is
    kept, so it never leaves [lo, hi]. A bracket is done when its last step or its width is
    below ``xtol`` relative to the root (absolute for roots at zero), or f hits zero.
    """
    a, b = np.array(lo, dtype=float), np.array(hi, dtype=float)
    fa, fb = f(a), f(b)
    step = np.abs(b - a)
    for _ in range(max_iter):
        scale = xtol * np.maximum(np.abs(a), np.abs(b)) + 1e-300
        done = (step <= scale) | (np.abs(b - a) <= scale) | (fb == 0) | (fa == 0)
        if np.all(done):
            break
        denom = np.where(fb != fa, fb - fa, 1.0)
        c = np.where(fb != fa, b - fb * (b - a) / denom, 0.5 * (a + b))
        c = np.clip(c, np.minimum(a, b), np.maximum(a, b))
        fc = f(c)
        crossed = np.sign(fc) != np.sign(fb)
        a, fa = (np.where(done, a, np.where(crossed, b, a)),
                 np.where(done, fa, np.where(crossed, fb, 0.5 * fa)))
        step = np.where(done, step, np.abs(c - b))
        b, fb = np.where(done, b, c), np.where(done, fb, fc)
    return np.where(fa == 0, a, b)


def narrow_bracket(f_at, grid, left, right, f_left_sign):
    """Shrink brackets [left, right] of a function with one sign change to one grid interval.

    ``f_at(i)`` gives the function at ``grid[i]`` for each bracket (i an index array), so a
    caller can use values tabulated on the grid; ``f_left_sign`` is its sign at ``left``. A
    vectorised binary search over the grid points inside each bracket; returns the new ends.
    """
    lo = np.searchsorted(grid, left, side="right") - 1  # grid[lo] <= left: virtual end
    hi = np.searchsorted(grid, right, side="left")  # grid[hi] >= right: virtual end
    while np.any(active := hi - lo > 1):
        mid = (lo + hi) // 2
        same = np.sign(f_at(np.clip(mid, 0, grid.size - 1))) == f_left_sign
        lo = np.where(active & same, mid, lo)
        hi = np.where(active & ~same, mid, hi)
    new_left = np.maximum(left, grid[np.clip(lo, 0, grid.size - 1)])
    new_right = np.minimum(right, grid[np.clip(hi, 0, grid.size - 1)])
    return new_left, new_right


def jax_root(f, lo, hi, increasing=True, iterations=50):
    """Root of a monotone scalar JAX function f on [lo, hi] (clamped to the ends), usable under
    jit, vmap and grad: bisection with the gradient stopped, then one Newton step
    x - f(x)/f'(x) whose value is held at the bisection result, so the derivative of the root
    with respect to what f closes over is the implicit-function one, -f_theta / f_x."""
    from ._jax import jax_module, jax_numpy

    jax, jnp = jax_module(), jax_numpy()

    def body(_, bounds):
        a, b = bounds
        mid = 0.5 * (a + b)
        below = (f(mid) > 0) == increasing  # the root lies below mid
        return jnp.where(below, a, mid), jnp.where(below, mid, b)

    a, b = jax.lax.fori_loop(0, iterations, body,
                             (jax.lax.stop_gradient(lo + 0.0 * hi),
                              jax.lax.stop_gradient(hi + 0.0 * lo)))
    x0 = jax.lax.stop_gradient(0.5 * (a + b))
    value, slope = jax.jvp(f, (x0,), (jnp.ones_like(x0),))
    step = jnp.where(jnp.abs(slope) > 0, value / jnp.where(slope == 0, 1.0, slope), 0.0)
    step = jnp.where(jnp.isfinite(step), step, 0.0)  # a slope that underflows: no step
    return x0 - (step - jax.lax.stop_gradient(step))
