"""``mmctl pe``: persistence-of-excitation analysis of an adaptive scenario (Ch. 4).

``mmctl pe SCENARIO [--window T0] [--threshold DELTA] [--set KEY=VALUE] --out DIR`` simulates
the scenario (or reads ``--timeseries FILE``, a ``timeseries.csv`` of ``mmctl simulate``),
writes ``DIR/pe.csv`` (see :class:`mmctl.analysis.excitation.ExcitationAnalysis`) and
``DIR/estimates.csv`` (the estimates beside the true circle, or for a curve the true
osculating circle at the closest point), and prints the verdicts.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from mmctl.analysis.excitation import default_window, true_parameters
from mmctl.errors import MmctlInputError

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``pe`` subcommand."""
    p = subparsers.add_parser("pe", help="persistence of excitation of an adaptive scenario's regressor (Ch. 4)")
    p.add_argument("scenario", help="bundled name or path to a TOML file (an adaptive controller)")
    p.add_argument("--window", type=float, default=None, metavar="T0",
                   help="window length [s] (default: one turn, 2 pi / eta2_ref, for the circle; 40 s for a curve)")
    p.add_argument("--threshold", type=float, default=None, metavar="DELTA",
                   help="relative threshold of the verdict (default 1e-4, see docs/adaptive.md)")
    p.add_argument("--stride", type=float, default=None, help="spacing of the window ends [s] (default: every sample)")
    p.add_argument("--timeseries", default=None, metavar="CSV", help="analyse this timeseries.csv instead of simulating")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``mmctl pe``."""
    from mmctl.analysis.excitation import DEFAULT_THRESHOLD, persistence_of_excitation
    from mmctl.scenario import ADAPTIVE_CONTROLLER_KINDS, load_scenario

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
        print(f"timeseries {path} ({len(ts)} rows)")
    else:
        from mmctl.assemble import run_scenario
        from mmctl.report.runfiles import write_run

        loop, result = run_scenario(scenario)
        write_run(out, scenario, loop, result)
        ts = result.timeseries
        print(f"simulated  {scenario.name}: {result.status}{' (' + result.reason + ')' if result.reason else ''}, "
              f"t_end = {result.metrics['t_end']:g} s, final dist = {result.metrics['final_dist']:.3e} m")
    window = args.window if args.window is not None else default_window(scenario)
    threshold = args.threshold if args.threshold is not None else DEFAULT_THRESHOLD
    analysis = persistence_of_excitation(ts, window=window, threshold=threshold, stride=args.stride)
    analysis.frame.to_csv(out / "pe.csv", index=False, float_format="%.12g")
    est = true_parameters(scenario, ts)
    est.to_csv(out / "estimates.csv", index=False, float_format="%.12g")
    print(analysis.summary())
    if "r_err" in est:
        last = est.iloc[-1]
        print(f"estimates at t = {last['t']:g} s: r_hat = {last['r_hat']:.6g} (true {last['r_true']:.6g}), "
              f"c_hat = ({last['c1_hat']:.6g}, {last['c2_hat']:.6g}) (true ({last['c1_true']:.6g}, {last['c2_true']:.6g})), "
              f"|c_hat - c| = {last['c_err']:.3e}")
    print(f"wrote      {out}/pe.csv, estimates.csv" + ("" if args.timeseries else ", timeseries.csv, metrics.csv, trajectory.svg"))
    return 0
