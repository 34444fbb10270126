"""Dormand-Prince 5(4) stepping of the plant: scipy's RK45 formula, compiled.

Private. The Butcher tableau, error weights and Shampine's dense-output
matrix are read from :class:`scipy.integrate.RK45` (global arrays are frozen
into the compiled code as constants). The drive enters a step as the affine
piece of the segment the step lies in (``u0 + r (t - ts)``: the integrator
never steps over a kink, so the segment is known and nothing is searched),
or, for a Python callable, through :func:`py_drive`. A step reads the
voltages of its stages from an array filled before it (:func:`stage_voltages`,
one Python call per step for a callable drive), so that the stepping itself
has no object-mode call in it (that alone costs it a third of its speed).

A callable drive is looked up on a per-thread stack (:data:`DRIVES`), so that
simulations in several threads, or a drive that itself calls ``simulate``,
each find their own drive.

The small helpers called once per step, sample or root-search point are
inlined (``inline="always"``): a compiled call with array arguments counts
each array's reference up and down, atomically, which costs more than the
helper's arithmetic. :func:`rk_step` itself stays a call (inlining its two
phases' six stages into every caller doubles the compile time).
"""

import math
import threading

import numpy as np
from numba import njit, objmode
from scipy.integrate import RK45

from ..model.plant import SKID, STICK, derivs

_A = np.zeros((7, 7))
_A[:6, :5] = RK45.A
_A[6, :6] = RK45.B
_C = np.append(RK45.C, 1.0)
_E = np.asarray(RK45.E, dtype=float)
_P = np.ascontiguousarray(RK45.P, dtype=float)

_STICK, _SKID = int(STICK), int(SKID)  # plain integers inside the kernels

#: Per-thread stack of the Python drive callables of the runs in progress.
DRIVES = threading.local()


def _call_drive(t):
    return float(DRIVES.stack[-1](t))


def _call_drive_stages(t, h):
    u = DRIVES.stack[-1]
    return np.array([float(u(t + c * h)) for c in _C[1:]])


@njit
def py_drive(t):
    """U (V) at t from the callable on top of this thread's drive stack."""
    with objmode(u="float64"):
        u = _call_drive(t)
    return u


@njit(cache=True, inline="always", error_model="numpy")
def drive_at(t, py, ts, u0, r):
    """U (V) at t: the affine segment ``u0 + r (t - ts)``, or the Python drive when `py`."""
    if py:
        return py_drive(t)
    return u0 + r * (t - ts)


@njit(cache=True, error_model="numpy")
def _py_stage_voltages(t, h, Us):
    with objmode(v="float64[:]"):
        v = _call_drive_stages(t, h)
    for s in range(1, 7):
        Us[s] = v[s - 1]


@njit(cache=True, inline="always", error_model="numpy")
def slope(kt, ku, k):
    """The drive's slope (V/s) on segment k, from knot k to knot k + 1 (0 on an empty one)."""
    dt = kt[k + 1] - kt[k]
    return (ku[k + 1] - ku[k]) / dt if dt > 0 else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def segment(kt, ku, k, t):
    """Index of the drive segment holding t (from k on), its start, start voltage and slope."""
    nk = kt.shape[0]
    while k < nk - 2 and kt[k + 1] <= t:
        k += 1
    return k, kt[k], ku[k], slope(kt, ku, k)


@njit(cache=True, inline="always", error_model="numpy")
def stage_voltages(t, h, py, ts, u0, r, Us):
    """Us[s] = U (V) at the stage time t + C[s] h of a step, s = 1..6."""
    if py:
        _py_stage_voltages(t, h, Us)
    else:
        for s in range(1, 7):
            Us[s] = u0 + r * (t + _C[s] * h - ts)


@njit(cache=True, inline="always", error_model="numpy")
def rhs_row(t, y, phase, p, py, ts, u0, r, K, row):
    """K[row] = f(t, y) in `phase`; returns T (N)."""
    T, _, _ = derivs(y, drive_at(t, py, ts, u0, r), phase, p, K, row)
    return T


@njit(cache=True, error_model="numpy")
def initial_step(t, y, phase, p, py, ts, u0, r, rtol, atol, K, ys):
    """A first step (s) from (t, y), K[0] = f(t, y): Hairer, Norsett and Wanner's rule, as scipy's RK45 starts.

    h0 = 0.01 |y| / |f| and h1 = (0.01 / max(|f|, |f'|))^(1/5) in the error-scaled RMS norm (the
    rate's change |f'| from an Euler step of h0), the step min(100 h0, h1). A skid starts from it,
    so that its steps are those of its onset's state alone (not of the step the last skid ended on).
    Uses K[1] and ys as scratch.
    """
    n = y.shape[0]
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol[i] + rtol * abs(y[i])
        d0 += (y[i] / sc) ** 2
        d1 += (K[0, i] / sc) ** 2
    d0 = math.sqrt(d0 / n)
    d1 = math.sqrt(d1 / n)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    for i in range(n):
        ys[i] = y[i] + h0 * K[0, i]
    rhs_row(t + h0, ys, phase, p, py, ts, u0, r, K, 1)
    d2 = 0.0
    for i in range(n):
        d2 += ((K[1, i] - K[0, i]) / (atol[i] + rtol * abs(y[i]))) ** 2
    d2 = math.sqrt(d2 / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, 1e-3 * h0)
    else:
        h1 = (0.01 / max(d1, d2)) ** 0.2
    return min(100.0 * h0, h1)


# The tableau's entries as scalars, so that each stage is one fused expression (the zero
# entries of row 7, b2 = 0, drop out) instead of a loop over a row.
(_A10,), (_A20, _A21), (_A30, _A31, _A32), (_A40, _A41, _A42, _A43), (_A50, _A51, _A52, _A53, _A54) = (
    tuple(float(v) for v in _A[s, :s]) for s in range(1, 6))
_B0, _B1, _B2, _B3, _B4, _B5 = (float(v) for v in _A[6, :6])
_C1, _C2, _C3, _C4 = (float(v) for v in _C[1:5])
assert _B1 == 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _rk_step(y, h, phase, p, Us, K, ynew, ys):
    # inlined with a constant `phase` below, so that the phase tests of each stage's
    # right-hand side fold away
    n = y.shape[0]
    for i in range(n):
        ys[i] = y[i] + h * (_A10 * K[0, i])
    derivs(ys, Us[1], phase, p, K, 1)
    for i in range(n):
        ys[i] = y[i] + h * (_A20 * K[0, i] + _A21 * K[1, i])
    derivs(ys, Us[2], phase, p, K, 2)
    for i in range(n):
        ys[i] = y[i] + h * (_A30 * K[0, i] + _A31 * K[1, i] + _A32 * K[2, i])
    derivs(ys, Us[3], phase, p, K, 3)
    for i in range(n):
        ys[i] = y[i] + h * (_A40 * K[0, i] + _A41 * K[1, i] + _A42 * K[2, i] + _A43 * K[3, i])
    derivs(ys, Us[4], phase, p, K, 4)
    for i in range(n):
        ys[i] = y[i] + h * (_A50 * K[0, i] + _A51 * K[1, i] + _A52 * K[2, i] + _A53 * K[3, i] + _A54 * K[4, i])
    derivs(ys, Us[5], phase, p, K, 5)
    for i in range(n):
        ynew[i] = y[i] + h * (_B0 * K[0, i] + _B2 * K[2, i] + _B3 * K[3, i] + _B4 * K[4, i] + _B5 * K[5, i])
    T, _, _ = derivs(ynew, Us[6], phase, p, K, 6)
    return T


@njit(cache=True, error_model="numpy")
def rk_step(y, h, phase, p, Us, K, ynew, ys):
    """One DOPRI5 step of size h from y, K[0] = f(t, y) set and the stage voltages in Us (see
    :func:`stage_voltages`): fills K[1:7] and ynew; returns T at the end of the step."""
    if phase == _SKID:
        return _rk_step(y, h, _SKID, p, Us, K, ynew, ys)
    return _rk_step(y, h, _STICK, p, Us, K, ynew, ys)


@njit(cache=True, inline="always", error_model="numpy")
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


@njit(cache=True, inline="always", error_model="numpy")
def dense_weights(theta, q):
    """The dense-output weights q[j](theta) of the step's stages (Shampine's quartic)."""
    for j in range(7):
        q[j] = theta * (_P[j, 0] + theta * (_P[j, 1] + theta * (_P[j, 2] + theta * _P[j, 3])))


@njit(cache=True, inline="always", error_model="numpy")
def dense_state(theta, y, K, h, q, out):
    """out = the step's interpolant at t + theta h (all states)."""
    dense_weights(theta, q)
    for i in range(y.shape[0]):
        acc = 0.0
        for j in range(7):
            acc += K[j, i] * q[j]
        out[i] = y[i] + h * acc


@njit(cache=True, inline="always", error_model="numpy")
def dense_coefficients(y, K, h, i):
    """State i of the step's interpolant as a polynomial in theta: (c0, c1, c2, c3, c4) with
    y_i(t + theta h) = c0 + theta (c1 + theta (c2 + theta (c3 + theta c4))), so that a root
    search evaluates four products instead of the seven stages' weights."""
    c1 = c2 = c3 = c4 = 0.0
    for j in range(7):
        c1 += K[j, i] * _P[j, 0]
        c2 += K[j, i] * _P[j, 1]
        c3 += K[j, i] * _P[j, 2]
        c4 += K[j, i] * _P[j, 3]
    return y[i], h * c1, h * c2, h * c3, h * c4
