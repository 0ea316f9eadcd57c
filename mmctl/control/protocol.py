"""The controller protocol: what :class:`mmctl.closedloop.ClosedLoop` asks of a controller.

The closed loop discovers nothing by ``hasattr``: a controller subclasses one of the abstract
bases below and the loop dispatches on the base.  The output maps' own protocol is
:class:`mmctl.outputs.OutputMap` (re-exported here).

Contract of :class:`Controller` (every controller)
--------------------------------------------------
1. Fields or properties ``params`` (the NOMINAL :class:`mmctl.model.RobotParams` used in
   (2.27)/(3.10)), ``gains`` (:class:`mmctl.control.linear.Gains`) and ``timing`` (the timing
   law: :class:`~mmctl.control.timing.PositionTiming` or :class:`~mmctl.control.timing.VelocityTiming`).
2. ``n_states`` (int r), ``state_names`` (tuple of r str), ``initial_state`` (ndarray, shape (r,)):
   the controller's own state :math:`w` (the exosystem (3.6a), plus an estimator's state for
   the adaptive controllers).
3. ``evaluate(q, v, w[, sensed]) -> ControlSignals``: batched over leading axes
   (``q`` (..., 5), ``v`` (..., 4), ``w`` (..., r)); every field of
   :class:`~mmctl.control.pathfollowing.ControlSignals` of the batch shape; ``tau`` (..., 4) is
   the auxiliary input of (2.28).  Pure.
4. ``tau(q, v, w[, sensed])`` (..., 4) and ``state_rate(q, v, w[, sensed])`` (..., r): the parts of
   :meth:`evaluate` the vector field needs.
5. Class attributes ``needs_sensor`` (the loop passes a sensor reading as the fourth argument
   of 3 and 4) and ``adaptive`` (the controller estimates the path, Ch. 4), and ``name`` (str).
6. The domain check: ``evaluate(...).det_task`` (:math:`\\det dh_q G`, ERRATA 4), ``.margin`` and
   ``.second_gap`` are what :func:`mmctl.simulate.simulate` stops on.

:class:`KnownPathController` (PF1/PF2) adds the scalar fast path of the integrators:

7. ``output_map``: a :class:`mmctl.outputs.KnownPathOutput` (whose ``curve`` is the path).
8. ``_tau_single(q, v, w) -> tuple`` of 4 floats: :math:`\\tau` at ONE state, lists of plain
   floats in and out, the same numbers as ``evaluate(...).tau``.
9. ``_domain_single(q) -> (det, margin, second_gap)``: the quantities of 6 at one
   configuration, plain floats.

:class:`SensedController` (the adaptive controllers of Ch. 4) adds:

10. ``tau_and_state_rate(q, v, w, sensed) -> (tau, wdot)``: 4 in one evaluation (the
    estimator's regressor is shared by both).
"""

from __future__ import annotations

import abc

from mmctl.outputs import KnownPathOutput, OutputMap

__all__ = ["Controller", "KnownPathController", "SensedController", "OutputMap", "KnownPathOutput"]


class Controller(abc.ABC):
    """Points 1-6 of the module's contract."""

    #: Point 5: the loop passes a sensor reading (Assumption 4.1/4.2).
    needs_sensor: bool = False
    #: Point 5: the controller estimates the path (Ch. 4).
    adaptive: bool = False

    @abc.abstractmethod
    def evaluate(self, *args):
        """Point 3."""

    @abc.abstractmethod
    def tau(self, *args):
        """Point 4."""

    @abc.abstractmethod
    def state_rate(self, *args):
        """Point 4."""


class KnownPathController(Controller):
    """A controller of a known path (PF1/PF2): points 7-9 of the module's contract."""

    @abc.abstractmethod
    def _tau_single(self, q, v, w) -> tuple:
        """Point 8."""

    @abc.abstractmethod
    def _domain_single(self, q) -> tuple:
        """Point 9."""


class SensedController(Controller):
    """A controller that reads the path sensor (the adaptive controllers): point 10."""

    needs_sensor = True
    adaptive = True

    @abc.abstractmethod
    def tau_and_state_rate(self, q, v, w, sensed):
        """Point 10."""
