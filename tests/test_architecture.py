"""The architecture of issue 9, read from the sources: kind strings are read by the scenario
package and the builder only; the analyses import nothing that builds; the closed loop and
the simulator discover no capability by ``hasattr``."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "mmctl"

#: Where the scenario's kind strings may be read (the data and the one builder).
KIND_READERS = ("scenario", "assemble.py")

#: The controller, path, timing (and estimator) kinds of the scenario schema.
KIND_STRINGS = {
    "pf1", "pf2", "adaptive-circle", "adaptive-convex",
    "circle", "ellipse", "spline", "fourier",
    "position", "velocity",
    "exact", "thesis-3.30",
    "gradient", "projection", "least-squares",
}


def _sources():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in KIND_READERS or str(rel) in KIND_READERS:
            continue
        yield rel, ast.parse(path.read_text(encoding="utf-8"))


def _own(node) -> bool:
    """``self.<field>``: an object branching on its own configuration (CurveOutput's variant)."""
    return isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "self"


def _names_kind(node) -> bool:
    """``x.kind``, ``kind``, ``timing_kind``, ``x.variant`` (a scenario's kind-like field); not numpy's ``dtype.kind``."""
    if isinstance(node, ast.Attribute):
        if _own(node) or (isinstance(node.value, ast.Attribute) and node.value.attr == "dtype"):
            return False
        return node.attr == "kind" or node.attr.endswith("_kind") or node.attr == "variant"
    if isinstance(node, ast.Name):
        return node.id == "kind" or node.id.endswith("_kind")
    return False


def _kind_comparisons(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            kindish = any(_names_kind(o) for o in operands)
            # a kind literal against a name or an attribute (not a table column: ``table["controller"] == "pf2"``)
            against = any(isinstance(o, (ast.Name, ast.Attribute)) and not _own(o) for o in operands)
            literal = against and (any(isinstance(o, ast.Constant) and o.value in KIND_STRINGS for o in operands) or any(
                isinstance(o, (ast.Tuple, ast.List, ast.Set)) and any(isinstance(e, ast.Constant) and e.value in KIND_STRINGS for e in o.elts)
                for o in operands))
            if kindish or literal:
                yield node.lineno, ast.unparse(node)


def test_the_detector_finds_a_kind_comparison():
    tree = ast.parse('if scenario.controller.kind in ("adaptive-circle",):\n    pass\nok = timing_kind == "position"\n'
                     'fine = key == "box"\n')
    assert [line for line, _ in _kind_comparisons(tree)] == [1, 3]


def test_no_kind_string_is_compared_outside_the_scenario_package_and_the_builder():
    found = [f"{rel}:{line}: {text}" for rel, tree in _sources() for line, text in _kind_comparisons(tree)
             # synthesis validates its own documented `timing_kind` argument (a design tool, not a loop reader)
             if rel.parts[0] != "synthesis"]
    assert not found, "kind strings compared outside mmctl/scenario and mmctl/assemble.py:\n" + "\n".join(found)


@pytest.mark.parametrize("module", ["closedloop.py", "simulate.py", "analysis/orbits.py", "analysis/zerodynamics.py"])
def test_no_capability_discovery_by_hasattr(module):
    tree = ast.parse((ROOT / module).read_text(encoding="utf-8"))
    calls = [ast.unparse(n) for n in ast.walk(tree)
             if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "hasattr"]
    assert not calls, f"{module} discovers capabilities by hasattr: {calls}"


def test_analyses_import_nothing_that_builds():
    builders = ("mmctl.assemble", "mmctl.run", "mmctl.scenario", "mmctl.report", "mmctl.cli")
    bad = []
    for path in sorted((ROOT / "analysis").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            bad += [f"{path.name}:{node.lineno} imports {n}" for n in names if n.startswith(builders)]
    assert not bad, "\n".join(bad)


def test_analyses_take_no_scenario():
    """Public analysis functions take a loop (and a run's result or x0), never a Scenario."""
    bad = []
    for path in sorted((ROOT / "analysis").rglob("*.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
                args = [a.arg for a in node.args.args + node.args.kwonlyargs]
                if "scenario" in args:
                    bad.append(f"{path.name}: {node.name}({', '.join(args)})")
    assert not bad, "\n".join(bad)


def test_no_module_reads_a_compiled_fields_workspace():
    """The field's workspace ``_ws`` is read by the field itself only; others ask ``CompiledField.flow_args()``."""
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Attribute) and node.attr == "_ws" and not (_own(node) and str(rel) == "engine/field.py"):
                bad.append(f"{rel}:{node.lineno}: {ast.unparse(node)}")
    assert not bad, "the compiled field's private workspace read outside it:\n" + "\n".join(bad)
