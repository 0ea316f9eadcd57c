"""Attribution of computed eigenvalues / Floquet exponents to the designed poles of (3.22)/(3.23).

:func:`designed_poles` lists the poles the gains place (the :math:`\\xi`, tangential and
:math:`\\zeta` subsystems); :func:`attribute_eigenvalues` matches a computed spectrum to them
(multiplicities respected, Floquet exponents modulo :math:`2\\pi/T`).  What no designed pole
claims is left to the caller (the zero dynamics, :mod:`mmctl.analysis.zerodynamics`; the
internal modes of an orbit, :mod:`mmctl.analysis.orbits`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["designed_poles", "attribute_eigenvalues"]

TWO_PI = 2.0 * math.pi


def designed_poles(gains) -> list[tuple[complex, str]]:
    """The designed closed-loop poles ``[(pole, subsystem), ...]`` of (3.22)/(3.23)."""
    out = []
    for name, poles in gains.closed_loop_poles().items():
        for p in np.asarray(poles):
            out.append((complex(p), name))
    return out


def attribute_eigenvalues(values, designed, *, period=None, tol=1e-3, exclude=()):
    """Match computed exponents/eigenvalues to designed poles (multiplicities respected).

    Parameters
    ----------
    values : array_like of complex, shape (n,)
    designed : list of (pole, subsystem)
    period : float, optional
        For Floquet exponents: imaginary parts are compared modulo :math:`2\\pi/T`.
    tol : float
        A cluster of m designed poles equal to p is matched by the m computed values
        nearest to p when their MEAN is within ``tol`` of p and each is within
        ``sqrt(tol)`` (defective blocks split by the square root of the error).
    exclude : iterable of int
        Indices not to attribute (e.g. the trivial multiplier).

    Returns
    -------
    labels : list of str or None, shape (n,)
        Subsystem name (several joined by ``"+"`` for a pole shared by subsystems), or
        None for values no designed pole claims.
    matched : list of (pole, subsystems, indices, mean)
    unmatched : list of (pole, subsystems)
    """
    values = np.asarray(values, dtype=complex)
    n = values.size
    labels: list[str | None] = [None] * n
    free = [i for i in range(n) if i not in set(exclude)]
    # cluster equal designed poles
    clusters: list[list] = []
    for p, name in designed:
        for c in clusters:
            if abs(c[0] - p) <= 1e-6 * max(1.0, abs(p)):
                c[1].append(name)
                break
        else:
            clusters.append([p, [name]])
    clusters.sort(key=lambda c: -c[0].real)

    def dist(v, p):
        d = v - p
        if period:
            w = TWO_PI / period
            d = complex(d.real, (d.imag + 0.5 * w) % w - 0.5 * w)
        return abs(d)

    matched, unmatched = [], []
    for p, names in clusters:
        m = len(names)
        order = sorted(free, key=lambda i: dist(values[i], p))
        pick = order[:m]
        if len(pick) < m:
            unmatched.append((p, tuple(names)))
            continue
        mean = complex(np.mean([values[i] for i in pick]))
        ok = dist(mean, p) <= tol * max(1.0, abs(p)) and all(dist(values[i], p) <= math.sqrt(tol) * max(1.0, abs(p)) for i in pick)
        if not ok:
            unmatched.append((p, tuple(names)))
            continue
        label = "+".join(sorted(set(names), key=names.index))
        for i in pick:
            labels[i] = label
            free.remove(i)
        matched.append((p, tuple(names), tuple(pick), mean))
    return labels, matched, unmatched
