"""The drive designed from the model: shaped fall, lull from the re-stick, refusals with the reason."""

import dataclasses

import control
import numpy as np
import pytest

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


# another geometry whose linear reverse drive, at the full amplitude, is just above the skid threshold:
# the first abrupt slope from rest skids, the second does not (the layer's ringing against it), and from
# the third on every period steps -30.4 nm alike (a wide-box draw)
SETTLING = dict(e=0.0005390756576757586, ri=0.0014251935575736834, q31=0.5917470320211535,
                a1=2.8030326761742726e-14, b1=2.7575290114435015e-08, a2=5.386556333421563e-14,
                b2=4.327146444847318e-08, rs=0.000631981625160246, m=2.1040450766792104e-06,
                J_C=3.361428933172565e-13, J_O=4.928549142476244e-10, R=0.01466775214637611,
                N=0.016810466041883618, sigma1=119.23021391873203)


def test_a_drive_that_settles_after_its_first_periods_from_rest_is_steppable():
    p = dataclasses.replace(Parameters.dynamic(), **SETTLING)
    reverse = Sawtooth(direction=-1)
    early = measure_steps(p, "linear", reverse)  # judged from period 2
    assert not early.reliable and "do not skid" in early.reason
    later = measure_steps(p, "linear", reverse, periods=8, skip=3)  # the campaign's verdict: periods 4 on
    assert later.reliable
    d = design_drive(p, "linear")
    assert d.drive is not None and d.reach.covered, d.reason
    # the drive chosen steps the same way once settled: reverse periods 4-8 step as its forward full step
    # does, to the verdict's 10 % spread
    settled = measure_steps(p, "linear", dataclasses.replace(d.drive, direction=-1), periods=8, skip=3)
    assert settled.reliable and d.reach.full_step == pytest.approx(-settled.mean, rel=0.1)


def test_a_drive_that_needs_no_settling_is_preferred():
    # a wide-box layer whose skids outlast any lull: the default drive steps reliably from the second
    # period (its skid runs 60 us into the next ramp); a 0.5 us fall with a 50 us lull covers a smaller
    # step (a larger ratio of travel to step) but steps alike only from the fourth period from rest. Its
    # perturbed copies may never stick again under it: the design keeps the drive that needs no settling
    p = dataclasses.replace(Parameters.dynamic(), q31=0.8063184737409904, a1=2.4369046500571362e-14,
                            b1=2.1949319184670116e-08, a2=4.367075402942545e-14, b2=5.6436881142982865e-09,
                            N=0.014363211328141104, sigma1=1.5776405709884598)
    d = design_drive(p, "linear")
    settled = [r for _, r in d.candidates if r.settled]
    assert settled and max(r.ratio for r in settled) > d.reach.ratio
    assert d.drive is not None and d.reach.covered and not d.reach.settled
