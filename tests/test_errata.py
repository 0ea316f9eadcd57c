"""docs/errata.md holds the code together: every "ERRATA N" cited resolves to an entry, every entry names real tests."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ERRATA = ROOT / "docs" / "errata.md"

#: "ERRATA 4", "ERRATA 6, 7", "ERRATA 11, 12 and 13"
CITATION = re.compile(r"ERRATA (\d+(?:(?:, | and )\d+)*)")
TEST_REF = re.compile(r"`tests/(test_\w+\.py)::(test_\w+)`")
HEADING = re.compile(r"^### (ERRATA (\d+)|Convention): ", re.M)


def entries() -> dict:
    """Heading -> body of each ``###`` entry of docs/errata.md."""
    text = ERRATA.read_text(encoding="utf-8")
    heads = list(HEADING.finditer(text))
    out = {}
    for h, nxt in zip(heads, heads[1:] + [None]):
        end = nxt.start() if nxt is not None else len(text)
        title = text[h.start():text.index("\n", h.start())]
        assert title not in out, f"duplicate entry {title!r}"
        out[title] = text[h.end():end]
    return out


def numbered() -> dict:
    return {int(HEADING.match(t + "\n").group(2)): body for t, body in entries().items() if t.startswith("### ERRATA")}


def citations() -> dict:
    """Cited number -> files citing it, over mmctl/, README.md, docs/ and tests/."""
    files = [ROOT / "README.md"] + [p for d in ("mmctl", "docs", "tests") for p in (ROOT / d).rglob("*")
                                    if p.is_file() and p.suffix in (".py", ".toml", ".md", ".j2", ".txt", ".csv")]
    out = {}
    for path in files:
        for m in CITATION.finditer(path.read_text(encoding="utf-8", errors="replace")):
            for n in re.split(r", | and ", m.group(1)):
                out.setdefault(int(n), set()).add(str(path.relative_to(ROOT)))
    return out


def test_every_cited_erratum_has_an_entry():
    cited = citations()
    entries_ = numbered()
    assert set(range(1, 15)) <= set(cited), "the code cites ERRATA 1 .. 14"
    missing = {n: sorted(f)[:3] for n, f in cited.items() if n not in entries_}
    assert not missing, f"cited without an entry in docs/errata.md: {missing}"


def test_entries_are_numbered_one_to_n_in_order():
    text = ERRATA.read_text(encoding="utf-8")
    order = [int(m.group(2)) for m in HEADING.finditer(text) if m.group(2)]
    assert order == list(range(1, len(order) + 1))


def test_every_entry_says_what_is_printed_used_and_checked():
    for title, body in entries().items():
        for part in ("**Printed.**", "**Used.**", "**Checked.**"):
            assert part in body, f"{title}: no {part}"


def _test_functions(filename: str) -> set:
    tree = ast.parse((ROOT / "tests" / filename).read_text(encoding="utf-8"))
    return {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name.startswith("test")}


def test_every_entry_names_existing_tests():
    known = {}
    for title, body in entries().items():
        checked = body[body.index("**Checked.**"):]
        refs = TEST_REF.findall(checked)
        assert refs, f"{title}: names no test (`tests/test_x.py::test_y`)"
        for filename, func in refs:
            assert (ROOT / "tests" / filename).is_file(), f"{title}: no tests/{filename}"
            if filename not in known:
                known[filename] = _test_functions(filename)
            assert func in known[filename], f"{title}: tests/{filename} has no function {func}"


def test_plain_errata_citations_have_the_conventions_section():
    # the code also cites a plain "(ERRATA)" for the conventions the text leaves implicit
    conventions = [t for t in entries() if t.startswith("### Convention")]
    assert len(conventions) >= 4
    assert "plain \"ERRATA\"" in ERRATA.read_text(encoding="utf-8")


def test_readme_points_at_the_errata():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "docs/errata.md" in readme and "shared/ERRATA.md" not in readme


def test_citation_pattern_reads_lists():
    # the parser itself: a list of numbers is every number of it
    found = [m.group(1) for m in CITATION.finditer("(ERRATA 6, 7), ERRATA 10; ERRATA 12 and 13: (ERRATA).")]
    assert found == ["6, 7", "10", "12 and 13"]
