"""LuGre friction, normalised by the normal load (docs/model.md §5, eqs. 11-13)::

    T    = N (sigma0 a + sigma1 a_dot + sigma2 V)
    a_dot = V - sigma0 |V| a / g(V)
    g(V) = mu_c + (mu_s - mu_c) exp(-(V / v_s)^2)

(Canudas de Wit, Olsson, Astrom, Lischinsky, IEEE TAC 40(3), 1995.)
The functions are compiled with numba and callable from Python with floats.

Examples
--------
>>> from stickskid_ctrl.model.friction import stribeck, steady_state_force
>>> stribeck(0.0, 0.2, 0.25, 1e-3)
0.25
>>> round(steady_state_force(1.0, 1.0, 0.2, 0.25, 1e-3, 0.4), 6)   # N, at 1 m/s
0.6
"""

import math

from numba import njit

#: (V/v_s)^2 beyond which the Stribeck curve's exponential term is dropped, less abs(mu_s - mu_c)/mu_c.
_CUT = 39.0

__all__ = ["stribeck", "coulomb_speed", "bristle_rate", "lugre_force", "steady_state_force", "continuous_bristle"]


@njit(cache=True, inline="always")
def stribeck(V, mu_c, mu_s, v_s):
    """g(V) (dimensionless): the Stribeck curve of (13), between mu_s at rest and mu_c.

    Once r^2 = (V/v_s)^2 > 39 + abs(mu_s - mu_c)/mu_c the exponential's term is
    below mu_c e^-40 (u e^(-u/mu_c) <= mu_c/e), far under half an ulp of mu_c:
    the sum rounds to mu_c exactly, so the exponential is not evaluated (it
    is the costliest operation of a skid's right-hand side).
    """
    r = V / v_s
    rr = r * r
    if mu_c > 0.0 and rr * mu_c > _CUT * mu_c + abs(mu_s - mu_c):
        return mu_c
    return mu_c + (mu_s - mu_c) * math.exp(-rr)


@njit(cache=True)
def coulomb_speed(mu_c, mu_s, v_s):
    """V_c (m/s): above it :func:`stribeck` is mu_c exactly, v_s sqrt(39 + abs(mu_s - mu_c) / mu_c);
    inf when it never is (mu_c <= 0)."""
    if not mu_c > 0.0:
        return math.inf
    return v_s * math.sqrt(_CUT + abs(mu_s - mu_c) / mu_c)


@njit(cache=True, inline="always")
def bristle_rate(V, a, sigma0, g):
    """a_dot (m/s) of (12): bristle deflection rate at sliding velocity V (m/s)."""
    return V - sigma0 * abs(V) * a / g


@njit(cache=True, inline="always")
def lugre_force(V, a, N, sigma0, sigma1, sigma2, mu_c, mu_s, v_s):
    """Return (T, a_dot): friction force (N) and bristle rate (m/s) of (11)-(12)."""
    g = stribeck(V, mu_c, mu_s, v_s)
    a_dot = bristle_rate(V, a, sigma0, g)
    return N * (sigma0 * a + sigma1 * a_dot + sigma2 * V), a_dot


@njit(cache=True, inline="always")
def steady_state_force(V, N, mu_c, mu_s, v_s, sigma2):
    """Friction (N) once the bristles settle at constant V: N (g(V) sign(V) + sigma2 V)."""
    s = 0.0 if V == 0 else math.copysign(1.0, V)
    return N * (stribeck(V, mu_c, mu_s, v_s) * s + sigma2 * V)


@njit(cache=True, inline="always")
def continuous_bristle(T, V, N, sigma0, sigma1, sigma2, mu_c, mu_s, v_s):
    """Bristle deflection a (m) for which the LuGre force at velocity V equals T.

    docs/model.md §8 starts a skid with a = T/(sigma0 N), which keeps T continuous
    when V = 0. At a skid onset V = rs phi_dot is not zero, and T is linear in a:
    T/N = sigma0 a (1 - sigma1 abs(V) / g) + (sigma1 + sigma2) V, solved here. When
    sigma1 abs(V) >= g the force no longer grows with a and no such a exists; the
    rule of docs/model.md §8 is returned then.
    """
    g = stribeck(V, mu_c, mu_s, v_s)
    den = sigma0 * (1.0 - sigma1 * abs(V) / g)
    if den <= 0.0:
        return T / (sigma0 * N)
    return (T / N - (sigma1 + sigma2) * V) / den
