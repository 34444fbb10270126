"""The drives applied to one mode, in time order, as the observer needs them.

:class:`DriveLog` keeps the contiguous records ``(t0, t1, drive)`` the
supervisor sends: a :class:`~stickskid_ctrl.Sawtooth` is a coarse span (the
hemisphere steps), any other drive a voltage in stick. It answers which
record holds a time, the voltage the fine filter sees on the sensor's grid,
and (:func:`steps_before`) how many skids of a sawtooth precede a time.
"""

from __future__ import annotations

import bisect

import numpy as np
from numba import njit

from ..sim.drive import PiecewiseLinear, Sawtooth

__all__ = ["DriveLog", "steps_before", "period_args", "period_step", "n_periods"]


def steps_before(d, t0, t, skid_time=0.0):
    """Skids of the Sawtooth `d` (started at `t0`, s) that precede the time(s) `t` (s), and whether t is blanked.

    Forward, the skid is the abrupt fall at the end of the ramp; reverse,
    the abrupt rise at the start of the period. Readings during the abrupt
    slope and the lull after it are blanked, and up to `skid_time` (s) after
    the end of the abrupt slope when that is longer than the lull: a skid
    that runs into the next ramp (forward, the first ``skid_time - lull`` of
    each period; the hemisphere stands there, so those readings are not
    stick readings). The skid counts from its abrupt slope either way.

    Returns
    -------
    (int, bool) for a float `t`; (ndarray of int, ndarray of bool) for an array.

    Examples
    --------
    >>> from stickskid_ctrl import Sawtooth
    >>> d = Sawtooth(t0=0.0)
    >>> steps_before(d, 0.0, 0.5 * d.period), steps_before(d, 0.0, 2.0 * d.period)
    ((0, False), (2, False))
    """
    tt = np.asarray(t, dtype=float)
    args = period_args(d, t0, skid_time)
    if tt.ndim == 0:
        return period_step(float(tt), *args)
    n, blank = _period_steps(tt.ravel(), *args)
    return n.reshape(tt.shape), blank.reshape(tt.shape)


def period_args(d, t0, skid_time=0.0):
    """The numbers :func:`period_step` takes for the Sawtooth `d` started at `t0` (s) and a `skid_time` (s)."""
    late = max(skid_time - d.lull, 0.0)  # how far a skid may run past the lull
    P = d.period
    if d.direction == 1:
        return t0, P, True, d.ramp_time + 1e-12, P - 1e-12, late + 1e-12
    return t0, P, False, d.fall_time + d.lull + late + 1e-12, P - 1e-12, late + 1e-12


@njit(cache=True)
def period_step(t, t0, P, forward, ramp_end, period_end, late_end):
    """(skids before t, t blanked) for a sawtooth of period P (s) from t0 (s): :func:`steps_before` at one time.

    `forward`, `ramp_end`, `period_end`, `late_end` are :func:`period_args`'
    (reverse drives read `ramp_end` as the end of their blanked time).
    """
    j = max(np.ceil((t - t0) / P - 1e-9) - 1.0, 0.0)  # period holding t, tau in (0, P]
    tau = t - t0 - j * P
    if forward:
        ramp = tau <= ramp_end
        return int(j if ramp else j + 1.0), (not ramp and tau < period_end) or tau <= late_end
    return int(j + 1.0), tau <= ramp_end


@njit(cache=True)
def _period_steps(tt, t0, P, forward, ramp_end, period_end, late_end):
    n = np.empty(tt.shape[0], dtype=np.int64)
    blank = np.empty(tt.shape[0], dtype=np.bool_)
    for i in range(tt.shape[0]):
        n[i], blank[i] = period_step(tt[i], t0, P, forward, ramp_end, period_end, late_end)
    return n, blank


def n_periods(rec):
    """Whole sawtooth periods of the coarse record ``(t0, t1, drive)``."""
    t0, t1, d = rec
    return int(round((t1 - t0) / d.period))


class DriveLog:
    """Contiguous drive records ``(t0, t1, drive)`` of one mode, in time order (a list of them).

    Attributes
    ----------
    last_coarse : int
        Index of the last coarse (Sawtooth) record, -1 while there is none.

    Examples
    --------
    >>> from stickskid_ctrl import PiecewiseLinear
    >>> log = DriveLog()
    >>> log.add(0.0, 1e-4, PiecewiseLinear([0.0, 1e-4], [0.0, 10.0]))
    >>> log.voltage(5e-5), log.voltage_grid(0, 2, 5e-5).tolist()
    (5.0, [0.0, 5.0, 10.0])
    """

    def __init__(self):
        self.records = []
        self._t1s = []
        # the records as arrays for the compiled voltage grid: kind (_COARSE, _KNOTS: a
        # PiecewiseLinear whose knots are in _kt, _ku from _ks to _ke, _CALLABLE: through Python)
        self._n = 0
        self._rt0 = self._rt1 = np.zeros(0)
        self._kind = self._ks = self._ke = np.zeros(0, dtype=np.int64)
        self._nk = 0
        self._kt = self._ku = np.zeros(0)
        self._callables = 0
        self.last_coarse = -1  # index of the last coarse record (-1: none)

    def __len__(self):
        return len(self.records)

    def __getitem__(self, i):
        return self.records[i]

    def index(self, rec):
        """Position of the record `rec` in the log."""
        return self.records.index(rec)

    def add(self, t0, t1, drive):
        """Record that `drive` (a Sawtooth: coarse; anything else: U in stick) runs on (t0, t1] (s)."""
        if self.records and abs(self.records[-1][1] - t0) > 1e-12:
            raise ValueError(f"drives must be contiguous: the last ends at {self.records[-1][1]!r} s, not {t0!r} s")
        if not t1 > t0:
            raise ValueError(f"`t1` = {t1!r} s must be after `t0` = {t0!r} s")
        self.records.append((float(t0), float(t1), drive))
        self._t1s.append(float(t1))
        self._add_arrays(float(t0), float(t1), drive)

    def _add_arrays(self, t0, t1, drive):
        n = self._n
        if n == self._rt0.size:  # grow by doubling: amortised O(1) per record
            grow = max(16, 2 * n)
            self._rt0, self._rt1 = (np.resize(a, grow) for a in (self._rt0, self._rt1))
            self._kind, self._ks, self._ke = (np.resize(a, grow) for a in (self._kind, self._ks, self._ke))
        kind = _COARSE if isinstance(drive, Sawtooth) else _KNOTS if type(drive) is PiecewiseLinear else _CALLABLE
        self._rt0[n], self._rt1[n], self._kind[n] = t0, t1, kind
        self._callables += kind == _CALLABLE
        if kind == _COARSE:
            self.last_coarse = n
        self._ks[n] = self._ke[n] = self._nk
        if kind == _KNOTS:
            m = len(drive.t)
            while self._nk + m > self._kt.size:
                self._kt, self._ku = (np.resize(a, max(64, 2 * a.size)) for a in (self._kt, self._ku))
            self._kt[self._nk:self._nk + m] = drive.t
            self._ku[self._nk:self._nk + m] = drive.U
            self._nk += m
            self._ke[n] = self._nk
        self._n = n + 1

    def at(self, t):
        """Index of the record containing t: t0 < t <= t1 (the first one for t <= its t0)."""
        i = bisect.bisect_left(self._t1s, t - 1e-13)
        return min(i, len(self.records) - 1)

    def voltage(self, t):
        """U (V) seen by the fine filter at `t` (s).

        Coarse records (and the time before the first record) count as 0 V,
        where every sawtooth period starts and ends.
        """
        t0, t1, d = self.records[self.at(t)]
        if isinstance(d, Sawtooth) or t <= t0 - 1e-13:
            return 0.0
        return float(d(min(t, t1)))

    def voltage_grid(self, k0, k1, dt):
        """U (V) seen by the fine filter at the sample instants k0 * dt ... k1 * dt (s).

        Compiled for sawtooth and piecewise-linear records (numpy's
        interpolation, to the bit); through the drives' own calls where a
        record is another callable.
        """
        r0, r1 = self.at(k0 * dt), self.at(k1 * dt)
        if self._callables and np.any(self._kind[r0:r1 + 1] == _CALLABLE):
            return self._voltage_grid_calls(k0, k1, dt)
        n = self._n
        return _voltage_grid(k0, k1, dt, r0, r1, self._rt0[:n], self._rt1[:n], self._kind[:n], self._ks[:n],
                             self._ke[:n], self._kt[:self._nk], self._ku[:self._nk])

    def _voltage_grid_calls(self, k0, k1, dt):
        # the reference: each record's drive called on its samples
        tt = np.arange(k0, k1 + 1) * dt
        u = np.zeros(tt.size)
        for r in range(self.at(tt[0]), self.at(tt[-1]) + 1):
            t0, t1, d = self.records[r]
            if isinstance(d, Sawtooth):
                continue  # coarse drives start and end at 0 V
            # the samples in (t0, t1], with the records' tolerance
            i0, i1 = np.searchsorted(tt, (t0 - 1e-13, t1 + 1e-13), side="right")
            if i1 > i0:
                u[i0:i1] = d(np.minimum(tt[i0:i1], t1))
        return u


_COARSE, _KNOTS, _CALLABLE = 0, 1, 2


@njit(cache=True)
def _interp(x, xp, fp):
    # numpy.interp's arithmetic for one point (numpy/_core/src/multiarray/compiled_base.c):
    # the ends, an exact knot, else slope * (x - xp[j]) + fp[j]
    n = xp.shape[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    j = np.searchsorted(xp, x, side="right") - 1  # xp[j] <= x < xp[j + 1]
    if j >= n - 1:
        return fp[n - 1]
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


@njit(cache=True)
def _voltage_grid(k0, k1, dt, r0, r1, rt0, rt1, kind, ks, ke, kt, ku):
    n = k1 - k0 + 1
    tt = np.empty(n)
    for i in range(n):
        tt[i] = (k0 + i) * dt
    u = np.zeros(n)
    for r in range(r0, r1 + 1):
        if kind[r] == _COARSE:
            continue  # coarse drives start and end at 0 V
        # the samples in (t0, t1], with the records' tolerance; later records win at a shared instant
        i0 = np.searchsorted(tt, rt0[r] - 1e-13, side="right")
        i1 = np.searchsorted(tt, rt1[r] + 1e-13, side="right")
        xp, fp = kt[ks[r]:ke[r]], ku[ks[r]:ke[r]]
        for i in range(i0, i1):
            u[i] = _interp(min(tt[i], rt1[r]), xp, fp)
    return u
