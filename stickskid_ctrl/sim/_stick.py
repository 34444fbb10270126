"""Exact propagation of the stick phase linearised about phi = 0, one drive segment at a time.

Private. The caller supplies the modal form of the linear stick model
(:func:`stickskid_ctrl.model.plant.stick_matrices`): eigenvalues ``lam``,
eigenvectors ``V`` and ``Vinv``, the input in modal coordinates ``beta``, and
the outputs T, dx_C, dx_C_dot = Re(Cout z) + Dout U (samples take them from
the same linear model the phase is propagated with). Of a complex-conjugate
pair of modes only one is kept, its columns of V and Cout doubled (the pair's
contribution to a real quantity is twice the real part of one of them), so
that ``lam`` may hold fewer modes than there are active states. On a segment where U = U0 + r tau is affine, each
mode is z_m(tau) = w_m exp(lam_m tau) + p0_m + p1_m tau. A bound on |T| from
the modal amplitudes lets whole ramps go by in one evaluation; only where
the bound reaches mu_s N is T evaluated on a grid of ``dtmin`` (1/32 of the
fastest modal period) and the crossing located (Illinois).

Output samples on a segment advance the exponentials by recurrence,
exp(lam (tau + d)) = exp(lam tau) exp(lam d), recomputing exp(lam d) only when
the sample spacing changes and re-anchoring on the exact exponential every
:data:`REANCHOR` samples (the recurrence's rounding stays below 1e-14).
"""

import cmath
import math

from numba import njit

from ..model.plant import position
from ._events import illinois_point, illinois_update
from ._output import ROW_POS, ROW_T, ROW_U

REANCHOR = 64


@njit(cache=True, inline="always", error_model="numpy")
def _modes(tau, w, p0, p1, lam, na, zt):
    for m in range(na):
        zt[m] = w[m] * cmath.exp(lam[m] * tau) + p0[m] + p1[m] * tau


@njit(cache=True, inline="always", error_model="numpy")
def _output(md, j, na, zt, U):
    # output j (0: T, 1: dx_C, 2: dx_C_dot) at the modal state zt and voltage U
    acc = 0.0
    for m in range(na):
        acc += (md.Cout[j, m] * zt[m]).real
    return acc + md.Dout[j] * U


@njit(cache=True, inline="always", error_model="numpy")
def _T_at(tau, md, w, p0, p1, U0, r, na, zt):
    _modes(tau, w, p0, p1, md.lam, na, zt)
    return _output(md, 0, na, zt, U0 + r * tau)


@njit(cache=True, inline="always", error_model="numpy")
def _to_state(md, na, zt, y):
    for i in range(md.act.shape[0]):
        acc = 0.0
        for m in range(na):
            acc += (md.V[i, m] * zt[m]).real
        y[md.act[i]] = acc


@njit(cache=True, error_model="numpy")
def state_at(tau, md, w, p0, p1, zt, y):
    """The active states of y at tau on the segment (the others are left as they are)."""
    na = md.lam.shape[0]
    _modes(tau, w, p0, p1, md.lam, na, zt)
    _to_state(md, na, zt, y)


@njit(cache=True, error_model="numpy")
def stick_segment(t, L, y, U0, U1, muN, md, w, p0, p1, zt, cnt, limit=math.inf):
    """Propagate the linear stick phase over [t, t + L] (U affine from U0 to U1).

    Returns (tau_end, event, T_end): event is True when |T| reached mu_s N at
    t + tau_end. The modal amplitudes w and particular solution p0 + p1 tau
    are left in w, p0, p1 for the samples; y is not touched. cnt[0] counts
    the bound checks and T evaluations; once it reaches `limit` (the run's
    step budget; default none) the segment stops where it is: tau_end < L
    without an event.
    """
    lam, beta = md.lam, md.beta
    qT, dT = md.Cout[0], md.Dout[0]
    na = lam.shape[0]
    r = (U1 - U0) / L
    for m in range(na):
        z0 = 0.0 + 0.0j
        for i in range(md.act.shape[0]):
            z0 += md.Vinv[m, i] * y[md.act[i]]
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
    g_prev = muN - abs(_T_at(0.0, md, w, p0, p1, U0, r, na, zt))
    while tau < L:
        if cnt[0] >= limit:  # the grid of dtmin can hold more points than any budget (a very fast layer)
            return tau, False, _T_at(tau, md, w, p0, p1, U0, r, na, zt)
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
        if d > md.dtmin:
            d = max(md.dtmin, 0.25 * d)
            continue
        g = muN - abs(_T_at(tau + d, md, w, p0, p1, U0, r, na, zt))
        cnt[0] += 1
        if g > 0.0:
            tau += d
            g_prev = g
            continue
        # crossing in (tau, tau + d]
        lo, glo, hi, ghi, side = tau, g_prev, tau + d, g, 0
        for _ in range(200):
            if hi - lo <= 1e-15 + 4e-16 * abs(t):
                break
            th = illinois_point(lo, glo, hi, ghi)
            gm = muN - abs(_T_at(th, md, w, p0, p1, U0, r, na, zt))
            cnt[0] += 1
            lo, glo, hi, ghi, side = illinois_update(lo, glo, hi, ghi, side, th, gm)
        return hi, True, _T_at(hi, md, w, p0, p1, U0, r, na, zt)
    return L, False, _T_at(L, md, w, p0, p1, U0, r, na, zt)


@njit(cache=True, error_model="numpy")
def stick_samples(t, t_new, io, t_out, y, U0, r, md, w, p0, p1, e, E, zt, phase, offset, p, cols, phases):
    """Write the samples t_out[io:] in (t, t_new] of the segment started at (t, y); returns the next io."""
    na = md.lam.shape[0]
    nout = t_out.shape[0]
    lam = md.lam
    d_prev = -1.0
    k = 0
    prev = t
    while io < nout and t_out[io] <= t_new:
        tau = t_out[io] - t
        d = t_out[io] - prev
        if k % REANCHOR == 0:
            for m in range(na):
                e[m] = w[m] * cmath.exp(lam[m] * tau)
        else:
            if abs(d - d_prev) > 1e-9 * d_prev:
                for m in range(na):
                    E[m] = cmath.exp(lam[m] * d)
                d_prev = d
            for m in range(na):
                e[m] *= E[m]
        for m in range(na):
            zt[m] = e[m] + p0[m] + p1[m] * tau
        U = U0 + r * tau
        phi = 0.0
        phi_dot = 0.0
        for m in range(na):
            phi += (md.V[0, m] * zt[m]).real
            phi_dot += (md.V[1, m] * zt[m]).real
        dx = _output(md, 1, na, zt, U)
        cols[0, io] = phi
        cols[1, io] = phi_dot
        cols[2, io] = dx
        cols[3, io] = _output(md, 2, na, zt, U)
        cols[4, io] = y[4]
        cols[ROW_U, io] = U
        cols[ROW_T, io] = _output(md, 0, na, zt, U)
        cols[ROW_POS, io] = position(offset, phi, dx, phase, p)
        phases[io] = phase
        prev = t_out[io]
        io += 1
        k += 1
    return io
