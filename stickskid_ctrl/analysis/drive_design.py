"""A sawtooth designed for the plant: one clean skid a period, stuck again before the next ramp.

The default :class:`~stickskid_ctrl.Sawtooth` (fall 2 us, lull 2 us) suits
``Parameters.dynamic()`` because 2 us is a whole number of both of its
layer's resonance periods: the abrupt slope leaves almost no ringing and the
hemisphere sticks again 0.5 us into the lull. A layer with other resonances
rings after the abrupt slope and its skid may run past the lull into the
next ramp. :func:`design_drive` chooses the fall time and the lull for the
given layer and contact:

* **the fall shaped to the layer**: a ramp that lasts a whole number of
  periods of an (undamped) mode leaves it no residual vibration, so the
  candidates are the whole multiples of each stick-phase mode period
  (:func:`stickskid_ctrl.analysis.linear.linearize_stick`) nearest the
  default fall time, with the default itself and a shorter fall (a steeper
  slope skids at a lower amplitude: a smaller smallest step);
* **the lull from the model**: the re-stick time after the abrupt slope
  measured on the hybrid plant (:func:`stickskid_ctrl.analysis.steps.measure_steps`)
  plus a margin, so that the hemisphere sticks in the lull;
* each candidate is judged by :func:`stickskid_ctrl.analysis.reach.reachability`;
  the one kept covers its smallest reliable step with the largest ratio of
  stick travel to that step, a clean one (stuck again within the lull with
  the margin) before any other, and one that steps reliably from the
  second period from rest before one that must settle first
  (:data:`~stickskid_ctrl.analysis.reach.SETTLE`). The default drive is
  kept when it is clean, covered and needs no settling.

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> d = design_drive(Parameters.dynamic(), "linear")
>>> d.drive.fall_time, d.drive.lull, d.clean
(2e-06, 2e-06, True)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_real
from ..model.params import check_mode, check_params
from ..sim.drive import Sawtooth
from .linear import linearize_stick
from .reach import Reachability, _reliable, check_u_range, reachability

__all__ = ["DriveDesign", "design_drive"]

#: Bounds of the design (s): fall time, largest lull.
FALL_BOUNDS = (0.2e-6, 20e-6)
MAX_LULL = 50e-6


@dataclass(frozen=True)
class DriveDesign:
    """The sawtooth chosen for one mode of a plant, and why.

    Attributes
    ----------
    mode : str
    drive : Sawtooth or None
        The full drive (forward, amplitude and frequency as asked); None
        when no candidate steps the plant reliably.
    reach : Reachability or None
        :func:`~stickskid_ctrl.analysis.reach.reachability` with that drive.
    clean : bool
        The hemisphere sticks again within the lull, with the margin, at the
        full amplitude in both directions.
    margin : float
        lull - re-stick time after the abrupt slope (s): negative when the
        skid runs into the next ramp. NaN without a drive.
    candidates : tuple of (Sawtooth, Reachability)
        Every drive tried, in order.
    reason : str
        Why this drive, or why none, with the figures.
    """

    mode: str
    drive: Sawtooth | None
    reach: Reachability | None
    clean: bool
    margin: float
    candidates: tuple
    reason: str


def _shaped_falls(params, mode, default_fall):
    """Whole multiples of each stick mode's period nearest the default fall time, within the bounds (s)."""
    G = linearize_stick(params, mode)
    out = []
    for pole in np.linalg.eigvals(G.A):
        if pole.imag <= 0:
            continue
        period = 2 * math.pi / abs(pole.imag)
        k = max(round(default_fall / period), 1)
        for fall in (k * period, max(k - 1, 1) * period):
            if FALL_BOUNDS[0] <= fall <= FALL_BOUNDS[1]:
                out.append(float(fall))
    return out


def _restick(params, mode, drive):
    """(latest re-stick after the abrupt slope at full amplitude, both directions (s), '') or (NaN, reason).

    Reliable as reachability judges the full drive (settled from rest, see
    :data:`~stickskid_ctrl.analysis.reach.SETTLE`).
    """
    pair, bad = _reliable(params, mode, drive, drive.amplitude, periods=4, settle=True)
    if pair is None:
        return math.nan, f"{'forward' if bad.drive.direction == 1 else 'reverse'}, {bad.reason}"
    return max(m.restick_time for m in pair), ""


def design_drive(params, mode, *, amplitude=150.0, frequency=9800.0, u_range=(-150.0, 150.0), margin=0.5e-6):
    """Choose the sawtooth's fall time and lull for this layer and contact (see the module's notes).

    Parameters
    ----------
    params : Parameters
        The plant's model.
    mode : {"linear", "angular"}
    amplitude, frequency : float
        Full amplitude (V) and frequency (Hz) of the drive, kept as given.
    u_range : (float, float)
        Voltage range in stick (V), for the coverage of each candidate.
    margin : float
        Time (s) the hemisphere must be stuck before the lull ends (default
        0.5 us); the lull chosen is the re-stick time plus the larger of
        this and a quarter of the re-stick time, up to 50 us.

    Returns
    -------
    DriveDesign

    Raises
    ------
    TypeError, ValueError
        For a bad `params`, `mode`, `u_range` or a non-positive setting.
    """
    check_params(params)
    mode = check_mode(mode)
    amplitude = check_real("amplitude", amplitude, "positive", unit="V")
    frequency = check_real("frequency", frequency, "positive", unit="Hz")
    margin = check_real("margin", margin, "positive", unit="s")
    u_range = check_u_range(u_range)
    default = Sawtooth(amplitude, frequency)
    tried = []

    def judge(drive):
        r = reachability(params, mode, u_range=u_range, drive=drive)
        clean = math.isfinite(r.threshold) and r.restick_time + margin <= drive.lull
        tried.append((drive, r))
        return r, clean

    r, clean = judge(default)
    if clean and r.covered and not r.settled:
        return DriveDesign(mode, default, r, True, default.lull - r.restick_time, tuple(tried),
                           f"the default drive sticks again {r.restick_time * 1e6:.2f} us into its "
                           f"{default.lull * 1e6:g} us lull; {r.message}")
    room = default.period / 2  # the ramp keeps at least half the period
    refused = []
    for fall in dict.fromkeys([default.fall_time, *_shaped_falls(params, mode, default.fall_time),
                               default.fall_time / 2, default.fall_time / 4, FALL_BOUNDS[0]]):
        probe = dataclasses.replace(default, fall_time=fall, lull=min(MAX_LULL, room - fall))
        t_stick, why = _restick(params, mode, probe)
        if not math.isfinite(t_stick):
            refused.append(f"fall {fall * 1e6:.3g} us, lull {probe.lull * 1e6:.3g} us: {why}")
            continue
        lull = min(max(t_stick + max(margin, 0.25 * t_stick), default.lull), MAX_LULL, room - fall)
        judge(dataclasses.replace(default, fall_time=fall, lull=lull))
    return _choose(mode, tried, margin, refused)


def _choose(mode, tried, margin, refused):
    """The best candidate: covered and clean, then covered, by the stick travel / smallest step ratio."""
    def key(item):
        drive, r = item
        clean = math.isfinite(r.threshold) and r.restick_time + margin <= drive.lull
        return (r.covered, clean, r.ratio if math.isfinite(r.threshold) else -1.0)

    # a drive that steps reliably from the second period from rest before any that must settle first
    unsettled = [(d, r) for d, r in tried if math.isfinite(r.threshold) and not r.settled]
    drive, r = max(unsettled or tried, key=key)
    if not math.isfinite(r.threshold):
        reasons = "; ".join([rr.message for _, rr in tried] + refused)
        return DriveDesign(mode, None, None, False, math.nan, tuple(tried),
                           f"{mode}: no drive within the bounds (fall {FALL_BOUNDS[0] * 1e6:g}-"
                           f"{FALL_BOUNDS[1] * 1e6:g} us, lull up to {MAX_LULL * 1e6:g} us) steps reliably: {reasons}")
    clean = r.restick_time + margin <= drive.lull
    how = (f"sticks again {r.restick_time * 1e6:.2f} us after the abrupt slope, within its "
           f"{drive.lull * 1e6:.3g} us lull" if clean else
           f"its skid outlasts the {drive.lull * 1e6:.3g} us lull (re-stick {r.restick_time * 1e6:.2f} us)")
    return DriveDesign(mode, drive, r, clean, drive.lull - r.restick_time, tuple(tried),
                       f"fall {drive.fall_time * 1e6:.3g} us of {len(tried)} tried: {how}; {r.message}")
