"""Zero dynamics of the path-following output (Lemma 3.2.1, Appendix B) and the internal mode.

Two things, all numerical:

1. :func:`zero_dynamics` -- the output-zeroing set :math:`Z = \\{y_{PF} = 0\\}` (3.12) and
   the zero-dynamics manifold :math:`Z^*` (3.13), its largest controlled-invariant
   subset, by the zero-dynamics (structure) algorithm of Appendix B evaluated at sampled
   points: ranks of the constraint Jacobians give :math:`\\dim Z = 5` and
   :math:`\\dim Z^* = 1`; the zeroing input :math:`u^* = -A_{PF}^{-1} b_{PF}` makes
   :math:`f^* = 0` on :math:`Z^*` (equilibria); the closed-loop Jacobian there has the
   designed poles and the eigenvalue 0 of the zero dynamics (minimum phase, not
   strictly: Lemma 3.2.1).
2. :func:`internal_return_map` -- the zero dynamics while MOVING along the path
   (Remarks 3.2.1, 3.2.2): with :math:`\\xi = 0`, :math:`\\zeta = 0` and the reference
   tracked, only :math:`(\\eta_1, z) = (\\lambda^*, \\theta_h)` evolve (3.18a), and one lap
   of the path is a circle map :math:`\\theta_h \\mapsto P(\\theta_h)`.  Its fixed points are
   the closed loop's periodic orbits, :math:`P'` their internal multiplier, and without a
   fixed point the base heading rotates relative to the path: no periodic orbit
   (quasi-periodic motion, rotation number).  On the path the arm is a rigid stick of
   length :math:`L = \\ell_1 + \\ell_2` and the base is towed like a trailer; for a circle of
   radius :math:`R` the internal exponents are :math:`\\pm|\\dot\\lambda|\\sqrt{(R/L)^2 - 1}`
   for :math:`L < R` (:func:`trailer_circle_exponents`) and there is no orbit for
   :math:`L > R`.  In general the towed heading obeys a Riccati equation in
   :math:`\\tan(\\theta_h/2)`, so the lap map is a Möbius map of the heading circle (the
   "bicycle monodromy"): hyperbolic (an attracting and a repelling orbit, multipliers
   :math:`\\mu` and :math:`1/\\mu`), parabolic (the border) or elliptic (no orbit).  The
   map is the same for any timing law along the path, so the multiplier per lap depends
   on the path and :math:`L` only; the exponent is its logarithm over the lap time.
   (For ovals of area at least :math:`\\pi L^2` the map is hyperbolic: Menzin's
   conjecture, proved by Levi & Tabachnikov, Experiment. Math. 18 (2009).)

The domain along a run (:func:`~mmctl.analysis.domain.domain_along_run`) and the attribution
of eigenvalues to the designed poles (:mod:`mmctl.analysis.attribution`) live in modules of
their own; they are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import integrate, interpolate

from mmctl import model, progress
from mmctl.analysis.attribution import attribute_eigenvalues, designed_poles
from mmctl.analysis.domain import DomainReport, domain_along_run, singular_set_distance
from mmctl.analysis.floquet import central_difference_jacobian
from mmctl.closedloop import ClosedLoop
from mmctl.control.protocol import KnownPathController
from mmctl.errors import MmctlInputError
from mmctl.outputs import CircleOutput, KnownPathOutput

__all__ = [
    "on_path_state",
    "InternalFixedPoint",
    "InternalReturnMap",
    "internal_return_map",
    "internal_fixed_point",
    "trailer_circle_exponents",
    "internal_exponent_sweep",
    "ZeroDynamicsResult",
    "zero_dynamics",
    "singular_set_distance",
    "DomainReport",
    "domain_along_run",
    "designed_poles",
    "attribute_eigenvalues",
]

TWO_PI = 2.0 * math.pi


# ----------------------------------------------------------------------------- helpers


def _known_path_controller(loop_or_controller):
    """The PF1/PF2 controller of a ClosedLoop (or the controller itself), checked by
    :func:`_require_known_path`."""
    controller = loop_or_controller.controller if isinstance(loop_or_controller, ClosedLoop) else loop_or_controller
    _require_known_path(controller)
    return controller


def _require_known_path(controller) -> None:
    """Z, Z* and the internal map are those of PF1/PF2 on a known path (Sec. 3.2-3.4)."""
    if not (isinstance(controller, KnownPathController) and isinstance(controller.output_map, KnownPathOutput)):
        raise MmctlInputError(
            "controller.kind",
            f"the zero-dynamics analysis is for PF1/PF2 on a known path; {type(controller).__name__} with "
            f"{type(controller.output_map).__name__} follows an estimated path (Ch. 4)",
        )


def _reference_rate(controller, sig, w):
    """:math:`\\eta_2` on the orbit: the speed reference (velocity) or :math:`QSw` (position)."""
    timing = controller.timing
    if timing.tracks_velocity:
        return np.asarray(sig.reference, dtype=float)
    return np.einsum("j,...j->...", timing.Q @ timing.S, w) * np.ones_like(sig.reference)


def on_path_state(controller, lam, theta_h, w, *, curve=None) -> np.ndarray:
    """Closed-loop state on the path-following manifold (batched over ``lam``, ``theta_h``).

    The end effector at :math:`\\sigma(\\lambda)`, the arm straight and aligned with the base
    (:math:`y_3 = y_4 = 0`, i.e. :math:`\\theta_2 = 0`, :math:`\\theta_1 = \\theta_h`), and the
    velocity of the orbit (3.17): :math:`v = A_{PF}(q)^{-1}(0, \\eta_2^{ref}, 0, 0)`
    (:math:`\\xi_2 = 0`, :math:`\\zeta_3 = \\zeta_4 = 0`).  Uses the controller's nominal model.

    Parameters
    ----------
    controller : PathFollowingController
    lam, theta_h : array_like, shape (...)
    w : array_like, shape (r,)
        Exosystem state (a parameter here).
    curve : ClosedCurve, optional
        The path (default ``controller.output_map.curve``; pass it in loops).

    Returns
    -------
    ndarray, shape (..., 9 + r)
    """
    lam, theta_h = np.broadcast_arrays(np.asarray(lam, dtype=float), np.asarray(theta_h, dtype=float))
    w = np.broadcast_to(np.asarray(w, dtype=float), lam.shape + (controller.n_states,))
    L = controller.params.l1 + controller.params.l2
    curve = controller.output_map.curve if curve is None else curve
    sigma = curve.derivatives(lam)[0]
    # (3.15), (3.16) with zeta = 0: theta2 = 0, theta1 = theta_h, base = sigma - L e_h
    q = np.stack(
        [theta_h, np.zeros_like(lam), sigma[..., 0] - L * np.cos(theta_h), sigma[..., 1] - L * np.sin(theta_h), theta_h],
        axis=-1,
    )
    sig = controller.evaluate(q, np.zeros(lam.shape + (4,)), w)
    r = _reference_rate(controller, sig, w)
    rhs = np.stack([np.zeros_like(r), r, np.zeros_like(r), np.zeros_like(r)], axis=-1)
    # (3.17): v = A_PF^{-1} (xi2, eta2, zeta3, zeta4)
    v = np.linalg.solve(sig.decoupling, rhs[..., None])[..., 0]
    return np.concatenate([q, v, w], axis=-1)


# ----------------------------------------------------------------------------- internal map


@dataclass(frozen=True)
class InternalFixedPoint:
    """A fixed point of the internal return map: a periodic orbit of the closed loop.

    Attributes
    ----------
    theta_h : float
        Base heading at the section.
    turns : int
        Whole turns of the base heading per lap.
    hitch : float
        Base heading relative to the path tangent at the section [rad], in (-π, π].
    multiplier : float
        :math:`P'(\\theta_h)`.
    exponent : float
        :math:`\\log|P'|/T_{lap}` [1/s]: the internal Floquet exponent.
    lap_time : float
    stable : bool
    """

    theta_h: float
    turns: int
    hitch: float
    multiplier: float
    exponent: float
    lap_time: float
    stable: bool


@dataclass(frozen=True)
class InternalReturnMap:
    """One lap of the zero dynamics on the path as a circle map of the base heading.

    Attributes
    ----------
    section : float
        :math:`\\lambda^*` of the section.
    theta0 : ndarray, shape (N,)
        Grid of base headings at the section.
    advance : ndarray, shape (N,)
        :math:`P(\\theta_0) - \\theta_0` [rad].
    lap_time : ndarray, shape (N,)
        Time for the lap from each start.
    winding : int
        Turns of the path's tangent per lap (+1 counter-clockwise, -1 clockwise).
    fixed_points : tuple of InternalFixedPoint
    rotation_number : float
        Mean turns of the base heading per lap (:math:`\\lim (P^k(\\theta)-\\theta)/(2\\pi k)`).
    relative_rotation : float
        ``rotation_number - winding``: turns of the heading RELATIVE TO THE PATH TANGENT
        per lap (0 on a periodic orbit).
    classification : str
        ``"hyperbolic"`` (an attracting and a repelling orbit), ``"elliptic"`` (no
        fixed point: quasi-periodic or resonant motion), ``"parabolic"`` (a double
        fixed point), or ``"other"``.
    arm_length : float
    explanation : str
    """

    section: float
    theta0: np.ndarray
    advance: np.ndarray
    lap_time: np.ndarray
    winding: int
    fixed_points: tuple
    rotation_number: float
    relative_rotation: float
    classification: str
    arm_length: float
    explanation: str

    @property
    def stable_fixed_point(self) -> InternalFixedPoint | None:
        """The attracting fixed point (the orbit the closed loop settles on), if any."""
        st = [fp for fp in self.fixed_points if fp.stable]
        return min(st, key=lambda fp: fp.exponent) if st else None

    def frame(self) -> pd.DataFrame:
        """The map on its grid: ``theta0, advance, advance_turns, lap_time``."""
        return pd.DataFrame({
            "theta0": self.theta0,
            "advance": self.advance,
            "advance_turns": self.advance / TWO_PI,
            "lap_time": self.lap_time,
        })


class _InternalField:
    """:math:`d(\\theta_h, t)/d\\lambda` of the zero dynamics on the path (3.18a), batched."""

    def __init__(self, controller, w):
        self.controller = controller
        self.w = np.asarray(w, dtype=float)
        self.curve = controller.output_map.curve

    def rates(self, lam, theta_h):
        """``(dlam/dt, dtheta_h/dt)`` on the path at ``(lam, theta_h)`` (batched)."""
        x = on_path_state(self.controller, lam, theta_h, self.w, curve=self.curve)
        q, v = x[..., :5], x[..., 5:9]
        pdot = model.end_effector_velocity(q, v, self.controller.params)
        d1 = self.curve.derivatives(np.broadcast_to(lam, theta_h.shape))[1]
        # on the path the closest-point rate is <sigma', pdot> / ||sigma'||^2 (ERRATA 5, p = sigma)
        lam_dot = np.einsum("...i,...i->...", d1, pdot) / np.einsum("...i,...i->...", d1, d1)
        return lam_dot, v[..., 3]

    def __call__(self, lam, y):
        n = y.size // 2
        th = y[:n]
        lam_dot, th_dot = self.rates(np.full(n, lam), th)
        return np.concatenate([th_dot / lam_dot, 1.0 / lam_dot])

    def with_sensitivity(self, lam, y, sign, lam_mirror, delta=1e-5):
        """States ``(theta (m), t (m), log P' (m))`` of m laps, forward (``sign`` +1) or backward (-1).

        A backward lap runs at :math:`\\lambda = \\lambda_{mirror} - \\lambda'` with the rates
        negated (the inverse map).  ``log P'`` by central differences of
        :math:`d\\theta/d\\lambda`; all 3m states in one batched call.
        """
        m = y.size // 3
        th = y[:m]
        lam_i = np.where(sign > 0, lam, lam_mirror - lam)
        lam3 = np.concatenate([lam_i, lam_i, lam_i])
        lam_dot, th_dot = self.rates(lam3, np.concatenate([th, th + delta, th - delta]))
        g = th_dot / lam_dot
        return np.concatenate([sign * g[:m], sign / lam_dot[:m], sign * (g[m:2 * m] - g[2 * m:]) / (2 * delta)])


def _lap(fieldfun, section, direction, y0, rtol, atol):
    sol = integrate.solve_ivp(fieldfun, (section, section + direction * TWO_PI), y0, method="DOP853", rtol=rtol, atol=atol)
    if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
        raise RuntimeError(f"integration of the internal dynamics failed: {sol.message}")
    return sol.y[:, -1]


def _lap_direction(f, section):
    lam_dot0, _ = f.rates(np.array([section]), np.array([0.0]))
    if not (np.isfinite(lam_dot0[0]) and abs(lam_dot0[0]) > 1e-12):
        raise MmctlInputError("timing", "the reference does not move the end effector along the path (zero rate): no lap")
    return 1.0 if lam_dot0[0] > 0 else -1.0


def _newton_fixed_points(f, section, direction, cand, turns, sign, rtol, atol):
    """Newton on :math:`P(\\theta) - \\theta - 2\\pi k = 0` for several candidates at once.

    ``sign`` +1: the lap forwards (for attracting fixed points); -1: backwards, the inverse
    map, whose fixed points are the same and attract where those of P repel.  P' from the
    variational equation.  Returns a list of :class:`InternalFixedPoint` (converged ones).
    """
    end = section + direction * TWO_PI

    def laps(thetas):
        m = thetas.size
        # log P' is integrated from central differences (noise ~1e-10): an absolute tolerance
        # below that noise would only shrink the steps (it did, to 10^4 per lap, at P' = 1)
        tol_abs = np.concatenate([np.full(2 * m, atol), np.full(m, max(atol, 1e-8))])
        sol = integrate.solve_ivp(
            lambda lam, y: f.with_sensitivity(lam, y, sign, section + end),
            (section, end), np.concatenate([thetas, np.zeros(2 * m)]), method="DOP853", rtol=rtol, atol=tol_abs,
        )
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            raise RuntimeError(f"integration of the internal dynamics failed: {sol.message}")
        y = sol.y[:, -1]
        return y[:m] - thetas, y[2 * m:], np.abs(y[m:2 * m])

    th = np.asarray(cand, dtype=float).copy()
    turns = np.asarray(turns, dtype=int)
    kk = turns * sign
    for _ in range(20):
        D, logd, T_lap = laps(th)
        resid = D - TWO_PI * kk
        slope1 = np.exp(logd) - 1.0
        # a double fixed point (P' = 1) converges only linearly: accept it at 1e-8
        done = (np.abs(resid) < 1e-10) | ((np.abs(slope1) < 1e-3) & (np.abs(resid) < 1e-8))
        step = np.clip(resid / np.where(slope1 == 0.0, 1e-300, slope1), -0.5, 0.5)
        if np.all(done) or np.max(np.abs(step)) < 1e-12:
            break
        th = th - np.where(done, 0.0, step)
    d1 = f.curve.derivatives(np.array(section))[1]
    psi = math.atan2(direction * d1[1], direction * d1[0])
    fixed = []
    for root, k, lg, tl, res, sg in zip(th, turns, logd, T_lap, resid, sign):
        if abs(res) > 1e-8:
            continue
        lg = lg * sg  # log P' = -log (P^{-1})'
        fixed.append(InternalFixedPoint(
            theta_h=float(np.mod(root, TWO_PI)), turns=int(k), hitch=float(model.wrap_angle(root - psi)),
            multiplier=float(math.exp(lg)), exponent=float(lg / tl), lap_time=float(tl), stable=bool(lg < 0),
        ))
    return fixed


def internal_fixed_point(loop, theta_h: float, *, w=None, section: float = 0.0, turns: int | None = None,
                         rtol: float = 1e-11, atol: float = 1e-12) -> InternalFixedPoint | None:
    """The attracting fixed point of the internal return map near the base heading ``theta_h``.

    A cheap version of :func:`internal_return_map` for a start already near the orbit
    (e.g. a Poincaré return of the closed loop): Newton on the lap map only.  ``turns``
    defaults to the path's winding (+1 counter-clockwise).  Returns None without convergence.
    """
    controller = _known_path_controller(loop)
    w = controller.initial_state if w is None else np.asarray(w, dtype=float)
    f = _InternalField(controller, w)
    direction = _lap_direction(f, section)
    k = int(round(direction * f.curve.orientation)) if turns is None else int(turns)
    fps = _newton_fixed_points(f, section, direction, [theta_h], [k], np.array([1.0]), rtol, atol)
    return fps[0] if fps else None


def internal_return_map(loop, *, w=None, section: float = 0.0, n_grid: int = 128, rtol: float = 1e-11, atol: float = 1e-12) -> InternalReturnMap:
    """The internal (zero-dynamics) return map of one lap of the path, and its fixed points.

    Parameters
    ----------
    loop : ClosedLoop
        A PF1/PF2 loop (its controller's nominal model and path; a PF1/PF2 controller is accepted too).
    w : array_like, shape (r,), optional
        Exosystem state (default the timing law's :math:`w_0`).  With position timing
        only the rate :math:`QSw` matters.
    section : float
        :math:`\\lambda^*` of the section.
    n_grid : int
        Starting headings sampled (all integrated together as one batched ODE); without a
        fixed point the map is resampled on twice as many for the rotation number.

    Returns
    -------
    InternalReturnMap

    Notes
    -----
    On the orbit manifold (:math:`\\xi = 0`, :math:`\\zeta = 0`, tracking), Eq. (3.18a):
    :math:`\\dot z = e_4^T A_{PF}(q)^{-1}(0, \\eta_2^{ref}, 0, 0)` with
    :math:`q = \\tilde T(\\xi_1 = 0, \\eta_1, \\zeta = 0, z)` (3.15)-(3.16), and
    :math:`\\dot\\eta_1 = \\dot\\lambda^*`; integrated in :math:`\\lambda` over one lap.  The fixed
    points' multipliers come from :math:`\\log P' = \\int \\partial_\\theta (d\\theta/d\\lambda)\\,d\\lambda`.
    """
    controller = _known_path_controller(loop)
    w = controller.initial_state if w is None else np.asarray(w, dtype=float)
    f = _InternalField(controller, w)
    L = controller.params.l1 + controller.params.l2
    direction = _lap_direction(f, section)
    curve = f.curve
    winding = int(round(direction * curve.orientation))
    theta0 = np.arange(n_grid) * (TWO_PI / n_grid)
    y = _lap(f, section, direction, np.concatenate([theta0, np.zeros(n_grid)]), rtol, atol)
    advance, lap_time = y[:n_grid] - theta0, np.abs(y[n_grid:])

    # periodic interpolant of the advance for the rotation number and the root brackets
    spline = interpolate.CubicSpline(np.append(theta0, TWO_PI), np.append(advance, advance[0]), bc_type="periodic")

    # candidates: sign changes of the interpolated advance minus whole turns, and tangencies
    # (a double fixed point, L = R on a circle) where it touches a whole turn without crossing
    fine = np.linspace(0.0, TWO_PI, 16 * n_grid + 1)
    vals = spline(fine)
    slope = spline.derivative()
    cand, turns = [], []
    for k in range(int(math.floor(vals.min() / TWO_PI)), int(math.ceil(vals.max() / TWO_PI)) + 1):
        d = vals - TWO_PI * k
        found = []
        for i in np.flatnonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0):
            found.append(fine[i] - d[i] * (fine[i + 1] - fine[i]) / (d[i + 1] - d[i]))
        if not found and np.min(np.abs(d)) < 1e-6:
            found.append(fine[int(np.argmin(np.abs(d)))])
        # merge candidates closer than a grid step (a tangency crossed twice, or noise)
        merged = []
        for c in sorted(found):
            if merged and abs(c - merged[-1]) < TWO_PI / n_grid:
                continue
            merged.append(c)
        if len(merged) > 1 and abs(merged[0] + TWO_PI - merged[-1]) < TWO_PI / n_grid:
            merged.pop()
        cand += merged
        turns += [k] * len(merged)
    fixed = []
    if cand:
        th = np.array(cand)
        # attracting candidates (P' < 1) on P, repelling ones on the inverse map
        sign = np.where(1.0 + slope(th) < 1.0, 1.0, -1.0)
        fixed = _newton_fixed_points(f, section, direction, th, turns, sign, rtol, atol)
    # de-duplicate (a root found from two brackets)
    uniq = []
    for fp in sorted(fixed, key=lambda fp: fp.theta_h):
        if not any(abs(model.wrap_angle(fp.theta_h - u.theta_h)) < 1e-7 and fp.turns == u.turns for u in uniq):
            uniq.append(fp)
    fixed = tuple(uniq)

    # rotation number: the turns of a fixed point if there is one (a circle homeomorphism with a
    # fixed point of P - 2 pi k has rotation number k); else by iterating the interpolated lift
    if fixed:
        rho = float(fixed[0].turns)
    else:
        # no fixed point: resample finer, the rotation number comes from the interpolated map
        n2 = 2 * n_grid
        theta2 = np.arange(n2) * (TWO_PI / n2)
        y2 = _lap(f, section, direction, np.concatenate([theta2, np.zeros(n2)]), rtol, atol)
        theta0, advance, lap_time = theta2, y2[:n2] - theta2, np.abs(y2[n2:])
        spline = interpolate.CubicSpline(np.append(theta0, TWO_PI), np.append(advance, advance[0]), bc_type="periodic")
        th, n_skip, n_iter = 0.0, 200, 4000
        for _ in range(n_skip):
            th = th + float(spline(np.mod(th, TWO_PI)))
        th0 = th
        for _ in range(n_iter):
            th = th + float(spline(np.mod(th, TWO_PI)))
        rho = (th - th0) / (TWO_PI * n_iter)
    rel = rho - winding
    if len(fixed) >= 2 and any(fp.stable for fp in fixed) and any(not fp.stable for fp in fixed):
        cls = "hyperbolic"
    elif len(fixed) == 0:
        cls = "elliptic"
    elif len(fixed) == 1:
        cls = "parabolic"
    else:
        cls = "other"
    if fixed:
        st = [fp for fp in fixed if fp.stable]
        parts = [
            f"{'attracting' if fp.stable else 'repelling'} orbit at theta_h = {fp.theta_h:.6f} rad "
            f"(hitch angle {fp.hitch:+.4f} rad to the path tangent), internal exponent {fp.exponent:+.6f} 1/s "
            f"(multiplier {fp.multiplier:.6g})"
            for fp in fixed
        ]
        expl = f"the internal return map of one lap has {len(fixed)} fixed point(s): " + "; ".join(parts)
        if cls == "parabolic":
            expl += ("; a double (tangent) fixed point: the orbit is at the border of existence "
                     "(on a circle L = R, hitch angle -pi/2), with a zero internal exponent")
        if not st:
            expl += "; none attracts: the closed loop does not settle on an orbit"
    else:
        lo, hi = advance.min() / TWO_PI, advance.max() / TWO_PI
        expl = (
            f"no periodic orbit: over one lap the base heading advances by between {lo:.4f} and {hi:.4f} turns "
            f"(whatever its start), never a whole number, so the return map of the base heading has no fixed point; "
            f"the heading rotates relative to the path tangent by {rel:+.4f} turns per lap "
            f"(rotation number {rho:.6f}): the motion is quasi-periodic (or resonant), not periodic"
        )
    return InternalReturnMap(
        section=float(section), theta0=theta0, advance=advance, lap_time=lap_time, winding=winding,
        fixed_points=fixed, rotation_number=float(rho), relative_rotation=float(rel), classification=cls,
        arm_length=float(L), explanation=expl,
    )


def trailer_circle_exponents(radius: float, arm_length: float, rate: float) -> tuple[float, float] | None:
    """Closed-form internal exponents on a circle: :math:`\\mp|\\dot\\lambda|\\sqrt{(R/L)^2 - 1}`.

    The towed base ("trailer"): with the hitch angle :math:`\\varphi = \\theta_h - \\psi`
    (:math:`\\psi` the path tangent's direction) and end-effector speed :math:`s = R|\\dot\\lambda|`,
    :math:`\\dot\\varphi = -(s/L)\\sin\\varphi - s/R`; equilibria :math:`\\sin\\varphi^* = -L/R` exist
    iff :math:`L < R`, with exponents :math:`-(s/L)\\cos\\varphi^*`.

    Returns ``(stable, unstable)`` or None when :math:`L \\ge R` (no orbit).
    """
    if arm_length >= radius:
        return None
    s = math.sqrt((radius / arm_length) ** 2 - 1.0) * abs(rate)
    return (-s, s)


def internal_exponent_sweep(loop, arm_lengths, *, section: float = 0.0, n_grid: int = 64) -> pd.DataFrame:
    """Internal exponent of the orbit vs total arm length :math:`L = \\ell_1 + \\ell_2`.

    The loop is rebuilt at each length by :meth:`mmctl.closedloop.ClosedLoop.with_robot`
    (plant and controller model); the ratio :math:`\\ell_1/\\ell_2` of the controller's model
    is kept (on the path only :math:`L` matters: the arm is straight).  Columns: ``L, l1, l2,
    classification, stable_exponent, unstable_exponent, rotation_number, relative_rotation,
    hitch_stable, closed_form_stable`` (circles only).

    Parameters
    ----------
    loop : ClosedLoop
        A PF1/PF2 loop.
    arm_lengths : array_like of float
    """
    _known_path_controller(loop)
    rows = []
    nominal = loop.controller.params
    ratio = nominal.l1 / (nominal.l1 + nominal.l2)
    arm_lengths = list(arm_lengths)
    for i, L in enumerate(arm_lengths):
        progress.report("internal exponent vs arm length", i, len(arm_lengths), "lengths")
        L = float(L)
        if not (L > 0 and math.isfinite(L)):
            raise MmctlInputError("arm_lengths", f"arm lengths must be positive, got {L!r}")
        l1, l2 = ratio * L, (1.0 - ratio) * L
        ctrl = loop.with_robot(l1=l1, l2=l2).controller
        imap = internal_return_map(ctrl, section=section, n_grid=n_grid)
        st = [fp for fp in imap.fixed_points if fp.stable]
        un = [fp for fp in imap.fixed_points if not fp.stable]
        closed = float("nan")
        if isinstance(ctrl.output_map, CircleOutput):
            rate = float(_reference_rate(ctrl, ctrl.evaluate(np.zeros(5), np.zeros(4), ctrl.initial_state), ctrl.initial_state))
            ce = trailer_circle_exponents(ctrl.output_map.radius, L, rate)
            closed = ce[0] if ce else float("nan")
        rows.append({
            "L": L, "l1": l1, "l2": l2, "classification": imap.classification,
            "stable_exponent": st[0].exponent if st else float("nan"),
            "unstable_exponent": un[0].exponent if un else float("nan"),
            "rotation_number": imap.rotation_number, "relative_rotation": imap.relative_rotation,
            "hitch_stable": st[0].hitch if st else float("nan"),
            "closed_form_stable": closed,
        })
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- Z and Z*


@dataclass(frozen=True)
class ZeroDynamicsResult:
    """Numerical check of Lemma 3.2.1 near the path point :math:`\\sigma(\\lambda_0)`.

    Attributes
    ----------
    lam0 : float
        :math:`\\eta_1 = \\varpi = \\lambda_0` on :math:`Z` (the thesis takes :math:`y_{PF} = 0`).
    points : pandas.DataFrame
        One row per sampled point of :math:`Z^*`: ``theta_h, theta1, theta2, xb, yb``,
        ``output_residual`` (:math:`\\|y_{PF} - (0, \\lambda_0, 0, 0)\\|`), ``rank_dh``
        (rank of :math:`d y_{PF}`), ``dim_Z``, ``rank_constraints`` (rank of
        :math:`d(y_{PF}, \\dot y_{PF})`), ``dim_Zstar``, ``rank_decoupling`` (rank of
        :math:`L_gL_f y_{PF} = A_{PF}`), ``f_star_norm`` (:math:`\\|f^*\\|` with the zeroing
        input: 0 at an equilibrium), ``jacobian_on_Zstar`` (:math:`\\|J t^*\\|`, the
        closed-loop Jacobian on the tangent of :math:`Z^*`).
    dim_Z, dim_Zstar : int
    equilibria : bool
        :math:`\\max\\|f^*\\| \\le` tolerance on :math:`Z^*`.
    closed_curve : bool
        The sampled :math:`Z^*` closes after one turn of :math:`\\theta_h` (diffeomorphic to :math:`S^1`).
    spectrum : pandas.DataFrame
        Eigenvalues of the closed-loop Jacobian at a point of :math:`Z^*` with the
        reference at rest: ``real, imag, attribution``.
    restricted_spectrum : ndarray
        Eigenvalue(s) of the Jacobian restricted to :math:`TZ^*` (the zero dynamics).
    findings : list of str
    """

    lam0: float
    points: pd.DataFrame
    dim_Z: int
    dim_Zstar: int
    equilibria: bool
    closed_curve: bool
    spectrum: pd.DataFrame
    restricted_spectrum: np.ndarray
    findings: list = field(default_factory=list)


def _rank(A, tol=1e-8):
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > tol * max(1.0, s[0] if s.size else 1.0)))


def _fd(fun, x, h=1e-6):
    """Central-difference Jacobian of a batched ``fun(X) -> (..., m)`` at ``x`` (n,), absolute step ``h``
    (:func:`mmctl.analysis.floquet.central_difference_jacobian`, one batched call)."""
    return central_difference_jacobian(lambda t, X: fun(X), 0.0, x, rel_step=h)


def zero_dynamics(loop, *, lam0: float = 0.0, n_points: int = 16, tol: float = 1e-8) -> ZeroDynamicsResult:
    """The output-zeroing set :math:`Z` (3.12) and the zero-dynamics manifold :math:`Z^*` (3.13), numerically.

    The zero-dynamics algorithm (Appendix B) on the control-affine plant
    :math:`\\dot q = G(q)v`, :math:`\\dot v = \\tau` with output :math:`y_{PF}` (3.11):

    * :math:`Z_0 = \\{y_{PF} = 0\\}`: points found by Newton from the path (for each
      :math:`\\theta_h`), :math:`\\dim Z = 9 - \\operatorname{rank} dy_{PF}`;
    * :math:`y_{PF}` has relative degree 2 (:math:`L_g y_{PF} = 0`), so
      :math:`Z_1 = Z_0 \\cap \\{\\dot y_{PF} = A_{PF}(q)v = 0\\}`,
      :math:`\\dim Z_1 = 9 - \\operatorname{rank} d(y_{PF}, \\dot y_{PF})`;
    * :math:`L_gL_f y_{PF} = A_{PF}` is non-singular on :math:`Z_1`, so the zeroing input
      :math:`u^* = -A_{PF}^{-1} b_{PF}(q, v)` is unique and the algorithm stops:
      :math:`Z^* = Z_1`.  On :math:`Z^*` (:math:`v = 0`) :math:`f^* = (G v, u^*) = 0`.

    The closed-loop Jacobian is evaluated at :math:`Z^*` with the reference at rest
    (velocity timing :math:`w = 0`; position timing :math:`w = (\\lambda_0/Q_1, 0)`): the
    designed poles, and 0 for the zero dynamics along :math:`Z^*` (plus 0 for the
    uncontrolled position :math:`\\eta_1` under velocity timing).

    Parameters
    ----------
    loop : ClosedLoop
    lam0 : float
        The path point of :math:`Z` (the thesis's :math:`y_{PF} = 0` means :math:`\\varpi = 0`).
    n_points : int
        Samples of :math:`\\theta_h` over one turn.
    tol : float
        Rank and residual tolerance.
    """
    ctrl = loop.controller
    _require_known_path(ctrl)
    params = ctrl.params
    r = ctrl.n_states
    timing = ctrl.timing
    if timing.tracks_velocity:
        w_rest = np.zeros(r)
    else:
        w_rest = np.zeros(r)
        q1 = timing.Q[0] if timing.Q.size else 0.0
        if q1 != 0:
            w_rest[0] = lam0 / q1
    target = np.array([0.0, lam0, 0.0, 0.0])

    def y_pf(Xqv):
        q, v = Xqv[..., :5], Xqv[..., 5:9]
        sig = ctrl.evaluate(q, v, np.broadcast_to(w_rest, q.shape[:-1] + (r,)))
        eta1 = model.wrap_angle(sig.eta[..., 0] - lam0) + lam0
        return np.stack([sig.xi[..., 0], eta1, sig.zeta[..., 0], sig.zeta[..., 1]], axis=-1)

    def constraints(Xqv):
        q, v = Xqv[..., :5], Xqv[..., 5:9]
        sig = ctrl.evaluate(q, v, np.broadcast_to(w_rest, q.shape[:-1] + (r,)))
        ydot = np.einsum("...ij,...j->...i", sig.decoupling, v)
        return np.concatenate([y_pf(Xqv) - target, ydot], axis=-1)

    rows = []
    thetas = np.arange(n_points) * (TWO_PI / n_points)
    J_first = None
    x_first = None
    for th in thetas:
        # Newton on y_PF(q) = target for (theta1, theta2, xb, yb) at fixed theta_h, from the path
        x = on_path_state(ctrl, lam0, th, w_rest)[:9].copy()
        x[5:9] = 0.0
        x[0] += 0.05
        x[2] += 0.05  # start off Z: the Newton solve must find it
        for _ in range(30):
            res = y_pf(x[None])[0] - target
            if np.max(np.abs(res)) < 1e-13:
                break
            Jq = _fd(y_pf, x)[:, [0, 1, 2, 3]]
            x[[0, 1, 2, 3]] -= np.linalg.solve(Jq, res)
        res = y_pf(x[None])[0] - target
        Jy = _fd(y_pf, x)
        Jc = _fd(constraints, x)
        sig = ctrl.evaluate(x[:5], x[5:9], w_rest)
        rank_dh, rank_c, rank_dec = _rank(Jy, tol), _rank(Jc, tol), _rank(sig.decoupling, tol)
        # zeroing input u* = -A^{-1} b_PF(q, v): b_PF = v_aux - A tau (ERRATA: drift with a minus)
        b_pf = sig.v_aux - sig.decoupling @ sig.tau
        u_star = -np.linalg.solve(sig.decoupling, b_pf)
        f_star = np.concatenate([model.kinematic_matrix(x[:5]) @ x[5:9], u_star])
        # closed-loop Jacobian at rest (w a parameter) and its action on the tangent of Z*
        full = np.concatenate([x, w_rest])

        def cl(X):
            Xf = np.concatenate([X, np.broadcast_to(w_rest, X.shape[:-1] + (r,))], axis=-1)
            return loop.vector_field(0.0, Xf)[..., :9]

        J = _fd(cl, full[:9])
        # tangent of Z*: the null space of the constraint Jacobian
        _, s, vh = np.linalg.svd(Jc)
        t_star = vh[-1]
        if J_first is None:
            J_first, x_first, t_first = J, x.copy(), t_star
        rows.append({
            "theta_h": th, "theta1": x[0], "theta2": x[1], "xb": x[2], "yb": x[3],
            "output_residual": float(np.linalg.norm(res)), "rank_dh": rank_dh, "dim_Z": 9 - rank_dh,
            "rank_constraints": rank_c, "dim_Zstar": 9 - rank_c, "rank_decoupling": rank_dec,
            "f_star_norm": float(np.linalg.norm(f_star)), "jacobian_on_Zstar": float(np.linalg.norm(J @ t_star)),
        })
    pts = pd.DataFrame(rows)
    dim_Z = int(pts["dim_Z"].mode()[0])
    dim_Zs = int(pts["dim_Zstar"].mode()[0])
    equilibria = bool(pts["f_star_norm"].max() <= 1e-9)
    # closedness: theta1 - theta_h and the base position are 2π-periodic in theta_h
    y4 = model.wrap_angle(pts["theta1"].to_numpy() - pts["theta_h"].to_numpy())
    steps = np.hypot(np.diff(np.append(pts["xb"], pts["xb"].iloc[0])), np.diff(np.append(pts["yb"], pts["yb"].iloc[0])))
    closed = bool(np.max(np.abs(y4)) < 1e-9 and steps.max() < 4 * steps.mean() + 1e-12)
    ev = np.linalg.eigvals(J_first)
    order = np.lexsort((ev.imag, -ev.real))
    ev = ev[order]
    labels, matched, unmatched = attribute_eigenvalues(ev, designed_poles(ctrl.gains), tol=1e-4)
    # the remaining (zero) eigenvalues: along Z* (zero dynamics) or along the path (eta1)
    restricted = np.array([float(t_first @ J_first @ t_first)])
    attrib = []
    null_J = [i for i, lab in enumerate(labels) if lab is None]
    for i, lab in enumerate(labels):
        if lab is not None:
            attrib.append(lab)
            continue
        attrib.append("zero dynamics (along Z*)" if abs(ev[i]) < 1e-6 else "unattributed")
    zeros = [i for i in null_J if abs(ev[i]) < 1e-6]
    if len(zeros) == 2 and timing.tracks_velocity:
        # one zero is Z*'s direction, the other the path position eta1 (velocity timing does not hold it)
        attrib[zeros[1]] = "phase along the path (eta1, not held by velocity tracking)"
    spectrum = pd.DataFrame({"real": ev.real, "imag": ev.imag, "attribution": attrib})
    findings = [
        f"Z = {{y_PF = (0, {lam0:g}, 0, 0)}}: rank d y_PF = {int(pts['rank_dh'].min())}..{int(pts['rank_dh'].max())} "
        f"on {n_points} points, dim Z = {dim_Z} (9 - 4)",
        f"relative degree 2: Z_1 = Z ∩ {{A_PF v = 0}}, rank d(y_PF, dy_PF) = {int(pts['rank_constraints'].min())}, "
        f"dim Z* = {dim_Zs}",
        f"L_g L_f y_PF = A_PF has rank {int(pts['rank_decoupling'].min())} on Z*: the zeroing input u* is unique, Z* = Z_1",
        f"f* on Z*: max |f*| = {pts['f_star_norm'].max():.2e} -> Z* consists of equilibria: {equilibria}",
        f"Z* closes after one turn of theta_h (theta1 = theta_h, theta2 = 0, base on a circle of radius "
        f"{params.l1 + params.l2:g} about sigma({lam0:g})): {closed}",
        "closed-loop Jacobian at Z* (reference at rest): "
        + ", ".join(f"{e.real:+.6g}{'' if abs(e.imag) < 1e-9 else f'{e.imag:+.3g}j'} [{a}]" for e, a in zip(ev, attrib)),
        f"Jacobian restricted to TZ*: {restricted[0]:+.2e} (max |J t*| = {pts['jacobian_on_Zstar'].max():.2e}): "
        "the zero dynamics are neutral, minimum phase but not strictly (Lemma 3.2.1)",
    ]
    if unmatched:
        findings.append("designed poles not found in the spectrum: " + ", ".join(f"{p:.4g} ({'+'.join(n)})" for p, n in unmatched))
    return ZeroDynamicsResult(
        lam0=float(lam0), points=pts, dim_Z=dim_Z, dim_Zstar=dim_Zs, equilibria=equilibria, closed_curve=closed,
        spectrum=spectrum, restricted_spectrum=restricted, findings=findings,
    )
