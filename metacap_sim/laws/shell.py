"""From a cap's geometry to its P-V law: an axisymmetric large-rotation shell under volume
control, with pseudo-arclength continuation through pressure maxima and volume folds.

Geometry and materials: :mod:`metacap_sim.laws.shell_geometry` (:class:`CapGeometry`,
:class:`NeoHookean`, :class:`MooneyRivlin`, :class:`Gent`, :class:`CompressibleNeoHookean`).
Entry point: :func:`solve_cap` (the apex load, F against deflection, is
:func:`metacap_sim.laws.cap_load.apex_load_curve` on the same continuation, :func:`trace_path`),
with two levels: this shell (``model="shell"``, the default)
and the axisymmetric solid of :mod:`metacap_sim.laws.cap_solid` (``model="solid"``), which meshes
the section through its thickness and checks the shell where its assumptions fail.

Model (Reissner-type axisymmetric shell, Kirchhoff kinematics, finite rotations)
-------------------------------------------------------------------------------
The meridian of the mid-surface of the base shell is a polyline of nodes (r_i, z_i),
i = 0 (pole) .. n (clamped edge), placed on the sphere at polar angles phi_i (nodes at every
change of section). For segment e (nodes e, e+1), reference length L0_e:

    meridional stretch  lambda1 = L_e / L0_e
    hoop stretch        lambda2 = r_mid,e / r0_mid,e
    meridian angle      beta_e  = atan2(-(z_e+1 - z_e), r_e+1 - r_e)      (beta0 = phi)
    hoop curvature chg  kappa2  = (sin beta_e - sin beta0_e) / r0_mid,e
    merid. curvature chg kappa1_i = (beta_i - beta_i-1)/l_i - (same in the reference)

(node curvature over the dual length l_i; at the pole beta_-1 = -beta_0 by symmetry; at the
edge the tangent is clamped to phi over a half cell). Curvatures are changes per reference
length (Reissner's measures), so rotations are unrestricted, and the angle is taken from the
geometry, so there is no transverse shear and no shear locking. Energy per reference area, on
two half-cells per segment (each with the segment's stretches and its node's kappa1):

    U = h W(lambda1, lambda2) + f t_a W_u(lambda1) + eps.B.kappa + 1/2 kappa.D.kappa

W the plane-stress hyperelastic membrane energy per volume (exact at large membrane strain),
h the thickness of the isotropic layers (shell + ring), f t_a the smeared radial rib layer in
uniaxial meridional stress (W_u), eps = (lambda1 - 1, lambda2 - 1), and B, D the small-strain
coupling and bending stiffnesses of the layered section about the base mid-surface
(B = Q int y dy, D = Q int y^2 dy over each layer, Q the plane-stress matrix of E, nu; the rib
layer only in B11, D11 with its area fraction f). Base shell alone: B = 0, D = E t^3/(12(1-nu^2))
(= mu t^3/3 for the incompressible material).

Load: the chamber is on the convex side (inflation pushes the cap through flat to its
everted shape, Fig. 1a-c); dV is the volume the mid-surface sweeps toward its centre of
curvature (minus the change of the volume between the mid-surface and the clamped plane, exact
for the polyline and signed, so valid after eversion: eversion gives dV ~ 2 x the cap
volume), with the pressure P as multiplier:
stationarity of U - P (V - V0 - dV) gives grad U = P grad V. The equilibrium set is a curve
in (x, P); it is traced by pseudo-arclength continuation in scaled (x, P) (bordered Newton,
sparse LU), so pressure maxima (snap under pressure control) and volume folds (snap under
volume control, the hysteresis of Fig. 1e) are both passed. Peaks and folds are located by
cubic Hermite interpolation between the steps. Energy check: dU = P dV holds exactly along an
equilibrium path.

Validity
--------
- Kirchhoff shell: thickness much smaller than the radius *and* than the deformation's
  wavelength (the bending boundary layer sqrt(R t) and the ring's width). Good for t/R below
  ~0.05; t/R = 0.075-0.15 (the paper's thin and thick caps) is a thick shell: expect errors of
  order (t/R) to (t/R)^2 (some % to ~15 %; transverse shear and thickness change omitted).
  Measured against the solid level (:mod:`metacap_sim.laws.cap_solid`) on the first pressure
  maximum of plain caps: +0.44 % at t/R = 0.02, +8 % at 0.075, +5 % at 0.15.
- Membrane: exact hyperelastic at any strain; bending and coupling: linear in the curvature
  changes with the reference thickness (no thinning): fine to ~10-20 % strain, overstiff in
  bending beyond (incompressible thinning t/(lambda1 lambda2) is not included).
- Ribs: the metacap's radial ribs are t_r = 8 mm on a 2.25 mm shell (total 10.25 mm,
  h/R = 0.34) and its ring is 6.25 mm tall over a 4.2 mm (R phi_c) width: these are solid
  bodies, not shell layers; plane sections do not stay plane there, and the ring behaves like
  a curved beam (a hinge line at its edges). The radial ribs are also smeared (their area
  fraction N theta_r/(2 pi) = 0.78 in the paper's geometry), which removes the azimuthal
  variation and, by the uniaxial rib layer, neglects the ribs' hoop stiffening (a lower
  bound; a series/Reuss combination would give ~2.5x the hoop membrane stiffness). The model
  was meant to keep the mechanism that sets the class (the stiff ring carries the pole as a
  nearly rigid disc, the ribs stiffen meridional bending of the outer zone, the compliant
  shell between them hinges), but it does NOT reproduce the paper's bistable metacap: with
  the ribs as a bonded layer (``rib_model="layer"``, the upper bound of composite action) the
  metacap does not snap before eversion (one pressure maximum, 0.46 mu, that of the everted
  cap inflating as a balloon); with the ribs as separate beams bending about their own axis
  (``rib_model="beam"``, the lower bound) it snaps at 0.19 mu but its valley stays at
  +0.06 mu (monostable). The paper's two "not bistable" variants (t_c/R = 0.25,
  t_r/R = 0.05) and the thin and thick caps' statements are reproduced; see
  notebooks/cap_geometry.ipynb for the numbers and the likely reasons (discrete ribs with
  thin webs that hinge non-axisymmetrically; overstiff Kirchhoff bending of a section of
  h/R = 0.34). Absolute pressures should be expected off by tens of percent.
- Convergence: second order in the segment size for a cap of uniform section (plate limit,
  Budiansky caps, the thin cap's first peak); about first order for the ribbed caps (the
  section and the off-set of the ribs jump at the rib and ring edges).
- Axisymmetric only: thin caps snap asymmetrically first (Fig. 1a); the solid level checks
  the Fourier modes n >= 2 along its path (``solve_cap(..., model="solid", modes=...)``,
  :mod:`metacap_sim.laws.cap_modes`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..errors import MetacapError, SolverError
from .shell_geometry import (
    DEG,
    CapGeometry,
    CapGeometryError,
    CompressibleNeoHookean,
    Gent,
    MooneyRivlin,
    NeoHookean,
    meridian_volume,
)

__all__ = [
    "DEG",
    "RIB_MODELS",
    "CapGeometry",
    "CapGeometryError",
    "CapPath",
    "CompressibleNeoHookean",
    "Gent",
    "MooneyRivlin",
    "NeoHookean",
    "classical_pressure",
    "shallow_lambda",
    "solve_cap",
]


RIB_MODELS = ("layer", "beam")
"""Representations of the smeared radial ribs (``solve_cap(..., rib_model=...)``):

- ``"layer"`` (default): a layer of area fraction f on the shell, in meridional uniaxial
  stress, bonded to it (Kirchhoff-Love through shell and rib: plane sections stay plane).
  Its meridional bending stiffness is taken about the base mid-surface, so it includes the
  parallel-axis (composite T-beam) term f E t_r y_c^2 and the coupling B11: the upper bound of
  composite action (full shear transfer between rib and shell).
- ``"beam"``: the ribs carry meridional membrane force over their area at the shell's
  mid-surface stretch and bend about their own centroid (f E t_r^3/12 per unit width,
  no parallel-axis term, no coupling): no composite action, the lower bound. Physically the
  limit where the deep rib (t_r = 8 mm, comparable to the bending length sqrt(R t) ~ 8 mm)
  shears rather than keeping plane sections with the shell.

The real ribbed section lies between the two (see the notebook cap_geometry.ipynb).
"""


def classical_pressure(youngs, poisson, thickness, radius):
    """Classical buckling pressure of a complete sphere p_cl = 2E (t/R)^2/sqrt(3(1-nu^2))."""
    return 2 * youngs * (thickness / radius) ** 2 / math.sqrt(3 * (1 - poisson ** 2))


def shallow_lambda(geometry, poisson):
    """Shallow-cap parameter lambda = (12(1-nu^2))^(1/4) a / sqrt(R t), a = R sin(phi)."""
    g = geometry
    return (12 * (1 - poisson ** 2)) ** 0.25 * g.base_radius / math.sqrt(g.radius * g.thickness)


# =========================================================================== discretisation
class _Model:
    """Dimensionless discrete model: lengths / R, moduli / material.scale, energy / (scale R^3)."""

    def __init__(self, geometry: CapGeometry, material, elements: int, rib_model="layer"):
        if rib_model not in RIB_MODELS:
            raise MetacapError(f"rib model must be one of {', '.join(RIB_MODELS)}, "
                               f"not {rib_model!r}")
        self.g, self.mat, self.rib_model = geometry, material, rib_model
        self.kind = "large-rotation shell"
        self.newton_iterations = 2
        self.description = ("Reissner-type axisymmetric Kirchhoff shell; ring rib as a thicker "
                            "band, radial ribs smeared ("
                            + ("bonded meridional layer" if rib_model == "layer" else
                               "separate meridional beams, own-axis bending") + ")")
        R = geometry.radius
        # ---- mesh: nodes at every breakpoint, elements shared in proportion of angle
        bps = geometry.breakpoints()
        spans = np.diff(bps)
        counts = np.maximum(2, np.round(elements * spans / geometry.angle)).astype(int)
        phi = np.concatenate([np.linspace(a, b, k, endpoint=False)
                              for a, b, k in zip(bps[:-1], bps[1:], counts)] + [[bps[-1]]])
        self.phi = phi
        n = self.n = self.elements = phi.size - 1
        self.mesh = f"{n} segments along the meridian"
        self.r0, self.z0 = np.sin(phi), np.cos(phi)
        dr0, dz0 = np.diff(self.r0), np.diff(self.z0)
        self.L0 = np.hypot(dr0, dz0)
        self.beta0 = np.arctan2(-dz0, dr0)
        self.rm0 = 0.5 * (self.r0[:-1] + self.r0[1:])
        self.s0 = np.sin(self.beta0)
        # dual lengths of node curvature
        ell = np.empty(n + 1)
        ell[0] = 0.5 * self.L0[0]
        ell[n] = 0.5 * self.L0[-1]
        ell[1:n] = 0.5 * (self.L0[:-1] + self.L0[1:])
        self.ell = ell
        # curvature operator kappa1 = C beta (+ edge term)
        rows, cols, vals = [0], [0], [1.0 / ell[0]]  # (beta0 - (-beta0))/(2 ell0) = beta0/ell0
        for i in range(1, n):
            rows += [i, i]
            cols += [i, i - 1]
            vals += [1.0 / ell[i], -1.0 / ell[i]]
        rows.append(n)
        cols.append(n - 1)
        vals.append(-1.0 / ell[n])
        self.C = sp.csr_matrix((vals, (rows, cols)), shape=(n + 1, n))
        self.k1ref = self._kappa1_raw(self.beta0)
        self.k10 = self.k1ref  # reference dbeta/ds0 at the nodes (discrete: ~1)
        self.k20 = self.s0 / self.rm0  # reference sin(beta)/r0 on the segments (~1)
        # ---- half cells: (segment e, node j), weights = reference sphere areas
        e_h = np.repeat(np.arange(n), 2)
        j_h = e_h + np.tile([0, 1], n)
        pm = 0.5 * (phi[:-1] + phi[1:])
        a = np.column_stack([phi[:-1], pm]).ravel()
        b = np.column_stack([pm, phi[1:]]).ravel()
        self.e_h, self.j_h = e_h, j_h
        self._Cj = self.C[j_h].tocoo()
        self.w_h = 2 * np.pi * (np.cos(a) - np.cos(b))
        self._sections(0.5 * (a + b), R)
        # ---- dofs: q = [r_0..r_n, z_0..z_n]; fixed r_0 = 0, r_n, z_n
        nq = 2 * (n + 1)
        fixed = {0, n, 2 * n + 1}
        self.free = np.array([k for k in range(nq) if k not in fixed])
        self.meridian_z = n + 1 + np.arange(n + 1)  # the z dofs of the meridian, pole first
        self.q0 = np.concatenate([self.r0, self.z0])
        self.V0 = self.volume(self.q0)[0]

    # ------------------------------------------------------------------ sections
    def _sections(self, phi_h, R):
        """Through-thickness Gauss points of every half cell: heights y (along the outward
        normal, from the base mid-surface), weights (thickness x area fraction), and whether
        the point is in an isotropic layer (shell, ring) or in the smeared radial ribs."""
        g = self.g
        t = g.thickness / R
        sign = 1.0 if g.ribs_outside else -1.0
        ring = g.has_ring & (phi_h >= g.ring_start) & (phi_h < g.ring_start + g.ring_angle)
        tc = np.where(ring, g.ring_thickness / R, 0.0)
        ribs = g.has_ribs & (phi_h >= g.angle - g.rib_angle)
        tr = np.where(ribs, np.maximum(g.rib_thickness / R, tc), tc)  # top of the rib layer
        f = g.rib_fraction
        xg, wg = np.polynomial.legendre.leggauss(3)
        ys, ws, iso = [], [], []
        # layers (bottom, top, area fraction, isotropic?) in heights above the base mid-surface
        layers = ((np.full_like(tc, -0.5 * t), np.full_like(tc, 0.5 * t), 1.0, True),
                  (0.5 * t + 0 * tc, 0.5 * t + tc, 1.0, True),
                  (0.5 * t + tc, 0.5 * t + tr, f, False))
        for k, (lo, hi, frac, is_iso) in enumerate(layers):
            half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
            for xi, wi in zip(xg, wg):
                y = mid + half * xi
                if k == 2 and self.rib_model == "beam":
                    y = half * xi  # bending about the rib's own centroid, no composite action
                ys.append(y if k == 0 else sign * y)
                ws.append(wi * half * frac)
                iso.append(np.full(lo.shape, is_iso))
        self.gy = np.array(ys).T  # (H, G)
        self.gw = np.array(ws).T
        self.giso = np.array(iso).T
        self.h_iso = t + tc
        self.t_rib = f * (tr - tc)

    # ------------------------------------------------------------------ kinematics
    def _kappa1_raw(self, beta):
        n = self.n
        d = np.empty(n + 1)
        d[0] = beta[0]
        d[1:n] = np.angle(np.exp(1j * (beta[1:] - beta[:-1])))
        d[n] = np.angle(np.exp(1j * (self.g.angle - beta[-1])))
        return d / self.ell

    def volume(self, q, derivatives=False):
        n = self.n
        return meridian_volume(q[:n + 1], q[n + 1:], derivatives)

    def meridian(self, q):
        """The mid-surface nodes (r, z) of state q."""
        return q[:self.n + 1], q[self.n + 1:]

    def energy(self, q, derivatives=True):
        """Strain energy U(q) and (optionally) its gradient and sparse Hessian in q."""
        n = self.n
        r, z = q[:n + 1], q[n + 1:]
        dr, dz = np.diff(r), np.diff(z)
        L = np.hypot(dr, dz)
        beta = np.arctan2(-dz, dr)
        rm = 0.5 * (r[:-1] + r[1:])
        sb, cb = np.sin(beta), np.cos(beta)
        e, j = self.e_h, self.j_h
        l1 = L[e] / self.L0[e]
        l2 = rm[e] / self.rm0[e]
        if np.any(l1 <= 0) or np.any(l2 <= 0):
            raise FloatingPointError("non-positive stretch")
        k1 = (self._kappa1_raw(beta) - self.k1ref)[j] + self.k10[j]  # dbeta/ds0
        k2 = (sb / self.rm0)[e]  # sin(beta)/r0
        # stretches at height y (exact Kirchhoff-Love): l(y) = (l + y k)/(1 + y k_ref)
        y = self.gy
        a1, a2 = 1.0 / (1.0 + y * self.k10[j][:, None]), 1.0 / (1.0 + y * self.k20[e][:, None])
        wt = self.gw * self.w_h[:, None] / (a1 * a2)  # reference volume element
        ly1 = (l1[:, None] + y * k1[:, None]) * a1
        ly2 = (l2[:, None] + y * k2[:, None]) * a2
        if np.any(ly1 <= 0) or np.any(ly2 <= 0):
            raise FloatingPointError("non-positive stretch")
        w, w1, w2, w11, w12, w22 = self.mat.membrane(ly1, ly2)
        u, u1, u11 = self.mat.uniaxial(ly1)
        iso = self.giso
        w = np.where(iso, w, u)
        w1 = np.where(iso, w1, u1)
        w2 = np.where(iso, w2, 0.0)
        w11 = np.where(iso, w11, u11)
        w12 = np.where(iso, w12, 0.0)
        w22 = np.where(iso, w22, 0.0)
        U = float(np.sum(wt * w))
        if not derivatives:
            return U, None, None
        # d l(y) / d m, m = (l1, l2, k1, k2): c1 = (a1, 0, y a1, 0), c2 = (0, a2, 0, y a2)
        c1 = np.stack([a1, 0 * a1, y * a1, 0 * a1])  # (4, H, G)
        c2 = np.stack([0 * a2, a2, 0 * a2, y * a2])
        gm = np.sum(wt * (w1 * c1 + w2 * c2), axis=2)  # (4, H)
        Hm = (np.einsum("ihg,jhg,hg->ijh", c1, c1, wt * w11)
              + np.einsum("ihg,jhg,hg->ijh", c1, c2, wt * w12)
              + np.einsum("ihg,jhg,hg->ijh", c2, c1, wt * w12)
              + np.einsum("ihg,jhg,hg->ijh", c2, c2, wt * w22))
        # m = (l1, l2, k1, k2) -> xi = (L[0:n], beta[n:2n], rm[2n:3n])
        H = e.size
        hrow = np.arange(H)
        Cc = self._Cj  # (H, n) sparse rows of kappa1 in beta (constant)
        M_rows = [4 * hrow, 4 * hrow + 1, 4 * Cc.row + 2, 4 * hrow + 3]
        M_cols = [e, 2 * n + e, n + Cc.col, n + e]
        M_vals = [1.0 / self.L0[e], 1.0 / self.rm0[e], Cc.data, (cb / self.rm0)[e]]
        M = sp.csr_matrix((np.concatenate(M_vals), (np.concatenate(M_rows),
                                                    np.concatenate(M_cols))),
                          shape=(4 * H, 3 * n))
        gm_flat = gm.T.ravel()
        g_xi = M.T @ gm_flat
        bi = (4 * hrow)[:, None, None] + np.arange(4)[None, :, None]
        bj = (4 * hrow)[:, None, None] + np.arange(4)[None, None, :]
        Hb = sp.csr_matrix((np.transpose(Hm, (2, 0, 1)).ravel(),
                            (np.broadcast_to(bi, (H, 4, 4)).ravel(),
                             np.broadcast_to(bj, (H, 4, 4)).ravel())), shape=(4 * H, 4 * H))
        H_xi = M.T @ Hb @ M
        d2k2 = np.bincount(e, gm[3] * (-sb / self.rm0)[e], minlength=n)
        H_xi = H_xi + sp.csr_matrix((d2k2, (n + np.arange(n), n + np.arange(n))),
                                    shape=(3 * n, 3 * n))
        # xi -> q
        ia, ib = np.arange(n), np.arange(1, n + 1)
        za, zb = ia + n + 1, ib + n + 1
        ux, uz = dr / L, dz / L
        bx, bz = dz / L ** 2, -dr / L ** 2
        J_rows = np.concatenate([ia] * 4 + [n + ia] * 4 + [2 * n + ia] * 2)
        J_cols = np.concatenate([ia, za, ib, zb] * 2 + [ia, ib])
        J_vals = np.concatenate([-ux, -uz, ux, uz, -bx, -bz, bx, bz, 0.5 * np.ones(n),
                                 0.5 * np.ones(n)])
        J = sp.csr_matrix((J_vals, (J_rows, J_cols)), shape=(3 * n, 2 * (n + 1)))
        g_q = J.T @ g_xi
        gL, gb = g_xi[:n], g_xi[n:2 * n]
        # second derivatives of L and beta in (dr, dz)
        hl_rr, hl_rz, hl_zz = (1 - ux * ux) / L, -ux * uz / L, (1 - uz * uz) / L
        L4 = L ** 4
        hb_rr, hb_rz, hb_zz = -2 * dr * dz / L4, (dr * dr - dz * dz) / L4, 2 * dr * dz / L4
        a_rr = gL * hl_rr + gb * hb_rr
        a_rz = gL * hl_rz + gb * hb_rz
        a_zz = gL * hl_zz + gb * hb_zz
        rows, cols, vals = [], [], []
        for (p1, s1), (p2, s2), v in (((ia, -1), (ia, -1), a_rr), ((ia, -1), (ib, 1), a_rr),
                                      ((ib, 1), (ia, -1), a_rr), ((ib, 1), (ib, 1), a_rr),
                                      ((za, -1), (za, -1), a_zz), ((za, -1), (zb, 1), a_zz),
                                      ((zb, 1), (za, -1), a_zz), ((zb, 1), (zb, 1), a_zz),
                                      ((ia, -1), (za, -1), a_rz), ((ia, -1), (zb, 1), a_rz),
                                      ((ib, 1), (za, -1), a_rz), ((ib, 1), (zb, 1), a_rz),
                                      ((za, -1), (ia, -1), a_rz), ((zb, 1), (ia, -1), a_rz),
                                      ((za, -1), (ib, 1), a_rz), ((zb, 1), (ib, 1), a_rz)):
            rows.append(p1)
            cols.append(p2)
            vals.append(s1 * s2 * v)
        Hg = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(2 * (n + 1),) * 2)
        H_q = J.T @ H_xi @ J + Hg
        return U, g_q, H_q


# =========================================================================== continuation
@dataclass
class CapPath:
    """An equilibrium path of a cap under volume control, in order of arc length.

    ``dv`` [m^3], ``p`` [Pa], ``energy`` [J] (strain energy at each point), ``r``, ``z`` [m]
    (meridian nodes of each point, shape (points, nodes)); ``peaks`` and ``valleys`` (first
    pressure maxima and minima along the path) and ``volume_folds`` (where dV turns back), each
    a list of (dV, P) located between steps by cubic Hermite interpolation; ``solve_s``;
    ``asymmetric_onset``: with ``solve_cap(..., modes=...)``, the first point where a Fourier
    mode n becomes unstable, ``{"mode": n, "dv_m3": ..., "p_pa": ...}``, or None (no mode
    unstable along the path, or not checked)."""

    geometry: CapGeometry
    material: object
    elements: int
    dv: np.ndarray
    p: np.ndarray
    energy: np.ndarray
    r: np.ndarray
    z: np.ndarray
    peaks: list
    valleys: list
    volume_folds: list
    solve_s: float
    steps: int
    stop_reason: str
    metadata: dict = field(default_factory=dict)
    asymmetric_onset: dict | None = None

    @property
    def folds(self) -> bool:
        return bool(self.volume_folds)

    def inflation_indices(self):
        """Points a volume-controlled inflation visits: every point whose dV exceeds all the
        earlier ones (at a volume fold the cap jumps, at fixed dV, to the later branch)."""
        running = np.maximum.accumulate(self.dv)
        keep = np.ones(self.dv.size, bool)
        keep[1:] = self.dv[1:] > running[:-1]
        return np.flatnonzero(keep)

    def law(self, name="cap", **options):
        """The volume-controlled inflation law as a :class:`PVLaw` (dV strictly increasing).
        On a path that folds in volume it jumps at the fold to the later branch; such a law is
        interpolated ``pchip`` by default (a cubic spline overshoots the jump, by up to
        0.08 mu below zero on the metacap with t_c/R = 0.067, t_r/R = 0.05, and would make a
        monostable cap look bistable)."""
        from .pvlaw import PVLaw

        idx = self.inflation_indices()
        meta = dict(self.metadata)
        meta["law"] = "volume-controlled inflation" + (" (jumps at the volume folds)"
                                                        if self.folds else "")
        options.setdefault("interpolation", "pchip" if self.folds else "auto")
        return PVLaw.from_arrays(self.dv[idx], self.p[idx], name=name, metadata=meta,
                                 p0_tol=float("inf"), **options)

    def energy_check(self):
        """(int P dV along the path [J] by the trapezoid rule, strain energy at its end [J])."""
        work = np.concatenate([[0.0], np.cumsum(0.5 * (self.p[1:] + self.p[:-1])
                                                 * np.diff(self.dv))])
        return work, self.energy


def _bordered(K, gv, row):
    """The sparse matrix [[K, -gv], [row]] (CSC); K as COO triplets (rows, cols, values)."""
    nf = gv.size
    rows = np.concatenate([K[0], np.arange(nf), np.full(nf + 1, nf)])
    cols = np.concatenate([K[1], np.full(nf, nf), np.arange(nf + 1)])
    vals = np.concatenate([K[2], -gv, row])
    return sp.csc_matrix((vals, (rows, cols)), shape=(nf + 1, nf + 1))


def _unit_tangent(lu, prev, scale):
    """The path tangent from the factorised bordered matrix [[K, -gv], [prev scale^2]]:
    solve for [0, 1], normalise in the scaled metric, orient along ``prev``."""
    rhs = np.zeros(prev.size)
    rhs[-1] = 1.0
    tau = lu.solve(rhs)
    tau /= np.linalg.norm(tau * scale)
    if tau @ (prev * scale ** 2) < 0:
        tau = -tau
    return tau


def _hermite_extremum(s0, s1, f0, f1, d0, d1):
    """Parameter in [0, h] where the cubic Hermite f(s) (values f, slopes d) has zero slope."""
    h = s1 - s0
    # f(t) = a t^3 + b t^2 + c t + f0 on [0, h]
    c = d0
    b = (3 * (f1 - f0) / h - 2 * d0 - d1) / h
    a = (d0 + d1 - 2 * (f1 - f0) / h) / h ** 2
    roots = np.roots([3 * a, 2 * b, c]) if abs(a) > 0 or abs(b) > 0 else np.array([])
    roots = roots[np.isreal(roots)].real
    roots = roots[(roots >= -1e-9 * h) & (roots <= h * (1 + 1e-9))]
    if roots.size == 0:
        return 0.5 * h
    return float(roots[np.argmin(np.abs(roots - 0.5 * h))])


def _hermite(t, h, f0, f1, d0, d1):
    u = t / h
    h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
    h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
    return h00 * f0 + h10 * h * d0 + h01 * f1 + h11 * h * d1


def build_model(geometry: CapGeometry, material, elements: int, model: str = "shell",
                rib_model: str | None = None, layers: int = 2):
    """The discrete cap of one level: ``"shell"`` (this module's Kirchhoff shell, ``elements``
    segments) or ``"solid"`` (:class:`metacap_sim.laws.cap_solid.SolidModel`, ``elements`` Q9
    elements along the meridian, ``layers`` through the shell)."""
    if model == "shell":
        return _Model(geometry, material, int(elements), rib_model or "layer")
    if model == "solid":
        from .cap_solid import SolidModel

        return SolidModel(geometry, material, int(elements), rib_model or "slotted",
                          layers=int(layers))
    raise MetacapError(f"cap model must be 'shell' or 'solid', not {model!r}")


@dataclass
class Trace:
    """An equilibrium path grad U(q) = L grad m(q) of a load measure m (volume, apex
    deflection) and its multiplier L (pressure, force), in model units and arc-length order:
    ``y`` (free dofs and L per point), ``tau`` (unit tangents), ``energy`` U, ``measure``
    m - m(q0), ``dmds`` and ``dLds`` along the scaled arc length ``arc``; ``compliance0`` the
    linear response dm/dL at the undeformed state (grad m . K^-1 grad m)."""

    y: np.ndarray
    tau: np.ndarray
    energy: np.ndarray
    measure: np.ndarray
    dmds: np.ndarray
    dLds: np.ndarray
    arc: np.ndarray
    compliance0: float
    steps: int
    stop_reason: str

    def landmarks(self):
        """(maxima of L, minima of L, folds of m) along the path, each a list of (m, L) in
        model units, located between steps by cubic Hermite interpolation."""
        m, L = self.measure, self.y[:, -1]

        def locate(dfds, sign, k):
            out = []
            for i in range(len(self.arc) - 1):
                if sign * dfds[i] > 0 and sign * dfds[i + 1] <= 0:
                    h = self.arc[i + 1] - self.arc[i]
                    fvals, dvals = (m, L), (self.dmds, self.dLds)
                    t = _hermite_extremum(0.0, h, fvals[k][i], fvals[k][i + 1], dvals[k][i],
                                          dvals[k][i + 1])
                    out.append(tuple(float(_hermite(t, h, fvals[j][i], fvals[j][i + 1],
                                                    dvals[j][i], dvals[j][i + 1]))
                                     for j in (0, 1)))
            return out

        return locate(self.dLds, +1, 1), locate(self.dLds, -1, 1), locate(self.dmds, +1, 0)


def trace_path(fe, measure, scale, *, dm_step, load_scale, stop, describe, step=0.05,
               max_step=0.5, min_step=1e-7, tol=1e-9, max_steps=3000, on_step=None) -> Trace:
    """Pseudo-arclength continuation of the equilibria of U(q) - L (m(q) - m0) of a discrete
    cap ``fe`` (model units) under the control of a load measure m with multiplier L:

        grad U(q) = L grad m(q),   tau . scale^2 (y - y_pred) = 0,   y = (q_free, L)

    (bordered Newton, sparse LU), so maxima of L and folds of m are both passed.
    ``measure(q, derivatives)`` -> (m, grad m, sparse Hessian of m or None for a linear m);
    ``scale``: the metric of the arc length on (q_free, L); ``dm_step``: the largest predicted
    change of m per step; ``load_scale``: the scale of L (a step changes L by at most 5 % of
    the largest |L| seen or of it); ``stop(steps, m - m0, L, peak_seen_at)`` -> a stop reason
    or None; ``describe(m - m0, L)`` names the point where a stalled continuation is
    reported (SolverError); ``on_step(q, L, m - m0)`` is called at every point."""
    free = fe.free
    nf = free.size
    fmap = np.full(fe.q0.size, -1)
    fmap[free] = np.arange(nf)
    m0 = measure(fe.q0, False)[0]

    def full(x):
        q = fe.q0.copy()
        q[free] = x
        return q

    def system(y):
        q = full(y[:-1])
        L = y[-1]
        U, gU, HU = fe.energy(q)
        m, gm, Hm = measure(q, True)
        F = gU[free] - L * gm[free]
        c = (HU - L * Hm if Hm is not None else HU).tocoo()
        rk, ck = fmap[c.row], fmap[c.col]
        keep = (rk >= 0) & (ck >= 0)
        K = (rk[keep], ck[keep], c.data[keep])  # the free-free block as COO triplets
        return U, m, F, K, gm[free]

    y = np.concatenate([fe.q0[free], [0.0]])
    U, m, F, K, gm = system(y)
    # initial tangent: the load-controlled linear response
    dx = splu(sp.csc_matrix((K[2], (K[0], K[1])), shape=(nf, nf))).solve(gm)
    compliance0 = float(gm @ dx)
    tau = np.concatenate([dx, [1.0]])
    tau /= np.linalg.norm(tau * scale)
    pts_y, pts_tau, pts_U, pts_m = [y.copy()], [tau.copy()], [U], [m]
    if on_step is not None:
        on_step(full(y[:-1]), y[-1], 0.0)
    ds = step
    reason, n_steps = None, 0
    peak_seen_at = None
    while reason is None:
        if n_steps >= max_steps:
            reason = "max_steps"
            break
        # predicted changes of the measure and of the multiplier limit the step
        dmds = gm @ tau[:-1]
        lmax_seen = max(load_scale, np.max(np.abs([pp[-1] for pp in pts_y])))
        ds_use = min(ds, max_step)
        if abs(dmds) > 0:
            ds_use = min(ds_use, dm_step / abs(dmds))
        if abs(tau[-1]) > 0:
            ds_use = min(ds_use, 0.05 * lmax_seen / abs(tau[-1]))
        ok = False
        while not ok:
            y_pred = y + ds_use * tau
            yk = y_pred.copy()
            w = tau * scale ** 2
            try:
                for it in range(12):
                    U, m, F, K, gm = system(yk)
                    A = _bordered(K, gm, w)
                    rhs = -np.concatenate([F, [w @ (yk - y_pred)]])
                    lu = splu(A)
                    d = lu.solve(rhs)
                    if not np.all(np.isfinite(d)):
                        raise FloatingPointError("nan")
                    yk = yk + d
                    if np.max(np.abs(d * scale)) * math.sqrt(nf) < tol * max(1.0, ds_use):
                        break
                else:
                    raise FloatingPointError("no convergence")
                # the tangent from the last Newton matrix (|correction| < tol); the stored
                # energy and measure at the converged point
                qk = full(yk[:-1])
                U, m = fe.energy(qk, False)[0], measure(qk, False)[0]
                tau_new = _unit_tangent(lu, tau, scale)
                # refuse a step that turns the path back on itself (branch jumping)
                if tau_new @ (tau * scale ** 2) < 0.5 and ds_use > 10 * min_step:
                    raise FloatingPointError("sharp turn")
                ok = True
            except (FloatingPointError, RuntimeError, ValueError):
                ds_use *= 0.35
                if ds_use < min_step:
                    raise SolverError(f"cap continuation stalled at "
                                      f"{describe(pts_m[-1] - m0, y[-1])} after {n_steps} "
                                      "steps") from None
        n_steps += 1
        k = fe.newton_iterations  # the step grows when Newton needs at most k + 1 iterations
        ds = ds_use * (1.6 if it <= k else (1.0 if it <= k + 2 else 0.6))
        y, tau = yk, tau_new
        pts_y.append(y.copy())
        pts_tau.append(tau.copy())
        pts_U.append(U)
        pts_m.append(m)
        if on_step is not None:
            on_step(qk, y[-1], m - m0)
        if peak_seen_at is None and pts_tau[-2][-1] > 0 >= tau[-1]:
            peak_seen_at = n_steps
        reason = stop(n_steps, m - m0, y[-1], peak_seen_at)
    Ys, Ts = np.array(pts_y), np.array(pts_tau)
    dmds_all = np.array([measure(full(yy[:-1]), True)[1][free] @ tt[:-1]
                         for yy, tt in zip(Ys, Ts)])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Ys, axis=0) * scale,
                                                          axis=1))])
    return Trace(y=Ys, tau=Ts, energy=np.array(pts_U), measure=np.array(pts_m) - m0,
                 dmds=dmds_all, dLds=Ts[:, -1], arc=arc, compliance0=compliance0,
                 steps=n_steps, stop_reason=reason)


def arc_scale(fe, geometry, load_scale):
    """The arc-length metric on (q_free, L): displacements over a twentieth of the rise (per
    dof, so that the norm does not grow with the mesh), the multiplier over ``load_scale``."""
    nf = fe.free.size
    xs = max(geometry.rise / geometry.radius / 20.0, 1e-6)
    return np.concatenate([np.full(nf, 1.0 / (xs * math.sqrt(nf))), [1.0 / load_scale]])


def solve_cap(geometry: CapGeometry | None = None, material=None, *, elements: int = 120,
              dv_max: float | None = None, p_max: float | None = None,
              stop_after_first_peak: bool = False, max_steps: int = 3000,
              step: float = 0.05, max_step: float = 0.5, min_step: float = 1e-7,
              points: int = 150, tol: float = 1e-9, keep_shapes: bool = True,
              model: str = "shell", rib_model: str | None = None,
              layers: int = 2, modes=None) -> CapPath:
    """Trace the volume-controlled equilibrium path of a clamped (ribbed) spherical cap.

    ``elements``: segments along the meridian (nodes also at every rib edge). The path starts
    at the undeformed state and runs until dV reaches ``dv_max`` (default 2.4 times the cap's
    own volume: past eversion), or |P| exceeds ``p_max``, or (``stop_after_first_peak``) a few
    steps past the first pressure maximum. ``step``/``max_step``: initial and largest
    arclength step in the scaled (x, P) metric (adapted to the Newton iterations); ``points``:
    at least this many steps over [0, dv_max] (volume resolution). ``model``: ``"shell"``
    (this module's Kirchhoff shell) or ``"solid"`` (:class:`metacap_sim.laws.cap_solid.SolidModel`,
    Q9 elements through the thickness, ``layers`` of them through the shell; ``elements``
    then counts Q9 elements along the meridian). ``rib_model``: how the smeared radial ribs
    act; shell (:data:`RIB_MODELS`): ``"layer"`` bonded composite layer, the default, or
    ``"beam"`` separate beams bending about their own axis; solid
    (:data:`metacap_sim.laws.cap_solid.RIB_MODELS`): ``"slotted"`` (default) or ``"bonded"``.
    ``modes`` (solid level only, e.g. ``range(2, 13)``): the Fourier modes n >= 2 whose
    stability is checked at every step until the first one becomes unstable
    (:mod:`metacap_sim.laws.cap_modes`; about 40 ms per mode and step).
    Raises SolverError if the continuation stalls.
    """
    geometry = geometry or CapGeometry()
    material = material or NeoHookean()
    t_start = time.perf_counter()
    if modes is not None and model != "solid":
        raise MetacapError("non-axisymmetric modes are checked by the solid level: give "
                           "model='solid' with modes")
    fe = build_model(geometry, material, elements, model, rib_model, layers)
    R, Ms = geometry.radius, material.scale
    v_cap = geometry.cap_volume / R ** 3
    dv_target = (2.4 * v_cap) if dv_max is None else dv_max / R ** 3
    p_stop = np.inf if p_max is None else p_max / Ms
    # pressure scale of the arc length: the classical pressure, or for flat caps the plate
    # pressure that bends them by t
    ps = classical_pressure(material.youngs, material.poisson, geometry.thickness, R) / Ms
    plate = (64 * material.youngs * geometry.thickness ** 4
             / (12 * (1 - material.poisson ** 2) * geometry.base_radius ** 4) / Ms)
    ps = max(ps, plate)

    def stop(n_steps, dvn, P, peak_seen_at):
        if stop_after_first_peak and peak_seen_at is not None and n_steps >= peak_seen_at + 3:
            return "first_peak"
        if dvn >= dv_target:
            return "dv_max"
        if abs(P) > p_stop:
            return "p_max"
        if dvn < -0.5 * dv_target:
            return "dv_negative"
        return None

    tracker = None
    if modes is not None:
        from .cap_modes import OnsetTracker

        tracker = OnsetTracker(fe, modes)

    def on_step(q, P, dvn):
        if tracker is not None and tracker.onset is None:
            tracker.check(q, P, dvn)

    trace = trace_path(
        fe, lambda q, d: fe.volume(q, derivatives=d), arc_scale(fe, geometry, ps),
        dm_step=dv_target / points, load_scale=ps, stop=stop,
        describe=lambda dvn, P: f"dV = {dvn * R ** 3:.4g} m^3, P = {P * Ms:.4g} Pa",
        step=step, max_step=max_step, min_step=min_step, tol=tol, max_steps=max_steps,
        on_step=on_step)
    peaks, valleys, folds = ([(v * R ** 3, p * Ms) for v, p in pts]
                             for pts in trace.landmarks())
    r_s, z_s = meridians(fe, trace.y if keep_shapes else trace.y[:0])
    solve_s = time.perf_counter() - t_start
    onset = None
    if tracker is not None and tracker.onset is not None:
        n, dv_o, p_o = tracker.onset
        onset = {"mode": n, "dv_m3": float(dv_o * R ** 3), "p_pa": float(p_o * Ms)}
    meta = {"source": f"metacap_sim.laws.shell: axisymmetric {fe.kind}, volume control, "
                      "pseudo-arclength continuation"}
    meta.update(geometry.to_metadata())
    meta.update(material.describe())
    meta.update({"model": fe.description, "rib_model": fe.rib_model, "mesh": fe.mesh,
                 "solve_s": f"{solve_s:.3g}", "volume_folds": str(len(folds))})
    return CapPath(geometry=geometry, material=material, elements=fe.elements,
                   dv=trace.measure * R ** 3, p=trace.y[:, -1] * Ms,
                   energy=trace.energy * Ms * R ** 3, r=r_s * R, z=z_s * R, peaks=peaks,
                   valleys=valleys, volume_folds=folds, solve_s=solve_s, steps=trace.steps,
                   stop_reason=trace.stop_reason, asymmetric_onset=onset, metadata=meta)


def meridians(fe, ys):
    """The mid-surface meridians (r, z) [model units] of the path points ``ys`` (free dofs and
    multiplier per row), each an array of shape (points, nodes)."""
    shapes = []
    for yy in ys:
        q = fe.q0.copy()
        q[fe.free] = yy[:-1]
        shapes.append(fe.meridian(q))
    r = np.array([rr for rr, _ in shapes]).reshape(len(shapes), -1)
    z = np.array([zz for _, zz in shapes]).reshape(len(shapes), -1)
    return r, z


# =========================================================================== output
def write_path_csv(path: CapPath, filename, *, full_path=False, normalised=False):
    """Write the volume-controlled inflation law (default: dV strictly increasing, loadable by
    :func:`metacap_sim.load_law`) or, with ``full_path``, every point along the arc length
    (columns ``point`` and ``arc``; dV not monotone when the path folds), with the geometry,
    material, model and mesh as ``# key: value`` lines."""
    g = path.geometry
    idx = np.arange(path.dv.size) if full_path else path.inflation_indices()
    mu = path.material.scale
    meta = {"name": "cap", **path.metadata}
    meta["shear_modulus"] = f"{mu:.9g} Pa"
    meta["radius"] = f"{g.radius:.9g} m"
    meta["table"] = ("equilibrium path in arc-length order" if full_path else
                     "volume-controlled inflation law" + (" (jumps at volume folds)"
                                                          if path.folds else ""))
    if path.folds and not full_path:  # load_law takes it as its default
        meta["interpolation"] = "pchip"
    meta["peaks"] = "; ".join(f"{v:.6g} m3 {p:.6g} Pa" for v, p in path.peaks) or "none"
    meta["volume_fold_points"] = "; ".join(f"{v:.6g} m3 {p:.6g} Pa"
                                           for v, p in path.volume_folds) or "none"
    lines = [f"# {k}: {v}" for k, v in meta.items()]
    if normalised:
        cols, dv, p = "dV_over_R3,P_over_mu", path.dv[idx] / g.radius ** 3, path.p[idx] / mu
    else:
        cols, dv, p = "dV_m3,P_Pa", path.dv[idx], path.p[idx]
    if full_path:
        lines.append("point," + cols)
        lines += [f"{i},{a:.12g},{b:.12g}" for i, a, b in zip(idx, dv, p)]
    else:
        lines.append(cols)
        lines += [f"{a:.12g},{b:.12g}" for a, b in zip(dv, p)]
    with open(filename, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
