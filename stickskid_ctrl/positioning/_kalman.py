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
:func:`coarse_steps`, :func:`coarse_readings` and :func:`fine_span`, take the
``filterpy.kalman.KalmanFilter`` holding the arrays and have the same
signatures as the reference's. The process-noise formulas (:func:`step_q`,
:func:`bias_q`) are written here once and serve both.
"""

import math

import numpy as np
from numba import njit

from .drive_log import period_step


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
def _mul_nz(A, B, out):
    """out <- A B with A's zero entries skipped; out must not share memory with A or B.

    Each out[i, j] is summed over k in index order, as :func:`_mul` sums it:
    a skipped term A[i, k] B[k, j] is a zero, which adds nothing to a sum
    started at +0 (such a sum is never -0), so the bits are the same (for
    finite B). The filters' transition matrices are more than half zeros.
    """
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            out[i, j] = 0.0
        for k in range(A.shape[1]):
            a = A[i, k]
            if a != 0.0:
                for j in range(B.shape[1]):
                    out[i, j] += a * B[k, j]


@njit(cache=True)
def _add_transposed(P, M):
    """P <- M' + P in place (M is n x n)."""
    for i in range(P.shape[0]):
        for j in range(P.shape[1]):
            P[i, j] = M[j, i] + P[i, j]


@njit(cache=True)
def _predict(x, P, F, b, Q, wx, wP, wM):
    """x <- F x + b, P <- F P F' + Q in place (wx, wP, wM: work arrays of x's and P's shapes)."""
    n = x.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += F[i, j] * x[j, 0]
        wx[i] = s + b[i]
    for i in range(n):
        x[i, 0] = wx[i]
    _mul_nz(F, P, wP)
    _mul_nz(F, wP.T, wM)  # (F P F')' term by term: wM[j, i] = sum_k F[j, k] (F P)[i, k]
    P[:, :] = Q
    _add_transposed(P, wM)


@njit(cache=True)
def _joseph(P, K, H, R, wA, wB, wKR, wM):
    """P <- (I - K H) P (I - K H)' + K R K' in place; K (n, m), H (m, n), R (m, m); wA, wB, wM (n, n), wKR (n, m)."""
    n = K.shape[0]
    _mul(K, H, wA, False)
    for i in range(n):
        for j in range(n):
            wA[i, j] = (1.0 if i == j else 0.0) - wA[i, j]
    _mul_nz(wA, P, wB)  # I - K H keeps the identity's zeros in the columns H does not read
    _mul(K, R, wKR, False)
    _mul(wKR, K.T, P, False)  # P is free once wB holds (I - K H) P
    _mul_nz(wA, wB.T, wM)  # ((I - K H) P (I - K H)')' term by term
    _add_transposed(P, wM)


@njit(cache=True)
def _update(x, P, H, z, R, wA, wB, wM):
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
    _joseph(P, K, H, R, wA, wB, np.empty((n, m)), wM)


@njit(cache=True)
def _update_scalar(x, P, h, z, R, K, wA, wB, wKR, wM):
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
    _joseph(P, K, h, R, wA, wB, wKR, wM)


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
    wM = np.empty((n, n))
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
            _predict(x, P, F, b, Q, wx, wA, wM)
            k += 1
        if i == ks.shape[0]:
            break
        uk = u[ks[i] - k0]
        H[0, n - 1] = uk  # the fine-gain error dg, the last state, is read through U
        if math.isfinite(z[i]):
            _update_scalar(x, P, H, z[i] - d * uk, R, K, wA, wB, wKR, wM)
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


@njit(cache=True)
def _coarse_steps(x, P, a_dir, amp, done, upto, after_rest, rep, nonlin, threshold, first_step, walk):
    F = np.eye(3)
    F[0, 1] = a_dir
    Q = np.zeros((3, 3))
    b = np.zeros(3)
    wx = np.empty(3)
    wP = np.empty((3, 3))
    wM = np.empty((3, 3))
    while done < upto:
        kappa = x[1, 0]
        Q[0, 0] = step_q(kappa, amp, after_rest, rep, nonlin, threshold, first_step)
        after_rest = False
        Q[1, 1] = (walk * kappa) ** 2
        _predict(x, P, F, b, Q, wx, wP, wM)
        done += 1
    return done, after_rest


def coarse_readings(kf, R, t, z, U, period, a_dir, amp, done, after_rest, rep, nonlin, threshold, first_step, walk,
                    log_t, log_x, log_v):
    """The coarse filter over the readings of one coarse record: per stick segment, its steps then one update.

    Each reading is classed as :func:`~stickskid_ctrl.positioning.drive_log.steps_before`
    classes it (skids before it, blanked). The readings neither blanked nor
    lost come in runs of one stick segment (the same skids before them,
    the same x0): for each run, the steps before it (:func:`coarse_steps`),
    then one update with all its readings, ``z = x0 + g U``. Then the
    steps up to the last reading's time.

    Parameters
    ----------
    kf : filterpy.kalman.KalmanFilter
        The coarse filter, ``x`` (3, 1) and ``P`` (3, 3) updated in place.
    R : float
        Variance of one reading.
    t, z, U : ndarray
        The readings' times (s, increasing), values (NaN: lost) and voltages (V).
    period : tuple
        :func:`~stickskid_ctrl.positioning.drive_log.period_args` of the drive and the skid time.
    a_dir, amp, done, after_rest, rep, nonlin, threshold, first_step, walk :
        As :func:`coarse_steps`.
    log_t, log_x, log_v : ndarray (len(t),)
        Filled, for each segment, with its last reading's time, x0 + g U there and the variance of x0.

    Returns
    -------
    (int, bool, int, int, int, int)
        Steps done, whether the next step is still the first after rest,
        readings skipped (blanked), lost, used, and the segments logged.
    """
    return _coarse_readings(kf.x, kf.P, R, t, z, U, *period, a_dir, amp, done, after_rest, rep, nonlin,
                            threshold, first_step, walk, log_t, log_x, log_v)


@njit(cache=True)
def _coarse_readings(x, P, R, t, z, U, t0, per, forward, ramp_end, period_end, late_end, a_dir, amp, done,
                     after_rest, rep, nonlin, threshold, first_step, walk, log_t, log_x, log_v):
    n = t.shape[0]
    sel = np.empty(n, dtype=np.int64)  # the readings of the segment being gathered
    wA = np.empty((3, 3))
    wB = np.empty((3, 3))
    wM = np.empty((3, 3))
    skipped = lost = used = n_log = 0
    m = 0
    seg = -1
    for i in range(n + 1):
        k = -1
        if i < n:
            k, blank = period_step(t[i], t0, per, forward, ramp_end, period_end, late_end)
            if blank:
                skipped += 1
                continue
            if not math.isfinite(z[i]):
                lost += 1
                continue
        if m and (k != seg or i == n):  # a segment ends: its steps, then one update with its readings
            done, after_rest = _coarse_steps(x, P, a_dir, amp, done, seg, after_rest, rep, nonlin, threshold,
                                             first_step, walk)
            H = np.zeros((m, 3))
            Rm = np.zeros((m, m))
            zs = np.empty(m)
            for r in range(m):
                H[r, 0] = 1.0
                H[r, 2] = U[sel[r]]
                Rm[r, r] = R
                zs[r] = z[sel[r]]
            _update(x, P, H, zs, Rm, wA, wB, wM)
            last = sel[m - 1]
            log_t[n_log] = t[last]
            log_x[n_log] = x[0, 0] + x[2, 0] * U[last]
            log_v[n_log] = P[0, 0]
            n_log += 1
            used += m
            m = 0
        if i < n:
            sel[m] = i
            m += 1
            seg = k
    if n:
        k_last, _ = period_step(t[n - 1], t0, per, forward, ramp_end, period_end, late_end)
        done, after_rest = _coarse_steps(x, P, a_dir, amp, done, k_last, after_rest, rep, nonlin, threshold,
                                         first_step, walk)
    return done, after_rest, skipped, lost, used, n_log
