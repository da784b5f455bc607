"""Features of a tabulated law: peaks, valleys, zeros, class, everted state and energies.

All features are computed exactly on the piecewise-cubic interpolant (roots of cubic and
quadratic pieces), never on a sampled copy of it. They are written below for a P-V law; a
force-deflection law F(delta) (:mod:`metacap_sim.laws.force_law`: delta [m], F [N]) has the same
features, with two differences set by its :class:`~metacap_sim.laws.pvlaw.LawKind`: its energy
barrier is the forward one, E_b = E(z_down) (the work that pushes the cap from the undeformed
state to where the force returns to zero after the peak, beyond which it snaps by itself), and
it reports its initial stiffness F'(0) [N/m].

Definitions (volumes dV [m^3], gauge pressures P [Pa], energies [J], E(dV) = int_0^dV P):
- peak: local maximum of P; valley: local minimum of P.
- class: ``monotone`` (no peak nor valley), ``irregular`` (valleys but no peak: the pressure
  falls from the undeformed state, which no cap law does; check the table's first rows),
  ``bistable`` (P returns to zero after the first peak: an
  everted equilibrium exists), ``monostable`` (a peak and a valley with P > 0 after it),
  ``softening`` (a peak but no valley inside the table: where the cap lands is unknown).
- everted state: the first upward zero of P after the first downward zero past the peak.
- energy barrier E_b = E(z_down) - E(z_everted): the energy needed to leave the everted state
  back toward the undeformed one; stored energy E_r = E(z_everted), released when the everted
  state returns to the undeformed one.
- loop energy of a pressure-controlled cycle: inflate along the law to the peak, jump at the
  peak pressure to the later branch, deflate to the valley, jump back at the valley pressure;
  the enclosed area, dissipated per cycle, is
      W = [E(dV_pk) - E(dV_b) + P_pk (dV_j - dV_pk)] - [E(dV_j) - E(dV_v) + P_v (dV_v - dV_b)]
  with dV_j the landing of the forward jump (P = P_pk beyond the valley) and dV_b that of the
  backward jump (P = P_v before the peak).
"""

from __future__ import annotations

from dataclasses import dataclass

from . import ppoly


@dataclass(frozen=True)
class Point:
    """A point on a law: abscissa ``x`` and ordinate ``y`` in SI (for a P-V law the volume
    change ``dv`` [m^3] and the gauge pressure ``p`` [Pa]; for a force law the deflection
    [m] and the force [N])."""

    x: float
    y: float

    @property
    def dv(self):
        """The volume change of a P-V law's point [m^3]."""
        return self.x

    @property
    def p(self):
        """The gauge pressure of a P-V law's point [Pa]."""
        return self.y

    def to_dict(self, keys=("dv_m3", "p_pa")):
        return {keys[0]: self.x, keys[1]: self.y}


@dataclass(frozen=True)
class LawFeatures:
    """What a law is: see the module docstring for the definitions."""

    law: str
    law_class: str
    peaks: tuple
    valleys: tuple
    zeros: tuple
    everted_dv: float | None
    energy_barrier: float | None
    stored_energy: float | None
    loop_energy: float | None
    range: tuple
    interpolation: str = "cubic"
    noise: float | None = 0.0  # [Pa]; None: too few rows to estimate (the interpolant is exact)
    initial_stiffness: float = 0.0  # y'(0) [SI]
    kind: object = None  # the law's LawKind (JSON keys, barrier); set by law_features

    def to_dict(self):
        """The JSON contract of ``metacap-sim characterize --json`` (SI units); the keys of
        a force law are its kind's (``delta_m``, ``f_n``, ``zeros_m``, ...)."""
        pt, ft, zeros, everted, span, noise = self.kind.keys
        out = {
            "law": self.law,
            "class": self.law_class,
            "peaks": [p.to_dict((pt, ft)) for p in self.peaks],
            "valleys": [p.to_dict((pt, ft)) for p in self.valleys],
            zeros: list(self.zeros),
            everted: self.everted_dv,
            "energy_barrier_j": self.energy_barrier,
            "stored_energy_j": self.stored_energy,
            "loop_energy_j": self.loop_energy,
            span: list(self.range),
            "interpolation": self.interpolation,
            noise: self.noise,
        }
        if self.kind.stiffness_key:
            out[self.kind.stiffness_key] = self.initial_stiffness
        return out


def level_crossings(law, level=0.0, derivative=False, turns=None):
    """Volumes where P (or dP/dV) crosses ``level`` with a sign change, and their directions.

    Returns (volumes [m^3], directions +1 upward / -1 downward), sorted, interior points only.
    ``turns``: the law's :func:`ppoly.turns`, when known (levels of P only).
    """
    coeffs = ppoly.derivative(law.coeffs) if derivative else law.coeffs
    return ppoly.crossings(law.breaks, coeffs, level, turns=None if derivative else turns)


def law_features(law) -> LawFeatures:
    """Compute the :class:`LawFeatures` of ``law``."""
    extrema = ppoly.turns(law.breaks, law.coeffs)
    turns, direction = extrema[0], extrema[1]
    peaks = tuple(Point(float(v), float(law.value(v))) for v in turns[direction < 0])
    valleys = tuple(Point(float(v), float(law.value(v))) for v in turns[direction > 0])
    zeros, zdir = level_crossings(law, 0.0, turns=extrema)
    everted = barrier = stored = None
    if not peaks:
        law_class = "irregular" if valleys else "monotone"
    else:
        pk = peaks[0]
        down = zeros[(zeros > pk.dv) & (zdir < 0)]
        if down.size:
            law_class = "bistable"
            up = zeros[(zeros > down[0]) & (zdir > 0)]
            if up.size:
                everted = float(up[0])
                stored = float(law.energy(everted))
                barrier = float(law.energy(down[0]) - stored)
            if law.KIND.barrier == "forward":
                barrier = float(law.energy(down[0]))
        else:
            law_class = "monostable" if any(v.dv > pk.dv for v in valleys) else "softening"
    return LawFeatures(
        law=law.name, law_class=law_class, peaks=peaks, valleys=valleys,
        zeros=tuple(float(z) for z in zeros), everted_dv=everted, energy_barrier=barrier,
        stored_energy=stored, loop_energy=_loop_energy(law, peaks, valleys, extrema),
        range=(float(law.breaks[0]), float(law.breaks[-1])),
        interpolation=law.interpolation, noise=law.noise,
        initial_stiffness=float(law.slope(law.breaks[0])), kind=law.KIND)


def _loop_energy(law, peaks, valleys, extrema):
    """Energy dissipated in one pressure-controlled cycle [J], or None if it has no loop."""
    if not peaks:
        return None
    pk = peaks[0]
    later = [v for v in valleys if v.dv > pk.dv]
    if not later:
        return None
    va = later[0]
    up, _ = level_crossings(law, pk.p, turns=extrema)
    jump_to = up[up > va.dv]
    back, _ = level_crossings(law, va.p, turns=extrema)
    jump_back = back[back < pk.dv]
    if not jump_to.size or not jump_back.size:
        return None  # a jump would leave the table (e.g. a valley below zero pressure)
    dv_j, dv_b = float(jump_to[0]), float(jump_back[-1])
    work_in = law.energy(pk.dv) - law.energy(dv_b) + pk.p * (dv_j - pk.dv)
    work_out = law.energy(dv_j) - law.energy(va.dv) + va.p * (va.dv - dv_b)
    return float(work_in - work_out)
