"""Wall time of the CLI's shell commands against the import they used to pay for.

Prints the median of N runs (fresh interpreter each) of: ``python -c pass`` (the floor),
``mmctl --version``, ``mmctl --help``, ``mmctl scenarios``, and, as the baseline measured in
the same run, ``python -c "import mmctl.synthesis"`` (what building the parser imported
before the subcommand modules imported the library lazily: python-control, scipy, cvxpy).

Run: ``python benchmarks/cli_startup.py [N]`` (default N = 5), from the repository root.
"""

import statistics
import subprocess
import sys
import time


def wall(argv, n):
    times = []
    for _ in range(n):
        start = time.perf_counter()
        subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    py = sys.executable
    floor = wall([py, "-c", "pass"], n)
    baseline = wall([py, "-c", "import mmctl.synthesis"], n)
    print(f"{'command':40s} {'median [s]':>10s} {'vs baseline':>12s}")
    print(f"{'python -c pass (floor)':40s} {floor:10.3f}")
    print(f"{'import mmctl.synthesis (old parser cost)':40s} {baseline:10.3f} {1.0:12.2f}")
    for args in (["--version"], ["--help"], ["scenarios"]):
        t = wall([py, "-m", "mmctl.cli", *args], n)
        print(f"{'mmctl ' + ' '.join(args):40s} {t:10.3f} {t / baseline:12.2f}")


if __name__ == "__main__":
    main()
