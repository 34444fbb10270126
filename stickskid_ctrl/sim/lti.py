"""Two recipes for the linear stick model, written once: its modal form and its exact sampling.

The simulator propagates the stick phase in modal form (:func:`modal_form`);
the analysis, the observer and the fit sample it for an input that is held
or ramps linearly over each interval (:func:`ramp_hold`).

Examples
--------
>>> import numpy as np
>>> A, B = np.array([[0.0, 1.0], [-4.0, -0.4]]), np.array([0.0, 4.0])
>>> Phi, Gamma0, Gamma1 = ramp_hold(A, B, 0.1)
>>> lam, V, Vinv, cond = modal_form(A)
>>> bool(np.allclose((V * np.exp(0.1 * lam)) @ Vinv, Phi))
True
"""

import numpy as np
import scipy.linalg
import scipy.signal

__all__ = ["modal_form", "ramp_hold"]


def modal_form(A):
    """Eigen-decomposition A = V diag(lam) Vinv, computed on the balanced matrix.

    The stick matrices span some 30 decades (phi'' ~ 1e15 phi against
    dx_C' = dx_C_dot); the diagonal similarity T of
    :func:`scipy.linalg.matrix_balance` (powers of two: exact) brings the
    eigenvector matrix Vb of T^-1 A T to a condition number near 1, and
    V = T Vb.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix (1/s).

    Returns
    -------
    lam : ndarray, shape (n,)
        Eigenvalues (1/s), complex.
    V, Vinv : ndarray, shape (n, n)
        Eigenvectors (columns) and the inverse.
    cond : float
        Condition number of the balanced eigenvector matrix Vb: the caller
        judges by it whether the modal form is usable (a defective or nearly
        defective A gives a large one).
    """
    Ab, T = scipy.linalg.matrix_balance(A, permute=False)
    lam, Vb = np.linalg.eig(Ab)
    cond = float(np.linalg.cond(Vb))
    V = T @ Vb
    Vinv = np.linalg.solve(Vb, np.diag(1.0 / np.diag(T)))
    return lam, V, Vinv, cond


def ramp_hold(A, B, dt):
    """Sample x' = A x + B U exactly over `dt` for an input that ramps: U(t_k + s) = U_k + r s.

        x[k+1] = Phi x[k] + Gamma0 U_k + Gamma1 r

    ``(Phi, Gamma0)`` is the zero-order hold (r = 0); a first-order hold
    (U linear between samples) takes r = (U_{k+1} - U_k) / dt. The three come
    from the zero-order hold of the augmented system (x, U)' = [[A, B],
    [0, 0]] (x, U) + (0, 1) r, by :func:`scipy.signal.cont2discrete`.

    (scipy's exponential is accurate enough unbalanced: on the stick models
    of both parameter sets and modes at dt = 5 ns, 1 us and 20 us, Phi,
    Gamma0 and Gamma1 are within 6.6e-12 of a 40-digit exponential, relative
    to each column's largest entry; the exponential of the balanced matrix
    is within 4.8e-11.)

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix (1/s).
    B : ndarray, shape (n,)
        Input vector (state units per V and s).
    dt : float
        Sample interval (s).

    Returns
    -------
    Phi : ndarray, shape (n, n)
    Gamma0 : ndarray, shape (n,)
        Per volt.
    Gamma1 : ndarray, shape (n,)
        Per volt per second of slope (state units s / V).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = A
    Aa[:n, n] = np.ravel(B)
    Ba = np.zeros((n + 1, 1))
    Ba[n, 0] = 1.0
    Ad, Bd, *_ = scipy.signal.cont2discrete((Aa, Ba, np.zeros((1, n + 1)), np.zeros((1, 1))), dt, "zoh")
    return Ad[:n, :n].copy(), Ad[:n, n].copy(), Bd[:n, 0].copy()
