"""Step maps: the steady step of the sawtooth over amplitude, frequency, load and direction.

What a data sheet of a stick-slip device shows: the step against the drive
amplitude, one curve per frequency and load, forward and backward, with the
threshold amplitude below which it does not step. :func:`step_map` measures
every point on the hybrid plant with the package's one notion of a reliable
step (:func:`~stickskid_ctrl.analysis.steps.measure_steps`) and locates each
curve's threshold by bisection, on the campaign runner
(:func:`stickskid_ctrl.campaign.run_campaign`: every core by default, Dask
on request).

The table format written by :meth:`StepMap.to_csv` (a CSV and a JSON
sidecar) is described in ``identification/README.md``;
:func:`stickskid_ctrl.read_step_data` reads it back, as measured data.

Examples
--------
>>> from stickskid_ctrl import Parameters, step_map
>>> m = step_map(Parameters.dynamic(), "linear", [10.0, 20.0, 40.0], directions=(1,), workers=1,
...              progress=False)
>>> [f"{s * 1e9:.1f}" for s in m.mean[0, 0, 0, 1:]]      # nm per period
['5.0', '10.0']
>>> m.reliable[0, 0, 0].tolist()
[False, True, True]
>>> bool(10.0 < m.threshold[0, 0, 0] < 15.0)             # V
True
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validate import check_real
from ..campaign import run_campaign
from ..model.params import Parameters, check_mode, check_params
from ..sim.drive import Sawtooth
from .steps import measure_steps

__all__ = ["StepMap", "step_map", "step_points", "write_step_table", "STEP_MAP_FORMAT", "STEP_UNITS"]

#: ``format`` of a step-map sidecar (identification/README.md).
STEP_MAP_FORMAT = "stickskid-ctrl step map"
STEP_MAP_VERSION = 1
#: Units accepted for the step columns, per mode: unit -> factor to SI (m or rad).
STEP_UNITS = {
    "linear": {"m": 1.0, "um": 1e-6, "µm": 1e-6, "nm": 1e-9, "pm": 1e-12},
    "angular": {"rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "µrad": 1e-6, "nrad": 1e-9},
}
#: The table's columns, in order, with their units (the step columns' unit per mode).
TABLE_COLUMNS = ("amplitude", "frequency", "load", "direction", "step", "stderr", "std", "periods", "skids",
                 "reliable")
FIXED_UNITS = {"amplitude": "V", "frequency": "Hz", "load": "N", "direction": "-", "periods": "-", "skids": "-",
               "reliable": "-"}


# ------------------------------------------------------------------ tasks
def _measure(item):
    params, mode, drive, periods, skip = item
    if drive is None:  # zero amplitude: nothing moves
        return np.zeros(periods), np.zeros(periods, dtype=int), False, "zero amplitude"
    m = measure_steps(params, mode, drive, periods, skip=skip)
    return np.asarray(m.all_steps, dtype=float), np.asarray(m.skids, dtype=int), bool(m.reliable), str(m.reason)


def _point_task(item, rng):
    """One point of the map: the steps of `periods` periods from rest (campaign task)."""
    steps, skids, reliable, reason = _measure(item)
    row = {f"step_{k}": float(s) for k, s in enumerate(steps)}
    row.update({f"skids_{k}": int(s) for k, s in enumerate(skids)})
    row.update(reliable=reliable, reason=reason)
    return row


def _threshold_task(item, rng):
    """Bisect one curve's threshold between an amplitude that does not step and one that does (campaign task).

    item = (params, mode, drive, periods, skip, lo, hi, resolution); `drive`
    has the curve's frequency and direction. Returns the final bracket; its
    top is the smallest amplitude found to step reliably.
    """
    params, mode, drive, periods, skip, lo, hi, resolution = item
    runs = 0
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        runs += 1
        if _measure((params, mode, dataclasses.replace(drive, amplitude=mid), periods, skip))[2]:
            hi = mid
        else:
            lo = mid
    return {"lo": float(lo), "hi": float(hi), "runs": runs}


# ----------------------------------------------------------------- result
@dataclass(frozen=True)
class StepMap:
    """Steady steps over amplitude x frequency x load x direction, and each curve's threshold.

    Arrays of points have the shape ``(n_frequency, n_load, n_direction,
    n_amplitude)``; arrays of curves drop the last axis. Steps are in m per
    period (linear mode) or rad per period (angular), signed (a backward
    step is negative).

    Attributes
    ----------
    mode : str
    amplitude : ndarray, shape (n_amplitude,)
        Sawtooth amplitudes (V), increasing.
    frequency : ndarray, shape (n_frequency,)
        Drive frequencies (Hz).
    load : ndarray, shape (n_load,)
        Radial loads N (N).
    direction : ndarray of int, shape (n_direction,)
        +1 forward, -1 backward.
    steps : ndarray, shape (..., n_amplitude, periods)
        Every period's step from rest (m or rad).
    skids : ndarray of int, shape (..., n_amplitude, periods)
        Stick -> skid events in each period.
    mean, std : ndarray, shape (..., n_amplitude)
        Mean and standard deviation (ddof 1) of the steps after the first
        `skip` periods: the steady step and its spread.
    reliable : ndarray of bool, shape (..., n_amplitude)
        Whether the point steps reliably (the package's one definition,
        :func:`~stickskid_ctrl.analysis.steps.measure_steps`).
    reason : ndarray of str, shape (..., n_amplitude)
        Why not, empty where reliable.
    threshold : ndarray, shape (n_frequency, n_load, n_direction)
        Smallest amplitude (V) found to step reliably: bracketed by the
        grid (its first reliable amplitude and the one below it, or 0 V)
        and bisected on the hybrid plant to `resolution`; NaN for a curve
        with no reliable point.
    threshold_bracket : ndarray, shape (n_frequency, n_load, n_direction, 2)
        The final bracket (V): no reliable step at the lower end.
    params : Parameters
        The plant (its N is replaced by each load).
    drive : Sawtooth
        The template drive: its fall time and lull; amplitude, frequency
        and direction are the map's.
    periods, skip : int
    resolution : float
        Width of the threshold brackets (V).
    """

    mode: str
    amplitude: np.ndarray
    frequency: np.ndarray
    load: np.ndarray
    direction: np.ndarray
    steps: np.ndarray
    skids: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    reliable: np.ndarray
    reason: np.ndarray
    threshold: np.ndarray
    threshold_bracket: np.ndarray
    params: Parameters
    drive: Sawtooth
    periods: int
    skip: int
    resolution: float

    @property
    def unit(self) -> str:
        """SI unit of the steps: "m" or "rad"."""
        return "m" if self.mode == "linear" else "rad"

    @property
    def stderr(self) -> np.ndarray:
        """Standard error of each mean step: std / sqrt(periods - skip) (m or rad)."""
        return self.std / math.sqrt(max(self.periods - self.skip, 1))

    def curves(self):
        """Iterate over the curves: ``(i_frequency, i_load, i_direction)`` index tuples."""
        return np.ndindex(self.frequency.size, self.load.size, self.direction.size)

    def table(self) -> dict:
        """One row per point, in curve order then amplitude: a dict of column name -> 1-D array (SI units)."""
        shape = self.mean.shape
        grids = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), np.arange(shape[2]), np.arange(shape[3]),
                            indexing="ij")
        fi, li, di, ai = (g.ravel() for g in grids)
        kept = self.skids[..., self.skip:]
        return {
            "amplitude": self.amplitude[ai], "frequency": self.frequency[fi], "load": self.load[li],
            "direction": self.direction[di], "step": self.mean.ravel(), "stderr": self.stderr.ravel(),
            "std": self.std.ravel(), "periods": np.full(ai.size, self.periods - self.skip),
            "skids": kept.reshape(ai.size, -1).mean(axis=1), "reliable": self.reliable.ravel().astype(int),
        }

    def to_pandas(self):
        """The table as a pandas DataFrame (SI units; needs pandas: ``pip install 'stickskid-ctrl[pandas]'``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("StepMap.to_pandas needs pandas: pip install 'stickskid-ctrl[pandas]'") from None
        df = pd.DataFrame(self.table())
        df["reliable"] = df["reliable"].astype(bool)
        df["reason"] = self.reason.ravel()
        return df

    def to_csv(self, path, *, unit=None, digits=8, truth=None, extra=None):
        """Write the table as ``path`` (CSV) and its JSON sidecar (identification/README.md).

        Parameters
        ----------
        path : str or Path
            The CSV file; the sidecar goes beside it with the suffix ``.json``.
        unit : str, optional
            Unit of the step columns (see :data:`STEP_UNITS`); default nm
            (linear) or urad (angular).
        digits : int
            Significant digits written (1..17).
        truth : Parameters, optional
            Stored in the sidecar as the truth of synthetic data.
        extra : dict, optional
            More sidecar keys (descriptions of the instrument, the noise).
        """
        write_step_table(path, self.mode, self.table(), drive=self.drive, skip=self.skip,
                         thresholds=self.threshold_rows(), unit=unit, digits=digits, truth=truth, extra=extra)

    def threshold_rows(self) -> list:
        """Each curve's threshold as a dict (frequency, load, direction, amplitude, resolution), for the sidecar."""
        rows = []
        for i, j, k in self.curves():
            th = float(self.threshold[i, j, k])
            rows.append({"frequency": float(self.frequency[i]), "load": float(self.load[j]),
                         "direction": int(self.direction[k]), "amplitude": None if math.isnan(th) else th,
                         "resolution": self.resolution})
        return rows

    def plot(self, ax=None, *, over=None):
        """The data-sheet figure: step against amplitude, one line per frequency and load, threshold marked.

        Forward steps are positive and backward ones negative on one axis;
        points that do not step reliably are drawn hollow (and not joined);
        each curve's threshold is a tick on the amplitude axis.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Draw into it; default a new figure.
        over : StepMap or StepData, optional
            Measured (or other) steps to lay under this map, as points with
            their standard errors.

        Returns
        -------
        matplotlib Figure
        """
        import matplotlib.pyplot as plt

        if ax is None:
            fig, ax = plt.subplots(figsize=(7, 4.5))
        else:
            fig = ax.figure
        scale, unit = (1e9, "nm") if self.mode == "linear" else (1e6, "urad")
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for n, (i, j) in enumerate(np.ndindex(self.frequency.size, self.load.size)):
            c = colours[n % len(colours)]
            label = f"{self.frequency[i]:g} Hz, N = {self.load[j]:g} N"
            for k in range(self.direction.size):
                y = self.mean[i, j, k] * scale
                ok = self.reliable[i, j, k]
                ax.plot(self.amplitude, np.where(ok, y, np.nan), "-", color=c, lw=1.2,
                        label=label if k == 0 else None)
                ax.plot(self.amplitude[ok], y[ok], "o", color=c, ms=3)
                ax.plot(self.amplitude[~ok], y[~ok], "o", mfc="none", color=c, ms=3)
                th = self.threshold[i, j, k]
                if np.isfinite(th):
                    ax.plot([th, th], [-0.04, 0.04], color=c, lw=2, transform=ax.get_xaxis_transform())
        if over is not None:
            t = over.table() if hasattr(over, "table") else over
            ax.errorbar(t["amplitude"], np.asarray(t["step"]) * scale, yerr=1.96 * np.asarray(t["stderr"]) * scale,
                        fmt="x", color="k", ms=4, lw=0.8, label="measured (95 %)")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel("amplitude (V)")
        ax.set_ylabel(f"step per period ({unit}); backward < 0")
        ax.set_title(f"{self.mode} mode: steady step (thresholds ticked on the amplitude axis)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        return fig


# ------------------------------------------------------------ table file
def write_step_table(path, mode, table, *, drive, skip, thresholds=(), unit=None, digits=8, truth=None,
                     extra=None):
    """Write a step table (dict of column -> array, SI) as CSV + JSON sidecar; the one writer of the format."""
    mode = check_mode(mode)
    unit = unit or ("nm" if mode == "linear" else "urad")
    if unit not in STEP_UNITS[mode]:
        raise ValueError(f"`unit` = {unit!r} breaks the rule: a {mode} step unit is one of {list(STEP_UNITS[mode])}")
    if isinstance(digits, bool) or not isinstance(digits, int) or not 1 <= digits <= 17:
        raise ValueError(f"`digits` = {digits!r} breaks the rule: must be an integer in 1..17")
    names = [c for c in TABLE_COLUMNS if c in table]
    factor = STEP_UNITS[mode][unit]
    units = {c: FIXED_UNITS.get(c, unit) for c in names}
    cols = []
    for c in names:
        v = np.asarray(table[c], dtype=float)
        cols.append(v / factor if units[c] == unit else v)
    path = Path(path)
    fmt = f"%.{digits}g"
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(names) + "\n")
        for row in zip(*cols):
            fh.write(",".join(_fmt(c, v, fmt) for c, v in zip(names, row)) + "\n")
    meta = {
        "format": STEP_MAP_FORMAT, "version": STEP_MAP_VERSION, "mode": mode, "columns": units,
        "rows": int(len(cols[0])),
        "drive": {"kind": "sawtooth", "fall_time": drive.fall_time, "lull": drive.lull},
        "skip": int(skip), "thresholds": list(thresholds),
    }
    meta.update(extra or {})
    if truth is not None:
        meta["truth"] = truth.to_dict()
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def _fmt(column, value, fmt):
    if column in ("direction", "periods", "reliable"):
        return str(int(value))
    return fmt % value


# ----------------------------------------------------------------- sweep
def _check_grid(name, values, unit, positive):
    try:
        v = np.atleast_1d(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        raise TypeError(f"`{name}` must be a sequence of numbers ({unit}), got {values!r}") from None
    rule = "positive" if positive else "non-negative"
    if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)) or not np.all(v > 0 if positive else v >= 0):
        raise ValueError(f"`{name}` = {values!r} {unit} breaks the rule: a non-empty 1-D sequence of finite, "
                         f"{rule} values")
    if np.unique(v).size != v.size:
        raise ValueError(f"`{name}` = {values!r} {unit} breaks the rule: no value twice")
    return v


def step_points(plants, mode, drives, periods=6, skip=1, *, workers=None, scheduler=None, progress=False):
    """Measure a list of points on the campaign runner: the per-period steps of each (plant, drive).

    Parameters
    ----------
    plants : sequence of Parameters
        One per point.
    mode : {"linear", "angular"}
    drives : sequence of Sawtooth or None
        One per point; None for a zero amplitude (no step, not simulated).
    periods, skip : int
        Passed to :func:`~stickskid_ctrl.analysis.steps.measure_steps`.
    workers, scheduler, progress
        Passed to :func:`stickskid_ctrl.campaign.run_campaign`.

    Returns
    -------
    steps : ndarray, shape (n, periods)
        Every period's step (m or rad), the first `skip` included.
    skids : ndarray of int, shape (n, periods)
    reliable : ndarray of bool, shape (n,)
    reason : ndarray of str (object), shape (n,)
    """
    items = [(p, mode, d, int(periods), int(skip)) for p, d in zip(plants, drives)]
    rows = run_campaign(_point_task, items, workers=workers, scheduler=scheduler, progress=progress)
    steps = np.array([[r[f"step_{k}"] for k in range(periods)] for r in rows], dtype=float).reshape(-1, periods)
    skids = np.array([[r[f"skids_{k}"] for k in range(periods)] for r in rows], dtype=int).reshape(-1, periods)
    reliable = np.array([bool(r["reliable"]) for r in rows], dtype=bool)
    reason = np.array([r["reason"] or "" for r in rows], dtype=object)
    return steps, skids, reliable, reason


def step_map(params, mode, amplitudes, frequencies=(9800.0,), loads=None, directions=(1, -1), *, periods=6,
             skip=1, drive=None, resolution=0.25, workers=None, scheduler=None, progress=True):
    """Measure the step map of a parameter set on the hybrid plant.

    Each point runs `periods` sawtooth periods from rest
    (:func:`~stickskid_ctrl.analysis.steps.measure_steps`); its steady step
    is the mean of the periods after the first `skip`, its spread their
    standard deviation. Each curve (frequency, load, direction)'s threshold
    is the smallest amplitude that steps reliably: bracketed by the grid
    (the first reliable amplitude and the one below it, or 0 V) and
    bisected on the hybrid plant to `resolution`. The runs go through
    :func:`stickskid_ctrl.campaign.run_campaign` (one run per point, then
    one per curve for its bisection).

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    amplitudes : sequence of float
        Sawtooth amplitudes (V), >= 0, increasing (0 V gives no step and
        is not simulated).
    frequencies : sequence of float
        Drive frequencies (Hz), default the paper's 9800 Hz.
    loads : sequence of float, optional
        Radial loads N (N); default ``(params.N,)``.
    directions : sequence of {+1, -1}
        Default both.
    periods : int
        Periods from rest per point, > skip (default 6).
    skip : int
        First periods left out of the mean (default 1: the first step from
        rest differs).
    drive : Sawtooth, optional
        Template for the fall time and lull (default :class:`Sawtooth`).
    resolution : float
        Width of each threshold's final bracket (V), default 0.25 V.
    workers, scheduler, progress
        Passed to :func:`stickskid_ctrl.campaign.run_campaign` (default
        every core, with a progress bar after 2 s).

    Returns
    -------
    StepMap

    Raises
    ------
    TypeError, ValueError
        For a bad argument, naming it, its value and the rule.
    """
    check_params(params)
    mode = check_mode(mode)
    amp = _check_grid("amplitudes", amplitudes, "V", positive=False)
    if not np.all(np.diff(amp) > 0):
        raise ValueError(f"`amplitudes` = {amplitudes!r} V breaks the rule: must be increasing")
    freq = _check_grid("frequencies", frequencies, "Hz", positive=True)
    load = _check_grid("loads", (params.N,) if loads is None else loads, "N", positive=True)
    dirs = np.atleast_1d(np.asarray(directions))
    if dirs.ndim != 1 or dirs.size == 0 or not set(dirs.tolist()) <= {1, -1} or np.unique(dirs).size != dirs.size:
        raise ValueError(f"`directions` = {directions!r} breaks the rule: a sequence of distinct +1 / -1")
    dirs = dirs.astype(int)
    for name, v, lo in (("periods", periods, 1), ("skip", skip, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"`{name}` = {v!r} breaks the rule: must be an integer >= {lo}")
    if not periods > skip + 1:
        raise ValueError(f"`periods` = {periods!r} breaks the rule: must exceed `skip` + 1 = {skip + 1} "
                         "(a spread needs two steps)")
    resolution = check_real("resolution", resolution, "positive", unit="V")
    template = Sawtooth() if drive is None else drive
    if not isinstance(template, Sawtooth):
        raise TypeError(f"`drive` must be a Sawtooth, got {type(template).__name__}")
    template = dataclasses.replace(template, t0=0.0)
    for f in freq:  # the fall time and lull must fit in every period
        dataclasses.replace(template, frequency=float(f))

    plants = [dataclasses.replace(params, N=float(n)) for n in load]
    curves = list(np.ndindex(freq.size, load.size, dirs.size))

    def drive_of(i, k, A):
        return dataclasses.replace(template, amplitude=float(A), frequency=float(freq[i]), direction=int(dirs[k]))

    pts = step_points([plants[j] for (i, j, k) in curves for A in amp], mode,
                      [drive_of(i, k, A) if A > 0 else None for (i, j, k) in curves for A in amp], periods, skip,
                      workers=workers, scheduler=scheduler, progress=progress)
    shape = (freq.size, load.size, dirs.size, amp.size)
    steps = pts[0].reshape(*shape, periods)
    skids = pts[1].reshape(*shape, periods)
    reliable = pts[2].reshape(shape)
    reason = pts[3].reshape(shape)
    kept = steps[..., skip:]

    # thresholds: bracket each curve on the grid, then bisect
    threshold = np.full(shape[:3], np.nan)
    bracket = np.full(shape[:3] + (2,), np.nan)
    todo, where = [], []
    for c in curves:
        ok = np.flatnonzero(reliable[c])
        if ok.size == 0:
            continue
        hi = amp[ok[0]]
        lo = amp[ok[0] - 1] if ok[0] > 0 else 0.0
        bracket[c] = (lo, hi)
        if hi - lo > resolution:
            todo.append((plants[c[1]], mode, drive_of(c[0], c[2], hi), int(periods), int(skip), float(lo),
                         float(hi), resolution))
            where.append(c)
    for c, r in zip(where, run_campaign(_threshold_task, todo, workers=workers, scheduler=scheduler,
                                        progress=progress) if todo else []):
        bracket[c] = (r["lo"], r["hi"])
    threshold = np.where(np.isnan(bracket[..., 1]), np.nan, bracket[..., 1])
    return StepMap(mode=mode, amplitude=amp, frequency=freq, load=load, direction=dirs, steps=steps, skids=skids,
                   mean=kept.mean(axis=-1), std=kept.std(axis=-1, ddof=1), reliable=reliable, reason=reason,
                   threshold=threshold, threshold_bracket=bracket, params=params, drive=template,
                   periods=int(periods), skip=int(skip), resolution=float(resolution))
