"""Non-axisymmetric stability along an axisymmetric cap path (solid level): the first load at
which a Fourier mode n >= 2 becomes unstable under volume control (thin caps snap
asymmetrically, Fig. 1a of the paper).

Perturbation of the axisymmetric state (r, z)(R, Z), in the rotating basis at angle Theta:

    x = (r + u cos nT) e_r + v sin nT e_theta + (z + w cos nT) e_z

with u, v, w interpolated like the positions (Q9). The columns of F (reference radial, hoop,
axial unit vectors) are

    f_r = (r_R + u_R c, v_R s, z_R + w_R c)
    f_h = (-(n u + v) s, r + u c + n v c, -n w s) / R
    f_z = (r_Z + u_Z c, v_Z s, z_Z + w_Z c),        c = cos nT, s = sin nT.

F is affine in (u, v, w), so the second variation is int W_FF[dF, dF]; over Theta its
integrand is c^2 A + s^2 B + cs C, whose mean is (A + B)/2: the energy evaluated at
(c, s) = (1, 0) and (0, 1) with weight pi each is exact. The same holds for the chamber volume
V = 1/3 int x . (x_s x x_T) ds dT over the mid-surface line (a ruled surface between its
nodes). Under volume control the first variation of V vanishes for n >= 1, so the state is
stable in mode n while

    S_n = d2U/dq_n^2 - P d2V/dq_n^2

is positive definite. Along the path the sign of det S_n (from a sparse LU) changes where an
eigenvalue crosses zero; the crossing is placed by linear interpolation of the eigenvalue
nearest zero (shift-invert) between the two bracketing steps. Nodes on the axis and at the
clamped edge are fixed (u = v = w = 0; n >= 2).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh, splu

from .._jax import jax_module, jax_numpy
from ..errors import MetacapError


class ModeStability:
    """Stiffness of Fourier mode n about an axisymmetric state of a
    :class:`metacap_sim.laws.cap_solid.SolidModel` (dimensionless, like the model)."""

    def __init__(self, model):
        jax = jax_module()
        jnp = jax_numpy()
        self.model = model
        full, reduced = model._points(3), model._points(2)
        conn = model.conn

        def columns(x, p, pts, n, c, s):
            N, dN, Rg, _ = pts
            g = jnp.einsum("ka,gkb->gab", x, dN)  # d(r, z)/d(R, Z)
            d = jnp.einsum("ka,gkb->gab", p, dN)  # d(u, v, w)/d(R, Z)
            r, (u, v, w) = N @ x[:, 0], (N @ p[:, 0], N @ p[:, 1], N @ p[:, 2])
            f_r = jnp.stack([g[:, 0, 0] + d[:, 0, 0] * c, d[:, 1, 0] * s,
                             g[:, 1, 0] + d[:, 2, 0] * c], axis=1)
            f_z = jnp.stack([g[:, 0, 1] + d[:, 0, 1] * c, d[:, 1, 1] * s,
                             g[:, 1, 1] + d[:, 2, 1] * c], axis=1)
            f_h = jnp.stack([-(n * u + v) * s, r + u * c + n * v * c, -n * w * s],
                            axis=1) / Rg[:, None]
            return f_r, f_h, f_z

        def element(p, x, fp, rp, is_rib, n):
            total = 0.0
            for c, s in ((1.0, 0.0), (0.0, 1.0)):  # the mean over Theta, weight pi each
                total = total + 0.5 * model.section(columns(x, p, fp, n, c, s),
                                                    columns(x, p, rp, n, c, s),
                                                    fp[3], rp[3], is_rib)
            return total

        hess = jax.vmap(jax.hessian(element), in_axes=(0, 0, 0, 0, 0, None))
        self._element_hessians = jax.jit(hess)
        self._args = (tuple(jnp.asarray(a) for a in full), tuple(jnp.asarray(a) for a in reduced),
                      jnp.asarray(model.kinds == "rib"))
        dofs = np.stack([3 * conn, 3 * conn + 1, 3 * conn + 2], axis=2).reshape(len(conn), 27)
        self._rows = np.repeat(dofs, 27, axis=1).ravel()
        self._cols = np.tile(dofs, (1, 27)).ravel()
        self._zero = jnp.zeros((len(conn), 9, 3))

        def volume(p, r, z, n):
            total = 0.0
            xg, wg = np.polynomial.legendre.leggauss(2)
            for c, s in ((1.0, 0.0), (0.0, 1.0)):
                for xi, wi in zip(0.5 * (xg + 1), 0.5 * wg):
                    def at(f, xi=xi):
                        return f[:-1] + xi * (f[1:] - f[:-1])
                    rr, zz = at(r), at(z)
                    u, v, w = at(p[:, 0]), at(p[:, 1]), at(p[:, 2])
                    pos = jnp.stack([rr + u * c, v * s, zz + w * c], axis=1)
                    ds = jnp.stack([jnp.diff(r) + jnp.diff(p[:, 0]) * c, jnp.diff(p[:, 1]) * s,
                                    jnp.diff(z) + jnp.diff(p[:, 2]) * c], axis=1)
                    dt = jnp.stack([-(n * u + v) * s, rr + u * c + n * v * c, -n * w * s],
                                   axis=1)
                    total = total - math.pi / 3 * wi * jnp.sum(pos * jnp.cross(ds, dt))
            return total

        self._volume_hessian = jax.jit(jax.hessian(volume))
        mid = model.mid
        mid_dofs = np.stack([3 * mid, 3 * mid + 1, 3 * mid + 2], axis=1).ravel()
        self._hv_rows, self._hv_cols = (a.ravel() for a in np.meshgrid(mid_dofs, mid_dofs,
                                                                       indexing="ij"))
        nodes = model.X.shape[0]
        on_axis = np.isclose(model.X[:, 0], 0.0, atol=1e-12)
        fixed_nodes = np.flatnonzero(on_axis | model._edge_nodes)
        fixed = np.concatenate([3 * fixed_nodes, 3 * fixed_nodes + 1, 3 * fixed_nodes + 2])
        self.free = np.setdiff1d(np.arange(3 * nodes), fixed)
        self._n_dofs = 3 * nodes

    def matrix(self, q, pressure, n):
        """S_n = d2U - P d2V at state q (model units), on the free mode dofs (sparse)."""
        if n < 2:
            raise MetacapError(f"Fourier modes n >= 2 are checked, not n = {n}")
        K, HV = self.hessians(q, n)
        return sp.csc_matrix((K - pressure * HV)[self.free][:, self.free])

    def hessians(self, q, n):
        """d2U/dq_n^2 and d2V/dq_n^2 over all mode dofs (u, v, w of each node), as the sums
        of the (c, s) = (1, 0) and (0, 1) samples, each of weight pi (n >= 1)."""
        m = self.model
        xe = np.asarray(q).reshape(-1, 2)[m.conn]
        h = np.asarray(self._element_hessians(self._zero, xe, *self._args, float(n)))
        K = sp.csr_matrix((h.ravel(), (self._rows, self._cols)),
                          shape=(self._n_dofs, self._n_dofs))
        r, z = m.meridian(q)
        hv = np.asarray(self._volume_hessian(np.zeros((r.size, 3)), r, z, float(n)))
        HV = sp.csr_matrix((hv.ravel(), (self._hv_rows, self._hv_cols)),
                           shape=(self._n_dofs, self._n_dofs))
        return K, HV


def det_sign(S):
    """Sign of det S from its sparse LU (unit-diagonal L; permutation parities)."""
    lu = splu(S)
    sign = np.prod(np.sign(lu.U.diagonal()))
    for perm in (lu.perm_r, lu.perm_c):
        sign *= _parity(perm)
    return sign


def _parity(perm):
    seen = np.zeros(perm.size, bool)
    sign = 1
    for i in range(perm.size):
        if not seen[i]:
            j, length = i, 0
            while not seen[j]:
                seen[j] = True
                j = perm[j]
                length += 1
            if length % 2 == 0:
                sign = -sign
    return sign


def nearest_eigenvalue(S):
    """The eigenvalue of the symmetric S nearest zero (shift-invert Lanczos)."""
    return float(eigsh(S, k=1, sigma=0.0, which="LM", return_eigenvectors=False)[0])


class OnsetTracker:
    """Watches the modes ``modes`` (n >= 2) along a path, step by step, and records the first
    crossing: ``onset`` = (n, dV, P) in model units, or None."""

    def __init__(self, model, modes):
        self.modes = sorted({int(n) for n in modes})
        if not self.modes or self.modes[0] < 2:
            raise MetacapError(f"non-axisymmetric modes must be n >= 2, not {self.modes}")
        self.stability = ModeStability(model)
        self.previous = None
        self.onset = None

    def check(self, q, pressure, dv):
        """Add the path point (q, P, dV); returns True once an onset is found."""
        matrices = {n: self.stability.matrix(q, pressure, n) for n in self.modes}
        signs = {n: det_sign(S) for n, S in matrices.items()}
        if self.previous is not None:
            q0, p0, dv0, signs0 = self.previous
            best = None
            for n in self.modes:
                if signs0[n] > 0 > signs[n]:
                    la = nearest_eigenvalue(self.stability.matrix(q0, p0, n))
                    lb = nearest_eigenvalue(matrices[n])
                    t = min(max(la / (la - lb), 0.0), 1.0) if la != lb else 0.5
                    if best is None or t < best[0]:
                        best = (t, n)
            if best is not None:
                t, n = best
                self.onset = (n, dv0 + t * (dv - dv0), p0 + t * (pressure - p0))
        self.previous = (q.copy(), pressure, dv, signs)
        return self.onset is not None
