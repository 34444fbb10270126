"""The prediction-error fit of the layer with its nuisance terms.

For a parameter vector theta (ln of the fitted layer values, then each
estimated delay and sensor time constant in samples, then the atanh of each
noise model's reflection coefficients), :class:`Problem` computes, signal by
signal, the model's response to the drive (:class:`~stickskid_ctrl.ident.model.SampledResponse`),
the output error e_i = (y_i - y_model_i) / s_i, and whitens it by the noise
model, w_i = A_i(q) e_i: the prediction error of a Box-Jenkins model whose
noise is 1 / A_i(q) times white. The terms linear in the data -- the state
at the first sample (less rest at U[0]), each offset and drift -- are
solved for by least squares inside (variable projection), so the outer
:func:`scipy.optimize.least_squares` sees only theta, and the covariance of
theta from its Jacobian is that of theta with the linear terms estimated.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from ._lsq import lstsq_tall, matvec
from .model import SampledResponse, linear_model, measurement_model
from .nuisance import ar_polynomial, trend_basis

__all__ = ["ModelSpec", "Problem", "least_squares_fit"]

#: Largest delay (samples) and sensor time constant (samples) the fit explores.
MAX_DELAY_SAMPLES = 20.0
MAX_TAU_SAMPLES = 5.0
# A sensor time constant below this (samples) is taken as none: its effect,
# about a delay of that many samples, is far below any noise.
_TAU_NONE = 1e-3
# Responses kept by Problem.deterministic (the point of a Jacobian and a few steps).
_CACHED = 4
#: Tolerances of the least-squares passes (relative change of the cost, of theta, scaled
#: gradient). At the weights of the innovations the cost is about half the rows (3500 for
#: two signals of 3500 samples) and a move of one standard error raises it by 1/2: a step
#: that lowers it by 1e-10 of itself is 7e-7 of that rise, which leaves the fit a few 1e-3
#: standard errors from the optimum (even at a linear convergence rate of 0.9); the steps
#: a tolerance of 1e-12 adds move no estimate by more.
LSQ_TOL = 1e-10


@dataclass(frozen=True)
class ModelSpec:
    """The nuisance terms a model of a record holds (signal names as keys).

    Attributes
    ----------
    initial : bool
        The state at the first sample is estimated (else: rest at U[0]).
    trend : tuple of str
        Signals with an offset and a drift.
    delay_fit : tuple of str
        Signals whose delay is estimated.
    delay_fixed : dict of str -> float
        Known delays (samples).
    sensor_fit : dict of str -> int
        Signals whose sensor bandwidth is estimated, with the low-pass order.
    sensor_fixed : dict of str -> (float, int)
        Known sensors: time constant (samples) and order.
    ar : dict of str -> int
        Order of each signal's AR noise model (absent: white).
    """

    initial: bool = False
    trend: tuple = ()
    delay_fit: tuple = ()
    delay_fixed: dict = field(default_factory=dict)
    sensor_fit: dict = field(default_factory=dict)
    sensor_fixed: dict = field(default_factory=dict)
    ar: dict = field(default_factory=dict)

    def without(self, **drop):
        """A copy with the named entries removed: ``without(trend=("dz",), initial=True)``."""
        changes = {}
        for key, names in drop.items():
            value = getattr(self, key)
            if key == "initial":
                changes[key] = False if names else value
            elif isinstance(value, tuple):
                changes[key] = tuple(n for n in value if n not in names)
            else:
                changes[key] = {k: v for k, v in value.items() if k not in names}
        return dataclasses.replace(self, **changes)


class Problem:
    """The weighted, whitened, projected prediction errors of a record under a ModelSpec.

    Parameters
    ----------
    record : ResponseRecord
    n_fit : int
        Samples of `record` the linear terms are fitted on (the rest are
        predicted).
    fit : sequence of str
        Layer names in theta (their logarithms).
    base : Parameters
        Values of everything not fitted.
    spec : ModelSpec
    scale : ndarray
        s_i, the weight 1 / s_i of each signal.
    t_ref : ndarray
        Times of the estimation data (the drift's span).
    """

    def __init__(self, record, n_fit, fit, base, spec, scale, t_ref):
        self.names = record.signal_names
        self.cond = record.condition
        self.hold = record.input_hold
        self.ts = 1.0 / record.sample_rate
        self.u = record.U
        self.Y = np.column_stack([record.signals[n] for n in self.names])
        self.n_fit = n_fit
        self.fit, self.base, self.spec = list(fit), base, spec
        self.scale = np.asarray(scale, dtype=float)
        n_layer = len(self.fit)
        self.slots = {}
        k = n_layer
        for key, names in (("delay", spec.delay_fit), ("tau", tuple(spec.sensor_fit))):
            for n in names:
                self.slots[(key, n)] = k
                k += 1
        for n, p in spec.ar.items():
            self.slots[("ar", n)] = slice(k, k + p)
            k += p
        self.size = k
        # entries of theta the response depends on: the layer's, delays, sensors (the AR ones last)
        self.n_response = n_layer + len(spec.delay_fit) + len(spec.sensor_fit)
        self._cache = {}
        self.n_layer = linear_model(base, self.cond, self.names)[0].shape[0]
        self.trend = trend_basis(record.t, t_ref)
        self.bounds = (np.full(k, -np.inf), np.full(k, np.inf))
        for (key, _), j in self.slots.items():
            if key != "ar":
                self.bounds[0][j] = 0.0
                self.bounds[1][j] = MAX_DELAY_SAMPLES if key == "delay" else MAX_TAU_SAMPLES

    @property
    def bounded(self):
        """True when some entry of theta has a bound."""
        return bool(np.any(np.isfinite(self.bounds[0])))

    # ------------------------------------------------------------- theta
    def pack(self, params, delays=None, taus=None, reflections=None):
        """theta from layer values, delays and time constants (samples), reflection coefficients."""
        theta = np.zeros(self.size)
        theta[:len(self.fit)] = [math.log(getattr(params, k)) for k in self.fit]
        for (key, n), j in self.slots.items():
            if key == "delay":
                theta[j] = (delays or {}).get(n, 0.5)
            elif key == "tau":
                theta[j] = (taus or {}).get(n, 0.2)
            else:
                ks = (reflections or {}).get(n, np.zeros(self.spec.ar[n]))
                theta[j] = np.arctanh(np.clip(ks, -0.999, 0.999))
        return theta

    def params(self, theta):
        """The Parameters of theta."""
        return dataclasses.replace(self.base, **{k: float(math.exp(v)) for k, v in zip(self.fit, theta)})

    def delays(self, theta):
        """Delay (samples) of each signal."""
        return [float(theta[self.slots[("delay", n)]]) if ("delay", n) in self.slots
                else float(self.spec.delay_fixed.get(n, 0.0)) for n in self.names]

    def sensors(self, theta):
        """Signal -> (time constant in samples, order) of the sensors with one."""
        out = dict(self.spec.sensor_fixed)
        for n, order in self.spec.sensor_fit.items():
            out[n] = (float(theta[self.slots[("tau", n)]]), order)
        return {n: v for n, v in out.items() if v[0] > _TAU_NONE}

    def noise_polynomials(self, theta):
        """Signal -> A_i(q) of the AR noise models."""
        return {n: ar_polynomial(np.tanh(theta[self.slots[("ar", n)]])) for n in self.spec.ar}

    # ------------------------------------------------------------ response
    def _first_row(self, i, name):
        p = self.spec.ar.get(name, 0)
        if not self.spec.initial:
            return p
        if name in self.spec.delay_fit:
            return p + int(MAX_DELAY_SAMPLES)
        return p + math.ceil(self.spec.delay_fixed.get(name, 0.0))

    def deterministic(self, theta):
        """The model's response from rest (N, signals) and the columns of the linear terms (N, signals, q).

        Kept for the last few thetas by their layer, delay and sensor entries: the noise
        models' entries only whiten, so the Jacobian's columns of those entries and the
        innovations of a theta just fitted reuse the response (the arrays are not to be
        written to)."""
        key = theta[:self.n_response].tobytes()
        hit = self._cache.get(key)
        if hit is None:
            hit = self._deterministic(theta)
            if len(self._cache) >= _CACHED:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = hit
        return hit

    def _deterministic(self, theta):
        p = self.params(theta)
        taus = {n: (tau * self.ts, order) for n, (tau, order) in self.sensors(theta).items()}
        A, B, C = measurement_model(p, self.cond, self.names, taus)
        model = SampledResponse(A, B, C, self.ts)
        delays = self.delays(theta)
        forced = model.outputs(model.states(self.u, self.hold), self.u, self.hold, delays)
        n, m = self.Y.shape
        blocks = []
        if self.spec.initial:  # the layer's states: a sensor's own decay within a sample or two
            blocks.append(model.free_response(n, delays, self.n_layer))
        for name in self.spec.trend:
            cols = np.zeros((n, m, 2))
            cols[:, self.names.index(name)] = self.trend
            blocks.append(cols)
        basis = np.concatenate(blocks, axis=2) if blocks else np.zeros((n, m, 0))
        return forced, basis, model.n_states

    def solve(self, theta):
        """Whitened weighted errors, their linear columns, the rows used per signal and the linear solution."""
        forced, basis, _ = self.deterministic(theta)
        polys = self.noise_polynomials(theta)
        r_parts, b_parts, rows = [], [], []
        for i, name in enumerate(self.names):
            e = (self.Y[:, i] - forced[:, i]) / self.scale[i]
            Bi = basis[:, i, :] / self.scale[i]
            if name in polys:
                e = _whiten(polys[name], e)
                if Bi.shape[1]:
                    Bi = _whiten(polys[name], Bi)
            lo = self._first_row(i, name)
            r_parts.append(e[lo:self.n_fit])
            b_parts.append(Bi[lo:self.n_fit])
            rows.append((lo, self.n_fit))
        r, Bw = np.concatenate(r_parts), np.concatenate(b_parts)
        coef = lstsq_tall(Bw, r)
        return r - matvec(Bw, coef), Bw, coef, rows

    def residual(self, theta):
        """The vector least_squares minimises (a large constant where theta makes no valid model)."""
        try:
            r = self.solve(theta)[0]
        except (ValueError, np.linalg.LinAlgError):
            return np.full(self.n_rows, 1e6)
        return r if np.all(np.isfinite(r)) else np.full(r.size, 1e6)

    @property
    def n_rows(self):
        """Length of the residual vector."""
        return sum(self.n_fit - self._first_row(i, n) for i, n in enumerate(self.names))

    def prediction(self, theta, coef):
        """The model's deterministic output (N, signals): response, initial state, offsets, drifts."""
        forced, basis, _ = self.deterministic(theta)
        return forced + matvec(basis, coef) if coef.size else forced

    def innovations(self, theta):
        """Per signal, the whitened error in SI (rows used), and the raw output error."""
        r, _, coef, rows = self.solve(theta)
        out, k = {}, 0
        raw = self.Y - self.prediction(theta, coef)
        for i, name in enumerate(self.names):
            lo, hi = rows[i]
            out[name] = (r[k:k + hi - lo] * self.scale[i], raw[:self.n_fit, i], lo)
            k += hi - lo
        return out


def _whiten(a, x):
    """A(q) x along the first axis, zero before the first sample: what
    ``scipy.signal.lfilter(a, [1], x, axis=0)`` gives, by the p + 1 shifted sums (lfilter
    runs an FIR column by column through apply_along_axis, slower than the model)."""
    out = a[0] * x
    for j in range(1, a.size):
        out[j:] += a[j] * x[:-j]
    return out


def least_squares_fit(problem, theta, max_nfev, passes=6, jac="3-point"):
    """Minimise the problem's residual, re-weighting each signal by its innovation rms (up to `passes` times).

    The passes go on until the weights settle (within 2 %): the covariance
    s^2 (J^T J)^-1 pools the signals' residuals, which holds only when each
    is weighted by its own noise. Weights of the start's misfit (a delay
    started samples off: 30 times the noise on one signal, 3 on the other)
    left the intervals of one mode 4 times too wide and the other's too
    narrow.

    Returns
    -------
    res : scipy.optimize.OptimizeResult
        Of the last pass.
    nfev : int
        Model runs over all passes.
    """
    nfev, res = 0, None
    kwargs = {"bounds": problem.bounds} if problem.bounded else {}
    for _ in range(passes):
        s = problem.scale.copy()
        res = scipy.optimize.least_squares(problem.residual, theta, jac=jac, x_scale=1.0, max_nfev=max_nfev,
                                           xtol=LSQ_TOL, ftol=LSQ_TOL, gtol=LSQ_TOL, **kwargs)
        nfev += res.nfev
        theta = res.x
        inn = problem.innovations(theta)
        problem.scale = np.maximum([np.sqrt(np.mean(inn[n][0] ** 2)) for n in problem.names], 1e-300)
        if np.allclose(problem.scale, s, rtol=0.02, atol=0.0):  # (scales of 1e-10 m: no absolute floor)
            break
    return res, nfev
