"""The compiled fine and hold ticks against the tick-by-tick loop: the same run, to rounding."""

import dataclasses

import numpy as np
import pytest

from stickskid_ctrl import Parameters
from stickskid_ctrl.positioning import fine_ticks
from stickskid_ctrl.positioning.closed_loop import perturbed, run_closed_loop
from stickskid_ctrl.positioning.controller import PositioningController

# Both paths sum the fine filter's products in other orders (loops against numpy's matmul in the
# estimate) and nothing else: the final errors must agree far below the tolerances (1 nm,
# 0.1 urad); 1e-12 m or rad is what the loop is specified to (measured: 0 on these runs)
TOL = 1e-12


def _both(plant, ctl, target, **kw):
    runs = {}
    for enabled in (False, True):
        fine_ticks.ENABLED = enabled
        try:
            runs[enabled] = run_closed_loop(plant, ctl, target=target, **kw)
        finally:
            fine_ticks.ENABLED = True
    return runs[False], runs[True]


def _check_same(ref, fast):
    assert ref.success and fast.success
    assert fast.n_simulate < ref.n_simulate / 2  # the fine and hold ticks ran compiled
    assert np.all(np.abs(np.subtract(fast.final_error, ref.final_error)) <= TOL)
    assert fast.t_end == ref.t_end and fast.mode_history == ref.mode_history
    assert fast.steps_made == ref.steps_made and fast.steps_commanded == ref.steps_commanded
    # the whole record: plant, readings (noise and dropouts drawn in the same order), voltages
    for name, scale in (("x", 1e-6), ("theta", 1e-3), ("z_x", 1e-6), ("z_theta", 1e-3), ("U_x", 150.0),
                        ("U_theta", 150.0)):
        a, b = getattr(ref, name), getattr(fast, name)
        assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b)), name
        assert np.nanmax(np.abs(a - b)) <= TOL * scale, name
    np.testing.assert_array_equal(fast.state_x, ref.state_x)
    for m in ("linear", "angular"):
        for a, b in zip(ref.estimate_log[m], fast.estimate_log[m]):
            assert a.shape == b.shape and np.allclose(a, b, rtol=1e-9, atol=0), m


@pytest.fixture(scope="module")
def ctl():
    return PositioningController(Parameters.dynamic())


def test_compiled_ticks_run_the_same_move_on_the_dynamic_set(ctl):
    ref, fast = _both(Parameters.dynamic(), ctl, (1e-6, 1e-4))
    _check_same(ref, fast)


def test_compiled_ticks_run_the_same_move_on_a_wide_box_plant_unlike_its_model(wide_box, late_controller):
    # the late-skid plant of the wide box: designed drive, skid readings skipped after each coarse
    # chunk, step curve; run on a copy perturbed in N, mu and q33
    ctl = late_controller
    plant = perturbed(wide_box.late, np.random.default_rng(4))
    ref, fast = _both(plant, ctl, (-2.1e-6, 0.37e-3), sensor=dataclasses.replace(ctl.sensor, seed=3))
    _check_same(ref, fast)


@pytest.mark.parametrize("t_max", [8e-3, 14.05e-3])
def test_compiled_ticks_stop_at_t_max_as_the_loop_does(ctl, t_max):
    ref, fast = _both(Parameters.dynamic(), ctl, (1e-6, 1e-4), t_max=t_max)
    assert not ref.success and fast.message == ref.message and fast.t_end == ref.t_end
    np.testing.assert_allclose(fast.final_error, ref.final_error, rtol=0, atol=TOL)
