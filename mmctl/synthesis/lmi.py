"""LMI designs: the largest guaranteed decay rate under an input bound, by the
invariant-ellipsoid LMIs and bisection (cvxpy).
"""

from __future__ import annotations

import math

import numpy as np

from mmctl.control.linear import subsystem_matrices
from mmctl.errors import MmctlInputError
from mmctl.synthesis.design import Design, analyze_gain
from mmctl.synthesis.gains_files import _fmt_list
from mmctl.synthesis.responses import _box_vertices
from mmctl.synthesis.subsystems import _ZETA_PAIRS, _check_name, _float_array, _validate_box

__all__ = ["lmi_design"]


_LMI_ALPHA_FLOOR = 1e-6
# cvxpy solvers that handle semidefinite constraints (CLARABEL and SCS ship with cvxpy).
_SDP_SOLVERS = ("CLARABEL", "SCS", "MOSEK", "CVXOPT", "SDPA", "COPT")
_LMI_BACKOFF = 1e-6


def _lmi_problem(A, B, box, vmax, parts=("decay", "box", "input")):
    """cvxpy feasibility problem in scaled coordinates, alpha a parameter."""
    import cvxpy as cp

    n, m = B.shape
    d = np.where(box > 0, box, box.max())
    # z = D^{-1} x, v = diag(vmax) w: unit box (entries 0 or +-1), |w_i| <= 1.
    Az = A * d[None, :] / d[:, None]
    Bz = B / d[:, None] * vmax[None, :]
    verts = _box_vertices(box / d)
    verts = verts[: max(1, len(verts) // 2)] if len(verts) > 1 else verts  # z and -z: same constraint
    Q = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((m, n))
    alpha = cp.Parameter(nonneg=True)
    one = np.ones((1, 1))
    cons = [Q >> 1e-9 * np.eye(n)]
    if "decay" in parts:
        # V = z' Q^{-1} z:  V' <= -2 alpha V  <=>  Az Q + Q Az' + Bz Y + Y' Bz' + 2 alpha Q <= 0.
        cons.append(Az @ Q + Q @ Az.T + Bz @ Y + Y.T @ Bz.T + 2 * alpha * Q << 0)
    if "box" in parts:
        # Every vertex in the ellipsoid {z' Q^{-1} z <= 1}: [[1, z'], [z, Q]] >= 0.
        cons += [cp.bmat([[one, z[None, :]], [z[:, None], Q]]) >> 0 for z in verts]
    if "input" in parts:
        # |w_i| = |Y_i Q^{-1} z| <= 1 on the ellipsoid: [[1, Y_i], [Y_i', Q]] >= 0 (backed off).
        cons += [cp.bmat([[one * (1 - _LMI_BACKOFF), Y[i:i + 1, :]], [Y[i:i + 1, :].T, Q]]) >> 0 for i in range(m)]
    return cp.Problem(cp.Minimize(0), cons), alpha, Q, Y, d


def _solve(problem, solver):
    import cvxpy as cp

    try:
        problem.solve(solver=solver)
    except cp.error.SolverError as exc:
        return "solver_error: " + str(exc).splitlines()[0]
    return problem.status


def _lmi_pair(A, B, box, vmax, *, solver, alpha_max, rtol):
    """Bisection on the decay rate (the LMIs are convex for fixed alpha)."""
    problem, alpha, Q, Y, d = _lmi_problem(A, B, box, vmax)
    vertices = _box_vertices(box)
    solves = 0

    def feasible(a):
        # Solve at rate a, then check the certificate a posteriori (solver tolerances).
        nonlocal solves
        alpha.value = a
        status = _solve(problem, solver)
        solves += 1
        if status not in ("optimal", "optimal_inaccurate") or Q.value is None:
            return status, None
        cert = _lmi_certificate(A, B, Q.value, Y.value, d, vmax, vertices)
        if cert is None or cert["alpha"] < a * (1 - 1e-3):
            return f"{status} (certificate check failed)", None
        cert["status"] = status
        return status, cert

    lo, hi, best = None, None, None
    status, cert = feasible(1.0)
    if cert is not None:
        lo, best = 1.0, cert
        a = 2.0
        while a <= alpha_max:
            status, cert = feasible(a)
            if cert is None:
                hi = a
                break
            lo, best = a, cert
            a *= 2.0
    else:
        hi = 1.0
        a = 0.5
        while a >= _LMI_ALPHA_FLOOR:
            status, cert = feasible(a)
            if cert is not None:
                lo, best = a, cert
                break
            hi = a
            a /= 2.0
    if lo is None:
        return {"feasible": False, "alpha": 0.0, "solves": solves, "last_status": status}
    while hi is not None and hi - lo > rtol * lo:
        mid = 0.5 * (lo + hi)
        status, cert = feasible(mid)
        if cert is None:
            hi = mid
        else:
            lo, best = mid, cert
    return {"feasible": True, "alpha": min(lo, best["alpha"]), "alpha_bisection": lo, "alpha_upper": hi,
            "K": best["K"], "P": best["P"], "status": best["status"], "solves": solves, "capped": hi is None}


def _lmi_certificate(A, B, Qz, Yz, d, vmax, vertices):
    """K and a normalized P from a solution in scaled coordinates, checked: returns None
    unless P > 0, every vertex has x'Px <= 1 and |K_i x| <= vmax_i on {x'Px <= 1}."""
    # Back to x = D z, v = diag(vmax) w:  K = diag(vmax) Y Q^{-1} D^{-1},  P = D^{-1} Q^{-1} D^{-1}.
    Qz = 0.5 * (Qz + Qz.T)
    try:
        np.linalg.cholesky(Qz)
        Qinv = np.linalg.inv(Qz)
    except np.linalg.LinAlgError:
        return None
    Qinv = 0.5 * (Qinv + Qinv.T)
    K = (vmax[:, None] * (Yz @ Qinv)) / d[None, :]
    P = Qinv / d[:, None] / d[None, :]
    # Scale P so the worst vertex is on the boundary; then the input bound must still hold.
    c = float(np.max(np.einsum("vi,ij,vj->v", vertices, P, vertices)))
    if not c > 0:
        return None
    P = P / c
    Pinv = np.linalg.inv(P)
    peak = np.sqrt(np.einsum("ij,jk,ik->i", K, Pinv, K))  # max of |K_i x| on the ellipsoid
    if np.any(peak > vmax * (1 + 1e-9)):
        return None
    try:
        rate = _certified_rate(A, B, K, P)
    except np.linalg.LinAlgError:
        return None
    return {"K": K, "P": P, "alpha": rate, "input_peak_bound": peak}


def _lmi_diagnose(A, B, box, vmax, alpha_test, solver) -> str:
    """Which constraint is to blame when the LMIs are infeasible at ``alpha_test``."""
    for dropped, keep in (("input", ("decay", "box")), ("box", ("decay", "input"))):
        problem, alpha, *_ = _lmi_problem(A, B, box, vmax, parts=keep)
        alpha.value = alpha_test
        if _solve(problem, solver) in ("optimal", "optimal_inaccurate"):
            return dropped
    return "decay"


def _certified_rate(A, B, K, P) -> float:
    """Largest alpha with (A+BK)'P + P(A+BK) + 2 alpha P <= 0."""
    Acl = A + B @ K
    L = np.linalg.cholesky(P)
    Linv = np.linalg.inv(L)
    M = Linv @ (Acl.T @ P + P @ Acl) @ Linv.T
    return float(-np.max(np.linalg.eigvalsh(0.5 * (M + M.T))) / 2)


def _lmi_options(m: int, vmax, alpha_min, solver) -> tuple[np.ndarray, float | None, str]:
    """Checked ``(vmax as m bounds, alpha_min, solver name)`` of :func:`lmi_design`."""
    v = np.atleast_1d(_float_array(vmax, "vmax")).reshape(-1)
    if v.size == 1:
        v = np.full(m, v[0])
    if v.size != m or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise MmctlInputError("vmax", f"expected {m} positive finite bound(s), got {np.asarray(vmax).tolist()}")
    if alpha_min is not None:
        a_min = _float_array(alpha_min, "alpha_min")
        if a_min.shape != () or not (np.isfinite(a_min) and a_min > 0):
            raise MmctlInputError("alpha_min", f"must be a positive decay rate, got {alpha_min!r}")
        alpha_min = float(a_min)
    import cvxpy as cp

    solver = "CLARABEL" if solver is None else str(solver).upper()
    usable = [name_ for name_ in _SDP_SOLVERS if name_ in cp.installed_solvers()]
    if solver not in usable:
        raise MmctlInputError("solver", f"{solver!r} is not an installed cvxpy solver for semidefinite programs; use one of {', '.join(usable)}")
    return v, alpha_min, solver


def _lmi_infeasible(name, res, A, B, box, vmax, need, solver) -> MmctlInputError:
    """The error of an infeasible LMI design, naming the constraint that cannot be met."""
    blame = _lmi_diagnose(A, B, box, vmax, need, solver)
    vb, bb = _fmt_list(vmax), _fmt_list(box)
    field_, what = {
        "input": ("vmax", f"the input bound |v| <= {vb} cannot be met with a decay rate alpha >= {need:g} 1/s "
                          f"from every initial error in the box {bb}"),
        "box": ("box", f"the box {bb} cannot be held in an ellipsoid that is invariant with a decay rate "
                       f"alpha >= {need:g} 1/s and |v| <= {vb}"),
        "decay": ("alpha_min", f"the decay rate alpha >= {need:g} 1/s cannot be met with |v| <= {vb} "
                               f"from the box {bb}"),
    }[blame]
    best = (f"the largest guaranteed decay rate is {res['alpha']:.4g} 1/s" if res["feasible"]
            else f"no decay rate >= {_LMI_ALPHA_FLOOR:g} 1/s could be certified (solver status: {res['last_status']})")
    return MmctlInputError(
        field_,
        f"LMI design of {name} infeasible: {what} ({best}); relax vmax, shrink the box or lower alpha_min",
    )


def lmi_design(name: str, vmax, box, *, solver: str | None = None, alpha_min: float | None = None,
               alpha_max: float = 1e4, rtol: float = 1e-4) -> Design:
    """State feedback with the largest guaranteed decay rate under an input bound (LMI).

    Finds :math:`K` and :math:`P \\succ 0` maximizing :math:`\\alpha` such that
    :math:`V = x^\\top P x` satisfies :math:`\\dot V \\le -2\\alpha V` (so
    :math:`\\sqrt{V}` decays at least as :math:`e^{-\\alpha t}` and every closed-loop pole
    has real part :math:`\\le -\\alpha`), every vertex of the initial-error box lies in the
    invariant ellipsoid :math:`\\mathcal E = \\{x^\\top P x \\le 1\\}`, and
    :math:`|v_i| = |K_i x| \\le v_{max}` on :math:`\\mathcal E`; hence from every initial
    error in the box the input never exceeds ``vmax``.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    vmax : float or array_like, shape (m,)
        Bound on :math:`|v_i|`, > 0.
    box : array_like, shape (n,)
        Half-widths of the box of initial errors (for ``zeta`` 2 entries give each pair
        the same (position, velocity) box).
    solver : str, optional
        A cvxpy solver for semidefinite programs (default ``"CLARABEL"``; ``"SCS"`` also
        ships with cvxpy; MOSEK, CVXOPT, SDPA, COPT if installed).
    alpha_min : float, optional
        Required decay rate; refused (with the largest achievable one) if not attainable.
    alpha_max : float, optional
        Upper end of the search (1/s).
    rtol : float, optional
        Relative tolerance of the bisection on :math:`\\alpha`.

    Returns
    -------
    Design
        ``extra``: ``solver``, ``status``, ``alpha`` (guaranteed decay rate),
        ``alpha_upper`` (an infeasible rate, bracketing the optimum), ``P`` (certificate),
        ``vmax``, ``solves``.

    Raises
    ------
    MmctlInputError
        If no rate :math:`\\ge` ``alpha_min`` (or :math:`10^{-6}`) is feasible; the message
        names the constraint that cannot be met (the input bound, the box, or the decay rate).

    Notes
    -----
    With :math:`Q = P^{-1}`, :math:`Y = K Q` the conditions are the LMIs (Boyd, El Ghaoui,
    Feron and Balakrishnan, *Linear Matrix Inequalities in System and Control Theory*,
    SIAM 1994, Ch. 7: decay rate and input constraints under state feedback)

    .. math::
        A Q + Q A^\\top + B Y + Y^\\top B^\\top + 2\\alpha Q \\preceq 0, \\quad
        \\begin{bmatrix} 1 & x_j^\\top \\\\ x_j & Q \\end{bmatrix} \\succeq 0, \\quad
        \\begin{bmatrix} v_{max}^2 & Y_i \\\\ Y_i^\\top & Q \\end{bmatrix} \\succeq 0,

    for every vertex :math:`x_j` and input :math:`i`.  They are jointly convex in
    :math:`(Q, Y)` for fixed :math:`\\alpha` and feasible on an interval
    :math:`[0, \\alpha^*]` (quasi-convex), so :math:`\\alpha^*` is found by bisection.  The
    problem is scaled to a unit box and unit input bound, and the input LMI is backed
    off by a relative :math:`10^{-6}` so the returned certificate holds despite solver
    tolerances.  ``zeta`` is designed per pair (the pairs are decoupled, each input drives
    one), replicated when both pairs have the same box; the reported rate is the smaller.
    """
    A, B = subsystem_matrices(_check_name(name))
    n, m = B.shape
    b = _validate_box(name, box)
    v, alpha_min, solver = _lmi_options(m, vmax, alpha_min, solver)
    if name == "zeta":
        A2, B2 = subsystem_matrices("xi")
        jobs = [(A2, B2, b[list(idx)], v[[i]]) for i, idx in enumerate(_ZETA_PAIRS)]
        if np.array_equal(jobs[0][2], jobs[1][2]) and jobs[0][3][0] == jobs[1][3][0]:
            jobs = jobs[:1]
    else:
        jobs = [(A, B, b, v)]
    results = []
    for Aj, Bj, bj, vj in jobs:
        res = _lmi_pair(Aj, Bj, bj, vj, solver=solver, alpha_max=alpha_max, rtol=rtol)
        need = alpha_min if alpha_min is not None else _LMI_ALPHA_FLOOR
        if not res["feasible"] or res["alpha"] < need:
            raise _lmi_infeasible(name, res, Aj, Bj, bj, vj, need, solver)
        results.append(res)
    if name == "zeta":
        pair = results if len(results) == 2 else results * 2
        K = np.zeros((2, 4))
        P = np.zeros((4, 4))
        for i, (idx, res) in enumerate(zip(_ZETA_PAIRS, pair)):
            K[i, list(idx)] = res["K"][0]
            P[np.ix_(idx, idx)] = res["P"]
    else:
        K, P = results[0]["K"], results[0]["P"]
    alpha = min(r["alpha"] for r in results)
    statuses = sorted({r["status"] for r in results})
    extra = {
        "solver": solver,
        "status": statuses[-1] if len(statuses) == 1 else ", ".join(statuses),
        "alpha": alpha,
        "alpha_upper": min((r["alpha_upper"] for r in results if r["alpha_upper"] is not None), default=math.inf),
        "alpha_capped": any(r["capped"] for r in results),
        "P": P,
        "vmax": v,
        "solves": sum(r["solves"] for r in results),
        "structure": "per-pair" if name == "zeta" else "full",
    }
    return analyze_gain(name, K, method="lmi", box=b, extra=extra)
