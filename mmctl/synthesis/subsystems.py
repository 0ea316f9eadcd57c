"""The linear subsystems of Eq. (3.18)/(3.20) as python-control systems, and the checks
and pole formatting every design shares.
"""

from __future__ import annotations

import control
import numpy as np

from mmctl.control.linear import SUBSYSTEMS, subsystem_matrices, zeta_gain_matrix
from mmctl.errors import MmctlInputError

__all__ = ["subsystem"]


_STATE_NAMES = {
    "xi": (("xi1", "xi2"), ("v_t",)),
    "tangential": (("e1", "e2"), ("v_k",)),
    "tangential-velocity": (("eta2_error",), ("v_k",)),
    "zeta": (("y3", "y4", "y3_dot", "y4_dot"), ("v_zeta[0]", "v_zeta[1]")),
}

# Indices of the pairs (y3, y3_dot) and (y4, y4_dot) in zeta = (y3, y4, y3_dot, y4_dot).
_ZETA_PAIRS = ((0, 2), (1, 3))
# Permutation from zeta = (y3, y4, y3_dot, y4_dot) to the thesis's pair ordering.
_ZETA_TO_PAIRS = (0, 2, 1, 3)

# A pole is real when its imaginary part is below this fraction of its modulus; repeated
# poles are computed by eig only to ~sqrt(machine epsilon), so cleaner output needs it.
_IMAG_TOL = 1e-6


def _check_name(name: str) -> str:
    if name not in SUBSYSTEMS:
        raise MmctlInputError("subsystem", f"unknown subsystem {name!r}; expected one of {', '.join(SUBSYSTEMS)}")
    return name


def subsystem(name: str) -> control.StateSpace:
    """A linear subsystem of Eq. (3.18)/(3.20) as a python-control ``StateSpace``.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}

    Returns
    -------
    control.StateSpace
        :math:`\\dot x = A x + B v`, :math:`y = x` (the outputs are the full state, so
        ``control.feedback`` with a static gain reproduces the state feedback).  States and
        inputs are named (``xi1, xi2`` / ``v_t``; ``e1, e2`` / ``v_k``;
        ``eta2_error`` / ``v_k``; ``y3, y4, y3_dot, y4_dot`` / ``v_zeta[0], v_zeta[1]``).

    Notes
    -----
    With :math:`v = K x` the loop broken at the input is
    :math:`L(s) = -K (sI - A)^{-1} B` in python-control's negative-feedback convention;
    see :func:`loop_transfer`.

    Examples
    --------
    >>> sys = subsystem("xi")
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (2, 1, 2)
    """
    A, B = subsystem_matrices(_check_name(name))
    states, inputs = _STATE_NAMES[name]
    return control.ss(A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], B.shape[1])),
                      states=list(states), inputs=list(inputs), outputs=list(states), name=name)


def _as_gain_matrix(name: str, K) -> np.ndarray:
    A, B = subsystem_matrices(name)
    n, m = B.shape
    K = _float_array(K, "K")
    if name == "zeta" and K.shape == (2,):
        K = zeta_gain_matrix(K)
    if K.size == m * n and K.ndim <= 2 and (K.ndim < 2 or K.shape == (m, n)):
        K = K.reshape(m, n)
    if K.shape != (m, n):
        raise MmctlInputError("K", f"the {name} subsystem takes a gain of shape ({m}, {n}), got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise MmctlInputError("K", "must be finite")
    return K


def _is_pair_structured(K: np.ndarray) -> bool:
    """Whether the 2x4 zeta gain has no cross terms between the pairs."""
    return bool(np.all(K[0, [1, 3]] == 0) and np.all(K[1, [0, 2]] == 0))


def _sort_poles(p: np.ndarray) -> np.ndarray:
    """Sort by real part, then imaginary part, treating real parts equal to 1e-9 as equal."""
    p = np.asarray(p, dtype=complex)
    scale = max(1.0, float(np.max(np.abs(p)))) if p.size else 1.0
    key_re = np.round(p.real / (1e-9 * scale))
    return p[np.lexsort((p.imag, key_re))]


def _clean_poles(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=complex)
    p = np.where(np.abs(p.imag) <= _IMAG_TOL * np.maximum(1.0, np.abs(p)), p.real + 0j, p)
    return _sort_poles(p)


def _float_array(value, field: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise MmctlInputError(field, f"expected numbers, got {value!r}") from None


def _validate_box(name: str, box, field: str = "box") -> np.ndarray:
    A, _ = subsystem_matrices(name)
    n = A.shape[0]
    if box is None:
        return np.ones(n)
    b = np.atleast_1d(_float_array(box, field)).reshape(-1)
    if name == "zeta" and b.size == 2:
        # Per pair (position, velocity) -> zeta = (y3, y4, y3_dot, y4_dot).
        b = np.array([b[0], b[0], b[1], b[1]])
    if b.size != n:
        expected = f"{n} entries" + (" (or 2, per pair)" if name == "zeta" else "")
        raise MmctlInputError(field, f"the {name} subsystem has {n} states: expected {expected}, got {b.size}")
    if not np.all(np.isfinite(b)) or np.any(b < 0) or not np.any(b > 0):
        raise MmctlInputError(field, f"half-widths must be finite, >= 0 and not all 0; got {b.tolist()}")
    return b
