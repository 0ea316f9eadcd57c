"""The files of one simulation run: ``timeseries.csv``, ``metrics.csv`` and the trajectory figure."""

from __future__ import annotations

from pathlib import Path

__all__ = ["write_run", "write_figure"]


def write_figure(fig, out_dir, stem: str) -> list[str]:
    """Write a matplotlib figure as ``stem.svg`` and ``stem.png`` into ``out_dir``; close it.

    Returns
    -------
    list of str
        The two file names written.
    """
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    names = [f"{stem}.svg", f"{stem}.png"]
    fig.savefig(out_dir / names[0], format="svg", metadata={"Date": None})
    fig.savefig(out_dir / names[1], format="png", dpi=150)
    plt.close(fig)
    return names


def write_run(out_dir, scenario, loop, result) -> list[str]:
    """Write ``timeseries.csv``, ``metrics.csv`` and ``trajectory.svg``/``.png`` of a run into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Created if missing.
    scenario : mmctl.scenario.Scenario
    loop : mmctl.closedloop.ClosedLoop
    result : mmctl.simulate.SimulationResult

    Returns
    -------
    list of str
        The names of the files written, in ``out_dir``.
    """
    from mmctl.assemble import build_path
    from mmctl.report.figures import trajectory_figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result.timeseries.to_csv(out_dir / "timeseries.csv", index=False, float_format="%.12g")
    result.metrics_frame().to_csv(out_dir / "metrics.csv", index=False, float_format="%.12g")
    fig = trajectory_figure(result.timeseries, build_path(scenario.path), title=scenario.name)
    return ["timeseries.csv", "metrics.csv", *write_figure(fig, out_dir, "trajectory")]
