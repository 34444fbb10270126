"""Results of :func:`~stickskid_ctrl.simulate`: the state a run ends in and its trajectory.

:class:`PlantState` is what a run continues from (``initial=``), with the
parameters and voltage of the run that ended there; :class:`SimulationResult`
the sampled trajectory, its events and statistics; :func:`concatenate` joins
runs continued one from another.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..model.params import Parameters, check_mode
from ..model.plant import NSTATE, STATE_NAMES, STICK, SwitchKind
from .figure import plot_result

__all__ = ["PlantState", "SimulationResult", "SWITCH_KINDS", "concatenate"]

#: Event kinds in :attr:`SimulationResult.switch_kind`.
SWITCH_KINDS = {
    SwitchKind.STICK_TO_SKID: "stick->skid",
    SwitchKind.SKID_TO_STICK: "skid->stick",
    SwitchKind.REVERSAL: "skid reversal (V_I crossed zero, skid goes on)",
}
_SWITCHES = (SwitchKind.STICK_TO_SKID, SwitchKind.SKID_TO_STICK)  # the real phase changes


@dataclass(frozen=True, eq=False)
class PlantState:
    """Everything needed to continue a simulation exactly where another stopped.

    A value: ``y`` is its own read-only copy, and states compare by identity
    (``==`` of two states would compare arrays; compare the fields you mean).

    Attributes
    ----------
    t : float
        Time (s).
    y : ndarray, shape (5,)
        State ``(phi, phi_dot, dx_C, dx_C_dot, a)`` (rad, rad/s, m, m/s, m).
    phase : Phase
        ``STICK`` (0) or ``SKID`` (1).
    offset : float
        Contact-centre position (m or rad) minus ``gain * phi`` in stick; the
        frozen contact-centre position in skid.
    h : float
        The integrator's proposed next step (s), carried so that a continued
        run takes the same steps as one long run.
    s_ref : float
        Sign of V_I in the current skid (0 in stick).
    mode : str
    gain : float
        d(contact position)/d(phi) of the mode: rs (m/rad) or rs/R (rad/rad);
        only :attr:`contact_position` uses it.
    params : Parameters or None
        The parameters of the run that ended here; :func:`simulate` refuses
        to continue the state with others. None: any (see :meth:`detach`).
    U : float
        The drive voltage (V) at `t` in that run; :func:`simulate` refuses a
        drive that starts elsewhere (the layer would see a voltage step).
        NaN: not checked.
    _skids : tuple or None
        Private: the recorded skids of the run that ended here (see
        ``simulate``'s `reuse_skids`), which a run continued from this state
        reuses as one long run would. None: none.
    """

    t: float
    y: np.ndarray
    phase: int
    offset: float
    h: float
    s_ref: float
    mode: str

    gain: float = 0.0
    params: Parameters | None = None
    U: float = math.nan
    _skids: object = dataclasses.field(default=None, repr=False)

    def __post_init__(self):
        y = self.y
        if isinstance(y, np.ndarray) and y.dtype.kind in "biuf":  # other values: simulate names them
            y = np.array(y, dtype=np.float64)
            y.setflags(write=False)
            object.__setattr__(self, "y", y)

    def detach(self) -> "PlantState":
        """The same state without its run's parameters and voltage: continue it on purpose with others.

        Examples
        --------
        >>> import dataclasses
        >>> from stickskid_ctrl import Parameters, Sawtooth, simulate
        >>> p, d = Parameters.dynamic(), Sawtooth()
        >>> r = simulate(p, d, "linear", 0.5 * d.period)
        >>> q = dataclasses.replace(p, N=0.03)
        >>> simulate(q, d, "linear", d.period, initial=r).success
        Traceback (most recent call last):
        ...
        ValueError: `initial` is a state of other Parameters (N = 0.02, not 0.03); pass `initial=state.detach()` to continue it with these on purpose
        >>> simulate(q, d, "linear", d.period, initial=r.final_state.detach()).success
        True
        """
        return dataclasses.replace(self, params=None, U=math.nan)

    @classmethod
    def rest(cls, mode, t=0.0, params=None):
        """The microsystem at rest, U = 0, in stick, at position 0, at time `t` (s)."""
        mode = check_mode(mode)
        gain = params.position_gain(mode) if params is not None else 0.0
        return cls(float(t), np.zeros(NSTATE), STICK, 0.0, math.nan, 0.0, mode, gain)

    @property
    def contact_position(self) -> float:
        """x_C (m) or theta_C (rad) of the contact centre (docs/model.md §7, Correction 3)."""
        return self.offset + (self.gain * self.y[0] if self.phase == STICK else 0.0)


def events_per_period(period_t, period, switch_t, switch_kind, kinds):
    """Events of the `kinds` in each whole period starting at `period_t` (s) of length `period` (s)."""
    if period_t.size == 0:
        return np.zeros(0, dtype=int)
    edges = np.append(period_t, period_t[-1] + period)
    t = switch_t[np.isin(switch_kind, kinds) if len(kinds) > 1 else switch_kind == kinds[0]]
    # np.histogram's bins (the last one closed), counted without its checks: a fifth of the time
    i = np.searchsorted(edges, t, side="right") - 1
    i[t == edges[-1]] = edges.size - 2
    return np.bincount(i[(i >= 0) & (i < edges.size - 1)], minlength=edges.size - 1)


@dataclass
class SimulationResult:
    """A simulated trajectory of the hybrid plant.

    Attributes
    ----------
    t : ndarray (s)
        Sample times.
    U : ndarray (V)
        Drive voltage.
    phi, phi_dot : ndarray (rad, rad/s)
        Rotation of the hemisphere by the layer and its rate.
    dx_C, dx_C_dot : ndarray (m, m/s)
        Transversal displacement of C and its rate.
    a : ndarray (m)
        LuGre bristle deflection (meaningful in skid).
    x : ndarray (m)
        Alumina position along the spindle (7, Correction 3); zeros in angular mode.
    theta : ndarray (rad)
        Alumina angle around the spindle; zeros in linear mode.
    T : ndarray (N)
        Tangential force at the contact point I.
    phase : ndarray of int
        0 stick, 1 skid.
    period_t : ndarray (s)
        Start times of the whole drive periods inside the run.
    period_displacement : ndarray (m or rad)
        Displacement of x (linear) or theta (angular) over each of those periods.
    switch_t, switch_kind, switch_T_before, switch_T_after : ndarray
        Every phase event: time (s), kind (see ``SWITCH_KINDS``), T just before
        and just after it (N).
    n_switches : int
        Number of stick <-> skid switches (kinds 1 and 2).
    stats : dict
        Solver statistics: ``nfev``, ``naccept``, ``nreject``, ``nroot`` (RK
        steps spent locating switches), ``wall_time`` (s).
    success : bool
    message : str
    final_state : PlantState
        Pass as ``initial=`` to :func:`simulate` to continue the run.
    mode : str
        ``"linear"`` or ``"angular"``.
    params : Parameters
        The parameters of the run.
    drive : Sawtooth, PiecewiseLinear or callable
        The drive of the run.
    """

    t: np.ndarray
    U: np.ndarray
    phi: np.ndarray
    phi_dot: np.ndarray
    dx_C: np.ndarray
    dx_C_dot: np.ndarray
    a: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    T: np.ndarray
    phase: np.ndarray
    period_t: np.ndarray
    period_displacement: np.ndarray
    switch_t: np.ndarray
    switch_kind: np.ndarray
    switch_T_before: np.ndarray
    switch_T_after: np.ndarray
    n_switches: int
    stats: dict
    success: bool
    message: str
    final_state: PlantState
    mode: str
    params: Parameters
    drive: object = None

    @property
    def position(self) -> np.ndarray:
        """x (m) in linear mode, theta (rad) in angular mode."""
        return self.x if self.mode == "linear" else self.theta

    @property
    def position_unit(self) -> str:
        return "m" if self.mode == "linear" else "rad"

    @property
    def state(self) -> np.ndarray:
        """Samples of the state, shape (n, 5), columns ordered as ``STATE_NAMES``."""
        return np.column_stack([getattr(self, n) for n in STATE_NAMES])

    def _events_per_period(self, kinds):
        return events_per_period(self.period_t, getattr(self.drive, "period", None), self.switch_t,
                                 self.switch_kind, kinds)

    def switches_per_period(self) -> np.ndarray:
        """Stick <-> skid switches (STICK_TO_SKID and SKID_TO_STICK) in each whole period of ``period_t``."""
        return self._events_per_period(_SWITCHES)

    def skids_per_period(self) -> np.ndarray:
        """Skids (STICK_TO_SKID events) that start in each whole period of ``period_t``.

        A period steps when it holds at least one; a light or undamped contact
        may skid more than once in a period (still one step).
        """
        return self._events_per_period((SwitchKind.STICK_TO_SKID,))

    def plot(self, fig=None):
        """Draw the Fig. 14 panels (U, phi, position, T with +-mu_s N); return the figure."""
        return plot_result(self, fig=fig)


def concatenate(results):
    """Join results of runs continued one from another into one result.

    The first sample of each continued run repeats the last of the previous
    one and is dropped.

    Parameters
    ----------
    results : iterable of SimulationResult
        In time order, each continuing the previous one, of one mode.

    Returns
    -------
    SimulationResult
    """
    results = list(results)
    if not results:
        raise ValueError("`results` is empty")
    for a, b in zip(results, results[1:]):
        if not math.isclose(a.t[-1], b.t[0], rel_tol=0, abs_tol=1e-15) or a.mode != b.mode:
            raise ValueError("`results` must be runs of one mode, each continuing the previous one")
    first = results[0]
    arrays = {}
    for name in ("t", "U", "phi", "phi_dot", "dx_C", "dx_C_dot", "a", "x", "theta", "T", "phase"):
        parts = [getattr(first, name)] + [getattr(r, name)[1:] for r in results[1:]]
        arrays[name] = np.concatenate(parts)
    for name in ("period_t", "period_displacement", "switch_t", "switch_kind", "switch_T_before", "switch_T_after"):
        arrays[name] = np.concatenate([getattr(r, name) for r in results])
    solvers = ("stick_solver", "skid_solver")
    stats = {k: sum(r.stats[k] for r in results) for k in first.stats if k not in solvers}
    for k in solvers:
        stats[k] = "+".join(sorted({r.stats[k] for r in results}))
    last = results[-1]
    ok = all(r.success for r in results)
    return SimulationResult(
        **arrays,
        n_switches=sum(r.n_switches for r in results),
        stats=stats,
        success=ok,
        message=last.message if ok else next(r.message for r in results if not r.success),
        final_state=last.final_state,
        mode=first.mode,
        params=first.params,
        drive=first.drive,
    )
