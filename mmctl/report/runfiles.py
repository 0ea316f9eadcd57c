"""The files of one simulation run: ``timeseries.csv``, ``metrics.csv``, ``trajectory.svg``, ``scenario.toml``."""

from __future__ import annotations

from contextlib import nullcontext

__all__ = ["write_run"]


def write_run(out, run, *, force: bool = False, command: str | None = None) -> None:
    """Write ``timeseries.csv``, ``metrics.csv``, ``trajectory.svg`` and ``scenario.toml`` of a run.

    Parameters
    ----------
    out : mmctl.outdir.OutputFolder or path-like
        An open output folder, or a folder path (then written as its own
        :class:`~mmctl.outdir.OutputFolder`, with ``force`` and ``command``).
    run : mmctl.run.Run
    """
    from mmctl.outdir import OutputFolder
    from mmctl.report.figures import trajectory_svg

    result = run.result
    opened = isinstance(out, OutputFolder)
    with (nullcontext(out) if opened else OutputFolder(out, force=force, command=command)) as folder:
        folder.write_scenario(run.scenario)
        folder.write_csv("timeseries.csv", result.timeseries, float_format="%.12g")
        folder.write_csv("metrics.csv", result.metrics_frame(), float_format="%.12g")
        svg = trajectory_svg(result.timeseries, run.loop.curve, title=run.name)
        folder.write_text("trajectory.svg", svg)
