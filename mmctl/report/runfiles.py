"""The files of one simulation run: ``timeseries.csv``, ``metrics.csv``, the trajectory figure, ``scenario.toml``."""

from __future__ import annotations

import io
from contextlib import nullcontext

__all__ = ["write_run", "write_figure"]


def write_figure(fig, folder, stem: str) -> list[str]:
    """Write a matplotlib figure as ``stem.svg`` and ``stem.png`` into an output folder; close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    folder : mmctl.outdir.OutputFolder
        An open output folder (the files are written atomically and enter its manifest).
    stem : str
        File name without the extension.

    Returns
    -------
    list of str
        The two file names written.
    """
    import matplotlib.pyplot as plt

    names = [f"{stem}.svg", f"{stem}.png"]
    svg = io.StringIO()
    fig.savefig(svg, format="svg", metadata={"Date": None})
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=150, metadata={"Software": None})
    plt.close(fig)
    folder.write_text(names[0], svg.getvalue())
    folder.write_bytes(names[1], png.getvalue())
    return names


def write_run(out, run, *, force: bool = False, command: str | None = None) -> list[str]:
    """Write ``scenario.toml``, ``timeseries.csv``, ``metrics.csv`` and ``trajectory.svg``/``.png`` of a run.

    Parameters
    ----------
    out : mmctl.outdir.OutputFolder or path-like
        An open output folder, or a folder path (then written as its own
        :class:`~mmctl.outdir.OutputFolder`, with ``force`` and ``command``).
    run : mmctl.run.Run

    Returns
    -------
    list of str
        The names of the files written.
    """
    from mmctl.outdir import OutputFolder
    from mmctl.report.figures import trajectory_figure

    result = run.result
    opened = isinstance(out, OutputFolder)
    with (nullcontext(out) if opened else OutputFolder(out, force=force, command=command)) as folder:
        folder.write_scenario(run.scenario)
        folder.write_csv("timeseries.csv", result.timeseries, float_format="%.12g")
        folder.write_csv("metrics.csv", result.metrics_frame(), float_format="%.12g")
        fig = trajectory_figure(result.timeseries, run.loop.curve, title=run.name)
        return ["scenario.toml", "timeseries.csv", "metrics.csv", *write_figure(fig, folder, "trajectory")]
