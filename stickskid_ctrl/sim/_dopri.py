"""Dormand-Prince 5(4) stepping of the plant: scipy's RK45 formula, compiled.

Private. The Butcher tableau, error weights and Shampine's dense-output
matrix are read from :class:`scipy.integrate.RK45` (global arrays are frozen
into the compiled code as constants). The drive enters a step as the affine
piece of the segment the step lies in (``u0 + r (t - ts)``: the integrator
never steps over a kink, so the segment is known and nothing is searched),
or, for a Python callable, through :func:`py_drive`.

A callable drive is looked up on a per-thread stack (:data:`DRIVES`), so that
simulations in several threads, or a drive that itself calls ``simulate``,
each find their own drive.
"""

import math
import threading

import numpy as np
from numba import njit, objmode
from scipy.integrate import RK45

from ..model.plant import derivs

_A = np.zeros((7, 7))
_A[:6, :5] = RK45.A
_A[6, :6] = RK45.B
_C = np.append(RK45.C, 1.0)
_E = np.asarray(RK45.E, dtype=float)
_P = np.ascontiguousarray(RK45.P, dtype=float)

#: Per-thread stack of the Python drive callables of the runs in progress.
DRIVES = threading.local()


def _call_drive(t):
    return float(DRIVES.stack[-1](t))


@njit
def py_drive(t):
    """U (V) at t from the callable on top of this thread's drive stack."""
    with objmode(u="float64"):
        u = _call_drive(t)
    return u


@njit(cache=True, inline="always")
def drive_at(t, py, ts, u0, r):
    """U (V) at t: the affine segment ``u0 + r (t - ts)``, or the Python drive when `py`."""
    if py:
        return py_drive(t)
    return u0 + r * (t - ts)


@njit(cache=True, inline="always")
def rhs_row(t, y, phase, p, py, ts, u0, r, K, row):
    """K[row] = f(t, y) in `phase`; returns T (N)."""
    T, _, _ = derivs(y, drive_at(t, py, ts, u0, r), phase, p, K, row)
    return T


@njit(cache=True)
def rk_step(t, y, h, phase, p, py, ts, u0, r, K, ynew, ys):
    """One DOPRI5 step of size h from (t, y), K[0] = f(t, y) set: fills K[1:7] and ynew; returns T at t + h."""
    n = y.shape[0]
    for s in range(1, 6):
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += _A[s, j] * K[j, i]
            ys[i] = y[i] + h * acc
        rhs_row(t + _C[s] * h, ys, phase, p, py, ts, u0, r, K, s)
    for i in range(n):
        acc = 0.0
        for j in range(6):
            acc += _A[6, j] * K[j, i]
        ynew[i] = y[i] + h * acc
    return rhs_row(t + h, ynew, phase, p, py, ts, u0, r, K, 6)


@njit(cache=True)
def error_ratio(y, ynew, K, h, rtol, atol):
    """Largest |local error| / (atol + rtol |y|) over the states; inf when the step is not finite."""
    err = 0.0
    for i in range(y.shape[0]):
        acc = 0.0
        for j in range(7):
            acc += _E[j] * K[j, i]
        e = abs(h * acc) / (atol[i] + rtol * max(abs(y[i]), abs(ynew[i])))
        if not (e <= err and math.isfinite(ynew[i])):
            err = e if math.isfinite(e) and math.isfinite(ynew[i]) else math.inf
    return err


@njit(cache=True, inline="always")
def dense_weights(theta, q):
    """The dense-output weights q[j](theta) of the step's stages (Shampine's quartic)."""
    for j in range(7):
        q[j] = theta * (_P[j, 0] + theta * (_P[j, 1] + theta * (_P[j, 2] + theta * _P[j, 3])))


@njit(cache=True)
def dense_state(theta, y, K, h, q, out):
    """out = the step's interpolant at t + theta h (all states)."""
    dense_weights(theta, q)
    for i in range(y.shape[0]):
        acc = 0.0
        for j in range(7):
            acc += K[j, i] * q[j]
        out[i] = y[i] + h * acc


@njit(cache=True)
def dense_component(theta, y, K, h, i, q):
    """State i of the step's interpolant at t + theta h."""
    dense_weights(theta, q)
    acc = 0.0
    for j in range(7):
        acc += K[j, i] * q[j]
    return y[i] + h * acc
