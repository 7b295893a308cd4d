"""Time integration of the coupled train-track system."""

from tbtss_core.dynamics.result import SimulationCancelled, SimulationDiverged, SimulationResult
from tbtss_core.dynamics.simulate import Model, build_model, simulate
from tbtss_core.dynamics.simulate3d import Model3D

__all__ = ["Model", "Model3D", "SimulationCancelled", "SimulationDiverged", "SimulationResult", "build_model",
           "simulate"]
