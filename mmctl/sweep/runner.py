"""``run_sweep``: members -> chunks -> executor -> stored chunks -> tables and charts."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import pandas as pd

from mmctl.errors import MmctlInputError
from mmctl.sweep.evaluate import ChunkJob, evaluate_chunk, resolve_route
from mmctl.sweep.members import build_members
from mmctl.sweep.spec import SweepSpec, load_sweep

__all__ = ["run_sweep", "chunk_size", "plan_chunks", "summary_text", "MIN_CHUNK_SECONDS"]

#: Least work per chunk [s]: Dask's guidance is that a task costs ~1 ms of overhead, so tasks
#: should take >= 0.1 s; a chunk is also the unit that a resume keeps.
MIN_CHUNK_SECONDS = 0.1


def estimated_member_seconds(spec: SweepSpec, scenario, route: str = "single") -> float:
    """Rough wall time of one member [s] (only the chunk size depends on it).

    Measured on the 2-core CI machine, unloaded: a 20 s PF1 run takes 0.2-1.3 s on the single-run
    route (about 0.05 s per simulated second, plus ~0.02 s to build) and ~0.045 s in the compiled
    ensemble (0.0017 s per simulated second, plus ~0.01 s to load and build); the orbit analysis adds 1-4 s,
    the margins analysis ~21 s (orbit-circle-l0.5, benchmarks/sweep_margins.py: gain margin 12.5 s, delay margin 9.3 s).
    """
    if route == "engine":
        seconds = 0.01 + 0.0017 * scenario.sim.t_final
    else:
        seconds = 0.02 + 0.05 * scenario.sim.t_final
    if "orbit" in spec.analyses or "margins" in spec.analyses:
        seconds += 2.0
    if "margins" in spec.analyses:
        seconds += 21.0
    return seconds


def chunk_size(spec: SweepSpec, scenario, route: str = "single") -> int:
    """Members per chunk: ``spec.chunk_size``, or enough for :data:`MIN_CHUNK_SECONDS` of work."""
    if spec.chunk_size is not None:
        return spec.chunk_size
    return max(1, math.ceil(MIN_CHUNK_SECONDS / estimated_member_seconds(spec, scenario, route)))


def plan_chunks(spec: SweepSpec, route: str = "single"):
    """The members and the jobs (chunks of consecutive member ids) of a sweep on a resolved route
    (``"engine"`` or ``"single"``, :func:`~mmctl.sweep.evaluate.resolve_route`); independent of the executor."""
    from mmctl.simulate import METRIC_COLUMNS
    from mmctl.sweep.members import base_scenario

    members = build_members(spec)
    size = chunk_size(spec, base_scenario(spec), route)
    kept = tuple(m for m in METRIC_COLUMNS if spec.metrics is None or m in spec.metrics or m in ("status", "reason"))
    jobs = [ChunkJob(chunk=k, base=spec.base, members=tuple(members[i:i + size]), analyses=spec.analyses, metrics=kept,
                     route=route)
            for k, i in enumerate(range(0, len(members), size))]
    return members, jobs


def run_sweep(spec_or_path, *, out: str | Path | None = None, executor: str = "local", workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, progress: bool = True, charts: bool = True) -> pd.DataFrame:
    """Run a sweep or Monte Carlo study; one row per member.

    Parameters
    ----------
    spec_or_path : SweepSpec, str, Path or dict
        A sweep file, a bundled sweep's name (``mmctl/sweeps/``), a raw dict or a :class:`SweepSpec`.
    out : str or Path, optional
        Output directory: ``manifest.json``, ``chunks/``, ``members.parquet``, ``members.csv``,
        ``summary.csv``, the charts, ``index.html`` (the design-review page) and, with
        ``[requirements]``, ``verdict.csv``.  ``None``: nothing written (no resume).
    executor : {"local", "dask"} or executor object
        An object with ``map_unordered(fn, jobs)`` (:class:`~mmctl.sweep.executors.LocalExecutor`,
        :class:`~mmctl.sweep.executors.DaskExecutor`) is used as is and left open.
    workers : int, optional
        Processes (local; default: the CPUs) or LocalCluster workers (dask; default 2).
    scheduler : str, optional
        Dask scheduler address (dask only; default: a LocalCluster).
    resume : bool
        Keep the finished chunks in ``out`` (same sweep) and compute only the others.
    progress : bool
        A tqdm bar on stderr (members done, members/s, ETA, failures so far) and the route note.
    charts : bool
        Write the charts (SVG and PNG) into ``out``.

    Returns
    -------
    pandas.DataFrame
        The members table (see :mod:`mmctl.sweep.results`); ``.attrs`` holds ``summary`` (the
        summary table), ``seconds`` (wall time of this call up to the tables and charts), ``computed`` (members computed by
        this call, the rest came from a resume), ``route`` (``"engine"``: the compiled ensemble
        integrator, ``"single"``: single runs), ``passed`` (the ``[requirements]`` verdict, None
        without) and ``files``.
    """
    from tqdm import tqdm

    from mmctl.sweep.executors import make_executor
    from mmctl.sweep.results import members_frame, summary_frame, write_tables
    from mmctl.sweep.store import SweepStore

    start = time.perf_counter()
    spec = load_sweep(spec_or_path)
    if resume and out is None:
        raise MmctlInputError("--resume", "resuming needs the output directory of the interrupted sweep (--out)")
    from mmctl.sweep.members import base_scenario
    from mmctl.sweep.store import read_manifest

    route, note = resolve_route(spec.route, base_scenario(spec))
    old = read_manifest(Path(out)) if resume else None
    if old is not None and old.get("fingerprint") == spec.fingerprint() and old.get("route") in ("engine", "single") \
            and old["route"] != route:
        route, note = old["route"], f"{old['route']} route of the interrupted sweep (resumed as it was computed)"
    members, jobs = plan_chunks(spec, route)
    owned = isinstance(executor, str)
    if owned:
        ex = make_executor(executor, workers=workers, scheduler=scheduler) if executor != "dask" else None  # validate early
    else:
        ex = executor  # an executor object (e.g. one Dask cluster for several sweeps): not closed here
    store = None
    done: dict[int, list[dict]] = {}
    if out is not None:
        store = SweepStore(Path(out), fingerprint=spec.fingerprint(), chunks=[[m.id for m in j.members] for j in jobs], resume=resume,
                            route=route)
        if resume:
            done = store.finished()
    todo = [j for j in jobs if j.chunk not in done]
    if progress and todo:
        print(f"mmctl sweep: {spec.name}: {len(members)} members in {len(jobs)} chunks; {note}", file=sys.stderr)
    failures = sum(r["status"] != "completed" for rows in done.values() for r in rows)
    tqdm.monitor_interval = 0  # no monitor thread (the local executor forks)
    bar = tqdm(total=len(members), initial=sum(len(r) for r in done.values()), unit="member", file=sys.stderr,
               disable=not progress, dynamic_ncols=True, desc=spec.name)
    bar.set_postfix(failures=failures)
    computed = 0
    try:
        if todo:
            if ex is None:
                ex = make_executor(executor, workers=workers, scheduler=scheduler)
            try:
                for result in ex.map_unordered(evaluate_chunk, todo):
                    rows = result["rows"]
                    if store is not None:
                        store.save(result["chunk"], rows)
                    done[result["chunk"]] = rows
                    computed += len(rows)
                    failures += sum(r["status"] != "completed" for r in rows)
                    bar.update(len(rows))
                    bar.set_postfix(failures=failures)
            finally:
                if owned:
                    ex.close()
    finally:
        bar.close()
    seconds = time.perf_counter() - start
    frame = members_frame([r for k in sorted(done) for r in done[k]], spec)
    if spec.requirements is not None:
        from mmctl.sweep.review import member_checks

        frame["meets_requirements"] = member_checks(frame, spec.requirements).all(axis=1).to_numpy(dtype=bool)
    summary = summary_frame(frame, spec)
    files: list[str] = []
    passed = None
    frame.attrs.update(summary=summary, seconds=seconds, computed=computed, route=route)
    if out is not None:
        files += write_tables(Path(out), frame, summary)
        chart_files = []
        if charts:
            from mmctl.sweep.charts import write_charts

            chart_files = write_charts(Path(out), frame, spec)
        from mmctl.sweep.review import write_review

        _, passed = write_review(Path(out), frame, spec, chart_files, route=route)
        files += chart_files + (["verdict.csv"] if spec.requirements is not None else []) + ["index.html"]
    elif spec.requirements is not None:
        from mmctl.sweep.review import verdict_frame

        passed = bool(verdict_frame(frame, spec.requirements)["passed"].iloc[-1])
    frame.attrs.update(files=files, passed=passed)
    return frame


def summary_text(frame: pd.DataFrame) -> str:
    """The final summary printed by ``mmctl sweep``."""
    seconds, computed = frame.attrs.get("seconds", float("nan")), frame.attrs.get("computed", len(frame))
    status = frame["status"].value_counts()
    failed = frame[frame["status"] != "completed"]
    lines = [f"members    {len(frame)}: " + ", ".join(f"{int(v)} {k}" for k, v in status.items())]
    if len(failed):
        codes = failed["stop_code"].value_counts()
        lines.append("failures   " + ", ".join(f"{k} {int(v)}" for k, v in codes.items()))
    rate = computed / seconds if seconds > 0 else float("nan")
    lines.append(f"computed   {computed} members in {seconds:.1f} s ({rate:.3g} members/s)"
                 + (f"; {len(frame) - computed} from the resumed chunks" if computed < len(frame) else ""))
    summary = frame.attrs.get("summary")
    if summary is not None:
        for metric in ("e_pf", "final_dist", "c_hat_error", "orbit_max_transverse_real"):
            row = summary[summary["metric"] == metric]
            if len(row) and row["count"].iloc[0] > 0:
                r = row.iloc[0]
                lines.append(f"{metric:<10s} mean {r['mean']:.4g}   q05 {r['q05']:.4g}   median {r['q50']:.4g}   "
                             f"q95 {r['q95']:.4g}   max {r['max']:.4g}   ({int(r['count'])} members)")
        if "orbit_stable" in frame.columns:
            lines.append(f"orbit      {int(frame['orbit_stable'].sum())} of {len(frame)} members orbitally asymptotically stable")
        if "margin_status" in frame.columns:
            ok = frame["margin_status"] == "ok"
            verified = ok & frame["margin_gain_verified"] & frame["margin_delay_verified"]
            lines.append(f"margins    {int(ok.sum())} of {len(frame)} members with margins ({int(verified.sum())} verified), "
                         f"{int((~ok).sum())} without (margin_status)")
    if frame.attrs.get("passed") is not None:
        meets = int(frame["meets_requirements"].sum())
        lines.append(f"verdict    {'PASS' if frame.attrs['passed'] else 'FAIL'}: {meets} of {len(frame)} members "
                     f"({meets / len(frame):.1%}) meet every requirement")
    return "\n".join(lines)
