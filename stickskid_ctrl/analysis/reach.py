"""Reachability: does the stick travel cover the smallest reliable step?

The smallest reliable step is measured on the hybrid plant; the stick travel
is the static gain of the linear stick model over the voltage range.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import control
import numpy as np

from .._validate import check_real
from ..model.params import check_mode, check_params
from ..sim.drive import Sawtooth
from .linear import linearize_stick
from .steps import analytic_threshold, measure_steps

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
        abs(fine_gain) (U_max - U_min) (m or rad).
    threshold : float
        Lowest amplitude (V), to ``resolution``, of the range that ends at
        the full amplitude and over which the drive steps reliably
        (:func:`stickskid_ctrl.analysis.steps.measure_steps`), both
        directions, with a step that grows with the amplitude: the skid
        threshold of a plain plant, higher where a lightly damped layer makes
        the step vary otherwise. inf when even the full drive does not step.
    smallest_step : float
        Largest abs(mean step) of the two directions (m or rad) at the
        amplitude threshold * (1 + margin): the smallest reliable step.
    smallest_step_drive : Sawtooth
        The drive giving it (forward; reverse mirrors it).
    full_step : float
        Mean step at the full amplitude (m or rad per period), forward.
    restick_time : float
        Latest re-stick after the end of the abrupt slope at the full
        amplitude, both directions (s): above the drive's lull the skid runs
        into the next ramp. NaN when not steppable.
    covered : bool
        stick_travel >= smallest_step.
    message : str
        Both figures and the verdict, in words.
    step_amplitudes, step_sizes : ndarray
        The step curve measured from ``threshold`` to the full amplitude
        (V ascending; m or rad, the mean magnitude of both directions); the
        step grows with the amplitude along it. Empty when not steppable.
    settled : bool
        The full drive steps reliably only once settled from rest (it
        misses a skid in its second or third period, see :data:`SETTLE`).
    """

    mode: str
    u_range: tuple
    fine_gain: float
    stick_travel: float
    threshold: float
    smallest_step: float
    smallest_step_drive: Sawtooth
    full_step: float
    restick_time: float
    covered: bool
    message: str
    step_amplitudes: np.ndarray = field(repr=False, compare=False, default=None)
    step_sizes: np.ndarray = field(repr=False, compare=False, default=None)
    settled: bool = False

    def step_at(self, amplitude):
        """Step size (m or rad, magnitude) the model makes at `amplitude` (V), from the measured curve.

        Linear interpolation between the measured amplitudes (``step_amplitudes``,
        ``step_sizes``); NaN outside them.
        """
        return np.interp(amplitude, self.step_amplitudes, self.step_sizes, left=np.nan, right=np.nan)

    def amplitude_for(self, size):
        """Amplitude (V) whose step is `size` (m or rad) on the measured curve, clipped to its ends."""
        return float(np.interp(size, self.step_sizes, self.step_amplitudes))

    @property
    def ratio(self) -> float:
        """stick_travel / smallest_step: coverage holds when >= 1."""
        return self.stick_travel / self.smallest_step if self.smallest_step > 0 else math.inf


#: Periods from rest the full drive may take to settle: a layer just above its skid threshold at the
#: full amplitude may miss a skid in the second or third period from rest (the first abrupt slope from
#: rest skids, the next finds the layer's ringing against it), then step alike period after period. The
#: full drive's verdict and step are then read from period SETTLE + 1 on; the amplitudes below it, the
#: step curve the supervisor lands on, are still judged from period 2.
SETTLE = 3


def _reliable(params, mode, drive, A, periods=4, settle=False):
    """(forward, reverse) StepMeasurements at amplitude A and None, or None and the first unreliable one.

    Reliable as :func:`stickskid_ctrl.analysis.steps.measure_steps` says:
    after the first period from rest every period skids, sticks again before
    the next abrupt slope and steps its way, the steps within 10 % of each
    other. Just below the threshold the hemisphere skids in some periods
    only, or not at all. With `settle`, a direction that fails is measured
    again over as many periods from period ``SETTLE + 1`` on, and is
    reliable when it steps reliably there.
    """
    out = []
    for direction in (1, -1):
        d = dataclasses.replace(drive, amplitude=float(A), direction=direction, t0=0.0)
        m = measure_steps(params, mode, d, periods)
        if not m.reliable and settle:
            late = measure_steps(params, mode, d, periods + SETTLE - 1, skip=SETTLE)
            m = late if late.reliable else m
        if not m.reliable:
            return None, m
        out.append(m)
    return tuple(out), None


def _drive_text(d):
    return (f"{d.amplitude:g} V, {d.frequency:g} Hz, fall {d.fall_time * 1e6:.3g} us, "
            f"lull {d.lull * 1e6:.3g} us")


def _size(pair):
    """Step size of a (forward, reverse) pair: the mean of the two |mean steps|."""
    return 0.5 * (abs(pair[0].mean) + abs(pair[1].mean))


def _walk_down(params, mode, drive, full, resolution):
    """The amplitudes, from the full one down, over which the drive steps reliably and the step shrinks.

    Steps down by 15 % a time from the full amplitude while the drive steps
    reliably both ways and the step keeps shrinking (so the supervisor can
    invert the step curve); then bisects the edge to `resolution`. Returns
    the curve (amplitudes ascending, step sizes) and the edge amplitude.
    """
    amps, sizes = [drive.amplitude], [_size(full)]
    floor = 0.25 * min(analytic_threshold(params, mode, drive), drive.amplitude)
    bad = None
    while amps[-1] * 0.85 > max(floor, resolution):
        A = amps[-1] * 0.85
        pair = _reliable(params, mode, drive, A)[0]
        if pair is None or _size(pair) >= sizes[-1]:
            bad = A
            break
        amps.append(A)
        sizes.append(_size(pair))
    lo = resolution if bad is None else bad
    hi = amps[-1]
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        pair = _reliable(params, mode, drive, mid)[0]
        if pair is None or _size(pair) >= sizes[-1]:
            lo = mid
        else:
            hi = mid
            amps.append(mid)
            sizes.append(_size(pair))
    return np.array(amps[::-1]), np.array(sizes[::-1]), hi


@functools.lru_cache(maxsize=256)
def _reach(params, mode, u_range, drive, margin, resolution):
    G = linearize_stick(params, mode)
    g = float(control.dcgain(G)[0, 0])
    travel = abs(g) * (u_range[1] - u_range[0])
    unit, scale = ("nm", 1e9) if mode == "linear" else ("urad", 1e6)
    full, bad = _reliable(params, mode, drive, drive.amplitude, periods=6, settle=True)
    if full is None:
        way = "forward" if bad.drive.direction == 1 else "reverse"
        msg = f"{mode}: not steppable with the drive ({_drive_text(drive)}): {way}, {bad.reason}"
        return Reachability(mode, u_range, g, travel, math.inf, math.inf, drive, 0.0, math.nan, False, msg,
                            np.zeros(0), np.zeros(0))
    full_step = full[0].mean
    settled = any(m.all_steps.size - m.steps.size == SETTLE for m in full)  # read from period SETTLE + 1 on
    restick = max(m.restick_time for m in full)
    amps, sizes, edge = _walk_down(params, mode, drive, full, resolution)
    A = min(edge * (1.0 + margin), drive.amplitude)
    steps = _reliable(params, mode, drive, A, periods=6)[0]
    if steps is None:  # not monotone just above the edge: take the edge itself
        A = edge
        steps = _reliable(params, mode, drive, A, periods=6)[0] or full
    smallest = max(abs(m.mean) for m in steps)
    covered = travel >= smallest
    msg = (f"{mode}: stick travel {travel * scale:.3f} {unit} over [{u_range[0]:g}, {u_range[1]:g}] V "
           f"{'covers' if covered else 'does NOT cover'} the smallest reliable step {smallest * scale:.3f} {unit} "
           f"(amplitude {A:.2f} V of the drive {_drive_text(drive)}; reliable down to {edge:.2f} V)")
    return Reachability(mode, u_range, g, travel, float(edge), smallest,
                        dataclasses.replace(drive, amplitude=float(A), direction=1, t0=0.0), full_step, restick,
                        covered, msg, amps, sizes, settled)


def reachability(params, mode, *, u_range=(-150.0, 150.0), drive=None, margin=0.1, resolution=0.05):
    """Does the stick travel cover the smallest reliable step? Both figures, measured.

    The smallest reliable step is measured on the hybrid plant
    (:func:`stickskid_ctrl.simulate`) with
    :func:`stickskid_ctrl.analysis.steps.measure_steps` (each period skids,
    sticks again before the next abrupt slope and steps its way, the steps
    within 10 % of each other): from the full amplitude down by 15 % a
    time, both directions over four periods from rest, while the drive steps
    reliably and the step shrinks, then the edge bisected to `resolution`;
    the step is measured at ``edge * (1 + margin)`` over six periods. The
    full drive may settle first: a direction that misses a skid in the
    second or third period from rest and steps reliably from the fourth on
    (:data:`SETTLE`) is steppable, its step read there. A plant
    that the full drive does not step reliably is refused with the reason
    (never re-sticks, does not skid, ...), its figures and the drive. The
    stick travel is the static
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
