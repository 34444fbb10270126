"""Kalman observer of one degree of freedom (x or theta) from the position sensor.

One :class:`AxisObserver` per mode runs two filterpy Kalman filters and
hands the estimate from one to the other when the drive changes kind.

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
sampled at the sensor period for a piecewise-linear U (exact for the ramps
the controller sends, and equal to
:func:`stickskid_ctrl.analysis.linear.discrete_stick_model` for a held U), plus a
bias state: the contact-centre position (the alumina position at U = 0),

    [b, phi, phi_dot, dx_C, dx_C_dot],   z = b + s * (c @ x_s + d U),

with ``s = g_hat / g_model`` the fine gain learnt by the coarse filter.

**Noise matrices**, each a physical statement:

* R = noise^2 + LSB^2 / 12: the sensor (see :class:`~stickskid_ctrl.positioning.sensor.PositionSensor`);
* b: a random walk of intensity ``drift`` (m/sqrt(s)): thermal drift and
  creep of the rest position; plus ``(sigma_g * dU)^2`` per sample, the
  position error of a voltage change dU made with a fine gain known to
  sigma_g;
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
(5, 3)
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg
from filterpy.kalman import KalmanFilter

from .._validate import check_real
from ..analysis.linear import linearize_stick, stick_state_names
from ..analysis.steps import analytic_step_gain, analytic_threshold
from ..model.params import check_mode, check_params
from ..sim.drive import Sawtooth

__all__ = ["FineModel", "fine_model", "AxisObserver"]


# --------------------------------------------------------------- models
def _expm_balanced(M):
    # The stick matrices span some 30 decades (phi'' ~ 1e15 phi against
    # dx_C' = dx_C_dot): balance before scaling-and-squaring, as linear.py does.
    Mb, T = scipy.linalg.matrix_balance(M, permute=False)
    d = np.diag(T)
    return scipy.linalg.expm(Mb) * d[:, None] / d[None, :]


@dataclass(frozen=True)
class FineModel:
    """The stick model sampled for a piecewise-linear voltage.

    Over a sample interval of ``dt`` on which U(t) = U_k + r tau,

        x_s[k+1] = Phi x_s[k] + Gamma0 U_k + Gamma1 r,
        position = c @ x_s + d U    (relative to the contact centre),

    exact for the linear stick model. ``Gamma0`` is the zero-order-hold
    input matrix (:func:`stickskid_ctrl.analysis.linear.discrete_stick_model`).

    Attributes
    ----------
    Phi : ndarray, shape (n, n)
    Gamma0 : ndarray, shape (n,)
        Per volt (state units / V).
    Gamma1 : ndarray, shape (n,)
        Per volt per second of slope (state units s / V).
    c : ndarray, shape (n,)
        Position row (m or rad per state unit).
    d : float
        Direct term (m/V or rad/V): non-zero for a static transversal effect.
    dc_gain : float
        Static position per volt (m/V or rad/V): the push-pull residual.
    dt : float
        Sample interval (s).
    state_names : tuple of str
    mode : str
    """

    Phi: np.ndarray
    Gamma0: np.ndarray
    Gamma1: np.ndarray
    c: np.ndarray
    d: float
    dc_gain: float
    dt: float
    state_names: tuple
    mode: str


def fine_model(params, mode, dt):
    """The linear stick model (about U = 0) sampled at `dt` for ramps of U.

    Built from :func:`stickskid_ctrl.analysis.linear.linearize_stick`: the
    exponential of the augmented matrix [[A, B, 0], [0, 0, 1], [0, 0, 0]] dt
    of the state, the voltage and its slope gives Phi, Gamma0 and Gamma1 at
    once.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    dt : float
        Sample interval (s), positive.

    Returns
    -------
    FineModel

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> m = fine_model(Parameters.dynamic(), "linear", 20e-6)
    >>> m.state_names, f"{m.dc_gain * 1e9:.4f} nm/V"
    (('phi', 'phi_dot', 'dx_C', 'dx_C_dot'), '0.0400 nm/V')
    """
    check_params(params)
    mode = check_mode(mode)
    dt = check_real("dt", dt, "positive", unit="s")
    G = linearize_stick(params, mode)
    n = G.nstates
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = G.A * dt
    M[:n, n] = G.B[:, 0] * dt
    M[n, n + 1] = dt
    E = _expm_balanced(M)
    return FineModel(
        Phi=E[:n, :n].copy(),
        Gamma0=E[:n, n].copy(),
        Gamma1=E[:n, n + 1].copy(),
        c=np.asarray(G.C[0], dtype=float).copy(),
        d=float(G.D[0, 0]),
        dc_gain=float(control.dcgain(G)[0, 0]),
        dt=float(dt),
        state_names=tuple(stick_state_names(params)),
        mode=mode,
    )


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

    Attributes
    ----------
    coarse_kf, fine_kf : filterpy.kalman.KalmanFilter
        The two filters (``x``, ``P``, ``K`` ... as filterpy keeps them).
    model : FineModel
    kind : {"fine", "coarse"}
        Which filter holds the estimate now.
    """

    def __init__(self, params, mode, sensor, *, kappa=None, threshold=None, q33_uncertainty=0.1,
                 kappa_uncertainty=0.02, gain_uncertainty=0.1, drift=None, amplifier_noise=0.01,
                 repeatability=2e-4, nonlinearity=0.05, kappa_walk=1e-5, first_step=0.02, initial_std=None):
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

        # coarse filter: x0, kappa, g; prior correlated through q33 (kappa and
        # the rs q33 d33 / ri part of g both scale with q33)
        dk_dq = self.kappa0  # per unit relative change of q33
        dg_dq = analytic_step_gain(params, self.mode)
        J = np.array([dk_dq, dg_dq])
        Pkg = q33_uncertainty**2 * np.outer(J, J) + np.diag(
            [(kappa_uncertainty * self.kappa0) ** 2, (gain_uncertainty * abs(g0)) ** 2])
        ckf = KalmanFilter(dim_x=3, dim_z=1)
        ckf.x = np.array([[0.0], [self.kappa0], [g0]])
        ckf.P = np.zeros((3, 3))
        ckf.P[0, 0] = x_std**2
        ckf.P[1:, 1:] = Pkg
        ckf.R = np.array([[self.R]])
        self.coarse_kf = ckf

        # fine filter: b and the stick states
        n = self.model.Phi.shape[0]
        fkf = KalmanFilter(dim_x=n + 1, dim_z=1, dim_u=2)
        fkf.F = scipy.linalg.block_diag(1.0, self.model.Phi)
        fkf.B = np.zeros((n + 1, 2))
        fkf.B[1:, 0] = self.model.Gamma0
        fkf.B[1:, 1] = self.model.Gamma1
        fkf.x = np.zeros((n + 1, 1))
        fkf.P = np.zeros((n + 1, n + 1))
        fkf.P[0, 0] = x_std**2
        fkf.R = np.array([[self.R]])
        self.fine_kf = fkf
        self._Qstick = self.amplifier_noise**2 * np.outer(self.model.Gamma0, self.model.Gamma0)
        self._set_scale(1.0)
        self._Q_held = self._fine_Q(0.0)

        self.kind = "fine"
        self.t = 0.0  # time of the estimate held by the active filter
        self.k = 0  # sample index of the fine filter's time
        self._drives = []  # (t0, t1, drive), in time order, contiguous
        self._t1s = []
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
        self.fine_kf.H = np.concatenate(([1.0], s * self.model.c)).reshape(1, -1)
        self._d = s * self.model.d

    def _fine_Q(self, dU):
        n = self.model.Phi.shape[0]
        Q = np.zeros((n + 1, n + 1))
        sg = math.sqrt(max(self.coarse_kf.P[2, 2], 0.0))
        Q[0, 0] = self.drift**2 * self.dt + (sg * dU) ** 2
        Q[1:, 1:] = self._Qstick
        return Q

    def fine_matrices(self):
        """(F, G, H, Qw, R) of the fine filter while U is held: the LTI model of :func:`control.dlqe`.

        x[k+1] = F x[k] + G w[k], z[k] = H x[k] + v[k], with w = (drift
        increment of b, amplifier voltage noise), E[w w'] = Qw and E[v v'] = R.
        """
        n = self.model.Phi.shape[0]
        G = np.zeros((n + 1, 2))
        G[0, 0] = 1.0
        G[1:, 1] = self.model.Gamma0
        Qw = np.diag([self.drift**2 * self.dt, self.amplifier_noise**2])
        return self.fine_kf.F.copy(), G, self.fine_kf.H.copy(), Qw, np.array([[self.R]])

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
        """Learnt position per volt in stick (m/V or rad/V)."""
        return float(self.coarse_kf.x[2, 0])

    @property
    def fine_gain_std(self) -> float:
        return math.sqrt(max(self.coarse_kf.P[2, 2], 0.0))

    def step_std(self, amplitude) -> float:
        """Standard deviation (m or rad) of one step at `amplitude` (V) about kappa * A."""
        A = abs(amplitude)
        return self.kappa * A * (self.repeatability + self.nonlinearity * (self.threshold / A) ** 2)

    # ------------------------------------------------------------ drive
    def add_drive(self, t0, t1, drive):
        """Record that `drive` (a Sawtooth: coarse; anything else: U in stick) runs on (t0, t1] (s)."""
        if self._drives and abs(self._drives[-1][1] - t0) > 1e-12:
            raise ValueError(f"drives must be contiguous: the last ends at {self._drives[-1][1]!r} s, not {t0!r} s")
        if not t1 > t0:
            raise ValueError(f"`t1` = {t1!r} s must be after `t0` = {t0!r} s")
        self._drives.append((float(t0), float(t1), drive))
        self._t1s.append(float(t1))

    def _record(self, t):
        """Index of the drive record containing t: t0 < t <= t1 (the first one for t <= its t0)."""
        i = bisect.bisect_left(self._t1s, t - 1e-13)
        return min(i, len(self._drives) - 1)

    def _u_fine(self, t):
        # U (V) seen by the fine filter: coarse records (and the time before the
        # first record) count as 0 V, where every sawtooth period starts and ends
        t0, t1, d = self._drives[self._record(t)]
        if isinstance(d, Sawtooth) or t <= t0 - 1e-13:
            return 0.0
        return float(d(min(t, t1)))

    @staticmethod
    def _steps_before(d, t0, t):
        """Skids of the Sawtooth d (started at t0) that precede time t, and whether t is blanked.

        Forward, the skid is the abrupt fall at the end of the ramp; reverse,
        the abrupt rise at the start of the period. Readings during the
        abrupt slope and the lull after it are blanked.
        """
        P = d.period
        j = max(math.ceil((t - t0) / P - 1e-9) - 1, 0)  # period holding t, tau in (0, P]
        tau = t - t0 - j * P
        if d.direction == 1:
            if tau <= d.ramp_time + 1e-12:
                return j, False
            if tau >= P - 1e-12:
                return j + 1, False
            return j + 1, True
        return j + 1, tau <= d.fall_time + d.lull + 1e-12

    @staticmethod
    def _n_periods(rec):
        t0, t1, d = rec
        return int(round((t1 - t0) / d.period))

    # ------------------------------------------------------------ handovers
    def _to_coarse(self, rec):
        f = self.fine_kf
        H = f.H
        c = self.coarse_kf
        # a coarse drive starts at U = 0: the position is b + s c x_s (x_s ~ 0 at rest)
        c.x[0, 0] = (H @ f.x).item()
        c.P[0, :] = 0.0
        c.P[:, 0] = 0.0
        c.P[0, 0] = (H @ f.P @ H.T).item()
        self.kind = "coarse"
        self._coarse = rec
        self._coarse_i = self._drives.index(rec)
        self._steps_done = 0
        self._after_rest = True

    def _next_coarse(self, rec):
        # consecutive coarse drives: finish the old one's steps, keep the covariances
        old = self._coarse
        self._apply_steps(old[2], self._n_periods(old))
        self._coarse = rec
        self._coarse_i = self._drives.index(rec)
        self._steps_done = 0

    def _apply_steps(self, d, upto):
        c = self.coarse_kf
        while self._steps_done < upto:
            F = np.eye(3)
            F[0, 1] = d.amplitude * d.direction
            Q = np.zeros((3, 3))
            Q[0, 0] = self.step_std(d.amplitude) ** 2
            if self._after_rest:
                Q[0, 0] += (self.first_step * self.kappa * d.amplitude) ** 2
                self._after_rest = False
            Q[1, 1] = (self.kappa_walk * self.kappa) ** 2
            c.predict(F=F, Q=Q)
            self._steps_done += 1
            self.n_steps += 1

    def _to_fine(self, t):
        c = self.coarse_kf
        rec = self._coarse
        self._apply_steps(rec[2], self._n_periods(rec))
        f = self.fine_kf
        f.x[:] = 0.0
        f.x[0, 0] = c.x[0, 0]
        f.P[:] = 0.0
        f.P[0, 0] = c.P[0, 0]
        self._set_scale(self.fine_gain / self.g_model)
        self._Q_held = self._fine_Q(0.0)
        self.kind = "fine"
        self._coarse = None
        self.k = int(math.floor(t / self.dt + 1e-9))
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
            r = self._record(t[i])
            rec = self._drives[r]
            j = i
            while j < n and t[j] <= rec[1] + 1e-13:
                j += 1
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
        c = self.coarse_kf
        if not t.size:
            return
        U = np.asarray(d(t), dtype=float).reshape(-1)
        nst = np.empty(t.size, dtype=np.int64)
        use = np.empty(t.size, dtype=bool)
        for i, ti in enumerate(t):
            nst[i], blank = self._steps_before(d, t0, ti)
            use[i] = not blank
        self.n_skipped += int(np.count_nonzero(~use))
        finite = np.isfinite(z)
        self.n_lost += int(np.count_nonzero(use & ~finite))
        use &= finite
        # readings sharing a stick segment see the same x0: one update with all of them
        for n_seg in np.unique(nst[use]):
            sel = use & (nst == n_seg)
            self._apply_steps(d, int(n_seg))
            m = int(np.count_nonzero(sel))
            H = np.zeros((m, 3))
            H[:, 0] = 1.0
            H[:, 2] = U[sel]
            c.update(z[sel].reshape(m, 1), R=np.eye(m) * self.R, H=H)
            self.n_updates += m
            # logged as the position at the segment's last reading, x0 + g U
            self._log(float(t[sel][-1]), float(c.x[0, 0] + c.x[2, 0] * U[sel][-1]), c.P[0, 0])
        self._apply_steps(d, self._steps_before(d, t0, t[-1])[0])
        self.t = float(t[-1])

    def _u_grid(self, k0, k1):
        """U (V) seen by the fine filter at the sample instants k0 * dt ... k1 * dt."""
        ks = np.arange(k0, k1 + 1)
        tt = ks * self.dt
        u = np.zeros(ks.size)
        r0 = self._record(tt[0])
        r1 = self._record(tt[-1])
        for r in range(r0, r1 + 1):
            t0, t1, d = self._drives[r]
            if isinstance(d, Sawtooth):
                continue  # coarse drives start and end at 0 V
            m = (tt > t0 - 1e-13) & (tt <= t1 + 1e-13)
            if np.any(m):
                u[m] = d(np.minimum(tt[m], t1))
        return u

    def _predict_steps(self, u):
        """Predict the fine filter over len(u) - 1 samples with U ramping between the values u (V)."""
        f = self.fine_kf
        for i in range(u.size - 1):
            du = float(u[i + 1] - u[i])
            Q = self._Q_held if du == 0.0 else self._fine_Q(du)
            f.predict(u=np.array([[u[i]], [du / self.dt]]), Q=Q)
            self.k += 1

    def _predict_fine(self, t):
        """Advance the fine filter sample by sample to the last sample instant <= t."""
        k_end = int(math.floor(t / self.dt + 1e-9))
        if k_end > self.k:
            self._predict_steps(self._u_grid(self.k, k_end))
        self.t = max(self.t, t)

    def _process_fine(self, t, z):
        f = self.fine_kf
        if not t.size:
            return
        ks = np.rint(t / self.dt).astype(np.int64)
        k0 = min(self.k, int(ks[0]))
        u = self._u_grid(k0, int(ks[-1]))
        for ti, ki, zi in zip(t, ks, z):
            if ki > self.k:
                self._predict_steps(u[self.k - k0: ki - k0 + 1])
            if math.isfinite(zi):
                f.update(np.array([[zi - self._d * u[ki - k0]]]))
                self.n_updates += 1
            else:
                self.n_lost += 1
            self.t = float(ti)
            H = f.H
            self._log(self.t, (H @ f.x).item() + self._d * u[ki - k0], (H @ f.P @ H.T).item())

    def _log(self, t, x, var):
        self.log_t.append(t)
        self.log_x.append(x)
        self.log_s.append(math.sqrt(max(var, 0.0)))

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
            H = f.H
            u_then = self._u_fine(self.t) if self._drives else 0.0
            x0 = (H @ f.x).item() + self._d * u_then - g * u_then
            var = (H @ f.P @ H.T).item()
            r_now = self._record(self.t) if self._drives else 0
            done = 0
        if t is not None and self._drives:
            # skids commanded after the filter's time: the current coarse record's rest, then later ones
            for r in range(r_now, len(self._drives)):
                t0, t1, d = self._drives[r]
                if t0 >= t - 1e-13:
                    break
                if not isinstance(d, Sawtooth):
                    continue
                n = self._steps_before(d, t0, min(t, t1))[0] - (done if r == r_now else 0)
                if n > 0:
                    A = d.amplitude * d.direction
                    x0 += n * self.kappa * A
                    var += n * self.step_std(d.amplitude) ** 2 + (n * A) ** 2 * c.P[1, 1]
        x = x0 + g * (u_then if U is None else U)
        return x, math.sqrt(max(var, 0.0))
