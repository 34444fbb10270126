"""The linear stick model sampled at the sensor period for ramps of U: the fine filter's model.

:func:`fine_model` samples :func:`stickskid_ctrl.analysis.linear.linearize_stick`
exactly for a piecewise-linear voltage (the ramps the fine loop sends, and
held voltages); :class:`~stickskid_ctrl.positioning.observer.AxisObserver`
builds its fine filter on it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import control
import numpy as np

from .._validate import check_real
from ..analysis.linear import linearize_stick, stick_state_names
from ..model.params import check_mode, check_params
from ..sim.lti import ramp_hold

__all__ = ["FineModel", "fine_model"]


@dataclass(frozen=True, eq=False)
class FineModel:
    """The stick model sampled for a piecewise-linear voltage.

    A value: its arrays are read-only, and models compare by identity.

    Over a sample interval of ``dt`` on which U(t) = U_k + r tau,

        x_s[k+1] = Phi x_s[k] + Gamma0 U_k + Gamma1 r,
        position = c @ x_s + d U    (relative to the contact centre),

    exact for the linear stick model. ``Gamma0`` is the zero-order-hold
    input matrix (:func:`stickskid_ctrl.analysis.linear.discrete_stick_model`).

    Attributes
    ----------
    Phi : ndarray, shape (n, n)
    Gamma0 : ndarray, shape (n,)
        Per volt (state units / V).
    Gamma1 : ndarray, shape (n,)
        Per volt per second of slope (state units s / V).
    c : ndarray, shape (n,)
        Position row (m or rad per state unit).
    d : float
        Direct term (m/V or rad/V): non-zero for a static transversal effect.
    dc_gain : float
        Static position per volt (m/V or rad/V): the push-pull residual.
    dt : float
        Sample interval (s).
    state_names : tuple of str
    mode : str
    """

    Phi: np.ndarray
    Gamma0: np.ndarray
    Gamma1: np.ndarray
    c: np.ndarray
    d: float
    dc_gain: float
    dt: float
    state_names: tuple
    mode: str

    def __post_init__(self):
        for name in ("Phi", "Gamma0", "Gamma1", "c"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)


def fine_model(params, mode, dt):
    """The linear stick model (about U = 0) sampled at `dt` for ramps of U.

    Built from :func:`stickskid_ctrl.analysis.linear.linearize_stick`,
    sampled by :func:`stickskid_ctrl.sim.lti.ramp_hold`.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    dt : float
        Sample interval (s), positive.

    Returns
    -------
    FineModel

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> m = fine_model(Parameters.dynamic(), "linear", 20e-6)
    >>> m.state_names, f"{m.dc_gain * 1e9:.4f} nm/V"
    (('phi', 'phi_dot', 'dx_C', 'dx_C_dot'), '0.0400 nm/V')
    """
    check_params(params)
    return _fine_model(params, check_mode(mode), check_real("dt", dt, "positive", unit="s"))


@functools.lru_cache(maxsize=64)
def _fine_model(params, mode, dt):
    # Parameters is frozen and hashable: one matrix exponential per (params, mode, dt), which a
    # closed-loop run would otherwise pay for each observer it starts; the arrays are shared, read-only
    G = linearize_stick(params, mode)
    Phi, Gamma0, Gamma1 = ramp_hold(G.A, G.B[:, 0], dt)
    m = FineModel(
        Phi=Phi,
        Gamma0=Gamma0,
        Gamma1=Gamma1,
        c=np.asarray(G.C[0], dtype=float).copy(),
        d=float(G.D[0, 0]),
        dc_gain=float(control.dcgain(G)[0, 0]),
        dt=float(dt),
        state_names=tuple(stick_state_names(params)),
        mode=mode,
    )
    return m
