"""Benchmark of the closed-loop vector field and the single run: compiled engine vs the numpy routes.

Prints, from one run, wall time, right-hand-side evaluations and time per evaluation of the
20 s PF1 ellipse simulation (fig-3.4-known-ellipse-pf1, Sec. 3.3.2), DOP853 rtol 1e-9 atol 1e-10:

1. the compiled engine (``mmctl.engine.integrate_compiled``: numba kernels + compiled DOP853
   with domain events inside the step), and ``mmctl.simulate`` on it (+ the numpy timeseries);
2. the numpy fast path of ``mmctl.simulate`` before the engine (``engine="numpy"``: scalar
   Python-float kernels, SciPy's DOP853 driven step by step, event checks per step) - the baseline;
3. a naive numpy RHS under ``scipy.integrate.solve_ivp`` (the checked batched
   ``ClosedLoop.vector_field`` on one state, no events);
4. ``ct.input_output_response`` on the export ``ClosedLoop.to_nlsys()``, and on the same export with
   its update function on the compiled field (``mmctl.engine.field.compiled_nlsys``, u_d the kernel's input);
5. a naive python-control build: plant and controller as ``nlsys`` blocks joined by ``ct.interconnect``;

then the per-evaluation cost of the RHS alone (compiled: called from Python and inside a compiled
loop; numpy fast path; numpy checked), the ratios, a held-sensor adaptive run (fig-4.2 with a
sample-and-hold sensor, hold 0.02 s: the compiled sampled-data run against
``mmctl.simulate.simulate_sampled``, the numpy route), and the JIT one-off cost (compilation into an
empty cache, in a subprocess) against loading the cache.

All routes run with BLAS limited to one thread (as the CLI does).
Run: ``python benchmarks/simulate.py``.  The machine may be shared: ratios within one run are what count.
The loops and the timing: ``benchmarks/_setup.py`` (shared with ``benchmarks/orbit_flow.py``).
"""

import inspect
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy import integrate
from threadpoolctl import threadpool_limits

from mmctl import model
from mmctl.engine import kernels as K
from mmctl.engine.compile import compile_loop
from mmctl.engine.ensemble import integrate_compiled
from mmctl.simulate import SimOptions, simulate

from _setup import best_of, scenario_loop  # benchmarks/_setup.py

RTOL, ATOL, T_FINAL = 1e-9, 1e-10, 20.0
SCENARIO = "fig-3.4-known-ellipse-pf1"


def counted(fn):
    def wrapper(*args):
        wrapper.calls += 1
        return fn(*args)

    wrapper.calls = 0
    return wrapper


def numpy_simulate(loop, x0, options):
    """Today's fast path: ``simulate`` on the numpy route."""
    if "engine" in inspect.signature(simulate).parameters:
        return simulate(loop, x0, options=options, engine="numpy")
    return simulate(loop, x0, options=options)


JIT_SNIPPET = """
import time, numpy as np
t0 = time.perf_counter()
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.scenario import load_scenario
from mmctl.engine.ensemble import integrate_compiled
from mmctl.simulate import SimOptions
sc = load_scenario("%s"); loop = build_closed_loop(sc); x0 = initial_state(sc, loop)
t1 = time.perf_counter()
integrate_compiled(loop, x0, options=SimOptions(t_final=0.1))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
""" % SCENARIO


def jit_cost(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", JIT_SNIPPET], env=env, capture_output=True, text=True, check=True)
    return [float(v) for v in out.stdout.split()]


HELD_SCENARIO, HELD_SETS = "fig-4.2-unknown-circle", ["sensor.hold=0.02", "sim.t_final=20"]


def held_sampled_data():
    """A held-sensor adaptive run (sample-and-hold, hold 0.02 s, 1000 intervals): compiled vs simulate_sampled."""
    from mmctl.assemble import sim_options
    from mmctl.simulate import simulate_sampled

    sc, loop, x0 = scenario_loop(HELD_SCENARIO, HELD_SETS)
    opt = sim_options(sc)
    integrate_compiled(loop, x0, options=SimOptions(t_final=0.1))  # cache load outside the timings
    t_comp, run = best_of(lambda: integrate_compiled(loop, x0, options=opt), 5)
    t_sim, res_sim = best_of(lambda: simulate(loop, x0, options=opt), 3)
    t_np, res_np = best_of(lambda: simulate_sampled(loop, x0, options=opt), 1)
    print()
    print(f"{HELD_SCENARIO} with {', '.join(HELD_SETS)}: adaptive circle, sampled-data sensor, DOP853 rtol={opt.rtol:g} "
          f"atol={opt.atol:g}")
    print(f"{'route':40s} {'wall [s]':>9s} {'RHS evals':>10s} {'us/eval':>9s} {'x compiled':>11s}")
    for label, tt, n in (("compiled engine (integrate_compiled)", t_comp, run.n_rhs),
                         ("mmctl simulate (compiled + timeseries)", t_sim, res_sim.metrics["n_rhs"]),
                         ("simulate_sampled (numpy, per interval)", t_np, res_np.metrics["n_rhs"])):
        print(f"{label:40s} {tt:9.4f} {n:10d} {1e6 * tt / max(n, 1):9.2f} {tt / t_comp:11.1f}")
    print(f"held run: compiled vs simulate_sampled {t_np / t_comp:6.1f}x per run (simulate: {t_np / t_sim:6.1f}x); "
          f"final-state deviation {np.max(np.abs(run.states[-1] - res_np.states[-1])):.2e}, e_pf relative "
          f"{abs(res_sim.metrics['e_pf'] / res_np.metrics['e_pf'] - 1):.1e}")


def main():
    _, loop, x0 = scenario_loop(SCENARIO)
    options = SimOptions(t_final=T_FINAL, rtol=RTOL, atol=ATOL)
    t = np.arange(0.0, T_FINAL + 1e-9, 0.01)
    compiled = compile_loop(loop)
    integrate_compiled(loop, x0, options=SimOptions(t_final=0.1))  # JIT / cache load outside the timings

    rows = []
    # 1. compiled engine
    t_comp, run = best_of(lambda: integrate_compiled(loop, x0, options=options, compiled=compiled), 5)
    rows.append(("compiled engine (integrate_compiled)", t_comp, run.n_rhs))
    if "engine" in inspect.signature(simulate).parameters:
        t_sim, res_sim = best_of(lambda: simulate(loop, x0, options=options), 3)
        rows.append(("mmctl simulate (compiled + timeseries)", t_sim, res_sim.metrics["n_rhs"]))
    # 2. numpy fast path (baseline)
    t_fast, res = best_of(lambda: numpy_simulate(loop, x0, options), 2)
    n_fast = res.metrics["n_rhs"]
    rows.append(("numpy fast path (baseline)", t_fast, n_fast))
    # 3. naive numpy RHS under solve_ivp
    naive_rhs = counted(lambda tt, x: loop.vector_field(tt, x[None, :])[0])
    start = time.perf_counter()
    sol = integrate.solve_ivp(naive_rhs, (0.0, T_FINAL), x0, method="DOP853", rtol=RTOL, atol=ATOL, t_eval=t)
    t_naive = time.perf_counter() - start
    rows.append(("naive numpy RHS + solve_ivp", t_naive, naive_rhs.calls))
    # 4. the export
    import control as ct

    sys_export = loop.to_nlsys()
    upd = counted(sys_export.updfcn)
    sys_export.updfcn = upd
    start = time.perf_counter()
    resp = ct.input_output_response(sys_export, t, np.zeros((4, len(t))), x0, solve_ivp_method="DOP853",
                                    solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL})
    t_export = time.perf_counter() - start
    rows.append(("ct.input_output_response(export)", t_export, upd.calls))
    from mmctl.engine.field import compiled_nlsys

    sys_fast = compiled_nlsys(loop)
    upd_fast = counted(sys_fast.updfcn)
    sys_fast.updfcn = upd_fast
    start = time.perf_counter()
    resp_fast = ct.input_output_response(sys_fast, t, np.zeros((4, len(t))), x0, solve_ivp_method="DOP853",
                                         solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL})
    t_export_fast = time.perf_counter() - start
    rows.append(("ct.input_output_response(compiled_nlsys)", t_export_fast, upd_fast.calls))
    # 5. naive interconnect: plant block + controller block
    ctrl = loop.controller
    plant_params = loop.plant

    def plant_upd(tt, x, u, params):
        plant_upd.calls += 1
        q, v = x[:5], x[5:]
        return np.concatenate([model.kinematic_matrix(q) @ v, model.forward_dynamics(q, v, u, plant_params)])

    plant_upd.calls = 0
    plant = ct.nlsys(plant_upd, lambda tt, x, u, params: x, inputs=[f"u{i}" for i in range(4)],
                     outputs=[f"s{i}" for i in range(9)], states=9, name="plant")

    def ctrl_upd(tt, w, s, params):
        return ctrl.timing.exosystem_rate(w)

    def ctrl_out(tt, w, s, params):
        q, v = s[:5], s[5:]
        tau = ctrl.tau(q, v, w)
        return model.preliminary_feedback(q, v, tau, ctrl.params)

    controller = ct.nlsys(ctrl_upd, ctrl_out, inputs=[f"s{i}" for i in range(9)], outputs=[f"u{i}" for i in range(4)],
                          states=ctrl.timing.dim, name="controller")
    naive = ct.interconnect([plant, controller], inplist=[], outlist=[f"plant.s{i}" for i in range(9)],
                            outputs=[f"x{i}" for i in range(9)],
                            connections=[[f"plant.u{i}", f"controller.u{i}"] for i in range(4)]
                            + [[f"controller.s{i}", f"plant.s{i}"] for i in range(9)])
    start = time.perf_counter()
    resp_naive = ct.input_output_response(naive, t, np.zeros((0, len(t))), x0, solve_ivp_method="DOP853",
                                          solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL})
    t_inter = time.perf_counter() - start
    rows.append(("ct.interconnect(plant, ctrl)", t_inter, plant_upd.calls))

    print(f"{SCENARIO}: 20 s PF1 ellipse, DOP853 rtol={RTOL:g} atol={ATOL:g}  (machine possibly shared; {os.cpu_count()} cores)")
    print(f"{'route':40s} {'wall [s]':>9s} {'RHS evals':>10s} {'us/eval':>9s} {'x compiled':>11s}")
    for label, tt, n in rows:
        print(f"{label:40s} {tt:9.4f} {n:10d} {1e6 * tt / max(n, 1):9.2f} {tt / t_comp:11.1f}")
    print(f"final-state deviation from the numpy fast path: compiled {np.max(np.abs(run.states[-1] - res.states[-1])):.2e}, "
          f"naive {np.max(np.abs(sol.y[:, -1] - res.states[-1])):.2e}, export {np.max(np.abs(resp.states[:, -1] - res.states[-1])):.2e}, "
          f"compiled export {np.max(np.abs(resp_fast.states[:, -1] - res.states[-1])):.2e}, "
          f"interconnect {np.max(np.abs(resp_naive.states[:9, -1] - res.states[-1, :9])):.2e}")

    # RHS alone, per evaluation, on the states of the run
    X = res.states
    m = len(X)
    warm = np.full(m, np.nan)
    K.rhs_batch(X[:2], compiled.flags, compiled.params, warm[:2])
    t_in, _ = best_of(lambda: K.rhs_batch(X, compiled.flags, compiled.params, warm), 5)
    lam = loop.signals(0.0, X)["lambda_star"]
    t_inw, _ = best_of(lambda: K.rhs_batch(X, compiled.flags, compiled.params, lam), 5)
    one = np.full(1, np.nan)
    t_call, _ = best_of(lambda: [K.rhs_batch(X[i : i + 1], compiled.flags, compiled.params, one) for i in range(m)], 3)
    t_np_fast, _ = best_of(lambda: [loop._rhs(0.0, X[i]) for i in range(m)], 2)
    t_np_checked, _ = best_of(lambda: [loop.vector_field(0.0, X[i][None, :]) for i in range(m)], 1)
    print()
    print(f"{'RHS alone, per evaluation':52s} {'us':>8s} {'x compiled (in loop, warm)':>27s}")
    for label, tt in (("compiled, in a compiled loop, warm lambda*", t_inw), ("compiled, in a compiled loop, cold (global search)", t_in),
                      ("compiled, called from Python", t_call), ("numpy fast path (ClosedLoop._rhs)", t_np_fast),
                      ("numpy checked (vector_field, one state)", t_np_checked)):
        print(f"{label:52s} {1e6 * tt / m:8.2f} {tt / t_inw:27.1f}")
    print()
    print(f"compiled run vs naive numpy RHS: {t_naive / t_comp:6.1f}x per run, "
          f"{(t_naive / naive_rhs.calls) / (t_comp / run.n_rhs):6.1f}x per evaluation (target >= 20x)")
    print(f"compiled run vs numpy fast path: {t_fast / t_comp:6.1f}x per run, "
          f"{(t_fast / n_fast) / (t_comp / run.n_rhs):6.1f}x per evaluation (target >= 8x)")

    held_sampled_data()

    with tempfile.TemporaryDirectory() as cache:
        imp_cold, jit_cold = jit_cost(cache)
        imp_warm, jit_warm = jit_cost(cache)
    print()
    print(f"JIT one-off cost (fresh cache, subprocess): first compiled run {jit_cold:6.2f} s (imports {imp_cold:.2f} s); "
          f"with the cache: {jit_warm:6.2f} s (imports {imp_warm:.2f} s)")


if __name__ == "__main__":
    with threadpool_limits(1):  # as the CLI runs: small matrices are fastest on one BLAS thread
        main()
