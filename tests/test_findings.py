"""The published findings (reports/) match a fresh computation within the stated tolerances."""

import shutil
from pathlib import Path

import pandas as pd
import pytest

from mmctl.report import findings as F

PUBLISHED = Path(__file__).resolve().parents[1] / "reports"


def published(name: str) -> pd.DataFrame:
    return pd.read_csv(PUBLISHED / name)


def test_every_published_file_is_there_with_a_tolerance_per_column():
    for name in F.FINDINGS_FILES:
        frame = published(name)
        assert len(frame) > 0, name
        assert set(frame.columns) == set(F.TOLERANCES[name]), name
        assert set(F.KEYS[name]) <= set(frame.columns)
    assert (PUBLISHED / "README.md").is_file()


def test_table_3_1_findings_match_a_fresh_computation():
    """The 15 Table 3.1 runs again: side by side and the common scales (ERRATA 5, 10)."""
    frames, table, _ = F.table_3_1_findings()
    for name in ("table_3_1.csv", "table_3_1_scale.csv"):
        assert F.compare_frame(name, published(name), frames[name]) == []
    scale = frames["table_3_1_scale.csv"].set_index("controller")
    # what the README says of them: the literal (3.30) reproduces the PF1 column, the exact one does not
    assert scale.loc["pf1-thesis-3.30", "max_deviation"] < 5e-3 < 5e-2 < scale.loc["pf1-exact", "max_deviation"]
    assert 16.0 < scale.loc["pf1-thesis-3.30", "scale"] < 17.0
    assert len(table) == 15


def test_one_orbit_scenario_matches_a_fresh_computation():
    frames, summaries = F.orbit_findings(["orbit-circle-l0.7"])
    for name in ("orbits.csv", "floquet_exponents.csv"):
        assert F.compare_frame(name, published(name), frames[name], keys_subset=True) == []
    row = frames["orbits.csv"].iloc[0]
    # the internal exponent: Floquet against the closed form of the towed base on a circle
    assert row["internal_exponent_floquet"] == pytest.approx(row["internal_exponent_closed_form"], abs=1e-8)
    assert summaries["orbit-circle-l0.7"]["status"].iloc[0] == "orbit"


def test_readme_is_rendered_from_the_published_csvs():
    text = (PUBLISHED / "README.md").read_text(encoding="utf-8")
    assert text == F.render_readme({name: published(name) for name in F.FINDINGS_FILES})
    # and it states the tolerances and the command
    assert "mmctl reproduce --findings" in text and "Tolerances" in text


def test_the_comparison_sees_a_change_beyond_its_tolerance(tmp_path):
    shutil.copytree(PUBLISHED, tmp_path / "copy")
    copy = tmp_path / "copy"
    assert F.compare_findings(PUBLISHED, copy) == []
    t = published("table_3_1.csv")
    t.loc[0, "pf1_literal_ours"] *= 1 + 1e-7  # within rel 1e-6
    t.to_csv(copy / "table_3_1.csv", index=False, float_format="%.12g")
    assert F.compare_findings(PUBLISHED, copy) == []
    t.loc[0, "pf1_literal_ours"] *= 1 + 1e-5  # beyond
    t.to_csv(copy / "table_3_1.csv", index=False, float_format="%.12g")
    diffs = F.compare_findings(PUBLISHED, copy)
    assert len(diffs) == 1 and "table_3_1.csv" in diffs[0] and "pf1_literal_ours" in diffs[0]
    # a number inside a sentence: one unit of its last printed digit
    shutil.copy(PUBLISHED / "table_3_1.csv", copy / "table_3_1.csv")
    d = published("differences.csv")
    d.loc[0, "finding"] = d.loc[0, "finding"].replace("16.66", "16.67")
    d.to_csv(copy / "differences.csv", index=False)
    assert F.compare_findings(PUBLISHED, copy) == []
    d.loc[0, "finding"] = d.loc[0, "finding"].replace("16.67", "16.69")
    d.to_csv(copy / "differences.csv", index=False)
    assert any("16.69" in line for line in F.compare_findings(PUBLISHED, copy))
    d.loc[0, "finding"] = d.loc[0, "finding"].replace("16.69", "16.66").replace("common", "uncommon")
    d.to_csv(copy / "differences.csv", index=False)
    assert any("text differs" in line for line in F.compare_findings(PUBLISHED, copy))
    # a verdict, a missing row, a missing file
    shutil.copy(PUBLISHED / "differences.csv", copy / "differences.csv")
    pe = published("pe.csv")
    pe.loc[0, "excited"] = not pe.loc[0, "excited"]
    pe.iloc[:-1].to_csv(copy / "pe.csv", index=False, float_format="%.12g")
    lines = F.compare_findings(PUBLISHED, copy)
    assert any("excited" in line for line in lines) and any("only in the published" in line for line in lines)
    (copy / "orbits.csv").unlink()
    assert any(line.startswith("orbits.csv: missing") for line in F.compare_findings(PUBLISHED, copy))


@pytest.mark.slow
def test_mmctl_reproduce_findings_regenerates_the_published_findings(tmp_path, capsys):
    """The one command, in full (about 45 s): every CSV within its tolerances."""
    from mmctl.cli import main

    out = tmp_path / "fresh"
    assert main(["reproduce", "--findings", str(out)]) == 0
    assert "README.md" in capsys.readouterr().out
    assert F.compare_findings(PUBLISHED, out) == []
