"""Wall time of the Floquet monodromy routes on stiff loops: Magnus product vs implicit (Radau IIA).

Two loops, both timed in the same run (monodromy factors + periodic Schur, without the doubling gate):

* the Padé-8 input-delay loop of ``orbit-circle-l0.5`` at d = 0.05 s (the loop the delay margin
  builds: :class:`mmctl.actuation.ActuatedLoop` with :class:`mmctl.actuation.PadeDelay`, point ``input``),
  its orbit shot from the undelayed one as :func:`mmctl.analysis.margins.delay_margins` does;
* the rate-limited orbit ``orbit-circle-l0.5-rate-limit`` (K = 200 1/s).

Magnus runs with its step rule (``magnus_steps=None``) when that needs at most 2e5 steps, and with
the fixed 512 steps of ``DelayOptions.magnus_steps`` (what the delay margin's family uses today);
the exponents are compared with the implicit route's (all, and the 6 slowest).

Then the default ``method="auto"`` twice, WITH its doubling gate (what ``mmctl orbit`` and the
margins run): as it is (the norm rule refuses Magnus, so the doubling step rule from
``doubling_start`` = 512, the implicit route only where no pair holds), and with the doubling rule
off (``max_doubling_magnus_steps=1``: the implicit route and its doubling, the baseline before the
rule) unless ``--skip-baseline``.

Run: ``python benchmarks/floquet_stiff.py [--skip-delay] [--skip-rate-limit] [--skip-baseline]``.
"""

import sys
import time

import numpy as np

from mmctl.actuation import ActuatedLoop, PadeDelay
from mmctl.analysis.floquet import FloquetOptions, StiffVariationalEquation, _match_spread, _reported, floquet_analysis
from mmctl.analysis.orbits import OrbitSpace, analyze_orbit, shoot_periodic_orbit
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario


def _line(name, wall, fl):
    fac = fl.factors
    steps = fac.implicit_steps if fac.method == "implicit" else fac.magnus_steps
    return (f"  {name:24s} {wall:8.2f} s {steps:>9,} steps {fac.subintervals:>6} factors, "
            f"Liouville rel {abs(fl.liouville_residual) / max(1, abs(fl.mean_trace)):.1e}, leading transverse "
            f"{fl.max_transverse_real:+.9f} 1/s")


def compare(label, field, T, x0, orbit, magnus_cap=200_000):
    """Both routes on one orbit; Magnus with its own step rule when that needs at most ``magnus_cap`` steps,
    else with the fixed 512 steps the delay margin's family uses (``DelayOptions.magnus_steps``)."""
    runs = []
    implicit = FloquetOptions(method="implicit", check_doubling=False)
    start = time.perf_counter()
    fi = floquet_analysis(field, T, x0, orbit=orbit, options=implicit)
    runs.append(("implicit (default)", time.perf_counter() - start, fi))
    print(label + ":", _line("implicit (default)", runs[0][1], fi).strip(), flush=True)
    for name, opts in (("magnus (step rule)", FloquetOptions(method="magnus", max_magnus_steps=magnus_cap, check_doubling=False)),
                       ("magnus (512 steps)", FloquetOptions(method="magnus", magnus_steps=512, check_doubling=False))):
        start = time.perf_counter()
        try:
            fl = floquet_analysis(field, T, x0, orbit=orbit, options=opts)
        except StiffVariationalEquation as exc:
            runs.append((name, None, exc))
            continue
        except (RuntimeError, FloatingPointError, np.linalg.LinAlgError, ValueError) as exc:
            runs.append((name, -1.0, exc))
            continue
        runs.append((name, time.perf_counter() - start, fl))
    print(f"{label}: n = {fi.n}, max||A|| = {fi.factors.max_jacobian_norm:.3g} 1/s")
    for name, wall, fl in runs:
        if wall is None:
            print(f"  {name:24s} not run: needs {fl.steps:,} steps (cap {magnus_cap:,})")
            continue
        if wall < 0:
            print(f"  {name:24s} failed: {type(fl).__name__}: {fl}")
            continue
        print(_line(name, wall, fl))
        if fl is not fi:
            spread = (_match_spread(_reported(fl.exponents, fl.blocks), _reported(fi.exponents, fi.blocks), T)
                      if fl.blocks == fi.blocks else _match_spread(fl.exponents, fi.exponents, T))
            slow = _match_spread(*(np.sort_complex(e[np.argsort(-e.real)][:6]) for e in (fl.exponents, fi.exponents)), T)
            print(f"  {'':24s} time / implicit {wall / runs[0][1]:.2f}; largest difference to the implicit exponents "
                  f"{spread:.2e} 1/s (the 6 slowest: {slow:.2e})")
    sys.stdout.flush()
    # the default route with its gates, and the baseline (doubling rule off)
    autos = [("auto (default, gated)", FloquetOptions())]
    if "--skip-baseline" not in sys.argv:
        autos.append(("auto, rule off (gated)", FloquetOptions(max_doubling_magnus_steps=1)))
    for name, opts in autos:
        start = time.perf_counter()
        try:
            fl = floquet_analysis(field, T, x0, orbit=orbit, options=opts)
        except (StiffVariationalEquation, RuntimeError, FloatingPointError, np.linalg.LinAlgError, ValueError) as exc:
            print(f"  {name:24s} failed: {type(exc).__name__}: {exc}")
            continue
        wall = time.perf_counter() - start
        fac = fl.factors
        rule = (f"rule {' -> '.join(str(k) for k in fac.doubling_steps)} steps, spreads "
                f"{', '.join(f'{x:.1e}' for x in fac.doubling_spreads)}" if fac.doubling_steps else "no doubling rule")
        spread = (_match_spread(_reported(fl.exponents, fl.blocks), _reported(fi.exponents, fi.blocks), T)
                  if fl.blocks == fi.blocks else _match_spread(fl.exponents, fi.exponents, T))
        print(_line(name, wall, fl))
        print(f"  {'':24s} route {fac.method} ({rule}); {fl.gates.line()}")
        print(f"  {'':24s} largest difference to the implicit exponents {spread:.2e} 1/s")
        sys.stdout.flush()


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
    # the scenario starts ON its orbit (T = 2 pi, periodic to 1e-9: tests/test_rate_limited_orbit.py)
    import math

    from mmctl.analysis.floquet import integrate_orbit
    from mmctl.assemble import build_closed_loop, initial_state

    sc = load_scenario("orbit-circle-l0.5-rate-limit")
    loop = build_closed_loop(sc)
    X0 = initial_state(sc, loop)
    space = OrbitSpace.from_loop(loop, X0)
    x0 = space.reduce(X0)
    orbit, _ = integrate_orbit(space.field, 2 * math.pi, x0)
    return space.field, 2 * math.pi, x0, orbit


if __name__ == "__main__":
    if "--skip-delay" not in sys.argv:
        compare("Padé-8 input delay d = 0.05 s on orbit-circle-l0.5", *delay_loop())
    if "--skip-rate-limit" not in sys.argv:
        compare("orbit-circle-l0.5-rate-limit", *rate_limited_loop())
