"""The observer's Kalman filters compiled: filterpy's equations, a whole span of readings per call.

Each kernel does what :mod:`stickskid_ctrl.positioning._reference` (the
filterpy path of :class:`~stickskid_ctrl.positioning.observer.AxisObserver`)
does with ``KalmanFilter.predict`` and ``KalmanFilter.update``, in the same
order and with the same formulas:

    predict:  x <- F x + B u,          P <- F P F' + Q
    update:   y = z - H x,  S = H P H' + R,  K = P H' S^-1,  x <- x + K y,
              P <- (I - K H) P (I - K H)' + K R K'     (Joseph form)

in place on the filter's own ``x`` (shape (n, 1)) and ``P`` arrays, with
work arrays allocated once per call, not per reading. The public three,
:func:`coarse_steps`, :func:`coarse_span` and :func:`fine_span`, take the
``filterpy.kalman.KalmanFilter`` holding the arrays and have the same
signatures as the reference's. The process-noise formulas (:func:`step_q`,
:func:`bias_q`) are written here once and serve both.
"""

import math

import numpy as np
from numba import njit


@njit(cache=True)
def step_q(kappa, amplitude, after_rest, repeatability, nonlinearity, threshold, first_step):
    """Variance (m^2 or rad^2) of one step of the drive amplitude (V) about kappa * amplitude.

    ``(kappa A (repeatability + nonlinearity (A_th / A)^2))^2`` with A =
    |amplitude|, plus ``(first_step kappa A)^2`` for the first step after a
    rest (see :class:`~stickskid_ctrl.positioning.observer.AxisObserver`).
    """
    a = abs(amplitude)
    q = (kappa * a * (repeatability + nonlinearity * (threshold / a) ** 2)) ** 2
    if after_rest:
        q += (first_step * kappa * amplitude) ** 2
    return q


@njit(cache=True)
def bias_q(q_drift, sigma_g, du):
    """Variance of the fine filter's bias over one sample: drift plus a voltage change du (V) times sigma_g."""
    return q_drift + (sigma_g * du) ** 2


@njit(cache=True)
def _mul(A, B, out, add):
    """out <- A B (+ out if add), the sums in index order; B may be a transposed view (A B' for B.T)."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[i, k] * B[k, j]
            out[i, j] = s + out[i, j] if add else s


@njit(cache=True)
def _predict(x, P, F, b, Q, wx, wP):
    """x <- F x + b, P <- F P F' + Q in place (wx, wP: work arrays of x's and P's shapes)."""
    n = x.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += F[i, j] * x[j, 0]
        wx[i] = s + b[i]
    for i in range(n):
        x[i, 0] = wx[i]
    _mul(F, P, wP, False)
    P[:, :] = Q
    _mul(wP, F.T, P, True)


@njit(cache=True)
def _joseph(P, K, H, R, wA, wB, wKR):
    """P <- (I - K H) P (I - K H)' + K R K' in place; K (n, m), H (m, n), R (m, m); wA, wB (n, n), wKR (n, m)."""
    n = K.shape[0]
    _mul(K, H, wA, False)
    for i in range(n):
        for j in range(n):
            wA[i, j] = (1.0 if i == j else 0.0) - wA[i, j]
    _mul(wA, P, wB, False)
    _mul(K, R, wKR, False)
    _mul(wKR, K.T, P, False)  # P is free once wB holds (I - K H) P
    _mul(wB, wA.T, P, True)


@njit(cache=True)
def _update(x, P, H, z, R, wA, wB):
    """One update with the m readings z (m,) through H (m, n), noise R (m, m), in place."""
    n = x.shape[0]
    m = z.shape[0]
    y = np.empty(m)
    for k in range(m):
        s = 0.0
        for j in range(n):
            s += H[k, j] * x[j, 0]
        y[k] = z[k] - s
    PHT = np.empty((n, m))
    _mul(P, H.T, PHT, False)
    S = R.copy()
    _mul(H, PHT, S, True)
    K = np.empty((n, m))
    _mul(PHT, np.linalg.inv(S), K, False)
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += K[i, k] * y[k]
        x[i, 0] = x[i, 0] + s
    _joseph(P, K, H, R, wA, wB, np.empty((n, m)))


@njit(cache=True)
def _update_scalar(x, P, h, z, R, K, wA, wB, wKR):
    """One reading z through the row h (1, n) with variance R (1, 1), in place; K, wKR (n, 1) work."""
    n = x.shape[0]
    s = 0.0
    for j in range(n):
        s += h[0, j] * x[j, 0]
    y = z - s
    hp = 0.0
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += P[i, j] * h[0, j]
        K[i, 0] = s
        hp += h[0, i] * s
    si = 1.0 / (hp + R[0, 0])  # the inverse of a 1 x 1 S, as filterpy multiplies by it
    for i in range(n):
        K[i, 0] = K[i, 0] * si
        x[i, 0] = x[i, 0] + K[i, 0] * y
    _joseph(P, K, h, R, wA, wB, wKR)


@njit(cache=True)
def _row_dot(h, x):
    s = 0.0
    for j in range(x.shape[0]):
        s += h[0, j] * x[j, 0]
    return s


@njit(cache=True)
def _row_var(h, P):
    s = 0.0
    n = P.shape[0]
    for i in range(n):
        r = 0.0
        for j in range(n):
            r += P[i, j] * h[0, j]
        s += h[0, i] * r
    return s


def fine_span(kf, Qs, qb, sg, dt, d, u, k0, k, ks, z, k_end, log_x, log_v):
    """The fine filter over a span: readings z at the sample indices ks, then predictions to k_end.

    Parameters
    ----------
    kf : filterpy.kalman.KalmanFilter
        The filter: ``x`` (n, 1) and ``P`` (n, n) updated in place; ``F``,
        ``B`` (n, 2, for U and dU/dt), ``H`` (1, n), ``R`` (1, 1) read; the
        last state is the fine-gain error, whose column of ``H`` is set to
        each reading's U.
    Qs : ndarray (n - 1, n - 1)
        Process noise of the stick states; the bias's is :func:`bias_q` per sample.
    qb, sg, dt : float
        Drift variance per sample, fine-gain standard deviation, sample interval (s).
    d : float
        Direct term of the reading (position per volt), removed from each reading.
    u : ndarray
        U (V) at the sample indices k0, k0 + 1, ..., covering k ... max(ks[-1], k_end).
    k : int
        The filter's sample index on entry.
    ks, z : ndarray
        Readings' sample indices (increasing) and values (NaN: lost, prediction only).
    k_end : int
        Predict on to this sample index after the readings (no effect if <= the last).
    log_x, log_v : ndarray (len(z),)
        Filled with the position estimate and its variance after each reading.

    Returns
    -------
    (int, int, int)
        The filter's sample index on exit, readings used, readings lost.
    """
    return _fine_span(kf.x, kf.P, kf.F, kf.B, kf.H, kf.R, Qs, qb, sg, dt, d, u, k0, k, ks, z, k_end, log_x, log_v)


@njit(cache=True)
def _fine_span(x, P, F, B, H, R, Qs, qb, sg, dt, d, u, k0, k, ks, z, k_end, log_x, log_v):
    n = x.shape[0]
    Q = np.zeros((n, n))
    Q[1:, 1:] = Qs
    b = np.zeros(n)
    wx = np.empty(n)
    wA = np.empty((n, n))
    wB = np.empty((n, n))
    K = np.empty((n, 1))
    wKR = np.empty((n, 1))
    used = 0
    lost = 0
    for i in range(ks.shape[0] + 1):
        target = ks[i] if i < ks.shape[0] else k_end
        while k < target:
            ui = u[k - k0]
            du = u[k + 1 - k0] - ui
            r = du / dt
            for j in range(n):
                b[j] = B[j, 0] * ui + B[j, 1] * r
            Q[0, 0] = bias_q(qb, sg, du)
            _predict(x, P, F, b, Q, wx, wA)
            k += 1
        if i == ks.shape[0]:
            break
        uk = u[ks[i] - k0]
        H[0, n - 1] = uk  # the fine-gain error dg, the last state, is read through U
        if math.isfinite(z[i]):
            _update_scalar(x, P, H, z[i] - d * uk, R, K, wA, wB, wKR)
            used += 1
        else:
            lost += 1
        log_x[i] = _row_dot(H, x) + d * uk
        log_v[i] = _row_var(H, P)
    return k, used, lost


def coarse_steps(kf, a_dir, amp, done, upto, after_rest, rep, nonlin, threshold, first_step, walk):
    """Predict the coarse filter over the steps done+1 ... upto of a drive of amplitude amp (V); in place.

    Each skid moves x0 by a_dir * kappa (F = I with F[0, 1] = a_dir, a_dir
    the amplitude times the direction) with the noise :func:`step_q` (kappa
    read from the state at the time of the step) and a random walk
    ``walk * kappa`` of kappa.

    Returns
    -------
    (int, bool)
        Steps done and whether the next step is still the first after rest.
    """
    return _coarse_steps(kf.x, kf.P, a_dir, amp, done, upto, after_rest, rep, nonlin, threshold, first_step, walk)


def coarse_span(kf, R, U, z, seg_n, seg_start, a_dir, amp, done, after_rest, rep, nonlin, threshold, first_step,
                walk, log_x, log_v):
    """The coarse filter over a span: per stick segment, its steps then one update with its readings.

    Parameters
    ----------
    kf : filterpy.kalman.KalmanFilter
        The filter, ``x`` (3, 1) and ``P`` (3, 3) updated in place.
    R : float
        Variance of one reading.
    U, z : ndarray
        Voltage (V) and reading of each reading used, in time order.
    seg_n, seg_start : ndarray of int
        For each segment, the skids before it and the index of its first
        reading in U, z (seg_start has one more entry: len(z)).
    a_dir, amp, done, after_rest, rep, nonlin, threshold, first_step, walk :
        As :func:`coarse_steps`.
    log_x, log_v : ndarray (len(seg_n),)
        Filled with x0 + g U at each segment's last reading and the variance of x0.

    Returns
    -------
    (int, bool)
        As :func:`coarse_steps`.
    """
    return _coarse_span(kf.x, kf.P, R, U, z, seg_n, seg_start, a_dir, amp, done, after_rest, rep, nonlin,
                        threshold, first_step, walk, log_x, log_v)


@njit(cache=True)
def _coarse_steps(x, P, a_dir, amp, done, upto, after_rest, rep, nonlin, threshold, first_step, walk):
    F = np.eye(3)
    F[0, 1] = a_dir
    Q = np.zeros((3, 3))
    b = np.zeros(3)
    wx = np.empty(3)
    wP = np.empty((3, 3))
    while done < upto:
        kappa = x[1, 0]
        Q[0, 0] = step_q(kappa, amp, after_rest, rep, nonlin, threshold, first_step)
        after_rest = False
        Q[1, 1] = (walk * kappa) ** 2
        _predict(x, P, F, b, Q, wx, wP)
        done += 1
    return done, after_rest


@njit(cache=True)
def _coarse_span(x, P, R, U, z, seg_n, seg_start, a_dir, amp, done, after_rest, rep, nonlin, threshold,
                 first_step, walk, log_x, log_v):
    wA = np.empty((3, 3))
    wB = np.empty((3, 3))
    for s in range(seg_n.shape[0]):
        done, after_rest = _coarse_steps(x, P, a_dir, amp, done, seg_n[s], after_rest, rep, nonlin, threshold,
                                         first_step, walk)
        i0, i1 = seg_start[s], seg_start[s + 1]
        m = i1 - i0
        H = np.zeros((m, 3))
        Rm = np.zeros((m, m))
        for k in range(m):
            H[k, 0] = 1.0
            H[k, 2] = U[i0 + k]
            Rm[k, k] = R
        _update(x, P, H, z[i0:i1], Rm, wA, wB)
        log_x[s] = x[0, 0] + x[2, 0] * U[i1 - 1]
        log_v[s] = P[0, 0]
    return done, after_rest
