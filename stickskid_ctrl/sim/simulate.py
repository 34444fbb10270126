"""Simulate the hybrid plant: :func:`simulate` (its results: :mod:`stickskid_ctrl.sim.result`).

Examples
--------
>>> from stickskid_ctrl import Parameters, Sawtooth, simulate
>>> d = Sawtooth()
>>> r = simulate(Parameters.paper(), d, mode="linear", t_end=3 * d.period)
>>> r.success, len(r.period_displacement)
(True, 3)
>>> bool(10e-9 < r.period_displacement.mean() < 60e-9)      # m per step
True
"""

from __future__ import annotations

import math
import time

import numpy as np

from .._terminal import ProgressBar
from .._validate import check_real
from ..model.params import check_mode, check_params
from . import _checks, _engine, _output, _run, _stiff
from .drive import as_drive
from .result import _SWITCHES, SWITCH_KINDS, PlantState, SimulationResult, concatenate  # noqa: F401 (PlantState: see below)

# PlantState and SimulationResult are importable from here too; they are documented once, in sim.result
__all__ = ["simulate", "simulate_pieces", "SWITCH_KINDS", "concatenate"]


#: Drive periods per piece of a long run with output="periods" (or progress=True).
_CHUNK_PERIODS = 2000


def simulate(
    params,
    drive,
    mode="linear",
    t_end=None,
    *,
    initial=None,
    rtol=1e-6,
    atol=None,
    sample_time=None,
    max_step=math.inf,
    max_events=None,
    max_steps=50_000_000,
    stick_solver="auto",
    skid_solver="auto",
    reuse_skids=True,
    progress=False,
    output="samples",
    max_samples=_checks.MAX_SAMPLES,
):
    """Simulate the hybrid stick-skid plant driven by `drive`.

    The state equations of docs/model.md §6 are integrated with a compiled
    Dormand-Prince 5(4) method (scipy's RK45 tableau) that steps onto the
    drive's kinks and locates every phase switch of docs/model.md §8.

    Parameters
    ----------
    params : Parameters
    drive : Sawtooth, PiecewiseLinear or callable
        The voltage U(t) (V, t in s). A plain callable runs the same algorithm
        through Python calls, about a hundred times slower.
    mode : {"linear", "angular"}
    t_end : float
        End time (s), absolute: a continued run ends at `t_end` too.
    initial : PlantState or SimulationResult, optional
        Start from this state (the ``final_state`` of an earlier run) instead
        of rest at t = 0. Continuing at a drive-period boundary gives the same
        result as one long run, to rounding. A state that records its run's
        parameters and voltage is refused with other parameters or a drive
        that starts at another voltage; ``state.detach()`` continues it on
        purpose.
    rtol : float
        Relative tolerance of the error control, in (0, 1e-2]. Default 1e-6.
    atol : array_like, shape (5,), optional
        Absolute tolerances per state (units of ``STATE_UNITS``). Default:
        rtol times the state's reference magnitude at the drive's peak voltage.
    sample_time : float, optional
        Output sample interval (s) on a grid anchored at t = 0. Default: an
        eighth of the fall time for a Sawtooth, else 1/2000 of the run.
        Period boundaries and both ends are always sampled.
    max_step : float
        Largest integrator step (s), positive (inf: no limit).
    max_events : int, optional
        Give up (``success=False``) after this many phase events, in
        [0, `max_samples`]; default 50 per drive kink + 1000 (at most
        `max_samples`). Chattering shows here.
    max_steps : int
        Give up (``success=False``) after this many integrator steps
        (positive): Runge-Kutta trial steps, accepted or rejected, and
        evaluations of the exact stick path; every loop of the run counts
        against it.
    stick_solver : {"auto", "linear", "rk"}
        How the stick phase is integrated. ``"rk"``: the nonlinear equations
        with the same Runge-Kutta method as the skid. ``"linear"``: exact
        propagation of the stick phase linearised about phi = 0 (its
        neglected terms are O(phi^2), about 1e-8 relative at 150 V), with the
        switch located on the exact linear solution; much faster, since the
        drive is affine between kinks. ``"auto"`` (default) takes
        ``"linear"`` for piecewise-linear drives whose peak phi stays below
        1e-3 rad (neglected terms below 3e-7 relative) and whose linear stick
        model is diagonalisable, else ``"rk"``. ``stats["stick_solver"]``
        says which ran.
    skid_solver : {"auto", "exponential", "rk"}
        How the skid is integrated. ``"rk"``: Dormand-Prince throughout.
        ``"exponential"``: where the sliding speed stays above the speed at
        which the Stribeck curve equals mu_c to the last bit, exponential
        Rosenbrock steps (exprb32) of the skid reduced to phi, with the
        bristle solved exactly along the motion (``sim._stiff``): the
        ringing is propagated exactly, so a slide takes a few steps where
        Dormand-Prince takes ten a cycle; Dormand-Prince elsewhere (the
        events, the Stribeck range). Needs a static transversal effect
        (a1 = b1 = 0), mu_c > 0 and a piecewise-linear drive. ``"auto"``
        (default) takes ``"exponential"`` where it applies, else ``"rk"``.
        ``stats["skid_solver"]`` says which ran.
    reuse_skids : bool
        True (default): a skid that starts from the state and sliding sign
        of a skid integrated earlier in the same run, with the same drive
        ahead of it (its voltage, slope and knots), each within a tenth
        of the integrator's error scale (atol_i + rtol abs(y_i) per state;
        the knots' times to rtol / 10 of the skid's duration, to what moves
        the drive by that much, and to rounding), is copied from that skid's recording, shifted in time and
        position, instead of integrated again: the plant's equations do not
        depend on the position, a skid's first step is chosen from its
        onset's state alone (Hairer's starting rule, as scipy's RK45 starts),
        and under a periodic drive the skids repeat once the layer's ringing
        has decayed. The copy differs from a fresh integration by that
        mismatch carried through the skid. Samples inside a copied skid come
        from the recorded steps (their dense output), as a fresh run makes
        them. ``stats["n_reused_skids"]``
        counts the copies. False: every skid is integrated, its first step
        carried over from the last. Not with a callable drive.
    progress : bool
        Draw a progress bar on a terminal's stderr (runs are split at period
        boundaries, which changes nothing in the result).
    output : {"samples", "periods"}
        ``"samples"`` (default): the whole grid of `sample_time`.
        ``"periods"``: only the period boundaries and both ends (the events
        are kept whole in ``switch_*``), run in pieces of 2000 periods so
        that memory stays flat: 200,000 periods in well under 400 MB.
    max_samples : int
        Refuse, before any work, a run that would store more samples than
        this (default 5,000,000, about 0.4 GB); the message says which
        option to use.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        For a bad `mode`, `t_end`, tolerance, option or initial state, a
        continuation that does not belong to this run, or an output beyond
        `max_samples`; the message names the argument, its value and the rule.
    TypeError
        For a `params` that is not Parameters, a `drive` that is not one,
        or an option that is not a number (or an integer) at all.
    """
    check_params(params)
    drive = as_drive(drive)
    mode = check_mode(mode)
    initial = _checks.initial_state(initial, params, drive, mode)
    t0 = initial.t
    max_samples = _checks.check_int("max_samples", max_samples, "positive", lambda v: v > 0)
    t_end, rtol, atol, max_step, max_events, max_steps = _checks.check_options(
        t0, t_end, rtol, atol, max_step, max_events, max_steps, max_samples, output)
    if not isinstance(reuse_skids, (bool, np.bool_)):
        raise TypeError(f"`reuse_skids` must be True or False, got {reuse_skids!r}")
    period = getattr(drive, "period", None)
    if sample_time is None:
        sample_time = drive.fall_time / 8 if hasattr(drive, "fall_time") else (t_end - t0) / 2000
    sample_time = check_real("sample_time", sample_time, "positive", unit="s")
    _checks.output_budget(t0, t_end, sample_time, period, output, max_samples)

    if period is not None and ((progress and (t_end - t0) > 50 * period)
                               or (output == "periods" and (t_end - t0) > (_CHUNK_PERIODS + 0.5) * period)):
        return _simulate_in_pieces(params, drive, mode, t_end, initial, progress,
                                   dict(rtol=rtol, atol=atol, sample_time=sample_time, max_step=max_step,
                                        max_events=max_events, max_steps=max_steps, stick_solver=stick_solver,
                                        skid_solver=skid_solver, reuse_skids=reuse_skids,
                                        output=output, max_samples=max_samples))

    u_ref = getattr(drive, "u_max", None)
    if u_ref is None:
        probe = np.array([_checks.volts(drive, tt) for tt in np.linspace(t0, t_end, 257)])
        if not np.all(np.isfinite(probe)):
            raise ValueError("`drive` returned a non-finite voltage")
        u_ref = float(np.max(np.abs(probe)))
    _checks.check_drive_range(params, u_ref)
    options = (rtol, atol, max_step, max_events, max_steps, stick_solver)
    plant = _run.plant(params, mode, drive, max(u_ref, 1.0), options)
    _check_skid_solver(skid_solver, plant)
    run = _run.prepare(plant, drive, initial, t_end, sample_time if output == "samples" else None, options,
                       max_samples, skid_solver, bool(reuse_skids))
    wall = time.perf_counter()
    end = _run.kernel(run, drive, checked=True)
    wall = time.perf_counter() - wall
    return _result(params, drive, mode, run, end, wall)


def _result(params, drive, mode, run, end, wall):
    """The SimulationResult of a kernel run: views of its buffers, period displacements, the end state."""
    ends, ev_f, kinds, stats = end
    t_s, cols, final, success, message = _run.outcome(params, drive, mode, run, ends, stats)
    pos = cols[_output.ROW_POS]
    period_t, period_disp = _run.periods(run.bounds, t_s, pos)
    unused = np.broadcast_to(0.0, (t_s.size,))  # the other mode's coordinate: zero, read-only, no memory
    return SimulationResult(
        t=t_s,
        U=cols[_output.ROW_U],
        phi=cols[0],
        phi_dot=cols[1],
        dx_C=cols[2],
        dx_C_dot=cols[3],
        a=cols[4],
        x=pos if mode == "linear" else unused,
        theta=pos if mode == "angular" else unused,
        T=cols[_output.ROW_T],
        phase=run.smp.phases[:t_s.size],
        period_t=period_t,
        period_displacement=period_disp,
        switch_t=ev_f[0],
        switch_kind=kinds,
        switch_T_before=ev_f[1],
        switch_T_after=ev_f[2],
        n_switches=int(np.count_nonzero((kinds == _SWITCHES[0]) | (kinds == _SWITCHES[1]))),  # np.isin: ~30 us
        stats={"nfev": int(stats[_engine.S_NFEV]), "naccept": int(stats[_engine.S_NACCEPT]),
               "nreject": int(stats[_engine.S_NREJECT]), "nroot": int(stats[_engine.S_NROOT]),
               "n_linear_checks": int(stats[_engine.S_NLIN]), "n_reused_skids": int(stats[_engine.S_NREUSED]),
               "stick_solver": "linear" if run.lin.use else "rk",
               "skid_solver": "exponential" if run.pb.coulomb else "rk", "wall_time": wall},
        success=success,
        message=message,
        final_state=final,
        mode=mode,
        params=params,
        drive=drive,
    )


def _check_skid_solver(skid_solver, plant):
    if skid_solver not in ("auto", "exponential", "rk"):
        raise ValueError(f"`skid_solver` must be 'auto', 'exponential' or 'rk', got {skid_solver!r}")
    p, _, _, py = plant
    if skid_solver == "exponential" and (py or not _stiff.applies(p)):
        raise ValueError("`skid_solver` = 'exponential' needs a static transversal effect (a1 = b1 = 0), mu_c > 0 "
                         "and a piecewise-linear drive (Sawtooth, PiecewiseLinear); use 'auto' or 'rk'")


def simulate_pieces(params, drive, mode, t_end, *, initial=None, periods_per_piece=_CHUNK_PERIODS, **options):
    """Run :func:`simulate` over [start, `t_end`] in pieces of whole drive periods; yield each piece.

    Each piece continues the previous one exactly (from its ``final_state``,
    at a period boundary), so the pieces joined by :func:`concatenate` are
    the one long run, to rounding; a caller that writes each piece out (the
    command line's CSV) holds only one in memory. The pieces stop after the
    first that fails (``success`` False).

    Parameters
    ----------
    params, drive, mode, t_end, initial
        As for :func:`simulate`; `drive` must have a ``period`` (a Sawtooth).
    periods_per_piece : int
        Drive periods in each piece (default 2000). Pieces of one period
        record no skids (see `reuse_skids`), so they reuse only what the
        initial state carries: they match the long run to the recordings'
        tolerance, not to rounding.
    **options
        Keyword options of :func:`simulate` (not ``progress``).

    Yields
    ------
    SimulationResult

    Examples
    --------
    >>> from stickskid_ctrl import Parameters, Sawtooth
    >>> d = Sawtooth()
    >>> parts = list(simulate_pieces(Parameters.dynamic(), d, "linear", 5 * d.period, periods_per_piece=2))
    >>> [len(r.period_displacement) for r in parts]
    [2, 2, 1]
    """
    periods_per_piece = _checks.check_int("periods_per_piece", periods_per_piece, "positive", lambda v: v > 0)
    if "progress" in options:
        raise TypeError("simulate_pieces() takes no `progress` option (the caller reports its own)")
    period = getattr(drive, "period", None)
    if period is None:
        raise ValueError(f"`drive` = {drive!r} has no period: simulate_pieces cuts the run at period boundaries")
    state = initial
    t0 = _start_time(initial)
    k = 0
    while True:
        k += periods_per_piece
        stop = min(_piece_end(drive, t0, k), t_end)
        r = simulate(params, drive, mode, stop, initial=state, **options)
        yield r
        state = r.final_state
        if not r.success or stop >= t_end:
            return


def _start_time(initial):
    if initial is None:
        return 0.0
    return (initial.final_state if isinstance(initial, SimulationResult) else initial).t


def _piece_end(drive, t0, k):
    """The period boundary k whole periods after the last boundary at or before t0."""
    origin = float(getattr(drive, "t0", 0.0))
    j = math.floor((t0 - origin) / drive.period + 1e-9)
    return origin + (j + k) * drive.period


def _simulate_in_pieces(params, drive, mode, t_end, initial, progress, options):
    # simulate(progress=True) or output="periods" over many periods: pieces of whole periods, so
    # that the buffers stay small and a bar can be drawn; the pieces are joined at the end.
    t0 = initial.t
    n_total = (t_end - t0) / drive.period
    per = _CHUNK_PERIODS if options["output"] == "periods" else _CHUNK_PERIODS * 10
    if progress:
        per = min(per, max(2, int(n_total // 50)))  # two periods at least: a piece records its skids
    parts = []
    left = options["max_events"]
    bar = ProgressBar(n_total, "periods") if progress else None
    for r in simulate_pieces(params, drive, mode, t_end, initial=initial, periods_per_piece=per, **options):
        parts.append(r)
        if left is not None:  # `max_events` counts over the whole run
            left -= r.switch_t.size
            options["max_events"] = max(left, 0)
        if bar:
            bar.show(round((r.final_state.t - t0) / drive.period, 3))
    if bar:
        bar.close()
    return concatenate(parts)
