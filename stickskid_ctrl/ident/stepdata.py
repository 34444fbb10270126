"""Measured step maps: a CSV table of steady steps with a JSON sidecar, read and checked.

The format (``identification/README.md``) is the one
:meth:`stickskid_ctrl.StepMap.to_csv` writes: one row per point,
``amplitude`` (V), ``frequency`` (Hz), ``load`` (N), ``direction`` (+1 / -1),
``step`` (the mean step per period after the first periods from rest) and
``stderr`` (its standard error), optionally ``std``, ``periods`` (steps
averaged), ``skids`` (per period) and ``reliable`` (0 / 1). The sidecar gives
the mode, each column's unit, the number of rows, the drive's fall time and
lull, the periods skipped from rest and, optionally, each curve's measured
threshold and the truth of synthetic data.

:func:`read_step_data` refuses a file that breaks a rule with a
:class:`~stickskid_ctrl.RecordFormatError` naming the file, the line (the
header is line 1) and the rule.

Examples
--------
>>> import tempfile, pathlib
>>> from stickskid_ctrl import Parameters, step_map, StepData, read_step_data
>>> m = step_map(Parameters.dynamic(), "linear", [10.0, 20.0, 40.0], workers=1, progress=False)
>>> data = StepData.from_map(m, noise=0.02, seed=1)      # 2 % noise on each period's step
>>> path = pathlib.Path(tempfile.mkdtemp()) / "steps.csv"
>>> data.write(path)
>>> back = read_step_data(path)
>>> back.mode, back.amplitude.size, [c[:3] for c in back.curve_keys()]
('linear', 6, [(9800.0, 0.02, 1), (9800.0, 0.02, -1)])
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.step_map import STEP_MAP_FORMAT, STEP_MAP_VERSION, STEP_UNITS, TABLE_COLUMNS, write_step_table
from ..model.params import MODES, Parameters
from ..sim.drive import Sawtooth
from .dataio import RecordFormatError, parse_csv_body, read_csv_lines, read_sidecar, sidecar_truth
from .skid_record import SkidRecord, read_skid_record

__all__ = ["StepData", "read_step_data"]

REQUIRED = ("amplitude", "frequency", "load", "direction", "step", "stderr")
_STEP_COLUMNS = ("step", "stderr", "std")
_FIXED = {"amplitude": "V", "frequency": "Hz", "load": "N", "direction": "-", "periods": "-", "skids": "-",
          "reliable": "-"}


@dataclass(frozen=True)
class StepData:
    """A measured (or synthetic) step map: one row per point, SI units.

    Attributes
    ----------
    mode : str
    amplitude, frequency, load : ndarray, shape (n,)
        Drive amplitude (V), frequency (Hz) and radial load N (N) of each row.
    direction : ndarray of int, shape (n,)
    step, stderr : ndarray, shape (n,)
        Mean step per period (m or rad, signed) and its standard error.
    periods : ndarray of int, shape (n,)
        Periods averaged in `step` (after `skip` from rest).
    steps_reliably : ndarray of bool, shape (n,)
        The ``reliable`` column, or where absent: the step is in the row's
        direction and more than three standard errors from zero.
    drive : Sawtooth
        Fall time and lull of the drive (amplitude, frequency, direction are the rows').
    skip : int
        Periods from rest before the averaged ones.
    thresholds : list of dict
        Measured thresholds (frequency, load, direction, amplitude V, resolution V), may be empty.
    truth : Parameters or None
        For synthetic data.
    source : str or None
        The CSV read.
    meta : dict
        The rest of the sidecar (instrument and noise descriptions).
    skid_record : SkidRecord or None
        A high-rate position record around the skids of one row's drive
        (the sidecar's ``skid_record``), the data that see the sliding friction.
    """

    mode: str
    amplitude: np.ndarray
    frequency: np.ndarray
    load: np.ndarray
    direction: np.ndarray
    step: np.ndarray
    stderr: np.ndarray
    periods: np.ndarray
    steps_reliably: np.ndarray
    drive: Sawtooth = field(default_factory=Sawtooth)
    skip: int = 1
    thresholds: list = field(default_factory=list)
    truth: Parameters | None = None
    source: str | None = None
    meta: dict = field(default_factory=dict)
    skid_record: SkidRecord | None = None

    @classmethod
    def from_map(cls, step_map, *, noise=0.0, seed=None):
        """Measure a :class:`~stickskid_ctrl.StepMap` with a relative noise on every period's step.

        Each period's step s is read as ``s (1 + noise e)``, e standard
        normal (seeded), then averaged after the skipped periods as a
        measurement would be: ``stderr`` is the sample standard deviation
        over the square root of the periods averaged.
        """
        if not (isinstance(noise, (int, float)) and not isinstance(noise, bool) and 0 <= noise < 1):
            raise ValueError(f"`noise` = {noise!r} breaks the rule: must be in [0, 1)")
        rng = np.random.default_rng(seed)
        kept = step_map.steps[..., step_map.skip:]
        noisy = kept * (1.0 + noise * rng.standard_normal(kept.shape))
        n = kept.shape[-1]
        t = step_map.table()
        return cls(mode=step_map.mode, amplitude=t["amplitude"], frequency=t["frequency"], load=t["load"],
                   direction=t["direction"].astype(int), step=noisy.mean(axis=-1).ravel(),
                   stderr=(noisy.std(axis=-1, ddof=1) / math.sqrt(n)).ravel(), periods=np.full(t["step"].size, n),
                   steps_reliably=step_map.reliable.ravel().copy(), drive=step_map.drive, skip=step_map.skip,
                   thresholds=step_map.threshold_rows(), meta={"noise": {"relative_per_step": noise, "seed": seed}})

    def table(self) -> dict:
        """The rows as a dict of column name -> array (SI units)."""
        return {"amplitude": self.amplitude, "frequency": self.frequency, "load": self.load,
                "direction": self.direction, "step": self.step, "stderr": self.stderr, "periods": self.periods,
                "reliable": self.steps_reliably.astype(int)}

    def curve_keys(self):
        """The curves in row order: a list of (frequency, load, direction, row indices)."""
        keys = {}
        for r, key in enumerate(zip(self.frequency.tolist(), self.load.tolist(), self.direction.tolist())):
            keys.setdefault(key, []).append(r)
        return [(f, n, int(d), np.array(rows)) for (f, n, d), rows in keys.items()]

    def write(self, path, *, unit=None, digits=8, truth=None):
        """Write as ``path`` (CSV) and its JSON sidecar; `truth` (Parameters) goes into the sidecar.

        A skid record goes beside it as ``NAME_skids.csv``, named in the sidecar.
        """
        truth = truth if truth is not None else self.truth
        extra = dict(self.meta)
        if self.skid_record is not None:
            path = Path(path)
            extra["skid_record"] = self.skid_record.write(path.with_name(f"{path.stem}_skids.csv"))
        write_step_table(path, self.mode, self.table(), drive=self.drive, skip=self.skip, thresholds=self.thresholds,
                         unit=unit, digits=digits, truth=truth, extra=extra)

    def has_stepping_row(self, amplitude, frequency, load, direction):
        """Whether the table has the row (amplitude V, frequency Hz, load N, direction) and it steps."""
        same = (np.isclose(self.amplitude, amplitude, rtol=1e-9, atol=0) & np.isclose(self.frequency, frequency,
                rtol=1e-9, atol=0) & np.isclose(self.load, load, rtol=1e-9, atol=0) & (self.direction == direction))
        return bool(np.any(same & self.steps_reliably))


# ----------------------------------------------------------------- reading
def _sidecar(path):
    side, meta = read_sidecar(path, "step-map", STEP_MAP_FORMAT, STEP_MAP_VERSION, ("mode", "columns", "rows"))
    mode = meta["mode"]
    if mode not in MODES:
        raise RecordFormatError(side, f"'mode' is one of {MODES}", column="mode", detail=f"found {mode!r}")
    cols = meta["columns"]
    for name, unit in cols.items():
        if name not in TABLE_COLUMNS:
            raise RecordFormatError(side, f"column names are among {list(TABLE_COLUMNS)}", column=name,
                                    detail="unknown column")
        allowed = list(STEP_UNITS[mode]) if name in _STEP_COLUMNS else [_FIXED[name]]
        if unit not in allowed:
            raise RecordFormatError(side, f"the unit of `{name}` in {mode} mode is one of {allowed}", column=name,
                                    detail=f"unknown unit {unit!r}")
    for name in REQUIRED:
        if name not in cols:
            raise RecordFormatError(side, f"a step map has the columns {list(REQUIRED)}", column=name,
                                    detail="missing")
    n = meta["rows"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise RecordFormatError(side, "'rows' is the number of data lines, an integer >= 1", column="rows",
                                detail=f"found {n!r}")
    return side, meta


def _drive(side, meta):
    d = meta.get("drive", {"kind": "sawtooth"})
    try:
        if not isinstance(d, dict) or d.get("kind", "sawtooth") != "sawtooth":
            raise ValueError("not a sawtooth")
        return Sawtooth(fall_time=d.get("fall_time", 2e-6), lull=d.get("lull", 2e-6))
    except (TypeError, ValueError) as exc:
        raise RecordFormatError(side, "'drive' is {\"kind\": \"sawtooth\", \"fall_time\": s, \"lull\": s}",
                                column="drive", detail=str(exc)) from None


def _parse(path, side, meta):
    """The CSV's numbers by column (file units), checked field by field."""
    header, body = read_csv_lines(path)
    if sorted(header) != sorted(meta["columns"]) or len(set(header)) != len(header):
        raise RecordFormatError(path, f"the header names the sidecar's columns once each ({side.name})", line=1,
                                detail=f"header {header}, sidecar {list(meta['columns'])}")
    data = parse_csv_body(path, header, body, meta["rows"], "rows")
    return {h: data[:, j] for j, h in enumerate(header)}


def _check_rows(path, c):
    """Row rules: ranges, signs, amplitudes increasing along each curve."""
    rules = (("amplitude", lambda v: v >= 0, "an amplitude is >= 0 V"),
             ("frequency", lambda v: v > 0, "a frequency is > 0 Hz"),
             ("load", lambda v: v > 0, "a load is > 0 N"),
             ("direction", lambda v: v in (1, -1), "a direction is +1 or -1"),
             ("stderr", lambda v: v >= 0, "a standard error is >= 0"),
             ("periods", lambda v: v >= 1 and v == int(v), "periods is a whole number >= 1"),
             ("reliable", lambda v: v in (0, 1), "reliable is 0 or 1"))
    for name, ok, rule in rules:
        if name in c:
            bad = [i for i, v in enumerate(c[name]) if not ok(v)]
            if bad:
                raise RecordFormatError(path, rule, line=bad[0] + 2, column=name, detail=f"value {c[name][bad[0]]!r}")
    last = {}
    for i, key in enumerate(zip(c["frequency"], c["load"], c["direction"])):
        if key in last and not c["amplitude"][i] > c["amplitude"][last[key]]:
            raise RecordFormatError(path, "amplitudes increase along each curve (frequency, load, direction)",
                                    line=i + 2, column="amplitude",
                                    detail=f"{c['amplitude'][i]!r} V after {c['amplitude'][last[key]]!r} V on line "
                                           f"{last[key] + 2}")
        last[key] = i


def read_step_data(path) -> StepData:
    """Read a step map: ``path`` (CSV) and its JSON sidecar (same name, ``.json``).

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    StepData
        Steps converted to SI units.

    Raises
    ------
    RecordFormatError
        (a ValueError) naming the file, the line and/or column and the
        rule, for: a missing sidecar or key, an unknown column or unit, a
        header or a number of rows that disagrees with the sidecar, a value
        that is not a finite number (NaN included), an amplitude < 0, a
        direction other than +-1, amplitudes that do not increase along a
        curve, a curve with no step at all, a stepping row whose step is
        against its direction, or a sidecar threshold that disagrees with
        the table (a curve it does not have, or a row well below the
        threshold that steps).
    OSError
        When the CSV cannot be read.
    """
    path = Path(path)
    side, meta = _sidecar(path)
    c = _parse(path, side, meta)
    _check_rows(path, c)
    mode = meta["mode"]
    factor = {k: STEP_UNITS[mode][meta["columns"][k]] for k in _STEP_COLUMNS if k in c}
    step, stderr = c["step"] * factor["step"], c["stderr"] * factor["stderr"]
    direction = c["direction"].astype(int)
    if "reliable" in c:
        steps = c["reliable"] == 1
    else:
        steps = (np.sign(step) == direction) & (np.abs(step) > 3 * stderr)
    wrong = np.flatnonzero(steps & (np.sign(step) != direction))
    if wrong.size:
        i = int(wrong[0])
        raise RecordFormatError(path, "a row that steps moves in its direction (the step's sign is the direction's)",
                                line=i + 2, column="step", detail=f"step {c['step'][i]!r} with direction {direction[i]}")
    periods = c["periods"].astype(int) if "periods" in c else np.full(step.size, 1)
    truth = sidecar_truth(side, meta)
    skip = meta.get("skip", 1)
    if isinstance(skip, bool) or not isinstance(skip, int) or skip < 0:
        raise RecordFormatError(side, "'skip' is a whole number >= 0", column="skip", detail=f"found {skip!r}")
    data = StepData(mode=mode, amplitude=c["amplitude"], frequency=c["frequency"], load=c["load"],
                    direction=direction, step=step, stderr=stderr, periods=periods, steps_reliably=steps,
                    drive=_drive(side, meta), skip=skip, thresholds=list(meta.get("thresholds") or []), truth=truth,
                    source=str(path),
                    meta={k: v for k, v in meta.items() if k not in ("format", "version", "mode", "columns", "rows",
                                                                    "drive", "skip", "thresholds", "truth",
                                                                    "skid_record")})
    for f, n, d, rows in data.curve_keys():
        if not steps[rows].any():
            raise RecordFormatError(path, "every curve has at least one row that steps", line=int(rows[0]) + 2,
                                    detail=f"the curve {f:g} Hz, {n:g} N, direction {d:+d} (lines {rows[0] + 2}.."
                                           f"{rows[-1] + 2}) never steps")
    _check_thresholds(path, side, data)
    if meta.get("skid_record") is not None:
        rec = read_skid_record(side, meta["skid_record"], mode, data.drive, data.has_stepping_row)
        data = dataclasses.replace(data, skid_record=rec)
    return data


def _check_thresholds(path, side, data):
    curves = {(f, n, d): rows for f, n, d, rows in data.curve_keys()}
    for k, th in enumerate(data.thresholds):
        try:
            key = (float(th["frequency"]), float(th["load"]), int(th["direction"]))
            amp = th.get("amplitude")
            res = float(th.get("resolution", 0.0))
        except (KeyError, TypeError, ValueError):
            raise RecordFormatError(side, "each threshold gives frequency, load, direction, amplitude (V or null)",
                                    column=f"thresholds[{k}]", detail=f"found {th!r}") from None
        if key not in curves:
            raise RecordFormatError(side, "each threshold is of a curve in the table", column=f"thresholds[{k}]",
                                    detail=f"no rows at {key[0]:g} Hz, {key[1]:g} N, direction {key[2]:+d} in "
                                           f"{Path(path).name}")
        if amp is None:
            continue
        rows = curves[key]
        below = rows[(data.amplitude[rows] < float(amp) - res) & data.steps_reliably[rows]]
        if below.size:
            i = int(below[0])
            raise RecordFormatError(path, f"no row steps below its curve's threshold in {side.name}", line=i + 2,
                                    column="amplitude", detail=f"{data.amplitude[i]!r} V steps, threshold {amp!r} V")
