"""The model of an identification experiment: the layer, the sensors, the sampled response.

The layer's part (:func:`linear_model`) is the plant's stick phase
linearised about phi = 0 (:func:`stickskid_ctrl.model.plant.stick_matrices`)
for the experiment's condition (:func:`stickskid_ctrl.ident.experiment.plant_parameters`:
J = J_C when free, the stick inertia on the spindle), with outputs

* phi, and dz = ri sin(phi) ~ ri phi (6);
* dx_C, the state of the transversal effect (5), which sees phi'' through
  sigma = -J phi'' / (2 ri S);
* x or theta, the alumina position (46) or angle (25), linearised.

In that model the axial mode has the apparent coefficient a2 + k0 J / ri
(docs/model.md §6): the hemisphere's inertia is known from the geometry, so a2 is
the layer's own. :func:`measurement_model` puts a sensor low-pass
(:func:`stickskid_ctrl.ident.nuisance.sensor_filter`) after any output, and
:class:`SampledResponse` propagates the whole exactly for the input hold
(first- or zero-order, modal form), at the samples or a fraction of a sample
earlier (a delay), from rest at U[0] or from any initial state.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg
import scipy.signal

from ..model.plant import position_partials, stick_matrices
from ..sim.lti import modal_form, ramp_hold
from .dataio import SIGNALS, check_condition
from .experiment import plant_parameters
from .nuisance import sensor_filter

__all__ = ["SampledResponse", "linear_model", "measurement_model", "simulate_model"]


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



def measurement_model(params, condition, signals, sensors=None):
    """:func:`linear_model` with a sensor low-pass after the signals that have one.

    Parameters
    ----------
    params : Parameters
    condition : dict
    signals : sequence of str
    sensors : dict of str -> (float, int), optional
        Signal -> (time constant tau (s), order) of its sensor
        (:func:`~stickskid_ctrl.ident.nuisance.sensor_filter`); a signal not
        named, or with tau = 0, is measured directly.

    Returns
    -------
    A, B, C : ndarray
        As :func:`linear_model`, the sensors' states appended after the
        layer's, in the order of `signals`.
    """
    A, B, C = linear_model(params, condition, signals)
    sensors = {k: v for k, v in (sensors or {}).items() if v[0] > 0}
    if not sensors:
        return A, B, C
    blocks, rows = [A], []
    n = A.shape[0]
    col = {}
    for name, (tau, order) in sensors.items():
        col[name] = n + sum(b.shape[0] for b in blocks[1:])
        blocks.append(sensor_filter(tau, order)[0])
    Aa = scipy.linalg.block_diag(*blocks)
    Ba = np.concatenate((B, np.zeros(Aa.shape[0] - n)))
    for i, name in enumerate(signals):
        row = np.zeros(Aa.shape[0])
        if name in sensors:
            As, Bs, Cs = sensor_filter(*sensors[name])
            j = col[name]
            Aa[j:j + As.shape[0], :n] = np.outer(Bs, C[i])  # the sensor's input is the layer's output
            row[j:j + As.shape[0]] = Cs
        else:
            row[:n] = C[i]
        rows.append(row)
    return Aa, Ba, np.array(rows)


def _phi12(x):
    # (e^x - 1) / x and (e^x - 1 - x) / x^2, with their series where x is small
    x = np.asarray(x, dtype=complex)
    safe = np.where(x == 0, 1, x)
    f1 = np.where(np.abs(x) > 1e-6, np.expm1(x) / safe, 1 + x / 2)
    f2 = np.where(np.abs(x) > 1e-4, (np.expm1(x) - x) / safe**2, 0.5 + x / 6)
    return f1, f2


class SampledResponse:
    """Exact sampled response of ``dx/dt = A x + B U, y = C x`` for a held input.

    Time runs in units of the sample interval ts and the modal form is that
    of the balanced matrix (:func:`~stickskid_ctrl.sim.lti.modal_form`; A spans
    w^2 ~ 1e13 to 1 before scaling). Between samples U moves as the hold says
    (linear or held); the modal state a fraction s of an interval after sample j
    is ``e^(lam s) z_j + beta (u_j f1(lam s) s + (u_(j+1) - u_j) f2(lam s) s^2)``,
    which gives the outputs at any delay. A defective (repeated-mode) model
    falls back to exact sampling (:func:`~stickskid_ctrl.sim.lti.ramp_hold`)
    in real arithmetic.

    Parameters
    ----------
    A, B, C : ndarray
        The continuous model (SI).
    ts : float
        Sample interval (s).
    """

    def __init__(self, A, B, C, ts):
        lam, V, Vinv, cond = modal_form(A * ts)
        self.n_states = A.shape[0]
        self.modal = bool(cond <= 1e10 and np.all(np.abs(lam) >= 1e-12))
        if self.modal:
            self.lam = lam
            self.beta = Vinv @ (B * ts).astype(complex)
            self.c = C @ V
            self.to_modal = Vinv  # physical state -> modal
        else:
            self.Ab, self.Bb, self.Cb = A * ts, B * ts, C

    def _step(self, s, hold):
        # state map over a fraction s of an interval: x -> Phi x + G1 u_j + G2 (u_(j+1) - u_j)
        if self.modal:
            f1, f2 = _phi12(self.lam * s)
            return np.exp(self.lam * s), self.beta * f1 * s, (self.beta * f2 * s * s if hold == "linear" else 0 * f2)
        Phi, G0, G1 = ramp_hold(self.Ab, self.Bb, s)  # slope per sample interval
        return Phi, G0, (G1 if hold == "linear" else np.zeros(self.n_states))

    def states(self, u, hold):
        """States at the samples (modal or balanced), from rest at u[0]; shape (len(u), n)."""
        if self.modal:
            lam = self.lam
            el, g1, g2 = self._step(1.0, hold)
            z0 = -self.beta * u[0] / lam  # equilibrium at U[0]: dz/dt = lam z + beta u = 0
            Z = np.empty((u.size, lam.size), dtype=complex)
            uc = u.astype(complex)
            for i in range(lam.size):  # z_k = e^lam z_(k-1) + (g1 - g2) u_(k-1) + g2 u_k
                Z[:, i] = scipy.signal.lfilter([g2[i], g1[i] - g2[i]], [1.0, -el[i]], uc,
                                               zi=[z0[i] - g2[i] * u[0]])[0]
            return Z
        Phi, G1, G2 = self._step(1.0, hold)
        X = np.empty((u.size, self.n_states))
        X[0] = -np.linalg.solve(self.Ab, self.Bb) * u[0]
        for k in range(1, u.size):
            X[k] = Phi @ X[k - 1] + (G1 - G2) * u[k - 1] + G2 * u[k]
        return X

    def outputs(self, X, u, hold, delays=None):
        """Outputs at the samples, each delayed by its number of samples (>= 0, fractional).

        Before the first sample the system is at rest at u[0].
        """
        C = self.c if self.modal else self.Cb
        Y = np.empty((u.size, C.shape[0]))
        delays = np.zeros(C.shape[0]) if delays is None else np.asarray(delays, dtype=float)
        for i, dly in enumerate(delays):
            m = math.floor(dly)
            frac = dly - m
            if frac == 0:
                y = (X @ C[i]).real
                Y[m:, i] = y[:u.size - m]
                Y[:m, i] = y[0]
            else:  # the state (1 - frac) of an interval after sample k - m - 1, seen through row i of C
                Phi, G1, G2 = self._step(1.0 - frac, hold)
                j = np.arange(u.size) - m - 1
                jj = np.maximum(j, 0)
                uj, du = u[jj], u[np.minimum(jj + 1, u.size - 1)] - u[jj]
                c_phi = Phi * C[i] if self.modal else Phi.T @ C[i]
                Y[:, i] = ((X @ c_phi)[jj] + uj * (G1 @ C[i]) + du * (G2 @ C[i])).real
                Y[j < 0, i] = (X[0] @ C[i]).real
        return Y

    def free_response(self, n, delays=None, states=None):
        """Output columns of an initial state: ``Y[k, i, :] @ x0`` is output i's response to
        the first `states` physical states x0 (deviation from rest; default all), shape
        (n, outputs, states); zero before the (delayed) first sample."""
        p = self.c.shape[0] if self.modal else self.Cb.shape[0]
        delays = np.zeros(p) if delays is None else np.asarray(delays, dtype=float)
        states = self.n_states if states is None else states
        out = np.zeros((n, p, states))
        k = np.arange(n, dtype=float)
        if not self.modal:  # Phi^k by the loop, then the delay by expm(-A d)
            Phi = self._step(1.0, "zero")[0]
            P = np.empty((n, self.n_states, self.n_states))
            P[0] = np.eye(self.n_states)
            for i in range(1, n):
                P[i] = Phi @ P[i - 1]
        for i, dly in enumerate(delays):
            ok = k >= dly
            if self.modal:  # (k - d >= 0: no exponent of a fast sensor pole overflows)
                out[ok, i] = (_powers(k[ok][0] - dly if np.any(ok) else 0.0, int(np.sum(ok)), self.lam)
                              @ (self.c[i][:, None] * self.to_modal[:, :states])).real
            else:
                back = self.Cb[i] @ scipy.linalg.expm(-self.Ab * dly)
                out[ok, i] = np.einsum("kjl,j->kl", P[ok], back)[:, :states]
        return out


def _powers(t0, count, lam, block=64):
    """``exp(lam (t0 + q))`` for q = 0 .. count - 1, shape (count, lam.size): an exponential per
    block of `block` samples times one per place in the block (Re lam <= 0 and t0 >= 0: no
    overflow; relative error a few eps)."""
    n_blocks = -(-count // block)
    inner = np.exp(np.outer(np.arange(block), lam))
    outer = np.exp(np.outer(t0 + block * np.arange(n_blocks), lam))
    return (outer[:, None, :] * inner[None, :, :]).reshape(n_blocks * block, lam.size)[:count]


def simulate_model(params, condition, signals, U, sample_rate, *, input_hold="linear", delay=None, sensor=None):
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
    delay : dict of str -> float, optional
        Delay (s, >= 0) of each signal named; the others have none.
    sensor : dict of str -> (float, int), optional
        Sensor bandwidth (Hz, -3 dB) and low-pass order (1 or 2) of each
        signal named (:func:`~stickskid_ctrl.ident.nuisance.sensor_filter`).

    Returns
    -------
    ndarray, shape (n, len(signals))
        SI units.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> U = np.r_[0.0, np.full(9, 10.0)]
    >>> y = simulate_model(Parameters.dynamic(), {"kind": "free"}, ["dz"], U, 5e6)
    >>> y2 = simulate_model(Parameters.dynamic(), {"kind": "free"}, ["dz"], U, 5e6, delay={"dz": 0.4e-6})
    >>> bool(np.allclose(y2[2:], y[:-2]) and np.all(y2[:3] == 0))   # two samples later
    True
    """
    ts = 1.0 / float(sample_rate)
    taus = {k: (1.0 / (2 * math.pi * f), order) for k, (f, order) in (sensor or {}).items()}
    A, B, C = measurement_model(params, condition, signals, taus)
    u = np.asarray(U, dtype=float)
    model = SampledResponse(A, B, C, ts)
    delays = [float((delay or {}).get(name, 0.0)) / ts for name in signals]
    return model.outputs(model.states(u, input_hold), u, input_hold, delays)
