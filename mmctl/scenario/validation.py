"""Validation of a raw scenario table: value checks, one parser per section, and
:func:`parse_scenario`, which fills in every default and names the field of any error.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mmctl.errors import MmctlInputError
from mmctl.scenario.schema import (
    ADAPTIVE_CONTROLLER_KINDS,
    CONTROLLER_KINDS,
    ESTIMATOR_KINDS,
    IMPLICIT_PATH_KINDS,
    PATH_KINDS,
    PE_PARAMETERS,
    PF1_LEVELS,
    PF1_VARIANTS,
    RADIUS_MODES,
    SIM_METHODS,
    TIMING_KINDS,
    ControllerSection,
    EstimatorSection,
    GainsSection,
    InitialSection,
    PathSection,
    RequirementsSection,
    RobotSection,
    Scenario,
    SensorSection,
    ActuatorsSection,
    SimSection,
    TimingSection,
    DEFAULT_MAX_RHS_EVALS,
    DEFAULT_DELAY_ORDER,
)

__all__ = ["parse_scenario", "check_toml_text", "check_raw_tree", "TOP_LEVEL_KEYS", "DEFAULT_GAINS", "MAX_MAGNITUDE",
           "MAX_T_FINAL", "MAX_DEPTH", "MAX_ENTRIES", "MAX_TEXT", "MAX_INTEGER"]


# --------------------------------------------------------------------------- limits
# What the maths can hold (issue 13): a number a scenario gives is a length, mass, angle,
# velocity, gain or time; the model multiplies such numbers (squares of lengths and
# velocities times masses, products of gains and states), so a magnitude above 1e6 would
# reach 1e24-1e36 in intermediate products and lose every digit to round-off (and 1e154
# overflows).  Structure is bounded before any recursion: nesting depth, entries per
# array, text size and integer size (TOML integers are 64-bit).

#: Largest magnitude of any number in a scenario.
MAX_MAGNITUDE = 1e6
#: Longest horizon ``sim.t_final`` [s] (about 11.6 days of simulated time).
MAX_T_FINAL = 1e6
#: Deepest nesting of arrays / inline tables in a scenario document.
MAX_DEPTH = 8
#: Most entries of one array (spline waypoints, Fourier coefficients, ...).
MAX_ENTRIES = 100_000
#: Largest scenario text [characters], and longest string value.
MAX_TEXT = 10_000_000
#: Largest integer magnitude (TOML integers are signed 64-bit).
MAX_INTEGER = 2**63 - 1
#: Smallest relative tolerance (SciPy raises anything below 100 machine epsilons to it, with a warning).
MIN_RTOL = 1e-13


def check_toml_text(text: str, filename: str) -> None:
    """Refuse a TOML text too large, nested deeper than :data:`MAX_DEPTH` or with an integer
    literal beyond 64 bits, *before* ``tomllib`` parses it (its parser recurses per nesting
    level and converts digit strings of any length).

    A small scanner: it skips strings (basic, literal, multi-line) and comments and counts
    ``[``/``{`` nesting inside values; a ``[`` that opens a table header is not a value.
    """
    if len(text) > MAX_TEXT:
        raise MmctlInputError(filename, f"the scenario text has {len(text)} characters; at most {MAX_TEXT} are read")
    depth = 0
    i, n = 0, len(text)
    line = 1
    at_line_start = True
    digits = 0
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
            at_line_start = True
            digits = 0
            i += 1
            continue
        if c in " \t\r":
            digits = 0
            i += 1
            continue
        if c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if c in "\"'":
            triple = text.startswith(c * 3, i)
            delim = c * 3 if triple else c
            j = i + len(delim)
            while j < n:
                if c == '"' and text[j] == "\\":
                    j += 2
                    continue
                if text.startswith(delim, j):
                    break
                if not triple and text[j] == "\n":
                    break
                if text[j] == "\n":
                    line += 1
                j += 1
            i = j + len(delim)
            at_line_start = False
            digits = 0
            continue
        if c in "[{":
            if at_line_start and depth == 0 and c == "[":
                # a table header [name] or [[name]]: skip to the end of the line
                j = text.find("\n", i)
                i = n if j < 0 else j
                continue
            depth += 1
            if depth > MAX_DEPTH:
                raise MmctlInputError(filename, f"arrays / inline tables nested deeper than {MAX_DEPTH} levels "
                                                f"(at line {line})")
        elif c in "]}":
            depth = max(depth - 1, 0)
        if c.isdigit():
            digits += 1
            if digits > 40:
                raise MmctlInputError(filename, f"a number with more than 40 digits at line {line}; numbers must "
                                                f"be within +-{MAX_MAGNITUDE:g} (integers: 64-bit)")
        elif c not in "_":
            digits = 0
        at_line_start = False
        i += 1


def check_raw_tree(value: Any, field: str, depth: int = 0) -> None:
    """Refuse a parsed value nested deeper than :data:`MAX_DEPTH`, with an array longer than
    :data:`MAX_ENTRIES`, a string longer than :data:`MAX_TEXT` or an integer beyond 64 bits
    (naming the field).  Iterative in depth: the recursion is bounded by :data:`MAX_DEPTH`.
    """
    if depth > MAX_DEPTH:
        raise MmctlInputError(field, f"nested deeper than {MAX_DEPTH} levels")
    if isinstance(value, bool):
        return
    if isinstance(value, int):
        if abs(value) > MAX_INTEGER:
            raise MmctlInputError(field, f"integer with {len(str(abs(value)))} digits is beyond 64 bits; numbers "
                                         f"must be within +-{MAX_MAGNITUDE:g}")
        return
    if isinstance(value, str):
        if len(value) > MAX_TEXT:
            raise MmctlInputError(field, f"string of {len(value)} characters; at most {MAX_TEXT}")
        return
    if isinstance(value, list):
        if len(value) > MAX_ENTRIES:
            raise MmctlInputError(field, f"array of {len(value)} entries; at most {MAX_ENTRIES}")
        for x in value:
            check_raw_tree(x, field, depth + 1)
        return
    if isinstance(value, dict):
        if len(value) > MAX_ENTRIES:
            raise MmctlInputError(field, f"table of {len(value)} keys; at most {MAX_ENTRIES}")
        for k, x in value.items():
            check_raw_tree(x, f"{field}.{k}" if field else str(k), depth + 1)


# --------------------------------------------------------------------------- value checks
# Each check takes (value, field) and returns the cleaned value or raises MmctlInputError.

_REQUIRED = object()


def _typename(value: Any) -> str:
    if isinstance(value, bool):
        return f"a boolean ({'true' if value else 'false'})"
    if isinstance(value, int):
        return f"an integer ({value})"
    if isinstance(value, float):
        return f"a float ({value!r})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, list):
        return f"an array of length {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__} ({value!r})"


def _number(value: Any, field: str, *, allow_inf: bool = False, bound: float = MAX_MAGNITUDE) -> float:
    # bool is an int subclass in Python but not a number in a scenario.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MmctlInputError(field, f"expected a number, got {_typename(value)}")
    if isinstance(value, int) and abs(value) > bound:
        raise MmctlInputError(field, f"magnitude must be <= {bound:g} (what the model's arithmetic holds), "
                                     f"got an integer with {len(str(abs(value)))} digits" if abs(value) > 10**20 else
                                     f"magnitude must be <= {bound:g} (what the model's arithmetic holds), got {value}")
    x = float(value)
    if math.isnan(x) or (math.isinf(x) and not allow_inf):
        raise MmctlInputError(field, f"must be finite, got {x!r}")
    if math.isfinite(x) and abs(x) > bound:
        raise MmctlInputError(field, f"magnitude must be <= {bound:g} (what the model's arithmetic holds), got {x:g}")
    return x


def _real(*, gt: float | None = None, ge: float | None = None, lt: float | None = None, le: float | None = None,
          allow_inf: bool = False, bound: float = MAX_MAGNITUDE) -> Callable[[Any, str], float]:
    """A check for a float within bounds (ints accepted, bools and NaN refused, ``|x| <= bound``)."""

    def check(value: Any, field: str) -> float:
        x = _number(value, field, allow_inf=allow_inf, bound=bound)
        if gt is not None and not x > gt:
            raise MmctlInputError(field, f"must be > {gt:g}, got {x!r}")
        if ge is not None and not x >= ge:
            raise MmctlInputError(field, f"must be >= {ge:g}, got {x!r}")
        if lt is not None and not x < lt:
            raise MmctlInputError(field, f"must be < {lt:g}, got {x!r}")
        if le is not None and not x <= le:
            raise MmctlInputError(field, f"must be <= {le:g}, got {x!r}")
        return x

    return check


def _vector(n: int | None = None, *, min_len: int = 1) -> Callable[[Any, str], tuple[float, ...]]:
    """A check for a list of finite floats, of length ``n`` (or at least ``min_len``)."""

    def check(value: Any, field: str) -> tuple[float, ...]:
        if not isinstance(value, list):
            expected = f"an array of {n} numbers" if n is not None else "an array of numbers"
            raise MmctlInputError(field, f"expected {expected}, got {_typename(value)}")
        if n is not None and len(value) != n:
            raise MmctlInputError(field, f"expected {n} entries, got {len(value)}")
        if len(value) < min_len:
            raise MmctlInputError(field, f"expected at least {min_len} entries, got {len(value)}")
        out = []
        for i, x in enumerate(value):
            try:
                out.append(_number(x, field))
            except MmctlInputError as exc:
                raise MmctlInputError(field, f"entry {i}: {exc.message}") from None
        return tuple(out)

    return check


def _matrix(rows: int | None, cols: int | None, *, min_rows: int = 1) -> Callable[[Any, str], tuple]:
    """A check for a list of equal-length lists of finite floats."""

    def check(value: Any, field: str) -> tuple[tuple[float, ...], ...]:
        if not isinstance(value, list) or not all(isinstance(row, list) for row in value):
            raise MmctlInputError(field, f"expected an array of arrays of numbers, got {_typename(value)}")
        if rows is not None and len(value) != rows:
            raise MmctlInputError(field, f"expected {rows} rows, got {len(value)}")
        if len(value) < min_rows:
            raise MmctlInputError(field, f"expected at least {min_rows} rows, got {len(value)}")
        out = tuple(_vector()(row, field) for row in value)
        widths = {len(row) for row in out}
        if cols is not None and widths != {cols}:
            raise MmctlInputError(field, f"expected {cols} entries in every row, got {sorted(widths)}")
        if len(widths) > 1:
            raise MmctlInputError(field, f"rows have different lengths {sorted(widths)}")
        return out

    return check


def _choice(choices: Sequence[str]) -> Callable[[Any, str], str]:
    def check(value: Any, field: str) -> str:
        if not isinstance(value, str):
            raise MmctlInputError(field, f"expected a string (one of {', '.join(choices)}), got {_typename(value)}")
        if value not in choices:
            raise MmctlInputError(field, f"unknown value {value!r}; expected one of {', '.join(choices)}")
        return value

    return check


def _string(value: Any, field: str) -> str:
    if not isinstance(value, str):
        raise MmctlInputError(field, f"expected a string, got {_typename(value)}")
    return value


def _name(value: Any, field: str) -> str:
    value = _string(value, field)
    if not value.strip():
        raise MmctlInputError(field, "must not be empty")
    return value


def _boolean(value: Any, field: str) -> bool:
    if not isinstance(value, bool):
        raise MmctlInputError(field, f"expected a boolean (true or false), got {_typename(value)}")
    return value


def _scalar_or_vector(value: Any, field: str) -> tuple[float, ...]:
    """A bare number (one entry) or a list of numbers."""
    if isinstance(value, list):
        return _vector()(value, field)
    return (_number(value, field),)


def _zeta_gain(value: Any, field: str) -> tuple:
    """``[k0, k1]`` (per pair) or a 2x4 matrix, see ``mmctl.control.linear.zeta_gain_matrix``."""
    if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
        return _matrix(2, 4)(value, field)
    if isinstance(value, list):
        if len(value) != 2:
            raise MmctlInputError(
                field, f"expected 2 entries [k0, k1] (gains on each pair (y, dy)) or a 2x4 matrix, got {len(value)} entries"
            )
        return _vector(2)(value, field)
    raise MmctlInputError(field, f"expected 2 entries [k0, k1] or a 2x4 matrix, got {_typename(value)}")


# --------------------------------------------------------------------------- table checks


@dataclass(frozen=True)
class _Key:
    """One key of a table: its check and its default (``_REQUIRED`` or ``None`` = no default)."""

    check: Callable[[Any, str], Any]
    default: Any = None


def _as_table(raw: Any, field: str) -> dict:
    if not isinstance(raw, dict):
        raise MmctlInputError(field, f"expected a table [{field}], got {_typename(raw)}")
    return raw


def _check_keys(raw: dict, field: str, allowed: Sequence[str]) -> None:
    """Refuse keys outside ``allowed``, naming the table and the allowed keys."""
    for key in raw:
        if key not in allowed:
            where = f"[{field}]" if field else "the top level"
            raise MmctlInputError(
                f"{field}.{key}" if field else key,
                f"unknown key in {where} (allowed: {', '.join(allowed)})",
            )


def _table(raw: Any, field: str, keys: Mapping[str, _Key], *, check_unknown: bool = True) -> dict[str, Any]:
    """Check a table against ``keys``; returns ``{key: cleaned value or default}``."""
    raw = _as_table(raw, field)
    if check_unknown:
        _check_keys(raw, field, list(keys))
    out: dict[str, Any] = {}
    for name, key in keys.items():
        dotted = f"{field}.{name}"
        if name in raw:
            out[name] = key.check(raw[name], dotted)
        elif key.default is _REQUIRED:
            raise MmctlInputError(dotted, f"missing required key in [{field}]")
        else:
            out[name] = key.default
    return out


# --------------------------------------------------------------------------- sections
# Each parser takes (raw table or None if absent, field, context) where ``context``
# holds the sections parsed before it (and ``"base_dir"``), and returns the dataclass.

_POSITIVE = _real(gt=0.0)

_ROBOT_KEYS = {f.name: _Key(_POSITIVE, f.default) for f in dataclasses.fields(RobotSection)}


def _parse_robot(raw: Any, field: str, ctx: dict) -> RobotSection:
    return RobotSection(**_table({} if raw is None else raw, field, _ROBOT_KEYS))


def _parse_controller_robot(raw: Any, field: str, ctx: dict) -> RobotSection:
    # Missing keys take the (final, post-override) [robot] values: the nominal model
    # matches the plant unless a mismatch is asked for.
    robot: RobotSection = ctx["robot"]
    keys = {name: _Key(_POSITIVE, getattr(robot, name)) for name in _ROBOT_KEYS}
    return RobotSection(**_table({} if raw is None else raw, field, keys))


_PATH_KEYS: dict[str, _Key] = {
    "radius": _Key(_POSITIVE, _REQUIRED),
    "center": _Key(_vector(2), (0.0, 0.0)),
    "a": _Key(_POSITIVE, _REQUIRED),
    "b": _Key(_POSITIVE, _REQUIRED),
    "angle": _Key(_real(), 0.0),
    "waypoints": _Key(_matrix(None, 2, min_rows=4)),
    "file": _Key(_string),
    "x_cos": _Key(_vector(), _REQUIRED),
    "x_sin": _Key(_vector(), _REQUIRED),
    "y_cos": _Key(_vector(), _REQUIRED),
    "y_sin": _Key(_vector(), _REQUIRED),
}


def _read_waypoint_csv(path: Path, field: str) -> None:
    """Check a spline CSV file: header ``x,y`` then at least 4 rows of finite numbers."""
    if not path.is_file():
        raise MmctlInputError(field, f"spline file {str(path)!r} does not exist")
    try:
        with path.open(newline="") as fh:
            rows = [row for row in csv.reader(fh) if row and any(c.strip() for c in row)]
    except (OSError, UnicodeDecodeError) as exc:
        raise MmctlInputError(field, f"cannot read spline file {str(path)!r}: {exc}") from None
    if not rows or [c.strip() for c in rows[0]] != ["x", "y"]:
        raise MmctlInputError(field, f"spline file {str(path)!r} must start with the header 'x,y'")
    for lineno, row in enumerate(rows[1:], start=2):
        try:
            values = [float(c) for c in row]
        except ValueError:
            values = []
        if len(values) != 2 or not all(math.isfinite(v) for v in values):
            raise MmctlInputError(field, f"spline file {str(path)!r}, row {lineno}: expected two finite numbers, got {row}")
        if any(abs(v) > MAX_MAGNITUDE for v in values):
            raise MmctlInputError(field, f"spline file {str(path)!r}, row {lineno}: magnitude must be <= {MAX_MAGNITUDE:g} "
                                         f"(what the model's arithmetic holds), got {row}")
        if lineno > MAX_ENTRIES:
            raise MmctlInputError(field, f"spline file {str(path)!r} has more than {MAX_ENTRIES} points")
    if len(rows) - 1 < 4:
        raise MmctlInputError(field, f"spline file {str(path)!r} has {len(rows) - 1} points; at least 4 are needed")


def _parse_path(raw: Any, field: str, ctx: dict) -> PathSection:
    if raw is None:
        raise MmctlInputError(field, "missing required table [path]")
    raw = _as_table(raw, field)
    if "kind" not in raw:
        raise MmctlInputError(f"{field}.kind", f"missing required key (one of {', '.join(PATH_KINDS)})")
    kind = _choice(tuple(PATH_KINDS))(raw["kind"], f"{field}.kind")
    allowed = ("kind", *PATH_KINDS[kind])
    for key in raw:
        if key not in allowed:
            if key in _PATH_KEYS:
                message = f"not a key of a {kind} path (allowed: {', '.join(allowed)})"
            else:
                message = f"unknown key in [{field}] (allowed for a {kind} path: {', '.join(allowed)})"
            raise MmctlInputError(f"{field}.{key}", message)
    values = _table(raw, field, {name: _PATH_KEYS[name] for name in PATH_KINDS[kind]}, check_unknown=False)
    if kind == "spline":
        given = [k for k in ("waypoints", "file") if values[k] is not None]
        if len(given) != 1:
            raise MmctlInputError(
                f"{field}.{given[-1] if given else 'waypoints'}",
                "a spline path takes exactly one of waypoints or file"
                + (" (both were given)" if given else " (neither was given)"),
            )
        if values["file"] is not None:
            base = Path(ctx["base_dir"]) if ctx.get("base_dir") is not None else Path.cwd()
            resolved = (base / Path(values["file"]).expanduser()).resolve()
            _read_waypoint_csv(resolved, f"{field}.file")
            values["file"] = str(resolved)
    if kind == "fourier":
        lengths = {name: len(values[name]) for name in PATH_KINDS[kind]}
        if len(set(lengths.values())) > 1:
            shown = ", ".join(f"{k}: {n}" for k, n in lengths.items())
            raise MmctlInputError(f"{field}.x_sin", f"Fourier coefficient lists must have equal lengths, got {shown}")
    return PathSection(kind=kind, **values)


def _parse_controller(raw: Any, field: str, ctx: dict) -> ControllerSection:
    if raw is None:
        raise MmctlInputError(field, "missing required table [controller] (kind = \"pf1\" or \"pf2\")")
    values = _table(
        raw,
        field,
        {"kind": _Key(_choice(CONTROLLER_KINDS), _REQUIRED), "variant": _Key(_choice(PF1_VARIANTS)),
         "level": _Key(_choice(PF1_LEVELS))},
    )
    path: PathSection = ctx["path"]
    if values["kind"] in ADAPTIVE_CONTROLLER_KINDS:
        for key in ("variant", "level"):
            if values[key] is not None:
                raise MmctlInputError(
                    f"{field}.{key}",
                    f"only for pf1; {values['kind']} uses the circle output of the estimated circle (Ch. 4), remove {key}",
                )
        return ControllerSection(kind=values["kind"])
    if values["kind"] == "pf2":
        for key in ("variant", "level"):
            if values[key] is not None:
                raise MmctlInputError(
                    f"{field}.{key}",
                    f"only for pf1; pf2 uses the osculating circle of the closest point (Sec. 3.4), remove {key}",
                )
        return ControllerSection(kind="pf2")
    variant = values["variant"] or "exact"
    level = values["level"] or ("implicit" if path.kind in IMPLICIT_PATH_KINDS else "distance")
    if level == "implicit" and path.kind not in IMPLICIT_PATH_KINDS:
        raise MmctlInputError(
            f"{field}.level",
            f"'implicit' needs a path with a closed-form implicit function s (circle, Eq. (3.25); "
            f"ellipse, Eq. (3.28)); a {path.kind} path has none, use level = \"distance\"",
        )
    return ControllerSection(kind="pf1", variant=variant, level=level)


_TIMING_KEYS = {
    "kind": _Key(_choice(TIMING_KINDS), "velocity"),
    "S": _Key(_matrix(None, None)),
    "Q": _Key(_vector()),
    "w0": _Key(_vector()),
    "eta2_ref": _Key(_real()),
}


def _parse_timing(raw: Any, field: str, ctx: dict) -> TimingSection:
    if raw is None:
        # Default: constant unit reference eta2_ref = 1, Eq. (3.33).
        timing = TimingSection(kind="velocity", S=((0.0,),), Q=(1.0,), w0=(1.0,))
    else:
        values = _table(raw, field, _TIMING_KEYS)
        kind = values["kind"]
        exo = [k for k in ("S", "Q", "w0") if values[k] is not None]
        if values["eta2_ref"] is not None:
            if kind == "position":
                raise MmctlInputError(f"{field}.eta2_ref", "only for velocity timing; position timing takes S, Q and w0 (Eq. (3.6))")
            if exo:
                raise MmctlInputError(
                    f"{field}.eta2_ref", f"give either eta2_ref or S, Q and w0, not both (got eta2_ref and {', '.join(exo)})"
                )
            # Eq. (3.33): constant reference, w' = 0, eta2_ref = w.
            timing = TimingSection(kind="velocity", S=((0.0,),), Q=(1.0,), w0=(values["eta2_ref"],))
        elif not exo and kind == "velocity":
            timing = TimingSection(kind="velocity", S=((0.0,),), Q=(1.0,), w0=(1.0,))
        else:
            for k in ("S", "Q", "w0"):
                if values[k] is None:
                    raise MmctlInputError(f"{field}.{k}", f"missing: {kind} timing needs S, Q and w0"
                                          + (" (or eta2_ref alone)" if kind == "velocity" else ""))
            S, Q, w0 = values["S"], values["Q"], values["w0"]
            r = len(S)
            if any(len(row) != r for row in S):
                raise MmctlInputError(f"{field}.S", f"must be square, got {r}x{len(S[0])}")
            if len(Q) != r:
                raise MmctlInputError(f"{field}.Q", f"expected {r} entries to match S ({r}x{r}), got {len(Q)}")
            if len(w0) != r:
                raise MmctlInputError(f"{field}.w0", f"expected {r} entries to match S ({r}x{r}), got {len(w0)}")
            timing = TimingSection(kind=kind, S=S, Q=Q, w0=w0)
    controller: ControllerSection = ctx["controller"]
    if controller.kind in ADAPTIVE_CONTROLLER_KINDS and timing.kind != "velocity":
        raise MmctlInputError(
            f"{field}.kind",
            f"controller {controller.kind} requires velocity timing: it tracks eta2_ref by (4.16)/(4.26); got position timing",
        )
    if controller.kind == "pf2" and timing.kind != "velocity":
        raise MmctlInputError(
            f"{field}.kind",
            "controller pf2 requires velocity timing: its reference is eta2_ref * kappa(lambda*) "
            "(Sec. 3.4, Eq. (3.39)); got position timing",
        )
    return timing


#: The thesis's gains with their signs (ERRATA), Sec. 3.3.1 and Eq. (3.41).
DEFAULT_GAINS = {
    "F_t": (-25.0, -10.0),
    "F_k": {"position": (-12.0, -7.0), "velocity": (-28.0,)},
    "F_zeta": (-9.0, -6.0),
}


def _parse_gains(raw: Any, field: str, ctx: dict) -> GainsSection:
    timing: TimingSection = ctx["timing"]
    values = _table(
        {} if raw is None else raw,
        field,
        {
            "F_t": _Key(_vector(2), DEFAULT_GAINS["F_t"]),
            "F_k": _Key(_scalar_or_vector, DEFAULT_GAINS["F_k"][timing.kind]),
            "F_zeta": _Key(_zeta_gain, DEFAULT_GAINS["F_zeta"]),
            "allow_unstable": _Key(_boolean, False),
        },
    )
    expected = 2 if timing.kind == "position" else 1
    if len(values["F_k"]) != expected:
        law = "e = (e1, de1), Eq. (3.22b)" if expected == 2 else "eta2 - eta2_ref, Eq. (3.23)"
        raise MmctlInputError(
            f"{field}.F_k",
            f"{timing.kind} timing expects {expected} entr{'ies' if expected == 2 else 'y'} (the gain on {law}), "
            f"got {len(values['F_k'])}",
        )
    return GainsSection(**values)


_INITIAL_KEYS = {"q": _Key(_vector(5), _REQUIRED), "v": _Key(_vector(4), (0.0, 0.0, 0.0, 0.0))}


def _parse_initial(raw: Any, field: str, ctx: dict) -> InitialSection:
    if raw is None:
        raise MmctlInputError(field, "missing required table [initial] (q = [theta1, theta2, xb, yb, thetah])")
    return InitialSection(**_table(raw, field, _INITIAL_KEYS))


_SIM_KEYS = {
    "t_final": _Key(_real(gt=0.0, le=MAX_T_FINAL), 20.0),
    "method": _Key(_choice(SIM_METHODS), "DOP853"),
    "rtol": _Key(_real(gt=0.0, ge=MIN_RTOL, lt=1.0), 1e-9),
    "atol": _Key(_POSITIVE, 1e-10),
    "max_step": _Key(_real(gt=0.0, allow_inf=True), math.inf),
    "dt_output": _Key(_POSITIVE, 0.01),
    "det_min": _Key(_real(ge=0.0), 1e-3),
    "margin_min": _Key(_real(ge=0.0), 1e-3),
    "max_rhs_evals": _Key(lambda v, f: _integer(ge=1, le=10**12)(v, f)),
    "max_wall_time": _Key(_real(gt=0.0, le=MAX_T_FINAL)),
}


def _parse_sim(raw: Any, field: str, ctx: dict) -> SimSection:
    values = _table({} if raw is None else raw, field, _SIM_KEYS)
    if values["dt_output"] > values["t_final"]:
        raise MmctlInputError(
            f"{field}.dt_output", f"must be <= t_final ({values['t_final']!r}), got {values['dt_output']!r}"
        )
    budget = values["max_rhs_evals"] or DEFAULT_MAX_RHS_EVALS
    steps = values["t_final"] / values["max_step"]
    if steps > budget:
        # every step evaluates the vector field at least once
        raise MmctlInputError(
            f"{field}.max_step",
            f"t_final / max_step = {steps:.3g} steps exceed the evaluation budget sim.max_rhs_evals = {budget:g} "
            "(each step takes at least one evaluation); raise max_step or sim.max_rhs_evals",
        )
    return SimSection(**values)


def _integer(*, ge: int, le: int = MAX_INTEGER) -> Callable[[Any, str], int]:
    def check(value: Any, field: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise MmctlInputError(field, f"expected an integer, got {_typename(value)}")
        if value < ge:
            raise MmctlInputError(field, f"must be >= {ge}, got {value}")
        if value > le:
            raise MmctlInputError(field, f"must be <= {le}, got {value if value < 10**20 else 'a larger integer'}")
        return value

    return check


def _gain_3x3(value: Any, field: str) -> tuple[tuple[float, ...], ...]:
    """A number (gamma I), 3 diagonal entries or a symmetric positive definite 3x3 matrix."""
    if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
        G = [list(row) for row in _matrix(3, 3)(value, field)]
    elif isinstance(value, list):
        d = _vector(3)(value, field)
        G = [[d[i] if i == j else 0.0 for j in range(3)] for i in range(3)]
    else:
        g = _number(value, field)
        G = [[g if i == j else 0.0 for j in range(3)] for i in range(3)]
    if any(G[i][j] != G[j][i] for i in range(3) for j in range(3)):
        raise MmctlInputError(field, "must be symmetric")
    # Sylvester's criterion: the leading principal minors are positive
    m1 = G[0][0]
    m2 = G[0][0] * G[1][1] - G[0][1] * G[1][0]
    m3 = (G[0][0] * (G[1][1] * G[2][2] - G[1][2] * G[2][1]) - G[0][1] * (G[1][0] * G[2][2] - G[1][2] * G[2][0])
          + G[0][2] * (G[1][0] * G[2][1] - G[1][1] * G[2][0]))
    if not (m1 > 0 and m2 > 0 and m3 > 0):
        raise MmctlInputError(field, "must be positive definite (Gamma = Gamma^T > 0, Eq. (4.11))")
    return tuple(tuple(row) for row in G)


#: Keys of [estimator] and the estimator kinds that take each (None: every kind).
_ESTIMATOR_KEYS: dict[str, tuple[_Key, tuple[str, ...] | None]] = {
    "kind": (_Key(_choice(ESTIMATOR_KINDS), "gradient"), None),
    "omega0": (_Key(_vector(3), _REQUIRED), None),
    "beta": (_Key(_POSITIVE, 0.8), None),
    "radius": (_Key(_choice(RADIUS_MODES), "estimated"), None),
    "gamma": (_Key(_gain_3x3, 20.0), ("gradient", "projection")),
    "r_min": (_Key(_POSITIVE, 0.1), ("projection",)),
    "p0": (_Key(_POSITIVE, 100.0), ("least-squares",)),
    "forgetting": (_Key(_real(ge=0.0), 0.1), ("least-squares",)),
    "p_max": (_Key(_POSITIVE, 1.0e4), ("least-squares",)),
}


def _parse_estimator(raw: Any, field: str, ctx: dict) -> EstimatorSection | None:
    controller: ControllerSection = ctx["controller"]
    if controller.kind not in ADAPTIVE_CONTROLLER_KINDS:
        if raw is not None:
            raise MmctlInputError(field, f"[estimator] is only for the adaptive controllers ({', '.join(ADAPTIVE_CONTROLLER_KINDS)}); "
                                  f"controller.kind is {controller.kind!r}")
        return None
    if raw is None:
        raise MmctlInputError(field, f"missing required table [estimator] for controller {controller.kind} (omega0 = [r, c1, c2], ...)")
    raw = _as_table(raw, field)
    _check_keys(raw, field, list(_ESTIMATOR_KEYS))
    kind = _ESTIMATOR_KEYS["kind"][0].check(raw["kind"], f"{field}.kind") if "kind" in raw else "gradient"
    keys = {}
    for name, (key, kinds) in _ESTIMATOR_KEYS.items():
        if kinds is None or kind in kinds:
            keys[name] = key
        elif name in raw:
            raise MmctlInputError(f"{field}.{name}", f"not a key of a {kind} estimator (it is for: {', '.join(kinds)})")
    values = _table(raw, field, keys, check_unknown=False)
    if "gamma" in values and not isinstance(values["gamma"], tuple):
        values["gamma"] = _gain_3x3(values["gamma"], f"{field}.gamma")
    if not values["omega0"][0] > 0:
        raise MmctlInputError(f"{field}.omega0", f"r_hat(0) = {values['omega0'][0]!r} must be > 0 (the estimated "
                                                 "curvature is 1 / r_hat, Sec. 4.2.1)")
    if kind == "projection" and values["omega0"][0] < values["r_min"]:
        raise MmctlInputError(f"{field}.omega0", f"r_hat(0) = {values['omega0'][0]!r} is below r_min = {values['r_min']!r}")
    if kind == "least-squares" and values["p_max"] < values["p0"]:
        raise MmctlInputError(f"{field}.p_max", f"must be >= p0 = {values['p0']!r}, got {values['p_max']!r}")
    return EstimatorSection(**values)


_SENSOR_KEYS = {
    "noise_std": _Key(_real(ge=0.0), 0.0),
    "rate_noise_std": _Key(_real(ge=0.0), 0.0),
    "hold": _Key(_real(ge=0.0), 0.0),
    "noise_dt": _Key(_POSITIVE, 0.01),
    "seed": _Key(_integer(ge=0), 0),
}


#: Most hold intervals (t_final / sensor.hold) and noise samples (t_final / sensor.noise_dt) of a run.
MAX_SENSOR_SAMPLES = 10_000_000


def _parse_sensor(raw: Any, field: str, ctx: dict) -> SensorSection | None:
    controller: ControllerSection = ctx["controller"]
    if controller.kind not in ADAPTIVE_CONTROLLER_KINDS:
        if raw is not None:
            raise MmctlInputError(field, f"[sensor] is only for the adaptive controllers ({', '.join(ADAPTIVE_CONTROLLER_KINDS)}); "
                                  f"controller.kind is {controller.kind!r}")
        return None
    sensor = SensorSection(**_table({} if raw is None else raw, field, _SENSOR_KEYS))
    t_final = ctx["sim"].t_final
    for name in ("hold", "noise_dt"):
        step = getattr(sensor, name)
        if step > 0 and t_final / step > MAX_SENSOR_SAMPLES:
            raise MmctlInputError(f"{field}.{name}", f"t_final / {name} = {t_final / step:.3g} samples exceed "
                                                     f"{MAX_SENSOR_SAMPLES:g}; raise {name} or shorten sim.t_final")
    return sensor


def _max_abs_u(value: Any, field: str) -> tuple[float, ...]:
    """A positive bound for every input, or 4 bounds (one per input)."""
    values = _scalar_or_vector(value, field)
    if len(values) not in (1, 4):
        raise MmctlInputError(field, f"expected a number or 4 entries (one per input u1..u4), got {len(values)} entries")
    for x in values:
        if not x > 0:
            raise MmctlInputError(field, f"bounds must be > 0, got {x!r}")
    return values


def _pe_parameters(value: Any, field: str) -> tuple[str, ...]:
    """``true`` (all of r, c1, c2), ``false`` (none) or a list of parameter names."""
    if isinstance(value, bool):
        return PE_PARAMETERS if value else ()
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise MmctlInputError(field, f"expected true, false or a list of {', '.join(map(repr, PE_PARAMETERS))}, got {_typename(value)}")
    for v in value:
        if v not in PE_PARAMETERS:
            raise MmctlInputError(field, f"unknown parameter {v!r}; expected some of {', '.join(PE_PARAMETERS)}")
    return tuple(p for p in PE_PARAMETERS if p in value)


_REQUIREMENT_KEYS = {
    "completed": _Key(_boolean, True),
    "settling_time": _Key(_POSITIVE),
    "distance_band": _Key(_POSITIVE, 0.01),
    "max_abs_u": _Key(_max_abs_u),
    "min_singular_distance": _Key(_real(ge=0.0), 0.05),
    "min_disk_margin": _Key(_real(ge=0.0), 0.5),
    "orbit_stable": _Key(_boolean, False),
    "persistently_excited": _Key(_pe_parameters, ()),
    "min_gain_margin": _Key(_real(gt=1.0)),
    "min_offset_distance": _Key(_real(gt=0.0)),
    "min_offset_heading": _Key(_real(gt=0.0, le=math.pi)),
    "min_delay_margin": _Key(_real(gt=0.0, le=100.0)),
}


def _parse_requirements(raw: Any, field: str, ctx: dict) -> RequirementsSection | None:
    if raw is None:
        return None
    req = RequirementsSection(**_table(raw, field, _REQUIREMENT_KEYS))
    controller: ControllerSection = ctx["controller"]
    if req.persistently_excited and controller.kind not in ADAPTIVE_CONTROLLER_KINDS:
        raise MmctlInputError(
            f"{field}.persistently_excited",
            f"only for the adaptive controllers ({', '.join(ADAPTIVE_CONTROLLER_KINDS)}); controller.kind is {controller.kind!r}",
        )
    # every key at its default means the same as no table: store None (hash unchanged)
    return None if req == RequirementsSection() else req


def _per_input(value: Any, field: str, *, allow_inf: bool, what: str, hint: str) -> tuple[float, ...]:
    """One value > 0 for every input (4 entries) from a number or 4 entries.

    Parameters
    ----------
    value : Any
        The raw value: a number (the same for all four inputs) or a list of 4 numbers.
    field : str
        The dotted key, named by every error.
    allow_inf : bool
        Whether an entry may be ``inf``.
    what, hint : str
        The plural noun and the parenthesised hint of the "must be > 0" message
        (e.g. ``"limits"``, ``"inf: none"``).

    Returns
    -------
    tuple of float, shape (4,)

    Raises
    ------
    MmctlInputError
        One line naming ``field`` (and the entry for a list).
    """
    items = value if isinstance(value, list) else [value]
    if len(items) not in (1, 4):
        raise MmctlInputError(field, f"expected a number or 4 entries (one per input u1..u4), got {len(items)} entries")
    values = []
    for i, x in enumerate(items):
        where = f"entry {i}: " if isinstance(value, list) else ""
        try:
            v = _number(x, field, allow_inf=allow_inf)
        except MmctlInputError as exc:
            raise MmctlInputError(field, where + exc.message) from None
        if not v > 0:
            raise MmctlInputError(field, f"{where}{what} must be > 0 ({hint}), got {x!r}")
        values.append(v)
    return tuple(values) * 4 if len(values) == 1 else tuple(values)


def _actuator_limit(value: Any, field: str) -> tuple[float, ...]:
    """A limit for every input (4 entries) from a number or 4 entries, each > 0; ``inf``: that input is not limited."""
    return _per_input(value, field, allow_inf=True, what="limits", hint="inf: none")


def _actuator_gain(value: Any, field: str) -> tuple[float, ...] | None:
    """The input gain of every input (4 entries) from a number or 4 entries, each > 0 and finite;
    all four equal to 1 (the default) is stored as ``None`` (omitted from the TOML, hash unchanged)."""
    gains = _per_input(value, field, allow_inf=False, what="gains", hint="1: nominal")
    return None if gains == (1.0,) * 4 else gains


def _actuator_delay(value: Any, field: str) -> float | None:
    """A pure input delay [s], >= 0 and finite (at most 100 s); 0 (the default) is stored as ``None``."""
    d = _real(ge=0.0, le=100.0)(value, field)
    return None if d == 0.0 else d


def _actuator_delay_order(value: Any, field: str) -> int | None:
    """The Padé order of the delay, an integer in 1..32; the default 8 is stored as ``None``."""
    n = _integer(ge=1, le=32)(value, field)
    return None if n == DEFAULT_DELAY_ORDER else n


_ACTUATOR_KEYS = {
    "u_max": _Key(_actuator_limit, (math.inf,) * 4),
    "rate_max": _Key(_actuator_limit, (math.inf,) * 4),
    "rate_bandwidth": _Key(_POSITIVE, ActuatorsSection.rate_bandwidth),
    "gain": _Key(_actuator_gain),
    "delay": _Key(_actuator_delay),
    "delay_order": _Key(_actuator_delay_order),
}


def _parse_actuators(raw: Any, field: str, ctx: dict) -> ActuatorsSection | None:
    if raw is None:
        return None
    act = ActuatorsSection(**_table(raw, field, _ACTUATOR_KEYS))
    controller: ControllerSection = ctx["controller"]
    if controller.kind in ADAPTIVE_CONTROLLER_KINDS:
        raise MmctlInputError(field, f"[actuators] is only for PF1/PF2 loops; controller.kind is {controller.kind!r}")
    # no limit on any input means the same as no table: store None (hash unchanged)
    return None if act == ActuatorsSection() else act


@dataclass(frozen=True)
class _Section:
    """A table of the scenario: its parser and the keys it may hold (for overrides)."""

    parse: Callable[[Any, str, dict], Any]
    keys: tuple[str, ...]


#: Sections in dependency order (a parser sees the sections parsed before it).
_SECTIONS: dict[str, _Section] = {
    "robot": _Section(_parse_robot, tuple(_ROBOT_KEYS)),
    "controller_robot": _Section(_parse_controller_robot, tuple(_ROBOT_KEYS)),
    "path": _Section(_parse_path, ("kind", *_PATH_KEYS)),
    "controller": _Section(_parse_controller, ("kind", "variant", "level")),
    "timing": _Section(_parse_timing, tuple(_TIMING_KEYS)),
    "gains": _Section(_parse_gains, ("F_t", "F_k", "F_zeta", "allow_unstable")),
    "initial": _Section(_parse_initial, tuple(_INITIAL_KEYS)),
    "sim": _Section(_parse_sim, tuple(_SIM_KEYS)),
    "estimator": _Section(_parse_estimator, tuple(_ESTIMATOR_KEYS)),
    "sensor": _Section(_parse_sensor, tuple(_SENSOR_KEYS)),
    "requirements": _Section(_parse_requirements, tuple(_REQUIREMENT_KEYS)),
    "actuators": _Section(_parse_actuators, tuple(_ACTUATOR_KEYS)),
}

#: Top-level scalar keys: check and default.
_SCALARS: dict[str, _Key] = {
    "name": _Key(_name, _REQUIRED),
    "description": _Key(_string, ""),
    "notes": _Key(_string, ""),
}

TOP_LEVEL_KEYS = ("name", "description", "notes", *_SECTIONS)


def parse_scenario(data: Mapping[str, Any], *, source: str = "<dict>", base_dir: str | Path | None = None) -> Scenario:
    """Validate a raw scenario (a dict as ``tomllib`` returns it) into a :class:`Scenario`.

    Parameters
    ----------
    data : mapping
        The raw scenario.  Not modified.
    source : str, optional
        Where it came from; stored in ``Scenario.source``.
    base_dir : str or Path, optional
        Directory against which a relative ``path.file`` is resolved (default: the
        current directory).

    Returns
    -------
    Scenario

    Raises
    ------
    MmctlInputError
        With ``field`` the dotted key at fault (e.g. ``"path.radius"``).
    """
    if not isinstance(data, Mapping):
        raise MmctlInputError("", f"a scenario must be a table, got {_typename(data)}")
    data = dict(data)
    check_raw_tree(data, "")
    _check_keys(data, "", TOP_LEVEL_KEYS)
    out: dict[str, Any] = {}
    for name, key in _SCALARS.items():
        if name in data:
            out[name] = key.check(data[name], name)
        elif key.default is _REQUIRED:
            raise MmctlInputError(name, "missing required top-level key")
        else:
            out[name] = key.default
    ctx: dict[str, Any] = {"base_dir": base_dir}
    for name, section in _SECTIONS.items():
        ctx[name] = section.parse(data.get(name), name, ctx)
        out[name] = ctx[name]
    return Scenario(**out, source=source)
