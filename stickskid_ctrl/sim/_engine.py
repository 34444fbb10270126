"""Compiled hybrid integrator: Dormand-Prince 5(4) with phase-switch location.

Private: :func:`stickskid_ctrl.simulate` is the public entry point. The
Butcher tableau, error weights and Shampine's dense-output matrix are read
from :class:`scipy.integrate.RK45`, so the stepping is scipy's RK45 formula,
compiled, with these additions:

* breakpoints (the drive's kinks, the end time) are stepped onto exactly;
* after each accepted step the switching rules of docs/model.md §8 are checked:
  stick -> skid when |T| reaches mu_s N, skid -> stick when V_I = rs phi_dot
  crosses zero and the stick demand is within mu_s N; the instant is located
  by the Illinois method on fresh RK steps of the fraction of the step (so the
  located state is as accurate as a step, not an interpolant);
* samples are interpolated at requested output times with the dense output;
* in stick, when the caller supplies the modal form of the stick phase
  linearised about phi = 0 (:func:`stickskid_ctrl.model.plant.stick_matrices`),
  each drive segment is propagated exactly (the drive is affine there): a
  bound on |T| from the modal amplitudes lets whole ramps go by in one
  evaluation, and only where the bound reaches mu_s N is T evaluated on a
  grid of 1/32 of the fastest modal period and the crossing located.

The drive enters as knots (kt, ku) of a piecewise-linear interpolant for the
built-in drives (``U_fn = 0``), or as a Python callable in ``PY_DRIVE[0]``
called through numba's object mode (``U_fn = 1``), a slower path.
"""

import cmath
import math

import numpy as np
from numba import njit, objmode
from scipy.integrate import RK45

from ..model.plant import NSTATE, SKID, STICK, derivs, position, skid_bristle

_A = np.zeros((7, 7))
_A[:6, :5] = RK45.A
_A[6, :6] = RK45.B
_C = np.append(RK45.C, 1.0)
_B = np.asarray(RK45.B, dtype=float)
_E = np.asarray(RK45.E, dtype=float)
_P = np.asarray(RK45.P, dtype=float)

# indices of p used here (see plant.pack)
_RS, _N, _MUS, _TGAIN, _PGAIN = 13, 14, 19, 23, 24

# status codes
OK, MAX_EVENTS, MAX_STEPS, STEP_TOO_SMALL = 0, 1, 2, 3


@njit(cache=True, inline="always")
def pwl(t, kt, ku):
    """Piecewise-linear interpolation of the knots (kt, ku) at t; ends held."""
    n = kt.shape[0]
    if t <= kt[0]:
        return ku[0]
    if t >= kt[n - 1]:
        return ku[n - 1]
    i = np.searchsorted(kt, t, side="right") - 1
    return ku[i] + (ku[i + 1] - ku[i]) * (t - kt[i]) / (kt[i + 1] - kt[i])


# A Python drive callable, called through object mode (see simulate).
PY_DRIVE = [None]


def _call_py_drive(t):
    return float(PY_DRIVE[0](t))


@njit
def _py_drive(t):
    with objmode(u="float64"):
        u = _call_py_drive(t)
    return u


@njit(cache=True, inline="always")
def drive_value(t, U_fn, kt, ku):
    """U (V) at t: the knots' interpolant, or the Python drive when U_fn is 1."""
    if U_fn == 1:
        return _py_drive(t)
    return pwl(t, kt, ku)


@njit(cache=True, inline="always")
def _f(t, y, phase, p, U_fn, kt, ku, out, row):
    U = drive_value(t, U_fn, kt, ku)
    T, dx, dxd = derivs(y, U, phase, p, out, row)
    return T


@njit(cache=True)
def _rk_step(t, y, h, phase, p, U_fn, kt, ku, K, ynew, ys, A, C):
    """One DOPRI5 step of size h from (t, y) with K[0] = f(t, y) set. Fills K[1:7], ynew."""
    n = y.shape[0]
    for s in range(1, 6):
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += A[s, j] * K[j, i]
            ys[i] = y[i] + h * acc
        _f(t + C[s] * h, ys, phase, p, U_fn, kt, ku, K, s)
    for i in range(n):
        acc = 0.0
        for j in range(6):
            acc += A[6, j] * K[j, i]
        ynew[i] = y[i] + h * acc
    return _f(t + h, ynew, phase, p, U_fn, kt, ku, K, 6)


@njit(cache=True)
def _event_value(phase, T_end, ynew, s_ref, muN):
    # > 0 while the phase goes on; <= 0 once its switching condition is met.
    if phase == 0:
        return muN - abs(T_end)
    return s_ref * ynew[1]


@njit(cache=True)
def _sign(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


@njit(cache=True, inline="always")
def _lin_eval(tau, w, p0, p1, lam, na, zt):
    for m in range(na):
        zt[m] = w[m] * cmath.exp(lam[m] * tau) + p0[m] + p1[m] * tau


@njit(cache=True)
def _lin_T(tau, w, p0, p1, lam, qT, dT, U0, r, na, zt):
    _lin_eval(tau, w, p0, p1, lam, na, zt)
    acc = 0.0
    for m in range(na):
        acc += (qT[m] * zt[m]).real
    return acc + dT * (U0 + r * tau)


@njit(cache=True)
def _lin_state(tau, w, p0, p1, lam, V, na, zt, act, y):
    _lin_eval(tau, w, p0, p1, lam, na, zt)
    for i in range(na):
        acc = 0.0
        for m in range(na):
            acc += (V[i, m] * zt[m]).real
        y[act[i]] = acc


@njit(cache=True)
def _stick_segment(t, t_stop, y, U0, U1, muN, lam, V, Vinv, beta, qT, dT, act, dtmin, w, p0, p1, zt, cnt):
    """Propagate the linear stick phase over [t, t_stop] (U affine there).

    Returns (tau_end, event, T_end): event is True when |T| reached mu_s N at
    t + tau_end. The modal amplitudes w and particular solution p0 + p1 tau
    are left in w, p0, p1 for the caller's output samples; y is not touched.
    """
    na = lam.shape[0]
    L = t_stop - t
    r = (U1 - U0) / L
    for m in range(na):
        z0 = 0.0 + 0.0j
        for i in range(na):
            z0 += Vinv[m, i] * y[act[i]]
        p1[m] = -beta[m] * r / lam[m]
        p0[m] = (p1[m] - beta[m] * U0) / lam[m]
        w[m] = z0 - p0[m]
    alpha = dT * U0
    slope = dT * r
    for m in range(na):
        alpha += (qT[m] * p0[m]).real
        slope += (qT[m] * p1[m]).real
    tau = 0.0
    d = L
    g_prev = muN - abs(_lin_T(0.0, w, p0, p1, lam, qT, dT, U0, r, na, zt))
    while tau < L:
        if d > L - tau:
            d = L - tau
        # bound of |T| over [tau, tau + d]
        bnd = max(abs(alpha + slope * tau), abs(alpha + slope * (tau + d)))
        for m in range(na):
            s = lam[m].real
            bnd += abs(qT[m] * w[m]) * math.exp(s * (tau if s <= 0 else tau + d))
        cnt[0] += 1
        if bnd < muN:
            tau += d
            d *= 2.0
            continue
        if d > dtmin:
            d = max(dtmin, 0.25 * d)
            continue
        g = muN - abs(_lin_T(tau + d, w, p0, p1, lam, qT, dT, U0, r, na, zt))
        cnt[0] += 1
        if g > 0.0:
            tau += d
            g_prev = g
            continue
        # crossing in (tau, tau + d]: Illinois
        lo = tau
        glo = g_prev
        hi = tau + d
        ghi = g
        side = 0
        for _ in range(200):
            if hi - lo <= 1e-15 + 4e-16 * abs(t):
                break
            th = (lo * ghi - hi * glo) / (ghi - glo)
            if not (lo < th < hi):
                th = 0.5 * (lo + hi)
            gm = muN - abs(_lin_T(th, w, p0, p1, lam, qT, dT, U0, r, na, zt))
            cnt[0] += 1
            if gm <= 0.0:
                hi = th
                ghi = gm
                if side == -1:
                    glo *= 0.5
                side = -1
            else:
                lo = th
                glo = gm
                if side == 1:
                    ghi *= 0.5
                side = 1
        return hi, True, _lin_T(hi, w, p0, p1, lam, qT, dT, U0, r, na, zt)
    return L, False, _lin_T(L, w, p0, p1, lam, qT, dT, U0, r, na, zt)


@njit(cache=True, inline="always")
def _store(io, t, yint, U, phase, offset, p, out_y, out_U, out_T, out_pos, out_phase, dtmp):
    Ts, dxs, dxds = derivs(yint, U, phase, p, dtmp, 0)
    for i in range(yint.shape[0]):
        out_y[io, i] = yint[i]
    out_y[io, 2] = dxs
    out_y[io, 3] = dxds
    out_U[io] = U
    out_T[io] = Ts
    out_pos[io] = position(offset, yint[0], dxs, phase, p)
    out_phase[io] = phase


@njit(cache=True)
def integrate(
    t0, t_end, y0, phase0, offset0, h0, s_ref0,
    p, U_fn, kt, ku, breaks,
    rtol, atol, max_step, max_events, max_steps,
    t_out, out_y, out_U, out_T, out_pos, out_phase,
    ev_t, ev_kind, ev_Tb, ev_Ta,
    A, C, E, P, stats,
    use_lin, lam, V, Vinv, beta, qT, dT, act, dtmin,
):
    """Integrate the hybrid plant from t0 to t_end. Returns the end state.

    Output arrays are filled at the times t_out (sorted, within [t0, t_end]).
    Events (ev_*): kind 1 stick->skid, 2 skid->stick, 3 V_I reversal while the
    skid goes on. stats: [nfev, naccept, nreject, nroot_steps, nevents,
    status, nsamples, n_linear_checks].
    """
    n = NSTATE
    y = y0.copy()
    phase = phase0
    offset = offset0
    s_ref = s_ref0
    K = np.zeros((7, n))
    Kt = np.zeros((7, n))
    ynew = np.zeros(n)
    ys = np.zeros(n)
    ytr = np.zeros(n)
    yint = np.zeros(n)
    dtmp = np.zeros((1, n))
    na = lam.shape[0]
    wl = np.zeros(na, dtype=np.complex128)
    p0l = np.zeros(na, dtype=np.complex128)
    p1l = np.zeros(na, dtype=np.complex128)
    ztl = np.zeros(na, dtype=np.complex128)
    cnt = np.zeros(1)
    muN = p[_MUS] * p[_N]
    t = t0
    T_cur = _f(t, y, phase, p, U_fn, kt, ku, K, 0)
    nfev = 1
    naccept = 0
    nreject = 0
    nroot = 0
    nev = 0
    status = OK
    h_prop = h0
    io = 0
    nout = t_out.shape[0]
    ib = 0
    nb = breaks.shape[0]
    while io < nout and t_out[io] <= t:
        _store(io, t, y, drive_value(t, U_fn, kt, ku), phase, offset, p, out_y, out_U, out_T, out_pos,
               out_phase, dtmp)
        io += 1
    while t < t_end:
        if naccept + nreject >= max_steps:
            status = MAX_STEPS
            break
        while ib < nb and breaks[ib] <= t:
            ib += 1
        t_stop = t_end
        if ib < nb and breaks[ib] < t_end:
            t_stop = breaks[ib]
        switched = False
        if use_lin and phase == STICK:
            U0 = drive_value(t, U_fn, kt, ku)
            U1 = drive_value(t_stop, U_fn, kt, ku)
            tau, switched, T_end = _stick_segment(t, t_stop, y, U0, U1, muN, lam, V, Vinv, beta, qT, dT,
                                                  act, dtmin, wl, p0l, p1l, ztl, cnt)
            t_new = t + tau if switched else t_stop
            r = (U1 - U0) / (t_stop - t)
            while io < nout and t_out[io] <= t_new:
                for i in range(n):
                    yint[i] = y[i]
                _lin_state(t_out[io] - t, wl, p0l, p1l, lam, V, na, ztl, act, yint)
                _store(io, t_out[io], yint, U0 + r * (t_out[io] - t), phase, offset, p, out_y, out_U, out_T,
                       out_pos, out_phase, dtmp)
                nfev += 1
                io += 1
            _lin_state(t_new - t, wl, p0l, p1l, lam, V, na, ztl, act, y)
            t = t_new
        else:
            h = min(h_prop, max_step)
            hit = False
            if t + h >= t_stop or t_stop - (t + h) < 1e-9 * h:
                h = t_stop - t
                hit = True
            if h <= 1e-18 + 1e-14 * abs(t):
                if hit:
                    t = t_stop
                    continue
                status = STEP_TOO_SMALL
                break
            T_end = _rk_step(t, y, h, phase, p, U_fn, kt, ku, K, ynew, ys, A, C)
            nfev += 6
            err = 0.0
            for i in range(n):
                acc = 0.0
                for j in range(7):
                    acc += E[j] * K[j, i]
                sc = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]))
                e = abs(h * acc) / sc
                if e > err:
                    err = e
            if err > 1.0:
                nreject += 1
                h_prop = h * max(0.2, 0.9 * err ** -0.2)
                continue
            naccept += 1
            fac = 10.0 if err == 0.0 else min(10.0, max(0.2, 0.9 * err ** -0.2))
            h_next = h * fac
            if hit:
                h_next = max(h_next, h_prop)
            g1 = _event_value(phase, T_end, ynew, s_ref, muN)
            theta_ev = 1.0
            if g1 <= 0.0:
                switched = True
                # Illinois on theta in (0, 1]: g(0) > 0, g(1) <= 0.
                lo = 0.0
                glo = _event_value(phase, T_cur, y, s_ref, muN)
                if glo <= 0.0:
                    glo = 1e-300
                hi = 1.0
                ghi = g1
                side = 0
                for _ in range(100):
                    if (hi - lo) * h <= 1e-15 + 4e-16 * abs(t):
                        break
                    th = (lo * ghi - hi * glo) / (ghi - glo)
                    if not (lo < th < hi):
                        th = 0.5 * (lo + hi)
                    for i in range(n):
                        Kt[0, i] = K[0, i]
                    Ttr = _rk_step(t, y, th * h, phase, p, U_fn, kt, ku, Kt, ytr, ys, A, C)
                    nfev += 6
                    nroot += 1
                    gm = _event_value(phase, Ttr, ytr, s_ref, muN)
                    if gm <= 0.0:
                        hi = th
                        ghi = gm
                        if side == -1:
                            glo *= 0.5
                        side = -1
                    else:
                        lo = th
                        glo = gm
                        if side == 1:
                            ghi *= 0.5
                        side = 1
                theta_ev = hi
                for i in range(n):
                    Kt[0, i] = K[0, i]
                T_end = _rk_step(t, y, hi * h, phase, p, U_fn, kt, ku, Kt, ynew, ys, A, C)
                nfev += 6
                h_next = min(h_next, max(h * theta_ev, 1e-3 * h))
            t_new = t + theta_ev * h
            # outputs in (t, t_new] from the dense output of this step
            while io < nout and t_out[io] <= t_new:
                th = (t_out[io] - t) / h
                for i in range(n):
                    acc = 0.0
                    for j in range(7):
                        q = th * (P[j, 0] + th * (P[j, 1] + th * (P[j, 2] + th * P[j, 3])))
                        acc += K[j, i] * q
                    yint[i] = y[i] + h * acc
                _store(io, t_out[io], yint, drive_value(t_out[io], U_fn, kt, ku), phase, offset, p, out_y,
                       out_U, out_T, out_pos, out_phase, dtmp)
                nfev += 1
                io += 1
            t = t_new
            for i in range(n):
                y[i] = ynew[i]
            h_prop = h_next
            if not switched:
                for i in range(n):
                    K[0, i] = K[6, i]
                T_cur = T_end
        if switched:
            # the switching rules of docs/model.md §8
            kind = 0
            T_before = T_end
            if phase == STICK:
                y[4] = skid_bristle(T_end, y[1], p)
                offset = offset + p[_PGAIN] * y[0]  # C freezes where it is
                phase = SKID
                kind = 1
            else:
                Td = _f(t, y, STICK, p, U_fn, kt, ku, dtmp, 0)
                nfev += 1
                if abs(Td) < muN:
                    offset = offset - p[_PGAIN] * y[0]
                    phase = STICK
                    kind = 2
                else:
                    kind = 3
            T_cur = _f(t, y, phase, p, U_fn, kt, ku, K, 0)
            nfev += 1
            if phase == SKID:
                s_ref = _sign(y[1]) if kind == 1 else 0.0
                if s_ref == 0.0:
                    s_ref = _sign(K[0, 1])
            else:
                s_ref = 0.0
            if nev >= max_events:
                status = MAX_EVENTS
                break
            ev_t[nev] = t
            ev_kind[nev] = kind
            ev_Tb[nev] = T_before
            ev_Ta[nev] = T_cur
            nev += 1
    stats[0] = nfev
    stats[1] = naccept
    stats[2] = nreject
    stats[3] = nroot
    stats[4] = nev
    stats[5] = status
    stats[6] = io
    stats[7] = cnt[0]
    return t, y, phase, offset, h_prop, s_ref
