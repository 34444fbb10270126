"""The compiled fine and hold ticks of the closed loop (private; :mod:`~stickskid_ctrl.positioning.fine_ticks` drives it).

:func:`run_ticks` does, tick after tick, what the span-by-span loop does
while no mode steps (every mode in fine or hold):

1. the supervisor's fine tick of each mode in fine (the observer's estimate,
   the PI in velocity form, its slew and voltage limits, the saturation and
   settling counts: :class:`~stickskid_ctrl.positioning.controller.PositioningController`),
   or, both holding, its hold check and end test over a quarter of the hold time;
2. the plant of each mode over the tick under its voltage ramp, by the
   simulator's exact linear stick solution (``sim._stick``: the functions,
   arguments and sample grid :func:`stickskid_ctrl.simulate` uses for a
   stick span, so the samples are the same numbers);
3. the sensor's readings of the new samples (noise and dropout from draws
   made in the stream's order, quantised);
4. the readings whose latency has passed delivered to the fine Kalman filter
   (``_kalman._fine_span``), with the voltage each sample saw.

It stops *before* a tick that would change a mode's state (fine -> hold or
exit, hold -> fine) or end the run, before a tick in which a plant leaves
stick or goes non-finite, before a tick past t_max, and when its buffers are full;
nothing of a refused tick is kept, so the Python loop runs that tick itself.
"""

import math

import numpy as np
from numba import njit

from ..model.plant import NSTATE, PACK_INDEX, STICK
from ..sim._events import first_nonfinite
from ..sim._output import NROWS, ROW_POS, ROW_U, sample_grid, store
from ..sim._stick import state_at, stick_samples, stick_segment
from ._kalman import _fine_span
from ._pi import NONE, held, pi_tick  # compiled in: numba's cache sees no change to _pi.py, edit both
# (last edit of pi_tick: a hold at a bound that costs more than a new landing, with cheap_exit)
from .drive_log import _interp

_N, _MUS = PACK_INDEX["N"], PACK_INDEX["mu_s"]
_STICK = int(STICK)
FINE, HOLD = 2, 4  # SupervisorState values, as plain integers for the kernel

# per-mode constants, fp[m, i]
(F_TARGET, F_TOL, F_KP, F_KI, F_DC, F_SLEW, F_LO, F_HI, F_G, F_D, F_QB, F_SG, F_NOISE, F_LSB, F_DROP,
 F_SKID_UNTIL, F_FINE_FROM, F_OFFSET, F_Q33D33, F_RI, F_HOLD_SINCE, F_CHEAP_EXIT) = range(22)
NF = 22
# globals, g[i]
G_DT, G_CP, G_LATENCY, G_T_MAX, G_HOLD_TIME, G_VERIFY, G_HOLD_SPAN = range(7)
# per-mode evolving floats, st[m, i]: voltage, PI memory (NaN: none), filter time, U at it, last position,
# the plant's voltage at the end of the last tick
S_U, S_E_PREV, S_OBS_T, S_U_THEN, S_LAST_POS, S_U_END = range(6)
NS = 6
# per-mode evolving integers, ist[m, i]: supervisor state, saturation and settle counts, filter sample,
# next sensor sample, readings used / lost / skipped, records, log entries, pending readings
(I_STATE, I_SAT, I_SETTLE, I_OBS_K, I_NEXT_K, I_UPD, I_LOST, I_SKIP, I_NREC, I_NLOG, I_NQ) = range(11)
NI = 11
# why the ticks stopped
DONE, HOLDING, CHANGE, T_MAX, LEAVES_STICK, FULL = range(6)


@njit(cache=True)
def _estimate(m, xs, Ps, Hs, fp, st, U):
    """The observer's fine estimate at voltage U and its standard deviation (AxisObserver.estimate, fine)."""
    x, P = xs[m], Ps[m]
    n = x.shape[0]
    u_then = st[m, S_U_THEN]
    h = Hs[m].copy()
    h[0, n - 1] = u_then  # the gain error dg, the last state, read at that voltage
    hx = 0.0
    for j in range(n):
        hx += h[0, j] * x[j, 0]
    var = 0.0
    for i in range(n):
        r = 0.0
        for j in range(n):
            r += P[i, j] * h[0, j]
        var += h[0, i] * r
    g = _gain(m, xs, fp)
    x0 = hx + fp[m, F_D] * u_then - g * u_then
    return x0 + g * U, math.sqrt(max(var, 0.0))


@njit(cache=True, inline="always")
def _gain(m, xs, fp):
    """The fine gain learnt in mode m (m/V or rad/V): the one the filter is scaled to, plus dg (its last state)."""
    return fp[m, F_G] + xs[m][xs[m].shape[0] - 1, 0]


@njit(cache=True)
def _pi_tick(m, dt, xs, Ps, Hs, fp, st, ist):
    """(u, e_prev, sat, settle, changes state) of the supervisor's fine tick over dt (s); nothing is stored."""
    U = st[m, S_U]
    x, s = _estimate(m, xs, Ps, Hs, fp, st, U)
    e = fp[m, F_TARGET] - x
    e_prev = st[m, S_E_PREV]
    if math.isnan(e_prev):
        e_prev = e  # bumpless entry
    g = _gain(m, xs, fp)
    u, sat, settle, verdict = pi_tick(U, e, e_prev, g, fp[m, F_DC], fp[m, F_KP], fp[m, F_KI], dt, fp[m, F_SLEW],
                                      fp[m, F_LO], fp[m, F_HI], fp[m, F_TOL], s, ist[m, I_SAT], ist[m, I_SETTLE],
                                      fp[m, F_CHEAP_EXIT] != 0.0)
    change = verdict != NONE
    return u, e, sat, settle, change


@njit(cache=True)
def _hold_ends(t, g, xs, Ps, Hs, fp, st):
    """Session._finished with both modes in hold: a mode's estimate leaves its band, or the run is over."""
    since = -np.inf
    certain = True
    for m in range(2):
        x, s = _estimate(m, xs, Ps, Hs, fp, st, st[m, S_U])
        if not held(st[m, S_U], fp[m, F_TARGET] - x, _gain(m, xs, fp), fp[m, F_LO], fp[m, F_HI], fp[m, F_TOL], s):
            return True  # back to fine
        since = max(since, fp[m, F_HOLD_SINCE])
        certain = certain and s <= g[G_VERIFY] * fp[m, F_TOL]
    return t - since >= g[G_HOLD_TIME] - 1e-12 and certain


@njit(cache=True)
def plant_tick(t, t_next, dt_s, U0, U1, y, offset, p, md, cols):
    """The stick span [t, t_next] of one mode as simulate runs it (samples in cols); (t_out, ok).

    y is advanced to t_next when ok; not ok: the plant reaches the skid condition in the span, or a
    value goes non-finite (simulate's general path takes the span).
    """
    # the modal work vectors of sim._stick (amplitudes, particular solution, state, exponentials): rows
    work = np.zeros((6, md.lam.shape[0]), dtype=np.complex128)
    w, p0, p1, zt, e, E = work[0], work[1], work[2], work[3], work[4], work[5]
    cnt = np.zeros(1)
    t_out, _ = sample_grid(t, t_next, dt_s, 0.0, np.inf)
    L = t_next - t
    r = (U1 - U0) / L if L > 0 else 0.0
    U0s = U0 + r * (t - t)
    muN = p[_MUS] * p[_N]
    yw = y.copy()
    tau, switched, T_end = stick_segment(t, L, yw, U0s, U1, muN, md, w, p0, p1, zt, cnt)
    if switched:
        return t_out, False
    phases = np.empty(t_out.shape[0], dtype=np.int64)
    store(0, y, U0s, _STICK, offset, p, cols, phases, np.zeros((1, NSTATE)))  # the start, as integrate
    stick_samples(t, t_next, 1, t_out, yw, U0s, r, md, w, p0, p1, e, E, zt, _STICK, offset, p, cols, phases)
    state_at(t_next - t, md, w, p0, p1, zt, yw)
    if first_nonfinite(yw) >= 0 or not math.isfinite(T_end):
        return t_out, False
    y[:] = yw
    return t_out, True


@njit(cache=True)
def _deliver(m, t, g, fp, st, ist, qt, qz, ugrid, kb, xs, Ps, Fs, Bs, Hs, Rs, Qss, log_t, log_x, log_s):
    """Hand the fine filter of mode m the pending readings whose latency has passed by t."""
    nq = ist[m, I_NQ]
    lat = g[G_LATENCY]
    j = 0
    while j < nq and qt[m, j] + lat <= t + 1e-12:
        j += 1
    if j == 0:
        return
    dt = g[G_DT]
    tk = qt[m, :j].copy()
    z = qz[m, :j].copy()
    ks = np.empty(j, dtype=np.int64)
    for i in range(j):
        if tk[i] <= fp[m, F_SKID_UNTIL] + 1e-13:
            z[i] = np.nan  # a skid reading: predicted through, counted as skipped, not lost
            ist[m, I_SKIP] += 1
            ist[m, I_LOST] -= 1
        ks[i] = np.int64(np.rint(tk[i] / dt))
    lx = np.empty(j)
    lv = np.empty(j)
    k, used, lost = _fine_span(xs[m], Ps[m], Fs[m], Bs[m], Hs[m], Rs[m], Qss[m], fp[m, F_QB], fp[m, F_SG], dt,
                               fp[m, F_D], ugrid[m], kb[m], ist[m, I_OBS_K], ks, z, -1, lx, lv)
    ist[m, I_OBS_K] = k
    ist[m, I_UPD] += used
    ist[m, I_LOST] += lost
    nl = ist[m, I_NLOG]
    for i in range(j):
        log_t[m, nl + i] = tk[i]
        log_x[m, nl + i] = lx[i]
        log_s[m, nl + i] = math.sqrt(max(lv[i], 0.0))
    ist[m, I_NLOG] = nl + j
    st[m, S_OBS_T] = tk[j - 1]
    st[m, S_U_THEN] = ugrid[m, ks[j - 1] - kb[m]]
    for i in range(j, nq):
        qt[m, i - j] = qt[m, i]
        qz[m, i - j] = qz[m, i]
    ist[m, I_NQ] = nq - j


@njit(cache=True)
def run_ticks(t, n_ticks, g, m_ratio, fp, st, ist, mds, pk, y, noise, drop, nxt0, ugrid, kb, xs, Ps, Fs, Bs, Hs,
              Rs, Qss, qt, qz, rec, kn, log_t, log_x, log_s):  # noqa: C901 - one piece: a tick's steps in order
    """Up to n_ticks ticks from t (s); returns (t reached, why it stopped: DONE ... FULL, ticks run).

    g: the globals G_*; m_ratio: sensor samples per control period;
    fp, st, ist: the per-mode tables above; mds: the two Modal forms; pk: packed parameters (2, NPACK);
    y (2, 5): plant states; noise, drop (2, n): the sensor's draws for samples nxt0[m] on; ugrid (2, n):
    U at samples kb[m] on, filled up to t's sample; xs ... Qss: the fine filters (x, P updated in place);
    qt, qz (2, n): pending readings; rec (2, 4, n): t, position, reading, U of the samples read;
    kn (3, n_ticks + 1): the ticks' instants and each mode's voltage there;
    log_t, log_x, log_s (2, n): the filters' log.
    """
    dt_s, cp, t_max = g[G_DT], g[G_CP], g[G_T_MAX]
    period = m_ratio * dt_s
    nmax = noise.shape[1]
    n_span = int(g[G_HOLD_SPAN] / dt_s) + m_ratio + 3  # samples of the longest span
    u_new = np.zeros(2)
    e_new = np.zeros(2)
    sat_new = np.zeros(2, dtype=np.int64)
    settle_new = np.zeros(2, dtype=np.int64)
    colss = (np.empty((NROWS, n_span)), np.empty((NROWS, n_span)))
    outs = (np.empty(n_span), np.empty(n_span))
    kn[0, 0], kn[1, 0], kn[2, 0] = t, st[0, S_U], st[1, S_U]
    for it in range(n_ticks):
        holding = ist[0, I_STATE] == HOLD and ist[1, I_STATE] == HOLD
        if holding:
            if _hold_ends(t, g, xs, Ps, Hs, fp, st):
                return t, HOLDING, it  # a mode leaves hold, or the run ends: the supervisor's
        on_tick = abs(t / cp - np.rint(t / cp)) < 1e-6
        # Session._tick_after: the next control instant (past a quarter of the hold time when holding)
        t_from = t + g[G_HOLD_SPAN] - cp if holding else t
        t_next = (math.floor(t_from / period + 1e-9) + 1) * m_ratio * dt_s
        if t_next > t_max + 1e-12:
            return t, T_MAX, it
        dt = t_next - t
        for m in range(2):
            u_new[m], e_new[m] = st[m, S_U], st[m, S_E_PREV]
            sat_new[m], settle_new[m] = ist[m, I_SAT], ist[m, I_SETTLE]
            if ist[m, I_STATE] == FINE and on_tick and t >= fp[m, F_FINE_FROM] - 1e-12:
                u, e, sat, settle, change = _pi_tick(m, dt, xs, Ps, Hs, fp, st, ist)
                if change:
                    return t, CHANGE, it
                u_new[m], e_new[m], sat_new[m], settle_new[m] = u, e, sat, settle
        # both plants over the tick; kept only if both stay in stick
        ynew = y.copy()
        n_out = 0
        for m in range(2):
            md = mds[m]
            U0, U1 = st[m, S_U], u_new[m]
            u_ref = max(max(abs(U0), abs(U1)), 1.0)
            if fp[m, F_Q33D33] * u_ref / fp[m, F_RI] > 1e-3:
                return t, LEAVES_STICK, it  # simulate would integrate this stick span by Runge-Kutta
            tt, ok = plant_tick(t, t_next, dt_s, U0, U1, ynew[m], fp[m, F_OFFSET], pk[m], md, colss[m])
            if not ok:
                return t, LEAVES_STICK, it
            n_out = tt.shape[0]
            outs[m][:n_out] = tt
            # the readings need draws and room
            k_last = np.int64(np.rint(tt[n_out - 1] / dt_s))
            if k_last - nxt0[m] >= nmax or ist[m, I_NREC] + n_out > rec.shape[2] or \
                    ist[m, I_NQ] + n_out > qt.shape[1] or k_last - kb[m] >= ugrid.shape[1]:
                return t, FULL, it
        # commit the tick
        y[:, :] = ynew
        for m in range(2):
            U0, U1 = st[m, S_U], u_new[m]
            st[m, S_U], st[m, S_E_PREV] = U1, e_new[m]
            ist[m, I_SAT], ist[m, I_SETTLE] = sat_new[m], settle_new[m]
            cols = colss[m]
            tt = outs[m]
            n = n_out
            # U seen by the filter at the samples of (t, t_next] (DriveLog.voltage_grid, to the bit)
            xp = np.array((t, t_next))
            fpu = np.array((U0, U1))
            for k in range(np.int64(math.floor(t / dt_s)) - 1, np.int64(math.floor(t_next / dt_s)) + 2):
                tk = k * dt_s
                if t - 1e-13 < tk <= t_next + 1e-13:  # the record's samples, with DriveLog's tolerance
                    ugrid[m, k - kb[m]] = _interp(min(tk, t_next), xp, fpu)
            for io in range(n):
                k = np.int64(np.rint(tt[io] / dt_s))
                if not (k >= ist[m, I_NEXT_K] and tt[io] == k * dt_s):
                    continue
                j = k - nxt0[m]
                z = cols[ROW_POS, io] + fp[m, F_NOISE] * noise[m, j]
                q = fp[m, F_LSB]
                if q > 0:
                    z = q * np.rint(z / q)
                if drop[m, j] < fp[m, F_DROP]:
                    z = np.nan
                r = ist[m, I_NREC]
                rec[m, 0, r] = tt[io]
                rec[m, 1, r] = cols[ROW_POS, io]
                rec[m, 2, r] = z
                rec[m, 3, r] = cols[ROW_U, io]
                ist[m, I_NREC] = r + 1
                nq = ist[m, I_NQ]
                qt[m, nq] = tt[io]
                qz[m, nq] = z
                ist[m, I_NQ] = nq + 1
                ist[m, I_NEXT_K] = k + 1
            st[m, S_LAST_POS] = cols[ROW_POS, n - 1]
            st[m, S_U_END] = cols[ROW_U, n - 1]
        t = t_next
        kn[0, it + 1], kn[1, it + 1], kn[2, it + 1] = t, st[0, S_U], st[1, S_U]
        for m in range(2):
            _deliver(m, t, g, fp, st, ist, qt, qz, ugrid, kb, xs, Ps, Fs, Bs, Hs, Rs, Qss, log_t, log_x, log_s)
    return t, DONE, n_ticks
