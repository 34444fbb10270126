"""The hybrid plant's stepping, from the model and from simulation.

Analytic estimates of the step per volt and of the skid threshold amplitude
of a sawtooth, the skid onset slope located on the hybrid plant by
bisection (the independent counterpart of
:func:`~stickskid_ctrl.analysis.limits.stick_limit_slope`), and the
*reliable step* (:func:`measure_steps`): what a sawtooth makes the hybrid
plant do, period after period, whatever instant of the period its skid ends.

**A reliable step.** The step of a period is the displacement of the
contact centre's *rest position* (the position the alumina would take at
U = 0 in stick: the contact centre minus ``gain * phi``, docs/model.md §7,
Correction 3) from the re-stick that ends the period's skid to the re-stick
that ends the next one. In stick it does not move; only a skid moves it. So
a skid that runs past the lull into the next ramp, or an abrupt slope that
makes two skids, changes nothing in its definition: the step is read once
the hemisphere sticks again, before the next abrupt slope. A drive steps
reliably when, after the first ``skip`` periods from rest, every period
skids, sticks again before the next abrupt slope, steps in the drive's
direction, the steps agree within ``spread`` of their mean, and their mean
is at least :data:`MIN_STEP_FRACTION` of the stick's travel (rs times the
ramp's swing of phi: a skid that gives back nearly all of it does not step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_real
from ..model.params import check_mode, check_params
from ..model.plant import STICK, SwitchKind
from ..sim.drive import PiecewiseLinear, Sawtooth
from ..sim.simulate import PlantState, simulate
from .limits import _ramp_force, stick_limit_slope
from .linear import equilibrium_state, operating_point

__all__ = ["analytic_step_gain", "analytic_threshold", "hybrid_skid_slope", "StepMeasurement", "measure_steps",
           "MIN_STEP_FRACTION"]


def analytic_step_gain(params, mode):
    """Step per volt of sawtooth amplitude (m/V or rad/V): gain * q33 d33 / ri.

    The step is roughly rs times the swing of phi during the stick
    (docs/model.md §10), with sin(phi) = q33 d33 U / ri on a slow ramp; in
    angular mode rs/R times it. The hybrid plant's steps are within a few
    tenths of a percent of it at full amplitude (measured by
    :func:`stickskid_ctrl.analysis.reach.reachability`).

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}

    Returns
    -------
    float
        m/V (linear) or rad/V (angular).

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> f"{analytic_step_gain(Parameters.dynamic(), 'linear') * 150 * 1e9:.1f} nm"
    '37.5 nm'
    """
    p = params
    return p.position_gain(check_mode(mode)) * p.q33 * p.d33 / p.ri


def analytic_threshold(params, mode, drive=None):
    """Amplitude (V) below which a sawtooth no longer makes the hemisphere skid.

    At the top of the ramp the slope of U jumps from A / ramp_time to
    -A / fall_time; the friction demand of that jump exceeds mu_s N when the
    jump exceeds :func:`stickskid_ctrl.analysis.limits.stick_limit_slope`, so
    A_th = limit / (1 / fall_time + 1 / ramp_time). The bisection of
    :func:`stickskid_ctrl.analysis.reach.reachability` on the hybrid plant is
    the reference; this estimate is its starting bracket.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    drive : Sawtooth, optional
        Its ramp and fall times set the slope jump; default ``Sawtooth()``.

    Returns
    -------
    float
        The threshold amplitude (V).

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> f"{analytic_threshold(Parameters.dynamic(), 'linear'):.1f} V"
    '12.1 V'
    """
    d = Sawtooth() if drive is None else drive
    return stick_limit_slope(params, check_mode(mode)) / (1.0 / d.fall_time + 1.0 / d.ramp_time)


def _bracket(skids, guess):
    """(lo, hi): a slope that stays in stick and one that skids, by factors of 2 from `guess` (V/s)."""
    lo, hi = guess, guess
    for _ in range(20):
        if skids(hi):
            break
        lo, hi = hi, 2 * hi
    else:
        raise RuntimeError(f"no skid up to a slope of {hi!r} V/s")
    if lo == hi:
        for _ in range(20):
            lo = lo / 2
            if not skids(lo):
                break
            hi = lo
        else:
            raise RuntimeError(f"the plant skids down to a slope of {lo!r} V/s")
    return lo, hi


def hybrid_skid_slope(params, mode, U0=0.0, *, rel_tol=0.01, guess=None, t_end=None, stick_solver="auto"):
    """The slope at which the hybrid plant first skids, found by bisection.

    Each run starts the hybrid plant (:func:`stickskid_ctrl.simulate`) at rest
    in stick at the equilibrium of `U0` and drives it with the ramp
    U = U0 + r t (a ``PiecewiseLinear`` drive); r is bisected between a
    slope that stays in stick and one that skids (a stick -> skid event).
    The independent counterpart of :func:`stick_limit_slope`.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    U0 : float
        Operating voltage (V), default 0.
    rel_tol : float
        Relative width of the final bracket, in (0, 0.5]. Default 1 %.
    guess : float, optional
        Starting slope (V/s), default :func:`stick_limit_slope`; the bracket
        is widened by factors of 2 from it.
    t_end : float, optional
        Length of each run (s); default the horizon of the linear ramp
        response (20 periods of the phi mode, or 5 decay times).
    stick_solver : {"auto", "linear", "rk"}
        Passed to :func:`stickskid_ctrl.simulate`.

    Returns
    -------
    float
        The middle of the final bracket (V/s).

    Raises
    ------
    ValueError
        For a bad `rel_tol` or `guess`, an unknown `mode` or a `U0` with no
        equilibrium; RuntimeError if no bracket is found in 20 doublings.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> p = Parameters.dynamic()
    >>> r = hybrid_skid_slope(p, "linear", rel_tol=0.05)
    >>> bool(abs(r / stick_limit_slope(p, "linear") - 1) < 0.05)
    True
    """
    params = check_params(params)
    mode = check_mode(mode)
    rel_tol = check_real("rel_tol", rel_tol, "in (0, 0.5]")
    op = operating_point(params, mode, U0)
    if guess is None:
        guess = stick_limit_slope(params, mode, U0)
    guess = check_real("guess", guess, "positive", unit="V/s")
    if t_end is None:
        t_end = _ramp_force(params, mode, U0)[0][-1]
    t_end = check_real("t_end", t_end, "positive", unit="s")
    start = equilibrium_state(params, mode, U0)

    def skids(r):
        drive = PiecewiseLinear([0.0, t_end], [op.U0, op.U0 + r * t_end])
        res = simulate(params, drive, mode, t_end, initial=start, max_events=2, stick_solver=stick_solver)
        return bool(np.any(res.switch_kind == SwitchKind.STICK_TO_SKID))

    lo, hi = _bracket(skids, guess)
    while hi - lo > rel_tol * lo:
        mid = 0.5 * (lo + hi)
        if skids(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


# ---------------------------------------------------------- reliable step
@dataclass(frozen=True)
class StepMeasurement:
    """What a sawtooth makes the hybrid plant do, period by period, from rest.

    Period k's *window* runs from the start of its abrupt slope to the start
    of the next one; its skids are those that start in the window, and its
    step is read where the window ends, once the skid is over (see the
    module's notes).

    Attributes
    ----------
    mode : str
    drive : Sawtooth
        The drive measured (its ``t0`` as given).
    steps : ndarray
        Steps (m or rad per period) of the periods after the first ``skip``:
        the change of the rest position from the end of one window to the
        end of the next. NaN for a period that did not stick again.
    all_steps : ndarray
        The same for every period, the first ``skip`` included.
    mean, std : float
        Mean and standard deviation of ``steps`` (m or rad); NaN if none.
    skids : ndarray of int
        Skids (stick -> skid events) starting in each period's window.
    reversals : ndarray of int
        Skid reversals (V_I crossing zero, the skid going on) in each window.
    restick : ndarray
        Per period, the time (s) from the end of the abrupt slope to the
        last re-stick of the window: above ``drive.lull`` the skid outlasted
        the lull. NaN where the window ends still sliding or never skidded.
    reliable : bool
    reason : str
        Empty when reliable; otherwise what failed, in words, with figures.
    """

    mode: str
    drive: Sawtooth
    steps: np.ndarray
    all_steps: np.ndarray
    mean: float
    std: float
    skids: np.ndarray
    reversals: np.ndarray
    restick: np.ndarray
    reliable: bool
    reason: str

    @property
    def spread(self) -> float:
        """(max - min) / abs(mean) of ``steps``: the relative spread (NaN without steps)."""
        s = self.steps
        if s.size == 0 or not np.all(np.isfinite(s)) or self.mean == 0:
            return math.nan
        return float((s.max() - s.min()) / abs(self.mean))

    @property
    def restick_time(self) -> float:
        """Latest re-stick after the end of the abrupt slope over the measured periods (s); NaN if none."""
        r = self.restick[-self.steps.size:] if self.steps.size else self.restick[:0]
        return float(np.max(r)) if r.size and np.all(np.isfinite(r)) else math.nan


def _windows(drive, periods):
    """Start of each period's abrupt slope, and one more (s): forward at the ramp's top, reverse at the start."""
    first = drive.ramp_time if drive.direction == 1 else 0.0
    return drive.t0 + first + drive.period * np.arange(periods + 1)


#: A step under this fraction of the stick's travel (the ramp's swing, :func:`analytic_step_gain` times
#: the amplitude) is not a reliable step: the skid gave back nearly all of the ramp, a few picometres
#: just above the threshold of a layer that rings into the re-stick.
MIN_STEP_FRACTION = 0.01


def _verdict(drive, unit_scale, all_steps, skids, reversals, sticks, skip, spread, failed, travel):
    """The reason a measurement is not a reliable step ('' when it is); `travel` is the stick's (m or rad)."""
    unit, scale = unit_scale
    n = all_steps.size
    meas = slice(skip, n)
    if failed:
        return f"the simulation failed: {failed}"
    if not np.any(skids):
        return f"no period skids: {drive.amplitude:g} V is below the skid threshold"
    if not np.any(sticks[np.argmax(skids > 0):]):
        return (f"never re-sticks: after the first abrupt slope the hemisphere keeps sliding for "
                f"{n} periods ({int(reversals.sum())} reversals of the contact velocity, no return to stick)")
    no_skid = [int(k) + 1 for k in range(skip, n) if skids[k] == 0]
    if no_skid:
        return f"periods {no_skid} of {n} do not skid (at {drive.amplitude:g} V: near the skid threshold)"
    sliding = [int(k) + 1 for k in range(skip, n) if not sticks[k]]
    if sliding:
        return f"periods {sliding} of {n} are still sliding when the next abrupt slope begins"
    s = all_steps[meas]
    wrong = [int(k) + 1 + skip for k in np.nonzero(np.sign(s) != drive.direction)[0]]
    if wrong:
        return f"periods {wrong} of {n} step against the drive's direction ({drive.direction:+d})"
    mean = float(np.mean(s))
    if abs(mean) < MIN_STEP_FRACTION * travel:
        return (f"the steps ({mean * scale:.3g} {unit}) are under {100 * MIN_STEP_FRACTION:g} % of the stick's "
                f"travel ({travel * scale:.4g} {unit}): the skid gives back nearly all of the ramp")
    sp = float((s.max() - s.min()) / abs(mean))
    if sp > spread:
        return (f"the steps spread {100 * sp:.1f} % of their mean ({s.min() * scale:.4g} to "
                f"{s.max() * scale:.4g} {unit}), more than {100 * spread:g} %")
    return ""


def _run_windows(params, mode, drive, periods, state):
    """Simulate window after window from `state`; per window the rest position at its end and its events."""
    edges = _windows(drive, periods)
    rest = np.empty(periods + 1)
    skids = np.zeros(periods, dtype=int)
    reversals = np.zeros(periods, dtype=int)
    restick = np.full(periods, math.nan)
    sticks = np.zeros(periods, dtype=bool)
    failed = ""
    for k, t_end in enumerate(edges):
        if k == 0 and t_end <= state.t:
            rest[0] = state.offset  # a reverse drive from t0: its first window starts at once
            continue
        r = simulate(params, drive, mode, float(t_end), initial=state, sample_time=drive.period)
        if not r.success:
            failed = r.message
            rest[k:] = math.nan
            break
        state = r.final_state
        rest[k] = state.offset if state.phase == STICK else math.nan
        if k == 0:
            continue
        kind = r.switch_kind
        skids[k - 1] = np.count_nonzero(kind == SwitchKind.STICK_TO_SKID)
        reversals[k - 1] = np.count_nonzero(kind == SwitchKind.REVERSAL)
        sticks[k - 1] = state.phase == STICK
        ends = r.switch_t[kind == SwitchKind.SKID_TO_STICK]
        if ends.size and sticks[k - 1] and skids[k - 1]:
            restick[k - 1] = float(ends[-1] - (edges[k - 1] + drive.fall_time))
    return rest, skids, reversals, restick, sticks, failed


def measure_steps(params, mode, drive, periods=6, *, skip=1, spread=0.1, initial=None):
    """Run `periods` periods of `drive` from rest and say whether the plant steps reliably.

    The hybrid plant (:func:`stickskid_ctrl.simulate`) is run window by
    window (a window spans one abrupt slope to the next), continued exactly
    with ``initial=``; at the end of each window the rest position (the
    contact-centre position minus ``gain * phi``, which only a skid changes)
    is read if the hemisphere sticks. The step of a period is its change
    over the window (see the module's notes for the definition).

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    drive : Sawtooth
        The drive, either direction; periods start at ``drive.t0``.
    periods : int
        Periods measured, >= skip + 2 (default 6).
    skip : int
        Periods from rest left out of ``steps`` and of the verdict
        (default 1: the first abrupt slope from rest, without the previous
        period's ringing, can skid differently).
    spread : float
        Largest (max - min) / abs(mean) of the steps of a reliable drive
        (default 0.1).
    initial : PlantState, optional
        Start here instead of at rest at t = 0 (its time must not be after
        ``drive.t0`` plus the first ramp).

    Returns
    -------
    StepMeasurement

    Raises
    ------
    TypeError, ValueError
        For a `params` that is not a Parameters, a `drive` that is not a
        Sawtooth, an unknown `mode`, or `periods`, `skip`, `spread` out of
        range.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters, Sawtooth
    >>> m = measure_steps(Parameters.dynamic(), "linear", Sawtooth())
    >>> m.reliable, f"{m.mean * 1e9:.1f} nm", m.skids.tolist()
    (True, '37.6 nm', [1, 1, 1, 1, 1, 1])
    >>> measure_steps(Parameters.dynamic(), "linear", Sawtooth(amplitude=5.0)).reason
    'no period skids: 5 V is below the skid threshold'
    """
    check_params(params)
    mode = check_mode(mode)
    if not isinstance(drive, Sawtooth):
        raise TypeError(f"`drive` must be a Sawtooth, got {type(drive).__name__}")
    skip = int(check_real("skip", skip, "a whole number >= 0", lambda v: v >= 0 and v == int(v)))
    periods = int(check_real("periods", periods, f"a whole number >= skip + 2 = {skip + 2}",
                             lambda v: v >= skip + 2 and v == int(v)))
    spread = check_real("spread", spread, "positive")
    state = PlantState.rest(mode, params=params) if initial is None else initial
    rest, skids, reversals, restick, sticks, failed = _run_windows(params, mode, drive, periods, state)
    all_steps = np.diff(rest)
    scale = ("nm", 1e9) if mode == "linear" else ("urad", 1e6)
    travel = analytic_step_gain(params, mode) * drive.amplitude
    reason = _verdict(drive, scale, all_steps, skids, reversals, sticks, skip, spread, failed, travel)
    steps = all_steps[skip:]
    ok = steps[np.isfinite(steps)]
    return StepMeasurement(mode=mode, drive=drive, steps=steps, all_steps=all_steps,
                           mean=float(np.mean(ok)) if ok.size else math.nan,
                           std=float(np.std(ok)) if ok.size else math.nan, skids=skids, reversals=reversals,
                           restick=restick, reliable=not reason, reason=reason)
