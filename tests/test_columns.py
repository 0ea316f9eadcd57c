"""The column registry (mmctl.columns): patterns, the unknown marker, and docs/columns.md generated from it."""

from pathlib import Path

from mmctl.columns import COLUMNS, UNKNOWN, describe, markdown_table

ROOT = Path(__file__).resolve().parents[1]


def test_registry_names_and_patterns():
    assert describe("u3") == ("N", "forward force on the base")
    assert describe("F_zeta_1_3")[0] == "1/s^2 or 1/s" and "1, 3" in describe("F_zeta_1_3")[1]
    assert describe("w2")[0] == "1" and describe("reading_hitch")[1].endswith("(normalized)")
    assert describe("no_such_column") == (UNKNOWN, "")
    assert all(unit and unit != UNKNOWN and meaning for unit, meaning in COLUMNS.values())


def test_timeseries_and_metrics_columns_are_all_registered():
    from mmctl.simulate import METRIC_COLUMNS, TIMESERIES_COLUMNS

    assert [c for c in TIMESERIES_COLUMNS + METRIC_COLUMNS if describe(c)[0] == UNKNOWN] == []


def test_docs_table_is_generated_from_the_registry():
    text = (ROOT / "docs" / "columns.md").read_text()
    assert text.endswith(markdown_table()), "docs/columns.md is stale: regenerate it from mmctl.columns.markdown_table()"
