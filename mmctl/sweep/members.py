"""A sweep member = the base scenario + the sweep's ``[set]`` + the member's values.

Everything goes through the scenario package's own override machinery
(:func:`mmctl.scenario.load_scenario` with ``KEY=VALUE`` strings, as ``mmctl simulate --set``):
a member's scenario is exactly ``load_scenario(base, member.overrides)``, so a member can be
re-run alone with ``mmctl simulate BASE --set ...`` and gives the same numbers.

Element fields (``initial.q[2]``, ``gains.F_t[0]``, ``timing.S[0][1]``) are written as the
whole vector or matrix: the base's value (after ``[set]``) with the swept elements replaced.
"""

from __future__ import annotations

import copy
import dataclasses
import re
from dataclasses import dataclass

from mmctl.errors import MmctlInputError
from mmctl.sweep.spec import FIELD_RE, SweepSpec, toml_value

__all__ = ["Member", "base_scenario", "build_members", "member_scenario", "check_axes", "member_overrides"]


@dataclass(frozen=True)
class Member:
    """One member of a sweep.

    Parameters
    ----------
    id : int
        0-based member id (the row order of the results).
    values : dict
        ``{axis name: value}``.
    overrides : tuple of str
        Every ``KEY=VALUE`` applied to the base: the sweep's ``[set]`` then the member's own.
    """

    id: int
    values: dict
    overrides: tuple[str, ...]


def base_scenario(spec: SweepSpec):
    """The base scenario with the sweep's ``[set]`` applied (validated)."""
    from mmctl.scenario import load_scenario

    try:
        return load_scenario(spec.base, spec.overrides)
    except MmctlInputError as exc:
        where = "base" if exc.field in ("scenario", "") else exc.field
        raise MmctlInputError(where, f"{exc.message} (the sweep's base scenario {spec.base!r} with its [set])") from None


def _split(field: str) -> tuple[str, str, tuple[int, ...]]:
    m = FIELD_RE.match(field)
    return m.group(1), m.group(2), tuple(int(i) for i in re.findall(r"\[(\d+)\]", m.group(3)))


def _base_value(scenario, section: str, key: str):
    """The value of ``section.key`` in a parsed scenario, or ``AttributeError``."""
    table = getattr(scenario, section)
    if table is None or not dataclasses.is_dataclass(table):
        raise AttributeError(section)
    return getattr(table, key)


def member_overrides(spec: SweepSpec, base, values: dict) -> tuple[str, ...]:
    """``KEY=VALUE`` strings of one member: ``spec.overrides`` then the swept values.

    Parameters
    ----------
    spec : SweepSpec
    base : Scenario
        :func:`base_scenario` of ``spec`` (the source of the vectors whose elements are swept).
    values : dict
        ``{axis name: value}``.
    """
    plain: dict[str, object] = {}
    arrays: dict[tuple[str, str], object] = {}
    for axis in spec.axes:
        for field, value in axis.field_values(values[axis.name]):
            section, key, index = _split(field)
            if not index:
                plain[f"{section}.{key}"] = value
                continue
            arr = arrays.get((section, key))
            if arr is None:
                arr = arrays[(section, key)] = _to_lists(_base_value(base, section, key))
            target = arr
            for i in index[:-1]:
                target = target[i]
            target[index[-1]] = value
    out = list(spec.overrides)
    out += [f"{k}={toml_value(v)}" for k, v in plain.items()]
    out += [f"{s}.{k}={toml_value(v)}" for (s, k), v in arrays.items()]
    return tuple(out)


def _to_lists(value):
    if isinstance(value, (tuple, list)):
        return [_to_lists(v) for v in value]
    return copy.copy(value)


def check_axes(spec: SweepSpec) -> SweepSpec:
    """Check the base, ``[set]`` and each axis's fields against the scenario schema.

    Returns the spec with ``Axis.integer`` set where the base's field is an integer
    (``sensor.seed``).  Each axis is tried alone with its first value (or its distribution's
    median) on the base; a failure names the axis (``axis[1].field``) and the scenario's field.
    """
    from mmctl.scenario import load_scenario
    from mmctl.sweep.sampling import inverse_cdf

    import numpy as np

    base = base_scenario(spec)
    axes = []
    for i, axis in enumerate(spec.axes):
        where = f"axis[{i}].field" if len(axis.fields) == 1 else f"axis[{i}].fields"
        integer = False
        for field in axis.fields:
            section, key, index = _split(field)
            try:
                value = _base_value(base, section, key)
            except AttributeError:
                value = None
                if index:
                    raise MmctlInputError(where, f"{section}.{key} is not a vector of the base scenario") from None
            for depth, j in enumerate(index):
                if not isinstance(value, (tuple, list)) or j >= len(value):
                    raise MmctlInputError(where, f"{field}: {section}.{key} has no element {list(index[:depth + 1])} "
                                          f"in the base scenario (value {toml_value(_to_lists(value)) if value is not None else 'none'})")
                value = value[j]
            if not index and isinstance(value, tuple):
                value = None  # a vector or matrix field given one number (estimator.gamma = g I): the trial load decides
            if isinstance(value, bool) or (value is not None and not isinstance(value, (int, float))):
                raise MmctlInputError(where, f"{field} is not a numeric field of the base scenario (value {value!r})")
            integer = integer or (isinstance(value, int) and not isinstance(value, bool))
        if integer and axis.values is not None and not all(float(v).is_integer() for v in axis.values):
            raise MmctlInputError(f"axis[{i}].values", f"{axis.fields[0]} is an integer field; got non-integer values")
        if integer and axis.scale is not None:
            raise MmctlInputError(f"axis[{i}].scale", f"{axis.fields[0]} is an integer field; it takes no scale")
        if integer and axis.distribution not in (None, "integers"):
            raise MmctlInputError(f"axis[{i}].distribution", f"{axis.fields[0]} is an integer field; use distribution = \"integers\"")
        axis = dataclasses.replace(axis, integer=integer)
        first = axis.values[0] if axis.values is not None else float(inverse_cdf(axis, np.array([0.5]))[0])
        trial = dataclasses.replace(spec, axes=(axis,))
        try:
            load_scenario(spec.base, member_overrides(trial, base, {axis.name: int(first) if integer else first}))
        except MmctlInputError as exc:
            raise MmctlInputError(where, f"{exc.field}: {exc.message} (with the axis's first value {first!r})") from None
        axes.append(axis)
    return dataclasses.replace(spec, axes=tuple(axes))


def build_members(spec: SweepSpec) -> list[Member]:
    """Every member of the sweep, in id order (a pure function of the spec)."""
    from mmctl.sweep.sampling import member_values

    base = base_scenario(spec)
    return [Member(id=k, values=v, overrides=member_overrides(spec, base, v)) for k, v in enumerate(member_values(spec))]


def member_scenario(spec_base: str, member: Member):
    """The member's scenario: ``load_scenario(base, member.overrides)`` (raises for invalid values)."""
    from mmctl.scenario import load_scenario

    return load_scenario(spec_base, member.overrides)
