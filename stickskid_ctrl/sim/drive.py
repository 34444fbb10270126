"""Drive signals (docs/model.md §9, Fig. 13): the sawtooth with its lull, and others.

A drive is anything that gives the voltage U (V) at a time t (s). The built-in
drives are piecewise linear and also give their knots, which the compiled
integrator steps onto exactly; any other callable ``u(t)`` is accepted too
(see :func:`as_drive`).

Examples
--------
>>> from stickskid_ctrl import Sawtooth
>>> d = Sawtooth()                         # 150 V, 9800 Hz, forward
>>> round(d.period * 1e6, 3)               # us
102.041
>>> float(d(d.ramp_time))                  # the top of the slow ramp
150.0
>>> float(Sawtooth(direction=-1)(d.fall_time))   # reverse: abrupt rise first
150.0
"""

import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_real

__all__ = ["Sawtooth", "PiecewiseLinear", "as_drive"]


@dataclass(frozen=True)
class Sawtooth:
    """The stick-skid drive of docs/model.md §9, one step per period.

    Forward (``direction=+1``), each period of ``1/frequency`` seconds is: a slow
    ramp 0 -> amplitude (the stick phase rolls the hemisphere), an abrupt slope
    amplitude -> 0 of ``fall_time`` (the skid), then a ``lull`` at 0 V so the
    skid's vibrations die out before the next stick.

    Reverse (``direction=-1``) mirrors it: an abrupt rise 0 -> amplitude of
    ``fall_time``, the lull held at the amplitude (again right after the
    abrupt slope), then a slow fall to 0. The voltage stays in
    [0, amplitude] either way and every period starts and ends at 0 V.

    Parameters
    ----------
    amplitude : float
        Umax (V), > 0. Default 150 V (the paper).
    frequency : float
        Steps per second (Hz), > 0. Default 9800 Hz (the paper).
    fall_time : float
        t1, duration of the abrupt slope (s), > 0. Default 2.0 us: a whole
        number of the dynamic set's resonance periods (1 us and 2 us), which
        leaves almost no residual ringing, and short enough that the
        quasi-static layer skids (docs/model.md §10).
    lull : float
        t2, the rest after the abrupt slope (s), >= 0. Default 2.0 us
        (1.96 % of the period, Correction 4).
    direction : {+1, -1}
        +1 steps towards positive x (theta), -1 towards negative.
    t0 : float
        Start of the first period (s), default 0. Before it U = 0. A
        controller that changes the drive between periods starts each new
        Sawtooth at the current time, so the voltage stays continuous.
    """

    amplitude: float = 150.0
    frequency: float = 9800.0
    fall_time: float = 2.0e-6
    lull: float = 2.0e-6
    direction: int = 1
    t0: float = 0.0

    def __post_init__(self):
        check_real("amplitude", self.amplitude, "positive", unit="V")
        check_real("frequency", self.frequency, "positive", unit="Hz")
        check_real("fall_time", self.fall_time, "positive", unit="s")
        check_real("lull", self.lull, "non-negative", unit="s")
        check_real("t0", self.t0, unit="s")
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            raise ValueError(f"`direction` = {self.direction!r} breaks the rule: must be +1 or -1")
        if not self.fall_time + self.lull < 1.0 / self.frequency:
            raise ValueError(
                f"`fall_time` + `lull` = {self.fall_time + self.lull!r} s breaks the rule: must be shorter "
                f"than the period 1/frequency = {1.0 / self.frequency!r} s"
            )

    @property
    def period(self) -> float:
        """Duration of one step (s)."""
        return 1.0 / self.frequency

    @property
    def ramp_time(self) -> float:
        """Duration of the slow ramp (s): period - fall_time - lull."""
        return self.period - self.fall_time - self.lull

    @property
    def u_max(self) -> float:
        """Largest voltage of the drive (V)."""
        return float(self.amplitude)

    def _one_period(self):
        A, t1, t2, P = self.amplitude, self.fall_time, self.lull, self.period
        if self.direction == 1:
            return np.array([0.0, P - t1 - t2, P - t2, P]), np.array([0.0, A, 0.0, 0.0])
        return np.array([0.0, t1, t1 + t2, P]), np.array([0.0, A, A, 0.0])

    def period_start(self, k):
        """Start time (s) of period k (k = 0 is the first, at t0)."""
        return self.t0 + k * self.period

    def knots(self, t0, t1):
        """Knots (kt, ku) of the drive covering [t0, t1] (s, V): its kinks and both ends."""
        P = self.period
        kt1, ku1 = self._one_period()
        k0 = max(int(math.floor((t0 - self.t0) / P)), 0)
        k1 = max(int(math.floor((t1 - self.t0) / P)) + 1, 0)
        ks = np.arange(k0, k1 + 1)
        kt = (self.t0 + ks[:, None] * P + kt1[None, :3]).ravel()
        ku = np.tile(ku1[:3], ks.size)
        inside = (kt > t0) & (kt < t1)
        kt = np.concatenate(([t0], kt[inside], [t1]))
        ku = np.concatenate(([self(t0)], ku[inside], [self(t1)]))
        return kt, ku

    def __call__(self, t):
        """U (V) at time(s) t (s); periods start at t0, U = 0 before it."""
        t = np.asarray(t, dtype=float)
        kt1, ku1 = self._one_period()
        tau = np.mod(t - self.t0, self.period)
        u = np.where(t < self.t0, 0.0, np.interp(tau, kt1, ku1))
        return u if u.ndim else float(u)


@dataclass(frozen=True)
class PiecewiseLinear:
    """A drive through the knots (t, U), linear in between, for t in [t[0], t[-1]].

    Parameters
    ----------
    t : array_like, shape (n,)
        Knot times (s), strictly increasing, n >= 2.
    U : array_like, shape (n,)
        Voltages (V) at the knots, finite.
    """

    t: tuple
    U: tuple

    def __init__(self, t, U):
        t = np.asarray(t, dtype=float).ravel()
        U = np.asarray(U, dtype=float).ravel()
        if t.size < 2 or t.size != U.size:
            raise ValueError(f"`t` and `U` must have the same length >= 2, got {t.size} and {U.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(U))):
            raise ValueError("`t` and `U` must be finite")
        if not np.all(np.diff(t) > 0):
            raise ValueError("`t` must be strictly increasing")
        object.__setattr__(self, "t", tuple(t))
        object.__setattr__(self, "U", tuple(U))

    @property
    def u_max(self) -> float:
        return float(np.max(np.abs(self.U)))

    def knots(self, t0, t1):
        if t0 < self.t[0] or t1 > self.t[-1]:
            raise ValueError(
                f"the drive is defined on [{self.t[0]!r}, {self.t[-1]!r}] s; [{t0!r}, {t1!r}] s asked"
            )
        kt = np.asarray(self.t)
        inside = (kt > t0) & (kt < t1)
        return np.concatenate(([t0], kt[inside], [t1])), np.concatenate(
            ([self(t0)], np.asarray(self.U)[inside], [self(t1)])
        )

    def __call__(self, t):
        u = np.interp(np.asarray(t, dtype=float), self.t, self.U)
        return u if u.ndim else float(u)


def as_drive(drive):
    """Return `drive` if it is a drive object or a callable u(t) (V); else raise TypeError.

    Parameters
    ----------
    drive : Sawtooth, PiecewiseLinear or callable
        A voltage U(t) (V, t in s).

    Returns
    -------
    The same object.
    """
    if hasattr(drive, "knots") or callable(drive):
        return drive
    raise TypeError(f"`drive` must be a Sawtooth, a PiecewiseLinear or a callable u(t) in volts, got {drive!r}")
