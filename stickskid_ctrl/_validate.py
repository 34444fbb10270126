"""Validation at the public boundary: one real-number check for every module."""

import math

import numpy as np

__all__ = ["check_real"]


def check_real(name, value, rule="finite", ok=math.isfinite, unit=None):
    """Return `value` as a float if it is a finite real number with ok(value) true.

    Raises TypeError for a non-number (booleans included) and ValueError,
    naming the argument, its value (with `unit`) and `rule`, otherwise.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"`{name}` must be a real number{f' ({unit})' if unit else ''}, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and ok(value)):
        raise ValueError(f"`{name}` = {value!r}{' ' + unit if unit else ''} breaks the rule: must be {rule}")
    return value
