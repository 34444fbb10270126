"""Closed-loop positioning on the hybrid plant: reachability, the run, its result, a test helper.

The plant is :func:`stickskid_ctrl.simulate`, never a linear model: each mode
is its own hybrid plant (docs/model.md §6 treats the linear and angular modes as
separately driven), continued span after span with ``initial=`` (exact), the
drive of each span chosen by the controller (a whole number of sawtooth
periods, or a voltage ramp in stick). Between the plant and the controller
sits the sensor (:class:`~stickskid_ctrl.positioning.sensor.PositionSensor`), with its
noise, quantisation, latency and lost samples.

Reachability (docs/model.md §7, §11): in stick the alumina moves only the
push-pull residual per volt, (rs q33 d33 / ri + q31 d31) U in linear mode,
so the voltage range covers a short *stick travel*; a sawtooth step shrinks
with its amplitude until, below a threshold, the hemisphere no longer skids.
A target is always reachable (one more step, then the voltage) only if the
stick travel covers the smallest reliable step.

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.positioning.closed_loop import reachability
>>> r = reachability(Parameters.dynamic(), "linear")
>>> r.covered, f"{r.stick_travel * 1e9:.1f} nm", f"{r.threshold:.1f} V"
(True, '12.0 nm', '12.2 V')
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .._validate import check_real
from ..analysis.reach import reachability
from ..model.params import MODES, Parameters, check_params
from ..sim.clock import on_grid
from ..sim.drive import Sawtooth
from ..sim.simulate import PlantState
from ..sim.spans import SpanSimulator
from . import fine_ticks
from .controller import STATES, PositioningController
from .sensor import PositionSensor

__all__ = ["ClosedLoopResult", "run_closed_loop", "assert_reaches",
           "perturbed"]


def perturbed(params, rng, *, N=0.3, mu=0.2, q33=0.1):
    """A copy of `params` with N, (mu_s, mu_c) and q33 scaled by uniform factors in 1 +- the given spans.

    mu_s and mu_c take the same factor (mu_s >= mu_c is kept). `rng` is a
    numpy Generator. The plant/model mismatch the loop is specified for: N +-30 %, mu +-20 %,
    q33 +-10 %.
    """
    fN, fm, fq = (1 + s * rng.uniform(-1, 1) for s in (N, mu, q33))
    return dataclasses.replace(params, N=params.N * fN, mu_s=params.mu_s * fm, mu_c=params.mu_c * fm,
                               q33=params.q33 * fq)


# ------------------------------------------------------------------ result
@dataclass
class ClosedLoopResult:
    """A closed-loop run: final errors, steps, settling, mode history and trajectory.

    Positions are x (m) and theta (rad); per-mode figures are dicts keyed
    ``"linear"`` and ``"angular"``.

    Attributes
    ----------
    target : tuple of float
        (x, theta) asked.
    final_position, final_estimate : tuple of float
        True and estimated (x, theta) at the end.
    final_error : tuple of float
        True final error (x - x*, theta - theta*).
    estimated_error : tuple of float
        What the controller believes it is: estimate - target.
    estimate_std : tuple of float
        The observer's standard deviation of its final estimates.
    tolerance : tuple of float
        The controller's tolerances (m, rad).
    steps_commanded, steps_made : dict
        Sawtooth periods sent, and those in which the plant skidded (made its step).
    settling_time : float
        First instant (s) after which both true errors stay within the
        tolerances to the end of the run (NaN if they are not within at the end).
    step_time : float
        Time (s) the steps take at full amplitude and frequency: (abs(x*) /
        full step + abs(theta*) / full step) / frequency, with the plant's steps.
    settling_budget : float
        1.2 step_time + 5 ms: the time allowed to settle.
    t_end : float
        Simulated time (s).
    mode_history : dict
        Per mode, the list of (t, :class:`~stickskid_ctrl.positioning.controller.SupervisorState`)
        changes.
    t, x, theta, z_x, z_theta, U_x, U_theta, state_x, state_theta : ndarray
        The trajectory at the sensor's samples: time (s), true positions,
        readings (NaN = lost), voltages (V) and supervisor states (``int(SupervisorState)``).
    estimate_log : dict
        Per mode, (t, estimate, std) arrays logged as readings were processed.
    kappa, fine_gain : dict
        Step per volt and fine gain learnt by the observers.
    success : bool
        The run ended in hold (not at t_max, no simulation failure).
    message : str
    wall_time : float
        (s).
    real_time_factor : float
        wall_time / t_end: how many times slower than real time (under 1:
        faster than the device).
    n_simulate : int
        Spans run by :func:`stickskid_ctrl.simulate` (its lean path for a loop,
        :class:`~stickskid_ctrl.sim.spans.SpanSimulator`).
    params : Parameters
        The plant's parameters (those of the run, not the controller's model).
    """

    target: tuple
    final_position: tuple
    final_estimate: tuple
    final_error: tuple
    estimated_error: tuple
    estimate_std: tuple
    tolerance: tuple
    steps_commanded: dict
    steps_made: dict
    settling_time: float
    step_time: float
    settling_budget: float
    t_end: float
    mode_history: dict
    t: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    z_x: np.ndarray
    z_theta: np.ndarray
    U_x: np.ndarray
    U_theta: np.ndarray
    state_x: np.ndarray
    state_theta: np.ndarray
    estimate_log: dict
    kappa: dict
    fine_gain: dict
    success: bool
    message: str
    wall_time: float
    real_time_factor: float
    n_simulate: int
    params: Parameters = field(repr=False, default=None)

    @property
    def reached(self) -> bool:
        """Both true final errors within the tolerances."""
        return abs(self.final_error[0]) <= self.tolerance[0] and abs(self.final_error[1]) <= self.tolerance[1]

    def summary(self) -> str:
        """Final errors, steps and settling in a few lines."""
        ex, et = self.final_error
        hx, ht = self.estimated_error
        lines = [
            f"target x = {self.target[0] * 1e6:.4f} um, theta = {self.target[1] * 1e3:.5f} mrad",
            f"final true error: x {ex * 1e9:+.3f} nm (tol {self.tolerance[0] * 1e9:g}), "
            f"theta {et * 1e6:+.4f} urad (tol {self.tolerance[1] * 1e6:g})",
            f"estimated error:  x {hx * 1e9:+.3f} nm +- {self.estimate_std[0] * 1e9:.3f}, "
            f"theta {ht * 1e6:+.4f} urad +- {self.estimate_std[1] * 1e6:.4f}",
            f"steps commanded / made: linear {self.steps_commanded['linear']} / {self.steps_made['linear']}, "
            f"angular {self.steps_commanded['angular']} / {self.steps_made['angular']}",
            f"settling time {self.settling_time * 1e3:.3f} ms (budget {self.settling_budget * 1e3:.3f} ms, "
            f"steps at full frequency {self.step_time * 1e3:.3f} ms); run {self.t_end * 1e3:.3f} ms",
            f"{'ok' if self.success else 'FAILED'}: {self.message}; wall {self.wall_time:.2f} s, "
            f"{self.real_time_factor:.1f} x real time, {self.n_simulate} simulate calls",
        ]
        return "\n".join(lines)

    def plot(self, fig=None):
        """Errors (true and estimated, symlog around the tolerance), voltages and states; return the figure."""
        import matplotlib.pyplot as plt


        fig = fig or plt.figure(figsize=(9, 9))
        axes = fig.subplots(4, 1, sharex=True)
        tms = self.t * 1e3
        for ax, pos, key, tol, sc, unit in (
            (axes[0], self.x, "linear", self.tolerance[0], 1e9, "nm"),
            (axes[1], self.theta, "angular", self.tolerance[1], 1e6, "urad"),
        ):
            tgt = self.target[0 if key == "linear" else 1]
            te, xe, se = self.estimate_log[key]
            ax.plot(tms, (pos - tgt) * sc, lw=0.9, label="true")
            ax.plot(te * 1e3, (xe - tgt) * sc, lw=0.7, ls="--", label="estimate")
            ax.axhspan(-tol * sc, tol * sc, color="tab:green", alpha=0.15, lw=0)
            ax.set_yscale("symlog", linthresh=tol * sc)
            ax.set_ylabel(f"{'x' if key == 'linear' else 'theta'} - target ({unit})")
            ax.legend(loc="upper right", fontsize=8)
        axes[2].plot(tms, self.U_x, lw=0.6, label="U linear")
        axes[2].plot(tms, self.U_theta, lw=0.6, label="U angular")
        axes[2].set_ylabel("U (V)")
        axes[2].legend(loc="upper right", fontsize=8)
        axes[3].step(tms, self.state_x, where="post", label="linear")
        axes[3].step(tms, self.state_theta + 0.1, where="post", label="angular")
        axes[3].set_yticks(range(len(STATES)), STATES)
        axes[3].legend(loc="upper right", fontsize=8)
        axes[3].set_xlabel("t (ms)")
        for ax in axes:
            ax.grid(True, alpha=0.3)
            if math.isfinite(self.settling_time):
                ax.axvline(self.settling_time * 1e3, color="k", lw=0.6, ls=":")
        fig.suptitle(f"closed loop: final error {self.final_error[0] * 1e9:+.3f} nm, "
                     f"{self.final_error[1] * 1e6:+.4f} urad; settling {self.settling_time * 1e3:.2f} ms")
        return fig


# --------------------------------------------------------------------- run
def run_closed_loop(params, controller, target=(0.0, 0.0), *, sensor=None, t_max=None):
    """Run `controller` on the hybrid plant `params` until it holds `target`.

    Each span the controller chooses (a chunk of sawtooth periods for the
    mode that steps, a ramp of U for modes in fine mode, a held U otherwise)
    is simulated for both modes with :func:`stickskid_ctrl.simulate`,
    continued from the previous span's final state; the sensor samples
    both; readings reach the observers once their latency has passed.

    Parameters
    ----------
    params : Parameters
        The plant (may differ from the controller's model).
    controller : PositioningController
    target : (float, float)
        (x in m, theta in rad), within the controller's stated travel.
    sensor : PositionSensor, optional
        The plant's sensor; default the controller's.
    t_max : float, optional
        Give up after this much simulated time (s, positive and finite);
        default twice the settling budget plus 20 ms.

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ValueError
        For a target beyond the travel, or a plant on which a mode is not
        reachable (the reason is :func:`reachability`'s message).
    TypeError
        For a `params` or `controller` of the wrong type.
    """

    check_params(params)
    if t_max is not None:
        t_max = check_real("t_max", t_max, "positive", unit="s")  # NaN would remove the limit
    if not isinstance(controller, PositioningController):
        raise TypeError(f"`controller` must be a PositioningController, got {type(controller).__name__}")
    sensor = controller.sensor if sensor is None else sensor
    if not isinstance(sensor, PositionSensor):
        raise TypeError(f"`sensor` must be a PositionSensor, got {type(sensor).__name__}")
    tx, tth = controller.check_target(target)
    step_time = _step_time(params, controller, tx, tth)
    budget = 1.2 * step_time + 5e-3
    if t_max is None:
        t_max = 2 * budget + 20e-3

    wall = time.perf_counter()
    session = controller.start((tx, tth))
    loop = _Loop(params, sensor)
    t = 0.0
    success, message = False, ""
    while True:
        t = fine_ticks.advance(session, loop, t, t_max)  # fine and hold ticks compiled, up to a mode change
        plan = session.plan(t)
        if plan is None:
            success, message = True, "both modes held their targets"
            break
        t_next, drives = plan
        if t_next > t_max + 1e-12:
            message = f"gave up at t_max = {t_max!r} s"
            break
        failed = loop.span(drives, t_next, {m: session.axes[m].state for m in MODES})
        if failed:
            message = failed
            break
        t = t_next
        loop.deliver(session, t)
    wall = time.perf_counter() - wall
    return _result(params, controller, session, loop, (tx, tth), t, step_time, budget, success, message, wall)


def _step_time(params, controller, tx, tth):
    """Time (s) of the steps at full amplitude and frequency on the plant; ValueError if a mode is unreachable."""
    reach = {m: reachability(params, m, u_range=controller.u_range, drive=controller.drives[m]) for m in MODES}
    for m in MODES:
        if not reach[m].covered:
            raise ValueError(f"the plant is not reachable in {m} mode: {reach[m].message}")
    return (abs(tx) / abs(reach["linear"].full_step) + abs(tth) / abs(reach["angular"].full_step)) / controller.frequency


class _Loop:
    """The plant side of a run: both modes' states, the sensor stream, readings in flight, the record."""

    def __init__(self, params, sensor):
        self.params = params
        self.sensor = sensor
        self.stream = sensor.open()
        self.states = {m: PlantState.rest(m, params=params) for m in MODES}
        self.last_pos = {m: 0.0 for m in MODES}
        self.steps_made = {m: 0 for m in MODES}
        self.next_k = {m: 1 for m in MODES}
        self.queue = {m: [] for m in MODES}  # (t_k, z) arrays awaiting their latency
        self.rec = {m: {"t": [], "pos": [], "z": [], "U": [], "s": []} for m in MODES}
        self.n_sim = 0
        self.plant = {m: SpanSimulator(params, m, sensor.period) for m in MODES}  # simulate, checked once

    def span(self, drives, t_next, states):
        """Simulate both modes to t_next under their drives; sample and record. Returns a failure or ''."""
        dt_s = self.sensor.period
        for m in MODES:
            r = fine_ticks.stick_span(self.params, drives[m], m, t_next, self.states[m], dt_s)
            if r is None:  # not a stick span (or it leaves stick): the simulator's general path
                r = self.plant[m](drives[m], t_next, self.states[m])
                self.n_sim += 1
            if not r.success:
                return f"{m} plant: {r.message}"
            self.states[m] = r.final_state
            self.last_pos[m] = float(r.position[-1])
            k, exact = on_grid(r.t, dt_s)
            sel = (k >= self.next_k[m]) & exact
            tk, pos = r.t[sel], r.position[sel]
            z = self.stream.read(m, k[sel], pos)
            if tk.size:
                self.next_k[m] = int(k[sel][-1]) + 1
            self.queue[m].append((tk, z))
            if isinstance(drives[m], Sawtooth):
                # a period made its step if the hemisphere skidded in it (a light or undamped
                # contact may skid more than once in a period: still one step)
                self.steps_made[m] += int(np.count_nonzero(r.skids))
            R = self.rec[m]
            for key, v in (("t", tk), ("pos", pos), ("z", z), ("U", r.U[sel]),
                           ("s", np.full(tk.size, int(states[m])))):
                R[key].append(v)
        return ""

    def deliver(self, session, t):
        """Hand the session the readings whose latency has passed by t."""
        for m in MODES:
            keep = []
            for tk, z in self.queue[m]:
                j = int(np.count_nonzero(tk + self.sensor.latency <= t + 1e-12))  # a prefix: tk increases
                if j:
                    session.deliver(m, tk[:j], z[:j])
                if j < tk.size:
                    keep.append((tk[j:], z[j:]))
            self.queue[m] = keep

    def records(self):
        """Per mode, the record's arrays concatenated."""
        return {m: {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in self.rec[m].items()} for m in MODES}


def _settling(ts, ex, et, tol, final_err):
    """First sample time after which both true errors stay within the tolerances (NaN if not at the end)."""
    n = min(ex.size, et.size)
    out = (np.abs(ex[:n]) > tol[0]) | (np.abs(et[:n]) > tol[1])
    if abs(final_err[0]) > tol[0] or abs(final_err[1]) > tol[1] or n == 0 or out[-1]:
        return math.nan
    if not np.any(out):
        return float(ts[0])
    return float(ts[np.nonzero(out)[0][-1] + 1])


def _result(params, controller, session, loop, target, t, step_time, budget, success, message, wall):
    """The ClosedLoopResult of a finished run."""
    tx, tth = target
    cat = loop.records()
    axes = session.axes
    ests, stds = {}, {}
    for m in MODES:
        ests[m], stds[m] = axes[m].obs.estimate(t, U=axes[m].U)
    tol = (controller.tol["linear"], controller.tol["angular"])
    final_err = (loop.last_pos["linear"] - tx, loop.last_pos["angular"] - tth)
    ts = cat["linear"]["t"]
    settling = _settling(ts, cat["linear"]["pos"] - tx, cat["angular"]["pos"] - tth, tol, final_err)
    logs = {m: (np.asarray(axes[m].obs.log_t), np.asarray(axes[m].obs.log_x), np.asarray(axes[m].obs.log_s))
            for m in MODES}
    return ClosedLoopResult(
        target=(tx, tth),
        final_position=(loop.last_pos["linear"], loop.last_pos["angular"]),
        final_estimate=(ests["linear"], ests["angular"]),
        final_error=final_err,
        estimated_error=(ests["linear"] - tx, ests["angular"] - tth),
        estimate_std=(stds["linear"], stds["angular"]),
        tolerance=tol,
        steps_commanded={m: axes[m].steps_commanded for m in MODES},
        steps_made=dict(loop.steps_made),
        settling_time=settling,
        step_time=step_time,
        settling_budget=budget,
        t_end=t,
        mode_history={m: list(axes[m].history) for m in MODES},
        t=ts,
        x=cat["linear"]["pos"],
        theta=cat["angular"]["pos"],
        z_x=cat["linear"]["z"],
        z_theta=cat["angular"]["z"],
        U_x=cat["linear"]["U"],
        U_theta=cat["angular"]["U"],
        state_x=cat["linear"]["s"],
        state_theta=cat["angular"]["s"],
        estimate_log=logs,
        kappa={m: axes[m].obs.kappa for m in MODES},
        fine_gain={m: axes[m].obs.fine_gain for m in MODES},
        success=success,
        message=message,
        wall_time=wall,
        real_time_factor=wall / t if t > 0 else math.nan,
        n_simulate=loop.n_sim,
        params=params,
    )


def assert_reaches(result, tol_x=None, tol_theta=None, *, max_settling_time=None):
    """Raise AssertionError, saying what missed and by how much, unless `result` reached its target.

    For users' own tests of closed-loop accuracy.

    Parameters
    ----------
    result : ClosedLoopResult
    tol_x, tol_theta : float, optional
        Tolerances on the true final error (m, rad); default the
        controller's (``result.tolerance``).
    max_settling_time : float or "budget", optional
        Also require the settling time (s) to be at most this; "budget" is
        ``result.settling_budget`` (1.2 x the time of the steps at full
        frequency + 5 ms).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> r = SimpleNamespace(final_error=(0.4e-9, -0.05e-6), tolerance=(1e-9, 0.1e-6), success=True,
    ...                     message="", settling_time=0.01, settling_budget=0.02, target=(1e-6, 0.0))
    >>> assert_reaches(r)
    >>> assert_reaches(r, tol_x=0.2e-9)
    Traceback (most recent call last):
    ...
    AssertionError: closed loop missed the target (x 1 um, theta 0 mrad): x error +0.400 nm > 0.200 nm
    """
    tx = result.tolerance[0] if tol_x is None else float(tol_x)
    tt = result.tolerance[1] if tol_theta is None else float(tol_theta)
    ex, et = result.final_error
    problems = []
    if not result.success:
        problems.append(f"the run did not end in hold ({result.message})")
    if not abs(ex) <= tx:
        problems.append(f"x error {ex * 1e9:+.3f} nm > {tx * 1e9:.3f} nm")
    if not abs(et) <= tt:
        problems.append(f"theta error {et * 1e6:+.4f} urad > {tt * 1e6:.4f} urad")
    if max_settling_time is not None:
        limit = result.settling_budget if max_settling_time == "budget" else float(max_settling_time)
        if not result.settling_time <= limit:
            problems.append(f"settling time {result.settling_time * 1e3:.3f} ms > {limit * 1e3:.3f} ms")
    if problems:
        raise AssertionError(
            f"closed loop missed the target (x {result.target[0] * 1e6:g} um, theta {result.target[1] * 1e3:g} "
            f"mrad): " + "; ".join(problems))
