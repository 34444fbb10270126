"""Closed-loop positioning on the hybrid plant (stickskid_ctrl.positioning.closed_loop, stickskid_ctrl.positioning.controller)."""

import dataclasses
import math
from types import SimpleNamespace

import control
import numpy as np
import pytest

from stickskid_ctrl import Parameters
from stickskid_ctrl.analysis.linear import discrete_stick_model
from stickskid_ctrl.analysis.reach import reachability
from stickskid_ctrl.analysis.steps import analytic_step_gain
from stickskid_ctrl.positioning.closed_loop import assert_reaches, perturbed, run_closed_loop
from stickskid_ctrl.positioning._axis import CHEAP_LANDING, DWELL
from stickskid_ctrl.positioning._pi import HOLD_BAND, hold_costs_more
from stickskid_ctrl.positioning.controller import FIRST_CHUNK, PositioningController, SupervisorState, design_fine_loop

P = Parameters.dynamic()
MODES = ("linear", "angular")


@pytest.fixture(scope="module")
def ctl():
    return PositioningController(P)


# ------------------------------------------------------------ reachability
@pytest.mark.parametrize("mode", MODES)
def test_default_set_is_reachable_and_the_figures_are_physical(mode):
    r = reachability(P, mode)
    assert r.covered and r.ratio > 1.5
    # the step is rs (or rs/R) times the swing of phi, q33 d33 A / ri (docs/model.md §10), to 1 %
    assert r.full_step == pytest.approx(analytic_step_gain(P, mode) * 150.0, rel=0.01)
    A = r.smallest_step_drive.amplitude
    assert A == pytest.approx(1.1 * r.threshold, rel=1e-9)
    # near the threshold the skid starts late in the fall: the step is a few % short of proportional
    assert 0.9 * analytic_step_gain(P, mode) * A < r.smallest_step <= 1.01 * analytic_step_gain(P, mode) * A
    # stick travel: the push-pull residual over 300 V (docs/model.md §7)
    g = (P.rs * P.q33 * P.d33 / P.ri + P.q31 * P.d31) if mode == "linear" else \
        (P.rs / P.R * P.q33 * P.d33 / P.ri + P.q31 * P.d31 / (P.R + P.rs + P.e))
    assert r.stick_travel == pytest.approx(300.0 * g, rel=1e-9)


@pytest.mark.parametrize("change, ratio", [
    ({"N": 1.3 * P.N}, 1.3),
    ({"mu_s": 1.2 * P.mu_s, "mu_c": 1.2 * P.mu_c}, 1.2),
    ({"q33": 0.9}, 1 / 0.9),
])
def test_skid_threshold_scales_as_static_friction_over_q33(change, ratio):
    # the fall's transient demand is m rs phi'' with phi proportional to q33 d33 U / ri: a skid
    # needs it to reach mu_s N, so the threshold amplitude scales as mu_s N / q33
    base = reachability(P, "angular").threshold
    assert reachability(dataclasses.replace(P, **change), "angular").threshold / base == pytest.approx(ratio, rel=0.03)


def test_short_voltage_range_is_not_covered_and_says_why():
    r = reachability(P, "linear", u_range=(0.0, 30.0))
    assert not r.covered
    assert "does NOT cover" in r.message and "nm" in r.message


def test_loop_refuses_an_unreachable_plant(ctl):
    # q33 down 15 %: the push-pull residual nearly cancels (0.0025 nm/V), 0.75 nm of stick travel
    plant = dataclasses.replace(P, q33=0.85)
    with pytest.raises(ValueError, match="not reachable in linear mode: .*does NOT cover the smallest reliable step"):
        run_closed_loop(plant, ctl, target=(1e-6, 0.0))


def test_controller_refuses_an_unreachable_model():
    with pytest.raises(ValueError, match="model is not reachable"):
        PositioningController(P, u_range=(0.0, 30.0))


# -------------------------------------------------------------- refusals
def test_target_beyond_travel_is_refused(ctl):
    with pytest.raises(ValueError, match=r"`target` x = 0.002 m is beyond the stated travel \+-0.001 m"):
        run_closed_loop(P, ctl, target=(2e-3, 0.0))


def test_impossible_tolerance_is_refused():
    with pytest.raises(ValueError, match="`tol_theta` = 1e-09 is impossible"):
        PositioningController(P, tol_theta=1e-9)


# ------------------------------------------------------------ fine design
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("bandwidth", [100.0, 300.0, 800.0])
def test_fine_design_meets_its_crossover_and_margins(mode, bandwidth):
    d = design_fine_loop(P, mode, bandwidth=bandwidth, phase_margin=60.0)
    # independent check of the loop at the crossover, rebuilt from the gains and the ZOH model
    Gd = control.ss(*control.ssdata(d.plant), d.dt)
    z = np.exp(1j * 2 * math.pi * bandwidth * d.dt)
    C = d.kp * d.dc_gain + d.ki * d.dc_gain * d.dt * z / (z - 1)
    L = C * complex(np.ravel(Gd(z))[0])
    assert abs(L) == pytest.approx(1.0, rel=1e-6)
    pm = 180 + math.degrees(np.angle(L))
    assert pm == pytest.approx(d.phase_margin, abs=0.1)
    assert d.phase_margin >= 60 - 1e-6  # the PI meets it, or the integrator alone gives more
    assert d.crossover == pytest.approx(bandwidth, rel=1e-3)
    assert d.gain_margin > 1 and np.all(np.abs(d.closed_loop().poles()) < 1)


def test_fine_design_refuses_a_crossover_near_nyquist():
    with pytest.raises(ValueError, match="`bandwidth`"):
        design_fine_loop(P, "linear", bandwidth=2000.0, dt=100e-6)


# ---------------------------------------------------------- closed loop
@pytest.mark.parametrize("target", [(4.1e-6, -0.37e-3), (-35e-9, 2.2e-6)])
def test_reaches_targets_within_tolerance_and_budget(ctl, target):
    r = run_closed_loop(P, ctl, target=target)
    # the accuracy asked: 1 nm and 0.1 urad, settled within 1.2 x the steps' time + 5 ms
    assert_reaches(r, tol_x=1e-9, tol_theta=0.1e-6, max_settling_time="budget")
    # the observer beat the sensor noise (2 nm, 0.5 urad) by averaging
    assert r.estimate_std[0] < 0.25 * 2e-9 and r.estimate_std[1] < 0.25 * 0.5e-6
    # every commanded period made one skid
    assert r.steps_made == r.steps_commanded
    # the step count is what the distance asks at full amplitude, plus the approach's few
    full = {m: reachability(P, m).full_step for m in MODES}
    for m, tgt in zip(MODES, target):
        assert abs(tgt) / full[m] <= r.steps_commanded[m] <= math.ceil(abs(tgt) / full[m]) + 4
    # both modes went through coarse (or needed none), fine and hold
    for m in MODES:
        states = [s for _, s in r.mode_history[m]]
        assert states[0] == SupervisorState.WAIT and states[-1] == SupervisorState.HOLD


def test_reaches_target_on_a_plant_unlike_its_model(ctl):
    plant = dataclasses.replace(P, N=1.25 * P.N, mu_s=0.85 * P.mu_s, mu_c=0.85 * P.mu_c, q33=0.93)
    r = run_closed_loop(plant, ctl, target=(-2.6e-6, 0.21e-3))
    assert_reaches(r, max_settling_time="budget")
    # it learnt the plant's step, 7 % smaller than the model's
    full = reachability(plant, "linear").full_step / 150.0
    assert r.kappa["linear"] == pytest.approx(full, rel=0.005)
    assert abs(r.kappa["linear"] / ctl.kappa["linear"] - 1) > 0.05


def test_lost_samples_and_long_latency_do_not_derail_it(ctl):
    sensor = dataclasses.replace(ctl.sensor, dropout=0.3, latency=250e-6, seed=21)
    r = run_closed_loop(P, ctl, target=(1.3e-6, -0.08e-3), sensor=sensor)
    assert np.isnan(r.z_x).mean() > 0.25 and np.isnan(r.z_theta).mean() > 0.25
    assert_reaches(r, max_settling_time="budget")


def test_nan_readings_in_hold_leave_the_voltage_alone(ctl):
    from stickskid_ctrl.sim.drive import PiecewiseLinear

    s = ctl.start((0.0, 0.0))
    ax = s.axes["linear"]
    ax.obs.add_drive(0.0, 1e-3, PiecewiseLinear([0.0, 1e-3], [0.0, 0.0]))
    t = np.arange(1, 51) * 2e-5
    ax.obs.process(t, np.full(50, 1e-10))
    x_before, s_before = ax.obs.estimate(t[-1])
    ax.obs.add_drive(1e-3, 2e-3, PiecewiseLinear([1e-3, 2e-3], [0.0, 0.0]))
    ax.obs.process(np.arange(51, 101) * 2e-5, np.full(50, np.nan))
    x_after, s_after = ax.obs.estimate(2e-3)
    assert x_after == pytest.approx(x_before, rel=1e-12) and s_after >= s_before
    assert ax.obs.n_lost == 50


# ---------------------------------------------------------- supervisor
class _StubObserver:
    """Estimates on demand: the supervisor's logic without a plant."""

    def __init__(self, x, s, kappa=2.5e-10, g=4e-11):
        self.x, self.s, self.kappa, self.fine_gain, self.n_updates = x, s, kappa, g, 10
        self.kind = "fine"
        self.t = 0.0  # the filter's time: no reading after any skid, so no step is seen

    def estimate(self, t=None, U=None):
        return self.x + self.fine_gain * (U or 0.0), self.s

    def effective_amplitude(self, A):
        return A  # a plain plant: the step proportional to the amplitude

    def step_std(self, A):
        return 0.0  # its steps are known exactly: the estimate's spread is all in what was read

    def amplitude_for(self, a):
        return a

    def add_drive(self, *a):
        pass


def test_coarse_plan_is_proportional_to_the_remaining_distance(ctl):
    ax = ctl.start((10e-6, 0.0)).axes["linear"]
    ax.obs = _StubObserver(0.0, 1e-9)
    n, A, sgn = ax.next_chunk(0.0)
    # 10 um at 37.5 nm a period: 267 periods; the first chunk of a move is at most FIRST_CHUNK periods
    # (the plant's step learnt first), then 264 at once, both at the full amplitude (where the step is
    # learnt: between the amplitudes of the model's step curve a plant's step may differ by a fifth),
    # then three single ones at the amplitude that lands
    assert (n, A, sgn) == (FIRST_CHUNK, 150.0, 1)
    ax.steps_commanded = n
    ax.obs.kind = "coarse"  # between chunks the estimate is the coarse filter's
    n, A, sgn = ax.next_chunk(0.0)
    assert (n, A, sgn) == (264, 150.0, 1)
    ax.obs.x = 10e-6 - 100e-9  # 100 nm, three periods to go: the first at 100 / 3 / 0.25 = 133 V
    assert ax.next_chunk(0.0) == (1, pytest.approx(100.0 / 3 / 0.25), 1)
    ax.obs.x = 10e-6 - 30e-9  # 30 nm to go: one period at 30 / 0.25 = 120 V
    assert ax.next_chunk(0.0) == (1, pytest.approx(120.0), 1)
    ax.obs.x = 10e-6 + 4e-9  # inside the fine window (+-6 nm) but past its inner half: one floor step back
    assert ax.next_chunk(0.0) == (1, pytest.approx(ctl.floor["linear"]), -1)
    ax.obs.x = 10e-6 + 2e-9  # within half the half-window: fine mode's turn
    assert ax.next_chunk(0.0) is None


def test_short_distance_takes_a_step_back_then_lands(ctl):
    c = PositioningController(P, u_range=(-45.0, 45.0))  # +-1.8 nm of fine window
    c.floor["linear"] = 21.4  # a floor step of 5.35 nm
    ax = c.start((4e-9, 0.0)).axes["linear"]
    ax.obs = _StubObserver(0.0, 1e-10)
    n, A, sgn = ax.next_chunk(0.0)
    # back by 2 floor steps - 4 nm: then the distance is two floor steps, which the steps can land
    s_floor = c.floor["linear"] * 2.5e-10
    assert (n, sgn) == (1, -1) and A * 2.5e-10 == pytest.approx(2 * s_floor - 4e-9)
    ax.obs.x = -A * 2.5e-10
    n, A, sgn = ax.next_chunk(0.0)
    assert sgn == 1 and n * A * 2.5e-10 == pytest.approx(2 * s_floor)


@pytest.mark.parametrize("std, forward", [(0.1e-9, True), (0.3e-9, False)])
def test_a_read_single_step_lands_anywhere_surely_inside_the_reach(std, forward):
    # the same short distance (4 nm, floor steps of 5.35 nm, a fine window of +-1.8 nm) with a dwell at
    # 0 V after each chunk (a drive whose skids outlast the period): the step is read before the next
    # plan, whose hand-over then takes any estimate surely (two standard deviations) inside the reach.
    # One floor step overshoots by 1.35 nm, outside the band (0.9 nm) but inside 1.8 - 2 x 0.1 nm: it is
    # taken as it is, where a step back and the step that lands cost two periods. With 0.3 nm of spread
    # (1.8 - 0.6 < 1.35) its landing would not be sure: the step back of the drive without a dwell
    c = PositioningController(P, u_range=(-45.0, 45.0))
    c.floor["linear"] = 21.4
    c.dwell["linear"] = 100e-6
    ax = c.start((4e-9, 0.0)).axes["linear"]
    ax.obs = _StubObserver(0.0, std)
    n, A, sgn = ax.next_chunk(0.0)
    if forward:
        assert (n, A, sgn) == (1, pytest.approx(21.4), 1)
    else:
        assert (n, sgn) == (1, -1) and A * 2.5e-10 == pytest.approx(2 * 21.4 * 2.5e-10 - 4e-9)


def test_landing_between_whole_numbers_of_steps_takes_the_nearer():
    # steps between 30 and 37.5 nm (floor 120 V): 45 nm is one full step (7.5 short) or two at the floor
    # (15 over); 55 nm two steps of 27.5 nm, below the floor: two at the floor (5 over) beats one full (17.5)
    c = PositioningController(P)
    ax = c.start((0.0, 0.0)).axes["linear"]
    ax.obs = _StubObserver(0.0, 1e-10)
    ax.floor = 120.0
    assert ax._landing(45e-9, 30e-9, 37.5e-9, 120.0, 1) == (1, 150.0)
    assert ax._landing(55e-9, 30e-9, 37.5e-9, 120.0, 1) == (2, 120.0)
    assert ax._landing(70e-9, 30e-9, 37.5e-9, 120.0, 1) == (2, pytest.approx(140.0))


def test_floor_rises_when_the_steps_near_it_do_not_move_the_plant(ctl):
    # 4 nm to go on an estimate uncertain to 1.5 nm, not surely inside the window's reach (6 nm): one
    # floor step (5.35 nm) lands within the hand-over band, half the reach (3 nm)
    for moved in (False, True):
        ax = ctl.start((4e-9, 0.0)).axes["linear"]
        ax.obs = _StubObserver(0.0, 1.5e-9)
        ax.floor = 21.4
        n, A, sgn = ax.next_chunk(0.0)
        assert (n, A, sgn) == (1, pytest.approx(21.4), 1)
        # read in stick afterwards, to 0.1 nm: an estimate that has not moved says the plant does not
        # skid there, and the floor rises 15 %; steps that did move it leave the floor where it is.
        # Either way the target is now surely (two standard deviations) inside the reach: to fine
        ax.obs.s = 1e-10
        if moved:
            ax.obs.x = n * sgn * 2.5e-10 * A
        assert ax.next_chunk(0.0) is None
        assert ax.floor == pytest.approx(21.4 if moved else 1.15 * 21.4)


def test_no_step_on_an_estimate_that_cannot_tell_the_reach(ctl):
    # 8 nm from the window's middle, uncertain to 4 nm: the target may be inside the fine window's reach
    # (6 nm; 8 - 2 x 4 = 0) or not, and 4 nm exceeds the hand-over band (3 nm). A step on it is a draw on
    # the readings' noise: the supervisor waits at 0 V for more readings, as long as they make the
    # estimate surer by a tenth a wait, then steps anyway
    sensor = ctl.sensor
    ax = ctl.start((8e-9, 0.0)).axes["linear"]
    ax.obs = _StubObserver(0.0, 4e-9)
    assert ax.next_chunk(1e-3) is DWELL
    assert ax.dwell_until == pytest.approx(1e-3 + sensor.latency + 2 * sensor.period)
    ax.obs.s = 3.5e-9  # surer by more than a tenth: wait again
    assert ax.next_chunk(1.1e-3) is DWELL
    ax.obs.s = 3.3e-9  # by less: a step
    n, A, sgn = ax.next_chunk(1.2e-3)
    assert n >= 1 and sgn == 1
    # an estimate surer than the band steps at once (here surely outside the reach: 8 - 2 x 0.9 > 6)
    ax = ctl.start((8e-9, 0.0)).axes["linear"]
    ax.obs = _StubObserver(0.0, 0.9e-9)
    assert ax.next_chunk(1e-3) not in (None, DWELL)


def test_floor_step_fits_in_half_the_stick_travel(ctl):
    # the dynamic set: its floor (threshold x 1.75) steps 5.4 nm, under half its 12 nm of travel; on a
    # range of +-45 V (3.6 nm) it would not, and the floor comes down to reachability's margin
    r = ctl.reach["linear"]
    assert r.step_at(ctl.floor["linear"]) <= 0.5 * r.stick_travel
    assert ctl.floor["linear"] == pytest.approx(1.75 * r.threshold)
    c = PositioningController(P, u_range=(-45.0, 45.0))
    rc = c.reach["linear"]
    assert c.floor["linear"] == pytest.approx(max(rc.amplitude_for(0.5 * rc.stick_travel), 1.1 * rc.threshold))
    assert c.floor["linear"] < 1.75 * rc.threshold


def test_fine_saturation_hands_back_to_coarse_and_hold_has_hysteresis(ctl):
    ax = ctl.start((0.0, 0.0)).axes["linear"]
    ax.obs = _StubObserver(-50e-9, 1e-11)  # 50 nm short: far beyond the 6 nm the voltage can reach
    ax.set_state(0.0, SupervisorState.FINE)
    for k in range(400):
        ax.U = ax.fine_tick(k * 1e-4, 1e-4)
        if ax.state != SupervisorState.FINE:
            break
    assert ax.state == SupervisorState.EXIT and ax.U == pytest.approx(150.0)
    for _ in range(100):
        ax.U = ax.exit_tick(1e-4)  # slew-limited ramp back to 0 V, then coarse
    assert ax.U == 0.0
    # hold: entered below a quarter tolerance with a certain estimate, left only past a quarter
    ax.obs = _StubObserver(0.1e-9, 0.1e-9, g=4e-11)
    ax.set_state(0.0, SupervisorState.FINE)
    for k in range(5):
        ax.U = ax.fine_tick(k * 1e-4, 1e-4)
    assert ax.state == SupervisorState.HOLD
    ax.obs.x = 0.2e-9 - ax.obs.fine_gain * ax.U
    ax.hold_check(1e-3)
    assert ax.state == SupervisorState.HOLD
    ax.obs.x = 0.3e-9 - ax.obs.fine_gain * ax.U
    ax.hold_check(1e-3)
    assert ax.state == SupervisorState.FINE


@pytest.mark.parametrize("short, std, outcome", [
    (0.35, 0.10, SupervisorState.HOLD),  # at the bound, surely (2 std) within the tolerance: held there
    (0.55, 0.20, SupervisorState.HOLD),  # 0.55 + 2 x 0.2 = 0.95 tol
    (0.70, 0.20, SupervisorState.EXIT),  # 1.1 tol at two std: perhaps beyond the tolerance; surely
                                         # outside the band (0.7 > 0.25 + 2 x 0.2): a coarse step
    (0.95, 0.30, SupervisorState.EXIT),  # beyond the band by more than two std
    (0.35, 0.30, SupervisorState.FINE),  # std above the band: no hold yet, and the band a third of a
                                         # std away: no exit either, wait
    (0.60, 0.34, SupervisorState.EXIT),  # a hold at the bound needs a std of 0.2 tol: 1 / 0.2^2 - 1 / 0.34^2
                                         # = 16.3 / tol^2 of information more, a new landing 16 from none
    (0.60, 0.30, SupervisorState.FINE),  # 1 / 0.2^2 - 1 / 0.3^2 = 13.9 / tol^2: the wait is shorter, wait
    (0.20, 0.05, SupervisorState.HOLD),  # inside the band: held
])
def test_a_voltage_at_its_bound_holds_when_surely_within_tolerance_else_exits(ctl, short, std, outcome):
    # the voltage can reach 6 nm; the target lies `short` tolerances beyond it. A hold needs a std
    # within a quarter tolerance, and the error within that band too, or, pushing at a bound where the
    # fine loop can do no better, surely (two std) within the tolerance. Pushing at a bound otherwise,
    # the loop leaves for a coarse step as surely as it would hold: out of the band by two std, or out
    # of it with a std within the band (the std's floor, the sensor's noise averaged against the
    # drift, is 0.1 tol)
    ax = ctl.start((0.0, 0.0)).axes["linear"]
    reach = 150.0 * 4e-11
    ax.obs = _StubObserver(-(reach + short * 1e-9), std * 1e-9, g=4e-11)
    ax.set_state(0.0, SupervisorState.FINE)
    for k in range(400):
        ax.U = ax.fine_tick(k * 1e-4, 1e-4)
        if ax.state != SupervisorState.FINE:
            break
    assert ax.state == outcome
    if outcome == SupervisorState.HOLD and short > 0.25:
        assert ax.U == pytest.approx(150.0)
        # held at the bound while the estimate stays surely within the tolerance, back to fine past it
        ax.hold_check(0.05)
        assert ax.state == SupervisorState.HOLD
        ax.obs.x -= (1.0 - short) * 1e-9  # now a whole tolerance short
        ax.hold_check(0.05)
        assert ax.state == SupervisorState.FINE


@pytest.mark.parametrize("single_steps, outcome", [(CHEAP_LANDING, SupervisorState.EXIT),
                                                    (CHEAP_LANDING + 1, SupervisorState.FINE)])
def test_a_hold_that_costs_more_than_a_landing_exits_only_when_landings_are_cheap(ctl, single_steps, outcome):
    # the exit case above (0.6 tol beyond the reach, std 0.34 tol): an exit costs a new landing, which
    # costs what the last one did. After a landing of a few single steps the loop leaves the bound; after
    # a longer one (a plant whose steps near the floor scatter by many windows hunts for tens of steps)
    # it waits at the bound, as for an error it could not tell
    ax = ctl.start((0.0, 0.0)).axes["linear"]
    ax.obs = _StubObserver(-(150.0 * 4e-11 + 0.6e-9), 0.34e-9, g=4e-11)
    ax._single_steps = single_steps
    ax.set_state(0.0, SupervisorState.FINE)
    for k in range(400):
        ax.U = ax.fine_tick(k * 1e-4, 1e-4)
        if ax.state != SupervisorState.FINE:
            break
    assert ax.state == outcome and ax.U == pytest.approx(150.0)


def _readings_to(std_now, std_wanted, r):
    """Readings of a position at rest, each of standard deviation r, that bring an estimate from std_now
    to std_wanted or below, counted one at a time (a scalar Kalman filter without process noise)."""
    var, n = std_now**2, 0
    while var > std_wanted**2:
        var = var * r**2 / (var + r**2)
        n += 1
    return n


@pytest.mark.parametrize("error", [0.3, 0.5, 0.6, 0.7, 0.8, 0.9])
@pytest.mark.parametrize("std", [0.05, 0.15, 0.25, 0.34, 0.5, 1.0])
def test_a_hold_at_a_bound_costs_more_than_a_new_landing_by_the_readings_it_needs(error, std):
    # hold_costs_more against the readings counted one at a time: to hold at the bound the estimate needs
    # |e| + 2 std <= tol and std <= tol / 4; a new landing, from no reading at all (a prior 1000 times
    # the tolerance), std <= tol / 4. Readings of 5 tol (the wide campaign's angular sensor against its
    # tolerance): counts of hundreds, so the rounding of a count to a whole reading (under 1 %) cannot
    # turn a comparison 10 % away from its margin; the cases nearer the margin are left out
    tol, r = 1.0, 5.0
    need = min(0.5 * (tol - error), HOLD_BAND * tol)
    at_bound = _readings_to(std, need, r)
    landing = _readings_to(1e3 * tol, HOLD_BAND * tol, r)
    if abs(at_bound - landing) < 0.1 * landing:
        pytest.skip("within 10 % of the margin")
    assert hold_costs_more(error * tol, tol, std * tol) == (at_bound > landing)
    assert hold_costs_more(-error * tol, tol, std * tol) == (at_bound > landing)  # either side
    assert hold_costs_more(1.01 * tol, tol, std * tol)  # beyond the tolerance no hold is possible there


def test_fine_mode_follows_a_learnt_gain_of_the_other_sign(ctl):
    # the push-pull residual rs q33 d33 / ri + q31 d31 is a difference of two near terms: a plant
    # within q33 +-10 % of its model may move the other way per volt. On a static stick x = x0 + g U
    # with g = -4e-11 m/V (the model's is positive) and the target 3 nm away, the voltage that lands is
    # -3 nm / g = -75 V exactly; a PI that kept the model's sign would push to +150 V and exit
    ax = ctl.start((0.0, 0.0)).axes["linear"]
    assert ax.design.dc_gain > 0
    ax.obs = _StubObserver(-3e-9, 0.1e-9, g=-4e-11)
    ax.set_state(0.0, SupervisorState.FINE)
    for k in range(400):
        ax.U = ax.fine_tick(k * 1e-4, 1e-4)
        if ax.state != SupervisorState.FINE:
            break
    assert ax.state == SupervisorState.HOLD
    # held within a quarter tolerance: |g (U + 75 V)| <= 0.25 nm, i.e. |U + 75 V| <= 6.25 V
    assert abs(ax.U + 75.0) <= 0.25e-9 / 4e-11
    # pushing at a bound is judged with the learnt sign too: 10 nm short is beyond the -150 V bound
    ax.obs = _StubObserver(-10e-9, 0.1e-9, g=-4e-11)
    ax.U = 0.0
    ax.set_state(0.0, SupervisorState.FINE)
    for k in range(400):
        ax.U = ax.fine_tick(k * 1e-4, 1e-4)
        if ax.state != SupervisorState.FINE:
            break
    assert ax.state == SupervisorState.EXIT and ax.U == pytest.approx(-150.0)


# --------------------------------------------------------- assert helper
def test_assert_reaches_says_what_missed():
    r = SimpleNamespace(final_error=(1.5e-9, -0.2e-6), tolerance=(1e-9, 0.1e-6), success=True, message="",
                        settling_time=0.03, settling_budget=0.02, target=(1e-6, 0.5e-3))
    with pytest.raises(AssertionError, match=r"x error \+1.500 nm > 1.000 nm; theta error -0.2000 urad > "
                                             r"0.1000 urad; settling time 30.000 ms > 20.000 ms"):
        assert_reaches(r, max_settling_time="budget")


def test_perturbed_stays_inside_the_stated_box():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = perturbed(P, rng)
        assert 0.7 <= q.N / P.N <= 1.3 and 0.8 <= q.mu_s / P.mu_s <= 1.2 and 0.9 <= q.q33 / P.q33 <= 1.1
        assert q.mu_s / P.mu_s == pytest.approx(q.mu_c / P.mu_c)


# ------------------------------------------------------------------- CLI
def test_cli_track_prints_errors_and_writes_a_plot(tmp_path, capsys):
    from stickskid_ctrl.cli import main

    assert main(["track", "--x", "2.5e-7", "--theta=-1.5e-5", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "final true error" in out and "steps commanded / made" in out and "settling time" in out
    assert (tmp_path / "closed_loop.png").stat().st_size > 10_000
    assert main(["track", "--x", "0.5", "--theta", "0"]) == 2
    assert "beyond the stated travel" in capsys.readouterr().err


def test_quasi_static_layer_is_refused_for_the_fine_loop():
    # Parameters.paper(): no layer damping, the 12 MHz stick ringing aliases into the loop
    with pytest.raises(ValueError, match="undamped mode .* aliases into the fine loop"):
        design_fine_loop(Parameters.paper(), "linear")


def test_reaches_a_target_on_a_plant_whose_skid_outlasts_the_lull(wide_box, late_controller):
    # designed on a wide-box plant whose skid runs 10 us past the default lull, run on a copy
    # perturbed in N, mu and q33: the drive, the skipped skid readings and the step curve are its own
    c = late_controller
    for mode in ("linear", "angular"):
        # the designed lull covers the model's skid; readings up to twice as long after it are skipped
        assert c.drive_design[mode].clean and c.reach[mode].restick_time < c.drives[mode].lull
        assert c.skid_time[mode] == pytest.approx(2 * c.reach[mode].restick_time)
    plant = perturbed(wide_box.late, np.random.default_rng(4))
    r = run_closed_loop(plant, c, target=(-2.1e-6, 0.37e-3), sensor=dataclasses.replace(c.sensor, seed=3))
    assert_reaches(r, max_settling_time="budget")


def test_controller_refuses_a_plant_that_never_sticks_again(wide_box):
    with pytest.raises(ValueError, match="not steppable in linear mode.*never re-sticks"):
        PositioningController(wide_box.slider)


def test_reaches_a_target_on_a_copy_whose_fine_gain_has_the_other_sign(wide_box):
    # a wide-box plant whose linear push-pull residual nearly cancels; its copy (N +24 %, mu +1.4 %,
    # q33 -9.5 %: inside the box the loop is specified for) moves the other way per volt in stick
    model = wide_box.residual
    plant = dataclasses.replace(model, q33=0.9047, N=0.04358, mu_s=0.2536, mu_c=0.2029)
    g_model, g_plant = (float(control.dcgain(discrete_stick_model(p, "linear", 1e-4)[0, 0])) for p in (model, plant))
    assert g_model > 0 > g_plant
    c = PositioningController(model)
    # a move of a dozen steps whose landing needs the fine voltage (a fixed sensor seed: a PI that keeps
    # the model's sign pushes to the wrong bound and cycles between fine and coarse, 4 x the budget)
    r = run_closed_loop(plant, c, target=(-0.3e-6, 0.0), sensor=dataclasses.replace(c.sensor, seed=2))
    assert_reaches(r, max_settling_time="budget")
    assert r.fine_gain["linear"] < 0  # learnt in stick: the plant's sign
