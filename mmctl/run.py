"""One run of a scenario: the built closed loop, its initial state and its simulation, made ONCE.

:func:`run_scenario` is the one place a :class:`~mmctl.scenario.Scenario` becomes a simulated
run: the builder (:mod:`mmctl.assemble`) turns the scenario into a loop, the simulator
(:mod:`mmctl.simulate`) integrates it, and the :class:`Run` is handed down to the analyses
(which take ``run.loop`` and ``run.result``) and to the report.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mmctl.assemble import build_closed_loop, initial_state, sim_options
from mmctl.closedloop import ClosedLoop
from mmctl.simulate import SimOptions, SimulationResult, simulate

__all__ = ["Run", "run_scenario", "simulate_loop"]


@dataclass(frozen=True)
class Run:
    """A scenario, its closed loop and the one simulation of it.

    Attributes
    ----------
    scenario : Scenario
        The validated scenario (data).
    loop : ClosedLoop
        Built by :func:`mmctl.assemble.build_closed_loop`.
    x0 : ndarray, shape (n,)
        Initial closed-loop state :math:`(q_0, v_0, w_0)`.
    options : SimOptions
        The integration settings of the scenario's ``[sim]``.
    result : SimulationResult
        The simulation from ``x0`` with ``options``.
    delay : float
        The pure input delay [s] the simulation carried (``[actuators] delay`` simulated as a
        delay-differential loop, ``delay_model="history"``); 0 otherwise.  With a delay,
        ``loop`` is the plain loop WITHOUT it: an analysis of ``loop`` is not one of the delayed loop.
    """

    scenario: Any
    loop: ClosedLoop
    x0: np.ndarray
    options: SimOptions
    result: SimulationResult
    delay: float = 0.0

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.scenario.name


def simulate_loop(loop: ClosedLoop, x0, options: SimOptions) -> SimulationResult:
    """Simulate ``loop`` from ``x0`` by :func:`mmctl.simulate.simulate` (which takes a sample-and-hold
    sensor, ``sensor.hold > 0``, as the exact sampled-data run: compiled, or
    :func:`mmctl.simulate.simulate_sampled`)."""
    return simulate(loop, x0, options=options)


def run_scenario(scenario, *, loop: ClosedLoop | None = None, delay_model: str | None = None) -> Run:
    """Build the closed loop of ``scenario`` and simulate it once.

    Parameters
    ----------
    scenario : Scenario
    loop : ClosedLoop, optional
        The scenario's loop when the caller has built it already (:func:`mmctl.assemble.build_closed_loop`).
    delay_model : {None, "history", "pade"}
        What to do with an ``[actuators] delay`` :math:`d > 0` (see :func:`mmctl.assemble.build_closed_loop`):
        ``None`` refuses it (naming ``actuators.delay``: the analyses take a vector field, which has no
        history); ``"history"`` simulates the true delay-differential loop
        (:func:`mmctl.delay.simulate_delay_result`: constant initial history, the plant receiving
        :math:`u(t - d)`, Eq. (2.27)), ``Run.loop`` the plain loop and ``Run.delay`` = :math:`d`;
        ``"pade"`` simulates the loop with the [n/n] Padé approximant (``delay_order``) as an ODE.

    Returns
    -------
    Run

    Raises
    ------
    MmctlInputError
        When the scenario cannot be built or its initial state is outside the domain.
    """
    act = getattr(scenario, "actuators", None)
    delay = 0.0 if act is None else float(getattr(act, "delay_value", 0.0))
    loop = build_closed_loop(scenario, delay_model=delay_model) if loop is None else loop
    x0 = initial_state(scenario, loop)
    options = sim_options(scenario)
    if delay > 0 and delay_model == "history":
        from mmctl.delay import simulate_delay_result

        result = simulate_delay_result(loop, x0, delay, options, point="input")
        return Run(scenario=scenario, loop=loop, x0=x0, options=options, result=result, delay=delay)
    return Run(scenario=scenario, loop=loop, x0=x0, options=options, result=simulate_loop(loop, x0, options))
