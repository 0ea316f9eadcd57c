"""Wall time of the vector field of an ActuatedLoop: numpy (``ActuatedLoop._rhs``) vs compiled
(:class:`mmctl.engine.field.ActuatedField`, what :func:`mmctl.engine.field.fast_field` returns).

Three loops, both routes timed in the same run:

* ``orbit-circle-l0.5`` with a Padé-2 input delay, d = 0.03 s (point ``input``);
* the same with a Padé-8 delay;
* ``orbit-circle-l0.5-rate-limit`` (its :class:`mmctl.ratelimit.RateLimiter`, K = 200 1/s).

For each: the time of one single-state call (mean over repeated calls at the orbit's start), of a
256-state batch per state, and of one period's DOP853 integration (``integrate_orbit``, rtol =
atol = 1e-10, the plain orbit's period from its start on the plain orbit, the actuator at rest),
with the number of evaluations, the ratios numpy / compiled, and the largest difference of the
two end states.

With ``--shooting``: one point of the delay margin's family at d = 0.03 s, Padé order 8
(``mmctl.analysis.margins._DelayFamily.evaluate``: the shooting solve and the monodromy factors,
the default ``DelayOptions``), with ``MMCTL_ENGINE=numpy`` and ``compiled`` (the leading
transverse exponents of the two compared).

Run: ``python benchmarks/actuated_field.py [--shooting]`` (numba's cache warm: ``python -m mmctl.engine``).
"""

import math
import os
import sys
import time

import numpy as np

from mmctl.actuation import ActuatedLoop, PadeDelay
from mmctl.analysis.floquet import integrate_orbit
from mmctl.analysis.orbits import analyze_orbit
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.engine.field import ActuatedField, fast_field
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario

RTOL = ATOL = 1e-10


def _per_call(f, x, seconds=1.0):
    f(0.0, x)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(20):
            f(0.0, x)
        n += 20
    return (time.perf_counter() - start) / n


def bench(label, loop, x0, T):
    numpy_f = fast_field(loop, engine="numpy")
    fast = fast_field(loop, engine="compiled")
    assert isinstance(fast, ActuatedField)
    print(f"{label}: n = {loop.n_states}, T = {T:.9f} s", flush=True)
    one_np, one_c = _per_call(numpy_f, x0), _per_call(fast, x0)
    print(f"  one state:   numpy {one_np * 1e6:9.1f} us   compiled {one_c * 1e6:7.2f} us   ratio {one_np / one_c:7.1f}")
    X = x0 + 1e-3 * np.random.default_rng(0).standard_normal((256, x0.size))
    start = time.perf_counter()
    loop.vector_field(0.0, X)
    b_np = (time.perf_counter() - start) / 256
    fast(0.0, X)
    start = time.perf_counter()
    for _ in range(10):
        fast(0.0, X)
    b_c = (time.perf_counter() - start) / 2560
    print(f"  batch (256): numpy {b_np * 1e6:9.2f} us/state compiled {b_c * 1e6:7.3f} us/state ratio {b_np / b_c:7.1f}")
    out = {}
    for name, f in (("compiled", fast), ("numpy", numpy_f)):
        start = time.perf_counter()
        sol, nfev = integrate_orbit(f, T, x0, rtol=RTOL, atol=ATOL)
        out[name] = (time.perf_counter() - start, nfev, sol(T))
    (t_c, n_c, x_c), (t_n, n_n, x_n) = out["compiled"], out["numpy"]
    print(f"  one period:  numpy {t_n:8.2f} s ({n_n:,} evals)   compiled {t_c:6.3f} s ({n_c:,} evals)   ratio {t_n / t_c:6.1f}")
    print(f"               end states differ by {np.max(np.abs(x_c - x_n)):.2e} (max |x| {np.max(np.abs(x_n)):.3g})", flush=True)


def main():
    run = run_scenario(load_scenario("orbit-circle-l0.5"))
    start = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, name=run.name)
    x_plain = start.space.full(start.x0)
    for order in (2, 8):
        loop = ActuatedLoop(run.loop, PadeDelay(0.03, order), "input")
        bench(f"orbit-circle-l0.5, Padé-{order} input delay d = 0.03 s", loop, loop.augment(x_plain), start.period)
    sc = load_scenario("orbit-circle-l0.5-rate-limit")
    loop = build_closed_loop(sc)
    bench("orbit-circle-l0.5-rate-limit (RateLimiter, K = 200 1/s)", loop, initial_state(sc, loop), 2 * math.pi)
    if "--shooting" in sys.argv:
        shooting(run.loop, start)


def shooting(loop, start, d=0.03, order=8):
    """One delay-family point (shooting + monodromy factors) under each engine."""
    from mmctl.analysis.margins import DelayOptions, _DelayFamily

    print(f"delay family point d = {d} s, Padé-{order} (shooting + monodromy factors):", flush=True)
    res = {}
    for engine in ("compiled", "numpy"):
        os.environ["MMCTL_ENGINE"] = engine
        family = _DelayFamily(loop, "input", start, DelayOptions())
        t0 = time.perf_counter()
        out = family.evaluate(d, order)
        res[engine] = (time.perf_counter() - t0, out)
        print(f"  {engine:8s} {res[engine][0]:8.2f} s  converged {out['converged']}  leading {out['leading']:+.12f}", flush=True)
    os.environ.pop("MMCTL_ENGINE")
    print(f"  ratio numpy / compiled {res['numpy'][0] / res['compiled'][0]:.1f}; leading exponents differ by "
          f"{abs(res['numpy'][1]['leading'] - res['compiled'][1]['leading']):.2e} 1/s")


if __name__ == "__main__":
    main()
