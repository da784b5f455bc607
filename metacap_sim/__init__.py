"""metacap-sim: reduced-order simulation of snapping metacaps coupled with gas and actuators.

Importing the package is light: JAX, diffrax and CoolProp load only on the paths that need them.
"""

from ._version import __version__
from .levels.coupling import CouplingResult, couple, couple_sweep
from .result_table import SimulationResult
from .errors import MetacapError, PVLawError, SceneError, SolverError
from .laws.features import LawFeatures, law_features
from .laws.force_law import ForceLaw, get_force_law, load_force_law
from .physics.flow import (CheckValve, CO2Canister, ConstantMassFlow, Orifice, Pump,
                           RegulatedSupply, Tube, iso6358_mass_flow)
from .physics.gas import IdealGas, RealGasIsotherm, make_gas
from .levels.impact import ImpactResult, simulate_impact, threshold_speed
from .network.impact_scene import ImpactScene
from .laws.library import DEFAULT_LAW, get_law, shipped_law_names
from .laws.loaders import load_law, load_path
from .network.description import Edge, Feed, Network, Node
from .solve.results import NetworkResult
from .solve.run import simulate_network
from .laws.pvlaw import PVLaw
from .network.scene import Actuator, Cap, Chamber, Scene
from .network.scene_file import load_scene, scene_from_dict, shipped_scene_names
from .laws.path import FoldingPath
from .levels.path_snap import snap_on_path
from .solve.simulation import simulate, sweep
from .levels.snap import SnapResult, critical_volume, predict_snap
from .apps.valve import Valve, ValveResult, quasistatic_cycle

__all__ = [
    "Actuator", "CO2Canister", "Cap", "Chamber", "CheckValve", "ConstantMassFlow",
    "CouplingResult", "DEFAULT_LAW", "Edge", "Feed", "FoldingPath", "ForceLaw", "IdealGas",
    "ImpactResult", "ImpactScene", "LawFeatures",
    "MetacapError", "Network", "NetworkResult", "Node", "Orifice", "PVLaw",
    "PVLawError", "Pump", "RealGasIsotherm", "RegulatedSupply", "Scene", "SceneError",
    "SimulationResult", "SnapResult", "SolverError", "Tube", "Valve",
    "ValveResult", "couple", "couple_sweep", "critical_volume", "get_force_law", "get_law",
    "iso6358_mass_flow",
    "law_features", "load_force_law", "load_law", "load_path", "load_scene", "make_gas",
    "predict_snap",
    "quasistatic_cycle", "scene_from_dict", "shipped_law_names", "shipped_scene_names", "simulate",
    "simulate_impact", "simulate_network", "snap_on_path", "sweep", "threshold_speed",
]
