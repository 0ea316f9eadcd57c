"""Compiled (numba) kernels of the closed loop and the DOP853 integrator with domain events.

One module on purpose: numba's on-disk cache (``cache=True``) checks only the source file
of the function it compiles, so a kernel calling a kernel of ANOTHER module would keep a
stale cached copy when the callee changes.  Every jitted function lives here; the Python
side (:mod:`mmctl.engine.compile`, :mod:`mmctl.engine.ensemble`) only packs arrays.

The closed loop is described by two flat arrays (built by
:func:`mmctl.engine.compile.compile_loop`):

* ``flags`` (int64): which path, output, controller variant, level, timing law, whether the
  plant equals the controller's model, the exosystem dimension and the offsets of the
  variable-length blocks (indices ``F_*`` below);
* ``prm`` (float64): robot parameters of the plant and of the controller's model, gains,
  the exosystem (S, Q, QS, QS^2), the curve's coefficients and the projection's grid
  (indices ``P_*`` and the offsets in ``flags``).

Each kernel is a plain-float twin of a checked numpy definition and cites it:
model Eqs. (2.25)-(2.27), outputs (3.25)-(3.31), (3.38), controller (3.10), (3.22)/(3.23),
(3.39), exosystem (3.6a); the adaptive controllers of Ch. 4 (estimated circle, Sec. 4.2.1 /
4.3.1, Eq. (4.26)), their laws (4.6)-(4.13) and variants, and the path sensors of
Assumptions 4.1/4.2 (with the seeded noise pre-drawn on its grid).  The numpy :meth:`mmctl.closedloop.ClosedLoop.vector_field` stays
the public definition; ``tests/test_engine.py`` holds the two equal.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mmctl.engine import dop853_coefficients as _dc

TWO_PI = 2.0 * math.pi
_LAM_TOL = 1e-13
_MAXITER = 100
_WARM_MAXITER = 8

# -- flags ---------------------------------------------------------------------
F_OUT = 0  # OUT_CIRCLE, OUT_CURVE, OUT_OSCULATING
F_CURVE = 1  # CURVE_* (the output's curve; -1 for the closed-form circle output)
F_VARIANT = 2  # 0 exact, 1 thesis-3.30
F_LEVEL = 3  # 0 implicit, 1 distance
F_TIMING = 4  # 0 position, 1 velocity
F_MATCHED = 5  # 1: plant == controller model (vdot = tau, (2.28))
F_R = 6  # exosystem dimension r
F_NC = 7  # Fourier: number of harmonics + 1; spline: number of segments
F_NGRID = 8  # samples of the projection's global search
F_OFF_EXO = 9
F_OFF_CURVE = 10
F_OFF_GRID = 11
F_CONVEX = 12  # 1: the curve is convex (certificate outside the curve)
F_NSTATE = 13
F_CTRL = 16  # CTRL_KNOWN (PF1/PF2), CTRL_ADAPTIVE_CIRCLE, CTRL_ADAPTIVE_CONVEX (Ch. 4)
F_EST = 17  # EST_GRADIENT, EST_PROJECTION, EST_LEAST_SQUARES
F_RADIUS = 18  # 0: r_hat of the law; 1: algebraic, |p - c_hat| - s (variant (c))
F_NNOISE = 19  # number of sensor-noise samples (0: noise-free)
F_OFF_EST = 20
F_OFF_NOISE = 21
F_HOLD = 22  # 1: sample-and-hold sensor (period prm[P_HOLD]); the held (s, sdot) is carried in ws[2:4]
F_ACTUATED = 23  # 1: a static actuator (gain prm[P_ACT_GAIN:+4], saturation prm[P_ACT_UMAX:+4]) after (2.27)
F_LEN = 24

CTRL_KNOWN, CTRL_ADAPTIVE_CIRCLE, CTRL_ADAPTIVE_CONVEX = 0, 1, 2
EST_GRADIENT, EST_PROJECTION, EST_LEAST_SQUARES = 0, 1, 2

OUT_CIRCLE, OUT_CURVE, OUT_OSCULATING = 0, 1, 2
CURVE_NONE, CURVE_CIRCLE, CURVE_ELLIPSE, CURVE_FOURIER, CURVE_SPLINE = -1, 0, 1, 2, 3
TIMING_POSITION, TIMING_VELOCITY = 0, 1

# -- fixed parameter slots -----------------------------------------------------------
P_PLANT = 0  # l1, l2, mb, m1, m2, Iz of the plant
P_CTRL = 6  # the same of the controller's nominal model
P_FT = 12  # F_t (2)
P_FK = 14  # F_k (1 or 2)
P_FZ = 16  # F_zeta, 2 x 4 row-major
P_ORIENT = 24  # curve orientation +-1
P_REACH = 25  # a lower bound of the curve's reach (Federer): certificate radius
P_GAPTOL = 26  # gap below which the closest point is not unique (1e-9 x size)
P_SEP = 27  # separation of distinct candidates (1e-6 x size)
P_CIRC_R = 30  # CircleOutput radius, centre (31, 32)
P_HOLD = 28  # sample-and-hold period h of the sensor [s] (F_HOLD)
P_CENTROID = 33  # area centroid of the true curve (winding number), 2 entries
P_ACT_GAIN = 40  # actuator gain k (4), Actuator.apply
P_ACT_UMAX = 44  # actuator saturation u_max (4; inf: none)
P_HEAD = 48

# -- stop codes ----------------------------------------------------------------------
STOP_COMPLETED = 0
STOP_DET = 1
STOP_MARGIN = 2
STOP_GAP = 3
STOP_NONFINITE_RHS = 4
STOP_NONFINITE_STATE = 5
STOP_FAILED = 6
STOP_INITIAL = 7  # the initial state is outside the domain (not integrated); t_fail = event index
# numerical guards (issue 13; thr[3:6] = max_state, max_rhs_evals, step floor)
STOP_DIVERGED = 8  # t_fail = the largest |state| component
STOP_RHS_BUDGET = 9  # t_fail = the evaluations spent
STOP_STEP_SIZE = 10  # t_fail = the last step
#: Accepted steps in a row below the floor that stop a run (as mmctl.simulate.STEP_FLOOR_COUNT).
STEP_FLOOR_COUNT = 50

# -- DOP853 constants (SciPy's rk.py) -----------------------------------------------
_N_STAGES = _dc.N_STAGES
_N_EXT = _dc.N_STAGES_EXTENDED
_A = np.ascontiguousarray(_dc.A)
_B = np.ascontiguousarray(_dc.B)
_C = np.ascontiguousarray(_dc.C)
_E3 = np.ascontiguousarray(_dc.E3)
_E5 = np.ascontiguousarray(_dc.E5)
_D = np.ascontiguousarray(_dc.D)
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
_ERR_EXP = -1.0 / 8.0  # -1 / (error_estimator_order + 1), order 7


@njit(cache=True)
def _wrap(angle):
    """Principal argument in (-pi, pi], as :func:`mmctl.model.wrap_angle`."""
    return math.pi - (math.pi - angle) % TWO_PI


@njit(cache=True)
def _mod2pi(lam):
    lam = lam % TWO_PI
    if lam >= TWO_PI:
        lam = 0.0
    return lam


# ================================================================== curves
@njit(cache=True)
def curve_d0123(lam, flags, prm):
    """:math:`\\sigma, \\sigma', \\sigma'', \\sigma'''` at one parameter as 8 floats.

    Circle (3.24), ellipse (3.27), Fourier series, periodic cubic spline
    (:mod:`mmctl.paths`).
    """
    curve_id = flags[F_CURVE]
    o = flags[F_OFF_CURVE]
    if curve_id == CURVE_CIRCLE:
        r = prm[o]
        c, s = math.cos(lam), math.sin(lam)
        return (r * c + prm[o + 1], r * s + prm[o + 2], -r * s, r * c, -r * c, -r * s, r * s, -r * c)
    if curve_id == CURVE_ELLIPSE:
        a00, a01, a10, a11 = prm[o], prm[o + 1], prm[o + 2], prm[o + 3]
        c, s = math.cos(lam), math.sin(lam)
        ux, uy = c * a00 + s * a10, c * a01 + s * a11
        x1, y1 = c * a10 - s * a00, c * a11 - s * a01
        return (ux + prm[o + 4], uy + prm[o + 5], x1, y1, -ux, -uy, -x1, -y1)
    if curve_id == CURVE_FOURIER:
        n = flags[F_NC]
        x = y = x1 = y1 = x2 = y2 = x3 = y3 = 0.0
        for k in range(n):
            xc, xs, yc, ys = prm[o + k], prm[o + n + k], prm[o + 2 * n + k], prm[o + 3 * n + k]
            kk = float(k)
            c, s = math.cos(kk * lam), math.sin(kk * lam)
            x += xc * c + xs * s
            y += yc * c + ys * s
            x1 += kk * (xs * c - xc * s)
            y1 += kk * (ys * c - yc * s)
            x2 -= kk * kk * (xc * c + xs * s)
            y2 -= kk * kk * (yc * c + ys * s)
            x3 += kk * kk * kk * (xc * s - xs * c)
            y3 += kk * kk * kk * (yc * s - ys * c)
        return (x, y, x1, y1, x2, y2, x3, y3)
    # CURVE_SPLINE: knots (n + 1), then n segments of 8 coefficients (c0x, c0y, ..., c3x, c3y)
    n = flags[F_NC]
    lw = lam % TWO_PI
    lo, hi = 0, n + 1  # bisect_right on knots[0..n]
    while lo < hi:
        mid = (lo + hi) // 2
        if lw < prm[o + mid]:
            hi = mid
        else:
            lo = mid + 1
    i = min(max(lo - 1, 0), n - 1)
    t = lw - prm[o + i]
    b = o + n + 1 + 8 * i
    c0x, c0y, c1x, c1y, c2x, c2y, c3x, c3y = (
        prm[b], prm[b + 1], prm[b + 2], prm[b + 3], prm[b + 4], prm[b + 5], prm[b + 6], prm[b + 7],
    )
    return (
        ((c0x * t + c1x) * t + c2x) * t + c3x,
        ((c0y * t + c1y) * t + c2y) * t + c3y,
        (3.0 * c0x * t + 2.0 * c1x) * t + c2x,
        (3.0 * c0y * t + 2.0 * c1y) * t + c2y,
        6.0 * c0x * t + 2.0 * c1x,
        6.0 * c0y * t + 2.0 * c1y,
        6.0 * c0x,
        6.0 * c0y,
    )


@njit(cache=True)
def curve_implicit(px, py, flags, prm):
    """``(s, s_x, s_y, s_xx, s_xy, s_yy)`` of the implicit function, circle (3.25) / ellipse (3.28)."""
    o = flags[F_OFF_CURVE]
    if flags[F_CURVE] == CURVE_CIRCLE:
        dx, dy = px - prm[o + 1], py - prm[o + 2]
        rho = math.hypot(dx, dy)
        nx, ny = dx / rho, dy / rho
        return (rho - prm[o], nx, ny, (1.0 - nx * nx) / rho, -nx * ny / rho, (1.0 - ny * ny) / rho)
    a, b, co, si = prm[o + 6], prm[o + 7], prm[o + 8], prm[o + 9]
    dx, dy = px - prm[o + 4], py - prm[o + 5]
    u, w = co * dx + si * dy, -si * dx + co * dy  # R^T (p - c)
    ia, ib = 1.0 / (a * a), 1.0 / (b * b)
    gu, gw = 2.0 * u * ia, 2.0 * w * ib
    hxx = 2.0 * (co * co * ia + si * si * ib)
    hxy = 2.0 * co * si * (ia - ib)
    hyy = 2.0 * (si * si * ia + co * co * ib)
    return (u * u * ia + w * w * ib - 1.0, co * gu - si * gw, si * gu + co * gw, hxx, hxy, hyy)


# ================================================================== projection (3.7)
@njit(cache=True)
def _newton_bracket(px, py, lo, hi, glo, ghi, flags, prm):
    """Safeguarded Newton on g = <sigma', p - sigma> in a bracket g(lo) > 0 >= g(hi)."""
    x = lo + (hi - lo) * (glo / (glo - ghi))
    for _ in range(_MAXITER):
        sx, sy, ax, ay, bx, by, _c, _d = curve_d0123(x, flags, prm)
        rx, ry = px - sx, py - sy
        g = ax * rx + ay * ry
        if g > 0.0:
            lo = x
        else:
            hi = x
        if g == 0.0:
            break
        dg = bx * rx + by * ry - (ax * ax + ay * ay)
        step = g / dg if dg != 0.0 else math.inf
        xn = x - step
        if not (lo < xn < hi or abs(step) <= _LAM_TOL):
            xn = 0.5 * (lo + hi)
        dx = abs(xn - x)
        x = xn
        if dx <= _LAM_TOL:
            break
    return x


@njit(cache=True)
def project_global(px, py, flags, prm):
    """Global closest-point search (the algorithm of ``ClosedCurve.project`` for one point).

    Grid brackets of g, the three best refined by safeguarded Newton, the closest wins;
    the gap to the best well-separated competitor.  Returns ``(lam, gap)``.
    """
    N = flags[F_NGRID]
    og = flags[F_OFF_GRID]
    M = N + 1
    h = TWO_PI / N
    d2 = np.empty(M)
    g = np.empty(M)
    for j in range(M):
        sx, sy, dx, dy, sq, sd = (
            prm[og + j], prm[og + M + j], prm[og + 2 * M + j], prm[og + 3 * M + j], prm[og + 4 * M + j], prm[og + 5 * M + j],
        )
        d2[j] = sq - 2.0 * (sx * px + sy * py)
        g[j] = dx * px + dy * py - sd
    # the (at most) three brackets closest by the distance at their ends, in the order of a stable sort
    js = np.empty(3, dtype=np.int64)
    keys = np.empty(3)
    nj = 0
    for j in range(N):
        if g[j] > 0.0 and g[j + 1] <= 0.0:
            key = min(d2[j], d2[j + 1])
            if nj < 3:
                pos = nj
                nj += 1
            elif key < keys[2]:
                pos = 2
            else:
                continue
            while pos > 0 and keys[pos - 1] > key:
                js[pos] = js[pos - 1]
                keys[pos] = keys[pos - 1]
                pos -= 1
            js[pos] = j
            keys[pos] = key
    if nj == 0:
        # no sign change of g on the grid: refine around the closest sample
        jb = 0
        for j in range(N):
            if d2[j] < d2[jb]:
                jb = j
        lo, hi = (jb - 1) * h, (jb + 1) * h
        sx, sy, ax, ay, _b0, _b1, _c0, _c1 = curve_d0123(lo, flags, prm)
        glo = ax * (px - sx) + ay * (py - sy)
        sx, sy, ax, ay, _b0, _b1, _c0, _c1 = curve_d0123(hi, flags, prm)
        ghi = ax * (px - sx) + ay * (py - sy)
        if glo > 0.0 and ghi <= 0.0:
            lam = _mod2pi(_newton_bracket(px, py, lo, hi, glo, ghi, flags, prm))
        else:
            lam = _mod2pi(jb * h)
        return lam, math.inf
    lams = np.empty(3)
    dsqs = np.empty(3)
    xs = np.empty(3)
    ys = np.empty(3)
    for k in range(nj):
        j = js[k]
        lo = j * h
        lam = _mod2pi(_newton_bracket(px, py, lo, lo + h, g[j], g[j + 1], flags, prm))
        sx, sy, _a0, _a1, _b0, _b1, _c0, _c1 = curve_d0123(lam, flags, prm)
        # insertion in a stable order of dsq
        dsq = (px - sx) ** 2 + (py - sy) ** 2
        pos = k
        while pos > 0 and dsqs[pos - 1] > dsq:
            lams[pos], dsqs[pos], xs[pos], ys[pos] = lams[pos - 1], dsqs[pos - 1], xs[pos - 1], ys[pos - 1]
            pos -= 1
        lams[pos], dsqs[pos], xs[pos], ys[pos] = lam, dsq, sx, sy
    dc = math.inf
    for k in range(1, nj):
        if math.hypot(xs[k] - xs[0], ys[k] - ys[0]) > prm[P_SEP]:
            dc = math.sqrt(dsqs[k])
            break
    gap = max(dc - math.sqrt(dsqs[0]), 0.0)
    return lams[0], gap


@njit(cache=True)
def project(px, py, ws, flags, prm):
    """Closest point :math:`\\lambda^* = \\varpi(p)`, Eq. (3.7), warm-started from ``ws[0]``.

    Newton from the previous :math:`\\lambda^*` (``ws[1] == 1``), steps limited to one grid
    step, at most 8 iterations.  The converged critical point is CERTIFIED to be the global
    minimiser, without a search, when either

    * :math:`\\|p - \\sigma(\\lambda)\\| \\le 0.9\\,\\rho` with :math:`\\rho` a lower bound of the
      curve's reach (Federer): inside that tube the normal lines do not meet, so the
      critical point is the unique closest point and every competitor is at least
      :math:`\\rho` away (the returned gap is the lower bound :math:`\\rho - d`); or
    * the curve is convex and :math:`p` lies on the outer side (:math:`p - \\sigma` along the
      outward normal): then :math:`\\sigma(\\lambda)` is the metric projection onto the convex
      region; a competitor lies behind a chord of length :math:`\\ge \\rho` (gap :math:`\\ge \\rho`).

    Otherwise (no convergence, a non-minimum, near the medial axis) the global search
    :func:`project_global` decides.  Updates ``ws``.  Returns ``(lam, gap)``; the gap is a
    lower bound where certified and the search's value elsewhere, so that the domain
    event ``gap < gap_min`` fires exactly where the global search says so.
    """
    if ws[1] == 1.0:
        h = TWO_PI / flags[F_NGRID]
        x = ws[0]
        step = math.inf
        for _ in range(_WARM_MAXITER):
            sx, sy, ax, ay, bx, by, _c0, _c1 = curve_d0123(x, flags, prm)
            rx, ry = px - sx, py - sy
            g = ax * rx + ay * ry
            dg = bx * rx + by * ry - (ax * ax + ay * ay)
            step = -g / dg if dg < 0.0 else math.copysign(h, g)
            step = min(max(step, -h), h)
            x += step
            if abs(step) <= _LAM_TOL:
                break
        if abs(step) <= _LAM_TOL:
            lam = _mod2pi(x)
            sx, sy, ax, ay, bx, by, _c0, _c1 = curve_d0123(lam, flags, prm)
            rx, ry = px - sx, py - sy
            D = ax * ax + ay * ay - (bx * rx + by * ry)
            d = math.hypot(rx, ry)
            reach = prm[P_REACH]
            if D > 0.0:
                if d <= 0.9 * reach:
                    ws[0] = lam
                    return lam, reach - d
                side = -prm[P_ORIENT] * (ax * ry - ay * rx)
                if flags[F_CONVEX] == 1 and side >= 0.0:
                    ws[0] = lam
                    return lam, reach
    lam, gap = project_global(px, py, flags, prm)
    ws[0] = lam
    ws[1] = 1.0
    return lam, gap


@njit(cache=True)
def projection_fields(px, py, lam, flags, prm):
    """``(signed distance, margin)`` at the closest point (``ClosedCurve._point_result``)."""
    sx, sy, ax, ay, bx, by, _c0, _c1 = curve_d0123(lam, flags, prm)
    rx, ry = px - sx, py - sy
    d = math.hypot(rx, ry)
    side = -prm[P_ORIENT] * (ax * ry - ay * rx)
    margin = 1.0 - (bx * rx + by * ry) / (ax * ax + ay * ay)
    return (d if side >= 0.0 else -d), margin


# ================================================================== outputs (3.25)-(3.31), (3.38)
@njit(cache=True)
def _circle_output(p0, p1, pd0, pd1, radius, c0, c1):
    """Eqs. (3.25), (3.26): ``(xi1, eta1, xi2, eta2, J00, J01, J10, J11, c_xi, c_eta)``."""
    d0, d1 = p0 - c0, p1 - c1
    rho2 = d0 * d0 + d1 * d1
    rho = math.sqrt(rho2)
    cross = d0 * pd1 - d1 * pd0
    radial = d0 * pd0 + d1 * pd1
    return (
        rho - radius, math.atan2(d1, d0), radial / rho, cross / rho2,
        d0 / rho, d1 / rho, -d1 / rho2, d0 / rho2,
        cross * cross / (rho2 * rho), -2.0 * radial * cross / (rho2 * rho2),
    )


@njit(cache=True)
def planar_output(p0, p1, pd0, pd1, ws, flags, prm):
    """Planar path-following output at one point (``*Output._evaluate_single``).

    Returns ``(xi1, eta1, xi2, eta2, J00, J01, J10, J11, c_xi, c_eta, scale, lam, dist,
    margin, gap)``: value, rate, Jacobian and curvature term of :class:`mmctl.outputs.PlanarOutput`,
    the velocity-reference scale (1, or kappa for PF2 (3.39)) and the projection's fields.
    """
    out = flags[F_OUT]
    if out == OUT_CIRCLE:
        r, c0, c1 = prm[P_CIRC_R], prm[P_CIRC_R + 1], prm[P_CIRC_R + 2]
        xi1, eta1, xi2, eta2, J00, J01, J10, J11, cx, ce = _circle_output(p0, p1, pd0, pd1, r, c0, c1)
        rho = math.hypot(p0 - c0, p1 - c1)
        return (xi1, eta1, xi2, eta2, J00, J01, J10, J11, cx, ce, 1.0,
                _mod2pi(eta1), xi1, rho / r, (math.inf if rho > 0.0 else 0.0))
    lam, gap = project(p0, p1, ws, flags, prm)
    dist, margin = projection_fields(p0, p1, lam, flags, prm)
    sx, sy, ax, ay, bx, by, cx, cy = curve_d0123(lam, flags, prm)
    if out == OUT_OSCULATING:
        speed2 = ax * ax + ay * ay
        speed = math.sqrt(speed2)
        # Eq. (3.34) with ERRATA 6, Eq. (3.35) with ERRATA 7
        kappa = (ax * by - ay * bx) / (speed2 * speed)
        ccx = sx - ay / (kappa * speed)
        ccy = sy + ax / (kappa * speed)
        xi1, eta1, xi2, eta2, J00, J01, J10, J11, c_xi, c_eta = _circle_output(p0, p1, pd0, pd1, 1.0 / abs(kappa), ccx, ccy)
        return (xi1, eta1, xi2, eta2, J00, J01, J10, J11, c_xi, c_eta, kappa, lam, dist, margin, gap)
    ex, ey = p0 - sx, p1 - sy
    speed2 = ax * ax + ay * ay
    denom = speed2 - (bx * ex + by * ey)
    a_pd = ax * pd0 + ay * pd1
    b_pd = bx * pd0 + by * pd1
    lam_dot = a_pd / denom
    if flags[F_VARIANT] == 0:
        # exact d(lambda*)/dt (ERRATA 5)
        denom_dot = 2.0 * lam_dot * (ax * bx + ay * by) - lam_dot * (cx * ex + cy * ey) - (
            bx * (pd0 - ax * lam_dot) + by * (pd1 - ay * lam_dot)
        )
        eta2 = lam_dot
        J10, J11 = ax / denom, ay / denom
        c_eta = (lam_dot * b_pd - lam_dot * denom_dot) / denom
    else:
        # Eqs. (3.30), (3.31), literally
        eta2 = a_pd
        J10, J11 = ax, ay
        c_eta = eta2 * b_pd
    if flags[F_LEVEL] == 0:
        xi1, gx, gy, hxx, hxy, hyy = curve_implicit(p0, p1, flags, prm)
        J00, J01 = gx, gy
        c_xi = hxx * pd0 * pd0 + 2.0 * hxy * pd0 * pd1 + hyy * pd1 * pd1
    else:
        speed = math.sqrt(speed2)
        orient = prm[P_ORIENT]
        tx, ty = ax / speed, ay / speed
        J00, J01 = orient * ty, -orient * tx
        k = (ax * bx + ay * by) / (speed2 * speed)
        dtx, dty = bx / speed - ax * k, by / speed - ay * k
        xi1 = ex * J00 + ey * J01
        c_xi = lam_dot * (orient * dty * pd0 - orient * dtx * pd1)
    xi2 = J00 * pd0 + J01 * pd1
    return (xi1, lam, xi2, eta2, J00, J01, J10, J11, c_xi, c_eta, 1.0, lam, dist, margin, gap)


# ================================================================== controller (3.10), (3.22)
@njit(cache=True)
def _exo_dot(prm, base, w, r):
    s = 0.0
    for j in range(r):
        s += prm[base + j] * w[j]
    return s


@njit(cache=True)
def sensor_reading(t, x, ws, flags, prm, noisy):
    """Path sensors of Assumptions 4.1/4.2 on the TRUE path (``PathSensor.measure``).

    The TRUE end effector (plant parameters) projected on the sensor's curve: signed distance
    :math:`s`, rate :math:`\\dot s = \\langle \\nu(\\lambda^*), \\dot p\\rangle`, plus, when ``noisy``,
    the seeded noise at ``t`` (linear interpolation of the pre-drawn samples on the grid
    :math:`k\\Delta`).  Returns ``(s_meas, sdot_meas, s_true, lam, margin, gap)``.
    """
    th1, th2, xb, yb, thh = x[0], x[1], x[2], x[3], x[4]
    w1, w2, vb = x[5], x[6], x[7]
    l1, l2 = prm[P_PLANT], prm[P_PLANT + 1]
    s1, c1 = math.sin(th1), math.cos(th1)
    s12, c12 = math.sin(th1 + th2), math.cos(th1 + th2)
    p0, p1 = xb + l1 * c1 + l2 * c12, yb + l1 * s1 + l2 * s12
    pd0 = (-l1 * s1 - l2 * s12) * w1 - l2 * s12 * w2 + math.cos(thh) * vb
    pd1 = (l1 * c1 + l2 * c12) * w1 + l2 * c12 * w2 + math.sin(thh) * vb
    lam, gap = project(p0, p1, ws, flags, prm)
    dist, margin = projection_fields(p0, p1, lam, flags, prm)
    _s0, _s1, dx, dy, _b0, _b1, _c0, _c1 = curve_d0123(lam, flags, prm)
    speed = math.hypot(dx, dy)
    o = prm[P_ORIENT]
    rate = (o * dy / speed) * pd0 + (-o * dx / speed) * pd1
    s_meas, r_meas = dist, rate
    nn = flags[F_NNOISE]
    if noisy and flags[F_HOLD] == 1:
        # sample-and-hold: the sample taken at the last hold instant (take_sample), noise included
        return ws[2], ws[3], dist, lam, margin, gap
    if noisy and nn > 0:
        on = flags[F_OFF_NOISE]
        period = prm[on]
        xx = t / period
        k = int(math.floor(xx + 1e-9))
        frac = min(max(xx - k, 0.0), 1.0)
        k0 = min(max(k, 0), nn - 1)
        k1 = min(max(k + 1, 0), nn - 1)
        s_meas += (1.0 - frac) * prm[on + 1 + 2 * k0] + frac * prm[on + 1 + 2 * k1]
        r_meas += (1.0 - frac) * prm[on + 2 + 2 * k0] + frac * prm[on + 2 + 2 * k1]
    return s_meas, r_meas, dist, lam, margin, gap


@njit(cache=True)
def take_sample(k, x, ws, flags, prm):
    """The held sample of hold instant :math:`t_k = k h` into ``ws[2:4]`` (``PathSensor.sample``).

    The noise-free :math:`(s, \\dot s)` of the TRUE end effector at ``x`` plus the pre-drawn noise
    sample :math:`n_k` (noise-free sensors: none).  Returns ``(s_held, sdot_held)``.
    """
    s, r, _d, _lam, _m, _g = sensor_reading(0.0, x, ws, flags, prm, False)
    nn = flags[F_NNOISE]
    if nn > 0:
        on = flags[F_OFF_NOISE]
        kk = min(max(k, 0), nn - 1)
        s += prm[on + 1 + 2 * kk]
        r += prm[on + 2 + 2 * kk]
    ws[2] = s
    ws[3] = r
    return s, r


@njit(cache=True)
def _estimated_circle(x, p0, p1, s, flags, prm):
    """``(r_hat, c1_hat, c2_hat)`` of the adaptive controllers (the law's r, or the algebraic radius)."""
    oz = 9 + flags[F_R]
    ch0, ch1 = x[oz + 1], x[oz + 2]
    if flags[F_RADIUS] == 1:
        # variant (c): Eq. (4.1) solved for r
        return math.hypot(p0 - ch0, p1 - ch1) - s, ch0, ch1
    return x[oz], ch0, ch1


@njit(cache=True)
def controller_tau(t, x, ws, flags, prm):
    """:math:`\\tau` of PF1/PF2 at one state, Eq. (3.10) (``PathFollowingController._tau_single``).

    Block structure of the decoupling matrix: rows 3-4 give :math:`\\tau_2 = v_{\\zeta,1}`,
    :math:`\\tau_1 - \\tau_4 = v_{\\zeta,2}`; rows 1-2 the end-effector acceleration
    :math:`\\ddot p = J^{-1}(v_{t,k} - c)` and :math:`(\\tau_1, \\tau_3)` from a 2x2 solve of
    determinant :math:`\\det dh_q G`.  Returns ``(tau1..tau4, planar tuple, e1)``.
    """
    th1, th2, xb, yb, thh = x[0], x[1], x[2], x[3], x[4]
    w1, w2, vb, wh = x[5], x[6], x[7], x[8]
    l1, l2 = prm[P_CTRL], prm[P_CTRL + 1]
    s1, c1 = math.sin(th1), math.cos(th1)
    s12, c12 = math.sin(th1 + th2), math.cos(th1 + th2)
    sh, ch = math.sin(thh), math.cos(thh)
    a, b = -l1 * s1 - l2 * s12, -l2 * s12
    c, d = l1 * c1 + l2 * c12, l2 * c12
    p0, p1 = xb + l1 * c1 + l2 * c12, yb + l1 * s1 + l2 * s12
    pd0 = a * w1 + b * w2 + ch * vb
    pd1 = c * w1 + d * w2 + sh * vb
    w12 = w1 + w2
    dr0 = -l1 * c1 * w1 * w1 - l2 * c12 * w12 * w12 - sh * vb * wh
    dr1 = -l1 * s1 * w1 * w1 - l2 * s12 * w12 * w12 + ch * vb * wh
    if flags[F_CTRL] == CTRL_KNOWN:
        pl = planar_output(p0, p1, pd0, pd1, ws, flags, prm)
    else:
        # Ch. 4: PF1 on the estimated circle, estimates frozen in dh_PF; v_t on the MEASURED s, sdot (ERRATA 14)
        sm, rm, s_true, lam_true, margin_true, gap_true = sensor_reading(t, x, ws, flags, prm, True)
        r_hat, ch0, ch1 = _estimated_circle(x, p0, p1, sm, flags, prm)
        _xi1, eta1_, _xi2, eta2_, J00_, J01_, J10_, J11_, cx_, ce_ = _circle_output(p0, p1, pd0, pd1, r_hat, ch0, ch1)
        # Eq. (4.26): eta2_ref = c_k kappa_hat = c_k / r_hat (ERRATA 13) for the convex curve
        scale_ = 1.0 / r_hat if flags[F_CTRL] == CTRL_ADAPTIVE_CONVEX else 1.0
        pl = (sm, eta1_, rm, eta2_, J00_, J01_, J10_, J11_, cx_, ce_, scale_, lam_true, s_true, margin_true, gap_true)
    xi1, eta1, xi2, eta2, J00, J01, J10, J11, cx, ce, scale = pl[0], pl[1], pl[2], pl[3], pl[4], pl[5], pl[6], pl[7], pl[8], pl[9], pl[10]
    y4 = _wrap(th1 - thh)
    z0, z1, z2, z3 = th2, y4, w2, w1 - wh
    # Eq. (3.22a)
    v_t = prm[P_FT] * xi1 + prm[P_FT + 1] * xi2
    # Eq. (3.22b) / (3.23) / (3.39)
    r = flags[F_R]
    oe = flags[F_OFF_EXO]
    w = x[9:]
    ref = _exo_dot(prm, oe + r * r, w, r)
    qs = _exo_dot(prm, oe + r * r + r, w, r)
    if flags[F_TIMING] == TIMING_POSITION:
        e1 = _wrap(eta1 - _wrap(ref))
        e2 = eta2 - qs
        v_k = prm[P_FK] * e1 + prm[P_FK + 1] * e2 + _exo_dot(prm, oe + r * r + 2 * r, w, r)
    else:
        e1 = eta2 - scale * ref
        v_k = prm[P_FK] * e1 + scale * qs
    # Eq. (3.22c)
    fz = P_FZ
    vz1 = prm[fz] * z0 + prm[fz + 1] * z1 + prm[fz + 2] * z2 + prm[fz + 3] * z3
    vz2 = prm[fz + 4] * z0 + prm[fz + 5] * z1 + prm[fz + 6] * z2 + prm[fz + 7] * z3
    # Eq. (3.10), the drift entering with a minus (ERRATA)
    r_t, r_k = v_t - cx, v_k - ce
    detJ = J00 * J11 - J01 * J10
    g0 = (J11 * r_t - J01 * r_k) / detJ - dr0
    g1 = (-J10 * r_t + J00 * r_k) / detJ - dr1
    tau2 = vz1
    r0, r1 = g0 - b * tau2, g1 - d * tau2
    det2 = a * sh - ch * c
    tau1 = (sh * r0 - ch * r1) / det2
    tau3 = (-c * r0 + a * r1) / det2
    return tau1, tau2, tau3, tau1 - vz2, pl, e1


# ================================================================== model (2.25)-(2.27)
@njit(cache=True)
def _reduced_inertia(q, prm, o, M):
    """:math:`M(q)`, Eq. (2.25), robot parameters at ``prm[o:o+6]``, into ``M`` (4, 4)."""
    l1, l2, mb, m1, m2, Iz = prm[o], prm[o + 1], prm[o + 2], prm[o + 3], prm[o + 4], prm[o + 5]
    th1, th2, thh = q[0], q[1], q[4]
    c2 = math.cos(th2)
    s1h = math.sin(th1 - thh)
    s12h = math.sin(th1 + th2 - thh)
    for i in range(4):
        for j in range(4):
            M[i, j] = 0.0
    M[0, 0] = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + 2 * m2 * l1 * l2 * c2
    M[0, 1] = M[1, 0] = m2 * l2 * l2 + m2 * l1 * l2 * c2
    M[1, 1] = m2 * l2 * l2
    M[0, 2] = M[2, 0] = -(m1 + m2) * l1 * s1h - m2 * l2 * s12h
    M[1, 2] = M[2, 1] = -m2 * l2 * s12h
    M[2, 2] = mb + m1 + m2
    M[3, 3] = Iz


@njit(cache=True)
def _reduced_bias(x, prm, o, out):
    """:math:`m(q, v)`, Eq. (2.26) with ERRATA 2, into ``out`` (4,)."""
    l1, l2, m1, m2 = prm[o], prm[o + 1], prm[o + 3], prm[o + 4]
    th1, th2, thh = x[0], x[1], x[4]
    w1, w2, vb, wh = x[5], x[6], x[7], x[8]
    s2 = math.sin(th2)
    c1h = math.cos(th1 - thh)
    c12h = math.cos(th1 + th2 - thh)
    out[0] = -l1 * l2 * m2 * s2 * (w2 * w2 + 2 * w1 * w2) + ((m1 + m2) * l1 * c1h + m2 * l2 * c12h) * vb * wh
    out[1] = l1 * l2 * m2 * s2 * w1 * w1 + m2 * l2 * c12h * vb * wh
    out[2] = -(m1 + m2) * l1 * c1h * w1 * w1 - m2 * l2 * c12h * (w1 + w2) * (w1 + w2)
    out[3] = 0.0


@njit(cache=True)
def _solve4(M, rhs):
    """Gaussian elimination with partial pivoting (as LAPACK's gesv), in place; False if singular."""
    n = 4
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        if M[p, k] == 0.0:
            return False
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            rhs[k], rhs[p] = rhs[p], rhs[k]
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            for j in range(k + 1, n):
                M[i, j] -= f * M[k, j]
            rhs[i] -= f * rhs[k]
    for k in range(n - 1, -1, -1):
        s = rhs[k]
        for j in range(k + 1, n):
            s -= M[k, j] * rhs[j]
        rhs[k] = s / M[k, k]
    return True


@njit(cache=True)
def preliminary_feedback(x, tau, prm, u, M, mb):
    """:math:`u = \\hat m(q, v) + \\hat M(q)\\tau`, Eq. (2.27), the controller's model, into ``u``."""
    _reduced_inertia(x, prm, P_CTRL, M)
    _reduced_bias(x, prm, P_CTRL, mb)
    for i in range(4):
        s = mb[i]
        for j in range(4):
            s += M[i, j] * tau[j]
        u[i] = s


@njit(cache=True)
def apply_actuator(u, flags, prm):
    """The static actuator :math:`\\operatorname{sat}_{u_{max}}(k \\odot u)` in place (``Actuator.apply``)."""
    if flags[F_ACTUATED] == 1:
        for i in range(4):
            ua = u[i] * prm[P_ACT_GAIN + i]
            lim = prm[P_ACT_UMAX + i]
            if ua > lim:
                ua = lim
            elif ua < -lim:
                ua = -lim
            u[i] = ua


@njit(cache=True)
def _estimator_rate(x, p0, p1, pd0, pd1, s, sdot, flags, prm, out):
    """Adaptive laws of Ch. 4 into ``out[9 + r:]``: gradient (4.13), projection, least squares."""
    oz = 9 + flags[F_R]
    oe = flags[F_OFF_EST]
    beta = prm[oe + 9]
    # Eq. (4.6)
    mu = p0 * pd0 + p1 * pd1 - s * sdot
    f0, f1, f2 = sdot, pd0, pd1
    m2 = 1.0 + beta * (f0 * f0 + f1 * f1 + f2 * f2)
    # Eqs. (4.8), (4.9)
    eps = (mu - (x[oz] * f0 + x[oz + 1] * f1 + x[oz + 2] * f2)) / m2
    est = flags[F_EST]
    if est == EST_LEAST_SQUARES:
        lf, pmax = prm[oe + 11], prm[oe + 12]
        P00, P01, P02, P11, P12, P22 = x[oz + 3], x[oz + 4], x[oz + 5], x[oz + 6], x[oz + 7], x[oz + 8]
        q0 = P00 * f0 + P01 * f1 + P02 * f2
        q1 = P01 * f0 + P11 * f1 + P12 * f2
        q2 = P02 * f0 + P12 * f1 + P22 * f2
        out[oz], out[oz + 1], out[oz + 2] = eps * q0, eps * q1, eps * q2
        # PP = P P (symmetric)
        pp00 = P00 * P00 + P01 * P01 + P02 * P02
        pp01 = P00 * P01 + P01 * P11 + P02 * P12
        pp02 = P00 * P02 + P01 * P12 + P02 * P22
        pp11 = P01 * P01 + P11 * P11 + P12 * P12
        pp12 = P01 * P02 + P11 * P12 + P12 * P22
        pp22 = P02 * P02 + P12 * P12 + P22 * P22
        out[oz + 3] = lf * (P00 - pp00 / pmax) - q0 * q0 / m2
        out[oz + 4] = lf * (P01 - pp01 / pmax) - q0 * q1 / m2
        out[oz + 5] = lf * (P02 - pp02 / pmax) - q0 * q2 / m2
        out[oz + 6] = lf * (P11 - pp11 / pmax) - q1 * q1 / m2
        out[oz + 7] = lf * (P12 - pp12 / pmax) - q1 * q2 / m2
        out[oz + 8] = lf * (P22 - pp22 / pmax) - q2 * q2 / m2
        return
    e0, e1, e2 = eps * f0, eps * f1, eps * f2
    y0 = prm[oe] * e0 + prm[oe + 1] * e1 + prm[oe + 2] * e2
    y1 = prm[oe + 3] * e0 + prm[oe + 4] * e1 + prm[oe + 5] * e2
    y2 = prm[oe + 6] * e0 + prm[oe + 7] * e1 + prm[oe + 8] * e2
    if est == EST_PROJECTION and x[oz] <= prm[oe + 10] and y0 < 0.0:
        # projection keeping r_hat >= r_min
        k = y0 / prm[oe]
        y0, y1, y2 = y0 - prm[oe] * k, y1 - prm[oe + 3] * k, y2 - prm[oe + 6] * k
    out[oz], out[oz + 1], out[oz + 2] = y0, y1, y2


# The four helpers below are the parts of the vector field that rhs and rhs_actuated share.  inline="always"
# (numba-IR inlining into each caller): as separate calls, LLVM kept _plant_rates and _exosystem_rate out of
# line and rhs_actuated_many cost 6-8 % more per state (Padé-2 / Padé-8 delays, best of 20 on a loaded machine;
# a test "if u_d != 0" before the addition cost about as much).
@njit(cache=True, inline="always")
def _kinematic_rate(x, out):
    """:math:`\\dot q = G(q) v` of the reduced dynamics (2.16) (:math:`G` of (2.11)) into ``out[0:5]``."""
    thh, vb = x[4], x[7]
    out[0] = x[5]
    out[1] = x[6]
    out[2] = math.cos(thh) * vb
    out[3] = math.sin(thh) * vb
    out[4] = x[8]


@njit(cache=True, inline="always")
def _disturbed(ws):
    """True when the generalized-force disturbance :math:`u_d` = ``ws[4:8]`` is not zero."""
    return ws[4] != 0.0 or ws[5] != 0.0 or ws[6] != 0.0 or ws[7] != 0.0


@njit(cache=True, inline="always")
def _plant_rates(x, u, ws, flags, prm, M, mv, out):
    """The plant's acceleration for the force ``u`` (4,) before the static actuator, into ``out[5:9]``.

    :math:`u_a = \\operatorname{sat}_{u_{max}}(k \\odot u)` (:func:`apply_actuator`) plus the disturbance
    :math:`u_d` = ``ws[4:8]`` (added without a test: zero in runs);
    :math:`\\dot v = M(q)^{-1}(u_a + u_d - m(q, v))`, Eq. (2.17), with the PLANT's :math:`M` (2.25) and
    :math:`m` (2.26) (``prm[P_PLANT:]``).  Shared by :func:`rhs` (``u`` the preliminary feedback (2.27))
    and :func:`rhs_actuated` (``u`` the actuator stages' output).  ``u`` is overwritten; ``M`` (4, 4),
    ``mv`` (4,): scratch.  Returns False when the solve is singular.
    """
    apply_actuator(u, flags, prm)
    for i in range(4):
        u[i] += ws[4 + i]
    _reduced_inertia(x, prm, P_PLANT, M)
    _reduced_bias(x, prm, P_PLANT, mv)
    for i in range(4):
        u[i] -= mv[i]
    ok = _solve4(M, u)
    out[5], out[6], out[7], out[8] = u[0], u[1], u[2], u[3]
    return ok


@njit(cache=True, inline="always")
def _exosystem_rate(x, flags, prm, out):
    """:math:`\\dot w = S w`, Eq. (3.6a), into ``out[9:9 + r]``: ``w`` = ``x[9:9 + r]``, :math:`S` (r x r,
    row-major) at ``prm[flags[F_OFF_EXO]:]``."""
    r = flags[F_R]
    oe = flags[F_OFF_EXO]
    for i in range(r):
        s = 0.0
        for j in range(r):
            s += prm[oe + i * r + j] * x[9 + j]
        out[9 + i] = s


@njit(cache=True)
def rhs(t, x, ws, flags, prm, out, scratch):
    """Closed-loop vector field at one state into ``out`` (``ClosedLoop._rhs``).

    :math:`\\dot q = G(q) v` (:func:`_kinematic_rate`); :math:`\\dot v = \\tau` (matched, (2.28)) or
    :math:`M(q)^{-1}(u_a - m)` (2.17) with the plant's :math:`M, m` (mismatch or a static actuator,
    :func:`_plant_rates`), :math:`u_a = \\operatorname{sat}_{u_{max}}(k \\odot (\\hat m + \\hat M\\tau))`
    ((2.27), :func:`apply_actuator`); :math:`\\dot w = S w` (3.6a, :func:`_exosystem_rate`); an adaptive
    controller's estimator states by its law (Ch. 4, :func:`_estimator_rate`).  A generalized-force
    disturbance :math:`u_d` = ``ws[4:8]`` is added
    to :math:`u_a` (``ClosedLoop._rhs(t, x, u_d)``; zero in runs).  ``ws`` (8,): the projection's
    warm start (0, 1), the held sensor sample (2, 3), :math:`u_d` (4-7).  ``scratch``: float64
    (32,).  Returns False when the plant's linear solve is singular.
    """
    tau1, tau2, tau3, tau4, pl, _e1 = controller_tau(t, x, ws, flags, prm)
    _kinematic_rate(x, out)
    ok = True
    # a generalized-force disturbance u_d in ws[4:8] (the python-control export's input; 0 in runs)
    if flags[F_MATCHED] == 1 and not _disturbed(ws):
        out[5], out[6], out[7], out[8] = tau1, tau2, tau3, tau4
    else:
        M = scratch[:16].reshape((4, 4))
        tau = scratch[16:20]
        u = scratch[20:24]
        mv = scratch[24:28]
        tau[0], tau[1], tau[2], tau[3] = tau1, tau2, tau3, tau4
        preliminary_feedback(x, tau, prm, u, M, mv)
        ok = _plant_rates(x, u, ws, flags, prm, M, mv, out)
    _exosystem_rate(x, flags, prm, out)
    if flags[F_CTRL] != CTRL_KNOWN:
        thh, vb = x[4], x[7]
        l1, l2 = prm[P_CTRL], prm[P_CTRL + 1]
        th1, th2 = x[0], x[1]
        w1, w2 = x[5], x[6]
        s1, c1 = math.sin(th1), math.cos(th1)
        s12, c12 = math.sin(th1 + th2), math.cos(th1 + th2)
        p0, p1 = x[2] + l1 * c1 + l2 * c12, x[3] + l1 * s1 + l2 * s12
        pd0 = (-l1 * s1 - l2 * s12) * w1 - l2 * s12 * w2 + math.cos(thh) * vb
        pd1 = (l1 * c1 + l2 * c12) * w1 + l2 * c12 * w2 + math.sin(thh) * vb
        _estimator_rate(x, p0, p1, pd0, pd1, pl[0], pl[2], flags, prm, out)
    return ok


# ================================================================== actuator dynamics (mmctl.actuation)
#: Kinds of an actuator stage (:func:`mmctl.engine.compile.compile_actuator`).
ACT_LTI = 0  # PadeDelay: the same (A, B, C, D) on each channel, n states per channel
ACT_RATE = 1  # RateLimiter: clip(K (sat(c) - z), -r, r), a = z (limited) or c
#: The actuator's flags follow the plain loop's in ``flags`` from ``F_LEN`` on: [n_stages, (kind, offset of
#: its parameters in ``prm``, offset of its states in the actuator state, states per channel) per stage]
A_STRIDE = 4


@njit(cache=True)
def actuator_stage(z0, x, cin, aout, stage, o, n, prm, out):
    """One actuator stage (``stage``: ``ACT_LTI`` or ``ACT_RATE``): input ``cin`` (4,) -> output ``aout`` (4,), its state rate into ``out[z0:]``.

    ``ACT_LTI`` (:class:`mmctl.actuation.PadeDelay`), per channel :math:`i` with
    :math:`z_i` = ``x[z0 + i n : z0 + (i + 1) n]``: :math:`\\dot z_i = A z_i + B c_i`,
    :math:`a_i = C z_i + D c_i`; ``prm[o:]`` = A (n x n row-major), B (n), C (n), D.
    ``ACT_RATE`` (:class:`mmctl.ratelimit.RateLimiter`): :math:`\\dot z_i =
    \\operatorname{clip}(K(\\operatorname{sat}_{u_{max,i}}(c_i) - z_i), -r_i, r_i)`,
    :math:`a_i = z_i` on a limited channel, :math:`c_i` on the others; ``prm[o:]`` = K, r (4),
    u_max (4), limited (4, 1.0/0.0).
    """
    if stage == ACT_LTI:
        oa, ob = o, o + n * n
        oc = ob + n
        d = prm[oc + n]
        for i in range(4):
            zi = z0 + i * n
            ci = cin[i]
            acc = 0.0
            for k in range(n):
                s = 0.0
                for j in range(n):
                    s += prm[oa + k * n + j] * x[zi + j]
                out[zi + k] = s + prm[ob + k] * ci
                acc += prm[oc + k] * x[zi + k]
            aout[i] = acc + d * ci
    else:
        K = prm[o]
        for i in range(4):
            lim = prm[o + 5 + i]
            ci = cin[i]
            cs = ci
            if cs > lim:
                cs = lim
            elif cs < -lim:
                cs = -lim
            r = prm[o + 1 + i]
            zd = K * (cs - x[z0 + i])
            if zd > r:
                zd = r
            elif zd < -r:
                zd = -r
            out[z0 + i] = zd
            aout[i] = x[z0 + i] if prm[o + 9 + i] != 0.0 else ci


@njit(cache=True)
def rhs_actuated(t, x, ws, flags, prm, out, scratch):
    """Vector field of an actuated loop at one state into ``out`` (``ActuatedLoop._rhs``, point ``"input"``).

    ``x`` = (q, v, w, z), the plain loop's ``flags[F_NSTATE]`` states then the actuator's.  The
    command is the preliminary feedback's force :math:`c = \\hat m + \\hat M \\tau` (2.27) with
    :math:`\\tau` of (3.10); the actuator stages (:func:`actuator_stage`, in series: each one's
    output is the next one's input) give :math:`\\dot z` and the applied :math:`a`; the plant
    receives :math:`\\operatorname{sat}_{u_{max}}(k \\odot a)` (:func:`apply_actuator`) plus the
    disturbance ``ws[4:8]``: :math:`\\dot v = M(q)^{-1}(u - m(q, v))` (2.17) with the PLANT's
    parameters (:func:`_plant_rates`, shared with :func:`rhs`); :math:`\\dot q = G(q) v`, :math:`\\dot w = S w`
    (3.6a).  ``flags``, ``prm``: the plain loop's, the actuator's appended
    (:func:`mmctl.engine.compile.compile_actuator`).  ``scratch``: float64 (40,).
    Returns False when the plant's linear solve is singular.

    Known-path loops only: no estimator rate, unlike :func:`rhs` (an :class:`mmctl.actuation.ActuatedLoop`
    refuses an adaptive loop, ``controller.kind``, so :class:`mmctl.engine.field.ActuatedField` never
    brings one here).
    """
    tau1, tau2, tau3, tau4, _pl, _e1 = controller_tau(t, x, ws, flags, prm)
    _kinematic_rate(x, out)
    M = scratch[:16].reshape((4, 4))
    tau = scratch[16:20]
    u = scratch[20:24]
    mv = scratch[24:28]
    buf0 = scratch[28:32]
    buf1 = scratch[32:36]
    tau[0], tau[1], tau[2], tau[3] = tau1, tau2, tau3, tau4
    preliminary_feedback(x, tau, prm, u, M, mv)  # the command c, Eq. (2.27)
    nb = flags[F_NSTATE]
    src = u
    for s in range(flags[F_LEN]):
        b = F_LEN + 1 + A_STRIDE * s
        dst = buf0 if s % 2 == 0 else buf1
        actuator_stage(nb + flags[b + 2], x, src, dst, flags[b], flags[b + 1], flags[b + 3], prm, out)
        src = dst
    for i in range(4):
        u[i] = src[i]  # the applied a (the command itself without stages)
    ok = _plant_rates(x, u, ws, flags, prm, M, mv, out)
    _exosystem_rate(x, flags, prm, out)
    return ok


@njit(cache=True)
def domain(x, ws, flags, prm):
    """``(det dh_q G, margin, second_gap)`` at one state (``PathFollowingController._domain_single``)."""
    th1, th2, xb, yb, thh = x[0], x[1], x[2], x[3], x[4]
    l1, l2 = prm[P_CTRL], prm[P_CTRL + 1]
    p0 = xb + l1 * math.cos(th1) + l2 * math.cos(th1 + th2)
    p1 = yb + l1 * math.sin(th1) + l2 * math.sin(th1 + th2)
    det = -(l1 * math.cos(th1 - thh) + l2 * math.cos(th1 + th2 - thh))
    if flags[F_CTRL] != CTRL_KNOWN:
        # the estimated circle's margin and the true projection's (noise-free reading)
        sm, _rm, _st, _lam, margin_true, gap_true = sensor_reading(0.0, x, ws, flags, prm, False)
        r_hat, ch0, ch1 = _estimated_circle(x, p0, p1, sm, flags, prm)
        rho = math.hypot(p0 - ch0, p1 - ch1)
        return det, min(rho / max(abs(r_hat), 1e-300), margin_true), gap_true
    if flags[F_OUT] == OUT_CIRCLE:
        c0, c1 = prm[P_CIRC_R + 1], prm[P_CIRC_R + 2]
        rho = math.hypot(p0 - c0, p1 - c1)
        return det, rho / prm[P_CIRC_R], (math.inf if rho > 0.0 else 0.0)
    lam, gap = project(p0, p1, ws, flags, prm)
    _dist, margin = projection_fields(p0, p1, lam, flags, prm)
    return det, margin, gap


@njit(cache=True)
def _event_value(x, k, ws, flags, prm, thr):
    det, margin, gap = domain(x, ws, flags, prm)
    if k == 0:
        return abs(det) - thr[0]
    if k == 1:
        return margin - thr[1]
    return min(gap, 1e6) - thr[2]


@njit(cache=True)
def _event_values(x, ws, flags, prm, thr, ev):
    """The three event functions (det, margin, gap) at ``x`` into ``ev`` (one projection)."""
    det, margin, gap = domain(x, ws, flags, prm)
    ev[0] = abs(det) - thr[0]
    ev[1] = margin - thr[1]
    ev[2] = min(gap, 1e6) - thr[2]


# ================================================================== python-callable wrappers (tests)
@njit(cache=True)
def rhs_batch(X, flags, prm, warm, t=0.0, held_s=0.0, held_rate=0.0):
    """Vector field at time ``t`` at each row of ``X`` (M, n); ``warm`` (M,) previous lambda* (NaN: cold).

    ``held_s, held_rate``: the held sensor sample of a sampled-data loop (``flags[F_HOLD] == 1``).
    """
    M, n = X.shape
    out = np.empty((M, n))
    ws = np.zeros(8)
    ws[2], ws[3] = held_s, held_rate
    scratch = np.zeros(32)
    for i in range(M):
        ws[0] = warm[i]
        ws[1] = 0.0 if math.isnan(warm[i]) else 1.0
        ok = rhs(t, X[i], ws, flags, prm, out[i], scratch)
        if not ok:
            out[i, :] = np.nan
    return out


@njit(cache=True)
def project_batch(P, warm, flags, prm):
    """``(lam, gap, dist, margin)`` for each point of ``P`` (M, 2); ``warm`` (M,) (NaN: cold)."""
    M = P.shape[0]
    res = np.empty((M, 4))
    ws = np.zeros(8)
    for i in range(M):
        ws[0] = warm[i]
        ws[1] = 0.0 if math.isnan(warm[i]) else 1.0
        lam, gap = project(P[i, 0], P[i, 1], ws, flags, prm)
        dist, margin = projection_fields(P[i, 0], P[i, 1], lam, flags, prm)
        res[i, 0], res[i, 1], res[i, 2], res[i, 3] = lam, gap, dist, margin
    return res


@njit(cache=True)
def domain_batch(X, flags, prm):
    """``(det, margin, gap)`` at each row of ``X`` (cold projection)."""
    M = X.shape[0]
    res = np.empty((M, 3))
    ws = np.zeros(8)
    for i in range(M):
        ws[1] = 0.0
        det, margin, gap = domain(X[i], ws, flags, prm)
        res[i, 0], res[i, 1], res[i, 2] = det, margin, gap
    return res


# ================================================================== DOP853 with domain events
@njit(cache=True)
def _rms(v, scale):
    s = 0.0
    for i in range(v.size):
        e = v[i] / scale[i]
        s += e * e
    return math.sqrt(s / v.size)


@njit(cache=True)
def _dense_eval(F, y_old, t_old, h, t, out):
    """DOP853 dense output (SciPy's ``Dop853DenseOutput``) at ``t`` into ``out``."""
    x = (t - t_old) / h
    n = y_old.size
    for j in range(n):
        out[j] = 0.0
    for i in range(7):
        for j in range(n):
            out[j] += F[6 - i, j]
        if i % 2 == 0:
            for j in range(n):
                out[j] *= x
        else:
            for j in range(n):
                out[j] *= 1.0 - x
    for j in range(n):
        out[j] += y_old[j]


@njit(cache=True)
def _brent_event(k, a, b, fa, fb, F, y_old, t_old, h, ws, flags, prm, thr, tmp, xtol):
    """Root of event ``k`` on the step's dense output in ``[a, b]`` (SciPy's ``brentq``, rtol 4 eps)."""
    rtol = 4.0 * 2.220446049250313e-16
    xpre, xcur = a, b
    fpre, fcur = fa, fb
    xblk = 0.0
    fblk = 0.0
    spre = scur = 0.0
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    if (fpre > 0.0) == (fcur > 0.0):
        return b
    for _ in range(100):
        if fpre != 0.0 and fcur != 0.0 and ((fpre < 0.0) != (fcur < 0.0)):
            xblk = xpre
            fblk = fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre = xcur
            xcur = xblk
            xblk = xpre
            fpre = fcur
            fcur = fblk
            fblk = fpre
        delta = (xtol + rtol * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):
                spre = scur
                scur = stry
            else:
                spre = sbis
                scur = sbis
        else:
            spre = sbis
            scur = sbis
        xpre = xcur
        fpre = fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0.0 else -delta
        _dense_eval(F, y_old, t_old, h, xcur, tmp)
        fcur = _event_value(tmp, k, ws, flags, prm, thr)
    return xcur


@njit(cache=True)
def _finite(v):
    for i in range(v.size):
        if not math.isfinite(v[i]):
            return False
    return True


@njit(cache=True)
def _sample_metrics(x, t, ws, flags, prm, acc, first):
    """Accumulate the metrics of ``mmctl.simulate._metrics`` at one output sample.

    ``acc``: [e_pf, final_dist, max|u|, max|u1..u4|, winding, laps, min|det|, final |e1|,
    t_end, (n_rhs), t_prev, |dist|_prev, angle_prev, lam_prev] (17).
    """
    tau1, tau2, tau3, tau4, pl, e1 = controller_tau(t, x, ws, flags, prm)
    l1, l2 = prm[P_CTRL], prm[P_CTRL + 1]
    th1, th2, thh = x[0], x[1], x[4]
    y1 = x[2] + l1 * math.cos(th1) + l2 * math.cos(th1 + th2)
    y2 = x[3] + l1 * math.sin(th1) + l2 * math.sin(th1 + th2)
    det = -(l1 * math.cos(th1 - thh) + l2 * math.cos(th1 + th2 - thh))
    dist = abs(pl[12])
    lam = pl[11]
    ang = math.atan2(y2 - prm[P_CENTROID + 1], y1 - prm[P_CENTROID])
    scratch = np.empty(32)
    M = scratch[:16].reshape((4, 4))
    tau = scratch[16:20]
    u = scratch[20:24]
    mv = scratch[24:28]
    tau[0], tau[1], tau[2], tau[3] = tau1, tau2, tau3, tau4
    preliminary_feedback(x, tau, prm, u, M, mv)
    apply_actuator(u, flags, prm)  # the force the plant receives (ClosedLoop.signals)
    if first:
        for i in range(13):
            acc[i] = 0.0
        acc[9] = math.inf
    else:
        # Eq. (3.42), trapezoid rule on the output grid
        acc[0] += 0.5 * (acc[14] + dist) * (t - acc[13])
        acc[7] += _wrap(ang - acc[15]) / TWO_PI
        acc[8] += _wrap(lam - acc[16]) / TWO_PI
    acc[1] = dist
    for i in range(4):
        a = abs(u[i])
        if a > acc[3 + i]:
            acc[3 + i] = a
        if a > acc[2]:
            acc[2] = a
    if abs(det) < acc[9]:
        acc[9] = abs(det)
    acc[10] = abs(e1)
    acc[11] = t
    acc[13], acc[14], acc[15], acc[16] = t, dist, ang, lam


@njit(cache=True)
def integrate(x0, flags, prm, t_final, rtol, atol, max_step, grid, thr, out_t, out_x, keep, acc, held):
    """One closed-loop run: DOP853 (SciPy's error control and dense output) with domain events.

    Parameters
    ----------
    x0 : (n,) initial state.  flags, prm : the compiled loop.
    t_final, rtol, atol, max_step : as :class:`mmctl.simulate.SimOptions`.
    grid : (T,) output times, ``grid[0] = 0``.
    thr : (6,) ``det_min, margin_min, gap_min, max_state, max_rhs_evals, step floor`` (the last
        three: the numerical guards, stop codes ``STOP_DIVERGED``, ``STOP_RHS_BUDGET``,
        ``STOP_STEP_SIZE``).
    out_t, out_x : (T + 1,), (T + 1, n) output samples when ``keep``; else shape (1,), (1, n)
        holding the last sample.
    acc : (17,) metrics accumulated on the output samples (see :func:`_sample_metrics`).
    held : (S, 2) the held sensor samples :math:`(s, \\dot s)` of the hold instants
        :math:`t_k = k h` (written for ``k < S``; a sampled-data loop only, else unused).

    Returns
    -------
    (code, n_out, t_stop, n_rhs, t_fail)
        ``code`` a ``STOP_*``; ``n_out`` samples written; ``t_stop`` the time of the cut (event)
        or of the failure; ``t_fail`` the stage time of a non-finite field.

    Notes
    -----
    Each accepted step: the events :math:`|\\det dh_q G| - det_{min}`, margin - margin_min,
    min(gap, 1e6) - gap_min at the step's end; a sign change from + is located on the
    dense output by Brent's method (xtol 1e-12) and the run is cut at the earliest root.  The
    dense output (3 extra stages) is built only when an output sample or an event falls in
    the step.

    A sample-and-hold sensor (``flags[F_HOLD] == 1``, period :math:`h` = ``prm[P_HOLD]``) makes
    the loop a sampled-data system, integrated exactly as :func:`mmctl.simulate.simulate_sampled`
    does: interval by interval, :math:`[t_k, \\min(t_{k+1}, t_{final})]`, each a fresh DOP853
    run (initial step selection, ``max_step`` at most :math:`h`) with the sample taken at
    :math:`t_k` on the TRUE state (:func:`take_sample`) held in the kernel's state; an output
    time on :math:`t_{k+1}` belongs to the next interval (it sees the next sample).
    """
    n = x0.size
    Kst = np.empty((_N_EXT, n))
    F = np.empty((7, n))
    y = x0.copy()
    y_new = np.empty(n)
    f = np.empty(n)
    tmp = np.empty(n)
    scale = np.empty(n)
    err5 = np.empty(n)
    err3 = np.empty(n)
    scratch = np.zeros(32)
    ws = np.zeros(8)
    n_rhs = 0
    T = grid.size
    n_out = 0
    t = 0.0
    # first sample
    out_t[0] = 0.0
    out_x[0, :] = x0
    ev_prev = np.empty(3)
    ev_new = np.empty(3)
    _event_values(y, ws, flags, prm, thr, ev_prev)
    for k in range(3):
        if not ev_prev[k] > 0.0:
            for i in range(acc.size):
                acc[i] = np.nan
            return STOP_INITIAL, 0, 0.0, 0, float(k)
    sampled = flags[F_HOLD] == 1
    hold = prm[P_HOLD]
    n_seg = 1
    h_max = max_step
    if sampled:
        n_seg = int(math.ceil(t_final / hold - 1e-9))
        h_max = min(max_step, hold)
        take_sample(0, y, ws, flags, prm)
        if held.shape[0] > 0:
            held[0, 0], held[0, 1] = ws[2], ws[3]
    _sample_metrics(x0, 0.0, ws, flags, prm, acc, True)
    n_out = 1
    gi = 1
    for seg in range(n_seg):
        t_bound = t_final
        # an output time on the interval's end belongs to the next interval (not to the last one)
        exclusive = False
        if sampled:
            t_bound = min((seg + 1) * hold, t_final)
            exclusive = seg < n_seg - 1
            if seg > 0:
                take_sample(seg, y, ws, flags, prm)
                if seg < held.shape[0]:
                    held[seg, 0], held[seg, 1] = ws[2], ws[3]
        ok = rhs(t, y, ws, flags, prm, f, scratch)
        n_rhs += 1
        if not ok or not _finite(f):
            return STOP_NONFINITE_RHS, n_out, t, n_rhs, t
        # select_initial_step (SciPy common.py), order 7, on [t, t_bound]
        interval = t_bound - t
        for i in range(n):
            scale[i] = atol + abs(y[i]) * rtol
        d0 = _rms(y, scale)
        d1 = _rms(f, scale)
        if d0 < 1e-5 or d1 < 1e-5:
            h0 = 1e-6
        else:
            h0 = 0.01 * d0 / d1
        h0 = min(h0, interval)
        for i in range(n):
            tmp[i] = y[i] + h0 * f[i]
        ok = rhs(t + h0, tmp, ws, flags, prm, err3, scratch)
        n_rhs += 1
        if not ok or not _finite(err3):
            return STOP_NONFINITE_RHS, n_out, t, n_rhs, t + h0
        for i in range(n):
            err5[i] = err3[i] - f[i]
        d2 = _rms(err5, scale) / h0
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
        h_abs = min(100.0 * h0, h1, interval, h_max)
        n_short = 0
        while t < t_bound:
            min_step = 10.0 * abs(np.nextafter(t, math.inf) - t)
            if h_abs > h_max:
                h_abs = h_max
            elif h_abs < min_step:
                h_abs = min_step
            accepted = False
            rejected = False
            h = 0.0
            t_new = t
            while not accepted:
                if h_abs < min_step:
                    return STOP_FAILED, n_out, t, n_rhs, t
                h = h_abs
                t_new = t + h
                if t_new - t_bound > 0.0:
                    t_new = t_bound
                h = t_new - t
                h_abs = abs(h)
                for j in range(n):
                    Kst[0, j] = f[j]
                for s in range(1, _N_STAGES):
                    for j in range(n):
                        acc_j = 0.0
                        for m in range(s):
                            acc_j += Kst[m, j] * _A[s, m]
                        tmp[j] = y[j] + acc_j * h
                    ok = rhs(t + _C[s] * h, tmp, ws, flags, prm, Kst[s], scratch)
                    n_rhs += 1
                    if not ok or not _finite(Kst[s]):
                        return STOP_NONFINITE_RHS, n_out, t, n_rhs, t + _C[s] * h
                for j in range(n):
                    acc_j = 0.0
                    for m in range(_N_STAGES):
                        acc_j += Kst[m, j] * _B[m]
                    y_new[j] = y[j] + h * acc_j
                ok = rhs(t + h, y_new, ws, flags, prm, Kst[_N_STAGES], scratch)
                n_rhs += 1
                if not ok or not _finite(Kst[_N_STAGES]):
                    return STOP_NONFINITE_RHS, n_out, t, n_rhs, t + h
                for j in range(n):
                    scale[j] = atol + max(abs(y[j]), abs(y_new[j])) * rtol
                    e5 = 0.0
                    e3 = 0.0
                    for m in range(_N_STAGES + 1):
                        e5 += Kst[m, j] * _E5[m]
                        e3 += Kst[m, j] * _E3[m]
                    err5[j] = e5 / scale[j]
                    err3[j] = e3 / scale[j]
                n5 = 0.0
                n3 = 0.0
                for j in range(n):
                    n5 += err5[j] * err5[j]
                    n3 += err3[j] * err3[j]
                if n5 == 0.0 and n3 == 0.0:
                    error_norm = 0.0
                else:
                    error_norm = abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * n)
                if error_norm < 1.0:
                    if error_norm == 0.0:
                        factor = MAX_FACTOR
                    else:
                        factor = min(MAX_FACTOR, SAFETY * error_norm**_ERR_EXP)
                    if rejected:
                        factor = min(1.0, factor)
                    h_abs *= factor
                    accepted = True
                else:
                    h_abs *= max(MIN_FACTOR, SAFETY * error_norm**_ERR_EXP)
                    rejected = True
            t_old = t
            # domain events at the step's end
            need_dense = gi < T and grid[gi] <= t_new + 1e-12 and not (exclusive and grid[gi] >= t_bound - 1e-12)
            crossing = False
            _event_values(y_new, ws, flags, prm, thr, ev_new)
            for k in range(3):
                if not ev_new[k] > 0.0 and ev_prev[k] > 0.0:
                    crossing = True
            t_cut = math.inf
            cut = -1
            if need_dense or crossing:
                # extra stages of the dense output (SciPy's DOP853._dense_output_impl)
                for s in range(_N_STAGES + 1, _N_EXT):
                    for j in range(n):
                        acc_j = 0.0
                        for m in range(s):
                            acc_j += Kst[m, j] * _A[s, m]
                        tmp[j] = y[j] + acc_j * h
                    ok = rhs(t_old + _C[s] * h, tmp, ws, flags, prm, Kst[s], scratch)
                    n_rhs += 1
                    if not ok or not _finite(Kst[s]):
                        return STOP_NONFINITE_RHS, n_out, t, n_rhs, t_old + _C[s] * h
                for j in range(n):
                    dlt = y_new[j] - y[j]
                    F[0, j] = dlt
                    F[1, j] = h * Kst[0, j] - dlt
                    F[2, j] = 2.0 * dlt - h * (Kst[_N_STAGES, j] + Kst[0, j])
                    for r_ in range(4):
                        acc_j = 0.0
                        for m in range(_N_EXT):
                            acc_j += _D[r_, m] * Kst[m, j]
                        F[3 + r_, j] = h * acc_j
                if crossing:
                    for k in range(3):
                        if not ev_new[k] > 0.0 and ev_prev[k] > 0.0:
                            root = _brent_event(k, t_old, t_new, ev_prev[k], ev_new[k], F, y, t_old, h, ws, flags, prm, thr, tmp, 1e-12)
                            if root < t_cut:
                                t_cut = root
                                cut = k
            t_end = t_new if cut < 0 else t_cut
            while gi < T and grid[gi] <= t_end + 1e-12 and not (exclusive and grid[gi] >= t_bound - 1e-12):
                _dense_eval(F, y, t_old, h, grid[gi], tmp)
                wi = n_out if keep else 0
                out_t[wi] = grid[gi]
                out_x[wi, :] = tmp
                _sample_metrics(tmp, grid[gi], ws, flags, prm, acc, False)
                n_out += 1
                gi += 1
            if cut >= 0:
                if acc[11] < t_cut - 1e-12:
                    _dense_eval(F, y, t_old, h, t_cut, tmp)
                    wi = n_out if keep else 0
                    out_t[wi] = t_cut
                    out_x[wi, :] = tmp
                    _sample_metrics(tmp, t_cut, ws, flags, prm, acc, False)
                    n_out += 1
                return STOP_DET + cut, n_out, t_cut, n_rhs, t_cut
            if not _finite(y_new):
                return STOP_NONFINITE_STATE, n_out, t_new, n_rhs, t_new
            # the numerical guards (issue 13), on the accepted step; the samples up to t_new are kept
            big = 0.0
            for j in range(n):
                if abs(y_new[j]) > big:
                    big = abs(y_new[j])
            if big > thr[3]:
                return STOP_DIVERGED, n_out, t_new, n_rhs, big
            if n_rhs >= thr[4]:
                return STOP_RHS_BUDGET, n_out, t_new, n_rhs, float(n_rhs)
            if h < thr[5] and t_new < t_bound:
                n_short += 1
                if n_short >= STEP_FLOOR_COUNT:
                    return STOP_STEP_SIZE, n_out, t_new, n_rhs, h
            else:
                n_short = 0
            for j in range(n):
                y[j] = y_new[j]
                f[j] = Kst[_N_STAGES, j]
            for k in range(3):
                ev_prev[k] = ev_new[k]
            t = t_new
    return STOP_COMPLETED, n_out, t, n_rhs, t


@njit(cache=True)
def integrate_ensemble(X0, flags, P, t_final, rtol, atol, max_step, grid, thr, keep, out_t, out_x, acc, res, held):
    """Members ``X0[i]``, ``P[i]`` integrated one after the other by :func:`integrate`.

    ``out_t`` (N, T + 1), ``out_x`` (N, T + 1, n) when ``keep`` (else shape (N, 1[, n]));
    ``acc`` (N, 17) metrics; ``res`` (N, 5): code, n_out, t_stop, n_rhs, t_fail; ``held``
    (N, S, 2) the held sensor samples of a sampled-data loop (S = 0: not kept).
    """
    N = X0.shape[0]
    for i in range(N):
        code, n_out, t_stop, n_rhs, t_fail = integrate(
            X0[i], flags, P[i], t_final, rtol, atol, max_step, grid, thr, out_t[i], out_x[i], keep, acc[i], held[i]
        )
        res[i, 0] = code
        res[i, 1] = n_out
        res[i, 2] = t_stop
        res[i, 3] = n_rhs
        res[i, 4] = t_fail


@njit(cache=True)
def rhs_one(t, x, flags, prm, ws):
    """Vector field at time ``t``, one state ``x`` (n,), warm start carried in ``ws`` (8,: lambda*, warm flag,
    held sample, u_d; see :func:`rhs`); returns ``(ok, xdot)``."""
    out = np.empty(x.size)
    scratch = np.zeros(32)
    ok = rhs(t, x, ws, flags, prm, out, scratch)
    return ok, out


@njit(cache=True)
def rhs_many(T, X, flags, prm, UD):
    """Vector field at times ``T`` (M,), rows of ``X`` (M, n) and disturbances ``UD`` (M, 4), cold projections;
    returns ``(ok (M,), Xdot (M, n))``."""
    M, n = X.shape
    out = np.empty((M, n))
    ok = np.empty(M, dtype=np.bool_)
    ws = np.zeros(8)
    scratch = np.zeros(32)
    for i in range(M):
        ws[1] = 0.0
        for j in range(4):
            ws[4 + j] = UD[i, j]
        ok[i] = rhs(T[i], X[i], ws, flags, prm, out[i], scratch)
    return ok, out


@njit(cache=True)
def rhs_actuated_one(t, x, flags, prm, ws):
    """:func:`rhs_actuated` at time ``t``, one state ``x`` (n,), warm start and u_d in ``ws`` (8,); ``(ok, xdot)``."""
    out = np.empty(x.size)
    scratch = np.zeros(40)
    ok = rhs_actuated(t, x, ws, flags, prm, out, scratch)
    return ok, out


@njit(cache=True)
def rhs_actuated_many(T, X, flags, prm, UD):
    """:func:`rhs_actuated` at times ``T`` (M,), rows of ``X`` (M, n), disturbances ``UD`` (M, 4), cold
    projections; returns ``(ok (M,), Xdot (M, n))``."""
    M, n = X.shape
    out = np.empty((M, n))
    ok = np.empty(M, dtype=np.bool_)
    ws = np.zeros(8)
    scratch = np.zeros(40)
    for i in range(M):
        ws[1] = 0.0
        for j in range(4):
            ws[4 + j] = UD[i, j]
        ok[i] = rhs_actuated(T[i], X[i], ws, flags, prm, out[i], scratch)
    return ok, out
