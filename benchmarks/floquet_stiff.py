"""Wall time of the Floquet monodromy routes on stiff loops: Magnus product vs implicit (Radau IIA).

Two loops, both timed in the same run (monodromy factors + periodic Schur, without the doubling gate):

* the Padé-8 input-delay loop of ``orbit-circle-l0.5`` at d = 0.05 s (the loop the delay margin
  builds: :class:`mmctl.actuation.ActuatedLoop` with :class:`mmctl.actuation.PadeDelay`, point ``input``),
  its orbit shot from the undelayed one as :func:`mmctl.analysis.margins.delay_margins` does;
* the rate-limited orbit ``orbit-circle-l0.5-rate-limit`` (K = 200 1/s).

Magnus runs with the step rule of ``magnus_steps=None`` and the cap lifted (``max_magnus_steps``
large enough), so both routes run on both loops; the exponents of the two routes are compared.

Run: ``python benchmarks/floquet_stiff.py [--skip-rate-limit]``.
"""

import sys
import time

import numpy as np

from mmctl.actuation import ActuatedLoop, PadeDelay
from mmctl.analysis.floquet import FloquetOptions, _match_spread, _reported, floquet_analysis
from mmctl.analysis.orbits import OrbitSpace, analyze_orbit, shoot_periodic_orbit
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario


def compare(label, field, T, x0, orbit):
    rows = {}
    for method in ("magnus", "implicit"):
        opts = FloquetOptions(method=method, max_magnus_steps=10_000_000, check_doubling=False)
        start = time.perf_counter()
        fl = floquet_analysis(field, T, x0, orbit=orbit, options=opts)
        rows[method] = (time.perf_counter() - start, fl)
    (tm, fm), (ti, fi) = rows["magnus"], rows["implicit"]
    spread = _match_spread(_reported(fm.exponents, fm.blocks), _reported(fi.exponents, fi.blocks), T) \
        if fm.blocks == fi.blocks else _match_spread(fm.exponents, fi.exponents, T)
    print(f"{label}: n = {fm.n}, max||A|| = {fm.factors.max_jacobian_norm:.3g} 1/s")
    print(f"  magnus   {tm:8.2f} s  {fm.factors.magnus_steps:>9,} steps, {fm.factors.subintervals:>6} factors, "
          f"Liouville rel {abs(fm.liouville_residual) / max(1, abs(fm.mean_trace)):.1e}, leading {fm.max_transverse_real:+.9f}")
    print(f"  implicit {ti:8.2f} s  {fi.factors.implicit_steps:>9,} steps, {fi.factors.subintervals:>6} factors, "
          f"Liouville rel {abs(fi.liouville_residual) / max(1, abs(fi.mean_trace)):.1e}, leading {fi.max_transverse_real:+.9f}")
    print(f"  ratio magnus / implicit {tm / ti:.2f}; largest difference of a reported exponent {spread:.2e} 1/s", flush=True)


def delay_loop(d=0.05, order=8):
    run = run_scenario(load_scenario("orbit-circle-l0.5"))
    start = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, name=run.name)
    aloop = ActuatedLoop(run.loop, PadeDelay(d, order), "input")
    template = aloop.augment(start.space.full(start.x0))
    space = OrbitSpace.from_loop(aloop, template)
    shift_plain = start.space.lap_shift(np.asarray(start.shooting.orbit(start.period)) - start.x0)
    shift = np.concatenate([shift_plain, np.zeros(aloop.n_actuator_states)])
    sh = shoot_periodic_orbit(space.field, space.reduce(template), start.period, space.section_function(0.0), shift=shift,
                              tol=1e-9, rtol=1e-12, atol=1e-12, magnus_steps=512)
    assert sh.converged, sh.message
    return space.field, sh.period, sh.x0, sh.orbit


def rate_limited_loop():
    run = run_scenario(load_scenario("orbit-circle-l0.5-rate-limit", ["sim.t_final=4"]))
    res = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, name=run.name)
    assert res.has_orbit, res.verdict
    return res.space.field, res.period, res.x0, res.shooting.orbit


if __name__ == "__main__":
    compare("Padé-8 input delay d = 0.05 s on orbit-circle-l0.5", *delay_loop())
    if "--skip-rate-limit" not in sys.argv:
        compare("orbit-circle-l0.5-rate-limit", *rate_limited_loop())
