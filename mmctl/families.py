"""Parameter families of closed loops built from a scenario (the builder of continuation and margins).

A family is a scenario with one or more numeric fields tied to one parameter value
(``robot.l1,robot.l2``: both arm lengths equal to p).  This module is the only place that
reads the scenario for a family; the analyses (:mod:`mmctl.analysis.continuation`) take the
loops it builds.

The controller's model follows the robot's fields when the scenario has no
``[controller_robot]`` table (the override rule of :func:`mmctl.scenario.load_scenario`); with
an explicit table, ``robot.*`` changes the plant only (model mismatch) and
``controller_robot.*`` the model only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from mmctl.assemble import build_closed_loop, initial_state, sim_options
from mmctl.errors import MmctlInputError
from mmctl.scenario import load_scenario

__all__ = ["ScenarioFamily", "parse_fields"]


def parse_fields(text: str) -> tuple[str, ...]:
    """``"robot.l1,robot.l2"`` -> ``("robot.l1", "robot.l2")`` (each a dotted scenario field)."""
    fields = tuple(f.strip() for f in str(text).split(",") if f.strip())
    if not fields:
        raise MmctlInputError("--param", f"expected one or more comma-separated fields such as robot.l1,robot.l2, got {text!r}")
    for f in fields:
        if "." not in f or "=" in f:
            raise MmctlInputError("--param", f"expected a dotted field such as robot.l1, got {f!r}")
    return fields


@dataclass(frozen=True)
class ScenarioFamily:
    """The scenario ``source`` with ``fields`` all set to the parameter value.

    Parameters
    ----------
    source : str
        Bundled scenario name or TOML path.
    fields : tuple of str
        Dotted numeric fields tied to the parameter.
    overrides : tuple of str
        Further ``KEY=VALUE`` overrides applied first.
    """

    source: str
    fields: tuple
    overrides: tuple = ()

    def scenario(self, p: float):
        """The scenario at parameter value ``p`` (validated: a bad value raises naming the field)."""
        if not math.isfinite(p):
            raise MmctlInputError(self.fields[0], f"parameter value must be finite, got {p!r}")
        return load_scenario(self.source, tuple(self.overrides) + tuple(f"{f}={float(p)!r}" for f in self.fields))

    def loop(self, p: float):
        """The closed loop at ``p``."""
        return build_closed_loop(self.scenario(p))

    def initial_state(self, p: float) -> np.ndarray:
        """The scenario's initial closed-loop state at ``p``, shape (n_full,)."""
        sc = self.scenario(p)
        return initial_state(sc, build_closed_loop(sc))

    def sim_options(self, p: float):
        """The scenario's :class:`~mmctl.simulate.SimOptions` at ``p``."""
        return sim_options(self.scenario(p))

    @property
    def name(self) -> str:
        """``"robot.l1=robot.l2"`` (for reports)."""
        return "=".join(self.fields)
