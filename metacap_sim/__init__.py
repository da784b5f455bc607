"""metacap-sim: reduced-order simulation of snapping metacaps coupled with gas and actuators.

Importing the package is light: JAX, diffrax and CoolProp load only on the paths that need them.
"""

from ._version import __version__
from .coupling import CouplingResult, couple, couple_sweep
from .result_table import SimulationResult
from .errors import MetacapError, PVLawError, SceneError, SolverError
from .features import LawFeatures, law_features
from .force_law import ForceLaw, get_force_law, load_force_law
from .flow import (CheckValve, CO2Canister, ConstantMassFlow, Orifice, Pump, RegulatedSupply, Tube,
                   iso6358_mass_flow)
from .gas import IdealGas, RealGasIsotherm, make_gas
from .impact import ImpactResult, simulate_impact, threshold_speed
from .impact_scene import ImpactScene
from .library import DEFAULT_LAW, get_law, shipped_law_names
from .loaders import load_law, load_path
from .network import Edge, Feed, Network, NetworkResult, Node, simulate_network
from .pvlaw import PVLaw
from .scene import Actuator, Cap, Chamber, Scene
from .network.scene_file import load_scene, scene_from_dict, shipped_scene_names
from .path import FoldingPath
from .path_snap import snap_on_path
from .simulation import simulate, sweep
from .snap import SnapResult, critical_volume, predict_snap
from .valve import MassInflow, SupplyInflow, Valve, ValveResult, quasistatic_cycle

__all__ = [
    "Actuator", "CO2Canister", "Cap", "Chamber", "CheckValve", "ConstantMassFlow",
    "CouplingResult", "DEFAULT_LAW", "Edge", "Feed", "FoldingPath", "ForceLaw", "IdealGas",
    "ImpactResult", "ImpactScene", "LawFeatures",
    "MassInflow", "MetacapError", "Network", "NetworkResult", "Node", "Orifice", "PVLaw",
    "PVLawError", "Pump", "RealGasIsotherm", "RegulatedSupply", "Scene", "SceneError",
    "SimulationResult", "SnapResult", "SolverError", "SupplyInflow", "Tube", "Valve",
    "ValveResult", "couple", "couple_sweep", "critical_volume", "get_force_law", "get_law",
    "iso6358_mass_flow",
    "law_features", "load_force_law", "load_law", "load_path", "load_scene", "make_gas", "predict_snap",
    "quasistatic_cycle", "scene_from_dict", "shipped_law_names", "shipped_scene_names", "simulate",
    "simulate_impact", "simulate_network", "snap_on_path", "sweep", "threshold_speed",
]
