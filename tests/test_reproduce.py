"""Reproduction of Chapter 3 (Table 3.1 through one common scale, ERRATA 10)."""

import numpy as np
import pandas as pd
import pytest

from mmctl.report.reproduce import CHAPTER3_FIGURES, THESIS_TABLE_3_1, fit_common_scale, reproduce, table_3_1, table_3_1_scenarios


def test_common_scale_is_least_squares():
    ours = np.array([1.0, 2.0, 3.0])
    thesis = 16.7 * ours * np.array([1.01, 0.99, 1.0])
    s = fit_common_scale(ours, thesis)
    grid = np.linspace(16, 17.5, 3001)
    best = grid[np.argmin([np.sum((g * ours - thesis) ** 2) for g in grid])]
    assert abs(s - best) < 1e-3


def test_table_rows_and_ratios():
    e = {(ic, "pf2"): THESIS_TABLE_3_1[ic][1] / 10.0 for ic in THESIS_TABLE_3_1}
    t = table_3_1(e)
    assert list(t.columns) == ["ic", "controller", "e_pf", "e_pf_thesis", "scale", "ratio"]
    np.testing.assert_allclose(t["scale"], 10.0)
    np.testing.assert_allclose(t["ratio"], 1.0)


@pytest.mark.slow
def test_reproduce_table_3_1(tmp_path):
    """Our (3.42) times one common scale matches the thesis's PF1 column with the literal (3.30)."""
    # Chapter 3 only, without the per-figure reports (those are tested in test_reproduce_report.py)
    names = list(CHAPTER3_FIGURES) + [n for _, _, n in table_3_1_scenarios()]
    summary = reproduce(tmp_path, jobs=2, reports=False, names=names)
    assert str(tmp_path) in summary
    table = pd.read_csv(tmp_path / "table_3_1.csv")
    assert len(table) == 15
    literal = table[table.controller == "pf1-thesis-3.30"]
    # ERRATA 10: the thesis's values are ~16.7 x the integral (3.42)
    assert 16.0 < literal["scale"].iloc[0] < 17.5
    assert np.all(np.abs(literal["ratio"] - 1.0) < 0.01)
    for name in ("fig-3.2-known-circle", "fig-3.4-known-ellipse-pf1", "fig-3.7-ellipse-pf2", "table-3.1-ic5-pf2"):
        for f in ("timeseries.csv", "metrics.csv", "trajectory.svg"):
            assert (tmp_path / name / f).exists()
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert (runs["status"] == "completed").all()
