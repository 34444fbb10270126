"""The observer's two Kalman filters, as filterpy holds them: the step model and the stick model.

:func:`coarse_filter` and :func:`fine_filter` build the
``filterpy.kalman.KalmanFilter`` objects of
:class:`~stickskid_ctrl.positioning.observer.AxisObserver` (see its module
for the models and their noise); both of its engines run on their arrays.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

__all__ = ["coarse_filter", "fine_filter"]


def coarse_filter(kappa0, g0, dg_dq, x_std, R, q33_uncertainty, kappa_uncertainty, gain_uncertainty):
    """The coarse filter, state (x0, kappa, g), at its prior.

    Parameters
    ----------
    kappa0 : float
        Prior step per volt of amplitude (m/V or rad/V).
    g0 : float
        Prior fine gain (m/V or rad/V).
    dg_dq : float
        Change of the fine gain per unit relative change of q33 (m/V or
        rad/V): its rs q33 d33 / ri part.
    x_std : float
        Prior standard deviation of x0 (m or rad).
    R : float
        Variance of one reading (m^2 or rad^2).
    q33_uncertainty, kappa_uncertainty, gain_uncertainty : float
        Relative standard deviations: of q33 (which kappa and g share, a
        correlated prior), and further of kappa and of g alone.

    Returns
    -------
    filterpy.kalman.KalmanFilter
    """
    J = np.array([kappa0, dg_dq])  # kappa and the q33 part of g, per unit relative change of q33
    Pkg = q33_uncertainty**2 * np.outer(J, J) + np.diag(
        [(kappa_uncertainty * kappa0) ** 2, (gain_uncertainty * abs(g0)) ** 2])
    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.x = np.array([[0.0], [kappa0], [g0]])
    kf.P = np.zeros((3, 3))
    kf.P[0, 0] = x_std**2
    kf.P[1:, 1:] = Pkg
    kf.R = np.array([[R]])
    return kf


def fine_filter(model, x_std, R):
    """The fine filter, state (b, stick states, dg), at rest with b known to `x_std`.

    The last state, dg (m/V or rad/V), is the error of the fine gain the
    filter's stick rows are scaled to: a constant, read through the voltage
    of each reading (its column of ``H`` is U, set reading by reading).

    Parameters
    ----------
    model : FineModel
        The sampled stick model (:func:`~stickskid_ctrl.positioning.stick_model.fine_model`).
    x_std : float
        Prior standard deviation of the bias b (m or rad).
    R : float
        Variance of one reading (m^2 or rad^2).

    Returns
    -------
    filterpy.kalman.KalmanFilter
        ``F`` block diagonal (b a random walk, then ``model.Phi``, then dg
        constant), ``B`` for (U, dU/dt), ``H`` set by the observer (it
        scales the stick rows).
    """
    n = model.Phi.shape[0]
    kf = KalmanFilter(dim_x=n + 2, dim_z=1, dim_u=2)
    kf.F = np.eye(n + 2)
    kf.F[1:n + 1, 1:n + 1] = model.Phi
    kf.B = np.zeros((n + 2, 2))
    kf.B[1:n + 1, 0] = model.Gamma0
    kf.B[1:n + 1, 1] = model.Gamma1
    kf.x = np.zeros((n + 2, 1))
    kf.P = np.zeros((n + 2, n + 2))
    kf.P[0, 0] = x_std**2
    kf.R = np.array([[R]])
    return kf
