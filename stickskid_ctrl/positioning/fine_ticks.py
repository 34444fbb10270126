"""The closed loop's fine and hold ticks in one compiled call, with the supervisor deciding at mode changes.

While no mode steps (every mode in fine or hold), a tick of
:func:`~stickskid_ctrl.positioning.closed_loop.run_closed_loop` is a span
of 100 us (0.5 ms when both hold): the supervisor's PI or hold check, a
stick span of each plant through :func:`stickskid_ctrl.simulate`, the
sensor's readings, the fine Kalman filters. :func:`advance` runs those ticks
in one compiled call (:mod:`~stickskid_ctrl.positioning._tick_kernel`): the
same formulas, the simulator's own exact stick solution, the sensor's draws
in its order. It hands back before a tick that would change a mode's state
(or end the run), before a tick in which a plant could leave stick, and at
``t_max``; the Python loop then runs that tick itself. :func:`stick_span` is
the lean path of the stick spans the Python loop still runs (the held mode
while the other steps). The run is the span-by-span one to rounding (its
final errors agree to 1e-12; the same to the bit on the tested runs).

``ENABLED = False`` runs every span through Python and :func:`stickskid_ctrl.simulate`
(the reference).
"""

from __future__ import annotations

import numpy as np

from ..model.params import MODES
from ..model.plant import STICK
from ..sim import _output, _setup
from ..sim.drive import PiecewiseLinear
from ..sim._run import first_step
from ..sim.result import PlantState
from ..sim.spans import Span
from . import _tick_kernel as K
from .controller import SupervisorState

__all__ = ["ENABLED", "advance", "stick_span"]

#: Run the fine and hold ticks compiled (False: through the Python loop, tick by tick).
ENABLED = True
#: Ticks per compiled call (its buffers are sized for them).
CHUNK = 128

_STATES = (SupervisorState.FINE, SupervisorState.HOLD)


def advance(session, loop, t, t_max):
    """Run the ticks from `t` (s) compiled while the loop allows it; return the time (s) reached.

    `session` and `loop` (a :class:`~stickskid_ctrl.positioning.controller.Session`
    and the run's plant side) are brought to that time as the tick-by-tick
    loop would leave them. Returns `t` itself when no tick can run compiled.
    """
    while ENABLED:
        run = _prepare(session, loop, t, t_max)
        if run is None:
            return t
        t_new, why, n = K.run_ticks(t, *run.args)
        if n:
            _write_back(session, loop, run, t, t_new, n)
        else:
            _rewind(run, ())
        if why != K.FULL or not n:
            return t_new
        t = t_new
    return t


class _Run:
    """The arrays of one compiled call and what the write-back needs."""

    def __init__(self, args, axes, kfs, draws):
        self.args = args
        self.axes = axes
        self.kfs = kfs
        self.draws = draws


def _eligible(session, loop):
    axes = [session.axes[m] for m in MODES]
    if not all(a.state in _STATES for a in axes):
        return None
    for m, a in zip(MODES, axes):
        obs = a.obs
        if obs.engine != "compiled" or obs.kind != "fine" or loop.stream._next[m] is None:
            return None
        if loop.states[m].phase != STICK or not len(obs._drives):
            return None
        log = obs._drives
        pending = [tk[0] for tk, _ in loop.queue[m] if tk.size]
        t_ref = min([obs.t] + pending)
        r0 = log.at(t_ref)
        if log.last_coarse >= r0:
            return None  # a coarse record still to be read: the observer's handover is Python's
    return axes


def _prepare(session, loop, t, t_max):  # noqa: C901 - one table per mode, filled field by field
    """The arguments of run_ticks from the session and the loop, or None when no tick can run compiled."""
    axes = _eligible(session, loop)
    if axes is None:
        return None
    ctl = session.ctl
    sensor = loop.sensor
    dt_s = sensor.period
    m_ratio = int(round(ctl.control_period / dt_s))
    n_ticks = max(1, min(CHUNK, int((t_max - t) / ctl.control_period) + 2))
    n_smp = n_ticks * m_ratio + 4
    params = loop.params
    fp = np.zeros((2, K.NF))
    st = np.zeros((2, K.NS))
    ist = np.zeros((2, K.NI), dtype=np.int64)
    mds, pk, y, noise, drop, nxt0, ugrid, kb = [], [], [], [], [], [], [], []
    xs, Ps, Fs, Bs, Hs, Rs, Qss, qt, qz, kfs, draws = [], [], [], [], [], [], [], [], [], [], []
    for i, (m, a) in enumerate(zip(MODES, axes)):
        p, md = _setup.setup(params, m, 1.0, "auto", False)
        if not md.use:
            return None
        obs, d, ps = a.obs, a.design, loop.states[m]
        fp[i] = _floats(a, obs, d, sensor, m, ps, params)
        st[i, K.S_U] = a.U
        st[i, K.S_E_PREV] = np.nan if a.e_prev is None else a.e_prev
        st[i, K.S_OBS_T] = obs.t
        st[i, K.S_U_THEN] = obs._drives.voltage(obs.t)
        st[i, K.S_LAST_POS] = loop.last_pos[m]
        st[i, K.S_U_END] = ps.U
        ist[i, K.I_STATE] = int(a.state)
        ist[i, K.I_SAT], ist[i, K.I_SETTLE] = a.sat, a.settle
        ist[i, K.I_OBS_K] = obs.k
        ist[i, K.I_NEXT_K] = loop.next_k[m]
        ist[i, K.I_UPD], ist[i, K.I_LOST], ist[i, K.I_SKIP] = obs.n_updates, obs.n_lost, obs.n_skipped
        pend_t = np.concatenate([tk for tk, _ in loop.queue[m]] or [np.zeros(0)])
        pend_z = np.concatenate([z for _, z in loop.queue[m]] or [np.zeros(0)])
        q = np.zeros((2, pend_t.size + n_smp))
        q[0, :pend_t.size], q[1, :pend_t.size] = pend_t, pend_z
        ist[i, K.I_NQ] = pend_t.size
        qt.append(q[0])
        qz.append(q[1])
        # U on the filter's sample grid from the oldest sample it may still need
        k_now = int(np.rint(t / dt_s))
        k_b = min([obs.k] + [int(np.rint(v / dt_s)) for v in pend_t[:1]])
        u = np.zeros(k_now - k_b + 1 + n_smp)
        u[:k_now - k_b + 1] = obs._drives.voltage_grid(k_b, k_now, dt_s)
        ugrid.append(u)
        kb.append(k_b)
        # the sensor's draws for the next samples, in the stream's order; the generators are put back
        # and advanced by what was used at the write-back
        gens = (loop.stream._noise[m], loop.stream._drop[m])
        saved = tuple(gg.bit_generator.state for gg in gens)
        noise.append(gens[0].standard_normal(n_smp))
        drop.append(gens[1].random(n_smp))
        nxt0.append(loop.stream._next[m])
        draws.append((gens, saved))
        mds.append(md)
        pk.append(p)
        y.append(np.array(ps.y, dtype=np.float64))
        kf = obs.fine_kf
        x, P = np.array(kf.x, dtype=np.float64), np.array(kf.P, dtype=np.float64)
        xs.append(x)
        Ps.append(P)
        kfs.append(kf)
        for lst, v in ((Fs, kf.F), (Bs, kf.B), (Hs, kf.H), (Rs, kf.R), (Qss, obs._Qstick)):
            lst.append(np.ascontiguousarray(v, dtype=np.float64))
    n_log = n_smp + max(len(qq) for qq in qt)
    g = np.array([dt_s, ctl.control_period, sensor.latency, float(t_max), ctl.hold_time, ctl.verify_std,
                  max(ctl.hold_time / 4, ctl.control_period)])
    rec = np.zeros((2, 4, n_smp))
    kn = np.zeros((3, n_ticks + 1))
    logs = tuple(np.zeros((2, n_log)) for _ in range(3))
    args = (n_ticks, g, m_ratio, fp, st, ist, tuple(mds), np.stack(pk), np.stack(y), np.stack(noise),
            np.stack(drop), np.array(nxt0, dtype=np.int64), _stack(ugrid), np.array(kb, dtype=np.int64),
            tuple(xs), tuple(Ps), tuple(Fs), tuple(Bs), tuple(Hs), tuple(Rs), tuple(Qss), _stack(qt), _stack(qz),
            rec, kn) + logs
    return _Run(args, axes, kfs, draws)


def _floats(a, obs, d, sensor, m, ps, params):
    """The per-mode constants of the kernel (fp's row)."""
    row = np.zeros(K.NF)
    row[K.F_TARGET], row[K.F_TOL] = a.target, a.tol
    row[K.F_KP], row[K.F_KI], row[K.F_DC], row[K.F_SLEW] = d.kp, d.ki, d.dc_gain, d.slew_limit
    row[K.F_LO], row[K.F_HI] = d.u_range
    row[K.F_G], row[K.F_D] = obs._gf, obs._d  # the fine gain is this plus the filter's dg
    row[K.F_QB], row[K.F_SG] = obs.drift**2 * obs.dt, 0.0  # the gain error is a state: no bias noise for it
    row[K.F_NOISE], row[K.F_LSB], row[K.F_DROP] = sensor.noise(m), sensor.lsb(m), sensor.dropout
    row[K.F_SKID_UNTIL], row[K.F_FINE_FROM] = obs._skid_until, a.fine_from
    row[K.F_OFFSET] = ps.offset
    row[K.F_HOLD_SINCE] = np.nan if a.hold_since is None else a.hold_since
    row[K.F_CHEAP_EXIT] = float(a.cheap_exit)
    row[K.F_Q33D33], row[K.F_RI] = params.q33 * params.d33, params.ri  # simulate's peak-phi test, its order
    return row


def _stack(rows):
    n = max(r.size for r in rows)
    out = np.zeros((len(rows), n))
    for i, r in enumerate(rows):
        out[i, :r.size] = r
    return out


def stick_span(params, drive, mode, t_end, state, sample_time):
    """``simulate(params, drive, mode, t_end, initial=state, sample_time=sample_time)`` for a stick span, lean.

    For a voltage ramp (a two-knot PiecewiseLinear from ``state.t`` to
    `t_end`) on a plant in stick that stays in stick, the simulator's own
    exact stick solution on its sample grid, without the public checks (the
    loop's states continue its own spans) or the result's other fields: the
    same samples and end state. None when the span is not that (a skid could
    start, another drive, the stick phase integrated by Runge-Kutta): then
    :func:`stickskid_ctrl.simulate` is the path.
    """
    if (not ENABLED or type(drive) is not PiecewiseLinear or len(drive.t) != 2 or state.phase != STICK
            or drive.t[0] != state.t or drive.t[1] != t_end):
        return None
    U0, U1 = drive.U
    u_ref = max(drive.u_max, 1.0)
    p, md = _setup.setup(params, mode, float(u_ref), "auto", False)
    if not md.use:
        return None
    y = np.array(state.y, dtype=np.float64)
    cols = np.empty((_output.NROWS, int((t_end - state.t) / sample_time) + 3))
    t_out, ok = K.plant_tick(float(state.t), float(t_end), float(sample_time), float(U0), float(U1), y,
                             float(state.offset), p, md, cols)
    if not ok:
        return None
    n = t_out.size
    U = cols[_output.ROW_U, :n]
    final = PlantState(float(t_end), y, STICK, state.offset, _step_proposal(state, t_end), state.s_ref, mode,
                       state.gain, state.params, float(U[-1]))
    return Span(t_out, cols[_output.ROW_POS, :n], U, final)


def _step_proposal(state, t_end):
    # simulate's first step proposal when the state has none, carried unchanged through a stick span
    return state.h if np.isfinite(state.h) else first_step(state.t, t_end)


def _write_back(session, loop, run, t0, t1, n_ticks):
    """Bring the session, observers, sensor stream and loop record to t1 as the ticks left them."""
    (_n, _g, _mr, fp, st, ist, _mds, _pk, y, _noise, _drop, nxt0, _ug, _kb, xs, Ps, *_rest) = run.args
    qt, qz, rec, kn, log_t, log_x, log_s = run.args[-7:]
    session.t = t1
    for i, (m, a) in enumerate(zip(MODES, run.axes)):
        obs = a.obs
        a.U = float(st[i, K.S_U])
        a.e_prev = None if np.isnan(st[i, K.S_E_PREV]) else float(st[i, K.S_E_PREV])
        a.sat, a.settle = int(ist[i, K.I_SAT]), int(ist[i, K.I_SETTLE])
        kf = run.kfs[i]
        kf.x[...] = xs[i]
        kf.P[...] = Ps[i]
        obs.k = int(ist[i, K.I_OBS_K])
        obs.t = float(st[i, K.S_OBS_T])
        obs.n_updates, obs.n_lost, obs.n_skipped = (int(ist[i, j]) for j in (K.I_UPD, K.I_LOST, K.I_SKIP))
        nl = int(ist[i, K.I_NLOG])
        obs.log_t.extend(log_t[i, :nl].tolist())
        obs.log_x.extend(log_x[i, :nl].tolist())
        obs.log_s.extend(log_s[i, :nl].tolist())
        # the voltage of the ticks: one record of their knots
        obs.add_drive(t0, t1, PiecewiseLinear(kn[0, :n_ticks + 1], kn[1 + i, :n_ticks + 1]))
        loop.stream._next[m] = int(ist[i, K.I_NEXT_K])
        loop.next_k[m] = int(ist[i, K.I_NEXT_K])
        nq = int(ist[i, K.I_NQ])
        loop.queue[m] = [(qt[i, :nq].copy(), qz[i, :nq].copy())] if nq else []
        n = int(ist[i, K.I_NREC])
        R = loop.rec[m]
        for key, row in (("t", 0), ("pos", 1), ("z", 2), ("U", 3)):
            R[key].append(rec[i, row, :n].copy())
        R["s"].append(np.full(n, int(a.state)))
        loop.last_pos[m] = float(st[i, K.S_LAST_POS])
        ps = loop.states[m]
        loop.states[m] = PlantState(float(t1), y[i].copy(), STICK, ps.offset, _step_proposal(ps, kn[0, 1]),
                                    ps.s_ref, m, ps.gain, ps.params, float(st[i, K.S_U_END]))
    # sensor stream and generators: as if it had drawn for the samples read
    _rewind(run, [int(ist[i, K.I_NEXT_K]) - int(nxt0[i]) for i in range(2)])


def _rewind(run, used):
    """Put the sensor's generators back as they were before the call's draws, then draw `used` of each."""
    for i, ((gn, gd), (sn, sd)) in enumerate(run.draws):
        gn.bit_generator.state, gd.bit_generator.state = sn, sd
        if used:
            gn.standard_normal(used[i])
            gd.random(used[i])
    run.draws = None

