"""Geometry and materials of a clamped, ribbed spherical cap (the metacap of Fig. 1c).

Reading of the paper's Fig. 1c used here (every dimension is a parameter):

- a spherical cap of radius ``radius`` R (the mid-surface of the base shell), polar half-angle
  ``angle`` phi and thickness ``thickness`` t, clamped (position and tangent fixed) at its edge;
- one circumferential rib (ring) of thickness ``ring_thickness`` t_c: an axisymmetric band of
  polar width ``ring_angle`` phi_c starting at ``ring_start`` phi_o from the pole;
- ``ribs`` N radial ribs of thickness ``rib_thickness`` t_r, each ``rib_width`` theta_r wide in
  azimuth, running over the polar extent ``rib_angle`` phi_r that ends at the clamped edge;
- rib thicknesses are *added* to the shell (t_c = 0 or t_r = 0 is the plain cap: the paper
  varies t_c/R and t_r/R from 0), on the outer (convex) surface unless ``ribs_outside=False``.
  Where a radial rib crosses the ring it rises to max(t_c, t_r) above the shell.

Defaults: the paper's metacap, R = 30 mm, phi = 57.85 deg, t/R = 0.075 (2.25 mm), phi_o = 5 deg,
phi_c = 8 deg, t_c = 4 mm (t_c/R = 0.133), N = 8, phi_r = 47.85 deg, theta_r = 35 deg,
t_r = 8 mm (t_r/R = 0.267); Elite Double 32, mu = 0.36 MPa.

Materials: :class:`NeoHookean`, :class:`MooneyRivlin` and :class:`Gent` (incompressible, initial
shear modulus mu; small-strain E = 3 mu, nu = 1/2) and :class:`CompressibleNeoHookean` (Young's
modulus E, Poisson's ratio nu; plane stress by condensing the thickness stretch), which is what
the classical shell results are stated for. Each also gives its 3-D strain energy
``solid_energy(I1, I2, J)`` (numpy or jax.numpy) for solid models.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
import scipy.sparse as sp

from ..errors import MetacapError
from ..inputs import as_number

DEG = math.pi / 180.0
MAX_RADIUS = 100.0  # [m]: R^3 and the cap's volumes stay far from overflow


class CapGeometryError(MetacapError):
    """An impossible cap geometry. ``template`` names the dimensions as ``{field}``
    placeholders; :meth:`render` puts in other names (the command line's option names)."""

    def __init__(self, template):
        self.template = template
        super().__init__(self.render())

    def render(self, names=None):
        names = names or {}
        fields = {k: names.get(k, k) for k in CapGeometry.__dataclass_fields__}
        return "cap geometry: " + self.template.format(**fields)


@dataclass(frozen=True)
class CapGeometry:
    """A clamped spherical cap with an optional ring rib and N smeared radial ribs (SI units,
    angles in radians). See the module docstring for the meaning of each dimension."""

    radius: float = 0.030
    angle: float = 57.85 * DEG
    thickness: float = 2.25e-3
    ring_thickness: float = 4e-3
    ring_start: float = 5.0 * DEG
    ring_angle: float = 8.0 * DEG
    ribs: int = 8
    rib_thickness: float = 8e-3
    rib_angle: float = 47.85 * DEG
    rib_width: float = 35.0 * DEG
    ribs_outside: bool = True

    def __post_init__(self):
        def fail(template):
            raise CapGeometryError(template)

        def mm(x):
            return f"{x * 1e3:.6g} mm"

        def deg(x):
            return f"{x / DEG:.6g} deg"

        for name in ("radius", "angle", "thickness", "ring_thickness", "ring_start",
                     "ring_angle", "rib_thickness", "rib_angle", "rib_width"):
            if not math.isfinite(getattr(self, name)):
                fail(f"{{{name}}} must be finite")
        if not 0 < self.radius <= MAX_RADIUS:
            fail(f"{{radius}} = {mm(self.radius)}: must be in (0, {MAX_RADIUS:g} m]")
        if not 0 < self.thickness < self.radius:
            fail(f"{{thickness}} = {mm(self.thickness)}: must be > 0 and below {{radius}} = "
                 f"{mm(self.radius)}")
        if not 0 < self.angle < math.pi:
            fail(f"{{angle}} = {deg(self.angle)}: must be in (0, 180) deg")
        for name in ("ring_thickness", "rib_thickness"):
            if not getattr(self, name) >= 0:
                fail(f"{{{name}}} = {mm(getattr(self, name))}: must be >= 0 (0: none)")
        for name in ("ring_start", "ring_angle", "rib_angle", "rib_width"):
            if not getattr(self, name) >= 0:
                fail(f"{{{name}}} = {deg(getattr(self, name))}: must be >= 0")
        if self.ribs < 0 or int(self.ribs) != self.ribs:
            fail(f"{{ribs}} = {self.ribs}: must be a whole number >= 0")
        if self.has_ring and self.ring_start + self.ring_angle > self.angle + 1e-12:
            fail(f"{{ring_start}} + {{ring_angle}} = {deg(self.ring_start + self.ring_angle)} "
                 f"goes beyond the clamped edge: must be <= {{angle}} = {deg(self.angle)}")
        if self.has_ribs and self.rib_angle > self.angle + 1e-12:
            fail(f"{{rib_angle}} = {deg(self.rib_angle)}: must be in [0, {{angle}} = "
                 f"{deg(self.angle)}] (the ribs end at the clamped edge)")
        if self.ribs and self.ribs * self.rib_width > 2 * math.pi + 1e-12:
            fail(f"{{rib_width}} = {deg(self.rib_width)}: {{ribs}} = {self.ribs} ribs cover "
                 f"more than the full circle; must be <= 360 deg / {{ribs}} = "
                 f"{360 / self.ribs:.6g} deg")

    # ----------------------------------------------------------------- named caps
    @classmethod
    def metacap(cls, **changes) -> CapGeometry:
        """The paper's metacap (Fig. 1c, 1d red), with optional changes."""
        return replace(cls(), **changes)

    @classmethod
    def plain(cls, radius=0.030, angle=57.85 * DEG, thickness=2.25e-3) -> CapGeometry:
        """A cap of uniform thickness (no ribs): Fig. 1d thin (t/R = 0.075) or thick (0.15)."""
        return cls(radius=radius, angle=angle, thickness=thickness, ring_thickness=0.0,
                   ring_start=0.0, ring_angle=0.0, ribs=0, rib_thickness=0.0, rib_angle=0.0,
                   rib_width=0.0)

    # ----------------------------------------------------------------- derived values
    @property
    def has_ring(self) -> bool:
        return self.ring_thickness > 0 and self.ring_angle > 0

    @property
    def has_ribs(self) -> bool:
        return self.ribs > 0 and self.rib_thickness > 0 and self.rib_width > 0 \
            and self.rib_angle > 0

    @property
    def rib_fraction(self) -> float:
        """Area fraction of the radial ribs, N theta_r / (2 pi)."""
        return self.ribs * self.rib_width / (2 * math.pi) if self.has_ribs else 0.0

    @property
    def base_radius(self) -> float:
        """Radius of the clamped edge a = R sin(phi) [m]."""
        return self.radius * math.sin(self.angle)

    @property
    def rise(self) -> float:
        """Rise H = R (1 - cos phi) [m]."""
        return self.radius * (1 - math.cos(self.angle))

    @property
    def cap_volume(self) -> float:
        """Volume between the undeformed mid-surface and the clamped plane [m^3]."""
        h = self.rise
        return math.pi * h * h * (3 * self.radius - h) / 3

    def breakpoints(self):
        """Polar angles where the section changes (mesh nodes are put there)."""
        pts = {0.0, self.angle}
        if self.has_ring:
            pts |= {self.ring_start, self.ring_start + self.ring_angle}
        if self.has_ribs:
            pts.add(self.angle - self.rib_angle)
        return np.array(sorted(p for p in pts if 0 <= p <= self.angle))

    def to_metadata(self) -> dict:
        """Every dimension as ``key: value`` strings with units (for a CSV header)."""
        out = {}
        for key, value in asdict(self).items():
            if key in ("angle", "ring_start", "ring_angle", "rib_angle", "rib_width"):
                out[key] = f"{value / DEG:.6g} deg"
            elif key in ("radius", "thickness", "ring_thickness", "rib_thickness"):
                out[key] = f"{value * 1e3:.6g} mm"
            else:
                out[key] = str(value)
        r = self.radius
        out["ratios"] = (f"t/R = {self.thickness / r:.4g}, t_c/R = {self.ring_thickness / r:.4g}, "
                         f"t_r/R = {self.rib_thickness / r:.4g}, rib fraction "
                         f"N theta_r/(2 pi) = {self.rib_fraction:.4g}")
        return out


# --------------------------------------------------------------------------- materials
def _volumetric(J, bulk_ratio, xp):
    """Volumetric penalty of a nearly incompressible solid, kappa/(2 mu) (ln J)^2 per unit
    reference volume in units of mu; ``bulk_ratio`` = kappa/mu is required (0: the isochoric
    energy alone, for a caller that integrates the penalty apart)."""
    if bulk_ratio is None:
        raise MetacapError("material: solid_energy of an incompressible material needs "
                           "bulk_ratio = kappa/mu (>= 0)")
    return 0.5 * bulk_ratio * xp.log(J) ** 2


def _plane_stress(l1, l2, dw):
    """W(lambda1, lambda2) and its first and second derivatives of an incompressible solid
    W(I1, I2) in plane stress, lambda3 = 1/(lambda1 lambda2):
    I1 = l1^2 + l2^2 + (l1 l2)^-2, I2 = l1^-2 + l2^-2 + (l1 l2)^2, and by the chain rule
    W_a = W_I1 I1_a + W_I2 I2_a,
    W_ab = W_I1 I1_ab + W_I2 I2_ab + W_I1I1 I1_a I1_b + W_I1I2 (I1_a I2_b + I2_a I1_b)
    + W_I2I2 I2_a I2_b. ``dw(I1, I2)`` gives (W, W_I1, W_I2, W_I1I1, W_I1I2, W_I2I2) in the
    units of the result."""
    j2 = 1.0 / (l1 * l1 * l2 * l2)
    w, wa, wb, waa, wab, wbb = dw(l1 * l1 + l2 * l2 + j2, 1.0 / (l1 * l1) + 1.0 / (l2 * l2)
                                  + 1.0 / j2)
    a1, a2 = 2.0 * (l1 - j2 / l1), 2.0 * (l2 - j2 / l2)  # dI1/dl
    b1, b2 = 2.0 * (l1 * l2 * l2 - 1.0 / l1 ** 3), 2.0 * (l2 * l1 * l1 - 1.0 / l2 ** 3)  # dI2/dl
    a11, a22 = 2.0 * (1.0 + 3.0 * j2 / (l1 * l1)), 2.0 * (1.0 + 3.0 * j2 / (l2 * l2))
    b11, b22 = 2.0 * (l2 * l2 + 3.0 / l1 ** 4), 2.0 * (l1 * l1 + 3.0 / l2 ** 4)
    a12, b12 = 4.0 * j2 / (l1 * l2), 4.0 * l1 * l2
    w11 = wa * a11 + wb * b11 + waa * a1 * a1 + 2.0 * wab * a1 * b1 + wbb * b1 * b1
    w22 = wa * a22 + wb * b22 + waa * a2 * a2 + 2.0 * wab * a2 * b2 + wbb * b2 * b2
    w12 = wa * a12 + wb * b12 + waa * a1 * a2 + wab * (a1 * b2 + a2 * b1) + wbb * b1 * b2
    return w, wa * a1 + wb * b1, wa * a2 + wb * b2, w11, w12, w22


def _uniaxial_stress(l, dw):
    """W(lambda), W', W'' of an incompressible solid W(I1, I2) in uniaxial stress,
    lambda2 = lambda3 = lambda^-1/2: I1 = l^2 + 2/l, I2 = 2 l + l^-2 (chain rule as in
    :func:`_plane_stress`; W' is the nominal stress)."""
    w, wa, wb, waa, wab, wbb = dw(l * l + 2.0 / l, 2.0 * l + 1.0 / (l * l))
    a, b = 2.0 * (l - 1.0 / (l * l)), 2.0 * (1.0 - 1.0 / l ** 3)
    w2 = (wa * (2.0 + 4.0 / l ** 3) + wb * 6.0 / l ** 4 + waa * a * a + 2.0 * wab * a * b
          + wbb * b * b)
    return w, wa * a + wb * b, w2


def _coerce(material, key, unit=""):
    """The material's field ``key`` as a float, in place (InputTypeError naming it if not a
    number)."""
    object.__setattr__(material, key, as_number(getattr(material, key), f"material: {key}", unit))


class _Incompressible:
    """Shared by the incompressible materials W(I1, I2) of initial shear modulus
    ``shear_modulus`` mu [Pa] (small strain: E = 3 mu, nu = 1/2); the subclass gives
    ``_dw(I1, I2, mu)`` = (W, W_I1, W_I2, W_I1I1, W_I1I2, W_I2I2) per unit volume."""

    def _check_shear_modulus(self):
        _coerce(self, "shear_modulus", "Pa")
        if not 0 < self.shear_modulus < math.inf:
            raise MetacapError(f"material: shear_modulus = {self.shear_modulus:.6g} Pa: "
                               "must be > 0 and finite")

    @property
    def youngs(self):
        return 3.0 * self.shear_modulus

    @property
    def poisson(self):
        return 0.5

    @property
    def scale(self):
        """Modulus used to make the equations dimensionless [Pa]."""
        return self.shear_modulus

    def membrane(self, l1, l2, mu=1.0):
        """Plane stress (lambda3 = 1/(lambda1 lambda2)): W and its first and second
        derivatives in (lambda1, lambda2), per unit reference volume, in units of ``mu``."""
        return _plane_stress(l1, l2, lambda i1, i2: self._dw(i1, i2, mu))

    def uniaxial(self, l, mu=1.0):
        """Uniaxial stress (the smeared radial ribs): W(lambda), W', W'' per unit reference
        volume in units of ``mu``, lambda2 = lambda3 = lambda^-1/2."""
        return _uniaxial_stress(l, lambda i1, i2: self._dw(i1, i2, mu))


@dataclass(frozen=True)
class NeoHookean(_Incompressible):
    """Incompressible neo-Hookean solid, W = mu/2 (I1 - 3), shear modulus ``shear_modulus``
    [Pa]. Plane stress (lambda3 = 1/(lambda1 lambda2)) in the membrane; small-strain
    E = 3 mu, nu = 1/2 in the bending and coupling terms. Its membrane and uniaxial laws are
    written out in closed form."""

    shear_modulus: float = 0.36e6
    name: str = "neo-Hookean (incompressible)"

    def __post_init__(self):
        self._check_shear_modulus()

    def membrane(self, l1, l2, mu=1.0):
        """W and its first and second derivatives in (lambda1, lambda2), per unit reference
        volume, in units of ``mu``."""
        j2 = 1.0 / (l1 * l1 * l2 * l2)
        w = 0.5 * mu * (l1 * l1 + l2 * l2 + j2 - 3.0)
        w1 = mu * (l1 - j2 / l1)
        w2 = mu * (l2 - j2 / l2)
        w11 = mu * (1.0 + 3.0 * j2 / (l1 * l1))
        w22 = mu * (1.0 + 3.0 * j2 / (l2 * l2))
        w12 = mu * 2.0 * j2 / (l1 * l2)
        return w, w1, w2, w11, w12, w22

    def uniaxial(self, l, mu=1.0):
        """Uniaxial stress (the smeared radial ribs): W = mu/2 (l^2 + 2/l - 3)."""
        return (0.5 * mu * (l * l + 2.0 / l - 3.0), mu * (l - 1.0 / (l * l)),
                mu * (1.0 + 2.0 / l ** 3))

    def solid_energy(self, I1, I2, J, bulk_ratio=None, xp=np):
        """3-D strain energy per unit reference volume in units of mu, from the invariants of
        C = F^T F (I1 = tr C, I2 = ((tr C)^2 - tr C^2)/2, J = det F) with the isochoric
        I1~ = J^(-2/3) I1: W = 1/2 (I1~ - 3) + kappa/(2 mu) (ln J)^2, ``bulk_ratio`` = kappa/mu
        (required). ``xp``: numpy or jax.numpy (traceable, twice differentiable)."""
        return 0.5 * (J ** (-2.0 / 3.0) * I1 - 3.0) + _volumetric(J, bulk_ratio, xp)

    def describe(self):
        return {"material": self.name, "shear_modulus": f"{self.shear_modulus:.6g} Pa"}


@dataclass(frozen=True)
class CompressibleNeoHookean:
    """Compressible neo-Hookean solid W = mu/2 (I1 - 3 - 2 ln J) + L/2 (ln J)^2 with
    mu = E/(2(1+nu)), L = E nu/((1+nu)(1-2nu)); plane stress by solving dW/dlambda3 = 0 at every
    point (Newton), the membrane energy being W(lambda1, lambda2, lambda3*(lambda1, lambda2)).
    The smeared radial ribs are Hookean in uniaxial stress (E/2 (l - 1)^2)."""

    youngs_modulus: float = 1.0e6
    poisson_ratio: float = 0.3
    name: str = "neo-Hookean (compressible)"

    def __post_init__(self):
        _coerce(self, "youngs_modulus", "Pa")
        _coerce(self, "poisson_ratio")
        if not self.youngs_modulus > 0:
            raise MetacapError("material: Young's modulus must be positive")
        if not -1.0 < self.poisson_ratio < 0.5:
            raise MetacapError("material: Poisson's ratio must be in (-1, 0.5); use the "
                               "incompressible neo-Hookean for 0.5")

    @property
    def youngs(self):
        return self.youngs_modulus

    @property
    def poisson(self):
        return self.poisson_ratio

    @property
    def scale(self):
        return self.youngs_modulus / (2 * (1 + self.poisson_ratio))

    def _lame(self, mu):
        nu = self.poisson_ratio
        return 2 * mu * nu / (1 - 2 * nu)  # mu in dimensionless units (scale = shear modulus)

    def membrane(self, l1, l2, mu=1.0):
        lam = self._lame(mu)
        l3 = np.ones_like(l1)
        for _ in range(30):  # mu (l3^2 - 1) + lam ln(l1 l2 l3) = 0
            f = mu * (l3 * l3 - 1.0) + lam * np.log(l1 * l2 * l3)
            df = 2 * mu * l3 + lam / l3
            step = f / df
            l3 = l3 - step
            if np.all(np.abs(step) < 1e-15):
                break
        lnj = np.log(l1 * l2 * l3)
        w = 0.5 * mu * (l1 * l1 + l2 * l2 + l3 * l3 - 3.0) - mu * lnj + 0.5 * lam * lnj * lnj
        ls = (l1, l2, l3)
        g = [mu * li - (mu - lam * lnj) / li for li in ls]  # dW/dli
        h = {}
        for a in range(3):
            for b in range(a, 3):
                if a == b:
                    h[a, a] = mu + (mu + lam - lam * lnj) / (ls[a] * ls[a])
                else:
                    h[a, b] = lam / (ls[a] * ls[b])
        # condensation: d2W~ = W_ab - W_a3 W_3b / W_33 (envelope: dW~ = W_a)
        w11 = h[0, 0] - h[0, 2] ** 2 / h[2, 2]
        w22 = h[1, 1] - h[1, 2] ** 2 / h[2, 2]
        w12 = h[0, 1] - h[0, 2] * h[1, 2] / h[2, 2]
        return w, g[0], g[1], w11, w12, w22

    def uniaxial(self, l, mu=1.0):
        e = 2 * mu * (1 + self.poisson_ratio)
        return 0.5 * e * (l - 1.0) ** 2, e * (l - 1.0), e * np.ones_like(l)

    def solid_energy(self, I1, I2, J, bulk_ratio=None, xp=np):
        """3-D strain energy per unit reference volume in units of mu = E/(2(1+nu)), from the
        invariants of C = F^T F (I1 = tr C, J = det F; I2 unused):
        W = 1/2 (I1 - 3 - 2 ln J) + L/(2 mu) (ln J)^2, L/mu = 2 nu/(1 - 2 nu) (``bulk_ratio``
        is ignored: the material's own). ``xp``: numpy or jax.numpy."""
        lnj = xp.log(J)
        return 0.5 * (I1 - 3.0 - 2.0 * lnj) + 0.5 * self._lame(1.0) * lnj * lnj

    def describe(self):
        return {"material": self.name, "youngs_modulus": f"{self.youngs_modulus:.6g} Pa",
                "poisson_ratio": f"{self.poisson_ratio:.6g}"}


@dataclass(frozen=True)
class MooneyRivlin(_Incompressible):
    """Incompressible Mooney-Rivlin solid W = C10 (I1 - 3) + C01 (I2 - 3) [Pa], initial shear
    modulus mu = 2 (C10 + C01) = ``shear_modulus`` [Pa] and ``ratio`` = C01/(C10 + C01) in
    [0, 1) (0: neo-Hookean): C10 = (1 - ratio) mu/2, C01 = ratio mu/2. Plane stress exact in
    the membrane; small-strain E = 3 mu, nu = 1/2 in the bending and coupling terms."""

    shear_modulus: float = 0.36e6
    ratio: float = 0.2
    name: str = "Mooney-Rivlin (incompressible)"

    def __post_init__(self):
        self._check_shear_modulus()
        _coerce(self, "ratio")
        if not 0 <= self.ratio < 1:
            raise MetacapError(f"material: Mooney-Rivlin ratio C01/(C10 + C01) = "
                               f"{self.ratio:.6g}: must be in [0, 1)")

    def _dw(self, i1, i2, mu):
        """W = mu/2 ((1 - ratio)(I1 - 3) + ratio (I2 - 3)) and its I-derivatives, in units of
        ``mu``."""
        c10, c01 = 0.5 * mu * (1.0 - self.ratio), 0.5 * mu * self.ratio
        return c10 * (i1 - 3.0) + c01 * (i2 - 3.0), c10, c01, 0.0, 0.0, 0.0

    def solid_energy(self, I1, I2, J, bulk_ratio=None, xp=np):
        """3-D strain energy per unit reference volume in units of mu, from the invariants of
        C = F^T F (I1 = tr C, I2 = ((tr C)^2 - tr C^2)/2, J = det F) with the isochoric
        I1~ = J^(-2/3) I1, I2~ = J^(-4/3) I2:
        W = (1 - ratio)/2 (I1~ - 3) + ratio/2 (I2~ - 3) + kappa/(2 mu) (ln J)^2,
        ``bulk_ratio`` = kappa/mu (required). ``xp``: numpy or jax.numpy."""
        return (0.5 * (1.0 - self.ratio) * (J ** (-2.0 / 3.0) * I1 - 3.0)
                + 0.5 * self.ratio * (J ** (-4.0 / 3.0) * I2 - 3.0)
                + _volumetric(J, bulk_ratio, xp))

    def describe(self):
        mu = self.shear_modulus
        return {"material": self.name, "shear_modulus": f"{mu:.6g} Pa",
                "ratio": f"{self.ratio:.6g}", "c10": f"{0.5 * mu * (1 - self.ratio):.6g} Pa",
                "c01": f"{0.5 * mu * self.ratio:.6g} Pa"}


@dataclass(frozen=True)
class Gent(_Incompressible):
    """Incompressible Gent solid W = -mu Jm/2 ln(1 - (I1 - 3)/Jm) [Pa], initial shear modulus
    mu = ``shear_modulus`` [Pa], locking parameter Jm = ``jm`` > 0 (dimensionless: the largest
    I1 - 3; Jm -> infinity is neo-Hookean). Default Jm = 30: an assumed value of the usual
    order for elastomers (locking at a uniaxial stretch of 5.7), not a fit of Elite Double 32.
    Plane stress exact in the membrane; small-strain E = 3 mu, nu = 1/2 in the bending and
    coupling terms. Beyond the locking stretch (I1 - 3 >= Jm) membrane() and uniaxial() raise
    FloatingPointError (the continuation then shortens its step)."""

    shear_modulus: float = 0.36e6
    jm: float = 30.0
    name: str = "Gent (incompressible)"

    def __post_init__(self):
        self._check_shear_modulus()
        _coerce(self, "jm")
        if not 0 < self.jm < math.inf:
            raise MetacapError(f"material: Gent jm = {self.jm:.6g}: must be > 0 and finite "
                               "(the neo-Hookean is jm -> infinity)")

    def _dw(self, i1, i2, mu):
        """W = -mu Jm/2 ln x, x = 1 - (I1 - 3)/Jm, W_I1 = mu/(2 x), W_I1I1 = mu/(2 Jm x^2), in
        units of ``mu`` (ln x as log1p: exact for a large Jm)."""
        u = (i1 - 3.0) / self.jm
        x = 1.0 - u
        if np.any(x <= 0):
            raise FloatingPointError("Gent: I1 - 3 >= jm (beyond the locking stretch)")
        return (-0.5 * mu * self.jm * np.log1p(-u), 0.5 * mu / x, 0.0,
                0.5 * mu / (self.jm * x * x), 0.0, 0.0)

    def solid_energy(self, I1, I2, J, bulk_ratio=None, xp=np):
        """3-D strain energy per unit reference volume in units of mu, from the invariants of
        C = F^T F (I1 = tr C, J = det F; I2 unused) with the isochoric I1~ = J^(-2/3) I1:
        W = -Jm/2 ln(1 - (I1~ - 3)/Jm) + kappa/(2 mu) (ln J)^2, ``bulk_ratio`` = kappa/mu
        (required). ``xp``: numpy or jax.numpy; inf at and nan beyond the locking stretch
        (I1~ - 3 >= Jm: no exception, so that it stays traceable)."""
        return (-0.5 * self.jm * xp.log1p(-(J ** (-2.0 / 3.0) * I1 - 3.0) / self.jm)
                + _volumetric(J, bulk_ratio, xp))

    def describe(self):
        return {"material": self.name, "shear_modulus": f"{self.shear_modulus:.6g} Pa",
                "jm": f"{self.jm:.6g}"}


def meridian_volume(r, z, derivatives=False):
    """Chamber-side volume of a meridian polyline (r_i, z_i), i = 0 (pole) .. n (clamped
    edge), in units of the lengths cubed: V = pi/3 sum (z_i+1 - z_i)(r_i^2 + r_i r_i+1
    + r_i+1^2), i.e. minus the volume of revolution under the polyline (exact for the polyline,
    signed, so valid after eversion). With ``derivatives``: also its gradient and sparse
    Hessian in the unknowns [r_0..r_n, z_0..z_n]."""
    n = r.size - 1
    ra, rb, dz = r[:-1], r[1:], np.diff(z)
    S = ra * ra + ra * rb + rb * rb
    c = -np.pi / 3  # chamber volume = minus the volume under the cap
    V = -c * np.sum(dz * S)
    if not derivatives:
        return V, None, None
    g = np.zeros(2 * (n + 1))
    np.add.at(g, np.arange(n), -c * dz * (2 * ra + rb))
    np.add.at(g, np.arange(1, n + 1), -c * dz * (ra + 2 * rb))
    np.add.at(g, n + 1 + np.arange(n), c * S)
    np.add.at(g, n + 2 + np.arange(n), -c * S)
    ia, ib = np.arange(n), np.arange(1, n + 1)
    za, zb = ia + n + 1, ib + n + 1
    blocks = [(ia, ia, -2 * c * dz), (ia, ib, -c * dz), (ib, ia, -c * dz),
              (ib, ib, -2 * c * dz),
              (ia, za, c * (2 * ra + rb)), (ia, zb, -c * (2 * ra + rb)),
              (ib, za, c * (ra + 2 * rb)), (ib, zb, -c * (ra + 2 * rb))]
    rows = np.concatenate([b[0] for b in blocks] + [b[1] for b in blocks[4:]])
    cols = np.concatenate([b[1] for b in blocks] + [b[0] for b in blocks[4:]])
    vals = np.concatenate([b[2] for b in blocks] + [b[2] for b in blocks[4:]])
    H = sp.csr_matrix((vals, (rows, cols)), shape=(2 * (n + 1),) * 2)
    return V, g, H
