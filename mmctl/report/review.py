"""A design review of one scenario: run what applies and collect the tables a report shows.

:func:`review` takes a :class:`~mmctl.run.Run` (the scenario's loop, simulated ONCE) and runs, where they apply,

* the gains check (:func:`mmctl.synthesis.check_gains`): poles, damping, natural
  frequencies, settling times and loop margins of the linear subsystems (3.22)/(3.23);
* the domain along the run (:func:`mmctl.analysis.zerodynamics.domain_along_run`): the
  decoupling determinant (ERRATA 4), the distance to its singular set, the domain W of
  Prop. 3.2.1;
* the zero-dynamics checks (:func:`mmctl.analysis.zerodynamics.zero_dynamics`: Z, Z*,
  Lemma 3.2.1) and, with velocity tracking, the internal return map of the base heading
  (:func:`mmctl.analysis.zerodynamics.internal_return_map`): PF1/PF2 only;
* the periodic-orbit / Floquet analysis (:mod:`mmctl.analysis.orbits`), optional and
  bounded in time (it runs in a child process that is stopped at the time limit);
* persistence of excitation and the estimates against the true values (adaptive
  controllers, :mod:`mmctl.analysis.excitation`);
* on request (``robustness="on"``, or ``"auto"`` when ``[requirements] min_gain_margin`` or
  ``min_delay_margin`` is set; minutes), the robustness of the orbit (:mod:`mmctl.analysis.margins`,
  issue 12): the input gain margin of all channels together, the plant-mismatch margins of
  ``robustness_mismatch`` and the input delay margins (physical force and linear subsystems'
  inputs; the physical force alone on a loop with actuator dynamics; Padé orders 2 and 4), each verified by simulation at 0.95x/1.05x, bounded in time;
  with it when the scenario has actuator limits, or whenever ``[requirements]
  min_offset_distance`` / ``min_offset_heading`` is set, the largest initial offsets from which
  the loop reaches the path (:func:`mmctl.analysis.margins.offset_margins`);

and checks the scenario's ``[requirements]`` (:mod:`mmctl.report.requirements`).  Each
analysis is a :class:`Section` with a status: ``"ok"``, ``"not applicable"``, ``"not
available"`` (its module is missing), ``"failed"`` (it raised: the message is kept) or
``"timed out"``.  Nothing is filled in for an analysis that did not run.

Every table is a DataFrame in :attr:`Review.frames`, keyed by the CSV file name a report
writes it to, so that the HTML and the CSVs are built from the same numbers.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import math
import multiprocessing
import platform
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd

from mmctl import progress
from mmctl.analysis.excitation import DEFAULT_STRIDE
from mmctl.errors import MmctlInputError
from mmctl.report.requirements import Measurements, evaluate_requirements, failed_requirements
from mmctl.run import Run, run_scenario
from mmctl.scenario import Scenario, scenario_hash

__all__ = ["ReviewOptions", "Section", "Review", "review", "run_bounded", "scenario_frame", "robot_frame", "ORBIT_MODES", "ROBUSTNESS_MODES",
           "gain_margin_measurement", "delay_margin_measurement"]

#: ``auto``: the orbit analysis runs for velocity-tracking PF1/PF2 loops or when
#: ``[requirements] orbit_stable`` asks for it; ``on``: always; ``off``: never.
ORBIT_MODES = ("auto", "on", "off")

#: ``auto``: the robustness margins run only when ``[requirements] min_gain_margin`` / ``min_delay_margin`` asks; ``on``: always;
#: ``off``: never (the default ``auto`` costs nothing for a scenario that does not ask).
ROBUSTNESS_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class ReviewOptions:
    """Options of :func:`review` (keyword-only, all with defaults).

    Parameters
    ----------
    orbit : {"auto", "on", "off"}
        When to run the periodic-orbit / Floquet analysis (see :data:`ORBIT_MODES`).
    orbit_timeout : float
        Wall-clock limit of the orbit analysis [s]; it is stopped there and the section
        says so.
    pe_window : float or None
        Window :math:`T_0` of the PE analysis [s] (default :func:`mmctl.analysis.excitation.default_window`).
    pe_stride : float or None
        Spacing of the PE windows' ends [s] (default :data:`mmctl.analysis.excitation.DEFAULT_STRIDE`).
    zero_dynamics : bool
        Run the zero-dynamics checks (Z, Z*, the internal return map).
    robustness : {"auto", "on", "off"}
        When to compute the nonlinear margins of the orbit (:data:`ROBUSTNESS_MODES`).
    robustness_mismatch : tuple of str
        Plant parameters (of :data:`mmctl.analysis.margins.MISMATCH_PARAMETERS`) whose mismatch
        margin the robustness section adds (each one about 0.5-3 min).
    robustness_timeout : float
        Wall-clock limit of the robustness section [s].
    """

    orbit: str = "auto"
    orbit_timeout: float = 120.0
    pe_window: float | None = None
    pe_stride: float | None = DEFAULT_STRIDE
    zero_dynamics: bool = True
    robustness: str = "auto"
    robustness_mismatch: tuple = ()
    robustness_timeout: float = 1800.0

    def __post_init__(self):
        if self.robustness not in ROBUSTNESS_MODES:
            raise MmctlInputError("--robustness", f"expected one of {', '.join(ROBUSTNESS_MODES)}, got {self.robustness!r}")
        for name in self.robustness_mismatch:
            from mmctl.analysis.margins import MISMATCH_PARAMETERS  # only when asked for (the margins need the orbits)

            if name not in MISMATCH_PARAMETERS:
                raise MmctlInputError("--robustness-mismatch", f"expected plant parameters among {','.join(MISMATCH_PARAMETERS)}, got {name!r}")
        if not (isinstance(self.robustness_timeout, (int, float)) and self.robustness_timeout > 0
                and math.isfinite(self.robustness_timeout)):
            raise MmctlInputError("--robustness-timeout", f"must be a positive number of seconds, got {self.robustness_timeout!r}")
        if self.orbit not in ORBIT_MODES:
            raise MmctlInputError("--orbit", f"expected one of {', '.join(ORBIT_MODES)}, got {self.orbit!r}")
        if not (isinstance(self.orbit_timeout, (int, float)) and self.orbit_timeout > 0 and math.isfinite(self.orbit_timeout)):
            raise MmctlInputError("--orbit-timeout", f"must be a positive number of seconds, got {self.orbit_timeout!r}")
        for name in ("pe_window", "pe_stride"):
            value = getattr(self, name)
            if value is not None and not (value > 0 and math.isfinite(value)):
                raise MmctlInputError(f"--{name.replace('_', '-')}", f"must be positive, got {value!r}")


@dataclass(frozen=True)
class Section:
    """Outcome of one analysis.

    Attributes
    ----------
    name : str
    status : {"ok", "not applicable", "not available", "failed", "timed out"}
    message : str
        Why it did not run, or its verdict in words.
    data : Any
        The analysis's result (``None`` unless ``status == "ok"``).
    wall_time : float
        Seconds spent.
    """

    name: str
    status: str
    message: str = ""
    data: Any = None
    wall_time: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass(frozen=True)
class Review:
    """Everything a design-review report shows.

    Attributes
    ----------
    run : Run
        The scenario, its loop and its one simulation (also as ``scenario``, ``loop``,
        ``result``; ``curve`` is ``loop.curve``, the true path).
    sections : dict of str -> Section
        ``simulation, gains, domain, zero_dynamics, internal_map, orbit, excitation, robustness,
        robustness_offsets``.
    frames : dict of str -> DataFrame
        Keyed by CSV file name (``metrics.csv``, ``requirements.csv``, ...).
    requirements : DataFrame
        :func:`mmctl.report.requirements.evaluate_requirements` (also ``frames["requirements.csv"]``).
    provenance : dict
    """

    run: Run
    sections: dict
    frames: dict
    requirements: pd.DataFrame
    provenance: dict = field(default_factory=dict)

    @property
    def failed(self) -> list[str]:
        """Names of the failed requirements."""
        return failed_requirements(self.requirements)

    @property
    def passed(self) -> bool:
        """Whether every required requirement passes."""
        return not self.failed

    @property
    def scenario(self) -> Scenario:
        """The reviewed scenario (``run.scenario``)."""
        return self.run.scenario

    @property
    def loop(self):
        """The closed loop (``run.loop``)."""
        return self.run.loop

    @property
    def result(self):
        """The one simulation (``run.result``)."""
        return self.run.result

    @property
    def curve(self):
        """The true path (``run.loop.curve``)."""
        return self.run.loop.curve

    @property
    def adaptive(self) -> bool:
        """Whether the loop is adaptive (``run.loop.adaptive``)."""
        return self.run.loop.adaptive


# ----------------------------------------------------------------------------- helpers


def _child(conn, fn):
    import os

    from mmctl.workers import die_with_parent

    die_with_parent(os.getppid())  # no orphan: killed with the parent (kill -9 included)
    try:
        conn.send(("ok", fn()))
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        # an input error keeps its field (the parent raises it again as it was)
        conn.send(("error", f"{type(exc).__name__}: {exc}", isinstance(exc, MmctlInputError),
                   (exc.field, exc.message) if isinstance(exc, MmctlInputError) else None))
    finally:
        conn.close()


def _git_commit() -> str:
    """The code's git commit (``+dirty`` when modified), or a note when mmctl is not a git checkout."""
    from mmctl.outdir import git_commit

    return git_commit() or "not a git checkout"


def run_bounded(fn: Callable[[], Any], timeout: float):
    """``fn()`` in a forked child process, stopped after ``timeout`` seconds.

    Returns ``fn()``'s (picklable) result.

    Raises
    ------
    TimeoutError
        When the time limit is reached (the child is terminated).
    MmctlInputError
        When ``fn`` raised one (its field and message are kept).
    RuntimeError
        When ``fn`` raised anything else, or the child died.
    """
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, fn), daemon=True)
    proc.start()
    child.close()
    try:
        if not parent.poll(timeout):
            raise TimeoutError(f"stopped after {timeout:g} s")
        try:
            msg = parent.recv()
        except EOFError:
            raise RuntimeError(f"the analysis process died (exit code {proc.exitcode})") from None
    finally:
        if proc.is_alive():
            proc.terminate()
            proc.join(5)
            if proc.is_alive():
                proc.kill()
        proc.join()
        parent.close()
    if msg[0] == "ok":
        return msg[1]
    if msg[2]:
        field, message = msg[3]
        raise MmctlInputError(field, message)
    raise RuntimeError(msg[1])


def _section(name: str, fn: Callable[[], Section | Any]) -> Section:
    """Run ``fn``; its result becomes an ``ok`` section unless it is a Section; exceptions become ``failed``."""
    start = time.perf_counter()
    try:
        out = fn()
    except MmctlInputError as exc:
        return Section(name, "not applicable", str(exc), wall_time=time.perf_counter() - start)
    except TimeoutError as exc:
        return Section(name, "timed out", str(exc), wall_time=time.perf_counter() - start)
    except Exception as exc:  # noqa: BLE001 - a report shows what failed instead of crashing
        last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" (at {last.filename.rsplit('/', 1)[-1]}:{last.lineno})" if last else ""
        return Section(name, "failed", f"{type(exc).__name__}: {exc}{where}", wall_time=time.perf_counter() - start)
    wall = time.perf_counter() - start
    if isinstance(out, Section):
        return Section(out.name, out.status, out.message, out.data, wall)
    return Section(name, "ok", "", out, wall)


def _versions() -> dict:
    import control
    import matplotlib
    import scipy

    from mmctl import __version__

    return {
        "mmctl": __version__, "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
        "control": control.__version__, "pandas": pd.__version__, "matplotlib": matplotlib.__version__,
        "platform": platform.platform(),
    }


def _key_value_frame(d: dict) -> pd.DataFrame:
    return pd.DataFrame({"key": list(d), "value": [("" if v is None else v) for v in d.values()]})


def _text(value) -> str:
    """A scenario value as short text: numbers as ``%.12g``, sequences as ``[a, b]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.12g}"
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return str(value)


def scenario_frame(scenario: Scenario) -> pd.DataFrame:
    """The scenario as rows ``section, key, value`` (robots and notes excluded: see :func:`robot_frame`)."""
    import dataclasses

    rows = [{"section": "", "key": "name", "value": scenario.name},
            {"section": "", "key": "description", "value": scenario.description}]
    for f in dataclasses.fields(scenario):
        value = getattr(scenario, f.name)
        if f.name in ("robot", "controller_robot") or not dataclasses.is_dataclass(value):
            continue
        for sub in dataclasses.fields(value):
            v = getattr(value, sub.name)
            if v is not None:
                rows.append({"section": f.name, "key": sub.name, "value": _text(v)})
    return pd.DataFrame(rows, columns=["section", "key", "value"])


_ROBOT_UNITS = {"l1": "m", "l2": "m", "mb": "kg", "m1": "kg", "m2": "kg", "Iz": "kg m^2"}


def robot_frame(scenario: Scenario) -> pd.DataFrame:
    """Plant ``[robot]`` against the controller's model ``[controller_robot]``: ``parameter, unit, plant, controller, matched``."""
    import dataclasses

    rows = []
    for f in dataclasses.fields(scenario.robot):
        a, b = getattr(scenario.robot, f.name), getattr(scenario.controller_robot, f.name)
        rows.append({"parameter": f.name, "unit": _ROBOT_UNITS.get(f.name, ""), "plant": a, "controller": b, "matched": a == b})
    return pd.DataFrame(rows, columns=["parameter", "unit", "plant", "controller", "matched"])


# ----------------------------------------------------------------------------- analyses


def _gains(loop):
    from mmctl.synthesis import check_gains, designs_to_dataframe

    designs = check_gains(loop.controller.gains, timing_kind="velocity" if loop.velocity_tracking else "position")
    return designs, designs_to_dataframe(designs)


def _domain(loop, result):
    from mmctl.analysis.zerodynamics import domain_along_run

    return domain_along_run(loop, result)


def _zero_dynamics(loop):
    if loop.adaptive:
        return Section("zero_dynamics", "not applicable",
                       "the adaptive controllers follow the ESTIMATED circle; Z and Z* (Lemma 3.2.1) are those of PF1/PF2 on a known path")
    from mmctl.analysis.zerodynamics import zero_dynamics

    return zero_dynamics(loop)


def _internal_map(loop):
    if loop.adaptive:
        return Section("internal_map", "not applicable", "the internal return map is defined for PF1/PF2 on a known path")
    if not loop.velocity_tracking:
        return Section("internal_map", "not applicable",
                       "position tracking: the reference fixes the path position; the internal map of one lap is for velocity tracking")
    from mmctl.analysis.zerodynamics import internal_return_map

    return internal_return_map(loop)


def _orbit_applies(run: Run, mode: str) -> tuple[bool, str]:
    requirements = run.scenario.requirements
    wanted = requirements is not None and requirements.orbit_stable
    if mode == "off":
        return False, "switched off (--orbit off)"
    if mode == "on" or wanted:
        return True, ""
    if run.loop.adaptive:
        return False, ("not run by default for adaptive loops (the estimates are part of the state and need not settle "
                       "on an orbit); --orbit on or [requirements] orbit_stable = true runs it")
    if not run.loop.velocity_tracking:
        return False, ("not run by default with position tracking (the orbit analysis is for velocity-tracking loops); "
                       "--orbit on or [requirements] orbit_stable = true runs it")
    return True, ""


def _orbit(run: Run, options: ReviewOptions):
    """The periodic orbit and its Floquet exponents, through :mod:`mmctl.analysis.orbits` (issue 5).

    The orbit analysis takes the run's loop and its simulation as the transient (no second simulation).
    """
    applies, why = _orbit_applies(run, options.orbit)
    if not applies:
        return Section("orbit", "not applicable", why)
    try:
        importlib.import_module("mmctl.analysis.orbits")
    except ModuleNotFoundError as exc:
        if exc.name not in ("mmctl.analysis.orbits",):
            raise
        return Section("orbit", "not available",
                       "the periodic-orbit / Floquet analysis (mmctl.analysis.orbits) is not part of this mmctl version")
    from mmctl.report import orbit_adapter

    # the child process's own progress events stay in the child: announce the step here
    progress.report(f"orbit (shooting, Floquet; at most {options.orbit_timeout:g} s)")
    outcome = run_bounded(lambda: orbit_adapter.analyse(run), options.orbit_timeout)
    return Section("orbit", "ok", outcome.verdict, outcome)


def _excitation(loop, result, options: ReviewOptions):
    if not loop.adaptive:
        return Section("excitation", "not applicable", "no estimator: persistence of excitation concerns the adaptive controllers (Ch. 4)")
    from mmctl.analysis.excitation import default_window, excitation_tables

    window = options.pe_window if options.pe_window is not None else default_window(loop)
    if window >= result.metrics["t_end"]:
        raise MmctlInputError("pe_window", f"the window T0 = {window:g} s is not shorter than the run ({result.metrics['t_end']:g} s)")
    return excitation_tables(loop, result.timeseries, window=window, stride=options.pe_stride)


def _robustness(run: Run, options: ReviewOptions):
    """The orbit's nonlinear margins (:mod:`mmctl.analysis.margins`): input gain (all channels) and plant mismatch.

    Returns ``(margins, verification, delay, verification returns, continuation, boundaries)`` frames (the last
    two: the all-channel gain's branches, :func:`gain_continuation_frames`); bounded by ``options.robustness_timeout``
    (a forked child, like the orbit analysis).  The gain range searched covers
    :math:`[1/(2x), 2x]` for ``[requirements] min_gain_margin = x`` (at least [0.05, 5]), so an
    end with no loss in range is beyond the requirement.
    """
    requirements = run.scenario.requirements
    wanted_gain = requirements is not None and requirements.min_gain_margin is not None
    wanted_delay = requirements is not None and requirements.min_delay_margin is not None
    wanted = wanted_gain or wanted_delay
    if options.robustness == "off" or (options.robustness == "auto" and not wanted):
        return Section("robustness", "not applicable",
                       "switched off (--robustness on, or [requirements] min_gain_margin / min_delay_margin, runs the "
                       "margins: minutes)")
    from mmctl.analysis.margins import (DelayOptions, MarginOptions, delay_frame, delay_margins, gain_margins, linear_delay_margins,
                                        delay_insertion_points, margins_frame, mismatch_margins, verification_frame,
                                        verification_returns_frame)

    x = requirements.min_gain_margin if wanted_gain else 2.0
    margin_options = MarginOptions(gain_range=(min(0.05, 0.5 / x), max(5.0, 2.0 * x)), channels=("all",))
    xd = requirements.min_delay_margin if wanted_delay else 0.5
    # Padé orders 2 and 4 (the CLI refines to 8; on the bundled circle 4 -> 8 changes the margin by 1e-7 s)
    delay_options = DelayOptions(orders=(2, 4), delay_max=max(1.0, 2.0 * xd))

    def compute():
        ms = gain_margins(run.loop, run.x0, sim_options=run.options, options=margin_options)
        ms += mismatch_margins(run.loop, run.x0, options.robustness_mismatch, sim_options=run.options, options=margin_options)
        # a rate-limited loop takes the delay at the physical input only, before the limiter (ActuatorChain)
        delays = [delay_margins(run.loop, run.x0, point=pt, sim_options=run.options, options=delay_options)
                  for pt in delay_insertion_points(run.loop)]
        ms += delays
        branches, bounds = gain_continuation_frames(ms[0]) if ms else (pd.DataFrame(), pd.DataFrame())
        return (margins_frame(ms), verification_frame(ms), delay_frame(delays, linear_delay_margins(run.loop)),
                verification_returns_frame(ms), branches, bounds)

    return run_bounded(compute, options.robustness_timeout)


def gain_continuation_frames(margin) -> tuple:
    """``robustness_continuation.csv`` and ``robustness_boundaries.csv`` of a margin found by continuation.

    Parameters
    ----------
    margin : mmctl.analysis.margins.Margin
        With its two continuations (downwards and upwards from the nominal value).

    Returns
    -------
    continuation : pandas.DataFrame
        Both branches' points (``continuation.csv`` of :meth:`ContinuationResult.frame`), a column
        ``branch`` (``lower`` / ``upper``) first: the lower branch from its far end back to the nominal
        value (its points reversed), then the upper one in its order (a path along the branch, a
        fold's turn kept).
    boundaries : pandas.DataFrame
        Every boundary the two found (``boundaries.csv``), with ``branch``.
    """
    points, bounds = [], []
    for res, branch in zip(margin.continuation, ("lower", "upper")):
        frame = res.frame()
        if len(frame):
            points.append(frame.assign(branch=branch))
        b = res.boundaries_frame()
        if len(b):
            bounds.append(b.assign(branch=branch))
    if points and points[0]["branch"].iloc[0] == "lower":
        points[0] = points[0].iloc[::-1]  # the downward branch from its far end back to the nominal value: one path
    cont = pd.concat(points, ignore_index=True) if points else pd.DataFrame()
    if len(cont):
        cont = cont[["branch"] + [c for c in cont.columns if c != "branch"]].reset_index(drop=True)
    bnd = pd.concat(bounds, ignore_index=True) if bounds else pd.DataFrame()
    if len(bnd):
        bnd = bnd[["branch"] + [c for c in bnd.columns if c != "branch"]]
    return cont, bnd


def _robustness_offsets(run: Run, options: ReviewOptions):
    """The largest initial offsets from which the saturated loop reaches the path (:func:`mmctl.analysis.margins.offset_margins`).

    Runs (unless ``robustness="off"``) when ``[requirements] min_offset_distance`` or
    ``min_offset_heading`` is set (on the loop as it is, limits or not), or with the robustness
    section (``robustness="on"``, or ``"auto"`` with ``[requirements] min_gain_margin``) when the
    scenario's ``[actuators] u_max`` or ``rate_max`` is finite.  The distance searched covers at
    least ``min_offset_distance`` (default 1 m), the heading at least ``min_offset_heading``
    (default pi), so a side with no loss in range decides the requirement.  Returns ``(offset
    margins frame, offset runs frame)``, bounded by ``options.robustness_timeout``.
    """
    requirements = run.scenario.requirements
    x_dist = requirements.min_offset_distance if requirements is not None else None
    x_head = requirements.min_offset_heading if requirements is not None else None
    required = x_dist is not None or x_head is not None
    with_gain = requirements is not None and requirements.min_gain_margin is not None
    if options.robustness == "off":
        return Section("robustness_offsets", "not applicable", "switched off (with the robustness section)")
    if options.robustness == "auto" and not (required or with_gain):
        return Section("robustness_offsets", "not applicable",
                       "switched off (--robustness on, [requirements] min_offset_distance / min_offset_heading or "
                       "min_gain_margin run them: minutes)")
    from mmctl.analysis.margins import OffsetOptions, offset_margins, offset_margins_frame, offset_runs_frame, rate_limits

    if not required and not any(math.isfinite(u) for u in tuple(run.loop.actuator.u_max) + rate_limits(run.loop)):
        return Section("robustness_offsets", "not applicable",
                       "no actuator limit: the scenario has no finite [actuators] u_max or rate_max")
    defaults = OffsetOptions()
    offset_options = OffsetOptions(distance_max=max(defaults.distance_max, x_dist or 0.0),
                                   heading_max=max(defaults.heading_max, x_head or 0.0))

    def compute():
        ms = offset_margins(run.loop, run.x0, sim_options=run.options, options=offset_options)
        return offset_margins_frame(ms), offset_runs_frame(ms)

    return run_bounded(compute, options.robustness_timeout)


def offset_margin_measurement(margins: pd.DataFrame) -> dict | None:
    """The rows of an offset margins frame (``robustness_offsets.csv``) as the requirements read them.

    Returns
    -------
    dict or None
        Keyed ``"distance"`` / ``"heading"`` (the quantities present): ``lower, upper,
        lower_bounded, upper_bounded, lower_type, upper_type, searched_low, searched_high,
        lower_verified, upper_verified, verified``; None when the frame has no row.
    """
    out = {}
    for _, r in margins.iterrows():
        quantity = str(r["quantity"]).removeprefix("initial ")
        out[quantity] = {"lower": float(r["lower"]), "upper": float(r["upper"]), "lower_bounded": bool(r["lower_bounded"]),
                         "upper_bounded": bool(r["upper_bounded"]), "lower_type": str(r["lower_type"]),
                         "upper_type": str(r["upper_type"]), "searched_low": float(r["searched_low"]),
                         "searched_high": float(r["searched_high"]), "lower_verified": bool(r["lower_verified"]),
                         "upper_verified": bool(r["upper_verified"]), "verified": bool(r["verified"])}
    return out or None


def delay_margin_measurement(delays: pd.DataFrame) -> dict | None:
    """The physical-input delay margin row of a ``robustness_delay.csv`` frame as the requirements read it."""
    rows = delays[delays["insertion_point"] == "input"]
    if not len(rows):
        return None
    r = rows.iloc[0]
    return {"margin": float(r["delay_margin"]), "bounded": bool(np.isfinite(r["delay_margin"])), "type": str(r["type"]),
            "verified": bool(r["verified"]), "linear": float(r["linear_min_delay_margin"])}


def gain_margin_measurement(margins: pd.DataFrame) -> dict | None:
    """The all-channel input gain margin row of a margins frame as the requirements read it (None without one)."""
    rows = margins[(margins["quantity"] == "input gain") & (margins["channel"] == "all")]
    if not len(rows):
        return None
    r = rows.iloc[0]
    return {"lower": float(r["lower"]), "upper": float(r["upper"]), "lower_bounded": bool(r["lower_bounded"]),
            "upper_bounded": bool(r["upper_bounded"]), "verified": bool(r["verified"]),
            "lower_type": str(r["lower_type"]), "upper_type": str(r["upper_type"])}


def _measurement(sec: Section, label: str, measure: Callable[[Any], dict | None], why: dict, key: str) -> dict | None:
    """``measure(sec.data)`` when ``sec`` is ok; when that gives nothing, ``why[key]`` says why it is not available.

    Parameters
    ----------
    sec : Section
        The section whose data hold the measurement.
    label : str
        The analysis named in the explanation (``"robustness analysis"``, ``"offset margins"``).
    measure : callable
        ``measure(sec.data) -> dict or None``.
    why : dict
        The requirements' explanations, updated in place.
    key : str
        The measurement's key in ``why``.

    Returns
    -------
    dict or None
        The measurement, None when it is not available (then ``why[key]`` is set).
    """
    value = measure(sec.data) if sec.ok else None
    if value is None:
        why[key] = f"{label} {sec.status}" + (f": {sec.message}" if sec.message else "")
    return value


# ----------------------------------------------------------------------------- review


def review(run: Run | Scenario, *, options: ReviewOptions | None = None, echo: Callable[[str], None] | None = None,
           command: str = "") -> Review:
    """Run the analyses that apply to a simulated scenario and check its requirements.

    Parameters
    ----------
    run : Run
        The scenario's loop and its one simulation (:func:`mmctl.run.run_scenario`); a
        :class:`~mmctl.scenario.Scenario` is run first.
    options : ReviewOptions, optional
    echo : callable, optional
        Called with one progress line per analysis.
    command : str, optional
        The command line, for the provenance.

    Returns
    -------
    Review

    Raises
    ------
    MmctlInputError
        When the scenario cannot be built or simulated (bad input); analyses that fail do
        not raise, their section says why.
    """
    from mmctl.report.figures import path_points

    options = options or ReviewOptions()
    say = echo or (lambda line: None)
    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    start = time.perf_counter()
    ran_here = not isinstance(run, Run)
    if ran_here:
        run = run_scenario(run)
    scenario, loop, result = run.scenario, run.loop, run.result
    sim_wall = time.perf_counter() - start if ran_here else result.wall_time
    m = result.metrics
    say(f"  simulation       {m['status']} to t = {m['t_end']:g} s ({sim_wall:.1f} s)")
    curve = loop.curve
    sections = {"simulation": Section("simulation", "ok", m["reason"], result, sim_wall)}
    frames: dict[str, pd.DataFrame] = {}
    frames["timeseries.csv"] = result.timeseries
    frames["metrics.csv"] = result.metrics_frame()
    lam, pts = path_points(curve)
    frames["path.csv"] = pd.DataFrame({"lam": lam, "x": pts[:, 0], "y": pts[:, 1]})
    frames["scenario.csv"] = scenario_frame(scenario)
    frames["robot.csv"] = robot_frame(scenario)

    def add(name, fn):
        sec = _section(name, fn)
        sections[name] = sec
        say(f"  {name:16s} {sec.status}" + (f": {sec.message}" if sec.message and not sec.ok else "") + f" ({sec.wall_time:.1f} s)")
        return sec

    sec = add("gains", lambda: _gains(loop))
    if sec.ok:
        frames["gains.csv"] = sec.data[1]
    sec = add("domain", lambda: _domain(loop, result))
    if sec.ok:
        frames["domain.csv"] = sec.data.timeseries
        frames["domain_summary.csv"] = pd.DataFrame([sec.data.summary])
    if options.zero_dynamics:
        sec = add("zero_dynamics", lambda: _zero_dynamics(loop))
        if sec.ok:
            z = sec.data
            frames["zero_dynamics.csv"] = pd.DataFrame({"finding": list(z.findings)})
            frames["zero_dynamics_spectrum.csv"] = z.spectrum
            frames["zero_dynamics_points.csv"] = z.points
        sec = add("internal_map", lambda: _internal_map(loop))
        if sec.ok:
            imap = sec.data
            frames["internal_map.csv"] = imap.frame()
            frames["internal_orbits.csv"] = pd.DataFrame(
                [{"theta_h": fp.theta_h, "turns": fp.turns, "hitch": fp.hitch, "multiplier": fp.multiplier,
                  "exponent": fp.exponent, "lap_time": fp.lap_time, "stable": fp.stable} for fp in imap.fixed_points],
                columns=["theta_h", "turns", "hitch", "multiplier", "exponent", "lap_time", "stable"])
            frames["internal_summary.csv"] = pd.DataFrame([{
                "classification": imap.classification, "rotation_number": imap.rotation_number,
                "relative_rotation": imap.relative_rotation, "winding": imap.winding, "arm_length": imap.arm_length,
                "fixed_points": len(imap.fixed_points), "explanation": imap.explanation,
            }])
    else:
        for name in ("zero_dynamics", "internal_map"):
            sections[name] = Section(name, "not applicable", "switched off")
    sec = add("orbit", lambda: _orbit(run, options))
    if sec.ok:
        for key, frame in sec.data.frames.items():
            frames[key] = frame
    sec = add("excitation", lambda: _excitation(loop, result, options))
    if sec.ok:
        pe, est = sec.data
        frames["pe.csv"] = pe.frame
        frames["estimates.csv"] = est
        frames["pe_verdicts.csv"] = pd.DataFrame([
            {"parameter": v.parameter, "excited": v.excited, "min_relative": v.min_relative,
             "final_relative": v.final_relative, "final_level": v.final_level, "threshold": pe.threshold, "window": pe.window}
            for v in pe.verdicts.values()
        ])

    sec = add("robustness", lambda: _robustness(run, options))
    if sec.ok:
        (frames["robustness_margins.csv"], frames["robustness_verification.csv"], frames["robustness_delay.csv"],
         returns, branches, bounds) = sec.data
        frames["robustness_verification_returns.csv"] = returns
        if len(branches):
            frames["robustness_continuation.csv"] = branches
            frames["robustness_boundaries.csv"] = bounds
    sec = add("robustness_offsets", lambda: _robustness_offsets(run, options))
    if sec.ok:
        frames["robustness_offsets.csv"], frames["robustness_offset_runs.csv"] = sec.data

    # requirements
    why = {}
    dsing = None
    if sections["domain"].ok:
        dsing = sections["domain"].data.summary["min_dist_singular"]
    else:
        why["singular"] = f"domain analysis {sections['domain'].status}: {sections['domain'].message}"
    disk = None
    if sections["gains"].ok:
        disk = {d.subsystem: float(d.disk_margin) for d in sections["gains"].data[0]}
    else:
        why["gains"] = f"gains check {sections['gains'].status}: {sections['gains'].message}"
    orbit_sec = sections["orbit"]
    orbit_stable = orbit_sec.data.stable if orbit_sec.ok else None
    if orbit_stable is None:
        why["orbit"] = f"orbit analysis {orbit_sec.status}" + (f": {orbit_sec.message}" if orbit_sec.message else "")
    pe = None
    pe_threshold = None
    if sections["excitation"].ok:
        analysis = sections["excitation"].data[0]
        pe = {p: (v.excited, v.min_relative) for p, v in analysis.verdicts.items()}
        pe_threshold = analysis.threshold
    else:
        why["pe"] = f"excitation analysis {sections['excitation'].status}: {sections['excitation'].message}"
    gain_margin = _measurement(sections["robustness"], "robustness analysis", lambda d: gain_margin_measurement(d[0]),
                               why, "gain_margin")
    offsets = _measurement(sections["robustness_offsets"], "offset margins", lambda d: offset_margin_measurement(d[0]),
                           why, "offsets")
    delay_margin = _measurement(sections["robustness"], "robustness analysis", lambda d: delay_margin_measurement(d[2]),
                                why, "delay_margin")
    ts = result.timeseries
    meas = Measurements(
        status=m["status"], reason=m["reason"], t_end=float(m["t_end"]), t_final=float(scenario.sim.t_final),
        time=ts["t"].to_numpy(), dist=ts["dist"].to_numpy(),
        max_abs_u=tuple(float(m[f"max_abs_u{i}"]) for i in range(1, 5)),
        min_singular_distance=dsing, disk_margins=disk, orbit_stable=orbit_stable,
        orbit_verdict=orbit_sec.message if orbit_sec.ok else "", pe=pe, pe_threshold=pe_threshold, gain_margin=gain_margin,
        delay_margin=delay_margin,
        adaptive=loop.adaptive, why=why, offsets=offsets,
    )
    requirements = evaluate_requirements(scenario.requirements, meas)
    frames["requirements.csv"] = requirements

    s = scenario.sim
    provenance = {
        "mmctl_version": _versions()["mmctl"],
        "git_commit": _git_commit(),
        "scenario": scenario.name,
        "scenario_hash": scenario_hash(scenario),
        "scenario_source": scenario.source,
        "command": command,
        "date_utc": date,
        "integrator": s.method,
        "rtol": s.rtol,
        "atol": s.atol,
        "max_step": s.max_step,
        "dt_output": s.dt_output,
        "t_final": s.t_final,
        "det_min": s.det_min,
        "margin_min": s.margin_min,
        "n_rhs": int(m["n_rhs"]),
        "orbit_mode": options.orbit,
        "orbit_timeout_s": options.orbit_timeout,
        "robustness_mode": options.robustness,
        "robustness_mismatch": ",".join(options.robustness_mismatch),
        **{f"wall_time_{k}_s": round(v.wall_time, 3) for k, v in sections.items()},
        **{f"version_{k}": v for k, v in _versions().items() if k != "mmctl"},
    }
    frames["provenance.csv"] = _key_value_frame(provenance)
    return Review(run=run, sections=sections, frames=frames,
                  requirements=requirements, provenance=provenance)
