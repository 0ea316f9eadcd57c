"""Wall time of one period's orbit integration: SciPy's route vs the compiled DOP853 flow.

``mmctl.analysis.floquet.integrate_orbit`` on an orbit space's field (``OrbitSpace.field``, the
compiled vector field in both routes):

* SciPy's route, ``engine="numpy"``: ``scipy.integrate.solve_ivp(method="DOP853",
  dense_output=True)`` calling the compiled field one state at a time (what the Newton
  correctors of ``mmctl continue`` / ``mmctl margins`` took before);
* the compiled flow (default): :func:`mmctl.engine.flow.orbit_flow`, the same algorithm with
  its step loop compiled.

Two loops, rtol = atol = 1e-12 (the continuation's and shooting's defaults), one period from
the orbit's start: ``orbit-circle-l0.5`` (plain, 9 states) and the same loop with a Padé-8
input delay, d = 0.05 s (an ``ActuatedLoop``, 41 states, from the plain orbit with the actuator
at rest).  For each: the best of ``REPEATS`` wall times of each route, the ratio, the accepted
steps and evaluations, the largest deviation of x(T) and of the dense output at 200 interior
times (relative to max |x|), and the time of one evaluation of each dense output at 4096 times.

With ``--family``: one point of the delay margin's family (``mmctl.analysis.margins._DelayFamily.evaluate``
at d = 0.05 s, Padé order 8: the shooting and the monodromy factors, default ``DelayOptions``)
with the compiled flow and with ``integrate_orbit`` forced to SciPy's route (the leading
transverse exponents of the two compared).

The machine this was measured on is shared (2 cores, other jobs running): the figures are the
best of a few runs, ratios more trustworthy than absolute times.

Run: ``python benchmarks/orbit_flow.py [--family]`` (numba's cache warm: ``python -m mmctl.engine``).
The loops and the timing: ``benchmarks/_setup.py`` (shared with ``benchmarks/simulate.py``).
"""

import os
import sys
import time

import numpy as np

from mmctl.analysis import continuation, floquet, orbits
from mmctl.analysis.floquet import integrate_orbit

from _setup import best_of, pade_orbit_space, scenario_orbit  # benchmarks/_setup.py

REPEATS = 3


def bench(label, space, x0, T, repeats=REPEATS):
    print(f"{label}: n = {space.n}, T = {T:.9f} s, rtol = atol = 1e-12", flush=True)
    integrate_orbit(space.field, min(T, 0.01), x0)  # load the kernel from numba's cache
    t_c, (sol_c, n_c) = best_of(lambda: integrate_orbit(space.field, T, x0), repeats)
    t_s, (sol_s, n_s) = best_of(lambda: integrate_orbit(space.field, T, x0, engine="numpy"), repeats)
    scale = float(np.max(np.abs(sol_s(T))))
    tt = np.linspace(0.0, T, 202)[1:-1]
    dev_T = float(np.max(np.abs(sol_c(T) - sol_s(T)))) / scale
    dev_dense = float(np.max(np.abs(sol_c(tt) - sol_s(tt)))) / scale
    print(f"  SciPy route    {t_s:8.3f} s  ({sol_s.n_segments:,} steps, {n_s:,} evaluations)")
    print(f"  compiled flow  {t_c:8.3f} s  ({sol_c.n_steps:,} steps, {n_c:,} evaluations)   ratio {t_s / t_c:6.1f}")
    print(f"  max deviation  x(T) {dev_T:.2e}, dense output (200 times) {dev_dense:.2e}  (relative to max |x| = {scale:.3g})",
          flush=True)
    many = np.linspace(0.0, T, 4097)[:-1]  # e.g. the Magnus nodes of a 1024-step monodromy
    e_s, _ = best_of(lambda: sol_s(many), 5)
    e_c, _ = best_of(lambda: sol_c(many), 5)
    print(f"  dense output at {many.size} times: OdeSolution {e_s * 1e3:.2f} ms, DenseOrbit {e_c * 1e3:.2f} ms, ratio {e_s / e_c:.1f}",
          flush=True)


def family_point(run, start, d=0.05, order=8):
    """One delay-family point (shooting + monodromy factors), compiled flow vs SciPy's route."""
    from mmctl.analysis.margins import DelayOptions, _DelayFamily

    print(f"delay family point d = {d} s, Padé-{order} (shooting + monodromy factors, one run each):", flush=True)
    original = floquet.integrate_orbit

    def scipy_route(f, T, x0, **kw):
        return original(f, T, x0, **{**kw, "engine": "numpy"})

    res = {}
    for route in ("compiled", "scipy"):
        patched = scipy_route if route == "scipy" else original
        for mod in (floquet, orbits, continuation):
            mod.integrate_orbit = patched
        try:
            family = _DelayFamily(run.loop, "input", start, DelayOptions())
            t0 = time.perf_counter()
            out = family.evaluate(d, order)
            res[route] = (time.perf_counter() - t0, out)
        finally:
            for mod in (floquet, orbits, continuation):
                mod.integrate_orbit = original
        print(f"  {route:8s} {res[route][0]:8.2f} s  converged {out['converged']}  leading {out['leading']:+.12f}  ({out['message']})",
              flush=True)
    print(f"  ratio SciPy / compiled {res['scipy'][0] / res['compiled'][0]:.1f}; leading exponents differ by "
          f"{abs(res['scipy'][1]['leading'] - res['compiled'][1]['leading']):.2e} 1/s")


def main():
    print(f"machine: {os.cpu_count()} cores, shared with other jobs (load average {os.getloadavg()[0]:.2f}); best of {REPEATS}",
          flush=True)
    run, start = scenario_orbit("orbit-circle-l0.5")
    space, x0, T = start.space, start.x0, start.period
    bench("orbit-circle-l0.5 (plain loop)", space, x0, T)
    aspace, ax0 = pade_orbit_space(run.loop, space, x0, 0.05, 8)
    bench("orbit-circle-l0.5 with a Padé-8 input delay d = 0.05 s", aspace, ax0, T)
    if "--family" in sys.argv:
        family_point(run, start)


if __name__ == "__main__":
    main()
