"""Skids reused from a run's recordings (``simulate(reuse_skids=True)``, the default).

A reused skid is a recorded one shifted in time and position; these tests
hold it to what a fresh integration gives, and to a reference at a tolerance
a thousand times tighter, on the dynamic set and on plants of the wide box
(a skid that outlasts the lull, two skids per abrupt slope, a ringing layer).
"""

import dataclasses

import numpy as np
import pytest

from stickskid_ctrl import Parameters, PiecewiseLinear, PlantState, Sawtooth, simulate
from stickskid_ctrl.sim import _engine, _events, _memo, _output, _run

D = Sawtooth()
PERIODS = 30


def _pos(r):
    return r.x if r.mode == "linear" else r.theta


@pytest.mark.parametrize("name, mode", [("dynamic", "linear"), ("dynamic", "angular"), ("late", "linear"),
                                        ("two_skids", "linear"), ("ringing", "angular"), ("paper", "linear")])
def test_reused_skids_are_as_accurate_as_integrated_ones(name, mode, wide_box):
    # the paper set: a quasi-static layer, whose slide is exponential steps over most of its time (72
    # of a skid's 460 steps, 63 % of its duration; their samples made again from the recorded steps'
    # descriptions), and whose undamped stick ringing starts no two skids from exactly the same state
    sets = {"dynamic": Parameters.dynamic(), "paper": Parameters.paper()}
    p = sets[name] if name in sets else getattr(wide_box, name)
    fresh = simulate(p, D, mode, PERIODS * D.period, reuse_skids=False)
    reused = simulate(p, D, mode, PERIODS * D.period)
    ref = simulate(p, D, mode, PERIODS * D.period, reuse_skids=False, rtol=1e-9)
    assert fresh.success and reused.success and ref.success
    # once the layer's ringing has decayed between skids, the skids repeat: most are reused
    assert reused.stats["n_reused_skids"] >= PERIODS // 2
    assert fresh.stats["n_reused_skids"] == 0
    # the same events, each at the same instant to far below a step of the integrator
    assert np.array_equal(reused.switch_kind, fresh.switch_kind)
    assert np.max(np.abs(reused.switch_t - fresh.switch_t)) < 1e-10
    # against the reference, the reused run's error is the integration's own (the onset's state
    # matches a recording's to a tenth of the error scale, so what differs is within the tolerance):
    # at most 1.5 x the fresh run's and 1e-4 of the largest step (rtol 1e-6, amplified by the skid)
    step = np.max(np.abs(fresh.period_displacement))
    err_fresh = np.max(np.abs(_pos(fresh) - _pos(ref))) / step
    err_reused = np.max(np.abs(_pos(reused) - _pos(ref))) / step
    assert err_reused <= 1.5 * err_fresh + 1e-9 and err_reused < 1e-4
    # and every sample, inside the reused skids too (from the recorded steps: their dense output, or
    # an exponential step's description)
    assert np.array_equal(reused.t, fresh.t)
    assert np.max(np.abs(_pos(reused) - _pos(fresh))) <= 2 * err_fresh * step + 1e-18
    assert np.array_equal(reused.phase, fresh.phase)


def test_a_drive_that_changes_every_period_reuses_nothing():
    # the amplitude steps by 1 V each period: no skid has the drive ahead of an earlier one
    p, P = Parameters.dynamic(), D.period
    n = 12
    t = [0.0]
    u = [0.0]
    for k in range(n):
        a = 120.0 + k
        t += [k * P + P - D.fall_time - D.lull, k * P + P - D.lull, (k + 1) * P]
        u += [a, 0.0, 0.0]
    drive = PiecewiseLinear(t, u)
    fresh = simulate(p, drive, "linear", n * P, reuse_skids=False)
    reused = simulate(p, drive, "linear", n * P)
    assert reused.stats["n_reused_skids"] == 0 and reused.n_switches >= 2 * (n - 1)
    # the two differ only in their skids' first steps (chosen from the onset's state with reuse_skids,
    # carried from the last skid without): within the integration's error (on this plant, 6e-6 of a
    # step from a reference 1000 x tighter)
    step = abs(fresh.x[-1]) / n  # the mean step (m)
    assert np.max(np.abs(reused.x - fresh.x)) < 1e-5 * step
    assert np.array_equal(reused.switch_kind, fresh.switch_kind)


def test_a_continued_run_reuses_the_skids_of_the_run_it_continues_and_leaves_them_as_they_were():
    p = Parameters.dynamic()
    whole = simulate(p, D, "linear", 40 * D.period, sample_time=1e-6)
    first = simulate(p, D, "linear", 20 * D.period, sample_time=1e-6)
    then = simulate(p, D, "linear", 40 * D.period, sample_time=1e-6, initial=first)
    again = simulate(p, D, "linear", 40 * D.period, sample_time=1e-6, initial=first)
    # the continuation reuses from its first skid on, as the whole run does, to rounding
    assert then.stats["n_reused_skids"] == 20
    assert np.max(np.abs(then.x - whole.x[-then.x.size:])) < 1e-18
    # continuing the same state twice gives the same run: the state's recordings are not changed
    assert np.array_equal(then.x, again.x) and np.array_equal(then.switch_t, again.switch_t)
    # what a state carries is the valid recordings only, in arrays just large enough: a list of
    # results must not grow by the recorder's full arrays (0.8 MB) per run
    assert sum(a.nbytes for a in first.final_state._skids[1]) <= 256 * 1024


def test_a_continued_paper_set_run_is_the_long_run_to_rounding():
    # the paper set's skids take hundreds of steps (their recordings are the largest: 480 kB); its
    # state carries them all the same, so that a run continued at a period boundary copies the skids
    # the long run copies, and progress pieces change nothing
    p = Parameters.paper()
    whole = simulate(p, D, "linear", 12 * D.period)
    first = simulate(p, D, "linear", 6 * D.period)
    then = simulate(p, D, "linear", 12 * D.period, initial=first)
    assert first.final_state._skids is not None and whole.stats["n_reused_skids"] >= 8
    assert first.stats["n_reused_skids"] + then.stats["n_reused_skids"] == whole.stats["n_reused_skids"]
    assert np.max(np.abs(then.x - whole.x[-then.x.size:])) < 1e-18  # 4.5e-7 m after 12 steps
    assert np.array_equal(then.switch_t, whole.switch_t[-then.switch_t.size:])


def test_recordings_of_one_plant_are_not_reused_on_another():
    p = Parameters.dynamic()
    q = dataclasses.replace(p, N=1.01 * p.N)
    first = simulate(p, D, "linear", 20 * D.period)
    carried = simulate(q, D, "linear", 30 * D.period, initial=first.final_state.detach())
    bare = simulate(q, D, "linear", 30 * D.period,
                    initial=dataclasses.replace(first.final_state.detach(), _skids=None))
    assert np.array_equal(carried.x, bare.x) and carried.stats["n_reused_skids"] == bare.stats["n_reused_skids"]


def test_reuse_skids_must_be_a_bool():
    with pytest.raises(TypeError, match="`reuse_skids`"):
        simulate(Parameters.dynamic(), D, "linear", 1e-5, reuse_skids="yes")


def test_over_a_thousand_periods_reused_skids_drift_no_more_than_integrated_ones():
    # a reused skid repeats its recording's step; what that drops (the onset's mismatch, a tenth of the
    # error scale) must not accumulate beyond the integration's own error over many steps
    p, n = Parameters.dynamic(), 1000
    reused = simulate(p, D, "linear", n * D.period, output="periods")
    fresh = simulate(p, D, "linear", n * D.period, output="periods", reuse_skids=False)
    ref = simulate(p, D, "linear", n * D.period, output="periods", reuse_skids=False, rtol=1e-9)
    assert reused.stats["n_reused_skids"] >= n - 20
    err_fresh, err_reused = abs(fresh.x[-1] - ref.x[-1]), abs(reused.x[-1] - ref.x[-1])
    assert err_reused <= 1.2 * err_fresh  # 3000 periods: 3.1e-4 against 3.0e-4 of a step


def test_a_recorded_skid_replayed_at_its_own_onset_gives_the_samples_its_integration_stored():
    # what a copy's samples are made from, checked without the onset's mismatch: each recording of
    # a run (no copy yet: 2.2 periods) replayed at the onset it was recorded from, every state of
    # every sample inside it (1 ns apart: thousands, most in exponential steps on the paper set)
    # equal to the integration's own to rounding (a few ulps of each state's largest value)
    for p, mode in ((Parameters.paper(), "linear"), (Parameters.paper(), "angular"), (Parameters.dynamic(), "linear")):
        options = (1e-6, None, np.inf, None, 50_000_000, "auto")
        plant = _run.plant(p, mode, D, D.u_max, options)
        run = _run.prepare(plant, D, PlantState.rest(mode, params=p), 2.2 * D.period, 1e-9, options, 10**8)
        (_, _, _, _, _, _, log), ev, kinds, stats = _run.kernel(run, D, checked=True)
        assert stats[_engine.S_NREUSED] == 0
        onsets = ev[0][kinds == _events.ONSET]
        t_out, cols = run.smp.t, run.smp.cols
        k_on = np.searchsorted(run.pb.kt, onsets, side="right") - 1
        checked = 0
        for s in np.flatnonzero(log.hd[:, _memo.H_VALID] != 0.0):
            # its onset: where its replay ends exactly at a recorded re-stick of the run
            for t, k in zip(onsets, k_on):
                io = int(np.searchsorted(t_out, t, side="right"))
                c2 = np.zeros_like(cols)
                io2 = _memo.replay_samples(log.stp, log.hd, s, t, io, t_out, run.pb.kt, run.pb.ku, int(k), 0.0,
                                           run.pb.p, c2, np.zeros_like(run.smp.phases), np.zeros((1, 5)),
                                           np.zeros(5))
                if io2 > io and np.isclose(t + log.hd[s, _memo.H_DUR], ev[0], rtol=0, atol=1e-15).any():
                    scale = np.max(np.abs(cols[:5, io:io2]), axis=1, keepdims=True) + 1e-300
                    err = np.abs(c2[:5, io:io2] - cols[:5, io:io2]) / scale
                    if err.max() < 1e-6:  # this slot's own onset (another's differs by the skids' gap)
                        assert err.max() < 1e-14
                        assert np.array_equal(c2[_output.ROW_U, io:io2], cols[_output.ROW_U, io:io2])
                        checked += io2 - io
        assert checked > 1000


@pytest.mark.parametrize("shift, copied", [(0.5, True), (5.0, False)])
def test_a_knot_moved_by_half_the_key_tolerance_is_the_same_drive_and_by_five_times_another(shift, copied):
    # the key holds a knot's time after the onset to KAPPA rtol of the skid's duration and to what
    # moves the drive by the voltages' tolerance (KAPPA rtol of its peak) across the knot's change of
    # slope: on the default fall (150 V in 2 us, a skid of 2.46 us) 2e-13 s, the second the smaller.
    # One period's fall ends that much later times 0.5 (its skid is still a copy) or 5 (it is not,
    # nor is the next: the state it leaves is another)
    p, P, n, k_moved = Parameters.dynamic(), D.period, 16, 10
    tol = min(_memo.KAPPA * 1e-6 * 2.46e-6, _memo.KAPPA * 1e-6 * D.amplitude / (D.amplitude / D.fall_time))

    def drive(dt):
        t, u = [0.0], [0.0]
        for k in range(n):
            t += [k * P + P - D.fall_time - D.lull, k * P + P - D.lull + (dt if k == k_moved else 0.0), (k + 1) * P]
            u += [D.amplitude, 0.0, 0.0]
        return PiecewiseLinear(t, u)

    periodic = simulate(p, drive(0.0), "linear", n * P)
    moved = simulate(p, drive(shift * tol), "linear", n * P)
    assert periodic.stats["n_reused_skids"] >= n // 2
    lost = periodic.stats["n_reused_skids"] - moved.stats["n_reused_skids"]
    assert lost == (0 if copied else 2)
