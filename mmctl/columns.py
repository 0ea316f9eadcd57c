"""Units and meanings of every CSV column mmctl writes: one registry, one convention for all files.

The convention: every output folder holds ``columns.csv`` (:func:`write_columns`) beside
its CSVs, one row per ``file, column, unit, meaning``.  Units are SI written plainly
(``m``, ``rad/s``, ``N m``); ``1`` is a dimensionless number, ``text`` a label, ``bool`` a
flag, ``count`` an integer count.  A column whose unit depends on the scenario says so
in its unit (``rad or rad/s``) and its meaning.  ``docs/columns.md`` is generated from the
same registry (:func:`markdown_table`); ``tests/test_columns.py`` checks that every
column written by ``simulate``, ``orbit``, ``zero-dynamics``, ``pe`` and ``gains`` is here.

Conventions of the model (``mmctl.model``): configuration
:math:`q = (\\theta_1, \\theta_2, x_b, y_b, \\theta_h)`, pseudo-velocities
:math:`v = (\\dot\\theta_1, \\dot\\theta_2, v, \\dot\\theta_h)`, inputs
:math:`u = (\\tau_1, \\tau_2, a, \\alpha)` (generalized forces paired with :math:`v`),
auxiliary inputs ``tau1..tau4`` = :math:`\\dot v` after the preliminary feedback (2.27).
Imports nothing: it sits at the bottom of the layering.
"""

from __future__ import annotations

import csv
import io
import re

__all__ = ["COLUMNS", "PATTERNS", "UNKNOWN", "describe", "unit_of", "columns_rows", "write_columns", "markdown_table"]

#: The unit written for a column the registry does not know (a test keeps it out of every folder).
UNKNOWN = "?"

_TRACK = "rad or rad/s"

#: ``column: (unit, meaning)``.  Columns shared by several files mean the same everywhere.
COLUMNS: dict[str, tuple[str, str]] = {
    # --- timeseries.csv / orbit.csv: states
    "t": ("s", "time"),
    "theta1": ("rad", "absolute angle of link 1 in the inertial frame"),
    "theta2": ("rad", "elbow angle (link 2 relative to link 1)"),
    "xb": ("m", "base position x"),
    "yb": ("m", "base position y"),
    "thetah": ("rad", "base heading"),
    "dtheta1": ("rad/s", "rate of theta1"),
    "dtheta2": ("rad/s", "rate of theta2"),
    "v": ("m/s", "forward speed of the base"),
    "dthetah": ("rad/s", "turning rate of the base"),
    # outputs
    "y1": ("m", "end-effector position x"),
    "y2": ("m", "end-effector position y"),
    "y3": ("rad", "zeta_1 = theta2 (elbow), driven to 0"),
    "y4": ("rad", "zeta_2 = theta1 - thetah (link 1 relative to the base), driven to 0"),
    "xi1": ("m", "transversal output: signed distance to the path (positive outside), Eq. (3.8)"),
    "xi2": ("m/s", "rate of xi1"),
    "eta1": ("rad", "tangential output: path parameter lambda* of the closest point"),
    "eta2": ("rad/s", "rate of eta1 (d lambda*/dt)"),
    "e1": (_TRACK, "timing error: eta1 - lambda_ref [rad] (position timing) or eta2 - eta2_ref [rad/s] (velocity timing)"),
    "e2": ("rad/s", "timing error rate: eta2 - d lambda_ref/dt (position timing); 0 for velocity timing"),
    "reference": (_TRACK, "lambda_ref [rad] (position timing) or eta2_ref [rad/s] (velocity timing; times kappa for PF2)"),
    "lambda_star": ("rad", "path parameter of the closest point, in [0, 2 pi)"),
    "dist": ("m", "signed distance of the end effector to the path"),
    "margin": ("1", "non-degeneracy of the closest-point projection (0 at the centre of curvature)"),
    "second_gap": ("m", "how much farther the best competing closest point is (inf when none; 0 on the medial axis)"),
    "det_task": ("m", "determinant of the task Jacobian dh_q G, -(l1 cos y4 + l2 cos(y3 + y4)) (ERRATA 4)"),
    "tau1": ("rad/s^2", "auxiliary input: angular acceleration of theta1 (Eq. (2.28))"),
    "tau2": ("rad/s^2", "auxiliary input: angular acceleration of theta2"),
    "tau3": ("m/s^2", "auxiliary input: forward acceleration of the base"),
    "tau4": ("rad/s^2", "auxiliary input: angular acceleration of the base heading"),
    "u1": ("N m", "joint torque of link 1 (generalized force, Eq. (2.16))"),
    "u2": ("N m", "joint torque of link 2"),
    "u3": ("N", "forward force on the base"),
    "u4": ("N m", "turning torque on the base"),
    # adaptive (Ch. 4) signals
    "r_hat": ("m", "estimated circle radius"),
    "c1_hat": ("m", "estimated circle centre x"),
    "c2_hat": ("m", "estimated circle centre y"),
    "r_law": ("m", "radius the control law uses (algebraic variant)"),
    "eps_est": ("m^2/s", "normalized estimation error, Eq. (4.9)"),
    "mu": ("m^2/s", "p'p_dot - xi1 xi2 of the linear parametric model, Eq. (4.6)"),
    "phi1": ("m/s", "regressor entry xi2, Eq. (4.6)"),
    "phi2": ("m/s", "regressor entry p_dot_1"),
    "phi3": ("m/s", "regressor entry p_dot_2"),
    "m2": ("1", "normalization 1 + beta |phi|^2 of the gradient law"),
    "s_meas": ("m", "measured arc length along the path (sensor)"),
    "sdot_meas": ("m/s", "measured rate of the arc length (sensor)"),
    "kappa_hat": ("1/m", "estimated curvature"),
    # --- metrics.csv
    "e_pf": ("m s", "path-following error: integral of |dist| dt, Eq. (3.42)"),
    "final_dist": ("m", "|dist| at the end of the run"),
    "max_abs_u": ("N m or N", "largest |u_i| over the run (u3 in N, the others in N m)"),
    "max_abs_u1": ("N m", "largest |u1|"),
    "max_abs_u2": ("N m", "largest |u2|"),
    "max_abs_u3": ("N", "largest |u3|"),
    "max_abs_u4": ("N m", "largest |u4|"),
    "winding": ("turns", "turns of the end effector about the curve's centroid"),
    "laps": ("turns", "progress of lambda* / 2 pi"),
    "min_abs_det": ("m", "smallest |det_task| over the run"),
    "final_tracking_error": (_TRACK, "|e1| at the end of the run"),
    "t_end": ("s", "time the run ended (t_final, or where it stopped)"),
    "n_rhs": ("count", "vector-field evaluations"),
    "status": ("text", "how the run ended (completed, left-domain, ...)"),
    "reason": ("text", "why the run stopped early (empty when it completed)"),
    # --- floquet.csv, internal_modes.csv
    "mode": ("count", "index of the Floquet mode"),
    "exponent_real": ("1/s", "real part of the Floquet exponent"),
    "exponent_imag": ("rad/s", "imaginary part of the Floquet exponent"),
    "multiplier_abs": ("1", "|Floquet multiplier| over one period (boundaries.csv: the critical multiplier's at the boundary)"),
    "attribution": ("text", "what the mode is (phase, internal, xi, zeta, tangential, ...)"),
    "log_multiplier_abs": ("1", "log |multiplier| over one period"),
    "block": ("count", "index of the periodic-Schur block the mode belongs to"),
    "block_size": ("count", "size of that block"),
    "block_mean_real": ("1/s", "mean real part of the exponents of the block"),
    "designed_pole_real": ("1/s", "real part of the designed pole the mode is attributed to"),
    "designed_pole_imag": ("rad/s", "imaginary part of that designed pole"),
    "designed_share": ("1", "share of the mode's eigenvector in the designed coordinates"),
    "words": ("text", "what the internal mode moves, in words"),
    # --- returns.csv
    "lap": ("count", "Poincare return number"),
    "period": ("s", "time between consecutive returns"),
    "return_distance": ("1", "distance between consecutive returns in the orbit's coordinates (mixed units, modulo whole turns)"),
    "thetah_advance_turns": ("turns", "base heading advance over the lap"),
    # --- internal_map.csv, internal_sweep.csv
    "theta0": ("rad", "base heading at the section"),
    "advance": ("rad", "advance of the base heading over one lap"),
    "advance_turns": ("turns", "advance / 2 pi"),
    "lap_time": ("s", "duration of the lap"),
    "L": ("m", "total arm length l1 + l2"),
    "classification": ("text", "stable / unstable / rotating internal dynamics"),
    "stable_exponent": ("1/s", "exponent of the stable fixed point of the lap map"),
    "unstable_exponent": ("1/s", "exponent of the unstable fixed point of the lap map"),
    "relative_rotation": ("turns/lap", "rotation of the heading relative to the path per lap"),
    "closed_form_stable": ("1/s", "towed-base closed form -|rate| sqrt((R/L)^2 - 1) (circles)"),
    # --- pe.csv, estimates.csv
    "lambda_min": ("m^2 s^-1", "smallest eigenvalue of the window's Gram matrix of phi (integral of phi phi' dt)"),
    "lambda_mid": ("m^2 s^-1", "middle eigenvalue of the Gram matrix"),
    "lambda_max": ("m^2 s^-1", "largest eigenvalue of the Gram matrix"),
    "cond": ("1", "condition number lambda_max / lambda_min"),
    "exc_r": ("m^2 s^-1", "excitation e_r = 1 / (G^-1)_rr of the radius"),
    "exc_c1": ("m^2 s^-1", "excitation of the centre x"),
    "exc_c2": ("m^2 s^-1", "excitation of the centre y"),
    "rel_r": ("1", "e_r / lambda_max (verdict against the threshold)"),
    "rel_c1": ("1", "e_c1 / lambda_max"),
    "rel_c2": ("1", "e_c2 / lambda_max"),
    "vmin_r": ("1", "least-excited direction, r component (unit vector)"),
    "vmin_c1": ("1", "least-excited direction, c1 component"),
    "vmin_c2": ("1", "least-excited direction, c2 component"),
    "r_true": ("m", "true radius (or of the osculating circle at the closest point)"),
    "c1_true": ("m", "true centre x"),
    "c2_true": ("m", "true centre y"),
    "r_err": ("m", "r_hat - r_true"),
    "c_err": ("m", "|c_hat - c_true|"),
    # --- zstar.csv, spectrum.csv, domain.csv
    "theta_h": ("rad", "base heading of the sampled point of Z*"),
    "output_residual": ("1", "|y_PF - (0, lambda0, 0, 0)| (mixed units: m and rad)"),
    "rank_dh": ("count", "rank of the output Jacobian"),
    "dim_Z": ("count", "dimension of Z"),
    "rank_constraints": ("count", "rank of the constraints on Z*"),
    "dim_Zstar": ("count", "dimension of Z*"),
    "rank_decoupling": ("count", "rank of the decoupling matrix"),
    "f_star_norm": ("1", "|f*| with the zeroing input (mixed units; 0 at an equilibrium)"),
    "jacobian_on_Zstar": ("1/s", "|J t*|: the closed-loop Jacobian along Z*"),
    "real": ("1/s", "real part of an eigenvalue of the closed-loop Jacobian on Z*"),
    "imag": ("rad/s", "imaginary part of that eigenvalue"),
    "det_decoupling": ("m", "determinant of the decoupling matrix A_PF"),
    "dist_singular": ("rad", "distance of (y3, y4) to the singular set of the decoupling matrix"),
    "w_margin": ("rad", "pi/2 - max(|y4|, |y3 + y4|): distance to the boundary of W (Prop. 3.2.1)"),
    "in_W": ("bool", "the state is in W"),
    # --- the design-review report's own tables (mmctl report)
    "min_abs_det_task": ("m", "smallest |det_task| along the run"),
    "t_min_det_task": ("s", "when it occurred"),
    "min_abs_det_decoupling": ("m", "smallest |det A_PF| along the run"),
    "min_dist_singular": ("rad", "smallest distance to the singular set of the decoupling matrix"),
    "t_min_dist_singular": ("s", "when it occurred"),
    "stayed_in_W": ("bool", "the run stayed in W (Prop. 3.2.1)"),
    "fraction_in_W": ("1", "fraction of the output grid in W"),
    "first_exit_W": ("s", "first time the run left W (empty when it never did)"),
    "run_status": ("text", "how the run ended"),
    "run_reason": ("text", "why it stopped early"),
    "check": ("text", "name of the self-check"),
    "value": ("mixed", "the row's value, in the unit its row names (text for labels)"),
    "turns": ("turns", "turns of the heading relative to the path at the fixed point"),
    "hitch": ("rad", "hitch angle: heading relative to the path tangent"),
    "multiplier": ("1", "multiplier of the lap map at the fixed point"),
    "exponent": ("1/s", "exponent log(multiplier) / lap time"),
    "stable": ("bool", "stable fixed point / orbit"),
    "rotation_number": ("turns/lap", "rotation number of the lap map"),
    "arm_length": ("m", "total arm length l1 + l2"),
    "fixed_points": ("count", "fixed points of the lap map"),
    "explanation": ("text", "the evidence in words (delay_margins.csv: why the insertion point's margin is, or is not, the linear subsystems', and the lag of a rate limiter after the delay)"),
    "verdict": ("text", "the verdict in words"),
    "lam": ("rad", "curve parameter"),
    "x": ("m", "point of the curve, x"),
    "y": ("m", "point of the curve, y"),
    "key": ("text", "name of the entry"),
    "requirement": ("text", "name of the requirement"),
    "description": ("text", "what it checks"),
    "required": ("bool", "it counts for the verdict"),
    "threshold": ("text", "the threshold as shown"),
    "measured": ("text", "the measured value as shown"),
    "limit": ("mixed", "the threshold's number, in the row's unit"),
    "unit": ("text", "unit of the row's value"),
    "note": ("text", "a remark"),
    "parameter": ("text", "robot parameter"),
    "plant": ("mixed", "the plant's value, in the row's unit"),
    "controller": ("mixed", "the controller model's value, in the row's unit"),
    "matched": ("bool", "plant and model agree"),
    "section": ("text", "scenario section"),
    "finding": ("text", "a finding in words"),
    # --- gains.csv
    "subsystem": ("text", "linear subsystem: xi, tangential, tangential-velocity, zeta"),
    "method": ("text", "design method: poles, lqr, lmi, given"),
    "gains": ("text", "the gain as the thesis prints it (signs included)"),
    "settling_time": ("s", "2 % settling time from the worst vertex of the box"),
    "gm": ("1", "gain margin (a factor)"),
    "pm": ("deg", "phase margin"),
    "delay_margin": ("s", "delay margin"),
    "disk_margin": ("1", "balanced disk margin alpha_max"),
    "peak_input": ("mixed", "peak |v| over the box (units of the subsystem's input: m/s^2 for xi, rad/s^2 ...)"),
    "wc": ("rad/s", "gain crossover frequency"),
    "poles": ("text", "closed-loop poles as a list (display form)"),
    "damping": ("text", "damping ratios as a list (display form)"),
    "wn": ("text", "natural frequencies [rad/s] as a list (display form)"),
    # continuation.csv / boundaries.csv (mmctl continue, mmctl margins; mmctl.analysis.continuation)
    "point": ("1", "index of the point along the continued branch"),
    "branch": ("text", "which continuation from the nominal value the row belongs to: lower (downwards) or upper (upwards)"),
    "arclength": ("mixed", "pseudo-arclength along the branch (parameter and scaled state)"),
    "stability": ("text", "stable / unstable / neutral / undecided (undecided: the accuracy gates fail near |mu| = 1)"),
    "max_transverse_real": ("1/s", "largest real part of the transverse Floquet exponents"),
    "tangent_parameter": ("1", "parameter component of the branch's unit tangent (0 at a fold)"),
    "domain_margin": ("1", "smallest distance to the controller's domain boundary along the orbit (det, margin, gap)"),
    "newton_iterations": ("1", "corrector iterations of the shooting problem"),
    "residual": ("mixed", "final residual of the shooting problem"),
    "converged_on": ("text", "the corrector's acceptance: residual (<= tol) or step (Newton step <= tol at the residual floor of a strongly unstable orbit)"),
    "gate_trivial_distance": ("1", "|mu_trivial - 1|: distance of the trivial Floquet multiplier to 1"),
    "gate_liouville_relative": ("1", "relative Liouville residual: |sum of exponents - mean divergence| / scale"),
    "gate_doubling_spread": ("1/s", "largest change of a reported exponent when the monodromy steps (Magnus or Radau IIA) are doubled"),
    "gate_doubling_spread_within_blocks": ("1/s", "the same within defective blocks (not gated: members split by sqrt(error))"),
    "gates_hold": ("bool", "all accuracy gates hold"),
    "gates_failed": ("text", "the gates that fail, joined by +"),
    "floquet_method": ("text", "monodromy route: magnus (sixth-order Magnus product, steps by the norm rule or given), "
                               "magnus-doubling (Magnus, steps by the doubling rule: a stiff loop the norm rule refuses) "
                               "or implicit (Radau IIA, stiff loops where the doubling rule does not hold)"),
    "type": ("text", "boundary type: fold, branch-point, period-doubling, torus, domain, lost"),
    "bracket_low": ("param", "lower end of the bracket localising the boundary (unit of the parameter)"),
    "bracket_high": ("param", "upper end of the bracket localising the boundary (unit of the parameter)"),
    "multiplier_angle": ("rad", "argument of the critical Floquet multiplier at the boundary"),
    "leading_attribution": ("text", "what the critical mode is (designed pole, internal mode)"),
    "parameter_before": ("param", "last point before the boundary"),
    "exponent_before": ("1/s", "largest transverse exponent before the boundary"),
    "stability_before": ("text", "stability before the boundary"),
    "gates_hold_before": ("bool", "accuracy gates before the boundary"),
    "parameter_after": ("param", "first point after the boundary"),
    "exponent_after": ("1/s", "largest transverse exponent after the boundary"),
    "stability_after": ("text", "stability after the boundary"),
    "gates_hold_after": ("bool", "accuracy gates after the boundary"),
    "bisections": ("1", "bracketing steps used to localise the boundary"),
    "beyond_parameter": ("param", "parameter value beyond the boundary where the no-orbit evidence was taken"),
    "beyond_verdict": ("text", "the analysis' verdict beyond the boundary (no orbit / domain)"),
    "evidence": ("text", "the evidence of a boundary or margin, in words"),
    # margins.csv / verification.csv (mmctl margins, the report's robustness_*.csv; mmctl.analysis.margins)
    "quantity": ("text", "what the margin varies: input gain (the plant input scaled by k relative to the loop's own gain "
                         "[actuators] gain k0: the plant receives sat(k k0 u)), plant mismatch, or an initial offset "
                         "(initial distance, initial heading: offset_margins.csv)"),
    "channel": ("text", "input channel (all, u1..u4) of a gain margin, or the plant parameter of a mismatch margin"),
    "nominal": ("param", "nominal value of the varied quantity (relative input gain k = 1: the loop's own gain, or the plant "
                         "parameter's value)"),
    "lower": ("param", "lower end of the interval with a stable orbit, or of the initial offsets that reach the path (the "
                       "searched range's end when not bounded)"),
    "lower_type": ("text", "what happens at the lower end: fold, torus, period doubling, domain, lost, or none in range; for an "
                           "offset, the outcome of the run just beyond it (stopped: <reason>, not settled, ...) or not lost within [..]"),
    "lower_bounded": ("bool", "a loss was found at the lower end (False: the margin is beyond the searched range)"),
    "upper": ("param", "upper end of the interval with a stable orbit, or of the initial offsets that reach the path (the "
                       "searched range's end when not bounded)"),
    "upper_type": ("text", "what happens at the upper end: fold, torus, period doubling, domain, lost, or none in range; for an "
                           "offset, the outcome of the run just beyond it (stopped: <reason>, not settled, ...) or not lost within [..]"),
    "upper_bounded": ("bool", "a loss was found at the upper end (False: the margin is beyond the searched range)"),
    "residual_distance_nominal": ("m", "max |distance| of the true end effector to the path on the orbit at the nominal value"),
    "residual_distance_max": ("m", "largest max |distance| to the path over the stable orbits inside the interval"),
    "verified": ("bool", "every verification run agrees with the margin (and there is at least one); for an initial-offset "
                         "margin: lower_verified and upper_verified"),
    "lower_verified": ("bool", "the offset margin's lower end is confirmed: its verification runs (0.95x reaches, 1.05x does "
                               "not) exist and agree (False without any: not lost within the searched range, or margin 0)"),
    "upper_verified": ("bool", "the offset margin's upper end is confirmed: its verification runs (0.95x reaches, 1.05x does "
                               "not) exist and agree (False without any: not lost within the searched range, or margin 0)"),
    "bound": ("text", "which end of the margin a verification run checks (lower or upper)"),
    "factor": ("1", "the verification run's value relative to the margin (0.95 or 1.05)"),
    "side": ("text", "inside or outside the margin's interval (a stable orbit; an offset that reaches the path)"),
    "expected": ("bool", "the run should converge / reach the path (it is inside the margin); empty for a search run"),
    "converged": ("bool", "the Poincare returns contract towards the orbit (decided over windows) and the run stays in the domain"),
    "decided": ("bool", "the run settled its trend (contracts / grows / left the domain) within laps_max laps; "
                        "an undecided run agrees with neither side"),
    "agrees": ("bool", "decided and converged (reaches, for an offset run) equals expected"),
    "ratio": ("1", "geometric-mean ratio per lap of the window maxima of the distance (measured_from) of the Poincare returns"),
    "measured_from": ("text", "what a verification run's distances are measured from: 'orbit at the value' (each return's distance "
                              "from the orbit at the verified value, found by shooting) or 'consecutive returns' (no orbit there)"),
    "start_distance": ("mixed", "the start's max-norm distance from the orbit at the verified value (state units; empty when "
                                "measured between consecutive returns)"),
    "run_distance": ("mixed", "max-norm distance a verification run judged at that lap (state units): from the orbit at the value "
                              "(lap 0: the start) or from the previous return, as measured_from says"),
    "first_return_distance": ("mixed", "largest max-norm distance (measured_from) in the first window (state units)"),
    "last_return_distance": ("mixed", "largest max-norm distance (measured_from) in the last window (state units)"),
    "window": ("count", "consecutive returns per window: one oscillation 2 pi / dist(2 theta, 2 pi Z) of the leading multiplier's "
                        "angle theta at the boundary (1 for a real multiplier)"),
    "input": ("text", "plant input u1..u4 (generalized force)"),
    "max_abs_u_on_orbit": ("N or N m", "largest force the controller asks of the input on the orbit (before saturation)"),
    "u_max": ("N or N m", "the input's saturation limit ([actuators] u_max; inf: none)"),
    "saturation_margin": ("1", "u_max / max |u| on the orbit (> 1: the orbit never saturates)"),
    "saturates": ("bool", "the orbit reaches the saturation limit (margin <= 1)"),
    "rate_max": ("N/s or N m/s", "the inputs' rate limits ([actuators] rate_max; inf: none)"),
    "laps_watched": ("count", "periods a verification run is watched for (Poincare returns): at least laps, doubled "
                              "while undecided, at most laps_max"),
    # offset_margins.csv / offset_runs.csv (mmctl margins --offsets; mmctl.analysis.margins.offset_margins)
    "searched_low": ("m or rad", "most negative initial offset searched"),
    "searched_high": ("m or rad", "most positive initial offset searched"),
    "tolerance": ("m", "a run reaches the path when the true end effector's |distance| stays at or below this over the tail"),
    "horizon": ("s", "length of each offset run"),
    "tail": ("s", "final window of the horizon over which the distance must stay below the tolerance"),
    "runs": ("count", "simulations the offset search made (reference, scan, bisection, verification)"),
    "reference_start": ("text", "the start the offsets are applied to (the scenario's start moved onto the path)"),
    "role": ("text", "what the offset run is: reference (offset 0), scan (grid), bisection, verification (0.95x / 1.05x)"),
    "reaches": ("bool", "the run completed and the true end effector's |distance| stayed <= tolerance over the tail"),
    "initial_distance": ("m", "signed distance of the true end effector to the path at the start (positive outside)"),
    "tail_max_distance": ("m", "max |distance| of the true end effector over the tail (at the last sample when the run stopped)"),
    "outcome": ("text", "reaches, not settled (completed, distance above tolerance), stopped: <StopReason>, or outside the domain at the start"),
    # delay_margins.csv / delay_convergence_*.csv / delay_scan_*.csv (mmctl margins --delay; robustness_delay.csv)
    "insertion_point": ("text", "where the input delay acts: input (the physical force u, Eq. (2.27)) or linearized (the subsystems' inputs v, Eq. (3.22))"),
    "pade_order": ("1", "order n of the [n/n] Pade approximant of the delay (Floquet side)"),
    "change_last_doubling": ("s", "change of the delay margin from the previous Pade order to the last"),
    "change_from_previous_order": ("s", "change of the delay margin from the previous Pade order"),
    "linear_min_delay_margin": ("s", "smallest delay margin of the linear subsystems (gains --check, exact cancellation)"),
    "linear_subsystem": ("text", "the linear subsystem with the smallest delay margin"),
    "ratio_to_linear": ("1", "nonlinear delay margin / the linear subsystems' smallest"),
    "delay": ("s", "input delay d of a scan point"),
    "leading_exponent_real": ("1/s", "largest real part of the transverse Floquet exponents (Pade-augmented orbit)"),
    "leading_exponent_imag": ("rad/s", "imaginary part of that exponent (modulo 2 pi / T)"),
    # members.csv of mmctl sweep with analyses = ["margins"] (mmctl.sweep.evaluate.margins_columns)
    "margin_gain_lower": ("1", "lower end of the all-channel input gain margin (relative to [actuators] gain; gain_margins, "
                               "searched down to 0.05: that end when margin_gain_lower_type is none in range); NaN without margins"),
    "margin_gain_lower_type": ("text", "what happens at the gain margin's lower end: fold, torus, period doubling, domain, lost, "
                                       "or none in range; empty without margins"),
    "margin_gain_upper": ("1", "upper end of the all-channel input gain margin (relative; searched up to 5: that end when "
                               "margin_gain_upper_type is none in range); NaN without margins"),
    "margin_gain_upper_type": ("text", "what happens at the gain margin's upper end (as margin_gain_lower_type)"),
    "margin_gain_verified": ("bool", "every verification run of the gain margin (simulations at 0.95x / 1.05x its ends) agrees, and there is at least one"),
    "margin_delay": ("s", "input delay margin at the physical force u, Eq. (2.27) (delay_margins, Pade orders 2 and 4, "
                          "searched up to 1 s); NaN without margins"),
    "margin_delay_type": ("text", "what happens at the delay margin (torus: a complex pair leaves the unit circle; "
                                  "none in range); empty without margins"),
    "margin_delay_verified": ("bool", "every delay-differential verification run of the delay margin (0.95x / 1.05x) agrees, and there is at least one"),
    "margin_status": ("text", "ok; no-orbit, unstable-orbit, not-applicable: <why>, not-run: <why> (NaN margins); "
                              "error: gain|delay: <exception> (that margin NaN)"),
}

#: ``(regex, unit, meaning)`` for families of columns (``{0}`` in the meaning is the match's group).
PATTERNS: tuple[tuple[str, str, str], ...] = (
    (r"w(\d+)", "1", "exosystem state {0} (lambda_ref or eta2_ref = Q w, see the scenario's [timing])"),
    (r"c(\d+)", "1", "column {0} of the transverse monodromy matrix in an orthonormal basis (mixed units)"),
    (r"d_(\w+)", "1", "eigenvector component along {0} (normalized, units of {0} per unit amplitude)"),
    (r"reading_(\w+)", "1", "the internal mode's eigenvector read as the change of {0} (normalized)"),
    (r"F_t_(\d+)", "1/s^2 or 1/s", "entry {0} of F_t (v = F_t xi): 1/s^2 on xi1, 1/s on xi2"),
    (r"F_k_(\d+)", "1/s^2 or 1/s", "entry {0} of F_k (tangential gain)"),
    (r"F_zeta_(\d)_(\d)", "1/s^2 or 1/s", "entry ({0}) of the 2x4 F_zeta on (y3, y4, y3_dot, y4_dot)"),
    (r"pole_(\d+)_real", "1/s", "real part of closed-loop pole {0}"),
    (r"pole_(\d+)_imag", "rad/s", "imaginary part of closed-loop pole {0}"),
    (r"damping_(\d+)", "1", "damping ratio of pole {0}"),
    (r"wn_(\d+)", "rad/s", "natural frequency of pole {0}"),
    (r"gains_(\w+)_max_pole_real", "1/s", "largest real part of the closed-loop poles of the {0} subsystem (gains --check)"),
    (r"gains_(\w+)_phase_margin", "deg", "phase margin of the {0} subsystem (linear, exact cancellation)"),
    (r"gains_(\w+)_delay_margin", "s", "delay margin of the {0} subsystem (linear, exact cancellation)"),
    (r"gains_(\w+)_disk_margin", "1", "balanced disk margin of the {0} subsystem (linear, exact cancellation)"),
    (r"exponent_real_(\d+)", "1/s", "real part of Floquet exponent {0} at this point"),
    (r"pade(\d)_(\d+)", "mixed", "state (channel, index) = ({0}) of the Pade delay approximant (mmctl.actuation.PadeDelay; the command's unit times sqrt(s))"),
    (r"exponent(\d)_real", "1/s", "real part of the {0}-th largest transverse Floquet exponent past the delay margin"),
    (r"exponent(\d)_imag", "rad/s", "imaginary part of the {0}-th largest transverse Floquet exponent past the delay margin"),
    (r"exponent_imag_(\d+)", "rad/s", "imaginary part of Floquet exponent {0} at this point"),
    (r"block_mean_(\d+)", "1/s", "mean real part of the block of repeated exponents holding exponent {0}"),
    (r"attribution_(\d+)", "text", "what exponent {0} is (designed pole, internal mode, trivial)"),
    (r"P_(\d)_(\d)", "mixed", "entry ({0}) of the estimator's covariance / the LMI certificate"),
    (r"rate_z(\d)", "N or N m", "force input u{0}'s rate limiter delivers ([actuators] rate_max; before the saturation)"),
)


def describe(column: str) -> tuple[str, str]:
    """``(unit, meaning)`` of a column; ``(UNKNOWN, "")`` when the registry does not know it."""
    if column in COLUMNS:
        return COLUMNS[column]
    for pattern, unit, meaning in PATTERNS:
        m = re.fullmatch(pattern, column)
        if m:
            return unit, meaning.format(", ".join(m.groups()))
    return UNKNOWN, ""


def unit_of(column: str) -> str:
    """The unit of a column (:data:`UNKNOWN` when not registered)."""
    return describe(column)[0]


def columns_rows(files: dict) -> list[dict]:
    """``[{file, column, unit, meaning}]`` for ``{file name: iterable of column names}``."""
    rows = []
    for name, columns in files.items():
        for column in columns:
            unit, meaning = describe(column)
            rows.append({"file": name, "column": column, "unit": unit, "meaning": meaning})
    return rows


def write_columns(folder, name: str = "columns.csv") -> list[dict]:
    """Write ``columns.csv`` into an open output folder: every column of every CSV it holds.

    Parameters
    ----------
    folder : mmctl.outdir.OutputFolder
        The CSV headers are read back from the files the folder has written.
    name : str

    Returns
    -------
    list of dict
        The rows written (``file, column, unit, meaning``).
    """
    files = {}
    for fname in list(folder.files):
        if fname.endswith(".csv") and fname != name:
            with open(folder.root / fname, newline="", encoding="utf-8") as fh:
                header = next(csv.reader(fh), [])
            files[fname] = header
    rows = columns_rows(files)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=["file", "column", "unit", "meaning"], lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    folder.write_text(name, buf.getvalue())
    return rows


def markdown_table() -> str:
    """The registry as a Markdown table (``docs/columns.md``)."""
    lines = ["| column | unit | meaning |", "|---|---|---|"]
    for column, (unit, meaning) in COLUMNS.items():
        lines.append(f"| `{column}` | {unit} | {meaning} |")
    for pattern, unit, meaning in PATTERNS:
        lines.append(f"| `{pattern}` (pattern) | {unit} | {meaning.replace('{0}', '…')} |")
    return "\n".join(lines) + "\n"
