"""``mmctl orbit``: the periodic orbit, its Floquet exponents and what each mode is.

::

    mmctl orbit SCENARIO --out DIR [--set robot.l1=0.7] [--section LAMBDA] [--transient T]

``orbit`` writes ``floquet.csv`` (``mode, exponent_real, exponent_imag, multiplier_abs,
attribution``, then block and designed-pole columns), ``orbit.csv`` (one period, the
timeseries columns), ``returns.csv`` (Poincaré returns after the transient),
``internal_modes.csv`` (eigenvectors of the internal modes), ``transverse_monodromy.csv``
(the linearized Poincaré map in an orthonormal basis of :math:`f(x_0)^\\perp`; its tiny
eigenvalues are not resolved in floating point, the exponents in ``floquet.csv`` are),
``internal_map.csv`` (the zero dynamics' return map) and ``report.txt``, and prints the verdict and the
self-checks.  Without a periodic orbit the verdict says why; ``floquet.csv`` and
``orbit.csv`` are then written with their header only.  Exit code 0 either way.
"""

from __future__ import annotations

from mmctl.cli._common import Console, add_out_options, add_subcommand, output_folder, parse_float
from mmctl.errors import MmctlInputError

__all__ = ["register", "run", "MAX_LAPS"]

#: Most Poincare returns ``--laps`` may ask for.
MAX_LAPS = 1000


def register(subparsers) -> None:
    """Add the ``orbit`` subcommand."""
    p = add_subcommand(
        subparsers,
        "orbit",
        help="find the periodic orbit, its Floquet exponents and what each mode is",
        description=(
            "Integrate through the transient, solve the periodic boundary-value problem by shooting on the "
            "section lambda* = SECTION, and report Floquet multipliers/exponents (periodic Schur), the "
            "self-checks (trivial multiplier, Liouville), the attribution of each exponent to the designed "
            "poles, and the internal (zero-dynamics) mode. Without an orbit, a verdict with the evidence."
        ),
        examples=("mmctl orbit orbit-circle-l0.7 --out runs/orbit",
                  "mmctl orbit orbit-circle-l0.5 --set robot.l1=0.6 --set robot.l2=0.6 --out runs/orbit-short-arm",
                  "mmctl orbit orbit-ellipse-l0.7 --section 1.57 --laps 5 --out runs/ellipse --json"),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field, e.g. robot.l1=0.7")
    add_out_options(p)
    p.add_argument("--section", default="0", help="lambda* of the Poincare section (default 0)")
    p.add_argument("--transient", default=None, help="transient length [s] (default: the scenario's sim.t_final)")
    p.add_argument("--laps", default="3", help="Poincare returns recorded after the transient (default 3)")
    p.add_argument("--tol", default="1e-9", help="shooting tolerance (default 1e-9)")
    p.add_argument("--always-shoot", action="store_true",
                   help="attempt the shooting even when the zero dynamics prove there is no orbit")
    p.set_defaults(func=run)


def _figures(folder, scenario, loop, result, orbit_frame) -> list[str]:
    """floquet.svg/.png (the exponents per mode), orbit.svg/.png (one period), internal_map.svg/.png."""
    from mmctl.report import figures
    from mmctl.report.runfiles import write_figure

    files = []
    if result.has_orbit:
        files += write_figure(figures.floquet_figure(result.modes), folder, "floquet")
        fig = figures.trajectory_figure(orbit_frame, loop.curve,
                                        title=f"{scenario.name}: periodic orbit, T = {result.period:.6g} s")
        files += write_figure(fig, folder, "orbit")
    if result.internal_map is not None:
        fig = figures.internal_map_figure(result.internal_map.frame(), title=f"{scenario.name}: zero dynamics, one lap")
        files += write_figure(fig, folder, "internal_map")
    return files


def run(args) -> int:
    """Run ``mmctl orbit``: find the orbit, write its CSVs and print the report."""
    from mmctl.analysis.orbits import FLOQUET_COLUMNS, OrbitOptions, analyze_orbit
    from mmctl.assemble import build_closed_loop, initial_state, sim_options
    from mmctl.scenario import load_scenario
    from mmctl.simulate import TIMESERIES_COLUMNS

    scenario = load_scenario(args.scenario, args.set or ())
    laps = parse_float(args.laps, "--laps", ge=1, le=MAX_LAPS)
    if laps != int(laps):
        raise MmctlInputError("--laps", f"must be a positive integer, got {args.laps!r}")
    options = OrbitOptions(
        section=parse_float(args.section, "--section"),
        t_transient=None if args.transient is None else parse_float(args.transient, "--transient", ge=0.0),
        laps=int(laps),
        tol=parse_float(args.tol, "--tol", gt=0.0, lt=1.0),
        use_internal_map=not args.always_shoot,
    )
    import pandas as pd

    from mmctl.columns import write_columns

    console = Console(args)
    loop = build_closed_loop(scenario)  # bad input stops here, before the output folder exists
    console.status(f"orbit      {scenario.name}: transient, shooting, Floquet ...")
    with output_folder(args) as folder:
        with console.task("orbit"):
            result = analyze_orbit(loop, initial_state(scenario, loop), sim_options=sim_options(scenario), options=options,
                                   name=scenario.name)
        folder.write_scenario(scenario)
        fmt = "%.12g"
        orbit_frame = None
        if result.has_orbit:
            folder.write_csv("floquet.csv", result.modes, float_format=fmt)
            orbit_frame = result.orbit_frame(scenario.sim.dt_output)
            folder.write_csv("orbit.csv", orbit_frame, float_format=fmt)
            folder.write_csv("internal_modes.csv", result.internal_modes_frame(), float_format=fmt)
            B = result.floquet.transverse_monodromy()
            folder.write_csv("transverse_monodromy.csv", pd.DataFrame(B, columns=[f"c{i}" for i in range(B.shape[1])]),
                             float_format="%.17g")
        else:
            folder.write_csv("floquet.csv", pd.DataFrame(columns=list(FLOQUET_COLUMNS)))
            folder.write_csv("orbit.csv", pd.DataFrame(columns=list(TIMESERIES_COLUMNS)))
        if result.returns is not None:
            folder.write_csv("returns.csv", result.returns, float_format=fmt)
        if result.internal_map is not None:
            folder.write_csv("internal_map.csv", result.internal_map.frame(), float_format=fmt)
        _figures(folder, scenario, loop, result, orbit_frame)
        lines = result.report_lines()
        folder.write_text("report.txt", "\n".join(lines) + "\n")
        write_columns(folder)
        folder.write_provenance(scenario=scenario)
    console.result("\n".join(lines))
    if not result.has_orbit:
        console.result("note       floquet.csv and orbit.csv hold the header only (no orbit)")
    files = console.wrote_folder(folder)
    console.emit_json({"scenario": scenario.name, "status": result.status, "verdict": result.verdict,
                       "explanation": list(result.explanation), "period_s": result.period,
                       "modes": [] if result.modes is None else result.modes.to_dict(orient="records"),
                       "checks": dict(result.checks), "out": str(folder.root), "files": files})
    return 0
