"""The observer's Kalman filters through filterpy, reading by reading: the readable reference.

The same three functions, with the same signatures and results (to
rounding), as the compiled :mod:`stickskid_ctrl.positioning._kalman`; each
step is a ``filterpy.kalman.KalmanFilter.predict`` or ``update`` call.
``AxisObserver(..., engine="filterpy")`` runs them.
"""

import math

import numpy as np

from ._kalman import bias_q, step_q
from .drive_log import period_step


def coarse_steps(kf, a_dir, amp, done, upto, after_rest, rep, nonlin, threshold, first_step, walk):
    """Predict the coarse filter over the steps done+1 ... upto; see :func:`._kalman.coarse_steps`."""
    while done < upto:
        kappa = kf.x[1, 0]
        F = np.eye(3)
        F[0, 1] = a_dir  # a skid: x0 += direction * kappa * A
        Q = np.zeros((3, 3))
        Q[0, 0] = step_q(kappa, amp, after_rest, rep, nonlin, threshold, first_step)
        Q[1, 1] = (walk * kappa) ** 2
        after_rest = False
        kf.predict(F=F, Q=Q)
        done += 1
    return done, after_rest


def coarse_readings(kf, R, t, z, U, period, a_dir, amp, done, after_rest, rep, nonlin, threshold, first_step,
                    walk, log_t, log_x, log_v):
    """Per stick segment of the readings, its steps then one update with them all; see :func:`._kalman.coarse_readings`."""
    nst, blank = (np.array(v) for v in zip(*(period_step(ti, *period) for ti in t)))
    finite = np.isfinite(z)
    use = ~blank & finite
    # readings sharing a stick segment see the same x0: one update with all of them
    seg_n, seg_start = np.unique(nst[use], return_index=True)  # nst is non-decreasing
    seg_start = np.append(seg_start, np.count_nonzero(use))
    tu, Uu, zu = t[use], U[use], z[use]
    for s, n_seg in enumerate(seg_n):
        done, after_rest = coarse_steps(kf, a_dir, amp, done, n_seg, after_rest, rep, nonlin, threshold,
                                        first_step, walk)
        sel = slice(seg_start[s], seg_start[s + 1])
        m = seg_start[s + 1] - seg_start[s]
        H = np.zeros((m, 3))  # z = x0 + g U in stick
        H[:, 0] = 1.0
        H[:, 2] = Uu[sel]
        kf.update(zu[sel].reshape(m, 1), R=np.eye(m) * R, H=H)
        log_t[s] = tu[sel][-1]
        log_x[s] = kf.x[0, 0] + kf.x[2, 0] * Uu[sel][-1]
        log_v[s] = kf.P[0, 0]
    # then the skids up to the last reading
    done, after_rest = coarse_steps(kf, a_dir, amp, done, period_step(t[-1], *period)[0], after_rest, rep, nonlin,
                                    threshold, first_step, walk)
    return (done, after_rest, int(np.count_nonzero(blank)), int(np.count_nonzero(~blank & ~finite)),
            int(seg_start[-1]), seg_n.size)


def fine_span(kf, Qs, qb, sg, dt, d, u, k0, k, ks, z, k_end, log_x, log_v):
    """Readings z at the sample indices ks, then predictions to k_end; see :func:`._kalman.fine_span`."""
    n = kf.x.shape[0]
    used = lost = 0
    for i in range(len(ks) + 1):
        target = ks[i] if i < len(ks) else k_end
        while k < target:
            du = u[k + 1 - k0] - u[k - k0]
            Q = np.zeros((n, n))
            Q[0, 0] = bias_q(qb, sg, du)
            Q[1:, 1:] = Qs
            kf.predict(u=np.array([[u[k - k0]], [du / dt]]), Q=Q)  # U ramps from u[k] by du over dt
            k += 1
        if i == len(ks):
            break
        uk = u[ks[i] - k0]
        kf.H[0, -1] = uk  # the fine-gain error, the last state, is read through U
        if math.isfinite(z[i]):
            kf.update(np.array([[z[i] - d * uk]]))
            used += 1
        else:
            lost += 1
        log_x[i] = (kf.H @ kf.x).item() + d * uk
        log_v[i] = (kf.H @ kf.P @ kf.H.T).item()
    return k, used, lost
