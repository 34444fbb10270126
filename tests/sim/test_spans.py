"""The lean path of a loop's spans is simulate itself: the same numbers, bit for bit, and simulate's refusals.

The reference is the public :func:`simulate` with every check, run from the
same state to the same end: a chain of spans with whole skidding periods,
a span that ends inside a skid and its continuation (in skid), and voltage
ramps in stick, on the dynamic set and on seeded plants of the perturbed box
the closed loop is specified for (N +-30 %, mu +-20 %, q33 +-10 %).
"""

import dataclasses
import math

import numpy as np
import pytest

from stickskid_ctrl import Parameters, PiecewiseLinear, PlantState, Sawtooth, simulate
from stickskid_ctrl.model.plant import SKID
from stickskid_ctrl.positioning.closed_loop import perturbed
from stickskid_ctrl.sim.spans import SpanSimulator

DT = 1e-6  # sample interval (s): finer than the default sensor's 20 us, so every skid is sampled


def _chain(p):
    """(drive, t_end) of successive spans from rest: each drive starts at the voltage the last ended at."""
    d = Sawtooth(amplitude=120.0)
    P = d.period
    in_fall = 3 * P - d.lull - 0.5 * d.fall_time  # inside the third fall: the hemisphere skids
    back = Sawtooth(amplitude=80.0, direction=-1, t0=5 * P)
    ramp_t = 5 * P + 3 * back.period
    return [
        (d, 2 * P),  # two whole periods, one skid each
        (d, in_fall),  # ends in skid
        (d, 5 * P),  # continues the skid, then two whole periods
        (back, ramp_t),  # the other direction, a smaller step
        (PiecewiseLinear([ramp_t, ramp_t + 40e-6], [0.0, 30.0]), ramp_t + 40e-6),  # a ramp in stick
        (PiecewiseLinear([ramp_t + 40e-6, ramp_t + 90e-6], [30.0, -10.0]), ramp_t + 90e-6),
    ]


def _assert_same_end(a, b):
    assert (a.t, a.phase, a.offset, a.h, a.s_ref, a.mode, a.gain, a.U) == (b.t, b.phase, b.offset, b.h, b.s_ref,
                                                                            b.mode, b.gain, b.U)
    np.testing.assert_array_equal(a.y, b.y)
    assert a.params is b.params


@pytest.mark.parametrize("seed", [None, 0, 1])
@pytest.mark.parametrize("mode", ["linear", "angular"])
def test_a_chain_of_spans_is_simulate_bit_for_bit(mode, seed):
    p = Parameters.dynamic()
    if seed is not None:
        p = perturbed(p, np.random.default_rng(seed))
    spans = SpanSimulator(p, mode, DT)
    state = PlantState.rest(mode, params=p)
    phases, skids = [], 0
    for drive, t_end in _chain(p):
        lean = spans(drive, t_end, state)
        ref = simulate(p, drive, mode, t_end, initial=state, sample_time=DT)
        assert lean.success and ref.success, ref.message
        assert lean.message == ref.message
        for got, want in ((lean.t, ref.t), (lean.position, ref.position), (lean.U, ref.U),
                          (lean.skids, ref.skids_per_period())):
            assert got.shape == want.shape
            np.testing.assert_array_equal(got, want)  # equal, not close: the same kernel run
        _assert_same_end(lean.final_state, ref.final_state)
        phases.append(lean.final_state.phase)
        skids += int(lean.skids.sum())
        state = lean.final_state
    assert phases[1] == SKID  # the chain did continue a skid
    assert skids >= 4  # and made steps (one a whole period at these amplitudes)


def test_a_state_of_other_parameters_gets_simulates_refusal():
    p = Parameters.dynamic()
    other = perturbed(p, np.random.default_rng(3))
    d = Sawtooth()
    state = simulate(other, d, "linear", d.period, sample_time=DT).final_state
    with pytest.raises(ValueError, match="other Parameters"):
        SpanSimulator(p, "linear", DT)(d, 2 * d.period, state)
    # detached on purpose, it continues as simulate continues it
    lean = SpanSimulator(p, "linear", DT)(d, 2 * d.period, state.detach())
    ref = simulate(p, d, "linear", 2 * d.period, initial=state.detach(), sample_time=DT)
    np.testing.assert_array_equal(lean.position, ref.position)
    np.testing.assert_array_equal(lean.skids, ref.skids_per_period())


def test_a_state_of_no_run_has_its_numbers_checked():
    p = Parameters.dynamic()
    bad = dataclasses.replace(PlantState.rest("linear"), y=np.array([0.0, math.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="initial.y"):
        SpanSimulator(p, "linear", DT)(Sawtooth(), 1e-4, bad)


@pytest.mark.parametrize("t_end", [0.0, -1e-3, math.nan, math.inf])
def test_an_end_not_after_the_state_gets_simulates_message(t_end):
    p = Parameters.dynamic()
    with pytest.raises(ValueError, match="t_end"):
        SpanSimulator(p, "linear", DT)(Sawtooth(), t_end, PlantState.rest("linear", params=p))


def test_the_fixed_arguments_are_checked_once_at_the_boundary():
    p = Parameters.dynamic()
    with pytest.raises(ValueError, match="sample_time"):
        SpanSimulator(p, "linear", -1e-6)
    with pytest.raises(ValueError, match="mode"):
        SpanSimulator(p, "sideways", DT)
    with pytest.raises(TypeError):
        SpanSimulator("dynamic", "linear", DT)
    with pytest.raises(ValueError, match="no tilt"):  # a drive beyond the layer's range, as simulate says
        SpanSimulator(p, "linear", DT)(Sawtooth(amplitude=1e9), 1e-4, PlantState.rest("linear", params=p))
