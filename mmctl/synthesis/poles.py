"""Pole placement (any self-conjugate set, repeated poles included) and poles from a
damping ratio and natural frequency.
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np

from mmctl.control.linear import subsystem_matrices, zeta_gain_matrix
from mmctl.errors import MmctlInputError
from mmctl.synthesis.design import Design, analyze_gain
from mmctl.synthesis.gains_files import _fmt_number
from mmctl.synthesis.subsystems import _IMAG_TOL, _check_name, _sort_poles

__all__ = ["place_poles", "poles_from_damping"]


def _validate_poles(values, count: int, field: str = "poles") -> np.ndarray:
    try:
        p = np.atleast_1d(np.asarray([complex(v) for v in np.atleast_1d(np.asarray(values, dtype=object)).reshape(-1)]))
    except (TypeError, ValueError) as exc:
        raise MmctlInputError(field, f"poles must be numbers (complex as '-1+2j'); {exc}") from None
    if p.size != count:
        raise MmctlInputError(field, f"expected {count} poles, got {p.size}")
    if not np.all(np.isfinite(p)):
        raise MmctlInputError(field, "poles must be finite")
    # Self-conjugate: pair every complex pole with a conjugate partner, then make them exact.
    out, pending = [], list(p)
    while pending:
        q = pending.pop(0)
        if abs(q.imag) <= _IMAG_TOL * max(1.0, abs(q)):
            out.append(complex(q.real, 0.0))
            continue
        j = min(range(len(pending)), key=lambda i: abs(pending[i] - q.conjugate()), default=None)
        if j is None or abs(pending[j] - q.conjugate()) > 1e-9 * max(1.0, abs(q)):
            raise MmctlInputError(field, f"the pole set is not self-conjugate: {q:.6g} has no conjugate partner")
        pending.pop(j)
        out += [complex(q.real, abs(q.imag)), complex(q.real, -abs(q.imag))]
    return _sort_poles(np.array(out))


def _check_stable_request(poles: np.ndarray, allow_unstable: bool, field: str = "poles"):
    if not allow_unstable and np.max(poles.real) >= 0:
        shown = ", ".join(_fmt_number(q) for q in poles)
        raise MmctlInputError(
            field,
            f"requested poles {shown} are not all in the open left half-plane; "
            "pass --allow-unstable (allow_unstable=True) to design them anyway",
        )


def _multiplicity(poles: np.ndarray) -> int:
    tol = 1e-9 * max(1.0, float(np.max(np.abs(poles))))
    return max(int(np.sum(np.abs(poles - q) <= tol)) for q in poles)


def _controllability_indices(A: np.ndarray, B: np.ndarray) -> list[int]:
    """Controllability indices by the crate search of b_1, ..., b_m, A b_1, ... (Luenberger 1967)."""
    n, m = B.shape
    mu, active, basis = [0] * m, [True] * m, np.zeros((n, 0))
    AkB = B.copy()
    for _ in range(n):
        for i in range(m):
            if not active[i]:
                continue
            cand = np.column_stack([basis, AkB[:, i]])
            if np.linalg.matrix_rank(cand, tol=1e-9 * max(1.0, np.linalg.norm(cand))) == cand.shape[1]:
                basis, mu[i] = cand, mu[i] + 1
            else:
                active[i] = False
        AkB = A @ AkB
    if sum(mu) != n:
        raise MmctlInputError("poles", "the subsystem is not controllable")
    return mu


def _partition_poles(poles: np.ndarray, sizes: list[int]) -> list[list[complex]] | None:
    """Split a self-conjugate set into self-conjugate groups of the given sizes, spreading
    copies of a repeated pole over different groups; ``None`` if impossible."""
    pairs = [q for q in poles if q.imag > 0]
    reals = [q for q in poles if q.imag == 0]
    groups = [[] for _ in sizes]
    room = list(sizes)

    def pick(q, need):
        cands = [i for i in range(len(sizes)) if room[i] >= need]
        if not cands:
            return None
        # Prefer a group without this pole (keeps the repeated pole non-defective), then most room.
        return max(cands, key=lambda i: (not any(abs(g - q) < 1e-12 for g in groups[i]), room[i]))

    for q in pairs:
        i = pick(q, 2)
        if i is None:
            return None
        groups[i] += [q, q.conjugate()]
        room[i] -= 2
    for q in reals:
        i = pick(q, 1)
        groups[i].append(q)
        room[i] -= 1
    return groups


def _place_chains(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> np.ndarray | None:
    """Multi-input placement through the Luenberger controller form (Luenberger 1967):
    decouple the integrator chains of lengths mu_i and give chain i its own polynomial.

    Returns K with eig(A + B K) = poles, or None if the poles cannot be split into
    self-conjugate groups of sizes mu_i."""
    n, m = B.shape
    mu = _controllability_indices(A, B)
    groups = _partition_poles(poles, mu)
    if groups is None:
        return None
    # C = [b_1, A b_1, ..., A^{mu_1-1} b_1, b_2, ...];  q_i = row sigma_i of C^{-1}.
    C = np.column_stack([np.linalg.matrix_power(A, k) @ B[:, i] for i in range(m) for k in range(mu[i])])
    Cinv = np.linalg.inv(C)
    sigma = np.cumsum(mu) - 1
    q = [Cinv[s] for s in sigma]
    # z = T x with z_i = (q_i x, q_i A x, ..., q_i A^{mu_i-1} x): chains z_ij' = z_i,j+1.
    T = np.vstack([q[i] @ np.linalg.matrix_power(A, k) for i in range(m) for k in range(mu[i])])
    # Chain ends: z_i,last' = N x + M u  (M unit upper triangular).
    M = np.vstack([q[i] @ np.linalg.matrix_power(A, mu[i] - 1) @ B for i in range(m)])
    N = np.vstack([q[i] @ np.linalg.matrix_power(A, mu[i]) for i in range(m)])
    # Desired chain polynomials s^mu_i + a_i,mu_i-1 s^{mu_i-1} + ... + a_i,0.
    G = np.zeros((m, n))
    offset = 0
    for i in range(m):
        coeffs = np.real(np.poly(groups[i]))  # [1, a_{mu-1}, ..., a_0]
        G[i, offset:offset + mu[i]] = coeffs[1:][::-1]
        offset += mu[i]
    # u = M^{-1} (-N x - G z) = K x.
    return -np.linalg.solve(M, N + G @ T)


def _place_cyclic(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Cyclic design: a fixed pre-feedback K0 makes (A + B K0, B g) controllable, then
    Ackermann on that single input (Chen, Linear System Theory and Design, Sec. 8.3)."""
    n, m = B.shape
    rng = np.random.default_rng(0)
    best, best_cond = None, math.inf
    for _ in range(20):
        K0 = rng.standard_normal((m, n))
        g = rng.standard_normal(m)
        A1, b = A + B @ K0, (B @ g)[:, None]
        cond = np.linalg.cond(control.ctrb(A1, b))
        if cond < best_cond:
            best, best_cond = (K0, g, A1, b), cond
    K0, g, A1, b = best
    k = -np.atleast_2d(np.asarray(control.acker(A1, b, poles), dtype=float))
    return K0 + g[:, None] @ k


def _placement_error(A: np.ndarray, B: np.ndarray, K: np.ndarray, poles: np.ndarray) -> float:
    """Relative error of the characteristic polynomial of A + B K (well conditioned for
    repeated poles, unlike the eigenvalues themselves)."""
    if not np.all(np.isfinite(K)):
        return math.inf
    want = np.real(np.poly(poles))
    got = np.real(np.poly(A + B @ K))
    return float(np.max(np.abs(got - want)) / max(1.0, np.max(np.abs(want))))


def _place(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> tuple[np.ndarray, str]:
    """K (v = K x) with eig(A + B K) = poles, and the algorithm used.

    Tries, in order, Tits-Yang (if no pole is repeated more than rank(B) times),
    Ackermann (single input), Luenberger chains and the cyclic design, keeping the first
    whose characteristic polynomial matches to 1e-8."""
    m = B.shape[1]
    candidates = []
    if _multiplicity(poles) <= np.linalg.matrix_rank(B):
        # Tits-Yang robust placement; control.place returns K' for u = -K' x.
        def tits_yang():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return -np.asarray(control.place(A, B, poles), dtype=float).reshape(m, -1)
        candidates.append(("tits-yang", tits_yang))
    if m == 1:
        candidates.append(("ackermann", lambda: -np.atleast_2d(np.asarray(control.acker(A, B, poles), dtype=float))))
    else:
        candidates.append(("luenberger-chains", lambda: _place_chains(A, B, poles)))
        candidates.append(("cyclic-ackermann", lambda: _place_cyclic(A, B, poles)))
    for algorithm, make in candidates:
        try:
            K = make()
        except (ValueError, np.linalg.LinAlgError):
            continue
        if K is not None and _placement_error(A, B, K, poles) < 1e-8:
            return K, algorithm
    shown = ", ".join(_fmt_number(q) for q in poles)
    raise MmctlInputError("poles", f"could not place the poles {shown} accurately (tried {', '.join(a for a, _ in candidates)})")


def _pair_split(poles: np.ndarray) -> np.ndarray | None:
    """The pair p if ``poles`` (4, sorted) is p taken twice, else None."""
    for cand in ((poles[0], poles[1]), (poles[0], poles[2])):
        rest = list(poles)
        ok = True
        for q in cand + cand:
            j = min(range(len(rest)), key=lambda i: abs(rest[i] - q)) if rest else None
            if j is None or abs(rest[j] - q) > 1e-9 * max(1.0, abs(q)):
                ok = False
                break
            rest.pop(j)
        pair = np.sort_complex(np.array(cand))
        if ok and (np.all(pair.imag == 0) or abs(pair[0] - pair[1].conjugate()) < 1e-12):
            return pair
    return None


def place_poles(name: str, poles, *, allow_unstable: bool = False, box=None) -> Design:
    """State feedback placing the closed-loop poles of subsystem ``name``.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    poles : array_like of complex, shape (n,)
        A self-conjugate set, repeated poles allowed.  For ``zeta`` either 2 poles (given to
        each pair (y3, y3_dot), (y4, y4_dot)) or all 4.
    allow_unstable : bool, optional
        Design poles outside the open left half-plane too (refused by default).
    box : array_like, optional
        Initial-error box for the settling time and peak input (:func:`analyze_gain`).

    Returns
    -------
    Design
        ``extra["requested_poles"]`` and ``extra["algorithm"]``: ``"tits-yang"``
        (``control.place``), ``"ackermann"`` (``control.acker``, single input),
        ``"luenberger-chains"``, ``"cyclic-ackermann"``, or ``"per-pair"`` (zeta).

    Notes
    -----
    ``control.place`` (Tits and Yang, IEEE TAC 41(10), 1996) refuses a pole repeated more
    than rank(B) times, and the thesis's gains are double poles (ERRATA: "[25 10]" is
    :math:`(s+5)^2`).  Then a single-input subsystem uses Ackermann's formula, and a
    multi-input one the Luenberger controller form: the state splits into integrator
    chains of lengths :math:`\\mu_i` (the controllability indices); the chain ends are
    decoupled and each chain gets a self-conjugate group of :math:`\\mu_i` poles, copies
    of a repeated pole going to different chains (so the closed loop has no Jordan block
    for it where avoidable).  If no such grouping exists, a cyclic design (pre-feedback,
    then Ackermann on one input combination) is used.  For ``zeta`` with two poles, or
    four that are one pair taken twice, one double integrator is designed and replicated
    on both pairs, which gives the thesis's block structure Eq. (3.22c).

    Examples
    --------
    >>> place_poles("xi", [-5, -5]).K
    array([[-25., -10.]])
    """
    A, B = subsystem_matrices(_check_name(name))
    n = A.shape[0]
    if name == "zeta":
        count = np.atleast_1d(np.asarray(poles, dtype=object)).size
        if count not in (2, 4):
            raise MmctlInputError("poles", f"expected 2 poles (given to each pair) or 4 for the zeta subsystem, got {count}")
        p = _validate_poles(poles, count)
        pair = p if count == 2 else _pair_split(p)
        if pair is not None:
            _check_stable_request(pair, allow_unstable)
            A2, B2 = subsystem_matrices("xi")
            k, algorithm = _place(A2, B2, pair)
            K = zeta_gain_matrix(k.reshape(-1))
            requested = _sort_poles(np.concatenate([pair, pair]))
            return analyze_gain(name, K, method="poles", box=box, extra={
                "requested_poles": requested, "algorithm": f"per-pair ({algorithm})"})
    else:
        p = _validate_poles(poles, n)
    _check_stable_request(p, allow_unstable)
    K, algorithm = _place(A, B, p)
    return analyze_gain(name, K, method="poles", box=box,
                        extra={"requested_poles": p, "algorithm": algorithm})


def poles_from_damping(name: str, zeta: float, wn: float) -> np.ndarray:
    """Poles of a second-order specification (damping ratio, natural frequency).

    Parameters
    ----------
    name : {"xi", "tangential", "zeta"}
        A subsystem made of double integrators (``tangential-velocity`` is first order).
    zeta : float
        Damping ratio (> 0 for stable poles).
    wn : float
        Natural frequency (rad/s), > 0.

    Returns
    -------
    ndarray of complex, shape (n,)
        :math:`-\\zeta\\omega_n \\pm \\omega_n\\sqrt{\\zeta^2 - 1}` (a double pole for
        :math:`\\zeta = 1`); for ``zeta`` the same pair for each of the two pairs.

    Examples
    --------
    >>> poles_from_damping("xi", 1.0, 5.0)
    array([-5.+0.j, -5.+0.j])
    """
    _check_name(name)
    if name == "tangential-velocity":
        raise MmctlInputError("zeta_wn", "the tangential-velocity subsystem is first order: give its pole, e.g. --poles=-28")
    try:
        zeta, wn = float(zeta), float(wn)
    except (TypeError, ValueError):
        raise MmctlInputError("zeta_wn", f"expected two numbers (damping ratio, natural frequency), got {zeta!r}, {wn!r}") from None
    if not (np.isfinite(zeta) and np.isfinite(wn)) or wn <= 0:
        raise MmctlInputError("zeta_wn", f"natural frequency must be finite and > 0, got {wn}")
    if abs(zeta) >= 1:
        root = wn * math.sqrt(zeta * zeta - 1)
        pair = np.array([-zeta * wn - root, -zeta * wn + root], dtype=complex)
    else:
        root = wn * math.sqrt(1 - zeta * zeta)
        pair = np.array([complex(-zeta * wn, root), complex(-zeta * wn, -root)])
    pair = np.sort_complex(pair)
    return np.sort_complex(np.concatenate([pair, pair])) if name == "zeta" else pair
