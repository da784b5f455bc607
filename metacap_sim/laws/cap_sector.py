"""A mesh of one sector of a ribbed spherical cap, for the 3-D level (:mod:`metacap_sim.laws.cap_3d`).

The sector spans the azimuth theta in [0, alpha]: by default alpha = pi/N for N radial ribs
(half a rib pitch, from the middle of a rib to the middle of the gap beside it), or any whole
number of half pitches (alpha = 2 pi/N: a full pitch from the middle of one rib to the middle of
the next, so that a field symmetric about both planes may alternate from rib to rib). The ribs
are centred at theta = 2 pi k/N (``start`` = "rib": the plane theta = 0 through the middle of a
rib) or at theta = (2 k + 1) pi/N (``start`` = "gap": through the middle of a gap). It is meshed with
27-node Lagrange hexahedra (Q2) on a structured grid in (phi, theta, y): phi the polar angle
from the pole, y the height above the base shell's mid-surface, toward the ribs' side, so a
reference point sits at

    X = (R + s y) (sin phi cos theta, sin phi sin theta, cos phi) - (0, 0, R cos Phi)

with s = +1 for ribs on the convex side (outside) and -1 on the concave side, and the origin
at the centre of the clamped circle. The base shell y in [-t/2, t/2] is meshed everywhere;
above it an element exists where the ring (phi in [phi_o, phi_o + phi_c], height t_c) or a
radial rib (theta <= theta_r/2 and phi in the rib span, height t_r) is. At the pole the grid
collapses: its nodes at phi = 0 are one node per height (degenerate hexahedra, whose Gauss
points stay inside).

The radial ribs' polar span is a parameter (``rib_span``, default the :class:`CapGeometry`
reading, from Phi - phi_r to the clamped edge), so that other readings of Fig. 1c can be
meshed with the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import MetacapError

# node (a, b, c) of a Q2 hexahedron, a, b, c in {0, 1, 2} along (phi, theta, y)
HEX_NODES = [(a, b, c) for a in range(3) for b in range(3) for c in range(3)]


class SectorMeshError(MetacapError):
    """A sector mesh that cannot be made (too few elements, a rib wider than the sector)."""


@dataclass(frozen=True)
class SectorMesh:
    """Nodes (lengths / R), Q2 elements and the node sets the 3-D level needs.

    ``X`` (n, 3) reference positions / R; ``hexes`` (E, 27) node indices in
    :data:`HEX_NODES` order; ``faces`` (F, 9) nodes of the base shell's mid-surface
    (y = 0), in (phi, theta) order, so that dX/dphi x dX/dtheta points outward (away from the
    centre of curvature); ``alpha`` the sector angle [rad]; ``clamped``, ``axis``,
    ``plane0``, ``plane1`` boolean masks of the nodes on the clamped edge, on the axis, and on
    the planes theta = 0 and theta = alpha; ``meridian`` the mid-surface nodes at theta = 0
    (through a rib, or a gap if the sector starts there), pole to edge; ``kinds`` per element: 0 shell, 1 ring, 2 rib."""

    X: np.ndarray
    hexes: np.ndarray
    faces: np.ndarray
    alpha: float
    clamped: np.ndarray
    axis: np.ndarray
    plane0: np.ndarray
    plane1: np.ndarray
    meridian: np.ndarray
    kinds: np.ndarray
    description: str


def _edges(breaks, total, lo, hi):
    """Element edges over [lo, hi], about ``total`` elements, with an edge at every break."""
    pts = np.unique(np.clip(np.concatenate([[lo, hi], breaks]), lo, hi))
    pts = pts[np.concatenate([[True], np.diff(pts) > 1e-9 * (hi - lo)])]
    counts = np.maximum(1, np.round(total * np.diff(pts) / (hi - lo))).astype(int)
    return np.concatenate([np.linspace(a, b, k, endpoint=False)
                           for a, b, k in zip(pts[:-1], pts[1:], counts)] + [[pts[-1]]])


def _with_mid(edges):
    out = np.empty(2 * edges.size - 1)
    out[0::2] = edges
    out[1::2] = 0.5 * (edges[:-1] + edges[1:])
    return out


def sector_mesh(geometry, *, n_phi=24, n_theta=4, shell_layers=1, rib_span=None,
                sector=None, start="rib") -> SectorMesh:
    """Mesh the sector theta in [0, ``sector``] (default pi/N, or pi/8 for a plain cap; for
    a ribbed cap a whole number of half pitches pi/N) of ``geometry`` (a
    :class:`metacap_sim.laws.shell_geometry.CapGeometry`) with Q2 hexahedra: about ``n_phi``
    elements from pole to edge, ``n_theta`` across each half pitch (at least one on the rib
    and one on the gap), ``shell_layers`` through the base shell and elements of
    about the shell's thickness up the ribs. ``rib_span`` = (phi_from, phi_to) [rad] of the
    radial ribs (default (Phi - phi_r, Phi)). ``start``: the plane theta = 0 through the
    middle of a rib ("rib") or of a gap ("gap")."""
    g = geometry
    R, Phi = g.radius, g.angle
    t = g.thickness / R
    if n_phi < 4 or n_theta < 1 or shell_layers < 1:
        raise SectorMeshError(f"sector mesh: n_phi = {n_phi} (>= 4), n_theta = {n_theta} "
                              f"(>= 1), shell_layers = {shell_layers} (>= 1)")
    ribs = g.has_ribs
    half_pitch = math.pi / g.ribs if g.ribs else math.pi / 8
    alpha = sector if sector is not None else half_pitch
    if not 0 < alpha <= math.pi / 2 + 1e-12:
        raise SectorMeshError(f"sector mesh: sector = {math.degrees(alpha):.6g} deg: must be "
                              "in (0, 90] deg")
    half = 0.5 * g.rib_width if ribs else 0.0
    if ribs and half >= half_pitch - 1e-12:
        raise SectorMeshError(f"sector mesh: the rib's half width "
                              f"{math.degrees(half):.6g} deg fills half the rib pitch "
                              f"{math.degrees(half_pitch):.6g} deg (no gap between ribs)")
    if start not in ("rib", "gap"):
        raise SectorMeshError(f"sector mesh: start = {start!r}: must be 'rib' or 'gap'")
    copies = alpha / half_pitch
    odd = start == "gap"  # the half pitches that run from a gap's middle to a rib's
    if ribs and abs(copies - round(copies)) > 1e-9:
        raise SectorMeshError(f"sector mesh: sector = {math.degrees(alpha):.6g} deg: must be "
                              f"a whole number of half rib pitches "
                              f"({math.degrees(half_pitch):.6g} deg)")
    span = rib_span if rib_span is not None else (Phi - g.rib_angle, Phi)
    ring = (g.ring_start, g.ring_start + g.ring_angle) if g.has_ring else None
    tc = g.ring_thickness / R if ring else 0.0
    tr = g.rib_thickness / R if ribs else 0.0
    # element edges in phi, theta, y
    breaks = list(span if ribs else []) + list(ring or [])
    phi_e = _edges(np.array(breaks), n_phi, 0.0, Phi)
    if ribs:  # n_theta elements per half pitch, mirrored into the next half pitch
        n_rib = max(1, round(n_theta * half / half_pitch))
        h_e = np.concatenate([np.linspace(0, half, n_rib + 1)[:-1],
                              np.linspace(half, half_pitch, max(1, n_theta - n_rib) + 1)])
        th_e = np.unique(np.concatenate([
            k * half_pitch + (h_e if (k + odd) % 2 == 0 else half_pitch - h_e)
            for k in range(round(copies))]))
        th_e = th_e[np.concatenate([[True], np.diff(th_e) > 1e-12])]
    else:
        th_e = np.linspace(0, alpha, n_theta + 1)
    y_e = list(np.linspace(-t / 2, t / 2, shell_layers + 1))
    for top in sorted({tc, tr} - {0.0}):
        lo, hi = y_e[-1], t / 2 + top
        if hi > lo + 1e-12:
            k = max(1, round((hi - lo) / (2 * t)))
            y_e += list(np.linspace(lo, hi, k + 1)[1:])
    y_e = np.array(y_e)
    # which elements exist
    pc = 0.5 * (phi_e[:-1] + phi_e[1:])
    tc_ = 0.5 * (th_e[:-1] + th_e[1:])
    in_ring = (pc > ring[0]) & (pc < ring[1]) if ring else np.zeros(pc.size, bool)
    in_span = ribs & (pc > span[0]) & (pc < span[1])
    pitch = 2 * half_pitch
    phase = (tc_ + odd * half_pitch) % pitch  # azimuth from the middle of a rib
    on_rib = ribs & (np.minimum(phase, pitch - phase) < half)
    top = y_e[1:] - t / 2  # height of each element row's top above the shell
    s = 1.0 if g.ribs_outside else -1.0

    def flip(c):  # the element's third axis outward (right-handed) on either side
        return c if s > 0 else 2 - c

    elems, kinds = [], []
    npn, ntn, nyn = 2 * phi_e.size - 1, 2 * th_e.size - 1, 2 * y_e.size - 1
    for i in range(pc.size):
        for j in range(tc_.size):
            for k in range(top.size):
                if top[k] <= 1e-12:
                    kind = 0
                elif in_ring[i] and top[k] <= tc + 1e-12:
                    kind = 1
                elif in_span[i] and on_rib[j] and top[k] <= max(tr, tc * in_ring[i]) + 1e-12:
                    kind = 2
                else:
                    continue
                elems.append([((2 * i + a) * ntn + 2 * j + b) * nyn + 2 * k + flip(c)
                              for a, b, c in HEX_NODES])
                kinds.append(kind)
    grid = np.array(elems)
    # collapse the pole: grid nodes at phi = 0 are one node per height
    gi, rest = np.divmod(grid, ntn * nyn)
    gj, gk = np.divmod(rest, nyn)
    grid = np.where(gi == 0, gk, grid)
    used, conn = np.unique(grid, return_inverse=True)
    conn = conn.reshape(grid.shape)
    ui, rest = np.divmod(used, ntn * nyn)
    uj, uk = np.divmod(rest, nyn)
    phi_n, th_n, y_n = _with_mid(phi_e), _with_mid(th_e), _with_mid(y_e)
    rho = 1.0 + s * y_n[uk]
    ph, th = phi_n[ui], th_n[uj]
    X = np.stack([rho * np.sin(ph) * np.cos(th), rho * np.sin(ph) * np.sin(th),
                  rho * np.cos(ph) - math.cos(Phi)], axis=1)
    # mid-surface faces: the node layer y = 0 of the shell elements
    k_mid = int(np.argmin(np.abs(y_n)))
    lookup = -np.ones(npn * ntn * nyn, int)
    lookup[used] = np.arange(used.size)

    def node(i, j):
        return lookup[k_mid if i == 0 else (i * ntn + j) * nyn + k_mid]

    faces = np.array([[node(2 * i + a, 2 * j + b) for a in range(3) for b in range(3)]
                      for i in range(pc.size) for j in range(tc_.size)])
    meridian = np.array([node(i, 0) for i in range(npn)])
    return SectorMesh(
        X=X, hexes=conn, faces=faces, alpha=float(alpha),
        clamped=ui == npn - 1, axis=ui == 0, plane0=uj == 0, plane1=uj == ntn - 1,
        meridian=meridian, kinds=np.array(kinds),
        description=(f"{len(elems)} Q2 hexahedra ({pc.size} in phi, {tc_.size} in theta over "
                     f"{math.degrees(alpha):.4g} deg, {shell_layers} through the shell), "
                     f"{used.size} nodes"))
