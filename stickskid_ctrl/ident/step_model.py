"""The hybrid plant as the model of a measured step map: predicted steps, weights, thresholds, differences.

:class:`StepMapModel` predicts every row of a :class:`~stickskid_ctrl.StepData`
(its mean step after the skipped periods) with
:func:`~stickskid_ctrl.analysis.steps.measure_steps` on the prior with
candidate values, each row at its own load and drive, through the campaign
runner; each curve's threshold is the reference bisected on the hybrid plant
scaled as mu_s / q33 (docs/model.md §8: the skid starts when the stick
demand, proportional to q33 U, reaches mu_s N). :func:`stickskid_ctrl.identify_contact`
fits it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..analysis.step_map import _threshold_task, step_points
from ..campaign import run_campaign

__all__ = ["StepMapModel", "jacobian", "noise_model", "start_values"]

# resolution (V) of the thresholds bisected on the model, against which the measured ones are compared
REF_RESOLUTION = 0.02


class StepMapModel:
    """Predicted mean steps of every row for candidate values, each map evaluated once."""

    def __init__(self, data, prior, names, workers, progress):
        self.data, self.prior, self.names = data, prior, tuple(names)
        self.workers, self.progress = workers, progress
        self.cache = {}
        self.nfev = 0
        self.th_pred = None
        self.steps = data.steps_reliably
        self.sigma = noise_model(data)

    def plant(self, values, load=None):
        f = dict(zip(self.names, (float(v) for v in values)))
        mu_s, mu_c = f.get("mu_s", self.prior.mu_s), f.get("mu_c", self.prior.mu_c)
        if mu_c > mu_s:  # Coulomb friction follows static friction down (mu_c <= mu_s)
            f["mu_c"] = mu_s
        p = dataclasses.replace(self.prior, **f)
        return p if load is None else dataclasses.replace(p, N=float(load))

    def predict(self, values):
        key = tuple(float(v) for v in values)
        if key not in self.cache:
            d = self.data
            plants, drives = [], []
            by_load = {}
            for r in range(d.amplitude.size):
                load = float(d.load[r])
                if load not in by_load:
                    by_load[load] = self.plant(values, load)
                plants.append(by_load[load])
                drives.append(dataclasses.replace(d.drive, amplitude=float(d.amplitude[r]),
                                                  frequency=float(d.frequency[r]), direction=int(d.direction[r]),
                                                  t0=0.0) if d.amplitude[r] > 0 else None)
            periods = int(d.skip + np.max(d.periods))
            steps, _, reliable, _ = step_points(plants, d.mode, drives, periods, d.skip, workers=self.workers,
                                                progress=self.progress)
            kept = steps[:, d.skip:]
            mean = np.array([kept[r, :d.periods[r]].mean() for r in range(d.amplitude.size)])
            self.cache[key] = (np.nan_to_num(mean), reliable)
            self.nfev += 1
        return self.cache[key]

    def set_thresholds(self, values, predicted, measured):
        """Thresholds (V) predicted at `values` per curve, and the measured (centre V, resolution V or None)."""
        self.th_ref = dict(zip(self.names, values))
        self.th_pred = np.asarray(predicted, dtype=float)
        use = [m[1] is not None for m in measured]
        self.th_use = np.array(use, dtype=bool)
        self.th_meas = np.array([m[0] for m in measured])
        # a bisection's error is uniform over its resolution (sd res / sqrt(12)); curves whose thresholds
        # are alike share their bisection path and so their error: together they weigh as one curve
        res = np.array([m[1] if m[1] is not None else 0.0 for m in measured])
        self.th_sigma = np.maximum(res, REF_RESOLUTION) / math.sqrt(12.0) * math.sqrt(max(int(np.sum(use)), 1))

    def thresholds(self, values):
        """Each curve's threshold (V) at `values`: the reference scaled as mu_s / q33 (docs/model.md §8)."""
        v = dict(zip(self.names, values))
        scale = v.get("mu_s", 1.0) / self.th_ref.get("mu_s", 1.0) * self.th_ref.get("q33", 1.0) / v.get("q33", 1.0)
        return self.th_pred * scale

    def residuals(self, values):
        mean, _ = self.predict(values)
        target = np.where(self.steps, self.data.step, 0.0)
        r = (target - mean) / self.sigma
        if self.th_pred is None or not self.th_use.any():
            return r
        th = (self.th_meas - self.thresholds(values)) / self.th_sigma
        return np.concatenate((r, th[self.th_use]))


def noise_model(data, window=7):
    """Weights: each row's standard error pooled with its neighbours' along the curve.

    The standard error of a mean of a few periods is itself uncertain (by
    1/sqrt(2 (n - 1)), 35 % for five periods): weighting each row by its own
    would let the rows whose few steps happened to agree dominate the fit,
    and a row whose step is nearly zero (just at a threshold) would weigh
    without bound. Each row's weight is the rms standard error of the
    `window` nearest stepping rows of its curve (the noise of an instrument
    changes slowly along a curve).
    """
    on = data.steps_reliably
    sigma = np.zeros(data.step.size)
    for _, _, _, rows in data.curve_keys():
        ok = rows[on[rows]]
        if not ok.size:
            continue
        se2 = data.stderr[ok] ** 2
        amp = data.amplitude[ok]
        for i in rows:
            near = np.argsort(np.abs(amp - data.amplitude[i]), kind="stable")[:window]
            sigma[i] = math.sqrt(float(np.mean(se2[near])))
    # never below 1e-6 of the largest step: the solver's own accuracy
    return np.maximum(sigma, 1e-6 * np.max(np.abs(data.step)))


def jacobian(model, values, rel):
    """Central differences of the weighted residuals in ln(value), and the relative sensitivity of the steps."""
    cols, sens = [], []
    base, _ = model.predict(values)
    # a step's change relative to the largest step of its curve (a row just at a threshold steps ~0)
    scale = np.full(model.data.step.size, np.inf)
    for _, _, _, rows in model.data.curve_keys():
        on = rows[model.steps[rows]]
        scale[on] = np.max(np.abs(model.data.step[on]))
    n = scale.size
    _, ok0 = model.predict(values)
    for j in range(len(values)):
        hi, lo = np.array(values, dtype=float), np.array(values, dtype=float)
        hi[j] *= math.exp(rel)
        lo[j] *= math.exp(-rel)
        (mh, okh), (ml, okl) = model.predict(hi), model.predict(lo)
        col = (model.residuals(hi) - model.residuals(lo)) / (2 * rel)
        # a row that starts or stops stepping between the evaluations crosses its curve's threshold:
        # its difference is a jump, not a derivative, and what it says is the threshold's (counted by
        # the threshold residuals)
        jump = (okh != ok0) | (okl != ok0)
        col[:n][jump] = 0.0
        cols.append(col)
        change = np.where(jump, 0.0, np.abs(mh - ml) / (2 * rel) / scale)
        sens.append(float(np.max(change)))
    return np.column_stack(cols), np.array(sens)


def start_values(model, values):
    """Scale q33 by the far steps' ratio and mu_s by the thresholds' ratio (threshold ~ mu_s N / q33).

    Also gives the model its reference thresholds: each curve's, bisected
    on the hybrid plant at the start values to 0.02 V.
    """
    d = model.data
    names = list(model.names)
    values = list(values)
    mean, reliable = model.predict(values)
    if "q33" in names:
        ok = model.steps & reliable & (d.amplitude > 0.5 * np.max(d.amplitude))
        if ok.any():
            values[names.index("q33")] *= float(np.median(d.step[ok] / mean[ok]))
    if "mu_s" not in names:
        return values
    plant = model.plant(values)
    _, reliable = model.predict(values)  # the start's rows bracket its thresholds
    given = {(float(t["frequency"]), float(t["load"]), int(t["direction"])): t for t in d.thresholds}
    items, measured, keys = [], [], []
    for f, n, direction, rows in d.curve_keys():
        on, mine = rows[model.steps[rows]], rows[reliable[rows]]
        if not mine.size:
            continue
        first = float(np.min(d.amplitude[on]))
        th = given.get((f, n, direction), {})
        if th.get("amplitude") is not None:  # the smallest amplitude found to step, to its resolution
            measured.append((float(th["amplitude"]) - 0.5 * float(th.get("resolution", 0.0)),
                             float(th.get("resolution", 0.0))))
        else:
            measured.append((0.5 * (first + _below(d.amplitude[rows], first)), None))
        hi = float(np.min(d.amplitude[mine]))
        drive = dataclasses.replace(d.drive, amplitude=hi, frequency=f, direction=direction, t0=0.0)
        items.append((dataclasses.replace(plant, N=n), d.mode, drive, int(d.skip + np.max(d.periods)), d.skip,
                      _below(d.amplitude[rows], hi), hi, REF_RESOLUTION))
        keys.append((f, n, direction))
    out = run_campaign(_threshold_task, items, workers=model.workers, progress=model.progress)
    if not out:
        return values
    mine = np.array([r["hi"] - 0.5 * REF_RESOLUTION for r in out])
    ratio = float(np.median([m[0] / t for m, t in zip(measured, mine)]))
    values[names.index("mu_s")] *= ratio
    model.set_thresholds(values, mine * ratio, measured)
    return values


def _below(amplitudes, a):
    """The largest of `amplitudes` below `a`, or 0 V."""
    lower = amplitudes[amplitudes < a]
    return float(np.max(lower)) if lower.size else 0.0
