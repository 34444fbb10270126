"""Phase events of the hybrid plant: the switching functions, their roots, the switching rules.

Private. A phase goes on while its switching function g is positive
(docs/model.md §8): in stick g = mu_s N - |T|, in skid g = s_ref phi_dot
(V_I = rs phi_dot has crossed zero once it is <= 0). Roots are bracketed and
found by the Illinois method (:func:`illinois_point`, :func:`illinois_update`,
written once and used by the Runge-Kutta and the exact stick paths). In a
Runge-Kutta step the root is located on the step's dense output, then the
state at the root is computed by a fresh step of that length (so it is as
accurate as a step); in stick the fresh step is polished by secant steps
until |T| = mu_s N to 1e-12 relative.
"""

import math

from numba import njit

from ..model.plant import PACK_INDEX, SKID, STICK, SwitchKind, skid_bristle
from ._dopri import dense_coefficients, dense_state, rhs_row, rk_step, stage_voltages

_PGAIN = PACK_INDEX["P_gain"]
# plain integers inside the kernels: the phases and the event kinds (plant.SwitchKind)
_STICK, _SKID = int(STICK), int(SKID)
ONSET, RESTICK, REVERSAL = (int(k) for k in (SwitchKind.STICK_TO_SKID, SwitchKind.SKID_TO_STICK,
                                              SwitchKind.REVERSAL))


@njit(cache=True, inline="always", error_model="numpy")
def illinois_point(lo, glo, hi, ghi):
    """Next point of the Illinois method in the bracket [lo, hi] (g(lo) > 0 >= g(hi))."""
    th = (lo * ghi - hi * glo) / (ghi - glo)
    if not (lo < th < hi):
        th = 0.5 * (lo + hi)
    return th


@njit(cache=True, inline="always", error_model="numpy")
def illinois_update(lo, glo, hi, ghi, side, th, g):
    """The bracket after g(th) = g; halves the kept end's value on a repeated side (Illinois)."""
    if g <= 0.0:
        if side == -1:
            glo *= 0.5
        return lo, glo, th, g, -1
    if side == 1:
        ghi *= 0.5
    return th, g, hi, ghi, 1


@njit(cache=True, inline="always", error_model="numpy")
def event_value(phase, T, phi_dot, s_ref, muN):
    """g: > 0 while the phase goes on, <= 0 once its switching condition is met."""
    if phase == _STICK:
        return muN - abs(T)
    return s_ref * phi_dot


@njit(cache=True, error_model="numpy")
def locate_in_step(t, y, h, K, g0, g1, phase, p, py, ts, u0, r, s_ref, muN, q, yint, dtmp):
    """Fraction theta in (0, 1] of the step where g crosses zero, on the step's dense output.

    g0 = g(t) (clamped to > 0), g1 = g(t + h) <= 0. Returns the bracket's right end
    (g <= 0 there on the interpolant) once the bracket is 1e-15 s wide.
    """
    c0, c1, c2, c3, c4 = dense_coefficients(y, K, h, 1)  # phi_dot on the interpolant: g in skid
    lo, glo, hi, ghi, side = 0.0, max(g0, 1e-300), 1.0, g1, 0
    for _ in range(100):
        if (hi - lo) * h <= 1e-15 + 4e-16 * abs(t):
            break
        th = illinois_point(lo, glo, hi, ghi)
        if phase == _STICK:
            dense_state(th, y, K, h, q, yint)
            g = muN - abs(rhs_row(t + th * h, yint, _STICK, p, py, ts, u0, r, dtmp, 0))
        else:
            g = s_ref * (c0 + th * (c1 + th * (c2 + th * (c3 + th * c4))))
        lo, glo, hi, ghi, side = illinois_update(lo, glo, hi, ghi, side, th, g)
    return hi


@njit(cache=True, error_model="numpy")
def step_to_root(t, y, h, theta, g0, K, Kt, ynew, ys, Us, phase, p, py, ts, u0, r, muN):
    """Fresh step from (t, y) to the root at t + theta h; returns (theta, T there, fresh steps taken).

    In stick the step is repeated with secant corrections of theta until
    |T| = mu_s N to 1e-12 relative (at most 4 more steps), so that the skid
    starts with exactly the static friction force; in skid the first step
    stands (g = s_ref phi_dot is then zero to the interpolant's accuracy).
    """
    n = y.shape[0]
    th_prev = 0.0  # secant through g(t) = g0 first
    g_prev = g0
    nsteps = 0
    T = 0.0
    for it in range(5):
        for i in range(n):
            Kt[0, i] = K[0, i]
        stage_voltages(t, theta * h, py, ts, u0, r, Us)
        T = rk_step(y, theta * h, phase, p, Us, Kt, ynew, ys)
        nsteps += 1
        if phase != _STICK:
            break
        g = muN - abs(T)
        if abs(g) <= 1e-12 * muN or it == 4:
            break
        if g == g_prev:
            break
        th_new = theta - g * (theta - th_prev) / (g - g_prev)
        if not 0.0 < th_new <= 1.0:
            break
        th_prev, g_prev, theta = theta, g, th_new
    return theta, T, nsteps


@njit(cache=True, error_model="numpy")
def apply_switch(t, y, T_end, phase, offset, p, py, ts, u0, r, muN, K, dtmp):
    """The switching rules of docs/model.md §8 at an event at (t, y).

    Returns (kind, phase, offset, s_ref, T after, f-evals); K[0] is set to
    the derivative in the new phase.
    """
    nfev = 1
    if phase == _STICK:
        y[4] = skid_bristle(T_end, y[1], p)
        offset = offset + p[_PGAIN] * y[0]  # C freezes where it is
        phase = _SKID
        kind = ONSET
    else:
        Td = rhs_row(t, y, _STICK, p, py, ts, u0, r, dtmp, 0)
        nfev += 1
        if abs(Td) < muN:
            offset = offset - p[_PGAIN] * y[0]
            phase = _STICK
            kind = RESTICK
        else:
            kind = REVERSAL
    T_after = rhs_row(t, y, phase, p, py, ts, u0, r, K, 0)
    s_ref = 0.0
    if phase == _SKID:
        s_ref = _sign(y[1]) if kind == ONSET else 0.0
        if s_ref == 0.0:
            s_ref = _sign(K[0, 1])
    return kind, phase, offset, s_ref, T_after, nfev


@njit(cache=True, inline="always", error_model="numpy")
def _sign(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


@njit(cache=True, inline="always", error_model="numpy")
def first_nonfinite(v):
    """Index of the first non-finite entry of v, or -1."""
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            return i
    return -1
