"""``mmctl simulate SCENARIO --out DIR``: simulate and write the run's files.

Writes ``timeseries.csv``, ``metrics.csv`` and the trajectory figure
(:func:`mmctl.report.runfiles.write_run`), and prints the run's metrics.
"""

from __future__ import annotations

from mmctl import interrupt
from mmctl.cli._common import Console, add_out_options, add_subcommand, output_folder

__all__ = ["register", "run", "summary"]


def register(subparsers) -> None:
    """Add the ``simulate`` subcommand."""
    p = add_subcommand(
        subparsers, "simulate", help="simulate a scenario and write its timeseries, metrics and trajectory figure",
        description="Simulate the closed loop of a scenario (robot, path, controller, timing law, initial state) "
                    "and write DIR/timeseries.csv (states, outputs, inputs on the output grid), DIR/metrics.csv "
                    "(e_pf of Eq. (3.42), final distance, max |u|, winding, min |det|, stop status) and the "
                    "trajectory figure (SVG and PNG), with scenario.toml (the resolved scenario, every --set applied), "
                    "provenance.json and manifest.json. A run that leaves the controller's domain stops with a stated reason "
                    "and keeps what it computed. With an [actuators] delay d > 0 the run is the delay-differential loop "
                    "(the plant receives u(t - d), Eq. (2.27); constant initial history; --delay-model dde, the default) or "
                    "its Padé approximation as an ODE (--delay-model pade, order [actuators] delay_order).",
        examples=("mmctl simulate fig-3.2-known-circle --out runs/circle",
                  "mmctl simulate orbit-circle-l0.5 --set actuators.delay=0.05 --out runs/delayed",
                  "mmctl simulate fig-3.2-known-circle --set robot.l1=0.7 --set sim.t_final=20 --out runs/l1",
                  "mmctl simulate mine.toml --out runs/mine --json"),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field with a TOML value, e.g. robot.l1=0.7")
    p.add_argument("--delay-model", choices=tuple(_DELAY_MODELS), default="dde",
                   help="an [actuators] delay: 'dde' (default) simulates the delay-differential loop, 'pade' its "
                        "[n/n] Padé approximation (n = delay_order) as an ODE; ignored without a delay")
    add_out_options(p)
    p.set_defaults(func=run)


#: ``--delay-model``: how an ``[actuators] delay`` is simulated (:func:`mmctl.run.run_scenario`'s ``delay_model``).
_DELAY_MODELS = {"dde": "history", "pade": "pade"}


def summary(scenario, result, *, delay: float = 0.0, delay_model: str = "dde") -> str:
    """The lines ``mmctl simulate`` prints about a finished run."""
    m = result.metrics
    act = getattr(scenario, "actuators", None)
    d = float(getattr(act, "delay_value", 0.0)) if act is not None else 0.0
    lines = [
        f"scenario   {scenario.name}",
        f"status     {m['status']}" + (f" ({m['reason']})" if m["reason"] else ""),
        f"t_end      {m['t_end']:.6g} s   ({m['n_rhs']} vector-field evaluations, {result.wall_time:.2f} s)",
        f"e_pf       {m['e_pf']:.6g} m s   (Eq. (3.42))",
        f"final dist {m['final_dist']:.3e} m",
        f"max |u|    {m['max_abs_u']:.6g}   (largest of |u1|, |u2|, |u4| [N m] and |u3| [N])",
        f"winding    {m['winding']:.4f} turns   laps of lambda* {m['laps']:.4f}",
        f"min |det|  {m['min_abs_det']:.6g}",
    ]
    if d > 0:
        how = ("delay-differential loop, constant initial history" if delay_model == "dde"
               else f"[{act.pade_order}/{act.pade_order}] Padé approximant of exp(-s d) per input, an ODE")
        lines.insert(1, f"delay      {d:g} s on the generalized force u (Eq. (2.27)): {how}")
    return "\n".join(lines)


def run(args) -> int:
    """Simulate the scenario and write the run's files."""
    from mmctl.columns import write_columns
    from mmctl.report.runfiles import write_run
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    console = Console(args)
    scenario = load_scenario(args.scenario, args.set or ())
    console.status(f"simulating {scenario.name} to t = {scenario.sim.t_final:g} s ...")
    with output_folder(args) as folder:
        with console.task("simulate"), interrupt.polling():  # SIGINT/SIGTERM: the run stops with its data
            run = run_scenario(scenario, delay_model=_DELAY_MODELS[args.delay_model])
        result = run.result
        write_run(folder, run)
        write_columns(folder)
        folder.write_provenance(scenario=scenario)
        console.result(summary(scenario, result, delay=run.delay, delay_model=args.delay_model))
        interrupt.raise_pending()  # then the command ends as interrupted (manifest status, exit 130/143)
    files = console.wrote_folder(folder)
    delayed = getattr(getattr(scenario, "actuators", None), "delay_value", 0.0) > 0
    console.emit_json({"scenario": scenario.name, "metrics": dict(result.metrics), "wall_time_s": result.wall_time,
                       "input_delay_s": getattr(getattr(scenario, "actuators", None), "delay_value", 0.0),
                       "delay_model": args.delay_model if delayed else None,
                       "out": str(folder.root), "files": files})
    return 0
