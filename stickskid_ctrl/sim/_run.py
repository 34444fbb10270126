"""One run of the compiled kernel, set up and read back: the code :func:`~stickskid_ctrl.simulate` and the
lean path of short spans (:class:`~stickskid_ctrl.sim.spans.SpanSimulator`) share.

Private. Nothing here checks the caller's arguments: :func:`prepare` takes them already checked.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from ..model.plant import STATE_NAMES, Phase
from . import _engine, _memo, _output, _setup, _stiff
from .result import PlantState


@functools.lru_cache(maxsize=256)
def default_atol(params, u_ref, rtol):
    """:func:`reference_atol`, cached (Parameters is frozen, and the kernel only reads the array)."""
    return reference_atol(params, u_ref, rtol)


def reference_atol(params, u_ref, rtol):
    """simulate's default `atol` for a drive of peak `u_ref` (V)."""
    # Reference magnitudes of each state (docs/model.md §10 orders of magnitude),
    # times rtol: phi, rates over a 1 us time scale, presliding deflection.
    phi_ref = _setup.peak_phi(params, u_ref)
    # dx_C's own scale, or (d31 = 0: no transversal effect) a thousandth of the rolling one, rs phi
    dx_ref = max(abs(params.q31 * params.d31) * u_ref, 1e-3 * params.rs * phi_ref)
    w = 2 * math.pi * 1.0e6
    return rtol * np.array([phi_ref, phi_ref * w, dx_ref, dx_ref * w, params.mu_s / params.sigma0])


class Run(NamedTuple):
    """A kernel run set up: its arguments, output grid and the drive's period boundaries in it."""

    pb: _engine.Problem
    lin: _engine.Modal
    st: _engine.Start
    smp: _engine.Samples
    bounds: np.ndarray
    signature: tuple  #: what recorded skids depend on: packed parameters, tolerances, solvers
    memo: _memo.Log  #: the recorded skids the run reads (and, with pb.reuse == 2, records into)


def plant(params, mode, drive, u_ref, options):
    """(packed parameters, stick Modal, atol array, py) of runs of `drive`'s family with peak `u_ref` (V, >= 1).

    `options` = (rtol, atol or None, max_step, max_events or None, max_steps, stick_solver), checked;
    py: `drive` is a Python callable.
    """
    rtol, atol, _, _, _, stick_solver = options
    py = not hasattr(drive, "knots")
    p, lin = _setup.setup(params, mode, float(u_ref), stick_solver, py)
    return p, lin, default_atol(params, float(u_ref), float(rtol)) if atol is None else atol, py


def prepare(plant, drive, initial, t_end, sample_time, options, max_samples, skid_solver="auto", reuse_skids=True):
    """The kernel's arguments for a checked run from `initial` to `t_end` (sample_time None: period ends only).

    `plant` is :func:`plant`'s for this drive and `options`; `skid_solver` and `reuse_skids` are simulate's
    (checked).
    """
    p, lin, atol_v, py = plant
    rtol, _, max_step, max_events, max_steps, _ = options
    t0 = initial.t

    # drive knots (the kernel steps onto each), or the ends only for a callable
    if py:
        kt, ku = np.array([t0, t_end]), np.zeros(2)
    else:
        kt, ku = drive.knots(t0, t_end)
        kt, ku = np.ascontiguousarray(kt, dtype=np.float64), np.ascontiguousarray(ku, dtype=np.float64)

    # output grid (none but the period boundaries and the ends for output="periods")
    period = getattr(drive, "period", None)
    t_out, bounds = _output.sample_grid(t0, t_end, math.inf if sample_time is None else float(sample_time),
                                        float(getattr(drive, "t0", 0.0)),
                                        math.inf if period is None else float(period))
    nout = t_out.size
    smp = _engine.Samples(t_out, np.empty((_output.NROWS, nout)), np.empty(nout, dtype=np.int64))

    if max_events is None:
        max_events = min(50 * kt.size + 1000, max_samples)
    coulomb = skid_solver != "rk" and _stiff.applies(p) and not py
    signature = (p.tobytes(), atol_v.tobytes(), float(rtol), float(max_step), coulomb, bool(lin.use))
    # recorded skids: a run over two drive periods or more records into a Log of its own, a copy of its
    # initial state's (so that a state continued twice gives the same run twice); a shorter one only
    # reads what its state carries: the copy and the compaction at the end (50 us on the dynamic set)
    # made a loop of 100 us spans 0.70 x as fast
    reuse, memo = 0, _memo.EMPTY
    if reuse_skids and not py:
        carried = _memo.carried(initial, signature)
        if kt.size >= 7:  # a Sawtooth has 3 knots a period
            cap = _memo.capacity(float(rtol))
            reuse, memo = 2, _memo.fresh(cap) if carried is None else _memo.copied(carried, cap)
        else:
            reuse, memo = 1, _memo.EMPTY if carried is None else carried
    pb = _engine.Problem(p, kt, ku, py, float(rtol), atol_v, float(max_step), int(max_events), int(max_steps),
                         coulomb, reuse)
    h0 = initial.h if math.isfinite(initial.h) else first_step(t0, t_end)
    st = _engine.Start(float(t0), np.array(initial.y, dtype=np.float64), int(initial.phase), float(initial.offset),
                       float(h0), float(initial.s_ref))
    return Run(pb, lin, st, smp, bounds, signature, memo)


def first_step(t0, t_end):
    """The integrator's first step proposal (s) for a run over [t0, t_end] from a state that has none."""
    return min(1e-8, (t_end - t0) / 10)


def kernel(run, drive, checked):
    """Run the compiled kernel (`checked`: through its argument checks); its (end, events, kinds, stats)."""
    try:
        if checked:
            return _engine.run(run.pb, run.lin, run.st, run.smp, drive if run.pb.py else None, run.memo)
        return _engine.integrate(run.pb, run.lin, run.st, run.smp, run.memo)
    except SystemError as exc:  # Ctrl-C inside the compiled kernel: numba reports it as a SystemError
        cause = exc.__context__
        while cause is not None and not isinstance(cause, KeyboardInterrupt):
            cause = cause.__context__
        if cause is not None:
            raise KeyboardInterrupt from None
        raise


def outcome(params, drive, mode, run, end, stats):
    """What every reader of a kernel run needs: (filled samples' times, their rows, end state, success, message)."""
    t_f, y_f, ph_f, off_f, h_f, s_f, skids = end
    status = int(stats[_engine.S_STATUS])
    filled = int(stats[_engine.S_NSAMPLES])
    if status == _engine.OK:
        message = "The solver reached the end of the run."
    elif status == _engine.MAX_EVENTS:
        message = f"Gave up: more than {run.pb.max_events} phase events (chattering?)."
    elif status == _engine.MAX_STEPS:
        message = (f"Gave up at t = {float(t_f)!r} s: more than `max_steps` = {run.pb.max_steps} integrator steps "
                   "(Runge-Kutta trials and stick-phase evaluations); pass a larger `max_steps` to go on.")
    elif status == _engine.STEP_TOO_SMALL:
        message = "Gave up: the step size fell below the time resolution."
    else:  # NONFINITE
        bad = int(stats[_engine.S_BAD_STATE])
        what = STATE_NAMES[bad] if bad >= 0 else "T"
        message = (f"Gave up: {what} or its rate became non-finite between t = "
                   f"{float(stats[_engine.S_BAD_T0])!r} s and {float(stats[_engine.S_BAD_T1])!r} s, in "
                   f"{('stick', 'skid')[ph_f]}.")
    cols = run.smp.cols[:, :filled]
    t_s = run.smp.t[:filled]
    U_end = float(cols[_output.ROW_U, -1]) if filled and t_s[-1] == t_f else float(drive(float(t_f)))
    final = PlantState(float(t_f), y_f, Phase(int(ph_f)), float(off_f), float(h_f), float(s_f), mode,
                       params.position_gain(mode), params, U_end, _carry(run, skids))
    return t_s, cols, final, status == _engine.OK, message


def _carry(run, skids):
    # what the final state carries: the recordings of a run that recorded, compacted; a run that
    # only read passes on what it read
    if run.pb.reuse == 2:
        log = _memo.compact(skids)
        return None if log is None else (run.signature, log)
    if run.pb.reuse == 1 and run.memo is not _memo.EMPTY:
        return run.signature, run.memo
    return None


def periods(bounds, t_s, pos):
    """Start times (s) of the whole periods among the samples and the displacement over each."""
    done = bounds[bounds <= t_s[-1]] if t_s.size else bounds[:0]  # a failed run stops early
    if done.size < 2:
        return np.zeros(0), np.zeros(0)
    idx = np.searchsorted(t_s, done)  # the boundaries are samples, inserted exactly
    return t_s[idx][:-1], np.diff(pos[idx])
