"""A look at a record before the fit, and the refusals that follow from it.

:func:`diagnose` asks of each measured signal what a lab log may hide:

* **a delay** -- an ARX model
  (:func:`~stickskid_ctrl.ident.linear_estimate.delay_scan`) with its
  numerator shifted by 0, 1, .. whole samples: a delayed signal is explained
  far better by a shifted numerator (an unshifted one would need poles
  above the Nyquist frequency to fake the phase);
* **a record that does not start at rest** -- the same regression with and
  without the first samples' equation error (the state before the record):
  at rest those columns explain nothing;
* **coloured noise** -- the order (by BIC) and pole of an AR model of that
  regression's residual, which approaches the output noise as the
  iterations converge.

Evidence is ``n ln(loss_without / loss_with)``, a likelihood-ratio
statistic (chi-square with a few degrees of freedom when the simpler
model holds); :data:`EVIDENCE` is the level above which a nuisance is
taken as present.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.params import Parameters, check_params
from .dataio import ResponseRecord
from .linear_estimate import delay_scan, steiglitz_mcbride
from .nuisance import fit_ar

__all__ = ["ALIAS_GUARD", "EVIDENCE", "MIN_PERIODS", "Diagnosis", "diagnose"]

#: Shortest record accepted, in periods of the slowest mode.
MIN_PERIODS = 10
#: A resonance estimated above this fraction of the sample rate may be an alias.
ALIAS_GUARD = 0.48
#: Likelihood-ratio evidence above which a nuisance is taken as present
#: (chi-square with 1 to 4 degrees of freedom exceeds 30 with probability < 2e-6).
EVIDENCE = 30.0
#: Whole samples of delay tried.
MAX_DELAY = 10


@dataclass(frozen=True)
class Diagnosis:
    """What :func:`diagnose` found, per signal.

    Attributes
    ----------
    delay : dict of str -> int
        Whole samples of delay that explain the signal best.
    delay_evidence : dict of str -> float
        Evidence for that delay against none.
    transient_evidence : dict of str -> float
        Evidence that the record starts away from rest.
    noise_order : dict of str -> int
        Order of the AR noise model BIC picks (0: white).
    noise_pole : dict of str -> float
        Its largest real pole (0 when white).
    """

    delay: dict
    delay_evidence: dict
    transient_evidence: dict
    noise_order: dict
    noise_pole: dict

    @property
    def delayed(self) -> dict:
        """Signals with a delay of a sample or more."""
        return {k: d for k, d in self.delay.items() if d > 0 and self.delay_evidence[k] > EVIDENCE}

    @property
    def at_rest(self) -> bool:
        """False when an axial signal (phi, dz: one mode, which their model order holds exactly) shows the
        record starting away from rest. The others see both modes through a model of one, whose misfit
        the transient's columns also take up; for them the fit's residuals decide."""
        return not any(v > EVIDENCE for k, v in self.transient_evidence.items() if k in ("phi", "dz"))

    @property
    def coloured(self) -> dict:
        """Signals whose noise is not white, with their AR pole."""
        return {k: self.noise_pole[k] for k, p in self.noise_order.items() if p > 0}

    def notes(self, ts) -> list:
        """One sentence per finding, `ts` the sample interval (s)."""
        out = [f"{k} lags the drive by about {d} samples ({d * ts:.3g} s)" for k, d in self.delayed.items()]
        if not self.at_rest:
            out.append("the record does not start at rest (its first samples ring)")
        out += [f"the noise on {k} is coloured (AR pole {p:.3g})" for k, p in self.coloured.items()]
        return out


def diagnose(record, orders):
    """Look for a delay, a start away from rest and coloured noise in `record`.

    Parameters
    ----------
    record : ResponseRecord
        The estimation data.
    orders : dict of str -> int
        Model order of each signal (2 per mode it sees).

    Returns
    -------
    Diagnosis
    """
    u = record.U
    delay, d_ev, t_ev, n_ord, n_pole = {}, {}, {}, {}, {}
    for name, order in orders.items():
        y = record.signals[name]
        max_delay = min(MAX_DELAY, y.size // 50)
        best, losses = delay_scan(u, y, order, max_delay)
        sm = steiglitz_mcbride(u, y, order, delay=best, extra_taps=1)
        delay[name] = best
        d_ev[name] = float(sm.rows * math.log(losses[0] / losses[best]))
        t_ev[name] = float(sm.rows * math.log(sm.loss_at_rest / sm.loss))
        p, a = fit_ar(sm.residual)
        n_ord[name] = p
        n_pole[name] = float(np.max(np.real(np.roots(a)))) if p else 0.0
    return Diagnosis(delay=delay, delay_evidence=d_ev, transient_evidence=t_ev, noise_order=n_ord,
                     noise_pole=n_pole)


# ---------------------------------------------------------------- refusals
def check_record(rec, name):
    """TypeError unless `rec` is a ResponseRecord."""
    if not isinstance(rec, ResponseRecord):
        raise TypeError(f"`{name}` must be a ResponseRecord (see stickskid_ctrl.ident.dataio.read_record), "
                        f"got {type(rec).__name__}")


def check_prior(params):
    """The prior: `params`, or the dynamic set for None; TypeError for anything else."""
    return Parameters.dynamic() if params is None else check_params(params)


def check_excitation(est):
    """Refuse a constant input or signal: nothing to identify."""
    u = est.U
    if not np.ptp(u) > 1e-12 * max(1.0, float(np.max(np.abs(u)))):
        raise ValueError(
            f"`data` has a constant input U = {float(u[0])!r} V over its estimation part: a constant voltage "
            "excites no dynamics, so there is nothing to identify"
        )
    for name, y in est.signals.items():
        if not np.ptp(y) > 0:
            raise ValueError(f"`data` signal {name!r} is constant ({float(y[0])!r}): no response to identify from")


def finite_freqs(params):
    """The layer's finite natural frequencies (Hz)."""
    return [f for f, _ in params.layer_frequencies() if math.isfinite(f)]


def check_sampling(f_max, fs, what):
    """Refuse a sample rate below twice the resonance `f_max` (Hz)."""
    if fs < 2.0 * f_max:
        raise ValueError(
            f"the sample rate {fs:.4g} Hz is below twice {what}, {f_max:.4g} Hz: that resonance would alias "
            f"onto a wrong frequency; sample at {2 * f_max:.4g} Hz or more (five times is comfortable)"
        )


def check_length(f_min, duration, what):
    """Refuse an estimation record shorter than MIN_PERIODS periods of `f_min` (Hz)."""
    if duration * f_min < MIN_PERIODS:
        raise ValueError(
            f"the estimation record lasts {duration:.4g} s, {duration * f_min:.3g} periods of {what} "
            f"({f_min:.4g} Hz): at least {MIN_PERIODS} periods are needed (and light damping needs more, about "
            "1/(zeta f) periods to show its decay); record longer"
        )


def alias_refusal(f_above, fs, diagnosis, ts):
    """The message for data explained best by a resonance above Nyquist (`f_above`, Hz)."""
    msg = (f"the data are explained best by a resonance at {f_above:.4g} Hz, above the Nyquist frequency "
           f"{fs / 2:.4g} Hz: the sample rate {fs:.4g} Hz is below twice the fastest resonance, which aliases; "
           f"sample at {2 * f_above:.4g} Hz or more")
    if diagnosis is not None and diagnosis.delayed:
        msg += ("; or, since " + "; ".join(diagnosis.notes(ts)[:len(diagnosis.delayed)])
                + ", the phase lag of a delay: give `delay=` (s) or the record's sidecar 'delay'")
    return msg
