"""The positioning controller: the supervisor (coarse steps, fine voltage, hold) of both modes.

(Named ``controller`` rather than ``control`` so that a script run from
inside the package folder can never shadow python-control, which every
module here imports as ``control``.)

The supervisor brings one mode after the other near its target with
sawtooth steps (coarse), then holds the hemisphere in stick and moves the
voltage alone (fine) and finally holds:

* **coarse**: from the estimated distance D and the learnt step per volt
  kappa, n = ceil(abs(D) / (kappa a(A_max))) periods; the last three one by
  one at the amplitude A with a(A) = abs(D) / (n kappa), so that they land
  on the target (a(A): the model's step curve of
  :func:`stickskid_ctrl.analysis.reach.reachability` over its step per volt,
  A itself for a plain plant) (voltage-proportional control, Rakotondrabe),
  re-planned with what the observer learnt; the frequency stays at its
  maximum (the settling budget counts steps at full frequency). The periods
  before them go as one chunk at the full amplitude, where the plant's step
  is learnt (the model's curve is measured every 15 % of the amplitude, and
  a plant's step may jump by a fifth between those amplitudes, elsewhere
  than the model's). When no n lands
  exactly, the nearer of n - 1 full steps and n at the floor. Chunks stay
  at most ``FIRST_CHUNK`` periods until the learnt full step in their
  direction has settled (moved under 5 % over a chunk that way: a plant may
  step unequally both ways). Each plan reads the estimate at the present
  voltage (0 V after a fine phase's exit, not the voltage of the fine
  filter's last reading), with the skids not read yet at their bands'
  learnt steps. A mode handed to fine while the other waits for its turn
  runs no fine tick before the other's coarse move is over; its hand-over
  is then decided again on the estimate of that instant, its last steps
  read; a hand-over less certain than its band because of skids not read
  yet waits at 0 V for their readings first. The band is
  half the fine window's reach (hysteresis: fine mode leaves only at a
  voltage bound); once read in the fine filter (after a wait or a fine
  phase, whose gain is the one the fine phase uses, not the coarse filter's
  gain learnt on ramps), a target surely (two standard deviations) inside
  the reach is handed over too. Such an estimate, less certain than the
  band, that cannot tell whether the target is inside the reach takes no
  step either: it waits at 0 V for more readings, as long as they make it
  surer by a tenth a wait (a step on it would be a draw on the readings'
  noise).
  The steps planned are the model's step curve corrected per band of
  amplitude and direction by the steps seen
  (:class:`~stickskid_ctrl.positioning._step_learning.StepLearner`: near
  the threshold a shift of the threshold changes the step at a given
  amplitude many-fold, and the plant's curve is not the model's scaled; a
  direction with no step seen yet takes the observer's ``kappa a(A)``, one
  with no step seen at the full amplitude the other direction's correction
  there; the first step of a chunk that reverses the last one is learnt,
  and planned, as a band of its own: on a plant whose skids outlast the
  period it depends on the direction of the step before). The smallest
  step is the smaller of the floor's and the full one's (a curve with
  regimes may step several times more at the floor).
  The observer's prior on kappa covers the analytic step
  (:func:`kappa_prior_std`): a model whose full amplitude sits near its
  threshold steps far less than a plant whose threshold is lower, and the
  first chunk's surprise is then learnt as kappa. No amplitude goes below the *floor*, the model's
  skid threshold times ``1 + threshold_margin``: the threshold scales as
  mu_s N / q33, and the margin covers the plant's uncertainty; lowered
  where the model's step is half the stick travel when a floor step would
  not fit in the fine window, lowered along the learnt curve (not below
  the model's threshold) when a step seen at the floor does not fit in it,
  and raised 15 % when steps near it go missing (the estimate in stick
  moved by under half the steps planned, or a band's learnt step is under
  a tenth of the model's or within two standard deviations of nothing,
  and surely under half of it; the learner weighs each correction by the
  read part of the estimate). A distance shorter than a step at the floor is
  covered by one step at the floor when the overshoot lands in the hand-over
  band (with a dwell after each chunk, which reads the step before the next
  plan: surely inside the reach), else by a step back sized so that the next
  lands. When the
  drive leaves no stick reading in a period (a skid that runs to the next
  abrupt slope), each chunk is followed by a dwell at 0 V until stick
  readings after its last skid have arrived: the steps are seen there.
* **fine**: a PI in velocity form (so no windup: it integrates the applied
  voltage, clamped to ``u_range``) on the observer's estimate, designed on
  the linear stick model by :func:`design_fine_loop` and scaled to the
  fine gain the observer learns, its sign included (the push-pull residual
  is a difference of two near terms: a plant within q33 +-10 % of its model
  may move the other way per volt); the voltage moves as
  a ramp between control instants, slower than the stick limit
  (:func:`stickskid_ctrl.analysis.limits.stick_limit_slope`). Entered from U = 0
  with the PI's memory set to the present error: bumpless. When the voltage
  sits at a bound while the error pushes past it and lies outside the hold
  band (by two standard deviations, or with a standard deviation within
  the band, as certain as a hold), the residual is outside the fine window:
  the voltage ramps back to 0 and coarse mode resumes, unless the error
  is surely (two standard deviations) within the tolerance: the loop can
  do no better at the bound, and it holds there. It leaves too where such
  a hold would take more readings than a new landing's
  (:func:`~stickskid_ctrl.positioning._pi.hold_costs_more`), if the last
  landing took at most ``CHEAP_LANDING`` single steps.
* **hold**: U frozen once the error is small and the estimate certain (two
  fine ticks in a row inside a quarter tolerance); back to fine when the
  estimate leaves that band (held at a bound: once it is no longer surely
  within the tolerance).

Both modes: the linear move first, then the angular one, one mode stepping
at a time while the other holds its voltage in stick; fine and hold run on
both together (the two modes are separate plants, docs/model.md §6).

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.positioning.controller import PositioningController
>>> c = PositioningController(Parameters.dynamic())
>>> c.drives["angular"].fall_time, c.drives["angular"].lull   # designed: the default drive is clean here
(2e-06, 2e-06)
>>> f"floor {c.floor['linear']:.1f} V, skids read as such up to {c.skid_time['linear'] * 1e6:.2f} us"
'floor 21.4 V, skids read as such up to 0.99 us'
"""

from __future__ import annotations

import dataclasses
import math

from .._validate import check_real
from ..analysis.drive_design import design_drive
from ..analysis.reach import check_u_range, reachability
from ..analysis.steps import analytic_step_gain
from ..model.params import MODES, check_params
from ..sim.clock import last_sample
from ..sim.drive import PiecewiseLinear, Sawtooth
from ._axis import DWELL, FIRST_CHUNK, STATES, SupervisorState, _Axis
from .fine_loop import FineLoopDesign, check_latency, design_fine_loop
from .observer import KAPPA_UNCERTAINTY, AxisObserver
from .sensor import PositionSensor

__all__ = ["SupervisorState", "STATES", "FIRST_CHUNK", "FineLoopDesign", "design_fine_loop", "PositioningController",
           "kappa_prior_std"]

#: The observers' step nonlinearity: relative standard deviation of a step at the model's skid
#: threshold. The plant's threshold (mu_s N / q33) may lie up to 1.73 times either side of the
#: model's, so its step there is anywhere from nothing to a multiple of the model's: known to about
#: half of itself (0.5); the spread falls as (A_th / A)^2 up to the full amplitude.
STEP_SPREAD = 0.5


def kappa_prior_std(kappa, analytic):
    """The observer's relative prior standard deviation of kappa alone, from the model's step per volt
    `kappa` (its full step over the full amplitude) and the `analytic` one (m/V or rad/V, both).

    A model whose full amplitude sits near its skid threshold steps far less than
    :func:`~stickskid_ctrl.analysis.steps.analytic_step_gain` (the step far above the threshold); a plant
    whose threshold is lower (it scales as mu_s N / q33) steps up to about the analytic step there. The
    prior covers that: ``KAPPA_UNCERTAINTY`` and the shortfall ``analytic / kappa - 1`` in quadrature, so
    that the first chunk's surprise is learnt as kappa, not spread over the position and the fine gain.

    Parameters
    ----------
    kappa : float
        The model's step per volt (m/V or rad/V), positive.
    analytic : float
        :func:`~stickskid_ctrl.analysis.steps.analytic_step_gain` of the model (same unit).

    Returns
    -------
    float
        The relative standard deviation, at least ``KAPPA_UNCERTAINTY``.

    Examples
    --------
    >>> round(kappa_prior_std(1.0, 0.9), 3), round(kappa_prior_std(0.02, 1.0), 1)
    (0.02, 49.0)
    """
    kappa = check_real("kappa", kappa, "positive")
    analytic = check_real("analytic", analytic, "positive")
    shortfall = max(analytic / kappa - 1.0, 0.0)
    return math.hypot(KAPPA_UNCERTAINTY, shortfall)


# ------------------------------------------------------------- supervisor
class PositioningController:
    """The supervisor of both modes, its fine loops, observers and limits.

    Built on a *model* of the plant (``params``): the fine loops are designed
    on its linear stick model, the step size and skid threshold are measured
    on its hybrid simulation (:func:`stickskid_ctrl.analysis.reach.reachability`);
    the observers start from them and learn the real ones on line.
    :func:`stickskid_ctrl.positioning.closed_loop.run_closed_loop` runs it on a plant.

    Parameters
    ----------
    params : Parameters
        The controller's model of the plant.
    sensor : PositionSensor, optional
        The sensor the observers are tuned for (default
        :class:`~stickskid_ctrl.positioning.sensor.PositionSensor`).
    tol_x, tol_theta : float
        Tolerances on the final position (m, rad). Defaults 1 nm and 0.1 urad.
    u_range : (float, float)
        Voltage range in stick (V), default +-150 V: the push-pull
        electrodes are driven at +U and -U (docs/model.md §1), so reversing U
        swaps them at the same field strength. Coarse drives use 0..amplitude.
    amplitude, frequency : float
        Full sawtooth amplitude (V) and frequency (Hz): 150 V, 9800 Hz.
    threshold_margin : float
        The lowest amplitude used is the model's skid threshold times
        ``1 + threshold_margin`` (default 0.75: the threshold scales as
        mu_s N / q33, and N +-30 %, mu_s +-20 %, q33 +-10 % move it by up to
        1.3 * 1.2 / 0.9 = 1.73); lower when a step there would not fit in
        half the stick travel (see the module's notes).
    bandwidth : float
        Fine-loop crossover (Hz), default 300 Hz (see :func:`design_fine_loop`).
    control_period : float
        Fine control period (s), a whole number of sensor periods; default 100 us.
    travel_x, travel_theta : float
        Stated travel: targets with abs(x) > travel_x (m) or abs(theta) >
        travel_theta (rad) are refused. Defaults 1 mm and pi rad.
    hold_time : float
        Time (s) both modes must stay in hold before the run ends; default 2 ms.
    verify_std : float
        The run ends only when both estimates' standard deviations are below
        ``verify_std`` times their tolerances (default 0.2), so that a
        remaining error is seen, and corrected, before the end.
    observer_options : dict, optional
        Keyword arguments for :class:`~stickskid_ctrl.positioning.observer.AxisObserver`
        (its ``nonlinearity`` defaults to ``STEP_SPREAD``, 0.5, here, and its
        ``kappa_uncertainty`` to :func:`kappa_prior_std` of the model's step
        per volt and the analytic one).
    drive : Sawtooth, optional
        The coarse drive's shape (fall time, lull; its amplitude and
        frequency are set from `amplitude` and `frequency`). Default: designed
        per mode on the model by :func:`stickskid_ctrl.analysis.drive_design.design_drive`
        (the plain :class:`~stickskid_ctrl.Sawtooth` for ``Parameters.dynamic()``).

    Attributes
    ----------
    drives : dict
        Per mode, the full forward drive the coarse steps scale.
    drive_design : dict
        Per mode, the :class:`~stickskid_ctrl.analysis.drive_design.DriveDesign`
        (empty when a `drive` was given).
    reach : dict
        Per mode, the model's :class:`~stickskid_ctrl.analysis.reach.Reachability`
        with that drive.
    kappa, kappa_uncertainty : dict
        Per mode, the observers' prior step per volt (m/V or rad/V: the
        model's full step over the full amplitude) and its relative standard
        deviation alone (:func:`kappa_prior_std`).
    floor, skid_time, late_skid, dwell : dict
        Per mode: the lowest coarse amplitude (V) a move starts with (the
        skid threshold times ``1 + threshold_margin``, or lower where a floor
        step would not fit in the fine window); how long (s) after an abrupt
        slope readings are skid readings, and how much of that outlasts the
        lull (s); the wait at 0 V (s) after each coarse chunk for stick
        readings after its last skid (0 where a period in four at least has a
        stick reading: the coarse filter sees the steps).

    Raises
    ------
    ValueError
        When a mode of the model is not steppable by any drive within the design's bounds, or not
        reachable (its stick travel does not cover its smallest reliable step), for an impossible
        tolerance (below three times the observer's steady-state standard deviation), or bad settings.
    """

    def __init__(self, params, *, sensor=None, tol_x=1e-9, tol_theta=0.1e-6, u_range=(-150.0, 150.0),
                 amplitude=150.0, frequency=9800.0, threshold_margin=0.75, bandwidth=300.0,
                 control_period=100e-6, travel_x=1e-3, travel_theta=math.pi, hold_time=2e-3,
                 verify_std=0.2, observer_options=None, drive=None):

        check_params(params)
        self.params = params
        self.sensor = PositionSensor() if sensor is None else sensor
        if not isinstance(self.sensor, PositionSensor):
            raise TypeError(f"`sensor` must be a PositionSensor, got {type(self.sensor).__name__}")
        self.u_range = check_u_range(u_range)
        self.amplitude = check_real("amplitude", amplitude, "in (0, 1000]", unit="V")
        self.frequency = check_real("frequency", frequency, "positive", unit="Hz")
        self.threshold_margin = check_real("threshold_margin", threshold_margin, "non-negative")
        self.control_period = check_real("control_period", control_period, "positive", unit="s")
        ratio = self.control_period / self.sensor.period
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"`control_period` = {control_period!r} s breaks the rule: must be a whole number "
                             f"of sensor periods ({self.sensor.period!r} s)")
        self.travel = {"linear": check_real("travel_x", travel_x, "positive", unit="m"),
                       "angular": check_real("travel_theta", travel_theta, "positive", unit="rad")}
        self.tol = {"linear": check_real("tol_x", tol_x, "positive", unit="m"),
                    "angular": check_real("tol_theta", tol_theta, "positive", unit="rad")}
        self.hold_time = check_real("hold_time", hold_time, "non-negative", unit="s")
        self.verify_std = check_real("verify_std", verify_std, "in (0, 1]")
        if drive is not None and not isinstance(drive, Sawtooth):
            raise TypeError(f"`drive` must be a Sawtooth or None, got {type(drive).__name__}")
        self.observer_options = dict(observer_options or {})
        self.reach, self.fine, self.kappa, self.floor, self.drives, self.drive_design = {}, {}, {}, {}, {}, {}
        self.kappa_uncertainty = {}
        self.skid_time, self.late_skid, self.dwell = {}, {}, {}
        check_latency(self.sensor.latency, bandwidth, self.control_period)  # before the costly work below
        for mode in MODES:
            if drive is None:
                dd = design_drive(params, mode, amplitude=self.amplitude, frequency=self.frequency,
                                  u_range=self.u_range)
                if dd.drive is None:
                    raise ValueError(f"the model is not steppable in {mode} mode: {dd.reason}")
                self.drive_design[mode] = dd
                self.drives[mode] = dd.drive
            else:
                self.drives[mode] = dataclasses.replace(drive, amplitude=self.amplitude, frequency=self.frequency,
                                                        direction=1, t0=0.0)
            r = reachability(params, mode, u_range=self.u_range, drive=self.drives[mode])
            if not r.covered:
                raise ValueError(f"the model is not reachable in {mode} mode: {r.message}")
            self.reach[mode] = r
            # readings up to twice the model's re-stick time after an abrupt slope are skid readings
            # (the plant's may be later); up to the whole period: no reading in skid is a stick reading
            d = self.drives[mode]
            self.skid_time[mode] = min(2.0 * r.restick_time, d.period - d.fall_time)
            self.late_skid[mode] = max(self.skid_time[mode] - self.drives[mode].lull, 0.0)
            # under one stick reading in four periods: the coarse filter cannot see the steps; each chunk
            # is followed by a dwell at 0 V until eight stick readings after its last skid have arrived
            blind = d.period - d.fall_time - max(self.skid_time[mode], d.lull) < 0.25 * self.sensor.period
            self.dwell[mode] = (self.late_skid[mode] + self.sensor.latency + 8.0 * self.sensor.period) if blind else 0.0
            self.kappa[mode] = r.full_step / self.amplitude
            self.kappa_uncertainty[mode] = kappa_prior_std(self.kappa[mode], analytic_step_gain(params, mode))
            floor = min(self.amplitude, r.threshold * (1.0 + self.threshold_margin))
            if r.step_at(floor) > 0.5 * r.stick_travel:
                # a floor step must fit in half the stick travel, or a short distance has no landing: lower
                # (to the threshold plus a margin; a plant that does not skid there raises it: steps missing)
                floor = max(r.amplitude_for(0.5 * r.stick_travel), min(1.1 * r.threshold, self.amplitude))
            self.floor[mode] = floor
            self.fine[mode] = design_fine_loop(params, mode, bandwidth=bandwidth, dt=self.control_period,
                                               latency=self.sensor.latency, u_range=self.u_range)
            obs = self.new_observer(mode)
            floor_std = obs.steady_state_std()
            if not self.verify_std * self.tol[mode] >= 1.2 * floor_std:
                name = "tol_x" if mode == "linear" else "tol_theta"
                raise ValueError(
                    f"`{name}` = {self.tol[mode]!r} is impossible: the estimate must reach a standard deviation of "
                    f"{self.verify_std:g} x tolerance, but the {mode} observer settles at {floor_std:.3g} (sensor "
                    f"noise averaged against the assumed drift); the smallest tolerance is "
                    f"{1.2 * floor_std / self.verify_std:.3g}")

    def new_observer(self, mode):
        """A fresh :class:`~stickskid_ctrl.positioning.observer.AxisObserver` of `mode`, primed with the model's step."""

        r = self.reach[mode]
        opts = dict(kappa=self.kappa[mode], threshold=r.threshold, skid_time=self.skid_time[mode],
                    step_curve=(r.step_amplitudes, r.step_sizes), nonlinearity=STEP_SPREAD,
                    kappa_uncertainty=self.kappa_uncertainty[mode])
        opts.update(self.observer_options)
        return AxisObserver(self.params, mode, self.sensor, **opts)

    def check_target(self, target):
        """Return the target as two floats (m, rad) or raise ValueError naming the stated travel."""
        if isinstance(target, (str, bytes)) or not hasattr(target, "__len__") or len(target) != 2:
            raise TypeError(f"`target` must be a pair (x in m, theta in rad), got {target!r}")
        x = check_real("target x", target[0], unit="m")  # strings are refused, not converted
        th = check_real("target theta", target[1], unit="rad")
        for name, v, mode, unit in (("x", x, "linear", "m"), ("theta", th, "angular", "rad")):
            if abs(v) > self.travel[mode]:
                raise ValueError(f"`target` {name} = {v!r} {unit} is beyond the stated travel "
                                 f"+-{self.travel[mode]!r} {unit}")
        return x, th

    def start(self, target, t0=0.0):
        """A new :class:`Session` bringing the microsystem from rest at `t0` to `target`."""
        return Session(self, self.check_target(target), t0)


class Session:
    """One run of a :class:`PositioningController` towards a target: decisions and observers.

    :func:`stickskid_ctrl.positioning.closed_loop.run_closed_loop` calls :meth:`plan` at
    the end of every span of simulated time, after delivering the readings
    that have arrived (:meth:`deliver`); :meth:`plan` returns the next span
    and the drive of each mode over it, or None when the move is over.
    """

    def __init__(self, ctl, target, t0=0.0):
        self.ctl = ctl
        self.target = {"linear": target[0], "angular": target[1]}
        self.axes = {m: _Axis(ctl, m, self.target[m]) for m in MODES}
        for ax in self.axes.values():
            ax.set_state(t0, SupervisorState.WAIT)
        self.done = False
        self.t = t0

    @property
    def observers(self):
        return {m: ax.obs for m, ax in self.axes.items()}

    def deliver(self, mode, t, z):
        """Give the observer of `mode` the readings z taken at times t (in time order)."""
        self.axes[mode].obs.process(t, z)

    def _tick_after(self, t):
        # control instants on the sensor's grid, computed as the simulator's grid is
        dt = self.ctl.sensor.period
        m = int(round(self.ctl.control_period / dt))
        k = (last_sample(t, m * dt) + 1) * m
        return k * dt

    def plan(self, t):
        """The next span: (t_next, {mode: drive}), or None when every mode has held long enough."""
        self.t = t
        axes = [self.axes[m] for m in MODES]
        coarse, chunk = self._coarse_axis(t, axes)
        if coarse is not None:
            t_next, drives = self._coarse_span(t, coarse, chunk)
        else:
            if self._finished(t, axes):
                self.done = True
                return None
            t_next, drives = self._voltage_span(t, axes)
        for a in axes:
            if a.mode not in drives:
                drives[a.mode] = PiecewiseLinear([t, t_next], [a.U, a.U])
            a.obs.add_drive(t, t_next, drives[a.mode])
        return t_next, drives

    def _take_coarse(self, t, a):
        """The next coarse chunk of axis a, DWELL (a stays in coarse mode and waits at 0 V until its
        ``dwell_until``), or None after sending a to fine mode."""
        was_coarse = a.state == SupervisorState.COARSE
        chunk = a.next_chunk(t)
        if chunk is DWELL:
            a.set_state(t, SupervisorState.COARSE)
            a.recheck = False
            return chunk
        a.set_state(t, SupervisorState.FINE if chunk is None else SupervisorState.COARSE)
        a.recheck = chunk is None and any(b.state == SupervisorState.WAIT for b in self.axes.values())
        if chunk is None and was_coarse:
            # the last skid may outlast the lull: no fine voltage until the hemisphere sticks again
            a.fine_from = t + self.ctl.late_skid[a.mode]
        return chunk

    def _coarse_axis(self, t, axes):
        """(axis, chunk) of the mode that steps next, or (None, None): modes in order, one at a time."""
        coarse = next((a for a in axes if a.state == SupervisorState.COARSE), None)
        if coarse is not None and t < coarse.dwell_until - 1e-12:
            return coarse, None  # the dwell after a chunk the coarse filter cannot see
        if coarse is not None:
            chunk = self._take_coarse(t, coarse)
            if chunk is not None:
                return coarse, (None if chunk is DWELL else chunk)
        # hand out the coarse token
        for a in axes:
            if a.state == SupervisorState.WAIT:
                if a.obs.n_updates >= 3:
                    chunk = self._take_coarse(t, a)
                    if chunk is not None:
                        return a, (None if chunk is DWELL else chunk)
                return None, None
            if (a.state == SupervisorState.EXIT and a.U == 0.0) or a.recheck:
                # a mode handed to fine while another waited has run no fine tick yet: its hand-over is
                # decided again on the estimate of now, with its last steps' readings in
                chunk = self._take_coarse(t, a)
                if chunk is not None:
                    return a, (None if chunk is DWELL else chunk)
        return None, None

    def _coarse_span(self, t, axis, chunk):
        """n sawtooth periods of the stepping mode (the others hold their voltage), or its dwell (chunk None)."""
        if chunk is None:
            return axis.dwell_until, {}
        n, A, sgn = chunk
        saw = dataclasses.replace(self.ctl.drives[axis.mode], amplitude=A, direction=sgn, t0=t)
        axis.steps_commanded += n
        if self.ctl.dwell[axis.mode] > 0.0:
            axis.dwell_until = t + n * saw.period + self.ctl.dwell[axis.mode]
        return t + n * saw.period, {axis.mode: saw}

    def _finished(self, t, axes):
        """Every mode has held its target for the hold time with a certain estimate."""
        ctl = self.ctl
        if not all(a.state == SupervisorState.HOLD for a in axes):
            return False
        for a in axes:
            a.hold_check(t)
        return (all(a.state == SupervisorState.HOLD for a in axes) and t - max(a.hold_since for a in axes) >= ctl.hold_time - 1e-12
                and all(a.obs.estimate(t, U=a.U)[1] <= ctl.verify_std * a.tol for a in axes))

    def _voltage_span(self, t, axes):
        """One control period of fine / exit ramps (or a long span when everything holds)."""
        ctl = self.ctl
        on_tick = abs(t / ctl.control_period - round(t / ctl.control_period)) < 1e-6
        waiting = any(a.state == SupervisorState.WAIT for a in axes)
        if waiting or any(a.state in (SupervisorState.FINE, SupervisorState.EXIT) for a in axes):
            t_next = self._tick_after(t)
        else:
            # everything holds: long spans, checked at each
            t_next = self._tick_after(t + max(ctl.hold_time / 4, ctl.control_period) - ctl.control_period)
        dt = t_next - t
        drives = {}
        for a in axes:
            if a.state == SupervisorState.FINE and on_tick and not waiting and t >= a.fine_from - 1e-12:
                u = a.fine_tick(t, dt)
            elif a.state == SupervisorState.EXIT and on_tick:
                u = a.exit_tick(dt)
            else:
                u = a.U
            drives[a.mode] = PiecewiseLinear([t, t_next], [a.U, u])
            a.U = u
        return t_next, drives
