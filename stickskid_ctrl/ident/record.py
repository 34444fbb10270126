"""A logged response in memory: :class:`ResponseRecord`, its signals, units and rules.

The file format (a CSV with a JSON sidecar) is :mod:`stickskid_ctrl.ident.dataio`'s;
the rules a record obeys, in memory or read from a file, are here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model.params import MODES, Parameters

__all__ = ["CONDITIONS", "SIGNALS", "UNITS", "SAMPLE_RATE_TOLERANCE", "ResponseRecord", "allowed_signals",
           "check_condition", "check_sample_rate"]

#: Measured signals a record may hold: name -> (dimension, SI unit, meaning).
SIGNALS = {
    "dx_C": ("length", "m", "transversal displacement of C (5)"),
    "phi": ("angle", "rad", "rotation of the hemisphere by the layer"),
    "dz": ("length", "m", "axial displacement of the electrode surface, ri sin(phi) (6)"),
    "x": ("length", "m", "alumina position along the spindle (46), stick in linear mode"),
    "theta": ("angle", "rad", "alumina angle around the spindle (25), stick in angular mode"),
}
_BASE = {"t": ("time", "s", "time"), "U": ("voltage", "V", "drive voltage")}
_COLUMNS = {**_BASE, **SIGNALS}

#: Units accepted in the sidecar, by dimension: unit -> factor to SI.
UNITS = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9},
    "voltage": {"V": 1.0, "mV": 1e-3, "kV": 1e3},
    "length": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "nm": 1e-9, "pm": 1e-12},
    "angle": {"rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "µrad": 1e-6, "nrad": 1e-9},
}

#: Experiment conditions: "free" (away from the spindle) and "stick" (rolling on it).
CONDITIONS = ("free", "stick")
_HOLDS = ("linear", "zero")
# what the lab knows of each signal, in the sidecar: key -> unit
_LAB = {"delay": "s", "sensor_bandwidth": "Hz", "sensor_order": "-"}


def check_condition(condition):
    """Validate a condition dict ({"kind": "free"} or {"kind": "stick", "mode": ...}); return a clean copy."""
    if not isinstance(condition, dict) or condition.get("kind") not in CONDITIONS:
        raise ValueError(f"`condition` = {condition!r} breaks the rule: must be a dict with 'kind' in {CONDITIONS}")
    if condition["kind"] == "stick":
        mode = condition.get("mode")
        if mode not in MODES:
            raise ValueError(
                f"`condition` = {condition!r} breaks the rule: a stick condition names its 'mode', one of {MODES}"
            )
        return {"kind": "stick", "mode": mode}
    return {"kind": "free"}


def allowed_signals(condition):
    """Signal names that can be measured in `condition` (x, theta need the spindle)."""
    if condition["kind"] == "free":
        return ("dx_C", "phi", "dz")
    return ("dx_C", "phi", "dz", "x" if condition["mode"] == "linear" else "theta")


#: Largest relative disagreement between `sample_rate` and the t column's mean interval: a
#: resonance fitted on samples taken at the wrong rate is off by the same fraction, and the
#: fits' intervals are a few ppm of 1 MHz (docs/model.md §3), so 1e-6.
SAMPLE_RATE_TOLERANCE = 1e-6


def check_sample_rate(t, sample_rate):
    """'' if the t column's mean interval agrees with 1/sample_rate, else what is wrong, in words.

    The allowance adds the column's own jitter over its span (2 max abs(dt - mean) / (n - 1)),
    so that times written with few digits are not refused for their rounding.
    """
    n = t.size
    mean = (t[-1] - t[0]) / (n - 1)
    jitter = float(np.max(np.abs(np.diff(t) - mean))) if n > 2 else 0.0
    ts = 1.0 / sample_rate
    if abs(mean - ts) <= SAMPLE_RATE_TOLERANCE * ts + 2 * jitter / (n - 1):
        return ""
    return (f"sample_rate = {sample_rate!r} Hz, but the t column is sampled at {1.0 / mean:.10g} Hz "
            f"(mean interval over {n} samples; {ts / mean - 1:+.3g} relative): they must agree within "
            f"{SAMPLE_RATE_TOLERANCE:g}, or a resonance fitted to these data would move by as much")


@dataclass
class ResponseRecord:
    """A sampled response of the microactuator to a voltage, in SI units.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s), uniform at `sample_rate`.
    U : ndarray, shape (n,)
        Drive voltage (V) at the samples.
    signals : dict of str -> ndarray, shape (n,)
        Measured signals by name (see :data:`SIGNALS`), SI units (m or rad).
    sample_rate : float
        Samples per second (Hz).
    condition : dict
        ``{"kind": "free"}`` or ``{"kind": "stick", "mode": "linear" | "angular"}``.
    excitation : dict
        Description of the drive (kind, amplitude, band, seed, ...).
    sensor : dict
        Description of the sensors (noise level and standard deviations, ...).
    input_hold : {"linear", "zero"}
        How U moves between samples.
    truth : Parameters or None
        The parameters that made a synthetic record.
    source : str or None
        The CSV file it was read from.
    units : dict
        Units to write each column in (default SI).
    starts_at_rest : bool or None
        What the lab knows of the first sample: True (the actuator had
        held U[0] long enough for its ringing to die out), False (it had
        not), None (unknown: the fit detects it).
    delay : dict of str -> float
        Known delay (s, >= 0) of a signal behind the drive.
    sensor_bandwidth : dict of str -> float
        Known -3 dB bandwidth (Hz, > 0) of a signal's sensor.
    sensor_order : dict of str -> int
        Order (1 or 2, default 1) of that sensor's low-pass.
    """

    t: np.ndarray
    U: np.ndarray
    signals: dict
    sample_rate: float
    condition: dict = field(default_factory=lambda: {"kind": "free"})
    excitation: dict = field(default_factory=dict)
    sensor: dict = field(default_factory=dict)
    input_hold: str = "linear"
    truth: Parameters | None = None
    source: str | None = None
    units: dict = field(default_factory=dict)
    starts_at_rest: bool | None = None
    delay: dict = field(default_factory=dict)
    sensor_bandwidth: dict = field(default_factory=dict)
    sensor_order: dict = field(default_factory=dict)

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float)
        self.U = np.asarray(self.U, dtype=float)
        if self.t.ndim != 1 or self.t.size < 2:
            raise ValueError(f"`t` must be a 1-D array of at least 2 samples, got shape {self.t.shape}")
        if self.U.shape != self.t.shape:
            raise ValueError(f"`U` must have the shape of `t` {self.t.shape}, got {self.U.shape}")
        if not isinstance(self.signals, dict) or not self.signals:
            raise ValueError(f"`signals` must be a non-empty dict of name -> array, got {self.signals!r}")
        self.condition = check_condition(self.condition)
        ok = allowed_signals(self.condition)
        clean = {}
        for name, y in self.signals.items():
            if name not in ok:
                raise ValueError(
                    f"`signals` has {name!r}, which a {self.condition['kind']} experiment cannot measure; "
                    f"allowed: {ok}"
                )
            y = np.asarray(y, dtype=float)
            if y.shape != self.t.shape:
                raise ValueError(f"`signals[{name!r}]` must have the shape of `t` {self.t.shape}, got {y.shape}")
            clean[name] = y
        self.signals = clean
        fs = self.sample_rate
        if isinstance(fs, bool) or not (isinstance(fs, (int, float)) and fs > 0 and math.isfinite(fs)):
            raise ValueError(f"`sample_rate` = {self.sample_rate!r} Hz breaks the rule: must be positive and finite")
        self.sample_rate = float(self.sample_rate)
        if self.input_hold not in _HOLDS:
            raise ValueError(f"`input_hold` = {self.input_hold!r} breaks the rule: must be one of {_HOLDS}")
        for arr, name in [(self.t, "t"), (self.U, "U")] + [(v, k) for k, v in clean.items()]:
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"`{name}` has non-finite values")
        if not np.all(np.diff(self.t) > 0):
            raise ValueError("`t` must be strictly increasing")
        wrong = check_sample_rate(self.t, self.sample_rate)
        if wrong:
            raise ValueError(f"`sample_rate` disagrees with `t`: {wrong}")
        self._check_lab()

    def _check_lab(self):
        if self.starts_at_rest not in (None, True, False):
            raise ValueError(f"`starts_at_rest` = {self.starts_at_rest!r} breaks the rule: True, False or None")
        for key, rule, ok in (("delay", "a delay in s, >= 0", lambda v: v >= 0),
                              ("sensor_bandwidth", "a bandwidth in Hz, > 0", lambda v: v > 0),
                              ("sensor_order", "a low-pass order, 1 or 2", lambda v: v in (1, 2))):
            value = getattr(self, key)
            if not isinstance(value, dict):
                raise ValueError(f"`{key}` = {value!r} breaks the rule: a dict signal -> value")
            for name, v in value.items():
                if name not in self.signals or isinstance(v, bool) or not isinstance(v, (int, float)) \
                        or not (math.isfinite(v) and ok(v)):
                    raise ValueError(f"`{key}[{name!r}]` = {v!r} breaks the rule: {rule}, for a measured signal")
            setattr(self, key, {k: (int(v) if key == "sensor_order" else float(v)) for k, v in value.items()})

    @property
    def signal_names(self) -> tuple:
        """Names of the measured signals, in column order."""
        return tuple(self.signals)

    @property
    def duration(self) -> float:
        """t[-1] - t[0] (s)."""
        return float(self.t[-1] - self.t[0])

    def segment(self, start, stop):
        """A record of the samples ``start:stop`` (indices), times kept."""
        return ResponseRecord(
            t=self.t[start:stop], U=self.U[start:stop],
            signals={k: v[start:stop] for k, v in self.signals.items()},
            sample_rate=self.sample_rate, condition=dict(self.condition), excitation=dict(self.excitation),
            sensor=dict(self.sensor), input_hold=self.input_hold, truth=self.truth, source=self.source,
            units=dict(self.units), starts_at_rest=self.starts_at_rest if start == 0 else None,
            delay=dict(self.delay), sensor_bandwidth=dict(self.sensor_bandwidth), sensor_order=dict(self.sensor_order),
        )

    def plot(self, fig=None):
        """Plot U and every measured signal against time (us); return the figure."""
        import matplotlib.pyplot as plt

        names = self.signal_names
        if fig is None:
            fig = plt.figure(figsize=(8, 1.8 * (1 + len(names))))
        axes = fig.subplots(1 + len(names), 1, sharex=True, squeeze=False)[:, 0]
        tu = (self.t - self.t[0]) * 1e6
        axes[0].plot(tu, self.U, lw=0.6)
        axes[0].set_ylabel("U (V)")
        for ax, name in zip(axes[1:], names):
            ax.plot(tu, self.signals[name], lw=0.6)
            ax.set_ylabel(f"{name} ({SIGNALS[name][1]})")
        axes[-1].set_xlabel("t (us)")
        fig.tight_layout()
        return fig
