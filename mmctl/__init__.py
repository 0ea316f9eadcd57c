"""mmctl: path-following control analysis for a SCARA mobile manipulator.

The public API, importable from the package itself::

    import mmctl
    scenario = mmctl.load_scenario("fig-3.2-known-circle", ["robot.mb=8.0"])
    run = mmctl.run_scenario(scenario)            # Run(scenario, loop, x0, options, result)
    run.result.timeseries.plot(x="t", y=["xi1", "eta2"])
    orbit = mmctl.analyze_orbit(run.loop, run.x0, transient=run.result, name=scenario.name)
    sys = run.loop.to_nlsys(params={"mb": 7.0})   # python-control NonlinearIOSystem

Every name below is imported on first use (a module ``__getattr__``), so ``import mmctl``
and ``mmctl.__version__`` stay cheap: no numpy, python-control or cvxpy until a function is
asked for (``tests/test_api.py``).  The names live in their modules (``mmctl.run``,
``mmctl.analysis.orbits``, ...), which the API reference documents.
"""

from __future__ import annotations

__version__ = "0.1.0"

#: ``public name: module that defines it``; imported lazily by :func:`__getattr__`.
_API = {
    # scenarios (plain data)
    "load_scenario": "mmctl.scenario",
    "bundled_scenarios": "mmctl.scenario",
    "scenario_to_toml": "mmctl.scenario",
    "scenario_hash": "mmctl.scenario",
    "Scenario": "mmctl.scenario",
    # the model and the loop
    "RobotParams": "mmctl.model",
    "ClosedLoop": "mmctl.closedloop",
    "build_closed_loop": "mmctl.assemble",
    # one run
    "Run": "mmctl.run",
    "run_scenario": "mmctl.run",
    "simulate_loop": "mmctl.run",  # (not "simulate": that name is the submodule mmctl.simulate)
    "SimOptions": "mmctl.simulate",
    "SimulationResult": "mmctl.simulate",
    # the analyses
    "analyze_orbit": "mmctl.analysis.orbits",
    "OrbitOptions": "mmctl.analysis.orbits",
    "zero_dynamics": "mmctl.analysis.zerodynamics",
    "internal_return_map": "mmctl.analysis.zerodynamics",
    "internal_exponent_sweep": "mmctl.analysis.zerodynamics",
    "domain_along_run": "mmctl.analysis.zerodynamics",
    "persistence_of_excitation": "mmctl.analysis.excitation",
    "excitation_tables": "mmctl.analysis.excitation",
    # gain synthesis
    "place_poles": "mmctl.synthesis",
    "lqr_design": "mmctl.synthesis",
    "lmi_design": "mmctl.synthesis",
    "check_gains": "mmctl.synthesis",
    "design_from_spec": "mmctl.synthesis",
    # reports
    "review": "mmctl.report.review",
    "write_report": "mmctl.report.html",
    # errors
    "MmctlInputError": "mmctl.errors",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    """Import a public name of :data:`_API` on first use (PEP 562)."""
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'mmctl' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next access is a plain attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(_API))
