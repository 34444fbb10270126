"""What a kernel run needs that depends only on the plant and the options: built once, cached.

Private (see :func:`stickskid_ctrl.simulate`). :func:`setup` packs the
parameters and, when the stick phase is to be propagated exactly, builds the
modal form of the stick phase linearised about phi = 0 (``_stick``). Both
depend only on hashable arguments (Parameters is frozen), so a short span
of a control loop pays for neither.
"""

import functools
import math

import numpy as np

from ..model.plant import pack, stick_matrices
from . import _engine
from .lti import modal_form

STICK_SOLVERS = ("auto", "linear", "rk")


@functools.lru_cache(maxsize=256)
def setup(params, mode, u_ref, stick_solver, py):
    """(packed parameters, Modal or _engine.NO_MODAL) for a run; `py`: the drive is a Python callable."""
    return pack(params, mode), stick_modal(params, mode, u_ref, stick_solver, py)


def stick_modal(params, mode, u_ref, stick_solver, py):
    """Modal form of the linear stick phase for the kernel, or _engine.NO_MODAL (see simulate's `stick_solver`)."""
    if stick_solver not in STICK_SOLVERS:
        raise ValueError(f"`stick_solver` must be 'auto', 'linear' or 'rk', got {stick_solver!r}")
    if stick_solver == "rk":
        return _engine.NO_MODAL
    if py:
        if stick_solver == "linear":
            raise ValueError("`stick_solver` = 'linear' needs a piecewise-linear drive (Sawtooth, PiecewiseLinear)")
        return _engine.NO_MODAL
    if stick_solver == "auto" and not small_peak_phi(params, u_ref):
        return _engine.NO_MODAL
    modal, cond = _modal(params, mode)
    if modal is None:
        if stick_solver == "linear":
            raise ValueError(f"the linear stick model is not diagonalisable (cond {cond:.3g}); use 'rk'")
        return _engine.NO_MODAL
    return modal


def peak_phi(params, u_ref):
    """The stick angle's scale (rad) under a drive of peak `u_ref` (V): q33 d33 U / ri (docs/model.md §3)."""
    return params.q33 * params.d33 * u_ref / params.ri


def small_peak_phi(params, u_ref):
    """Whether the peak phi of a drive of peak `u_ref` (V) is small enough for "auto" to take "linear"."""
    return not peak_phi(params, u_ref) > 1e-3


@functools.lru_cache(maxsize=64)
def _modal(params, mode):
    # one eigen-decomposition per (params, mode)
    A, B, c, d, c_dx, d_dx, act = stick_matrices(params, mode)
    lam, V, Vinv, cond = modal_form(A)
    if not np.all(np.abs(lam) > 0) or not cond < 1e6:
        return None, cond
    n = len(act)
    gain = params.stick_force_gain(mode)
    # outputs of the linear stick model in modal coordinates: T, dx_C, dx_C_dot = Re(Cout z) + Dout U
    if n == 4:  # dx_C, dx_C_dot states
        c_dxd, d_dxd = np.eye(n)[3], 0.0
    elif n == 3:  # first order: dx_C_dot = A[2] x + B[2] U
        c_dxd, d_dxd = A[2], B[2]
    else:  # static: dx_C algebraic, no rate
        c_dxd, d_dxd = np.zeros(n), 0.0
    Cout = np.array([gain * c, c_dx, c_dxd]) @ V
    Dout = np.array([gain * d, d_dx, d_dxd], dtype=float)
    w = np.max(np.abs(lam))
    dtmin = 2 * math.pi / w / 32 if np.any(np.abs(lam.imag) > 0) else 1.0 / w / 32
    keep, weight = conjugate_halves(lam, V, Vinv)
    cplx = functools.partial(np.ascontiguousarray, dtype=np.complex128)
    modal = _engine.Modal(True, cplx(lam[keep]), cplx(V[:, keep] * weight), cplx(Vinv[keep]),
                          cplx((Vinv @ B)[keep]), cplx(Cout[:, keep] * weight), Dout,
                          np.asarray(act, dtype=np.int64), float(dtmin), np.ascontiguousarray(weight))
    return modal, cond


def conjugate_halves(lam, V, Vinv):
    """(indices of the modes to keep, their weights): one mode of each complex-conjugate pair, weight 2.

    For a real state x = V z with z = Vinv x, a pair of exactly conjugate
    eigenvalues and eigenvectors (as LAPACK returns them for a real matrix)
    has conjugate rows of Vinv, and so contributes 2 Re(V[:, m] z_m): the
    kernel propagates only one of the two. (The computed rows of Vinv are
    conjugate to rounding; a pair is kept whole unless they agree to 1e-12
    of the row's size.) Real modes are kept whole too (weight 1).
    """
    keep, weight, used = [], [], set()
    for m in range(lam.size):
        if m in used:
            continue
        pair = [j for j in range(m + 1, lam.size) if j not in used and lam[j] == np.conj(lam[m])
                and np.array_equal(V[:, j], np.conj(V[:, m]))
                and np.max(np.abs(Vinv[j] - np.conj(Vinv[m]))) <= 1e-12 * np.max(np.abs(Vinv[m]))]
        if lam[m].imag != 0 and pair:
            used.add(pair[0])
            keep.append(m)
            weight.append(2.0)
        else:
            keep.append(m)
            weight.append(1.0)
    return np.array(keep, dtype=np.int64), np.array(weight)
