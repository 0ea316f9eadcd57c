"""Scenario files: one TOML file describes one closed-loop simulation.

A scenario names the robot (and, separately, the controller's nominal model of it),
the path, the path-following controller, the timing law (exosystem), the linear
gains, the initial state and the integrator settings.  :func:`load_scenario` reads a
bundled scenario (``mmctl/scenarios/<name>.toml``) or a file, applies command-line
overrides (``--set KEY=VALUE``) and validates everything; the result is a tree of
frozen dataclasses with every default filled in, so that two scenarios that mean
the same simulation compare equal and hash equal (:func:`scenario_hash`).

Schema (defaults in parentheses; ``*`` = required)::

    name* (load_scenario: the file stem)  description ("")  notes ("")
    [robot]             l1 (1.0) l2 (1.0) mb (5.0) m1 (1.0) m2 (1.0) Iz (1.0)      all > 0
    [controller_robot]  same keys; each missing key takes the value of [robot]
    [path]*             kind* = "circle":  radius*, center ([0, 0])
                        kind* = "ellipse": a*, b*, center ([0, 0]), angle (0)
                        kind* = "spline":  waypoints ([[x, y], ...], >= 4) | file (CSV, header x,y)
                        kind* = "fourier": x_cos*, x_sin*, y_cos*, y_sin* (equal lengths)
    [controller]*       kind* ("pf1" | "pf2" | "adaptive-circle" | "adaptive-convex"),
                        variant ("exact" | "thesis-3.30"; pf1 only), level ("implicit" | "distance"; pf1 only)
    [timing]            kind ("position" | "velocity"), S, Q, w0, eta2_ref (velocity only)
                        (absent: velocity, eta2_ref = 1.0)
    [gains]             F_t, F_k, F_zeta, allow_unstable (false)
    [initial]*          q* (5 entries), v (4 zeros)
    [sim]               t_final (20.0) method ("DOP853") rtol (1e-9) atol (1e-10)
                        max_step (inf) dt_output (0.01) det_min (1e-3) margin_min (1e-3)
    [estimator]         adaptive controllers only (required there), Ch. 4:
                        kind ("gradient" | "projection" | "least-squares"), omega0* (3 entries r, c1, c2),
                        beta (0.8), radius ("estimated" | "algebraic");
                        gradient/projection: gamma (20.0: a number, 3 diagonal entries or a 3x3 SPD
                        matrix; stored as the 3x3 matrix); projection: r_min (0.1);
                        least-squares: p0 (100.0), forgetting (0.1), p_max (1e4)
    [sensor]            adaptive controllers only (always filled in there): noise_std (0.0)
                        rate_noise_std (0.0) hold (0.0) noise_dt (0.01) seed (0)
    [actuators]         PF1/PF2 only; absent = ideal actuator: u_max (inf: a number or 4 entries,
                        the saturation |u_i| <= u_max_i of the force the plant receives)
                        rate_max (inf: a number or 4 entries [N/s]; a first-order actuator of
                        bandwidth rate_bandwidth (200 1/s) whose slew is clipped to rate_max)
                        gain (1: a number or 4 entries, each > 0 and finite; the plant receives
                        sat(k * u)) delay (0 s, >= 0: a pure input delay; not with a finite
                        rate_max) delay_order (8: the Pade order, integer >= 1)
                        (gain 1, delay 0 and delay_order 8 are stored as None: hash unchanged)
    [requirements]      what a design review checks (``mmctl report``); changes no simulation:
                        completed (true) settling_time (none: within the run) distance_band (0.01)
                        max_abs_u (none; a number or 4 entries) min_singular_distance (0.05)
                        min_disk_margin (0.5) orbit_stable (false) min_gain_margin (none; x > 1:
                        the stable input-gain interval contains [1/x, x]) min_delay_margin
                        (none; x > 0 s: the orbit's physical-input delay margin exceeds x)
                        min_offset_distance (none; x > 0 m: the saturated loop reaches the path
                        from every offset |d| <= x along the normal, both sides)
                        min_offset_heading (none; x in (0, pi] rad: the same for the heading)
                        persistently_excited ([]; true = all of "r", "c1", "c2"; adaptive only)
                        (absent, or every key at its default: stored as None, so it leaves
                        :func:`scenario_hash` unchanged)

The validator is table driven: each section is one entry of ``_SECTIONS`` (a parser
that turns the raw table into its dataclass, given the sections parsed before it)
plus one field of :class:`Scenario`; the TOML writer walks the dataclasses, so
adding a section (``estimator``, ``requirements``) is a few lines.

Notes
-----
Conventions fixed here (ERRATA):

* gains are stored with the sign with which they enter :math:`v = F x`; the thesis
  prints them without their minus signs, so its ``F_t = [25 10]`` is
  ``F_t = [-25, -10]`` here.  Stability is *not* checked here but by
  :class:`mmctl.control.linear.Gains` when the closed loop is built;
* robot parameters are not stated in the thesis; the defaults are
  :math:`\\ell_1 = \\ell_2 = 1` m (Table 3.1 is reproduced only with
  :math:`\\ell_1 + \\ell_2 = 2`), :math:`m_b = 5` kg, :math:`m_1 = m_2 = 1` kg,
  :math:`I_z = 1` kg m^2;
* ``q = [theta1, theta2, xb, yb, thetah]`` with ``theta1`` the absolute angle of link 1,
  ``v = [dtheta1, dtheta2, v, dthetah]``.

Overrides and the controller's model: when ``[controller_robot]`` is absent (or
partial), its missing keys are resolved from the *final* ``[robot]``, i.e. after the
overrides.  So ``--set robot.l1=0.7`` on a scenario without ``[controller_robot]``
changes the robot *and* the controller's model (they stay matched); a mismatch is
only ever what the user asked for, by ``--set controller_robot.l1=...`` or an explicit
``[controller_robot]`` table.  :func:`scenario_to_toml` writes ``[controller_robot]``
explicitly, so a canonical file keeps its models fixed under later overrides.

Modules
-------
* :mod:`mmctl.scenario.schema` -- the dataclasses and the kinds each table accepts;
* :mod:`mmctl.scenario.validation` -- value and section checks, :func:`parse_scenario`;
* :mod:`mmctl.scenario.overrides` -- the ``--set KEY=VALUE`` language;
* :mod:`mmctl.scenario.io` -- :func:`load_scenario`, the bundled scenarios,
  :func:`scenario_to_toml`, :func:`scenario_hash`.
"""

from mmctl.scenario.io import bundled_scenario_path, bundled_scenarios, load_scenario, scenario_hash, scenario_to_toml
from mmctl.scenario.schema import (
    ADAPTIVE_CONTROLLER_KINDS,
    CONTROLLER_KINDS,
    DEFAULT_MAX_RHS_EVALS,
    DEFAULT_MAX_WALL_TIME,
    ESTIMATOR_KINDS,
    IMPLICIT_PATH_KINDS,
    PATH_KINDS,
    PE_PARAMETERS,
    PF1_LEVELS,
    PF1_VARIANTS,
    RADIUS_MODES,
    SIM_METHODS,
    TIMING_KINDS,
    ControllerSection,
    EstimatorSection,
    GainsSection,
    InitialSection,
    PathSection,
    RequirementsSection,
    RobotSection,
    Scenario,
    SensorSection,
    ActuatorsSection,
    SimSection,
    TimingSection,
)
from mmctl.scenario.validation import DEFAULT_GAINS, TOP_LEVEL_KEYS, parse_scenario

__all__ = [
    "RobotSection",
    "PathSection",
    "ControllerSection",
    "TimingSection",
    "GainsSection",
    "InitialSection",
    "SimSection",
    "EstimatorSection",
    "SensorSection",
    "ActuatorsSection",
    "RequirementsSection",
    "PE_PARAMETERS",
    "Scenario",
    "PATH_KINDS",
    "CONTROLLER_KINDS",
    "ADAPTIVE_CONTROLLER_KINDS",
    "ESTIMATOR_KINDS",
    "RADIUS_MODES",
    "PF1_VARIANTS",
    "PF1_LEVELS",
    "TIMING_KINDS",
    "SIM_METHODS",
    "DEFAULT_MAX_RHS_EVALS",
    "DEFAULT_MAX_WALL_TIME",
    "load_scenario",
    "parse_scenario",
    "bundled_scenarios",
    "bundled_scenario_path",
    "scenario_to_toml",
    "scenario_hash",
]
