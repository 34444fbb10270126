"""Reachability: does the stick travel cover the smallest reliable step?

The smallest reliable step is measured on the hybrid plant; the stick travel
is the static gain of the linear stick model over the voltage range.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import control
import numpy as np

from .._validate import check_real
from ..model.params import check_mode, check_params
from ..sim.drive import Sawtooth
from ..sim.simulate import simulate
from .linear import linearize_stick
from .steps import analytic_threshold

__all__ = ["Reachability", "reachability", "check_u_range"]


def check_u_range(u_range):
    try:
        lo, hi = (float(v) for v in u_range)
    except (TypeError, ValueError):
        raise TypeError(f"`u_range` must be a pair (U_min, U_max) in volts, got {u_range!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= 0.0 < hi):
        raise ValueError(f"`u_range` = {u_range!r} V breaks the rule: must satisfy U_min <= 0 < U_max, finite")
    return lo, hi


# ------------------------------------------------------------ reachability
@dataclass(frozen=True)
class Reachability:
    """Stick travel against the smallest reliable step, for one mode of a parameter set.

    Attributes
    ----------
    mode : str
    u_range : tuple of float
        Voltage range in stick (V).
    fine_gain : float
        Position per volt in stick (m/V or rad/V), the static gain of the
        linear stick model: the push-pull residual.
    stick_travel : float
        |fine_gain| (U_max - U_min) (m or rad).
    threshold : float
        Smallest amplitude (V) found, to ``resolution``, at which every
        period skids and steps, both directions.
    smallest_step : float
        Largest |mean step| of the two directions (m or rad) at the
        amplitude threshold * (1 + margin): the smallest reliable step.
    smallest_step_drive : Sawtooth
        The drive giving it (forward; reverse mirrors it).
    full_step : float
        Mean step at the full amplitude (m or rad per period), forward.
    covered : bool
        stick_travel >= smallest_step.
    message : str
        Both figures and the verdict, in words.
    """

    mode: str
    u_range: tuple
    fine_gain: float
    stick_travel: float
    threshold: float
    smallest_step: float
    smallest_step_drive: Sawtooth
    full_step: float
    covered: bool
    message: str

    @property
    def ratio(self) -> float:
        """stick_travel / smallest_step: coverage holds when >= 1."""
        return self.stick_travel / self.smallest_step if self.smallest_step > 0 else math.inf


def _steps(params, mode, drive, n):
    """Per-period steps and skids-per-period of n periods from rest, or None if the run failed."""
    r = simulate(params, drive, mode, drive.t0 + n * drive.period, sample_time=drive.period / 2)
    if not r.success or r.period_displacement.size != n:
        return None, None
    skids = r.skids_per_period()
    if r.final_state.phase != 0:
        skids[-1] = 0  # still sliding at the end: not a clean step
    return r.period_displacement, skids


def _reliable(params, mode, drive, A, n=4):
    """Steps of both directions at amplitude A, or None unless every period skids and steps its way.

    Each of n periods from rest must skid (at least once: on a light load the
    first abrupt slope from rest can skid twice) and step in the drive's
    direction by at least half the largest step of the run; just below the
    threshold the hemisphere skids once or not at all and steps nothing.
    """
    out = []
    for direction in (1, -1):
        d = dataclasses.replace(drive, amplitude=float(A), direction=direction, t0=0.0)
        steps, skids = _steps(params, mode, d, n)
        if (steps is None or np.any(skids < 1) or np.any(np.sign(steps) != direction)
                or np.min(np.abs(steps)) < 0.5 * np.max(np.abs(steps))):
            return None
        out.append(steps)
    return out


@functools.lru_cache(maxsize=64)
def _reach(params, mode, u_range, drive, margin, resolution):
    G = linearize_stick(params, mode)
    g = float(control.dcgain(G)[0, 0])
    travel = abs(g) * (u_range[1] - u_range[0])
    unit, scale = ("nm", 1e9) if mode == "linear" else ("urad", 1e6)
    full = _reliable(params, mode, drive, drive.amplitude)
    if full is None:
        msg = (f"{mode}: the full drive ({drive.amplitude:g} V, {drive.frequency:g} Hz) does not step reliably; "
               "no reliable step at all")
        return Reachability(mode, u_range, g, travel, math.inf, math.inf, drive, 0.0, False, msg)
    full_step = float(np.mean(full[0][1:]))
    # bracket the threshold around the analytic estimate, then bisect
    guess = min(analytic_threshold(params, mode, drive), drive.amplitude)
    hi = min(2.0 * guess, drive.amplitude)
    while _reliable(params, mode, drive, hi) is None:
        if hi >= drive.amplitude:
            break
        hi = min(2.0 * hi, drive.amplitude)
    lo = 0.5 * guess
    while lo > resolution and _reliable(params, mode, drive, lo) is not None:
        hi, lo = lo, 0.5 * lo
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if _reliable(params, mode, drive, mid) is None:
            lo = mid
        else:
            hi = mid
    A = min(hi * (1.0 + margin), drive.amplitude)
    steps = _reliable(params, mode, drive, A)
    if steps is None:  # not monotone just above the threshold: take the bracket's top
        A = hi
        steps = _reliable(params, mode, drive, A)
    smallest = max(abs(float(np.mean(s))) for s in steps)
    covered = travel >= smallest
    msg = (f"{mode}: stick travel {travel * scale:.3f} {unit} over [{u_range[0]:g}, {u_range[1]:g}] V "
           f"{'covers' if covered else 'does NOT cover'} the smallest reliable step {smallest * scale:.3f} {unit} "
           f"(amplitude {A:.2f} V at {drive.frequency:g} Hz; skid threshold {hi:.2f} V)")
    return Reachability(mode, u_range, g, travel, float(hi), smallest,
                        dataclasses.replace(drive, amplitude=float(A), direction=1, t0=0.0), full_step, covered, msg)


def reachability(params, mode, *, u_range=(-150.0, 150.0), drive=None, margin=0.1, resolution=0.05):
    """Does the stick travel cover the smallest reliable step? Both figures, measured.

    The smallest reliable step is measured on the hybrid plant
    (:func:`stickskid_ctrl.simulate`): the skid threshold amplitude is
    bisected (from :func:`stickskid_ctrl.analysis.steps.analytic_threshold`) as
    the smallest amplitude at which four periods from rest each skid and
    step the right way, in both directions; the step is then
    measured at ``threshold * (1 + margin)``. The stick travel is the static
    gain of :func:`stickskid_ctrl.analysis.linear.linearize_stick` over `u_range`.
    Results are cached per (params, mode, u_range, drive, margin, resolution).

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    u_range : (float, float)
        Voltage range in stick (V).
    drive : Sawtooth, optional
        The full drive whose amplitude is scaled down (default
        :class:`~stickskid_ctrl.Sawtooth`: 150 V, 9800 Hz).
    margin : float
        Relative margin above the threshold for a *reliable* step (default 0.1).
    resolution : float
        Bisection resolution on the amplitude (V).

    Returns
    -------
    Reachability

    Examples
    --------
    >>> import dataclasses
    >>> from stickskid_ctrl import Parameters
    >>> p = Parameters.dynamic()
    >>> reachability(p, "angular").covered
    True
    >>> reachability(p, "linear", u_range=(0.0, 10.0)).covered   # 0.4 nm of travel
    False
    """
    check_params(params)
    mode = check_mode(mode)
    u_range = check_u_range(u_range)
    drive = Sawtooth() if drive is None else drive
    if not isinstance(drive, Sawtooth):
        raise TypeError(f"`drive` must be a Sawtooth, got {type(drive).__name__}")
    margin = check_real("margin", margin, "in [0, 1)")
    resolution = check_real("resolution", resolution, "positive", unit="V")
    drive = dataclasses.replace(drive, direction=1, t0=0.0)
    return _reach(params, mode, u_range, drive, float(margin), float(resolution))
