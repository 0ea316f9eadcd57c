"""Floquet analysis of a periodic orbit of any autonomous vector field.

Given a field :math:`\\dot x = f(t, x)` (BATCHED: ``f(t, X)`` with ``X`` of shape
``(..., n)``), a period :math:`T` and a point :math:`x_0` of a periodic orbit
(:math:`x(T) = x_0` up to whole turns of angle coordinates), this module computes

* the variational equation :math:`\\dot\\Phi = A(t)\\Phi`, :math:`A(t) = Df(x(t))`, with
  :math:`A` by central differences evaluated as ONE batched call of ``f`` at every node
  of the orbit (:func:`central_difference_jacobian`);
* the monodromy :math:`M = \\Phi(T)` as a product of well-conditioned factors, one per
  sub-interval, each integrated by the sixth-order Magnus method (Gauss-Legendre nodes;
  Blanes, Casas & Ros, BIT 40 (2000) 434-450) (:func:`monodromy_factors`); a STIFF equation
  (Magnus would need more than ``max_magnus_steps``: actuator dynamics) takes the implicit route
  instead, fixed Radau IIA steps sized by the spectral radius of A (:func:`_implicit_factors`,
  ``FloquetOptions.method``);
* the Floquet multipliers and exponents from the PERIODIC Schur decomposition of that
  product, computed by periodic QR (simultaneous subspace) iteration over the factors
  (:func:`periodic_schur`).  The monodromy matrix itself is useless for strongly stable
  modes: :math:`e^{-28 \\cdot 2\\pi} \\approx 10^{-77}` is rounded away against the
  trivial multiplier 1, while the diagonal of the triangular factors keeps it as a sum
  of logarithms.  Modes whose invariant subspaces do not separate under the iteration
  (repeated poles, defective Jordan blocks, complex pairs) are reported as BLOCKS: the
  eigenvalues of a block's small matrix, and the block mean, which is well conditioned
  even for a defective block;
* the self-checks: the trivial multiplier (``M f(x_0) = f(x_0)``: the phase direction)
  and the Liouville identity :math:`\\sum_i \\operatorname{Re}\\rho_i = \\frac1T\\int_0^T
  \\operatorname{tr} A(t)\\,dt` (the trace integrated on a grid independent of the
  Magnus nodes).

Everything here is generic (the LTI and Hopf tests run the same code as the robot);
:mod:`mmctl.analysis.orbits` applies it to the closed loop.

References
----------
Floquet theory and the trivial multiplier: e.g. Guckenheimer & Holmes, *Nonlinear
Oscillations, Dynamical Systems, and Bifurcations of Vector Fields*, Sec. 1.5.
Periodic Schur decomposition: Bojanczyk, Golub & Van Dooren, Proc. SPIE 1770 (1992).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import integrate, linalg

from mmctl.errors import MmctlInputError

__all__ = [
    "StiffVariationalEquation",
    "FloquetOptions",
    "MonodromyFactors",
    "PeriodicSchur",
    "FloquetResult",
    "FloquetGates",
    "central_difference_jacobian",
    "integrate_orbit",
    "monodromy_factors",
    "monodromy_matrix",
    "periodic_schur",
    "floquet_analysis",
]

# Gauss-Legendre nodes on [0, 1] for the sixth-order Magnus method
_GL3 = np.array([0.5 - math.sqrt(15.0) / 10.0, 0.5, 0.5 + math.sqrt(15.0) / 10.0])


@dataclass(frozen=True)
class FloquetOptions:
    """Numerical options of :func:`floquet_analysis` (keyword-only, all with defaults).

    Parameters
    ----------
    rtol, atol : float
        Tolerances of the orbit integration (DOP853) that supplies the Magnus nodes.
    magnus_steps : int or None
        Number of Magnus steps per period; ``None`` chooses
        :math:`\\lceil T \\max_t\\|A(t)\\|_2 / \\text{step\\_norm}\\rceil` (at least 256).
    step_norm : float
        Target :math:`h\\,\\|A\\|_2` per Magnus step when ``magnus_steps`` is None.
    group_range : float
        Consecutive Magnus exponentials are multiplied into one factor while the
        factor's growth range stays below :math:`e^{\\text{group\\_range}}`; the QR
        accumulation runs over the factors.
    jacobian_step : float or None
        Relative step of the central differences (default: see :func:`central_difference_jacobian`).
    jacobian_order : {2, 4}
        Order of the central-difference stencil (2: 2n evaluations per Jacobian; 4: 4n).
    min_periods, max_periods : int
        Bounds on the periodic QR iterations (passes over the period).
    block_tol : float
        Two groups of modes are separate blocks when the coupling between their
        Schur subspaces after a pass is below this.
    stability_tol : float
        An exponent counts as zero when ``|Re| <= stability_tol`` (for the verdict).
    check_doubling : bool
        Repeat the monodromy with twice the Magnus steps (sub-intervals) and report the
        spread of the exponents (an accuracy gate, :class:`FloquetGates`; costs one more
        monodromy and periodic Schur decomposition).
    trivial_gate, liouville_gate, doubling_gate : float
        Tolerances of the accuracy gates: :math:`|\\mu_{triv} - 1|`, the Liouville residual
        relative to :math:`\\max(1, |\\frac1T\\int \\operatorname{tr}A|)` and the doubling spread [1/s].
    near_one : float
        A verdict is "near 1" when the deciding multiplier has :math:`|\\log|\\mu|| <` ``near_one``;
        near 1 with a failed gate the verdict is ``"undecided"``.
    max_magnus_steps : int
        Largest number of Magnus steps per period (the Jacobians of all steps are held in memory:
        about ``max_magnus_steps * 3 * n * n * 8`` bytes, times the doubling).  A variational
        equation that needs more (a stiff loop: :math:`T \\max\\|A\\|_2 /` ``step_norm`` above it) is
        refused with :class:`StiffVariationalEquation` instead of exhausting the memory (unless
        ``method`` is ``"auto"``: then the implicit route takes over).
    method : {"auto", "magnus", "implicit"}
        How the monodromy factors are computed. ``"magnus"``: the sixth-order Magnus product
        (a stiff equation is refused, see ``max_magnus_steps``); ``"implicit"``: each factor
        integrated from the identity by an implicit stiff integrator
        (:func:`_implicit_factors`); ``"auto"`` (default): Magnus, unless ``magnus_steps`` is
        None and the steps it would need exceed ``max_magnus_steps`` (exactly the equations
        ``"magnus"`` refuses): then the DOUBLING step rule first (``doubling_start``), the implicit
        route only where that does not hold.
    doubling_start : int
        First Magnus step count of the doubling step rule (``method="auto"`` where the norm rule above
        refuses, i.e. would need more than ``max_magnus_steps``): the exponents at :math:`N` and
        :math:`2N` steps are compared (:func:`_match_spread` of the reported values, as the doubling
        gate) and :math:`N` doubled until their spread is at most ``doubling_gate``; the result is
        the :math:`2N` product and that last pair is its doubling gate (``method`` =
        ``"magnus-doubling"``).  A stiff loop whose :math:`\\|A\\|` is large through non-normal
        coupling (an actuator lag) on an orbit where :math:`A(t)` varies slowly is resolved by
        far fewer Magnus steps than :math:`h\\|A\\|` small asks for (a Magnus step is exact for
        constant :math:`A` at any length).
    max_doubling_magnus_steps : int
        Largest Magnus step count of the doubling step rule (further bounded by
        ``max_magnus_steps``, the memory bound); when no pair up to it holds, the implicit route
        takes over.  Below ``2 * doubling_start`` the doubling rule is off (auto goes implicit
        at once where the norm rule refuses).
    implicit_steps : int or None
        Steps per period of the implicit route; ``None`` chooses
        :math:`\\lceil T \\max_t \\varrho(A(t)) / \\text{implicit\\_step\\_radius}\\rceil` (at least 256),
        :math:`\\varrho` the SPECTRAL RADIUS (a non-normal stiff :math:`A`, e.g. an actuator lag
        :math:`\\dot z = K(c(x) - z)` with a large command gain, has :math:`\\|A\\| \\gg \\varrho`).
    implicit_step_radius : float
        Target :math:`h \\max\\varrho(A)` per step of the implicit route.
    max_implicit_steps : int
        Largest number of implicit steps per period (refused beyond, as ``max_magnus_steps``).
    """

    rtol: float = 1e-12
    atol: float = 1e-12
    magnus_steps: int | None = None
    step_norm: float = 0.5
    group_range: float = 6.0
    jacobian_step: float | None = None
    jacobian_order: int = 2
    min_periods: int = 20
    max_periods: int = 4000
    block_tol: float = 1e-8
    stability_tol: float = 1e-6
    check_doubling: bool = True
    trivial_gate: float = 1e-6
    liouville_gate: float = 1e-8
    doubling_gate: float = 1e-6
    near_one: float = 0.1
    max_magnus_steps: int = 100_000
    method: str = "auto"
    implicit_steps: int | None = None
    implicit_step_radius: float = 0.05
    max_implicit_steps: int = 2_000_000
    doubling_start: int = 512
    max_doubling_magnus_steps: int = 16384

    def __post_init__(self):
        for name in ("rtol", "atol", "step_norm", "group_range", "block_tol", "stability_tol",
                     "trivial_gate", "liouville_gate", "doubling_gate", "near_one", "implicit_step_radius"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise MmctlInputError(f"floquet.{name}", f"must be positive and finite, got {value!r}")
        if self.magnus_steps is not None and not (isinstance(self.magnus_steps, int) and self.magnus_steps >= 1):
            raise MmctlInputError("floquet.magnus_steps", f"must be a positive integer or None, got {self.magnus_steps!r}")
        if not (isinstance(self.max_magnus_steps, int) and not isinstance(self.max_magnus_steps, bool)
                and self.max_magnus_steps >= 1):
            raise MmctlInputError("floquet.max_magnus_steps", f"must be a positive integer, got {self.max_magnus_steps!r}")
        if self.method not in METHODS:
            raise MmctlInputError("floquet.method", f"expected one of {', '.join(METHODS)}, got {self.method!r}")
        for name in ("doubling_start", "max_doubling_magnus_steps"):
            k = getattr(self, name)
            if not (isinstance(k, int) and not isinstance(k, bool) and k >= 1):
                raise MmctlInputError(f"floquet.{name}", f"must be a positive integer, got {k!r}")
        for name in ("implicit_steps", "max_implicit_steps"):
            k = getattr(self, name)
            if (k is not None or name == "max_implicit_steps") and not (isinstance(k, int) and not isinstance(k, bool) and k >= 1):
                raise MmctlInputError(f"floquet.{name}", f"must be a positive integer{' or None' if name == 'implicit_steps' else ''}, got {k!r}")
        if not (1 <= self.min_periods <= self.max_periods):
            raise MmctlInputError("floquet.min_periods", f"need 1 <= min_periods <= max_periods, got {self.min_periods}, {self.max_periods}")


#: ``FloquetOptions.method`` values.
METHODS = ("auto", "magnus", "implicit")

#: Points per batched Jacobian call of :func:`monodromy_factors` (bounds its memory).
_JACOBIAN_CHUNK = 8192


class StiffVariationalEquation(MmctlInputError):
    """The variational equation needs more Magnus steps than ``FloquetOptions.max_magnus_steps``.

    Attributes
    ----------
    steps : int
        The steps it would need.
    max_jacobian_norm : float
        :math:`\\max\\|A\\|_2` on the probe grid [1/s].
    """

    def __init__(self, field: str, message: str, *, steps: int, max_jacobian_norm: float):
        super().__init__(field, message)
        self.steps = int(steps)
        self.max_jacobian_norm = float(max_jacobian_norm)


def _one_blas_thread():
    """Context limiting BLAS/OpenMP to one thread (the matrices here are n x n with n ~ 10)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency of scikit-style stacks, optional here
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


# ----------------------------------------------------------------------------- Jacobians


def central_difference_jacobian(f, t, x, *, rel_step: float | None = None, order: int = 2, scale=None,
                                difference=None) -> np.ndarray:
    """:math:`Df(x)` by central differences, as ONE batched call of ``f``.

    Parameters
    ----------
    f : callable
        ``f(t, X) -> (..., n)`` for ``X`` of shape ``(..., n)`` (batched).
    t : float or array_like, shape (...)
        Time(s); broadcast against the batch.
    x : array_like, shape (..., n)
    rel_step : float, optional
        Step relative to ``scale``; default :math:`\\epsilon^{1/3}` (order 2) or
        :math:`\\epsilon^{1/5}` (order 4), which balance truncation and rounding.
    order : {2, 4}
        Order of the stencil: :math:`(f_{+1} - f_{-1})/2h` (2n evaluations) or
        :math:`(-f_{+2} + 8f_{+1} - 8f_{-1} + f_{-2})/12h` (4n evaluations).
    scale : array_like, shape (n,), optional
        Typical magnitude of each coordinate (default 1).  NOT ``|x|``: an angle that has
        accumulated several turns is no larger a quantity than one near 0.
    difference : callable, optional
        Applied to :math:`f(x + h e_k) - f(x - h e_k)` before the division (order 2 only), e.g.
        to wrap the difference of angle-valued outputs to :math:`(-\\pi, \\pi]`.

    This is the one finite-difference Jacobian of the package (the zero dynamics, the
    orbit's section gradient and eigenvector readings, the Floquet field all use it).

    Returns
    -------
    ndarray, shape (..., n, n)
        ``J[..., i, j] = d f_i / d x_j``.
    """
    if order not in (2, 4):
        raise MmctlInputError("order", f"expected 2 or 4, got {order!r}")
    if difference is not None and order != 2:
        raise MmctlInputError("difference", "a difference map is supported with order 2 only")
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    eps = np.finfo(float).eps
    step = (eps ** (1.0 / 3.0) if order == 2 else eps ** (1.0 / 5.0)) if rel_step is None else float(rel_step)
    h = step * np.broadcast_to(np.ones(n) if scale is None else np.asarray(scale, dtype=float), x.shape)  # (..., n)
    dx = np.eye(n) * h[..., None, :]
    offsets = (1.0, -1.0) if order == 2 else (1.0, -1.0, 2.0, -2.0)
    # X[..., m * n + k, :] = x + offsets[m] h_k e_k
    X = np.concatenate([x[..., None, :] + c * dx for c in offsets], axis=-2)
    tt = np.broadcast_to(np.asarray(t, dtype=float)[..., None], X.shape[:-1]) if np.ndim(t) else t
    F = np.asarray(f(tt, X), dtype=float)
    Fk = [F[..., m * n:(m + 1) * n, :] for m in range(len(offsets))]
    if order == 2:
        dF = Fk[0] - Fk[1]
        D = (dF if difference is None else difference(dF)) / (2.0 * h[..., :, None])
    else:
        D = (8.0 * (Fk[0] - Fk[1]) - (Fk[2] - Fk[3])) / (12.0 * h[..., :, None])
    return np.swapaxes(D, -1, -2)


# ----------------------------------------------------------------------------- orbit


def integrate_orbit(f, T, x0, *, rtol=1e-12, atol=1e-12, t_eval=None, engine: str = "auto"):
    """Integrate :math:`\\dot x = f(t, x)` over :math:`[0, T]` with DOP853 and dense output.

    Parameters
    ----------
    f : callable
        ``f(t, x)`` called with ONE state of shape (n,) (its fast path).  When ``f`` offers
        ``f.orbit_flow(T, x0, rtol=, atol=)`` returning a solution (e.g.
        :class:`mmctl.analysis.orbits.PhaseField` of a loop with compiled kernels: the compiled
        DOP853 flow :func:`mmctl.engine.flow.orbit_flow`, SciPy's steps to rounding), that is
        taken; else (None, or no such attribute) ``scipy.integrate.solve_ivp(method="DOP853")``.
    T : float
        Period, positive and finite.
    x0 : array_like, shape (n,)
        Finite start.
    rtol, atol : float
    t_eval : array_like, optional
        Passed to ``solve_ivp`` (the SciPy route only).
    engine : {"auto", "compiled", "numpy"}
        ``"numpy"``: the SciPy route whatever ``f`` offers; ``"auto"`` (default): ``f``'s flow when
        it has one, else the SciPy route; ``"compiled"``: ``f``'s flow, and an
        :class:`~mmctl.errors.MmctlInputError` naming ``engine`` when there is none (``f`` without
        ``orbit_flow``, a flow that returns None: the reason from ``f.no_flow_reason`` where ``f``
        has it, as :class:`mmctl.analysis.orbits.PhaseField`; or ``t_eval`` given), as
        :func:`mmctl.simulate.simulate` refuses ``"compiled"`` for a loop without kernels.  Whether
        ``f`` is compiled is decided where it was built (``MMCTL_ENGINE`` included).

    Returns
    -------
    sol : callable
        ``sol(t)`` of shape (n,) for a scalar, (n, k) for k times (``scipy.integrate.OdeSolution``
        or :class:`mmctl.engine.flow.DenseOrbit`).
    nfev : int
        Evaluations of the field.

    Raises
    ------
    MmctlInputError
        ``period`` not positive and finite, ``x0`` not finite, ``engine`` unknown, or ``"compiled"``
        without a compiled flow (``"engine 'compiled' unavailable: <why>"``).
    RuntimeError
        ``"orbit integration failed: ..."``.
    numpy.linalg.LinAlgError
        A singular plant solve (the compiled fields).
    """
    from mmctl.engine.field import ENGINES

    if engine not in ENGINES:
        raise MmctlInputError("engine", f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    T = float(T)
    if not (T > 0 and math.isfinite(T)):
        raise MmctlInputError("period", f"must be positive and finite, got {T!r}")
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim != 1 or not np.all(np.isfinite(x0)):
        raise MmctlInputError("x0", f"the orbit's start must be a finite vector (n,), got shape {x0.shape} "
                              f"with {int(np.sum(~np.isfinite(x0)))} non-finite entries")
    flow = getattr(f, "orbit_flow", None) if (engine != "numpy" and t_eval is None) else None
    if flow is not None:
        sol = flow(T, x0, rtol=rtol, atol=atol)
        if sol is not None:
            return sol, int(sol.nfev)
    if engine == "compiled":
        if t_eval is not None:
            why = "t_eval is served by SciPy's route only (evaluate the flow's dense output at the times instead)"
        elif flow is None:
            why = f"{type(f).__name__} offers no compiled flow (orbit_flow: e.g. mmctl.analysis.orbits.PhaseField)"
        else:
            why = getattr(f, "no_flow_reason", None) or f"{type(f).__name__}.orbit_flow offered no flow"
        raise MmctlInputError("engine", f"engine 'compiled' unavailable: {why}")
    sol = integrate.solve_ivp(f, (0.0, T), x0, method="DOP853", rtol=rtol, atol=atol, dense_output=True, t_eval=t_eval)
    if sol.status != 0:
        raise RuntimeError(f"orbit integration failed: {sol.message}")
    return sol.sol, int(sol.nfev)


# ----------------------------------------------------------------------------- monodromy


@dataclass(frozen=True)
class MonodromyFactors:
    """The monodromy as a product :math:`M = F_{K-1} \\cdots F_1 F_0`.

    Attributes
    ----------
    period : float
    factors : ndarray, shape (K, n, n)
        Transition matrices of consecutive sub-intervals, in time order.
    boundaries : ndarray, shape (K + 1,)
        Sub-interval end points (0 ... T).
    magnus_steps : int
    mean_trace : float
        :math:`\\frac1T\\int_0^T \\operatorname{tr} A\\,dt` by the periodic trapezoid rule on a
        uniform grid disjoint from the Magnus nodes (Liouville check).
    max_jacobian_norm : float
        :math:`\\max_t \\|A(t)\\|_2` over the nodes.
    n_jacobians : int
        Jacobians evaluated (each costs ``2n`` batched field evaluations).
    method : {"magnus", "magnus-doubling", "implicit"}
        The route that computed the factors (``magnus_steps`` is 0 for the implicit one):
        ``"magnus"`` with the step count given or from the norm rule, ``"magnus-doubling"`` with the
        step count from the doubling step rule (``FloquetOptions.doubling_start``: a stiff loop that
        the norm rule refuses), ``"implicit"`` the Radau IIA route.
    implicit_steps : int
        Radau IIA steps per period of the implicit route (0 for Magnus).
    doubling_steps : tuple of int
        The Magnus step counts the doubling step rule computed, in order (empty when it did not
        run); for ``"magnus-doubling"`` the last is ``magnus_steps``; for ``"implicit"`` after the
        rule: the rule did not hold up to the last.
    doubling_spreads : tuple of float
        The doubling spread [1/s] of each consecutive pair of ``doubling_steps`` (reported values
        matched as in the doubling gate; ``inf`` where a product was not finite).
    doubling_within : float
        The spread of all exponents (inside blocks too) of the last pair (NaN without the rule).
    schur : PeriodicSchur or None
        The periodic Schur decomposition of ``factors``, when the doubling step rule computed it
        (:func:`floquet_analysis` reuses it); None otherwise.
    """

    period: float
    factors: np.ndarray
    boundaries: np.ndarray
    magnus_steps: int
    mean_trace: float
    max_jacobian_norm: float
    n_jacobians: int
    method: str = "magnus"
    implicit_steps: int = 0
    doubling_steps: tuple = ()
    doubling_spreads: tuple = ()
    doubling_within: float = float("nan")
    schur: PeriodicSchur | None = field(default=None, repr=False, compare=False)

    @property
    def subintervals(self) -> int:
        """Number of factors."""
        return self.factors.shape[0]

    @property
    def n(self) -> int:
        """State dimension."""
        return self.factors.shape[-1]

    def apply(self, v) -> np.ndarray:
        """:math:`M v` without forming :math:`M` (``v`` shape (n,) or (n, k))."""
        out = np.asarray(v, dtype=float)
        for F in self.factors:
            out = F @ out
        return out

    def matrix(self) -> np.ndarray:
        """The monodromy matrix :math:`M` itself (its small eigenvalues are NOT resolved)."""
        return self.apply(np.eye(self.n))


def _commutator(a, b):
    return a @ b - b @ a


def _magnus6(A1, A2, A3, h):
    """Sixth-order Magnus step from :math:`A` at the three Gauss nodes (batched over steps).

    .. math::
        \\alpha_1 = hA_2,\\ \\alpha_2 = \\tfrac{\\sqrt{15}h}{3}(A_3 - A_1),\\
        \\alpha_3 = \\tfrac{10h}{3}(A_3 - 2A_2 + A_1),\\
        C_1 = [\\alpha_1, \\alpha_2],\\ C_2 = -\\tfrac1{60}[\\alpha_1, 2\\alpha_3 + C_1],\\
        \\Omega = \\alpha_1 + \\tfrac1{12}\\alpha_3 + \\tfrac1{240}[-20\\alpha_1 - \\alpha_3 + C_1, \\alpha_2 + C_2].
    """
    a1 = h * A2
    a2 = (math.sqrt(15.0) * h / 3.0) * (A3 - A1)
    a3 = (10.0 * h / 3.0) * (A3 - 2.0 * A2 + A1)
    C1 = _commutator(a1, a2)
    C2 = -_commutator(a1, 2.0 * a3 + C1) / 60.0
    return a1 + a3 / 12.0 + _commutator(-20.0 * a1 - a3 + C1, a2 + C2) / 240.0


def monodromy_factors(f, T, x0=None, *, orbit=None, jacobian=None, options: FloquetOptions | None = None) -> MonodromyFactors:
    """Integrate the variational equation along the orbit; the monodromy as a product.

    Parameters
    ----------
    f : callable
        Batched vector field ``f(t, X)``; also called with one state (n,) to
        integrate the orbit when ``orbit`` is not given.
    T : float
        Period.
    x0 : array_like, shape (n,)
        Orbit point at t = 0 (ignored when ``orbit`` is given).
    orbit : callable, optional
        ``orbit(t) -> (n, ...)`` dense representation of the orbit (e.g. an
        ``OdeSolution``); saves the integration.
    jacobian : callable, optional
        ``jacobian(t, X) -> (..., n, n)``, batched; default central differences of ``f``.
    options : FloquetOptions, optional

    Returns
    -------
    MonodromyFactors

    Notes
    -----
    All Jacobians (Magnus nodes and the Liouville grid) come from ONE batched call.
    """
    options = options or FloquetOptions()
    T = float(T)
    if not (T > 0 and math.isfinite(T)):
        raise MmctlInputError("period", f"must be positive and finite, got {T!r}")
    if orbit is None:
        orbit, _ = integrate_orbit(f, T, x0, rtol=options.rtol, atol=options.atol)
    if jacobian is None:
        def jacobian(t, X):
            return central_difference_jacobian(f, t, X, rel_step=options.jacobian_step, order=options.jacobian_order)

    def states(ts):
        return np.asarray(orbit(ts), dtype=float).T  # (len(ts), n)

    n_jac = 0
    if options.method == "implicit":
        return _implicit_factors(jacobian, states, T, options)
    if options.magnus_steps is None:
        probe_t = np.linspace(0.0, T, 33)[:-1]
        A_probe = jacobian(probe_t, states(probe_t))
        n_jac += len(probe_t)
        rho = float(np.max(np.linalg.norm(A_probe, ord=2, axis=(-2, -1))))
        N = max(256, int(math.ceil(T * rho / options.step_norm)))
        if N > options.max_magnus_steps and options.method == "auto":
            # where "magnus" refuses: the doubling step rule, then the implicit route
            return _doubling_or_implicit(jacobian, states, T, options, (probe_t, A_probe))
        if N > options.max_magnus_steps:
            i, j = np.unravel_index(int(np.argmax(np.max(np.abs(A_probe), axis=0))), A_probe.shape[-2:])
            raise StiffVariationalEquation(
                "floquet.max_magnus_steps",
                f"the variational equation is too stiff for the Magnus product: max ||A|| = {rho:.3g} 1/s along the orbit "
                f"(largest entry dx{i}'/dx{j}) needs {N:,} steps per period of {T:.6g} s, more than {options.max_magnus_steps:,}",
                steps=N, max_jacobian_norm=rho)
    else:
        N = options.magnus_steps
    fac = _magnus_factors(jacobian, states, T, N, options)
    return replace(fac, n_jacobians=fac.n_jacobians + n_jac)


def _magnus_factors(jacobian, states, T, N, options) -> MonodromyFactors:
    """The monodromy factors by ``N`` equal sixth-order Magnus steps (:func:`_magnus6`), grouped.

    ``jacobian(t, X)`` batched, ``states(ts) -> (len(ts), n)`` the orbit; returns
    :class:`MonodromyFactors` (``n_jacobians`` counts the Jacobians evaluated here).  Consecutive
    steps are multiplied into one factor while :math:`g \\max_k\\|\\Omega_k\\|_2 \\le` ``group_range``.  (The
    doubling step rule keeps this grouping although a non-normal stiff :math:`A` makes it one step per
    factor: grouping by :math:`h\\max\\varrho(A)` as the implicit route does was measured on the
    rate-limited orbit to leave the Schur couplings at 1e-12 instead of 1e-13, where the periodic QR
    iteration's stop test does not settle and runs ``max_periods`` passes.)
    """
    n_jac = 0
    h = T / N
    t_left = h * np.arange(N)
    t_nodes = (t_left[:, None] + h * _GL3[None, :]).reshape(-1)
    # Liouville grid: uniform, offset so that it never meets a Gauss node; the periodic
    # trapezoid rule converges spectrally, a quarter of the steps is plenty
    M_grid = max(64, N // 4)
    t_trace = (np.arange(M_grid) + 1.0 / 7.0) * (T / M_grid)  # offset 1/7 of a grid step
    t_all = np.concatenate([t_nodes, t_trace])
    # in chunks: the central differences of one chunk hold 2 n perturbed states per point
    A_all = np.concatenate([jacobian(t_all[i:i + _JACOBIAN_CHUNK], states(t_all[i:i + _JACOBIAN_CHUNK]))
                            for i in range(0, len(t_all), _JACOBIAN_CHUNK)])
    n_jac += len(t_all)
    if not np.all(np.isfinite(A_all)):
        raise RuntimeError("the Jacobian of the vector field is not finite along the orbit")
    A_nodes = A_all[: 3 * N].reshape(N, 3, *A_all.shape[-2:])
    A_trace = A_all[3 * N:]
    mean_trace = float(np.mean(np.trace(A_trace, axis1=-2, axis2=-1)))
    max_norm = float(np.max(np.linalg.norm(A_nodes.reshape(-1, *A_all.shape[-2:]), ord=2, axis=(-2, -1))))
    Omega = _magnus6(A_nodes[:, 0], A_nodes[:, 1], A_nodes[:, 2], h)
    with _one_blas_thread():
        # small matrices: a threaded BLAS only adds overhead (150x slower on a loaded 2-core machine)
        E = linalg.expm(Omega)  # (N, n, n)
    # group consecutive steps while the growth range of the group stays modest
    per_step = max(float(np.max(np.linalg.norm(Omega, ord=2, axis=(-2, -1)))), 1e-300)
    g = max(1, int(options.group_range // per_step))
    factors, bounds = [], [0.0]
    for start in range(0, N, g):
        stop = min(N, start + g)
        F = E[start]
        for k in range(start + 1, stop):
            F = E[k] @ F
        factors.append(F)
        bounds.append(stop * h)
    bounds[-1] = T
    return MonodromyFactors(
        period=T,
        factors=np.array(factors),
        boundaries=np.array(bounds),
        magnus_steps=N,
        mean_trace=mean_trace,
        max_jacobian_norm=max_norm,
        n_jacobians=n_jac,
    )


def _doubling_or_implicit(jacobian, states, T, options, probe) -> MonodromyFactors:
    """``method="auto"`` where the norm step rule refuses Magnus: the doubling step rule, else the implicit route.

    The Magnus product (:func:`_magnus_factors`) at :math:`N_0 =` ``doubling_start`` steps and
    :math:`2N_0, 4N_0, \\dots`; after each doubling the exponents of the pair are compared as the
    doubling gate compares them (:func:`_pair_spread`: the reported values, single modes and block
    means, matched one to one).  The first pair :math:`(N, 2N)` whose spread is at most
    ``doubling_gate`` gives the result: the :math:`2N` product, its periodic Schur decomposition
    (kept in :attr:`MonodromyFactors.schur`) and that pair as its doubling gate (nothing is computed
    again in :func:`_gates`).  Its accuracy claim is the gate's: for a method of order 6 the
    :math:`2N` product's own error is about the spread / 63 once in the asymptotic range; the gate
    reports the spread itself.  The counts are bounded by
    :math:`\\min(` ``max_doubling_magnus_steps``, ``max_magnus_steps`` :math:`)` (the memory bound of the
    Jacobians held at once); when no pair holds up to it, :func:`_implicit_factors` (as before the
    rule), its result recording the counts and spreads tried.

    Why it helps: the norm rule asks :math:`h\\|A\\|_2 \\le` ``step_norm`` (the Magnus series' convergence
    bound), which a non-normal stiff :math:`A` (an actuator lag, :math:`\\|A\\| \\gg \\varrho(A)`) violates by
    orders of magnitude at any practical :math:`N`, yet the Magnus step's error is
    :math:`O(h^7)` in the commutators of :math:`A` at different times, which stay small where
    :math:`A(t)` varies slowly along the orbit; the doubling measures that error instead of bounding it.
    """
    cap = min(options.max_doubling_magnus_steps, options.max_magnus_steps)
    N = options.doubling_start
    tried, spreads, n_jac = [], [], len(probe[0])
    prev = None  # (factors, schur, exponents) at the last count
    while N <= cap and (prev is not None or 2 * N <= cap):  # a first count only when its double fits too
        fac = _magnus_factors(jacobian, states, T, N, options)
        n_jac += fac.n_jacobians
        tried.append(N)
        if np.all(np.isfinite(fac.factors)):
            schur = periodic_schur(fac.factors, options=options)
            e = schur.log_multipliers / T
            if not np.all(np.isfinite(e)):
                schur = None
        else:
            schur = None
        if prev is not None:
            if schur is None or prev[1] is None:
                spread = within = math.inf
            else:
                spread, within = _pair_spread(prev[2], prev[1].blocks, e, schur.blocks, T)
            spreads.append(spread)
            if spread <= options.doubling_gate:
                return replace(fac, method="magnus-doubling", n_jacobians=n_jac, doubling_steps=tuple(tried),
                               doubling_spreads=tuple(spreads), doubling_within=float(within), schur=schur)
        prev = (fac, schur, None if schur is None else e)
        N *= 2
    try:
        imp = _implicit_factors(jacobian, states, T, options, probe=probe)
    except StiffVariationalEquation as exc:
        if len(tried) > 1:
            exc = StiffVariationalEquation(
                exc.field, f"{exc.message}; the Magnus doubling step rule did not hold either ({tried[0]:,} -> {tried[-1]:,} "
                           f"steps, last spread {spreads[-1]:.2e} 1/s > floquet.doubling_gate = {options.doubling_gate:.0e})",
                steps=exc.steps, max_jacobian_norm=exc.max_jacobian_norm)
        raise exc from None
    return replace(imp, n_jacobians=imp.n_jacobians + n_jac - len(probe[0]), doubling_steps=tuple(tried),
                   doubling_spreads=tuple(spreads))


#: Implicit route: Radau steps per interpolation panel of A(t), and Chebyshev nodes per panel.
_STEPS_PER_PANEL = 64
_PANEL_NODES = 12
#: Entries of the stage matrices held at once by the implicit route (8e6 doubles: 64 MB).
_STAGE_CHUNK_ENTRIES = 8_000_000


def _chebyshev_nodes(m: int):
    """Chebyshev points of the first kind on [0, 1] and barycentric weights (Berrut & Trefethen, SIAM Rev.
    46 (2004) 501-517, Eq. (5.3)): :math:`s_j = (1 - \\cos\\theta_j)/2`, :math:`\\theta_j = (2j + 1)\\pi / 2m`,
    :math:`w_j = (-1)^j \\sin\\theta_j` (the reflection to increasing :math:`s` flips every weight's sign
    alike, which the barycentric quotient does not see)."""
    theta = (2.0 * np.arange(m) + 1.0) * math.pi / (2.0 * m)
    return 0.5 * (1.0 - np.cos(theta)), (-1.0) ** np.arange(m) * np.sin(theta)


def _panel_values(A_panel, s_nodes, w, u):
    """The panels' interpolating polynomials at ``u`` (time in panel lengths), second barycentric form
    (Berrut & Trefethen Eq. (4.2)): :math:`p(s) = \\sum_j \\frac{w_j}{s - s_j} A_j / \\sum_j \\frac{w_j}{s - s_j}`.

    ``A_panel`` (P, m, n, n), ``u`` (k,) -> (k, n, n)."""
    P = A_panel.shape[0]
    p = np.clip(np.floor(u).astype(int), 0, P - 1)
    d = (u - p)[:, None] - s_nodes[None, :]
    d[d == 0.0] = 1e-300  # on a node: its weight dominates (the quotient returns that value)
    c = w[None, :] / d
    c /= np.sum(c, axis=1, keepdims=True)
    return np.einsum("kj,kjab->kab", c, A_panel[p])


#: Radau IIA, three stages, order 5 (Hairer & Wanner, *Solving ODEs II*, Table IV.5.6): nodes c, matrix a;
#: stiffly accurate (b = the last row of a), L-stable.
_S6 = math.sqrt(6.0)
_RADAU_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
_RADAU_A = np.array([
    [(88.0 - 7.0 * _S6) / 360.0, (296.0 - 169.0 * _S6) / 1800.0, (-2.0 + 3.0 * _S6) / 225.0],
    [(296.0 + 169.0 * _S6) / 1800.0, (88.0 + 7.0 * _S6) / 360.0, (-2.0 - 3.0 * _S6) / 225.0],
    [(16.0 - _S6) / 36.0, (16.0 + _S6) / 36.0, 1.0 / 9.0],
])


def _radau_steps(A_nodes, h):
    """Transition matrices of Radau IIA steps of :math:`\\dot\\Phi = A(t)\\Phi` (batched over steps).

    For a LINEAR equation the stage equations :math:`Y_i = \\Phi_k + h\\sum_j a_{ij} A(t_k + c_j h) Y_j`
    are linear in :math:`\\Phi_k`, so the step is :math:`\\Phi_{k+1} = Y_3 = S_k \\Phi_k` with
    :math:`S_k = E_3^T (I_{3n} - h\\,[a_{ij} A_j]_{ij})^{-1} (\\mathbb 1_3 \\otimes I_n)` (stiffly accurate:
    :math:`\\Phi_{k+1}` is the last stage), one linear solve per step, no Newton iteration.

    Parameters
    ----------
    A_nodes : ndarray, shape (N, 3, n, n)
        :math:`A` at the nodes :math:`t_k + c_j h`.
    h : float

    Returns
    -------
    ndarray, shape (N, n, n)
    """
    N, _, n, _ = A_nodes.shape
    M = np.zeros((N, 3 * n, 3 * n))
    for i in range(3):
        for j in range(3):
            M[:, i * n:(i + 1) * n, j * n:(j + 1) * n] = -h * _RADAU_A[i, j] * A_nodes[:, j]
    M[:, np.arange(3 * n), np.arange(3 * n)] += 1.0
    rhs = np.broadcast_to(np.tile(np.eye(n), (3, 1)), (N, 3 * n, n))
    return np.linalg.solve(M, rhs)[:, 2 * n:, :]


def _implicit_factors(jacobian, states, T, options, probe=None) -> MonodromyFactors:
    """The monodromy factors of a stiff variational equation by the implicit (Radau IIA) route.

    :math:`N` equal steps of the three-stage Radau IIA collocation method (order 5, L-stable:
    a fast decaying mode is damped for any :math:`h`, never amplified) applied to
    :math:`\\dot\\Phi = A(t)\\Phi`; each step's transition matrix :math:`S_k` (:func:`_radau_steps`)
    comes from one linear solve, all steps batched.  :math:`A` (stiff, but varying on the orbit's
    time scale) is evaluated at 12 Chebyshev nodes on each of :math:`P = \\max(64, \\lceil N/64\\rceil)`
    panels in batched Jacobian calls and read at the :math:`3N` collocation nodes from the panels'
    interpolating polynomials (:func:`_panel_values`); doubling :math:`N` doubles :math:`P`, and the
    Liouville grid's Jacobians are evaluated directly, so both gates also check the interpolation.  :math:`N = \\lceil T \\max_t \\varrho(A(t)) /`
    ``implicit_step_radius`` :math:`\\rceil` (at least 256) with :math:`\\varrho` the spectral radius on
    a probe grid: a stiff loop whose :math:`\\|A\\|` is large through non-normal coupling (an actuator
    lag's :math:`K \\partial c/\\partial x` rows) needs steps on the scale of its eigenvalues only,
    where the Magnus series needs :math:`h\\|A\\|` small.  Consecutive steps are multiplied into
    one factor while :math:`g\\,h\\max\\varrho \\le` ``group_range`` (the factor's growth range).

    Why not ``scipy.integrate.solve_ivp(method="Radau")`` on :math:`\\operatorname{vec}\\Phi` per
    factor: it resolves the initial layer of every factor anew (restarted at :math:`I`) with
    per-step Python overhead; measured on a 3x3 test system with a -1e4 1/s block, 847 steps
    and 0.9 s for one factor of 0.1 s at rtol 1e-10 (``benchmarks/floquet_stiff.py`` measures the
    route here).
    """
    n_jac = 0
    if probe is None:
        probe_t = np.linspace(0.0, T, 65)[:-1]
        probe = (probe_t, jacobian(probe_t, states(probe_t)))
        n_jac += len(probe_t)
    A_probe = probe[1]
    n = A_probe.shape[-1]
    spectral = float(np.max(np.abs(np.linalg.eigvals(A_probe))))
    N = options.implicit_steps
    if N is None:
        N = max(256, int(math.ceil(T * spectral / options.implicit_step_radius)))
        if N > options.max_implicit_steps:
            raise StiffVariationalEquation(
                "floquet.max_implicit_steps",
                f"the variational equation is too stiff even for the implicit route: max spectral radius of A = "
                f"{spectral:.3g} 1/s needs {N:,} steps per period of {T:.6g} s, more than {options.max_implicit_steps:,}",
                steps=N, max_jacobian_norm=float(np.max(np.linalg.norm(A_probe, ord=2, axis=(-2, -1)))))
    h = T / N
    g = max(1, int(options.group_range // max(h * spectral, 1e-300)))
    # A(t) on panels: Chebyshev nodes, one batched Jacobian call (chunked); the Radau nodes read the
    # interpolating polynomial (A varies on the orbit's time scale, not on the stiff one)
    P = max(64, int(math.ceil(N / _STEPS_PER_PANEL)))
    L = T / P
    s_cheb, w_cheb = _chebyshev_nodes(_PANEL_NODES)
    t_panel = ((np.arange(P)[:, None] + s_cheb[None, :]) * L).reshape(-1)
    A_panel = np.concatenate([jacobian(t_panel[i:i + _JACOBIAN_CHUNK], states(t_panel[i:i + _JACOBIAN_CHUNK]))
                              for i in range(0, len(t_panel), _JACOBIAN_CHUNK)])
    n_jac += len(t_panel)
    if not np.all(np.isfinite(A_panel)):
        raise RuntimeError("the Jacobian of the vector field is not finite along the orbit")
    max_norm = max(float(np.max(np.linalg.norm(A_probe, ord=2, axis=(-2, -1)))),
                   float(np.max(np.linalg.norm(A_panel, ord=2, axis=(-2, -1)))))
    A_panel = A_panel.reshape(P, _PANEL_NODES, n, n)
    # chunks of whole groups (bounded memory: the stage matrices of one chunk)
    chunk = max(g, (max(1, _STAGE_CHUNK_ENTRIES // (9 * n * n)) // g) * g)
    factors, bounds = [], [0.0]
    with _one_blas_thread():
        for c0 in range(0, N, chunk):
            c1 = min(N, c0 + chunk)
            t_nodes = ((np.arange(c0, c1)[:, None] + _RADAU_C[None, :]) * h).reshape(-1)
            A_nodes = _panel_values(A_panel, s_cheb, w_cheb, t_nodes / L)
            S = _radau_steps(A_nodes.reshape(c1 - c0, 3, n, n), h)
            for start in range(0, c1 - c0, g):
                stop = min(c1 - c0, start + g)
                F = S[start]
                for k in range(start + 1, stop):
                    F = S[k] @ F
                factors.append(F)
                bounds.append((c0 + stop) * h)
    bounds[-1] = T
    # Liouville grid: uniform, direct Jacobians (never on a panel node: offset 1/7 of its step): it also
    # checks the interpolation
    M_grid = max(256, 2 * P)
    t_trace = (np.arange(M_grid) + 1.0 / 7.0) * (T / M_grid)
    A_trace = np.concatenate([jacobian(t_trace[i:i + _JACOBIAN_CHUNK], states(t_trace[i:i + _JACOBIAN_CHUNK]))
                              for i in range(0, M_grid, _JACOBIAN_CHUNK)])
    n_jac += M_grid
    mean_trace = float(np.mean(np.trace(A_trace, axis1=-2, axis2=-1)))
    return MonodromyFactors(period=T, factors=np.array(factors), boundaries=np.array(bounds), magnus_steps=0,
                            mean_trace=mean_trace, max_jacobian_norm=max_norm, n_jacobians=n_jac, method="implicit",
                            implicit_steps=int(N))


def monodromy_matrix(f, T, x0, **kwargs) -> np.ndarray:
    """The monodromy matrix :math:`M = \\Phi(T)` of the orbit through ``x0`` (see :func:`monodromy_factors`).

    Its eigenvalues below about ``1e-16 * ||M||`` are rounding noise; use
    :func:`floquet_analysis` for the exponents.
    """
    return monodromy_factors(f, T, x0, **kwargs).matrix()


# ----------------------------------------------------------------------------- periodic Schur


@dataclass(frozen=True)
class PeriodicSchur:
    """Periodic real Schur form of a product :math:`M = F_{K-1}\\cdots F_0`.

    :math:`F_k Q_k = Q_{k+1} R_k` with :math:`R_k` upper triangular and
    :math:`Q_K = Q_0 C`, :math:`C` block diagonal and orthogonal, so that
    :math:`Q_0^T M Q_0 = C\\, R_{K-1}\\cdots R_0` is block upper triangular.

    Attributes
    ----------
    Q0 : ndarray, shape (n, n)
        Schur vectors at t = 0.
    R : ndarray, shape (K, n, n)
        Triangular factors of the last pass.
    C : ndarray, shape (n, n)
        :math:`Q_0^T Q_K` of the last pass.
    blocks : tuple of (start, stop)
        Diagonal blocks that did not separate.
    log_multipliers : ndarray of complex, shape (n,)
        :math:`\\log\\mu_i` (real part :math:`\\log|\\mu_i|`), in Schur order.
    passes : int
        Passes of the periodic QR iteration.
    coupling : ndarray, shape (n - 1,)
        :math:`\\|C_{i+1:, :i+1}\\|` after the last pass (small: separated).
    """

    Q0: np.ndarray
    R: np.ndarray
    C: np.ndarray
    blocks: tuple
    log_multipliers: np.ndarray
    passes: int
    coupling: np.ndarray

    def block_matrix(self, start, stop):
        """``(B, log_scale)``: the diagonal block of :math:`Q_0^T M Q_0` is :math:`e^{\\text{log\\_scale}} B`."""
        P = np.eye(stop - start)
        log_scale = 0.0
        for Rk in self.R:
            P = Rk[start:stop, start:stop] @ P
            nrm = np.linalg.norm(P)
            P = P / nrm
            log_scale += math.log(nrm)
        return self.C[start:stop, start:stop] @ P, log_scale

    def triangular(self) -> np.ndarray:
        """:math:`Q_0^T M Q_0` formed in floating point (tiny trailing entries may underflow)."""
        P = np.eye(self.R.shape[-1])
        for Rk in self.R:
            P = Rk @ P
        return self.C @ P


#: Passes over which a coupling below ``block_tol`` must halve, or count as settled at its rounding floor
#: (:func:`periodic_schur`: a steady decay of at most 1.5 % a pass is still followed).
_FLOOR_WINDOW = 50


def _qr_pass(factors, Q, engine: str = "auto"):
    """One pass of the periodic QR iteration (Bojanczyk, Golub, Van Dooren 1992): :math:`F_k Q_k = Q_{k+1} R_k`.

    The compiled pass (:func:`mmctl.engine.periodic_qr.periodic_qr_pass`, all factors in one call) when
    the engine is enabled (:func:`mmctl.engine.field.engine_enabled`: ``MMCTL_ENGINE``, or numba's
    cache warm), else :func:`_qr_pass_numpy`; the two agree to rounding (the same Householder QR and
    sign normalisation).  A non-finite product (the compiled QR refuses it) takes the numpy loop.

    Parameters
    ----------
    factors : ndarray, shape (K, n, n)
    Q : ndarray, shape (n, n)
        Orthogonal start :math:`Q_0`.
    engine : {"auto", "compiled", "numpy"}

    Returns
    -------
    Q : ndarray, shape (n, n)
        :math:`Q_K`.
    Rs : ndarray, shape (K, n, n)
        Upper triangular, non-negative diagonals.
    """
    if factors.shape[0] >= 1 and factors.shape[-1] >= 1 and _compiled_qr_enabled(engine):
        from mmctl.engine.periodic_qr import periodic_qr_pass

        try:
            return periodic_qr_pass(factors, Q)
        except np.linalg.LinAlgError:  # non-finite entries: numpy's QR returns its NaNs, as before
            pass
    return _qr_pass_numpy(factors, Q)


def _compiled_qr_enabled(engine: str) -> bool:
    """Whether :func:`_qr_pass` takes the compiled pass (False without numba)."""
    try:
        from mmctl.engine.field import engine_enabled
    except ImportError:
        return False
    return engine_enabled(engine)


def _qr_pass_numpy(factors, Q):
    """:func:`_qr_pass` by ``numpy.linalg.qr`` one factor at a time (the fallback and the benchmark's baseline).

    Parameters
    ----------
    factors : ndarray, shape (K, n, n)
    Q : ndarray, shape (n, n)

    Returns
    -------
    Q : ndarray, shape (n, n)
    Rs : ndarray, shape (K, n, n)
    """
    Rs = []
    for F in factors:
        Qn, R = np.linalg.qr(F @ Q)
        s = np.where(np.diag(R) < 0.0, -1.0, 1.0)
        Q = Qn * s[None, :]
        Rs.append(R * s[:, None])
    return Q, np.array(Rs)


def _couplings(C):
    n = C.shape[0]
    return np.array([np.linalg.norm(C[i + 1:, : i + 1]) for i in range(n - 1)])


def periodic_schur(factors, *, options: FloquetOptions | None = None, Q0=None, engine: str = "auto") -> PeriodicSchur:
    """Periodic Schur decomposition of :math:`M = F_{K-1}\\cdots F_0` by periodic QR iteration.

    Each pass runs the QR accumulation once round the period
    (:math:`F_k Q_k = Q_{k+1} R_k`) and restarts from :math:`Q_K`; the Schur subspaces
    converge at the rates :math:`|\\mu_{i+1}/\\mu_i|` per pass.  Groups of modes whose
    coupling stops decaying geometrically (equal moduli: repeated or defective poles,
    complex pairs) are kept as blocks, and their multipliers computed from the block's
    small matrix :math:`C_{bb} \\prod_k (R_k)_{bb}` with the scale kept as a logarithm.
    The iteration stops when every coupling is below ``1e-4 * block_tol``, or above
    ``block_tol`` and not halving in 10 passes (a block), or below ``block_tol`` and not
    halving in ``_FLOOR_WINDOW`` passes (separated, at its rounding floor: in a Padé-delay
    loop with four identical channels couplings stall near 1e-11 and, without this rule,
    the iteration ran its ``max_periods``).

    Parameters
    ----------
    factors : array_like, shape (K, n, n)
    options : FloquetOptions, optional
    Q0 : array_like, shape (n, n), optional
        Starting basis (default: a fixed pseudo-random orthogonal matrix, so that no
        starting vector is orthogonal to a left eigenvector, as coordinate vectors can be;
        then the modes come out in decreasing modulus).
    engine : {"auto", "compiled", "numpy"}
        The route of the QR passes (:func:`_qr_pass`), decided once: ``"compiled"`` the compiled pass
        (:mod:`mmctl.engine.periodic_qr`), ``"numpy"`` the numpy loop, ``"auto"`` (default, or the
        environment's ``MMCTL_ENGINE``) compiled when numba's cache holds the kernels
        (:func:`mmctl.engine.field.engine_enabled`).  Both routes give the same result to rounding.

    Returns
    -------
    PeriodicSchur

    Raises
    ------
    MmctlInputError
        ``engine`` (or ``MMCTL_ENGINE``) unknown.
    """
    options = options or FloquetOptions()
    route = "compiled" if _compiled_qr_enabled(engine) else "numpy"
    with _one_blas_thread():
        return _periodic_schur(factors, options, Q0, route)


def _periodic_schur(factors, options, Q0, engine: str = "auto") -> PeriodicSchur:
    factors = np.ascontiguousarray(factors, dtype=float)
    n = factors.shape[-1]
    start = np.random.default_rng(20240611).normal(size=(n, n)) if Q0 is None else np.asarray(Q0, dtype=float)
    Q = np.linalg.qr(start)[0]
    history = []
    passes = 0
    while True:
        Q_start = Q
        Q, Rs = _qr_pass(factors, Q, engine)
        passes += 1
        C = Q_start.T @ Q
        cpl = _couplings(C) if n > 1 else np.zeros(0)
        history.append(cpl)
        if passes >= options.min_periods and n > 1:
            old = history[-11] if len(history) > 10 else history[0]
            settled = (cpl < options.block_tol * 1e-4) | ((cpl > options.block_tol) & (cpl > 0.5 * old))
            if len(history) >= _FLOOR_WINDOW:
                # a coupling below the cut that has stopped decaying sits at its rounding floor (e.g. 1e-11 in a
                # 41-state Padé loop whose factors span e^{-500 h}..1): separated, and no pass will lower it
                recent = np.min(history[-10:], axis=0)
                earlier = np.min(history[-_FLOOR_WINDOW:-_FLOOR_WINDOW + 10], axis=0)
                settled |= (cpl < options.block_tol) & (recent > 0.5 * earlier)
            settled = np.all(settled)
            if settled:
                break
        if n <= 1 and passes >= 1:
            break
        if passes >= options.max_periods:
            break
    # blocks: cut where the coupling is small
    cuts = [0] + [i + 1 for i in range(n - 1) if cpl[i] < options.block_tol] + [n]
    blocks = tuple((a, b) for a, b in zip(cuts[:-1], cuts[1:]))
    log_mu = np.zeros(n, dtype=complex)
    schur = PeriodicSchur(Q0=Q_start, R=Rs, C=C, blocks=blocks, log_multipliers=log_mu, passes=passes, coupling=cpl)
    for a, b in blocks:
        if b - a == 1:
            d = Rs[:, a, a]
            sign = C[a, a] * np.prod(np.sign(d))
            log_mu[a] = np.sum(np.log(np.abs(d))) + (1j * math.pi if sign < 0 else 0.0)
        else:
            B, log_scale = schur.block_matrix(a, b)
            ev = np.linalg.eigvals(B)
            vals = np.log(ev.astype(complex)) + log_scale
            order = np.lexsort((-vals.imag, -vals.real))
            log_mu[a:b] = vals[order]
    return schur


# ----------------------------------------------------------------------------- Floquet


@dataclass(frozen=True)
class FloquetGates:
    """Accuracy gates of one Floquet result (printed with it and written in the CSVs).

    Attributes
    ----------
    trivial_distance : float
        :math:`|\\mu_{triv} - 1|` of the phase multiplier (NaN at an equilibrium).
    liouville_relative : float
        :math:`|\\sum_i \\operatorname{Re}\\rho_i - \\frac1T\\int_0^T \\operatorname{tr}A\\,dt|`
        relative to :math:`\\max(1, |\\frac1T\\int \\operatorname{tr}A|)`.
    doubling_spread : float
        Largest change [1/s] of a reported exponent when the Magnus steps (sub-intervals of
        the monodromy product) are doubled: each single mode's exponent, and the block mean
        of each block of modes that did not separate (repeated or defective poles; its
        individual exponents are ill conditioned, see ``doubling_spread_within_blocks``).
        NaN when not checked.
    doubling_spread_within_blocks : float
        The same for the individual exponents inside blocks (informational: a defective
        block's exponents split by :math:`\\sqrt{\\text{error}}`).
    magnus_steps : tuple of int
        Magnus steps of the computations compared (one entry: not doubled; zeros for the implicit route).
    tolerances : dict
        ``trivial``, ``liouville``, ``doubling``.
    method : {"magnus", "magnus-doubling", "implicit"}
        The monodromy route (:attr:`MonodromyFactors.method`).  For ``"implicit"`` the doubling
        compares the result with one computed with twice the Radau IIA steps (a fixed-step method:
        the step is its only accuracy parameter; the error of order 5 drops 32-fold):
        ``implicit_steps`` holds both.  For ``"magnus-doubling"`` (the doubling step rule of a loop
        the norm rule refuses, ``FloquetOptions.doubling_start``) the gate is the rule's last pair
        :math:`(N/2, N)`, the result being the :math:`N`-step product (``magnus_steps[-1]``):
        reported also with ``check_doubling=False`` (it is how :math:`N` was chosen).
    implicit_steps : tuple of int
        Radau IIA steps of the computations compared (zeros for Magnus).
    rule_steps : tuple of int
        The Magnus step counts of the doubling step rule (empty when it did not run; with
        ``method="implicit"``: the rule ran up to its cap without holding).
    rule_spreads : tuple of float
        The spread [1/s] of each consecutive pair of ``rule_steps``.
    """

    trivial_distance: float
    liouville_relative: float
    doubling_spread: float
    doubling_spread_within_blocks: float
    magnus_steps: tuple
    tolerances: dict
    method: str = "magnus"
    implicit_steps: tuple = ()
    rule_steps: tuple = ()
    rule_spreads: tuple = ()

    @property
    def doubled(self) -> bool:
        """True when the doubling check ran."""
        return len(self.magnus_steps) > 1

    @property
    def steps(self) -> tuple:
        """The steps of the route used (Magnus or Radau IIA) in the computations compared."""
        return self.implicit_steps if self.method == "implicit" else self.magnus_steps

    @property
    def failed(self) -> tuple:
        """Names of the gates that do not hold (a NaN that should be a number fails)."""
        out = []
        tol = self.tolerances
        if not math.isnan(self.trivial_distance) and not self.trivial_distance <= tol["trivial"]:
            out.append("trivial")
        if not self.liouville_relative <= tol["liouville"]:
            out.append("liouville")
        if self.doubled and not self.doubling_spread <= tol["doubling"]:
            out.append("doubling")
        return tuple(out)

    @property
    def hold(self) -> bool:
        """True when every gate holds."""
        return not self.failed

    def as_dict(self) -> dict:
        """Flat columns for the CSVs (``gate_*``)."""
        return {
            "gate_trivial_distance": self.trivial_distance,
            "gate_liouville_relative": self.liouville_relative,
            "gate_doubling_spread": self.doubling_spread,
            "gate_doubling_spread_within_blocks": self.doubling_spread_within_blocks,
            "gates_hold": self.hold,
            "gates_failed": "+".join(self.failed),
            "floquet_method": self.method,
        }

    def _doubling_words(self) -> str:
        if self.method == "implicit":
            tried = (f"; the Magnus doubling step rule did not hold {self.rule_steps[0]} -> {self.rule_steps[-1]} steps, "
                     f"last spread {self.rule_spreads[-1]:.2e}" if len(self.rule_steps) > 1 else "")
            return f"doubling {self.implicit_steps[0]} -> {self.implicit_steps[-1]} Radau IIA steps (implicit route{tried})"
        if self.method == "magnus-doubling":
            return (f"doubling {self.magnus_steps[0]} -> {self.magnus_steps[-1]} Magnus steps (the doubling step rule from "
                    f"{self.rule_steps[0]}: the loop is too stiff for the norm rule; result at {self.magnus_steps[-1]})")
        return f"doubling {self.magnus_steps[0]} -> {self.magnus_steps[-1]} Magnus steps"

    def line(self) -> str:
        """One printable line."""
        d = f"{self.doubling_spread:.2e}" if self.doubled else "not checked"
        return (f"gates      |mu_trivial - 1| = {self.trivial_distance:.2e} (tol {self.tolerances['trivial']:.0e}), "
                f"Liouville relative {self.liouville_relative:.2e} (tol {self.tolerances['liouville']:.0e}), "
                f"{self._doubling_words()}: spread {d} "
                f"(tol {self.tolerances['doubling']:.0e}; within blocks {self.doubling_spread_within_blocks:.2e}): "
                + ("hold" if self.hold else "FAILED: " + ", ".join(self.failed)))


@dataclass(frozen=True)
class FloquetResult:
    """Floquet multipliers, exponents and self-checks of one periodic orbit.

    Attributes
    ----------
    period : float
    x0 : ndarray, shape (n,)
        The orbit point the monodromy refers to.
    exponents : ndarray of complex, shape (n,)
        :math:`\\rho_i = \\log\\mu_i / T`; the imaginary part is defined modulo
        :math:`2\\pi/T` (principal value).  Schur order (decreasing real part, up to blocks).
    log_multipliers : ndarray of complex, shape (n,)
        :math:`\\log\\mu_i` (no underflow).
    multipliers_abs : ndarray, shape (n,)
        :math:`|\\mu_i|` (may underflow to 0 for very stable modes; see ``log_multipliers``).
    block : ndarray of int, shape (n,)
        Index of each mode's Schur block; ``blocks`` lists them as (start, stop).
    block_mean : ndarray, shape (n,)
        Mean real exponent of each mode's block (well conditioned for defective blocks).
    blocks : tuple of (start, stop)
    eigenvectors : ndarray of complex, shape (n, n)
        Column i: eigenvector of :math:`M` for mode i at ``x0`` (NaN where the
        multiplier is below the floating-point range).
    trivial_index : int or None
        The mode nearest to exponent 0 (the phase direction :math:`f(x_0)`).
    trivial_residual : float
        :math:`\\|M f(x_0) - f(x_0)\\| / \\|f(x_0)\\|` (NaN at an equilibrium).
    liouville_sum : float
        :math:`\\sum_i \\operatorname{Re}\\rho_i`.
    mean_trace : float
        :math:`\\frac1T\\int_0^T \\operatorname{tr}A\\,dt`.
    liouville_residual : float
        ``liouville_sum - mean_trace``.
    schur : PeriodicSchur
    factors : MonodromyFactors
    options : FloquetOptions
    wall_time : float
    """

    period: float
    x0: np.ndarray
    exponents: np.ndarray
    log_multipliers: np.ndarray
    multipliers_abs: np.ndarray
    block: np.ndarray
    block_mean: np.ndarray
    blocks: tuple
    eigenvectors: np.ndarray
    trivial_index: int | None
    trivial_residual: float
    liouville_sum: float
    mean_trace: float
    liouville_residual: float
    schur: PeriodicSchur = field(repr=False)
    factors: MonodromyFactors = field(repr=False)
    options: FloquetOptions = field(repr=False, default_factory=FloquetOptions)
    wall_time: float = 0.0
    gates: FloquetGates | None = None

    @property
    def n(self) -> int:
        """Dimension."""
        return self.exponents.size

    @property
    def transverse(self) -> np.ndarray:
        """Indices of the nontrivial modes (the trivial one removed)."""
        return np.array([i for i in range(self.n) if i != self.trivial_index], dtype=int)

    @property
    def transverse_exponents(self) -> np.ndarray:
        """Exponents of the transverse linearization (phase direction removed)."""
        return self.exponents[self.transverse]

    @property
    def trivial_exponent(self) -> complex:
        """The exponent of the phase direction (should be 0)."""
        return complex(self.exponents[self.trivial_index]) if self.trivial_index is not None else complex("nan")

    @property
    def max_transverse_real(self) -> float:
        """Largest real part of a transverse exponent."""
        tr = self.transverse_exponents
        return float(np.max(tr.real)) if tr.size else float("-inf")

    @property
    def stability(self) -> str:
        """``"stable"``, ``"unstable"``, ``"neutral"`` (a transverse exponent within ``stability_tol`` of 0)
        or ``"undecided"``.

        Undecided: the deciding multiplier is near 1 (:math:`|\\log|\\mu|| <` ``near_one``) and an
        accuracy gate does not hold, or the doubling spread exceeds the distance of the deciding
        exponent to 0.
        """
        maxre = self.max_transverse_real
        opts = self.options
        if self.gates is not None:
            near = abs(maxre) * self.period < opts.near_one
            spread = self.gates.doubling_spread
            if (near and not self.gates.hold) or (math.isfinite(spread) and spread >= abs(maxre)):
                return "undecided"
        if maxre < -opts.stability_tol:
            return "stable"
        if maxre > opts.stability_tol:
            return "unstable"
        return "neutral"

    @property
    def orbitally_stable(self) -> bool:
        """Orbitally asymptotically stable: every transverse exponent has Re < -stability_tol, gates permitting
        (see :attr:`stability`)."""
        return self.stability == "stable"

    def transverse_monodromy(self) -> np.ndarray:
        """The linearized Poincaré map in an orthonormal basis of :math:`f(x_0)^\\perp`, shape (n-1, n-1).

        In the basis :math:`[f(x_0)/\\|f\\|, V]`, :math:`M = [[1, a], [0, B]]` and
        :math:`B = V^T M V` has the nontrivial multipliers as eigenvalues (formed in
        floating point: its tiny eigenvalues are not resolved; use ``exponents``).
        """
        if self.trivial_index is None:
            raise ValueError("no trivial multiplier (an equilibrium?)")
        v = self.eigenvectors[:, self.trivial_index].real
        v = v / np.linalg.norm(v)
        # orthonormal complement of v
        Qf, _ = np.linalg.qr(np.column_stack([v, np.eye(self.n)]))
        V = Qf[:, 1: self.n]
        return V.T @ self.factors.apply(V)


def _eigenvectors(schur: PeriodicSchur, log_mu):
    """Eigenvectors of :math:`M` at t = 0 by block back substitution in the Schur form."""
    n = log_mu.size
    Tm = schur.triangular()
    vecs = np.full((n, n), np.nan + 0j)
    block_of = np.zeros(n, dtype=int)
    for bi, (a, b) in enumerate(schur.blocks):
        block_of[a:b] = bi
    for i in range(n):
        if log_mu[i].real < -600.0:
            continue
        mu = np.exp(log_mu[i])
        bi = block_of[i]
        a, b = schur.blocks[bi]
        y = np.zeros(n, dtype=complex)
        Bm = Tm[a:b, a:b].astype(complex)
        if b - a == 1:
            y[a] = 1.0
        else:
            # null vector of (B - mu I)
            _, _, vh = np.linalg.svd(Bm - mu * np.eye(b - a))
            y[a:b] = vh[-1].conj()
        for bj in range(bi - 1, -1, -1):
            c, d = schur.blocks[bj]
            rhs = -Tm[c:d, d:b].astype(complex) @ y[d:b]
            A = Tm[c:d, c:d].astype(complex) - mu * np.eye(d - c)
            scale = max(np.abs(A).max(), np.abs(mu), 1e-300)
            sol, *_ = np.linalg.lstsq(A / scale, rhs / scale, rcond=1e-13)
            y[c:d] = sol
        v = schur.Q0.astype(complex) @ y
        k = int(np.argmax(np.abs(v)))
        v = v / v[k] * abs(v[k])
        vecs[:, i] = v / np.linalg.norm(v)
    return vecs


def floquet_analysis(f, T, x0, *, orbit=None, jacobian=None, options: FloquetOptions | None = None) -> FloquetResult:
    """Floquet multipliers and exponents of the periodic orbit through ``x0``.

    Parameters
    ----------
    f : callable
        Batched vector field ``f(t, X)`` (also called with one state (n,)).
    T : float
        Period of the orbit.
    x0 : array_like, shape (n,)
        A point of the orbit (angle coordinates may close modulo whole turns).
    orbit : callable, optional
        Dense orbit ``orbit(t) -> (n, ...)``; integrated from ``x0`` when omitted.
    jacobian : callable, optional
        Batched Jacobian ``jacobian(t, X) -> (..., n, n)``; default central differences.
    options : FloquetOptions, optional

    Returns
    -------
    FloquetResult

    Examples
    --------
    The monodromy of an LTI system is :math:`e^{AT}` and its exponents are the
    eigenvalues of :math:`A`, however small :math:`e^{\\lambda T}` is:

    >>> import numpy as np
    >>> A = np.array([[-28.0, 0.0], [1.0, -0.5]])
    >>> res = floquet_analysis(lambda t, x: x @ A.T, 2 * np.pi, np.zeros(2))
    >>> np.round(res.exponents.real, 8).tolist()
    [-0.5, -28.0]
    """
    options = options or FloquetOptions()
    start = time.perf_counter()
    x0 = np.asarray(x0, dtype=float)
    fac = monodromy_factors(f, T, x0, orbit=orbit, jacobian=jacobian, options=options)
    # the doubling step rule decomposed its result already
    schur = fac.schur if fac.schur is not None else periodic_schur(fac.factors, options=options)
    log_mu = schur.log_multipliers
    T = fac.period
    exponents = log_mu / T
    n = log_mu.size
    block = np.zeros(n, dtype=int)
    block_mean = np.zeros(n)
    for bi, (a, b) in enumerate(schur.blocks):
        block[a:b] = bi
        block_mean[a:b] = float(np.mean(exponents[a:b].real))
    vecs = _eigenvectors(schur, log_mu)
    f0 = np.asarray(f(0.0, x0), dtype=float)
    nf = float(np.linalg.norm(f0))
    if nf > 0:
        trivial_residual = float(np.linalg.norm(fac.apply(f0) - f0) / nf)
        trivial_index = int(np.argmin(np.abs(log_mu)))
    else:
        trivial_residual = float("nan")
        trivial_index = None
    lsum = float(np.sum(exponents.real))
    gates = _gates(f, T, x0, orbit, jacobian, options, fac, schur, exponents, block, trivial_index, lsum)
    return FloquetResult(
        period=T,
        x0=x0,
        exponents=exponents,
        log_multipliers=log_mu,
        multipliers_abs=np.exp(log_mu.real),
        block=block,
        block_mean=block_mean,
        blocks=schur.blocks,
        eigenvectors=vecs,
        trivial_index=trivial_index,
        trivial_residual=trivial_residual,
        liouville_sum=lsum,
        mean_trace=fac.mean_trace,
        liouville_residual=lsum - fac.mean_trace,
        schur=schur,
        factors=fac,
        options=options,
        wall_time=time.perf_counter() - start,
        gates=gates,
    )


def _reported(exponents, blocks):
    """The well-conditioned reported values: single modes' exponents and block means (complex)."""
    return [complex(exponents[a]) if b - a == 1 else complex(np.mean(exponents[a:b].real)) for a, b in blocks]


def _match_spread(e1, e2, T):
    """Largest distance between two sets of exponents matched one to one (imaginary parts modulo 2 pi / T)."""
    from scipy.optimize import linear_sum_assignment

    e1, e2 = np.asarray(e1, dtype=complex), np.asarray(e2, dtype=complex)
    if e1.size == 0 or e1.size != e2.size:
        return float("nan") if e1.size != e2.size else 0.0
    dre = e1.real[:, None] - e2.real[None, :]
    w = 2.0 * math.pi / T
    dim = e1.imag[:, None] - e2.imag[None, :]
    dim = dim - w * np.round(dim / w)
    D = np.hypot(dre, dim)
    r, c = linear_sum_assignment(D)
    return float(np.max(D[r, c]))


def _pair_spread(e1, blocks1, e2, blocks2, T):
    """``(spread, within)`` of two computations of the same exponents (the doubling gate's comparison).

    ``spread``: :func:`_match_spread` of the :func:`_reported` values (single modes, block means) when
    both have the same blocks, else of every exponent (the conservative reading); ``within``: every
    exponent, inside blocks too.
    """
    if blocks2 == blocks1:
        spread = _match_spread(_reported(e1, blocks1), _reported(e2, blocks2), T)
    else:
        spread = _match_spread(e1, e2, T)
    return spread, _match_spread(e1, e2, T)


def _gates(f, T, x0, orbit, jacobian, options, fac, schur, exponents, block, trivial_index, lsum) -> FloquetGates:
    """The accuracy gates: trivial multiplier, Liouville, spread on doubling the Magnus steps.

    For factors from the doubling step rule (``fac.method == "magnus-doubling"``) the doubling gate is the
    rule's last pair (:attr:`MonodromyFactors.doubling_steps`), computed already: nothing runs again,
    whatever ``check_doubling``.
    """
    if trivial_index is not None:
        trivial = float(abs(np.exp(exponents[trivial_index] * T) - 1.0))
    else:
        trivial = float("nan")
    liouville = abs(lsum - fac.mean_trace) / max(1.0, abs(fac.mean_trace))
    steps = (fac.magnus_steps,)
    isteps = (fac.implicit_steps,)
    spread = within = float("nan")
    if fac.method == "magnus-doubling":
        steps = tuple(fac.doubling_steps[-2:])
        isteps = (0, 0)
        spread, within = float(fac.doubling_spreads[-1]), float(fac.doubling_within)
    elif options.check_doubling:
        if fac.method == "implicit":
            fine_opts = replace(options, method="implicit", implicit_steps=2 * fac.implicit_steps)
        else:
            fine_opts = replace(options, magnus_steps=2 * fac.magnus_steps)
        fac2 = monodromy_factors(f, T, x0, orbit=orbit, jacobian=jacobian, options=fine_opts)
        schur2 = periodic_schur(fac2.factors, options=fine_opts)
        e2 = schur2.log_multipliers / T
        steps = (fac.magnus_steps, fac2.magnus_steps)
        isteps = (fac.implicit_steps, fac2.implicit_steps)
        spread, within = _pair_spread(exponents, schur.blocks, e2, schur2.blocks, T)
    return FloquetGates(trivial_distance=trivial, liouville_relative=float(liouville), doubling_spread=spread,
                        doubling_spread_within_blocks=within, magnus_steps=steps, method=fac.method,
                        implicit_steps=isteps, rule_steps=tuple(fac.doubling_steps),
                        rule_spreads=tuple(float(x) for x in fac.doubling_spreads),
                        tolerances={"trivial": options.trivial_gate, "liouville": options.liouville_gate,
                                    "doubling": options.doubling_gate})
