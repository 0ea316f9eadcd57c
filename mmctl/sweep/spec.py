"""Sweep files: one TOML file describes a family of scenarios (a sweep or a Monte Carlo study).

Schema (defaults in parentheses; ``*`` = required)::

    name (file stem)  description ("")  notes ("")
    base*               a bundled scenario name or a scenario file (relative to the sweep file)
    mode ("grid")       "grid" (Cartesian product of the axes) | "random" | "lhs" (Latin hypercube)
    n                   number of members ("random", "lhs"; required there, refused for "grid")
    seed (0)            seed of the sampled modes (integer >= 0)
    analyses (["simulate"])   per-member analyses: "simulate" (always), "orbit" (Floquet exponents, verdict),
                        "gains" (poles and margins of the member's linear subsystems, as mmctl gains --check) and
                        "margins" (the orbit's nonlinear all-channel input gain and input delay margins: ~20 s a member)
    metrics (all)       which metrics of metrics.csv to keep (status and reason are always kept)
    chunk_size (auto)   members per chunk (auto: enough members for >= 0.1 s of work)
    route ("auto")      "auto": the compiled ensemble integrator (mmctl.engine) for the members it covers,
                        single runs for the others; "single": single runs only (mmctl simulate's route)
    [set]               overrides applied to the base before the axes (as ``--set``), e.g.
                        ``"sim.t_final" = 5.0`` or ``[set.sim] t_final = 5.0``
    [[axis]]*           one or more; each has
        field | fields* a numeric scenario field ("robot.l1", "controller_robot.mb", "gains.F_t[0]",
                        "initial.q[2]", "timing.eta2_ref", "sensor.seed"); ``fields = [...]``
                        sets several fields to the same value (e.g. robot.l1 and robot.l2)
        name (field)    the column name of the axis in members.csv
        values | linspace = [start, stop, n] | logspace = [start, stop, n] (geometric, start, stop > 0)
               | distribution = "uniform" (low, high) | "normal" (mean, std)
                               | "lognormal" (median, sigma: of log) | "integers" (low, high: [low, high))
        scale           one factor per field: field = factor * value (e.g. fields = ["robot.l1", "robot.l2"],
                        scale = [0.5, 0.5], name = "L": the total arm length)
        tie             axes with the same tie group vary together (grid: equal lengths, the same
                        index; random/lhs: the same uniform variate)
    [charts]            identity_line (false): draw y = x on a 2-D heat map (e.g. L = r)
    [requirements]      a verdict over the members (index.html, verdict.csv; ``mmctl sweep`` exits 3 when it fails):
                        fraction (1.0: the share of members that must meet every requirement), completed (true),
                        orbit_stable (false), [requirements.max] metric = upper bound, [requirements.min] metric = lower
                        bound (metrics of metrics.csv, the orbit, margins and adaptive columns); changes no member

Validation happens on load (:func:`load_sweep`): every bad entry raises
:class:`~mmctl.errors.MmctlInputError` naming the field (``axis[1].linspace``); the base scenario,
the ``[set]`` overrides and each axis's field are checked by loading the base with them.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

from mmctl.errors import MmctlInputError

__all__ = ["Axis", "SweepSpec", "SweepRequirements", "REQUIREMENT_METRICS", "load_sweep", "parse_sweep", "is_sweep",
           "bundled_sweeps", "bundled_sweep_path", "MODES", "ANALYSES", "DISTRIBUTIONS", "toml_value"]

MODES = ("grid", "random", "lhs")
ROUTES = ("auto", "single")
ANALYSES = ("simulate", "orbit", "gains", "margins")
#: Distributions and their parameters, in order.
DISTRIBUTIONS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "lognormal": ("median", "sigma"),
    "integers": ("low", "high"),
}
_TOP_KEYS = ("name", "description", "notes", "base", "mode", "n", "seed", "analyses", "metrics", "chunk_size", "route", "set", "axis", "charts", "requirements")
_PARAM_KEYS = tuple(sorted({p for ps in DISTRIBUTIONS.values() for p in ps}))
_AXIS_KEYS = ("field", "fields", "name", "values", "linspace", "logspace", "distribution", "tie", "scale", *_PARAM_KEYS)
#: A scenario field: ``section.key`` with optional element indices ``[i]`` or ``[i][j]``.
FIELD_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\.([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


@dataclass(frozen=True)
class Axis:
    """One swept quantity.

    Parameters
    ----------
    fields : tuple of str
        The scenario fields it sets (all to the same value).
    name : str
        Its column in the members table.
    values : tuple of float or None
        A finite list (``values``, ``linspace``, ``logspace``).
    distribution : str or None
        One of :data:`DISTRIBUTIONS` (random/lhs modes).
    params : tuple of float
        The distribution's parameters, in the order of :data:`DISTRIBUTIONS`.
    tie : str or None
        Tie group.
    integer : bool
        Values are integers (the base's field is an integer, e.g. ``sensor.seed``).
    scale : tuple of float
        One factor per field: each field is set to ``factor * value``.
    """

    fields: tuple[str, ...]
    name: str
    values: tuple[float, ...] | None = None
    distribution: str | None = None
    params: tuple[float, ...] = ()
    tie: str | None = None
    integer: bool = False
    scale: tuple[float, ...] | None = None

    def field_values(self, value) -> list[tuple[str, object]]:
        """``[(field, value set on it), ...]`` for the axis value ``value``."""
        if self.scale is None:
            return [(f, value) for f in self.fields]
        return [(f, float(k * value)) for f, k in zip(self.fields, self.scale)]


#: Metrics a requirement may bound.
REQUIREMENT_METRICS = ("e_pf", "final_dist", "max_abs_u", "max_abs_u1", "max_abs_u2", "max_abs_u3", "max_abs_u4", "winding",
                       "laps", "min_abs_det", "final_tracking_error", "t_end", "orbit_period", "orbit_max_transverse_real",
                       "orbit_internal_exponent", "r_hat_error", "c_hat_error", "c_hat_rate", "margin_gain_lower",
                       "margin_gain_upper", "margin_delay")


@dataclass(frozen=True)
class SweepRequirements:
    """What every member should meet, and the share of members that must (a design review's verdict).

    Parameters
    ----------
    fraction : float
        In (0, 1]: the share of members that must meet every requirement.
    completed : bool
        The member's run stays in the controller's domain to ``sim.t_final``.
    orbit_stable : bool
        The member has an orbitally asymptotically stable periodic orbit (needs ``analyses = ["orbit"]``).
    max, min : tuple of (str, float)
        Upper / lower bounds on metrics.
    """

    fraction: float = 1.0
    completed: bool = True
    orbit_stable: bool = False
    max: tuple[tuple[str, float], ...] = ()
    min: tuple[tuple[str, float], ...] = ()


def _parse_requirements(raw: Any, analyses: tuple[str, ...]) -> SweepRequirements:
    f = "requirements"
    if not isinstance(raw, Mapping):
        raise MmctlInputError(f, f"expected a table, got {_typename(raw)}")
    allowed = ("fraction", "completed", "orbit_stable", "max", "min")
    for k in raw:
        if k not in allowed:
            raise MmctlInputError(f"{f}.{k}", f"unknown key (allowed: {', '.join(allowed)})")
    fraction = _number(raw.get("fraction", 1.0), f"{f}.fraction")
    if not 0 < fraction <= 1:
        raise MmctlInputError(f"{f}.fraction", f"must be in (0, 1], got {fraction!r}")
    flags = {}
    for k, default in (("completed", True), ("orbit_stable", False)):
        v = raw.get(k, default)
        if not isinstance(v, bool):
            raise MmctlInputError(f"{f}.{k}", f"expected a boolean, got {_typename(v)}")
        flags[k] = v
    if flags["orbit_stable"] and "orbit" not in analyses:
        raise MmctlInputError(f"{f}.orbit_stable", 'needs the orbit analysis: analyses = ["orbit"]')
    bounds = {}
    for side in ("max", "min"):
        table = raw.get(side, {})
        if not isinstance(table, Mapping):
            raise MmctlInputError(f"{f}.{side}", f"expected a table of metric = bound, got {_typename(table)}")
        for metric, bound in table.items():
            if metric not in REQUIREMENT_METRICS:
                raise MmctlInputError(f"{f}.{side}.{metric}", f"not a metric a requirement can bound ({', '.join(REQUIREMENT_METRICS)})")
            if metric.startswith("orbit_") and "orbit" not in analyses:
                raise MmctlInputError(f"{f}.{side}.{metric}", 'needs the orbit analysis: analyses = ["orbit"]')
            if metric.startswith("margin_") and "margins" not in analyses:
                raise MmctlInputError(f"{f}.{side}.{metric}", 'needs the margins analysis: analyses = ["margins"]')
            bounds.setdefault(side, []).append((metric, _number(bound, f"{f}.{side}.{metric}")))
    return SweepRequirements(fraction=fraction, completed=flags["completed"], orbit_stable=flags["orbit_stable"],
                             max=tuple(bounds.get("max", ())), min=tuple(bounds.get("min", ())))


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file.

    Parameters
    ----------
    name, description, notes : str
    base : str
        Bundled scenario name or absolute scenario file path.
    overrides : tuple of str
        ``KEY=VALUE`` strings of ``[set]`` (as ``--set``).
    axes : tuple of Axis
    mode : {"grid", "random", "lhs"}
    n : int or None
    seed : int
    analyses : tuple of str
    metrics : tuple of str or None
        Metrics kept (None: all of :data:`mmctl.simulate.METRIC_COLUMNS`).
    chunk_size : int or None
    route : {"auto", "single"}
    requirements : SweepRequirements or None
    identity_line : bool
    source : str
    """

    name: str
    base: str
    axes: tuple[Axis, ...]
    description: str = ""
    notes: str = ""
    overrides: tuple[str, ...] = ()
    mode: str = "grid"
    n: int | None = None
    seed: int = 0
    analyses: tuple[str, ...] = ("simulate",)
    metrics: tuple[str, ...] | None = None
    chunk_size: int | None = None
    route: str = "auto"
    requirements: SweepRequirements | None = None
    identity_line: bool = False
    source: str = field(default="<dict>", compare=False)

    def fingerprint(self) -> str:
        """SHA-256 (16 hex digits) of everything that determines the members and their rows."""
        data = asdict(self)
        data.pop("source")
        data.pop("description")
        data.pop("notes")
        data.pop("identity_line")
        data.pop("requirements")  # a verdict over the rows: changes no row
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _typename(v: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array", dict: "a table"}.get(type(v), type(v).__name__)


def _number(v: Any, f: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MmctlInputError(f, f"expected a number, got {_typename(v)} {v!r}")
    if not math.isfinite(v):
        raise MmctlInputError(f, f"must be finite, got {v!r}")
    return float(v)


def _int(v: Any, f: str, *, ge: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise MmctlInputError(f, f"expected an integer, got {_typename(v)} {v!r}")
    if v < ge:
        raise MmctlInputError(f, f"must be >= {ge}, got {v}")
    return int(v)


def _string(v: Any, f: str) -> str:
    if not isinstance(v, str):
        raise MmctlInputError(f, f"expected a string, got {_typename(v)} {v!r}")
    return v


def toml_value(v: Any) -> str:
    """A TOML literal of a number, boolean, string or (nested) array (for ``--set`` strings)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise MmctlInputError("set", f"cannot write {type(v).__name__} as a TOML value")


def _flatten_set(raw: Any) -> tuple[str, ...]:
    """``[set]`` as ``KEY=VALUE`` strings: ``{"sim": {"t_final": 1}}`` and ``{"sim.t_final": 1}`` alike."""
    if not isinstance(raw, Mapping):
        raise MmctlInputError("set", f"expected a table, got {_typename(raw)}")
    out = []
    for key, value in raw.items():
        if isinstance(value, Mapping) and "." not in key:
            for sub, v in value.items():
                out.append(f"{key}.{sub}={toml_value(v)}")
        else:
            out.append(f"{key}={toml_value(value)}")
    return tuple(out)


def _axis_values(raw: Mapping, f: str) -> tuple[tuple[float, ...] | None, str | None, tuple[float, ...]]:
    given = [k for k in ("values", "linspace", "logspace", "distribution") if k in raw]
    if len(given) != 1:
        raise MmctlInputError(f, "give exactly one of values, linspace, logspace, distribution"
                              + (f" (got {', '.join(given)})" if given else ""))
    given_by = given[0]
    if given_by != "distribution":
        for extra in (k for k in raw if k in _PARAM_KEYS):
            raise MmctlInputError(f"{f}.{extra}", f"a distribution parameter on an axis given by {given_by}")
    if given_by == "values":
        vals = raw["values"]
        if not isinstance(vals, list) or not vals:
            raise MmctlInputError(f"{f}.values", "expected a non-empty array of numbers")
        return tuple(_number(v, f"{f}.values[{i}]") for i, v in enumerate(vals)), None, ()
    if given_by in ("linspace", "logspace"):
        item = raw[given_by]
        ff = f"{f}.{given_by}"
        if not isinstance(item, list) or len(item) != 3:
            raise MmctlInputError(ff, f"expected [start, stop, n], got {item!r}")
        start, stop = _number(item[0], f"{ff}[0]"), _number(item[1], f"{ff}[1]")
        n = _int(item[2], f"{ff}[2]", ge=1)
        if n == 1:
            return (start,), None, ()
        if given_by == "linspace":
            return tuple(start + (stop - start) * k / (n - 1) for k in range(n - 1)) + (stop,), None, ()
        if not (start > 0 and stop > 0):
            raise MmctlInputError(ff, f"logspace needs start, stop > 0 (geometric spacing), got {start!r}, {stop!r}")
        ratio = math.log(stop / start)
        return (start,) + tuple(start * math.exp(ratio * k / (n - 1)) for k in range(1, n - 1)) + (stop,), None, ()
    dist = _string(raw["distribution"], f"{f}.distribution")
    if dist not in DISTRIBUTIONS:
        raise MmctlInputError(f"{f}.distribution", f"unknown distribution {dist!r}; expected one of {', '.join(DISTRIBUTIONS)}")
    names = DISTRIBUTIONS[dist]
    for extra in (k for k in raw if k in _PARAM_KEYS and k not in names):
        raise MmctlInputError(f"{f}.{extra}", f"not a parameter of the {dist} distribution (expected {', '.join(names)})")
    params = []
    for p in names:
        if p not in raw:
            raise MmctlInputError(f"{f}.{p}", f"the {dist} distribution needs {' and '.join(names)}")
        params.append(_number(raw[p], f"{f}.{p}"))
    if dist in ("uniform", "integers") and not params[1] > params[0]:
        raise MmctlInputError(f"{f}.high", f"must be > low ({params[0]!r}), got {params[1]!r}")
    if dist == "integers" and not all(float(p).is_integer() for p in params):
        raise MmctlInputError(f"{f}.low", "the integers distribution needs integer low and high")
    if dist == "normal" and not params[1] > 0:
        raise MmctlInputError(f"{f}.std", f"must be > 0, got {params[1]!r}")
    if dist == "lognormal":
        if not params[0] > 0:
            raise MmctlInputError(f"{f}.median", f"must be > 0, got {params[0]!r}")
        if not params[1] > 0:
            raise MmctlInputError(f"{f}.sigma", f"must be > 0, got {params[1]!r}")
    return None, dist, tuple(params)


def _parse_axis(raw: Any, f: str) -> Axis:
    if not isinstance(raw, Mapping):
        raise MmctlInputError(f, f"expected a table [[axis]], got {_typename(raw)}")
    for k in raw:
        if k not in _AXIS_KEYS:
            raise MmctlInputError(f"{f}.{k}", f"unknown key in [[axis]] (allowed: {', '.join(_AXIS_KEYS)})")
    if ("field" in raw) == ("fields" in raw):
        raise MmctlInputError(f"{f}.field", "give exactly one of field or fields")
    if "field" in raw:
        fields = (_string(raw["field"], f"{f}.field"),)
        where = [f"{f}.field"]
    else:
        lst = raw["fields"]
        if not isinstance(lst, list) or not lst:
            raise MmctlInputError(f"{f}.fields", "expected a non-empty array of field names")
        fields = tuple(_string(x, f"{f}.fields[{i}]") for i, x in enumerate(lst))
        where = [f"{f}.fields[{i}]" for i in range(len(fields))]
    for name, w in zip(fields, where):
        if not FIELD_RE.match(name):
            raise MmctlInputError(w, f"expected a scenario field like robot.l1 or initial.q[2], got {name!r}")
    if len(set(fields)) != len(fields):
        raise MmctlInputError(f"{f}.fields", "a field is listed twice")
    name = _string(raw["name"], f"{f}.name") if "name" in raw else "+".join(fields)
    values, dist, params = _axis_values(raw, f)
    tie = _string(raw["tie"], f"{f}.tie") if "tie" in raw else None
    scale = None
    if "scale" in raw:
        lst = raw["scale"]
        if not isinstance(lst, list) or len(lst) != len(fields):
            raise MmctlInputError(f"{f}.scale", f"expected one factor per field ({len(fields)}), got {lst!r}")
        scale = tuple(_number(x, f"{f}.scale[{i}]") for i, x in enumerate(lst))
    return Axis(fields=fields, name=name, values=values, distribution=dist, params=params, tie=tie, scale=scale)


def parse_sweep(data: Mapping[str, Any], *, source: str = "<dict>", base_dir: str | Path | None = None,
                check_base: bool = True) -> SweepSpec:
    """Validate a raw sweep (a dict as ``tomllib`` returns it) into a :class:`SweepSpec`.

    Parameters
    ----------
    data : mapping
    source : str, optional
    base_dir : str or Path, optional
        Directory against which a relative ``base`` file is resolved.
    check_base : bool
        Load the base scenario with ``[set]`` and each axis's first value (field names and
        types checked against the scenario schema).

    Raises
    ------
    MmctlInputError
        Naming the field at fault (``mode``, ``axis[0].linspace[2]``, ``set``, ...).
    """
    from mmctl.simulate import METRIC_COLUMNS

    if not isinstance(data, Mapping):
        raise MmctlInputError("", f"a sweep must be a table, got {_typename(data)}")
    for k in data:
        if k not in _TOP_KEYS:
            raise MmctlInputError(k, f"unknown top-level key (allowed: {', '.join(_TOP_KEYS)})")
    if "base" not in data:
        raise MmctlInputError("base", "missing: the scenario the sweep starts from (a bundled name or a file)")
    base = _string(data["base"], "base")
    if base.endswith(".toml") or "/" in base or "\\" in base:
        p = Path(base)
        if not p.is_absolute():
            p = Path(base_dir or ".") / p
        base = str(p.resolve())
    name = _string(data.get("name", Path(source).stem if source != "<dict>" else "sweep"), "name")
    description = _string(data.get("description", ""), "description")
    notes = _string(data.get("notes", ""), "notes")
    mode = _string(data.get("mode", "grid"), "mode")
    if mode not in MODES:
        raise MmctlInputError("mode", f"unknown mode {mode!r}; expected one of {', '.join(MODES)}")
    n = None
    if mode == "grid":
        if "n" in data:
            raise MmctlInputError("n", "a grid sweep has the members of its axes; n is for mode = random or lhs")
    else:
        if "n" not in data:
            raise MmctlInputError("n", f"mode = {mode!r} needs the number of members n")
        n = _int(data["n"], "n", ge=1)
    seed = _int(data.get("seed", 0), "seed", ge=0)
    analyses = data.get("analyses", ["simulate"])
    if not isinstance(analyses, list) or not analyses:
        raise MmctlInputError("analyses", f"expected a non-empty array of {', '.join(ANALYSES)}")
    for i, a in enumerate(analyses):
        if a not in ANALYSES:
            raise MmctlInputError(f"analyses[{i}]", f"unknown analysis {a!r}; expected one of {', '.join(ANALYSES)}")
    analyses = tuple(dict.fromkeys(["simulate", *analyses]))
    metrics = None
    if "metrics" in data:
        lst = data["metrics"]
        if not isinstance(lst, list) or not lst:
            raise MmctlInputError("metrics", "expected a non-empty array of metric names")
        for i, m in enumerate(lst):
            if m not in METRIC_COLUMNS:
                raise MmctlInputError(f"metrics[{i}]", f"unknown metric {m!r}; expected some of {', '.join(METRIC_COLUMNS)}")
        metrics = tuple(dict.fromkeys(lst))
    chunk_size = _int(data["chunk_size"], "chunk_size", ge=1) if "chunk_size" in data else None
    route = _string(data.get("route", "auto"), "route")
    if route not in ROUTES:
        raise MmctlInputError("route", f"unknown route {route!r}; expected one of {', '.join(ROUTES)}")
    requirements = _parse_requirements(data["requirements"], analyses) if "requirements" in data else None
    overrides = _flatten_set(data.get("set", {}))
    charts = data.get("charts", {})
    if not isinstance(charts, Mapping):
        raise MmctlInputError("charts", f"expected a table, got {_typename(charts)}")
    for k in charts:
        if k != "identity_line":
            raise MmctlInputError(f"charts.{k}", "unknown key (allowed: identity_line)")
    identity = charts.get("identity_line", False)
    if not isinstance(identity, bool):
        raise MmctlInputError("charts.identity_line", f"expected a boolean, got {_typename(identity)}")
    raw_axes = data.get("axis")
    if raw_axes is None:
        raise MmctlInputError("axis", "a sweep needs at least one [[axis]]")
    if not isinstance(raw_axes, list) or not raw_axes:
        raise MmctlInputError("axis", "expected one or more [[axis]] tables")
    axes = [_parse_axis(a, f"axis[{i}]") for i, a in enumerate(raw_axes)]
    seen_f: dict[str, int] = {}
    seen_n: dict[str, int] = {}
    for i, a in enumerate(axes):
        for fl in a.fields:
            if fl in seen_f:
                raise MmctlInputError(f"axis[{i}].field", f"{fl} is already swept by axis[{seen_f[fl]}]")
            seen_f[fl] = i
        if a.name in seen_n:
            raise MmctlInputError(f"axis[{i}].name", f"{a.name!r} is already the name of axis[{seen_n[a.name]}]")
        seen_n[a.name] = i
        if mode == "grid" and a.values is None:
            raise MmctlInputError(f"axis[{i}].distribution", "a grid sweep needs finite axes (values, linspace, logspace); "
                                  "distributions are for mode = random or lhs")
    groups: dict[str, list[int]] = {}
    for i, a in enumerate(axes):
        if a.tie is not None:
            groups.setdefault(a.tie, []).append(i)
    for tie, idx in groups.items():
        if mode == "grid":
            lengths = {len(axes[i].values) for i in idx}
            if len(lengths) > 1:
                raise MmctlInputError(f"axis[{idx[-1]}].tie", f"tied axes ({tie!r}) of a grid need the same number of values, "
                                      f"got {', '.join(str(len(axes[i].values)) for i in idx)}")
    spec = SweepSpec(name=name, description=description, notes=notes, base=base, overrides=overrides, axes=tuple(axes), mode=mode, n=n,
                     seed=seed, analyses=analyses, metrics=metrics, chunk_size=chunk_size, route=route, requirements=requirements, identity_line=identity, source=source)
    if check_base:
        from mmctl.sweep.members import check_axes

        spec = check_axes(spec)
    return spec


def load_sweep(spec_or_path: SweepSpec | str | Path | Mapping) -> SweepSpec:
    """Read and validate a sweep file (or pass a :class:`SweepSpec` or a raw dict through).

    A bare name without a path separator or suffix is a bundled sweep (``mmctl/sweeps/<name>.toml``).

    Raises
    ------
    MmctlInputError
        Malformed TOML (``field`` the file name), a missing file, or any validation error.
    """
    if isinstance(spec_or_path, SweepSpec):
        return spec_or_path
    if isinstance(spec_or_path, Mapping):
        return parse_sweep(spec_or_path)
    text_name = str(spec_or_path)
    path = Path(spec_or_path)
    if not path.is_file() and not isinstance(spec_or_path, Path) and path.suffix != ".toml" and "/" not in text_name:
        path = bundled_sweep_path(text_name)
    if not path.is_file():
        raise MmctlInputError("sweep", f"no such sweep file {text_name!r}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MmctlInputError(path.name, f"cannot read sweep file: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MmctlInputError(path.name, f"malformed TOML: {exc}") from None
    data.setdefault("name", path.stem)
    return parse_sweep(data, source=str(path), base_dir=path.resolve().parent)


def is_sweep(name_or_path: str | Path) -> bool:
    """True when ``name_or_path`` is a sweep rather than a scenario: a bundled sweep's name (that is
    not a bundled scenario's), or a TOML file with top-level ``base`` and ``[[axis]]``."""
    path = Path(name_or_path)
    if path.is_file():
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            return False
        return "base" in data and "axis" in data
    from mmctl.scenario import bundled_scenarios

    text = str(name_or_path)
    return text in bundled_sweeps() and text not in bundled_scenarios()


def bundled_sweeps() -> list[str]:
    """Names of the sweep files bundled in ``mmctl/sweeps/``."""
    from importlib import resources

    d = resources.files("mmctl").joinpath("sweeps")
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def bundled_sweep_path(name: str) -> Path:
    """The file of bundled sweep ``name``; :class:`MmctlInputError` (field ``sweep``) if none."""
    from importlib import resources

    item = resources.files("mmctl").joinpath("sweeps", f"{name}.toml")
    if not item.is_file():
        raise MmctlInputError("sweep", f"no sweep file or bundled sweep {name!r}; bundled: {', '.join(bundled_sweeps())}")
    return Path(str(item))
