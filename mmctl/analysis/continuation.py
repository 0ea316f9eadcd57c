"""Continuation of a periodic orbit in one parameter, with bifurcation detection.

A family of autonomous fields :math:`\\dot x = f_p(x)` has, for each parameter value
:math:`p`, a periodic orbit through a Poincaré section :math:`s(x) = 0`.  This module
follows it (predictor-corrector on the shooting problem of
:func:`mmctl.analysis.orbits.shoot_periodic_orbit`), computes the Floquet exponents at every
point (:func:`mmctl.analysis.floquet.floquet_analysis`, with its accuracy gates), and
LOCALISES by bracketing where the orbit stops being orbitally asymptotically stable or stops
existing:

* a real multiplier through +1: a fold of cycles (the branch turns back, :math:`dp/ds = 0`;
  on the robot the internal exponent reaches 0 at :math:`L = r` on the circle), or a
  transcritical/pitchfork of cycles when the branch does not turn;
* a real multiplier through -1: period doubling;
* a complex pair through the unit circle: torus (Neimark-Sacker);
* the orbit leaving the domain (a problem-supplied margin changes sign);
* the corrector failing at the smallest step (the orbit is lost without a detected event).

The corrector
-------------
Pseudo-arclength (default): unknowns :math:`y = (x_0, T, p)`,

.. math:: G(y) = \\begin{bmatrix} x(T; x_0, p) - x_0 - \\text{shift} \\\\ s(x_0) \\\\
          d^T (y - y_{pred}) \\end{bmatrix} = 0,
          \\qquad
          DG = \\begin{bmatrix} M - I & f_p(x(T)) & \\partial_p x(T) \\\\ \\nabla s^T & 0 & 0 \\\\ d^T \\end{bmatrix},

:math:`d` the secant direction, :math:`y_{pred} = y_k + \\Delta s\\, d` (secant predictor; the
tangent, the null vector of the first two block rows, at the first step), Newton with the
chord :math:`M` refreshed when the convergence slows, :math:`\\partial_p x(T)` by central
differences in :math:`p`.  Natural-parameter continuation (``method="natural"``) predicts
:math:`(x_0, T)` by the secant in :math:`p` and corrects at fixed :math:`p`; it cannot pass
a fold (the loss shows as corrector failure there).

Step control: a step whose corrector fails, or whose corrected point is farther than
``max_change`` step lengths from the prediction, is rejected and halved; after an easy
convergence (at most ``easy_iterations`` Newton steps) the step grows by ``grow``.

Localisation
------------
Between two consecutive points whose test function changes sign, intermediate points are
corrected on the hyperplanes perpendicular to the chord through :math:`y_a + \\theta (y_b - y_a)`,
and :math:`\\theta` is bracketed (bisection safeguarded by the Illinois false-position step)
until the bracket is shorter than ``bisection_tol`` in :math:`y`.  Test functions: the largest
real part of the transverse exponents (stability), the parameter component of the tangent
(fold) and the domain margin.  The boundary value is the linear interpolation of :math:`p` at
the zero of the test function inside the final bracket; the evidence is the two bracket
points (exponents both sides, with their gates) and, past a fold, the no-orbit verdict of a
shooting attempt beyond it.

References
----------
Keller's pseudo-arclength method and test functions of cycle bifurcations: Y. A. Kuznetsov,
*Elements of Applied Bifurcation Theory*, 3rd ed., Sec. 10.2 and 10.3; Doedel, Keller &
Kernévez, Int. J. Bifurcation and Chaos 1 (1991) 493-520 (AUTO).
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import pandas as pd

from mmctl.analysis.floquet import FloquetOptions, FloquetResult, central_difference_jacobian, floquet_analysis, integrate_orbit, monodromy_factors
from mmctl.analysis.orbits import STALL_FACTOR, _n_steps, _step_candidate, shoot_periodic_orbit, step_acceptance
from mmctl.errors import MmctlInputError

__all__ = [
    "BoundaryType",
    "ContinuationStatus",
    "PeriodicProblem",
    "ContinuationOptions",
    "ContinuationPoint",
    "Boundary",
    "ContinuationResult",
    "continue_orbit",
    "loop_problem",
    "loop_family_orbits",
    "classify_crossing",
    "BOUNDARY_COLUMNS",
]

TWO_PI = 2.0 * math.pi

class BoundaryType(enum.StrEnum):
    """What happens at a :class:`Boundary`: compare values (``b.type is BoundaryType.FOLD``), not strings.

    A ``str`` enum: each member IS its value (``BoundaryType.FOLD == "fold"``, ``str()`` and the
    CSVs write ``fold``), so ``boundaries.csv`` and ``margins.csv`` keep the same text.
    """

    #: a real multiplier through +1 and the branch turns back (dp/ds = 0): a fold of cycles
    FOLD = "fold"
    #: a real multiplier through +1 without a fold (transcritical / pitchfork of cycles)
    BRANCH_POINT = "branch point"
    #: a real multiplier through -1
    PERIOD_DOUBLING = "period doubling"
    #: a complex pair through the unit circle (Neimark-Sacker)
    TORUS = "torus"
    #: the orbit leaves the domain (the problem's margin changes sign)
    DOMAIN = "domain"
    #: the corrector fails at the smallest step without a detected event
    LOST = "lost"
    #: the stability test changed sign, type not yet classified (internal: classified before it is returned)
    STABILITY = "stability"
    #: margins only (:mod:`mmctl.analysis.margins`): no loss in the searched range, the end is the range's end
    NONE_IN_RANGE = "none in range"


class ContinuationStatus(enum.StrEnum):
    """How a continuation ended (:attr:`ContinuationResult.status`); a ``str`` enum like :class:`BoundaryType`."""

    #: the end value was reached
    REACHED = "reached"
    #: stopped past a fold of cycles
    FOLD = "fold"
    #: the orbit left the domain
    DOMAIN = "domain"
    #: the corrector failed at the smallest step
    LOST = "lost"
    #: ``options.max_points`` points were computed
    MAX_POINTS = "max-points"


#: Columns of ``boundaries.csv``.
BOUNDARY_COLUMNS = (
    "type", "parameter", "bracket_low", "bracket_high", "multiplier_abs", "multiplier_angle", "leading_attribution",
    "parameter_before", "exponent_before", "stability_before", "gates_hold_before",
    "parameter_after", "exponent_after", "stability_after", "gates_hold_after",
    "bisections", "beyond_parameter", "beyond_verdict", "evidence",
)


@dataclass(frozen=True)
class PeriodicProblem:
    """One member of a family: the field, the Poincaré section and what to read off an orbit.

    Parameters
    ----------
    field : callable
        Batched vector field ``f(t, X) -> (..., n)``, also called with one state (n,).
    section : callable
        Batched ``s(X) -> (...)``, zero on the Poincaré section.
    shift : array_like, shape (n,), optional
        Whole turns of the angle coordinates over one period (default 0).
    attribute : callable, optional
        ``attribute(floquet, period) -> list of str`` (one label per mode of the Floquet
        result); default ``"phase (trivial multiplier)"`` and ``"mode k"``.
    domain : callable, optional
        ``domain(orbit, period) -> (margin, reason)``: a continuous margin, positive while
        the orbit stays in the domain (e.g. the distance of the decoupling determinant to its
        threshold), and what the margin measures.
    """

    field: Callable
    section: Callable
    shift: np.ndarray | None = None
    attribute: Callable | None = None
    domain: Callable | None = None


@dataclass(frozen=True)
class ContinuationOptions:
    """Options of :func:`continue_orbit` (keyword-only, all with defaults).

    Parameters
    ----------
    method : {"arclength", "natural"}
    step, step_min, step_max : float
        First, smallest and largest step (arclength in :math:`(x_0, T, p)`, or :math:`\\Delta p`).
    grow, shrink : float
        Step factors after an easy convergence / a rejected step.
    easy_iterations : int
        A corrector converging in at most this many Newton steps lets the step grow.
    max_newton : int
        Newton steps of one corrector.
    max_change : float
        A corrected point farther than ``max_change * step`` from its prediction is rejected.
    max_points : int
    tol : float
        Corrector tolerance on the closing residual (max norm); on a strongly unstable orbit whose
        residual stalls above it, on the Newton step (:func:`~mmctl.analysis.orbits.step_acceptance`).
    parameter_step : float
        Step of the central difference :math:`\\partial_p x(T)` (relative to max(1, |p|)).
    bisection_tol : float
        Localisation stops when the bracket is shorter than this (distance in :math:`y`).
    max_bisections : int
    beyond : float
        Distance in :math:`p` past a fold at which the no-orbit shooting is tried.
    stop_after_fold : int
        Points computed on the far side of a fold before stopping (0: stop at the fold).
    rtol, atol : float
        Integration tolerances (DOP853).
    magnus_steps : int
        Magnus steps of the Newton chord monodromy.
    floquet : FloquetOptions
        Floquet options at the continuation points (gates included).
    bracket_floquet : FloquetOptions or None
        Floquet options inside the localisation (default: ``floquet`` without the doubling
        check; the final bracket points are recomputed with ``floquet``).
    """

    method: str = "arclength"
    step: float = 0.05
    step_min: float = 1e-5
    step_max: float = 0.2
    grow: float = 1.5
    shrink: float = 0.5
    easy_iterations: int = 3
    max_newton: int = 10
    max_change: float = 0.5
    max_points: int = 200
    tol: float = 1e-9
    parameter_step: float = 1e-6
    bisection_tol: float = 1e-9
    max_bisections: int = 60
    beyond: float = 1e-3
    stop_after_fold: int = 1
    rtol: float = 1e-12
    atol: float = 1e-12
    magnus_steps: int = 256
    floquet: FloquetOptions = field(default_factory=FloquetOptions)
    bracket_floquet: FloquetOptions | None = None

    def __post_init__(self):
        if self.method not in ("arclength", "natural"):
            raise MmctlInputError("continuation.method", f"expected 'arclength' or 'natural', got {self.method!r}")
        for name in ("step", "step_min", "step_max", "tol", "parameter_step", "bisection_tol", "beyond", "rtol", "atol"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise MmctlInputError(f"continuation.{name}", f"must be positive and finite, got {value!r}")
        if not self.step_min <= self.step <= self.step_max:
            raise MmctlInputError("continuation.step", f"need step_min <= step <= step_max, got {self.step_min}, {self.step}, {self.step_max}")
        if not (self.grow >= 1.0 and 0.0 < self.shrink < 1.0):
            raise MmctlInputError("continuation.grow", f"need grow >= 1 and 0 < shrink < 1, got {self.grow}, {self.shrink}")


@dataclass(frozen=True)
class ContinuationPoint:
    """One corrected orbit of the branch with its Floquet exponents.

    Attributes
    ----------
    parameter, period : float
    x0 : ndarray, shape (n,)
        The orbit's point on the section.
    arclength : float
        Distance along the branch from the first point (sum of chord lengths in :math:`y`).
    exponents : ndarray of complex, shape (n,)
        Mode 0 the trivial (phase) exponent, then the transverse ones by decreasing real part.
    attribution : tuple of str, shape (n,)
    block_mean : ndarray, shape (n,)
        Real block mean of each mode's Schur block (same order as ``exponents``).
    max_transverse_real : float
    stability : str
        ``stable``, ``unstable``, ``neutral`` or ``undecided`` (:attr:`FloquetResult.stability`).
    gates : FloquetGates
    tangent_parameter : float
        :math:`dp/ds` of the unit tangent oriented along the continuation (NaN for ``natural``).
    domain_margin : float
    newton_iterations : int
    residual : float
    floquet : FloquetResult
    orbit : callable
        Dense orbit over one period.
    converged_on : str
        The corrector's acceptance rule: ``"residual"`` or ``"step"`` (the Newton step at the
        amplified integration floor, :func:`~mmctl.analysis.orbits.step_acceptance`).
    """

    parameter: float
    period: float
    x0: np.ndarray
    arclength: float
    exponents: np.ndarray
    attribution: tuple
    block_mean: np.ndarray
    max_transverse_real: float
    stability: str
    gates: object
    tangent_parameter: float
    domain_margin: float
    newton_iterations: int
    residual: float
    floquet: FloquetResult = field(repr=False)
    orbit: object = field(default=None, repr=False)
    converged_on: str = "residual"

    @property
    def y(self) -> np.ndarray:
        """The unknowns :math:`(x_0, T, p)`."""
        return np.concatenate([self.x0, [self.period, self.parameter]])

    def leading(self) -> int:
        """Index of the transverse mode with the largest real part (1 when n > 1)."""
        return 1 if self.exponents.size > 1 else 0


@dataclass(frozen=True)
class Boundary:
    """Where the orbit stops being orbitally asymptotically stable, changes, or stops existing.

    Attributes
    ----------
    type : BoundaryType
        ``FOLD`` (real multiplier through +1, the branch turns back), ``BRANCH_POINT``
        (real multiplier through +1 without a fold), ``PERIOD_DOUBLING`` (through -1),
        ``TORUS`` (complex pair through the unit circle), ``DOMAIN``, ``LOST``
        (corrector failure without a detected event); a ``str`` enum (``"fold"``, ...).
    parameter : float
    bracket : (float, float)
        Parameter values of the final bracket's two points.
    before, after : ContinuationPoint
        The final bracket's points: before (on the side the continuation came from) and after.
        At a fold they are both AT the fold (within ``bisection_tol``), where the verdict is
        legitimately undecided; the branch points enclosing the event are ``side_before`` and
        ``side_after``.
    side_before, side_after : ContinuationPoint
        The two consecutive continuation points between which the event was detected.
    multiplier : complex
        The crossing multiplier on the ``after`` side.
    leading_attribution : str
    bisections : int
    beyond_parameter : float
    beyond_verdict : str
        For a fold or loss: what a shooting beyond it found (the no-orbit verdict).
    evidence : tuple of str
    """

    type: BoundaryType
    parameter: float
    bracket: tuple
    before: ContinuationPoint = field(repr=False)
    after: ContinuationPoint | None = field(repr=False)
    side_before: ContinuationPoint | None = field(default=None, repr=False)
    side_after: ContinuationPoint | None = field(default=None, repr=False)
    multiplier: complex = complex("nan")
    leading_attribution: str = ""
    bisections: int = 0
    beyond_parameter: float = float("nan")
    beyond_verdict: str = ""
    evidence: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "type", BoundaryType(self.type))  # a plain string is accepted and becomes the member

    def row(self) -> dict:
        """One row of ``boundaries.csv`` (:data:`BOUNDARY_COLUMNS`)."""
        b = self.side_before if self.side_before is not None else self.before
        a = self.side_after if self.side_after is not None else self.after
        return {
            "type": self.type, "parameter": self.parameter, "bracket_low": min(self.bracket), "bracket_high": max(self.bracket),
            "multiplier_abs": abs(self.multiplier), "multiplier_angle": float(np.angle(self.multiplier)) if np.isfinite(self.multiplier) else float("nan"),
            "leading_attribution": self.leading_attribution,
            "parameter_before": b.parameter, "parameter_after": a.parameter if a is not None else float("nan"),
            "exponent_before": b.max_transverse_real, "exponent_after": a.max_transverse_real if a is not None else float("nan"),
            "stability_before": b.stability, "stability_after": a.stability if a is not None else "no orbit",
            "gates_hold_before": b.gates.hold if b.gates is not None else False,
            "gates_hold_after": (a.gates.hold if a.gates is not None else False) if a is not None else False,
            "bisections": self.bisections, "beyond_parameter": self.beyond_parameter, "beyond_verdict": self.beyond_verdict,
            "evidence": " | ".join(self.evidence),
        }


@dataclass(frozen=True)
class ContinuationResult:
    """Result of :func:`continue_orbit`.

    Attributes
    ----------
    points : tuple of ContinuationPoint
        The branch in continuation order.
    boundaries : tuple of Boundary
    status : ContinuationStatus
        ``REACHED`` (the end value), ``FOLD`` (stopped past a fold), ``DOMAIN``,
        ``LOST`` (corrector failure at the smallest step), ``MAX_POINTS``; a ``str`` enum
        (``"reached"``, ...).
    message : str
    parameter_name : str
    rejected_steps : int
    wall_time : float
    """

    points: tuple
    boundaries: tuple
    status: ContinuationStatus
    message: str
    parameter_name: str = "p"
    rejected_steps: int = 0
    wall_time: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "status", ContinuationStatus(self.status))

    def frame(self) -> pd.DataFrame:
        """``continuation.csv``: one row per point; every exponent with its attribution; the gates."""
        rows = []
        for k, pt in enumerate(self.points):
            row = {"point": k, "parameter": pt.parameter, "period": pt.period, "arclength": pt.arclength,
                   "stability": pt.stability, "max_transverse_real": pt.max_transverse_real,
                   "tangent_parameter": pt.tangent_parameter, "domain_margin": pt.domain_margin,
                   "newton_iterations": pt.newton_iterations, "residual": pt.residual,
                   "converged_on": pt.converged_on}
            row.update(pt.gates.as_dict() if pt.gates is not None else {})
            for i, (e, lab, bm) in enumerate(zip(pt.exponents, pt.attribution, pt.block_mean)):
                row[f"exponent_real_{i}"] = e.real
                row[f"exponent_imag_{i}"] = e.imag
                row[f"block_mean_{i}"] = bm
                row[f"attribution_{i}"] = lab
            rows.append(row)
        return pd.DataFrame(rows)

    def boundaries_frame(self) -> pd.DataFrame:
        """``boundaries.csv`` (:data:`BOUNDARY_COLUMNS`)."""
        return pd.DataFrame([b.row() for b in self.boundaries], columns=list(BOUNDARY_COLUMNS))

    def report_lines(self) -> list[str]:
        """Printable summary."""
        out = [f"continuation in {self.parameter_name}: {len(self.points)} points, status {self.status}: {self.message}"]
        if self.points:
            out.append(f"  from {self.parameter_name} = {self.points[0].parameter:.9g} ({self.points[0].stability}) "
                       f"to {self.points[-1].parameter:.9g} ({self.points[-1].stability}); {self.rejected_steps} rejected step(s)")
        for b in self.boundaries:
            out.append(f"boundary   {b.type} at {self.parameter_name} = {b.parameter:.10g} (bracket {b.bracket[0]:.10g} .. "
                       f"{b.bracket[1]:.10g}, {b.bisections} bracketing steps); leading mode: {b.leading_attribution}, "
                       f"|multiplier| {abs(b.multiplier):.6g}, angle {np.angle(b.multiplier) if np.isfinite(b.multiplier) else float('nan'):+.4f} rad")
            for line in b.evidence:
                out.append(f"  evidence {line}")
            if b.beyond_verdict:
                out.append(f"  beyond   {self.parameter_name} = {b.beyond_parameter:.10g}: {b.beyond_verdict}")
        return out


# ----------------------------------------------------------------------------- Floquet at a point


def classify_crossing(log_multiplier: complex, *, angle_tol: float = 1e-3) -> str:
    """What kind of multiplier crosses the unit circle: ``"+1"``, ``"-1"`` or ``"complex"``.

    Parameters
    ----------
    log_multiplier : complex
        :math:`\\log\\mu` (its imaginary part is the multiplier's angle).
    angle_tol : float
        Angles within this of 0 or :math:`\\pi` count as real.
    """
    angle = abs(float(np.angle(np.exp(1j * complex(log_multiplier).imag))))
    if angle <= angle_tol:
        return "+1"
    if abs(angle - math.pi) <= angle_tol:
        return "-1"
    return "complex"


def _default_attribute(fl: FloquetResult, period: float) -> list:
    return ["phase (trivial multiplier)" if i == fl.trivial_index else f"mode {i}" for i in range(fl.n)]


def _make_point(problem: PeriodicProblem, p, x0, T, orbit, *, s, tangent_p, iterations, residual, fl_opts,
                converged_on: str = "residual") -> ContinuationPoint:
    fl = floquet_analysis(problem.field, T, x0, orbit=orbit, options=fl_opts)
    labels = (problem.attribute or _default_attribute)(fl, T)
    ti = fl.trivial_index
    transverse = sorted((i for i in range(fl.n) if i != ti), key=lambda i: (-fl.exponents[i].real, -fl.exponents[i].imag))
    order = ([ti] if ti is not None else []) + transverse
    margin = float("inf")
    if problem.domain is not None:
        margin = float(problem.domain(orbit, T)[0])
    return ContinuationPoint(
        parameter=float(p), period=float(T), x0=np.asarray(x0, dtype=float).copy(), arclength=float(s),
        exponents=fl.exponents[order], attribution=tuple(labels[i] for i in order), block_mean=fl.block_mean[order],
        max_transverse_real=fl.max_transverse_real, stability=fl.stability, gates=fl.gates, tangent_parameter=float(tangent_p),
        domain_margin=margin, newton_iterations=int(iterations), residual=float(residual), floquet=fl, orbit=orbit,
        converged_on=converged_on,
    )


# ----------------------------------------------------------------------------- the corrector


class _Family:
    """The family with the derivatives the bordered Newton needs."""

    def __init__(self, family, options: ContinuationOptions):
        self.family, self.o = family, options
        self._cache = {}

    def problem(self, p) -> PeriodicProblem:
        p = float(p)
        if p not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[p] = self.family(p)
        return self._cache[p]

    def flow(self, p, x, T):
        """``(x(T), dense orbit)`` of the member ``p`` from ``x``."""
        sol, _ = integrate_orbit(self.problem(p).field, T, x, rtol=self.o.rtol, atol=self.o.atol)
        return sol(T), sol

    def dflow_dp(self, p, x, T):
        """:math:`\\partial_p x(T; x, p)` by central differences."""
        h = self.o.parameter_step * max(1.0, abs(p))
        xp, _ = self.flow(p + h, x, T)
        xm, _ = self.flow(p - h, x, T)
        return (xp - xm) / (2.0 * h)

    def monodromy(self, p, T, orbit):
        fl_opts = FloquetOptions(magnus_steps=self.o.magnus_steps, rtol=self.o.rtol, atol=self.o.atol, check_doubling=False)
        return monodromy_factors(self.problem(p).field, T, orbit=orbit, options=fl_opts).matrix()

    def bordered_rows(self, p, x, T, orbit, M=None):
        """The first n + 1 rows of the bordered Jacobian (without the arclength row)."""
        prob = self.problem(p)
        n = x.size
        if M is None:
            M = self.monodromy(p, T, orbit)
        xT = orbit(T)
        fT = np.asarray(prob.field(T, xT), dtype=float)
        gs = central_difference_jacobian(lambda t, X: np.asarray(prob.section(X))[..., None], 0.0, x)[0]
        A = np.zeros((n + 1, n + 2))
        A[:n, :n] = M - np.eye(n)
        A[:n, n] = fT
        A[:n, n + 1] = self.dflow_dp(p, x, T)
        A[n, :n] = gs
        # the section may move with p (on the robot it is a normal line of the path through the
        # end effector, whose position depends on the link lengths)
        h = self.o.parameter_step * max(1.0, abs(p))
        sp = float(np.asarray(self.problem(p + h).section(x[None]))[0])
        sm = float(np.asarray(self.problem(p - h).section(x[None]))[0])
        A[n, n + 1] = (sp - sm) / (2.0 * h)
        return A

    def residual(self, p, x, T, xT):
        prob = self.problem(p)
        shift = np.zeros(x.size) if prob.shift is None else np.asarray(prob.shift, dtype=float)
        r = xT - x - shift
        sx = float(np.asarray(prob.section(x[None]))[0])
        return r, sx


def _tangent(A, orient) -> np.ndarray:
    """Unit null vector of the (n + 1) x (n + 2) matrix ``A``, oriented along ``orient``."""
    _, _, vh = np.linalg.svd(A)
    t = vh[-1]
    if orient is not None and float(t @ orient) < 0:
        t = -t
    return t / np.linalg.norm(t)


def _correct_arclength(fam: _Family, y_pred, direction, options: ContinuationOptions):
    """Newton on :math:`G(y) = 0` (the hyperplane through ``y_pred`` normal to ``direction``).

    Accepted when the residual and the arclength condition are below ``tol``, or on the Newton
    step at a stalled residual (:func:`~mmctl.analysis.orbits.step_acceptance`, the step's max norm
    over :math:`(x_0, T, p)`, with the arclength condition below ``tol``).

    Returns ``(y, orbit, iterations, residual, rows, converged_on)`` or None with a message.
    """
    y = np.asarray(y_pred, dtype=float).copy()
    n = y.size - 2
    J = None
    prev = math.inf
    history = []
    steps = []
    for it in range(options.max_newton + 1):
        x, T, p = y[:n], y[n], y[n + 1]
        if not (T > 0 and math.isfinite(T)) or not np.all(np.isfinite(y)):
            return None, "the Newton iteration left the admissible range"
        try:
            xT, sol = fam.flow(p, x, T)
        except (RuntimeError, ValueError, np.linalg.LinAlgError, MmctlInputError) as exc:
            return None, f"integration failed: {exc}"
        r, sx = fam.residual(p, x, T, xT)
        h = float(direction @ (y - y_pred))
        res = max(float(np.max(np.abs(r))), abs(sx))
        history.append(res)
        if not math.isfinite(res):
            return None, "non-finite residual"
        if res <= options.tol and abs(h) <= options.tol:
            if _at_equilibrium(fam.problem(p), x):
                return None, "the corrector converged to an equilibrium, not a periodic orbit"
            rows = fam.bordered_rows(p, x, T, sol)  # at the corrected point (the tangent, the fold test)
            return (y, sol, it, res, rows, "residual"), f"converged in {it} Newton iteration(s)"
        candidate = _step_candidate(history, steps, options.tol) and abs(h) <= options.tol
        no_conv = f"no convergence in {options.max_newton} Newton iterations (residuals {', '.join(f'{v:.1e}' for v in history)})"
        if it == options.max_newton and not candidate:
            return None, no_conv
        if J is None or res > STALL_FACTOR * prev:
            try:
                rows = fam.bordered_rows(p, x, T, sol)
            except (RuntimeError, ValueError, MmctlInputError) as exc:
                return None, f"Jacobian failed: {exc}"
            J = np.vstack([rows, direction[None, :]])
        prev = res
        try:
            delta = np.linalg.solve(J, -np.concatenate([r, [sx, h]]))
        except np.linalg.LinAlgError:
            return None, "singular bordered Jacobian"
        steps.append(float(np.max(np.abs(delta))))
        if candidate:
            # a stalled iterate refreshed J above: J[:n, :n] + I is the monodromy at this iterate
            accepted = step_acceptance(history, steps, J[:n, :n] + np.eye(n), n_steps=_n_steps(sol), x=x, tol=options.tol,
                                       rtol=options.rtol, atol=options.atol)
            if accepted:
                if _at_equilibrium(fam.problem(p), x):
                    return None, "the corrector converged to an equilibrium, not a periodic orbit"
                return (y, sol, it, res, J[:n + 1], "step"), accepted
        if it == options.max_newton:
            return None, f"{no_conv}; the last Newton step {steps[-1]:.1e}"
        step = float(np.max(np.abs(delta)))
        if step > 0.5:
            delta *= 0.5 / step
        y = y + delta
    return None, "no convergence"


def _at_equilibrium(problem: PeriodicProblem, x) -> bool:
    """True when the field (nearly) vanishes at ``x``: a fixed point closes for every T."""
    fx = np.asarray(problem.field(0.0, np.asarray(x, dtype=float)), dtype=float)
    return bool(np.linalg.norm(fx) <= 1e-8 * max(1.0, float(np.linalg.norm(x))))


def _correct_natural(fam: _Family, y_pred, options: ContinuationOptions):
    n = y_pred.size - 2
    p = float(y_pred[-1])
    prob = fam.problem(p)
    try:
        sh = shoot_periodic_orbit(prob.field, y_pred[:n], y_pred[n], prob.section, shift=prob.shift, tol=options.tol,
                                  max_iter=options.max_newton, rtol=options.rtol, atol=options.atol, magnus_steps=options.magnus_steps)
    except (RuntimeError, ValueError, MmctlInputError) as exc:
        return None, f"shooting failed: {exc}"
    if not sh.converged:
        return None, sh.message
    if _at_equilibrium(prob, sh.x0):
        return None, "the shooting converged to an equilibrium, not a periodic orbit"
    y = np.concatenate([sh.x0, [sh.period, p]])
    return (y, sh.orbit, sh.iterations, sh.residual, None, sh.converged_on), sh.message


# ----------------------------------------------------------------------------- the continuation


def continue_orbit(family, x0, period, p_start: float, p_end: float, *, parameter_name: str = "p",
                   options: ContinuationOptions | None = None, beyond_evidence: Callable | None = None,
                   progress: Callable | None = None) -> ContinuationResult:
    """Follow the periodic orbit of ``family(p)`` from ``p_start`` towards ``p_end``.

    Parameters
    ----------
    family : callable
        ``family(p) -> PeriodicProblem``.
    x0 : array_like, shape (n,)
        A point near the orbit at ``p_start`` (on or near the section).
    period : float
        Its period (guess).
    p_start, p_end : float
    parameter_name : str
        For the report.
    options : ContinuationOptions, optional
    beyond_evidence : callable, optional
        ``beyond_evidence(p) -> str``: a problem-specific no-orbit verdict at a parameter past
        a fold or loss (e.g. the robot's zero-dynamics return map); added to the boundary's evidence.
    progress : callable, optional
        Called with each new :class:`ContinuationPoint`.

    Returns
    -------
    ContinuationResult
        Never raises for a lost orbit: ``status``, ``message`` and ``boundaries`` say what happened.

    Raises
    ------
    MmctlInputError
        When no orbit is found at ``p_start`` or the range is empty.
    """
    options = options or ContinuationOptions()
    t_start = time.perf_counter()
    p_start, p_end = float(p_start), float(p_end)
    if not (math.isfinite(p_start) and math.isfinite(p_end)) or p_start == p_end:
        raise MmctlInputError("continuation.range", f"need two different finite values, got {p_start!r} .. {p_end!r}")
    sense = 1.0 if p_end > p_start else -1.0
    fam = _Family(family, options)
    bracket_opts = options.bracket_floquet or replace(options.floquet, check_doubling=False)
    x0 = np.asarray(x0, dtype=float)
    n = x0.size

    # the first point: shooting at fixed p
    first, msg = _correct_natural(fam, np.concatenate([x0, [float(period), p_start]]), options)
    if first is None:
        raise MmctlInputError("continuation.start", f"no periodic orbit at {parameter_name} = {p_start:g}: {msg}")
    y, orbit, its, res, _, conv_on = first
    arclength = options.method == "arclength"
    tangent = None
    if arclength:
        rows = fam.bordered_rows(p_start, y[:n], y[n], orbit)
        tangent = _tangent(rows, np.r_[np.zeros(n + 1), sense])
    pt = _make_point(fam.problem(p_start), p_start, y[:n], y[n], orbit, s=0.0,
                     tangent_p=tangent[-1] if tangent is not None else float("nan"), iterations=its, residual=res,
                     fl_opts=options.floquet, converged_on=conv_on)
    points = [pt]
    if progress:
        progress(pt)
    boundaries = []
    ds = options.step
    rejected = 0
    status, message = ContinuationStatus.MAX_POINTS, f"stopped after {options.max_points} points"
    y_prev = None
    past_fold = -1
    while len(points) < options.max_points:
        y_cur = points[-1].y
        # predictor: the secant (the tangent at the first step); natural: secant in p
        if arclength:
            if y_prev is None:
                d = tangent
            else:
                d = y_cur - y_prev
                d = d / np.linalg.norm(d)
            y_pred = y_cur + ds * d
        else:
            dp = sense * ds
            if y_prev is None:
                y_pred = y_cur + np.r_[np.zeros(n + 1), dp]
            else:
                slope = (y_cur - y_prev) / (y_cur[-1] - y_prev[-1])
                y_pred = y_cur + dp * slope
            d = None
        # the end value: land exactly on it
        will_end = sense * (y_pred[-1] - p_end) >= 0 and past_fold < 0
        if will_end:
            frac = (p_end - y_cur[-1]) / (y_pred[-1] - y_cur[-1])
            y_pred = y_cur + frac * (y_pred - y_cur)
            y_pred[-1] = p_end
            out, msg = _correct_natural(fam, y_pred, options)
        elif arclength:
            out, msg = _correct_arclength(fam, y_pred, d, options)
        else:
            out, msg = _correct_natural(fam, y_pred, options)
        ok = out is not None
        if ok:
            change = float(np.linalg.norm(out[0] - y_pred))
            step_len = float(np.linalg.norm(y_pred - y_cur))
            predicted = arclength or y_prev is not None  # natural's first step predicts no change of x
            if predicted and change > options.max_change * max(step_len, 1e-300) and ds > options.step_min:
                ok = False
                msg = f"corrected point {change:.2e} from the prediction (step {step_len:.2e})"
        if not ok:
            rejected += 1
            ds *= options.shrink
            if ds < options.step_min:
                last = points[-1]
                p_try = float(y_pred[-1])
                verdict = f"no periodic orbit found: {msg}"
                if beyond_evidence is not None:
                    verdict += "; " + str(beyond_evidence(p_try))
                boundaries.append(Boundary(
                    type=BoundaryType.LOST, parameter=last.parameter, bracket=(last.parameter, p_try), before=last, after=None,
                    beyond_parameter=p_try, beyond_verdict=verdict,
                    evidence=(f"the corrector fails for every step down to {options.step_min:g}: {msg}",)))
                status, message = ContinuationStatus.LOST, f"the orbit is lost after {parameter_name} = {last.parameter:.9g}: {msg}"
                break
            continue
        y_new, orbit, its, res, rows, conv_on = out
        tangent_p = float("nan")
        if arclength:
            if rows is None:
                rows = fam.bordered_rows(y_new[-1], y_new[:n], y_new[n], orbit)
            t_new = _tangent(rows, y_new - y_cur)
            tangent_p = float(t_new[-1])
        s_new = points[-1].arclength + float(np.linalg.norm(y_new - y_cur))
        new = _make_point(fam.problem(y_new[-1]), y_new[-1], y_new[:n], y_new[n], orbit, s=s_new, tangent_p=tangent_p,
                          iterations=its, residual=res, fl_opts=options.floquet, converged_on=conv_on)
        prev_pt = points[-1]
        points.append(new)
        if progress:
            progress(new)
        y_prev = y_cur
        if its <= options.easy_iterations:
            ds = min(ds * options.grow, options.step_max)
        # events between prev_pt and new
        found = _events(fam, prev_pt, new, options, bracket_opts, beyond_evidence, sense)
        boundaries.extend(found)
        if any(b.type is BoundaryType.FOLD for b in found):
            past_fold = 0
        elif past_fold >= 0:
            past_fold += 1
        if any(b.type is BoundaryType.DOMAIN for b in found):
            status, message = ContinuationStatus.DOMAIN, f"the orbit leaves the domain at {parameter_name} = {found[-1].parameter:.9g}"
            break
        if past_fold >= options.stop_after_fold or (past_fold >= 0 and options.stop_after_fold == 0):
            fb = [b for b in boundaries if b.type is BoundaryType.FOLD][-1]
            status, message = ContinuationStatus.FOLD, f"the branch turns back at a fold of cycles, {parameter_name} = {fb.parameter:.9g}"
            break
        if will_end:
            status, message = ContinuationStatus.REACHED, f"reached {parameter_name} = {p_end:g}"
            break
    return ContinuationResult(points=tuple(points), boundaries=tuple(boundaries), status=status, message=message,
                              parameter_name=parameter_name, rejected_steps=rejected, wall_time=time.perf_counter() - t_start)


# ----------------------------------------------------------------------------- events and localisation


def _g_stability(pt: ContinuationPoint) -> float:
    return pt.max_transverse_real


def _g_fold(pt: ContinuationPoint) -> float:
    return pt.tangent_parameter


def _g_domain(pt: ContinuationPoint) -> float:
    return pt.domain_margin


def _events(fam, a: ContinuationPoint, b: ContinuationPoint, options, bracket_opts, beyond_evidence, sense) -> list:
    """Sign changes of the test functions between consecutive points, each localised."""
    out = []
    fold = options.method == "arclength" and np.isfinite(a.tangent_parameter) and np.isfinite(b.tangent_parameter) \
        and a.tangent_parameter * b.tangent_parameter < 0
    stab = (a.max_transverse_real < 0) != (b.max_transverse_real < 0)
    dom = np.isfinite(a.domain_margin) and np.isfinite(b.domain_margin) and (a.domain_margin > 0) != (b.domain_margin > 0)
    if dom:
        out.append(_localise(fam, a, b, _g_domain, BoundaryType.DOMAIN, options, bracket_opts, beyond_evidence, sense))
    if fold:
        bd = _localise(fam, a, b, _g_fold, BoundaryType.FOLD, options, bracket_opts, beyond_evidence, sense)
        out.append(bd)
        lo, hi = bd.before, bd.after
        at_zero = hi is not None and max(abs(lo.max_transverse_real), abs(hi.max_transverse_real)) <= options.floquet.stability_tol
        if stab and hi is not None and ((lo.max_transverse_real < 0) != (hi.max_transverse_real < 0) or at_zero):
            # the stability test changes sign inside the fold's final bracket: one event (the
            # multiplier +1 of the fold), no second localisation
            return out
    if stab:
        bd = _localise(fam, a, b, _g_stability, BoundaryType.STABILITY, options, bracket_opts, beyond_evidence, sense)
        crossing = classify_crossing(np.log(bd.multiplier)) if np.isfinite(bd.multiplier) and bd.multiplier != 0 else "+1"
        if crossing == "+1":
            typ = BoundaryType.FOLD if fold else BoundaryType.BRANCH_POINT
        elif crossing == "-1":
            typ = BoundaryType.PERIOD_DOUBLING
        else:
            typ = BoundaryType.TORUS
        if typ is BoundaryType.FOLD and fold:
            # the same event seen by two test functions: keep the fold's bracket, add the stability evidence
            fb = out.pop()
            bd = replace(fb, evidence=fb.evidence + bd.evidence, multiplier=bd.multiplier,
                         leading_attribution=bd.leading_attribution)
        else:
            bd = replace(bd, type=typ)
        out.append(bd)
    return out


def _point_on_chord(fam, a: ContinuationPoint, b: ContinuationPoint, theta, options, fl_opts):
    """The branch point on the hyperplane normal to the chord a -> b through a + theta (b - a)."""
    ya, yb = a.y, b.y
    chord = yb - ya
    length = float(np.linalg.norm(chord))
    d = chord / length
    y_pred = ya + theta * chord
    n = ya.size - 2
    if options.method == "arclength":
        out, msg = _correct_arclength(fam, y_pred, d, options)
    else:
        out, msg = _correct_natural(fam, y_pred, options)
    if out is None:
        return None, msg
    y, orbit, its, res, rows, conv_on = out
    tangent_p = float("nan")
    if options.method == "arclength":
        if rows is None:
            rows = fam.bordered_rows(y[-1], y[:n], y[n], orbit)
        tangent_p = float(_tangent(rows, chord)[-1])
    pt = _make_point(fam.problem(y[-1]), y[-1], y[:n], y[n], orbit, s=a.arclength + theta * length, tangent_p=tangent_p,
                     iterations=its, residual=res, fl_opts=fl_opts, converged_on=conv_on)
    return pt, msg


def _localise(fam, a, b, g, event, options, bracket_opts, beyond_evidence, sense) -> Boundary:
    """Bracket the zero of ``g`` between ``a`` and ``b`` (bisection with Illinois steps)."""
    lo, hi = a, b
    t_lo, t_hi = 0.0, 1.0
    g_lo, g_hi = g(lo), g(hi)
    length = float(np.linalg.norm(b.y - a.y))
    steps = 0
    side = 0
    evidence = []
    while (t_hi - t_lo) * length > options.bisection_tol and steps < options.max_bisections:
        # Illinois false position, safeguarded to the middle half of the bracket
        t = t_lo + (t_hi - t_lo) * (g_lo / (g_lo - g_hi)) if np.isfinite(g_lo - g_hi) and g_lo != g_hi else 0.5 * (t_lo + t_hi)
        width = t_hi - t_lo
        t = min(max(t, t_lo + 0.02 * width), t_hi - 0.02 * width)
        if steps % 4 == 3:
            t = 0.5 * (t_lo + t_hi)  # a plain bisection step every fourth: the bracket shrinks geometrically
        pt, msg = _point_on_chord(fam, a, b, t, options, bracket_opts)
        steps += 1
        if pt is None:
            evidence.append(f"corrector failed inside the bracket at theta = {t:.6g}: {msg}")
            break
        gv = g(pt)
        if gv == 0:
            lo, hi, t_lo, t_hi, g_lo, g_hi = pt, pt, t, t, gv, gv
            break
        if (gv < 0) == (g_lo < 0):
            lo, t_lo, g_lo = pt, t, gv
            if side == -1:
                g_hi *= 0.5
            side = -1
        else:
            hi, t_hi, g_hi = pt, t, gv
            if side == 1:
                g_lo *= 0.5
            side = 1
    # recompute the final bracket points with the full Floquet options (gates)
    lo = _refresh(fam, lo, options)
    hi = _refresh(fam, hi, options)
    glo, ghi = g(lo), g(hi)
    if np.isfinite(glo) and np.isfinite(ghi) and glo != ghi:
        w = glo / (glo - ghi)
        p_star = lo.parameter + w * (hi.parameter - lo.parameter)
    else:
        p_star = 0.5 * (lo.parameter + hi.parameter)
    # the crossing multiplier: on the side where the leading exponent is larger
    after = hi if hi.max_transverse_real >= lo.max_transverse_real else lo
    lead = after.leading()
    mult = complex(np.exp(after.exponents[lead] * after.period)) if after.exponents.size > 1 else complex("nan")
    lead_att = after.attribution[lead] if after.exponents.size > 1 else ""
    evidence.insert(0, f"{event} test function {glo:+.3e} at p = {lo.parameter:.12g} ({lo.stability}, leading exponent "
                       f"{lo.max_transverse_real:+.6e}) and {ghi:+.3e} at p = {hi.parameter:.12g} ({hi.stability}, leading "
                       f"exponent {hi.max_transverse_real:+.6e})")
    for pt in (lo, hi):
        if pt.gates is not None:
            evidence.append(f"gates at p = {pt.parameter:.12g}: " + ("hold" if pt.gates.hold else "FAILED " + ", ".join(pt.gates.failed))
                            + f" (|mu_trivial - 1| {pt.gates.trivial_distance:.1e}, Liouville {pt.gates.liouville_relative:.1e}, "
                              f"doubling spread {pt.gates.doubling_spread:.1e})")
    beyond_p, beyond_txt = float("nan"), ""
    if event is BoundaryType.FOLD:
        # past the fold: the side of p* away from where the branch lies
        side_sign = 1.0 if (a.parameter - p_star) < 0 else -1.0
        beyond_p = p_star + side_sign * options.beyond * max(1.0, abs(p_star))
        beyond_txt = _beyond_verdict(fam, lo, beyond_p, options)
        if beyond_evidence is not None:
            beyond_txt += "; " + str(beyond_evidence(beyond_p))
    before, aft = (lo, hi) if lo.arclength <= hi.arclength else (hi, lo)
    evidence.insert(1, f"branch points enclosing it: p = {a.parameter:.9g} {a.stability} (leading exponent "
                       f"{a.max_transverse_real:+.6e}, {a.attribution[a.leading()]}), p = {b.parameter:.9g} {b.stability} "
                       f"(leading exponent {b.max_transverse_real:+.6e}, {b.attribution[b.leading()]})")
    return Boundary(type=event, parameter=float(p_star), bracket=(lo.parameter, hi.parameter), before=before, after=aft,
                    side_before=a, side_after=b,
                    multiplier=mult, leading_attribution=lead_att, bisections=steps, beyond_parameter=beyond_p,
                    beyond_verdict=beyond_txt, evidence=tuple(evidence))


def _refresh(fam, pt: ContinuationPoint, options) -> ContinuationPoint:
    """The same point with the Floquet analysis of the continuation points (gates included)."""
    if pt.gates is not None and pt.gates.magnus_steps[1:] == () and options.floquet.check_doubling:
        return _make_point(fam.problem(pt.parameter), pt.parameter, pt.x0, pt.period, pt.orbit, s=pt.arclength,
                           tangent_p=pt.tangent_parameter, iterations=pt.newton_iterations, residual=pt.residual,
                           fl_opts=options.floquet, converged_on=pt.converged_on)
    return pt


def _beyond_verdict(fam, near: ContinuationPoint, p, options) -> str:
    """Shooting at ``p`` (past a fold) from the orbit nearest the fold."""
    prob = fam.problem(p)
    try:
        sh = shoot_periodic_orbit(prob.field, near.x0, near.period, prob.section, shift=prob.shift, tol=options.tol,
                                  max_iter=options.max_newton, rtol=options.rtol, atol=options.atol, magnus_steps=options.magnus_steps)
    except (RuntimeError, ValueError, MmctlInputError) as exc:
        return f"no periodic orbit found near the fold's orbit: {exc}"
    if sh.converged:
        dist = float(np.max(np.abs(sh.x0 - near.x0)))
        return (f"a periodic orbit was found {dist:.3e} (max norm) from the fold's orbit (T = {sh.period:.9g}): "
                "not a fold, or another branch")
    return f"no periodic orbit found near the fold's orbit: shooting from it {sh.message}"


# ----------------------------------------------------------------------------- the closed loop as a family member


def loop_problem(loop, template, *, section: float = 0.0, shift=None, det_min: float = 1e-3, margin_min: float = 1e-3,
                 match_tol: float = 1e-3, domain_samples: int = 64) -> PeriodicProblem:
    """One closed loop as a :class:`PeriodicProblem` (its orbit's phase space, section, attribution, domain).

    Parameters
    ----------
    loop : ClosedLoop
        A PF1/PF2 loop with velocity timing or a traverse exosystem (:class:`~mmctl.analysis.orbits.OrbitSpace`).
    template : array_like, shape (n_full,)
        Full state holding the parameters of the orbit space (the constant exosystem components).
    section : float
        :math:`\\lambda^*` of the Poincaré section.
    shift : array_like, shape (n,), optional
        Whole turns over one period (from an orbit found before; default 0).
    det_min, margin_min : float
        The domain's thresholds (:class:`mmctl.simulate.SimOptions`): the domain margin is
        :math:`\\min_t \\min(|\\det dh_q G| - \\text{det\\_min}, \\text{margin} - \\text{margin\\_min})` over
        ``domain_samples`` points of the orbit.
    match_tol : float
        Attribution tolerance of the designed poles (:func:`~mmctl.analysis.zerodynamics.attribute_eigenvalues`).

    Returns
    -------
    PeriodicProblem
        Attribution: the designed poles of the :math:`\\xi`, tangential and :math:`\\zeta` subsystems
        (3.22)/(3.23) matched by exponent; the rest (one mode on the robot) is the internal
        (zero-dynamics) mode (3.18a).
    """
    from mmctl.analysis.orbits import OrbitSpace
    from mmctl.analysis.zerodynamics import attribute_eigenvalues, designed_poles

    space = OrbitSpace.from_loop(loop, template)
    designed = designed_poles(loop.controller.gains)
    n_internal = space.n - 1 - len(designed)

    def attribute(fl, period):
        exclude = () if fl.trivial_index is None else (fl.trivial_index,)
        labels, _, _ = attribute_eigenvalues(fl.exponents, designed, period=period, tol=match_tol, exclude=exclude)
        rest = [i for i in range(fl.n) if i not in exclude and labels[i] is None]
        rest.sort(key=lambda i: -fl.exponents[i].real)
        out = []
        for i in range(fl.n):
            if i in exclude:
                out.append("phase (trivial multiplier)")
            elif labels[i] is not None:
                out.append(labels[i])
            else:
                out.append("internal (zero dynamics)" if len(rest) <= max(n_internal, 0) else "unattributed")
        return out

    def domain(orbit, period):
        t = np.linspace(0.0, period, domain_samples, endpoint=False)
        sig = loop.controller_signals(space.full(np.asarray(orbit(t)).T))
        det = float(np.min(np.abs(sig.det_task))) - det_min
        mar = float(np.min(sig.margin)) - margin_min
        return (min(det, mar), "det" if det < mar else "margin")

    return PeriodicProblem(field=space.field, section=space.section_function(section),
                           shift=None if shift is None else np.asarray(shift, dtype=float), attribute=attribute, domain=domain)


def loop_family_orbits(loop_of: Callable, p_start: float, x0_full, *, sim_options=None, section: float = 0.0,
                       orbit_options=None, parameter_name: str = "p", start=None):
    """Everything :func:`continue_orbit` needs for a family of closed loops ``loop_of(p)``.

    Finds the orbit at ``p_start`` with :func:`~mmctl.analysis.orbits.analyze_orbit` (transient
    from ``x0_full``, Poincaré returns, shooting), then builds the members as :func:`loop_problem`
    with the same orbit space, section and whole-turn shift.

    Parameters
    ----------
    loop_of : callable
        ``loop_of(p) -> ClosedLoop``.
    p_start : float
    x0_full : array_like, shape (n_full,)
        Initial state of the transient at ``p_start``.
    sim_options : SimOptions, optional
        The transient's integration and the domain thresholds.
    section : float
    orbit_options : OrbitOptions, optional
    start : OrbitAnalysis, optional
        The orbit at ``p_start`` when already found (not searched again).

    Returns
    -------
    problem_of : callable
        ``problem_of(p) -> PeriodicProblem``.
    start : OrbitAnalysis
        The orbit at ``p_start`` (its ``x0`` and ``period`` start the continuation).
    beyond_evidence : callable
        ``beyond_evidence(p) -> str``: the zero dynamics' return map at ``p`` (with the nominal
        model: no fixed point = no orbit), for the boundaries' evidence.

    Raises
    ------
    MmctlInputError
        When there is no periodic orbit at ``p_start`` (the verdict says why).
    """
    from mmctl.analysis.orbits import OrbitOptions, analyze_orbit
    from mmctl.analysis.zerodynamics import internal_return_map
    from mmctl.simulate import SimOptions

    sim = sim_options or SimOptions()
    options = orbit_options or OrbitOptions(section=section)
    if start is None:
        start = analyze_orbit(loop_of(p_start), np.asarray(x0_full, dtype=float), sim_options=sim, options=options)
    if not start.has_orbit:
        raise MmctlInputError("continuation.start", f"no periodic orbit at {parameter_name} = {p_start:g} to start from: {start.verdict}")
    template = start.space.template.copy()
    shift = start.space.lap_shift(np.asarray(start.shooting.orbit(start.period)) - start.x0)

    def problem_of(p):
        return loop_problem(loop_of(p), template, section=options.section, shift=shift, det_min=sim.det_min,
                            margin_min=sim.margin_min)

    def beyond_evidence(p) -> str:
        loop = loop_of(p)
        if not loop.matched:
            return "zero-dynamics return map not used (the controller's model differs from the plant)"
        try:
            imap = internal_return_map(loop.controller, w=template[9:], section=options.section)
        except (RuntimeError, MmctlInputError, np.linalg.LinAlgError) as exc:
            return f"zero-dynamics return map not available: {exc}"
        if imap.fixed_points:
            return f"the zero dynamics' return map has {len(imap.fixed_points)} fixed point(s): " + imap.explanation
        return ("no periodic orbit: the zero dynamics' return map has no fixed point (the base heading rotates relative to "
                f"the path by {imap.relative_rotation:+.4f} turns per lap)")

    return problem_of, start, beyond_evidence
