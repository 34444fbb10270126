"""The reliable step (measure_steps) against independent readings of the hybrid plant; reachability on it."""

import numpy as np
import pytest

from stickskid_ctrl import Parameters, Sawtooth, simulate, with_layer_frequencies
from stickskid_ctrl.analysis.reach import reachability
from stickskid_ctrl.analysis.steps import MIN_STEP_FRACTION, analytic_step_gain, measure_steps


def mid_ramp_steps(params, mode, drive, n):
    """Independent reading: position at the middle of each ramp (in stick), differenced over periods."""
    P = drive.period
    mid = drive.ramp_time / 2 if drive.direction == 1 else drive.fall_time + drive.lull + drive.ramp_time / 2
    t = np.round((np.arange(n + 1) * P + mid) / 1e-8) * 1e-8
    r = simulate(params, drive, mode, t[-1] + 1e-8, sample_time=1e-8)
    i = np.searchsorted(r.t, t - 1e-12)
    assert np.all(r.phase[i] == 0), "a mid-ramp reading in skid"
    return np.diff(r.position[i]), r


@pytest.mark.parametrize("mode", ["linear", "angular"])
def test_default_set_steps_as_the_period_displacement_and_the_analytic_gain(mode):
    p = Parameters.dynamic()
    m = measure_steps(p, mode, Sawtooth())
    assert m.reliable and m.reason == ""
    assert np.all(m.skids == 1)
    # the dynamic set sticks again 0.5 us into the 2 us lull: the period boundary is in stick,
    # so simulate's own period displacement is the same step, up to the layer's residual ringing
    # in the boundary reading (zeta 0.005: about 1e-4 of a step)
    r = simulate(p, Sawtooth(), mode, 6 * Sawtooth().period)
    np.testing.assert_allclose(m.all_steps, r.period_displacement, rtol=3e-4)
    assert np.all(m.restick < Sawtooth().lull)
    # the analytic step per volt (rs times the stick swing of phi) holds to a few tenths of a percent
    assert abs(m.mean / (analytic_step_gain(p, mode) * 150.0) - 1) < 5e-3


@pytest.mark.parametrize("direction", [1, -1])
def test_a_skid_outlasting_the_lull_is_still_a_reliable_step(direction, wide_box):
    late = wide_box.late
    d = Sawtooth(direction=direction)
    m = measure_steps(late, "linear", d)
    assert m.reliable, m.reason
    assert m.restick_time > 3 * d.lull  # sticks again some 10 us after the abrupt slope: past the lull
    ref, _ = mid_ramp_steps(late, "linear", d, 6)
    if direction == 1:
        # forward, the skid runs across the period boundary: a run ending there ends sliding
        end = simulate(late, d, "linear", 2 * d.period)
        assert end.final_state.phase == 1
    # the the rest position between re-sticks is the step seen mid-ramp; the difference is the
    # residual ringing of the layer at mid-ramp (zeta 0.08: below 1e-4 of a step)
    np.testing.assert_allclose(m.all_steps[1:], ref[1:], rtol=1e-4)
    assert np.sign(m.mean) == direction


def test_two_skids_per_abrupt_slope_make_one_step(wide_box):
    two = wide_box.two_skids
    m = measure_steps(two, "linear", Sawtooth())
    assert m.reliable, m.reason
    assert np.all(m.skids[1:] == 2)
    ref, _ = mid_ramp_steps(two, "linear", Sawtooth(), 6)
    np.testing.assert_allclose(m.all_steps[1:], ref[1:], rtol=1e-3)


def test_a_hemisphere_that_never_sticks_again_is_not_steppable_and_says_so(wide_box):
    slider = wide_box.slider
    m = measure_steps(slider, "linear", Sawtooth())
    assert not m.reliable
    assert m.reason.startswith("never re-sticks")
    assert np.all(np.isnan(m.steps))
    # independently: a long run shows one stick -> skid and then only reversals, no skid -> stick
    r = simulate(slider, Sawtooth(), "linear", 10 * Sawtooth().period, sample_time=Sawtooth().period)
    assert np.count_nonzero(r.switch_kind == 1) == 1 and not np.any(r.switch_kind == 2)
    assert np.count_nonzero(r.switch_kind == 3) > 10
    assert str(int(m.reversals.sum())) in m.reason


def test_below_the_threshold_nothing_skids_and_bad_arguments_are_refused():
    m = measure_steps(Parameters.dynamic(), "angular", Sawtooth(amplitude=5.0))
    assert not m.reliable and "below the skid threshold" in m.reason
    with pytest.raises(ValueError, match="periods"):
        measure_steps(Parameters.dynamic(), "linear", Sawtooth(), periods=2, skip=1)
    with pytest.raises(TypeError, match="Sawtooth"):
        measure_steps(Parameters.dynamic(), "linear", lambda t: 0.0)


def test_a_plant_whose_skid_outlasts_the_lull_is_reachable(wide_box):
    late = wide_box.late
    r = reachability(late, "linear")
    assert r.covered, r.message
    assert r.restick_time > Sawtooth().lull
    # the step curve grows with the amplitude and ends at the full step
    assert np.all(np.diff(r.step_sizes) > 0) and np.all(np.diff(r.step_amplitudes) > 0)
    assert abs(r.step_sizes[-1] / abs(r.full_step) - 1) < 0.01
    # the smallest reliable step is what measure_steps reads at its drive, both ways
    fwd = measure_steps(late, "linear", r.smallest_step_drive)
    assert fwd.reliable and abs(fwd.mean) <= r.smallest_step * (1 + 1e-9)
    assert r.stick_travel >= r.smallest_step


def test_a_plant_that_never_sticks_again_is_refused_in_those_words(wide_box):
    slider = wide_box.slider
    r = reachability(slider, "angular")
    assert not r.covered and r.threshold == np.inf
    assert "not steppable" in r.message and "never re-sticks" in r.message
    assert "reversals" in r.message and "lull 2 us" in r.message


def test_a_step_the_skid_nearly_gives_back_is_not_reliable():
    # just above the threshold of a layer that rings into the re-stick (640 / 410 kHz, zeta 0.03) the
    # hemisphere skids every period and sticks again almost where the ramp started: a few picometres
    # of the 3.75 nm the ramp rolled. Not a step the supervisor or a step map can use: it must be at
    # least 1 % of the stick's travel (analytic_step_gain times the amplitude)
    p = with_layer_frequencies(Parameters.dynamic(), 640e3, 0.03, 410e3, 0.03)
    travel = analytic_step_gain(p, "linear") * 15.0
    m = measure_steps(p, "linear", Sawtooth(amplitude=15.0))
    assert np.all(m.skids[1:] == 1) and 0 < abs(m.mean) < MIN_STEP_FRACTION * travel
    assert not m.reliable and "under 1 % of the stick's travel" in m.reason
    assert measure_steps(p, "linear", Sawtooth(amplitude=20.0)).reliable
