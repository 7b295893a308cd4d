"""Time integration of the coupled train-track system."""

from tbtss_core.dynamics.model3d import Model3D
from tbtss_core.dynamics.protocol import Model
from tbtss_core.dynamics.result import SimulationCancelled, SimulationDiverged, SimulationResult
from tbtss_core.dynamics.simulate import build_model, simulate
from tbtss_core.dynamics.vertical import VerticalModel

__all__ = ["Model", "Model3D", "SimulationCancelled", "SimulationDiverged", "SimulationResult", "VerticalModel",
           "build_model", "simulate"]
