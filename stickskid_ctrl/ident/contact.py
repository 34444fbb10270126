"""The contact identified from measured steps: which friction parameters a step map fixes, and their fit.

The model of a measured step map (:class:`~stickskid_ctrl.StepData`) is the
hybrid plant itself: each row's mean step is predicted by
:func:`~stickskid_ctrl.analysis.steps.measure_steps` on the prior with the
candidate values and the row's load, drive and periods (the rows run on the
campaign runner, :func:`stickskid_ctrl.campaign.run_campaign`).

**What a step map fixes.** In stick the friction demand is T = m rs phi''
(docs/model.md §4) and the skid starts when it reaches mu_s N (§8): each
curve's threshold moves as mu_s N / q33, and the steps just above it with
mu_s. Far above it the step is rs times the swing of phi, gain q33 d33 A / ri
(§10), whatever the contact. During a skid the contact point slides but the
hemisphere is held by the layer: the sliding friction only adds the torque
rs T to the layer's couple (§6), which turns phi by k rs mu_c N / ri with
k = q33 e s11 / (2 ri S), a few 1e-10 rad, so mu_c, sigma0, sigma1, sigma2
and v_s change the steps by parts per million. :func:`contact_identifiability`
measures this on the data at hand: the Jacobian of the weighted residuals in
the logarithms of the parameters, its singular values (each the inverse of
the relative standard error of one combination) and the combinations they
fix. :func:`identify_contact` refuses to fit a parameter the data leave
free, naming it and the measurement that would fix it.

**The fit.** The start scales mu_s by the ratio of the measured thresholds
(the sidecar's, or the middle of each curve's bracket of rows) to the
prior's, bisected on the hybrid plant, and q33 by the ratio of the steps far
above the threshold; :func:`scipy.optimize.least_squares` then minimises
the residuals (step - predicted) / stderr of the rows that step, plus
predicted / stderr for the rows that do not, in the logarithms of the
fitted values. Standard errors come from the Jacobian at the optimum and
the residual variance, cov = s^2 (J^T J)^-1 over the rows that step; 95 %
intervals are exp(ln v +- 1.96 se).

Examples
--------
>>> import numpy as np, dataclasses
>>> from stickskid_ctrl import Parameters, StepData, step_map, identify_contact
>>> truth = dataclasses.replace(Parameters.dynamic(), mu_s=0.27)
>>> m = step_map(truth, "linear", np.linspace(0.0, 60.0, 13), workers=1, progress=False)
>>> data = StepData.from_map(m, noise=0.02, seed=0)
>>> res = identify_contact(data, Parameters.dynamic(), fit=("mu_s",), workers=1)
>>> bool(abs(res.params.mu_s / 0.27 - 1) < 0.05), res.estimates["mu_s"].covers(0.27)
(True, True)
>>> identify_contact(data, Parameters.dynamic(), fit=("mu_s", "mu_c"), workers=1)
Traceback (most recent call last):
...
stickskid_ctrl.ident.identifiability.IdentifiabilityError: these step data leave `mu_c` free ...
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.optimize

from .._validate import check_int
from ..model.params import Parameters
from .identify import ParameterEstimate, nrmse_fit
from .identifiability import REL_TOL, Identifiability, IdentifiabilityError, identifiability_report, remedy
from .step_model import StepMapModel, differences, jacobian, scan_ratio, start_values
from .stepdata import StepData, read_step_data

__all__ = ["CONTACT_FITTABLE", "LAYER_FITTABLE", "ContactIdentification", "Identifiability", "IdentifiabilityError",
           "contact_identifiability", "identify_contact"]

#: Parameters identify_contact can be asked to fit (the contact's, and the axial gain q33).
CONTACT_FITTABLE = ("mu_s", "mu_c", "sigma0", "sigma1", "sigma2", "v_s", "q33")
#: The layer's coefficients, which identify_contact can also be asked to fit: a skid record sees its ringing
#: at the picometre, finer than a logged response fixes it, and the sliding friction hides under it.
LAYER_FITTABLE = ("a1", "b1", "a2", "b2")
_UNITS = {"mu_s": "-", "mu_c": "-", "sigma0": "1/m", "sigma1": "s/m", "sigma2": "s/m", "v_s": "m/s", "q33": "-",
          "a1": "s^2", "b1": "s", "a2": "s^2", "b2": "s"}
# relative change of each parameter for the identifiability differences: large enough that the
# parts-per-million effects of the sliding contact stand above the solver's rounding (1e-8 of a step)
PROBE = 0.05
# the least squares' loss: rows more than F_SCALE standard errors off weigh less (soft l1), so that
# a row whose step a layer's ringing makes jump with the contact does not drag the fit; and the
# search box around the start (ln units), whose thresholds already match the measured ones
LOSS, F_SCALE, SEARCH = "soft_l1", 3.0, 0.25
# the box of the parameters the start does not adjust (the sliding contact's), ln units: a factor e
SEARCH_SLIDING = 1.0
# the least squares stops when the cost changes by less than this (relative; chi2 by ~1e-3 for thousands
# of residuals): near the optimum a ringing layer's jumps would have it walk on tiptoe along their edge
# for tens of maps
FTOL = 1e-6
# a fit whose chi2 / dof exceeds this is reported as failed (its residuals are not the noise)
CHI2_MAX = 3.0
# relative step of the fit's finite differences, in ln(value): small enough to stay on one side of
# most of the jumps of a ringing layer's steps (a few tenths of a percent of mu_s / q33 apart), large
# enough against the map's solver tolerance (rtol 1e-6); the sliding contact's parameters change the
# skid record by parts per million of the positions: a step of 1 % of them stands 1e3 above its solver
DIFF_STEP = 2e-4
DIFF_STEP_SLIDING = 1e-2
_SLIDING = ("mu_c", "sigma0", "sigma1", "sigma2", "v_s")


@dataclass(frozen=True)
class ContactIdentification:
    """Result of :func:`identify_contact`.

    Attributes
    ----------
    fitted : tuple of str
    estimates : dict of str -> ParameterEstimate
        Value, standard error and 95 % interval of each fitted parameter.
    covariance : ndarray, shape (p, p)
        Covariance of the logarithms of the fitted values.
    params : Parameters
        The prior with the fitted values (its N is the prior's; the rows carry their loads).
    initial : Parameters
        The start of the least squares (thresholds and far steps scaled).
    identifiability : Identifiability
        At the start, for the parameters asked for.
    data : StepData
    predicted : ndarray, shape (n,)
        The fitted plant's mean step per row (m or rad).
    residuals : ndarray, shape (n,)
        (step - predicted) / stderr per row (for rows that do not step: -predicted / the curve's typical stderr).
    fit_per_curve : dict of (frequency, load, direction) -> float
        NRMSE fit (%) of the rows that step, per curve.
    chi2 : float
        Sum of the squared residuals of the rows that step, over their number minus the parameters.
    nfev : int
        Evaluations of the whole map.
    fit_time : float
        Wall time (s).
    success : bool
    message : str
    """

    fitted: tuple
    estimates: dict
    covariance: np.ndarray
    params: Parameters
    initial: Parameters
    identifiability: Identifiability
    data: StepData
    predicted: np.ndarray
    residuals: np.ndarray
    fit_per_curve: dict
    chi2: float
    nfev: int
    fit_time: float
    success: bool
    message: str

    def table(self) -> str:
        """The estimates, the identifiability and the fit per curve as text."""
        lines = [f"{'':>7} {'value':>12} {'std err':>10}   {'95 % interval':<28} unit"]
        for k, e in self.estimates.items():
            lines.append(f"{k:>7} {e.value:12.6g} {e.stderr:10.3g}   [{e.ci95[0]:.6g}, {e.ci95[1]:.6g}]"
                         f"{'':<4} {e.unit}")
        lines += ["", str(self.identifiability), ""]
        for (f, n, d), fit in self.fit_per_curve.items():
            lines.append(f"curve {f:g} Hz, {n:g} N, direction {d:+d}: fit {fit:.2f} %")
        lines.append(f"chi2 / dof {self.chi2:.3g}; {self.nfev} map evaluations, {self.fit_time:.1f} s; {self.message}")
        return "\n".join(lines)

    def __str__(self):
        return self.table()

    def plot(self, fig=None):
        """Measured steps (95 % bars) and the fitted plant's, per curve, with the residuals; return the figure."""
        import matplotlib.pyplot as plt

        if fig is None:
            fig = plt.figure(figsize=(8, 6))
        ax, axr = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
        d = self.data
        scale, unit = (1e9, "nm") if d.mode == "linear" else (1e6, "urad")
        for f, n, direction, rows in d.curve_keys():
            line, = ax.plot(d.amplitude[rows], self.predicted[rows] * scale, "-",
                            label=f"{f:g} Hz, {n:g} N, {direction:+d}")
            ax.errorbar(d.amplitude[rows], d.step[rows] * scale, yerr=1.96 * d.stderr[rows] * scale, fmt="o",
                        ms=3, color=line.get_color(), mfc="none")
            axr.plot(d.amplitude[rows], self.residuals[rows], "o", ms=3, color=line.get_color())
        ax.set_ylabel(f"step ({unit})")
        ax.set_title("measured (points, 95 %) and fitted plant (lines)")
        ax.legend(fontsize=7)
        axr.axhline(0.0, color="k", lw=0.5)
        axr.set_ylabel("residual / stderr")
        axr.set_xlabel("amplitude (V)")
        fig.tight_layout()
        return fig


def _as_data(steps):
    if isinstance(steps, StepData):
        return steps
    if isinstance(steps, (str, Path)):
        return read_step_data(steps)
    raise TypeError(f"`steps` must be a StepData or the path of a step-map CSV, got {type(steps).__name__}")


def _check_names(arg, names):
    names = (names,) if isinstance(names, str) else tuple(names)
    if not names:
        raise ValueError(f"`{arg}` = {names!r} breaks the rule: name at least one parameter")
    for n in names:
        if n == "N":
            raise ValueError(f"`{arg}` has 'N': the load is an input of each row (the table's `load` column), "
                             "not fitted; a step map fixes only mu_s N")
        if n not in CONTACT_FITTABLE + LAYER_FITTABLE:
            raise ValueError(f"`{arg}` has {n!r}; the parameters a step map can inform are "
                             f"{CONTACT_FITTABLE + LAYER_FITTABLE}")
    if len(set(names)) != len(names):
        raise ValueError(f"`{arg}` = {names!r} breaks the rule: no name twice")
    return names


def _fit(model, names, start, max_nfev):
    """The least squares from `start`: the skid record first, a scan along mu_s / q33 if still bad, then the whole.

    In ln(mu_s / q33) and ln(q33) when both are fitted: the steps scale with
    q33 along the valley of constant thresholds (step_model.along_valley),
    and only the ratio moves the rows across the jumps of a ringing layer.
    Returns the values, scipy's result and the differences' steps (ln units).
    """
    to_z = np.eye(len(names))
    if "mu_s" in names and "q33" in names:
        to_z[names.index("mu_s"), names.index("q33")] = -1.0
    to_x = np.linalg.inv(to_z)
    rel = np.array([DIFF_STEP_SLIDING if n in _SLIDING else DIFF_STEP for n in names])
    box = np.array([SEARCH_SLIDING if n in _SLIDING else SEARCH for n in names])

    def solve(z0, steps, nfev):
        # in y = z - z0 + 1: the tolerances relative to moves from the start, not to ln(a1) = -32
        def fun(y):
            return model.residuals(np.exp(to_x @ (z0 + y - 1.0)), steps=steps)

        res = scipy.optimize.least_squares(fun, np.ones_like(z0), jac=lambda y: differences(fun, y, rel),
                                           method="trf", max_nfev=nfev, loss=LOSS if steps else "linear",
                                           f_scale=F_SCALE, bounds=(1.0 - box, 1.0 + box), xtol=1e-12, ftol=FTOL)
        res.x = z0 + res.x - 1.0
        return res

    def joint(z0, nfev):
        # with a record: the map's residuals linear about each iterate (differences of two maps), the
        # record's and the thresholds' exact; up to three iterates, the best by the exact cost kept
        def map_part(y):
            return model.residuals(np.exp(to_x @ (z0 + y - 1.0)), record=False)

        def rec_part(y):
            return model.record_residuals(np.exp(to_x @ (z0 + y - 1.0)))

        y1, best = np.ones_like(z0), None
        for _ in range(3):
            m1, jm = map_part(y1), differences(map_part, y1, rel)
            res = scipy.optimize.least_squares(
                lambda y, m1=m1, jm=jm, y1=y1: np.concatenate((m1 + jm @ (y - y1), rec_part(y))), y1,
                jac=lambda y, jm=jm: np.vstack((jm, differences(rec_part, y, rel))), method="trf", max_nfev=nfev,
                loss=LOSS,
                f_scale=F_SCALE, bounds=(1.0 - box, 1.0 + box), xtol=1e-12, ftol=FTOL)
            exact = _robust_cost(np.concatenate((map_part(res.x), rec_part(res.x))))
            if best is None or exact < best[0]:
                best = (exact, res)
            if exact <= 2 * res.cost * (1 + 1e-3) + 1.0:  # the map's linearisation held
                break
            y1 = res.x
        res = best[1]
        res.x = z0 + res.x - 1.0
        return res

    z0 = to_z @ np.log(np.asarray(start, dtype=float))
    if model.data.skid_record is not None:
        # the record's simulation costs a hundredth of the map's and fixes mu_s and q33 far better
        z0 = solve(z0, False, 20 * max_nfev).x
    z0 = to_z @ np.log(np.asarray(scan_ratio(model, list(np.exp(to_x @ z0)), CHI2_MAX), dtype=float))
    res = solve(z0, True, max_nfev) if model.data.skid_record is None else joint(z0, 20 * max_nfev)
    return np.exp(to_x @ res.x), res, rel


def _robust_cost(r):
    """Twice scipy's cost of the residuals `r` under the fit's loss (soft l1 of scale F_SCALE)."""
    return float(np.sum(2 * F_SCALE**2 * (np.sqrt(1 + (r / F_SCALE) ** 2) - 1)))


def contact_identifiability(steps, prior, names=CONTACT_FITTABLE, *, tol=REL_TOL, workers=None, progress=False):
    """Which of `names` a measured step map fixes, about the start of the fit.

    The start is the prior with mu_s and q33 scaled to the measured
    thresholds and far steps (as :func:`identify_contact` starts).

    Parameters
    ----------
    steps : StepData or str or Path
        The measured map (or its CSV).
    prior : Parameters
        Layer, geometry and the contact to probe around.
    names : sequence of str
        Among :data:`CONTACT_FITTABLE`.
    tol : float
        A parameter is fixed when its marginal relative standard error is
        below `tol` (default 0.1).
    workers : int, optional
        Passed to the campaign runner (default every core).
    progress : bool

    Returns
    -------
    Identifiability
    """
    data = _as_data(steps)
    if not isinstance(prior, Parameters):
        raise TypeError(f"`prior` must be a stickskid_ctrl.Parameters, got {type(prior).__name__}")
    names = _check_names("names", names)
    model = StepMapModel(data, prior, names, workers, progress)
    J, sens = jacobian(model, start_values(model, [getattr(prior, n) for n in names]), PROBE)
    return identifiability_report(names, J, sens, tol)


def identify_contact(steps, prior, fit=("mu_s",), *, tol=REL_TOL, max_nfev=40, workers=None, progress=False):
    """Fit friction parameters (and q33) to a measured step map, on the hybrid plant.

    Parameters
    ----------
    steps : StepData or str or Path
        The measured map, or the path of its CSV (JSON sidecar beside it,
        identification/README.md).
    prior : Parameters
        Layer, geometry, material and the contact's starting values; its N
        is replaced by each row's load.
    fit : sequence of str
        Parameters to fit, among :data:`CONTACT_FITTABLE` and :data:`LAYER_FITTABLE` (default mu_s).
    tol : float
        Largest relative standard error of a parameter the data fix
        (default 0.1); one above it is refused.
    max_nfev : int
        Largest number of least-squares evaluations of the whole map.
    workers : int, optional
        Worker processes of the campaign runner (default every core; 1 in process).
    progress : bool
        Progress bars of the map evaluations.

    Returns
    -------
    ContactIdentification

    Raises
    ------
    IdentifiabilityError
        (a ValueError) when the data leave a parameter of `fit` free; the
        message names it, says what the data fix and which measurement
        would fix it.
    RecordFormatError
        For a bad file (see :func:`~stickskid_ctrl.read_step_data`).
    TypeError, ValueError
        For bad arguments.
    """
    t0 = time.perf_counter()
    data = _as_data(steps)
    if not isinstance(prior, Parameters):
        raise TypeError(f"`prior` must be a stickskid_ctrl.Parameters, got {type(prior).__name__}")
    names = _check_names("fit", fit)
    check_int("max_nfev", max_nfev)
    model = StepMapModel(data, prior, names, workers, progress)
    start = start_values(model, [getattr(prior, n) for n in names])
    J0, sens = jacobian(model, start, PROBE)
    report = identifiability_report(names, J0, sens, tol)
    if report.free:
        fixed = "; ".join(c for c in report.combinations() if "(free)" not in c) or "nothing"
        lines = [f"these step data leave {', '.join(f'`{n}`' for n in report.free)} free (relative standard "
                 f"error {', '.join(f'{100 * report.relative_stderr[names.index(n)]:.3g} %' for n in report.free)}, "
                 f"above {100 * tol:g} %; largest relative change of a step per relative change "
                 f"{', '.join(f'{report.sensitivity[names.index(n)]:.2g}' for n in report.free)}); they fix: {fixed}"]
        lines += [f"to fix `{n}`: {remedy(n, prior, data)}" for n in report.free]
        raise IdentifiabilityError(report.free, report, ". ".join(lines))

    model.linearise_sliding(start, PROBE, _SLIDING + LAYER_FITTABLE)
    values, res, rel = _fit(model, names, start, max_nfev)
    predicted, _ = model.predict(values)
    n = data.amplitude.size
    r_all = model.residuals(values)
    r, used = r_all[:n], model.steps
    dof = max(int(np.count_nonzero(used)) + r_all.size - n - len(names), 1)
    chi2 = float((np.sum(r[used] ** 2) + np.sum(r_all[n:] ** 2)) / dof)
    J, _ = jacobian(model, values, rel)
    try:
        cov = np.linalg.inv(J.T @ J) * max(chi2, 1e-300)
    except np.linalg.LinAlgError:
        cov = np.full((len(names), len(names)), np.inf)
    se = np.sqrt(np.abs(np.diag(cov)))
    estimates = {}
    for n, v, s in zip(names, values, se):
        estimates[n] = ParameterEstimate(n, float(v), float(v * s), (float(v * math.exp(-1.96 * s)),
                                                                     float(v * math.exp(1.96 * s))), _UNITS[n])
    fits = {(f, n, d): nrmse_fit(data.step[rows[used[rows]]], predicted[rows[used[rows]]])
            for f, n, d, rows in data.curve_keys()}
    ok = bool(res.success) and bool(np.all(np.isfinite(se)))
    msg = res.message if ok else f"the least squares stopped: {res.message}"
    if ok and chi2 > CHI2_MAX:
        ok = False
        msg = (f"the residuals are {math.sqrt(chi2):.3g} times the noise (chi2 / dof {chi2:.3g}): the model does "
               "not explain these steps, or the least squares stopped in a local minimum (steps that jump with "
               "the contact, e.g. a layer that rings into the re-stick); the intervals understate the error")
    return ContactIdentification(fitted=names, estimates=estimates, covariance=cov, params=model.plant(values),
                                 initial=model.plant(start), identifiability=report, data=data,
                                 predicted=predicted, residuals=r, fit_per_curve=fits, chi2=chi2, nfev=model.nfev,
                                 fit_time=time.perf_counter() - t0, success=ok, message=msg)
