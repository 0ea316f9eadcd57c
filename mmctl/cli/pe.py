"""``mmctl pe``: persistence-of-excitation analysis of an adaptive scenario (Ch. 4).

``mmctl pe SCENARIO [--window T0] [--threshold DELTA] [--set KEY=VALUE] --out DIR`` simulates
the scenario (or reads ``--timeseries FILE``, a ``timeseries.csv`` of ``mmctl simulate``),
writes ``DIR/pe.csv`` (see :class:`mmctl.analysis.excitation.ExcitationAnalysis`) and
``DIR/estimates.csv`` (the estimates beside the true circle, or for a curve the true
osculating circle at the closest point), and prints the verdicts.
"""

from __future__ import annotations

from pathlib import Path

from mmctl.cli._common import Console, add_subcommand
from mmctl.errors import MmctlInputError

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``pe`` subcommand."""
    p = add_subcommand(
        subparsers, "pe", help="persistence of excitation of an adaptive scenario's regressor (Ch. 4)",
        description="Simulate an adaptive scenario (Ch. 4: the circle's radius and centre estimated on line), or read "
                    "a timeseries.csv of 'mmctl simulate', and test whether the regressor is persistently exciting: "
                    "the smallest eigenvalue of its Gram matrix over every window of length T0, against a relative "
                    "threshold (docs/adaptive.md). Writes DIR/pe.csv (the eigenvalues per window end) and "
                    "DIR/estimates.csv (the estimates beside the true circle), and prints the verdicts.",
        examples=("mmctl pe fig-4.2-unknown-circle --out runs/pe",
                  "mmctl pe fig-4.2-unknown-circle --window 10 --threshold 1e-3 --out runs/pe-10s",
                  "mmctl pe fig-4.2-unknown-circle --timeseries runs/adaptive/timeseries.csv --out runs/pe"),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file (an adaptive controller)")
    p.add_argument("--window", type=float, default=None, metavar="T0",
                   help="window length [s] (default: one turn, 2 pi / eta2_ref, for the circle; 40 s for a curve)")
    p.add_argument("--threshold", type=float, default=None, metavar="DELTA",
                   help="relative threshold of the verdict (default 1e-4, see docs/adaptive.md)")
    p.add_argument("--stride", type=float, default=None, help="spacing of the window ends [s] (default: every sample)")
    p.add_argument("--timeseries", default=None, metavar="CSV", help="analyse this timeseries.csv instead of simulating")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``mmctl pe``."""
    import dataclasses

    import pandas as pd

    from mmctl.analysis.excitation import DEFAULT_THRESHOLD, default_window, persistence_of_excitation, true_parameters
    from mmctl.scenario import ADAPTIVE_CONTROLLER_KINDS, load_scenario

    console = Console(args)

    scenario = load_scenario(args.scenario, args.set or ())
    if scenario.controller.kind not in ADAPTIVE_CONTROLLER_KINDS:
        raise MmctlInputError("controller.kind", f"mmctl pe analyses an adaptive controller ({', '.join(ADAPTIVE_CONTROLLER_KINDS)}); "
                              f"{scenario.name} has {scenario.controller.kind!r}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.timeseries:
        path = Path(args.timeseries)
        if not path.is_file():
            raise MmctlInputError("--timeseries", f"no such file {str(path)!r}")
        ts = pd.read_csv(path)
        console.status(f"timeseries {path} ({len(ts)} rows)")
        files = []
    else:
        from mmctl.assemble import run_scenario
        from mmctl.report.runfiles import write_run

        console.status(f"simulating {scenario.name} to t = {scenario.sim.t_final:g} s ...")
        loop, result = run_scenario(scenario)
        files = write_run(out, scenario, loop, result)
        ts = result.timeseries
        console.result(f"simulated  {scenario.name}: {result.status}{' (' + result.reason + ')' if result.reason else ''}, "
              f"t_end = {result.metrics['t_end']:g} s, final dist = {result.metrics['final_dist']:.3e} m")
    window = args.window if args.window is not None else default_window(scenario)
    threshold = args.threshold if args.threshold is not None else DEFAULT_THRESHOLD
    analysis = persistence_of_excitation(ts, window=window, threshold=threshold, stride=args.stride)
    analysis.frame.to_csv(out / "pe.csv", index=False, float_format="%.12g")
    est = true_parameters(scenario, ts)
    est.to_csv(out / "estimates.csv", index=False, float_format="%.12g")
    from mmctl.report.figures import estimates_figure, excitation_figure
    from mmctl.report.runfiles import write_figure

    files = ["pe.csv", "estimates.csv", *files]
    files += write_figure(excitation_figure(analysis.frame, threshold=threshold), out, "pe")
    if {"r_hat", "r_true"} <= set(est.columns):
        files += write_figure(estimates_figure(est), out, "estimates")
    console.result(analysis.summary())
    if "r_err" in est:
        last = est.iloc[-1]
        console.result(f"estimates at t = {last['t']:g} s: r_hat = {last['r_hat']:.6g} (true {last['r_true']:.6g}), "
              f"c_hat = ({last['c1_hat']:.6g}, {last['c2_hat']:.6g}) (true ({last['c1_true']:.6g}, {last['c2_true']:.6g})), "
              f"|c_hat - c| = {last['c_err']:.3e}")
    console.wrote(out, files)
    console.emit_json({"scenario": scenario.name, "window_s": window, "threshold": threshold,
                       "verdicts": {k: dataclasses.asdict(v) for k, v in analysis.verdicts.items()},
                       "final_estimates": est.iloc[-1].to_dict() if len(est) else {}, "out": str(out), "files": files})
    return 0
