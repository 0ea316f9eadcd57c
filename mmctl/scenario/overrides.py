"""The override language of ``--set KEY=VALUE``: a dotted key and a TOML value, applied to
the raw table before validation (see :func:`mmctl.scenario.load_scenario`).
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mmctl.errors import MmctlInputError
from mmctl.scenario.validation import TOP_LEVEL_KEYS, _SECTIONS, _typename, check_toml_text

__all__ = ["parse_override", "apply_overrides"]


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
#: A value that is not TOML but taken as a bare string (``controller.kind=pf2``, ``sim.method=RK45``).
_BARE_STRING = re.compile(r"^[A-Za-z_][A-Za-z0-9_.+-]*$")
#: Longest ``--set`` item [characters].
MAX_OVERRIDE = 100_000


def _shown(text: str) -> str:
    """``repr`` of user text, shortened, one line (newlines escaped by repr)."""
    return repr(text if len(text) <= 80 else text[:77] + "...")


def parse_override(item: str) -> tuple[list[str], str, Any]:
    """``"robot.l1=0.7"`` -> (["robot", "l1"], "robot.l1", 0.7).

    ``VALUE`` must be exactly one TOML value on one line (no newline, nothing after the
    value: ``robot.l1=0.7\nrobot.l2=-5`` is refused, not cut); a value that is not TOML is
    a bare string only when it looks like a word (``pf2``, ``least-squares``, ``RK45``).
    """
    if not isinstance(item, str):
        raise MmctlInputError("--set", f"expected KEY=VALUE text, got {type(item).__name__}")
    if len(item) > MAX_OVERRIDE:
        raise MmctlInputError("--set", f"--set item of {len(item)} characters; at most {MAX_OVERRIDE}")
    if "=" not in item:
        raise MmctlInputError(item.strip()[:80] or "--set", f"expected KEY=VALUE in --set, got {_shown(item)} (no '=')")
    key, _, text = item.partition("=")
    if any(c in text for c in "\n\r"):
        raise MmctlInputError(key.strip() or "--set", f"--set value must be one TOML value on one line, got "
                                                       f"{_shown(text.strip())} (a newline; give each key its own --set)")
    key, text = key.strip(), text.strip()
    parts = key.split(".")
    if not key or not all(_BARE_KEY.match(p) for p in parts):
        raise MmctlInputError("--set", f"expected a dotted key like robot.l1 in --set, got {_shown(key)}")
    if any(c in text for c in "\n\r") or any(ord(c) < 32 and c != "\t" for c in text):
        raise MmctlInputError(key, f"--set value must be one TOML value on one line, got {_shown(text)} "
                                   "(a newline or control character; give each key its own --set)")
    if not text:
        raise MmctlInputError(key, "--set value is empty (expected a TOML value, e.g. robot.l1=0.7)")
    check_toml_text(f"__value__ = {text}", key)
    try:
        doc = tomllib.loads(f"__value__ = {text}")
    except tomllib.TOMLDecodeError as exc:
        if not _BARE_STRING.match(text):
            raise MmctlInputError(key, f"cannot parse --set value {_shown(text)} as one TOML value: {exc}") from None
        return parts, key, text  # a bare string such as controller.kind=pf2
    except (RecursionError, ValueError, OverflowError, MemoryError) as exc:
        raise MmctlInputError(key, f"--set value beyond what mmctl reads ({type(exc).__name__})") from None
    if list(doc) != ["__value__"]:
        raise MmctlInputError(key, f"--set value must be exactly one TOML value, got {_shown(text)}")
    return parts, key, doc["__value__"]


def _apply_override(data: dict, parts: list[str], key: str, value: Any) -> None:
    top = parts[0]
    if top not in TOP_LEVEL_KEYS:
        raise MmctlInputError(key, f"--set of an unknown key: no top-level key {top!r} (allowed: {', '.join(TOP_LEVEL_KEYS)})")
    if len(parts) == 1:
        data[top] = value
        return
    if top not in _SECTIONS:
        raise MmctlInputError(key, f"--set of an unknown key: {top!r} is not a table")
    if len(parts) > 2:
        raise MmctlInputError(key, f"--set of an unknown key: [{top}].{parts[1]} is not a table")
    allowed = _SECTIONS[top].keys
    if parts[1] not in allowed:
        raise MmctlInputError(key, f"--set of an unknown key in [{top}] (allowed: {', '.join(allowed)})")
    table = data.setdefault(top, {})
    if not isinstance(table, dict):
        raise MmctlInputError(top, f"expected a table [{top}], got {_typename(table)}")
    table[parts[1]] = value


def _path_file(data: dict):
    path = data.get("path")
    return path.get("file") if isinstance(path, dict) else None


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    if isinstance(overrides, str):
        overrides = [overrides]
    before = _path_file(data)
    for item in overrides:
        _apply_override(data, *parse_override(item))
    after = _path_file(data)
    if isinstance(after, str) and after != before and not Path(after).is_absolute():
        # a file named on the command line is relative to where the command runs,
        # not to the scenario file's folder
        data["path"]["file"] = str(Path.cwd() / after)
    return data
