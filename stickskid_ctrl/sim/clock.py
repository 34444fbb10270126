"""The sample clock: instants k * dt anchored at t = 0, shared by the simulator's output grid,
the sensor, the observer and the supervisor.

A time t is taken to be on sample k when it is within ``TOLERANCE`` periods
of k * dt, so that the rounding of t / dt (t itself a sum of periods) never
moves an instant to the neighbouring sample.

Examples
--------
>>> 0.3 / 0.1, last_sample(0.3, 0.1), first_sample(0.3, 0.1)
(2.9999999999999996, 3, 3)
>>> k, on = on_grid(np.array([0.0, 0.16, 0.2]), 0.1)
>>> k.tolist(), on.tolist()
([0, 2, 2], [True, False, True])
"""

import math

import numpy as np

__all__ = ["TOLERANCE", "first_sample", "last_sample", "on_grid"]

#: Fraction of a period within which a time counts as a sample instant.
TOLERANCE = 1e-9


def last_sample(t, dt):
    """Index of the last sample instant at or before `t` (s), at the period `dt` (s)."""
    return math.floor(t / dt + TOLERANCE)


def first_sample(t, dt):
    """Index of the first sample instant at or after `t` (s), at the period `dt` (s)."""
    return math.ceil(t / dt - TOLERANCE)


def on_grid(t, dt):
    """Nearest sample index of each time in `t` (s) and whether the time is that instant exactly.

    Returns ``(k, exact)``: int64 and bool arrays shaped like `t`; ``exact``
    is ``t == k * dt`` (the simulator samples ``k * dt`` as that product).
    """
    t = np.asarray(t, dtype=float)
    k = np.rint(t / dt).astype(np.int64)
    return k, t == k * dt
