"""Linear subsystems of the feedback-linearized loop and their gains.

After the input-output linearization (3.10) the path-following output obeys the
linear subsystems (3.18b)-(3.18d) (and (3.20) with the timing law):

* ``xi``: double integrator on :math:`\\xi = (s, \\dot s)`, gain ``F_t`` (1x2), Eq. (3.22a);
* ``tangential``: double integrator on the tracking error
  :math:`e = (e_1, \\dot e_1)` of (3.19), gain ``F_k`` (1x2), Eq. (3.22b);
* ``tangential-velocity``: single integrator on :math:`\\eta_2 - \\eta_2^{ref}`,
  gain ``F_k`` (1x1, ``F_k < 0``), Remark 3.2.3, Eq. (3.23);
* ``zeta``: two double integrators on :math:`(y_3, \\dot y_3)` and :math:`(y_4, \\dot y_4)`,
  gain ``F_zeta``, Eq. (3.22c).

Signs (ERRATA): the thesis prints gains without their minus signs.  Here every gain
is stored as it enters :math:`v = F x`, so ``F_t = [-25, -10]`` is the thesis's
"[25 10]" (double pole at -5).

``F_zeta`` is accepted in two layouts: a 2-vector ``[k0, k1]`` applied to each pair,
:math:`v_{\\zeta,i} = k_0 y_{i+2} + k_1 \\dot y_{i+2}` (the thesis's intent), or a full
2x4 matrix acting on :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)` (the ordering of
(3.14)/(3.18d)).  The thesis's printed matrix ``[9 6 0 0; 0 0 9 6]`` read literally on
that ordering is *not* stable (ERRATA), which the stability check refuses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmctl.errors import MmctlInputError

__all__ = [
    "SUBSYSTEMS",
    "subsystem_matrices",
    "Gains",
    "zeta_gain_matrix",
]

#: Names of the linear subsystems, as used by the CLI and the reports.
SUBSYSTEMS = ("xi", "tangential", "tangential-velocity", "zeta")

_DOUBLE_INTEGRATOR = (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]))


def subsystem_matrices(name: str) -> tuple[np.ndarray, np.ndarray]:
    """State and input matrices ``(A, B)`` of a linear subsystem of Eq. (3.18)/(3.20).

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}

    Returns
    -------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)

    Notes
    -----
    ``zeta`` uses the ordering :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)` of
    Eq. (3.18d).
    """
    if name in ("xi", "tangential"):
        return _DOUBLE_INTEGRATOR[0].copy(), _DOUBLE_INTEGRATOR[1].copy()
    if name == "tangential-velocity":
        return np.zeros((1, 1)), np.ones((1, 1))
    if name == "zeta":
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        B = np.zeros((4, 2))
        B[2, 0] = B[3, 1] = 1.0
        return A, B
    raise MmctlInputError("subsystem", f"unknown subsystem {name!r}; expected one of {', '.join(SUBSYSTEMS)}")


def zeta_gain_matrix(F_zeta) -> np.ndarray:
    """The 2x4 gain on :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)`, Eq. (3.22c).

    Parameters
    ----------
    F_zeta : array_like, shape (2,) or (2, 4)
        Per-pair gains ``[k0, k1]`` or the full matrix.
    """
    F = np.asarray(F_zeta, dtype=float)
    if F.shape == (2,):
        k0, k1 = F
        return np.array([[k0, 0.0, k1, 0.0], [0.0, k0, 0.0, k1]])
    if F.shape == (2, 4):
        return F.copy()
    raise MmctlInputError("gains.F_zeta", f"expected 2 entries (per pair) or a 2x4 matrix, got shape {F.shape}")


def _as_gain(value, shape, field):
    F = np.asarray(value, dtype=float)
    if F.shape != shape:
        raise MmctlInputError(field, f"expected {shape[-1] if len(shape) == 1 else shape} entries, got shape {F.shape}")
    if not np.all(np.isfinite(F)):
        raise MmctlInputError(field, "must be finite")
    return F


@dataclass(frozen=True)
class Gains:
    """Gains of the linear laws (3.22)/(3.23), stored with their signs.

    Parameters
    ----------
    F_t : array_like, shape (2,)
        :math:`v_t = F_t \\xi`, Eq. (3.22a).
    F_k : array_like, shape (2,) or (1,)
        Position tracking :math:`v_k = F_k e + Q S^2 w` (3.22b) takes 2 entries;
        velocity tracking :math:`v_k = F_k(\\eta_2 - \\eta_2^{ref}) + Q S w` (3.23) takes 1.
    F_zeta : array_like, shape (2,) or (2, 4)
        See :func:`zeta_gain_matrix`.
    allow_unstable : bool
        Skip the stability check (for deliberate experiments).
    """

    F_t: tuple
    F_k: tuple
    F_zeta: tuple
    allow_unstable: bool = False

    def __post_init__(self):
        F_t = _as_gain(self.F_t, (2,), "gains.F_t")
        F_k = np.asarray(self.F_k, dtype=float).reshape(-1)
        if F_k.shape not in ((1,), (2,)):
            raise MmctlInputError("gains.F_k", f"expected 2 entries (position tracking) or 1 (velocity tracking), got {F_k.size}")
        if not np.all(np.isfinite(F_k)):
            raise MmctlInputError("gains.F_k", "must be finite")
        F_zeta = zeta_gain_matrix(self.F_zeta)
        if not np.all(np.isfinite(F_zeta)):
            raise MmctlInputError("gains.F_zeta", "must be finite")
        object.__setattr__(self, "F_t", tuple(F_t.tolist()))
        object.__setattr__(self, "F_k", tuple(F_k.tolist()))
        object.__setattr__(self, "F_zeta", tuple(map(tuple, F_zeta.tolist())))
        if not self.allow_unstable:
            for name, poles in self.closed_loop_poles().items():
                if np.max(poles.real) >= -1e-6:  # tolerance: repeated poles are computed to ~1e-8
                    field = {"xi": "gains.F_t", "zeta": "gains.F_zeta"}.get(name, "gains.F_k")
                    shown = ", ".join(f"{p:.4g}" for p in poles)
                    raise MmctlInputError(
                        field,
                        f"closed-loop poles of the {name} subsystem are not all in the open left half-plane "
                        f"({shown}); remember the thesis prints gains without their minus signs "
                        "(set gains.allow_unstable = true to run anyway)",
                    )

    @property
    def tangential_subsystem(self) -> str:
        """``"tangential"`` (2 gains, position tracking) or ``"tangential-velocity"``."""
        return "tangential" if len(self.F_k) == 2 else "tangential-velocity"

    def matrix(self, name: str) -> np.ndarray:
        """Gain matrix ``K`` (shape (m, n)) of subsystem ``name`` in ``v = K x``."""
        if name == "xi":
            return np.asarray(self.F_t).reshape(1, 2)
        if name in ("tangential", "tangential-velocity"):
            if name != self.tangential_subsystem:
                raise MmctlInputError("gains.F_k", f"these gains are for the {self.tangential_subsystem} subsystem, not {name}")
            return np.asarray(self.F_k).reshape(1, -1)
        if name == "zeta":
            return np.asarray(self.F_zeta)
        raise MmctlInputError("subsystem", f"unknown subsystem {name!r}")

    def closed_loop_matrix(self, name: str) -> np.ndarray:
        """:math:`A + B K` of subsystem ``name``."""
        A, B = subsystem_matrices(name)
        return A + B @ self.matrix(name)

    def closed_loop_poles(self) -> dict[str, np.ndarray]:
        """Eigenvalues of :math:`A + BK` for ``xi``, the tangential subsystem and ``zeta``."""
        return {
            name: np.linalg.eigvals(self.closed_loop_matrix(name))
            for name in ("xi", self.tangential_subsystem, "zeta")
        }
