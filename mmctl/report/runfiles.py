"""The files of one simulation run: ``timeseries.csv``, ``metrics.csv``, ``trajectory.svg``."""

from __future__ import annotations

from pathlib import Path

__all__ = ["write_run"]


def write_run(out_dir, run) -> None:
    """Write ``timeseries.csv``, ``metrics.csv`` and ``trajectory.svg`` of a run into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Created if missing.
    run : mmctl.run.Run
    """
    from mmctl.report.figures import trajectory_svg

    result = run.result

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result.timeseries.to_csv(out_dir / "timeseries.csv", index=False, float_format="%.12g")
    result.metrics_frame().to_csv(out_dir / "metrics.csv", index=False, float_format="%.12g")
    svg = trajectory_svg(result.timeseries, run.loop.curve, title=run.name)
    (out_dir / "trajectory.svg").write_text(svg, encoding="utf-8")
