"""The plant's step at the amplitudes the supervisor uses, learnt from the single steps it sees.

The observer scales the model's step curve by one learnt factor (its step
per volt kappa, learnt mostly from the long runs at the full amplitude). Near
the skid threshold that is not enough: the threshold moves with mu_s N / q33,
and a shift of the threshold changes the step at a given amplitude many-fold
(a plant whose threshold is lower than the model's steps much more just
above the model's threshold, one whose threshold is higher does not skid
there at all). The landing steps (one period at a time) are where this
matters, and each of them is seen: :class:`StepLearner` compares the
estimate after the readings that follow a single step's skid with what the
observer predicted, and keeps the step the plant made at that amplitude.

The learnt step at an amplitude A is the model's own step there (the
observer's prior ``kappa0 * a(A)``) times a ratio interpolated between the
ratios seen. The ratios are to the model's step, not to the observer's
``kappa * a(A)``: kappa, learnt on the long runs at the full amplitude,
scales the model's whole curve, and near the threshold the plant's curve is
not the model's scaled (a plant that steps 20 times its model at 150 V may
step as its model a few volts lower; judged against the scaled curve, that
step was a twentieth of the prediction, "missing"). A direction with no
step seen yet takes the observer's prediction. A direction with no step seen at the
full amplitude takes there the other direction's ratio, when it has one:
the ratio of its highest band, carried up to the full amplitude, may be a
missing band's, a twentieth of the prediction (a backward run planned on it
went 20 times its distance). A band is *missing* its skids (the
floor goes up) when its step is under a tenth of the model's or within
two standard deviations of nothing, and surely under half the model's
(its step plus two standard deviations): a band the corrections have not
resolved (its standard deviation near its prior's, the observer's
prediction +- itself) says nothing of whether the plant skids there.

The first step of a chunk that reverses the last chunk's direction is a
band of its own, learnt apart from its band (prior: the prediction +-
itself), and never judged missing: its abrupt slope comes right after the
last skid the other way, and on a plant whose skids outlast the period the
two meet. Such a plant's period-to-period steps depend on the direction of
the one before (one steps 38 nm at 150 V, 25 nm forward right after a
backward step, 7.5 nm backward right after a forward one; 3 nm at 140 V,
47 nm backward right after a forward step), and the same to within a percent
each time. Taken as their bands', those steps pulled the bands
by as much as themselves; a band went missing and the lowest amplitude rose
to the full one. The supervisor plans a single step that reverses at the
reversing step learnt within 2 % of the full amplitude of it, where there is
one (:meth:`StepLearner.step` with ``reverses=True``), else at its band's.
A reversing step read only together with the step before it (a backward
step's readings arrive with the forward skid's before it) is learnt
through the pair, and so is that step: against the reversing step's prior,
more slowly than a step read alone.

Each correction is weighed
by the variance of the part of the estimate already read: the estimate at
a plan also carries the predictions of the skids not read yet, whose
spread (near the threshold half a step) is no error of what was read.

On some layers of the wide box the step curve has regimes: the step jumps
several-fold between neighbouring amplitudes, up and down (one plant steps
50 nm at 110 V, 6.5-8 nm from 115 to 130 V and 54-62 nm from 133 to 150 V),
where the model's curve, measured every 15 % of the amplitude, is
interpolated, and a perturbed copy's jumps sit volts away from its model's.
Steps judged on estimates uncertain by a whole step, called missing, raised
the lowest amplitude to the full one; with only full steps, larger than the
fine window, the supervisor hunted. The step at the floor may also be
several times the full one (43 nm at 127 V, 13.5 nm at 150 V): the
supervisor takes the smaller of the two as its smallest step, and
:meth:`StepLearner.nearest_amplitude` the amplitude whose learnt step is
nearest the one asked where the curve made non-decreasing overshoots it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["StepLearner", "READ_FLOOR"]

#: The variance of the read part of an estimate is taken as at least this fraction of the estimate's:
#: the split is approximate (the steps not read yet are taken out at the observer's spread of a step,
#: kappa's share left in), and a split near nothing would weigh one correction as if exact.
READ_FLOOR = 0.1
#: A step seen within this fraction of the full amplitude of an amplitude counts as seen there.
NEAR = 0.02


class StepLearner:
    """Steps seen at the amplitudes used by one mode's supervisor; the step curve they correct.

    Parameters
    ----------
    axis : object
        The mode's supervisor: its ``obs``, the
        :class:`~stickskid_ctrl.positioning.observer.AxisObserver` (its
        kappa, its step curve, its filter time), read when needed.
    drive : Sawtooth
        The mode's full forward drive (period, fall time, lull).
    skid_time : float
        Readings up to this long (s) after an abrupt slope are skid readings.
    full : float
        The full amplitude (V).
    amplitudes : array_like
        The amplitudes (V) of the model's step curve.
    """

    def __init__(self, axis, drive, skid_time, full, amplitudes):
        self._axis = axis
        self.amplitudes = np.asarray(amplitudes, dtype=float)
        self.drive = drive
        self.full = float(full)
        self.after = max(skid_time, drive.lull)  # from the end of an abrupt slope to the first stick reading
        self._bins = {}  # amplitude band (1 % of the full amplitude) -> [sum of amplitudes, skids], seen
        self._ata, self._atd = {}, {}  # normal equations of the steps per band
        self.seen = {1: {}, -1: {}}  # per direction, mean amplitude of a band (V) -> step made / model's step
        self.seen_reversing = {1: {}, -1: {}}  # the same of the first steps of chunks that reverse
        self.long_amplitude = None  # amplitude of the last long run (kappa is learnt there)
        # (first, last blank end (s), n, amplitude, direction, reverses) of the chunks not yet all seen
        self._pending = []
        self._last = None  # (the estimate of the skids seen, the observer's time) at the last plan
        self._unread = []  # (chunk, skids of it not read yet) at the last plan
        self._direction = None  # direction of the last chunk planned (None before the first)

    @property
    def obs(self):
        return self._axis.obs

    # ------------------------------------------------------------ the curve
    def predicted(self, amplitude):
        """The observer's own prediction of a step at `amplitude` (V): kappa a(A) (m or rad)."""
        return self.obs.kappa * self.obs.effective_amplitude(amplitude)

    def model(self, amplitude):
        """The model's own step at `amplitude` (V) (m or rad): the observer's prior kappa a(A). The learnt
        ratios are to it: the observer's kappa, once learnt on the long runs, scales the model's curve, whose
        shape near the threshold is not the plant's (a plant that steps 20 times its model at the full
        amplitude may step as its model a few volts lower)."""
        return self.obs.kappa0 * self.obs.effective_amplitude(amplitude)

    def _ratios(self, direction):
        seen = self.seen[direction]
        amps = sorted(seen)
        ratios = [seen[a] for a in amps]
        other = self.seen[-direction]
        top = max(other, default=0.0)
        if amps[-1] < 0.99 * self.full <= top:
            # nothing seen at the full amplitude this way, but the other way: there the other way's ratio
            # (what kappa lacks at the long runs' amplitude), not the highest band's of this way (which may
            # be a missing band's, a twentieth of the prediction, near the threshold)
            amps.append(self.full)
            ratios.append(other[top])
        return np.array(amps), np.array(ratios)

    def step(self, amplitude, direction=1, reverses=False):
        """The step (m or rad, magnitude) expected at `amplitude` (V) in `direction` (+1 or -1): the
        model's step times the ratio learnt in that direction (a plant may step unequally both ways); the
        observer's prediction in a direction not seen yet. `reverses`: the step is the first of a chunk
        that reverses the last one's direction; within a band (2 % of the full amplitude) of such a step
        seen, that step's ratio."""
        return float(self._steps(np.array([amplitude], dtype=float), direction, reverses)[0])

    def reverses(self, direction):
        """A chunk in `direction` planned now reverses the last chunk planned."""
        return self._direction is not None and direction != self._direction

    def seen_near(self, amplitude, direction=1):
        """A step in `direction` has been seen within 2 % of the full amplitude of `amplitude` (V)."""
        return any(abs(a - amplitude) <= NEAR * self.full for a in self.seen[direction])

    def amplitude_for(self, size, lowest, direction=1, reverses=False):
        """The amplitude (V) in [lowest, full] whose expected step in `direction` (`reverses`: as in
        :meth:`step`) is `size` (the curve made non-decreasing)."""
        grid = self._grid(lowest, direction, reverses)
        steps = np.maximum.accumulate(self._steps(grid, direction, reverses))
        return float(np.interp(size, steps, grid))

    def nearest_amplitude(self, size, lowest, direction=1, reverses=False):
        """The amplitude (V) in [lowest, full] whose expected step in `direction` (`reverses`: as in
        :meth:`step`) comes nearest `size`.

        :meth:`amplitude_for`'s, unless the curve already steps more than a tenth above `size` at `lowest`:
        on a curve with regimes (a step of 43 nm at 127 V, 13 nm at 150 V) the amplitude of the learnt
        curve, or the model's, whose step is nearest.
        """
        A = self.amplitude_for(size, lowest, direction, reverses)
        if self.step(A, direction, reverses) <= 1.1 * size:
            return A
        grid = self._grid(lowest, direction, reverses)
        return float(grid[np.argmin(np.abs(self._steps(grid, direction, reverses) - size))])

    def _grid(self, lowest, direction, reverses):
        # the amplitudes in [lowest, full] where the learnt curve has a point: seen, the model's, the ends
        extra = list(self.seen_reversing[direction]) if reverses else []
        return np.unique(np.clip(np.concatenate(([lowest, self.full], list(self.seen[direction]), extra,
                                                 self.amplitudes)), lowest, self.full))

    def _steps(self, amplitudes, direction, reverses=False):
        # step(a, direction, reverses) for each of the `amplitudes` (an array) at once
        a = np.array([self.obs.effective_amplitude(A) for A in amplitudes])

        def learnt(ratios):  # the model's step times a learnt ratio (a missing band's: the floor goes up)
            return self.obs.kappa0 * a * np.maximum(ratios, 0.05)

        if not self.seen[direction]:
            out = self.obs.kappa * a
        else:
            out = learnt(np.interp(amplitudes, *self._ratios(direction)))
        rev = self.seen_reversing[direction] if reverses else {}
        if rev:
            # within a band of a reversing step seen, its ratio: after a reversal the plant's step differs
            # from its band's by as much as the band, and not smoothly in the amplitude
            amps = np.array(sorted(rev))
            near = np.abs(amplitudes[:, None] - amps[None, :])
            j = np.argmin(near, axis=1)
            close = near[np.arange(len(amplitudes)), j] <= NEAR * self.full
            out = np.where(close, learnt(np.array([rev[x] for x in amps])[j]), out)
        return out

    # ------------------------------------------------------------ learning
    def _blank_ends(self, t0, n, direction):
        """Ends (s) of the blanked time after the first and the last skid of a chunk started at t0."""
        d = self.drive
        first = t0 + (d.period - d.lull if direction == 1 else d.fall_time) + self.after
        return first, first + (n - 1) * d.period

    def _seen_between(self, chunk, t0, t1):
        """Skids of `chunk` whose blanked time ends in (t0, t1]: the first stick reading after them is in."""
        first, n = chunk[0], chunk[2]
        P = self.drive.period
        lo = max(int(np.floor((t0 - first) / P + 1e-9)) + 1, 0)
        hi = min(int(np.floor((t1 - first) / P + 1e-9)), n - 1)
        return max(hi - lo + 1, 0)

    def planned(self, t, n, amplitude, direction):
        """A chunk of `n` periods at `amplitude` (V) in `direction` starts at `t` (s); n = 0: none."""
        if n == 0:
            return
        first, last = self._blank_ends(t, n, direction)
        reverses = self.reverses(direction)
        self._direction = direction
        self._pending.append((first, last, n, float(amplitude), direction, reverses))
        if n >= 4:
            self.long_amplitude = float(amplitude)

    def unread_correction(self):
        """What the skids not read yet at the last :meth:`observe` add to the estimate beyond the observer's
        prediction (m or rad): each at the learnt step of its band (:meth:`step`) rather than at kappa a(A).

        Near the threshold the two differ many-fold, and a landing step planned on the learnt curve is
        otherwise judged, until its readings arrive, as if it had made the observer's prediction.
        """
        total = 0.0
        for c, k in self._unread:
            if not k:
                continue
            band = self.step(c[3], c[4])
            first = c[5] and k == c[2]  # the reversing first step is among the unread
            total += c[4] * (k * (band - self.predicted(c[3]))
                             + (self.step(c[3], c[4], True) - band if first else 0.0))
        return total

    def unread_until(self):
        """When (s) the first stick reading after the last skid not read yet at the last :meth:`observe`
        is taken (-inf when every skid was read)."""
        ends = [c[1] for c, k in self._unread if k > 0]
        return max(ends) if ends else -np.inf

    def observe(self, estimate, std):
        """At a plan, with the present `estimate` and its `std`: learn from the skids seen since the last plan.

        The estimate less the predictions of the skids it has not read yet
        moved since the last plan by ``sum_i d_i k_i m_i`` for the chunks i
        whose skids were read since (k_i of them, direction d_i), m_i the
        plant's step in the band (direction, amplitude) of chunk i: one equation of a
        least-squares fit of the steps per band (weighted by the variance
        of the read part of both estimates: the estimate's less the spread
        of the skids not read yet, at least ``READ_FLOOR`` of it; with a
        prior of the observer's present prediction +- itself). The first
        skid of a chunk that reverses the last one is a band of its own
        (the same prior), never judged missing.

        Returns the highest amplitude (V) of a band whose steps go missing:
        a step under a tenth of the model's or within two standard
        deviations of nothing, and surely (plus two standard deviations)
        under half the model's; else None.
        """
        t_now = self.obs.t
        # the estimate counts the skids it has not read yet at the present prediction: take them out
        unread = self._unread = [(c, c[2] - self._seen_between(c, c[0] - 1.0, t_now)) for c in self._pending]
        x_seen = estimate - sum(c[4] * k * self.predicted(c[3]) for c, k in unread)
        # and their spread, which is no error of what was read (the observer's spread of a step at A)
        spread = sum(k * self.obs.step_std(c[3]) ** 2 for c, k in unread)
        var_seen = max(std**2 - spread, READ_FLOOR * std**2)
        last, self._last = self._last, (x_seen, t_now, var_seen)
        row = {}
        if last is not None:
            for c in self._pending:
                k = self._seen_between(c, last[1], t_now)
                if not k:
                    continue
                b = (c[4], round(100.0 * c[3] / self.full))  # the band: direction and 1 % of the amplitude
                parts = [(b, k)]
                if c[5] and self._seen_between(c, c[0] - 1.0, last[1]) == 0:
                    # the first step of a chunk that reverses is a band of its own (the last skid the
                    # other way and its own meet: it may step more, less or not at all)
                    parts = [(b + ("reversal",), 1)] + ([(b, k - 1)] if k > 1 else [])
                for bb, kk in parts:
                    row[bb] = row.get(bb, 0.0) + c[4] * kk
                    band = self._bins.setdefault(bb, [0.0, 0])
                    band[0] += c[3] * kk
                    band[1] += kk
        self._pending = [c for c in self._pending if c[1] > t_now]
        if not row:
            return None
        delta = x_seen - last[0]
        w = 1.0 / max(var_seen + last[2], 1e-300)
        for b1, a1 in row.items():
            self._atd[b1] = self._atd.get(b1, 0.0) + w * a1 * delta
            for b2, a2 in row.items():
                self._ata[b1, b2] = self._ata.get((b1, b2), 0.0) + w * a1 * a2
        bands = sorted(self._bins)
        amps = [self._bins[b][0] / self._bins[b][1] for b in bands]
        # the prior of each band (a reversing step's too): the observer's prediction +- itself (1 / q**2
        # stays finite)
        q = np.array([max(self.predicted(a), 1e-150) for a in amps])
        N = np.array([[self._ata.get((b1, b2), 0.0) for b2 in bands] for b1 in bands]) + np.diag(1.0 / q**2)
        cov = np.linalg.inv(N)
        m = cov @ (np.array([self._atd.get(b, 0.0) for b in bands]) + 1.0 / q)
        p = np.array([max(self.model(a), 1e-150) for a in amps])  # the model's step: the ratios' reference
        self.seen = {1: {}, -1: {}}
        self.seen_reversing = {1: {}, -1: {}}
        for b, a, mi, pi in zip(bands, amps, m, p):
            (self.seen if len(b) == 2 else self.seen_reversing)[b[0]][a] = float(mi / pi)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        # missing (a band, not a reversing step's): a step under a tenth of the model's, or within two
        # standard deviations of nothing (a step much smaller than the model's is still a step: the learnt
        # ratio takes it), and surely under half the model's (a band known to its prior alone is within
        # 2 sd of nothing too)
        low = [a for b, a, mi, si, pi in zip(bands, amps, m, sd, p)
               if len(b) == 2 and mi < max(2.0 * si, 0.1 * pi) and mi + 2.0 * si < 0.5 * pi]
        return max(low) if low else None
