"""The lean path of a control loop's short spans: :class:`SpanSimulator` and what it returns, :class:`Span`.

A loop continues each mode's plant span after span from the previous span's
end state, with the same parameters, sample interval and options every
time. :func:`~stickskid_ctrl.simulate` checks every argument and builds a
whole :class:`~stickskid_ctrl.sim.result.SimulationResult` on each call; a
:class:`SpanSimulator` checks the parameters, mode and sample interval once,
each drive peak voltage once, and builds only the samples, end state and
skids a loop reads. The kernel run is the same code as :func:`simulate`'s,
so the numbers are the same bit for bit.

Examples
--------
>>> from stickskid_ctrl import Parameters, PlantState, Sawtooth, simulate
>>> from stickskid_ctrl.sim.spans import SpanSimulator
>>> p, d = Parameters.dynamic(), Sawtooth(amplitude=100.0)
>>> spans = SpanSimulator(p, "linear", 1e-6)
>>> first = spans(d, 2 * d.period, PlantState.rest("linear", params=p))
>>> then = spans(d, 3 * d.period, first.final_state)
>>> whole = simulate(p, d, "linear", 3 * d.period, sample_time=1e-6)
>>> bool(then.position[-1] == whole.position[-1]), then.skids.tolist()
(True, [1])
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._validate import check_real
from ..model.params import check_mode, check_params
from ..model.plant import SwitchKind
from . import _checks, _output, _run, _setup
from .drive import PiecewiseLinear, Sawtooth
from .result import PlantState, SimulationResult, events_per_period
from .simulate import simulate

__all__ = ["Span", "SpanSimulator"]

_NO_PERIODS = np.zeros(0, dtype=int)
_NO_PERIODS.setflags(write=False)

#: simulate's keyword defaults: the options of every span (each written once, in simulate's signature);
#: atol None (simulate's default per peak voltage) is what the set-up below assumes.
_DEFAULTS = simulate.__kwdefaults__
_OPTIONS = tuple(_DEFAULTS[k] for k in ("rtol", "atol", "max_step", "max_events", "max_steps", "stick_solver"))


class Span(NamedTuple):
    """What a control loop reads of a simulated span.

    Attributes
    ----------
    t : ndarray
        Sample times (s), as ``SimulationResult.t``.
    position : ndarray
        x (m) or theta (rad) at `t`.
    U : ndarray
        Drive voltage (V) at `t`.
    final_state : PlantState
        Where the span ended; the next span continues it.
    success : bool
        The solver reached the end of the span.
    message : str
        The solver's message, as ``SimulationResult.message``.
    skids : ndarray of int
        Skids starting in each whole drive period of the span, as
        ``SimulationResult.skids_per_period()`` (empty without whole periods).
    """

    t: np.ndarray
    position: np.ndarray
    U: np.ndarray
    final_state: PlantState
    success: bool = True
    message: str = ""
    skids: np.ndarray = _NO_PERIODS

    @classmethod
    def of(cls, result: SimulationResult) -> "Span":
        """The Span of a SimulationResult.

        Parameters
        ----------
        result : SimulationResult
        """
        return cls(result.t, result.position, result.U, result.final_state, result.success, result.message,
                   result.skids_per_period())


class SpanSimulator:
    """``simulate(params, drive, mode, t_end, initial=state, sample_time=sample_time)`` for a loop's spans, lean.

    The arguments that stay the same over a loop are checked here, once;
    each drive peak voltage is checked against the layer's range the first
    time it comes (that span also runs the kernel's argument checks). A call
    then sets up the kernel run, runs it and returns a :class:`Span`: the
    same samples, end state and skids as :func:`~stickskid_ctrl.simulate`
    with its default options, bit for bit. A call whose `state` is of other
    parameters or another mode, whose drive is not a Sawtooth or a
    PiecewiseLinear, or whose `t_end` is not after the state, is
    :func:`simulate`'s, with all its checks and messages.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    sample_time : float
        Output sample interval (s) on the grid anchored at t = 0, positive.

    Notes
    -----
    What is not checked on a span: that the drive starts at the state's
    voltage (:func:`simulate` refuses a voltage step), and the numbers of
    a state of these parameters, which it has from the run that made it (a
    state of no run, such as :meth:`PlantState.rest
    <stickskid_ctrl.sim.result.PlantState.rest>` or a detached one, has its
    numbers checked as :func:`simulate` checks them).
    """

    def __init__(self, params, mode, sample_time):
        check_params(params)
        self.params = params
        self.mode = check_mode(mode)
        self.sample_time = check_real("sample_time", sample_time, "positive", unit="s")
        self._u_checked = -math.inf  # the highest drive peak voltage (V) checked against the layer's range
        self._setups = {}  # small_peak_phi -> (packed parameters, stick Modal)

    def __call__(self, drive, t_end, state):
        """Simulate the span from `state` to `t_end` under `drive`.

        Parameters
        ----------
        drive : Sawtooth, PiecewiseLinear or callable
            The voltage U(t) (V) of the span, starting at the state's voltage.
        t_end : float
            End of the span (s), absolute, after ``state.t``.
        state : PlantState
            Where the span starts: ``PlantState.rest(mode, params=params)`` or
            the ``final_state`` of the previous span.

        Returns
        -------
        Span
        """
        if (type(drive) not in (Sawtooth, PiecewiseLinear) or not isinstance(state, PlantState)
                or (state.params is not self.params and state.params is not None) or state.mode != self.mode
                or not (isinstance(t_end, float) and state.t < t_end < math.inf)):
            return Span.of(simulate(self.params, drive, self.mode, t_end, initial=state,
                                    sample_time=self.sample_time))
        if state.params is None:  # a state of no run (rest, or detached): its numbers, as simulate checks them
            _checks.check_state_values(state)
        u_ref = drive.u_max
        if not u_ref <= self._u_checked:  # a higher peak voltage than so far: in the layer's range?
            _checks.check_drive_range(self.params, u_ref)
            self._u_checked = u_ref
        _checks.output_budget(state.t, t_end, self.sample_time, getattr(drive, "period", None), "samples",
                              _DEFAULTS["max_samples"])
        u_ref = max(u_ref, 1.0)
        # the set-up depends on the peak only through the stick solver's choice (and atol: computed)
        small = _setup.small_peak_phi(self.params, u_ref)
        checked = small not in self._setups  # a new set-up: the span runs the kernel's argument checks
        if checked:
            self._setups[small] = _setup.setup(self.params, self.mode, float(u_ref), _OPTIONS[-1], False)
        p, lin = self._setups[small]
        plant = (p, lin, _run.reference_atol(self.params, float(u_ref), float(_OPTIONS[0])), False)
        run = _run.prepare(plant, drive, state, t_end, self.sample_time, _OPTIONS, _DEFAULTS["max_samples"])
        ends, switch, kinds, stats = _run.kernel(run, drive, checked=checked)
        t, cols, final, success, message = _run.outcome(self.params, drive, self.mode, run, ends, stats)
        pos = cols[_output.ROW_POS]
        skids = _NO_PERIODS
        if type(drive) is Sawtooth:
            period_t, _ = _run.periods(run.bounds, t, pos)
            skids = events_per_period(period_t, drive.period, switch[0], kinds, (SwitchKind.STICK_TO_SKID,))
        return Span(t, pos, cols[_output.ROW_U], final, success, message, skids)
