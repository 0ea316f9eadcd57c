"""The scenario's schema: one frozen dataclass per TOML table, and the kinds each table accepts.

The tables, their keys and defaults are listed in :mod:`mmctl.scenario`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "ActuatorsSection",
    "RobotSection",
    "PathSection",
    "ControllerSection",
    "TimingSection",
    "GainsSection",
    "InitialSection",
    "SimSection",
    "EstimatorSection",
    "SensorSection",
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
    "IMPLICIT_PATH_KINDS",
    "TIMING_KINDS",
    "SIM_METHODS",
    "DEFAULT_MAX_RHS_EVALS",
    "DEFAULT_MAX_WALL_TIME",
    "DEFAULT_DELAY_ORDER",
]


#: Path kinds and the keys (besides ``kind``) each accepts.
PATH_KINDS: dict[str, tuple[str, ...]] = {
    "circle": ("radius", "center"),
    "ellipse": ("a", "b", "center", "angle"),
    "spline": ("waypoints", "file"),
    "fourier": ("x_cos", "x_sin", "y_cos", "y_sin"),
}
CONTROLLER_KINDS = ("pf1", "pf2", "adaptive-circle", "adaptive-convex")
#: Ch. 4's indirect adaptive controllers (Sec. 4.2 and Sec. 4.3); they take [estimator] and [sensor].
ADAPTIVE_CONTROLLER_KINDS = ("adaptive-circle", "adaptive-convex")
#: Adaptive laws: the thesis's gradient law (4.13), (a) projection, (b) least squares.
ESTIMATOR_KINDS = ("gradient", "projection", "least-squares")
#: Where r_hat comes from: the law, or (c) the algebraic r_hat = ||p - c_hat|| - s.
RADIUS_MODES = ("estimated", "algebraic")
#: ``"exact"``: exact derivative of the closest-point parameter (ERRATA 5);
#: ``"thesis-3.30"``: the literal :math:`\eta_2 = \langle\sigma'(\lambda), \dot y\rangle` of Eq. (3.30).
PF1_VARIANTS = ("exact", "thesis-3.30")
#: What :math:`\xi_1` is for PF1: the implicit function ``s`` of the path or the signed distance.
PF1_LEVELS = ("implicit", "distance")
#: Path kinds with a closed-form implicit function, Eq. (3.25) and Eq. (3.28).
IMPLICIT_PATH_KINDS = ("circle", "ellipse")
TIMING_KINDS = ("position", "velocity")
SIM_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class RobotSection:
    """Physical parameters of the SCARA mobile manipulator (all > 0, finite).

    Parameters
    ----------
    l1, l2 : float
        Link lengths [m].  Not stated in the thesis; 1 m each (ERRATA).
    mb, m1, m2 : float
        Base mass and point masses at the end of each link [kg].
    Iz : float
        Moment of inertia of the base about its vertical axis [kg m^2].
    """

    l1: float = 1.0
    l2: float = 1.0
    mb: float = 5.0
    m1: float = 1.0
    m2: float = 1.0
    Iz: float = 1.0


@dataclass(frozen=True)
class PathSection:
    """The path to follow; fields not used by ``kind`` are ``None``.

    Parameters
    ----------
    kind : {"circle", "ellipse", "spline", "fourier"}
    radius : float, optional
        Circle radius, Eq. (3.24).
    center : tuple of float, shape (2,), optional
        Circle or ellipse centre.
    a, b : float, optional
        Ellipse semi-axes, Eq. (3.27).
    angle : float, optional
        Rotation of the ellipse's ``a`` axis from the x axis [rad].
    waypoints : tuple of tuple of float, shape (N, 2), optional
        Spline waypoints (``N >= 4``).
    file : str, optional
        Spline waypoints as a CSV file with header ``x,y``; the absolute, resolved path.
    x_cos, x_sin, y_cos, y_sin : tuple of float, optional
        Fourier coefficients (equal lengths).
    """

    kind: str
    radius: float | None = None
    center: tuple[float, float] | None = None
    a: float | None = None
    b: float | None = None
    angle: float | None = None
    waypoints: tuple[tuple[float, float], ...] | None = None
    file: str | None = None
    x_cos: tuple[float, ...] | None = None
    x_sin: tuple[float, ...] | None = None
    y_cos: tuple[float, ...] | None = None
    y_sin: tuple[float, ...] | None = None


@dataclass(frozen=True)
class ControllerSection:
    """Which path-following controller.

    Parameters
    ----------
    kind : {"pf1", "pf2"}
        ``pf1``: the controller of Sec. 3.2 on the path itself; ``pf2``: the circular
        approximation (osculating circle) of Sec. 3.4.
    variant : {"exact", "thesis-3.30"} or None
        PF1 only: how :math:`\\eta_2` is computed (ERRATA 5).  ``None`` for PF2.
    level : {"implicit", "distance"} or None
        PF1 only: :math:`\\xi_1` is the implicit function ``s`` of the path (circle
        Eq. (3.25), ellipse Eq. (3.28)) or the signed distance.  ``None`` for PF2.
    """

    kind: str
    variant: str | None = None
    level: str | None = None


@dataclass(frozen=True)
class TimingSection:
    """Exosystem of the timing law.

    Parameters
    ----------
    kind : {"position", "velocity"}
        ``position``: :math:`\\dot w = S w`, :math:`\\lambda^{ref} = \\arg\\exp(jQw)`,
        Eq. (3.6); ``velocity``: :math:`\\dot w = S w`, :math:`\\eta_2^{ref} = Q w`,
        Eq. (3.21).
    S : tuple of tuple of float, shape (r, r)
    Q : tuple of float, shape (r,)
    w0 : tuple of float, shape (r,)
    """

    kind: str
    S: tuple[tuple[float, ...], ...]
    Q: tuple[float, ...]
    w0: tuple[float, ...]


@dataclass(frozen=True)
class GainsSection:
    """Linear gains of Eq. (3.22)/(3.23), with their signs (ERRATA).

    Parameters
    ----------
    F_t : tuple of float, shape (2,)
    F_k : tuple of float, shape (2,) (position timing) or (1,) (velocity timing)
    F_zeta : tuple of float, shape (2,), or tuple of tuple of float, shape (2, 4)
        See :func:`mmctl.control.linear.zeta_gain_matrix`.
    allow_unstable : bool
        Passed on to :class:`mmctl.control.linear.Gains`.
    """

    F_t: tuple[float, float]
    F_k: tuple[float, ...]
    F_zeta: tuple[float, ...] | tuple[tuple[float, ...], ...]
    allow_unstable: bool = False


@dataclass(frozen=True)
class InitialSection:
    """Initial state.

    Parameters
    ----------
    q : tuple of float, shape (5,)
        ``[theta1, theta2, xb, yb, thetah]``.
    v : tuple of float, shape (4,)
        ``[dtheta1, dtheta2, v, dthetah]``.
    """

    q: tuple[float, ...]
    v: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)


#: Default budget of vector-field evaluations of one run (``sim.max_rhs_evals``): generous,
#: about 80 times the longest bundled run (fig-4.2: 6.0e4 evaluations over 200 s).
DEFAULT_MAX_RHS_EVALS = 5_000_000
#: Default wall-clock budget of one integration [s] (``sim.max_wall_time``).
DEFAULT_MAX_WALL_TIME = 3600.0

@dataclass(frozen=True)
class SimSection:
    """Integrator settings and stop conditions.

    Parameters
    ----------
    t_final : float
        Horizon [s] (> 0).
    method : {"RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"}
        ``scipy.integrate.solve_ivp`` method.
    rtol : float
        In (0, 1).
    atol : float
        > 0.
    max_step : float
        > 0, may be ``inf``.
    dt_output : float
        Output grid step, in (0, t_final].
    det_min : float
        Stop when :math:`|\\det(dh_q G(q))|` falls below it (>= 0).
    margin_min : float
        Stop when the projection's non-degeneracy margin falls below it (>= 0).
    max_rhs_evals : int, optional
        Budget of vector-field evaluations; the run stops with a reason when it is spent.
        ``None``: :data:`DEFAULT_MAX_RHS_EVALS` (omitted from the TOML, so the hash of a
        scenario that does not set it is unchanged).
    max_wall_time : float, optional
        Wall-clock budget of the integration [s]; ``None``: :data:`DEFAULT_MAX_WALL_TIME`.
    """

    t_final: float = 20.0
    method: str = "DOP853"
    rtol: float = 1e-9
    atol: float = 1e-10
    max_step: float = math.inf
    dt_output: float = 0.01
    det_min: float = 1e-3
    margin_min: float = 1e-3
    max_rhs_evals: int | None = None
    max_wall_time: float | None = None


@dataclass(frozen=True)
class EstimatorSection:
    """Adaptive law of an adaptive controller (Ch. 4); fields not used by ``kind`` are ``None``.

    Parameters
    ----------
    kind : {"gradient", "projection", "least-squares"}
        The normalized gradient law (4.9)-(4.13); (a) with projection onto
        :math:`\\hat r \\ge r_{min}`; (b) normalized least squares with forgetting.
    omega0 : tuple of float, shape (3,)
        :math:`\\Omega(0) = (\\hat r, \\hat c_1, \\hat c_2)(0)`.
    beta : float
        :math:`\\beta > 0` of the normalization (4.9).
    radius : {"estimated", "algebraic"}
        ``"algebraic"``: (c) :math:`\\hat r = \\|p - \\hat c\\| - s`.
    gamma : tuple of tuple of float, shape (3, 3), optional
        :math:`\\Gamma` (gradient, projection).
    r_min : float, optional
        Projection bound (projection).
    p0, forgetting, p_max : float, optional
        :math:`P(0) = p_0 I`, forgetting factor [1/s], bound on :math:`\\lambda_{max}(P)` (least squares).
    """

    kind: str
    omega0: tuple[float, float, float]
    beta: float = 0.8
    radius: str = "estimated"
    gamma: tuple[tuple[float, ...], ...] | None = None
    r_min: float | None = None
    p0: float | None = None
    forgetting: float | None = None
    p_max: float | None = None


@dataclass(frozen=True)
class SensorSection:
    """Path sensors of Assumptions 4.1/4.2 (adaptive controllers); see :mod:`mmctl.sensors`.

    Parameters
    ----------
    noise_std, rate_noise_std : float
        Standard deviations of the additive Gaussian noise on :math:`s` and :math:`\\dot s` (>= 0).
    hold : float
        Sample-and-hold period [s] (0: continuous).
    noise_dt : float
        Period of the piecewise-constant noise when ``hold = 0`` [s] (> 0).
    seed : int
        Noise seed (>= 0).
    """

    noise_std: float = 0.0
    rate_noise_std: float = 0.0
    hold: float = 0.0
    noise_dt: float = 0.01
    seed: int = 0


#: Default order of the Padé approximant of ``[actuators] delay`` (``delay_order``).
DEFAULT_DELAY_ORDER = 8

#: Parameters a ``persistently_excited`` requirement may name, Eq. (4.6).
PE_PARAMETERS = ("r", "c1", "c2")


@dataclass(frozen=True)
class ActuatorsSection:
    """What stands between the preliminary feedback's force :math:`u` (2.27) and the plant.

    Parameters
    ----------
    u_max : tuple of float, shape (4,)
        Per-input saturation :math:`|u_i| \\le u_{max,i}` (a number in the TOML applies to all
        four inputs): the plant receives :math:`\\operatorname{sat}(u)`
        (:class:`mmctl.closedloop.Actuator`).  The controller's model does not know it, so the
        loop is no longer exactly linearized where it saturates.
    rate_max : tuple of float, shape (4,)
        Per-input rate limit [N/s or N m/s] (inf: none), modelled as a first-order actuator of
        bandwidth ``rate_bandwidth`` whose slew is clipped (:class:`mmctl.ratelimit.RateLimiter`:
        :math:`\\dot z = \\operatorname{clip}(K (\\operatorname{sat}(u) - z), -r, r)`, the plant
        receives :math:`\\operatorname{sat}(z)`; the state tracks the saturated command: no windup).
    rate_bandwidth : float
        :math:`K` [1/s] of that model (used only with a finite ``rate_max``).
    gain : tuple of float, shape (4,), or None
        Per-input gain :math:`k_i > 0` (a number in the TOML applies to all four inputs): the
        plant receives :math:`\\operatorname{sat}(k \\odot u)` (:meth:`mmctl.closedloop.Actuator.apply`,
        :math:`u` the force (2.27) the controller asks for).  ``None``: 1 on every input (the
        default is stored as ``None``, omitted from the TOML: the hash of a scenario that does
        not set it is unchanged).
    delay : float or None
        Pure input delay :math:`d > 0` [s] on all four inputs, :math:`u_a(t) = u(t - d)` (before the
        gain and saturation).  ``None``: no delay (0 is stored as ``None``).  The vector field has
        no history: :func:`mmctl.assemble.build_closed_loop` refuses it unless asked for its Padé
        approximation (``delay_model="pade"``).
    delay_order : int or None
        Order :math:`n \\ge 1` of the [n/n] Padé approximant of that delay
        (:class:`mmctl.actuation.PadeDelay`).  ``None``: :data:`DEFAULT_DELAY_ORDER` (8).
    """

    u_max: tuple[float, ...] = (math.inf, math.inf, math.inf, math.inf)
    rate_max: tuple[float, ...] = (math.inf, math.inf, math.inf, math.inf)
    rate_bandwidth: float = 200.0
    gain: tuple[float, ...] | None = None
    delay: float | None = None
    delay_order: int | None = None

    @property
    def gains(self) -> tuple[float, ...]:
        """The four input gains (1 when ``gain`` is ``None``)."""
        return (1.0,) * 4 if self.gain is None else tuple(self.gain)

    @property
    def delay_value(self) -> float:
        """The input delay [s] (0 when ``delay`` is ``None``)."""
        return 0.0 if self.delay is None else float(self.delay)

    @property
    def pade_order(self) -> int:
        """The Padé order (:data:`DEFAULT_DELAY_ORDER` when ``delay_order`` is ``None``)."""
        return DEFAULT_DELAY_ORDER if self.delay_order is None else int(self.delay_order)


@dataclass(frozen=True)
class RequirementsSection:
    """Pass/fail requirements of a design review (``mmctl report``); they change no simulation.

    Parameters
    ----------
    completed : bool
        The run stays in the controller's domain up to ``sim.t_final`` (no stop event).
    settling_time : float or None
        Largest settling time [s] of the distance: the first time from which
        :math:`|\\mathrm{dist}(t)| \\le` ``distance_band`` until the end of the run.  ``None``:
        it must settle within the run.
    distance_band : float
        Settling band of the distance [m] (> 0).
    max_abs_u : tuple of float, shape (1,) or (4,), or None
        Bound on :math:`\\max_t |u_i(t)|`, one for all inputs or one per input.  ``None``: not required.
    min_singular_distance : float
        Smallest allowed distance [rad] of :math:`(y_3, y_4)` to the singular set of the
        decoupling matrix, :math:`\\ell_1\\cos y_4 + \\ell_2\\cos(y_3 + y_4) = 0` (ERRATA 4); >= 0.
    min_disk_margin : float
        Smallest allowed balanced disk margin of the linear subsystems (>= 0).
    orbit_stable : bool
        The periodic orbit is orbitally asymptotically stable (Floquet); ``False``: not required.
    min_gain_margin : float or None
        :math:`x > 1`: the interval of the input gain :math:`k` (all channels together, the plant
        input scaled by :math:`k`) over which the orbit stays orbitally asymptotically stable
        (``mmctl margins``, found by continuation, verified by simulation) must contain
        :math:`[1/x, x]`, both ends strictly.  ``None``: not required.  Computed by the report's
        robustness section (minutes).
    min_offset_distance : float or None
        :math:`x > 0` [m]: from the reference start ON the path (the scenario's start moved along
        the path normal onto it) the end effector moved along the path normal by :math:`d`, the loop
        with its actuator limits (``[actuators] u_max``, ``rate_max``) must reach the path for
        every :math:`|d| \\le x` on BOTH sides (inward, :math:`d < 0`, and outward): the offset
        margins of :func:`mmctl.analysis.margins.offset_margins` must satisfy ``lower <= -x`` and
        ``upper >= x``, every verification run agreeing.  A side "not lost within" the searched
        range passes when that range covers :math:`x` (the report searches at least to
        :math:`x`).  ``None``: not required.
    min_offset_heading : float or None
        :math:`x \\in (0, \\pi]` [rad]: the same for the heading offset (the robot turned rigidly
        about its end effector), in both directions (clockwise and counter-clockwise).
    min_delay_margin : float or None
        :math:`x > 0` [s]: the input delay margin of the orbit (a pure delay on the physical
        generalized force :math:`u`, Eq. (2.27), all channels; ``mmctl margins --delay input``:
        Padé-augmented Floquet, verified by delay-differential simulation) must exceed :math:`x`.
        ``None``: not required.  Computed by the report's robustness section (minutes).
    persistently_excited : tuple of str
        Parameters (of ``"r", "c1", "c2"``) whose regressor must be persistently exciting
        (adaptive controllers only).
    """

    completed: bool = True
    settling_time: float | None = None
    distance_band: float = 0.01
    max_abs_u: tuple[float, ...] | None = None
    min_singular_distance: float = 0.05
    min_disk_margin: float = 0.5
    orbit_stable: bool = False
    persistently_excited: tuple[str, ...] = ()
    min_gain_margin: float | None = None
    min_offset_distance: float | None = None
    min_offset_heading: float | None = None
    min_delay_margin: float | None = None


@dataclass(frozen=True)
class Scenario:
    """One validated closed-loop simulation scenario (every default filled in).

    ``source`` is where it was read from (a file path, or ``"<dict>"``); it is not part
    of :func:`scenario_to_toml` nor of :func:`scenario_hash`.
    """

    name: str
    description: str
    robot: RobotSection
    controller_robot: RobotSection
    path: PathSection
    controller: ControllerSection
    timing: TimingSection
    gains: GainsSection
    initial: InitialSection
    sim: SimSection
    estimator: EstimatorSection | None = None
    sensor: SensorSection | None = None
    requirements: RequirementsSection | None = None
    actuators: ActuatorsSection | None = None
    notes: str = ""
    source: str = "<dict>"
