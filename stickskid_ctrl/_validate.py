"""Validation at the public boundary: one real-number check for every module.

One call shape everywhere, ``check_real(name, value, rule, *, unit=None)``
(and ``check_int(name, value, rule)`` for counts),
where the rule is written once, as the text the message shows:

* ``"finite"`` (the default), ``"positive"``, ``"non-negative"``;
* an interval ``"in (0, 1]"``, ``"in [0, 1)"`` ... (bounds are numbers; a
  reason may follow the closing bracket: ``"in (0, 5e4] (a fifth of Nyquist)"``).

A rule no text can say (it depends on another argument) comes with its
predicate, ``ok=``.

Examples
--------
>>> check_real("dt", 1e-6, "positive", unit="s")
1e-06
>>> check_real("margin", 1.0, "in [0, 1)")
Traceback (most recent call last):
...
ValueError: `margin` = 1.0 breaks the rule: must be in [0, 1)
"""

import math
import re

import numpy as np

__all__ = ["check_int", "check_real"]

_NAMED = {
    "finite": lambda v: True,
    "positive": lambda v: v > 0,
    "non-negative": lambda v: v >= 0,
}
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf"
_INTERVAL = re.compile(rf"in ([\[(])\s*({_NUMBER})\s*,\s*({_NUMBER})\s*([\])])")


def _predicate(rule):
    """The test that the text `rule` states (see the module's docstring)."""
    key = rule.removesuffix(" and finite")
    if key in _NAMED:
        return _NAMED[key]
    m = _INTERVAL.match(rule)
    if m is None:
        raise ValueError(f"rule {rule!r} is not one check_real can read; pass `ok`")  # a programming error
    lo_open, hi_open = m.group(1) == "(", m.group(4) == ")"
    lo, hi = float(m.group(2)), float(m.group(3))
    return lambda v: (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)


def check_real(name, value, rule="finite", ok=None, *, unit=None):
    """Return `value` as a float if it is a finite real number obeying `rule`.

    Parameters
    ----------
    name : str
        The argument's name, as the message shows it.
    value : object
        What the caller passed.
    rule : str
        The rule as the message states it (see the module's docstring).
    ok : callable, optional
        Predicate of `rule` when the text alone cannot say it.
    unit : str, optional
        Unit of `value`, shown in the message.

    Returns
    -------
    float

    Raises
    ------
    TypeError
        For a non-number (booleans included).
    ValueError
        Naming the argument, its value (with `unit`) and `rule` otherwise.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"`{name}` must be a real number{f' ({unit})' if unit else ''}, got {value!r}")
    test = _predicate(rule) if ok is None else ok
    value = float(value)
    if not (math.isfinite(value) and test(value)):
        raise ValueError(f"`{name}` = {value!r}{' ' + unit if unit else ''} breaks the rule: must be {rule}")
    return value


def check_int(name, value, rule="positive", ok=None):
    """Return `value` as an int if it is an integer (not a bool) obeying `rule` (as for :func:`check_real`).

    Parameters
    ----------
    name : str
        The argument's name, as the message shows it.
    value : object
        What the caller passed.
    rule : str
        The rule as the message states it (see the module's docstring).
    ok : callable, optional
        Predicate of `rule` when the text alone cannot say it.

    Returns
    -------
    int

    Raises
    ------
    TypeError
        For a non-integer (booleans and floats included).
    ValueError
        Naming the argument, its value and `rule` otherwise.

    Examples
    --------
    >>> check_int("max_nfev", 0)
    Traceback (most recent call last):
    ...
    ValueError: `max_nfev` = 0 breaks the rule: must be positive
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"`{name}` must be an integer, got {value!r}")
    value = int(value)
    if not (_predicate(rule) if ok is None else ok)(value):
        raise ValueError(f"`{name}` = {value!r} breaks the rule: must be {rule}")
    return value
