"""Slow: random moves on perturbed plants, each reached within tolerance and budget (``pytest -m slow``).

The default suite checks a few moves; this draws targets over the whole
travel (x in +-10 um, theta in +-1 mrad) on plants perturbed within the
narrow box (N +-30 %, mu +-20 %, q33 +-10 %), as the closed-loop benchmark
does, and asserts every one.
"""

import dataclasses

import numpy as np
import pytest

from stickskid_ctrl import Parameters
from stickskid_ctrl.positioning.closed_loop import assert_reaches, perturbed, run_closed_loop
from stickskid_ctrl.positioning.controller import PositioningController

MODEL = Parameters.dynamic()


@pytest.fixture(scope="module")
def ctl():
    return PositioningController(MODEL)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_random_move_on_a_perturbed_plant_is_reached_within_budget(ctl, seed):
    rng = np.random.default_rng([seed, 8])
    target = (rng.uniform(-10e-6, 10e-6), rng.uniform(-1e-3, 1e-3))
    plant = perturbed(MODEL, rng)
    sensor = dataclasses.replace(ctl.sensor, seed=int(rng.integers(2**31)))
    r = run_closed_loop(plant, ctl, target=target, sensor=sensor)
    # the controller's own tolerances (1 nm, 0.1 urad) and its settling budget
    assert_reaches(r, max_settling_time=r.settling_budget)
