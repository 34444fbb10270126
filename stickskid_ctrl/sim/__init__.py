"""Simulation of the hybrid plant: drives, the compiled integrator, results."""

from .drive import PiecewiseLinear, Sawtooth, as_drive
from .simulate import PlantState, SimulationResult, concatenate, simulate, simulate_pieces

__all__ = ["Sawtooth", "PiecewiseLinear", "as_drive", "simulate", "SimulationResult", "PlantState", "concatenate",
           "simulate_pieces"]
