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
from mmctl.scenario.validation import TOP_LEVEL_KEYS, _SECTIONS, _typename

__all__ = ["parse_override", "apply_overrides"]


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def parse_override(item: str) -> tuple[list[str], str, Any]:
    """``"robot.l1=0.7"`` -> (["robot", "l1"], "robot.l1", 0.7)."""
    if "=" not in item:
        raise MmctlInputError(item.strip() or "--set", f"expected KEY=VALUE in --set, got {item!r} (no '=')")
    key, _, text = item.partition("=")
    key, text = key.strip(), text.strip()
    parts = key.split(".")
    if not key or not all(_BARE_KEY.match(p) for p in parts):
        raise MmctlInputError(key or "--set", f"expected a dotted key like robot.l1 in --set, got {key!r}")
    try:
        value = tomllib.loads(f"__value__ = {text}")["__value__"]
    except tomllib.TOMLDecodeError as exc:
        if text[:1] in "[{\"'" or not text:
            raise MmctlInputError(key, f"cannot parse --set value {text!r} as TOML: {exc}") from None
        value = text  # a bare string such as controller.kind=pf2
    return parts, key, value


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
