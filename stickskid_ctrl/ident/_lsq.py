"""Least squares of tall, narrow systems without LAPACK's threaded factorisations.

``numpy.linalg.lstsq`` (or a QR) of a (3500, 12) system takes ~1 ms alone
but 20-60 ms when other processes hold the cores (measured: its threads wait
for them), while the product X^T X stays at ~0.2 ms; the fits here solve
thousands. The normal equations of the column-scaled system, solved by an
SVD of the small square matrix, give the same solution to ~cond^2 eps: the
columns here (lagged signals, filtered impulses, offsets) keep cond below
~1e5 after scaling.
"""

import numpy as np


def lstsq_tall(X, y):
    """Least-squares solution of X c = y (X of shape (n, q), n >> q); zero columns give 0."""
    if X.shape[1] == 0:
        return np.zeros(0)
    norm = np.sqrt(np.einsum("ki,ki->i", X, X))
    norm[norm == 0] = 1.0
    Xs = X / norm
    G = Xs.T @ Xs
    g = Xs.T @ y
    return np.linalg.lstsq(G, g, rcond=1e-13)[0] / norm


def matvec(X, c):
    """X @ c by einsum (see the module docstring)."""
    return np.einsum("...i,i->...", X, c)
