"""Benchmark of the closed-loop vector field: mmctl's fast path vs python-control.

Prints, from one run: wall time and vector-field evaluations of a 20 s PF1 ellipse
simulation (Sec. 3.3.2 scenario) by

1. ``mmctl.simulate`` (the fast private path ``ClosedLoop._rhs``),
2. ``ct.input_output_response`` on the export ``ClosedLoop.to_nlsys()``,
3. a naive python-control build: plant and controller as separate ``nlsys`` blocks
   joined by ``ct.interconnect``,

and the ratios between them.  All three use DOP853 with rtol 1e-9, atol 1e-10.
Run: ``python benchmarks/simulate.py``.
"""

import time

import control as ct
import numpy as np

from mmctl import model
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.scenario import load_scenario
from mmctl.simulate import SimOptions, simulate

RTOL, ATOL, T_FINAL = 1e-9, 1e-10, 20.0


def counted(fn):
    def wrapper(*args):
        wrapper.calls += 1
        return fn(*args)

    wrapper.calls = 0
    return wrapper


def main():
    scenario = load_scenario("fig-3.4-known-ellipse-pf1")
    loop = build_closed_loop(scenario)
    x0 = initial_state(scenario, loop)
    t = np.arange(0.0, T_FINAL + 1e-9, 0.01)

    # 1. mmctl
    start = time.perf_counter()
    res = simulate(loop, x0, options=SimOptions(t_final=T_FINAL, rtol=RTOL, atol=ATOL))
    t_mmctl = time.perf_counter() - start
    n_mmctl = res.metrics["n_rhs"]

    # 2. the export
    sys_export = loop.to_nlsys()
    upd = counted(sys_export.updfcn)
    sys_export.updfcn = upd
    start = time.perf_counter()
    resp = ct.input_output_response(sys_export, t, np.zeros((4, len(t))), x0, solve_ivp_method="DOP853",
                                    solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL})
    t_export = time.perf_counter() - start
    n_export = upd.calls

    # 3. naive interconnect: plant block + controller block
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
    resp_naive = ct.input_output_response(naive, t, np.zeros((0, len(t))), np.concatenate([x0[:9], x0[9:]]), solve_ivp_method="DOP853",
                                          solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL})
    t_naive = time.perf_counter() - start
    n_naive = plant_upd.calls

    dev_export = np.max(np.abs(resp.states[:, -1] - res.states[-1]))
    dev_naive = np.max(np.abs(resp_naive.states[:9, -1] - res.states[-1, :9]))
    print(f"20 s PF1 ellipse (fig-3.4-known-ellipse-pf1), DOP853 rtol={RTOL:g} atol={ATOL:g}")
    print(f"{'route':34s} {'wall [s]':>9s} {'RHS evals':>10s} {'us/eval':>9s}")
    for label, tt, n in (("mmctl simulate (fast path)", t_mmctl, n_mmctl),
                         ("ct.input_output_response(export)", t_export, n_export),
                         ("ct.interconnect(plant, ctrl)", t_naive, n_naive)):
        print(f"{label:34s} {tt:9.3f} {n:10d} {1e6 * tt / max(n, 1):9.1f}")
    print(f"ratio export / mmctl      : {t_export / t_mmctl:6.2f}x wall, {(t_export / n_export) / (t_mmctl / n_mmctl):6.2f}x per eval")
    print(f"ratio interconnect / mmctl: {t_naive / t_mmctl:6.2f}x wall, {(t_naive / n_naive) / (t_mmctl / n_mmctl):6.2f}x per eval")
    print(f"final-state deviation from mmctl: export {dev_export:.2e}, interconnect {dev_naive:.2e}")


if __name__ == "__main__":
    main()
