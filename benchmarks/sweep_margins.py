"""Cost of the sweep's ``margins`` analysis per member, against the member's plain run in the same process.

For each total arm length L (``orbit-circle-l0.5``, r = 1.9, l1 = l2 = L / 2; default L = 1 and
2.2 > r, where the orbit is lost), the wall time of: the member's 20 s run
(``mmctl.run.run_scenario``, the baseline), its orbit analysis (the run as transient), the
all-channel gain margin and the physical-input delay margin exactly as
:func:`mmctl.sweep.evaluate.margins_columns` calls them, and the whole adapter
(``member_orbit`` + ``margins_columns``); the ratio of the adapter to the run.  Then the
two-member sweep (``analyses = ["orbit", "margins"]``, 1 worker) and its margins columns.

The machine is shared (2 cores): ratios are more trustworthy than absolute times.
Run: ``python benchmarks/sweep_margins.py [--L 1.0 2.2]`` (numba's cache warm: ``python -m mmctl.engine``).
"""

import argparse
import tempfile
import time


def main():
    from mmctl.analysis.margins import DelayOptions, MarginOptions, delay_margins, gain_margins
    from mmctl.assemble import initial_state, sim_options
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario
    from mmctl.sweep import run_sweep
    from mmctl.sweep.evaluate import MARGIN_COLUMNS, margins_columns, member_orbit

    ap = argparse.ArgumentParser()
    ap.add_argument("--L", type=float, nargs="+", default=[1.0, 2.2])
    args = ap.parse_args()
    for L in args.L:
        s = load_scenario("orbit-circle-l0.5", [f"robot.l1={L / 2}", f"robot.l2={L / 2}"])
        t0 = time.perf_counter()
        run = run_scenario(s)
        t_run = time.perf_counter() - t0
        x0, sim = initial_state(s, run.loop), sim_options(s)
        t0 = time.perf_counter()
        orbit = member_orbit(s, run.loop, run.result)
        t_orbit = time.perf_counter() - t0
        line = f"L = {L:g}: run {t_run:.2f} s, orbit analysis {t_orbit:.2f} s ({orbit[0].status if orbit[0] else orbit[1]})"
        if orbit[0] is not None and orbit[0].has_orbit:
            t0 = time.perf_counter()
            gain_margins(run.loop, x0, sim_options=sim, options=MarginOptions(channels=("all",)), start=orbit[0])
            t_gain = time.perf_counter() - t0
            t0 = time.perf_counter()
            delay_margins(run.loop, x0, point="input", sim_options=sim, options=DelayOptions(orders=(2, 4)), start=orbit[0])
            t_delay = time.perf_counter() - t0
            line += f", gain margin {t_gain:.2f} s, delay margin {t_delay:.2f} s"
        t0 = time.perf_counter()
        margins_columns(s, run.loop, run.result)
        t_adapter = time.perf_counter() - t0
        print(f"{line}; adapter (orbit + margins) {t_adapter:.2f} s = {t_adapter / t_run:.3g}x the run", flush=True)
    spec = {"name": "margins", "base": "orbit-circle-l0.5", "chunk_size": 1, "analyses": ["orbit", "margins"],
            "axis": [{"name": "L", "fields": ["robot.l1", "robot.l2"], "scale": [0.5, 0.5], "values": list(args.L)}]}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        frame = run_sweep(spec, out=d, workers=1, progress=False, charts=False)
    print(f"sweep of {len(frame)} members (1 worker): {time.perf_counter() - t0:.2f} s")
    print(frame[["L", *MARGIN_COLUMNS]].to_string(float_format=lambda v: f"{v:.10g}"))


if __name__ == "__main__":
    main()
