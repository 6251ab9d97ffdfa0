"""Batched small linear algebra in structure-of-arrays form.

NumPy's stacked ``linalg`` routines raise for the whole batch when one
matrix is singular and cannot say which; the functions here work on all
points at once (each arithmetic step is one operation over the batch) and
report, per point, where they cannot proceed.
"""

from __future__ import annotations

import numpy as np


def normal_matrix(J, Q, Lam=None):
    """``H = J^T diag(Q) J + diag(Λ)`` and the factor ``J^T diag(Q)``.

    Parameters
    ----------
    J : ndarray, shape (..., m, n)
    Q : ndarray, shape (m,)
    Lam : ndarray, shape (n,), optional

    Returns
    -------
    H : ndarray, shape (..., n, n)
    JtQ : ndarray, shape (..., n, m)
    """
    JtQ = np.swapaxes(J, -1, -2) * Q
    H = JtQ @ J
    if Lam is not None:
        H = H + np.diag(Lam)
    return H, JtQ


def spd_solve(H, b, rel_pivot=1e-12):
    """Solve ``H x = b`` for symmetric positive definite ``H`` by Cholesky, per point.

    Parameters
    ----------
    H : array_like, shape (..., n, n)
        Symmetric; only the lower triangle is read.
    b : array_like, shape (..., n)
    rel_pivot : float
        A point whose Cholesky pivot ``l_jj²`` falls to ``rel_pivot`` times
        its largest diagonal entry or below (``H`` singular or nearly so:
        condition number around ``1 / rel_pivot`` or more) is not solved.

    Returns
    -------
    x : ndarray, shape (..., n)
        The solution; NaN where ``ok`` is False.
    ok : ndarray of bool, shape (...)

    Notes
    -----
    The relative error of ``x`` is about ``ε cond(H)``, as for LU
    (``numpy.linalg.solve``); the tests check both against least squares on
    the square root of ``H``'s factors.
    """
    H = np.asarray(H, dtype=float)
    b = np.asarray(b, dtype=float)
    batch, n = H.shape[:-2], H.shape[-1]
    A = np.moveaxis(H.reshape((-1, n, n)), 0, -1)  # (n, n, N) view
    B = b.reshape((-1, n)).T
    N = A.shape[-1]
    diag = np.arange(n)
    scale = np.max(A[diag, diag], axis=0) if n else np.zeros(N)
    ok = np.isfinite(scale) & (scale > 0)
    L = np.zeros((n, n, N))
    for j in range(n):
        pivot = A[j, j] - np.einsum("kN,kN->N", L[j, :j], L[j, :j])
        ok &= pivot > rel_pivot * scale
        L[j, j] = np.sqrt(np.where(ok, pivot, 1.0))
        for i in range(j + 1, n):
            L[i, j] = (A[i, j] - np.einsum("kN,kN->N", L[i, :j], L[j, :j])) / L[j, j]
    y = np.empty((n, N))
    for i in range(n):
        y[i] = (B[i] - np.einsum("kN,kN->N", L[i, :i], y[:i])) / L[i, i]
    x = np.empty((n, N))
    for i in reversed(range(n)):
        x[i] = (y[i] - np.einsum("kN,kN->N", L[i + 1 :, i], x[i + 1 :])) / L[i, i]
    x[:, ~ok] = np.nan
    return x.T.reshape(batch + (n,)), ok.reshape(batch)
