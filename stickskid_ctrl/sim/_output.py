"""Output of the compiled integrator: the sample grid, the samples, the event buffers.

Private. Samples are written into one (8, n) float array, a row per
quantity (:data:`ROWS`), so that the result's columns are views, not copies,
and the phase into an int array. Event buffers start small and double when
full (up to the run's limit).
"""

import numpy as np
from numba import njit

from ..model.plant import NSTATE, derivs, position
from .clock import TOLERANCE

#: Rows of the sample array: the states in STATE_NAMES order, then U, T, position.
ROWS = ("phi", "phi_dot", "dx_C", "dx_C_dot", "a", "U", "T", "position")
ROW_U, ROW_T, ROW_POS = NSTATE, NSTATE + 1, NSTATE + 2
NROWS = len(ROWS)


@njit(cache=True, inline="always", error_model="numpy")
def store(io, y, U, phase, offset, p, cols, phases, dtmp):
    """Sample io: the state y (algebraic components replaced by their values), U, T, position, phase."""
    T, dx, dxd = derivs(y, U, phase, p, dtmp, 0)
    for i in range(NSTATE):
        cols[i, io] = y[i]
    cols[2, io] = dx
    cols[3, io] = dxd
    cols[ROW_U, io] = U
    cols[ROW_T, io] = T
    cols[ROW_POS, io] = position(offset, y[0], dx, phase, p)
    phases[io] = phase


@njit(cache=True, error_model="numpy")
def sample_grid(t0, t_end, sample_time, origin, period):
    """Sorted output times and period boundaries of a run over [t0, t_end] (s).

    The grid k * sample_time (anchored at t = 0, the instants of
    :mod:`stickskid_ctrl.sim.clock`; none when sample_time is not finite), the drive's period boundaries origin + j * period, j >= 0
    (none when period is not finite), and both ends, merged without
    duplicates. Returns (times, boundaries).
    """
    if np.isfinite(period):
        j0 = max(np.ceil((t0 - origin) / period - 1e-9), 0.0)
        j1 = np.floor((t_end - origin) / period + 1e-9)
        nb = max(int(j1 - j0) + 1, 0)
    else:
        j0 = 0.0
        nb = 0
    bounds = np.empty(nb)
    m = 0
    for j in range(nb):
        b = origin + (j0 + j) * period
        if t0 - 1e-15 <= b <= t_end + 1e-15:
            bounds[m] = min(max(b, t0), t_end)
            m += 1
    bounds = bounds[:m]
    if np.isfinite(sample_time):
        k0 = np.ceil(t0 / sample_time - TOLERANCE)  # clock.first_sample
        ng = max(int(np.floor(t_end / sample_time + TOLERANCE) - k0) + 1, 0)  # clock.last_sample
    else:
        k0 = 0.0
        ng = 0
    out = np.empty(ng + m + 2)
    ib = 0
    ig = 0
    # merge t0, the grid, the boundaries and t_end, all sorted
    out[0] = t0
    last = t0
    n = 1
    while ig < ng or ib < m:
        g = (k0 + ig) * sample_time if ig < ng else np.inf
        b = bounds[ib] if ib < m else np.inf
        if g <= b:
            v = g
            ig += 1
        else:
            v = b
            ib += 1
        if v > last and v <= t_end:
            out[n] = v
            n += 1
            last = v
    if last < t_end:
        out[n] = t_end
        n += 1
    return out[:n], bounds


@njit(cache=True, error_model="numpy")
def grow(ev_f, ev_k, cap):
    """The event buffers copied into ones of capacity cap."""
    f = np.empty((ev_f.shape[0], cap))
    k = np.empty(cap, dtype=np.int64)
    n = ev_k.shape[0]
    f[:, :n] = ev_f
    k[:n] = ev_k
    return f, k
