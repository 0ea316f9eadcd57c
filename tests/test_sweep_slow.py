"""Sweeps that need the orbit analysis per member (slow): where the periodic orbit is lost."""

import math

import numpy as np
import pytest

from mmctl.sweep import load_sweep, run_sweep

pytestmark = pytest.mark.slow


def test_arm_length_x_radius_loses_the_orbit_at_L_equal_r(tmp_path):
    bundled = load_sweep("arm-length-x-radius")
    assert bundled.analyses == ("simulate", "orbit") and bundled.identity_line
    spacing = 0.2
    spec = {"name": "arm-radius", "base": bundled.base, "analyses": ["orbit"], "charts": {"identity_line": True},
            "axis": [{"name": "radius", "field": "path.radius", "values": [1.0, 1.6]},
                     {"name": "L", "fields": ["robot.l1", "robot.l2"], "scale": [0.5, 0.5], "linspace": [0.6, 2.0, 8]}]}
    frame = run_sweep(spec, out=tmp_path, workers=2, progress=False)
    assert len(frame) == 16 and (frame["status"] == "completed").all()
    for r, rows in frame.groupby("radius"):
        stable = rows.loc[rows["orbit_stable"], "L"].to_numpy()
        lost = rows.loc[~rows["orbit_stable"], "L"].to_numpy()
        assert stable.size and lost.size
        # the boundary lies at L = r, within the grid spacing
        assert stable.max() < r <= lost.min() + 1e-12
        assert lost.min() - stable.max() <= spacing + 1e-12
        assert (lost > stable.max()).all()  # one boundary: every L beyond it has no orbit
        assert set(rows.loc[~rows["orbit_stable"], "orbit_status"]) == {"no-orbit"}
        # the internal exponent of each stable orbit is the towed trailer's -|rate| sqrt((r/L)^2 - 1), rate = eta2_ref = 1
        for _, row in rows[rows["orbit_stable"]].iterrows():
            closed_form = -math.sqrt((r / row["L"]) ** 2 - 1.0)
            assert row["orbit_internal_exponent"] == pytest.approx(closed_form, rel=1e-6)
    for ext in ("svg", "png"):
        assert (tmp_path / f"heatmap_orbit_max_transverse_real.{ext}").stat().st_size > 1000
