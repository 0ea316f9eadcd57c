"""Estimation of an unknown circle (or osculating circle): Sec. 4.1 and three variants.

Linear parametric model (Sec. 4.1.1).  With the measured distance :math:`\\xi_1 = \\|p - c\\| - r`
(Eq. (4.1), ERRATA 11) and its rate :math:`\\xi_2 = \\dot\\xi_1` (4.2), differentiating
:math:`(\\xi_1 + r)^2 = \\|p - c\\|^2` (4.3) gives :math:`(\\xi_1 + r)\\xi_2 = (p - c)^\\top\\dot p` (4.4), i.e.

.. math::
    p^\\top\\dot p - \\xi_1\\xi_2 = r\\,\\xi_2 + c^\\top\\dot p                     \\qquad \\text{Eq. (4.5)}

    \\mu := p^\\top\\dot p - \\xi_1\\xi_2, \\quad \\Omega^* := (r, c_1, c_2), \\quad
    \\phi := (\\xi_2, \\dot p_1, \\dot p_2), \\qquad \\mu = \\Omega^{*\\top}\\phi      \\qquad \\text{Eqs. (4.6), (4.7)}

The same regressor serves the osculating circle of a strictly convex curve, Eq. (4.22), with
:math:`\\xi_1 = s` the signed distance to the curve (ERRATA 12) and :math:`\\Omega^*(t)` the
(time-varying) osculating circle at the closest point; then
:math:`\\mu = \\Omega^{*\\top}\\phi + \\varepsilon_1 + \\varepsilon_2` (4.23), (4.24).

Laws (each a frozen dataclass with ``n_states``, ``state_names``, ``initial_state``,
``omega(z)`` and ``rate(z, mu, phi)``; all batch-first):

* :class:`GradientLaw` -- the thesis: normalized gradient, Eqs. (4.9)-(4.13), (4.25):
  :math:`\\varepsilon = (\\mu - \\Omega^\\top\\phi)/m^2`, :math:`m^2 = 1 + \\beta\\|\\phi\\|^2`,
  :math:`\\dot\\Omega = \\Gamma\\varepsilon\\phi`.
* :class:`ProjectionLaw` -- (a) the gradient law with parameter projection onto
  :math:`\\{\\hat r \\ge r_{min}\\}` (Ioannou & Sun, Sec. 4.10): :math:`\\hat r` stays positive, so
  :math:`\\hat\\kappa = 1/\\hat r` (4.26) is always defined.
* :class:`LeastSquaresLaw` -- (b) normalized least squares with forgetting factor and an
  upper covariance bound: :math:`\\dot\\Omega = P\\varepsilon\\phi`,
  :math:`\\dot P = \\lambda_f P(I - P/p_{max}) - P\\phi\\phi^\\top P/m^2` (forgetting with a
  smooth, per-direction covariance bound :math:`P \\le p_{max} I`).
* (c) the algebraic radius :func:`algebraic_radius`, :math:`\\hat r = \\|p - \\hat c\\| - \\xi_1`:
  Eq. (4.1) solved for :math:`r`, exact whenever :math:`\\hat c` is; not a law but a choice of
  the controller (``radius = "algebraic"``) on top of any law's :math:`\\hat c`.

Why (c) matters: on the converged orbit :math:`\\xi_2 \\equiv 0`, so the first component of
:math:`\\phi` vanishes and no law driven by (4.7) can learn :math:`r` (see
:mod:`mmctl.analysis.excitation`).  Differentiating (4.3) threw away the level
:math:`\\xi_1 + r`; the algebraic radius reads it back from the undifferentiated (4.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmctl.errors import MmctlInputError

__all__ = [
    "ESTIMATOR_KINDS",
    "circle_regressor",
    "normalization",
    "normalized_error",
    "gradient_rate",
    "projected_gradient_rate",
    "least_squares_rate",
    "algebraic_radius",
    "GradientLaw",
    "ProjectionLaw",
    "LeastSquaresLaw",
    "PARAMETER_NAMES",
]

#: Names of the estimator laws, as a scenario's ``[estimator] kind`` spells them.
ESTIMATOR_KINDS = ("gradient", "projection", "least-squares")

#: Coordinates of :math:`\\Omega`, Eq. (4.6).
PARAMETER_NAMES = ("r", "c1", "c2")

_P_INDEX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def circle_regressor(p, pdot, xi1, xi2):
    """:math:`\\mu` and :math:`\\phi` of the linear parametric model, Eqs. (4.6), (4.22).

    Parameters
    ----------
    p, pdot : array_like, shape (..., 2)
        End-effector position and velocity (4.14), (4.15).
    xi1, xi2 : array_like, shape (...)
        Measured distance (4.1) and its rate (4.2) (for a curve: :math:`s`, :math:`\\dot s`).

    Returns
    -------
    mu : ndarray, shape (...)
        :math:`p^\\top\\dot p - \\xi_1\\xi_2`.
    phi : ndarray, shape (..., 3)
        :math:`(\\xi_2, \\dot p_1, \\dot p_2)`.
    """
    p = np.asarray(p, dtype=float)
    pdot = np.asarray(pdot, dtype=float)
    xi1 = np.asarray(xi1, dtype=float)
    xi2 = np.asarray(xi2, dtype=float)
    # Eq. (4.6)
    mu = _dot(p, pdot) - xi1 * xi2
    phi = np.concatenate([np.broadcast_to(xi2[..., None], pdot.shape[:-1] + (1,)), pdot], axis=-1)
    return mu, phi


def normalization(phi, beta):
    """:math:`m^2 = 1 + \\beta\\|\\phi\\|^2`, the normalizing signal of Eq. (4.9)."""
    return 1.0 + beta * _dot(phi, phi)


def normalized_error(mu, phi, omega, beta):
    """Normalized estimation error :math:`\\varepsilon = (\\mu - \\Omega^\\top\\phi)/(1 + \\beta\\|\\phi\\|^2)`, Eq. (4.9).

    Parameters
    ----------
    mu : array_like, shape (...)
    phi, omega : array_like, shape (..., 3)
    beta : float
        :math:`\\beta > 0`.
    """
    phi = np.asarray(phi, dtype=float)
    # Eqs. (4.8), (4.9)
    return (np.asarray(mu, dtype=float) - _dot(omega, phi)) / normalization(phi, beta)


def gradient_rate(mu, phi, omega, gamma, beta):
    """:math:`\\dot\\Omega = \\Gamma\\varepsilon\\phi`, Eq. (4.13) (and (4.25)).

    Parameters
    ----------
    gamma : array_like, shape (3, 3)
        Adaptive gain :math:`\\Gamma = \\Gamma^\\top > 0`.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    eps = normalized_error(mu, phi, omega, beta)
    # Eq. (4.13)
    return np.einsum("ij,...j->...i", np.asarray(gamma, dtype=float), eps[..., None] * phi)


def projected_gradient_rate(mu, phi, omega, gamma, beta, r_min):
    """Gradient law (4.13) projected onto :math:`S = \\{\\Omega : \\Omega_1 \\ge r_{min}\\}`.

    With :math:`y = \\Gamma\\varepsilon\\phi` and the constraint :math:`g(\\Omega) = r_{min} - \\Omega_1 \\le 0`
    (:math:`\\nabla g = -e_1`), the projection operator (Ioannou & Sun, Eq. (4.10.x)):

    .. math::
        \\dot\\Omega = \\begin{cases}
            y & \\Omega_1 > r_{min} \\text{ or } y_1 \\ge 0 \\\\
            y - \\Gamma e_1 e_1^\\top y / \\Gamma_{11} & \\text{otherwise}
        \\end{cases}

    keeps :math:`\\Omega_1 \\ge r_{min}` (on the boundary :math:`\\dot\\Omega_1 = 0`) and preserves the
    Lyapunov decrease of the unconstrained law (:math:`\\Omega^* \\in S` when :math:`r \\ge r_{min}`).
    """
    gamma = np.asarray(gamma, dtype=float)
    omega = np.asarray(omega, dtype=float)
    y = gradient_rate(mu, phi, omega, gamma, beta)
    active = (omega[..., 0] <= r_min) & (y[..., 0] < 0.0)
    correction = gamma[:, 0] * (y[..., 0] / gamma[0, 0])[..., None]
    return np.where(active[..., None], y - correction, y)


def _unpack_P(pz):
    """Symmetric (..., 3, 3) from the 6 upper-triangular entries (..., 6)."""
    P = np.empty(pz.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(_P_INDEX):
        P[..., i, j] = pz[..., k]
        P[..., j, i] = pz[..., k]
    return P


def _pack_P(P):
    return np.stack([P[..., i, j] for i, j in _P_INDEX], axis=-1)


def least_squares_rate(mu, phi, omega, P, beta, forgetting, p_max):
    """Normalized least squares with forgetting and a covariance bound.

    .. math::
        \\dot\\Omega = P\\varepsilon\\phi, \\qquad
        \\dot P = \\lambda_f\\,P\\,(I - P/p_{max}) - \\frac{P\\phi\\phi^\\top P}{m^2},
        \\qquad m^2 = 1 + \\beta\\|\\phi\\|^2,

    with :math:`\\varepsilon` of Eq. (4.9).  This is the normalized LS with forgetting factor of
    Ioannou & Sun (Sec. 4.3.6, :math:`\\dot P = \\lambda_f P - P\\phi\\phi^\\top P/m^2`) with the
    forgetting made to vanish as :math:`P \\to p_{max} I`, direction by direction (a matrix
    version of Slotine & Li's bounded-gain forgetting).  Without excitation in a direction
    the forgetting makes :math:`P` grow there (windup); the factor :math:`I - P/p_{max}` stops
    it smoothly at :math:`p_{max}`, while excited directions keep forgetting at rate
    :math:`\\lambda_f`.  The field is smooth and keeps :math:`P = P^\\top > 0` and
    :math:`P < p_{max} I` when :math:`P(0)` satisfies them.  In an excited direction
    :math:`d(P^{-1}\\tilde\\Omega)/dt = -\\lambda_f(I - P/p_{max})P^{-1}\\tilde\\Omega`: the error
    decays at the rate :math:`\\lambda_f` once :math:`P` has settled, independently of how fast
    the regressor rotates.

    Parameters
    ----------
    P : array_like, shape (..., 3, 3)
        Covariance (symmetric positive definite).
    forgetting : float
        :math:`\\lambda_f \\ge 0` [1/s].
    p_max : float
        Upper bound of :math:`P` (per direction).

    Returns
    -------
    omega_dot : ndarray, shape (..., 3)
    P_dot : ndarray, shape (..., 3, 3)
    """
    phi = np.asarray(phi, dtype=float)
    P = np.asarray(P, dtype=float)
    eps = normalized_error(mu, phi, omega, beta)
    Pphi = np.einsum("...ij,...j->...i", P, phi)
    omega_dot = eps[..., None] * Pphi
    m2 = normalization(phi, beta)
    PP = np.einsum("...ij,...jk->...ik", P, P)
    P_dot = forgetting * (P - PP / p_max) - Pphi[..., :, None] * Pphi[..., None, :] / m2[..., None, None]
    return omega_dot, P_dot


def algebraic_radius(p, center, xi1):
    """(c) :math:`\\hat r = \\|p - \\hat c\\| - \\xi_1`: Eq. (4.1) solved for :math:`r`.

    Exact whenever :math:`\\hat c = c` (and then independent of excitation); its error is
    at most :math:`\\|\\hat c - c\\|` (triangle inequality).

    Parameters
    ----------
    p, center : array_like, shape (..., 2)
    xi1 : array_like, shape (...)
        Measured distance (4.1).
    """
    d = np.asarray(p, dtype=float) - np.asarray(center, dtype=float)
    return np.hypot(d[..., 0], d[..., 1]) - np.asarray(xi1, dtype=float)


# --------------------------------------------------------------------------- law objects


def _gain_matrix(gamma, field="estimator.gamma"):
    G = np.asarray(gamma, dtype=float)
    if G.ndim == 0:
        G = G * np.eye(3)
    elif G.shape == (3,):
        G = np.diag(G)
    if G.shape != (3, 3):
        raise MmctlInputError(field, f"expected a number, 3 diagonal entries or a 3x3 matrix, got shape {G.shape}")
    if not np.all(np.isfinite(G)) or not np.allclose(G, G.T, rtol=0, atol=1e-12 * max(1.0, np.abs(G).max())):
        raise MmctlInputError(field, "must be finite and symmetric")
    if np.linalg.eigvalsh(G)[0] <= 0:
        raise MmctlInputError(field, f"must be positive definite, eigenvalues {np.linalg.eigvalsh(G)}")
    return G


def _omega0(omega0):
    w = np.asarray(omega0, dtype=float).reshape(-1)
    if w.shape != (3,) or not np.all(np.isfinite(w)):
        raise MmctlInputError("estimator.omega0", f"expected 3 finite entries (r, c1, c2), got {omega0!r}")
    return w


def _positive(value, field):
    x = float(value)
    if not (np.isfinite(x) and x > 0):
        raise MmctlInputError(field, f"must be > 0, got {value!r}")
    return x


@dataclass(frozen=True)
class GradientLaw:
    """The thesis's normalized gradient law, Eqs. (4.9)-(4.13) and (4.25).

    Parameters
    ----------
    gamma : float or array_like, shape (3,) or (3, 3)
        :math:`\\Gamma` (a number means :math:`\\gamma I_3`).
    beta : float
        :math:`\\beta > 0` of Eq. (4.9).
    omega0 : array_like, shape (3,)
        :math:`\\Omega(0) = (\\hat r, \\hat c_1, \\hat c_2)(0)`.
    """

    gamma: object
    beta: float
    omega0: object

    kind = "gradient"

    def __post_init__(self):
        object.__setattr__(self, "gamma", _gain_matrix(self.gamma))
        object.__setattr__(self, "beta", _positive(self.beta, "estimator.beta"))
        object.__setattr__(self, "omega0", _omega0(self.omega0))

    @property
    def n_states(self) -> int:
        """Three: :math:`\\Omega`."""
        return 3

    @property
    def state_names(self) -> tuple[str, ...]:
        """``r_hat, c1_hat, c2_hat``."""
        return ("r_hat", "c1_hat", "c2_hat")

    @property
    def initial_state(self) -> np.ndarray:
        """:math:`\\Omega(0)`."""
        return self.omega0.copy()

    @property
    def gain_diagonal(self) -> np.ndarray:
        """The adaptation gain per parameter (for the excitation time constants): :math:`\\Gamma_{ii}`."""
        return np.diag(self.gamma).copy()

    def omega(self, z):
        """:math:`\\Omega` from the law's state ``z`` (..., n_states), shape (..., 3)."""
        return z[..., :3]

    def rate(self, z, mu, phi):
        """:math:`\\dot z`, Eq. (4.13)."""
        return gradient_rate(mu, phi, z[..., :3], self.gamma, self.beta)

    def __eq__(self, other):
        return type(self) is type(other) and all(
            np.array_equal(np.asarray(getattr(self, f)), np.asarray(getattr(other, f))) for f in self.__dataclass_fields__
        )

    def __hash__(self):
        return hash((type(self).__name__, self.beta, np.asarray(self.gamma).tobytes(), np.asarray(self.omega0).tobytes()))


@dataclass(frozen=True, eq=False)
class ProjectionLaw(GradientLaw):
    """(a) Gradient law with projection keeping :math:`\\hat r \\ge r_{min} > 0`, see :func:`projected_gradient_rate`.

    Parameters
    ----------
    r_min : float
        Lower bound of :math:`\\hat r`; :math:`\\Omega(0)` must satisfy it.
    """

    r_min: float = 0.1

    kind = "projection"

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "r_min", _positive(self.r_min, "estimator.r_min"))
        if self.omega0[0] < self.r_min:
            raise MmctlInputError("estimator.omega0", f"r_hat(0) = {self.omega0[0]:g} is below r_min = {self.r_min:g}")

    def rate(self, z, mu, phi):
        """:math:`\\dot z`: the projected gradient law."""
        return projected_gradient_rate(mu, phi, z[..., :3], self.gamma, self.beta, self.r_min)

    __hash__ = GradientLaw.__hash__


@dataclass(frozen=True, eq=False)
class LeastSquaresLaw:
    """(b) Normalized least squares with forgetting and covariance bound, see :func:`least_squares_rate`.

    Parameters
    ----------
    beta : float
        :math:`\\beta > 0` of the normalization (4.9).
    omega0 : array_like, shape (3,)
    p0 : float
        :math:`P(0) = p_0 I_3`.
    forgetting : float
        :math:`\\lambda_f \\ge 0` [1/s].
    p_max : float
        Bound of :math:`P` (must exceed ``p0``).
    """

    beta: float
    omega0: object
    p0: float = 100.0
    forgetting: float = 0.1
    p_max: float = 1.0e4

    kind = "least-squares"

    def __post_init__(self):
        object.__setattr__(self, "beta", _positive(self.beta, "estimator.beta"))
        object.__setattr__(self, "omega0", _omega0(self.omega0))
        object.__setattr__(self, "p0", _positive(self.p0, "estimator.p0"))
        object.__setattr__(self, "p_max", _positive(self.p_max, "estimator.p_max"))
        f = float(self.forgetting)
        if not (np.isfinite(f) and f >= 0):
            raise MmctlInputError("estimator.forgetting", f"must be finite and >= 0, got {self.forgetting!r}")
        object.__setattr__(self, "forgetting", f)
        if self.p_max < self.p0:
            raise MmctlInputError("estimator.p_max", f"must be >= p0 = {self.p0:g}, got {self.p_max:g}")

    @property
    def n_states(self) -> int:
        """Nine: :math:`\\Omega` and the 6 entries of the symmetric :math:`P`."""
        return 9

    @property
    def state_names(self) -> tuple[str, ...]:
        """``r_hat, c1_hat, c2_hat, P11, P12, P13, P22, P23, P33``."""
        return ("r_hat", "c1_hat", "c2_hat") + tuple(f"P{i + 1}{j + 1}" for i, j in _P_INDEX)

    @property
    def initial_state(self) -> np.ndarray:
        """:math:`(\\Omega(0), p_0 I)`."""
        return np.concatenate([self.omega0, _pack_P(self.p0 * np.eye(3))])

    @property
    def gain_diagonal(self) -> np.ndarray:
        """:math:`P(0)_{ii}` (the initial adaptation gain)."""
        return np.full(3, self.p0)

    @property
    def gamma(self) -> np.ndarray:
        """:math:`P(0)` (for reports)."""
        return self.p0 * np.eye(3)

    def omega(self, z):
        """:math:`\\Omega`, shape (..., 3)."""
        return z[..., :3]

    def covariance(self, z):
        """:math:`P`, shape (..., 3, 3)."""
        return _unpack_P(z[..., 3:9])

    def rate(self, z, mu, phi):
        """:math:`(\\dot\\Omega, \\dot P)` packed like the state."""
        omega_dot, P_dot = least_squares_rate(mu, phi, z[..., :3], self.covariance(z), self.beta, self.forgetting, self.p_max)
        return np.concatenate([omega_dot, _pack_P(P_dot)], axis=-1)

    def __eq__(self, other):
        return type(self) is type(other) and all(
            np.array_equal(np.asarray(getattr(self, f)), np.asarray(getattr(other, f))) for f in self.__dataclass_fields__
        )

    def __hash__(self):
        return hash((type(self).__name__, self.beta, self.p0, self.forgetting, self.p_max, np.asarray(self.omega0).tobytes()))
