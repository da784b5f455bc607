"""The axisymmetric solid level of the cap model: the meridional section meshed through its
thickness, for the sections where a shell theory stops being valid (the metacap's 8 mm ribs on
a 2.25 mm shell, h/R = 0.34). It shares the load, the continuation and the output of
:func:`metacap_sim.laws.shell.solve_cap` (``model="solid"``), and checks the shell level.

Model
-----
Reference section, in the polar coordinates (phi, y) of the sphere of radius R (y the height
above the base shell's mid-surface, along the normal): the base shell y in [-t/2, t/2] and, on
the side of the ribs, the ring (height t_c over its polar span) and the radial ribs (height t_r
from phi = Phi - phi_r to the edge). It is meshed with 9-node Lagrange quadrilaterals (Q9,
``layers`` through the shell, elements of about the same height in the ribs), mapped on the
sphere. Unknowns: the current (r, z) of every node; on the axis r = 0; every node of the
clamped edge phi = Phi is fixed.

Kinematics (axisymmetric, large strain and rotation, no torsion), with reference coordinates
(R, Z) and current (r, z):

    F = [[dr/dR, dr/dZ, 0], [dz/dR, dz/dZ, 0], [0, 0, lambda_h]],  lambda_h = r / R
    I1 = tr C,  I2 = (I1^2 - tr C^2)/2,  J = det F,  C = F^T F

Energy U = int W(I1, I2, J) 2 pi R dA over the reference section (3 x 3 Gauss points), W the
material's :meth:`solid_energy`. Incompressible materials are nearly incompressible: their
isochoric energy, plus kappa/2 (ln J)^2 with kappa = ``bulk_ratio`` mu integrated on 2 x 2
points (selective reduced integration: no volumetric locking of the thin shell in bending).

Radial ribs (N ribs of azimuthal width theta_r, area fraction f = N theta_r / 2 pi), smeared
into an axisymmetric layer of weight f, in one of :data:`RIB_MODELS`:

- ``"slotted"`` (default): the slots between the ribs let them deform freely in the hoop
  direction: W_rib(F) = f min over alpha of W(F with its hoop column f_h -> alpha f_h/|f_h|)
  (zero hoop normal stress in the ribs; they stiffen the meridian, not the hoop, and keep
  their shear stiffness across their width). The lower bound of the ribs' hoop stiffness.
- ``"bonded"``: W_rib = f W(F): the ribs carry hoop stress as a continuous layer (the upper
  bound; real ribs of 35 deg on 45 deg lie between, their hoop stress falling to zero at each
  slot over a shear-lag length of about their height).

The ring rib is an isotropic part of the section. Load: as in the shell level, the volume
swept by the base shell's mid-surface (a line of nodes), with the pressure as multiplier; for
an incompressible material it equals the volume swept by either face of the section.

Validity and cost
-----------------
Exact hyperelastic kinematics through the thickness: transverse shear, thickness change and
the rib's own section are resolved, which the Kirchhoff shell omits. What stays reduced is the
azimuthal structure of the ribs (the two bounds above) and non-axisymmetric modes. Cost: a
dense element Hessian per Q9 element by JAX autodiff (vmapped), a sparse LU per Newton step.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from .._jax import jax_module, jax_numpy
from ..errors import MetacapError
from .shell_geometry import meridian_volume

RIB_MODELS = ("slotted", "bonded")
NEWTON_HOOP = 8  # Newton iterations for the ribs' relaxed hoop stretch (compressible only)


def _lagrange3(x):
    """Quadratic Lagrange polynomials on the nodes -1, 0, 1 and their derivatives."""
    n = np.array([0.5 * x * (x - 1), 1 - x * x, 0.5 * x * (x + 1)])
    d = np.array([x - 0.5, -2 * x, x + 0.5])
    return n, d


def _q9(xi, eta):
    """Shape functions N (9,) and derivatives dN/d(xi, eta) (9, 2) of the Q9 element; node
    k = 3 a + b sits at (xi, eta) = (a - 1, b - 1)."""
    nx, dx = _lagrange3(xi)
    ne, de = _lagrange3(eta)
    N = np.outer(nx, ne).ravel()
    dN = np.stack([np.outer(dx, ne).ravel(), np.outer(nx, de).ravel()], axis=1)
    return N, dN


def _gauss(order):
    x, w = np.polynomial.legendre.leggauss(order)
    return [(a, b, wa * wb) for a, wa in zip(x, w) for b, wb in zip(x, w)]


class SolidModel:
    """Dimensionless axisymmetric solid model: lengths / R, energies / (material.scale R^3).
    Same interface as the shell level's model: ``q0``, ``free``, ``V0``, ``energy(q)``,
    ``volume(q)``, ``meridian(q)``."""

    kind = "solid (Q9 elements through the thickness)"
    newton_iterations = 3  # its Newton takes one more iteration than the shell's (step growth)

    def __init__(self, geometry, material, elements: int, rib_model="slotted", *, layers=2,
                 bulk_ratio=1000.0):
        if rib_model not in RIB_MODELS:
            raise MetacapError(f"solid rib model must be one of {', '.join(RIB_MODELS)}, "
                               f"not {rib_model!r}")
        if not 1 <= layers <= 8:
            raise MetacapError(f"layers (elements through the shell) must be in 1..8, "
                               f"not {layers}")
        self.g, self.mat, self.rib_model = geometry, material, rib_model
        self.incompressible = material.poisson >= 0.5
        self.bulk_ratio = float(bulk_ratio)
        self._mesh(elements, layers)
        self.description = (f"axisymmetric nearly incompressible solid, Q9 elements, "
                            f"{layers} through the shell; radial ribs smeared ({rib_model})"
                            if self.incompressible else
                            f"axisymmetric compressible solid, Q9 elements, {layers} through "
                            f"the shell; radial ribs smeared ({rib_model})")
        self._compile()
        self.V0 = self.volume(self.q0)[0]

    # ------------------------------------------------------------------ mesh
    def _mesh(self, elements, layers):
        g = self.g
        R = g.radius
        t = g.thickness / R
        bps = g.breakpoints()
        counts = np.maximum(1, np.round(elements * np.diff(bps) / g.angle)).astype(int)
        edges = np.concatenate([np.linspace(a, b, k, endpoint=False)
                                for a, b, k in zip(bps[:-1], bps[1:], counts)] + [[bps[-1]]])
        n_phi = edges.size - 1
        tc = g.ring_thickness / R if g.has_ring else 0.0
        tr = g.rib_thickness / R if g.has_ribs else 0.0
        # heights: the shell in `layers` rows, the ring and rib tops as row edges above it
        h_el = t / layers
        y_edges = list(np.linspace(-t / 2, t / 2, layers + 1))
        for top in sorted({tc, tr} - {0.0}):
            lo = y_edges[-1]
            hi = t / 2 + top
            if hi > lo + 1e-12:
                k = max(1, round((hi - lo) / (1.5 * h_el)))
                y_edges += list(np.linspace(lo, hi, k + 1)[1:])
        y_edges = np.array(y_edges)
        n_y = y_edges.size - 1
        # node grid (element edges and mid-points)
        phi_n = np.empty(2 * n_phi + 1)
        phi_n[0::2] = edges
        phi_n[1::2] = 0.5 * (edges[:-1] + edges[1:])
        y_n = np.empty(2 * n_y + 1)
        y_n[0::2] = y_edges
        y_n[1::2] = 0.5 * (y_edges[:-1] + y_edges[1:])
        sign = 1.0 if g.ribs_outside else -1.0
        phi_c = 0.5 * (edges[:-1] + edges[1:])
        ring = g.has_ring & (phi_c > g.ring_start) & (phi_c < g.ring_start + g.ring_angle)
        ribs = g.has_ribs & (phi_c > g.angle - g.rib_angle)
        elems, kinds = [], []
        for i in range(n_phi):
            for j in range(n_y):
                top = y_edges[j + 1] - t / 2  # height of the element's top above the shell
                if top <= 1e-12 or ring[i] and top <= tc + 1e-12:
                    kind = "iso"
                elif ribs[i] and top <= max(tr, tc if ring[i] else 0.0) + 1e-12:
                    kind = "rib"
                else:
                    continue
                elems.append([(2 * i + a, 2 * j + b) for a in range(3) for b in range(3)])
                kinds.append(kind)
        grid = np.array(elems)  # (E, 9, 2) grid indices
        flat = grid[..., 0] * (2 * n_y + 1) + grid[..., 1]
        used, conn = np.unique(flat, return_inverse=True)
        conn = conn.reshape(flat.shape)
        ip, iy = np.divmod(used, 2 * n_y + 1)
        rho = 1.0 + sign * y_n[iy]
        X = np.stack([rho * np.sin(phi_n[ip]), rho * np.cos(phi_n[ip])], axis=1)
        self.conn, self.kinds = conn, np.array(kinds)
        self.X = X
        self.q0 = X.ravel()  # q = [r0, z0, r1, z1, ...]
        fixed = np.concatenate([2 * np.flatnonzero(ip == 0),
                                2 * np.flatnonzero(ip == 2 * n_phi),
                                2 * np.flatnonzero(ip == 2 * n_phi) + 1])
        self.free = np.setdiff1d(np.arange(self.q0.size), fixed)
        self._edge_nodes = ip == 2 * n_phi
        mid_row = int(np.argmin(np.abs(y_n)))
        mid = np.flatnonzero(iy == mid_row)
        self.mid = mid[np.argsort(ip[mid])]
        self.meridian_z = 2 * self.mid + 1  # the z dofs of the mid-surface line, pole first
        self.elements = n_phi
        self.mesh = (f"{n_phi} Q9 elements along the meridian, {layers} through the shell, "
                     f"{len(elems)} in all, {used.size} nodes")
        self.rib_fraction = g.rib_fraction

    # ------------------------------------------------------------------ energy
    def _points(self, order):
        """Per element and Gauss point: shape functions, their reference gradients, the
        reference radius and the weight 2 pi R detJ0 w."""
        Xe = self.X[self.conn]  # (E, 9, 2)
        Ns, dNs, Rs, ws = [], [], [], []
        for xi, eta, w in _gauss(order):
            N, dN = _q9(xi, eta)
            J0 = np.einsum("eka,kb->eab", Xe, dN)  # dX/dxi
            det = J0[:, 0, 0] * J0[:, 1, 1] - J0[:, 0, 1] * J0[:, 1, 0]
            inv = np.linalg.inv(J0)
            dNX = np.einsum("kb,eba->eka", dN, inv)  # dN/dX
            Rg = Xe[:, :, 0] @ N
            Ns.append(np.broadcast_to(N, (len(Xe), 9)))
            dNs.append(dNX)
            Rs.append(Rg)
            ws.append(2 * math.pi * Rg * np.abs(det) * w)
        return (np.stack(Ns, 1), np.stack(dNs, 1), np.stack(Rs, 1), np.stack(ws, 1))

    def _compile(self):
        jax = jax_module()
        jnp = jax_numpy()
        mat, kappa = self.mat, self.bulk_ratio
        full = self._points(3)
        reduced = self._points(2)
        ratio = 0.0 if self.incompressible else None
        has_ribs = bool(np.any(self.kinds == "rib"))

        def invariants(f_r, f_h, f_z):
            # F = [f_r, f_h, f_z]: the images of the reference radial, hoop and axial unit
            # vectors, in the current (e_r, e_theta, e_z) basis
            I1 = f_r @ f_r + f_h @ f_h + f_z @ f_z
            I2 = (jnp.sum(jnp.cross(f_r, f_h) ** 2) + jnp.sum(jnp.cross(f_h, f_z) ** 2)
                  + jnp.sum(jnp.cross(f_z, f_r) ** 2))
            return I1, I2, f_r @ jnp.cross(f_h, f_z)

        def w_full(f_r, f_h, f_z):
            I1, I2, J = invariants(f_r, f_h, f_z)
            return mat.solid_energy(I1, I2, J, ratio, xp=jnp)

        def w_hoop_free(f_r, f_h, f_z):
            # the ribs' hoop stress relaxed: W at f_h -> alpha e, e = f_h/|f_h| (the
            # direction kept, so shear across a rib still costs energy), alpha minimising W.
            # Incompressible: alpha = 1/(e . f_z x f_r) (J = 1, exact, no penalty).
            # Compressible: Newton to alpha* outside the derivatives, then one differentiated
            # Newton step, which gives the exact first and second derivatives of the minimum
            # (the Schur complement)
            e = f_h / jnp.sqrt(f_h @ f_h)
            if self.incompressible:
                al = 1.0 / (e @ jnp.cross(f_z, f_r))
                I1, I2, _ = invariants(f_r, al * e, f_z)
                return mat.solid_energy(I1, I2, 1.0, 0.0, xp=jnp)

            def w_of(f_r, e, f_z, al):
                return mat.solid_energy(*invariants(f_r, al * e, f_z), None, xp=jnp)

            d1 = jax.grad(w_of, 3)
            d2 = jax.grad(d1, 3)
            fixed = [jax.lax.stop_gradient(v) for v in (f_r, e, f_z)]
            al = jax.lax.stop_gradient(jnp.sqrt(f_h @ f_h))
            for _ in range(NEWTON_HOOP):
                al = jnp.maximum(al - d1(*fixed, al) / d2(*fixed, al), 0.5 * al)
            al = al - d1(f_r, e, f_z, al) / d2(f_r, e, f_z, al)
            return w_of(f_r, e, f_z, al)

        def volumetric(f_r, f_h, f_z):
            return 0.5 * kappa * jnp.log(invariants(f_r, f_h, f_z)[2]) ** 2

        def section(full_cols, red_cols, w, wr, is_rib):
            """Energy of one element from the columns of F at its full (3 x 3) and reduced
            (2 x 2) Gauss points (each (G, 3) arrays) and the points' weights."""
            iso = jnp.sum(w * jax.vmap(w_full)(*full_cols))
            if self.incompressible:
                iso = iso + jnp.sum(wr * jax.vmap(volumetric)(*red_cols))
            if self.rib_model == "bonded" or not has_ribs:
                return jnp.where(is_rib, self.rib_fraction * iso, iso)
            rib = self.rib_fraction * jnp.sum(w * jax.vmap(w_hoop_free)(*full_cols))
            return jnp.where(is_rib, rib, iso)

        def columns(x, pts):
            N, dN, Rg, _ = pts
            g = jnp.einsum("ka,gkb->gab", x, dN)  # d(r, z)/d(R, Z)
            zero = jnp.zeros_like(Rg)
            f_r = jnp.stack([g[:, 0, 0], zero, g[:, 1, 0]], axis=1)
            f_z = jnp.stack([g[:, 0, 1], zero, g[:, 1, 1]], axis=1)
            f_h = jnp.stack([zero, (N @ x[:, 0]) / Rg, zero], axis=1)
            return f_r, f_h, f_z

        def element(x, full_pts, red_pts, is_rib):
            return section(columns(x, full_pts), columns(x, red_pts), full_pts[3],
                           red_pts[3], is_rib)

        self.section = section  # used by the non-axisymmetric modes (metacap_sim.laws.cap_modes)

        def parts(xe, full_pts, red_pts, is_rib):
            e, g = jax.vmap(jax.value_and_grad(element))(xe, full_pts, red_pts, is_rib)
            h = jax.vmap(jax.hessian(element))(xe, full_pts, red_pts, is_rib)
            return jnp.sum(e), g, h

        self._parts = jax.jit(parts)
        self._energy_only = jax.jit(lambda xe, f, r, k: jnp.sum(jax.vmap(element)(xe, f, r, k)))
        self._args = (tuple(jnp.asarray(a) for a in full), tuple(jnp.asarray(a) for a in reduced),
                      jnp.asarray(self.kinds == "rib"))
        dofs = np.stack([2 * self.conn, 2 * self.conn + 1], axis=2).reshape(len(self.conn), 18)
        self._dofs = dofs
        self._rows = np.repeat(dofs, 18, axis=1).ravel()
        self._cols = np.tile(dofs, (1, 18)).ravel()

    def energy(self, q, derivatives=True):
        """Strain energy U(q) and (optionally) its gradient and sparse Hessian in q."""
        xe = q.reshape(-1, 2)[self.conn]
        if not derivatives:
            U = float(self._energy_only(xe, *self._args))
            if not math.isfinite(U):
                raise FloatingPointError("non-finite energy")
            return U, None, None
        U, g, h = self._parts(xe, *self._args)
        g, h = np.asarray(g).reshape(-1, 18), np.asarray(h).reshape(-1, 18 * 18)
        if not (math.isfinite(float(U)) and np.all(np.isfinite(g)) and np.all(np.isfinite(h))):
            raise FloatingPointError("non-finite energy")
        n = q.size
        grad = np.bincount(self._dofs.ravel(), g.ravel(), minlength=n)
        H = sp.csr_matrix((h.ravel(), (self._rows, self._cols)), shape=(n, n))
        return float(U), grad, H

    # ------------------------------------------------------------------ load
    def meridian(self, q):
        """The base shell's mid-surface nodes (r, z) of state q, pole to edge."""
        x = q.reshape(-1, 2)[self.mid]
        return x[:, 0], x[:, 1]

    def volume(self, q, derivatives=False):
        """Chamber-side volume of the mid-surface line (:func:`meridian_volume`), with its
        gradient and sparse Hessian in q."""
        r, z = self.meridian(q)
        V, g, H = meridian_volume(r, z, derivatives)
        if not derivatives:
            return V, None, None
        idx = np.concatenate([2 * self.mid, 2 * self.mid + 1])
        grad = np.zeros(q.size)
        grad[idx] = g
        Hc = H.tocoo()
        return V, grad, sp.csr_matrix((Hc.data, (idx[Hc.row], idx[Hc.col])),
                                      shape=(q.size, q.size))
