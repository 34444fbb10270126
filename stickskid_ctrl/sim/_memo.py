"""Skids reused: a skid that starts as one already integrated in the run is copied, not integrated again.

Private, read by the compiled integrator (``_engine``). The plant's right-hand
side does not depend on the position of the contact centre (it is carried
as an offset) nor on the time but through the drive, and a skid's first
step is chosen from its onset's state alone (``_dopri.initial_step``). So two
skids that start from the same state (phi, phi_dot, dx_C, dx_C_dot, a) with
the same sign of sliding and the same drive ahead of them (the same voltage
and slope at the onset, the same knots at the same times after it) are the
same skid shifted in time and position. Under a periodic drive the plant
settles on a periodic orbit (the layer's ringing decays between skids), so
after a few periods every skid is one already seen.

The kernel keeps :data:`NSLOT` recorded skids (one is recorded from each
onset that matches none; the oldest is overwritten). A recording holds the
onset's key, the accepted steps (start, length, end and what makes their
samples: a Runge-Kutta step's dense output, an exponential step's
description, ``_stiff``), the events up to and including the re-stick, and
the state after it. A skid is reused when its key agrees with a
recording's within :data:`KAPPA` times the integrator's own error scale,
state by state (atol_i + rtol |y_i|), and the drive's knots agree in time
within KAPPA rtol of the skid's duration, and within what moves the drive
across a knot's change of slope by no more than the voltages' tolerance
(plus 16 units in the last place of the onset's time: the knots of a
periodic drive repeat only to rounding), and in voltage within KAPPA rtol
of the run's largest drive voltage; of the recordings that match, the
nearest is copied. What
differs from a fresh integration is then that mismatch carried through the
skid: a tenth of what the error control lets each of its steps commit.
Against a reference at a tolerance a thousand times tighter, reused runs
are as accurate as fresh ones (``tests/sim/test_reuse.py``; over 40
periods of the dynamic set, the paper set and twelve wide-box plants in
both modes, at most 1.06 times the fresh run's error; with KAPPA = 1 the
dynamic set's error grows fivefold). Samples inside a reused skid come
from its recorded steps as a fresh run makes them. A plant whose stick
phase rings undamped (the paper set's quasi-static layer) never starts two
skids from exactly the same state; settled, each of its onsets is within
0.02 of the error scale (median; 0.17 at most) of an earlier one.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..model.plant import NSTATE, SKID
from ._dopri import dense_coefficients, drive_at, segment, slope
from ._output import grow, store
from ._stiff import NX, state_in_step

#: Recorded skids kept per run.
NSLOT = 4
#: A key's mismatch allowed, as a fraction of the integrator's error scale.
KAPPA = 0.1
#: Drive knots a recorded skid may span (from its onset to its re-stick).
NKNOT = 16
#: Steps (and events) a recording keeps at rtol 1e-6 and above; a longer skid is integrated each
#: time (the arrays have a fixed size, so that the integrator's loop never reassigns them: that
#: alone cost it 15-25 %; a skid of two per slope in the wide box takes 589 steps, the paper set's
#: 460). 4 slots of 768: 0.8 MB a run. See :func:`capacity` for tighter tolerances.
CAP = 768

_n = NSTATE
# header columns of a slot: the key, then the outcome
(H_VALID, H_NSTEP, H_NEV, H_NKNOT, H_SREF, H_U, H_R, H_AGE, H_DUR, H_PHASE, H_OFF, H_SREF1, H_T1,
 H_H1) = range(14)
H_Y0 = 14  # the onset's state, NSTATE columns
H_Y1 = H_Y0 + _n  # the state after the re-stick
H_K1 = H_Y1 + _n  # the rate after the re-stick (the Runge-Kutta stick path's first stage)
NHEAD = H_K1 + _n
# columns of a recorded step: start, length, end (relative to the onset), its kind, then for a
# Runge-Kutta step its dense output (per state, its interpolant's 5 coefficients in theta), for an
# exponential step (``_stiff``) the NX numbers that describe it
C_T, C_H, C_TN, C_KIND, C_C = 0, 1, 2, 3, 4
RK, EXPONENTIAL = 0.0, 1.0
NSTEPCOL = C_C + 5 * _n
assert NX <= 5 * _n
_EPS = np.finfo(np.float64).eps
_SKID = int(SKID)


class Log(NamedTuple):
    """A run's recordings: headers (NSLOT, NHEAD), knots (NSLOT, NKNOT, 2), steps and events.

    A run that may record is given its own Log (:func:`fresh`, or
    :func:`copied` from the one its initial state carries), so that a state
    continued twice gives the same run; a run that may only reuse (too
    short to record) reads the carried one and leaves it as it is.
    """

    hd: np.ndarray
    kn: np.ndarray
    stp: np.ndarray  #: (NSLOT, cap, NSTEPCOL)
    evs: np.ndarray  #: (NSLOT, cap, 4)


def capacity(rtol):
    """Steps a recording keeps in a run at `rtol`: CAP, times (1e-6 / rtol)^(1/5) below 1e-6 (a
    Dormand-Prince skid's steps grow so; the paper set's long skid takes 460 at 1e-6, 751 at 1e-7)."""
    return int(math.ceil(CAP * max(1.0, (1e-6 / rtol) ** 0.2)))


def fresh(cap=CAP):
    """A Log with no recording and room for `cap` steps and events a slot."""
    return Log(np.zeros((NSLOT, NHEAD)), np.zeros((NSLOT, NKNOT, 2)), np.empty((NSLOT, cap, NSTEPCOL)),
               np.empty((NSLOT, cap, 4)))


EMPTY = fresh(0)  # a run given it neither records (no room) nor finds anything (no slot valid): never written


@njit(cache=True, error_model="numpy")
def _copy_used(hd, stp, evs, stp2, evs2):
    for s in range(NSLOT):
        stp2[s, :int(hd[s, H_NSTEP])] = stp[s, :int(hd[s, H_NSTEP])]
        evs2[s, :int(hd[s, H_NEV])] = evs[s, :int(hd[s, H_NEV])]


def copied(log, cap=CAP):
    """A Log of its own with `log`'s recordings (their used rows copied) and room for `cap` a slot."""
    cap = max(cap, log.stp.shape[1])
    new = Log(log.hd.copy(), log.kn.copy(), np.empty((NSLOT, cap, NSTEPCOL)), np.empty((NSLOT, cap, 4)))
    _copy_used(log.hd, log.stp, log.evs, new.stp, new.evs)
    return new


def compact(log):
    """`log`'s valid recordings in arrays just large enough (what a final state carries), or None (none).

    A list of results then grows by what its runs recorded, not by the recorder's full arrays
    (0.8 MB) per run: 45 kB on the dynamic set, 480 kB on the paper set (hundreds of steps
    a skid).
    """
    valid = log.hd[:, H_VALID] != 0.0
    if not valid.any():
        return None
    rows = int(max(np.max(log.hd[valid, H_NSTEP]), np.max(log.hd[valid, H_NEV])))
    hd = log.hd.copy()
    hd[~valid] = 0.0
    new = Log(hd, log.kn.copy(), np.empty((NSLOT, rows, NSTEPCOL)), np.empty((NSLOT, rows, 4)))
    _copy_used(hd, log.stp, log.evs, new.stp, new.evs)
    return new


def carried(state, signature):
    """The Log `state` carries if it was recorded with `signature` (else None)."""
    skids = getattr(state, "_skids", None)
    if skids is not None and skids[0] == signature:
        return skids[1]
    return None


@njit(cache=True, error_model="numpy")
def _knots_match(kn, s, nk, kt, ku, k, t, dur, rtol, uscale):
    # knots k+1 ... k+nk of this run at the recorded times after the onset t and voltages; a knot's
    # time within KAPPA rtol of the skid's duration, and within what moves the drive by no more than
    # the voltages' tolerance across the knot's change of slope
    if k + nk >= kt.shape[0]:
        return False
    utol = KAPPA * rtol * uscale
    ttol = KAPPA * rtol * dur
    for j in range(nk):
        i = k + 1 + j
        # the slope after the knot (none known past the run's last knot) less the slope before it
        dr = abs((slope(kt, ku, i) if i + 1 < kt.shape[0] else 0.0) - slope(kt, ku, i - 1))
        tt = min(ttol, utol / dr) if dr > 0.0 else ttol
        if abs((kt[i] - t) - kn[s, j, 0]) > tt + 16.0 * _EPS * abs(t):
            return False
        if abs(ku[i] - kn[s, j, 1]) > utol:
            return False
    return True


@njit(cache=True, error_model="numpy")
def find(hd, kn, t, y, s_ref, U, r, kt, ku, k, rtol, atol, uscale):
    """The slot recorded from an onset like this one at t (state y, drive segment k at U, slope r), or -1.

    Of the slots that match, the one whose onset is nearest (the largest of the states' mismatches
    in units of the error scale). `uscale` (V) is the drive's largest magnitude in the run, the
    scale of its voltages' tolerance.
    """
    best, best_m = -1, math.inf
    for s in range(NSLOT):
        if hd[s, H_VALID] == 0.0 or hd[s, H_SREF] != s_ref:
            continue
        m = 0.0
        for i in range(_n):
            d = abs(y[i] - hd[s, H_Y0 + i]) / (atol[i] + rtol * abs(y[i]))
            if not d <= m:  # (a NaN stays: it matches nothing)
                m = d
        if not (m <= KAPPA and m < best_m):
            continue
        ok = abs(r - hd[s, H_R]) <= KAPPA * rtol * abs(r)
        ok = ok and abs(U - hd[s, H_U]) <= KAPPA * rtol * uscale + abs(r) * 16.0 * _EPS * abs(t)
        if ok and _knots_match(kn, s, int(hd[s, H_NKNOT]), kt, ku, k, t, hd[s, H_DUR], rtol, uscale):
            best, best_m = s, m
    return best


@njit(cache=True, error_model="numpy")
def start(hd, s, y, s_ref, U, r):
    """Begin a recording in slot s at an onset (the slot is invalid until :func:`finish`)."""
    age = 0.0
    for j in range(NSLOT):
        age = max(age, hd[j, H_AGE])
    hd[s, H_VALID] = 0.0
    hd[s, H_NSTEP] = 0.0
    hd[s, H_NEV] = 0.0
    hd[s, H_AGE] = age + 1.0
    hd[s, H_SREF] = s_ref
    hd[s, H_U] = U
    hd[s, H_R] = r
    for i in range(_n):
        hd[s, H_Y0 + i] = y[i]


@njit(cache=True, error_model="numpy")
def oldest(hd):
    """The slot to record into next: an empty one, else the least recently recorded."""
    best = 0
    for s in range(NSLOT):
        if hd[s, H_AGE] < hd[best, H_AGE]:
            best = s
    return best


@njit(cache=True, inline="always", error_model="numpy")
def _new_step(stp, hd, s, t_rel, h, tn_rel, kind):
    # the next row of slot s, its start, length, end and kind written; its index
    m = int(hd[s, H_NSTEP])
    stp[s, m, C_T] = t_rel
    stp[s, m, C_H] = h
    stp[s, m, C_TN] = tn_rel
    stp[s, m, C_KIND] = kind
    hd[s, H_NSTEP] = m + 1
    return m


@njit(cache=True, error_model="numpy")
def add_step(stp, hd, s, t_rel, h, tn_rel, y, K):
    """Record an accepted Runge-Kutta step (room is the caller's: see :func:`room`)."""
    m = _new_step(stp, hd, s, t_rel, h, tn_rel, RK)
    for i in range(_n):
        c0, c1, c2, c3, c4 = dense_coefficients(y, K, h, i)
        stp[s, m, C_C + 5 * i] = c0
        stp[s, m, C_C + 5 * i + 1] = c1
        stp[s, m, C_C + 5 * i + 2] = c2
        stp[s, m, C_C + 5 * i + 3] = c3
        stp[s, m, C_C + 5 * i + 4] = c4


@njit(cache=True, error_model="numpy")
def add_exponential_step(stp, hd, s, t_rel, h, tn_rel, xs):
    """Record an accepted exponential step, `xs` its description (``_stiff.X_*``; room: see :func:`room`)."""
    m = _new_step(stp, hd, s, t_rel, h, tn_rel, EXPONENTIAL)
    for j in range(NX):
        stp[s, m, C_C + j] = xs[j]


@njit(cache=True, error_model="numpy")
def add_event(evs, hd, s, t_rel, T_before, T_after, kind):
    """Record an event of the skid."""
    m = int(hd[s, H_NEV])
    evs[s, m, 0] = t_rel
    evs[s, m, 1] = T_before
    evs[s, m, 2] = T_after
    evs[s, m, 3] = kind
    hd[s, H_NEV] = m + 1


@njit(cache=True, error_model="numpy")
def room(stp, hd, s):
    """Whether the slot's logs have room for one more step and event."""
    return max(hd[s, H_NSTEP], hd[s, H_NEV]) < stp.shape[1]


@njit(cache=True, error_model="numpy")
def finish(hd, kn, s, t_rel, y, phase, off_rel, s_ref, T_after, h, K0, kt, ku, k_on, t_on):
    """Close the recording at the re-stick (t_on + t_rel): its outcome and the knots it spans."""
    # the knots after the onset up to the first at or after the re-stick
    nk = 0
    t_fin = t_on + t_rel
    while k_on + 1 + nk < kt.shape[0]:
        if nk == NKNOT:
            return  # spans too many knots: left invalid
        kn[s, nk, 0] = kt[k_on + 1 + nk] - t_on
        kn[s, nk, 1] = ku[k_on + 1 + nk]
        nk += 1
        if kt[k_on + nk] >= t_fin:
            break
    if nk == 0 or kt[k_on + nk] < t_fin:
        return  # the run ends before a knot after the re-stick: the drive ahead is not known
    hd[s, H_NKNOT] = nk
    hd[s, H_DUR] = t_rel
    hd[s, H_PHASE] = phase
    hd[s, H_OFF] = off_rel
    hd[s, H_SREF1] = s_ref
    hd[s, H_T1] = T_after
    hd[s, H_H1] = h
    for i in range(_n):
        hd[s, H_Y1 + i] = y[i]
        hd[s, H_K1 + i] = K0[i]
    hd[s, H_VALID] = 1.0 if math.isfinite(t_rel + off_rel + h) else 0.0


@njit(cache=True, error_model="numpy")
def replay_samples(stp, hd, s, t, io, t_out, kt, ku, k, offset, p, cols, phases, dtmp, yint):
    """Store the samples in the recorded skid after the onset at t, from its steps as a fresh run makes them
    (a Runge-Kutta step's dense output, an exponential step's ``_stiff.state_in_step``); the new io."""
    t_fin = t + hd[s, H_DUR]
    m = 0
    nst = int(hd[s, H_NSTEP])
    while io < t_out.shape[0] and t_out[io] <= t_fin and m < nst:
        if t_out[io] > t + stp[s, m, C_TN]:
            m += 1
            continue
        if stp[s, m, C_KIND] == EXPONENTIAL:
            state_in_step(t_out[io] - (t + stp[s, m, C_T]), stp[s, m, C_C:C_C + NX], p, yint, dtmp)
        else:
            th = (t_out[io] - (t + stp[s, m, C_T])) / stp[s, m, C_H]
            for i in range(_n):
                c = C_C + 5 * i
                yint[i] = stp[s, m, c] + th * (stp[s, m, c + 1] + th * (stp[s, m, c + 2] + th * (
                    stp[s, m, c + 3] + th * stp[s, m, c + 4])))
        k, k0, u0, r = segment(kt, ku, k, t_out[io])
        store(io, yint, drive_at(t_out[io], False, k0, u0, r), _SKID, offset, p, cols, phases, dtmp)
        io += 1
    return io


@njit(cache=True, error_model="numpy")
def replay_events(evs, hd, s, t, ev_f, ev_k, nev, max_events):
    """Append the recorded skid's events after the onset at t to the run's buffers; (ev_f, ev_k, nev)."""
    for m in range(int(hd[s, H_NEV])):
        if nev == ev_k.shape[0]:
            ev_f, ev_k = grow(ev_f[:, :nev], ev_k[:nev], min(2 * nev, max_events))
        ev_f[0, nev] = t + evs[s, m, 0]
        ev_f[1, nev] = evs[s, m, 1]
        ev_f[2, nev] = evs[s, m, 2]
        ev_k[nev] = int(evs[s, m, 3])
        nev += 1
    return ev_f, ev_k, nev


@njit(cache=True, error_model="numpy")
def replay_end(hd, s, t, offset, y, K):
    """The state after the recorded skid's re-stick: y and K[0] set; (t, phase, offset, s_ref, T, h)."""
    for i in range(_n):
        y[i] = hd[s, H_Y1 + i]
        K[0, i] = hd[s, H_K1 + i]
    return (t + hd[s, H_DUR], int(hd[s, H_PHASE]), offset + hd[s, H_OFF], hd[s, H_SREF1], hd[s, H_T1],
            hd[s, H_H1])
