"""Gain synthesis for the linear subsystems of the feedback-linearized loop.

The input-output linearization (3.10) leaves the linear subsystems of Eq. (3.18)/(3.20)
(see :mod:`mmctl.control.linear`): ``xi`` and ``tangential`` (double integrators),
``tangential-velocity`` (single integrator, Remark 3.2.3) and ``zeta`` (two double
integrators on :math:`(y_3, \\dot y_3)` and :math:`(y_4, \\dot y_4)`).  Their gains
``F_t``, ``F_k``, ``F_zeta`` of Eq. (3.22)/(3.23) are left to the user; Sec. 3.3 names
pole placement and LQR.  This module designs them three ways,

* :func:`place_poles` (any self-conjugate set, repeated poles included) and
  :func:`poles_from_damping` (damping ratio and natural frequency),
* :func:`lqr_design` (``control.lqr``),
* :func:`lmi_design` (largest guaranteed decay rate under an input bound, by the
  invariant-ellipsoid LMIs and bisection, with cvxpy),

and reports for every design (a :class:`Design`) the closed-loop poles, damping ratios,
natural frequencies, the 2 % settling time and the peak input from the worst vertex of an
initial-error box, and the margins of the loop broken at the subsystem input.

Sign convention
---------------
A gain ``K`` (shape ``(m, n)``) enters as :math:`v = K x` (the thesis's
:math:`v_t = F_t \\xi`), so stabilizing gains have negative entries: poles
:math:`(-5, -5)` give ``F_t = [-25, -10]``, the thesis's printed "[25 10]" (ERRATA).
Broken at the subsystem input, the loop in python-control's negative-feedback
convention (the closed loop is :math:`u = -L u`) is

.. math:: L(s) = -K (sI - A)^{-1} B,

which is what :func:`loop_transfer` returns and what the margins are computed on.

State orderings
---------------
``zeta`` is ordered :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)` as in Eq. (3.18d) and
:func:`mmctl.control.linear.subsystem_matrices`; ``Design.K`` uses that ordering.  The
thesis *prints* ``F_zeta`` on the pairs, i.e. on :math:`(y_3, \\dot y_3, y_4, \\dot y_4)`
("[9 6 0 0; 0 0 9 6]"); :func:`thesis_layout` and the ``gains`` column of
:func:`designs_to_dataframe` use that layout and say so.

Modules
-------
* :mod:`mmctl.synthesis.subsystems` -- the plants as python-control systems, shared checks;
* :mod:`mmctl.synthesis.design` -- :class:`Design` and :func:`analyze_gain`;
* :mod:`mmctl.synthesis.margins` -- :func:`loop_transfer`, :func:`loop_margins`;
* :mod:`mmctl.synthesis.responses` -- :func:`free_response`, settling time and peak input;
* :mod:`mmctl.synthesis.poles`, :mod:`~mmctl.synthesis.lqr`, :mod:`~mmctl.synthesis.lmi` -- the three designs;
* :mod:`mmctl.synthesis.spec` -- :func:`design_from_spec`, :func:`check_gains`;
* :mod:`mmctl.synthesis.gains_files` -- :func:`thesis_layout`, CSV and TOML output.
"""

from mmctl.synthesis.design import Design, analyze_gain
from mmctl.synthesis.gains_files import (DATAFRAME_COLUMNS, designs_to_dataframe, designs_to_numeric_frame, gains_to_toml,
                                         thesis_layout)
from mmctl.synthesis.lmi import lmi_design
from mmctl.synthesis.lqr import lqr_design
from mmctl.synthesis.margins import loop_margins, loop_transfer
from mmctl.synthesis.poles import place_poles, poles_from_damping
from mmctl.synthesis.responses import SETTLING_FRACTION, free_response
from mmctl.synthesis.spec import check_gains, design_from_spec
from mmctl.synthesis.subsystems import subsystem

__all__ = [
    "Design",
    "subsystem",
    "loop_transfer",
    "loop_margins",
    "free_response",
    "analyze_gain",
    "place_poles",
    "poles_from_damping",
    "lqr_design",
    "lmi_design",
    "design_from_spec",
    "check_gains",
    "thesis_layout",
    "designs_to_dataframe",
    "designs_to_numeric_frame",
    "gains_to_toml",
    "DATAFRAME_COLUMNS",
    "SETTLING_FRACTION",
]
