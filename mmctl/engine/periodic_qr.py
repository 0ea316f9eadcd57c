"""The compiled pass of the periodic QR iteration (periodic Schur decomposition of a monodromy product).

One pass of the periodic QR algorithm (Bojanczyk, Golub, Van Dooren 1992) runs the QR accumulation
once round the period: :math:`F_k Q_k = Q_{k+1} R_k`, :math:`k = 0 \\dots K-1`, each :math:`R_k` upper
triangular with a non-negative diagonal.  :func:`qr_pass_kernel` does the whole pass in one compiled
call; :func:`periodic_qr_pass` is its Python entry point, which
:func:`mmctl.analysis.floquet._qr_pass` takes when the engine is enabled
(:func:`mmctl.engine.field.engine_enabled`) and which otherwise keeps its numpy loop
(:func:`mmctl.analysis.floquet._qr_pass_numpy`).

Each QR is Householder's, by the same LAPACK routines as ``numpy.linalg.qr`` (``dgeqrf`` and
``dorgqr``, called by numba's ``np.linalg.qr`` in nopython mode), followed by the same sign
normalisation (a row of :math:`R` and the column of :math:`Q` flipped where the diagonal entry is
negative).  The QR with a positive diagonal is unique for a full-rank matrix; by the same
arithmetic, the compiled pass agrees with the numpy loop to rounding (bit for bit where numpy's and
SciPy's LAPACK are the same build), also on strongly graded factors (Padé-delay factors span
:math:`e^{-500h} \\dots 1`), where a Gram-Schmidt or Cholesky QR would lose the tiny trailing entries.
Only the loop over the factors, the product :math:`F_k Q_k` and the sign flips leave Python.

Numba's cache and this module
-----------------------------
The kernel calls no kernel of another module (numba's on-disk cache checks only the source file
of the function it compiles, see :mod:`mmctl.engine.kernels`), so its cache entry is stamped by
this file alone.  :func:`mmctl.engine.warmup.warm_up` compiles it (``python -m mmctl.engine``) and
:func:`mmctl.engine.cache.cache_is_warm` checks its cache index as the other entry points'.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["qr_pass_kernel", "periodic_qr_pass"]


@njit(cache=True)
def qr_pass_kernel(factors, Q0):
    """One periodic QR pass, compiled: :math:`F_k Q_k = Q_{k+1} R_k` for all :math:`k`.

    Parameters
    ----------
    factors : ndarray of float64, shape (K, n, n), C-contiguous
        :math:`F_0, \\dots, F_{K-1}` in time order.
    Q0 : ndarray of float64, shape (n, n), C-contiguous
        The orthogonal start :math:`Q_0`.

    Returns
    -------
    Q : ndarray of float64, shape (n, n)
        :math:`Q_K`.
    Rs : ndarray of float64, shape (K, n, n)
        :math:`R_k`, upper triangular with a non-negative diagonal.

    Raises
    ------
    numpy.linalg.LinAlgError
        A non-finite :math:`F_k Q_k` (numba's ``np.linalg.qr`` checks; numpy's does not).
    """
    K = factors.shape[0]
    n = factors.shape[2]
    Rs = np.zeros((K, n, n))
    Q = np.ascontiguousarray(Q0)
    for k in range(K):
        A = factors[k] @ Q
        Qn, R = np.linalg.qr(A)  # Householder: LAPACK dgeqrf + dorgqr, as numpy.linalg.qr
        for i in range(n):
            if R[i, i] < 0.0:  # numpy's s = where(diag(R) < 0, -1, 1): R <- diag(s) R, Q <- Q diag(s)
                for j in range(n):
                    R[i, j] = -R[i, j]
                    Qn[j, i] = -Qn[j, i]
        Rs[k] = R
        Q = np.ascontiguousarray(Qn)
    return Q, Rs


def periodic_qr_pass(factors, Q) -> tuple[np.ndarray, np.ndarray]:
    """One periodic QR pass by :func:`qr_pass_kernel` (the arrays made float64 and C-contiguous).

    Parameters
    ----------
    factors : array_like, shape (K, n, n)
        :math:`F_0, \\dots, F_{K-1}`, finite.
    Q : array_like, shape (n, n)
        Orthogonal start :math:`Q_0`.

    Returns
    -------
    Q : ndarray, shape (n, n)
        :math:`Q_K` (:math:`F_k Q_k = Q_{k+1} R_k`).
    Rs : ndarray, shape (K, n, n)
        The :math:`R_k`, upper triangular with a non-negative diagonal.

    Raises
    ------
    numpy.linalg.LinAlgError
        A non-finite product :math:`F_k Q_k`.
    """
    # writeable C-contiguous float64: the signature python -m mmctl.engine compiled (a read-only array is another type)
    factors = np.ascontiguousarray(factors, dtype=np.float64)
    if not factors.flags.writeable:
        factors = factors.copy()
    Q = np.array(Q, dtype=np.float64, order="C")
    return qr_pass_kernel(factors, Q)
