"""What a lab log adds to the layer's response: sensor dynamics, offsets, drift, coloured noise.

The measured signal i of a logged record is modelled as

    y_i(t) = H_i(s) [G_i(s) U](t - tau_i) + o_i + d_i (t - tm) / T + v_i(t),

with G_i the layer's response (:func:`stickskid_ctrl.ident.model.linear_model`),
H_i the sensor's low-pass (:func:`sensor_filter`, unit static gain), tau_i a
delay (s, fractional samples allowed), o_i an offset, d_i a drift over the
record's length T about its middle tm, and v_i an autoregressive noise
A_i(q) v_i = w_i with w_i white (:func:`ar_polynomial`). This module holds
these formulas once: the synthetic lab records
(:mod:`stickskid_ctrl.ident.experiment`) and the fit
(:mod:`stickskid_ctrl.ident.identify`) both use them.

Examples
--------
>>> import numpy as np
>>> A, B, C = sensor_filter(1e-7, 1)       # a first-order sensor, 1.59 MHz
>>> float(-C @ np.linalg.solve(A, B))      # unit static gain
1.0
>>> ar_polynomial([0.9])                   # v_k = 0.9 v_{k-1} + w_k
array([ 1. , -0.9])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.interpolate
import scipy.signal

from .._validate import check_real
from ._lsq import lstsq_tall, matvec

__all__ = ["SENSOR_ORDERS", "Sensor", "ar_polynomial", "fit_ar", "reflection_coefficients", "sensed", "sensor_filter", "trend_basis"]

#: Orders of the sensor low-pass: 1 (one real pole) or 2 (Butterworth).
SENSOR_ORDERS = (1, 2)


def sensor_filter(tau, order):
    """State-space (A, B, C) of a sensor low-pass with unit static gain.

    Parameters
    ----------
    tau : float
        Time constant (s), 1 / (2 pi f_c) with f_c the -3 dB bandwidth (Hz); > 0.
    order : {1, 2}
        1: ``H = 1 / (1 + tau s)``; 2: the Butterworth
        ``H = 1 / (tau^2 s^2 + sqrt(2) tau s + 1)``, both -3 dB at f_c.

    Returns
    -------
    A : ndarray, shape (order, order)
    B : ndarray, shape (order,)
    C : ndarray, shape (order,)
        dx/dt = A x + B y_in, y_out = C x.
    """
    if order not in SENSOR_ORDERS:
        raise ValueError(f"`order` = {order!r} breaks the rule: a sensor low-pass has order 1 or 2")
    if not (tau > 0 and math.isfinite(tau)):
        raise ValueError(f"`tau` = {tau!r} s breaks the rule: a sensor time constant is positive and finite")
    w = 1.0 / tau
    if order == 1:
        return np.array([[-w]]), np.array([w]), np.array([1.0])
    return (np.array([[0.0, 1.0], [-w * w, -math.sqrt(2.0) * w]]), np.array([0.0, w * w]),
            np.array([1.0, 0.0]))


def ar_polynomial(reflection):
    """The noise model's polynomial ``[1, a_1, .., a_p]`` from its reflection coefficients.

    Levinson's step-up recursion: abs(k_j) < 1 for every j gives a stable
    A(q) (all roots inside the unit circle), so whitening by A(q) is
    well posed for any values the fit tries. For p = 1, ``A = [1, -k_1]``:
    v_k = k_1 v_{k-1} + w_k, so k_1 is the AR(1) pole.

    Parameters
    ----------
    reflection : sequence of float
        k_1 .. k_p, each in (-1, 1).

    Returns
    -------
    ndarray, shape (p + 1,)
    """
    a = np.array([1.0])
    for k in reflection:
        ext = np.concatenate((a, [0.0]))
        a = ext - float(k) * ext[::-1]
    return a


def reflection_coefficients(a):
    """Inverse of :func:`ar_polynomial` (step-down recursion); raises ValueError if A(q) is unstable."""
    a = np.asarray(a, dtype=float) / a[0]
    ks = []
    while a.size > 1:
        k = -a[-1]
        if not abs(k) < 1:
            raise ValueError(f"the AR polynomial {a!r} has a root on or outside the unit circle")
        ks.append(k)
        a = ((a + k * a[::-1]) / (1 - k * k))[:-1]
    return np.array(ks[::-1])


def fit_ar(e, max_order=4):
    """AR noise model of a residual by least squares, its order chosen by BIC.

    Parameters
    ----------
    e : array_like
        Residual samples.
    max_order : int
        Highest order tried; 0 (white) is always a candidate.

    Returns
    -------
    order : int
    a : ndarray
        ``[1, a_1, .., a_order]``, stabilised (roots reflected inside 0.995).
    """
    e = np.asarray(e, dtype=float) - np.mean(e)
    n = e.size
    best = (n * math.log(float(np.mean(e * e))), 0, np.array([1.0]))
    for p in range(1, max_order + 1):
        X = np.column_stack([-e[p - j:n - j] for j in range(1, p + 1)])
        coef = lstsq_tall(X, e[p:])
        r = e[p:] - matvec(X, coef)
        bic = (n - p) * math.log(float(np.mean(r * r))) + p * math.log(n - p)
        if bic < best[0]:
            best = (bic, p, np.concatenate(([1.0], coef)))
    _, p, a = best
    roots = np.roots(a)
    big = np.abs(roots) > 0.995
    if np.any(big):
        roots[big] *= 0.995 / np.abs(roots[big])
        a = np.real(np.poly(roots))
    return p, a


def trend_basis(t, t_ref):
    """Columns of an offset and a drift: ``1`` and ``(t - tm) / T`` over the reference span.

    Parameters
    ----------
    t : ndarray
        Times (s) the columns are evaluated at.
    t_ref : ndarray
        Times of the estimation data: tm is their middle, T their span, so
        the drift coefficient is the change over the estimation record.

    Returns
    -------
    ndarray, shape (len(t), 2)
    """
    tm, span = 0.5 * (t_ref[0] + t_ref[-1]), t_ref[-1] - t_ref[0]
    return np.column_stack((np.ones(t.size), (t - tm) / span))


@dataclass(frozen=True)
class Sensor:
    """What a lab's sensor does to a signal besides white noise (all off by default).

    Parameters
    ----------
    bandwidth : float
        -3 dB bandwidth (Hz) of its low-pass, > 0; ``math.inf``: none.
    order : {1, 2}
        Order of the low-pass (:func:`~stickskid_ctrl.ident.nuisance.sensor_filter`).
    delay : float
        Delay (s, >= 0) of the logged signal behind the drive.
    offset : float
        Offset as a fraction of the noise-free signal's peak-to-peak.
    drift : float
        Linear drift over the record, same unit as `offset`.
    noise_pole : float
        Pole of the AR(1) noise, in [0, 1) (0: white); the noise keeps its
        standard deviation.
    """

    bandwidth: float = math.inf
    order: int = 1
    delay: float = 0.0
    offset: float = 0.0
    drift: float = 0.0
    noise_pole: float = 0.0

    def __post_init__(self):
        if self.bandwidth != math.inf:
            check_real("bandwidth", self.bandwidth, "positive", unit="Hz")
        if self.order not in SENSOR_ORDERS or isinstance(self.order, bool):
            raise ValueError(f"`order` = {self.order!r} breaks the rule: must be one of {SENSOR_ORDERS}")
        check_real("delay", self.delay, "non-negative", unit="s")
        check_real("offset", self.offset)  # a fraction of the peak-to-peak
        check_real("drift", self.drift)
        check_real("noise_pole", self.noise_pole, "in [0, 1)")

    @property
    def ideal(self) -> bool:
        """True when the sensor adds nothing but white noise."""
        return self == Sensor()


def sensed(t_fine, y, t, sensor):
    """What `sensor` logs at times `t` of the signal y sampled at t_fine (uniform, from rest at t_fine[0]).

    The low-pass runs on the fine grid, exact for a signal linear between
    its samples (first-order hold). Joining the samples by lines loses
    (w h)^2 / 12 of a sinusoid's amplitude at w (the line's mean over a step
    misses h^2 y'' / 12: 4e-4 at 870 kHz for h = 12.5 ns, a bias of that
    size on the damping a fit infers from the peak); the samples are
    corrected by that term first, ``y - (y[k+1] - 2 y[k] + y[k-1]) / 12``,
    which leaves about (w h)^4 / 90 (2e-7). The delay is a cubic spline
    between the samples (error about (w h)^4 / 384).
    """
    if sensor.bandwidth != math.inf:
        # the low-pass on the fine grid, the signal taken linear between fine samples, from rest
        y = np.asarray(y, dtype=float).copy()
        y[1:-1] -= (y[2:] - 2.0 * y[1:-1] + y[:-2]) / 12.0
        h = t_fine[1] - t_fine[0]  # time in fine steps keeps the coefficients O(1)
        A, B, C = sensor_filter(1.0 / (2 * math.pi * sensor.bandwidth * h), sensor.order)
        num, den = scipy.signal.ss2tf(A, B[:, None], C[None, :], np.zeros((1, 1)))
        num = np.trim_zeros(np.where(np.abs(num[0]) > 1e-12 * np.max(np.abs(num)), num[0], 0.0), "f")
        num, den, _ = scipy.signal.cont2discrete((num, den), 1.0, method="foh")
        zi = scipy.signal.lfiltic(num[0], den, np.full(num.shape[1], y[0]), np.full(num.shape[1], y[0]))
        y = scipy.signal.lfilter(num[0], den, y, zi=zi)[0]
    if sensor.delay == 0 and t_fine.size == t.size:
        return y[-t.size:].copy() if t.size < y.size else y.copy()
    # delayed, between fine samples: a cubic spline, rest before the drive started
    return np.where(t - sensor.delay < t_fine[0], y[0],
                    scipy.interpolate.CubicSpline(t_fine, y)(np.maximum(t - sensor.delay, t_fine[0])))
