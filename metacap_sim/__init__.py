"""metacap-sim: reduced-order simulation of snapping metacaps coupled with gas and actuators.

Importing the package is light: JAX, diffrax and CoolProp load only on the paths that need them.
"""

from .coupling import CouplingResult, couple, couple_sweep
from .errors import MetacapError, PVLawError, SceneError, SolverError
from .features import LawFeatures, law_features
from .flow import Orifice, iso6358_mass_flow
from .gas import IdealGas, RealGasIsotherm, make_gas
from .library import DEFAULT_LAW, get_law, shipped_law_names
from .loaders import load_law
from .pvlaw import PVLaw
from .snap import SnapResult, critical_volume, predict_snap

__all__ = [
    "DEFAULT_LAW", "CouplingResult", "IdealGas", "LawFeatures", "MetacapError", "Orifice",
    "PVLaw", "PVLawError", "RealGasIsotherm", "SceneError", "SnapResult", "SolverError",
    "couple", "couple_sweep", "critical_volume", "get_law", "iso6358_mass_flow", "law_features",
    "load_law", "make_gas", "predict_snap", "shipped_law_names",
]
__version__ = "0.1.0"
