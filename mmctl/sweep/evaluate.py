"""Evaluating a chunk of members: ONE function, run in a worker (process, Dask worker or here).

:func:`evaluate_chunk` builds each member's scenario, groups the members by structure (the
members a compiled ensemble integrator could take in one call: same controller, path kind,
timing law, sensor and integrator settings) and, per group, asks :func:`ensemble_route` for
a batched simulator: the compiled ensemble integrator (issue 10, :mod:`mmctl.engine`) where it
covers the members, else single runs (:func:`mmctl.assemble.run_scenario` per member); the
parent decides once per sweep (:func:`resolve_route`) and says so ("falling back to single runs: ...").  Orbit
analysis, when asked, goes through the one adapter :func:`orbit_columns`; the nonlinear margins
(:mod:`mmctl.analysis.margins`) through :func:`margins_columns`, which reuses the member's orbit
analysis when the orbit is also asked.

A member never crashes the sweep: invalid values (the scenario's validation, an initial
state outside the controller's domain) give a row with ``status = "invalid"``, an
unexpected exception ``status = "error"``, each with its reason; a run that leaves the
controller's domain is ``status = "stopped"`` with the simulator's reason and what it computed.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mmctl.errors import MmctlInputError
from mmctl.paths import Circle
from mmctl.sweep.members import Member

__all__ = ["ChunkJob", "evaluate_chunk", "ensemble_route", "resolve_route", "orbit_columns", "stop_code",
           "gains_columns", "margins_columns", "ORBIT_COLUMNS", "GAINS_COLUMNS", "MARGIN_COLUMNS", "ADAPTIVE_COLUMNS",
           "STATUS_COLUMNS"]

#: Columns added by the orbit analysis (``analyses = ["orbit"]``).
ORBIT_COLUMNS = ("orbit_status", "orbit_stable", "orbit_period", "orbit_max_transverse_real",
                 "orbit_internal_exponent", "orbit_verdict")
#: The linear subsystems whose gains the ``gains`` analysis checks (the tangential one is the
#: scenario's: position (3.22b) or velocity (3.23) tracking).
GAIN_SUBSYSTEMS = ("xi", "tangential", "zeta")
#: Columns added by the gains analysis (``analyses = ["gains"]``): per subsystem the largest
#: real part of its closed-loop poles [1/s], phase margin [deg], delay margin [s], disk margin.
GAINS_COLUMNS = tuple(f"gains_{sub}_{m}" for sub in GAIN_SUBSYSTEMS
                      for m in ("max_pole_real", "phase_margin", "delay_margin", "disk_margin"))
#: Columns added by the margins analysis (``analyses = ["margins"]``): the orbit's all-channel input gain
#: margin (relative gains, :func:`mmctl.analysis.margins.gain_margins`) and physical-input delay margin [s]
#: (:func:`mmctl.analysis.margins.delay_margins`, Padé orders 2 and 4), each with its boundary type and
#: whether every verification run agrees; ``margin_status`` says why a member's margins are NaN.
MARGIN_COLUMNS = ("margin_gain_lower", "margin_gain_lower_type", "margin_gain_upper", "margin_gain_upper_type",
                  "margin_gain_verified", "margin_delay", "margin_delay_type", "margin_delay_verified", "margin_status")
#: The options of the margins analysis (what ``mmctl report``'s robustness section uses without requirements).
MARGIN_GAIN_CHANNELS = ("all",)
MARGIN_DELAY_ORDERS = (2, 4)
#: Columns added for the adaptive circle (Sec. 4.2): final estimate errors and the decay rate of |c_hat - c|.
ADAPTIVE_COLUMNS = ("r_hat_error", "c_hat_error", "c_hat_rate")
#: Status columns (besides metrics.csv's ``status`` and ``reason``).
STATUS_COLUMNS = ("stop_code",)


@dataclass(frozen=True)
class ChunkJob:
    """What a worker needs to evaluate one chunk (small and picklable).

    Parameters
    ----------
    chunk : int
        Chunk id.
    base : str
        Base scenario (bundled name or absolute file).
    members : tuple of Member
    analyses : tuple of str
    metrics : tuple of str
        metrics.csv columns kept (``status`` and ``reason`` included).
    route : {"engine", "single"}
        The sweep's resolved route (:func:`resolve_route`): ``"engine"``, the compiled ensemble
        integrator for the groups of members it covers (single runs for the others).
    """

    chunk: int
    base: str
    members: tuple[Member, ...]
    analyses: tuple[str, ...]
    metrics: tuple[str, ...]
    route: str = "single"


def stop_code(status: str, reason: str) -> str:
    """A short category of a stop reason for grouping: ``""`` (completed), ``det``, ``margin``, ``gap``,
    ``non-finite``, ``integrator``, ``initial-domain``, ``invalid``, ``error``."""
    if status == "completed":
        return ""
    if status in ("invalid", "error"):
        return "initial-domain" if "outside the controller's domain" in reason else status
    m = re.match(r"^([a-z-]+)", reason or "")
    return m.group(1) if m else "stopped"


def structure_key(loop, scenario) -> tuple:
    """Which members may share one compiled ensemble call: those the engine compiles
    (:func:`mmctl.engine.compile.supports`) with the same integrator settings (one
    :class:`~mmctl.simulate.SimOptions` per call).  :func:`mmctl.engine.ensemble.simulate_ensemble`
    itself groups its members by compiled structure.  A loop without a compiled kernel is a group
    of its own (``False`` in the first entry)."""
    engine = _engine()
    return (engine is not None and engine[0](loop), scenario.sim)


def _engine():
    """The compiled ensemble integrator's entry points (issue 10), or None when it is not installed."""
    try:
        from mmctl.engine.compile import supports
        from mmctl.engine.ensemble import simulate_ensemble
    except ImportError:
        return None
    return supports, simulate_ensemble


def _unsupported(loop, options) -> str | None:
    """Why a member cannot go to the compiled ensemble integrator (None: it can), from its loop."""
    if _engine() is None:
        return "the compiled ensemble integrator (mmctl.engine) is not installed"
    from mmctl.engine.compile import _why_not

    why = _why_not(loop)
    if why is not None:
        return f"{why[0]}: {why[1]}"
    if options.method != "DOP853":
        return f"sim.method = {options.method!r}: the compiled engine integrates with DOP853 only"
    return None


def resolve_route(route: str, scenario) -> tuple[str, str]:
    """Decide once, in the parent, how a sweep's members are simulated: ``("engine" | "single", note)``.

    ``route = "auto"`` takes the compiled ensemble integrator when it is installed, covers the
    base scenario's loop and its kernels are in numba's on-disk cache (a cold cache is compiled
    in the background for the next sweep: this one falls back to single runs, so that no worker
    spends minutes compiling).  The decision is stored in the manifest: a resumed sweep keeps it.
    """
    from mmctl.assemble import build_closed_loop, sim_options

    if route == "single":
        return "single", "single runs (route = \"single\")"
    try:
        why = _unsupported(build_closed_loop(scenario), sim_options(scenario))
    except MmctlInputError as exc:
        why = f"the base scenario's loop cannot be built ({exc})"
    if why is None:
        from mmctl.engine.cache import cache_is_warm, warm_up_in_background

        if not cache_is_warm():
            warm_up_in_background()
            why = ("numba's cache of the compiled kernels is cold; compiling them in the background "
                   "(python -m mmctl.engine) for the next sweep")
    if why is not None:
        return "single", f"falling back to single runs: {why}"
    return "engine", "compiled ensemble integrator (mmctl.engine.ensemble.simulate_ensemble), one call per chunk and structure"


def ensemble_route(loops: Sequence, scenarios: Sequence, *, route: str = "engine") -> tuple[Callable | None, str]:
    """A batched simulator for members of one structure (:func:`structure_key`), or ``(None, why not)``.

    Parameters
    ----------
    loops : sequence of ClosedLoop
        The members' loops (one structure).
    scenarios : sequence of Scenario
        Their scenarios (initial state and integrator settings).
    route : {"engine", "single"}
        The sweep's resolved route (:func:`resolve_route`); ``"single"``: never batch.

    Returns
    -------
    simulate : callable or None
        ``simulate() -> (list of metrics dicts, list of series)``: the metrics (keys
        :data:`mmctl.simulate.METRIC_COLUMNS`) of one compiled
        :func:`mmctl.engine.ensemble.simulate_ensemble` call for the members' loops, and per member
        the run's timeseries where a column needs it (the adaptive circle's estimates,
        :func:`adaptive_columns`; an object with ``.timeseries``), else None.
    why : str
        Why not, when ``simulate`` is None.
    """
    if route == "single":
        return None, "single runs"
    if not loops:
        return None, "no members"
    from mmctl.assemble import sim_options

    options = sim_options(scenarios[0])
    why = _unsupported(loops[0], options)
    if why is not None:
        return None, why
    _, simulate_ensemble = _engine()

    def simulate() -> tuple[list[dict], list]:
        x0s = np.stack([loop.initial_state(s.initial.q, s.initial.v) for loop, s in zip(loops, scenarios)])
        wants = [_wants_series(loop) for loop in loops]
        result = simulate_ensemble(list(loops), x0s, options=options, keep_states=any(wants))
        rows = result.metrics.to_dict("records")
        series = [None] * len(rows)
        for k, stop in enumerate(result.stop):
            if stop == "initial":  # as the single route: an initial state outside the domain is bad input, no metrics
                reason = rows[k]["reason"]
                rows[k] = {m: math.nan for m in rows[k]}
                rows[k].update(status="invalid", reason=f"initial: {reason}")
            elif wants[k]:
                series[k] = _series(loops[k], result, k)
        return rows, series

    return simulate, ""


def _wants_series(loop) -> bool:
    """True when a member's row needs its timeseries (the adaptive circle: :func:`adaptive_columns`)."""
    return bool(loop.adaptive and isinstance(loop.curve, Circle))


@dataclass(frozen=True)
class _Series:
    timeseries: object


def _series(loop, result, k: int) -> _Series:
    """Member ``k``'s timeseries (:meth:`ClosedLoop.signals`) from an ensemble's kept samples."""
    import pandas as pd

    m = int(result.n_out[k])
    if result.held is not None and result.held[k] is not None:
        loop.sensor.table.values[:] = result.held[k]  # a held sensor reads its samples from its table
    sig = loop.signals(result.t[k, :m], result.states[k, :m])
    return _Series(pd.DataFrame({key: np.asarray(sig[key], dtype=float) for key in ("t", "r_hat", "c1_hat", "c2_hat")}))


def member_orbit(scenario, loop, result) -> tuple:
    """ONE call of :func:`mmctl.analysis.orbits.analyze_orbit` for a member: ``(OrbitAnalysis or None, why)``.

    ``result`` is the member's run, handed to the analysis as its transient (None on the
    ensemble route: the analysis then integrates its own transient).  ``why`` is the analysis'
    refusal (an :class:`~mmctl.errors.MmctlInputError`: not applicable to the loop) when the
    analysis is None, else ``""``.
    """
    from mmctl.analysis.orbits import analyze_orbit
    from mmctl.assemble import initial_state, sim_options

    x0 = initial_state(scenario, loop)
    try:
        return analyze_orbit(loop, x0, transient=result, sim_options=sim_options(scenario), name=scenario.name), ""
    except MmctlInputError as exc:
        return None, str(exc)


def orbit_columns(scenario, loop, result, *, orbit: tuple | None = None) -> dict:
    """ONE adapter to :func:`mmctl.analysis.orbits.analyze_orbit`; the :data:`ORBIT_COLUMNS` of one member.

    ``result`` is the member's run, handed to the analysis as its transient (None on the
    ensemble route: the analysis then integrates its own transient).  ``orbit``: the member's
    :func:`member_orbit` when already computed.
    """
    nan = float("nan")
    oa, why = orbit if orbit is not None else member_orbit(scenario, loop, result)
    if oa is None:
        return {"orbit_status": "not-applicable", "orbit_stable": False, "orbit_period": nan,
                "orbit_max_transverse_real": nan, "orbit_internal_exponent": nan, "orbit_verdict": why}
    fl = oa.floquet
    return {
        "orbit_status": oa.status,
        "orbit_stable": bool(fl is not None and fl.orbitally_stable),
        "orbit_period": float(oa.period),
        "orbit_max_transverse_real": float(fl.max_transverse_real) if fl is not None else nan,
        "orbit_internal_exponent": float(oa.checks.get("internal_floquet_exponent", nan)),
        "orbit_verdict": oa.verdict,
    }


def _no_margins(status: str) -> dict:
    """The :data:`MARGIN_COLUMNS` of a member without margins: NaN values, empty types, not verified."""
    nan = float("nan")
    return {"margin_gain_lower": nan, "margin_gain_lower_type": "", "margin_gain_upper": nan, "margin_gain_upper_type": "",
            "margin_gain_verified": False, "margin_delay": nan, "margin_delay_type": "", "margin_delay_verified": False,
            "margin_status": status}


def margins_columns(scenario, loop, result, *, orbit: tuple | None = None) -> dict:
    """The :data:`MARGIN_COLUMNS` of one member: its orbit's nonlinear input gain and delay margins.

    An adapter only: :func:`mmctl.analysis.margins.gain_margins` with ``MarginOptions(channels=("all",))``
    (the relative input gain of all four channels, searched over the default range [0.05, 5]; an
    end with no loss there is that range's end, type ``none in range``) and
    :func:`mmctl.analysis.margins.delay_margins` at ``point="input"`` (the physical force, before a
    rate limiter) with ``DelayOptions(orders=(2, 4))`` (searched up to 1 s), both started from the
    member's orbit (``orbit``: its :func:`member_orbit`, when the orbit analysis has run; else
    run here).

    Parameters
    ----------
    scenario : Scenario
    loop : ClosedLoop
    result : SimResult or None
        The member's run (the orbit analysis' transient; None on the ensemble route).
    orbit : (OrbitAnalysis or None, str), optional

    Returns
    -------
    dict
        :data:`MARGIN_COLUMNS`.  ``margin_status``: ``"ok"``; ``"no-orbit"`` (no periodic orbit
        found), ``"unstable-orbit"`` (an orbit, not orbitally asymptotically stable: no margin
        around it), ``"not-applicable: ..."`` (the orbit analysis refuses the loop) -- these with
        NaN margins; ``"error: gain: ..."`` / ``"error: delay: ..."`` when a margin's computation
        failed (that margin NaN, the other kept).
    """
    from mmctl.analysis.margins import DelayOptions, MarginOptions, delay_margins, gain_margins
    from mmctl.assemble import initial_state, sim_options

    oa, why = orbit if orbit is not None else member_orbit(scenario, loop, result)
    if oa is None:
        return _no_margins(f"not-applicable: {why}")
    if not oa.has_orbit:
        return _no_margins("no-orbit")
    if oa.floquet is None or not oa.floquet.orbitally_stable:
        return _no_margins("unstable-orbit")
    x0, sim = initial_state(scenario, loop), sim_options(scenario)
    out, errors = _no_margins("ok"), []
    try:
        g = gain_margins(loop, x0, sim_options=sim, options=MarginOptions(channels=MARGIN_GAIN_CHANNELS), start=oa)[0]
        out.update(margin_gain_lower=float(g.lower), margin_gain_lower_type=str(g.lower_type), margin_gain_upper=float(g.upper),
                   margin_gain_upper_type=str(g.upper_type), margin_gain_verified=bool(g.verified))
    except Exception as exc:  # one margin failing must not lose the member's row
        errors.append(f"gain: {type(exc).__name__}: {exc}")
    try:
        d = delay_margins(loop, x0, point="input", sim_options=sim, options=DelayOptions(orders=MARGIN_DELAY_ORDERS), start=oa)
        out.update(margin_delay=float(d.upper), margin_delay_type=str(d.upper_type), margin_delay_verified=bool(d.verified))
    except Exception as exc:
        errors.append(f"delay: {type(exc).__name__}: {exc}")
    if errors:
        out["margin_status"] = "error: " + "; ".join(errors)
    return out


def gains_columns(loop) -> dict:
    """The :data:`GAINS_COLUMNS` of one member: :func:`mmctl.synthesis.check_gains` of its controller's gains.

    These are the margins of the linear subsystems under exact cancellation (what ``mmctl gains
    --check`` reports), not of the nonlinear loop (``mmctl margins``).
    """
    from mmctl.synthesis import check_gains

    out = {}
    for label, design in zip(GAIN_SUBSYSTEMS, check_gains(loop.controller.gains)):
        out[f"gains_{label}_max_pole_real"] = float(np.max(np.real(design.poles)))
        out[f"gains_{label}_phase_margin"] = float(design.pm)
        out[f"gains_{label}_delay_margin"] = float(design.delay_margin)
        out[f"gains_{label}_disk_margin"] = float(design.disk_margin)
    return out


def adaptive_columns(loop, result) -> dict:
    """Final errors of the adaptive circle's estimates (Sec. 4.2) and the decay rate of :math:`|\\hat c - c|`.

    ``c_hat_rate``: minus the least-squares slope of :math:`\\log|\\hat c(t) - c|` over the second
    half of the run [1/s] (positive: converging).
    """
    ts = result.timeseries
    r, c = loop.curve.radius, np.asarray(loop.curve.center, dtype=float)
    c_err = np.hypot(ts["c1_hat"].to_numpy() - c[0], ts["c2_hat"].to_numpy() - c[1])
    t = ts["t"].to_numpy()
    half = t >= 0.5 * t[-1]
    keep = half & (c_err > 0)
    rate = -float(np.polyfit(t[keep], np.log(c_err[keep]), 1)[0]) if keep.sum() > 2 else float("nan")
    return {"r_hat_error": float(abs(ts["r_hat"].to_numpy()[-1] - r)), "c_hat_error": float(c_err[-1]), "c_hat_rate": rate}


def _failed_row(job: ChunkJob, status: str, reason: str) -> dict:
    row = {k: float("nan") for k in job.metrics if k not in ("status", "reason")}
    row.update(status=status, reason=reason)
    return row


def _member_row(job: ChunkJob, scenario, loop, result, metrics: dict, series=None) -> dict:
    """The row of one member from its metrics; adaptive columns and the orbit analysis where they apply.

    ``result``: the member's single run (None on the ensemble route); ``series``: its timeseries
    from the ensemble's samples (:func:`_series`) when ``result`` is None.
    """
    row = {k: metrics[k] for k in job.metrics}
    run = result if result is not None else series
    if run is not None and _wants_series(loop) and len(run.timeseries) > 2:
        row.update(adaptive_columns(loop, run))
    wants_orbit = "orbit" in job.analyses or "margins" in job.analyses
    if wants_orbit and row["status"] != "invalid":
        orbit = member_orbit(scenario, loop, result)  # one orbit analysis for both
        if "orbit" in job.analyses:
            row.update(orbit_columns(scenario, loop, result, orbit=orbit))
        if "margins" in job.analyses:
            row.update(margins_columns(scenario, loop, result, orbit=orbit))
    if "gains" in job.analyses:
        row.update(gains_columns(loop))
    return row


def _single_run(job: ChunkJob, scenario, loop) -> dict:
    from mmctl.run import run_scenario

    try:
        run = run_scenario(scenario, loop=loop)
    except MmctlInputError as exc:
        return _failed_row(job, "invalid", str(exc))
    return _member_row(job, scenario, run.loop, run.result, run.result.metrics)


def _ensemble_runs(job: ChunkJob, batched: Callable, scenarios: dict, loops: dict, ids: list[int]) -> dict[int, dict]:
    """The members ``ids`` in one compiled ensemble call."""
    rows, series = batched()
    return {i: _member_row(job, scenarios[i], loops[i], None, metrics, ser) for i, metrics, ser in zip(ids, rows, series)}


def evaluate_chunk(job: ChunkJob) -> dict:
    """Evaluate every member of a chunk.

    Returns
    -------
    dict
        ``{"chunk": id, "rows": [row, ...] (member order), "seconds": wall time, "route": str}``;
        each row has ``member``, the swept values, the kept metrics (``status``, ``reason``),
        ``stop_code`` and, where asked or applicable, :data:`ORBIT_COLUMNS`, :data:`GAINS_COLUMNS`,
        :data:`MARGIN_COLUMNS` and :data:`ADAPTIVE_COLUMNS`.
    """
    from mmctl.assemble import build_closed_loop
    from mmctl.scenario import load_scenario

    start = time.perf_counter()
    rows: dict[int, dict] = {}
    scenarios, loops = {}, {}
    for m in job.members:
        try:
            scenarios[m.id] = load_scenario(job.base, m.overrides)
            loops[m.id] = build_closed_loop(scenarios[m.id])
        except MmctlInputError as exc:
            scenarios.pop(m.id, None)
            rows[m.id] = _failed_row(job, "invalid", str(exc))
    groups: dict[tuple, list[int]] = {}
    for mid, s in scenarios.items():
        key = structure_key(loops[mid], s)
        groups.setdefault(key if key[0] else ("single", mid), []).append(mid)
    routes = []
    for ids in groups.values():
        batched, _ = ensemble_route([loops[i] for i in ids], [scenarios[i] for i in ids], route=job.route)
        if batched is not None:
            try:
                rows.update(_ensemble_runs(job, batched, scenarios, loops, ids))
                routes.append("ensemble")
                continue
            except MmctlInputError:
                pass  # the engine refused a loop of this group: its members run one by one
        routes.append("single")
        for i in ids:
            try:
                rows[i] = _single_run(job, scenarios[i], loops[i])
            except Exception as exc:  # a bug in one member must not lose the sweep
                rows[i] = _failed_row(job, "error", f"{type(exc).__name__}: {exc}")
    out = []
    for m in job.members:
        row = {"member": m.id, **m.values, **rows[m.id]}
        row["stop_code"] = stop_code(row["status"], row["reason"])
        if "orbit" in job.analyses and "orbit_status" not in row:
            row.update({"orbit_status": "not-run", "orbit_stable": False, "orbit_period": math.nan,
                        "orbit_max_transverse_real": math.nan, "orbit_internal_exponent": math.nan,
                        "orbit_verdict": f"no run ({row['status']})"})
        if "margins" in job.analyses and "margin_status" not in row:
            row.update(_no_margins(f"not-run: no run ({row['status']})"))
        out.append(row)
    return {"chunk": job.chunk, "rows": out, "seconds": time.perf_counter() - start, "route": "+".join(sorted(set(routes)))}
