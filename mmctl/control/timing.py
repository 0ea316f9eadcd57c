"""Timing laws: the desired motion along the path, Sec. 3.1.2 and Remark 3.2.2.

Both are driven by a linear exosystem :math:`\\dot w = S w` (3.6a), whose state
:math:`w` is part of the closed-loop state.

* :class:`PositionTiming`: :math:`\\lambda^{ref} = \\arg e^{jQw}` (3.6b); the tangential
  law tracks the position error :math:`e_1 = \\arg e^{j(\\eta_1 - \\lambda^{ref})}` (3.19),
  :math:`v_k = F_k e + Q S^2 w` (3.22b).
* :class:`VelocityTiming`: :math:`\\eta_2^{ref} = Q w` (3.21b); the tangential law is
  :math:`v_k = F_k(\\eta_2 - \\eta_2^{ref}) + Q S w` (3.23).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmctl.errors import MmctlInputError
from mmctl.model import wrap_angle

__all__ = ["PositionTiming", "VelocityTiming", "north_south_timing", "traverse_timing", "constant_speed_timing"]


def _exosystem(S, Q, w0, field):
    S = np.atleast_2d(np.asarray(S, dtype=float))
    Q = np.asarray(Q, dtype=float).reshape(-1)
    w0 = np.asarray(w0, dtype=float).reshape(-1)
    r = w0.size
    if S.shape != (r, r):
        raise MmctlInputError(f"{field}.S", f"expected a {r}x{r} matrix to match w0, got shape {S.shape}")
    if Q.shape != (r,):
        raise MmctlInputError(f"{field}.Q", f"expected {r} entries to match w0, got {Q.size}")
    for name, arr in (("S", S), ("Q", Q), ("w0", w0)):
        if not np.all(np.isfinite(arr)):
            raise MmctlInputError(f"{field}.{name}", "must be finite")
    return S, Q, w0


@dataclass(frozen=True)
class _Exosystem:
    S: np.ndarray
    Q: np.ndarray
    w0: np.ndarray

    def __post_init__(self):
        S, Q, w0 = _exosystem(self.S, self.Q, self.w0, "timing")
        object.__setattr__(self, "S", S)
        object.__setattr__(self, "Q", Q)
        object.__setattr__(self, "w0", w0)
        object.__setattr__(self, "_QS", Q @ S)
        object.__setattr__(self, "_QS2", Q @ S @ S)
        # plain-float copies for the scalar fast path
        object.__setattr__(self, "_Q_f", tuple(Q.tolist()))
        object.__setattr__(self, "_QS_f", tuple((Q @ S).tolist()))
        object.__setattr__(self, "_QS2_f", tuple((Q @ S @ S).tolist()))
        object.__setattr__(self, "_S_f", tuple(map(tuple, S.tolist())))

    @property
    def dim(self) -> int:
        """Dimension r of the exosystem state."""
        return self.w0.size

    def exosystem_rate(self, w):
        """:math:`\\dot w = S w`, Eq. (3.6a); ``w`` shape (..., r)."""
        return np.einsum("ij,...j->...i", self.S, w)

    def _exosystem_rate_single(self, w):
        return [sum(a * b for a, b in zip(row, w)) for row in self._S_f]

    def __eq__(self, other):
        return type(self) is type(other) and all(
            np.array_equal(getattr(self, k), getattr(other, k)) for k in ("S", "Q", "w0")
        )

    def __hash__(self):
        return hash((type(self).__name__, self.S.tobytes(), self.Q.tobytes(), self.w0.tobytes()))


class PositionTiming(_Exosystem):
    """Position tracking of :math:`\\lambda^{ref}(t) = \\arg e^{jQw(t)}`, Eqs. (3.6), (3.19), (3.22b).

    Parameters
    ----------
    S : array_like, shape (r, r)
    Q : array_like, shape (r,)
    w0 : array_like, shape (r,)
    """

    kind = "position"
    #: Tracks a speed (:class:`VelocityTiming`) or a position along the path (this class).
    tracks_velocity = False
    n_tangential_gains = 2

    def reference(self, w):
        """:math:`\\lambda^{ref} = \\arg e^{jQw}`, Eq. (3.6b)."""
        return wrap_angle(np.einsum("j,...j->...", self.Q, w))

    def tangential_law(self, eta1, eta2, w, F_k, scale=1.0):
        """:math:`v_k = F_k e + Q S^2 w` with :math:`e = (e_1, \\eta_2 - QSw)`, Eqs. (3.19), (3.22b).

        Returns ``(v_k, e1, e2)``.
        """
        e1 = wrap_angle(eta1 - self.reference(w))
        e2 = eta2 - np.einsum("j,...j->...", self._QS, w)
        v_k = F_k[0] * e1 + F_k[1] * e2 + np.einsum("j,...j->...", self._QS2, w)
        return v_k, e1, e2

    def _tangential_single(self, eta1, eta2, w, F_k, scale):
        ref = sum(a * b for a, b in zip(self._Q_f, w))
        ref = math.pi - (math.pi - ref) % (2.0 * math.pi)
        e1 = eta1 - ref
        e1 = math.pi - (math.pi - e1) % (2.0 * math.pi)
        e2 = eta2 - sum(a * b for a, b in zip(self._QS_f, w))
        return F_k[0] * e1 + F_k[1] * e2 + sum(a * b for a, b in zip(self._QS2_f, w))


class VelocityTiming(_Exosystem):
    """Velocity tracking of :math:`\\eta_2^{ref} = Qw`, Eqs. (3.21), (3.23).

    With PF2 the reference is scaled by :math:`\\kappa(\\lambda^*)` (3.39), so
    :math:`Qw` is the desired arc-length speed.
    """

    kind = "velocity"
    #: Tracks a speed :math:`\eta_2^{ref}` (this class) or a position (:class:`PositionTiming`).
    tracks_velocity = True
    n_tangential_gains = 1

    def reference(self, w):
        """:math:`\\eta_2^{ref} = Qw`, Eq. (3.21b)."""
        return np.einsum("j,...j->...", self.Q, w)

    def tangential_law(self, eta1, eta2, w, F_k, scale=1.0):
        """:math:`v_k = F_k(\\eta_2 - s\\,Qw) + s\\,QSw`, Eq. (3.23) (``scale`` s = 1, or κ(λ*) for PF2 (3.39)).

        For PF2 the thesis's law is :math:`F_k(\\eta_2 - \\kappa(\\lambda^*))` (3.39): the rate of
        change of :math:`\\kappa(\\lambda^*)` is not fed forward.  Returns ``(v_k, e1, e2)`` with
        ``e1`` the speed error and ``e2`` zero.
        """
        ref = scale * self.reference(w)
        e1 = eta2 - ref
        v_k = F_k[0] * e1 + scale * np.einsum("j,...j->...", self._QS, w)
        return v_k, e1, np.zeros_like(e1)

    def _tangential_single(self, eta1, eta2, w, F_k, scale):
        ref = sum(a * b for a, b in zip(self._Q_f, w))
        feedforward = sum(a * b for a, b in zip(self._QS_f, w))
        return F_k[0] * (eta2 - scale * ref) + scale * feedforward


def north_south_timing() -> PositionTiming:
    """Example 3.1.1, first case: :math:`\\lambda^{ref} = (\\pi/2)\\cos t` (pole to pole).

    The printed :math:`S = [[0, 1], [1, 0]]` lost a minus (its solution grows
    exponentially); the oscillator is :math:`S = [[0, 1], [-1, 0]]`, :math:`w(0) = (1, 0)`.
    """
    return PositionTiming(S=[[0.0, 1.0], [-1.0, 0.0]], Q=[np.pi / 2, 0.0], w0=[1.0, 0.0])


def traverse_timing(rate: float = 1.0) -> PositionTiming:
    """Example 3.1.1, second case: :math:`\\lambda^{ref} = \\arg e^{j\\,rate\\,t}` (counter-clockwise)."""
    return PositionTiming(S=[[0.0, 1.0], [0.0, 0.0]], Q=[1.0, 0.0], w0=[0.0, rate])


def constant_speed_timing(eta2_ref: float = 1.0) -> VelocityTiming:
    """Eq. (3.33): :math:`\\dot w = 0`, :math:`\\eta_2^{ref} = w`."""
    return VelocityTiming(S=[[0.0]], Q=[1.0], w0=[eta2_ref])
