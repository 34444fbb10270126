"""What a measured step map (and its skid record) fixes of the contact, and what would fix the rest.

:func:`identifiability_report` reads the Jacobian of the weighted residuals
in the logarithms of the parameters: its singular values (each the inverse
of the relative standard error of one combination) and the combinations
they fix; a parameter lying mostly in the weak ones is free.
:func:`remedy` names the measurement that would fix a free one: for the
sliding contact, a skid record (:mod:`stickskid_ctrl.ident.skid_record`)
at the sample rate it needs.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .skid_record import rate_needed

__all__ = ["REL_TOL", "SKID_NOISE", "Identifiability", "IdentifiabilityError", "identifiability_report", "remedy"]

#: A combination is fixed by the data when its relative standard error is below this (10 %).
REL_TOL = 0.1
#: Noise per sample of the skid record a refusal asks for: 0.3 pm (linear) or 0.03 nrad (angular, 0.3 pm at R).
SKID_NOISE = {"linear": 3e-13, "angular": 3e-11}


def _skid_remedy(name, prior, data):
    """A skid record that would fix `name`: its drive, noise, skids and the sample rate it needs."""
    rec = data.skid_record
    if rec is not None:
        drive, load, noise, periods = rec.drive, rec.load, rec.noise_std, rec.periods
    else:
        on = np.flatnonzero(data.steps_reliably)
        r = int(on[np.argmax(data.amplitude[on])])
        drive = dataclasses.replace(data.drive, amplitude=float(data.amplitude[r]), frequency=float(data.frequency[r]),
                                    direction=int(data.direction[r]), t0=0.0)
        load, noise, periods = float(data.load[r]), SKID_NOISE[data.mode], 4
    p = dataclasses.replace(prior, N=load)
    fs = rate_needed(p, data.mode, drive, noise_std=noise, periods=periods, tol=REL_TOL / 2, name=name)
    unit, scale = ("pm", 1e12) if data.mode == "linear" else ("nrad", 1e9)
    rate = f">= {fs / 1e6:.3g} MHz" if math.isfinite(fs) else "at any rate (it does not see it)"
    what = "this record's drive" if rec is not None else "the drive"
    return (f"give a skid record at {rate} (the sidecar's `skid_record`: the position through {periods} skids of "
            f"{what}, {drive.amplitude:g} V at {drive.frequency:g} Hz, with {noise * scale:.3g} {unit} of noise per "
            f"sample, to fix it to {100 * REL_TOL / 2:g} %)")


def remedy(name, prior, data):
    """The measurement that would fix `name` (a skid record's rate is simulated only for those it can fix)."""
    p = prior
    if name in ("mu_c", "sigma2", "a1", "b1", "a2", "b2"):
        record = _skid_remedy(name, prior, data)
    if name == "mu_c":
        k = p.q33 * p.e * p.s11 / (2 * p.ri * p.S)
        dx = abs(p.q31 * p.e * p.s13) * p.rs * p.mu_c * p.N / (2 * p.ri * p.S)
        return (f"{record}: in a skid the contact centre stays put and the sliding torque rs mu_c N bends the "
                f"layer, moving C by {dx * 1e12:.2g} pm and turning phi by {k * p.rs * p.mu_c * p.N / p.ri:.2g} rad; "
                "or the sliding friction force itself (T = mu_c N at sliding speeds >> v_s), e.g. a drag test of "
                "the hemisphere on the spindle")
    if name == "sigma2":
        return f"the friction force against sliding speed (a Stribeck curve up to well above v_s); {record}"
    if name in ("a1", "b1", "a2", "b2"):
        return f"a logged response of the actuator (identify_piezo), or {record}"
    return {
        "sigma0": ("the presliding stiffness: the tangential force against the few-nanometre displacement before "
                   "gross sliding, at forces below mu_s N"),
        "sigma1": "the presliding damping: the decay of the contact's tangential vibration in stick",
        "v_s": "the friction force against sliding speed around v_s (a Stribeck curve)",
        "mu_s": ("steps within about 30 % above each curve's threshold, or the thresholds themselves "
                 "(they move as mu_s N / q33)"),
        "q33": "steps far above the threshold at two or more amplitudes (their slope is gain q33 d33 / ri)",
    }[name]


class IdentifiabilityError(ValueError):
    """A parameter asked for is left free by the data.

    Attributes
    ----------
    free : tuple of str
        The parameters refused.
    report : Identifiability
    """

    def __init__(self, free, report, message):
        self.free = tuple(free)
        self.report = report
        super().__init__(message)


@dataclass(frozen=True)
class Identifiability:
    """What a step map fixes: singular values of the weighted Jacobian in ln(parameter).

    Attributes
    ----------
    names : tuple of str
        Parameters probed (the columns).
    singular_values : ndarray, shape (p,)
        Decreasing; ``1 / s`` is the relative standard error of the
        combination ``directions[i]`` (with weights 1 / stderr).
    directions : ndarray, shape (p, p)
        Row i: the exponents of the combination prod(v ** e) that
        ``singular_values[i]`` measures (unit vector, largest entry positive).
    relative_stderr : ndarray, shape (p,)
        Relative standard error of each parameter: for a fixed one with the
        weak combinations held, for a free one with everything free.
    sensitivity : ndarray, shape (p,)
        Largest change of a predicted step per relative change of each
        parameter, over the rows, relative to the largest step of the row's curve.
    fixed, free : tuple of str
        A parameter is free when more than half of it (the norm of its
        exponents) lies in the combinations the data fix worse than `tol`.
    tol : float
    """

    names: tuple
    singular_values: np.ndarray
    directions: np.ndarray
    relative_stderr: np.ndarray
    sensitivity: np.ndarray
    fixed: tuple
    free: tuple
    tol: float

    def combinations(self) -> list:
        """Each combination as text, ``"mu_s^+0.71 q33^-0.70: 1.2 %"``, best fixed first."""
        out = []
        for s, v in zip(self.singular_values, self.directions):
            terms = " ".join(f"{n}^{e:+.2f}" for n, e in zip(self.names, v) if abs(e) >= 0.05)
            rel = 1.0 / s if s > 0 else math.inf
            out.append(f"{terms}: {100 * rel:.3g} %" + ("" if rel < self.tol else " (free)"))
        return out

    def __str__(self):
        lines = [f"{'':>7} {'rel. stderr':>12} {'max d ln step / d ln p':>24}"]
        for n, se, sens in zip(self.names, self.relative_stderr, self.sensitivity):
            lines.append(f"{n:>7} {100 * se:11.3g}% {sens:24.3g}{'' if se < self.tol else '   free'}")
        lines.append("combinations (singular directions): " + "; ".join(self.combinations()))
        return "\n".join(lines)


def identifiability_report(names, J, sens, tol):
    """Singular directions of J; a parameter is free when it lies mostly (> half) in the weak ones.

    A direction is weak when the data fix it worse than `tol` (1 / s > tol).
    A fixed parameter's relative standard error is computed in the strong
    directions (the weak combinations held at the prior); a free one's over
    all of them (large or infinite).
    """
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    vt = vt * np.where(vt[np.arange(vt.shape[0]), np.argmax(np.abs(vt), axis=1)] < 0, -1.0, 1.0)[:, None]
    with np.errstate(divide="ignore"):
        inv2 = np.where(s > 0, 1.0 / s, np.inf) ** 2
    strong = inv2 < tol**2
    share = np.sqrt(np.sum(vt[~strong] ** 2, axis=0))
    free_mask = share > 0.5
    with np.errstate(invalid="ignore"):
        se_strong = np.sqrt(np.sum(vt[strong] ** 2 * inv2[strong, None], axis=0))
        se_all = np.sqrt(np.sum(np.where(vt**2 > 0, vt**2 * inv2[:, None], 0.0), axis=0))
    marginal = np.where(free_mask, se_all, se_strong)
    fixed = tuple(n for n, f in zip(names, free_mask) if not f)
    free = tuple(n for n, f in zip(names, free_mask) if f)
    return Identifiability(tuple(names), s, vt, marginal, sens, fixed, free, tol)
