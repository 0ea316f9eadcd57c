"""Orbit / Floquet figures of the bundled ``orbit-*`` scenarios, and the internal exponent vs geometry.

Prints, for every bundled orbit scenario: the verdict, the period, the internal exponent
from the full closed-loop Floquet analysis, from the zero dynamics' return map and (circles)
from the towed-base formula, the designed-pole error, the self-check residuals (trivial
multiplier, Liouville) and the wall time; then the internal exponent against the total arm
length L = l1 + l2 for the circle r = 1.9 and the ellipse a = 2, b = 1 (zero dynamics only:
one lap of a 1-D map per L, cheap).

Run: ``python benchmarks/floquet.py [--sweep-only | --orbits-only]``.
"""

import sys
import time

import numpy as np

from mmctl.analysis.orbits import analyze_orbit
from mmctl.analysis.zerodynamics import internal_exponent_sweep
from mmctl.assemble import build_closed_loop
from mmctl.run import run_scenario
from mmctl.scenario import bundled_scenarios, load_scenario


def orbits():
    print(f"{'scenario':30s} {'status':9s} {'T [s]':>12s} {'internal (Floquet)':>19s} {'(zero-dyn map)':>15s} "
          f"{'(closed form)':>14s} {'designed err':>12s} {'trivial Re':>11s} {'|Mf-f|/|f|':>11s} {'Liouville':>10s} {'time':>6s}")
    for name in [n for n in bundled_scenarios() if n.startswith("orbit-")]:
        start = time.perf_counter()
        run = run_scenario(load_scenario(name))
        res = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, name=name)
        wall = time.perf_counter() - start
        if not res.has_orbit:
            rel = res.internal_map.relative_rotation if res.internal_map is not None else float("nan")
            print(f"{name:30s} {res.status:9s} {'-':>12s} {'no orbit: heading rotates':>34s} {rel:+.6f} turns/lap"
                  f"{'':44s} {wall:6.1f}")
            continue
        c = res.checks
        internal = res.modes[res.modes["attribution"].str.startswith("internal")]["exponent_real"]
        print(f"{name:30s} {res.status:9s} {res.period:12.9f} {internal.iloc[0]:+19.9f} {c.get('internal_map_exponent', np.nan):+15.9f} "
              f"{c.get('closed_form_exponent', np.nan):+14.9f} {c.get('designed_max_error', np.nan):12.2e} "
              f"{c['trivial_exponent_real']:+11.1e} {c['trivial_residual']:11.1e} {c['liouville_residual']:+10.1e} {wall:6.1f}")


def sweep():
    lengths = [0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 1.9, 2.0, 2.2]
    for name in ("orbit-circle-l0.5", "orbit-ellipse-l0.5"):
        start = time.perf_counter()
        df = internal_exponent_sweep(build_closed_loop(load_scenario(name)), lengths)
        print(f"\n{name.split('-')[1]}: internal exponent vs L = l1 + l2 ({time.perf_counter() - start:.1f} s)")
        print(df[["L", "classification", "stable_exponent", "unstable_exponent", "relative_rotation", "hitch_stable",
                  "closed_form_stable"]].to_string(index=False, float_format=lambda v: f"{v:+.6f}"))


if __name__ == "__main__":
    if "--sweep-only" not in sys.argv:
        orbits()
    if "--orbits-only" not in sys.argv:
        sweep()
