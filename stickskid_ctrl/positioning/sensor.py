"""Position sensor of the closed loop: noisy, quantised, late, sometimes silent.

The microsystem's position is read by two channels, x (m, along the spindle)
and theta (rad, around it), sampled on one clock at ``rate``. Each reading is

    z = LSB * round((position + v) / LSB),     v ~ N(0, noise^2), white,

available ``latency`` seconds after its sampling instant, and lost (NaN) with
probability ``dropout``, independently per channel. Sample k is taken at
t = k / rate (k = 1, 2, ...), the same grid as :func:`stickskid_ctrl.simulate`
with ``sample_time = 1 / rate``, so the plant's samples are the sensor's.

The random draws are made sample after sample from generators seeded by
``seed``: the readings of a run do not depend on how it was cut into
simulation chunks.

Examples
--------
>>> import numpy as np
>>> from stickskid_ctrl.positioning.sensor import PositionSensor
>>> s = PositionSensor(seed=1)
>>> s.period, s.noise("linear"), s.noise("angular")
(2e-05, 2e-09, 5e-07)
>>> stream = s.open()
>>> z = stream.read("linear", np.arange(1, 20001), np.full(20000, 5e-9))
>>> bool(abs(np.nanmean(z) - 5e-9) < 0.1e-9), bool(0 < np.isnan(z).sum() < 60)
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import check_real
from ..model.params import check_mode
from ..sim.clock import last_sample

__all__ = ["PositionSensor", "SensorStream"]


@dataclass(frozen=True)
class PositionSensor:
    """A two-channel position sensor (x and theta) with white noise, LSB, latency and dropouts.

    Parameters
    ----------
    rate : float
        Sample rate (Hz). Default 50 kHz.
    noise_x, noise_theta : float
        Standard deviation of the white noise (m, rad). Defaults 2 nm and
        0.5 urad: the specified sensor, worse than the targets' tolerance
        (1 nm, 0.1 urad), so that the observer must average.
    lsb_x, lsb_theta : float
        Quantisation step (m, rad), >= 0 (0: none). Defaults 0.25 nm and
        0.05 urad: well below the noise, which dithers them, so the
        average of many readings is not stuck on a step.
    latency : float
        Delay (s) from a sampling instant to the moment the reading is
        available to the controller. Default 40 us (two samples).
    dropout : float
        Probability in [0, 1) that a reading is lost (NaN), per channel.
        Default 0.002.
    seed : int
        Seed of the noise and dropout generators.
    """

    rate: float = 50e3
    noise_x: float = 2.0e-9
    noise_theta: float = 0.5e-6
    lsb_x: float = 0.25e-9
    lsb_theta: float = 0.05e-6
    latency: float = 40e-6
    dropout: float = 0.002
    seed: int = 0

    def __post_init__(self):
        check_real("rate", self.rate, "positive", unit="Hz")
        check_real("noise_x", self.noise_x, "non-negative", unit="m")
        check_real("noise_theta", self.noise_theta, "non-negative", unit="rad")
        check_real("lsb_x", self.lsb_x, "non-negative", unit="m")
        check_real("lsb_theta", self.lsb_theta, "non-negative", unit="rad")
        check_real("latency", self.latency, "non-negative", unit="s")
        check_real("dropout", self.dropout, "in [0, 1)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise TypeError(f"`seed` must be an integer, got {self.seed!r}")

    @property
    def period(self) -> float:
        """Sample interval (s), 1 / rate."""
        return 1.0 / self.rate

    def noise(self, mode) -> float:
        """Noise standard deviation of the channel of `mode` (m or rad)."""
        return self.noise_x if check_mode(mode) == "linear" else self.noise_theta

    def lsb(self, mode) -> float:
        """Quantisation step of the channel of `mode` (m or rad)."""
        return self.lsb_x if check_mode(mode) == "linear" else self.lsb_theta

    def variance(self, mode) -> float:
        """Variance of one reading's error (m^2 or rad^2): noise^2 + LSB^2 / 12.

        The quantisation error of a reading dithered by a noise several LSB
        wide is nearly uniform on an LSB and independent of the noise.
        """
        return self.noise(mode) ** 2 + self.lsb(mode) ** 2 / 12.0

    def sample_indices(self, t0, t1):
        """Indices k of the samples k / rate in the interval (t0, t1] (s)."""
        return np.arange(last_sample(t0, self.period) + 1, last_sample(t1, self.period) + 1)

    def open(self) -> "SensorStream":
        """A fresh stream of readings, seeded by ``seed``."""
        return SensorStream(self)


class SensorStream:
    """The readings of one run: two channels, each drawing its noise sample after sample.

    Build with :meth:`PositionSensor.open`. :meth:`read` must be called for
    increasing sample indices in each channel (each sample once); the
    draws are made for every index in turn, so a reading does not depend
    on how the run is chunked.
    """

    def __init__(self, sensor):
        self.sensor = sensor
        seqs = np.random.SeedSequence(sensor.seed).spawn(4)
        self._noise = {"linear": np.random.default_rng(seqs[0]), "angular": np.random.default_rng(seqs[1])}
        self._drop = {"linear": np.random.default_rng(seqs[2]), "angular": np.random.default_rng(seqs[3])}
        self._next = {"linear": None, "angular": None}

    def read(self, mode, k, position):
        """Readings (m or rad, NaN when lost) of the true `position` at the samples `k`.

        Parameters
        ----------
        mode : {"linear", "angular"}
            The channel: x or theta.
        k : array_like of int, shape (n,)
            Increasing sample indices, after the previous call's.
        position : array_like, shape (n,)
            True position at the instants k / rate (m or rad).

        Returns
        -------
        ndarray, shape (n,)
        """
        mode = check_mode(mode)
        k = np.asarray(k, dtype=np.int64)
        pos = np.asarray(position, dtype=float)
        if k.shape != pos.shape or k.ndim != 1:
            raise ValueError(f"`k` and `position` must be 1-D of one length, got {k.shape} and {pos.shape}")
        if k.size == 0:
            return np.zeros(0)
        start = int(k[0]) if self._next[mode] is None else self._next[mode]
        if k[0] < start or (k.size > 1 and np.any(k[1:] <= k[:-1])):
            raise ValueError(f"`k` must increase and continue the {mode} channel's samples (next {start})")
        # draw for every index from `start` on, skipped ones included: the
        # readings of a sample do not depend on which others were asked for
        span = int(k[-1]) - start + 1
        noise = self._noise[mode].standard_normal(span)
        lost = self._drop[mode].random(span) < self.sensor.dropout
        if span != k.size:  # some indices skipped (increasing k of as many as the span are all of them)
            noise, lost = noise[k - start], lost[k - start]
        self._next[mode] = int(k[-1]) + 1
        s = self.sensor
        lin = mode == "linear"
        z = pos + (s.noise_x if lin else s.noise_theta) * noise
        q = s.lsb_x if lin else s.lsb_theta
        if q > 0:
            z = q * np.round(z / q)
        z[lost] = np.nan
        return z
