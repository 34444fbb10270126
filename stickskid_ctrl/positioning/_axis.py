"""The supervisor of one mode: its states, the coarse plan (landing, floor), the fine PI tick, hold.

:class:`~stickskid_ctrl.positioning.controller.PositioningController` and its
:class:`~stickskid_ctrl.positioning.controller.Session` drive one
:class:`_Axis` per mode; the rules are described in
:mod:`stickskid_ctrl.positioning.controller`.
"""

from __future__ import annotations

import math
from enum import IntEnum

from ._pi import TO_EXIT, TO_HOLD, held, pi_tick
from ._step_learning import StepLearner

__all__ = ["CHEAP_LANDING", "DWELL", "FIRST_CHUNK", "ONE_BY_ONE", "SupervisorState", "STATES"]

#: Longest first coarse chunk of a move (periods): the plant's step may differ from the model's.
FIRST_CHUNK = 16
#: The last periods of a move up to this many are planned one by one, each re-planned (_Axis._plan).
ONE_BY_ONE = 4
#: A landing of at most this many single steps makes an exit from a voltage bound cheap (_pi.pi_tick's
#: `cheap_exit`): a move's own landing, its last periods one by one.
CHEAP_LANDING = ONE_BY_ONE
#: What :meth:`_Axis.next_chunk` returns for a dwell at 0 V until its last skids are read.
DWELL = "dwell"

class SupervisorState(IntEnum):
    """Supervisor state of one mode, in the order a move goes through them."""

    WAIT = 0  #: the other mode's coarse move goes first
    COARSE = 1  #: stepping: chunks of sawtooth periods
    FINE = 2  #: the PI on the stick travel
    EXIT = 3  #: the fine voltage ramps back to 0 V before a coarse chunk
    HOLD = 4  #: within tolerance; the PI keeps the voltage

    def __str__(self):
        return self.name.lower()


#: Names of the supervisor states in :class:`SupervisorState` order (plot labels).
STATES = tuple(str(s) for s in SupervisorState)


class _Axis:
    """Supervisor state of one mode."""

    def __init__(self, ctl, mode, target):
        self.ctl = ctl
        self.mode = mode
        self.target = target
        self.tol = ctl.tol[mode]
        self.obs = ctl.new_observer(mode)
        self.design = ctl.fine[mode]
        self.state = SupervisorState.WAIT
        self.U = 0.0
        self.e_prev = None
        self.sat = 0
        self.settle = 0
        self.hold_since = None
        self.recheck = False  # handed to fine while another mode waited: decide again before its first tick
        self.cheap_exit = False  # set when a landing ends: a new landing is a few steps (_pi.pi_tick)
        self._single_steps = 0  # single-period chunks planned since the last landing ended
        self.fine_from = -math.inf  # no fine voltage before this time (a skid may still run)
        self.dwell_until = -math.inf  # no coarse chunk before this time (its last chunk is not seen yet)
        self._waited_std = math.inf  # the estimate's std at the last wait for one that can tell the reach
        self.steps_commanded = 0
        self.floor = ctl.floor[mode]  # raised when steps near it go missing on the plant
        r = ctl.reach[mode]
        self.steps = StepLearner(self, ctl.drives[mode], ctl.skid_time[mode], ctl.amplitude,
                                 r.step_amplitudes)
        self.lowest = min(r.threshold, ctl.amplitude)  # the floor: not below the model's threshold
        self._sequence = None  # (estimate before, move planned, largest amplitude) of the coarse chunks since
        self._full_planned = {1: None, -1: None}  # per direction, the learnt full step at its last long chunk
        self.history = []  # (t, state)

    def set_state(self, t, state):
        if state == SupervisorState.FINE and self.state in (SupervisorState.WAIT, SupervisorState.COARSE):
            # a landing ends: a new one costs what it did, cheap where it took a few single steps (a hand-over
            # decided again, and a return from hold, keep its verdict)
            self.cheap_exit = self._single_steps <= CHEAP_LANDING
            self._single_steps = 0
        if state != self.state or not self.history:
            self.history.append((t, state))
        self.state = state
        if state == SupervisorState.HOLD:
            self.hold_since = t
        if state == SupervisorState.FINE:
            self._waited_std = math.inf
            self.e_prev = None
            self.sat = 0
            self.settle = 0

    # ---------------------------------------------------------------- coarse
    def next_chunk(self, t):
        """(n periods, amplitude V, direction) of the next coarse chunk, None when in the fine window, or
        DWELL (wait at 0 V until ``self.dwell_until``)."""
        ctl = self.ctl
        # at the present voltage (0 V: a chunk starts from it), not at the fine filter's last reading's
        x, std = self.obs.estimate(t, U=self.U)
        kappa = self.obs.kappa
        g = self.obs.fine_gain
        lo, hi = ctl.u_range
        half = 0.5 * abs(g) * (hi - lo)
        enter = 0.5 * half  # hysteresis: fine mode leaves only when its voltage saturates
        missing = self.steps.observe(x, std)
        if missing is not None:  # a single step the plant did not make: it does not skid there
            self.lowest = max(self.lowest, min(1.05 * missing, ctl.amplitude))
            self.floor = min(ctl.amplitude, max(self.floor, 1.15 * missing))
        read = self.obs.kind == "fine"  # an estimate of the fine filter: read at 0 V, the fine phase's gain
        if read:
            self._learn_floor(x)
        # the skids not read yet at the learnt steps of their bands, not at the observer's kappa a(A)
        D = self.target - (x + self.steps.unread_correction()) - g * 0.5 * (lo + hi)  # the window's middle
        sure = half - 2.0 * std  # the reach from the window's middle that the estimate surely covers
        # within the band (half the reach); or, read, surely inside the reach
        if abs(D) <= enter or (read and abs(D) <= sure):
            unread_until = self.steps.unread_until()
            if std > enter and unread_until > self.obs.t:
                # the hand-over would rest on skids not read yet whose spread exceeds its band: first
                # their readings (the first stick readings after the last skid)
                self.dwell_until = max(self._readings_after(unread_until), t + ctl.sensor.period)
                return DWELL
            return None
        if read and std > enter and abs(D) - 2.0 * std <= half and std < 0.9 * self._waited_std:
            # read, the estimate cannot tell whether the target is inside the fine window's reach: a step
            # taken on it is a draw on the readings' noise; first more readings at 0 V, while they still
            # make it surer (by a tenth a wait)
            self._waited_std = std
            self.dwell_until = self._readings_after(t)
            return DWELL
        self._waited_std = math.inf
        way = 1 if D > 0 else -1
        if (self.floor > self.lowest and self.steps.seen_near(self.floor, way)
                and self.steps.step(self.floor, way) > half):
            # a step seen at the floor does not fit in the fine window: lower it along the learnt curve
            self.floor = max(self.steps.amplitude_for(half, self.lowest, way), self.lowest)
        # a single step lands where its hand-over will take it: within the band, or, when the step is read
        # at 0 V before the next plan (a dwell follows each chunk), surely inside the reach
        land = max(enter, sure) if ctl.dwell[self.mode] > 0.0 else enter
        chunk = self._plan(abs(D), way, land)
        n, A, sgn = chunk
        self._single_steps += n == 1
        self.steps.planned(t, n, A, sgn)
        x0, planned, a_max = self._sequence
        self._sequence = (x0, planned + n * sgn * kappa * self.obs.effective_amplitude(A), max(a_max, A))
        return chunk

    def _readings_after(self, since):
        """When (s) a wait at 0 V ends: two readings taken after `since` (s) have arrived, their latency over."""
        sensor = self.ctl.sensor
        return since + sensor.latency + 2.0 * sensor.period

    def _learn_floor(self, x):
        """From an estimate in stick: the coarse chunks since the last one moved it by under half the
        steps planned, all below the full amplitude: the plant does not skid there, raise the floor."""
        if self._sequence is not None:
            x0, planned, a_max = self._sequence
            if a_max < self.ctl.amplitude and abs(x - x0) < 0.5 * abs(planned):
                self.floor = min(self.ctl.amplitude, 1.15 * max(self.floor, a_max))
        self._sequence = (x, 0.0, 0.0)

    def _plan(self, dist, sgn, land):
        """(n, A, direction) of the chunk towards a distance `dist` away in direction `sgn`; a single
        step whose overshoot is at most `land` is taken as it is (no step back)."""
        ctl = self.ctl
        D = sgn * dist
        # steps on the model's step curve, scaled by the learnt kappa and the ratios seen near the floor
        s_max = self.steps.step(ctl.amplitude, sgn)
        floor = self.floor
        # a single step reversing the last chunk: at the step learnt for such steps, where one was seen
        rev = self.steps.reverses(sgn)
        s_floor = self.steps.step(floor, sgn, rev)
        # the smaller step of the two ends: on a curve with regimes the full step may be several times
        # smaller than the floor's (13 nm at 150 V, 43 nm at 127 V)
        s_top = self.steps.step(ctl.amplitude, sgn, rev)
        low = floor if s_floor <= s_top else ctl.amplitude
        s_floor = min(s_floor, s_top)
        if abs(D) >= s_floor:
            n, A = self._landing(abs(D), s_floor, s_max, low, sgn, rev)
            if n <= ONE_BY_ONE:
                return 1, A, sgn  # the last periods one by one, re-planned
            # long runs in one chunk at the full amplitude, where the plant's step is learnt (the step
            # curve's shape between amplitudes is the model's, and a plant's may differ by a fifth); the
            # first chunk of a move at most FIRST_CHUNK periods, so the step is learnt before a long run
            chunk = n - 3
            if not self._step_learnt(sgn):
                chunk = min(chunk, FIRST_CHUNK)
            return chunk, ctl.amplitude, sgn
        if abs(abs(D) - s_floor) <= land:
            return 1, low, sgn
        # a step back, sized so that two of the smaller steps land: 2 s_floor - |D| (> s_floor)
        rev_back = self.steps.reverses(-sgn)
        back = min(2.0 * s_floor - abs(D), self.steps.step(ctl.amplitude, -sgn, rev_back))
        return 1, self.steps.nearest_amplitude(back, floor, -sgn, rev_back), -sgn

    def _step_learnt(self, sgn):
        """The learnt full step in direction `sgn` moved by under 5 % since the last long chunk that way
        was planned (False before the first).

        Near the skid threshold the plant's step at a given amplitude may be many times the model's,
        and a plant may step unequally both ways: until the estimate has settled in that direction,
        chunks stay short (at most FIRST_CHUNK periods), so a long run never goes out on a step still
        being learnt.
        """
        full, before = self.steps.step(self.ctl.amplitude, sgn), self._full_planned[sgn]
        self._full_planned[sgn] = full
        return before is not None and abs(full - before) <= 0.05 * abs(full)

    def _landing(self, dist, s_floor, s_max, low, sgn, reverses=False):
        """(n, amplitude V) of the n steps, each in [s_floor, s_max], whose sum comes nearest `dist`;
        s_floor is the step at the amplitude `low` (V), the floor or the full amplitude (the first step
        reversing the last chunk: `reverses`).

        n = ceil(dist / s_max) steps land exactly when they can each be at
        least s_floor; when they cannot (dist between n - 1 steps at full
        amplitude and n at `low`), the nearer of the two.
        """
        ctl = self.ctl
        n = math.ceil(dist / s_max - 1e-9)
        if n * s_floor <= dist * (1 + 1e-9) or n == 1:
            return n, self.steps.nearest_amplitude(dist / n, self.floor, sgn, reverses)
        if dist - (n - 1) * s_max <= n * s_floor - dist:
            return n - 1, ctl.amplitude
        return n, low

    # ---------------------------------------------------------------- fine
    def fine_tick(self, t, dt):
        """New voltage at t + dt (V) from the PI; updates the state (fine -> hold or exit)."""
        d = self.design
        x, s = self.obs.estimate(t, U=self.U)
        e = self.target - x
        if self.e_prev is None:
            self.e_prev = e  # bumpless: no proportional kick on entry
        # gains designed for the model's static gain, scaled to the learnt one; the one PI of both paths
        u, self.sat, self.settle, verdict = pi_tick(
            self.U, e, self.e_prev, self.obs.fine_gain, d.dc_gain, d.kp, d.ki, dt, d.slew_limit,
            d.u_range[0], d.u_range[1], self.tol, s, self.sat, self.settle, self.cheap_exit)
        self.e_prev = e
        if verdict == TO_EXIT:
            self.set_state(t, SupervisorState.EXIT)
        elif verdict == TO_HOLD:
            self.set_state(t, SupervisorState.HOLD)
            u = self.U
        return u

    def exit_tick(self, dt):
        lim = self.design.slew_limit * dt
        return math.copysign(max(abs(self.U) - lim, 0.0), self.U)

    def hold_check(self, t):
        x, s = self.obs.estimate(t, U=self.U)
        # in hold the estimate is certain (std < tol / 4): a drift past a quarter tol is real (at a bound:
        # past what is surely within the tolerance)
        lo, hi = self.design.u_range
        if not held(self.U, self.target - x, self.obs.fine_gain, lo, hi, self.tol, s):
            self.set_state(t, SupervisorState.FINE)
