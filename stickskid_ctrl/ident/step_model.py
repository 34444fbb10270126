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

__all__ = ["StepMapModel", "differences", "jacobian", "one_side_at_jumps", "noise_model", "scan_ratio", "start_values"]

# resolution (V) of the thresholds bisected on the model, against which the measured ones are compared
REF_RESOLUTION = 0.02


class StepMapModel:
    """Predicted mean steps of every row for candidate values, each map evaluated once."""

    def __init__(self, data, prior, names, workers, progress):
        self.data, self.prior, self.names = data, prior, tuple(names)
        self.workers, self.progress = workers, progress
        self.cache, self.record_cache = {}, {}
        self.nfev = 0
        self.th_pred = self.sliding = self.short = self.q_ref = None
        self.steps = data.steps_reliably
        self.sigma = noise_model(data)

    def plant(self, values, load=None):
        f = dict(zip(self.names, (float(v) for v in values)))
        mu_s, mu_c = f.get("mu_s", self.prior.mu_s), f.get("mu_c", self.prior.mu_c)
        if mu_c > mu_s:  # Coulomb friction follows static friction down (mu_c <= mu_s)
            f["mu_c"] = mu_s
        p = dataclasses.replace(self.prior, **f)
        return p if load is None else dataclasses.replace(p, N=float(load))

    def linearise_sliding(self, values, rel, sliding):
        """From now on, predict the map's response to the `sliding` parameters to first order about `values`.

        The sliding contact changes the steps by parts per million (the
        layer carries its torque, docs/model.md §6), and the layer's
        coefficients, once a skid record fixes them, move by far less than
        the steps' noise shows: the central differences of steps `rel` in
        ln(value) (the identifiability's, already evaluated) give their
        effect, and a map is simulated only when mu_s or q33 move. The skid
        record is always simulated whole.
        """
        slopes = {}
        for j, name in enumerate(self.names):
            if name in sliding:
                hi, lo = list(values), list(values)
                hi[j] *= math.exp(rel)
                lo[j] *= math.exp(-rel)
                slopes[j] = (self.predict(hi)[0] - self.predict(lo)[0]) / (2 * rel)
        self.sliding = (tuple(float(v) for v in values), slopes) if slopes else None

    def predict(self, values):
        """Mean step (m or rad) and whether each row steps reliably, at `values`.

        With mu_s and q33 both fitted, the map is simulated at the first q33
        asked for and mu_s / q33 the candidate's, and scaled (the valley of
        :func:`along_valley`: exact to 1e-5); a change of q33 alone costs
        no map.
        """
        if "mu_s" in self.names and "q33" in self.names:
            i, j = self.names.index("mu_s"), self.names.index("q33")
            if self.q_ref is None:
                self.q_ref = float(values[j])
            lam = float(values[j]) / self.q_ref
            base = [float(v) for v in values]
            base[i], base[j] = base[i] / lam, self.q_ref
            mean, reliable = self._linear_sliding(base)
            return lam * mean, reliable
        return self._linear_sliding(values)

    def _linear_sliding(self, values):
        if self.sliding is not None:
            ref, slopes = self.sliding
            base = [ref[j] if j in slopes else float(v) for j, v in enumerate(values)]
            mean, reliable = self._simulate(base)
            mean = mean + sum(s * math.log(float(values[j]) / ref[j]) for j, s in slopes.items())
            return mean, reliable
        return self._simulate(values)

    def _simulate(self, values):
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
            full = int(d.skip + np.max(d.periods))
            mean, reliable = np.zeros(d.amplitude.size), np.zeros(d.amplitude.size, dtype=bool)
            groups = [(np.arange(d.amplitude.size), full)] if self.short is None else \
                [(np.flatnonzero(~self.short), full), (np.flatnonzero(self.short), d.skip + 2)]
            for rows, periods in groups:
                if not rows.size:
                    continue
                steps, _, ok, _ = step_points([plants[r] for r in rows], d.mode, [drives[r] for r in rows], periods,
                                              d.skip, workers=self.workers, progress=self.progress)
                kept = steps[:, d.skip:]
                mean[rows] = [kept[i, :d.periods[r]].mean() for i, r in enumerate(rows)]
                reliable[rows] = ok
                if self.short is None:
                    # rows whose steps after the skipped periods agree within 5 % of their standard
                    # error are predicted from two periods from now on (their mean is the same to that)
                    spread = np.array([np.ptp(kept[i, :d.periods[r]]) for i, r in enumerate(rows)])
                    self.short = (spread < 0.05 * self.sigma[rows]) & (d.periods[rows] >= 2)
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

    def record_residuals(self, values):
        """(measured - predicted) / noise of the skid record's samples (empty without a record)."""
        rec = self.data.skid_record
        if rec is None:
            return np.zeros(0)
        key = tuple(float(v) for v in values)
        if key not in self.record_cache:
            plant = self.plant(values, rec.load)
            self.record_cache[key] = (rec.position - rec.predict(plant)) / rec.noise_std
        return self.record_cache[key]

    def residuals(self, values, mean=None, record=True, steps=True):
        """Weighted residuals: map rows (if `steps`), thresholds, skid record (if `record`).

        `mean` replaces the map's prediction.
        """
        parts = []
        if steps:
            if mean is None:
                mean, _ = self.predict(values)
            parts.append((np.where(self.steps, self.data.step, 0.0) - mean) / self.sigma)
        if self.th_pred is not None and self.th_use.any():
            parts.append(((self.th_meas - self.thresholds(values)) / self.th_sigma)[self.th_use])
        if record:
            parts.append(self.record_residuals(values))
        return np.concatenate(parts)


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


def one_side_at_jumps(up, down):
    """The central difference where the one-sided ones `up`, `down` agree within half their size, else the smaller."""
    return np.where(np.abs(up - down) > 0.5 * (np.abs(up) + np.abs(down)),
                    np.where(np.abs(up) < np.abs(down), up, down), 0.5 * (up + down))


def differences(fun, z, h):
    """Jacobian of `fun` at `z` by :func:`one_side_at_jumps` of steps `h` (one per coordinate)."""
    r0 = fun(z)
    cols = []
    for j, hj in enumerate(h):
        e = np.zeros_like(z)
        e[j] = hj
        cols.append(one_side_at_jumps((fun(z + e) - r0) / hj, (r0 - fun(z - e)) / hj))
    return np.column_stack(cols)


def jacobian(model, values, rel):
    """Differences of the weighted residuals in ln(value) (steps `rel`, one or one per value), and the steps' sensitivity.

    Each residual's derivative is the central difference where the two
    one-sided differences agree, else the smaller of the two: on a layer that
    rings into the re-stick, a row's step jumps where the skid ends at
    another zero crossing of V_I, and a difference across that jump is not a
    derivative. A row that starts or stops stepping between the evaluations
    crosses its curve's threshold: its difference is zero (what it says is
    the threshold's, counted by the threshold residuals).
    """
    cols, sens = [], []
    base, ok0 = model.predict(values)
    r0 = model.residuals(values)
    # a step's change relative to the largest step of its curve (a row just at a threshold steps ~0)
    scale = np.full(model.data.step.size, np.inf)
    for _, _, _, rows in model.data.curve_keys():
        on = rows[model.steps[rows]]
        scale[on] = np.max(np.abs(model.data.step[on]))
    n = scale.size
    rels = np.broadcast_to(np.asarray(rel, dtype=float), (len(values),))
    for j, rel in enumerate(rels):
        hi, lo = np.array(values, dtype=float), np.array(values, dtype=float)
        hi[j] *= math.exp(rel)
        lo[j] *= math.exp(-rel)
        (mh, okh), (ml, okl) = model.predict(hi), model.predict(lo)
        col = one_side_at_jumps((model.residuals(hi) - r0) / rel, (r0 - model.residuals(lo)) / rel)
        jump = (okh != ok0) | (okl != ok0)
        col[:n][jump] = 0.0
        cols.append(col)
        dm = np.minimum(np.abs(mh - base), np.abs(base - ml)) / rel
        sens.append(float(np.max(np.where(jump, 0.0, dm / scale))))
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
    if "q33" in names:  # the far steps' scale, now that the thresholds (mu_s / q33) are the measured ones
        values = along_valley(model, values, *model.predict(values))[0]
    return values


def along_valley(model, values, mean, reliable):
    """mu_s and q33 scaled together by the least-squares ratio of the measured steps to `mean` (predicted at `values`).

    The hybrid plant at (lam mu_s, lam q33) steps lam times as far at every
    amplitude (the stick demand and the layer's swing both grow with q33 U,
    the skid starts and ends where the demand meets mu_s N, docs/model.md
    §6, §8; measured to 1e-5, the sliding friction's share): the thresholds
    stay where they are and the steps scale. Returns the scaled values and
    the scaled prediction.
    """
    names = list(model.names)
    on = model.steps & reliable & (mean * model.data.step > 0)
    if not on.any():
        return list(values), mean
    w = 1.0 / model.sigma[on] ** 2
    lam = float(np.sum(w * model.data.step[on] * mean[on]) / np.sum(w * mean[on] ** 2))
    values = list(values)
    for name in ("mu_s", "q33"):
        values[names.index(name)] *= lam
    return values, lam * mean


def scan_ratio(model, values, chi2_max):
    """The best start along mu_s / q33 (q33 at its least-squares scale), coarse then fine, when `values` fit badly.

    On a layer that rings into the re-stick, each row's step jumps where its
    skid ends at another zero crossing of V_I, a few tenths of a percent of
    mu_s / q33 apart: the least squares cannot descend across those jumps.
    The start's ratio is the thresholds', within the half-resolution of the
    measured ones: the scan covers twice that (at least 0.5 %) in steps of
    0.25 %, then 0.05 % around the best; a start fitted to a skid record,
    only the fine pass over 0.3 %. Each candidate is one map
    evaluation; nothing is scanned when the start's chi2 / dof is below
    `chi2_max` or mu_s is not fitted.
    """
    names = list(model.names)
    if "mu_s" not in names:
        return values
    j = names.index("mu_s")

    def cost(v):
        mean, reliable = model.predict(v)
        if "q33" in names:
            v, mean = along_valley(model, v, mean, reliable)
        r = model.residuals(v, mean, record=False)  # the record's simulation is not scaled
        return float(np.sum(r**2)), v

    best = cost(values)
    dof = max(int(np.count_nonzero(model.steps)) - len(names), 1)
    if best[0] / dof < chi2_max:
        return values
    res = [float(t["resolution"]) / float(t["amplitude"]) for t in model.data.thresholds
           if t.get("amplitude") and t.get("resolution")]
    half = max(float(np.median(res)) if res else 0.01, 0.005)
    # a start fitted to a skid record is within a few tenths of a percent (its mu_s, 0.1 % or better)
    passes = ((0.0005, 0.003),) if model.data.skid_record is not None else ((0.0025, half), (0.0005, 0.0025))
    for step, span in passes:
        b = list(best[1])  # each pass about the best so far
        m = int(round(span / step))
        for k in range(-m, m + 1):
            if k:
                v = list(b)
                v[j] = b[j] * math.exp(k * step)
                c = cost(v)
                best = c if c[0] < best[0] else best
    return best[1]


def _below(amplitudes, a):
    """The largest of `amplitudes` below `a`, or 0 V."""
    lower = amplitudes[amplitudes < a]
    return float(np.max(lower)) if lower.size else 0.0
