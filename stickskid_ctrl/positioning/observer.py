"""Kalman observer of one degree of freedom (x or theta) from the position sensor.

One :class:`AxisObserver` per mode runs two Kalman filters and hands the
estimate from one to the other when the drive changes kind. The filters are
filterpy's equations (Joseph form); by default they run compiled, a whole
delivered span of readings per call (``engine="compiled"``);
``engine="filterpy"`` runs the same filters through
``filterpy.kalman.KalmanFilter``, reading by reading: the readable reference
(the two agree to rounding).

**Coarse filter** (the hemisphere steps, a :class:`~stickskid_ctrl.Sawtooth`
drives): a per-period step model. The state is

    [x0, kappa, g]:  the position at U = 0 of the current stick segment (m
                     or rad), the step per volt of amplitude (m/V, rad/V)
                     and the fine gain in stick (m/V, rad/V).

At each skid (docs/model.md §9: the abrupt slope) ``x0 += direction * kappa * A``
for a drive amplitude A; the step is roughly rs times the swing of phi
(docs/model.md §10), so kappa ~ gain * q33 d33 / ri. In stick the reading is
``z = x0 + g U(t)`` (the quasi-static stick response, docs/model.md §7 with
§11's equilibrium: x = (rs q33 d33 / ri + q31 d31) U, the push-pull
residual). Readings during the abrupt slope and the lull (the skid and its
ringing) are skipped. kappa and g are learnt on line; both depend on q33,
so their prior is correlated through its uncertainty.

**Fine filter** (the hemisphere held in stick, U moved slowly, or held):
the linear stick model of :func:`stickskid_ctrl.analysis.linear.linearize_stick`,
sampled at the sensor period for a piecewise-linear U
(:func:`~stickskid_ctrl.positioning.stick_model.fine_model`) (exact for the ramps
the controller sends, and equal to
:func:`stickskid_ctrl.analysis.linear.discrete_stick_model` for a held U), plus a
bias state: the contact-centre position (the alumina position at U = 0),
and the error dg of the fine gain it is scaled to,

    [b, phi, phi_dot, dx_C, dx_C_dot, dg],   z = b + s * (c @ x_s + d U) + dg U,

with ``s = g_hat / g_model``, g_hat the fine gain learnt in stick so far
(dg, a constant with the coarse filter's prior, is folded into it when a
coarse drive starts): learnt from the readings at the voltages applied.

**Noise matrices**, each a physical statement:

* R = noise^2 + LSB^2 / 12: the sensor (see :class:`~stickskid_ctrl.positioning.sensor.PositionSensor`);
* b: a random walk of intensity ``drift`` (m/sqrt(s)): thermal drift and
  creep of the rest position;
* stick states: the amplifier's voltage noise ``amplifier_noise`` (V rms,
  white over a sample) through the zero-order-hold input matrix;
* a step: ``(kappa A (repeatability + nonlinearity (A_th / A)^2))^2``: the
  step-to-step scatter and the departure from proportionality near the
  skid threshold A_th (where the skid starts later in the abrupt slope);
* kappa: a random walk of ``kappa_walk`` (relative) per step.

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.positioning.sensor import PositionSensor
>>> from stickskid_ctrl.positioning.observer import AxisObserver
>>> obs = AxisObserver(Parameters.dynamic(), "linear", PositionSensor())
>>> f"{obs.kappa * 1e9:.3f} nm/V, {obs.fine_gain * 1e9:.4f} nm/V"   # priors
'0.250 nm/V, 0.0400 nm/V'
>>> obs.fine_kf.dim_x, obs.coarse_kf.dim_x
(6, 3)
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import check_real
from ..analysis.steps import analytic_step_gain, analytic_threshold
from ..model.params import check_mode
from ..sim.clock import last_sample, on_grid
from ..sim.drive import Sawtooth
from . import _kalman, _reference
from .drive_log import DriveLog, n_periods, period_args, steps_before
from .filters import coarse_filter, fine_filter
from .stick_model import FineModel, fine_model

__all__ = ["FineModel", "fine_model", "AxisObserver", "KAPPA_UNCERTAINTY"]

ENGINES = ("compiled", "filterpy")
#: Default relative prior standard deviation of kappa alone, beside q33's share (friction and load move
#: the step slightly).
KAPPA_UNCERTAINTY = 0.02
_NO_READINGS = np.zeros(0, dtype=np.int64)


# ------------------------------------------------------------- observer
class AxisObserver:
    """Kalman observer of one mode's position, step size and fine gain.

    The supervisor tells the observer which drive it applied (:meth:`add_drive`)
    and feeds it the sensor readings in time order (:meth:`process`); the
    observer hands over between its coarse and fine filters where the drive
    changes kind, and answers :meth:`estimate` at any later time, predicting
    through the drive applied since its last reading.

    Parameters
    ----------
    params : Parameters
        The controller's model of the plant.
    mode : {"linear", "angular"}
    sensor : PositionSensor
        Its noise, LSB and period set R and the fine filter's sample time.
    kappa : float, optional
        Prior step per volt of amplitude (m/V or rad/V); default
        :func:`analytic_step_gain`.
    threshold : float, optional
        Skid threshold amplitude A_th (V) of the step model's nonlinearity
        term; default :func:`analytic_threshold`.
    q33_uncertainty : float
        Relative standard deviation of q33 in the model (default 0.1): sets
        the correlated prior of kappa (proportional to q33) and of the fine
        gain (rs d33 / ri per unit of q33).
    kappa_uncertainty, gain_uncertainty : float
        Further independent relative prior standard deviations of kappa
        (0.02: friction and load move the step slightly) and of the fine
        gain (0.1: q31, d31).
    drift : float, optional
        Random-walk intensity of the rest position (m/sqrt(s) or
        rad/sqrt(s)); default 1 nm/sqrt(s), 0.02 urad/sqrt(s). It sets the
        filter's memory when nothing moves (the longer, the better the
        noise is averaged).
    amplifier_noise : float
        Voltage noise of the amplifier (V rms per sample), default 0.01 V.
    repeatability, nonlinearity, kappa_walk : float
        Step model noise (relative): defaults 2e-4 (the first period after
        rest differs from the next by about that much on the hybrid plant;
        later ones repeat to 1e-5), 0.05 and 1e-5.
    first_step : float
        Further relative standard deviation of the first step after rest
        (default 0.02): without the previous period's ringing, on a light
        load the first abrupt slope can skid twice and step a few % short.
    initial_std : float, optional
        Prior standard deviation of the starting position (m or rad);
        default 10 um or 1 mrad.
    skid_time : float
        How long (s) after the end of an abrupt slope the hemisphere may
        still slide (default 0: within the lull). Readings up to then are
        skid readings, skipped, even past the lull and into the next ramp or
        the first fine samples after a coarse span.
    step_curve : (array_like, array_like), optional
        The model's step size (m or rad) against the amplitude (V), e.g.
        ``Reachability.step_amplitudes`` and ``step_sizes``: a skid at A
        moves x0 by ``kappa * a(A)`` with the *effective amplitude*
        a(A) = step(A) / kappa_prior, so kappa scales the measured curve
        instead of a proportional one. Default: a(A) = A.
    engine : {"compiled", "filterpy"}
        How the filters run: compiled kernels, one call per delivered span
        of readings (default), or filterpy's ``KalmanFilter.predict`` and
        ``update``, one call per sample (slower, the reference). The same
        equations, in the same order: the estimates agree to rounding.

    Attributes
    ----------
    coarse_kf, fine_kf : filterpy.kalman.KalmanFilter
        The two filters: ``x``, ``P``, ``F``, ``H``, ``R`` as filterpy keeps
        them, whatever the engine (the compiled one updates ``x`` and ``P``
        in place and leaves filterpy's other records, ``K``, ``x_prior`` ...,
        as they were).
    model : FineModel
    kind : {"fine", "coarse"}
        Which filter holds the estimate now.
    """

    def __init__(self, params, mode, sensor, *, kappa=None, threshold=None, q33_uncertainty=0.1,
                 kappa_uncertainty=KAPPA_UNCERTAINTY, gain_uncertainty=0.1, drift=None, amplifier_noise=0.01,
                 repeatability=2e-4, nonlinearity=0.05, kappa_walk=1e-5, first_step=0.02, initial_std=None,
                 engine="compiled", skid_time=0.0, step_curve=None):
        if engine not in ENGINES:
            raise ValueError(f"`engine` = {engine!r} breaks the rule: must be one of {ENGINES}")
        self.engine = engine
        self.skid_time = check_real("skid_time", skid_time, "non-negative", unit="s")
        self._skid_until = -math.inf  # fine readings up to this time follow a skid: skipped
        self._curve = None if step_curve is None else tuple(np.asarray(v, dtype=float) for v in step_curve)
        self._effective = {}  # amplitude (V) -> effective_amplitude(amplitude), as computed
        self._filters = _kalman if engine == "compiled" else _reference
        self.params = params
        self.mode = check_mode(mode)
        self.sensor = sensor
        lin = self.mode == "linear"
        self.model = fine_model(params, self.mode, sensor.period)
        self.dt = sensor.period
        self.R = sensor.variance(self.mode)
        self.kappa0 = float(analytic_step_gain(params, self.mode) if kappa is None else kappa)
        self.threshold = float(analytic_threshold(params, self.mode) if threshold is None else threshold)
        self.drift = float((1e-9 if lin else 0.02e-6) if drift is None else drift)
        self.amplifier_noise = float(amplifier_noise)
        self.repeatability = float(repeatability)
        self.nonlinearity = float(nonlinearity)
        self.kappa_walk = float(kappa_walk)
        self.first_step = float(first_step)
        x_std = (10e-6 if lin else 1e-3) if initial_std is None else float(initial_std)
        g0 = self.model.dc_gain
        self.g_model = g0

        self.coarse_kf = coarse_filter(self.kappa0, g0, analytic_step_gain(params, self.mode), x_std, self.R,
                                       q33_uncertainty, kappa_uncertainty, gain_uncertainty)
        self.fine_kf = fine_filter(self.model, x_std, self.R)
        # the stick states' noise, none for the gain error dg
        self._Qstick = np.pad(self.amplifier_noise**2 * np.outer(self.model.Gamma0, self.model.Gamma0), (0, 1))
        # the gain learnt in stick, apart from the coarse filter's (ramp readings after a skid can pull it off)
        self._gf, self._gf_var = float(self.coarse_kf.x[2, 0]), float(self.coarse_kf.P[2, 2])
        self.fine_kf.P[-1, -1] = self._gf_var
        self._set_scale(1.0)

        self.kind = "fine"
        self.t = 0.0  # time of the estimate held by the active filter
        self.k = 0  # sample index of the fine filter's time
        self._drives = DriveLog()
        self._steps_done = 0  # skids of the current coarse drive applied to the coarse filter
        self._coarse = None  # the coarse drive record the coarse filter is on
        self._coarse_i = -1
        self._after_rest = False
        self.n_steps = 0
        self.n_updates = 0
        self.n_skipped = 0
        self.n_lost = 0
        self.log_t = []
        self.log_x = []
        self.log_s = []

    # ------------------------------------------------------------ matrices
    def _set_scale(self, s):
        self.scale = float(s)
        self.fine_kf.H = np.concatenate(([1.0], s * self.model.c, [0.0])).reshape(1, -1)  # dg's column: U
        self._d = s * self.model.d

    def fine_matrices(self):
        """(F, G, H, Qw, R) of the fine filter while U is held: the LTI model of :func:`control.dlqe`.

        x[k+1] = F x[k] + G w[k], z[k] = H x[k] + v[k], with w = (drift
        increment of b, amplifier voltage noise), E[w w'] = Qw and E[v v'] = R.
        The fine-gain error dg is left out: at a held U it only adds to b.
        """
        n = self.model.Phi.shape[0]
        G = np.zeros((n + 1, 2))
        G[0, 0] = 1.0
        G[1:, 1] = self.model.Gamma0
        Qw = np.diag([self.drift**2 * self.dt, self.amplifier_noise**2])
        return self.fine_kf.F[:-1, :-1].copy(), G, self.fine_kf.H[:, :-1].copy(), Qw, np.array([[self.R]])

    def steady_state_std(self) -> float:
        """Standard deviation (m or rad) of the held position estimate once the filter has settled.

        While nothing moves the position estimate is the bias b, a random
        walk of variance q = drift^2 dt per sample seen through readings of
        variance R: the scalar Riccati equation gives the prior variance
        p = (q + sqrt(q^2 + 4 q R)) / 2 and the posterior p R / (p + R). No
        tolerance below a few times this can be verified by this observer.
        """
        q = self.drift**2 * self.dt
        p = 0.5 * (q + math.sqrt(q * q + 4.0 * q * self.R))
        return math.sqrt(p * self.R / (p + self.R))

    # ------------------------------------------------------------ priors
    @property
    def kappa(self) -> float:
        """Learnt step per volt of amplitude (m/V or rad/V)."""
        return float(self.coarse_kf.x[1, 0])

    @property
    def fine_gain(self) -> float:
        """Learnt position per volt in stick (m/V or rad/V): the fine filter's in fine mode, else the coarse's."""
        if self.kind == "fine":
            return self._gf + float(self.fine_kf.x[-1, 0])
        return float(self.coarse_kf.x[2, 0])

    @property
    def fine_gain_std(self) -> float:
        """Standard deviation (m/V or rad/V) of :attr:`fine_gain`."""
        return math.sqrt(max(self.fine_kf.P[-1, -1] if self.kind == "fine" else self.coarse_kf.P[2, 2], 0.0))

    def effective_amplitude(self, amplitude) -> float:
        """a(A) (V): the step at `amplitude` (V) on the model's step curve over the prior kappa (A without one)."""
        if self._curve is None:
            return float(amplitude)
        a = self._effective.get(amplitude)
        if a is None:  # the supervisor asks again and again at the few amplitudes it uses
            amps, sizes = self._curve
            a = self._effective[amplitude] = float(np.interp(amplitude, amps, sizes)) / self.kappa0
        return a

    def amplitude_for(self, effective) -> float:
        """The amplitude (V) whose effective amplitude is `effective` (V): :meth:`effective_amplitude` inverted.

        Clipped to the ends of the step curve; `effective` itself without one.
        """
        if self._curve is None:
            return float(effective)
        amps, sizes = self._curve
        return float(np.interp(effective * self.kappa0, sizes, amps))

    def step_std(self, amplitude) -> float:
        """Standard deviation (m or rad) of one step at `amplitude` (V) about kappa * A."""
        return math.sqrt(_kalman.step_q(self.kappa, amplitude, False, self.repeatability, self.nonlinearity,
                                        self.threshold, 0.0))

    # ------------------------------------------------------------ drive
    def add_drive(self, t0, t1, drive):
        """Record that `drive` (a Sawtooth: coarse; anything else: U in stick) runs on (t0, t1] (s)."""
        self._drives.add(t0, t1, drive)

    # ------------------------------------------------------------ handovers
    def _to_coarse(self, rec):
        f = self.fine_kf
        H = f.H * np.r_[np.ones(f.dim_x - 1), 0.0]  # dg read at U = 0
        c = self.coarse_kf
        # a coarse drive starts at U = 0: the position is b + s c x_s (x_s ~ 0 at rest)
        c.x[0, 0] = (H @ f.x).item()
        c.P[0, :] = 0.0
        c.P[:, 0] = 0.0
        c.P[0, 0] = (H @ f.P @ H.T).item()
        # the gain learnt in stick carries on; once learnt (variance halved), the coarse filter's start too
        learnt = f.P[-1, -1] <= 0.5 * self._gf_var
        self._gf, self._gf_var = self._gf + float(f.x[-1, 0]), float(f.P[-1, -1])
        if learnt:
            c.x[2, 0] = self._gf
            c.P[2, :] = c.P[:, 2] = 0.0
            c.P[2, 2] = self._gf_var
        self.kind = "coarse"
        self._coarse = rec
        self._coarse_i = self._drives.index(rec)
        self._steps_done = 0
        self._after_rest = True

    def _next_coarse(self, rec):
        # consecutive coarse drives: finish the old one's steps, keep the covariances
        old = self._coarse
        self._apply_steps(old[2], n_periods(old))
        self._coarse = rec
        self._coarse_i = self._drives.index(rec)
        self._steps_done = 0

    def _apply_steps(self, d, upto):
        done = self._steps_done
        self._steps_done, self._after_rest = self._filters.coarse_steps(
            self.coarse_kf, self.effective_amplitude(d.amplitude) * d.direction,
            self.effective_amplitude(d.amplitude), done, int(upto), self._after_rest,
            *self._step_noise)
        self.n_steps += self._steps_done - done

    @property
    def _step_noise(self):
        return self.repeatability, self.nonlinearity, self.threshold, self.first_step, self.kappa_walk

    def _to_fine(self, t):
        c = self.coarse_kf
        rec = self._coarse
        d = rec[2]
        # the last skid of the coarse span may still run when the fine record starts
        self._skid_until = rec[1] + max(self.skid_time - d.lull, 0.0) if d.direction == 1 else -math.inf
        self._apply_steps(rec[2], n_periods(rec))
        f = self.fine_kf
        f.x[:] = 0.0
        f.x[0, 0] = c.x[0, 0]
        f.P[:] = 0.0
        f.P[0, 0] = c.P[0, 0]
        f.P[-1, -1] = self._gf_var
        self._set_scale(self._gf / self.g_model)
        self.kind = "fine"
        self._coarse = None
        self.k = last_sample(t, self.dt)
        self.t = t

    # ------------------------------------------------------------ readings
    def process(self, t, z):
        """Feed readings z (m or rad; NaN = lost) taken at the sample times t (s), in time order.

        Parameters
        ----------
        t : array_like, shape (n,)
            Sample instants (s), on the sensor's grid, increasing, each
            inside a drive already recorded with :meth:`add_drive`.
        z : array_like, shape (n,)
            Readings; NaN for a lost sample (the filter only predicts).
        """
        t = np.asarray(t, dtype=float)
        z = np.asarray(z, dtype=float)
        i, n = 0, t.size
        while i < n:
            rec = self._drives[self._drives.at(t[i])]
            j = max(int(np.searchsorted(t, rec[1] + 1e-13, side="right")), i + 1)  # the readings in rec
            if isinstance(rec[2], Sawtooth):
                if self.kind == "fine":
                    self._predict_fine(rec[0])
                    self._to_coarse(rec)
                elif self._coarse is not rec:
                    self._next_coarse(rec)
                self._process_coarse(rec, t[i:j], z[i:j])
            else:
                if self.kind == "coarse":
                    self._to_fine(rec[0])
                self._process_fine(t[i:j], z[i:j])
            i = j

    def _process_coarse(self, rec, t, z):
        t0, t1, d = rec
        if not t.size:
            return
        U = np.asarray(d(t), dtype=float).reshape(-1)
        a = self.effective_amplitude(d.amplitude)
        logs = tuple(np.empty(t.size) for _ in range(3))  # per stick segment: t, x0 + g U, var(x0)
        done = self._steps_done
        self._steps_done, self._after_rest, skipped, lost, used, n_log = self._filters.coarse_readings(
            self.coarse_kf, self.R, t, z, U, period_args(d, t0, self.skid_time), a * d.direction, a, done,
            self._after_rest, *self._step_noise, *logs)
        self.n_steps += self._steps_done - done
        self.n_skipped += skipped
        self.n_lost += lost
        self.n_updates += used
        self._log_many(*(v[:n_log] for v in logs))  # as the position at each segment's last reading
        self.t = float(t[-1])

    def _predict_fine(self, t):
        """Advance the fine filter sample by sample to the last sample instant <= t."""
        k_end = last_sample(t, self.dt)
        if k_end > self.k:
            self._fine_span(self._drives.voltage_grid(self.k, k_end, self.dt), self.k, _NO_READINGS, _NO_READINGS.astype(float), k_end)
        self.t = max(self.t, t)

    def _fine_span(self, u, k0, ks, z, k_end):
        """The fine filter over readings z at samples ks, then predictions to k_end; returns the log."""
        log_x, log_v = np.empty(ks.size), np.empty(ks.size)
        self.k, used, lost = self._filters.fine_span(
            self.fine_kf, self._Qstick, self.drift**2 * self.dt, 0.0, self.dt, self._d, u, k0,
            self.k, ks, z, k_end, log_x, log_v)
        self.n_updates += used
        self.n_lost += lost
        return log_x, log_v

    def _process_fine(self, t, z):
        if not t.size:
            return
        if t[0] <= self._skid_until + 1e-13:  # the times increase: the first is a skid reading if any is
            skid = t <= self._skid_until + 1e-13
            z = np.where(skid, np.nan, z)  # predicted through, not integrated as stick readings
            self.n_skipped += int(np.count_nonzero(skid))
            self.n_lost -= int(np.count_nonzero(skid))  # skipped, not lost
        ks, _ = on_grid(t, self.dt)
        k0 = min(self.k, int(ks[0]))
        self._log_many(t, *self._fine_span(self._drives.voltage_grid(k0, int(ks[-1]), self.dt), k0, ks, z, -1))
        self.t = float(t[-1])

    def _log_many(self, t, x, var):
        self.log_t.extend(t.tolist())
        self.log_x.extend(x.tolist())
        self.log_s.extend(np.sqrt(np.maximum(var, 0.0)).tolist())

    # ------------------------------------------------------------ estimate
    def estimate(self, t=None, U=None):
        """Estimated position (m or rad) at time `t` (s) and its standard deviation.

        The filter holds the estimate at its last reading; the readings since
        are still on their way (latency). The drives recorded since then are
        known: their skids are predicted with the learnt kappa and, when the
        present voltage `U` (V) is given, the stick position moves by
        ``fine_gain * U``. Without `U` the estimate is at the filter's own
        voltage (coarse: U = 0).

        Returns
        -------
        (float, float)
        """
        g = self.fine_gain
        c = self.coarse_kf
        if self.kind == "coarse":
            x0 = float(c.x[0, 0])
            var = float(c.P[0, 0])
            r_now = self._coarse_i
            done, u_then = self._steps_done, 0.0
        else:
            f = self.fine_kf
            u_then = self._drives.voltage(self.t) if self._drives else 0.0
            H = np.concatenate((f.H[:, :-1], [[u_then]]), axis=1)  # the gain error dg read at that voltage
            x0 = (H @ f.x).item() + self._d * u_then - g * u_then
            var = (H @ f.P @ H.T).item()
            r_now = self._drives.at(self.t) if self._drives else 0
            done = 0
        if t is not None and self._drives:
            # skids commanded after the filter's time: the current coarse record's rest, then later ones
            for r in range(r_now, len(self._drives)):
                t0, t1, d = self._drives[r]
                if t0 >= t - 1e-13:
                    break
                if not isinstance(d, Sawtooth):
                    continue
                n = steps_before(d, t0, min(t, t1))[0] - (done if r == r_now else 0)
                if n > 0:
                    A = self.effective_amplitude(d.amplitude) * d.direction
                    x0 += n * self.kappa * A
                    var += n * self.step_std(abs(A)) ** 2 + (n * A) ** 2 * c.P[1, 1]
        x = x0 + g * (u_then if U is None else U)
        return x, math.sqrt(max(var, 0.0))
