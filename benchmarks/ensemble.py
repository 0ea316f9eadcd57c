"""Benchmark of the ensemble integrator: members per second vs serial loops of single runs.

N = 10, 100, 1000 members of the 20 s fig-3.4 PF1 run (DOP853 rtol 1e-9, atol 1e-10) with
random initial offsets (base position +-0.3 m, theta1 +-0.2 rad) and random masses
(mb in [4, 6] kg, m1, m2 in [0.8, 1.2] kg: model mismatch, the controller keeps the nominal
model).  Prints, from one run and on one core (BLAS limited to one thread):

* a serial loop of today's ``simulate`` (the numpy fast path) over a few members, per member;
* a serial Python loop of compiled single runs (``integrate_compiled``) over 20 members;
* ``simulate_ensemble`` for each N: wall time, members per second, and the ratios;
* held-sensor adaptive members (fig-4.2 with a sample-and-hold sensor and seeded noise): a
  serial loop of ``simulate_sampled`` (the numpy sampled-data route) against ``simulate_ensemble``
  of min(max N, 100) members;
* the JIT one-off cost is printed by ``benchmarks/simulate.py``.

Run: ``python benchmarks/ensemble.py [N ...]``.  The machine may be shared: ratios within one
run are what count.
"""

import dataclasses
import inspect
import os
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

from mmctl.assemble import build_closed_loop, initial_state
from mmctl.engine.ensemble import integrate_compiled, simulate_ensemble
from mmctl.scenario import load_scenario
from mmctl.simulate import SimOptions, simulate

SCENARIO = "fig-3.4-known-ellipse-pf1"
OPTIONS = SimOptions(t_final=20.0, rtol=1e-9, atol=1e-10)


def members(n, seed=0):
    sc = load_scenario(SCENARIO)
    base = build_closed_loop(sc)
    x_base = initial_state(sc, base)
    rng = np.random.default_rng(seed)
    loops, x0s = [], []
    for _ in range(n):
        plant = dataclasses.replace(base.plant, mb=float(rng.uniform(4.0, 6.0)), m1=float(rng.uniform(0.8, 1.2)),
                                    m2=float(rng.uniform(0.8, 1.2)))
        loops.append(dataclasses.replace(base, plant=plant))
        x0 = x_base.copy()
        x0[0] += rng.uniform(-0.2, 0.2)
        x0[2:4] += rng.uniform(-0.3, 0.3, 2)
        x0s.append(x0)
    return loops, np.array(x0s)


def numpy_simulate(loop, x0):
    if "engine" in inspect.signature(simulate).parameters:
        return simulate(loop, x0, options=OPTIONS, engine="numpy")
    return simulate(loop, x0, options=OPTIONS)


def main(sizes):
    loops, x0s = members(max(sizes))
    integrate_compiled(loops[0], x0s[0], options=SimOptions(t_final=0.1))  # JIT / cache load
    print(f"{SCENARIO}: 20 s PF1 runs, random offsets and masses, DOP853 rtol 1e-9 atol 1e-10, "
          f"one core, BLAS 1 thread (machine possibly shared; {os.cpu_count()} cores)")

    n_np = 3
    start = time.perf_counter()
    ref = [numpy_simulate(loops[k], x0s[k]) for k in range(n_np)]
    per_np = (time.perf_counter() - start) / n_np
    n_c = 20
    start = time.perf_counter()
    singles = [integrate_compiled(loops[k], x0s[k], options=OPTIONS) for k in range(n_c)]
    per_c = (time.perf_counter() - start) / n_c
    dev = max(np.max(np.abs(singles[k].states[-1] - ref[k].states[-1])) for k in range(n_np))
    print(f"{'route':44s} {'members':>8s} {'wall [s]':>9s} {'ms/member':>10s} {'members/s':>10s} {'x simulate':>11s} {'x compiled loop':>16s}")
    print(f"{'serial loop of simulate (numpy fast path)':44s} {n_np:8d} {per_np * n_np:9.2f} {1e3 * per_np:10.2f} {1 / per_np:10.2f} {1.0:11.1f} {per_c / per_np:16.3f}")
    print(f"{'serial loop of compiled single runs':44s} {n_c:8d} {per_c * n_c:9.2f} {1e3 * per_c:10.2f} {1 / per_c:10.1f} {per_np / per_c:11.1f} {1.0:16.1f}")
    for n in sizes:
        start = time.perf_counter()
        ens = simulate_ensemble(loops[:n], x0s[:n], options=OPTIONS)
        wall = time.perf_counter() - start
        per = wall / n
        done = int(ens.completed.sum())
        print(f"{'simulate_ensemble (' + str(done) + ' completed)':44s} {n:8d} {wall:9.2f} {1e3 * per:10.2f} {1 / per:10.1f} "
              f"{per_np / per:11.1f} {per_c / per:16.2f}   (compiled call {ens.wall_time:.2f} s)")
    ens = simulate_ensemble(loops[:n_np], x0s[:n_np], options=OPTIONS)
    e_dev = max(abs(ens.metrics["e_pf"][k] - ref[k].metrics["e_pf"]) / ref[k].metrics["e_pf"] for k in range(n_np))
    print(f"agreement with simulate (numpy route), first {n_np} members: final state {dev:.1e}, e_pf relative {e_dev:.1e}")


def held_members(n, seed=1):
    """fig-4.2 (adaptive circle) with a sample-and-hold sensor (hold 0.02 s) and sensor noise, 20 s: each
    member its own noise seed and initial offset."""
    from mmctl.sensors import SampleTable

    sc = load_scenario("fig-4.2-unknown-circle", ["sensor.hold=0.02", "sensor.noise_std=0.005", "sensor.rate_noise_std=0.01",
                                                   "sim.t_final=20"])
    base = build_closed_loop(sc)
    x_base = initial_state(sc, base)
    rng = np.random.default_rng(seed)
    loops, x0s = [], []
    for k in range(n):
        loops.append(dataclasses.replace(base, sensor=dataclasses.replace(base.sensor, seed=k, table=SampleTable(0.02))))
        x0 = x_base.copy()
        x0[2:4] += rng.uniform(-0.2, 0.2, 2)
        x0s.append(x0)
    return loops, np.array(x0s), dataclasses.replace(OPTIONS, t_final=20.0, rtol=sc.sim.rtol, atol=sc.sim.atol)


def held(n):
    from mmctl.simulate import simulate_sampled

    loops, x0s, opt = held_members(n)
    n_np = 2
    start = time.perf_counter()
    ref = [simulate_sampled(loops[k], x0s[k], options=opt) for k in range(n_np)]
    per_np = (time.perf_counter() - start) / n_np
    start = time.perf_counter()
    ens = simulate_ensemble(loops, x0s, options=opt)
    per = (time.perf_counter() - start) / n
    dev = max(np.max(np.abs(ens.final_states[k] - ref[k].states[-1])) for k in range(n_np))
    print()
    print(f"held-sensor adaptive members: fig-4.2 unknown circle, hold 0.02 s, noise seeded per member, 20 s, "
          f"rtol {opt.rtol:g} atol {opt.atol:g}")
    print(f"{'serial loop of simulate_sampled (numpy)':44s} {n_np:8d} {per_np * n_np:9.2f} {1e3 * per_np:10.2f} {1 / per_np:10.2f} {1.0:11.1f}")
    print(f"{'simulate_ensemble (' + str(int(ens.completed.sum())) + ' completed)':44s} {n:8d} {per * n:9.2f} {1e3 * per:10.2f} "
          f"{1 / per:10.1f} {per_np / per:11.1f}")
    print(f"agreement with simulate_sampled, first {n_np} members: final state {dev:.1e}")


if __name__ == "__main__":
    sizes = [int(a) for a in sys.argv[1:]] or [10, 100, 1000]
    with threadpool_limits(1):
        main(sizes)
        held(min(max(sizes), 100))
