"""The drive designed from the model: shaped fall, lull from the re-stick, refusals with the reason."""

import control
import numpy as np

from stickskid_ctrl import Parameters, Sawtooth
from stickskid_ctrl.analysis.drive_design import design_drive
from stickskid_ctrl.analysis.linear import linearize_stick
from stickskid_ctrl.analysis.steps import measure_steps


def test_the_default_set_keeps_the_default_drive():
    d = design_drive(Parameters.dynamic(), "angular")
    assert d.drive == Sawtooth() and d.clean and d.reach.covered
    assert d.margin > 1e-6  # sticks again 0.5 us into the 2 us lull


def test_a_fall_of_whole_mode_periods_stops_the_ringing(wide_box):
    p = wide_box.ringing
    before = measure_steps(p, "linear", Sawtooth())
    assert before.reliable and before.restick_time > 10 * Sawtooth().lull  # 26 us of ringing skid
    d = design_drive(p, "linear")
    assert d.clean and d.reach.covered, d.reason
    # independently of the design's arithmetic: the fall is a whole number of periods of one of the
    # stick model's modes (python-control's natural frequencies), to 1e-9
    wn, zeta, _ = control.damp(linearize_stick(p, "linear"), doprint=False)
    periods = d.drive.fall_time * wn * np.sqrt(1 - zeta**2) / (2 * np.pi)
    assert np.min(np.abs(periods - np.round(periods))) < 1e-9 and np.max(np.round(periods)) >= 1
    after = measure_steps(p, "linear", d.drive)
    # the residual vibration after a ramp of whole periods is zero for an undamped mode; with
    # zeta 0.05 and the hemisphere's load the skid still ends 20 times sooner, inside the lull
    assert after.reliable and after.restick_time < d.drive.lull < before.restick_time / 10


def test_no_drive_within_the_bounds_for_a_hemisphere_that_never_sticks_again(wide_box):
    d = design_drive(wide_box.slider, "linear")
    assert d.drive is None and not d.clean
    assert "no drive within the bounds" in d.reason and "never re-sticks" in d.reason
