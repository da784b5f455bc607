"""The 3-D level of the cap model: discrete radial ribs, no smearing.

One sector of the cap (:mod:`metacap_sim.laws.cap_sector`: by default half a rib pitch, theta in
[0, pi/N], from the middle of a rib to the middle of the gap; or a full pitch between the
middles of two ribs or of two gaps) is meshed with 27-node hexahedra (Q2) and loaded under
volume control like the axisymmetric levels; :func:`solve_cap_3d` returns the same
:class:`metacap_sim.laws.shell.CapPath` (P-V path, peaks, valleys, volume folds, energies), with
the tangent's negative eigenvalues at every point and the bifurcations (:class:`Cap3DPath`).

Model
-----
Unknowns: the displacement of every node, in the directions its boundary allows. The planes
theta = 0 and theta = alpha are mirror planes (the normal displacement is zero there: on half
a pitch the path admits the axisymmetric mode and the modes cos(k N theta) of the rib pattern;
on a full pitch also the modes that alternate from rib to rib, cos((k + 1/2) N theta) about
a rib's or a gap's middle); the axis moves along itself; every node of the clamped edge
phi = Phi is fixed.

Stability: the tangent stiffness K = d^2 U - P d^2 V at a state of the path (symmetric about
both planes) is block diagonal in the fields' parities about the two planes
(:data:`PARITY_CLASSES`), each block the same element Hessians under other boundary
directions. The number of negative eigenvalues of each block (class SS at fixed volume) is
the inertia of its sparse LDL^T factors (:func:`negative_eigenvalues`); a change of a count
without a volume fold is a bifurcation. In class SS the path can switch onto the new branch
(null vector of the bordered stiffness as the predictor); the other classes break the
sector's symmetry and are reported: a full pitch starting at the right plane turns the
rib-alternating ones into class SS.

Landing: past a volume fold, or a bifurcation the path does not switch onto, the state is
unstable at fixed volume and the cap jumps at that volume. It comes to rest at a local
minimum of U on V(q) = V (grad U = P grad V with Z^T K Z positive definite), found from the
unstable state moved along its unstable mode by a shifted Newton method with a line search
(:func:`land`; the energy drops at every iterate); the path goes on from there
(``solve_cap_3d(initial=...)``, toward larger or smaller volume).

Material: an isochoric strain energy W~ (the material's :meth:`solid_energy` with no
volumetric part: for the neo-Hookean, W~ = mu/2 (J^(-2/3) I1 - 3)), made nearly incompressible
by a mixed Q2/P1-disc volumetric energy (the pressure field linear and discontinuous per
element, condensed element by element):

    U = int W~(F) dV + kappa/2 int (Pi J - 1)^2 dV,

Pi J the L2 projection of J = det F on the element's linear functions {1, xi, eta, zeta}.
Q2/P1-disc is inf-sup stable, so no volumetric locking as kappa/mu grows; the result
converges to the incompressible one like mu/kappa (``bulk_ratio`` = kappa/mu, default 1000;
the study benchmarks/metacap_reading.py checks 1000 against 10000). Gauss rule 3 x 3 x 3.

Load: dV is the volume swept by the base shell's mid-surface toward its centre of curvature
(as the axisymmetric levels take it; for an incompressible solid it equals the volume swept
by the face the gas presses on), over the whole cap: by the divergence theorem with the origin
at the centre of the clamped circle (the clamp plane and the mirror planes contribute nothing),

    V_dome = (2 pi / alpha) * 1/3 int_S X . (dX/dphi x dX/dtheta) dphi dtheta,
    dV = V_dome(reference) - V_dome(current),

exact for the Q2 surface with 3 x 3 Gauss points. Stationarity of U - P (dV - dV_target)
gives grad U = P grad dV; the equilibrium curve in (x, P) is traced by pseudo-arclength
continuation (Newton on the system bordered by the arclength condition, solved by
block elimination with SciPy's SuperLU), as in :func:`metacap_sim.laws.shell.solve_cap`.

Cost: element energies, gradients and Hessians by JAX (vmapped autodiff), one sparse LU per
Newton iteration; about 2 000 - 20 000 unknowns.

Measured (benchmarks/metacap_reading.py): the plain cap t/R = 0.075, first pressure maximum
11.283 / 11.539 / 11.599 kPa at 12 / 24 / 48 elements from pole to edge (observed order 2.09,
Richardson 11.618 kPa: +1.5 % over the axisymmetric solid level, -6.3 % under the Kirchhoff
shell level, which is 8 % stiff at this thickness); kappa/mu = 1e4 moves it by +0.09 %. The
metacap at 10 x 2 elements per half pitch (885 nodes, about 2 500 unknowns): 130-200 steps,
2-4 min of one core with the four inertia counts (114 s on the cheapest reading); a full
pitch has twice the unknowns and about 2.5 x the cost a step. Before the first bifurcation
the full pitch's path equals the half pitch's to 1e-5 (both meshes hold the same elements),
and the half pitch's rib-alternating count change and the full pitch's located bifurcation
agree (2.53-2.67 mL against 2.60 mL on one reading).

Limits: the classes of the half and the full pitch admit the modes n = k N / 2 and n = k N / 4
only (N = 8: n = 2, 4, 6, 8, ... on a full pitch); the others (n odd for N = 8) need a quarter
of the cap or more, and are not checked. Branches that break the mirror symmetry of the
traced sector are not followed.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh, splu

from .._jax import jax_module, jax_numpy
from .cap_sector import HEX_NODES, sector_mesh
from ..errors import MetacapError, SolverError
from .shell import CapPath, classical_pressure
from .shell_geometry import CapGeometry, NeoHookean

log = logging.getLogger(__name__)


def _lagrange3(x):
    """Quadratic Lagrange polynomials on the nodes -1, 0, 1 and their derivatives."""
    return (np.array([0.5 * x * (x - 1), 1 - x * x, 0.5 * x * (x + 1)]),
            np.array([x - 0.5, -2 * x, x + 0.5]))


def _gauss3():
    x, w = np.polynomial.legendre.leggauss(3)
    return x, w


def _hex_basis():
    """Shape functions (G, 27), reference gradients (G, 27, 3), linear functions
    {1, xi, eta, zeta} (G, 4) and weights (G,) at the 27 Gauss points of the Q2 hexahedron."""
    x, w = _gauss3()
    N, dN, P, W = [], [], [], []
    for a, wa in zip(x, w):
        for b, wb in zip(x, w):
            for c, wc in zip(x, w):
                (na, da), (nb, db), (nc, dc) = _lagrange3(a), _lagrange3(b), _lagrange3(c)
                N.append([na[i] * nb[j] * nc[k] for i, j, k in HEX_NODES])
                dN.append([[da[i] * nb[j] * nc[k], na[i] * db[j] * nc[k],
                            na[i] * nb[j] * dc[k]] for i, j, k in HEX_NODES])
                P.append([1.0, a, b, c])
                W.append(wa * wb * wc)
    return np.array(N), np.array(dN), np.array(P), np.array(W)


def _face_basis():
    """Shape functions (G, 9) and reference gradients (G, 9, 2) of the 9-node face (node
    3 a + b at (a - 1, b - 1)) at its 3 x 3 Gauss points, and the weights (G,)."""
    x, w = _gauss3()
    N, dN, W = [], [], []
    for a, wa in zip(x, w):
        for b, wb in zip(x, w):
            (na, da), (nb, db) = _lagrange3(a), _lagrange3(b)
            N.append(np.outer(na, nb).ravel())
            dN.append(np.stack([np.outer(da, nb).ravel(), np.outer(na, db).ravel()], 1))
            W.append(wa * wb)
    return np.array(N), np.array(dN), np.array(W)


class Cap3DModel:
    """Dimensionless 3-D sector model: lengths / R, energies / (mu R^3), pressure / mu.
    The axisymmetric levels' interface: ``q0``, ``free``, ``V0``, ``energy(q)``,
    ``volume(q)``, ``meridian(q)``; q are the generalised displacements (one to three per
    node, in the directions its boundary allows) and the positions are x = X + T q."""

    kind = "3-D solid sector (Q2 hexahedra, Q2/P1-disc mixed)"
    newton_iterations = 3

    def __init__(self, geometry, material, *, n_phi=24, n_theta=4, shell_layers=1,
                 rib_span=None, bulk_ratio=1000.0, sector=None, start="rib"):
        if material.poisson < 0.5:
            raise MetacapError("the 3-D cap level takes an incompressible material "
                               "(NeoHookean, MooneyRivlin, Gent), not a compressible one")
        if not bulk_ratio > 0:
            raise MetacapError(f"bulk_ratio = {bulk_ratio}: must be > 0 (kappa/mu)")
        self.g, self.mat, self.bulk_ratio = geometry, material, float(bulk_ratio)
        self.mesh_data = m = sector_mesh(geometry, n_phi=n_phi, n_theta=n_theta,
                                         shell_layers=shell_layers, rib_span=rib_span,
                                         sector=sector, start=start)
        self.mesh, self.elements, self.rib_model = m.description, n_phi, "discrete (3-D)"
        self.description = (f"3-D nearly incompressible solid, a sector of "
                            f"{math.degrees(m.alpha):.4g} deg between mirror planes, "
                            f"Q2/P1-disc, kappa/mu = {self.bulk_ratio:g}")
        self.T = self._constraints(m, "SS")
        self.T_classes = {c: self.T if c == "SS" else self._constraints(m, c)
                          for c in PARITY_CLASSES}
        self.q0 = np.zeros(self.T.shape[1])
        self.free = np.arange(self.q0.size)
        self._compile(m)
        self.V0 = self.volume(self.q0)[0]

    # ------------------------------------------------------------------ constraints
    @staticmethod
    def _constraints(m, parity):
        """T (3 n x dofs): each node's allowed displacement directions for the fields of
        ``parity`` (:data:`PARITY_CLASSES`: symmetric or antisymmetric about the planes
        theta = 0 and theta = alpha). Clamped: none; on a plane of symmetry the in-plane
        directions (theta = 0: e_x, e_z; theta = alpha: (cos alpha, sin alpha, 0), e_z), on a
        plane of antisymmetry its normal (e_y; (-sin alpha, cos alpha, 0)); the axis: e_z in
        the class SS, else none (a field antisymmetric about a plane through the axis has no
        axial or in-plane part there, and one symmetric about one plane and antisymmetric about
        the other none at all)."""
        ex, ey, ez = np.eye(3)
        e1 = np.array([math.cos(m.alpha), math.sin(m.alpha), 0.0])
        n1 = np.array([-math.sin(m.alpha), math.cos(m.alpha), 0.0])
        on0 = [ex, ez] if parity[0] == "S" else [ey]
        on1 = [e1, ez] if parity[1] == "S" else [n1]
        rows, cols, col = [], [], 0
        vals = []
        for i in range(m.X.shape[0]):
            if m.clamped[i]:
                dirs = []
            elif m.axis[i]:
                dirs = [ez] if parity == "SS" else []
            elif m.plane0[i]:
                dirs = on0
            elif m.plane1[i]:
                dirs = on1
            else:
                dirs = [ex, ey, ez]
            for d in dirs:
                for k in range(3):
                    if d[k] != 0:
                        rows.append(3 * i + k)
                        cols.append(col)
                        vals.append(d[k])
                col += 1
        return sp.csr_matrix((vals, (rows, cols)), shape=(3 * m.X.shape[0], col))

    # ------------------------------------------------------------------ energy and volume
    def _compile(self, m):
        jax, jnp = jax_module(), jax_numpy()
        N, dN, Pl, W = _hex_basis()
        Xe = m.X[m.hexes]  # (E, 27, 3)
        J0 = np.einsum("eka,gkb->egab", Xe, dN)
        det0 = np.linalg.det(J0)
        if np.any(det0 <= 0):
            raise SolverError("3-D cap mesh: an element is inverted in the reference state")
        dNX = np.einsum("gkb,egba->egka", dN, np.linalg.inv(J0))  # dN/dX
        wd = W * det0  # (E, G)
        M = np.einsum("eg,ga,gb->eab", wd, Pl, Pl)
        Minv = np.linalg.inv(M)
        mat, kappa = self.mat, self.bulk_ratio
        Pl_j = jnp.asarray(Pl)

        def element(x, dnx, w, minv):
            F = jnp.einsum("ka,gkb->gab", x, dnx)
            C = jnp.einsum("gka,gkb->gab", F, F)
            I1 = jnp.trace(C, axis1=1, axis2=2)
            I2 = 0.5 * (I1 ** 2 - jnp.sum(C * C, axis=(1, 2)))
            J = jnp.sum(F[:, :, 0] * jnp.cross(F[:, :, 1], F[:, :, 2]), axis=1)  # det F
            iso = jnp.sum(w * mat.solid_energy(I1, I2, J, 0.0, xp=jnp))
            c = minv @ (Pl_j.T @ (w * J))
            Jb = Pl_j @ c
            return iso + 0.5 * kappa * jnp.sum(w * (Jb - 1.0) ** 2)

        def parts(xe, dnx, w, minv):
            e, g = jax.vmap(jax.value_and_grad(element))(xe, dnx, w, minv)
            return jnp.sum(e), g, jax.vmap(jax.hessian(element))(xe, dnx, w, minv)

        self._parts = jax.jit(parts)
        self._energy_only = jax.jit(lambda xe, d, w, mi: jnp.sum(jax.vmap(element)(xe, d, w,
                                                                                   mi)))
        self._args = tuple(jnp.asarray(a) for a in (dNX, wd, Minv))
        self._hex_dofs = self._dofs(m.hexes)
        # the mid-surface volume
        Nf, dNf, Wf = _face_basis()
        factor = 2 * math.pi / m.alpha / 3.0

        def dome(xf):
            xs = jnp.einsum("gk,ka->ga", Nf, xf)
            t1 = jnp.einsum("gk,ka->ga", dNf[:, :, 0], xf)
            t2 = jnp.einsum("gk,ka->ga", dNf[:, :, 1], xf)
            return factor * jnp.sum(Wf * jnp.sum(xs * jnp.cross(t1, t2), axis=1))

        def vparts(xf):
            v, g = jax.vmap(jax.value_and_grad(dome))(xf)
            return -jnp.sum(v), -g, -jax.vmap(jax.hessian(dome))(xf)

        self._vparts = jax.jit(vparts)
        self._face_dofs = self._dofs(m.faces)

    @staticmethod
    def _dofs(nodes):
        d = (3 * nodes[:, :, None] + np.arange(3)).reshape(len(nodes), -1)
        k = d.shape[1]
        return d, np.repeat(d, k, axis=1).ravel(), np.tile(d, (1, k)).ravel()

    def positions(self, q):
        """Current node positions / R, (n, 3)."""
        return self.mesh_data.X + (self.T @ q).reshape(-1, 3)

    def _assemble(self, value, g, h, dofs, full=False):
        """Value, gradient and sparse Hessian in q (``full``: in the 3 n node coordinates)."""
        d, rows, cols = dofs
        n = self.T.shape[0]
        g, h = np.asarray(g).reshape(d.shape), np.asarray(h).ravel()
        if not (math.isfinite(float(value)) and np.all(np.isfinite(g))
                and np.all(np.isfinite(h))):
            raise FloatingPointError("non-finite energy")
        grad = np.bincount(d.ravel(), g.ravel(), minlength=n)
        H = sp.csr_matrix((h, (rows, cols)), shape=(n, n))
        if full:
            return float(value), grad, H
        T = self.T
        return float(value), T.T @ grad, (T.T @ H @ T).tocsr()

    def energy(self, q, derivatives=True, full=False):
        """Strain energy U(q) [mu R^3] (whole cap: the sector's times 2 pi/alpha) and,
        optionally, its gradient and sparse Hessian in q (``full``: in node coordinates)."""
        xe = self.positions(q)[self.mesh_data.hexes]
        f = 2 * math.pi / self.mesh_data.alpha
        if not derivatives:
            U = f * float(self._energy_only(xe, *self._args))
            if not math.isfinite(U):
                raise FloatingPointError("non-finite energy")
            return U, None, None
        U, g, h = self._parts(xe, *self._args)
        U, g, H = self._assemble(U, g, h, self._hex_dofs, full)
        return f * U, f * g, f * H

    def volume(self, q, derivatives=False, full=False):
        """Chamber-side volume -V_dome [R^3] (so dV = V - V0) and, optionally, its gradient
        and sparse Hessian in q (``full``: in node coordinates)."""
        xf = self.positions(q)[self.mesh_data.faces]
        v, g, h = self._vparts(xf)
        if not derivatives:
            return float(v), None, None
        return self._assemble(v, g, h, self._face_dofs, full)

    def stiffness_classes(self, q, P):
        """The tangent stiffness K = H_U - P H_V at (q, P) restricted to the fields of each
        parity class (:data:`PARITY_CLASSES`): {class: sparse K_c}, and the volume gradient in
        q (class SS; the other classes change the volume only at second order)."""
        _, _, HU = self.energy(q, full=True)
        _, gV, HV = self.volume(q, derivatives=True, full=True)
        H = (HU - P * HV).tocsr()
        return {c: (T.T @ H @ T).tocsc() for c, T in self.T_classes.items()}, self.T.T @ gV

    def meridian(self, q):
        """The base shell's mid-surface (r, z) at theta = 0 (through a rib), pole to edge."""
        x = self.positions(q)[self.mesh_data.meridian]
        return np.hypot(x[:, 0], x[:, 1]), x[:, 2] + math.cos(self.g.angle)


PARITY_CLASSES = ("SS", "AA", "SA", "AS")
"""Fields on the sector theta in [0, alpha] by their parity about its planes theta = 0 and
theta = alpha (S symmetric, A antisymmetric; mirrored onto the whole cap). The Fourier modes
each admits: SS cos(n theta) and AA sin(n theta) with n alpha / pi whole, SA cos(n theta) and
AS sin(n theta) with n alpha / pi + 1/2 whole. Half a pitch of N ribs (alpha = pi/N): SS and
AA n = 0, N, 2 N, ...; SA and AS n = N/2, 3 N/2, ... (the rib-alternating modes). A full pitch
(alpha = 2 pi/N): SS and AA also n = N/2, 3 N/2, ...; SA and AS n = N/4, 3 N/4, ... At a state
of the path (class SS) the cap's tangent stiffness is block diagonal in these classes."""


@dataclass
class Cap3DPath(CapPath):
    """A :class:`metacap_sim.laws.shell.CapPath` of the 3-D level with its stability: ``negative``
    {class: (points,) int}, the number of negative eigenvalues of the tangent stiffness in
    each parity class (:data:`PARITY_CLASSES`; class SS at fixed volume, i.e. on the
    constraint's tangent space) at every point, and ``bifurcations``, one dict per change of a
    count that is not a volume fold: ``class``, ``step`` (the first point past it), ``dv_m3``,
    ``p_pa`` (the point before it), ``change`` and ``switched`` (the path went on along the
    new branch); ``model`` (the :class:`Cap3DModel`) and ``state``, the last point's
    dimensionless (q, P / mu), to land from (:func:`land`) or continue from."""

    negative: dict = field(default_factory=dict)
    bifurcations: list = field(default_factory=list)
    model: Cap3DModel | None = field(default=None, repr=False, compare=False)
    state: np.ndarray | None = field(default=None, repr=False, compare=False)


def _negative_pivots(K):
    """The number of negative eigenvalues of the symmetric sparse matrix K and its factors:
    by Sylvester's law of inertia, the negative pivots d_i of P K P^T = L D L^T (SuperLU with a
    symmetric fill-reducing ordering, diagonal pivots only: U = D L^T)."""
    lu = splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
              options={"SymmetricMode": True})
    if np.any(lu.perm_r != lu.perm_c):
        raise SolverError("3-D cap inertia: the factorisation left the diagonal (a zero pivot)")
    return int(np.count_nonzero(lu.U.diagonal() < 0)), lu


def negative_eigenvalues(fe, q, P):
    """{class: number of negative eigenvalues} of the tangent stiffness K = H_U - P H_V of
    the model ``fe`` (:class:`Cap3DModel`) at (q, P) in each parity class. In class SS the
    count is at fixed volume, the inertia of Z^T K Z (Z a basis of the fields with
    grad V . dq = 0): with the bordered matrix B = [[K, g], [g^T, 0]],
    inertia(B) = inertia(Z^T K Z) + (1, 1) = inertia(K) + inertia(-g^T K^-1 g), so
    neg(Z^T K Z) = neg(K) + [g^T K^-1 g > 0] - 1."""
    Ks, gv = fe.stiffness_classes(q, P)
    out = {}
    for c, K in Ks.items():
        n, lu = _negative_pivots(K)
        out[c] = n + (int(gv @ lu.solve(gv) > 0) - 1 if c == "SS" else 0)
    return out


def null_vector(fe, q, P):
    """The eigenpair (lambda, phi) nearest zero of the bordered stiffness [[K, g], [g^T, 0]]
    of class SS at (q, P) (shift-invert Lanczos about 0); at a bifurcation of the
    volume-controlled path lambda = 0 and phi (in q) satisfies K phi = -mu g, g . phi = 0."""
    Ks, gv = fe.stiffness_classes(q, P)
    g = sp.csc_matrix(gv[:, None])
    B = sp.bmat([[Ks["SS"], g], [g.T, None]], format="csc")
    lam, vec = eigsh(B, k=1, sigma=0.0, which="LM")
    return float(lam[0]), vec[:-1, 0]


def unstable_mode(fe, q, P):
    """(lambda, phi): the most negative of the eigenpairs nearest zero of the fixed-volume
    tangent of class SS at (q, P), by the Rayleigh quotient lambda = phi . K phi / phi . phi
    of the bordered stiffness' three eigenvectors nearest zero (shift-invert Lanczos), each
    made volume-preserving (g . phi = 0) and normalised (max |phi| = 1; the Lanczos start
    vector fixed, so the sign is reproducible)."""
    Ks, gv = fe.stiffness_classes(q, P)
    K, g = Ks["SS"], sp.csc_matrix(gv[:, None])
    B = sp.bmat([[K, g], [g.T, None]], format="csc")
    best = None
    for v in eigsh(B, k=3, sigma=0.0, which="LM", v0=np.ones(B.shape[0]))[1].T:
        phi = v[:-1] - (gv @ v[:-1]) / (gv @ gv) * gv
        lam = float(phi @ (K @ phi) / (phi @ phi))
        if best is None or lam < best[0]:
            best = (lam, phi / np.abs(phi).max())
    return best


@dataclass
class Landing:
    """Where the volume-controlled cap lands after it loses stability at fixed volume: a
    local minimum of the strain energy at the same volume (:func:`land`). ``model`` (the
    :class:`Cap3DModel`), ``state`` (dimensionless q, P / mu), ``dv_m3``, ``p_pa`` (the
    multiplier of the volume constraint: the gas pressure), ``energy_j`` and
    ``energy_drop_j`` (the unstable start's strain energy less the landing's: the energy the
    jump dissipates), ``start_p_pa``, ``negative`` (the landing's counts per parity class,
    :func:`negative_eigenvalues`), ``sign`` (+1 or -1: the side of the unstable mode it
    came down), ``mode_eigenvalue`` (the start's, dimensionless) and ``iterations``."""

    model: Cap3DModel = field(repr=False)
    state: np.ndarray = field(repr=False)
    dv_m3: float
    p_pa: float
    energy_j: float
    energy_drop_j: float
    start_p_pa: float
    negative: dict
    sign: float
    mode_eigenvalue: float
    iterations: int


def _pull_direction(fe, q):
    """grad V / |grad V|^2: the step that changes V by one to first order."""
    g = fe.volume(q, derivatives=True)[1]
    return g / (g @ g)


def minimise_at_volume(fe, q, V, *, tol=1e-9, max_iter=300, max_move=0.1):
    """A local minimum of the strain energy U(q) on the constraint V(q) = V (dimensionless),
    from q: (q, P, iterations), P the multiplier (grad U = P grad V). A feasible, shifted
    Newton method: each iterate is pulled back onto the constraint along grad V (scalar
    Newton); the step solves the bordered system [[K + sigma I, -g], [g^T, 0]] (K = H_U - P H_V,
    P = grad U . g / g . g the least-squares multiplier) with the least shift sigma >= 0 (found
    by tenfold increases) that makes the fixed-volume block positive definite (the inertia
    of :func:`negative_eigenvalues`), is cut to ``max_move`` (max |dq|), and is halved until
    U drops (Armijo, 1e-4): U decreases monotonically, and near a stable minimum sigma = 0 and
    the iteration is Newton's. Converged when sigma = 0 and max |dq| < ``tol``. Raises
    SolverError if it does not converge or the step vanishes."""

    def pull(x):
        for _ in range(30):
            v, g, _ = fe.volume(x, derivatives=True)
            if abs(v - V) < 1e-14 * abs(fe.V0):
                return x
            x = x - (v - V) / (g @ g) * g
        raise FloatingPointError("volume constraint")

    q = pull(q)
    U = fe.energy(q, False)[0]
    sigma = 0.0
    for it in range(max_iter):
        _, gU, HU = fe.energy(q)
        _, gV, HV = fe.volume(q, derivatives=True)
        P = float(gU @ gV / (gV @ gV))
        r, K = gU - P * gV, (HU - P * HV).tocsc()
        eye = sp.identity(K.shape[0], format="csc")
        sigma, shift0 = sigma / 100.0, 1e-8 * abs(K.diagonal()).max()
        sigma = 0.0 if sigma < shift0 else sigma
        while True:
            n, lu = _negative_pivots((K + sigma * eye).tocsc())
            if n + int(gV @ lu.solve(gV) > 0) - 1 == 0:
                break
            sigma = max(10.0 * sigma, shift0)
        a, b = lu.solve(-r), lu.solve(gV)
        dq = a - (gV @ a) / (gV @ b) * b
        dq *= min(1.0, max_move / np.abs(dq).max())
        if sigma == 0.0 and np.abs(dq).max() < tol:
            return q, P, it
        slope, step = r @ dq, 1.0
        while True:
            try:
                qn = pull(q + step * dq)
                Un = fe.energy(qn, False)[0]
                if Un <= U + 1e-4 * step * slope:
                    break
            except FloatingPointError:
                pass
            step *= 0.5
            if step < 1e-10:
                if sigma == 0.0 and np.abs(dq).max() < 1e3 * tol:
                    return q, P, it  # at the float resolution of U
                raise SolverError("3-D cap landing: the line search stalled")
        q, U = qn, Un
        log.debug("landing iteration %d: U = %.12g, sigma = %.3g, max |dq| = %.3g, step %.3g",
                  it, U, sigma, np.abs(dq).max(), step)
    raise SolverError(f"3-D cap landing: no minimum in {max_iter} iterations")


def land(fe, state, *, dv_m3=None, amplitude=0.02, tol=1e-9, max_iter=300):
    """The landings of the volume-controlled cap from an unstable equilibrium ``state``
    (dimensionless q, P / mu of the model ``fe``; class SS unstable at fixed volume, past a
    volume fold or a subcritical bifurcation): at the same volume the cap jumps, and where
    it comes to rest is a local minimum of U at that volume. From q +- ``amplitude`` phi
    (phi the unstable mode, :func:`unstable_mode`, max |phi| = 1 in R), each side minimised
    by :func:`minimise_at_volume`: the list of :class:`Landing` (one a side that converges),
    lowest energy first. Only fields of class SS move: a landing may still be unstable in the
    other classes (``negative``); a stable start is minimised as it is (one side, ``sign``
    0). ``dv_m3``: land at that volume instead (past a volume maximum of a stable branch,
    which has no state there): the start is moved onto that volume along grad V and
    minimised from there, without a kick (the moved start is no equilibrium, so its tangent
    names no unstable mode: ``mode_eigenvalue`` nan), and ``energy_drop_j`` is nan (the
    states differ in volume)."""
    q0, P0 = state[:-1], state[-1]
    R, Ms = fe.g.radius, fe.mat.scale
    V = fe.volume(q0)[0] if dv_m3 is None else fe.V0 + dv_m3 / R ** 3
    q0 = q0 + (V - fe.volume(q0)[0]) * _pull_direction(fe, q0)
    U0 = fe.energy(q0, False)[0]
    if dv_m3 is None:
        lam, phi = unstable_mode(fe, q0, P0)
    else:
        lam, phi = math.nan, np.zeros_like(q0)
    out = []
    for sign in ((1.0, -1.0) if lam < 0 else (0.0,)):
        try:
            q, P, it = minimise_at_volume(fe, q0 + sign * amplitude * phi, V, tol=tol,
                                          max_iter=max_iter)
        except (SolverError, FloatingPointError, RuntimeError) as err:
            log.info("landing on the side %+g: %s", sign, err)
            continue
        U = fe.energy(q, False)[0]
        out.append(Landing(model=fe, state=np.concatenate([q, [P]]),
                           dv_m3=float((V - fe.V0) * R ** 3), p_pa=float(P * Ms),
                           energy_j=float(U * Ms * R ** 3),
                           energy_drop_j=float((U0 - U) * Ms * R ** 3) if dv_m3 is None
                           else math.nan,
                           start_p_pa=float(P0 * Ms), negative=negative_eigenvalues(fe, q, P),
                           sign=sign, mode_eigenvalue=lam, iterations=it))
    return sorted(out, key=lambda x: x.energy_j)


def _bordered_solve(K, gv, w, F, c):
    """Solve [[K, -gv], [w]] [dx, dP] = [-F, -c] by block elimination (the bordering
    algorithm: one sparse LU of K, two solves), and the path tangent tau, the solution for the
    right-hand side [0, 1]: K a = -F, K b = gv, dx = a + dP b,
    dP = (-c - w_x . a) / (w_x . b + w_P), tau = (b, 1) / (w_x . b + w_P). K is singular only
    exactly at a limit point of the pressure-controlled problem, which a step lands on with
    probability zero; the bordered matrix itself would fill in densely (its last row and
    column are full)."""
    lu = splu(K, permc_spec="MMD_AT_PLUS_A")
    a, b = lu.solve(-F), lu.solve(gv)
    den = w[:-1] @ b + w[-1]
    dP = (-c - w[:-1] @ a) / den
    return np.concatenate([a + dP * b, [dP]]), np.concatenate([b, [1.0]]) / den


def _newton(system, y_pred, w, scale, tol, ds):
    """Newton's method on grad U = P grad V bordered by w . (y - y_pred) = 0 from y_pred:
    (y, path tangent at y, iterations); FloatingPointError if it does not converge."""
    yk, nf = y_pred.copy(), y_pred.size - 1
    for it in range(10):
        U, V, F, K, gv = system(yk)
        d, tau = _bordered_solve(K, gv, w, F, w @ (yk - y_pred))
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(tau))):
            raise FloatingPointError("nan")
        yk = yk + d
        if np.max(np.abs(d * scale)) * math.sqrt(nf) < tol * max(1.0, ds):
            tau /= np.linalg.norm(tau * scale)
            return yk, (tau if tau @ w >= 0 else -tau), it
    raise FloatingPointError("no convergence")


def _extremum(s, f, dfds, i):
    """(s, f) at the extremum of the cubic Hermite interpolant of f between points i, i + 1
    (values f, slopes dfds in the arc length s)."""
    h = s[i + 1] - s[i]
    f0, f1, d0, d1 = f[i], f[i + 1], dfds[i] * h, dfds[i + 1] * h
    # f(u) = f0 + d0 u + b u^2 + a u^3 on u in [0, 1]
    b, a = 3 * (f1 - f0) - 2 * d0 - d1, d0 + d1 - 2 * (f1 - f0)
    roots = np.roots([3 * a, 2 * b, d0]) if abs(a) + abs(b) > 0 else np.array([0.5])
    roots = roots[np.isreal(roots)].real
    roots = roots[(roots >= -1e-9) & (roots <= 1 + 1e-9)]
    return float(roots[np.argmin(np.abs(roots - 0.5))]) if roots.size else 0.5


def _hermite(u, f0, f1, d0, d1):
    return ((2 * u ** 3 - 3 * u ** 2 + 1) * f0 + (u ** 3 - 2 * u ** 2 + u) * d0
            + (-2 * u ** 3 + 3 * u ** 2) * f1 + (u ** 3 - u ** 2) * d1)


def solve_cap_3d(geometry: CapGeometry | None = None, material=None, *, n_phi: int = 24,
                 n_theta: int = 4, shell_layers: int = 1, rib_span=None,
                 bulk_ratio: float = 1000.0, dv_max: float | None = None,
                 stop_after_first_peak: bool = False, max_steps: int = 400,
                 step: float = 0.05, max_step: float = 0.5, min_step: float = 1e-6,
                 points: int = 40, tol: float = 1e-7, sector=None, start: str = "rib",
                 stability: bool = True, branch_switching: bool = True,
                 max_switches: int = 3, stop_when_unstable: bool = False,
                 initial: Landing | Cap3DPath | None = None, direction: int = 1,
                 dv_min: float = 0.0) -> Cap3DPath:
    """Trace the volume-controlled equilibrium path of a clamped (ribbed) cap with the 3-D
    sector model (:class:`Cap3DModel`; mesh options of :func:`metacap_sim.laws.cap_sector.
    sector_mesh`). The path runs from the undeformed state until dV reaches ``dv_max``
    [m^3] (default 2.4 x the cap volume: past eversion), or (``stop_after_first_peak``) a
    few steps past the first pressure maximum, or when the path turns back in volume by a
    quarter of that range (onto another branch, or the first volume fold of a cap that
    ends there). ``step``/``max_step``: initial and largest
    arclength step in the scaled (x, P) metric; ``points``: at least this many steps over
    [0, dv_max].

    ``stability``: count the tangent's negative eigenvalues in every parity class at every
    point (:func:`negative_eigenvalues`; four sparse LDL^T factorisations a point) and report
    a bifurcation wherever a count changes without a volume fold between the two points.
    ``branch_switching``: at a simple bifurcation of class SS (its count up by one: the
    path the sector can follow), locate the point (secant on the eigenvalue of
    :func:`null_vector` nearest zero, corrected onto the path), take its null vector phi as
    the predictor, y_b + ds (phi, 0), correct with the arclength condition phi . (y - y_pred)
    = 0, on both sides of the branch, keep the side of larger dV (of lower strain energy
    at equal dV), and go on along it; at most ``max_switches`` times. Bifurcations of the
    other classes break the sector's symmetry: they are reported, not followed.

    Returns a :class:`Cap3DPath` (dV [m^3], P [Pa], strain energy [J]; peaks, valleys and
    volume folds by cubic Hermite interpolation; the counts and the bifurcations; the model
    and the last state). Raises SolverError if the continuation stalls.

    ``stop_when_unstable``: stop at the first point that a continuation step (not a branch
    switch) reaches unstable at fixed volume in class SS from a stable one: past a volume
    fold or a bifurcation not switched onto, where the cap jumps (:func:`land`); also at
    the first volume fold that keeps the count (as where a branch passes through a pitchfork
    onto its mirror image).
    ``initial``: start from a :class:`Landing` or the end of a :class:`Cap3DPath` (its model
    and state; the mesh options are not used) and trace toward larger (``direction`` = 1)
    or smaller (-1) volume; the path then stops also when dV drops to ``dv_min`` [m^3]."""
    geometry = geometry or CapGeometry()
    material = material or NeoHookean()
    t_start = time.perf_counter()
    if direction not in (1, -1):
        raise MetacapError(f"direction = {direction}: must be 1 or -1")
    if initial is not None:
        fe = initial.model
        geometry, material = fe.g, fe.mat
    else:
        fe = Cap3DModel(geometry, material, n_phi=n_phi, n_theta=n_theta,
                        shell_layers=shell_layers, rib_span=rib_span, bulk_ratio=bulk_ratio,
                        sector=sector, start=start)
    R, Ms = geometry.radius, material.scale
    nf = fe.q0.size
    dv_target = (2.4 * geometry.cap_volume if dv_max is None else dv_max) / R ** 3
    xs = max(geometry.rise / R / 20.0, 1e-6)
    ps = classical_pressure(material.youngs, material.poisson, geometry.thickness, R) / Ms
    scale = np.concatenate([np.full(nf, 1.0 / (xs * math.sqrt(nf))), [1.0 / ps]])

    def system(y):
        q, P = y[:-1], y[-1]
        U, gU, HU = fe.energy(q)
        V, gV, HV = fe.volume(q, derivatives=True)
        return U, V, gU - P * gV, (HU - P * HV).tocsc(), gV

    def counts(y):
        return negative_eigenvalues(fe, y[:-1], y[-1]) if stability else {}

    def where(y):
        return (f"dV = {(fe.volume(y[:-1])[0] - fe.V0) * R ** 3:.4g} m^3, "
                f"P = {y[-1] * Ms:.4g} Pa")

    y = np.zeros(nf + 1) if initial is None else initial.state.copy()
    U, V, F, K, gv = system(y)
    tau = np.concatenate([splu(K).solve(gv), [1.0]])
    tau *= direction * np.sign(gv @ tau[:-1]) / np.linalg.norm(tau * scale)
    Ys, Ts, Us, Vs, dVds, Ns = [y.copy()], [tau.copy()], [U], [V], [gv @ tau[:-1]], [counts(y)]
    bifurcations, switches = [], 0
    ds, stop, n_steps, peak_at = step, "dv_max", 0, None
    progress = [direction * V]

    def record(yy, tt):
        V, g = fe.volume(yy[:-1], derivatives=True)[:2]
        Ys.append(yy.copy())
        Ts.append(tt.copy())
        Us.append(fe.energy(yy[:-1], False)[0])
        Vs.append(V)
        dVds.append(g @ tt[:-1])
        Ns.append(counts(yy))

    def switch(y0, tau0, ds0):
        """Locate the bifurcation between y0 and y0 + ds0 tau0 and step onto the branch
        there: (y_b, tau_b, y_new, tau_new) or None."""
        lam0 = null_vector(fe, y0[:-1], y0[-1])[0]
        lam1 = null_vector(fe, Ys[-1][:-1], Ys[-1][-1])[0]  # (Ys[-1]: the point past it)
        u = float(np.clip(lam0 / (lam0 - lam1), 0.05, 0.95)) if lam0 != lam1 else 0.5
        yb, taub, _ = _newton(system, y0 + u * ds0 * tau0, tau0 * scale ** 2, scale, tol, ds0)
        phi = np.concatenate([null_vector(fe, yb[:-1], yb[-1])[1], [0.0]])
        phi /= np.linalg.norm(phi * scale)
        best = None
        for h in (ds0, 0.35 * ds0, 0.1 * ds0):
            for sgn in (1.0, -1.0):
                d = sgn * phi
                try:
                    yn, taun, _ = _newton(system, yb + h * d, d * scale ** 2, scale, tol, h)
                except (FloatingPointError, RuntimeError, ValueError):
                    continue
                key = (fe.volume(yn[:-1])[0], -fe.energy(yn[:-1], False)[0])
                if best is None or key > best[0]:
                    best = (key, yn, taun)
            if best is not None:
                return yb, taub, best[1], best[2]
        return None

    while True:
        if n_steps >= max_steps:
            stop = "max_steps"
            break
        ds_use = min(ds, max_step)
        if abs(dVds[-1]) > 0:
            ds_use = min(ds_use, dv_target / points / abs(dVds[-1]))
        pmax = max(ps, np.max(np.abs(np.array(Ys)[:, -1])))
        if abs(tau[-1]) > 0:
            ds_use = min(ds_use, 0.1 * pmax / abs(tau[-1]))
        while True:
            try:
                yk, tau_new, it = _newton(system, y + ds_use * tau, tau * scale ** 2, scale,
                                          tol, ds_use)
                if tau_new @ (tau * scale ** 2) < 0.5 and ds_use > 10 * min_step:
                    raise FloatingPointError("sharp turn")
                break
            except (FloatingPointError, RuntimeError, ValueError):
                ds_use *= 0.35
                if ds_use < min_step:
                    raise SolverError(f"3-D cap continuation stalled at {where(y)} after "
                                      f"{n_steps} steps") from None
        n_steps += 1
        ds = ds_use * (1.6 if it <= fe.newton_iterations else (1.0 if it <= 5 else 0.6))
        y_prev, tau_prev = y, tau
        y, tau = yk, tau_new
        record(y, tau)
        log.debug("step %d: %s, %d Newton iterations, negative eigenvalues %s", n_steps,
                  where(y), it + 1, Ns[-1])
        fold, switched = dVds[-2] * dVds[-1] < 0, False
        for c in Ns[-1]:
            change = Ns[-1][c] - Ns[-2][c]
            if change == 0 or (c == "SS" and fold):
                continue
            V0b = (Vs[-2] - fe.V0) * R ** 3
            event = {"class": c, "step": len(Ys) - 1, "dv_m3": float(V0b),
                     "p_pa": float(y_prev[-1] * Ms), "change": int(change), "switched": False}
            bifurcations.append(event)
            log.info("bifurcation of class %s near %s (count %+d)", c, where(y_prev), change)
            if (c == "SS" and change == 1 and branch_switching and switches < max_switches):
                try:
                    out = switch(y_prev, tau_prev, ds_use)
                except (FloatingPointError, RuntimeError, ValueError, SolverError):
                    out = None
                if out is not None:
                    for lst in (Ys, Ts, Us, Vs, dVds, Ns):
                        lst.pop()  # the point past the bifurcation on the old branch
                    yb, taub, y, tau = out
                    record(yb, taub)
                    record(y, tau)
                    event.update(switched=True, step=len(Ys) - 2,
                                 dv_m3=float((Vs[-2] - fe.V0) * R ** 3),
                                 p_pa=float(yb[-1] * Ms))
                    switches, switched = switches + 1, True
                    log.info("switched onto the branch at %s: now %s", where(yb), where(y))
                break
        V = Vs[-1]
        progress.append(direction * V)
        if (stop_when_unstable and not switched and stability
                and Ns[-1]["SS"] > 0 == Ns[-2]["SS"]):
            stop = "unstable"
            break
        if peak_at is None and Ts[-2][-1] > 0 >= tau[-1]:
            peak_at = n_steps
        if stop_after_first_peak and peak_at is not None and n_steps >= peak_at + 3:
            stop = "first_peak"
            break
        if V - fe.V0 >= dv_target:
            break
        if direction < 0 and V - fe.V0 <= dv_min / R ** 3:
            stop = "dv_min"
            break
        if stop_when_unstable and direction * dVds[-1] < 0:
            stop = "volume_fold"  # stable on both sides: e.g. through a pitchfork onto the
            break  # mirror image of its branch; past it the cap goes elsewhere
        if progress[-1] < max(progress) - 0.25 * dv_target:
            stop = "turned_back"  # back by a quarter of the range: another branch
            break
    Ys, Ts = np.array(Ys), np.array(Ts)
    dv, p = np.array(Vs) - fe.V0, Ys[:, -1]
    slopes = {"dv": np.array(dVds), "p": Ts[:, -1]}
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Ys, axis=0) * scale, axis=1))])

    def locate(key, sign):
        f, d = (dv if key == "dv" else p), slopes[key]
        out = []
        for i in range(s.size - 1):
            if sign * d[i] > 0 >= sign * d[i + 1]:
                h = s[i + 1] - s[i]
                u = _extremum(s, f, d, i)
                vals = [_hermite(u, a[i], a[i + 1], b[i] * h, b[i + 1] * h)
                        for a, b in ((dv, slopes["dv"]), (p, slopes["p"]))]
                out.append((float(vals[0] * R ** 3), float(vals[1] * Ms)))
        return out

    shapes = [fe.meridian(yy[:-1]) for yy in Ys]
    solve_s = time.perf_counter() - t_start
    meta = {"source": "metacap_sim.laws.cap_3d: 3-D sector, volume control, pseudo-arclength "
                      "continuation"}
    meta.update(geometry.to_metadata())
    meta.update(material.describe())
    meta.update({"model": fe.description, "rib_model": fe.rib_model, "mesh": fe.mesh,
                 "solve_s": f"{solve_s:.3g}"})
    folds = locate("dv", +1)
    meta["volume_folds"] = str(len(folds))
    meta.update(bifurcations=str(len(bifurcations)), sector_start=start,
                sector_deg=f"{math.degrees(fe.mesh_data.alpha):.6g}")
    return Cap3DPath(geometry=geometry, material=material, elements=n_phi,
                   dv=dv * R ** 3, p=p * Ms, energy=np.array(Us) * Ms * R ** 3,
                   r=np.array([a for a, _ in shapes]) * R,
                   z=np.array([b for _, b in shapes]) * R,
                   peaks=locate("p", +1), valleys=locate("p", -1), volume_folds=folds,
                   solve_s=solve_s, steps=n_steps, stop_reason=stop, metadata=meta,
                   negative={c: np.array([n[c] for n in Ns]) for c in Ns[0]},
                   bifurcations=bifurcations, model=fe, state=Ys[-1].copy())
