"""Identify the layer's a1, b1, a2, b2 (and q31, q33) from a logged response.

The model of an experiment (:func:`linear_model`) is the plant's stick phase
linearised about phi = 0 (:func:`stickskid_ctrl.model.plant.stick_matrices`) for
the experiment's condition (:func:`stickskid_ctrl.ident.experiment.plant_parameters`:
J = J_C when free, the stick inertia on the spindle), with outputs

* phi, and dz = ri sin(phi) ~ ri phi (6);
* dx_C, the state of the transversal effect (5), which sees phi'' through
  sigma = -J phi'' / (2 ri S);
* x or theta, the alumina position (46) or angle (25), linearised.

In that model the axial mode has the apparent coefficient a2 + k0 J / ri
(docs/model.md §6): the hemisphere's inertia is known from the geometry, so a2 is
the layer's own.

The record is taken to start at rest at U[0] (the equilibrium of that
voltage) and U to move between samples as ``record.input_hold`` says; the
model is then propagated exactly (first- or zero-order hold, modal form).

The fit, :func:`identify_piezo`:

1. A linear first estimate, per measured channel: a discrete-time ARX
   (equation-error) fit refined by Steiglitz-McBride iterations (equation
   error on data prefiltered by the current denominator, which removes the
   bias that sensor noise gives plain ARX); its poles give each mode's
   apparent frequency and damping, hence a1, b1, a2, b2 (and the static
   gains give q31, q33).
2. Output-error least squares (:func:`scipy.optimize.least_squares`) on the
   simulated response, in the logarithms of the fitted values, every channel
   weighted by its residual standard deviation (re-estimated once).
3. Standard errors from the Jacobian at the optimum and the residual
   variance, cov = s^2 (J^T J)^-1; 95 % intervals exp(ln v +- 1.96 se);
   NRMSE fit (100 (1 - norm(y - y_sim) / norm(y - mean y))) per channel on the
   estimation part and on held-out validation data; residual
   autocorrelation (Ljung-Box).

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.ident.experiment import Experiment, simulate_experiment
>>> truth = Parameters.dynamic()
>>> rec = simulate_experiment(truth, Experiment(duration=0.4e-3), seed=3)
>>> res = identify_piezo(rec, Parameters.paper())
>>> (f1, z1), (f2, z2) = res.params.layer_frequencies()
>>> bool(abs(f1 / 1e6 - 1) < 0.01 and abs(f2 / 5e5 - 1) < 0.01 and abs(z2 / 0.005 - 1) < 0.1)
True
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal
import scipy.stats

from ..model.params import Parameters, check_params
from ..model.plant import position_partials, stick_matrices
from ..sim.lti import modal_form, ramp_hold
from .dataio import SIGNALS, ResponseRecord, check_condition
from .experiment import plant_parameters

__all__ = [
    "FITTABLE",
    "ParameterEstimate",
    "PiezoIdentification",
    "ResidualDiagnostics",
    "identify_piezo",
    "linear_model",
    "nrmse_fit",
    "simulate_model",
]

#: Names identify_piezo can fit.
FITTABLE = ("a1", "b1", "a2", "b2", "q31", "q33")
_UNITS = {"a1": "s^2", "b1": "s", "a2": "s^2", "b2": "s", "q31": "-", "q33": "-",
          "f1": "Hz", "zeta1": "-", "f2": "Hz", "zeta2": "-"}
_AXIAL = ("phi", "dz")  # see the axial mode only
_TRANSVERSAL = ("dx_C",)  # mostly the transversal mode
_MIXED = ("x", "theta")  # both
_Z95 = scipy.stats.norm.ppf(0.975)
#: Shortest record accepted, in periods of the slowest mode.
MIN_PERIODS = 10
#: A resonance estimated above this fraction of the sample rate may be an alias.
_ALIAS_GUARD = 0.48


# ================================================================ the model
def linear_model(params, condition, signals):
    """The continuous-time linear model (A, B, C) of an experiment.

    Parameters
    ----------
    params : Parameters
    condition : dict
        ``{"kind": "free"}`` or ``{"kind": "stick", "mode": ...}``.
    signals : sequence of str
        Measured signals, rows of C.

    Returns
    -------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n,)
    C : ndarray, shape (len(signals), n)
        dx/dt = A x + B U, y = C x, with the states of
        :func:`~stickskid_ctrl.model.plant.stick_matrices` (phi, phi_dot, then
        dx_C, dx_C_dot as the transversal effect's order allows), SI units.

    Raises
    ------
    ValueError
        When a transversal signal is asked of a layer with no transversal
        dynamics (a1 = b1 = 0: dx_C is then no state).

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> A, B, C = linear_model(Parameters.dynamic(), {"kind": "free"}, ["dz"])
    >>> f = np.abs(np.linalg.eigvals(A)) / (2 * np.pi)
    >>> [round(float(v) / 1e3, 1) for v in sorted(set(np.round(f)))]   # kHz: 500 shifted by J_C, 1000
    [499.9, 1000.0]
    """
    condition = check_condition(condition)
    plant_p, mode = plant_parameters(params, condition)
    A, B = stick_matrices(plant_p, mode)[:2]
    n = A.shape[0]
    C = np.zeros((len(signals), n))
    for i, name in enumerate(signals):
        if name not in SIGNALS:
            raise ValueError(f"`signals` has {name!r}; known: {tuple(SIGNALS)}")
        if name != "phi" and name != "dz" and n < 3:
            raise ValueError(
                f"signal {name!r} needs the transversal effect's dynamics: `params` has a1 = b1 = 0; "
                "give a1, b1 > 0 or fit them"
            )
        if name == "phi":
            C[i, 0] = 1.0
        elif name == "dz":
            C[i, 0] = params.ri  # (6) linearised: dz = ri sin(phi) ~ ri phi
        elif name == "dx_C":
            C[i, 2] = 1.0
        else:
            if (name == "x") != (mode == "linear"):
                raise ValueError(f"signal {name!r} is not measured in {mode} mode")
            C[i, 0], C[i, 2] = _position_row(plant_p, mode)
    return A, B, C


def _position_row(plant_p, mode):
    # d(position)/d(phi) and d/d(dx_C) at rest: the plant's linearised (46) / (25)
    return position_partials(plant_p, mode)


def _phi_inertia_offset(params, condition):
    # k0 J / ri of the condition: with a2 = b2 = 0 the phi row of the stick
    # model is phi'' = -(ri / (k0 J)) phi + ..., so k0 J / ri = -1 / A[1, 0].
    A, _, _ = linear_model(dataclasses.replace(params, a2=0.0, b2=0.0), condition, ["phi"])
    return -1.0 / A[1, 0]


def simulate_model(params, condition, signals, U, sample_rate, *, input_hold="linear"):
    """Exact sampled response of :func:`linear_model`, from rest at U[0].

    Parameters
    ----------
    params : Parameters
    condition : dict
    signals : sequence of str
    U : array_like, shape (n,)
        Input samples (V).
    sample_rate : float
        Hz.
    input_hold : {"linear", "zero"}
        U linear between samples (first-order hold) or held (zero-order).

    Returns
    -------
    ndarray, shape (n, len(signals))
        SI units.
    """
    A, B, C = linear_model(params, condition, signals)
    return _propagate(A, B, C, np.asarray(U, dtype=float), 1.0 / float(sample_rate), input_hold)


def _propagate(A, B, C, u, ts, hold):
    # Time in units of ts and the balanced modal form keep it well
    # conditioned (A spans w^2 ~ 1e13 to 1 before scaling).
    lam, V, Vinv, cond = modal_form(A * ts)
    if cond > 1e10 or np.any(np.abs(lam) < 1e-12):
        return _propagate_loop(A, B, C, u, ts, hold)
    beta = Vinv @ (B * ts).astype(complex)
    c = C @ V
    el = np.exp(lam)
    g1 = np.where(np.abs(lam) > 1e-6, np.expm1(lam) / np.where(lam == 0, 1, lam), 1 + lam / 2) * beta
    g2 = np.where(np.abs(lam) > 1e-4, (np.expm1(lam) - lam) / np.where(lam == 0, 1, lam) ** 2,
                  0.5 + lam / 6) * beta
    z0 = -beta * u[0] / lam  # equilibrium at U[0]: dz/dt = lam z + beta u = 0
    Z = np.empty((u.size, lam.size), dtype=complex)
    for i in range(lam.size):
        if hold == "linear":  # z_k = e^lam z_{k-1} + (g1 - g2) u_{k-1} + g2 u_k
            b = [g2[i], g1[i] - g2[i]]
            zi = [z0[i] - g2[i] * u[0]]
        else:  # z_k = e^lam z_{k-1} + g1 u_{k-1}
            b = [0.0, g1[i]]
            zi = [z0[i]]
        Z[:, i] = scipy.signal.lfilter(b, [1.0, -el[i]], u.astype(complex), zi=zi)[0]
    # (einsum, not @: a BLAS call per run is slow when other processes hold the cores)
    return np.einsum("ki,ji->kj", Z, c).real


def _propagate_loop(A, B, C, u, ts, hold):
    # Fallback for a defective (repeated-mode) model: exact sampling, plain loop.
    Phi, G1, G2 = ramp_hold(A, B, ts)
    G2 = np.zeros_like(G1) if hold == "zero" else G2 / ts  # per step of U between samples
    x = -np.linalg.solve(A, B) * u[0]
    y = np.empty((u.size, C.shape[0]))
    for k in range(u.size):
        y[k] = C @ x
        if k + 1 < u.size:
            x = Phi @ x + (G1 - G2) * u[k] + G2 * u[k + 1]
    return y


def nrmse_fit(y, y_model):
    """Fit in percent, 100 (1 - ||y - y_model|| / ||y - mean(y)||): 100 is perfect, 0 the mean's."""
    y = np.asarray(y, dtype=float)
    den = np.linalg.norm(y - y.mean())
    return float(100.0 * (1.0 - np.linalg.norm(y - np.asarray(y_model, dtype=float)) / den)) if den > 0 else math.nan


# ======================================================= the linear estimate
def _regression(u, y, na):
    n = y.size
    cols = [-y[na - i:n - i] for i in range(1, na + 1)] + [u[na - j:n - j] for j in range(na + 1)]
    theta, *_ = np.linalg.lstsq(np.column_stack(cols), y[na:], rcond=None)
    return np.concatenate(([1.0], theta[:na])), theta[na:]


def _stabilise(a):
    r = np.roots(a)
    big = np.abs(r) >= 1.0
    if not np.any(big):
        return a
    r[big] = 0.999 / np.conj(r[big])
    return np.real(np.poly(r))


def steiglitz_mcbride(u, y, order, *, iterations=60):
    """Discrete-time model (a, b) of y from u by ARX then Steiglitz-McBride iterations.

    ``a[0] y_k + a[1] y_{k-1} + ... = b[0] u_k + b[1] u_{k-1} + ...`` with
    ``len(a) == len(b) == order + 1``; the numerator has the direct term
    that a first-order hold of the input brings. Both signals are scaled to
    unit standard deviation inside; the returned b is in units of y per u.
    """
    su, sy = np.std(u), np.std(y)
    uu, yy = (u - u[0]) / su, (y - y[0]) / sy
    a, b = _regression(uu, yy, order)
    for _ in range(iterations):
        a = _stabilise(a)
        uf = scipy.signal.lfilter([1.0], a, uu)
        yf = scipy.signal.lfilter([1.0], a, yy)
        a_new, b = _regression(uf, yf, order)
        done = np.max(np.abs(a_new - a)) < 1e-12
        a = a_new
        if done:
            break
    return _stabilise(a), b * sy / su


def _modes(a, ts):
    # Continuous modes (w rad/s, zeta) of the discrete poles, one per pair.
    z = np.roots(a)
    s = np.log(z.astype(complex)) / ts
    out = [(abs(v), -v.real / abs(v)) for v in s if v.imag > 0]
    return sorted(out)


def _dc_gain(a, b):
    return float(np.sum(b) / np.sum(a))


# ============================================================= the results
@dataclass(frozen=True)
class ParameterEstimate:
    """One estimated quantity.

    Attributes
    ----------
    name : str
    value : float
    stderr : float
        Standard error (same unit), from the linearised covariance.
    ci95 : tuple of float
        95 % interval ``exp(ln value -+ 1.96 stderr/value)`` (positive).
    unit : str
    """

    name: str
    value: float
    stderr: float
    ci95: tuple
    unit: str

    def covers(self, truth) -> bool:
        """True when `truth` lies in the 95 % interval."""
        return bool(self.ci95[0] <= truth <= self.ci95[1])


@dataclass(frozen=True)
class ResidualDiagnostics:
    """Whiteness of one channel's output-error residuals (estimation data).

    Attributes
    ----------
    channel : str
    lags : ndarray of int
        1 .. L.
    autocorrelation : ndarray
        Normalised autocorrelation of the residual at `lags`.
    bound : float
        1.96 / sqrt(N): the 95 % band of a white residual's autocorrelation.
    fraction_outside : float
        Share of lags outside +-bound (about 0.05 for white residuals).
    q_statistic, p_value : float
        Ljung-Box statistic over the lags and its chi-square p-value.
    cross_correlation : ndarray
        Normalised correlation of residual and input, lags 0 .. L.
    """

    channel: str
    lags: np.ndarray
    autocorrelation: np.ndarray
    bound: float
    fraction_outside: float
    q_statistic: float
    p_value: float
    cross_correlation: np.ndarray

    @property
    def white(self) -> bool:
        """True unless the Ljung-Box test rejects whiteness at the 1 % level."""
        return bool(self.p_value > 0.01)


def _diagnostics(channel, r, u, lags):
    r = r - r.mean()
    n = r.size
    uc = u - u.mean()
    nfft = 1 << (2 * n - 1).bit_length()
    R, Uf = np.fft.rfft(r, nfft), np.fft.rfft(uc, nfft)
    full = np.fft.irfft(R * np.conj(R), nfft)
    var = full[0]
    acf = full[1:lags + 1] / var
    q = n * (n + 2) * np.sum(acf**2 / (n - np.arange(1, lags + 1)))
    den = math.sqrt(var * float(np.sum(uc * uc))) or 1.0
    ccf = np.fft.irfft(R * np.conj(Uf), nfft)[:lags + 1] / den  # sum_k r[k + lag] u[k]
    bound = _Z95 / math.sqrt(n)
    return ResidualDiagnostics(
        channel=channel, lags=np.arange(1, lags + 1), autocorrelation=acf, bound=float(bound),
        fraction_outside=float(np.mean(np.abs(acf) > bound)), q_statistic=float(q),
        p_value=float(scipy.stats.chi2.sf(q, lags)), cross_correlation=ccf,
    )


@dataclass
class PiezoIdentification:
    """Result of :func:`identify_piezo`.

    Attributes
    ----------
    a1, b1, a2, b2, q31, q33 : float
        The fitted values (s^2, s, s^2, s, -, -); those not fitted keep the
        prior's value.
    fitted : tuple of str
        The names fitted.
    estimates : dict of str -> ParameterEstimate
        The fitted names and the layer's derived natural frequencies and
        damping ratios (f1, zeta1, f2, zeta2) when both of a mode's
        coefficients were fitted.
    stderr, ci95 : dict
        ``estimates`` by name: standard error and 95 % interval.
    covariance : ndarray, shape (p, p)
        Covariance of the logarithms of the fitted values.
    fit_estimation, fit_validation : dict of str -> float
        NRMSE fit (%) per measured signal on the estimation part and on the
        validation data (held-out tail or separate record).
    diagnostics : dict of str -> ResidualDiagnostics
    noise_std : dict of str -> float
        Residual standard deviation per signal (SI), an estimate of the
        sensor noise.
    params : Parameters
        The prior with the fitted values.
    initial : Parameters
        The linear (Steiglitz-McBride) first estimate.
    record, validation_record : ResponseRecord
    n_estimation : int
        Samples of `record` used for estimation (the rest validate, if no
        separate validation record was given).
    simulated, simulated_validation : dict of str -> ndarray
        The fitted model's response on the whole record and on the
        validation record (SI).
    nfev : int
    fit_time : float
        Wall time of the whole fit (s).
    success : bool
    message : str
    """

    a1: float
    b1: float
    a2: float
    b2: float
    q31: float
    q33: float
    fitted: tuple
    estimates: dict
    covariance: np.ndarray
    fit_estimation: dict
    fit_validation: dict
    diagnostics: dict
    noise_std: dict
    params: Parameters
    initial: Parameters
    record: ResponseRecord
    validation_record: ResponseRecord
    n_estimation: int
    simulated: dict
    simulated_validation: dict
    nfev: int
    fit_time: float
    success: bool
    message: str
    stderr: dict = field(init=False)
    ci95: dict = field(init=False)

    def __post_init__(self):
        self.stderr = {k: e.stderr for k, e in self.estimates.items()}
        self.ci95 = {k: e.ci95 for k, e in self.estimates.items()}

    def covers(self, truth) -> dict:
        """For each estimate, whether its 95 % interval holds the value in `truth` (Parameters)."""
        (f1, z1), (f2, z2) = truth.layer_frequencies()
        ref = {**truth.to_dict(), "f1": f1, "zeta1": z1, "f2": f2, "zeta2": z2}
        return {k: e.covers(ref[k]) for k, e in self.estimates.items()}

    def table(self) -> str:
        """The estimates, fits and whiteness tests as a text table."""
        lines = [f"{'':>6} {'value':>12} {'std err':>10}   {'95 % interval':<28} unit"]
        for k, e in self.estimates.items():
            ci = f"[{e.ci95[0]:.6g}, {e.ci95[1]:.6g}]"
            lines.append(f"{k:>6} {e.value:12.6g} {e.stderr:10.3g}   {ci:<28} {e.unit}")
        lines.append("")
        lines.append(f"{'signal':>6} {'fit est. %':>11} {'fit val. %':>11} {'noise std':>11} {'Ljung-Box p':>12}")
        for name in self.record.signal_names:
            d = self.diagnostics[name]
            lines.append(f"{name:>6} {self.fit_estimation[name]:11.2f} {self.fit_validation[name]:11.2f} "
                         f"{self.noise_std[name]:11.3g} {d.p_value:12.3g}{'' if d.white else '  (not white)'}")
        lines.append("")
        lines.append(f"{self.n_estimation} estimation samples, {self.nfev} model runs, {self.fit_time:.2f} s; "
                     f"{self.message}")
        return "\n".join(lines)

    def __str__(self):
        return self.table()

    def plot(self, fig=None, window=None):
        """Measured vs simulated, residuals and residual autocorrelation per signal; return the figure.

        `window` (s, s) limits the time axis of the left column (default:
        the first 20 us, so single oscillations show).
        """
        import matplotlib.pyplot as plt

        names = self.record.signal_names
        if fig is None:
            fig = plt.figure(figsize=(11, 2.6 * len(names)))
        axes = fig.subplots(len(names), 3, squeeze=False, gridspec_kw={"width_ratios": [3, 3, 2]})
        t = self.record.t - self.record.t[0]
        lo, hi = window if window is not None else (0.0, min(20e-6, t[-1]))
        sel = (t >= lo) & (t <= hi)
        for row, name in zip(axes, names):
            unit = SIGNALS[name][1]
            y, ys = self.record.signals[name], self.simulated[name]
            row[0].plot(t[sel] * 1e6, y[sel], ".", ms=3, label="measured")
            row[0].plot(t[sel] * 1e6, ys[sel], lw=0.8, label="fitted model")
            row[0].set_ylabel(f"{name} ({unit})")
            row[0].legend(loc="upper right", fontsize=7)
            row[1].plot(t * 1e6, y - ys, lw=0.3)
            row[1].axvline(t[self.n_estimation - 1] * 1e6, color="k", lw=0.8, ls="--")
            row[1].set_ylabel(f"residual ({unit})")
            d = self.diagnostics[name]
            row[2].bar(d.lags, d.autocorrelation, width=0.6)
            row[2].axhline(d.bound, color="r", lw=0.8)
            row[2].axhline(-d.bound, color="r", lw=0.8)
            row[2].set_ylabel("residual autocorr.")
        axes[-1, 0].set_xlabel("t (us)")
        axes[-1, 1].set_xlabel("t (us); dashed: end of estimation data")
        axes[-1, 2].set_xlabel("lag (samples)")
        fig.tight_layout()
        return fig


# =============================================================== the fit
def _check_record(rec, name):
    if not isinstance(rec, ResponseRecord):
        raise TypeError(f"`{name}` must be a ResponseRecord (see stickskid_ctrl.ident.dataio.read_record), "
                        f"got {type(rec).__name__}")


def _finite_freqs(params):
    return [f for f, _ in params.layer_frequencies() if math.isfinite(f)]


def identify_piezo(data, params=None, *, fit=None, gains=False, holdout=0.3, validation=None, lags=20,
                   max_nfev=200):
    """Fit a1, b1, a2, b2 (and optionally q31, q33) to a logged response.

    Parameters
    ----------
    data : ResponseRecord
        The record (:func:`~stickskid_ctrl.ident.dataio.read_record`,
        :func:`~stickskid_ctrl.ident.experiment.simulate_experiment`); it starts at
        rest at U[0].
    params : Parameters, optional
        The prior: geometry, material and contact (kept), layer values used
        only where not fitted, and its layer resonances (if any) guard the
        sampling. Default :meth:`Parameters.dynamic`.
    fit : sequence of str, optional
        Names to fit among :data:`FITTABLE`. Default: a2, b2 when an axial
        signal (phi, dz, x, theta) is measured, a1, b1 when a transversal
        one (dx_C, x, theta) is; plus the gains if `gains`.
    gains : bool
        Also fit the static gains: q33 with the axial, q31 with the
        transversal coefficients.
    holdout : float
        Fraction of the record kept at its end for validation, in [0, 0.9];
        ignored (0) when `validation` is given.
    validation : ResponseRecord, optional
        A separate record of the same condition and signals to validate on.
    lags : int
        Lags of the residual autocorrelation.
    max_nfev : int
        Most model runs of each least-squares pass.

    Returns
    -------
    PiezoIdentification

    Raises
    ------
    ValueError
        Constant input or signal (nothing to identify); a sample rate below
        twice the fastest resonance (from `params`, or estimated near the
        Nyquist frequency, where an alias cannot be told apart); an
        estimation record shorter than :data:`MIN_PERIODS` periods of the
        slowest mode (from `params` or the first estimate); a mode that no
        measured signal shows; bad arguments.
    TypeError
        For `data` or `validation` not a ResponseRecord, `params` not Parameters.
    """
    wall = time.perf_counter()
    _check_record(data, "data")
    if params is None:
        params = Parameters.dynamic()
    check_params(params)
    if validation is not None:
        _check_record(validation, "validation")
        if validation.condition != data.condition or validation.signal_names != data.signal_names:
            raise ValueError("`validation` must have the condition and signals of `data`: "
                             f"{validation.condition} {validation.signal_names} vs {data.condition} "
                             f"{data.signal_names}")
        holdout = 0.0
    if isinstance(holdout, bool) or not isinstance(holdout, (int, float)) or not 0 <= holdout <= 0.9:
        raise ValueError(f"`holdout` = {holdout!r} breaks the rule: must be a fraction in [0, 0.9]")
    if isinstance(lags, bool) or not isinstance(lags, int) or lags < 1:
        raise ValueError(f"`lags` = {lags!r} breaks the rule: must be a positive integer")
    names = data.signal_names
    cond = data.condition
    fs = data.sample_rate
    ts = 1.0 / fs
    has_axial = any(n in _AXIAL + _MIXED for n in names)
    has_trans = any(n in _TRANSVERSAL + _MIXED for n in names)
    if fit is None:
        fit = (["a2", "b2"] if has_axial else []) + (["a1", "b1"] if has_trans else [])
        if gains:
            fit += (["q33"] if has_axial else []) + (["q31"] if has_trans else [])
    else:
        fit = list(fit) if not isinstance(fit, str) else [fit]
        bad = [f for f in fit if f not in FITTABLE] + ([fit[0]] if len(set(fit)) != len(fit) else [])
        if bad or not fit:
            raise ValueError(f"`fit` = {fit!r} breaks the rule: distinct names among {FITTABLE}")
        if gains:
            fit += [g for g, ok in (("q33", has_axial), ("q31", has_trans)) if ok and g not in fit]
    fit = [f for f in FITTABLE if f in fit]
    n_all = data.t.size
    n_est = n_all - round(holdout * n_all)
    est = data.segment(0, n_est)
    val = validation if validation is not None else data

    # --- nothing to identify? --------------------------------------------
    u = est.U
    if not np.ptp(u) > 1e-12 * max(1.0, float(np.max(np.abs(u)))):
        raise ValueError(
            f"`data` has a constant input U = {float(u[0])!r} V over its estimation part: a constant voltage "
            "excites no dynamics, so there is nothing to identify"
        )
    for name in names:
        y = est.signals[name]
        if not np.ptp(y) > 0:
            raise ValueError(f"`data` signal {name!r} is constant ({float(y[0])!r}): no response to identify from")

    # --- sampling and length against the prior's resonances ---------------
    prior_f = _finite_freqs(params)
    duration = est.duration
    if prior_f:
        _check_sampling(max(prior_f), fs, "the resonance of `params`")
        _check_length(min(prior_f), duration, "the slowest resonance of `params`")

    # --- 1. the linear estimate --------------------------------------------
    modes = {}
    for name in names:
        y = est.signals[name]
        order = 4 if name in _MIXED else 2
        if est.t.size < 10 * order:
            raise ValueError(f"`data` has {est.t.size} estimation samples: too few to identify a model of "
                             f"order {order}")
        a, b = steiglitz_mcbride(u, y, order)
        modes[name] = (_modes(a, ts), _dc_gain(a, b))
    ax_src = next((n for n in names if n in _AXIAL), None)
    tr_src = next((n for n in names if n in _TRANSVERSAL), None)
    mx_src = next((n for n in names if n in _MIXED), None)
    want_ax = any(f in fit for f in ("a2", "b2"))
    want_tr = any(f in fit for f in ("a1", "b1"))
    ax_mode = modes[ax_src][0][-1] if ax_src and modes[ax_src][0] else None
    tr_mode = modes[tr_src][0][-1] if tr_src and modes[tr_src][0] else None
    assignments = [(ax_mode, tr_mode)]
    if mx_src is not None and (ax_mode is None or tr_mode is None):
        mm = modes[mx_src][0]
        if len(mm) >= 2:
            pick = mm[-2:]
            if ax_mode is not None:
                far = max(pick, key=lambda m: abs(m[0] - ax_mode[0]))
                assignments = [(ax_mode, far)]
            elif tr_mode is not None:
                far = max(pick, key=lambda m: abs(m[0] - tr_mode[0]))
                assignments = [(far, tr_mode)]
            else:
                assignments = [(pick[0], pick[1]), (pick[1], pick[0])]
        elif len(mm) == 1:
            assignments = [(mm[0], tr_mode) if ax_mode is None else (ax_mode, mm[0])]
    for what, want, idx, prior_ok in (("axial (a2, b2)", want_ax, 0, params.a2 > 0),
                                      ("transversal (a1, b1)", want_tr, 1, params.a1 > 0)):
        if want and all(asg[idx] is None for asg in assignments) and not prior_ok:
            raise ValueError(f"no measured signal shows a resonance of the {what} mode, and `params` has none "
                             "to start from: measure a signal that sees it")
    found = [m[0] / (2 * math.pi) for asg in assignments for m in asg if m is not None]
    for f in found:
        if f > _ALIAS_GUARD * fs:
            raise ValueError(
                f"a resonance estimated at {f:.4g} Hz lies at the Nyquist frequency {fs / 2:.4g} Hz of the "
                f"sample rate {fs:.4g} Hz: the true one may be above and aliased; sample at least twice as fast "
                "as the fastest resonance"
            )
    if found:
        _check_length(min(found), duration, "the slowest resonance estimated from the data")

    # Each discrete pole pair is also the image of resonances one sample rate
    # higher (aliases): try those too, so that data sampled too slowly show it.
    expanded = []
    for ax, tr in assignments:
        for ax_a in _aliases(ax, fs) if want_ax else [ax]:
            for tr_a in _aliases(tr, fs) if want_tr else [tr]:
                expanded.append((ax_a, tr_a))

    # initial parameter sets, one per mode assignment
    candidates = []
    for ax, tr in expanded:
        changes = {}
        if gains and "q33" in fit and ax_src is not None:
            # DC gain of phi is q33 d33 / ri (dz: ri times it): scale the prior's q33
            a0 = simulate_model(params, cond, [ax_src], np.ones(2), fs)[0, 0]
            changes["q33"] = max(params.q33 * modes[ax_src][1] / a0, 1e-6)
        if gains and "q31" in fit and tr_src is not None:
            p_tr = params if params.a1 > 0 or params.b1 > 0 else dataclasses.replace(params, a1=1e-14, b1=1e-10)
            a0 = simulate_model(p_tr, cond, [tr_src], np.ones(2), fs)[0, 0]
            ratio = modes[tr_src][1] / a0
            changes["q31"] = max(params.q31 * ratio, 1e-6)
        base = dataclasses.replace(params, **changes)
        if want_ax:
            w, z = ax if ax is not None else (1.0 / math.sqrt(params.a2 + _phi_inertia_offset(params, cond)), 0.01)
            delta = _phi_inertia_offset(base, cond)
            a2 = max(1.0 / w**2 - delta, 1e-3 / w**2)  # the apparent a2 less the hemisphere's part
            changes.update(a2=a2, b2=2 * max(z, 1e-4) / w)
        if want_tr:
            w, z = tr if tr is not None else (1.0 / math.sqrt(params.a1), 0.01)
            changes.update(a1=1.0 / w**2, b1=2 * max(z, 1e-4) / w)
        candidates.append(dataclasses.replace(params, **changes))

    # --- 2. output-error least squares -------------------------------------
    Y = np.column_stack([est.signals[n] for n in names])

    def build(theta, base):
        return dataclasses.replace(base, **{k: float(math.exp(v)) for k, v in zip(fit, theta)})

    def simulate_est(p):
        return simulate_model(p, cond, names, u, fs, input_hold=data.input_hold)

    def residual_rms(p):
        return np.sqrt(np.mean((Y - simulate_est(p)) ** 2, axis=0))

    costs = [float(np.sum((residual_rms(c) / np.std(Y, axis=0)) ** 2)) for c in candidates]
    best = int(np.argmin(costs))
    p0 = candidates[best]
    above = [m[0] / (2 * math.pi) for m in expanded[best] if m is not None and m[0] > math.pi * fs]
    if above:
        raise ValueError(
            f"the data are explained best by a resonance at {max(above):.4g} Hz, above the Nyquist frequency "
            f"{fs / 2:.4g} Hz: the sample rate {fs:.4g} Hz is below twice the fastest resonance, which aliases; "
            f"sample at {2 * max(above):.4g} Hz or more"
        )
    theta = np.array([math.log(getattr(p0, k)) for k in fit])
    scale = np.maximum(residual_rms(p0), 1e-3 * np.std(Y, axis=0))
    nfev = 0
    res = None
    for _ in range(3):  # reweight by the residual standard deviations, then refit
        s = scale.copy()

        def fun(th, s=s):
            try:
                p = build(th, p0)
            except ValueError:
                return np.full(Y.size, 1e6)
            return ((Y - simulate_est(p)) / s).ravel()

        res = scipy.optimize.least_squares(fun, theta, jac="3-point", x_scale=1.0, max_nfev=max_nfev,
                                           xtol=1e-12, ftol=1e-12, gtol=1e-12)
        nfev += res.nfev
        theta = res.x
        scale = np.maximum(residual_rms(build(theta, p0)), 1e-300)
        if np.allclose(scale, s, rtol=0.02):
            break
    p_fit = build(theta, p0)

    # --- 3. uncertainty, fit, diagnostics ----------------------------------
    J = res.jac
    dof = max(Y.size - theta.size, 1)
    s2 = 2.0 * res.cost / dof
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    good = sv > sv[0] * 1e-12
    cov = (vt[good].T / sv[good] ** 2) @ vt[good] * s2
    if not np.all(good):
        cov[:] = np.inf  # a direction the data do not determine
    se = np.sqrt(np.diag(cov))
    estimates = {}
    for i, k in enumerate(fit):
        estimates[k] = _estimate(k, theta[i], se[i])
    for mode_i, (ka, kb, kf, kz) in enumerate((("a1", "b1", "f1", "zeta1"), ("a2", "b2", "f2", "zeta2"))):
        if ka in fit and kb in fit:
            ia, ib = fit.index(ka), fit.index(kb)
            # ln f = -ln a / 2 - ln 2 pi and ln zeta = ln b - ln a / 2 - ln 2 (a = 1/w^2, b = 2 zeta/w)
            (f, z) = p_fit.layer_frequencies()[mode_i]
            gf = np.zeros(theta.size)
            gf[ia] = -0.5
            gz = np.zeros(theta.size)
            gz[ia], gz[ib] = -0.5, 1.0
            estimates[kf] = _estimate(kf, math.log(f), math.sqrt(gf @ cov @ gf))
            estimates[kz] = _estimate(kz, math.log(z), math.sqrt(gz @ cov @ gz))
    sim_all = simulate_model(p_fit, cond, names, data.U, fs, input_hold=data.input_hold)
    simulated = {n: sim_all[:, i] for i, n in enumerate(names)}
    fit_est = {n: nrmse_fit(est.signals[n], sim_all[:n_est, i]) for i, n in enumerate(names)}
    if validation is not None:
        sim_val = simulate_model(p_fit, cond, names, validation.U, validation.sample_rate,
                                 input_hold=validation.input_hold)
        simulated_val = {n: sim_val[:, i] for i, n in enumerate(names)}
        fit_val = {n: nrmse_fit(validation.signals[n], sim_val[:, i]) for i, n in enumerate(names)}
    else:
        simulated_val = simulated
        fit_val = {n: (nrmse_fit(data.signals[n][n_est:], sim_all[n_est:, i]) if n_est < n_all - 2 else math.nan)
                   for i, n in enumerate(names)}
    resid = Y - sim_all[:n_est]
    diagnostics = {n: _diagnostics(n, resid[:, i], u, lags) for i, n in enumerate(names)}
    noise_std = {n: float(np.std(resid[:, i])) for i, n in enumerate(names)}

    success = bool(res.success) and bool(np.all(np.isfinite(se)))
    message = "converged" if success else f"not converged or not determined: {res.message}"
    poor = [n for n in names if diagnostics[n].p_value < 1e-4 or not fit_est[n] > 50.0]
    if success and poor:
        success = False
        message = (f"the model does not explain {', '.join(poor)} (residuals far from white or fit below 50 %): "
                   "the intervals assume it does and are not to be trusted")
    f_fit = _finite_freqs(p_fit)
    if f_fit and max(f_fit) > _ALIAS_GUARD * fs:
        success, message = False, f"a fitted resonance {max(f_fit):.4g} Hz lies at the Nyquist frequency"
    return PiezoIdentification(
        a1=p_fit.a1, b1=p_fit.b1, a2=p_fit.a2, b2=p_fit.b2, q31=p_fit.q31, q33=p_fit.q33,
        fitted=tuple(fit), estimates=estimates, covariance=cov, fit_estimation=fit_est, fit_validation=fit_val,
        diagnostics=diagnostics, noise_std=noise_std, params=p_fit, initial=p0, record=data,
        validation_record=val, n_estimation=n_est, simulated=simulated, simulated_validation=simulated_val,
        nfev=int(nfev), fit_time=time.perf_counter() - wall, success=success, message=message,
    )


def _aliases(mode, fs):
    # (w, zeta) of the continuous poles that sampling at fs maps onto the same
    # discrete pole: the damped frequency shifted by +-2 pi fs, same decay rate.
    if mode is None:
        return [None]
    w, z = mode
    sigma, wd = z * w, w * math.sqrt(max(1.0 - z * z, 0.0))
    out = [mode]
    for wd_a in (2 * math.pi * fs - wd, 2 * math.pi * fs + wd):
        wa = math.hypot(sigma, wd_a)
        out.append((wa, sigma / wa))
    return out


def _estimate(name, log_value, se_log):
    v = math.exp(log_value)
    se_log = float(se_log)
    if math.isfinite(se_log) and _Z95 * se_log < 700:
        lo, hi = math.exp(log_value - _Z95 * se_log), math.exp(log_value + _Z95 * se_log)
    else:  # the data do not determine it
        lo, hi = 0.0, math.inf
    return ParameterEstimate(name=name, value=v, stderr=v * se_log, ci95=(lo, hi), unit=_UNITS[name])


def _check_sampling(f_max, fs, what):
    if fs < 2.0 * f_max:
        raise ValueError(
            f"the sample rate {fs:.4g} Hz is below twice {what}, {f_max:.4g} Hz: that resonance would alias "
            f"onto a wrong frequency; sample at {2 * f_max:.4g} Hz or more (five times is comfortable)"
        )


def _check_length(f_min, duration, what):
    if duration * f_min < MIN_PERIODS:
        raise ValueError(
            f"the estimation record lasts {duration:.4g} s, {duration * f_min:.3g} periods of {what} "
            f"({f_min:.4g} Hz): at least {MIN_PERIODS} periods are needed (and light damping needs more, about "
            "1/(zeta f) periods to show its decay); record longer"
        )
