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

# the stick phase as a python-control system
from . import linear as _linear  # noqa: E402
from .linear import *  # noqa: E402,F401,F403

__all__ += _linear.__all__

# identification of the layer's coefficients from logged responses
from .dataio import RecordFormatError, ResponseRecord, read_record, write_record  # noqa: E402
from .experiment import Excitation, Experiment, simulate_experiment, with_layer_frequencies  # noqa: E402
from .identify import PiezoIdentification, identify_piezo  # noqa: E402

__all__ += [
    "ResponseRecord",
    "RecordFormatError",
    "read_record",
    "write_record",
    "Excitation",
    "Experiment",
    "simulate_experiment",
    "with_layer_frequencies",
    "identify_piezo",
    "PiezoIdentification",
]

# closed-loop positioning (sensor, observer, supervisor, runs on the hybrid plant)
from .closed_loop import ClosedLoopResult, Reachability, assert_reaches, reachability, run_closed_loop  # noqa: E402
from .controller import FineLoopDesign, PositioningController, design_fine_loop  # noqa: E402
from .observer import AxisObserver  # noqa: E402
from .sensor import PositionSensor  # noqa: E402

__all__ += [
    "PositionSensor",
    "AxisObserver",
    "FineLoopDesign",
    "design_fine_loop",
    "PositioningController",
    "Reachability",
    "reachability",
    "ClosedLoopResult",
    "run_closed_loop",
    "assert_reaches",
]
