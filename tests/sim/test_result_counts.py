"""Events per period of a SimulationResult: numpy's histogram over the period boundaries."""

import dataclasses

import numpy as np
import pytest

from stickskid_ctrl import Parameters, Sawtooth, simulate
from stickskid_ctrl.model.plant import SwitchKind


@pytest.fixture(scope="module")
def run():
    d = Sawtooth()
    return simulate(Parameters.dynamic(), d, "linear", 6 * d.period, sample_time=d.period / 4)


def _histogram(r, kinds):
    edges = np.append(r.period_t, r.period_t[-1] + r.drive.period)
    return np.histogram(r.switch_t[np.isin(r.switch_kind, kinds)], bins=edges)[0]


def test_counts_per_period_are_numpys_histogram(run):
    assert run.skids_per_period().sum() >= 5  # one skid a period at full amplitude
    np.testing.assert_array_equal(run.skids_per_period(), _histogram(run, (SwitchKind.STICK_TO_SKID,)))
    np.testing.assert_array_equal(run.switches_per_period(),
                                  _histogram(run, (SwitchKind.STICK_TO_SKID, SwitchKind.SKID_TO_STICK)))


@pytest.mark.parametrize("seed", [0, 1])
def test_events_on_the_boundaries_and_outside_are_binned_as_numpy_does(run, seed):
    # events at every boundary (the last one closed), before the first and after the last
    rng = np.random.default_rng(seed)
    edges = np.append(run.period_t, run.period_t[-1] + run.drive.period)
    t = np.sort(np.concatenate([edges, rng.uniform(edges[0] - 1e-4, edges[-1] + 1e-4, 40)]))
    kinds = rng.choice([SwitchKind.STICK_TO_SKID, SwitchKind.SKID_TO_STICK], t.size)
    r = dataclasses.replace(run, switch_t=t, switch_kind=kinds)
    np.testing.assert_array_equal(r.skids_per_period(), _histogram(r, (SwitchKind.STICK_TO_SKID,)))
    np.testing.assert_array_equal(r.switches_per_period(),
                                  _histogram(r, (SwitchKind.STICK_TO_SKID, SwitchKind.SKID_TO_STICK)))
