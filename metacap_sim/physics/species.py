"""Gas species and their ideal mixtures.

A chamber of the network holds a mixture of the species in :data:`SPECIES`, described by the
mass fractions y_i (last axis over SPECIES). Each species is an ideal gas with constant
properties taken at the reference temperature T = 293.15 K (no temperature dependence of
cp, gamma or viscosity). The mixture rules (ideal mixing, mass-fraction weighted):

    R  = sum_i y_i R_i                 [J/(kg K)]
    cp = sum_i y_i cp_i,  cv = cp - R  [J/(kg K)]
    gamma = cp / cv                    [-]

and the viscosity by Wilke's rule with the mole fractions x_i = y_i R_i / R:

    mu = sum_i x_i mu_i / (sum_j x_j Phi_ij)                                      [Pa s]
    Phi_ij = (1 + (mu_i/mu_j)^(1/2) (M_j/M_i)^(1/4))^2 / (8 (1 + M_i/M_j))^(1/2),  M_j/M_i = R_i/R_j

The functions work on floats, NumPy arrays and JAX arrays (inside ``jax.jit`` too).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jax import is_jax_array
from ..inputs import as_choice
from ..units import GAMMA_AIR, R_AIR, R_CO2, T_REF

SPECIES = ("air", "co2")

# gamma of CO2: CoolProp 8.1, ideal-gas part Cp0mass at 293.15 K with R = 188.92 J/(kg K):
# Cp0mass = 838.68 J/(kg K), gamma = Cp0 / (Cp0 - R) = 1.2908.
# Viscosities: CoolProp PropsSI("V", "T", 293.15, "P", 101325, fluid): CarbonDioxide
# 1.4675e-5 Pa s, Air 1.8206e-5 Pa s.
_R = np.array([R_AIR, R_CO2])
_GAMMA = np.array([GAMMA_AIR, 1.2908])
_CP = _GAMMA * _R / (_GAMMA - 1.0)
_MU = np.array([1.8206e-5, 1.4675e-5])
_PHI = ((1.0 + np.sqrt(_MU[:, None] / _MU[None, :]) * (_R[:, None] / _R[None, :]) ** 0.25) ** 2
        / np.sqrt(8.0 * (1.0 + _R[None, :] / _R[:, None])))


class GasProperties(NamedTuple):
    """The gas of one side of a flow device: ``temperature`` [K], ``gas_constant`` R
    [J/(kg K)], ``gamma`` = cp/cv [-], dynamic ``viscosity`` [Pa s]. A NamedTuple, so a JAX
    pytree."""

    temperature: object
    gas_constant: object
    gamma: object
    viscosity: object


def species_arrays():
    """(R [J/(kg K)], gamma [-], cp [J/(kg K)], mu [Pa s]) as NumPy arrays in SPECIES order,
    with cp = gamma R / (gamma - 1)."""
    return _R.copy(), _GAMMA.copy(), _CP.copy(), _MU.copy()


def species_index(name, where="species"):
    """Position of the species ``name`` in :data:`SPECIES` (SceneError naming ``where`` and
    the valid names otherwise)."""
    return SPECIES.index(as_choice(name, SPECIES, where))


def pure(name, temperature=T_REF):
    """GasProperties of the pure species ``name`` at ``temperature`` [K]."""
    i = species_index(name)
    return GasProperties(temperature, float(_R[i]), float(_GAMMA[i]), float(_MU[i]))


def air(temperature=T_REF):
    """GasProperties of air (R = 287.05 J/(kg K), gamma = 1.4) at ``temperature`` [K]."""
    return pure("air", temperature)


def mixture(mass_fractions, temperature=T_REF):
    """GasProperties of the ideal mixture of mass fractions y_i (last axis over SPECIES; they
    should sum to 1) at ``temperature`` [K]: R, cp, gamma and Wilke's viscosity as in the
    module docstring."""
    xp = np
    if is_jax_array(mass_fractions) or is_jax_array(temperature):
        from .._jax import jax_numpy

        xp = jax_numpy()
    y = xp.asarray(mass_fractions)
    r = xp.sum(y * _R, axis=-1)
    cp = xp.sum(y * _CP, axis=-1)
    x = y * _R / r[..., None]
    mu = xp.sum(x * _MU / (x @ _PHI.T), axis=-1)
    return GasProperties(temperature, r, cp / (cp - r), mu)
