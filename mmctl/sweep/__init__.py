"""Sweeps and Monte Carlo studies of scenarios (issue 11): ``mmctl sweep SPEC --out DIR``.

A sweep file (:mod:`mmctl.sweep.spec`) names a base scenario, overrides and axes; its members
(:mod:`mmctl.sweep.sampling`, :mod:`mmctl.sweep.members`) are evaluated in chunks
(:mod:`mmctl.sweep.evaluate`) on an executor (:mod:`mmctl.sweep.executors`), stored atomically
and resumably (:mod:`mmctl.sweep.store`), tabulated (:mod:`mmctl.sweep.results`) and charted
(:mod:`mmctl.sweep.charts`).

From Python (a notebook)::

    from mmctl.sweep import run_sweep
    members = run_sweep("arm-length-x-radius", out="out/arm", workers=2)
    members.pivot(index="radius", columns="L", values="orbit_max_transverse_real")
"""

from mmctl.sweep.members import Member, build_members, member_scenario
from mmctl.sweep.runner import run_sweep, summary_text
from mmctl.sweep.spec import Axis, SweepSpec, bundled_sweeps, load_sweep, parse_sweep

__all__ = ["run_sweep", "load_sweep", "parse_sweep", "bundled_sweeps", "build_members", "member_scenario", "summary_text",
           "Axis", "SweepSpec", "Member"]
