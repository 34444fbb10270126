"""Identify the layer's a1, b1, a2, b2 (and q31, q33) from a logged response.

The model (:mod:`stickskid_ctrl.ident.model`) is the plant's stick phase
linearised for the experiment's condition, propagated exactly for the input
hold; a logged record adds nuisance terms (:mod:`stickskid_ctrl.ident.nuisance`):
a state at the first sample other than rest, an offset and a drift, a delay
and a sensor low-pass per signal, coloured noise. The fit,
:func:`identify_piezo`, in named steps:

1. **Look** at the record (:func:`~stickskid_ctrl.ident.diagnosis.diagnose`):
   whole-sample delays, a start away from rest, the noise colour; what the
   record's sidecar says (``starts_at_rest``, ``delay``,
   ``sensor_bandwidth``) is taken as known.
2. **A linear first estimate** per measured channel (Steiglitz-McBride,
   :mod:`stickskid_ctrl.ident.linear_estimate`, with the diagnosed delay):
   its poles give each mode's apparent frequency and damping, hence a1,
   b1, a2, b2 (and the static gains q31, q33); the refusals (sampling,
   length, aliases) are decided here, with the diagnosis in their message.
3. **Prediction-error least squares** (:mod:`stickskid_ctrl.ident.fit`) on
   the model with the nuisances known or diagnosed, in the logarithms of
   the layer values, every channel weighted by its innovation standard
   deviation (re-estimated).
4. **When the model does not explain the data** (:mod:`stickskid_ctrl.ident.selection`;
   residuals far from white:
   a Ljung-Box p below 1e-4 / m on one of m signals, a family-wise level of
   1e-4 per fit; or a fit below 50 %) and some nuisance was left to detection
   (``"auto"``), the fit is repeated with every such nuisance, the noise
   models are chosen by BIC from its residuals and it is repeated again;
   then each nuisance whose Wald test does not reject zero at the 0.1 %
   level is dropped and the model refitted, and each sensor found is made
   second order where the data fit that better (the same parameter count).
5. **Uncertainty**: cov = s^2 (J^T J)^-1 from the Jacobian at the optimum;
   95 % intervals exp(ln v +- 1.96 se); NRMSE fit per channel on the
   estimation part and on held-out validation data; residual whiteness
   (Ljung-Box) of the innovations.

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

import math
import time

import numpy as np

from .dataio import SIGNALS
from .diagnosis import ALIAS_GUARD, check_excitation, diagnose, finite_freqs
from .fit import Problem
from .labels import check_labels
from .model import linear_model, simulate_model
from .options import FITTABLE, MIXED, check_arguments, first_spec, fit_names, resolve_options
from .result import (
    ParameterEstimate,
    PiezoIdentification,
    ResidualDiagnostics,
    linear_estimate,
    log_estimate,
    nrmse_fit,
    residual_diagnostics,
)
from .selection import covariances, explains, fit_with_nuisances
from .start import best_start, candidate, channel_modes, check_modes, check_prior, mode_assignments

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

# ================================================================ results
def _layer_estimates(fit, theta, cov, p_fit):
    estimates = {k: log_estimate(k, theta[i], math.sqrt(cov[i, i])) for i, k in enumerate(fit)}
    for mode_i, (ka, kb, kf, kz) in enumerate((("a1", "b1", "f1", "zeta1"), ("a2", "b2", "f2", "zeta2"))):
        if ka in fit and kb in fit:
            ia, ib = fit.index(ka), fit.index(kb)
            # ln f = -ln a / 2 - ln 2 pi and ln zeta = ln b - ln a / 2 - ln 2 (a = 1/w^2, b = 2 zeta/w)
            (f, z) = p_fit.layer_frequencies()[mode_i]
            gf = np.zeros(theta.size)
            gf[ia] = -0.5
            gz = np.zeros(theta.size)
            gz[ia], gz[ib] = -0.5, 1.0
            estimates[kf] = log_estimate(kf, math.log(f), math.sqrt(gf @ cov @ gf))
            estimates[kz] = log_estimate(kz, math.log(z), math.sqrt(gz @ cov @ gz))
    return estimates


def _nuisance_estimates(prob, theta, cov, coef, cov_lin):
    ts = prob.ts
    out = {}
    for (kind, n), j in prob.slots.items():
        if kind == "delay":
            out[f"delay[{n}]"] = linear_estimate(f"delay[{n}]", theta[j] * ts, math.sqrt(cov[j, j]) * ts, "s")
        elif kind == "tau":
            tau = max(float(theta[j]), 1e-12)  # ln f = ln(fs / 2 pi) - ln tau
            out[f"bandwidth[{n}]"] = log_estimate(f"bandwidth[{n}]", math.log(1.0 / (2 * math.pi * tau * ts)),
                                                  math.sqrt(cov[j, j]) / tau, unit="Hz")
        else:  # the AR coefficients, by the Jacobian of the step-up recursion
            th = theta[j]
            a = prob.noise_polynomials(theta)[n][1:]
            G = np.empty((a.size, th.size))
            for q in range(th.size):
                h = 1e-6
                tp = theta.copy()
                tp[j.start + q] += h
                G[:, q] = (prob.noise_polynomials(tp)[n][1:] - a) / h
            ca = G @ cov[j, j] @ G.T
            for q in range(a.size):
                out[f"ar{q + 1}[{n}]"] = linear_estimate(f"ar{q + 1}[{n}]", a[q], math.sqrt(ca[q, q]), "-")
    n_x0 = coef.size - 2 * len(prob.spec.trend)
    for k, n in enumerate(prob.spec.trend):
        unit = SIGNALS[n][1]
        for q, what in enumerate(("offset", "drift")):
            i = n_x0 + 2 * k + q
            out[f"{what}[{n}]"] = linear_estimate(f"{what}[{n}]", coef[i], math.sqrt(cov_lin[i, i]), unit)
    return out, (coef[:n_x0] if prob.spec.initial else None)


def _model_summary(prob):
    s = prob.spec
    return {
        "initial": "estimated" if s.initial else "rest",
        "trend": {n: ("drift" if n in s.trend else "none") for n in prob.names},
        "delay": {**{n: "known" for n in s.delay_fixed}, **{n: "estimated" for n in s.delay_fit}},
        "sensor": {**{n: f"known, order {o}" for n, (_, o) in s.sensor_fixed.items()},
                   **{n: f"estimated, order {o}" for n, o in s.sensor_fit.items()}},
        "noise": {n: s.ar.get(n, 0) for n in prob.names},
    }


def _predict(prob, theta, record, n_fit, t_ref):
    """The fitted model's deterministic output on `record`, its linear terms fitted on the first n_fit samples."""
    other = Problem(record, n_fit, prob.fit, prob.base, prob.spec, prob.scale, t_ref)
    return other.prediction(theta, other.solve(theta)[2])


def _verdict(res, se, unexplained, p_fit, fs, spec):
    success = bool(res.success) and bool(np.all(np.isfinite(se)))
    held = [k for k, v in (("initial state", spec.initial), ("offset and drift", spec.trend),
                           ("delay", spec.delay_fit or spec.delay_fixed),
                           ("sensor bandwidth", spec.sensor_fit or spec.sensor_fixed), ("coloured noise", spec.ar))
            if v]
    message = "converged" + (f" (the model holds: {', '.join(held)})" if held else "")
    if not success:
        message = f"not converged or not determined: {res.message}"
    elif unexplained:
        success = False
        message = (f"the model does not explain {', '.join(unexplained)} (residuals far from white or fit below "
                   f"50 %){' even with ' + ', '.join(held) if held else ''}: the intervals assume it does and are "
                   "not to be trusted")
    f_fit = finite_freqs(p_fit)
    if f_fit and max(f_fit) > ALIAS_GUARD * fs:
        success, message = False, f"a fitted resonance {max(f_fit):.4g} Hz lies at the Nyquist frequency"
    return success, message


# ============================================================== the fit
def identify_piezo(data, params=None, *, fit=None, gains=False, holdout=0.3, validation=None, lags=20,
                   max_nfev=200, initial="auto", trend="auto", delay="auto", sensor="auto", noise="auto"):
    """Fit a1, b1, a2, b2 (and optionally q31, q33) to a logged response, with its nuisance terms.

    Parameters
    ----------
    data : ResponseRecord
        The record (:func:`~stickskid_ctrl.ident.dataio.read_record`,
        :func:`~stickskid_ctrl.ident.experiment.simulate_experiment`). Its
        sidecar fields ``starts_at_rest``, ``delay`` and
        ``sensor_bandwidth`` / ``sensor_order`` are taken as known.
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
        A separate record of the same condition and signals to validate on
        (its own initial state, offsets and drifts are fitted on it).
    lags : int
        Lags of the residual autocorrelation.
    max_nfev : int
        Most model runs of each least-squares pass.
    initial : {"auto", "rest", "estimate"}
        The state at the first sample: rest at U[0], estimated, or
        ("auto") the sidecar's ``starts_at_rest``, else detected.
    trend : {"auto", "none", "drift"}
        An offset and a linear drift per signal: none, estimated, or
        detected.
    delay : {"auto", "none", "estimate"} or float or dict
        Delay per signal (s, fractional samples allowed): detected (known
        ones from the sidecar), none, estimated, or known (one value for
        every signal, or signal -> s).
    sensor : {"auto", "none"} or {1, 2} or dict
        Sensor low-pass per signal: detected (known ones from the
        sidecar), its order, first or second, the one the data fit better;
        none; estimated with that order; or known (signal -> (bandwidth
        Hz, order)).
    noise : {"auto", "white"} or int
        The noise model: an AR model per signal whose order BIC picks when
        the noise is coloured, white, or AR of that order on every signal.

    Returns
    -------
    PiezoIdentification
        The physical estimates in ``estimates``, the nuisance terms in
        ``nuisances``, what the model holds in ``model``.

    Raises
    ------
    ValueError
        Constant input or signal (nothing to identify); a sample rate below
        twice the fastest resonance (from `params`, or estimated near the
        Nyquist frequency, where an alias cannot be told apart; the message
        names a diagnosed delay, whose phase lag an alias could fake); an
        estimation record shorter than :data:`~stickskid_ctrl.ident.diagnosis.MIN_PERIODS`
        periods of the slowest mode (from `params` or the first estimate);
        a mode that no measured signal shows; column labels that look
        swapped (:func:`~stickskid_ctrl.ident.labels.check_labels`); bad
        arguments.
    TypeError
        For `data` or `validation` not a ResponseRecord, `params` not Parameters.
    """
    # (past 80 lines only by its docstring, which documents every option; the body is the five steps)
    wall = time.perf_counter()
    params, holdout = check_arguments(data, params, validation, holdout, lags, max_nfev)
    opts = resolve_options(data, initial, trend, delay, sensor, noise)
    names, cond, fs = data.signal_names, data.condition, data.sample_rate
    fit = fit_names(fit, names, gains)
    n_est = data.t.size - round(holdout * data.t.size)
    est = data.segment(0, n_est)
    check_excitation(est)
    check_labels(data, params)
    check_prior(params, fs, est.duration)

    # 1-2: look, first estimate, refusals
    diagnosis = diagnose(est, {n: 4 if n in MIXED else 2 for n in names})
    chan = channel_modes(est, names, diagnosis)
    expanded = check_modes(mode_assignments(chan, names), fit, params, fs, est.duration)
    candidates = [candidate(params, cond, fit, gains, chan, names, pair, fs) for pair in expanded]
    spec = first_spec(opts, diagnosis, names)
    delay_free = tuple(opts["delay_fit"]) + tuple(opts["delay_auto"])  # (not known, not ruled out)
    p0, spec = best_start(est, n_est, fit, candidates, expanded, spec, diagnosis, delay_free)

    # 3-4: the fit, with the nuisances the data demand
    start = (p0, dict(diagnosis.delayed), {}, {})
    prob, res, nfev = fit_with_nuisances(est, n_est, fit, opts, spec, start, max_nfev, lags)

    # 5: uncertainty, fit, diagnostics
    return _result(prob, res, nfev, data, est, validation, fit, p0, diagnosis, lags, wall)


def _fits(prob, theta, data, est, validation):
    """Predictions and NRMSE fits on the estimation part and on the validation data."""
    names, n_est, n_all = data.signal_names, est.t.size, data.t.size
    pred = _predict(prob, theta, data, n_est, est.t)
    simulated = {n: pred[:, i] for i, n in enumerate(names)}
    inn = prob.innovations(theta)  # (the rows before a delayed start of an estimated state are not predicted)
    fit_est = {n: nrmse_fit(est.signals[n][inn[n][2]:], pred[inn[n][2]:n_est, i]) for i, n in enumerate(names)}
    if validation is not None:
        pv = _predict(prob, theta, validation, validation.t.size, validation.t)
        simulated_val = {n: pv[:, i] for i, n in enumerate(names)}
        fit_val = {n: nrmse_fit(validation.signals[n], pv[:, i]) for i, n in enumerate(names)}
    else:
        simulated_val = simulated
        fit_val = {n: (nrmse_fit(data.signals[n][n_est:], pred[n_est:, i]) if n_est < n_all - 2 else math.nan)
                   for i, n in enumerate(names)}
    return simulated, simulated_val, fit_est, fit_val, inn


def _result(prob, res, nfev, data, est, validation, fit, p0, diagnosis, lags, wall):
    """Step 5 of the module docstring: the PiezoIdentification of the fit `res`."""
    names, n_est = data.signal_names, est.t.size
    theta = res.x
    p_fit = prob.params(theta)
    cov, coef, cov_lin = covariances(prob, res)
    k = len(fit)
    estimates = _layer_estimates(fit, theta[:k], cov[:k, :k], p_fit)
    nuisances, x0 = _nuisance_estimates(prob, theta, cov, coef, cov_lin)
    simulated, simulated_val, fit_est, fit_val, inn = _fits(prob, theta, data, est, validation)
    diagnostics = {n: residual_diagnostics(n, inn[n][0], est.U[inn[n][2]:], lags) for n in names}
    noise_std = {n: float(np.std(inn[n][1][inn[n][2]:])) for n in names}
    unexplained = [n for n in names if not explains(diagnostics[n].p_value, fit_est[n], len(names))]
    success, message = _verdict(res, np.sqrt(np.diag(cov)), unexplained, p_fit, data.sample_rate, prob.spec)
    return PiezoIdentification(
        a1=p_fit.a1, b1=p_fit.b1, a2=p_fit.a2, b2=p_fit.b2, q31=p_fit.q31, q33=p_fit.q33,
        fitted=tuple(fit), estimates=estimates, covariance=cov[:k, :k], fit_estimation=fit_est,
        fit_validation=fit_val, diagnostics=diagnostics, noise_std=noise_std, params=p_fit, initial=p0,
        record=data, validation_record=validation if validation is not None else data, n_estimation=n_est,
        simulated=simulated, simulated_validation=simulated_val, nfev=int(nfev),
        fit_time=time.perf_counter() - wall, success=success, message=message, nuisances=nuisances,
        initial_state=x0, model=_model_summary(prob), diagnosis=diagnosis,
    )
