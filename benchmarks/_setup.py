"""What the benchmark scripts share: the best of repeated wall times, and the loops they time.

* :func:`best_of`: the best of a few wall times of a call (``time.perf_counter``) and its last result;
* :func:`scenario_loop`: a bundled scenario's closed loop and initial state (the builder:
  ``mmctl.assemble.build_closed_loop`` / ``initial_state``), as ``mmctl run`` builds them;
* :func:`scenario_orbit`: a bundled scenario's run and its periodic orbit (``mmctl.run.run_scenario``,
  ``mmctl.analysis.orbits.analyze_orbit``), as ``mmctl orbit`` finds it;
* :func:`pade_orbit_space`: that orbit's loop with a Padé input delay (an ``ActuatedLoop``) and its
  phase space, started from the plain orbit with the actuator at rest.

Imported by the scripts next to it (``python benchmarks/<script>.py`` puts this folder first on
``sys.path``); not part of the package.
"""

import time

import numpy as np


def best_of(fn, repeats):
    """``(best wall time [s], fn())`` over ``repeats`` calls of ``fn`` (the result of the last call)."""
    best, out = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def scenario_loop(name, overrides=None):
    """``(scenario, loop, x0)`` of the bundled scenario ``name`` with ``--set`` style ``overrides``."""
    from mmctl.assemble import build_closed_loop, initial_state
    from mmctl.scenario import load_scenario

    scenario = load_scenario(name, overrides or ())
    loop = build_closed_loop(scenario)
    return scenario, loop, initial_state(scenario, loop)


def scenario_orbit(name):
    """``(run, analysis)``: the scenario's run (``mmctl.run.Run``) and ``analyze_orbit`` of it."""
    from mmctl.analysis.orbits import analyze_orbit
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    run = run_scenario(load_scenario(name))
    return run, analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, name=run.name)


def pade_orbit_space(loop, space, x0, d, order):
    """``(space, start)`` of ``loop`` with a Padé-``order`` input delay ``d`` [s]: the ``ActuatedLoop``'s
    ``OrbitSpace`` and the phase-space state of ``x0`` (a state of ``space``) with the actuator at rest."""
    from mmctl.actuation import ActuatedLoop, PadeDelay
    from mmctl.analysis.orbits import OrbitSpace

    delayed = ActuatedLoop(loop, PadeDelay(d, order), "input")
    x_full = delayed.augment(space.full(x0))
    aspace = OrbitSpace.from_loop(delayed, x_full)
    return aspace, aspace.reduce(x_full)
