"""A high-rate position record around skids: the one measurement of a step map that sees the sliding friction.

During a skid the contact centre stays put (docs/model.md §4) and the
hemisphere slides under the friction T (§5), whose torque rs T the layer
carries (§6): the stress it adds bends the layer, and the transversal
effect moves C by q31 e s13 rs T / (2 ri S) (§3), a fraction of a picometre
for T = mu_c N. A steady step hardly sees it (parts per million); a
position record sampled fast enough through the skids does, if its noise
is low: its residuals, weighted by that noise, join the step map's in
:func:`stickskid_ctrl.identify_contact`.

The record is the alumina position (``x``, linear mode; ``theta``,
angular) of one row's drive run from rest, sampled at ``sample_rate`` on
the grid k / sample_rate from the start, in windows around the abrupt
slopes (gaps between them are allowed). Its file is a CSV beside the step
map's, named in the step map's sidecar (``skid_record``,
identification/README.md); :func:`read_skid_record` reads and checks it.

Examples
--------
>>> from stickskid_ctrl import Parameters, Sawtooth
>>> rec = SkidRecord.simulate(Parameters.dynamic(), "linear", Sawtooth(amplitude=60.0), periods=2,
...                           sample_rate=2e7, noise_std=3e-13, seed=0)
>>> rec.t.size, f"{rec.position.max() * 1e9:.0f} nm"
(320, '30 nm')
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validate import check_real
from ..model.params import check_mode, check_params
from ..sim.drive import Sawtooth
from ..sim.simulate import simulate
from .dataio import RecordFormatError, parse_csv_body, read_csv_lines
from .record import UNITS

__all__ = ["SkidRecord", "read_skid_record", "rate_needed", "record_times", "skid_windows", "RECORD_RTOL"]

#: Relative tolerance of the record's simulation: its positions to ~1e-16 m, against effects of 1e-14 m.
RECORD_RTOL = 1e-10
# the window of a record around each abrupt slope, from its start (s): the skid and the layer's ringing
WINDOW = (-1e-6, 10e-6)
# a sample time lies on the grid k / sample_rate within this fraction of the interval
GRID_TOL = 1e-3
_KEYS = ("file", "columns", "samples", "sample_rate", "noise_std", "amplitude", "frequency", "load", "direction",
         "periods")


def skid_windows(drive, periods):
    """Start of each abrupt slope of `periods` periods of `drive` from t0 (s): forward at the ramp's top."""
    first = drive.ramp_time if drive.direction == 1 else 0.0
    return drive.t0 + first + drive.period * np.arange(periods)


def record_times(drive, periods, sample_rate, window=WINDOW):
    """The grid times k / sample_rate (s) in a window around each abrupt slope of `periods` periods from rest."""
    end = periods / drive.frequency
    k = set()
    for t in skid_windows(drive, periods):
        lo, hi = max(t + window[0], 0.0), min(t + window[1], end)
        k.update(range(math.ceil(lo * sample_rate - 1e-9), math.floor(hi * sample_rate + 1e-9) + 1))
    return np.array(sorted(k), dtype=float) / sample_rate


@dataclass(frozen=True)
class SkidRecord:
    """The alumina position through the skids of one drive, sampled fast, with its noise.

    Attributes
    ----------
    mode : str
    t : ndarray, shape (n,)
        Sample times (s) from the start of the run at rest, on the grid
        k / sample_rate, increasing.
    position : ndarray, shape (n,)
        Alumina position (m, linear mode) or angle (rad, angular) from the rest position at t = 0.
    sample_rate : float
        Hz.
    noise_std : float
        Standard deviation of the position noise per sample (m or rad): the record's weight.
    drive : Sawtooth
        The drive (amplitude, frequency, direction, fall time, lull; t0 = 0).
    load : float
        Radial load N (N).
    periods : int
        Periods run from rest; the record lies within them.
    source : str or None
        The CSV read.
    """

    mode: str
    t: np.ndarray
    position: np.ndarray
    sample_rate: float
    noise_std: float
    drive: Sawtooth
    load: float
    periods: int
    source: str | None = None

    @property
    def signal(self) -> str:
        """The column name of the position: "x" (linear) or "theta" (angular)."""
        return "x" if self.mode == "linear" else "theta"

    def predict(self, params):
        """The hybrid plant's position at the record's times, from rest (m or rad), at rtol :data:`RECORD_RTOL`."""
        p = dataclasses.replace(check_params(params), N=self.load)
        r = simulate(p, self.drive, self.mode, self.periods / self.drive.frequency, rtol=RECORD_RTOL,
                     sample_time=1.0 / self.sample_rate)
        if not r.success:
            raise RuntimeError(f"the skid record's simulation failed: {r.message}")
        return np.interp(self.t, r.t, getattr(r, self.signal))

    @classmethod
    def simulate(cls, params, mode, drive, *, periods=4, sample_rate=1e8, noise_std=3e-13, window=WINDOW,
                 seed=None):
        """A synthetic record: the hybrid plant through `periods` skids, white Gaussian noise added (seeded).

        Parameters
        ----------
        params : Parameters
            The plant (its N is the record's load).
        mode : {"linear", "angular"}
        drive : Sawtooth
            Amplitude, frequency, direction, fall time and lull (its t0 is set to 0).
        periods : int
            Periods from rest (>= 1); one window around each abrupt slope.
        sample_rate : float
            Hz (> 0).
        noise_std : float
            Noise per sample (m or rad, >= 0).
        window : (float, float)
            Start and end of each window from the start of its abrupt slope (s).
        seed : int, optional

        Returns
        -------
        SkidRecord
        """
        params = check_params(params)
        mode = check_mode(mode)
        if not isinstance(drive, Sawtooth):
            raise TypeError(f"`drive` must be a Sawtooth, got {type(drive).__name__}")
        sample_rate = check_real("sample_rate", sample_rate, "positive", unit="Hz")
        noise_std = check_real("noise_std", noise_std, ">= 0", lambda v: v >= 0)
        if isinstance(periods, bool) or not isinstance(periods, (int, np.integer)) or periods < 1:
            raise ValueError(f"`periods` = {periods!r} breaks the rule: a whole number >= 1")
        drive = dataclasses.replace(drive, t0=0.0)
        t = record_times(drive, periods, sample_rate, window)
        rec = cls(mode, t, np.zeros_like(t), float(sample_rate), float(noise_std), drive, float(params.N),
                  int(periods))
        clean = rec.predict(params)
        noisy = clean + noise_std * np.random.default_rng(seed).standard_normal(t.size)
        return dataclasses.replace(rec, position=noisy)

    def write(self, path, *, unit=None, digits=10):
        """Write the CSV ``path`` (t in us, the position in pm or nrad); return the sidecar block (dict)."""
        unit = unit or ("pm" if self.mode == "linear" else "nrad")
        dim = "length" if self.mode == "linear" else "angle"
        factor = UNITS[dim][unit]
        path = Path(path)
        with open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(f"t,{self.signal}\n")
            for t, x in zip(self.t, self.position):
                fh.write(f"{t * 1e6:.{digits}g},{x / factor:.{digits}g}\n")
        d = self.drive
        return {"file": path.name, "columns": {"t": "us", self.signal: unit}, "samples": int(self.t.size),
                "sample_rate": self.sample_rate, "noise_std": self.noise_std / factor, "amplitude": d.amplitude,
                "frequency": d.frequency, "load": self.load, "direction": d.direction, "periods": self.periods}


# ----------------------------------------------------------------- reading
def _number(side, block, key, rule, ok):
    v = block.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not ok(v):
        raise RecordFormatError(side, f"'skid_record.{key}' is {rule}", column=f"skid_record.{key}",
                                detail=f"found {v!r}")
    return v


def read_skid_record(side, block, mode, drive, rows):
    """Read the skid record a step map's sidecar names, and check it against the sidecar and the table.

    Parameters
    ----------
    side : Path
        The step map's sidecar (the record's file is beside it).
    block : dict
        The sidecar's ``skid_record``.
    mode : str
    drive : Sawtooth
        The step map's drive template (fall time, lull).
    rows : callable
        ``rows(amplitude, frequency, load, direction)`` -> whether the
        table has that row and it steps.

    Returns
    -------
    SkidRecord

    Raises
    ------
    RecordFormatError
        Naming the file (the sidecar, or the record's CSV and its line) and the rule.
    """
    if not isinstance(block, dict):
        raise RecordFormatError(side, "'skid_record' is an object", column="skid_record", detail=f"found {block!r}")
    for key in _KEYS:
        if key not in block:
            raise RecordFormatError(side, f"'skid_record' gives {list(_KEYS)}", column=f"skid_record.{key}",
                                    detail="missing")
    name = block["file"]
    if not isinstance(name, str) or Path(name).name != name or not name.endswith(".csv"):
        raise RecordFormatError(side, "'skid_record.file' is the name of a CSV beside the sidecar",
                                column="skid_record.file", detail=f"found {name!r}")
    path = side.parent / name
    if not path.exists():
        raise RecordFormatError(path, "the skid record's CSV is beside the step map", detail="file not found")
    signal = "x" if mode == "linear" else "theta"
    dim = "length" if mode == "linear" else "angle"
    cols = block["columns"]
    if not isinstance(cols, dict) or sorted(cols) != sorted(("t", signal)):
        raise RecordFormatError(side, f"a {mode} skid record has the columns t and {signal}",
                                column="skid_record.columns", detail=f"found {cols!r}")
    for c, dimension in (("t", "time"), (signal, dim)):
        if cols[c] not in UNITS[dimension]:
            raise RecordFormatError(side, f"the unit of `{c}` is one of {list(UNITS[dimension])}",
                                    column=f"skid_record.columns.{c}", detail=f"unknown unit {cols[c]!r}")
    n = _number(side, block, "samples", "a whole number >= 2", lambda v: v >= 2 and v == int(v))
    fs = _number(side, block, "sample_rate", "positive (Hz)", lambda v: v > 0)
    noise = _number(side, block, "noise_std", "positive (the position column's unit)", lambda v: v > 0)
    periods = _number(side, block, "periods", "a whole number >= 1", lambda v: v >= 1 and v == int(v))
    amp = _number(side, block, "amplitude", "positive (V)", lambda v: v > 0)
    freq = _number(side, block, "frequency", "positive (Hz)", lambda v: v > 0)
    load = _number(side, block, "load", "positive (N)", lambda v: v > 0)
    direction = _number(side, block, "direction", "+1 or -1", lambda v: v in (1, -1))
    if not rows(float(amp), float(freq), float(load), int(direction)):
        raise RecordFormatError(side, "the skid record's drive (amplitude, frequency, load, direction) is a row of "
                                "the table that steps", column="skid_record",
                                detail=f"{amp!r} V, {freq!r} Hz, {load!r} N, direction {direction!r}")
    header, body = read_csv_lines(path)
    if sorted(header) != sorted(cols) or len(set(header)) != len(header):
        raise RecordFormatError(path, f"the header names the columns of 'skid_record' once each ({side.name})",
                                line=1, detail=f"header {header}")
    data = parse_csv_body(path, header, body, int(n), "skid_record.samples")
    t = data[:, header.index("t")] * UNITS["time"][cols["t"]]
    pos = data[:, header.index(signal)] * UNITS[dim][cols[signal]]
    drive = dataclasses.replace(drive, amplitude=float(amp), frequency=float(freq), direction=int(direction), t0=0.0)
    _check_times(path, t, fs, drive, int(periods))
    return SkidRecord(mode, t, pos, float(fs), float(noise) * UNITS[dim][cols[signal]], drive, float(load),
                      int(periods), str(path))


def _check_times(path, t, fs, drive, periods):
    """Times increase, lie on the sample grid within the periods, and span at least one abrupt slope whole."""
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise RecordFormatError(path, "time is strictly increasing", line=i + 2, column="t",
                                detail=f"{t[i]!r} s after {t[i - 1]!r} s")
    k = t * fs
    off = np.flatnonzero(np.abs(k - np.round(k)) > GRID_TOL)
    if off.size:
        i = int(off[0])
        raise RecordFormatError(path, f"every time is on the sample grid k / sample_rate ({fs:g} Hz) from the run's "
                                "start at rest", line=i + 2, column="t", detail=f"t = {t[i]!r} s")
    end = periods / drive.frequency
    out = np.flatnonzero((t < 0) | (t > end * (1 + 1e-12)))
    if out.size:
        i = int(out[0])
        raise RecordFormatError(path, f"the record lies within its {periods} periods from rest (0..{end:.6g} s)",
                                line=i + 2, column="t", detail=f"t = {t[i]!r} s")
    step = np.round(k).astype(np.int64)
    for start in skid_windows(drive, periods):
        a, b = math.ceil(start * fs - GRID_TOL), math.floor((start + drive.fall_time) * fs + GRID_TOL)
        inside = step[(step >= a) & (step <= b)]
        if inside.size == b - a + 1:
            return
    raise RecordFormatError(path, "the record spans at least one abrupt slope of its drive without a gap (where "
                            "the skid is)", line=2, column="t",
                            detail=f"abrupt slopes start at {', '.join(f'{s:.6g}' for s in skid_windows(drive, periods))} s")


def rate_needed(params, mode, drive, *, noise_std=3e-13, periods=4, tol=0.1, name="mu_c", probe=0.05):
    """Sample rate (Hz) a skid record of `drive` needs to fix `name` to `tol` (relative standard error).

    The record's information on ln(name) is sum_k s_k^2 / noise_std^2 over
    its samples, s = d position / d ln(name): for white noise it grows with
    the rate as fs * integral(s^2 dt), which a record at 1 GHz through
    `periods` windows measures on `params` (central differences of
    `probe`). At least 20 samples through the abrupt slope, to see the
    skid at all.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    drive : Sawtooth
    noise_std : float
        Noise per sample (m or rad), default 0.3 pm.
    periods : int
    tol : float
    name : str
        A Parameters field (default mu_c).
    probe : float

    Returns
    -------
    float
        Hz (inf when the record does not see `name`).
    """
    fs = 1e9
    drive = dataclasses.replace(drive, t0=0.0)
    t = record_times(drive, periods, fs)
    rec = SkidRecord(check_mode(mode), t, np.zeros_like(t), fs, 1.0, drive, float(params.N), int(periods))
    v = getattr(params, name)
    hi = rec.predict(dataclasses.replace(params, **{name: v * math.exp(probe)}))
    lo = rec.predict(dataclasses.replace(params, **{name: v * math.exp(-probe)}))
    integral = float(np.sum(((hi - lo) / (2 * probe)) ** 2)) / fs
    if integral <= 0:
        return math.inf
    return max((noise_std / tol) ** 2 / integral, 20.0 / drive.fall_time)
