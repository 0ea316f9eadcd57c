"""A scenario in plain words: one line per section (robot, path, controller, timing law, gains, ...).

The report's "Scenario" box (:mod:`mmctl.report.html`) shows these lines.  They read the
scenario's data (its ``kind`` strings), which is why they live in the scenario package.
"""

from __future__ import annotations

__all__ = ["describe_scenario"]


def _num(x) -> str:
    return f"{x:.6g}"


def _vec(v) -> str:
    return "(" + ", ".join(_num(x) for x in v) + ")"


def describe_scenario(scenario) -> dict:
    """Plain-words lines on the robot, path, controller, timing law, gains (and estimator)."""
    s = scenario
    r, c = s.robot, s.controller_robot
    mismatch = [f"{k} (plant {getattr(r, k):g}, model {getattr(c, k):g})" for k in ("l1", "l2", "mb", "m1", "m2", "Iz")
                if getattr(r, k) != getattr(c, k)]
    robot = (f"SCARA arm l1 = {r.l1:g} m, l2 = {r.l2:g} m on a differential-drive base; masses mb = {r.mb:g} kg, "
             f"m1 = {r.m1:g} kg, m2 = {r.m2:g} kg (point masses at the link ends), Iz = {r.Iz:g} kg m². ")
    robot += ("The controller's model differs from the plant in " + ", ".join(mismatch) + ".") if mismatch else \
        "The controller's model equals the plant (exact cancellation)."
    p = s.path
    if p.kind == "circle":
        path = f"circle of radius {p.radius:g} m centred at {_vec(p.center)} (Eq. (3.24))"
    elif p.kind == "ellipse":
        path = f"ellipse with semi-axes a = {p.a:g} m, b = {p.b:g} m centred at {_vec(p.center)}, rotated by {p.angle or 0:g} rad (Eq. (3.27))"
    elif p.kind == "spline":
        path = "periodic spline through " + (f"{len(p.waypoints)} waypoints" if p.waypoints else f"the waypoints of {p.file}")
    else:
        path = f"Fourier curve with {len(p.x_cos)} harmonics"
    k = s.controller.kind
    if k == "pf1":
        ctrl = (f"PF1, feedback linearization of the path-following outputs (Sec. 3.2, Eq. (3.10)); η2 variant "
                f"'{s.controller.variant}' ({'exact derivative of the closest-point parameter, ERRATA 5' if s.controller.variant == 'exact' else 'the literal Eq. (3.30)'}), "
                f"ξ1 = {'the implicit function s of the path' if s.controller.level == 'implicit' else 'the signed distance'}")
    elif k == "pf2":
        ctrl = "PF2, the osculating-circle approximation (Sec. 3.4, Eq. (3.38))"
    elif k == "adaptive-circle":
        ctrl = "adaptive PF1 on an unknown circle (Sec. 4.2), estimates frozen in dh_PF; v_t uses the measured ξ (ERRATA 14)"
    else:
        ctrl = "adaptive controller for a strictly convex curve on the estimated osculating circle (Sec. 4.3, Eq. (4.26))"
    t = s.timing
    if t.kind == "position":
        timing = (f"position tracking: λ_ref = arg exp(j Q w), ẇ = S w (Eq. (3.6)) with S = {[list(row) for row in t.S]}, "
                  f"Q = {list(t.Q)}, w(0) = {list(t.w0)}")
    elif len(t.S) == 1 and t.S[0][0] == 0.0:
        timing = f"velocity tracking of a constant η2_ref = {t.Q[0] * t.w0[0]:g} (Eq. (3.21), (3.33))"
    else:
        timing = f"velocity tracking: η2_ref = Q w, ẇ = S w (Eq. (3.21)) with S = {[list(row) for row in t.S]}, Q = {list(t.Q)}, w(0) = {list(t.w0)}"
    g = s.gains
    gains = (f"F_t = {list(g.F_t)}, F_k = {list(g.F_k)}, F_ζ = {[list(x) if isinstance(x, tuple) else x for x in g.F_zeta]}"
             " (with their signs, as they enter v = F x; the thesis prints them without)")
    out = {"Robot": robot, "Path": path, "Controller": ctrl, "Timing law": timing, "Gains": gains}
    if s.estimator is not None:
        e = s.estimator
        est = f"{e.kind} law, Ω(0) = {list(e.omega0)}, β = {e.beta:g}, radius {e.radius}"
        if e.gamma is not None:
            est += f", Γ = {[list(row) for row in e.gamma]}"
        out["Estimator"] = est
    if s.sensor is not None:
        z = s.sensor
        out["Sensor"] = (f"distance and rate sensors (Assumptions 4.1/4.2): noise std {z.noise_std:g} m, rate noise std "
                         f"{z.rate_noise_std:g} m/s, hold {z.hold:g} s, seed {z.seed}")
    q = s.initial.q
    out["Initial state"] = f"q(0) = {list(q)}, v(0) = {list(s.initial.v)}"
    sim = s.sim
    out["Integrator"] = (f"{sim.method}, rtol = {sim.rtol:g}, atol = {sim.atol:g}, max_step = {sim.max_step:g}, "
                         f"t_final = {sim.t_final:g} s, output every {sim.dt_output:g} s")
    return out
