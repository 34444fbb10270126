"""Validation of :func:`~stickskid_ctrl.simulate`'s arguments, and its output budget.

Everything here runs before any work: a refusal names the argument, its
value and the rule, and, for a run too large to store, the option to use.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

from .._validate import check_int, check_real
from ..model.piezo import static_phi
from ..model.plant import NSTATE, SKID, STICK
from .result import PlantState, SimulationResult

__all__ = ["MAX_SAMPLES", "OUTPUTS", "check_int", "check_state_values", "check_options", "initial_state",
           "output_budget", "check_drive_range", "volts"]

#: Default limit on the samples a run stores (``max_samples``): at
#: :data:`BYTES_PER_SAMPLE` each, 5e6 samples are about 0.4 GB.
MAX_SAMPLES = 5_000_000

#: Bytes per stored sample at the peak of a run: the time, the kernel's 8 output rows and the
#: phase, 10 8-byte numbers (the result's arrays are views of these; the other mode's coordinate
#: costs nothing). Measured: 80.0 bytes per sample, the peak of traced allocations over a
#: 1,000,036-sample run (``python benchmarks/output_memory.py``, case ``samples``).
BYTES_PER_SAMPLE = 80

#: Output modes of simulate: every sample of the grid, or the period ends only.
OUTPUTS = ("samples", "periods")


def check_state_values(state):
    """Check the numbers of a PlantState (shape, finiteness, phase); return y as a float array."""
    y = np.asarray(state.y, dtype=float) if not isinstance(state.y, str) else None
    if y is None or y.shape != (NSTATE,):
        shape = None if y is None else y.shape
        raise ValueError(f"`initial.y` must have shape ({NSTATE},), the state (phi, phi_dot, dx_C, dx_C_dot, a); "
                         f"got shape {shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"`initial.y` = {y.tolist()} breaks the rule: every entry must be finite")
    if isinstance(state.phase, bool) or state.phase not in (STICK, SKID):
        raise ValueError(f"`initial.phase` = {state.phase!r} breaks the rule: must be {int(STICK)} (stick) or "
                         f"{int(SKID)} (skid)")
    check_real("initial.t", state.t, "finite", unit="s")
    check_real("initial.offset", state.offset, "finite")
    if not (isinstance(state.h, numbers.Real) and (math.isnan(state.h) or (math.isfinite(state.h) and state.h > 0))):
        raise ValueError(f"`initial.h` = {state.h!r} s breaks the rule: must be NaN (no step proposed yet) "
                         "or positive and finite")
    if state.s_ref not in (-1.0, 0.0, 1.0):
        raise ValueError(f"`initial.s_ref` = {state.s_ref!r} breaks the rule: must be -1, 0 or +1")
    if state.phase == SKID and state.s_ref == 0:
        raise ValueError("`initial` is in skid with `s_ref` = 0: a skid has the sign of its sliding velocity")
    return y


def check_options(t0, t_end, rtol, atol, max_step, max_events, max_steps, max_samples, output):
    """Validate simulate's scalar options; return them cleaned (atol as an array or None)."""
    t_end = check_real("t_end", t_end, f"a finite time after the start {t0!r} s", lambda v: v > t0, unit="s")
    rtol = check_real("rtol", rtol, "in (0, 1e-2]")
    if atol is not None:
        a = np.asarray(atol, dtype=float) if not isinstance(atol, str) else np.array([np.nan])
        if a.ndim > 1 or a.size not in (1, NSTATE):
            raise ValueError(f"`atol` = {atol!r} breaks the rule: must be a scalar or have shape ({NSTATE},), "
                             "one per state")
        a = np.broadcast_to(a.reshape(-1), (NSTATE,)).copy()
        if not (np.all(np.isfinite(a)) and np.all(a > 0)):
            raise ValueError(f"`atol` = {atol!r} breaks the rule: must be positive and finite")
        atol = a
    if not (isinstance(max_step, numbers.Real) and not isinstance(max_step, bool) and max_step > 0):
        raise ValueError(f"`max_step` = {max_step!r} s breaks the rule: must be positive (inf: no limit)")
    max_step = float(max_step)
    if max_events is not None:
        max_events = check_int("max_events", max_events, f"in [0, {max_samples}] (max_samples)",
                               lambda v: 0 <= v <= max_samples)
    max_steps = check_int("max_steps", max_steps, "positive", lambda v: v > 0)
    if output not in OUTPUTS:
        raise ValueError(f"`output` = {output!r} breaks the rule: must be one of {OUTPUTS}")
    return t_end, rtol, atol, max_step, max_events, max_steps


def output_budget(t0, t_end, sample_time, period, output, max_samples):
    """Refuse a run that would store more than `max_samples` samples; say which option to use.

    The estimate counts the grid of `sample_time` (for ``output="samples"``)
    and the period boundaries, so it costs nothing whatever the run's length.
    """
    span = t_end - t0
    n_periods = span / period if period else 0.0
    n = n_periods + 2 + (span / sample_time if output == "samples" else 0.0)
    if n <= max_samples:
        return
    mb = n * (BYTES_PER_SAMPLE / 1e6)
    if output == "samples" and n_periods + 2 <= max_samples:
        st = span / (max_samples - n_periods - 2)
        hint = (f"pass output='periods' (period ends and events only), a `sample_time` of at least {st:.3g} s, "
                f"or a larger `max_samples`")
    else:
        hint = ("split the run: continue it with `initial=` in shorter pieces, or pass a larger `max_samples`"
                f" ({n_periods:.3g} drive periods)")
    raise ValueError(f"the run would store about {n:.3g} samples ({mb:.3g} MB) over [{t0!r}, {t_end!r}] s, "
                     f"more than `max_samples` = {max_samples}: {hint}")


def check_drive_range(params, u_max):
    """Refuse a drive whose peak voltage `u_max` (V) gives the layer no tilt (docs/model.md §3)."""
    try:
        static_phi(params, u_max)
    except ValueError:
        raise ValueError(f"`drive` reaches |U| = {u_max!r} V, where the layer has no tilt: sin(phi) = "
                         f"q33 d33 U / ri = {params.q33 * params.d33 * u_max / params.ri:.3g} (docs/model.md §3); "
                         f"its voltage must stay below ri / (q33 |d33|) = "
                         f"{params.ri / abs(params.q33 * params.d33):.3g} V") from None


def volts(drive, t):
    """drive(t) as a float, or a TypeError naming `drive` if it returned no voltage."""
    v = drive(t)
    try:
        return float(v)
    except (TypeError, ValueError):
        raise TypeError(f"`drive` must return a voltage (a real number, V); at t = {float(t)!r} s it returned "
                        f"{v!r}") from None


def initial_state(initial, params, drive, mode):
    """The start state of a run: rest, or `initial` checked against this run (see PlantState)."""
    if isinstance(initial, SimulationResult):
        initial = initial.final_state
    if initial is None:
        return PlantState.rest(mode, params=params)
    if not isinstance(initial, PlantState):
        raise TypeError(f"`initial` must be a PlantState or a SimulationResult, got {type(initial).__name__}")
    if initial.mode != mode:
        raise ValueError(f"`initial` is a state of mode {initial.mode!r}, not of `mode` = {mode!r}")
    check_state_values(initial)
    if initial.params is not None and initial.params is not params and initial.params != params:
        diff = [f"{f.name} = {getattr(initial.params, f.name)!r}, not {getattr(params, f.name)!r}"
                for f in dataclasses.fields(params) if getattr(initial.params, f.name) != getattr(params, f.name)]
        raise ValueError(f"`initial` is a state of other Parameters ({'; '.join(diff[:3])}"
                         f"{'; ...' if len(diff) > 3 else ''}); pass `initial=state.detach()` to continue it "
                         "with these on purpose")
    if math.isfinite(initial.U):
        u0 = volts(drive, initial.t)
        if not abs(u0 - initial.U) <= 1e-6 * max(1.0, abs(u0), abs(initial.U)):
            raise ValueError(f"`drive` starts at U = {u0!r} V at t = {initial.t!r} s where the run of `initial` "
                             f"ended at U = {initial.U!r} V: the layer would see a voltage step; start the new "
                             "drive at that voltage, or pass `initial=state.detach()` to apply the step on purpose")
    return initial
