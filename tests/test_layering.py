"""Imports go one way (STYLE.md): model -> paths -> outputs -> control -> closedloop -> simulate
-> analysis/synthesis -> report -> cli.  Every import of an mmctl module, at module level or
inside a function, must point to the same or a lower layer."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "mmctl"

#: Layer of each module (prefix match, longest first).  scenario.py is plain data (it imports
#: only errors), so every layer may read it.
LAYERS = {
    "mmctl": 0,  # the package itself (__version__)
    "mmctl.errors": 0,
    "mmctl.interrupt": 0,
    "mmctl.outdir": 1,  # output folders: errors, interrupt and (lazily) the scenario writer
    "mmctl.scenario": 1,
    "mmctl.model": 1,
    "mmctl.paths": 2,
    "mmctl.outputs": 3,
    "mmctl.control": 4,
    "mmctl.sensors": 4,
    "mmctl.closedloop": 5,
    "mmctl.simulate": 6,
    "mmctl.assemble": 7,
    "mmctl.analysis": 8,
    "mmctl.synthesis": 8,
    "mmctl.report": 9,
    "mmctl.reproduce": 9,
    "mmctl.cli": 10,
}


def layer(module: str) -> int:
    best = max((k for k in LAYERS if module == k or module.startswith(k + ".")), key=len)
    return LAYERS[best]


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("mmctl"):
                    yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mmctl"):
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                # "from mmctl import model" imports the module mmctl.model
                yield node.lineno, sub if (ROOT.parent / (sub.replace(".", "/") + ".py")).exists() or (
                    ROOT.parent / sub.replace(".", "/")).is_dir() else node.module


MODULES = sorted(ROOT.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=[module_name(p) for p in MODULES])
def test_imports_point_down(path):
    me = module_name(path)
    bad = [f"line {ln}: {target} (layer {layer(target)})" for ln, target in imported_modules(path) if layer(target) > layer(me)]
    assert not bad, f"{me} (layer {layer(me)}) imports upward: " + "; ".join(bad)
