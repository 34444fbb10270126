"""Steps 3 and 4 of :func:`~stickskid_ctrl.ident.identify.identify_piezo`: the model with the nuisances the data demand.

From the first spec (the known, requested and diagnosed nuisances),
:func:`fit_with_nuisances` fits the layer by prediction-error least squares
(:mod:`stickskid_ctrl.ident.fit`); while the model does not explain the data
(:func:`explains`), it adds the nuisances left to detection in two stages
(the linear ones and the noise models, then the delays and sensors), drops
each that its Wald test does not tell from zero, picks each sensor's order,
and fits the model kept fully. :func:`covariances` gives the linearised
covariance of the parameters and of the linear terms.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.stats

from .fit import Problem, least_squares_fit
from .nuisance import fit_ar, reflection_coefficients
from .options import full_spec
from .result import nrmse_fit, residual_diagnostics

__all__ = ["ORDER_EVIDENCE", "covariances", "explains", "fit_with_nuisances"]

#: Level of the Wald test that keeps a detected nuisance.
_KEEP_LEVEL = 1e-3
#: Most model runs of a fit on the way to the model kept.
_QUICK_NFEV = 40
#: Evidence, n ln(RSS_1 / RSS_2), above which a detected sensor is taken as second order: the
#: two orders hold one parameter each, so this is the difference of their BIC, 10 a Bayes factor
#: of about 150 ("very strong"). Below it the data do not tell the orders apart and the first,
#: the default, is kept: a 280 kHz mode seen through a sensor of 1.7 MHz or more (evidence about
#: 1 between the orders) took the Butterworth on the toss of the noise and its damping 3
#: standard errors off; a 2 MHz sensor in front of a 640 kHz mode gives evidence of hundreds.
ORDER_EVIDENCE = 10.0
#: Family-wise level of the whiteness tests of one fit: a fit the model explains is called
#: unexplained with probability at most this (Bonferroni: each of m signals is tested at
#: _WHITE_P / m, see explains). A false alarm is the white noise itself failing the test,
#: rare but not impossible (p <= 1.2e-5 on 20 lags: once in about 80,000 signals).
_WHITE_P = 1e-4


def explains(p_value, fit_percent, m):
    """A channel the model explains: Ljung-Box p above _WHITE_P / m (m signals) and an NRMSE fit above 50 %."""
    return p_value >= _WHITE_P / m and fit_percent > 50.0


# ================================================================ fitting
def _values(prob, theta):
    """The layer values, delays, sensor time constants (samples) and reflection coefficients of theta."""
    delays = {n: float(theta[j]) for (k, n), j in prob.slots.items() if k == "delay"}
    taus = {n: float(theta[j]) for (k, n), j in prob.slots.items() if k == "tau"}
    refl = {n: np.tanh(theta[j]) for (k, n), j in prob.slots.items() if k == "ar"}
    return prob.params(theta), delays, taus, refl


def _fit(est, n_est, fit, spec, start, max_nfev, quick=False):
    """Fit the model `spec` from `start` = (params, delays, taus, reflections); return (problem, result, nfev).

    `quick` (the models tried on the way): one pass, forward differences, at most _QUICK_NFEV runs."""
    p, delays, taus, refl = start
    Y = np.column_stack([est.signals[n] for n in est.signal_names])
    prob = Problem(est, n_est, fit, p, spec, np.std(Y, axis=0), est.t)
    theta = prob.pack(p, delays, taus, refl)
    inn = prob.innovations(theta)
    rms = np.array([np.sqrt(np.mean(inn[n][0] ** 2)) for n in prob.names])
    prob.scale = np.maximum(rms, 1e-3 * np.std(Y, axis=0))
    if quick:
        res, nfev = least_squares_fit(prob, theta, min(max_nfev, _QUICK_NFEV), passes=1, jac="2-point")
    else:
        res, nfev = least_squares_fit(prob, theta, max_nfev)
    return prob, res, nfev


def _unexplained(prob, theta, lags):
    """Signals whose innovations are far from white or whose fit is below 50 %."""
    inn = prob.innovations(theta)
    pred = prob.prediction(theta, prob.solve(theta)[2])
    out = []
    for i, n in enumerate(prob.names):
        w, _, lo = inn[n]
        d = residual_diagnostics(n, w, prob.u[lo:prob.n_fit], lags)
        if not explains(d.p_value, nrmse_fit(prob.Y[lo:prob.n_fit, i], pred[lo:prob.n_fit, i]), len(prob.names)):
            out.append(n)
    return out


def covariances(prob, res, determined_only=True):
    """Covariance of theta (marginal: the linear terms estimated) and of the linear terms (conditional).

    With `determined_only`, a direction the data do not determine makes the whole covariance
    infinite (the result's rule); without, its pseudo-inverse (what the Wald tests of the
    nuisances use, so that one undetermined direction does not drop them all)."""
    _, Bw, coef, _ = prob.solve(res.x)
    J = res.jac
    dof = max(J.shape[0] - J.shape[1] - coef.size, 1)
    s2 = 2.0 * res.cost / dof
    cov = np.zeros((0, 0))
    if J.shape[1]:
        # eigen-decomposition of J^T J, not an SVD of J (see _lsq): singular
        # values below 1e-7 of the largest count as a direction the data do not determine
        lam, V = np.linalg.eigh(J.T @ J)
        good = lam > lam[-1] * 1e-14
        cov = (V[:, good] / lam[good]) @ V[:, good].T * s2
        if determined_only and not np.all(good):
            cov[:] = np.inf
    cov_lin = np.linalg.pinv(Bw.T @ Bw) * s2 if coef.size else np.zeros((0, 0))
    return cov, coef, cov_lin


def _wald(x, cov):
    x = np.atleast_1d(x)
    cov = np.atleast_2d(cov)
    if not np.all(np.isfinite(cov)):
        return 0.0
    return float(x @ np.linalg.pinv(cov) @ x)


def _keep(stat, dof):
    return bool(scipy.stats.chi2.sf(stat, dof) < _KEEP_LEVEL)


def _prune(prob, res, opts):
    """Drop each nuisance left to detection that its Wald test does not tell from zero."""
    spec = prob.spec
    cov, coef, cov_lin = covariances(prob, res, determined_only=False)
    theta = res.x
    drop = {}
    n_x0 = coef.size - 2 * len(spec.trend)
    if spec.initial and opts["initial"] == "auto" and not _keep(_wald(coef[:n_x0], cov_lin[:n_x0, :n_x0]), n_x0):
        drop["initial"] = True
    gone = []
    for k, n in enumerate(spec.trend):
        j = slice(n_x0 + 2 * k, n_x0 + 2 * k + 2)
        if opts["trend"] == "auto" and not _keep(_wald(coef[j], cov_lin[j, j]), 2):
            gone.append(n)
    drop["trend"] = tuple(gone)
    d_gone, s_gone = [], []
    for n in prob.names:
        jd, js = prob.slots.get(("delay", n)), prob.slots.get(("tau", n))
        auto_d, auto_s = jd is not None and n in opts["delay_auto"], js is not None and n in opts["sensor_auto"]
        keep_d = jd is not None and _keep(_wald(theta[jd], cov[jd, jd]), 1)
        keep_s = js is not None and _keep(_wald(theta[js], cov[js, js]), 1)
        if jd is not None and js is not None and not keep_d and not keep_s:
            both = [jd, js]
            if _keep(_wald(theta[both], cov[np.ix_(both, both)]), 2):  # the two lags together, not apart
                keep_d = theta[jd] ** 2 / cov[jd, jd] >= theta[js] ** 2 / cov[js, js]
                keep_s = not keep_d
        if auto_d and not keep_d:
            d_gone.append(n)
        if auto_s and not keep_s:
            s_gone.append(n)
    drop["delay_fit"], drop["sensor_fit"] = tuple(d_gone), tuple(s_gone)
    return spec.without(**drop)


def _with_noise_models(est, n_est, fit, spec, prob, res, opts, max_nfev):
    """Refit with the AR noise models BIC picks from the output errors of `res` (noise "auto")."""
    if opts["noise"] != "auto":
        return prob, res, 0
    inn = prob.innovations(res.x)
    chosen = {n: fit_ar(inn[n][1][inn[n][2]:]) for n in prob.names}
    ar = {n: p for n, (p, _) in chosen.items() if p > 0}
    if ar == spec.ar:
        return prob, res, 0
    start = _values(prob, res.x)
    refl = {n: reflection_coefficients(chosen[n][1]) for n in ar}
    return _fit(est, n_est, fit, dataclasses.replace(spec, ar=ar), start[:3] + (refl,), max_nfev, quick=True)


def _sensor_orders(est, n_est, fit, opts, prob, res, max_nfev):
    """The order of each detected sensor (fitted first order): second where the data say so.

    First order and the Butterworth second order hold one parameter each (the
    bandwidth), so BIC and the likelihood ratio both reduce to the residual
    sums: each signal's sensor becomes second order when n ln(RSS_1 / RSS_2)
    over its n whitened residuals exceeds :data:`ORDER_EVIDENCE` (the layer
    refitted with every detected sensor second order). Returns (problem,
    result, nfev)."""
    auto = [n for n, o in prob.spec.sensor_fit.items() if n in opts["sensor_auto"] and o == 1]
    if not auto:
        return prob, res, 0
    spec2 = dataclasses.replace(prob.spec, sensor_fit={**prob.spec.sensor_fit, **{n: 2 for n in auto}})
    prob2, res2, nfev = _fit(est, n_est, fit, spec2, _values(prob, res.x), max_nfev, quick=True)
    inn1, inn2 = prob.innovations(res.x), prob2.innovations(res2.x)
    second = [n for n in auto
              if inn1[n][0].size * np.log(np.sum(inn1[n][0] ** 2) / np.sum(inn2[n][0] ** 2)) > ORDER_EVIDENCE]
    if not second:
        return prob, res, nfev
    if len(second) == len(auto):
        return prob2, res2, nfev
    mixed = dataclasses.replace(prob.spec, sensor_fit={**prob.spec.sensor_fit, **{n: 2 for n in second}})
    prob3, res3, more = _fit(est, n_est, fit, mixed, _values(prob2, res2.x), max_nfev, quick=True)
    return prob3, res3, nfev + more


def fit_with_nuisances(est, n_est, fit, opts, spec, start, max_nfev, lags):
    """Steps 3 and 4 of the module docstring. Returns (problem, result, nfev).

    The detectable nuisances enter in two stages, the cheap first: the
    initial state, offsets and drifts (linear, solved inside) and the noise
    models; then, if the data still demand more, the delays and sensor
    bandwidths (each a parameter of the outer fit). A signal whose delay is
    estimated gets a sensor too, even when the model already explains the data:
    a first-order sensor's phase lag is a delay's at low frequency, so a delay
    alone takes it up and the residuals pass, but its gain droop is not (2 % at
    a fifth of the bandwidth), which the delay leaves to the damping (a 640 kHz
    mode's 2 % too high, 13 standard errors, with the residuals white). The
    models tried on the way are fitted quickly; the one kept, fully."""
    prob, res, nfev = _fit(est, n_est, fit, spec, start, max_nfev)
    final = True
    stages = [full_spec(spec, opts, est.signal_names, lags_too=False),
              full_spec(spec, opts, est.signal_names, lags_too=True)]
    for stage in stages:
        stage = dataclasses.replace(stage, ar=prob.spec.ar)
        if stage == prob.spec:
            continue
        if not _unexplained(prob, res.x, lags):
            break
        prob, res, more = _fit(est, n_est, fit, stage, _values(prob, res.x), max_nfev, quick=True)
        nfev += more
        prob, res, more = _with_noise_models(est, n_est, fit, prob.spec, prob, res, opts, max_nfev)
        nfev += more
        final = False
    behind = {n: 1 for n in prob.spec.delay_fit if n in opts["sensor_auto"] and n not in prob.spec.sensor_fit}
    if behind:  # a lag the delay took up may be a sensor's: fit both, the Wald tests keep what the data tell
        prob, res, more = _fit(est, n_est, fit, dataclasses.replace(
            prob.spec, sensor_fit={**prob.spec.sensor_fit, **behind}), _values(prob, res.x), max_nfev, quick=True)
        nfev += more
        final = False
    for _ in range(2):  # drop what the data do not tell from zero; once more after the refit
        pruned = _prune(prob, res, opts)
        if pruned == prob.spec:
            break
        prob, res, more = _fit(est, n_est, fit, pruned, _values(prob, res.x), max_nfev, quick=True)
        nfev += more
        final = False
    prob, res, more = _sensor_orders(est, n_est, fit, opts, prob, res, max_nfev)
    nfev += more
    if not final:
        prob, res, more = _fit(est, n_est, fit, prob.spec, _values(prob, res.x), max_nfev)
        nfev += more
    return prob, res, nfev
