"""Parameter families of closed loops built from a scenario (the builder of continuation and margins).

A family is a scenario with one or more numeric fields tied to one parameter value
(``robot.l1,robot.l2``: both arm lengths equal to p).  This module is the only place that
reads the scenario for a family; the analyses (:mod:`mmctl.analysis.continuation`) take the
loops it builds.

Fields
------
* a dotted scenario field, ``robot.l1``, ``path.radius``, ``actuators.gain``: set to p (a
  vector field given a number, such as ``actuators.gain`` or ``actuators.u_max``, takes p on
  all four entries);
* one element of a vector field, ``actuators.gain[3]``: the index is 0-based, as in Python
  (``actuators.gain[3]`` is the gain of the fourth input, u4); the other elements keep the
  scenario's values (a field at its default takes the default: gain 1 on the other inputs).

The controller's model follows the robot's fields when the scenario has no
``[controller_robot]`` table (the override rule of :func:`mmctl.scenario.load_scenario`); with
an explicit table, ``robot.*`` changes the plant only (model mismatch) and
``controller_robot.*`` the model only.

An input delay (``[actuators] delay``, or ``actuators.delay`` among the fields) has no vector
field; the family's loops are its Padé approximation of order ``delay_order``
(:func:`mmctl.assemble.build_closed_loop` with ``delay_model="pade"``,
:class:`mmctl.actuation.PadeDelay` on the physical input), and when the delay is one of the
fields every member carries the Padé states, delay 0 included (inert filters there), so that
the family keeps one phase space.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field as dc_field

import numpy as np

from mmctl.assemble import build_closed_loop, initial_state, pade_loop, sim_options
from mmctl.errors import MmctlInputError
from mmctl.scenario import load_scenario
from mmctl.scenario.schema import DEFAULT_DELAY_ORDER

__all__ = ["ScenarioFamily", "parse_fields", "split_field", "DELAY_FIELD"]

#: The field of the input delay (the family's loops carry the Padé states when it is tied).
DELAY_FIELD = "actuators.delay"

_FIELD = re.compile(r"^(?P<dotted>[A-Za-z0-9_-]+(?:\.[A-Za-z0-9_-]+)+)(?:\[(?P<index>[^\]]*)\])?$")


def split_field(text: str) -> tuple[str, int | None]:
    """``"actuators.gain[3]"`` -> ``("actuators.gain", 3)``; ``"robot.l1"`` -> ``("robot.l1", None)``.

    The index is 0-based (Python's): ``[3]`` is the fourth element.  A malformed field or index
    raises :class:`MmctlInputError` naming ``--param``.
    """
    m = _FIELD.match(str(text).strip())
    if m is None:
        raise MmctlInputError("--param", f"expected a dotted field such as robot.l1 or actuators.gain[3], got {text!r}")
    index = m.group("index")
    if index is None:
        return m.group("dotted"), None
    if not re.fullmatch(r"\d+", index.strip()):
        raise MmctlInputError("--param", f"the index in {text!r} must be a non-negative integer (0-based: "
                                         f"actuators.gain[0] is the gain of u1), got {index!r}")
    return m.group("dotted"), int(index)


def parse_fields(text: str) -> tuple[str, ...]:
    """``"robot.l1,robot.l2"`` -> ``("robot.l1", "robot.l2")`` (each a dotted scenario field, optionally
    with a 0-based element index, ``actuators.gain[3]``)."""
    fields = tuple(f.strip() for f in str(text).split(",") if f.strip())
    if not fields:
        raise MmctlInputError("--param", f"expected one or more comma-separated fields such as robot.l1,robot.l2, got {text!r}")
    for f in fields:
        if "." not in f or "=" in f:
            raise MmctlInputError("--param", f"expected a dotted field such as robot.l1, got {f!r}")
        split_field(f)
    dotted = [split_field(f) for f in fields]
    if len(set(dotted)) != len(dotted):
        raise MmctlInputError("--param", f"a field is named twice in {text!r}")
    for name in {d for d, i in dotted if i is None}:
        if any(d == name and i is not None for d, i in dotted):
            raise MmctlInputError("--param", f"{name} is tied both whole and by element in {text!r}: give one")
    return fields


def _toml(value) -> str:
    from mmctl.scenario.io import _toml_value

    return _toml_value(value)


def _current_value(scenario, dotted: str):
    """The validated value of ``dotted`` in ``scenario`` (a section at its defaults: the schema's default)."""
    from mmctl.scenario import schema

    section, key = dotted.split(".", 1)
    sec = getattr(scenario, section, None)
    if sec is None:
        defaults = {"actuators": schema.ActuatorsSection, "requirements": schema.RequirementsSection,
                    "sensor": schema.SensorSection}
        sec = defaults[section]() if section in defaults else None
    if sec is None or not hasattr(sec, key):
        return None
    if dotted == "actuators.gain":
        return sec.gains  # None stands for 1 on every input
    return getattr(sec, key)


@dataclass(frozen=True)
class ScenarioFamily:
    """The scenario ``source`` with ``fields`` all set to the parameter value.

    Parameters
    ----------
    source : str
        Bundled scenario name or TOML path.
    fields : tuple of str
        Dotted numeric fields tied to the parameter; ``name[i]`` ties element ``i`` (0-based) of a
        vector field only.
    overrides : tuple of str
        Further ``KEY=VALUE`` overrides applied first.
    """

    source: str
    fields: tuple
    overrides: tuple = ()
    _base: dict = dc_field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        parts = tuple(split_field(f) for f in self.fields)
        object.__setattr__(self, "_parts", parts)
        if any(index is not None for _, index in parts):
            base = load_scenario(self.source, tuple(self.overrides))
            for text, (dotted, index) in zip(self.fields, parts):
                if index is None:
                    continue
                value = _current_value(base, dotted)
                if not isinstance(value, tuple) or not value or any(isinstance(v, tuple) for v in value):
                    raise MmctlInputError("--param", f"{text!r}: {dotted} is not a vector of numbers in this scenario "
                                                     "(an index needs one, e.g. actuators.gain[3])")
                if index >= len(value):
                    raise MmctlInputError("--param", f"{text!r}: index {index} is out of range; {dotted} has "
                                                     f"{len(value)} entries (0-based: 0..{len(value) - 1})")
                self._base[dotted] = value

    @property
    def ties_delay(self) -> bool:
        """True when the input delay ``actuators.delay`` is one of the fields."""
        return any(dotted == DELAY_FIELD for dotted, _ in self._parts)

    @property
    def has_delay(self) -> bool:
        """True when the scenario (with its overrides) has an input delay (``[actuators] delay > 0``)."""
        sc = load_scenario(self.source, tuple(self.overrides))
        return sc.actuators is not None and sc.actuators.delay_value > 0

    def _overrides(self, p: float) -> tuple:
        out = []
        vectors = {}
        for dotted, index in self._parts:
            if index is None:
                out.append(f"{dotted}={float(p)!r}")
            else:
                vec = vectors.setdefault(dotted, list(self._base[dotted]))
                vec[index] = float(p)
        out.extend(f"{dotted}={_toml(vec)}" for dotted, vec in vectors.items())
        return tuple(out)

    def scenario(self, p: float):
        """The scenario at parameter value ``p`` (validated: a bad value raises naming the field)."""
        if not math.isfinite(p):
            raise MmctlInputError(self.fields[0], f"parameter value must be finite, got {p!r}")
        return load_scenario(self.source, tuple(self.overrides) + self._overrides(p))

    def _loop_of(self, sc):
        loop = build_closed_loop(sc, delay_model="pade")
        if self.ties_delay:
            from mmctl.actuation import ActuatedLoop, ActuatorChain, PadeDelay

            act = sc.actuators
            order = DEFAULT_DELAY_ORDER if act is None else act.pade_order
            if not isinstance(loop, ActuatedLoop):  # delay 0: the Padé states, inert
                loop = pade_loop(loop, 0.0, order)
            elif not isinstance(loop.dynamics, (PadeDelay, ActuatorChain)):  # delay 0 with a rate limit: inert Padé states before it
                loop = pade_loop(loop.loop, 0.0, order, after=loop.dynamics)
        return loop

    def loop(self, p: float):
        """The closed loop at ``p`` (with an input delay: its Padé approximation, see the module)."""
        return self._loop_of(self.scenario(p))

    def initial_state(self, p: float) -> np.ndarray:
        """The scenario's initial closed-loop state at ``p``, shape (n_full,)."""
        sc = self.scenario(p)
        return initial_state(sc, self._loop_of(sc))

    def sim_options(self, p: float):
        """The scenario's :class:`~mmctl.simulate.SimOptions` at ``p``."""
        return sim_options(self.scenario(p))

    @property
    def name(self) -> str:
        """``"robot.l1=robot.l2"`` (for reports)."""
        return "=".join(self.fields)
