"""The stick phase as a python-control system: operating points and linear models.

While the hemisphere rolls without sliding (stick, docs/model.md §4, §6 with
tau = 0 and J the stick inertia) the microsystem is a smooth system driven
by the voltage U. This module makes it a python-control citizen:

* :func:`stick_system` -- the nonlinear stick phase as a
  ``control.NonlinearIOSystem`` whose update and output functions call the
  plant's own equations (:func:`stickskid_ctrl.model.plant.rhs`,
  :func:`stickskid_ctrl.model.plant.stick_outputs`,
  :func:`stickskid_ctrl.model.plant.output_position`);
* :func:`operating_point` -- the analytic equilibrium of docs/model.md §11;
* :func:`linearize_stick` -- a ``control.StateSpace`` from the analytic
  Jacobian at that equilibrium; :func:`discrete_stick_model` its zero-order
  hold discretisation.

The stick limits built on these models (the largest drive that keeps the
friction demand below mu_s N) are in :mod:`stickskid_ctrl.analysis.limits`.

States are the *active* states of the stick phase, in ``STATE_NAMES`` order
(:func:`stick_state_names`): ``("phi", "phi_dot")`` for a quasi-static
transversal effect (a1 = b1 = 0: dx_C is algebraic), plus ``"dx_C"`` for a
first-order one (a1 = 0, b1 > 0), plus ``"dx_C_dot"`` for a second-order one.
The input is ``"U"`` (V); the outputs are ``("x", "T")`` (m, N) in linear
mode and ``("theta", "T")`` (rad, N) in angular mode, with the contact centre
taken at x_C = rs phi (theta_C = (rs/R) phi): the paper's first-step outputs
(46) and (25).

Examples
--------
>>> import control
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.analysis.linear import linearize_stick
>>> G = linearize_stick(Parameters.dynamic(), "linear")
>>> G.state_labels, G.input_labels, G.output_labels
(['phi', 'phi_dot', 'dx_C', 'dx_C_dot'], ['U'], ['x', 'T'])
>>> f"{control.dcgain(G)[0, 0] * 1e9:.4f} nm/V"    # rs q33 d33 / ri + q31 d31
'0.0400 nm/V'
"""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import dataclass

import control
import numpy as np

from .._validate import check_real
from ..model.params import check_mode, check_params
from ..model.plant import (NSTATE, STATE_NAMES, STICK, output_position, position_partials, rhs, stick_matrices,
                           stick_outputs)
from ..sim.lti import ramp_hold
from ..sim.simulate import PlantState

__all__ = [
    "stick_system",
    "stick_state_names",
    "stick_output_names",
    "StickOperatingPoint",
    "operating_point",
    "equilibrium_state",
    "linearize_stick",
    "discrete_stick_model",
]


# ------------------------------------------------------------------ validation
def _order(params):
    """Order of the transversal effect (5): 2 (a1 > 0), 1 (a1 = 0 < b1) or 0 (static)."""
    return 2 if params.a1 > 0 else (1 if params.b1 > 0 else 0)


def stick_state_names(params):
    """Names of the active stick-phase states, a prefix of ``STATE_NAMES``.

    ``("phi", "phi_dot")`` when the transversal effect is static (a1 = b1 = 0),
    plus ``"dx_C"`` when it is of first order (a1 = 0, b1 > 0), plus
    ``"dx_C_dot"`` when it is of second order (a1 > 0). The same ordering as
    :func:`stickskid_ctrl.model.plant.stick_matrices`.

    Parameters
    ----------
    params : Parameters

    Returns
    -------
    tuple of str

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> stick_state_names(Parameters.paper())
    ('phi', 'phi_dot')
    """
    return STATE_NAMES[: 2 + _order(check_params(params))]


def stick_output_names(mode):
    """``("x", "T")`` in linear mode, ``("theta", "T")`` in angular mode.

    Parameters
    ----------
    mode : {"linear", "angular"}

    Returns
    -------
    tuple of str

    Examples
    --------
    >>> stick_output_names("angular")
    ('theta', 'T')
    """
    return ("x", "T") if check_mode(mode) == "linear" else ("theta", "T")


# --------------------------------------------------------------- the system
def stick_system(params, mode, *, name=None):
    """The nonlinear stick phase as a ``control.NonlinearIOSystem``.

    The update function is the stick branch of the plant's state equations,
    :func:`stickskid_ctrl.model.plant.rhs` with ``phase = STICK`` (docs/model.md §6 with
    tau = 0, (8') and (5)); the outputs are the alumina position of the first
    step, x = rs phi + dx_C (46) or theta = (rs/R) phi + arctan(dx_C/(R+rs+e))
    (25), from :func:`stickskid_ctrl.model.plant.output_position`, and the friction
    demand T = m rs phi'' (39) or J_O rs phi''/R^2 (Correction 2), from
    :func:`stickskid_ctrl.model.plant.stick_outputs`. No formula is repeated here.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    name : str, optional
        System name; default ``"stick_<mode>"``.

    Returns
    -------
    control.NonlinearIOSystem
        States :func:`stick_state_names` (rad, rad/s, m, m/s), input ``"U"``
        (V), outputs :func:`stick_output_names` (m or rad, N).

    Raises
    ------
    ValueError
        For an unknown `mode`.
    TypeError
        When `params` is not a Parameters.

    Examples
    --------
    >>> import control
    >>> from stickskid_ctrl import Parameters
    >>> sys = stick_system(Parameters.paper(), "linear")
    >>> sys.nstates, sys.input_labels, sys.output_labels
    (2, ['U'], ['x', 'T'])
    >>> xeq, ueq = control.find_operating_point(sys, [7e-5, 0.0], 150.0)
    >>> f"{xeq[0]:.4e} rad"                      # sin(phi0) = q33 d33 U0 / ri
    '7.5000e-05 rad'
    """
    params = check_params(params)
    mode = check_mode(mode)
    states = stick_state_names(params)
    n = len(states)
    gain = params.position_gain(mode)

    def full(x):
        # the plant's 5-vector; inactive entries are algebraic (or the skid's a)
        y = np.zeros(NSTATE)
        y[:n] = np.asarray(x, dtype=float).ravel()
        return y

    def updfcn(t, x, u, _params):
        return rhs(full(x), float(np.ravel(u)[0]), params, mode, STICK)[0][:n]

    def outfcn(t, x, u, _params):
        y = full(x)
        U = float(np.ravel(u)[0])
        T = stick_outputs(y, U, params, mode)[0]
        # contact centre at x_C = gain * phi: the first-step outputs (46), (25)
        return np.array([output_position(gain * y[0], y, U, params, mode), T])

    return control.NonlinearIOSystem(
        updfcn,
        outfcn,
        inputs=["U"],
        outputs=list(stick_output_names(mode)),
        states=list(states),
        name=name or f"stick_{mode}",
    )


# ---------------------------------------------------------- operating point
@dataclass(frozen=True, eq=False)
class StickOperatingPoint:
    """An equilibrium of the stick phase at a constant voltage (docs/model.md §11).

    Attributes
    ----------
    mode : str
    U0 : float
        Operating voltage (V).
    x0 : ndarray, shape (n,)
        Equilibrium on the active states ``state_names`` (rad, rad/s, m, m/s).
    y0 : ndarray, shape (2,)
        Outputs ``output_names`` there: x (m) or theta (rad), and T = 0 (N).
    phi0 : float
        Equilibrium angle (rad), sin(phi0) = q33 d33 U0 / ri.
    dx_C0 : float
        Equilibrium transversal displacement (m), q31 d31 U0.
    state_names : tuple of str
    output_names : tuple of str
    """

    mode: str
    U0: float
    x0: np.ndarray
    y0: np.ndarray
    phi0: float
    dx_C0: float
    state_names: tuple
    output_names: tuple

    @property
    def states(self) -> dict:
        """The equilibrium as ``{name: value}``."""
        return dict(zip(self.state_names, (float(v) for v in self.x0)))

    @property
    def outputs(self) -> dict:
        """The outputs as ``{name: value}``."""
        return dict(zip(self.output_names, (float(v) for v in self.y0)))

    def to_control(self):
        """The same point as a ``control.OperatingPoint`` (for ``control.linearize`` and friends)."""
        return control.OperatingPoint(np.array(self.x0), np.array([self.U0]), np.array(self.y0))


def operating_point(params, mode, U0):
    """The analytic stick equilibrium at the voltage `U0` (docs/model.md §11).

    At rest (phi_dot = dx_C_dot = 0, so phi'' = 0 and Gamma = sigma = 0),
    (8') leaves ri sin(phi0) = q33 d33 U0 and (5) leaves dx_C0 = q31 d31 U0.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    U0 : float
        Operating voltage (V).

    Returns
    -------
    StickOperatingPoint

    Raises
    ------
    ValueError
        For an unknown `mode`, a non-finite `U0`, or abs(q33 d33 U0 / ri) >= 1
        (no angle has that sine).
    TypeError
        When `params` is not a Parameters or `U0` not a real number.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> op = operating_point(Parameters.dynamic(), "linear", 150.0)
    >>> {k: float(f"{v:.4g}") for k, v in op.states.items()}
    {'phi': 7.5e-05, 'phi_dot': 0.0, 'dx_C': -3.15e-08, 'dx_C_dot': 0.0}
    >>> f"x0 = {op.y0[0] * 1e9:.2f} nm"          # rs phi0 + dx_C0
    'x0 = 6.00 nm'
    """
    params = check_params(params)
    mode = check_mode(mode)
    U0 = check_real("U0", U0, unit="V")
    p = params
    sin_phi = p.q33 * p.d33 * U0 / p.ri
    if not abs(sin_phi) < 1.0:
        raise ValueError(
            f"`U0` = {U0!r} V breaks the rule: |q33 d33 U0 / ri| must be < 1 (sin(phi0) = {sin_phi!r}); "
            "no stick equilibrium"
        )
    phi0 = math.asin(sin_phi)
    dx0 = p.q31 * p.d31 * U0
    names = stick_state_names(p)
    x0 = np.array([phi0, 0.0, dx0, 0.0])[: len(names)]
    # the first-step output (46) / (25): contact centre at gain * phi0
    state = np.array([phi0, 0.0, dx0, 0.0, 0.0])
    y0 = np.array([output_position(p.position_gain(mode) * phi0, state, U0, p, mode), 0.0])
    x0.flags.writeable = False
    y0.flags.writeable = False
    return StickOperatingPoint(
        mode=mode,
        U0=U0,
        x0=x0,
        y0=y0,
        phi0=phi0,
        dx_C0=dx0,
        state_names=names,
        output_names=stick_output_names(mode),
    )


def equilibrium_state(params, mode, U0, t=0.0):
    """The hybrid plant at rest in stick at the equilibrium of `U0`, to start :func:`~stickskid_ctrl.simulate`.

    A :class:`~stickskid_ctrl.PlantState` with the state of
    :func:`operating_point` (and the algebraic dx_C filled in), phase STICK
    and the contact centre at x_C = rs phi0 (theta_C = (rs/R) phi0), so the
    plant's output starts at the operating point's ``y0[0]``. Drive it with
    a voltage that starts at `U0`.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    U0 : float
        Voltage held before `t` (V).
    t : float
        Time of the state (s), default 0.

    Returns
    -------
    PlantState

    Raises
    ------
    ValueError
        For an unknown `mode` or a `U0` with no equilibrium.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters, PiecewiseLinear, simulate
    >>> p = Parameters.dynamic()
    >>> start = equilibrium_state(p, "linear", 75.0)
    >>> r = simulate(p, PiecewiseLinear([0, 1e-5], [75.0, 75.0]), "linear", 1e-5, initial=start)
    >>> bool(abs(r.x[-1] - operating_point(p, "linear", 75.0).y0[0]) < 1e-15)   # m: stays put
    True
    """

    op = operating_point(params, mode, U0)
    t = check_real("t", t, unit="s")
    y = np.zeros(NSTATE)
    y[: op.x0.size] = op.x0
    y[2] = op.dx_C0  # also when dx_C is algebraic, so the state vector is consistent
    return PlantState(t, y, STICK, 0.0, math.nan, 0.0, op.mode, params.position_gain(op.mode))


# --------------------------------------------------------------- linear model
def _stick_jacobian(params, mode, op):
    """(A, B, C, D) of the stick phase at the equilibrium `op`.

    A, B and phi'' are the plant's own Jacobian (:func:`plant.stick_matrices`
    at phi0); here only the outputs are added: the position (46)/(25) and
    T = gain phi'' (39), Correction 2.
    """
    m = stick_matrices(params, mode, op.phi0)
    n = m.A.shape[0]
    d_phi, d_dx = position_partials(params, mode, op.dx_C0)
    pos_x = d_phi * np.eye(n)[0] + d_dx * m.c_dx
    pos_u = d_dx * m.d_dx
    g = params.stick_force_gain(mode)
    C = np.vstack([pos_x, g * m.c_phidd])
    D = np.array([[pos_u], [g * m.d_phidd]])
    return m.A, m.B.reshape(n, 1), C, D


def linearize_stick(params, mode, U0=0.0, *, name=None):
    """The stick phase linearised about its equilibrium at `U0`, as ``control.StateSpace``.

    The matrices are the analytic Jacobian of the nonlinear stick equations
    (docs/model.md §6, (8'), (5), outputs (46)/(25) and T = gain phi'') at
    :func:`operating_point`, with the cos(phi0) of (8') and of
    k = k0 / cos(phi0) and the stress term sigma = -J phi'' / (2 ri S cos phi0)
    that couples phi'' into the transversal effect: the plant's
    :func:`stickskid_ctrl.model.plant.stick_matrices` at phi0, the same matrices the
    simulator propagates in stick at phi0 = 0. The model's signals are
    deviations from the operating point: x - x0, U - U0, and so on.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    U0 : float
        Operating voltage (V), default 0.
    name : str, optional
        System name; default ``"stick_<mode>_lin"``.

    Returns
    -------
    control.StateSpace
        States :func:`stick_state_names`, input ``"U"``, outputs
        :func:`stick_output_names`; continuous time.

    Raises
    ------
    ValueError
        For an unknown `mode` or a `U0` with no equilibrium (see
        :func:`operating_point`).

    Examples
    --------
    >>> import control
    >>> from stickskid_ctrl import Parameters
    >>> G = linearize_stick(Parameters.paper(), "linear", U0=100.0)
    >>> wn, zeta, _ = control.damp(G, doprint=False)
    >>> f"{wn[0] / (2 * 3.141592653589793) / 1e6:.2f} MHz, zeta = {abs(zeta[0]):.1f}"   # undamped
    '12.17 MHz, zeta = 0.0'
    """
    params = check_params(params)
    mode = check_mode(mode)
    op = operating_point(params, mode, U0)
    A, B, C, D = _stick_jacobian(params, mode, op)
    return control.ss(
        A,
        B,
        C,
        D,
        inputs=["U"],
        outputs=list(op.output_names),
        states=list(op.state_names),
        name=name or f"stick_{mode}_lin",
    )


def discrete_stick_model(params, mode, dt, U0=0.0, *, name=None):
    """The linear stick model sampled with a zero-order hold at the period `dt`.

    For the observer and the fine controller: U is held constant over each
    sample interval, x[k+1] = Ad x[k] + Bd U[k], y[k] = C x[k] + D U[k],
    exact at the sampling instants for such an input.

    Parameters
    ----------
    params : Parameters
    mode : {"linear", "angular"}
    dt : float
        Sample time (s), positive and finite.
    U0 : float
        Operating voltage (V), default 0.
    name : str, optional
        System name; default ``"stick_<mode>_zoh"``.

    Returns
    -------
    control.StateSpace
        Discrete time (``.dt == dt``), the signal names of
        :func:`linearize_stick`.

    Raises
    ------
    ValueError
        When `dt` is not positive and finite, for an unknown `mode` or a
        `U0` with no equilibrium.

    Examples
    --------
    >>> import numpy as np
    >>> from stickskid_ctrl import Parameters
    >>> Gd = discrete_stick_model(Parameters.dynamic(), "linear", dt=1e-6)
    >>> Gd.dt, bool(np.all(np.abs(Gd.poles()) < 1))
    (1e-06, True)
    """
    dt = check_real("dt", dt, "positive", unit="s")
    mode = check_mode(mode)
    G = linearize_stick(params, mode, U0)
    # not control.sample_system: scipy's exponential of the unbalanced matrix is the slow one (see ramp_hold)
    Ad, Bd, _ = ramp_hold(G.A, G.B[:, 0], dt)
    return control.ss(Ad, Bd.reshape(-1, 1), G.C, G.D, dt, inputs=G.input_labels, outputs=G.output_labels,
                      states=G.state_labels, name=name or f"stick_{mode}_zoh")


# ------------------------------------------------------- names that moved
_MOVED = {"stick_limit_slope": "limits", "stick_limit_amplitude": "limits"}


def __getattr__(name):
    # the stick limits live in analysis.limits now; found here still, with a DeprecationWarning
    # (the package imports analysis.limits with analysis.linear, so it is in sys.modules)
    if name in _MOVED:
        new = f"{__package__}.{_MOVED[name]}"
        warnings.warn(f"`{__name__}.{name}` has moved to `{new}`; import it from there or from `stickskid_ctrl`",
                      DeprecationWarning, stacklevel=2)
        return getattr(sys.modules[new], name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
