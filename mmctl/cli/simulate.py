"""``mmctl simulate SCENARIO --out DIR``: simulate and write timeseries.csv, metrics.csv, trajectory.svg."""

from __future__ import annotations

from mmctl import interrupt
from mmctl.cli._common import add_out_options, output_folder
from mmctl.report.runfiles import write_run

__all__ = ["register", "run", "summary"]


def register(subparsers) -> None:
    """Add the ``simulate`` subcommand."""
    p = subparsers.add_parser("simulate", help="simulate a scenario and write timeseries.csv, metrics.csv, trajectory.svg")
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field with a TOML value, e.g. robot.l1=0.7")
    add_out_options(p)
    p.set_defaults(func=run)


def summary(scenario, result) -> str:
    """The lines ``mmctl simulate`` prints about a finished run."""
    m = result.metrics
    lines = [
        f"scenario   {scenario.name}",
        f"status     {m['status']}" + (f" ({m['reason']})" if m["reason"] else ""),
        f"t_end      {m['t_end']:.6g} s   ({m['n_rhs']} vector-field evaluations, {result.wall_time:.2f} s)",
        f"e_pf       {m['e_pf']:.6g} m s   (Eq. (3.42))",
        f"final dist {m['final_dist']:.3e} m",
        f"max |u|    {m['max_abs_u']:.6g}",
        f"winding    {m['winding']:.4f} turns   laps of lambda* {m['laps']:.4f}",
        f"min |det|  {m['min_abs_det']:.6g}",
    ]
    return "\n".join(lines)


def run(args) -> int:
    """Simulate the scenario and write the run's files."""
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.set or ())
    with output_folder(args) as folder:
        with interrupt.polling():  # SIGINT/SIGTERM: the run stops with its data, written below
            run = run_scenario(scenario)
        write_run(folder, run)
        folder.write_provenance(scenario=scenario)
        print(summary(scenario, run.result))
        interrupt.raise_pending()  # then the command ends as interrupted (manifest status, exit 130/143)
    print(f"wrote      {folder.root}/timeseries.csv, metrics.csv, trajectory.svg, scenario.toml, provenance.json, manifest.json")
    return 0
