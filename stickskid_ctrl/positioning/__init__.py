"""Closed-loop positioning: sensor, observer, fine-loop design, supervisor, runs on the hybrid plant."""

from .closed_loop import ClosedLoopResult, assert_reaches, run_closed_loop
from .controller import FineLoopDesign, PositioningController, SupervisorState, design_fine_loop
from .observer import AxisObserver
from .sensor import PositionSensor

__all__ = ["PositionSensor", "AxisObserver", "FineLoopDesign", "design_fine_loop", "PositioningController",
           "SupervisorState",            "ClosedLoopResult", "run_closed_loop", "assert_reaches"]
