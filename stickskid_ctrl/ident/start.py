"""The linear first estimate of the layer: mode frequencies and damping from each signal.

Steiglitz-McBride per signal (with the diagnosed delay,
:mod:`stickskid_ctrl.ident.linear_estimate`); the modes are assigned to the
axial and transversal effects, tried at their aliases one sample rate up,
and turned into candidate layer values; the candidate the model with its
nuisances explains best starts the fit. The refusals (sampling, length,
aliases) are decided here.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..model.params import layer_coefficients
from .diagnosis import ALIAS_GUARD, alias_refusal, check_length, check_sampling, finite_freqs
from .fit import Problem, least_squares_fit
from .linear_estimate import aliases, dc_gain, modes, steiglitz_mcbride
from .model import _phi_inertia_offset, simulate_model
from .options import AXIAL, MIXED, TRANSVERSAL

__all__ = ["best_start", "candidate", "channel_modes", "check_modes", "check_prior", "mode_assignments"]

def check_prior(params, fs, duration):
    prior_f = finite_freqs(params)
    if prior_f:
        check_sampling(max(prior_f), fs, "the resonance of `params`")
        check_length(min(prior_f), duration, "the slowest resonance of `params`")


def channel_modes(est, names, diagnosis):
    """Per signal: its modes (w, zeta) and static gain from Steiglitz-McBride with the diagnosed delay."""
    out = {}
    for name in names:
        order = 4 if name in MIXED else 2
        if est.t.size < 10 * order:
            raise ValueError(f"`data` has {est.t.size} estimation samples: too few to identify a model of "
                             f"order {order}")
        d = diagnosis.delayed.get(name, 0)
        sm = steiglitz_mcbride(est.U, est.signals[name], order, delay=d, extra_taps=1 if d else 0)
        out[name] = (modes(sm.a, 1.0 / est.sample_rate), dc_gain(sm.a, sm.b))
    return out


def mode_assignments(chan, names):
    """(axial, transversal) mode pairs the channels allow, each (w, zeta) or None."""
    ax_src = next((n for n in names if n in AXIAL), None)
    tr_src = next((n for n in names if n in TRANSVERSAL), None)
    mx_src = next((n for n in names if n in MIXED), None)
    ax_mode = chan[ax_src][0][-1] if ax_src and chan[ax_src][0] else None
    tr_mode = chan[tr_src][0][-1] if tr_src and chan[tr_src][0] else None
    if mx_src is None or (ax_mode is not None and tr_mode is not None):
        return [(ax_mode, tr_mode)]
    mm = chan[mx_src][0]
    if len(mm) == 1:
        return [(mm[0], tr_mode) if ax_mode is None else (ax_mode, mm[0])]
    if len(mm) < 2:
        return [(ax_mode, tr_mode)]
    pick = mm[-2:]
    if ax_mode is not None:
        return [(ax_mode, max(pick, key=lambda m: abs(m[0] - ax_mode[0])))]
    if tr_mode is not None:
        return [(max(pick, key=lambda m: abs(m[0] - tr_mode[0])), tr_mode)]
    return [(pick[0], pick[1]), (pick[1], pick[0])]


def check_modes(assignments, fit, params, fs, duration):
    want_ax = any(f in fit for f in ("a2", "b2"))
    want_tr = any(f in fit for f in ("a1", "b1"))
    for what, want, idx, prior_ok in (("axial (a2, b2)", want_ax, 0, params.a2 > 0),
                                      ("transversal (a1, b1)", want_tr, 1, params.a1 > 0)):
        if want and all(asg[idx] is None for asg in assignments) and not prior_ok:
            raise ValueError(f"no measured signal shows a resonance of the {what} mode, and `params` has none "
                             "to start from: measure a signal that sees it")
    found = [m[0] / (2 * math.pi) for asg in assignments for m in asg if m is not None]
    for f in found:
        if f > ALIAS_GUARD * fs:
            raise ValueError(
                f"a resonance estimated at {f:.4g} Hz lies at the Nyquist frequency {fs / 2:.4g} Hz of the "
                f"sample rate {fs:.4g} Hz: the true one may be above and aliased; sample at least twice as fast "
                "as the fastest resonance"
            )
    if found:
        check_length(min(found), duration, "the slowest resonance estimated from the data")
    # Each discrete pole pair is also the image of resonances one sample rate
    # higher (aliases): try those too, so that data sampled too slowly show it.
    return [(ax_a, tr_a) for ax, tr in assignments
            for ax_a in (aliases(ax, fs) if want_ax else [ax]) for tr_a in (aliases(tr, fs) if want_tr else [tr])]


def candidate(params, cond, fit, gains, chan, names, mode_pair, fs):
    """The layer values of one mode assignment (and the gains scaled to the channels' static gains)."""
    ax, tr = mode_pair
    ax_src = next((n for n in names if n in AXIAL), None)
    tr_src = next((n for n in names if n in TRANSVERSAL), None)
    changes = {}
    if gains and "q33" in fit and ax_src is not None:
        # DC gain of phi is q33 d33 / ri (dz: ri times it): scale the prior's q33
        a0 = simulate_model(params, cond, [ax_src], np.ones(2), fs)[0, 0]
        changes["q33"] = max(params.q33 * chan[ax_src][1] / a0, 1e-6)
    if gains and "q31" in fit and tr_src is not None:
        p_tr = params if params.a1 > 0 or params.b1 > 0 else dataclasses.replace(params, a1=1e-14, b1=1e-10)
        a0 = simulate_model(p_tr, cond, [tr_src], np.ones(2), fs)[0, 0]
        changes["q31"] = max(params.q31 * chan[tr_src][1] / a0, 1e-6)
    base = dataclasses.replace(params, **changes)
    if any(f in fit for f in ("a2", "b2")):
        w, z = ax if ax is not None else (1.0 / math.sqrt(params.a2 + _phi_inertia_offset(params, cond)), 0.01)
        a_seen, b2 = layer_coefficients(w / (2 * math.pi), max(z, 1e-4))
        a2 = max(a_seen - _phi_inertia_offset(base, cond), 1e-3 * a_seen)  # the apparent a2 less the hemisphere's part
        changes.update(a2=a2, b2=b2)
    if any(f in fit for f in ("a1", "b1")):
        w, z = tr if tr is not None else (1.0 / math.sqrt(params.a1), 0.01)
        a1, b1 = layer_coefficients(w / (2 * math.pi), max(z, 1e-4))
        changes.update(a1=a1, b1=b1)
    return dataclasses.replace(params, **changes)


def _cost(est, n_est, fit, c, spec, scale, delays, refine):
    prob = Problem(est, n_est, fit, c, spec, scale, est.t)
    theta = prob.pack(c, delays)
    if refine:  # a few model runs: the delays (and the layer) settle near the candidate
        theta = least_squares_fit(prob, theta, 30, passes=1, jac="2-point")[0].x
        prob.scale = scale  # (the fit re-weights; costs compare at the same weights)
    return float(np.sum(prob.residual(theta) ** 2)), prob.delays(theta), prob.params(theta)


def best_start(est, n_est, fit, candidates, expanded, spec, diagnosis, delay_free):
    """The candidate the model explains best, refusing one above the Nyquist frequency.

    Returns the candidate and the spec to fit. When an alias above Nyquist
    explains best and the signals' delays may be estimated (`delay_free`,
    the signals whose delay is neither known nor ruled out), the best alias and
    the best candidate below Nyquist are compared again with a delay per signal
    fitted to each: a delay's phase lag is what an alias fakes. If the one
    below wins or ties, or the alias's refinement itself comes below Nyquist
    (a delay of about a sample, which the whole-sample look misses when a
    spare numerator tap takes it up), the fit goes on with the delays;
    otherwise the refusal stands.
    """
    fs = est.sample_rate
    scale = np.std(np.column_stack([est.signals[n] for n in est.signal_names]), axis=0)
    costs = [_cost(est, n_est, fit, c, spec, scale, diagnosis.delayed, False)[0] for c in candidates]
    best = int(np.argmin(costs))

    def above(i):
        return [m[0] / (2 * math.pi) for m in expanded[i] if m is not None and m[0] > math.pi * fs]

    if not above(best):
        return candidates[best], spec
    inband = [i for i in range(len(candidates)) if not above(i)]
    if inband and delay_free:
        lagged = dataclasses.replace(spec, delay_fit=tuple(dict.fromkeys(spec.delay_fit + tuple(delay_free))))
        start = {n: float(max(diagnosis.delay.get(n, 0), 0.5)) for n in delay_free}
        i_in = min(inband, key=lambda i: costs[i])
        c_alias, _, p_alias = _cost(est, n_est, fit, candidates[best], lagged, scale, start, True)
        c_in = _cost(est, n_est, fit, candidates[i_in], lagged, scale, start, True)[0]
        # the alias loses, ties (the two refined to one model), or left Nyquist on the way
        if c_in <= c_alias or max(finite_freqs(p_alias), default=0.0) < fs / 2:
            return candidates[i_in], lagged
    raise ValueError(alias_refusal(max(above(best)), fs, diagnosis, 1.0 / fs))
