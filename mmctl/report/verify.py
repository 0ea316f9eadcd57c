"""Read a written report back from disk and check it against the CSVs beside it.

An independent route to what :mod:`mmctl.report.html` promises: :func:`parse_report`
parses the HTML with the standard library's parser (tags must balance), and
:func:`check_report` compares every table cell with the CSV the table names
(``data-csv``, ``data-row``, ``data-column``): the cell's ``data-value`` must be the CSV's
exact text and its visible text that value to 6 significant digits.  It also refuses
scripts, event-handler attributes and references to anything outside the report's
folder, and parses every inline SVG as XML.
"""

from __future__ import annotations

import csv
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path

__all__ = ["ParsedTable", "ParsedReport", "parse_report", "check_report"]

_VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}
#: SVG elements that may be self-closed (``<path ... />``) in inline SVG.
_SVG_SELF_CLOSING_OK = True


@dataclass
class ParsedTable:
    """A table as read from the HTML: ``rows`` is ``[(data-row, [(column, value, text)])]``."""

    id: str
    csv: str
    columns: list = field(default_factory=list)
    rows: list = field(default_factory=list)


@dataclass
class ParsedReport:
    """What :func:`parse_report` found."""

    title: str = ""
    tables: dict = field(default_factory=dict)
    figures: dict = field(default_factory=dict)  # id -> {"csv": str, "svg": str or None, "missing": str}
    scripts: int = 0
    handlers: list = field(default_factory=list)  # on* attributes
    references: list = field(default_factory=list)  # (tag, attribute, value) of src/href
    text: str = ""
    errors: list = field(default_factory=list)
    ids: list = field(default_factory=list)


class _Parser(HTMLParser):
    def __init__(self, source: str):
        super().__init__(convert_charrefs=True)
        self.source = source
        self.out = ParsedReport()
        self.stack: list[str] = []
        self.table: ParsedTable | None = None
        self.row = None
        self.cell = None
        self.in_title = False
        self.figure = None
        self.svg_depth = 0
        self.svg_start = None
        self.text_parts: list[str] = []
        self.in_style = False
        self.in_th = None

    def _pos(self) -> int:
        line, col = self.getpos()
        lines = self.source.split("\n")
        return sum(len(x) + 1 for x in lines[: line - 1]) + col

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for k, v in attrs:
            if k.lower().startswith("on"):
                self.out.handlers.append((tag, k, v))
            if k in ("src", "href", "xlink:href", "action", "data") and v is not None:
                self.out.references.append((tag, k, v))
            if k == "id":
                self.out.ids.append(v)
        if tag == "script":
            self.out.scripts += 1
        if tag == "svg":
            if self.svg_depth == 0:
                self.svg_start = self._pos()
            self.svg_depth += 1
        if tag not in _VOID:
            self.stack.append(tag)
        if tag == "title" and self.svg_depth == 0:
            self.in_title = True
        if tag == "style":
            self.in_style = True
        if tag == "table":
            self.table = ParsedTable(id=a.get("id", ""), csv=a.get("data-csv", ""))
        elif tag == "th" and self.table is not None:
            self.in_th = a.get("data-column")
        elif tag == "tr" and self.table is not None and "data-row" in a:
            self.row = (int(a["data-row"]), [])
        elif tag == "td" and self.row is not None:
            self.cell = [a.get("data-column"), a.get("data-value"), []]
        if tag == "figure":
            self.figure = a.get("id", "")
            self.out.figures[self.figure] = {"csv": a.get("data-csv", ""), "svg": None, "missing": ""}

    def handle_startendtag(self, tag, attrs):
        # <path ... /> inside SVG, or a void element written as <br/>
        for k, v in attrs:
            if k.lower().startswith("on"):
                self.out.handlers.append((tag, k, v))
            if k in ("src", "href", "xlink:href") and v is not None:
                self.out.references.append((tag, k, v))
            if k == "id":
                self.out.ids.append(v)
        if tag == "script":
            self.out.scripts += 1

    def handle_endtag(self, tag):
        if tag in _VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.out.errors.append(f"line {self.getpos()[0]}: </{tag}> does not close <{self.stack[-1] if self.stack else '(nothing)'}>")
            if tag in self.stack:
                while self.stack and self.stack.pop() != tag:
                    pass
            return
        self.stack.pop()
        if tag == "title":
            self.in_title = False
        if tag == "style":
            self.in_style = False
        if tag == "svg":
            self.svg_depth -= 1
            if self.svg_depth == 0 and self.figure is not None:
                end = self._pos() + len("</svg>")
                self.out.figures[self.figure]["svg"] = self.source[self.svg_start:end]
        if tag == "th":
            if self.table is not None and self.in_th is not None:
                self.table.columns.append(self.in_th)
            self.in_th = None
        if tag == "td" and self.cell is not None and self.row is not None:
            self.row[1].append((self.cell[0], self.cell[1], "".join(self.cell[2]).strip()))
            self.cell = None
        if tag == "tr" and self.row is not None and self.table is not None:
            self.table.rows.append(self.row)
            self.row = None
        if tag == "table" and self.table is not None:
            self.out.tables[self.table.id] = self.table
            self.table = None
        if tag == "figure":
            self.figure = None

    def handle_data(self, data):
        if self.in_title:
            self.out.title += data
        if self.cell is not None:
            self.cell[2].append(data)
        if self.figure is not None and self.svg_depth == 0 and data.strip():
            self.out.figures[self.figure]["missing"] += data
        if not self.in_style and self.svg_depth == 0:
            self.text_parts.append(data)


def parse_report(path) -> ParsedReport:
    """Parse an ``index.html`` (a report or the reproduction index)."""
    source = Path(path).read_text(encoding="utf-8")
    p = _Parser(source)
    p.feed(source)
    p.close()
    if p.stack:
        p.out.errors.append(f"unclosed elements at the end: {p.stack}")
    p.out.text = re.sub(r"\s+", " ", " ".join(p.text_parts))
    return p.out


def _close(text: str, value: str) -> bool:
    """The visible text is the CSV value (numbers: to 6 significant digits)."""
    if value == "":
        return text in ("n/a", "")
    try:
        x = float(value)
    except ValueError:
        return text == value or (value in ("True", "False") and text == value.lower())
    if math.isnan(x):
        return text == "n/a"
    if math.isinf(x):
        return text == ("inf" if x > 0 else "-inf")
    try:
        y = float(text)
    except ValueError:
        return text == value
    return math.isclose(x, y, rel_tol=5e-6, abs_tol=0.0) or x == y


def check_report(path) -> list[str]:
    """Problems found in the report ``path`` (an ``index.html``); empty when it is sound.

    Checks: the tags balance; no script, no ``on*`` attribute; every ``src``/``href`` is a
    fragment or a file in the report's folder (or a sub-folder's ``index.html``) that
    exists; every inline SVG parses as XML; every table names an existing CSV and every
    cell equals that CSV's cell (row ``data-row``, column ``data-column``).
    """
    path = Path(path)
    folder = path.parent
    rep = parse_report(path)
    problems = list(rep.errors)
    if rep.scripts:
        problems.append(f"{rep.scripts} script element(s)")
    for tag, attr, value in rep.handlers:
        problems.append(f"event-handler attribute {attr} on <{tag}>")
    for tag, attr, value in rep.references:
        if value.startswith("#"):
            continue
        if re.match(r"^[a-z][a-z0-9+.-]*:", value, re.I):
            problems.append(f"<{tag} {attr}={value!r}> points outside the report")
            continue
        target = (folder / value).resolve()
        if folder.resolve() not in target.parents and target != folder.resolve():
            problems.append(f"<{tag} {attr}={value!r}> leaves the report's folder")
        elif not target.exists():
            problems.append(f"<{tag} {attr}={value!r}>: no such file")
    dup = {i for i in rep.ids if rep.ids.count(i) > 1}
    if dup:
        problems.append(f"duplicate ids: {sorted(dup)[:5]}")
    for fid, fig in rep.figures.items():
        if fig["svg"] is None:
            continue
        try:
            ET.fromstring(fig["svg"])
        except ET.ParseError as exc:
            problems.append(f"figure {fid}: the SVG does not parse as XML ({exc})")
    cache: dict[str, tuple[list, list]] = {}
    for tid, table in rep.tables.items():
        if not table.csv:
            problems.append(f"table {tid} names no CSV")
            continue
        file = folder / table.csv
        if not file.is_file():
            problems.append(f"table {tid}: no file {table.csv}")
            continue
        if table.csv not in cache:
            with file.open(newline="", encoding="utf-8") as fh:
                rows = list(csv.reader(fh))
            cache[table.csv] = (rows[0], rows[1:])
        header, body = cache[table.csv]
        for i, cells in table.rows:
            if i >= len(body):
                problems.append(f"table {tid}: row {i} is not in {table.csv} ({len(body)} rows)")
                continue
            for column, value, text in cells:
                if column not in header:
                    problems.append(f"table {tid}: {table.csv} has no column {column!r}")
                    continue
                expected = body[i][header.index(column)]
                if value is not None and value != expected:
                    problems.append(f"table {tid} row {i} {column}: data-value {value!r} but {table.csv} has {expected!r}")
                if value is not None and not _close(text, expected):
                    problems.append(f"table {tid} row {i} {column}: shows {text!r} but {table.csv} has {expected!r}")
    return problems
