"""The hybrid plant's stepping, from the model and from simulation.

Analytic estimates of the step per volt and of the skid threshold amplitude
of a sawtooth, and the skid onset slope located on the hybrid plant by
bisection (the independent counterpart of
:func:`~stickskid_ctrl.analysis.linear.stick_limit_slope`).
"""

from __future__ import annotations

import numpy as np

from ..model.params import check_mode
from ..sim.drive import PiecewiseLinear, Sawtooth
from ..sim.simulate import simulate
from .linear import _check_params, _check_real, _ramp_force, equilibrium_state, operating_point, stick_limit_slope

__all__ = ["analytic_step_gain", "analytic_threshold", "hybrid_skid_slope"]


def analytic_step_gain(params, mode):
    """Step per volt of sawtooth amplitude (m/V or rad/V): gain * q33 d33 / ri.

    The step is roughly rs times the swing of phi during the stick
    (docs/model.md §10), with sin(phi) = q33 d33 U / ri on a slow ramp; in
    angular mode rs/R times it. The hybrid plant's steps are within a few
    tenths of a percent of it at full amplitude (measured by
    :func:`stickskid_ctrl.analysis.reach.reachability`).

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
    jump exceeds :func:`stickskid_ctrl.analysis.linear.stick_limit_slope`, so
    A_th = limit / (1 / fall_time + 1 / ramp_time). The bisection of
    :func:`stickskid_ctrl.analysis.reach.reachability` on the hybrid plant is
    the reference; this estimate is its starting bracket.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> f"{analytic_threshold(Parameters.dynamic(), 'linear'):.1f} V"
    '12.1 V'
    """
    d = Sawtooth() if drive is None else drive
    return stick_limit_slope(params, check_mode(mode)) / (1.0 / d.fall_time + 1.0 / d.ramp_time)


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
    params = _check_params(params)
    mode = check_mode(mode)
    rel_tol = _check_real("rel_tol", rel_tol, "", "in (0, 0.5]", lambda v: 0 < v <= 0.5)
    op = operating_point(params, mode, U0)
    if guess is None:
        guess = stick_limit_slope(params, mode, U0)
    guess = _check_real("guess", guess, "V/s", "positive and finite", lambda v: v > 0)
    if t_end is None:
        t_end = _ramp_force(params, mode, U0)[0][-1]
    t_end = _check_real("t_end", t_end, "s", "positive and finite", lambda v: v > 0)
    start = equilibrium_state(params, mode, U0)

    def skids(r):
        drive = PiecewiseLinear([0.0, t_end], [op.U0, op.U0 + r * t_end])
        res = simulate(params, drive, mode, t_end, initial=start, max_events=2, stick_solver=stick_solver)
        return bool(np.any(res.switch_kind == 1))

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
    while hi - lo > rel_tol * lo:
        mid = 0.5 * (lo + hi)
        if skids(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)
