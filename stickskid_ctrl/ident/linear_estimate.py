"""The linear first estimate: discrete models of each signal by Steiglitz-McBride.

An ARX (equation-error) fit refined by Steiglitz-McBride iterations
(equation error on data prefiltered by the current denominator, which
removes the bias that sensor noise gives plain ARX). Its poles give each
mode's apparent frequency and damping, which start the output-error fit.

A logged record need not start at rest, nor sit at zero: the regression
carries the equation error of the first samples (the unknown state before
the record) as the prefilter's responses to impulses there, and an offset and
a drift as the prefilter's responses to a constant and a ramp, so neither
shows as a spurious slow mode. A delay of whole samples shifts the numerator.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.signal

from ._lsq import lstsq_tall, matvec

__all__ = ["DiscreteModel", "aliases", "dc_gain", "delay_scan", "modes", "steiglitz_mcbride"]


class DiscreteModel(NamedTuple):
    """A discrete model of one signal from :func:`steiglitz_mcbride`.

    Attributes
    ----------
    a, b : ndarray
        Denominator ``[1, a_1, ..]`` and numerator (units of y per u).
    loss : float
        Mean square of the last regression's residual (output scaled to unit std).
    loss_at_rest : float
        The same regression without the initial-transient columns (equal
        to `loss` without them): much larger when the record does not
        start at rest.
    residual : ndarray
        The last regression's residual (scaled), close to the output
        noise once the iterations converge.
    rows : int
        Rows of the regression.
    """

    a: np.ndarray
    b: np.ndarray
    loss: float
    loss_at_rest: float
    residual: np.ndarray
    rows: int


def _regression(u, y, na, nb, nk, extra):
    # rows k >= L: y_k + sum a_i y_(k-i) = sum b_j u_(k-nk-j) + extra columns
    n = y.size
    lag = max(na, nk + nb - 1)
    cols = [-y[lag - i:n - i] for i in range(1, na + 1)] + [u[lag - nk - j:n - nk - j] for j in range(nb)]
    X = np.column_stack(cols + [e[lag:] for e in extra])
    theta = lstsq_tall(X, y[lag:])
    r = y[lag:] - matvec(X, theta)
    return np.concatenate(([1.0], theta[:na])), theta[na:na + nb], r


def _stabilise(a):
    r = np.roots(a)
    big = np.abs(r) >= 1.0
    if not np.any(big):
        return a
    r[big] = 0.999 / np.conj(r[big])
    return np.real(np.poly(r))


def steiglitz_mcbride(u, y, order, *, iterations=60, delay=0, extra_taps=0, nuisance=True):
    """Discrete-time model (a, b) of y from u by ARX then Steiglitz-McBride iterations.

    ``a[0] y_k + a[1] y_{k-1} + ... = b[0] u_{k-delay} + b[1] u_{k-delay-1} + ...``
    with ``len(a) == order + 1`` and ``len(b) == order + 1 + extra_taps``;
    the numerator has the direct term that a first-order hold of the input
    brings. Both signals are scaled to unit standard deviation inside; the
    returned b is in units of y per u.

    Parameters
    ----------
    u, y : ndarray
        Input and output samples.
    order : int
        Denominator order (2 per mode).
    iterations : int
        Steiglitz-McBride iterations (0: plain ARX).
    delay : int
        Whole samples between input and output.
    extra_taps : int
        Numerator taps beyond order + 1 (a fractional delay spreads the
        numerator).
    nuisance : bool
        Also estimate an offset, a drift and the record's initial transient
        (see the module docstring); off, the record must start at rest at
        zero.

    Returns
    -------
    DiscreteModel
    """
    su, sy = np.std(u), np.std(y)
    uu, yy = (u - u[0]) / su, (y - y[0]) / sy
    na, nb = order, order + 1 + extra_taps
    lag = max(na, delay + nb - 1)
    n = y.size
    ramp = np.arange(n) / n
    a, b, r = _regression(uu, yy, na, nb, delay, [np.ones(n), ramp] if nuisance else [])
    r_rest = r
    impulses = np.zeros((n, lag))
    impulses[np.arange(lag), np.arange(lag)] = 1.0
    for _ in range(iterations):
        a = _stabilise(a)
        uf = scipy.signal.lfilter([1.0], a, uu)
        yf = scipy.signal.lfilter([1.0], a, yy)
        extra = []
        if nuisance:
            extra = list(scipy.signal.lfilter([1.0], a, np.column_stack([np.ones(n), ramp, impulses]), axis=0).T)
        a_new, b, r = _regression(uf, yf, na, nb, delay, extra)
        if nuisance:
            r_rest = (uf, yf, extra[:2])
        done = np.max(np.abs(a_new - a)) < 1e-12
        a = a_new
        if done:
            break
    if isinstance(r_rest, tuple):  # the last regression again, without the transient's columns
        r_rest = _regression(r_rest[0], r_rest[1], na, nb, delay, r_rest[2])[2]
    return DiscreteModel(_stabilise(a), b * sy / su, float(np.mean(r * r)), float(np.mean(r_rest * r_rest)), r,
                         r.size)


def delay_scan(u, y, order, max_delay, *, iterations=0):
    """Whole-sample delay of y behind u: the regression loss for each delay 0..max_delay.

    Plain ARX by default (``iterations=0``): its noise bias is in the
    damping, not in which delay fits best, and it costs a fifth of two
    Steiglitz-McBride iterations (measured: the same delays on records
    delayed 0-5 samples with white and AR(1) noise).

    Returns
    -------
    best : int
        The delay (samples) of least loss.
    losses : ndarray
        The loss of each delay.
    """
    losses = np.array([steiglitz_mcbride(u, y, order, iterations=iterations, delay=d, extra_taps=1).loss
                       for d in range(max_delay + 1)])
    return int(np.argmin(losses)), losses


def modes(a, ts):
    """Continuous modes (w rad/s, zeta) of the discrete poles of `a`, one per pair, slowest first."""
    z = np.roots(a)
    s = np.log(z.astype(complex)) / ts
    out = [(abs(v), -v.real / abs(v)) for v in s if v.imag > 0]
    return sorted(out)


def dc_gain(a, b):
    """Static gain sum(b) / sum(a) of a discrete model."""
    return float(np.sum(b) / np.sum(a))


def aliases(mode, fs):
    """(w, zeta) of the continuous poles that sampling at fs maps onto the pole of `mode`.

    The damped frequency shifted by +-2 pi fs, same decay rate; `mode`
    itself first. ``[None]`` for no mode.
    """
    if mode is None:
        return [None]
    w, z = mode
    sigma, wd = z * w, w * math.sqrt(max(1.0 - z * z, 0.0))
    out = [mode]
    for wd_a in (2 * math.pi * fs - wd, 2 * math.pi * fs + wd):
        wa = math.hypot(sigma, wd_a)
        out.append((wa, sigma / wa))
    return out
