"""The stick limits: the largest drive that keeps the friction demand below mu_s N (docs/model.md §8).

From the linear stick model (:func:`stickskid_ctrl.analysis.linear.linearize_stick`),
U -> T:

* :func:`stick_limit_slope` -- the largest change of slope dU/dt from rest,
  from the peak of the ramp response;
* :func:`stick_limit_amplitude` -- the largest steady sine amplitude, from
  the magnitude of the frequency response.

:func:`stickskid_ctrl.analysis.steps.hybrid_skid_slope` finds the slope limit on
the hybrid plant by bisection, for comparison.

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> f"{stick_limit_slope(Parameters.dynamic(), 'linear'):.3g} V/s"
'6.16e+06 V/s'
"""

from __future__ import annotations

import math

import numpy as np

from ..model.params import check_mode, check_params
from ..sim.lti import ramp_hold
from .linear import linearize_stick

__all__ = ["stick_limit_slope", "stick_limit_amplitude"]


def _ramp_force(params, mode, U0):
    """T (N) per unit slope (V/s) after the slope of U changes at rest: (t, T/r).

    The linear stick model from its equilibrium, driven by U - U0 = r t.
    T = gain phi'' depends on (phi, phi_dot, U) only, and the transversal
    effect does not feed back into phi (docs/model.md §6), so the phi block alone
    gives it. Sampled exactly (zero-order hold of the constant slope) at 256
    points per period of the phi mode, over 20 periods or 5 decay times,
    whichever is shorter: a lightly damped second-order mode peaks in its
    first half period, an undamped one repeats that peak.
    """
    G = linearize_stick(params, mode, U0)
    iT = G.output_labels.index("T")
    if np.any(G.A[:2, 2:] != 0) or np.any(G.C[iT, 2:] != 0):  # pragma: no cover - structure of §6
        raise AssertionError("the phi block is expected to be decoupled from dx_C")
    A, b = G.A[:2, :2], G.B[:2, 0]
    lam = np.linalg.eigvals(A)
    w = np.max(np.abs(lam))
    decay = np.min(np.abs(lam.real))
    horizon = 20 * 2 * math.pi / w
    if decay > 0:
        horizon = min(horizon, 5.0 / decay)
    h = 2 * math.pi / w / 256
    steps = math.ceil(horizon / h)
    # x = (phi, phi_dot) under U - U0 = r t with r = 1 V/s: exact ramp sampling
    Phi, Gamma0, Gamma1 = ramp_hold(A, b, h)
    x = np.zeros(2)
    X = np.zeros((steps + 1, 2))
    for k in range(steps):
        x = Phi @ x + Gamma0 * (k * h) + Gamma1
        X[k + 1] = x
    t = np.arange(steps + 1) * h
    return t, X @ G.C[iT, :2] + G.D[iT, 0] * t


def stick_limit_slope(params, mode, U0=0.0):
    """Largest change of slope dU/dt (V/s) from rest that keeps abs(T) < mu_s N.

    From the equilibrium at `U0`, a drive whose slope jumps by r (the start
    of a ramp, or of an abrupt slope) makes the linear stick model's
    friction demand T ring; its peak is r times the peak P of the ramp
    response of U -> T. The hemisphere stays in stick (docs/model.md §8) while
    abs(r) P < mu_s N, so the limit is mu_s N / P. A slope lasting shorter
    than the time to that peak (about half a period of the phi mode) may
    exceed it without a skid.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    U0 : float
        Operating voltage (V), default 0.

    Returns
    -------
    float
        The limit on abs(dU/dt) (V/s).

    Raises
    ------
    ValueError
        For an unknown `mode` or a `U0` with no equilibrium.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters, Sawtooth
    >>> p, d = Parameters.paper(), Sawtooth()
    >>> r_max = stick_limit_slope(p, "linear")
    >>> f"{r_max:.3g} V/s"
    '1.25e+07 V/s'
    >>> bool(d.amplitude / d.ramp_time < r_max < d.amplitude / d.fall_time)  # ramp sticks, fall skids
    True
    """
    params = check_params(params)
    _, T = _ramp_force(params, check_mode(mode), U0)
    return params.mu_s * params.N / float(np.max(np.abs(T)))


def stick_limit_amplitude(params, mode, frequency, U0=0.0):
    """Largest amplitude (V) of a steady sine drive about `U0` that keeps abs(T) < mu_s N.

    In steady state the friction demand of U = U0 + A sin(2 pi f t) is
    A abs(G_UT(j 2 pi f)), G_UT the linear U -> T transfer function, so the
    limit is mu_s N / abs(G_UT(j 2 pi f)). Starting the sine adds a transient
    (see :func:`stick_limit_slope`) that this does not cover.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    frequency : float or array_like
        Drive frequency f (Hz), positive and finite.
    U0 : float
        Operating voltage (V), default 0.

    Returns
    -------
    float or ndarray
        The amplitude limit (V), shaped like `frequency`; 0 at an undamped
        resonance.

    Raises
    ------
    ValueError
        When a `frequency` is not positive and finite, for an unknown `mode`
        or a `U0` with no equilibrium.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> f"{stick_limit_amplitude(Parameters.dynamic(), 'linear', 10e3):.3g} V"
    '4.86e+03 V'
    """
    params = check_params(params)
    f = np.asarray(frequency, dtype=float)
    if f.size == 0 or not np.all(np.isfinite(f)) or not np.all(f > 0):
        raise ValueError(f"`frequency` = {frequency!r} Hz breaks the rule: must be positive and finite")
    G = linearize_stick(params, mode, U0)
    iT = G.output_labels.index("T")
    s = 2j * math.pi * f.ravel()
    # G_UT(s) = c_T (sI - A)^-1 b + d_T, solved per frequency
    n = G.nstates
    mag = np.empty(s.size)
    for i, si in enumerate(s):
        xs = np.linalg.solve(si * np.eye(n) - G.A, G.B[:, 0])
        mag[i] = abs(G.C[iT] @ xs + G.D[iT, 0])
    with np.errstate(divide="ignore"):
        amp = np.where(np.isfinite(mag) & (mag > 0), params.mu_s * params.N / mag, 0.0)
    amp = amp.reshape(f.shape)
    return float(amp) if amp.ndim == 0 else amp
