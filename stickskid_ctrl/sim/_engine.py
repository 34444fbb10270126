"""Compiled hybrid integrator: Dormand-Prince 5(4) with phase-switch location.

Private: :func:`stickskid_ctrl.simulate` is the public entry point and calls
:func:`run`. The stepping is scipy's RK45 formula, compiled (``_dopri``),
with these additions:

* the drive's kinks (its knots) and the end time are stepped onto exactly, so
  each step lies in one affine drive segment, known, never searched;
* after each accepted step the switching rules of docs/model.md §8 are checked
  (``_events``): stick -> skid when |T| reaches mu_s N, skid -> stick when
  V_I = rs phi_dot crosses zero and the stick demand is within mu_s N; the
  instant is located on the step's dense output and the state there computed
  by a fresh step;
* samples are interpolated at the requested times with the dense output
  (``_output``);
* in stick, when the caller supplies the modal form of the stick phase
  linearised about phi = 0, each drive segment is propagated exactly
  (``_stick``);
* a skid that starts as one integrated earlier in the run (the same state
  and drive ahead, within a fraction of the error scale) is copied from its
  recording instead of integrated again (``_memo``).

A non-finite value (state, derivative or drive) ends the run with status
:data:`NONFINITE` and the state and time where it appeared. The kernels are
compiled with numba's numpy error model: a division by zero gives inf or nan
(and so that status) instead of raising, and costs no test per division.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..model.plant import NPACK, NSTATE, PACK_INDEX, STICK
from . import _dopri
from ._dopri import dense_state, drive_at, error_ratio, initial_step, rhs_row, rk_step, segment, stage_voltages
from . import _memo
from ._events import ONSET, RESTICK, apply_switch, event_value, first_nonfinite, locate_in_step, step_to_root
from ._output import NROWS, grow, store
from ._stick import state_at, stick_samples, stick_segment
from ._stiff import ACCEPTED, ENTRY, HANDED_BACK, NX, coulomb_speed, coulomb_step

_N, _MUS, _RS = PACK_INDEX["N"], PACK_INDEX["mu_s"], PACK_INDEX["rs"]
_STICK = int(STICK)  # a plain integer inside the kernel

# status codes
OK, MAX_EVENTS, MAX_STEPS, STEP_TOO_SMALL, NONFINITE = 0, 1, 2, 3, 4
# entries of the stats vector
(S_NFEV, S_NACCEPT, S_NREJECT, S_NROOT, S_NEVENTS, S_STATUS, S_NSAMPLES, S_NLIN, S_BAD_STATE, S_BAD_T0,
 S_BAD_T1, S_NREUSED) = range(12)
NSTATS = 12
#: Consecutive non-finite trial steps (each a fifth of the last) before a run gives up.
MAX_NONFINITE_TRIES = 8


class Problem(NamedTuple):
    """What the kernel integrates: the plant, the drive, the tolerances and limits."""

    p: np.ndarray  #: packed parameters, order plant.PACK_FIELDS
    kt: np.ndarray  #: drive knot times (s), non-decreasing, kt[0] = start, kt[-1] = end
    ku: np.ndarray  #: drive voltage at the knots (V)
    py: bool  #: the drive is the Python callable on this thread's stack (kt, ku: the ends only)
    rtol: float
    atol: np.ndarray  #: per state, shape (NSTATE,)
    max_step: float  #: s
    max_events: int
    max_steps: int
    coulomb: bool = False  #: exponential steps in the skid's Coulomb regime (``_stiff``; a static dx_C only)
    reuse: int = 0  #: 1: a skid like one recorded is copied (``_memo``; not with py); 2: and skids are recorded


class Modal(NamedTuple):
    """The modal form of the linear stick phase (see ``_stick``); ``use`` False: none."""

    use: bool
    lam: np.ndarray  #: (na,) the modes kept (one of each conjugate pair, ``_setup.conjugate_halves``)
    V: np.ndarray  #: (ns, na): active states = Re(V @ z)
    Vinv: np.ndarray  #: (na, ns): z = Vinv @ active states
    beta: np.ndarray  #: (na,) the input in modal coordinates
    Cout: np.ndarray  #: (3, na): T, dx_C, dx_C_dot = Re(Cout @ z) + Dout U
    Dout: np.ndarray  #: (3,)
    act: np.ndarray  #: (ns,) indices of the active states in the state vector (phi, phi_dot first)
    dtmin: float
    weight: np.ndarray  #: (na,) 2 for a mode standing for its conjugate pair, else 1 (already in V, Cout)


class Start(NamedTuple):
    """The state a run starts from (the fields of PlantState the kernel needs)."""

    t: float
    y: np.ndarray
    phase: int
    offset: float
    h: float
    s_ref: float


class Samples(NamedTuple):
    """Output buffers: times (s), an (NROWS, n) array of rows ``_output.ROWS``, the phase."""

    t: np.ndarray
    cols: np.ndarray
    phases: np.ndarray


NO_MODAL = Modal(False, np.ones(1, dtype=np.complex128), np.ones((1, 1), dtype=np.complex128),
                 np.ones((1, 1), dtype=np.complex128), np.ones(1, dtype=np.complex128),
                 np.ones((3, 1), dtype=np.complex128), np.zeros(3), np.zeros(1, dtype=np.int64), 1.0, np.ones(1))


@njit(cache=True, error_model="numpy")
def _first_bad(K, ynew):
    # the state whose rate (stage by stage) or whose new value first went non-finite
    for j in range(K.shape[0]):
        for i in range(K.shape[1]):
            if not math.isfinite(K[j, i]):
                return i
    return max(first_nonfinite(ynew), 0)


@njit(cache=True, error_model="numpy")
def integrate(pb, md, st, smp, mm):  # noqa: C901 - the hybrid loop: one piece, its branches documented inline
    """Integrate the hybrid plant from st.t to pb.kt[-1].

    Returns ((t, y, phase, offset, h, s_ref, recorded skids) at the end,
    event times and T before / after (3, n), event kinds (n,), stats (see
    S_*)). Samples are written into smp at the times smp.t (sorted, within
    the run). `mm` is the :class:`_memo.Log` of recorded skids the run reads
    and (``pb.reuse == 2``) records into, in place.
    """
    n = NSTATE
    p, kt, ku, py, rtol, atol = pb.p, pb.kt, pb.ku, pb.py, pb.rtol, pb.atol
    t_out, cols, phases = smp.t, smp.cols, smp.phases
    nout = t_out.shape[0]
    t_end = kt[kt.shape[0] - 1]
    y = st.y.copy()
    phase, offset, s_ref, h_prop = st.phase, st.offset, st.s_ref, st.h
    K = np.zeros((7, n))
    Kt = np.zeros((7, n))
    ynew = np.zeros(n)
    ys = np.zeros(n)
    yint = np.zeros(n)
    dtmp = np.zeros((1, n))
    xs = np.zeros(NX)  # an exponential step's description (_stiff)
    q = np.zeros(7)
    Us = np.zeros(7)
    na = md.lam.shape[0]
    w = np.zeros(na, dtype=np.complex128)
    p0 = np.zeros(na, dtype=np.complex128)
    p1 = np.zeros(na, dtype=np.complex128)
    zt = np.zeros(na, dtype=np.complex128)
    e = np.zeros(na, dtype=np.complex128)
    E = np.zeros(na, dtype=np.complex128)
    cnt = np.zeros(1)
    stats = np.zeros(NSTATS)
    # skids recorded (slot rec, from the onset at t_on in segment k_on, offset off_on) and reused
    reuse = pb.reuse > 0 and not py
    record = reuse and pb.reuse == 2 and mm.stp.shape[1] > 0  # mm is this run's own: it may be written
    hd, kn, stp, evs = mm.hd, mm.kn, mm.stp, mm.evs
    uscale = 0.0  # the drive's largest magnitude (V), the scale of the knots' voltages in a recording's key
    for j in range(ku.shape[0]):
        uscale = max(uscale, abs(ku[j]))
    rec, t_on, k_on, off_on = -1, 0.0, 0, 0.0
    cap = max(1, min(pb.max_events, 16 + 2 * kt.shape[0]))
    ev_f = np.empty((3, cap))
    ev_k = np.empty(cap, dtype=np.int64)
    nev = 0
    muN = p[_MUS] * p[_N]
    vc = coulomb_speed(p) if pb.coulomb and not py else math.inf  # _stiff's regime: abs(V) >= vc
    nev_seen, armed, miss, wait, h_c = 0, True, 0, 0, st.h
    t = st.t
    k, ts, u0, r = segment(kt, ku, 0, t)
    status = OK
    bad = first_nonfinite(y)
    if bad >= 0:
        status = NONFINITE
        stats[S_BAD_STATE], stats[S_BAD_T0], stats[S_BAD_T1] = bad, t, t
    T_cur = rhs_row(t, y, phase, p, py, ts, u0, r, K, 0)
    nfev = 1
    naccept = 0
    nreject = 0
    nroot = 0
    n_bad_tries = 0
    io = 0
    while io < nout and t_out[io] <= t:
        store(io, y, drive_at(t, py, ts, u0, r), phase, offset, p, cols, phases, dtmp)
        io += 1
    while status == OK and t < t_end:
        if naccept + nreject + cnt[0] >= pb.max_steps:  # trial steps and the exact stick path's evaluations
            status = MAX_STEPS
            break
        if kt[k + 1] <= t:
            k, ts, u0, r = segment(kt, ku, k, t)
        t_stop = kt[k + 1]
        if phase != _STICK and vc < math.inf:
            # the skid in the Coulomb regime: exponential steps (_stiff) while abs(V) >= vc, a stretch
            # at a time; after a step handed back, tried again 8, 16, ... 128 Runge-Kutta trials later
            # (the count starts afresh at each onset)
            sv = s_ref * y[1] * p[_RS]
            if nev != nev_seen:  # a new skid or half-cycle: nothing carried over (a continued run is the same)
                nev_seen, h_c, armed = nev, h_prop, True
                if ev_k[nev - 1] == 1:  # an onset
                    miss, wait = 0, 0
            if sv < vc * (1.0 + ENTRY):
                armed = True
            if wait > 0:
                wait -= 1
            elif armed and sv >= vc * (1.0 + ENTRY):
                out, t_new, h_c, io, T_new, nf, na_, nr_ = coulomb_step(
                    t, min(h_c, pb.max_step), t_stop, y, s_ref, ts, u0, r, p, rtol, atol, vc, t_out, io, cols,
                    phases, offset, K, ys, dtmp, xs)
                nfev += nf
                naccept += na_
                nreject += nr_
                if out != HANDED_BACK:
                    if rec >= 0:
                        if _memo.room(stp, hd, rec):
                            _memo.add_exponential_step(stp, hd, rec, t - t_on, t_new - t, t_new - t_on, xs)
                        else:
                            rec = -1
                    t = t_new
                    T_cur = T_new
                    miss = 0
                    armed = out == ACCEPTED  # EXITED: the next try after abs(V) has dipped
                    continue
                miss = min(miss + 1, 5)
                wait = 4 << miss
        switched = False
        T_end = 0.0
        if md.use and phase == _STICK:
            # exact linear stick over the rest of the segment, or up to |T| = mu_s N
            U0 = u0 + r * (t - ts)
            tau, switched, T_end = stick_segment(t, t_stop - t, y, U0, ku[k + 1], muN, md, w, p0, p1, zt, cnt,
                                                 float(pb.max_steps - naccept - nreject))
            if not switched and tau < t_stop - t:
                status = MAX_STEPS  # the budget ran out inside the segment; the state stays at t
                break
            t_new = t + tau if switched else t_stop
            io0 = io
            io = stick_samples(t, t_new, io, t_out, y, U0, r, md, w, p0, p1, e, E, zt, phase, offset, p, cols,
                               phases)
            nfev += io - io0
            state_at(t_new - t, md, w, p0, p1, zt, y)
            bad = first_nonfinite(y)
            if bad >= 0 or not math.isfinite(T_end):
                status = NONFINITE
                stats[S_BAD_STATE], stats[S_BAD_T0], stats[S_BAD_T1] = bad, t, t_new  # -1: T
                break
            t = t_new
        else:
            h = min(h_prop, pb.max_step)
            hit = False
            if t + h >= t_stop or t_stop - (t + h) < 1e-9 * h:
                h = t_stop - t
                hit = True
            if h <= 1e-18 + 1e-14 * abs(t):
                if hit:
                    t = t_stop
                    continue
                # shrinking onto a non-finite value is that value's fault, not the step size's
                status = NONFINITE if n_bad_tries > 0 else STEP_TOO_SMALL
                break
            stage_voltages(t, h, py, ts, u0, r, Us)
            T_end = rk_step(y, h, phase, p, Us, K, ynew, ys)
            nfev += 6
            err = error_ratio(y, ynew, K, h, rtol, atol)
            if err > 1.0:
                nreject += 1
                h_prop = h * max(0.2, 0.9 * err ** -0.2)  # a fifth when the trial is not finite
                if not math.isfinite(err):
                    n_bad_tries += 1
                    stats[S_BAD_STATE], stats[S_BAD_T0], stats[S_BAD_T1] = _first_bad(K, ynew), t, t + h
                    if n_bad_tries >= MAX_NONFINITE_TRIES:
                        status = NONFINITE
                        break
                continue
            n_bad_tries = 0
            naccept += 1
            fac = 10.0 if err == 0.0 else min(10.0, max(0.2, 0.9 * err ** -0.2))
            h_next = h * fac
            if hit:
                h_next = max(h_next, h_prop)
            g1 = event_value(phase, T_end, ynew[1], s_ref, muN)
            theta_ev = 1.0
            if g1 <= 0.0:
                switched = True
                g0 = event_value(phase, T_cur, y[1], s_ref, muN)
                th = locate_in_step(t, y, h, K, g0, g1, phase, p, py, ts, u0, r, s_ref, muN, q, yint, dtmp)
                theta_ev, T_end, nst = step_to_root(t, y, h, th, g0, K, Kt, ynew, ys, Us, phase, p, py, ts, u0,
                                                    r, muN)
                nfev += 6 * nst
                nroot += nst
                h_next = min(h_next, max(h * theta_ev, 1e-3 * h))
            t_new = t + theta_ev * h
            # samples in (t, t_new] from the dense output of this step
            while io < nout and t_out[io] <= t_new:
                dense_state((t_out[io] - t) / h, y, K, h, q, yint)
                store(io, yint, drive_at(t_out[io], py, ts, u0, r), phase, offset, p, cols, phases, dtmp)
                nfev += 1
                io += 1
            if rec >= 0:
                if _memo.room(stp, hd, rec):
                    _memo.add_step(stp, hd, rec, t - t_on, h, t_new - t_on, y, K)
                else:
                    rec = -1  # too long a skid to record: the slot stays empty
            t = t_new
            for i in range(n):
                y[i] = ynew[i]
            h_prop = h_next
            if not switched:
                for i in range(n):
                    K[0, i] = K[6, i]
                T_cur = T_end
        if switched:
            kind, phase, offset, s_ref, T_cur, nf = apply_switch(t, y, T_end, phase, offset, p, py, ts, u0, r,
                                                                 muN, K, dtmp)
            nfev += nf
            if nev >= pb.max_events:
                status = MAX_EVENTS
                break
            if nev == cap:
                cap = min(2 * cap, pb.max_events)
                ev_f, ev_k = grow(ev_f[:, :nev], ev_k[:nev], cap)
            ev_f[0, nev] = t
            ev_f[1, nev] = T_end
            ev_f[2, nev] = T_cur
            ev_k[nev] = kind
            nev += 1
            if rec >= 0:
                if not _memo.room(stp, hd, rec):
                    rec = -1
                else:
                    _memo.add_event(evs, hd, rec, t - t_on, T_end, T_cur, kind)
                    if kind == RESTICK:
                        _memo.finish(hd, kn, rec, t - t_on, y, phase, offset - off_on, s_ref, T_cur, h_prop, K[0],
                                     kt, ku, k_on, t_on)
                        rec = -1
            if reuse and kind == ONSET:
                U_on = u0 + r * (t - ts)
                sl = _memo.find(hd, kn, t, y, s_ref, U_on, r, kt, ku, k, rtol, atol, uscale)
                if sl >= 0 and t + hd[sl, _memo.H_DUR] < t_end and nev + hd[sl, _memo.H_NEV] <= pb.max_events:
                    # the skid recorded from this onset, shifted to t and the offset here
                    io0 = io
                    io = _memo.replay_samples(stp, hd, sl, t, io, t_out, kt, ku, k, offset, p, cols, phases, dtmp,
                                              yint)
                    nfev += io - io0
                    ev_f, ev_k, nev = _memo.replay_events(evs, hd, sl, t, ev_f, ev_k, nev, pb.max_events)
                    cap = ev_k.shape[0]
                    t, phase, offset, s_ref, T_cur, h_prop = _memo.replay_end(hd, sl, t, offset, y, K)
                    stats[S_NREUSED] += 1
                else:
                    # integrated: its first step from its onset's state alone, and recorded
                    h_prop = initial_step(t, y, phase, p, py, ts, u0, r, rtol, atol, K, ys)
                    nfev += 1
                    if record:
                        rec = sl if sl >= 0 else _memo.oldest(hd)
                        _memo.start(hd, rec, y, s_ref, U_on, r)
                        t_on, k_on, off_on = t, k, offset
    stats[S_NFEV] = nfev
    stats[S_NACCEPT] = naccept
    stats[S_NREJECT] = nreject
    stats[S_NROOT] = nroot
    stats[S_NEVENTS] = nev
    stats[S_STATUS] = status
    stats[S_NSAMPLES] = io
    stats[S_NLIN] = cnt[0]
    return (t, y, phase, offset, h_prop, s_ref, mm), ev_f[:, :nev], ev_k[:nev], stats


def _check(name, a, shape, dtype):
    if not isinstance(a, np.ndarray) or a.dtype != dtype or a.shape != shape or not a.flags.c_contiguous:
        got = (getattr(a, "shape", None), getattr(a, "dtype", type(a).__name__))
        raise ValueError(f"kernel argument `{name}` must be a C-contiguous {dtype} array of shape {shape}, "
                         f"got {got}")


_CHECKED_MODALS = {}  # id -> the Modal itself (kept, so that its id is not reused)


def _check_modal(md):
    # A Modal comes from set-up's cache: check each one once, not on every short span.
    if _CHECKED_MODALS.get(id(md)) is md:
        return
    na = md.lam.shape[0]
    ns = md.act.shape[0] if isinstance(md.act, np.ndarray) else -1
    _check("lam", md.lam, (na,), np.complex128)
    _check("V", md.V, (ns, na), np.complex128)
    _check("Vinv", md.Vinv, (na, ns), np.complex128)
    _check("beta", md.beta, (na,), np.complex128)
    _check("Cout", md.Cout, (3, na), np.complex128)
    _check("Dout", md.Dout, (3,), np.float64)
    _check("act", md.act, (ns,), np.int64)
    _check("weight", md.weight, (na,), np.float64)
    if md.use and not (na <= ns and ns >= 2 and md.act[0] == 0 and md.act[1] == 1):
        raise ValueError(f"kernel argument `act` must list phi and phi_dot first, and `lam` at most as many "
                         f"modes as `act` states, got {na} modes and act = {md.act!r}")
    if md.use and not (np.all((md.act >= 0) & (md.act < NSTATE)) and md.dtmin > 0):
        raise ValueError("kernel argument `act` must index states and `dtmin` be positive")
    if len(_CHECKED_MODALS) > 256:
        _CHECKED_MODALS.clear()
    _CHECKED_MODALS[id(md)] = md


def run(pb, md, st, smp, drive=None, mm=_memo.EMPTY):
    """Check every array the kernel reads against the sizes it assumes, then call :func:`integrate`.

    `drive` is the Python callable when ``pb.py`` (pushed on this thread's
    drive stack for the call, so runs in other threads and nested runs keep
    their own); `mm` the recorded skids the run starts with.
    """
    nk = pb.kt.shape[0] if isinstance(pb.kt, np.ndarray) else 0
    _check("p", pb.p, (NPACK,), np.float64)
    if nk < 2:
        raise ValueError("kernel argument `kt` must hold at least the two ends of the run")
    _check("kt", pb.kt, (nk,), np.float64)
    _check("ku", pb.ku, (nk,), np.float64)
    _check("atol", pb.atol, (NSTATE,), np.float64)
    _check("y", st.y, (NSTATE,), np.float64)
    if not (pb.kt[0] == st.t and np.all(np.diff(pb.kt) >= 0)):
        raise ValueError("kernel argument `kt` must start at the start time and be non-decreasing")
    _check_modal(md)
    nout = smp.t.shape[0]
    _check("t_out", smp.t, (nout,), np.float64)
    _check("cols", smp.cols, (NROWS, nout), np.float64)
    _check("phases", smp.phases, (nout,), np.int64)
    if st.phase not in (0, 1):
        raise ValueError(f"kernel argument `phase` must be 0 (stick) or 1 (skid), got {st.phase!r}")
    # the scalars as the types the kernel was compiled for (no second compilation)
    pb = pb._replace(py=bool(pb.py), coulomb=bool(pb.coulomb), reuse=int(pb.reuse), rtol=float(pb.rtol),
                     max_step=float(pb.max_step),
                     max_events=int(pb.max_events), max_steps=int(pb.max_steps))
    st = st._replace(t=float(st.t), phase=int(st.phase), offset=float(st.offset), h=float(st.h),
                     s_ref=float(st.s_ref))
    _check("memo headers", mm.hd, (_memo.NSLOT, _memo.NHEAD), np.float64)
    _check("memo knots", mm.kn, (_memo.NSLOT, _memo.NKNOT, 2), np.float64)
    cap = mm.stp.shape[1] if isinstance(mm.stp, np.ndarray) and mm.stp.ndim == 3 else -1
    _check("memo steps", mm.stp, (_memo.NSLOT, cap, _memo.NSTEPCOL), np.float64)
    _check("memo events", mm.evs, (_memo.NSLOT, cap, 4), np.float64)
    if pb.py != (drive is not None):
        raise ValueError("a Python drive is passed exactly when `py` is set")
    if not pb.py:
        return integrate(pb, md, st, smp, mm)
    stack = getattr(_dopri.DRIVES, "stack", None)
    if stack is None:
        stack = _dopri.DRIVES.stack = []
    stack.append(drive)
    try:
        return integrate(pb, md, st, smp, mm)
    finally:
        stack.pop()
