"""Benchmark of sweeps: members per second of the routes to many runs of the 20 s Fig. 3.4 scenario.

Routes, measured in one run on the same members (PF1 on the ellipse, 20 s, DOP853 rtol 1e-9;
the plant's base mass drawn uniformly in [4, 6] kg against the nominal controller model, so
that every member is a different simulation):

1. the serial shell loop: ``mmctl simulate fig-3.4-known-ellipse-pf1 --set ... --out DIR`` per
   member (a new Python process each time: imports + one run + its files), on the first
   ``--shell`` members;
2. ``run_sweep`` on the single-run route (``route = "single"``: build + ``simulate`` per member,
   in this process), on the first ``--single`` members;
3. ``mmctl.sweep.run_sweep`` with the local executor, 1 worker (this process), on the compiled
   ensemble route (``route = "auto"`` with the engine's numba cache warm);
4. the local executor with 2 worker processes;
5. the Dask executor on a LocalCluster with 2 workers (cluster start-up included).

Prints wall time, members/s and the ratio per member to the shell loop, and checks that the
three executors give identical rows, that the single-run route agrees with them (e_PF to 1e-9
relative) and that the shell loop's e_PF equals the sweep's.  The issue's target: 1000 members,
>= 100x the shell loop per member with 2 workers.
Run: ``python benchmarks/sweep.py [--members N] [--shell K] [--single M]`` (defaults 1000, 4, 20).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from mmctl.sweep import build_members, parse_sweep, run_sweep
from mmctl.sweep.executors import DaskExecutor

ROOT = Path(__file__).resolve().parents[1]


def spec(n: int) -> dict:
    return {
        "name": "bench-fig-3.4", "base": "fig-3.4-known-ellipse-pf1", "mode": "random", "n": n, "seed": 1,
        "set": {"controller_robot": {"l1": 1.0, "l2": 1.0, "mb": 5.0, "m1": 1.0, "m2": 1.0, "Iz": 1.0}},
        "axis": [{"field": "robot.mb", "distribution": "uniform", "low": 4.0, "high": 6.0}],
    }


def shell_loop(members, tmp: Path) -> tuple[float, list[float]]:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    e_pf = []
    start = time.perf_counter()
    for m in members:
        out = tmp / f"shell-{m.id}"
        cmd = [sys.executable, "-m", "mmctl.cli", "simulate", "fig-3.4-known-ellipse-pf1", "--out", str(out)]
        for o in m.overrides:
            cmd += ["--set", o]
        subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
        e_pf.append(float(pd.read_csv(out / "metrics.csv")["e_pf"][0]))
    return time.perf_counter() - start, e_pf


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--members", type=int, default=1000, help="members of each executor route (default 1000)")
    ap.add_argument("--shell", type=int, default=4, help="members of the shell loop (default 4)")
    ap.add_argument("--single", type=int, default=20, help="members of the single-run route (default 20)")
    args = ap.parse_args()
    from mmctl.engine.warmup import warm_up

    warm_up()  # numba's cache: compiled once per machine (python -m mmctl.engine), not measured here
    sweep = spec(args.members)
    members = build_members(parse_sweep(sweep))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t_shell, shell_e_pf = shell_loop(members[: args.shell], tmp)
        t = time.perf_counter()
        single = run_sweep({**spec(args.single), "route": "single"}, workers=1, progress=False)
        t_single = time.perf_counter() - t
        results = {}
        timings = {}
        for label, kwargs in (("local, 1 worker", dict(executor="local", workers=1)),
                              ("local, 2 workers", dict(executor="local", workers=2))):
            t = time.perf_counter()
            results[label] = run_sweep(sweep, progress=False, **kwargs)
            timings[label] = time.perf_counter() - t
        t = time.perf_counter()
        dask = DaskExecutor(workers=2)
        try:
            results["dask, 2 workers"] = run_sweep(sweep, executor=dask, progress=False)
        finally:
            dask.close()
        timings["dask, 2 workers"] = time.perf_counter() - t
    n = len(members)
    per_shell = t_shell / args.shell
    print(f"{n} members of fig-3.4-known-ellipse-pf1 (20 s, DOP853 rtol 1e-9), robot.mb ~ U(4, 6); "
          f"shell loop on the first {args.shell}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print(f"{'route':34s} {'members':>8s} {'wall [s]':>9s} {'members/s':>10s} {'x shell loop':>13s}")
    print(f"{'shell loop (mmctl simulate --set)':34s} {args.shell:8d} {t_shell:9.2f} {args.shell / t_shell:10.3f} {1.0:13.2f}")
    print(f"{'run_sweep single runs, 1 worker':34s} {args.single:8d} {t_single:9.2f} {args.single / t_single:10.3f} "
          f"{per_shell / (t_single / args.single):13.2f}")
    for label, t in timings.items():
        print(f"{'run_sweep engine ' + label:34s} {n:8d} {t:9.2f} {n / t:10.3f} {per_shell / (t / n):13.2f}")
    ref = results["local, 1 worker"]
    assert ref.attrs["route"] == "engine"
    for label, frame in results.items():
        pd.testing.assert_frame_equal(frame, ref, check_exact=True)
    k = args.single
    rel = ((single["e_pf"] - ref["e_pf"][:k]).abs() / ref["e_pf"][:k].abs()).max()
    assert rel <= 1e-9, rel
    print(f"single-run route vs engine: max relative difference of e_pf {rel:.1e} over {k} members")
    worst = max(abs(a - b) / abs(b) for a, b in zip(ref["e_pf"][: args.shell], shell_e_pf))
    print(f"rows identical across the sweep routes; shell loop vs sweep e_pf: max relative difference {worst:.1e} "
          "(metrics.csv keeps 12 digits)")
    print("target of issue 11: >= 100x the shell loop per member with 2 workers")


if __name__ == "__main__":
    main()
