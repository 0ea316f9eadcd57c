"""LQR designs (``control.lqr``) of the linear subsystems.
"""

from __future__ import annotations

import warnings

import control
import numpy as np

from mmctl.control.linear import subsystem_matrices, zeta_gain_matrix
from mmctl.errors import MmctlInputError
from mmctl.synthesis.design import Design, analyze_gain
from mmctl.synthesis.subsystems import _ZETA_PAIRS, _check_name, _float_array, _sort_poles

__all__ = ["lqr_design"]


def _as_weight(value, sizes: tuple[int, ...], field: str, *, definite: bool) -> np.ndarray:
    W = _float_array(value, field)
    if W.ndim <= 1:
        W = np.atleast_1d(W)
        if W.size not in sizes:
            raise MmctlInputError(field, f"expected a diagonal of {' or '.join(map(str, sizes))} entries or a full matrix, got {W.size} entries")
        W = np.diag(W)
    if W.ndim != 2 or W.shape[0] != W.shape[1] or W.shape[0] not in sizes:
        raise MmctlInputError(field, f"expected a square matrix of size {' or '.join(map(str, sizes))}, got shape {W.shape}")
    if not np.all(np.isfinite(W)):
        raise MmctlInputError(field, "must be finite")
    if not np.allclose(W, W.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(W).max())):
        raise MmctlInputError(field, "must be symmetric")
    eig = np.linalg.eigvalsh(W)
    scale = max(1.0, float(np.abs(eig).max()))
    if definite and eig.min() <= 1e-12 * scale:
        raise MmctlInputError(field, f"must be positive definite; eigenvalues {', '.join(f'{e:.4g}' for e in eig)}")
    if not definite and eig.min() < -1e-12 * scale:
        raise MmctlInputError(field, f"must be positive semidefinite; eigenvalues {', '.join(f'{e:.4g}' for e in eig)}")
    return W


def _lqr(A, B, Q, R):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            K, S, E = control.lqr(A, B, Q, R)
    except Exception as exc:  # python-control/SciPy raise several types for (A, Q) not detectable
        raise MmctlInputError("Q", f"control.lqr failed ({exc}); Q must make every integrator observable (detectable)") from None
    K = -np.asarray(K, dtype=float)
    if not np.max(np.linalg.eigvals(A + B @ K).real) < -1e-9:
        raise MmctlInputError("Q", "the LQR loop is not asymptotically stable: Q must weight the position state (detectability)")
    return K, np.asarray(S, dtype=float), np.asarray(E)


def lqr_design(name: str, Q, R, *, box=None) -> Design:
    """Linear-quadratic regulator for subsystem ``name`` through ``control.lqr``.

    Minimizes :math:`\\int_0^\\infty x^\\top Q x + v^\\top R v \\, dt`.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    Q : array_like, shape (n,) or (n, n)
        State weight, a diagonal or a full symmetric positive semidefinite matrix.  For
        ``zeta`` a 2-entry diagonal or 2x2 matrix weighs each pair (position, velocity),
        4 entries or 4x4 the full :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)`.
    R : array_like, shape (m,) or (m, m)
        Input weight, positive definite.  For a per-pair ``zeta`` design, 1 entry.
    box : array_like, optional
        Initial-error box for the settling time and peak input.

    Returns
    -------
    Design
        ``K = -K_lqr`` where ``K_lqr, S, E = control.lqr(A, B, Q, R)`` (python-control's
        :math:`u = -K_{lqr} x`); ``extra`` has ``Q``, ``R``, the Riccati solution ``S`` and
        the poles ``E``.

    Notes
    -----
    A per-pair ``zeta`` design solves one double integrator and replicates it: it is the
    4-state LQR with the block-diagonal weights, since the pairs are decoupled.  Closed
    form for the double integrator, :math:`Q = I, R = 1`: :math:`K = -[1, \\sqrt 3]`.

    Examples
    --------
    >>> lqr_design("xi", [1, 1], [1]).K.round(6)
    array([[-1.      , -1.732051]])
    """
    A, B = subsystem_matrices(_check_name(name))
    n, m = B.shape
    if name == "zeta":
        Qa = _float_array(Q, "Q")
        per_pair = Qa.size in (2,) or Qa.shape == (2, 2)
        if per_pair:
            Qp = _as_weight(Q, (2,), "Q", definite=False)
            Rp = _as_weight(R, (1,), "R", definite=True)
            A2, B2 = subsystem_matrices("xi")
            k, S2, E2 = _lqr(A2, B2, Qp, Rp)
            K = zeta_gain_matrix(k.reshape(-1))
            S = np.zeros((4, 4))
            for idx in _ZETA_PAIRS:
                S[np.ix_(idx, idx)] = S2
            return analyze_gain(name, K, method="lqr", box=box, extra={
                "Q": Qp, "R": Rp, "S": S, "E": _sort_poles(np.concatenate([E2, E2])), "structure": "per-pair"})
    Qm = _as_weight(Q, (n,), "Q", definite=False)
    Rm = _as_weight(R, (m,), "R", definite=True)
    K, S, E = _lqr(A, B, Qm, Rm)
    return analyze_gain(name, K, method="lqr", box=box,
                        extra={"Q": Qm, "R": Rm, "S": S, "E": _sort_poles(E), "structure": "full"})
