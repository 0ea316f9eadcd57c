"""The periodic-orbit / Floquet analysis (:mod:`mmctl.analysis.orbits`) as report tables.

:func:`analyse` runs :func:`mmctl.analysis.orbits.analyze_orbit` on a :class:`~mmctl.run.Run`
(its loop, and its simulation as the transient: the run is not simulated again) and keeps
what a report shows, as picklable data (it runs in a child process with a time limit, see
:func:`mmctl.report.review.run_bounded`): the verdict and its evidence, and the frames
``floquet.csv`` (the mode table, :data:`mmctl.analysis.orbits.FLOQUET_COLUMNS`), ``orbit.csv``
(one period), ``returns.csv`` (Poincaré returns after the transient), ``internal_modes.csv``
(eigenvectors of the internal modes with their plain-words reading), ``floquet_checks.csv``
(the self-checks: trivial multiplier, Liouville) and ``orbit_summary.csv``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

__all__ = ["OrbitOutcome", "analyse"]


@dataclass(frozen=True)
class OrbitOutcome:
    """What a report keeps of an orbit analysis.

    Attributes
    ----------
    status : {"orbit", "no-orbit", "left-domain"}
    stable : bool
        Orbitally asymptotically stable (False without an orbit: the requirement is not met).
    verdict : str
    explanation : tuple of str
    period : float
    frames : dict of str -> DataFrame
    """

    status: str
    stable: bool
    verdict: str
    explanation: tuple = ()
    period: float = float("nan")
    frames: dict = field(default_factory=dict)


def analyse(run, options=None) -> OrbitOutcome:
    """Run the orbit analysis of ``run`` (a :class:`mmctl.run.Run`; options: :class:`mmctl.analysis.orbits.OrbitOptions`)."""
    from mmctl.analysis.orbits import OrbitOptions, analyze_orbit

    res = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options,
                        options=options or OrbitOptions(), name=run.name)
    frames = {}
    stable = False
    if res.has_orbit:
        stable = bool(res.floquet.orbitally_stable)
        frames["floquet.csv"] = res.modes.reset_index(drop=True)
        frames["orbit.csv"] = res.orbit_frame(run.options.dt_output)
        frames["internal_modes.csv"] = res.internal_modes_frame()
        frames["floquet_checks.csv"] = pd.DataFrame(
            [{"check": k, "value": v} for k, v in res.checks.items() if isinstance(v, (int, float, str, bool))])
    if res.returns is not None:
        frames["returns.csv"] = res.returns.reset_index(drop=True)
    frames["orbit_summary.csv"] = pd.DataFrame([{
        "status": res.status, "stable": stable, "verdict": res.verdict, "period": res.period,
        "explanation": " | ".join(res.explanation),
    }])
    return OrbitOutcome(status=res.status, stable=stable, verdict=res.verdict, explanation=tuple(res.explanation),
                        period=float(res.period), frames=frames)
