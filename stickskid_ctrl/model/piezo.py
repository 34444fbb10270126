"""The push-pull piezoelectric layer: working equations (5) and (8') of docs/model.md §3.

Transversal effect (5):

    a1 dx_C'' + b1 dx_C' + dx_C = q31 (d31 U + e s13 sigma)

Axial effect (8'), the corrected form of the paper's (8) (Correction 1):

    ri (a2 (cos phi phi'' - sin phi phi'^2) + b2 cos phi phi' + sin phi)
        = q33 (d33 U + e s11 sigma)

with sigma = Gamma / (2 ri S cos phi) (3)-(4). The compiled kernels are used
by the plant; the quasi-static helpers give the analytic slow-ramp limits.

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.model.piezo import static_phi, static_dx
>>> p = Parameters.paper()
>>> f"{static_phi(p, 150.0):.4e} rad, {static_dx(p, 150.0):.4e} m"
'7.5000e-05 rad, -3.1500e-08 m'
"""

import numpy as np
from numba import njit

__all__ = ["phi_ddot", "layer_stress", "transversal_drive", "static_phi", "static_dx", "compliance_k0"]


def compliance_k0(params):
    """k0 = q33 e s11 / (2 ri S) (1/N): k of docs/model.md §6 is k0 / cos(phi)."""
    return params.q33 * params.e * params.s11 / (2.0 * params.ri * params.S)


@njit(cache=True, inline="always")
def phi_ddot(U, c, s, phi_dot, tau, J, q33, d33, ri, a2, b2, k0):
    """phi'' (rad/s^2) from (8') with Gamma = -J phi'' - tau (docs/model.md §6).

    Parameters: U (V), c = cos(phi) and s = sin(phi), phi_dot (rad/s),
    tau = rs T in skid or 0 in stick (N m), J the phase's inertia (kg m^2),
    and the layer constants; k0 = q33 e s11 / (2 ri S) (1/N).
    """
    # Written so that the terms known before the friction torque tau (the drive, the angle,
    # the rate and the reciprocal of the denominator) are computed while tau is: in skid,
    # tau ends the chain of dependent operations from one Runge-Kutta stage to the next.
    k = k0 / c
    inv_den = 1.0 / (ri * a2 * c + k * J)
    return ((q33 * d33 * U - ri * (b2 * c * phi_dot - a2 * s * phi_dot * phi_dot + s)) - k * tau) * inv_den


@njit(cache=True, inline="always")
def layer_stress(Gamma, c, ri, S):
    """sigma (Pa) = Gamma / (2 ri S cos phi), from (3)-(4); c = cos(phi)."""
    return Gamma / (2.0 * ri * S * c)


@njit(cache=True, inline="always")
def transversal_drive(U, sigma, q31, d31, e, s13):
    """Right side of (5), q31 (d31 U + e s13 sigma) (m): the static dx_C."""
    return q31 * (d31 * U + e * s13 * sigma)


def static_phi(params, U):
    """Quasi-static stick angle (rad) with Gamma ~ 0: sin(phi) = q33 d33 U / ri.

    Raises ValueError when abs(q33 d33 U / ri) >= 1 (no such angle).
    """
    sin_phi = params.q33 * params.d33 * np.asarray(U, dtype=float) / params.ri
    if np.any(np.abs(sin_phi) >= 1.0):
        raise ValueError(f"`U` = {U!r} V gives sin(phi) = q33 d33 U / ri >= 1 in magnitude: no equilibrium")
    return np.arcsin(sin_phi) if np.ndim(sin_phi) else float(np.arcsin(sin_phi))


def static_dx(params, U):
    """Quasi-static transversal displacement (m) with sigma ~ 0: q31 d31 U."""
    out = params.q31 * params.d31 * np.asarray(U, dtype=float)
    return out if np.ndim(out) else float(out)
