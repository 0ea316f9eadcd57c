"""``mmctl pe``: persistence-of-excitation analysis of an adaptive scenario (Ch. 4).

``mmctl pe SCENARIO [--window T0] [--threshold DELTA] [--set KEY=VALUE] --out DIR`` simulates
the scenario (or reads ``--timeseries FILE``, a ``timeseries.csv`` of ``mmctl simulate``),
writes ``DIR/pe.csv`` (see :class:`mmctl.analysis.excitation.ExcitationAnalysis`) and
``DIR/estimates.csv`` (the estimates beside the true circle, or for a curve the true
osculating circle at the closest point), and prints the verdicts.
"""

from __future__ import annotations

from pathlib import Path

from mmctl.cli._common import Console, add_out_options, add_subcommand, one_line, output_folder, parse_float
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
    p.add_argument("--window", default=None, metavar="T0",
                   help="window length [s] (default: one turn, 2 pi / eta2_ref, for the circle; 40 s for a curve)")
    p.add_argument("--threshold", default=None, metavar="DELTA",
                   help="relative threshold of the verdict (default 1e-4, see docs/adaptive.md)")
    p.add_argument("--stride", default=None, help="spacing of the window ends [s], > 0 (default 0.5 s, "
                   "mmctl.analysis.excitation.DEFAULT_STRIDE)")
    p.add_argument("--timeseries", default=None, metavar="CSV", help="analyse this timeseries.csv instead of simulating")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field")
    add_out_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``mmctl pe``."""
    import dataclasses

    from mmctl.analysis.excitation import DEFAULT_STRIDE, DEFAULT_THRESHOLD, default_window, excitation_tables
    from mmctl.assemble import build_closed_loop
    from mmctl.scenario import ADAPTIVE_CONTROLLER_KINDS, load_scenario

    console = Console(args)
    window = None if args.window is None else _positive(args.window, "--window")
    threshold = None if args.threshold is None else parse_float(args.threshold, "--threshold")
    if threshold is not None and not 0 < threshold < 1:
        raise MmctlInputError("--threshold", f"must be in (0, 1), got {threshold:g}")
    stride = None if args.stride is None else _positive(args.stride, "--stride")
    scenario = load_scenario(args.scenario, args.set or ())
    loop = build_closed_loop(scenario)
    if not loop.adaptive:
        raise MmctlInputError("controller.kind", f"mmctl pe analyses an adaptive controller ({', '.join(ADAPTIVE_CONTROLLER_KINDS)}); "
                              f"{scenario.name} has {scenario.controller.kind!r}")
    from mmctl import progress
    from mmctl.columns import write_columns
    from mmctl.report.figures import estimates_figure, excitation_figure
    from mmctl.report.runfiles import write_figure

    with output_folder(args) as folder, console.task("pe"):
        if args.timeseries:
            ts = _read_timeseries(args.timeseries)
            console.status(f"timeseries {args.timeseries} ({len(ts)} rows)")
        else:
            from mmctl.report.runfiles import write_run
            from mmctl.run import run_scenario

            from mmctl import interrupt

            console.status(f"simulating {scenario.name} to t = {scenario.sim.t_final:g} s ...")
            with interrupt.polling():  # a signal stops the run with its data; raised after the files
                run = run_scenario(scenario, loop=loop)
            result = run.result
            write_run(folder, run)
            ts = result.timeseries
            console.result(f"simulated  {scenario.name}: {result.status}{' (' + result.reason + ')' if result.reason else ''}, "
                           f"t_end = {result.metrics['t_end']:g} s, final dist = {result.metrics['final_dist']:.3e} m")
        window = window if window is not None else default_window(loop)
        threshold = threshold if threshold is not None else DEFAULT_THRESHOLD
        stride = stride if stride is not None else DEFAULT_STRIDE
        console.status(f"pe         Gram matrices over windows of {window:g} s ...")
        progress.report("Gram matrices of the windows")
        analysis, est = excitation_tables(loop, ts, window=window, threshold=threshold, stride=stride)
        folder.write_csv("pe.csv", analysis.frame, float_format="%.12g")
        folder.write_csv("estimates.csv", est, float_format="%.12g")
        write_figure(excitation_figure(analysis.frame, threshold=threshold), folder, "pe")
        if {"r_hat", "r_true"} <= set(est.columns):
            write_figure(estimates_figure(est), folder, "estimates")
        if args.timeseries:
            folder.write_scenario(scenario)
        write_columns(folder)
        folder.write_provenance(scenario=scenario)
        if not args.timeseries:
            interrupt.raise_pending()
    console.result(analysis.summary())
    if "r_err" in est:
        last = est.iloc[-1]
        console.result(f"estimates at t = {last['t']:g} s: r_hat = {last['r_hat']:.6g} (true {last['r_true']:.6g}), "
              f"c_hat = ({last['c1_hat']:.6g}, {last['c2_hat']:.6g}) (true ({last['c1_true']:.6g}, {last['c2_true']:.6g})), "
              f"|c_hat - c| = {last['c_err']:.3e}")
    files = console.wrote_folder(folder)
    console.emit_json({"scenario": scenario.name, "window_s": window, "threshold": threshold,
                       "verdicts": {k: dataclasses.asdict(v) for k, v in analysis.verdicts.items()},
                       "final_estimates": est.iloc[-1].to_dict() if len(est) else {}, "out": str(folder.root),
                       "files": files})
    return 0


#: Largest window or stride [s] accepted (far beyond any run; keeps the window arithmetic exact).
MAX_SECONDS = 1e6


def _positive(text: str, field: str) -> float:
    value = parse_float(text, field)
    if not 0 < value <= MAX_SECONDS:
        raise MmctlInputError(field, f"must be > 0 and <= {MAX_SECONDS:g} s, got {value:g}")
    return value


def _read_timeseries(name: str):
    """A ``timeseries.csv`` of ``mmctl simulate``, checked: readable, numeric, finite ``t`` increasing, >= 2 rows."""
    import numpy as np
    import pandas as pd

    path = Path(name)
    if not str(name).strip() or not path.is_file():
        raise MmctlInputError("--timeseries", f"no such file {one_line(str(path))!r}")
    try:
        ts = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise MmctlInputError("--timeseries", f"{one_line(str(path))!r} is empty (expected a timeseries.csv of mmctl simulate)") from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError, OSError) as exc:
        raise MmctlInputError("--timeseries", f"cannot read {one_line(str(path))!r} as CSV: {one_line(str(exc))}") from None
    if "t" not in ts.columns:
        raise MmctlInputError("--timeseries", f"{one_line(str(path))!r} has no column 't' (expected a timeseries.csv of mmctl simulate)")
    if len(ts) < 2:
        raise MmctlInputError("--timeseries", f"{one_line(str(path))!r} has {len(ts)} rows; at least 2 are needed")
    for col in ts.columns:
        values = pd.to_numeric(ts[col], errors="coerce").to_numpy(dtype=float)
        if col in ("t", "lambda_star", "phi1", "phi2", "phi3", "xi2", "sdot_meas", "theta1", "theta2", "xb", "yb",
                   "thetah", "dtheta1", "dtheta2", "v", "dthetah", "r_hat", "c1_hat", "c2_hat") and not np.all(np.isfinite(values)):
            bad = int(np.argmin(np.isfinite(values)))
            raise MmctlInputError("--timeseries", f"column {col!r}, row {bad + 2}: expected a finite number, got {ts[col].iloc[bad]!r}")
    t = ts["t"].to_numpy(dtype=float)
    if not np.all(np.diff(t) > 0):
        raise MmctlInputError("--timeseries", "column 't' must be strictly increasing")
    if "lambda_star" not in ts.columns:
        raise MmctlInputError("--timeseries", "no column 'lambda_star' (expected a timeseries.csv of mmctl simulate)")
    return ts
