"""Fuzzing the edge (issue 13), derandomized (tests/conftest.py).

1. Scenario documents built from the schema (every section and key of
   :mod:`mmctl.scenario.validation`) with mutated types, magnitudes and structure, written
   as TOML (sometimes corrupted as text) and loaded, and random ``--set`` strings: the only
   exception that escapes the loader is :class:`MmctlInputError`; a document that loads
   writes back (``scenario_to_toml``) to a scenario with the same hash.
2. Mutated scenarios through ``mmctl simulate`` on short horizons: exit 0 or 2, never a
   traceback, one line on stderr for exit 2, and never a NaN written as a number.

Default run: a small sample; ``-m slow``: >= 10,000 documents and 300 simulations.
"""

import contextlib
import io
import json
import math
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmctl.errors import MmctlInputError
from mmctl.scenario import bundled_scenario_path, load_scenario, parse_scenario, scenario_hash, scenario_to_toml
from mmctl.scenario.validation import TOP_LEVEL_KEYS, _SECTIONS

BASES = ["fig-3.2-known-circle", "fig-3.7-ellipse-pf2", "fig-4.2-unknown-circle", "orbit-circle-position-l0.5",
         "fig-4.6-unknown-ellipse"]
RAW = {name: tomllib.loads(bundled_scenario_path(name).read_text()) for name in BASES}
RAW["spline"] = {**RAW["fig-3.7-ellipse-pf2"], "name": "spline",
                 "path": {"kind": "spline", "waypoints": [[2, 0], [0, 1.5], [-2, 0], [0, -1.5], [1.5, -1]]}}
RAW["fourier"] = {**RAW["fig-3.7-ellipse-pf2"], "name": "fourier",
                  "path": {"kind": "fourier", "x_cos": [2.0, 0.1], "x_sin": [0.0, 0.0], "y_cos": [0.0, 0.0],
                           "y_sin": [1.5, 0.1]}}
KEYS = [(section, key) for section, sec in _SECTIONS.items() for key in sec.keys] + [
    (None, k) for k in TOP_LEVEL_KEYS] + [("robot", "l3"), ("sim", "speed"), (None, "extra")]

# ----------------------------------------------------------------------------- values

HOSTILE_FLOATS = [0.0, -0.0, 1e-300, -1e-300, 1e6, 1e6 + 1, -1e6, 1e7, 1e154, 1.7e308, -1.7e308, math.inf, -math.inf,
                  math.nan, 5e-324, 1e-13, 0.5, -1.0, 2.0, 20.0]
HOSTILE_INTS = [0, 1, -1, 2, 4, 2**31, 2**53 + 1, 2**63 - 1, -(2**63), 10**6, 10**7]


def _values(depth=3):
    scalars = st.one_of(
        st.sampled_from(HOSTILE_FLOATS), st.floats(allow_nan=True, allow_infinity=True),
        st.floats(min_value=-10, max_value=10), st.sampled_from(HOSTILE_INTS), st.integers(-10**6, 10**6),
        st.booleans(), st.text(max_size=12), st.sampled_from(["circle", "pf1", "pf2", "velocity", "gradient", "a\nb", ""]),
    )
    if depth == 0:
        return scalars
    inner = _values(depth - 1)
    return st.one_of(scalars, st.lists(inner, max_size=6), st.dictionaries(st.text(max_size=4), inner, max_size=3),
                     st.lists(st.lists(st.floats(-5, 5), min_size=1, max_size=5), min_size=1, max_size=6))


@st.composite
def documents(draw):
    """A scenario document: a valid base with a few mutations of the schema's keys."""
    base = draw(st.sampled_from(sorted(RAW)))
    doc = json.loads(json.dumps(RAW[base]))
    for _ in range(draw(st.integers(1, 4))):
        section, key = draw(st.sampled_from(KEYS))
        action = draw(st.sampled_from(["set", "set", "set", "delete", "table-type"]))
        if section is None:
            if action == "delete":
                doc.pop(key, None)
            else:
                doc[key] = draw(_values())
            continue
        table = doc.get(section)
        if action == "table-type":
            doc[section] = draw(_values(1))
        elif action == "delete":
            if isinstance(table, dict):
                table.pop(key, None)
        else:
            if not isinstance(table, dict):
                table = doc[section] = {}
            table[key] = draw(_values())
    return doc


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def to_toml(doc: dict) -> str:
    head = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [f"[{json.dumps(k)}]\n" + "\n".join(f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in v.items())
              for k, v in doc.items() if isinstance(v, dict)]
    return "\n".join(head) + "\n\n" + "\n\n".join(tables) + "\n"


@st.composite
def corrupted(draw, text: str):
    """Text-level damage: nesting, long digit runs, cuts, stray characters."""
    kind = draw(st.sampled_from(["none", "none", "nest", "digits", "cut", "insert"]))
    pos = draw(st.integers(0, len(text)))
    if kind == "nest":
        n = draw(st.sampled_from([5, 9, 50, 1000]))
        return text + f"\ndeep = {'[' * n}{']' * n}\n"
    if kind == "digits":
        return text.replace("= 1.0", "= " + "9" * draw(st.sampled_from([19, 20, 45, 400, 5000])), 1)
    if kind == "cut":
        return text[:pos]
    if kind == "insert":
        return text[:pos] + draw(st.sampled_from(["[", "]", "{", "\"", "=", "\n", "\\", "\x00", "#"])) + text[pos:]
    return text


def _load_only_input_errors(doc, text, tmp: Path):
    for attempt in ("dict", "file"):
        try:
            if attempt == "dict":
                s = parse_scenario(doc)
            else:
                (tmp / "s.toml").write_text(text, encoding="utf-8", errors="surrogatepass")
                s = load_scenario(tmp / "s.toml")
        except MmctlInputError:
            continue
        # a scenario that loads writes back to the same scenario
        again = parse_scenario(tomllib.loads(scenario_to_toml(s)))
        assert scenario_hash(again) == scenario_hash(s)


def _documents_test(max_examples):
    @settings(max_examples=max_examples, deadline=None, suppress_health_check=list(HealthCheck))
    @given(doc=documents(), data=st.data())
    def check(doc, data):
        text = data.draw(corrupted(to_toml(doc)))
        with tempfile.TemporaryDirectory() as tmp:
            _load_only_input_errors(doc, text, Path(tmp))

    return check


OVERRIDE_KEYS = [f"{s}.{k}" for s, k in KEYS if s] + ["robot", "path", "robot..l1", "x.y.z", "", "=", " robot.l1 "]
OVERRIDE_ALPHABET = st.characters(codec="utf-8", categories=["L", "N", "P", "S", "Zs", "Cc"])


@st.composite
def overrides(draw):
    key = draw(st.sampled_from(OVERRIDE_KEYS))
    if draw(st.booleans()):
        value = _toml_value(draw(_values(2)))
    else:
        value = draw(st.text(alphabet=OVERRIDE_ALPHABET, max_size=30))
    sep = draw(st.sampled_from(["=", "=", " = ", "", "==", "=\n"]))
    return key + sep + value


def _overrides_test(max_examples):
    @settings(max_examples=max_examples, deadline=None, suppress_health_check=list(HealthCheck))
    @given(base=st.sampled_from(BASES), items=st.lists(overrides(), min_size=1, max_size=3))
    def check(base, items):
        try:
            s = load_scenario(base, items)
        except MmctlInputError:
            return
        assert scenario_hash(parse_scenario(tomllib.loads(scenario_to_toml(s)))) == scenario_hash(s)

    return check


def test_loader_raises_only_input_errors_sample():
    _documents_test(300)()


def test_set_strings_raise_only_input_errors_sample():
    _overrides_test(300)()


@pytest.mark.slow
def test_loader_raises_only_input_errors_10000_documents():
    _documents_test(10_000)()


@pytest.mark.slow
def test_set_strings_raise_only_input_errors_5000():
    _overrides_test(5_000)()


# ----------------------------------------------------------------------------- through simulate

NUMERIC_KEYS = [("robot", k) for k in ("l1", "l2", "mb", "m1", "m2", "Iz")] + [
    ("controller_robot", "l1"), ("path", "radius"), ("path", "center"), ("initial", "q"), ("initial", "v"),
    ("gains", "F_t"), ("gains", "F_k"), ("gains", "F_zeta"), ("sim", "rtol"), ("sim", "atol"), ("sim", "max_step"),
    ("sim", "det_min"), ("estimator", "omega0"), ("estimator", "gamma"), ("estimator", "beta"),
    ("sensor", "noise_std"), ("sensor", "hold")]
MAGNITUDES = st.one_of(st.floats(-1e6, 1e6), st.sampled_from([0.0, 1e-9, 1e-3, 0.5, 1.0, 5.0, 100.0, 1e4, 1e6, -1e6]))


@st.composite
def short_runs(draw):
    base = draw(st.sampled_from(["fig-3.2-known-circle", "fig-3.7-ellipse-pf2", "fig-4.2-unknown-circle"]))
    items = [f"sim.t_final={draw(st.sampled_from([0.05, 0.2, 0.5]))}", "sim.dt_output=0.01",
             "sim.max_wall_time=20"]
    for _ in range(draw(st.integers(1, 3))):
        section, key = draw(st.sampled_from(NUMERIC_KEYS))
        current = RAW[base].get(section, {}).get(key) if isinstance(RAW[base].get(section), dict) else None
        if isinstance(current, list) and current and not isinstance(current[0], list):
            value = [draw(MAGNITUDES) if draw(st.booleans()) else x for x in current]
        else:
            value = draw(MAGNITUDES)
        if draw(st.integers(0, 9)) == 0:
            items.append("gains.allow_unstable=true")
        items.append(f"{section}.{key}={_toml_value(value)}")
    return base, items


def _simulate_test(max_examples):
    from mmctl.cli import main

    @settings(max_examples=max_examples, deadline=None, suppress_health_check=list(HealthCheck))
    @given(run=short_runs())
    def check(run):
        base, items = run
        argv = ["simulate", base]
        for item in items:
            argv += ["--set", item]
        with tempfile.TemporaryDirectory() as tmp:
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    rc = main([*argv, "--out", f"{tmp}/o"])
                except SystemExit as exc:
                    rc = exc.code
            assert rc in (0, 2), (argv, rc, err.getvalue())
            if rc == 2:
                assert len(err.getvalue().splitlines()) == 1, err.getvalue()
                assert not Path(tmp, "o").exists()
                return
            for name in ("timeseries.csv", "metrics.csv"):
                text = Path(tmp, "o", name).read_text()
                assert "nan" not in text.lower(), (argv, name)
                header, *rows = text.splitlines()
                cols = header.split(",")
                for row in rows:
                    for col, cell in zip(cols, row.split(",")):
                        assert "inf" not in cell.lower() or col in ("second_gap",), (argv, name, col, cell)

    return check


def test_simulate_short_runs_exit_0_or_2_sample():
    _simulate_test(12)()


@pytest.mark.slow
def test_simulate_short_runs_exit_0_or_2_300():
    _simulate_test(300)()
