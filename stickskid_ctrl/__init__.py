"""stickskid-ctrl: control design for piezoelectric stick-slip micropositioners.

The 2-DoF stick-skid microsystem of Rakotondrabe, Haddab and Lutz (ICRA 2005),
as cleaned up in MODEL.md: hybrid plant simulation, identification of the
layer's coefficients, stick-phase linearisation and closed-loop positioning.
"""

from .drive import PiecewiseLinear, Sawtooth, as_drive
from .params import MODES, Parameters
from .plant import SKID, STATE_NAMES, STATE_UNITS, STICK
from .simulate import PlantState, SimulationResult, concatenate, simulate

__all__ = [
    "Parameters",
    "MODES",
    "Sawtooth",
    "PiecewiseLinear",
    "as_drive",
    "simulate",
    "SimulationResult",
    "PlantState",
    "concatenate",
    "STATE_NAMES",
    "STATE_UNITS",
    "STICK",
    "SKID",
]

__version__ = "0.1.0"
