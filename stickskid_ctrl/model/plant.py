"""The hybrid plant: state equations of both phases and modes (docs/model.md §4, §6, §7, §8).

One state ordering, used everywhere (the simulator, the result, the
linearisation)::

    STATE_NAMES = ("phi", "phi_dot", "dx_C", "dx_C_dot", "a")

phi (rad) and phi_dot (rad/s): rotation of the hemisphere by the layer;
dx_C (m) and dx_C_dot (m/s): transversal displacement of C; a (m): the LuGre
bristle deflection, active in skid only. The position of the contact centre
(x_C in m, or theta_C in rad) is not integrated: in stick it moves as
``gain * phi`` (x_C' = rs phi', theta_C' = (rs/R) phi', Correction 3) and in
skid it stands still, so it is carried exactly as an offset.

With a1 = 0 and b1 > 0 the transversal effect is of first order and
dx_C_dot is the algebraic rate; with a1 = b1 = 0 dx_C is algebraic too:
those states are then outputs, not integrated.

Phases: :class:`Phase` ``STICK = 0`` (the hemisphere rolls without sliding),
``SKID = 1`` (it slides, C stands still); the events between them are
:class:`SwitchKind`. (The compiled kernels read the plain integers.)

Examples
--------
>>> import numpy as np
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.model.plant import rhs, STICK
>>> p = Parameters.dynamic()
>>> dy, T = rhs(np.zeros(5), 0.0, p, "linear", STICK)
>>> float(dy[1]) == 0.0 and T == 0.0      # at rest with U = 0 nothing moves
True
"""

import functools
import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit

from .friction import continuous_bristle, lugre_force
from .params import check_mode
from .piezo import compliance_k0, layer_stress, phi_ddot, transversal_drive

__all__ = [
    "STATE_NAMES",
    "STATE_UNITS",
    "Phase",
    "STICK",
    "SKID",
    "SwitchKind",
    "pack",
    "rhs",
    "stick_demand",
    "stick_outputs",
    "stick_matrices",
    "StickMatrices",
    "skid_onset_bristle",
    "output_position",
    "position_partials",
]

STATE_NAMES = ("phi", "phi_dot", "dx_C", "dx_C_dot", "a")
STATE_UNITS = ("rad", "rad/s", "m", "m/s", "m")
NSTATE = len(STATE_NAMES)


class Phase(IntEnum):
    """Phase of the contact (docs/model.md §8)."""

    STICK = 0  #: the hemisphere rolls without sliding on the spindle
    SKID = 1  #: it slides; the contact centre C stands still


class SwitchKind(IntEnum):
    """Kind of a phase event (:attr:`stickskid_ctrl.SimulationResult.switch_kind`, docs/model.md §8)."""

    STICK_TO_SKID = 1  #: the friction demand reached mu_s N
    SKID_TO_STICK = 2  #: the sliding velocity V_I reached zero with abs(T) below mu_s N: re-stick
    REVERSAL = 3  #: V_I crossed zero with the demand still above mu_s N: the skid goes on, reversed


STICK = Phase.STICK
SKID = Phase.SKID
_STICK = int(STICK)  # plain integers for the compiled kernels

# The packed parameter vector the compiled kernels read: one table, in order. A name is a
# field of Parameters, or one of the mode's derived quantities below; pack() fills the
# vector from this table and every kernel takes its indices from PACK_INDEX.
PACK_FIELDS = (
    "d31", "d33", "s11", "s13", "e", "ri", "S", "q31", "q33", "a1", "b1", "a2", "b2",
    "rs", "N", "sigma0", "sigma1", "sigma2", "mu_c", "mu_s", "v_s",
    "J_stick", "J_skid", "T_gain", "P_gain", "angular", "arm", "k0", "dx_order",
)
_DERIVED = {
    "J_stick": lambda p, mode: p.stick_inertia(mode),  # kg m^2
    "J_skid": lambda p, mode: p.J_C,  # kg m^2
    "T_gain": lambda p, mode: p.stick_force_gain(mode),  # T = T_gain phi'' in stick
    "P_gain": lambda p, mode: p.position_gain(mode),  # d(contact position)/d(phi)
    "angular": lambda p, mode: 1.0 if mode == "angular" else 0.0,
    "arm": lambda p, mode: p.R + p.rs + p.e,  # m, from the spindle axis to the alumina
    "k0": lambda p, mode: compliance_k0(p),  # 1/N
    "dx_order": lambda p, mode: 2.0 if p.a1 > 0 else (1.0 if p.b1 > 0 else 0.0),
}
PACK_INDEX = {name: i for i, name in enumerate(PACK_FIELDS)}
NPACK = len(PACK_FIELDS)
# compile-time constants for numba
(_D31, _D33, _S11, _S13, _E, _RI, _S, _Q31, _Q33, _A1, _B1, _A2, _B2, _RS, _N, _SIG0, _SIG1, _SIG2, _MUC,
 _MUS, _VS, _JSTICK, _JSKID, _TGAIN, _PGAIN, _ANG, _ARM, _K0, _DXORD) = (PACK_INDEX[n] for n in PACK_FIELDS)


def pack(params, mode):
    """Pack `params` for `mode` into the float64 vector the compiled kernels read (order: PACK_FIELDS)."""
    mode = check_mode(mode)
    return np.array([_DERIVED[n](params, mode) if n in _DERIVED else getattr(params, n) for n in PACK_FIELDS],
                    dtype=np.float64)


@njit(cache=True, inline="always")
def cos_sin(x):
    """(cos x, sin x). For abs(x) < 2e-3 rad (the stick-skid angles are ~1e-4) by their Taylor
    polynomials to x^6 and x^7, whose truncation (x^8/8!, x^9/9!: below 1e-26 relative) is far
    under double rounding, at a fraction of the library calls' cost."""
    if abs(x) < 2e-3:
        x2 = x * x
        return (1.0 - x2 * (0.5 - x2 * (1.0 / 24.0 - x2 * (1.0 / 720.0))),
                x * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0)))))
    return math.cos(x), math.sin(x)


@njit(cache=True, inline="always")
def derivs(y, U, phase, p, out, row):
    """Fill out[row] with the state derivative; return (T, dx_C, dx_C_dot) as outputs.

    (The derivative goes into a row of a 2-D array, not a 1-D view, to keep
    the compiled integrator free of array-view reference counting.)

    T (N) is the tangential force at I: m rs phi'' or J_O rs phi''/R^2 in
    stick (39, Correction 2), the LuGre force in skid. dx_C and dx_C_dot are
    the state values, or their algebraic values for a first-order or static
    transversal effect.
    """
    phi = y[0]
    w = y[1]
    if phase == _STICK:
        J = p[_JSTICK]
        tau = 0.0
        T = 0.0
        adot = 0.0
    else:
        J = p[_JSKID]
        V = p[_RS] * w  # (26)
        T, adot = lugre_force(V, y[4], p[_N], p[_SIG0], p[_SIG1], p[_SIG2], p[_MUC], p[_MUS], p[_VS])
        tau = p[_RS] * T
    c, sn = cos_sin(phi)
    phidd = phi_ddot(U, c, sn, w, tau, J, p[_Q33], p[_D33], p[_RI], p[_A2], p[_B2], p[_K0])
    if phase == _STICK:
        T = p[_TGAIN] * phidd
    sigma = layer_stress(-J * phidd - tau, c, p[_RI], p[_S])  # Gamma = -J phi'' - tau
    F1 = transversal_drive(U, sigma, p[_Q31], p[_D31], p[_E], p[_S13])
    out[row, 0] = w
    out[row, 1] = phidd
    out[row, 4] = adot
    order = p[_DXORD]
    if order == 2.0:
        dx = y[2]
        dxd = y[3]
        out[row, 2] = dxd
        out[row, 3] = (F1 - dx - p[_B1] * dxd) / p[_A1]
    elif order == 1.0:
        dx = y[2]
        dxd = (F1 - dx) / p[_B1]
        out[row, 2] = dxd
        out[row, 3] = 0.0
    else:
        dx = F1
        dxd = 0.0
        out[row, 2] = 0.0
        out[row, 3] = 0.0
    return T, dx, dxd


@njit(cache=True, inline="always")
def position(offset, phi, dx, phase, p):
    """Output position (7), Correction 3: x_C + dx_C, or theta_C + arctan(dx_C/(R+rs+e)).

    `offset` is the contact centre's position minus gain*phi in stick, or the
    frozen position in skid.
    """
    c = offset + p[_PGAIN] * phi if phase == _STICK else offset
    if p[_ANG] == 1.0:
        return c + math.atan(dx / p[_ARM])
    return c + dx


@njit(cache=True)
def skid_bristle(T, w, p):
    """Bristle state for a skid starting with force T (N) at phi_dot w (docs/model.md §8)."""
    return continuous_bristle(T, p[_RS] * w, p[_N], p[_SIG0], p[_SIG1], p[_SIG2], p[_MUC], p[_MUS], p[_VS])


# ----------------------------------------------------------------- Python API
@functools.lru_cache(maxsize=64)
def _packed(params, mode):
    # Parameters is frozen and hashable: pack once per (params, mode), read-only.
    p = pack(params, mode)
    p.flags.writeable = False
    return p


def _state(state):
    y = np.asarray(state, dtype=np.float64)
    if y.shape != (NSTATE,):
        raise ValueError(f"`state` must have shape ({NSTATE},) ordered as {STATE_NAMES}, got shape {y.shape}")
    return np.ascontiguousarray(y)


def rhs(state, U, params, mode, phase):
    """State derivative and friction force, for Python callers.

    Parameters
    ----------
    state : array_like, shape (5,)
        ``(phi, phi_dot, dx_C, dx_C_dot, a)`` in rad, rad/s, m, m/s, m.
    U : float
        Drive voltage (V).
    params : Parameters
    mode : {"linear", "angular"}
    phase : {0, 1}
        ``STICK`` or ``SKID``.

    Returns
    -------
    dy : ndarray, shape (5,)
        Time derivative of the state (zero for the algebraic components).
    T : float
        Tangential force at I (N).
    """
    if phase not in (STICK, SKID):
        raise ValueError(f"`phase` must be STICK (0) or SKID (1), got {phase!r}")
    dy = np.zeros((1, NSTATE))
    T, _, _ = derivs(_state(state), float(U), int(phase), _packed(params, mode), dy, 0)
    return dy[0], T


def stick_outputs(state, U, params, mode):
    """Outputs of the stick phase at a state: (T, dx_C, dx_C_dot) in N, m, m/s.

    dx_C and dx_C_dot are the state values, or their algebraic values when the
    transversal effect has no inertia (a1 = 0) or no dynamics (a1 = b1 = 0).
    """
    dy = np.zeros((1, NSTATE))
    return derivs(_state(state), float(U), _STICK, _packed(params, mode), dy, 0)


def stick_demand(state, U, params, mode):
    """Friction force (N) that rolling without sliding demands at this state (docs/model.md §8)."""
    return rhs(state, U, params, mode, STICK)[1]


def skid_onset_bristle(T, phi_dot, params, mode):
    """Bristle deflection a (m) that makes T continuous at a stick -> skid switch."""
    return float(skid_bristle(float(T), float(phi_dot), _packed(params, mode)))


def output_position(contact_position, state, U, params, mode):
    """Alumina position x (m) or theta (rad) in stick, given x_C or theta_C of the contact centre."""
    y = _state(state)
    p = _packed(params, mode)
    dy = np.zeros((1, NSTATE))
    _, dx, _ = derivs(y, float(U), _STICK, p, dy, 0)
    return float(position(contact_position - p[_PGAIN] * y[0], y[0], dx, _STICK, p))


def position_partials(params, mode, dx_C=0.0):
    """The first-step outputs (46), (25) linearised: d(position)/d(phi) and d(position)/d(dx_C).

    In stick, with the contact centre at x_C = rs phi (theta_C = (rs/R) phi),
    the position :func:`position` computes is rs phi + dx_C (46) or
    (rs/R) phi + arctan(dx_C / L) (25), L = R + rs + e; its partial
    derivatives at the transversal displacement `dx_C` (m) are returned: rs
    and 1 (linear), or rs/R and L / (L^2 + dx_C^2) (angular).

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> p = Parameters.paper()
    >>> position_partials(p, "linear") == (p.rs, 1.0)
    True
    """
    mode = check_mode(mode)
    gain = params.position_gain(mode)
    if mode == "linear":
        return gain, 1.0
    L = params.R + params.rs + params.e
    return gain, L / (L * L + dx_C * dx_C)


class StickMatrices(NamedTuple):
    """The stick phase linearised at an equilibrium (see :func:`stick_matrices`)."""

    A: np.ndarray  #: state matrix of the active states
    B: np.ndarray  #: input vector (per V)
    c_phidd: np.ndarray  #: phi'' = c_phidd @ x + d_phidd U (rad/s^2)
    d_phidd: float
    c_dx: np.ndarray  #: dx_C = c_dx @ x + d_dx U (m): the state, or F1 when algebraic
    d_dx: float
    active: tuple  #: indices of the active states in STATE_NAMES


def stick_matrices(params, mode, phi0=0.0):
    """The stick phase linearised at the equilibrium angle `phi0` (rad).

    The analytic Jacobian of docs/model.md §6 in stick (J the stick inertia,
    tau = 0, k = k0 / cos phi) at an equilibrium (phi' = dx_C' = 0,
    sin(phi0) = q33 d33 U0 / ri, sigma = 0, docs/model.md §11). There the
    numerator of phi'' vanishes, so the derivative of its denominator drops
    out, and so do those of the phi' terms with respect to phi::

        phi''  = (q33 d33 U - ri b2 cos(phi0) phi' - ri cos(phi0) phi) / D,
                 D = ri a2 cos(phi0) + k0 J / cos(phi0)
        sigma  = -J phi'' / (2 ri S cos(phi0))
        a1 dx_C'' + b1 dx_C' + dx_C = F1 = q31 (d31 U + e s13 sigma)

    (all in deviations from the equilibrium). At phi0 = 0 this is also the
    model the simulator propagates exactly in stick, whose neglected terms
    are O(phi^2), about 1e-8 relative at 150 V.

    Returns a :class:`StickMatrices` on the active states: phi and phi_dot,
    then dx_C and dx_C_dot as the transversal effect's order allows.
    """
    mode = check_mode(mode)
    p = params
    J = p.stick_inertia(mode)
    c0 = math.cos(phi0)
    D = p.ri * p.a2 * c0 + compliance_k0(p) * J / c0
    order = 2 if p.a1 > 0 else (1 if p.b1 > 0 else 0)
    n = 2 + order
    c_pdd = np.zeros(n)
    c_pdd[:2] = [-p.ri * c0 / D, -p.ri * p.b2 * c0 / D]
    d_pdd = p.q33 * p.d33 / D
    kappa = p.q31 * p.e * p.s13 * J / (2.0 * p.ri * p.S * c0)
    cF = -kappa * c_pdd  # F1 = q31 d31 U - kappa phi''
    dF = p.q31 * p.d31 - kappa * d_pdd
    A = np.zeros((n, n))
    B = np.zeros(n)
    A[0, 1] = 1.0
    A[1] = c_pdd
    B[1] = d_pdd
    if order == 2:
        A[2, 3] = 1.0
        A[3] = cF / p.a1
        A[3, 2] -= 1.0 / p.a1
        A[3, 3] -= p.b1 / p.a1
        B[3] = dF / p.a1
    elif order == 1:
        A[2] = cF / p.b1
        A[2, 2] -= 1.0 / p.b1
        B[2] = dF / p.b1
    if order == 0:
        c_dx, d_dx = cF, dF
    else:
        c_dx, d_dx = np.eye(n)[2], 0.0
    return StickMatrices(A, B, c_pdd, d_pdd, c_dx, d_dx, tuple(range(n)))
