"""The observer's Kalman filters compiled: filterpy's equations, a whole span of readings per call.

Each kernel does what :mod:`stickskid_ctrl.positioning._reference` (the
filterpy path of :class:`~stickskid_ctrl.positioning.observer.AxisObserver`)
does with ``KalmanFilter.predict`` and ``KalmanFilter.update``, in the same
order and with the same formulas:

    predict:  x <- F x + B u,          P <- F P F' + Q
    update:   y = z - H x,  S = H P H' + R,  K = P H' S^-1,  x <- x + K y,
              P <- (I - K H) P (I - K H)' + K R K'     (Joseph form)

in place on the filter's own ``x`` (shape (n, 1)) and ``P`` arrays, with
work arrays allocated once per call, not per reading. The readings are
scalars, so I - K H is a rank-one correction of the identity and the Joseph
form is computed as two such corrections (O(n^2), :func:`_update_scalar`);
the readings of one coarse stick segment, independent (R diagonal), are
taken one after the other, which is the update with all of them at once
(filterpy's) to rounding. The public three,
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
def _predict(x, P, F, b, Q, wx, wP, wM):
    """x <- F x + b, P <- F P F' + Q in place (wx, wP, wM: work arrays of x's and P's shapes).

    The products skip F's zero entries (the transition matrices are more
    than half zeros): each sum is over k in index order as the plain product
    sums it, and a skipped term is a zero, which adds nothing to a sum
    started at +0 (such a sum is never -0): the same bits, for finite P.
    """
    n = x.shape[0]
    if n == 6:  # the fine and the coarse filter's sizes as constants: loops the compiler unrolls
        _predict_n(x, P, F, b, Q, wx, wP, wM, 6)
    elif n == 3:
        _predict_n(x, P, F, b, Q, wx, wP, wM, 3)
    else:
        _predict_n(x, P, F, b, Q, wx, wP, wM, n)


@njit(cache=True, inline="always")
def _predict_n(x, P, F, b, Q, wx, wP, wM, n):
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += F[i, j] * x[j, 0]
        wx[i] = s + b[i]
    for i in range(n):
        x[i, 0] = wx[i]
    # the two products written out, not through one helper taking wP.T: measured 10-20 % faster
    for i in range(n):  # wP = F P
        for j in range(n):
            wP[i, j] = 0.0
        for k in range(n):
            a = F[i, k]
            if a != 0.0:
                for j in range(n):
                    wP[i, j] += a * P[k, j]
    for j in range(n):  # wM = (wP F')' term by term: wM[j, i] = sum_k F[j, k] wP[i, k]
        for i in range(n):
            wM[j, i] = 0.0
        for k in range(n):
            a = F[j, k]
            if a != 0.0:
                for i in range(n):
                    wM[j, i] += a * wP[i, k]
    for i in range(n):
        for j in range(n):
            P[i, j] = wM[j, i] + Q[i, j]


@njit(cache=True)
def _update_scalar(x, P, h, z, R, K, w):
    """One reading z through the row h (1, n) with variance R (1, 1), in place; K (n, 1), w (3, n) work.

    The Joseph form for one reading, (I - K h) P (I - K h)' + K R K', with
    I - K h applied as the rank-one correction it is, twice: W = P - K (h P),
    then W - (W h') K' + K R K'. Each correction is what the product with
    I - K h computes, in O(n^2) instead of O(n^3) (the same rounding order
    of magnitude: an error of W is multiplied by I - K h again, as in the
    product).
    """
    n = x.shape[0]
    if n == 6:  # as in _predict
        _update_n(x, P, h, z, R, K, w, 6)
    elif n == 3:
        _update_n(x, P, h, z, R, K, w, 3)
    else:
        _update_n(x, P, h, z, R, K, w, n)


@njit(cache=True, inline="always")
def _update_n(x, P, h, z, R, K, w, n):
    v, u, wh = w[0], w[1], w[2]
    s = 0.0
    for j in range(n):
        s += h[0, j] * x[j, 0]
    y = z - s
    hp = 0.0
    for i in range(n):
        s = 0.0
        r = 0.0
        for j in range(n):
            s += P[i, j] * h[0, j]  # P h'
            r += h[0, j] * P[j, i]  # h P
        v[i] = s
        u[i] = r
        hp += h[0, i] * s
    si = 1.0 / (hp + R[0, 0])  # the inverse of a 1 x 1 S, as filterpy multiplies by it
    for i in range(n):
        K[i, 0] = v[i] * si
        x[i, 0] = x[i, 0] + K[i, 0] * y
    for i in range(n):
        for j in range(n):
            P[i, j] = P[i, j] - K[i, 0] * u[j]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += P[i, j] * h[0, j]
        wh[i] = s
    r = R[0, 0]
    for i in range(n):
        kr = K[i, 0] * r
        for j in range(n):
            P[i, j] = P[i, j] - wh[i] * K[j, 0] + kr * K[j, 0]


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
    wM = np.empty((n, n))
    K = np.empty((n, 1))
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
            _update_scalar(x, P, H, z[i] - d * uk, R, K, wA)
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
    if done >= upto:  # no step: nothing to set up
        return done, after_rest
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
def _log_coarse(x, P, t, U, log_t, log_x, log_v, i):
    # a segment's log entry at its last reading (t, U): x0 + g U and the variance of x0
    log_t[i] = t
    log_x[i] = x[0, 0] + x[2, 0] * U
    log_v[i] = P[0, 0]
    return i + 1


@njit(cache=True)
def _coarse_readings(x, P, R, t, z, U, t0, per, forward, ramp_end, period_end, late_end, a_dir, amp, done,
                     after_rest, rep, nonlin, threshold, first_step, walk, log_t, log_x, log_v):
    n = t.shape[0]
    h = np.zeros((1, 3))
    h[0, 0] = 1.0  # z = x0 + g U in stick
    Rm = np.full((1, 1), R)
    K = np.empty((3, 1))
    w = np.empty((3, 3))
    skipped = lost = used = n_log = 0
    seg = last = -1
    for i in range(n):
        k, blank = period_step(t[i], t0, per, forward, ramp_end, period_end, late_end)
        if blank:
            skipped += 1
            continue
        if not math.isfinite(z[i]):
            lost += 1
            continue
        if k != seg:  # a new stick segment: log the last one, make the steps before this one
            if last >= 0:
                n_log = _log_coarse(x, P, t[last], U[last], log_t, log_x, log_v, n_log)
            done, after_rest = _coarse_steps(x, P, a_dir, amp, done, k, after_rest, rep, nonlin, threshold,
                                             first_step, walk)
            seg = k
        # a segment's readings one after the other: independent readings (R diagonal), the same
        # update as all at once (filterpy's, the reference's), to rounding
        h[0, 2] = U[i]
        _update_scalar(x, P, h, z[i], Rm, K, w)
        used += 1
        last = i
    if last >= 0:
        n_log = _log_coarse(x, P, t[last], U[last], log_t, log_x, log_v, n_log)
    if n:
        k_last, _ = period_step(t[n - 1], t0, per, forward, ramp_end, period_end, late_end)
        done, after_rest = _coarse_steps(x, P, a_dir, amp, done, k_last, after_rest, rep, nonlin, threshold,
                                         first_step, walk)
    return done, after_rest, skipped, lost, used, n_log
