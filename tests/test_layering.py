"""Imports go one way (STYLE.md), and the folders say which way.

The layers, lowest first, are the folders of ``mmctl/``::

    model -> paths/ -> outputs -> control/, sensors -> closedloop -> simulate
          -> builder (assemble, run) -> analysis/, synthesis/ -> report/ -> cli/

with ``scenario/`` as plain data (it imports only ``errors``, so every layer may read it).
Every import of an mmctl module, at module level or inside a function, must point to the
same or a lower layer; every module must have a layer of its own (no module falls back to
the package root); and inside the packages split by concept the modules are layered too
(:data:`PACKAGE_ORDER`).
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "mmctl"

#: Layer of each module (prefix match, longest first), in folder order.
LAYERS = {
    "mmctl": 0,  # the package itself (__version__)
    "mmctl.errors": 0,
    "mmctl.interrupt": 0,
    "mmctl.progress": 0,  # progress events for a listener (a CLI bar); imports nothing
    "mmctl.columns": 0,  # units of every CSV column (plain data)
    "mmctl.workers": 0,  # process pools whose workers die with the parent (stdlib only)
    "mmctl.outdir": 1,  # output folders: errors, interrupt and (lazily) the scenario writer
    "mmctl.scenario": 1,  # plain data: schema, validation, overrides, io
    "mmctl.model": 1,
    "mmctl.paths": 2,
    "mmctl.outputs": 3,
    "mmctl.control": 4,
    "mmctl.sensors": 4,
    "mmctl.closedloop": 5,
    "mmctl.actuation": 5,  # actuator dynamics in the loop (a closed loop with actuator states)
    "mmctl.ratelimit": 5,  # the rate limit as actuator dynamics (a first-order actuator with clipped slew)
    "mmctl.simulate": 6,
    "mmctl.delay": 6,  # the loop with a pure input delay as a delay-differential equation (method of steps)
    "mmctl.engine": 6,  # compiled kernels of the closed loop; simulate calls them
    "mmctl.assemble": 7,  # the builder: Scenario -> closed loop (and its run)
    "mmctl.run": 7,
    "mmctl.families": 7,  # the builder of parameter families (continuation, margins)
    "mmctl.analysis": 8,
    "mmctl.synthesis": 8,
    "mmctl.report": 9,
    "mmctl.sweep": 9,  # sweeps and Monte Carlo: members of scenarios, run, tabulated and charted
    "mmctl.cli": 10,
}

#: Inside a package split by concept: the rank of each module (imports go to the same or a
#: lower rank; ``__init__`` re-exports, so it is on top).  A module not listed has the
#: rank of ``"*"``.
PACKAGE_ORDER = {
    "mmctl.paths": {"_support": 0, "projection": 1, "base": 2, "*": 3, "__init__": 4},
    "mmctl.synthesis": {"subsystems": 0, "margins": 1, "responses": 1, "design": 2, "gains_files": 3,
                        "poles": 4, "lqr": 4, "lmi": 4, "spec": 5, "__init__": 6},
    "mmctl.scenario": {"schema": 0, "validation": 1, "overrides": 2, "io": 3, "describe": 3, "__init__": 4},
    "mmctl.cli": {"_common": 0, "*": 1, "__init__": 2, "__main__": 3},
    "mmctl.engine": {"dop853_coefficients": 0, "kernels": 1, "periodic_qr": 1, "compile": 2, "cache": 2, "flow": 2, "field": 3, "ensemble": 3, "warmup": 4, "__init__": 5, "__main__": 6},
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


def test_every_module_has_a_layer():
    orphans = [module_name(p) for p in MODULES
               if module_name(p) != "mmctl" and max((k for k in LAYERS if module_name(p) == k or module_name(p).startswith(k + ".")),
                                                    key=len) == "mmctl"]
    assert not orphans, f"modules without a layer in LAYERS: {orphans}"


def package_rank(package: str, module: str) -> int:
    order = PACKAGE_ORDER[package]
    sub = "__init__" if module == package else module[len(package) + 1:].split(".")[0]
    return order[sub] if sub in order else order["*"]


def test_package_orders_name_real_modules():
    for package, order in PACKAGE_ORDER.items():
        folder = ROOT.parent / package.replace(".", "/")
        present = {p.stem for p in folder.glob("*.py")}
        assert set(order) - {"*"} <= present, f"{package}: no module {sorted(set(order) - {'*'} - present)}"


@pytest.mark.parametrize("package", sorted(PACKAGE_ORDER))
def test_imports_point_down_inside_packages(package):
    bad = []
    for path in MODULES:
        me = module_name(path)
        if not (me == package or me.startswith(package + ".")):
            continue
        for ln, target in imported_modules(path):
            if (target == package or target.startswith(package + ".")) and package_rank(package, target) > package_rank(package, me):
                bad.append(f"{me} line {ln}: {target}")
    assert not bad, f"{package}: imports upward inside the package: " + "; ".join(bad)
