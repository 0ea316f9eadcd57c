"""Linear periodic systems whose monodromy is known in closed form (shared by the Floquet tests).

``rotating_lag_system`` is the rotating frame with an actuator-lag row of tests/test_floquet_implicit.py (a stiff
non-normal block) and tests/test_floquet_doubling_rule.py (a large command gain: ||A|| >> the spectral radius).
"""

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def rotating_lag_system(fast, gain=None, omega=TWO_PI, a0=(6.0, -8.0)):
    """x' = A(t) x, A = [[R(t) A0 R(t)^T, 0], [-gain e1^T, fast]], R(t) the rotation by omega t.

    With x_s = R(t) y: y' = (A0 - omega J) y (J the rotation generator; J commutes with R), so over
    T = 2 pi / omega (R(T) = I) the slow block's monodromy is expm((A0 - omega J) T): its exponents are
    the eigenvalues of A0 - omega J.  The row z' = fast z - gain x_1 is an actuator lag (time constant
    1/|fast|; ``gain=None`` is ``gain = fast``, the unit-gain lag z' = fast (z - x_1)): the system is block
    triangular, so the third exponent is ``fast`` whatever the gain, while ||A|| grows with |gain|.

    Returns
    -------
    f : callable
        ``f(t, X)``, X (..., 3) -> (..., 3).
    A_of : callable
        ``A_of(t)``, t (...) -> (..., 3, 3).
    slow : ndarray, shape (2,)
        The eigenvalues of A0 - omega J (unsorted).
    """
    gain = fast if gain is None else gain
    A0 = np.diag(a0)
    J = np.array([[0.0, -1.0], [1.0, 0.0]])

    def A_of(t):
        t = np.asarray(t, dtype=float)
        c, s = np.cos(omega * t), np.sin(omega * t)
        R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        A = np.zeros(t.shape + (3, 3))
        A[..., :2, :2] = R @ A0 @ np.swapaxes(R, -1, -2)
        A[..., 2, 2] = fast
        A[..., 2, 0] = -gain
        return A

    def f(t, X):
        return np.einsum("...ij,...j->...i", A_of(t), X)

    return f, A_of, np.linalg.eigvals(A0 - omega * J)
