"""Re-measure the two README findings that are stated as measurements (prints the numbers).

1. The rate of the gradient law on the unknown circle (fig-4.2-unknown-circle) for
   Gamma = 2, 20, 100 I: measured on 60 s closed-loop runs as the decay rate of |c_hat - c|
   between 20 and 60 s, against the closed form of docs/adaptive.md with the nominal speed
   V = r * eta2_ref and turning rate omega = eta2_ref.
2. Model mismatch (tests/test_closedloop.py::test_model_mismatch_completes_and_differs:
   PF1 on the ellipse a = 2, b = 1, c = (1, 1), unit speed, plant masses mb = 7, m1 = 1.5,
   m2 = 0.6, Iz = 1.4 against the nominal model): the distance at 10 s and, over 200 s, the
   largest |distance| in each 10 s window.

Run: ``python analysis/measure_findings.py`` (about a minute on one core).
"""

import math

import numpy as np

from mmctl import model, paths
from mmctl.run import run_scenario
from mmctl.closedloop import ClosedLoop
from mmctl.control.linear import Gains
from mmctl.control.pathfollowing import PathFollowingController
from mmctl.control.timing import constant_speed_timing
from mmctl.outputs import CurveOutput
from mmctl.scenario import load_scenario
from mmctl.simulate import SimOptions, simulate


def gradient_rates():
    print("gradient law on the unknown circle: measured rate of |c_hat - c| (20..60 s) vs the closed form")
    print(f"{'Gamma':>6s} {'measured [1/s]':>15s} {'closed form':>12s} {'difference':>11s}")
    for gamma in (2.0, 20.0, 100.0):
        sc = load_scenario("fig-4.2-unknown-circle", [f"estimator.gamma={gamma}", "sim.t_final=60"])
        result = run_scenario(sc).result
        ts = result.timeseries
        err = np.hypot(ts["c1_hat"] - 1.0, ts["c2_hat"] - 1.0).to_numpy()
        t = ts["t"].to_numpy()
        i20, i60 = np.searchsorted(t, 20.0), len(t) - 1
        measured = (math.log(err[i20]) - math.log(err[i60])) / (t[i60] - t[i20])
        omega, V, beta = 0.5, 1.9 * 0.5, sc.estimator.beta
        a = gamma * V**2 / (1 + beta * V**2)
        predicted = a / 2 if a < 2 * omega else (a - math.sqrt(a * a - 4 * omega * omega)) / 2
        print(f"{gamma:6g} {measured:15.5f} {predicted:12.5f} {100 * (predicted - measured) / measured:+10.1f} %")


def mismatch():
    ellipse = paths.Ellipse(a=2.0, b=1.0, center=(1.0, 1.0))
    gains = Gains(F_t=[-25, -10], F_k=[-28], F_zeta=[-9, -6])
    plant = model.RobotParams(mb=7.0, m1=1.5, m2=0.6, Iz=1.4)
    loop = ClosedLoop(plant=plant, controller=PathFollowingController(CurveOutput(ellipse), gains, constant_speed_timing(1.0),
                                                                    model.RobotParams()))
    res = simulate(loop, loop.initial_state([0.0, np.pi / 4, 2.0, 2.0, 0.0]), options=SimOptions(t_final=200.0))
    ts = res.timeseries
    t, d = ts["t"].to_numpy(), np.abs(ts["dist"].to_numpy())
    print(f"model mismatch: {res.status}; |dist| at t = 10 s: {d[np.searchsorted(t, 10.0)] * 100:.2f} cm")
    peaks = [d[(t >= a) & (t < a + 10)].max() * 100 for a in range(10, 200, 10)]
    print("largest |dist| per 10 s window from 10 s to 200 s [cm]: " + ", ".join(f"{p:.2f}" for p in peaks))
    print(f"range over the windows: {min(peaks):.2f} .. {max(peaks):.2f} cm")


if __name__ == "__main__":
    gradient_rates()
    mismatch()
