"""The fine PI tick of the supervisor, written once for the Python and the compiled loop.

:meth:`~stickskid_ctrl.positioning._axis._Axis.fine_tick` (one tick at a time)
and :mod:`~stickskid_ctrl.positioning._tick_kernel` (many ticks in one
compiled call) both call :func:`pi_tick`, so the two paths take the same
decisions to the bit.
"""

from numba import njit

__all__ = ["HOLD_BAND", "NONE", "TO_EXIT", "TO_HOLD", "held", "hold_costs_more", "pi_tick", "pushes"]

NONE, TO_EXIT, TO_HOLD = 0, 1, 2  # what the tick asks of the supervisor's state
#: Half-width of the hold band as a fraction of the tolerance: an error (and a standard deviation)
#: inside it is held; an estimate drifting out of it in hold is real.
HOLD_BAND = 0.25


@njit(cache=True, inline="always")
def pushes(U, e, gain, lo, hi):
    """Whether U (V) sits at a bound of [lo, hi] that the error `e` pushes past (read with the learnt `gain`)."""
    return (U >= hi and e * gain > 0) or (U <= lo and e * gain < 0)


@njit(cache=True, inline="always")
def hold_costs_more(e, tol, s):
    """Whether a hold at a voltage bound, with an error `e` (m or rad) of standard deviation `s` outside
    the hold band, needs more readings than a whole hold inside the band does from none.

    A hold at the bound needs ``|e| + 2 s <= tol`` and ``s <= HOLD_BAND * tol``: a standard deviation of
    at most ``need = min((tol - |e|) / 2, HOLD_BAND * tol)``. Each reading of variance r^2 of a position
    at rest adds 1 / r^2 to 1 / s^2, so what is left to read is ``1 / need^2 - 1 / s^2`` (times r^2)
    against ``1 / (HOLD_BAND tol)^2`` for a hold after a step, from no reading at all. With the error
    near the tolerance (``need`` a fraction of the band) the wait at the bound may be many times a new
    landing's (readings of 5 tol every 20 us: 22 ms at 0.7 tol, against 8 ms from none).
    """
    need = min(0.5 * (tol - abs(e)), HOLD_BAND * tol)
    if need <= 0.0:
        return True
    return s > 0.0 and 1.0 / need**2 - 1.0 / s**2 > 1.0 / (HOLD_BAND * tol) ** 2


@njit(cache=True)
def held(U, e, gain, lo, hi, tol, s):
    """Whether an error `e` (target - estimate, m or rad) of standard deviation `s` may be held at `U` (V).

    Inside the hold band (``HOLD_BAND * tol``); or, with U at a bound of [lo, hi] that the error pushes
    past (read with the learnt `gain`, m/V or rad/V), surely (by two standard deviations) within the
    tolerance: there the fine loop can do no better, and a coarse step to land again costs milliseconds
    on a plant whose steps are several fine windows long.
    """
    if abs(e) <= HOLD_BAND * tol:
        return True
    return pushes(U, e, gain, lo, hi) and abs(e) + 2.0 * s <= tol


@njit(cache=True)
def pi_tick(U, e, e_prev, gain, dc_gain, kp, ki, dt, slew, lo, hi, tol, s, sat, settle, cheap_exit):
    """One tick of the fine PI in velocity form, with its limits and the band counts.

    Parameters
    ----------
    U : float
        Voltage now (V).
    e, e_prev : float
        Error target - estimate now and at the last tick (m or rad).
    gain, dc_gain : float
        Learnt fine gain and the design model's static gain (m/V or rad/V): the
        gains, designed for `dc_gain`, are scaled by ``dc_gain / gain``, a
        negative factor when the two signs differ (the plant moves the other
        way per volt); which bound the error pushes at is read with `gain`.
    kp, ki : float
        Proportional (V per m or rad) and integral (V per m s or rad s) gains.
    dt : float
        Tick (s).
    slew : float
        Slew limit (V/s).
    lo, hi : float
        Voltage window (V).
    tol, s : float
        Tolerance and the estimate's standard deviation (m or rad).
    sat, settle : int
        Ticks spent pushing at a bound outside the hold band, and ticks inside it.
    cheap_exit : bool
        A new landing costs a few steps (the last one did); else an exit may cost many, and
        :func:`hold_costs_more`'s test is left out.

    Returns
    -------
    u : float
        New voltage (V).
    sat, settle : int
        Updated counts.
    verdict : int
        ``NONE``, ``TO_EXIT`` (three ticks pushing at a bound with the error
        outside the hold band, by two standard deviations or with a standard
        deviation within the band, or, with `cheap_exit`, where a hold at the bound needs more readings
        than a new landing: :func:`hold_costs_more`; the target is beyond the window) or ``TO_HOLD``
        (two ticks inside a quarter tolerance with a certain estimate, or at a bound surely within the
        tolerance: :func:`held`).
    """
    # the learnt gain's sign too: the push-pull residual is a difference of two near terms, and a
    # plant within q33 +-10 % of the model may move the other way per volt
    k = dc_gain / gain if gain != 0 else 1.0
    du = k * (kp * (e - e_prev) + ki * dt * e)
    lim = slew * dt
    du = min(max(du, -lim), lim)
    u = min(max(U + du, lo), hi)
    push = pushes(u, e, gain, lo, hi)
    # outside the hold band, pushing at a bound: surely (by two standard deviations), or as surely as a
    # hold is (the estimate's standard deviation within the band; the band's edge is then within 1 sd),
    # or where a hold at the bound would need more readings than a new landing's (hold_costs_more)
    out = abs(e) > HOLD_BAND * tol and (abs(e) > HOLD_BAND * tol + 2 * s or s <= HOLD_BAND * tol
                                        or (cheap_exit and hold_costs_more(e, tol, s)))
    keep = held(u, e, gain, lo, hi, tol, s)
    sat = sat + 1 if (push and out and not keep) else 0
    verdict = NONE
    if sat >= 3:
        verdict = TO_EXIT
    elif keep and s <= HOLD_BAND * tol:
        settle += 1
        if settle >= 2:
            verdict = TO_HOLD
    else:
        settle = 0
    return u, sat, settle, verdict
