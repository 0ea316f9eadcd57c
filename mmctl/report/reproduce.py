"""Reproduction of the thesis's Chapters 3 and 4: Figs. 3.2-3.8, Table 3.1 and Figs. 4.2-4.8.

Chapter 4 (adaptive) runs also get the persistence-of-excitation analysis
(:mod:`mmctl.analysis.excitation`): ``pe.csv`` and ``estimates.csv`` in their folders, and the
verdicts ``pe_r, pe_c1, pe_c2`` in ``runs.csv``.

Table 3.1 is compared through ratios, never by fudging (ERRATA 10): we compute the
integral (3.42) as written; the thesis's values are uniformly about 16.7 times larger.
One common scale per controller is fitted by least squares,
:math:`s = \\sum e_{ours} e_{thesis} / \\sum e_{ours}^2`, and each row's
``ratio = e_thesis / (s\\, e_{ours})`` shows how well the rows agree after that one scale.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["THESIS_TABLE_3_1", "CHAPTER3_FIGURES", "CHAPTER4_FIGURES", "table_3_1_scenarios", "fit_common_scale", "table_3_1", "reproduce"]

#: Table 3.1 of the thesis: e_PF (3.42) per initial condition, (PF1, PF2).
THESIS_TABLE_3_1 = {
    1: (0.6825, 0.6745),
    2: (0.6822, 0.6747),
    3: (0.6221, 0.6945),
    4: (0.6228, 0.6946),
    5: (7.5958, 6.9519),
}

#: Bundled scenarios behind the Chapter 3 figures.
CHAPTER3_FIGURES = ("fig-3.2-known-circle", "fig-3.4-known-ellipse-pf1", "fig-3.7-ellipse-pf2")

#: Bundled scenarios behind the Chapter 4 figures (and variant (c) of docs/adaptive.md).
CHAPTER4_FIGURES = ("fig-4.2-unknown-circle", "fig-4.2-unknown-circle-algebraic", "fig-4.6-unknown-ellipse")

#: Table 3.1 controller labels and which thesis column they are compared with.
_TABLE_CONTROLLERS = {"pf1-thesis-3.30": 0, "pf1-exact": 0, "pf2": 1}


def table_3_1_scenarios() -> list[tuple[int, str, str]]:
    """``(ic, controller, scenario name)`` for every Table 3.1 run."""
    return [(ic, ctrl, f"table-3.1-ic{ic}-{ctrl}") for ic in THESIS_TABLE_3_1 for ctrl in _TABLE_CONTROLLERS]


def fit_common_scale(ours, thesis) -> float:
    """Least-squares scale ``s`` minimizing :math:`\\sum (s\\,e_{ours} - e_{thesis})^2`."""
    ours = np.asarray(ours, dtype=float)
    thesis = np.asarray(thesis, dtype=float)
    return float(ours @ thesis / (ours @ ours))


def table_3_1(e_pf: dict[tuple[int, str], float]) -> pd.DataFrame:
    """Table 3.1 side by side with the thesis.

    Parameters
    ----------
    e_pf : dict
        ``{(ic, controller): e_pf}`` from our runs.

    Returns
    -------
    DataFrame with columns ``ic, controller, e_pf, e_pf_thesis, scale, ratio``.
    """
    rows = []
    for ctrl, column in _TABLE_CONTROLLERS.items():
        ics = sorted(ic for ic, c in e_pf if c == ctrl)
        if not ics:
            continue
        ours = [e_pf[(ic, ctrl)] for ic in ics]
        thesis = [THESIS_TABLE_3_1[ic][column] for ic in ics]
        scale = fit_common_scale(ours, thesis)
        for ic, o, t in zip(ics, ours, thesis):
            rows.append({"ic": ic, "controller": ctrl, "e_pf": o, "e_pf_thesis": t, "scale": scale, "ratio": t / (scale * o)})
    return pd.DataFrame(rows, columns=["ic", "controller", "e_pf", "e_pf_thesis", "scale", "ratio"])


def _run_one(name: str, out_dir: str, report: bool = False, force: bool = False, command: str | None = None) -> dict:
    """One job: scenario ``name`` into its own output folder ``out_dir/name`` (own manifest)."""
    if report:
        # a figure: the full design-review report (mmctl report) in its folder
        from mmctl.report.reproduction_index import figure_report

        return figure_report(name, out_dir, force=force, command=command)
    from mmctl.outdir import OutputFolder
    from mmctl.report.runfiles import write_run
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    scenario = load_scenario(name)
    with OutputFolder(Path(out_dir) / name, force=force, command=command or f"mmctl reproduce ({name})") as folder:
        run = run_scenario(scenario)
        result = run.result
        write_run(folder, run)
        extra = {}
        if run.loop.adaptive:
            # Chapter 4: persistence of excitation of the estimator's regressor
            from mmctl.analysis.excitation import excitation_tables

            pe, estimates = excitation_tables(run.loop, result.timeseries)
            folder.write_csv("pe.csv", pe.frame, float_format="%.12g")
            folder.write_csv("estimates.csv", estimates, float_format="%.12g")
            extra = {f"pe_{p}": v.excited for p, v in pe.verdicts.items()}
    return {"name": name, **result.metrics, "wall_time": result.wall_time, **extra}


def reproduce(out_dir, *, jobs: int = 2, echo=None, names=None, reports: bool = True, force: bool = False,
              command: str | None = None, progress=None) -> str:
    """Run the thesis scenarios and write their files, ``table_3_1.csv`` and ``index.html`` under ``out_dir``.

    Each figure scenario (:data:`CHAPTER3_FIGURES`, :data:`CHAPTER4_FIGURES`) gets a
    design-review report (``out_dir/<name>/index.html``, see :mod:`mmctl.report`); the Table 3.1
    runs get their timeseries, metrics and trajectory; ``out_dir/index.html`` links the
    reports, shows Table 3.1 beside the thesis's values and lists where we differ
    (:mod:`mmctl.report.reproduction_index`).

    Every folder is an :class:`mmctl.outdir.OutputFolder`: each ``out_dir/<name>/`` has its
    own ``manifest.json`` (written by the worker), and ``out_dir/manifest.json`` lists the
    top files and each sub-manifest (by hash), so ``mmctl verify out_dir`` checks everything.
    The workers die with the parent (:func:`mmctl.workers.worker_pool`).

    Parameters
    ----------
    out_dir : path-like
    jobs : int
        Worker processes (the runs are independent), >= 1.
    echo : callable, optional
        Called with a result line per finished run, in the order the runs complete.
    names : sequence of str, optional
        Restrict to these scenarios (default: all figures and Table 3.1 runs).
    reports : bool
        Write a report per figure and the index (default); ``False``: only the runs' files.
    force : bool
        Write into a non-empty folder that holds no mmctl manifest (``--force``).
    command : str, optional
        The command line recorded in the manifests.
    progress : callable, optional
        Called as ``progress(done, total, name)`` after each run completes (a progress bar).

    Returns
    -------
    str
        A short summary saying where everything was written.
    """
    from mmctl.errors import MmctlInputError
    from mmctl.outdir import OutputFolder
    from mmctl.workers import worker_pool

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise MmctlInputError("--jobs", f"must be an integer >= 1, got {jobs!r}")
    table_runs = table_3_1_scenarios()
    all_names = list(CHAPTER3_FIGURES) + [n for _, _, n in table_runs] + list(CHAPTER4_FIGURES)
    names = list(names) if names is not None else all_names
    figure_names = [n for n in list(CHAPTER3_FIGURES) + list(CHAPTER4_FIGURES) if n in names] if reports else []
    # the long Chapter 4 reports first, so that the pool's workers finish together
    order = [n for n in CHAPTER4_FIGURES if n in figure_names] + [n for n in names if n not in CHAPTER4_FIGURES or n not in figure_names]
    flags = [n in figure_names for n in order]
    results = {}
    with OutputFolder(out_dir, force=force, command=command or "mmctl reproduce") as folder:
        out_dir = folder.root
        command = folder.command

        def done(res):
            results[res["name"]] = res
            folder.add_subfolder(res["name"])
            if echo:
                echo(f"  {res['name']:36s} {res['status']:9s} e_pf = {res['e_pf']:.6g}  ({res['wall_time']:.1f} s)"
                     + (f"  report: {res['verdict']}" if "verdict" in res else ""))
            if progress:
                progress(len(results), len(order), res["name"])

        for name in order:
            folder.expect_subfolder(name)
        if jobs > 1 and len(names) > 1:
            from concurrent.futures import as_completed

            with worker_pool(jobs) as pool:
                # each result as it completes (the long Chapter 4 reports are submitted first)
                futures = [pool.submit(_run_one, name, str(out_dir), flag, force, command) for name, flag in zip(order, flags)]
                for future in as_completed(futures):
                    done(future.result())
        else:
            for name, flag in zip(order, flags):
                done(_run_one(name, str(out_dir), flag, force, command))
        runs = pd.DataFrame([results[n] for n in names])
        folder.write_csv("runs.csv", runs, float_format="%.12g")
        e_pf = {(ic, ctrl): results[n]["e_pf"] for ic, ctrl, n in table_runs if n in results}
        table = table_3_1(e_pf)
        folder.write_csv("table_3_1.csv", table, float_format="%.12g")
        lines = [f"wrote {out_dir}/ (one folder per scenario, runs.csv, table_3_1.csv)"]
        if reports:
            from mmctl.report.reproduction_index import write_index

            index = write_index(folder, runs=runs, table=table, figure_names=figure_names,
                                table_names=[n for _, _, n in table_runs if n in results])
            failing = [n for n in figure_names if results[n].get("verdict") == "fail"]
            lines[0] = f"wrote {index.absolute()} (a report per figure: {len(figure_names)}; runs.csv, table_3_1.csv)"
            if failing:
                lines.append(f"figure reports with a failed requirement: {', '.join(failing)}")
    if len(table):
        for ctrl, grp in table.groupby("controller", sort=False):
            lines.append(
                f"Table 3.1 {ctrl:16s} common scale {grp['scale'].iloc[0]:.4g}; ratios after scale "
                f"{grp['ratio'].min():.4f} .. {grp['ratio'].max():.4f}"
            )
    return "\n".join(lines)
