"""The result of an identification: estimates with intervals, fits, residual tests."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.stats

from ..model.params import Parameters
from .dataio import SIGNALS, ResponseRecord

__all__ = ["ParameterEstimate", "PiezoIdentification", "ResidualDiagnostics", "nrmse_fit"]

UNITS = {"a1": "s^2", "b1": "s", "a2": "s^2", "b2": "s", "q31": "-", "q33": "-",
         "f1": "Hz", "zeta1": "-", "f2": "Hz", "zeta2": "-"}
Z95 = scipy.stats.norm.ppf(0.975)


def nrmse_fit(y, y_model):
    """Fit in percent, 100 (1 - ||y - y_model|| / ||y - mean(y)||): 100 is perfect, 0 the mean's."""
    y = np.asarray(y, dtype=float)
    den = np.linalg.norm(y - y.mean())
    return float(100.0 * (1.0 - np.linalg.norm(y - np.asarray(y_model, dtype=float)) / den)) if den > 0 else math.nan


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


def residual_diagnostics(channel, r, u, lags):
    """Autocorrelation, Ljung-Box test and input cross-correlation of residual `r` (see ResidualDiagnostics)."""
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
    bound = Z95 / math.sqrt(n)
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
    nuisances : dict of str -> ParameterEstimate
        The nuisance terms of the final model, by name: ``delay[dz]`` (s),
        ``bandwidth[dz]`` (Hz, the sensor's -3 dB frequency), ``offset[dz]``
        and ``drift[dz]`` (SI; the drift is the change over the estimation
        record), ``ar1[dz]`` .. (the noise model's coefficients,
        ``v_k = -a1 v_(k-1) - ... + w_k``), each with its interval; apart
        from the physical ``estimates``. Offsets, drifts and the initial
        state are intervals conditional on the other estimates.
    initial_state : ndarray or None
        The estimated state at the first sample less the rest state at
        U[0] (the model's state order, the sensors' states last), or None
        when the record was taken to start at rest.
    model : dict
        What the final model holds: ``initial`` ("rest" or "estimated"),
        ``trend`` per signal ("none", "offset", "drift"), ``delay`` and
        ``sensor`` (signals with one, estimated or known), ``noise`` (AR
        order per signal, 0 = white).
    diagnosis : Diagnosis or None
        What the look at the record before the fit found
        (:func:`~stickskid_ctrl.ident.diagnosis.diagnose`).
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
    nuisances: dict = field(default_factory=dict)
    initial_state: np.ndarray | None = None
    model: dict = field(default_factory=dict)
    diagnosis: object = None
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
        if self.nuisances:
            lines.append("")
            lines.append(f"{'nuisance':>16} {'value':>12} {'std err':>10}   {'95 % interval':<28} unit")
            for k, e in self.nuisances.items():
                ci = f"[{e.ci95[0]:.4g}, {e.ci95[1]:.4g}]"
                lines.append(f"{k:>16} {e.value:12.4g} {e.stderr:10.3g}   {ci:<28} {e.unit}")
        if self.model:
            lines.append(f"initial state: {self.model.get('initial', 'rest')}")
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


def log_estimate(name, log_value, se_log, unit=None):
    """A ParameterEstimate from ln(value) and its standard error: interval exp(ln v -+ 1.96 se)."""
    v = math.exp(log_value)
    se_log = float(se_log)
    if math.isfinite(se_log) and Z95 * se_log < 700:
        lo, hi = math.exp(log_value - Z95 * se_log), math.exp(log_value + Z95 * se_log)
    else:  # the data do not determine it
        lo, hi = 0.0, math.inf
    return ParameterEstimate(name=name, value=v, stderr=v * se_log, ci95=(lo, hi), unit=unit or UNITS[name])


def linear_estimate(name, value, se, unit):
    """A ParameterEstimate with the symmetric interval value -+ 1.96 se (a nuisance that may be 0 or negative)."""
    se = float(se)
    ci = (value - Z95 * se, value + Z95 * se) if math.isfinite(se) else (-math.inf, math.inf)
    return ParameterEstimate(name=name, value=float(value), stderr=se, ci95=ci, unit=unit)


