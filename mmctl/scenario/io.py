"""Reading and writing scenarios: the bundled ones, :func:`load_scenario` (file or bundled
name, then overrides, then validation), :func:`scenario_to_toml` and :func:`scenario_hash`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from mmctl.errors import MmctlInputError
from mmctl.scenario.overrides import apply_overrides
from mmctl.scenario.schema import Scenario
from mmctl.scenario.validation import check_toml_text, parse_scenario

__all__ = ["load_scenario", "bundled_scenarios", "bundled_scenario_path", "scenario_to_toml", "scenario_hash"]


# --------------------------------------------------------------------------- loading


def _scenario_dir():
    return resources.files("mmctl").joinpath("scenarios")


def bundled_scenarios() -> list[str]:
    """Names (file stems) of the scenarios bundled in ``mmctl/scenarios/``, sorted."""
    return sorted(p.name[: -len(".toml")] for p in _scenario_dir().iterdir() if p.name.endswith(".toml"))


def bundled_scenario_path(name: str):
    """The file of bundled scenario ``name`` (a ``Path`` in a normal install).

    Raises
    ------
    MmctlInputError
        If there is no such bundled scenario (field ``"scenario"``).
    """
    item = _scenario_dir().joinpath(f"{name}.toml")
    if not item.is_file():
        raise MmctlInputError(
            "scenario", f"no bundled scenario {name!r}; available: {', '.join(bundled_scenarios())}"
        )
    return item


def _parse_toml(text: str, filename: str) -> dict:
    check_toml_text(text, filename)  # depth, size and digit limits before tomllib recurses
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message ends with "(at line L, column C)".
        raise MmctlInputError(filename, f"malformed TOML: {exc}") from None
    except (RecursionError, ValueError, OverflowError, MemoryError) as exc:
        raise MmctlInputError(filename, f"TOML beyond what mmctl reads ({type(exc).__name__}: {exc})") from None


def load_scenario(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load, override and validate a scenario.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled scenario name (see :func:`bundled_scenarios`) or a TOML file.  A
        ``Path``, or a string with a ``.toml`` suffix or a path separator, is a file;
        any other string is a bundled name first and a file second.
    overrides : sequence of str, optional
        ``KEY=VALUE`` strings (the CLI's ``--set``), applied in order to the raw table
        *before* validation.  ``VALUE`` is a TOML value (``robot.l1=0.7``,
        ``initial.q=[0,0,1,1,0]``, ``controller.kind="pf2"``); a value that does not
        parse as TOML and does not start like an array, table or quoted string is a
        bare string (``controller.kind=pf2``).  ``KEY`` is ``table.key`` or a whole
        table / top-level key (``path={kind="circle", radius=2}`` replaces [path]).

    Returns
    -------
    Scenario
        ``name`` defaults to the file stem when the file has no ``name``.

    Raises
    ------
    MmctlInputError
        Malformed TOML (``field`` is the file name, the message has line and column),
        an unknown scenario or file, a bad override, or any validation error.

    Notes
    -----
    ``[controller_robot]`` keys that the file does not give are taken from the final
    ``[robot]``, after the overrides: ``--set robot.l1=0.7`` on a scenario without
    ``[controller_robot]`` keeps the controller's model matched to the robot; on a
    scenario with an explicit ``[controller_robot]`` it changes the robot only.
    """
    as_path = Path(name_or_path)
    text_name = str(name_or_path)
    is_file = isinstance(name_or_path, Path) or as_path.suffix == ".toml" or any(sep in text_name for sep in "/\\")
    if not is_file and text_name in bundled_scenarios():
        item = bundled_scenario_path(text_name)
        text = item.read_text(encoding="utf-8")
        filename = f"{text_name}.toml"
        source = str(item)
        base_dir = item.parent if isinstance(item, Path) else None
        stem = text_name
    else:
        if not as_path.is_file():
            hint = "" if is_file else f"; bundled scenarios: {', '.join(bundled_scenarios())}"
            raise MmctlInputError("scenario", f"no such scenario file or bundled name {text_name!r}{hint}")
        try:
            text = as_path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise MmctlInputError(as_path.name, f"cannot read scenario file: {exc}") from None
        filename = as_path.name
        source = str(as_path)
        base_dir = as_path.resolve().parent
        stem = as_path.stem
    data = _parse_toml(text, filename)
    data.setdefault("name", stem)
    data = apply_overrides(data, overrides)
    return parse_scenario(data, source=source, base_dir=base_dir)


# --------------------------------------------------------------------------- writing

_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_string(text: str) -> str:
    """A TOML basic string; multi-line (``\"\"\"``) when ``text`` has newlines."""
    multiline = "\n" in text

    def esc(i: int, ch: str) -> str:
        if multiline and ch == "\n":
            return "\n"
        if multiline and ch == '"' and i + 1 < len(text) and text[i + 1] != '"':
            return ch  # a lone quote needs no escape in a multi-line string (no run of three)
        if ch in _ESCAPES:
            return _ESCAPES[ch]
        if ord(ch) < 0x20 or ord(ch) == 0x7F:
            return f"\\u{ord(ch):04x}"
        return ch

    body = "".join(esc(i, ch) for i, ch in enumerate(text))
    # A newline right after the opening delimiter is trimmed by TOML.
    return f'"""\n{body}"""' if multiline else f'"{body}"'


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest repr that round-trips, valid TOML (1e-09, 0.1, 1.0)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def scenario_to_toml(scenario: Scenario) -> str:
    """The canonical TOML text of ``scenario``: every field explicit, ``None`` fields omitted.

    ``parse_scenario(tomllib.loads(scenario_to_toml(s)))`` equals ``s`` up to ``source``.
    """
    head: list[str] = []
    tables: list[str] = []
    for f in dataclasses.fields(scenario):
        if f.name == "source":
            continue
        value = getattr(scenario, f.name)
        if dataclasses.is_dataclass(value):
            lines = [f"[{f.name}]"]
            for sub in dataclasses.fields(value):
                v = getattr(value, sub.name)
                if v is not None:
                    lines.append(f"{sub.name} = {_toml_value(v)}")
            tables.append("\n".join(lines))
        elif value is not None:
            head.append(f"{f.name} = {_toml_value(value)}")
    return "\n".join(head) + "\n\n" + "\n\n".join(tables) + "\n"


def scenario_hash(scenario: Scenario) -> str:
    """First 16 hex digits of the SHA-256 of :func:`scenario_to_toml` (``source`` excluded)."""
    return hashlib.sha256(scenario_to_toml(scenario).encode("utf-8")).hexdigest()[:16]
