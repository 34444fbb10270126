"""Logged responses of the microactuator: a CSV file with a JSON sidecar.

A record is two files side by side, ``NAME.csv`` and ``NAME.json``:

* ``NAME.csv``: one header line naming the columns, then one line per
  sample, comma separated. Columns: ``t`` (time), ``U`` (drive voltage) and
  one or more measured signals among :data:`SIGNALS` (``dx_C``, ``phi``,
  ``dz``, ``x``, ``theta``).
* ``NAME.json``: the sidecar, what the numbers mean::

    {"format": "stickskid-ctrl response record", "version": 1,
     "columns": {"t": "us", "U": "V", "dx_C": "nm", "dz": "nm"},
     "samples": 8000, "sample_rate": 5000000.0, "input_hold": "linear",
     "condition": {"kind": "free"},
     "excitation": {"kind": "multisine", ...},
     "sensor": {"noise_level": 0.01, ...},
     "starts_at_rest": true,                           # optional, the lab's knowledge
     "delay": {"dz": 4e-7},                            # optional, s
     "sensor_bandwidth": {"dz": 2e6},                  # optional, Hz
     "sensor_order": {"dz": 1},                        # optional, 1 or 2
     "truth": {...}}                                   # optional

  ``columns`` gives each column's unit (see :data:`UNITS`); ``samples`` the
  number of data lines; ``sample_rate`` (Hz) the uniform sampling the ``t``
  column must follow; ``condition`` the experiment (``{"kind": "free"}``,
  the actuator away from the spindle, or ``{"kind": "stick", "mode":
  "linear"}``, rolling on it without sliding); ``input_hold`` how U moves
  between samples (``"linear"``: the DAC interpolates, as the plant's
  :class:`~stickskid_ctrl.PiecewiseLinear` drive does; ``"zero"``: it holds);
  ``excitation`` and ``sensor`` are free-form descriptions kept with the
  data; ``starts_at_rest``, ``delay``, ``sensor_bandwidth`` and
  ``sensor_order``, what the lab knows (identification takes them as
  known); ``truth``, for synthetic data, the :class:`~stickskid_ctrl.Parameters`
  that made it.

In memory a :class:`ResponseRecord` holds every signal in SI units. A file
that breaks a rule raises :class:`RecordFormatError`, whose message names the
file, the line and/or column, and the rule.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> from stickskid_ctrl.ident.dataio import ResponseRecord, read_record, write_record
>>> t = np.arange(5) * 1e-7
>>> rec = ResponseRecord(t=t, U=np.array([0., 1, 1, 1, 1]), signals={"dz": 1e-9 * np.arange(5.0)},
...                      sample_rate=1e7, condition={"kind": "free"})
>>> path = pathlib.Path(tempfile.mkdtemp()) / "demo.csv"
>>> write_record(rec, path, units={"t": "us", "dz": "nm"})
>>> print(path.read_text().splitlines()[2])
0.1,1,1
>>> back = read_record(path)
>>> bool(np.allclose(back.signals["dz"], rec.signals["dz"], rtol=1e-9, atol=0))
True
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..model.params import Parameters
from .record import (_COLUMNS, _HOLDS, _LAB, CONDITIONS, SIGNALS, UNITS, ResponseRecord, allowed_signals,
                     check_condition, check_sample_rate)

# the record and its rules live in .record; these names stay importable from here
__all__ = ["CONDITIONS", "SIGNALS", "UNITS", "RecordFormatError", "ResponseRecord", "read_record", "write_record",
           "allowed_signals", "check_condition", "check_sample_rate"]

FORMAT = "stickskid-ctrl response record"
VERSION = 1

class RecordFormatError(ValueError):
    """A record file breaks a rule of the format.

    Attributes
    ----------
    file : str
        The offending file (the CSV or its JSON sidecar).
    line : int or None
        1-based line number in that file (the CSV header is line 1).
    column : str or None
        The column or sidecar key concerned.
    rule : str
        The rule broken.
    """

    def __init__(self, file, rule, *, line=None, column=None, detail=""):
        self.file = str(file)
        self.line = line
        self.column = column
        self.rule = rule
        where = self.file + (f":{line}" if line is not None else "")
        what = f" column `{column}`:" if column is not None else ""
        detail = f" {detail};" if detail else ""
        super().__init__(f"{where}:{what}{detail} rule: {rule}")


# ------------------------------------------------------------------ reading
def _sidecar_path(path):
    return Path(path).with_suffix(".json")


def read_sidecar(csv_path, what, fmt, version, required):
    """The JSON sidecar beside `csv_path`, checked for its format, version and required keys.

    Parameters
    ----------
    csv_path : Path
        The CSV file; the sidecar is the same name with suffix ``.json``
        (a byte-order mark is not part of the JSON).
    what : str
        What the CSV holds, for the message (``"record"``, ``"step-map"``).
    fmt : str
        The sidecar's ``"format"``.
    version : int
        The sidecar's ``"version"``.
    required : tuple of str
        The keys the sidecar must give, ``"columns"`` among them (checked
        to map each column name to a unit).

    Returns
    -------
    side : Path
        The sidecar.
    meta : dict
        Its content.

    Raises
    ------
    RecordFormatError
        For a missing sidecar, text that is not a JSON object, another
        format or version, or a required key missing.
    """
    side = _sidecar_path(csv_path)
    if not side.exists():
        raise RecordFormatError(side, f"every {what} CSV has a JSON sidecar beside it, {side.name}",
                                detail="file not found")
    try:
        meta = json.loads(side.read_text(encoding="utf-8-sig"))
    except json.JSONDecodeError as exc:
        raise RecordFormatError(side, "the sidecar must be valid JSON", line=exc.lineno, detail=exc.msg) from None
    if not isinstance(meta, dict):
        raise RecordFormatError(side, "the sidecar must be a JSON object", detail=f"found {type(meta).__name__}")
    if meta.get("format") != fmt:
        raise RecordFormatError(side, f"'format' must be {fmt!r}", column="format",
                                detail=f"found {meta.get('format')!r}")
    if meta.get("version") != version:
        raise RecordFormatError(side, f"'version' must be {version}", column="version",
                                detail=f"found {meta.get('version')!r}")
    for key in required:
        if key not in meta:
            raise RecordFormatError(side, f"the sidecar must give {key!r}", column=key, detail="missing")
    if not isinstance(meta["columns"], dict):
        raise RecordFormatError(side, "'columns' maps each column name to its unit", column="columns")
    return side, meta


def sidecar_truth(side, meta):
    """The sidecar's optional ``truth`` as :class:`~stickskid_ctrl.Parameters`, or None.

    Parameters
    ----------
    side : Path
        The sidecar (for the message).
    meta : dict
        Its content.

    Returns
    -------
    Parameters or None

    Raises
    ------
    RecordFormatError
        When ``truth`` does not hold valid Parameters fields.
    """
    if meta.get("truth") is None:
        return None
    try:
        return Parameters.from_dict(meta["truth"])
    except (TypeError, ValueError) as exc:
        raise RecordFormatError(side, "'truth' holds valid Parameters fields", column="truth", detail=str(exc)) from None


def _read_sidecar(csv_path):
    side, meta = read_sidecar(csv_path, "record", FORMAT, VERSION, ("columns", "samples", "sample_rate", "condition"))
    for name, unit in meta["columns"].items():
        if name not in _COLUMNS:
            raise RecordFormatError(side, f"column names are among {sorted(_COLUMNS)}", column=name,
                                    detail="unknown column")
        dim = _COLUMNS[name][0]
        if unit not in UNITS[dim]:
            raise RecordFormatError(side, f"a {dim} column's unit is one of {list(UNITS[dim])}", column=name,
                                    detail=f"unknown unit {unit!r}")
    fs = meta["sample_rate"]
    if isinstance(fs, bool) or not isinstance(fs, (int, float)) or not (fs > 0 and math.isfinite(fs)):
        raise RecordFormatError(side, "'sample_rate' is a positive number of Hz", column="sample_rate",
                                detail=f"found {fs!r}")
    n = meta["samples"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise RecordFormatError(side, "'samples' is the number of data lines, an integer >= 2", column="samples",
                                detail=f"found {n!r}")
    try:
        meta["condition"] = check_condition(meta["condition"])
    except ValueError:
        raise RecordFormatError(side, "'condition' is {\"kind\": \"free\"} or {\"kind\": \"stick\", \"mode\": "
                                "\"linear\"|\"angular\"}", column="condition",
                                detail=f"found {meta['condition']!r}") from None
    hold = meta.get("input_hold", "linear")
    if hold not in _HOLDS:
        raise RecordFormatError(side, f"'input_hold' is one of {_HOLDS}", column="input_hold",
                                detail=f"found {hold!r}")
    for key in ("excitation", "sensor"):
        if not isinstance(meta.get(key, {}), dict):
            raise RecordFormatError(side, f"{key!r} is a JSON object", column=key)
    if meta.get("starts_at_rest") not in (None, True, False):
        raise RecordFormatError(side, "'starts_at_rest' is true, false or null", column="starts_at_rest",
                                detail=f"found {meta['starts_at_rest']!r}")
    for key in _LAB:
        if not isinstance(meta.get(key, {}), dict):
            raise RecordFormatError(side, f"{key!r} maps signal names to numbers", column=key)
    return side, meta


def read_record(path) -> ResponseRecord:
    """Read a record: ``path`` (CSV) and its JSON sidecar ``path`` with suffix ``.json``.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    ResponseRecord
        Signals converted to SI units; ``units`` keeps the file's units.

    Raises
    ------
    RecordFormatError
        (a ValueError) naming the file, line and/or column and the rule, for:
        a missing sidecar or key, an unknown column or unit, a column missing
        from the CSV or the sidecar, a line with the wrong number of fields
        or fewer/more lines than ``samples``, a value that is not a finite
        number (NaN included), a time that repeats or goes back, sampling
        that departs from ``sample_rate``.
    OSError
        When the CSV cannot be read.
    """
    path = Path(path)
    side, meta = _read_sidecar(path)
    cols = meta["columns"]
    header, body = read_csv_lines(path)
    measured = _check_header(path, side, meta, header)
    data = parse_csv_body(path, header, body, meta["samples"], "samples")
    si = {name: data[:, j] * UNITS[_COLUMNS[name][0]][cols[name]] for j, name in enumerate(header)}
    t = si["t"]
    _check_times(path, side, meta, data[:, header.index("t")], t)
    truth = sidecar_truth(side, meta)
    lab = {key: meta.get(key, {}) for key in _LAB}
    try:
        return ResponseRecord(
            t=t, U=si["U"], signals={k: si[k] for k in measured}, sample_rate=float(meta["sample_rate"]),
            condition=meta["condition"], excitation=meta.get("excitation", {}), sensor=meta.get("sensor", {}),
            input_hold=meta.get("input_hold", "linear"), truth=truth, source=str(path), units=dict(cols),
            starts_at_rest=meta.get("starts_at_rest"), **lab,
        )
    except ValueError as exc:  # the lab fields: a value out of its domain or a signal not in the CSV
        raise RecordFormatError(side, "'delay', 'sensor_bandwidth', 'sensor_order' give a valid value per "
                                "measured signal", detail=str(exc)) from None


def _check_header(path, side, meta, header):
    """The measured signals of a record's CSV header, checked against the sidecar's columns and condition."""
    cols = meta["columns"]
    for name in header:
        if name not in cols:
            raise RecordFormatError(path, "every CSV column has a unit in the sidecar's 'columns'", line=1,
                                    column=name, detail=f"not in {side.name}")
    if len(set(header)) != len(header):
        raise RecordFormatError(path, "column names are unique", line=1, detail=f"header {header}")
    for name in cols:
        if name not in header:
            raise RecordFormatError(path, "every column the sidecar lists is in the CSV header", line=1,
                                    column=name, detail="missing column")
    for name in ("t", "U"):
        if name not in header:
            raise RecordFormatError(path, "a record has a time column `t` and a voltage column `U`", line=1,
                                    column=name, detail="missing column")
    measured = [h for h in header if h in SIGNALS]
    if not measured:
        raise RecordFormatError(path, f"a record has at least one measured signal among {list(SIGNALS)}", line=1)
    ok = allowed_signals(meta["condition"])
    for name in measured:
        if name not in ok:
            raise RecordFormatError(path, f"a {meta['condition']['kind']} experiment measures only {ok}", line=1,
                                    column=name)
    return measured


def _check_times(path, side, meta, t_file, t):
    """The time column (`t_file` in the file's unit, `t` in s): strictly increasing, uniform at the sample rate."""
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0])
        kind = "repeated" if dt[i] == 0 else "decreasing"
        raise RecordFormatError(path, "time is strictly increasing", line=i + 3, column="t",
                                detail=f"{kind} time {float(t_file[i + 1])!r} after {float(t_file[i])!r} on line "
                                       f"{i + 2}")
    ts = 1.0 / float(meta["sample_rate"])
    off = np.flatnonzero(np.abs(dt - ts) > 0.01 * ts)
    if off.size:
        i = int(off[0])
        raise RecordFormatError(path, "samples are uniform at the sidecar's 'sample_rate' (interval within 1 %)",
                                line=i + 3, column="t",
                                detail=f"interval {float(dt[i])!r} s where 1/sample_rate = {ts!r} s")
    wrong = check_sample_rate(t, float(meta["sample_rate"]))
    if wrong:
        raise RecordFormatError(side, "the sidecar's 'sample_rate' is the t column's", column="sample_rate",
                                detail=wrong)


# ------------------------------------------------------------------ writing
def write_record(record, path, *, units=None, digits=8):
    """Write `record` as ``path`` (CSV) and its JSON sidecar (same name, ``.json``).

    Parameters
    ----------
    record : ResponseRecord
    path : str or Path
        The CSV file to write; the sidecar goes beside it.
    units : dict, optional
        Unit per column (see :data:`UNITS`), e.g. ``{"t": "us", "dz": "nm"}``;
        columns not named use ``record.units`` or SI.
    digits : int
        Significant digits written (1..17; 17 is lossless for float64); the
        t column gets more when its interval needs them (a record that
        starts late), up to 17.

    Raises
    ------
    TypeError
        When `record` is not a ResponseRecord.
    ValueError
        For an unknown unit or a bad `digits`.
    """
    if not isinstance(record, ResponseRecord):
        raise TypeError(f"`record` must be a ResponseRecord, got {type(record).__name__}")
    if isinstance(digits, bool) or not isinstance(digits, int) or not 1 <= digits <= 17:
        raise ValueError(f"`digits` = {digits!r} breaks the rule: must be an integer in 1..17")
    chosen = {**record.units, **(units or {})}
    header = ["t", "U", *record.signal_names]
    cols = {}
    for name in header:
        dim, si_unit, _ = _COLUMNS[name]
        unit = chosen.get(name, si_unit)
        if unit not in UNITS[dim]:
            raise ValueError(f"`units[{name!r}]` = {unit!r} breaks the rule: a {dim} unit is one of {list(UNITS[dim])}")
        cols[name] = unit
    arrays = {"t": record.t, "U": record.U, **record.signals}
    data = np.column_stack([arrays[h] / UNITS[_COLUMNS[h][0]][cols[h]] for h in header])
    path = Path(path)
    # t gets the digits that resolve its interval to 1e-4 of itself where t is largest (a record starting
    # at 100 s, sampled at 5 MHz, needs 13), so that the reader finds the times and the rate written
    span = float(np.max(np.abs(data[:, 0])))
    step = float(np.min(np.diff(data[:, 0])))
    t_digits = min(17, max(digits, math.ceil(math.log10(max(span / step, 1.0))) + 4))
    fmts = [f"%.{t_digits}g"] + [f"%.{digits}g"] * (len(header) - 1)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(header) + "\n")
        fh.writelines(",".join(f % v for f, v in zip(fmts, row)) + "\n" for row in data)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "columns": cols,
        "samples": int(record.t.size),
        "sample_rate": record.sample_rate,
        "input_hold": record.input_hold,
        "condition": record.condition,
        "excitation": record.excitation,
        "sensor": record.sensor,
    }
    if record.starts_at_rest is not None:
        meta["starts_at_rest"] = record.starts_at_rest
    meta.update({key: getattr(record, key) for key in _LAB if getattr(record, key)})
    if record.truth is not None:
        meta["truth"] = record.truth.to_dict()
    _sidecar_path(path).write_text(json.dumps(meta, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def read_csv_lines(path):
    """The header (stripped names) and the data lines of a CSV file, trailing blank lines dropped.

    Parameters
    ----------
    path : Path
        The CSV file; a byte-order mark is not part of the header.

    Returns
    -------
    header : list of str
    body : list of str

    Raises
    ------
    RecordFormatError
        For an empty file.
    """
    with open(path, encoding="utf-8-sig", newline="") as fh:
        lines = fh.read().splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise RecordFormatError(path, "the first line is a header naming the columns", line=1, detail="empty file")
    return [h.strip() for h in lines[0].split(",")], lines[1:]


def parse_csv_body(path, header, body, n, key):
    """The data lines as an (n, len(header)) array of finite numbers, in the file's units.

    Parameters
    ----------
    path : Path
        The CSV file (for the messages).
    header : list of str
        Column names.
    body : list of str
        The data lines.
    n : int
        Number of data lines the sidecar announces.
    key : str
        The sidecar key that announces it (for the message).

    Returns
    -------
    numpy.ndarray

    Raises
    ------
    RecordFormatError
        Naming the line and column, for a count of lines other than `n`, a
        line with the wrong number of fields, or a value that is not a
        finite number (NaN included).
    """
    if len(body) != n:
        raise RecordFormatError(path, f"the CSV has as many data lines as the sidecar's {key!r} ({n})",
                                line=len(body) + 1, detail=f"found {len(body)} data lines")
    ncol = len(header)
    data = np.empty((n, ncol))
    for i, text in enumerate(body):
        fields_ = text.split(",")
        if len(fields_) != ncol:
            raise RecordFormatError(path, f"every line has as many fields as the header ({ncol})", line=i + 2,
                                    detail=f"found {len(fields_)} fields")
        for j, s in enumerate(fields_):
            try:
                v = float(s)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise RecordFormatError(path, "every value is a finite number", line=i + 2, column=header[j],
                                        detail=f"value {s.strip()!r}")
            data[i, j] = v
    return data
