"""The whole controller's gains from a design spec (a TOML table per subsystem), and the
check of the gains a scenario uses.
"""

from __future__ import annotations

import numpy as np

from mmctl.control.linear import SUBSYSTEMS, Gains
from mmctl.errors import MmctlInputError
from mmctl.synthesis.design import Design, analyze_gain
from mmctl.synthesis.lmi import lmi_design
from mmctl.synthesis.lqr import lqr_design
from mmctl.synthesis.poles import place_poles, poles_from_damping
from mmctl.synthesis.subsystems import _float_array

__all__ = ["design_from_spec", "check_gains"]


_METHOD_KEYS = {
    "poles": {"method", "poles", "zeta_wn", "box", "allow_unstable"},
    "lqr": {"method", "Q", "R", "box"},
    "lmi": {"method", "vmax", "box", "alpha_min", "solver"},
}


def design_from_spec(spec: dict) -> list[Design]:
    """Design the controller from a spec (the parsed TOML of ``mmctl gains --spec``).

    Parameters
    ----------
    spec : dict
        One table per subsystem (``xi``, ``tangential`` or ``tangential-velocity``,
        ``zeta``), each with ``method`` and its parameters, and an optional top-level
        ``allow_unstable``::

            [xi]
            method = "poles"
            poles = [-5, -5]          # or zeta_wn = [0.9, 6]; complex poles as "-1+2j"
            box = [1, 1]              # optional initial-error box (default all ones)

            [tangential-velocity]
            method = "lqr"
            Q = [1]                   # diagonal, or a full matrix [[...], ...]
            R = [1]

            [zeta]
            method = "lmi"
            vmax = 10
            box = [1, 1]              # per pair (position, velocity), or 4 entries
            alpha_min = 0.5           # optional
            solver = "CLARABEL"       # optional

    Returns
    -------
    list of Design
        In the order xi, tangential[-velocity], zeta (those present).

    Raises
    ------
    MmctlInputError
        Unknown tables or keys, a missing ``method``, both tangential variants, or any
        error of the design functions (the field is prefixed with the table name).
    """
    if not isinstance(spec, dict):
        raise MmctlInputError("spec", f"expected a table, got {type(spec).__name__}")
    unknown = set(spec) - set(SUBSYSTEMS) - {"allow_unstable"}
    if unknown:
        raise MmctlInputError(sorted(unknown)[0], f"unknown table or key; expected tables {', '.join(SUBSYSTEMS)} and optional allow_unstable")
    if "tangential" in spec and "tangential-velocity" in spec:
        raise MmctlInputError("tangential", "give either [tangential] (position tracking) or [tangential-velocity], not both")
    allow_top = spec.get("allow_unstable", False)
    if not isinstance(allow_top, bool):
        raise MmctlInputError("allow_unstable", f"expected true or false, got {allow_top!r}")
    designs = []
    for name in SUBSYSTEMS:
        if name not in spec:
            continue
        table = spec[name]
        if not isinstance(table, dict):
            raise MmctlInputError(name, f"expected a table [{name}], got {type(table).__name__}")
        method = table.get("method")
        if method not in _METHOD_KEYS:
            raise MmctlInputError(f"{name}.method", f"expected one of {', '.join(_METHOD_KEYS)}, got {method!r}")
        extra_keys = set(table) - _METHOD_KEYS[method]
        if extra_keys:
            raise MmctlInputError(f"{name}.{sorted(extra_keys)[0]}", f"not a parameter of method {method!r}; expected {', '.join(sorted(_METHOD_KEYS[method] - {'method'}))}")
        try:
            designs.append(_design_table(name, method, table, allow_top))
        except MmctlInputError as exc:
            raise MmctlInputError(f"{name}.{exc.field}" if exc.field else name, exc.message) from None
    if not designs:
        raise MmctlInputError("spec", f"no subsystem table; expected some of {', '.join(SUBSYSTEMS)}")
    return designs


def _design_table(name, method, table, allow_top):
    box = table.get("box")
    if method == "poles":
        allow = table.get("allow_unstable", allow_top)
        if not isinstance(allow, bool):
            raise MmctlInputError("allow_unstable", f"expected true or false, got {allow!r}")
        if ("poles" in table) == ("zeta_wn" in table):
            raise MmctlInputError("poles", "give exactly one of poles or zeta_wn")
        if "zeta_wn" in table:
            zw = np.atleast_1d(np.asarray(table["zeta_wn"], dtype=object)).reshape(-1)
            if zw.size != 2:
                raise MmctlInputError("zeta_wn", f"expected [damping ratio, natural frequency], got {table['zeta_wn']!r}")
            poles = poles_from_damping(name, zw[0], zw[1])
        else:
            poles = table["poles"]
        return place_poles(name, poles, allow_unstable=allow, box=box)
    if method == "lqr":
        for key in ("Q", "R"):
            if key not in table:
                raise MmctlInputError(key, "required by method 'lqr'")
        return lqr_design(name, _numeric(table["Q"], "Q"), _numeric(table["R"], "R"), box=box)
    for key in ("vmax", "box"):
        if key not in table:
            raise MmctlInputError(key, "required by method 'lmi'")
    return lmi_design(name, _numeric(table["vmax"], "vmax"), _numeric(box, "box"),
                      solver=table.get("solver"), alpha_min=table.get("alpha_min"))


def _numeric(value, field):
    return _float_array(value, field)


# ----------------------------------------------------------------------------- check
def check_gains(gains: Gains, *, timing_kind: str | None = None, box: dict | None = None) -> list[Design]:
    """Poles and margins of the gains a scenario uses.

    Parameters
    ----------
    gains : Gains
    timing_kind : {"position", "velocity"}, optional
        The scenario's tangential law; checked against the number of entries of ``F_k``
        (2 for position tracking (3.22b), 1 for velocity tracking (3.23)).
    box : dict, optional
        Initial-error boxes by subsystem name (default all ones).

    Returns
    -------
    list of Design
        ``method == "given"``, for ``xi``, the tangential subsystem and ``zeta``.
    """
    if not isinstance(gains, Gains):
        raise MmctlInputError("gains", f"expected a Gains, got {type(gains).__name__}")
    tangential = gains.tangential_subsystem
    if timing_kind is not None:
        expected = {"position": "tangential", "velocity": "tangential-velocity"}.get(timing_kind)
        if expected is None:
            raise MmctlInputError("timing.kind", f"expected 'position' or 'velocity', got {timing_kind!r}")
        if expected != tangential:
            raise MmctlInputError("gains.F_k", f"{timing_kind} tracking needs {2 if expected == 'tangential' else 1} gain(s) in F_k, got {len(gains.F_k)}")
    box = box or {}
    return [analyze_gain(name, gains.matrix(name), method="given", box=box.get(name))
            for name in ("xi", tangential, "zeta")]
