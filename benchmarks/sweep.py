"""Benchmark of sweeps: members per second of the routes to many runs of the 20 s Fig. 3.4 scenario.

Routes, measured in one run on the same members (PF1 on the ellipse, 20 s, DOP853 rtol 1e-9;
the plant's base mass drawn uniformly in [4, 6] kg against the nominal controller model, so
that every member is a different simulation):

1. the serial shell loop: ``mmctl simulate fig-3.4-known-ellipse-pf1 --set ... --out DIR`` per
   member (a new Python process each time: imports + one run + its files), on the first
   ``--shell`` members;
2. ``mmctl.sweep.run_sweep`` with the local executor, 1 worker (this process);
3. the local executor with 2 worker processes;
4. the Dask executor on a LocalCluster with 2 workers (cluster start-up included).

Prints wall time, members/s and the ratio per member to the shell loop, and checks that the
three sweep routes give identical rows and that the shell loop's e_PF equals the sweep's.
The issue's target is 1000 members and >= 100x the shell loop with 2 workers: that needs the
compiled ensemble integrator (issue 10); until then the sweep falls back to single runs and
the gain is the import cost saved plus the second core.
Run: ``python benchmarks/sweep.py [--members N] [--shell K]`` (defaults N = 40, K = 4).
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
    ap.add_argument("--members", type=int, default=40, help="members of each sweep route (default 40)")
    ap.add_argument("--shell", type=int, default=4, help="members of the shell loop (default 4)")
    args = ap.parse_args()
    sweep = spec(args.members)
    members = build_members(parse_sweep(sweep))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t_shell, shell_e_pf = shell_loop(members[: args.shell], tmp)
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
    for label, t in timings.items():
        print(f"{'run_sweep ' + label:34s} {n:8d} {t:9.2f} {n / t:10.3f} {per_shell / (t / n):13.2f}")
    ref = results["local, 1 worker"]
    for label, frame in results.items():
        pd.testing.assert_frame_equal(frame, ref, check_exact=True)
    worst = max(abs(a - b) / abs(b) for a, b in zip(ref["e_pf"][: args.shell], shell_e_pf))
    print(f"rows identical across the sweep routes; shell loop vs sweep e_pf: max relative difference {worst:.1e} "
          "(metrics.csv keeps 12 digits)")
    print("target of issue 11: >= 100x the shell loop per member with 2 workers (needs the compiled ensemble integrator)")


if __name__ == "__main__":
    main()
