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
    (U linear between samples) takes r = (U_{k+1} - U_k) / dt. The three are
    blocks of the exponential of the augmented matrix [[A, B, 0], [0, 0, 1],
    [0, 0, 0]] dt of the state, the voltage and its slope.

    The exponential is taken of the balanced matrix (a diagonal similarity,
    undone exactly after), not by :func:`scipy.signal.cont2discrete`
    (measured on the stick model of ``Parameters.dynamic()`` at dt = 20 us,
    whose 1-norm balancing brings from 8e8 to 169: scipy's exponential of
    the unbalanced matrix took 44 ms of a 340 ms closed-loop move, which
    builds two observers, the balanced one under 1 ms). Both are as
    accurate: within 4.8e-11 (balanced) and 6.6e-12 of a 40-digit
    exponential, relative to each column's largest entry, on the stick
    models of both parameter sets and modes at dt = 5 ns, 1 us and 20 us.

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
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A * dt
    M[:n, n] = np.ravel(B) * dt
    M[n, n + 1] = dt
    Mb, T = scipy.linalg.matrix_balance(M, permute=False)
    d = np.diag(T)
    E = scipy.linalg.expm(Mb) * d[:, None] / d[None, :]
    return E[:n, :n].copy(), E[:n, n].copy(), E[:n, n + 1].copy()
