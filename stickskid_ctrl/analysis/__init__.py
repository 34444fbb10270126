"""Analysis of the plant: the stick phase as python-control systems, stepping, step maps, reachability."""

from .linear import *  # noqa: F401,F403
from .linear import __all__ as _linear_all
from .limits import stick_limit_amplitude, stick_limit_slope
from .reach import Reachability, reachability
from .step_map import StepMap, step_map
from .steps import StepMeasurement, analytic_step_gain, analytic_threshold, hybrid_skid_slope, measure_steps

__all__ = [*_linear_all, "stick_limit_slope", "stick_limit_amplitude", "hybrid_skid_slope", "analytic_step_gain", "analytic_threshold", "Reachability",
           "reachability", "StepMeasurement", "measure_steps", "StepMap", "step_map"]
