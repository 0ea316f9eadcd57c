"""Sweeps and Monte Carlo (issue 11): the sweep file, members, executors, resume, tables, CLI.

Tiny sweeps (sim.t_final of a second or less) so that the default run stays lean; the
arm-length x radius boundary is in test_sweep_slow.py.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mmctl.run import run_scenario
from mmctl.cli import main
from mmctl.errors import MmctlInputError
from mmctl.scenario import load_scenario
from mmctl.sweep import build_members, bundled_sweeps, load_sweep, parse_sweep, run_sweep
from mmctl.sweep.executors import DaskExecutor, LocalExecutor
from mmctl.sweep.sampling import inverse_cdf, member_values

ROOT = Path(__file__).resolve().parents[1]

GRID = {
    "name": "grid", "base": "fig-3.2-known-circle", "chunk_size": 2, "set": {"sim": {"t_final": 0.5}},
    "axis": [{"field": "robot.l1", "values": [0.8, 1.0]},
             {"name": "xb0", "field": "initial.q[2]", "linspace": [0.5, 1.5, 3]}],
}
RANDOM = {
    "name": "random", "base": "fig-3.4-known-ellipse-pf1", "mode": "random", "n": 5, "seed": 3, "chunk_size": 2,
    "set": {"sim.t_final": 0.5, "controller_robot": {"mb": 5.0}},
    "axis": [{"field": "robot.mb", "distribution": "lognormal", "median": 5.0, "sigma": 0.3},
             {"name": "yb0", "field": "initial.q[3]", "distribution": "uniform", "low": 1.8, "high": 2.2}],
}
LHS = {
    "name": "lhs", "base": "fig-3.2-known-circle", "mode": "lhs", "n": 5, "seed": 7, "chunk_size": 2,
    "set": {"sim.t_final": 0.5},
    "axis": [{"name": "L", "fields": ["robot.l1", "robot.l2"], "scale": [0.5, 0.5], "distribution": "uniform", "low": 1.6, "high": 2.2},
             {"field": "gains.F_t[0]", "distribution": "normal", "mean": -25.0, "std": 2.0}],
}


def write_toml(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- the sweep file


BAD = [
    ("base = 'fig-3.2-known-circle'\n", "axis"),
    ("[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "base"),
    ("base = 'no-such-scenario'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "base"),
    ("base = 'fig-3.2-known-circle'\nfoo = 1\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "foo"),
    ("base = 'fig-3.2-known-circle'\nmode = 'sobol'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "mode"),
    ("base = 'fig-3.2-known-circle'\nmode = 'random'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "n"),
    ("base = 'fig-3.2-known-circle'\nn = 4\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "n"),
    ("base = 'fig-3.2-known-circle'\nmode = 'lhs'\nn = 0\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "n"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l9'\nvalues = [1.0]\n", "axis[0].field"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n[[axis]]\nfield = 'initial.q[7]'\nvalues = [1.0]\n", "axis[1].field"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nlinspace = [0.5, 1.0]\n", "axis[0].linspace"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nlogspace = [0.0, 1.0, 3]\n", "axis[0].logspace"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = []\n", "axis[0].values"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = ['a']\n", "axis[0].values[0]"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\ndistribution = 'uniform'\nlow = 0.5\nhigh = 1.0\n", "axis[0].distribution"),
    ("base = 'fig-3.2-known-circle'\nmode = 'random'\nn = 3\n[[axis]]\nfield = 'robot.l1'\ndistribution = 'lognormal'\nmedian = 1.0\nsigma = -1.0\n", "axis[0].sigma"),
    ("base = 'fig-3.2-known-circle'\nmode = 'random'\nn = 3\n[[axis]]\nfield = 'robot.l1'\ndistribution = 'normal'\nmean = 1.0\n", "axis[0].std"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\nlow = 2.0\n", "axis[0].low"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0, 2.0]\ntie = 'a'\n[[axis]]\nfield = 'robot.l2'\nvalues = [1.0]\ntie = 'a'\n", "axis[1].tie"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n[[axis]]\nfield = 'robot.l1'\nvalues = [2.0]\n", "axis[1].field"),
    ("base = 'fig-3.2-known-circle'\nmetrics = ['e_pff']\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "metrics[0]"),
    ("base = 'fig-3.2-known-circle'\nanalyses = ['marginz']\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "analyses[0]"),
    ("base = 'fig-3.2-known-circle'\n[set]\nrobot.mb = -1.0\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "robot.mb"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'controller.kind'\nvalues = [1.0]\n", "axis[0].field"),
    ("base = 'fig-4.2-unknown-circle'\n[[axis]]\nfield = 'sensor.seed'\nvalues = [0.5]\n", "axis[0].values"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfields = ['robot.l1', 'robot.l2']\nscale = [0.5]\nvalues = [1.0]\n", "axis[0].scale"),
    ("base = 'fig-3.2-known-circle'\n[[axis]\nfield = 'robot.l1'\n", "bad.toml"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n[requirements]\nfraction = 1.5\n", "requirements.fraction"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n[requirements.max]\ne_pff = 1.0\n", "requirements.max.e_pff"),
    ("base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n[requirements]\norbit_stable = true\n", "requirements.orbit_stable"),
    ("base = 'fig-3.2-known-circle'\nroute = 'gpu'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n", "route"),
]


@pytest.mark.parametrize("text, field", BAD, ids=[f for _, f in BAD])
def test_bad_sweep_file_exits_2_naming_the_field(tmp_path, capsys, text, field):
    spec = write_toml(tmp_path / "bad.toml", text)
    with pytest.raises(MmctlInputError) as err:
        load_sweep(spec)
    assert err.value.field == field
    code = main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"mmctl sweep: error: {field}")
    assert not (tmp_path / "out" / "members.csv").exists()


@pytest.mark.parametrize("options, field", [
    (["--workers", "0"], "--workers"), (["--workers", "two"], "--workers"),
    (["--executor", "slurm"], "--executor"), (["--scheduler", "tcp://x:1"], "--scheduler"),
])
def test_bad_options_exit_2(tmp_path, capsys, options, field):
    spec = write_toml(tmp_path / "s.toml", "base = 'fig-3.2-known-circle'\n[[axis]]\nfield = 'robot.l1'\nvalues = [1.0]\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet", *options]) == 2
    assert capsys.readouterr().err.startswith(f"mmctl sweep: error: {field}")


def test_resume_of_a_different_sweep_is_refused(tmp_path):
    run_sweep(GRID, out=tmp_path, workers=1, progress=False, charts=False)
    other = {**GRID, "axis": [GRID["axis"][0]]}
    with pytest.raises(MmctlInputError, match="different sweep") as err:
        run_sweep(other, out=tmp_path, workers=1, progress=False, resume=True)
    assert err.value.field == "--resume"


def test_bundled_sweeps_load_and_their_descriptions_state_their_size():
    names = bundled_sweeps()
    assert {"arm-length-x-radius", "initial-offset-x-heading", "mass-mismatch-mc", "sensor-noise-x-hold", "adaptation-gain"} <= set(names)
    for name in names:
        spec = load_sweep(name)
        n = len(build_members(spec))
        assert f"{n} members" in spec.description, (name, n, spec.description)
        assert "each today" in spec.description  # the cost per member at today's speed


# ----------------------------------------------------------------------------- sampling and members


def test_grid_is_the_cartesian_product_first_axis_slowest():
    spec = parse_sweep(GRID)
    values = member_values(spec)
    assert [(v["robot.l1"], v["xb0"]) for v in values] == [(a, b) for a in (0.8, 1.0) for b in (0.5, 1.0, 1.5)]


def test_tied_axes_move_together():
    spec = parse_sweep({**GRID, "axis": [
        {"field": "robot.l1", "values": [0.7, 0.8, 0.9], "tie": "arm"},
        {"field": "robot.l2", "values": [0.6, 0.5, 0.4], "tie": "arm"},
        {"field": "path.radius", "values": [1.9, 2.5]}]})
    values = member_values(spec)
    assert len(values) == 6
    assert [(v["robot.l1"], v["robot.l2"]) for v in values[::2]] == [(0.7, 0.6), (0.8, 0.5), (0.9, 0.4)]
    lhs = parse_sweep({**LHS, "axis": [
        {"field": "robot.l1", "distribution": "uniform", "low": 0.5, "high": 1.0, "tie": "arm"},
        {"field": "robot.l2", "distribution": "uniform", "low": 2.0, "high": 4.0, "tie": "arm"}]})
    for v in member_values(lhs):  # the same variate u
        assert (v["robot.l1"] - 0.5) / 0.5 == pytest.approx((v["robot.l2"] - 2.0) / 2.0, abs=1e-12)


def test_lhs_has_one_member_per_stratum_and_random_is_seeded():
    n = 16
    spec = parse_sweep({**LHS, "n": n, "axis": [
        {"field": "robot.l1", "distribution": "uniform", "low": 0.5, "high": 1.3},
        {"field": "path.radius", "distribution": "uniform", "low": 1.5, "high": 2.5}]})
    values = member_values(spec)
    for name, low, high in (("robot.l1", 0.5, 1.3), ("path.radius", 1.5, 2.5)):
        strata = sorted(int((v[name] - low) / (high - low) * n) for v in values)
        assert strata == list(range(n))
    rnd = parse_sweep({**RANDOM, "n": 200})
    a, b = member_values(rnd), member_values(rnd)
    assert a == b
    assert a != member_values(parse_sweep({**RANDOM, "n": 200, "seed": 4}))
    yb = np.array([v["yb0"] for v in a])
    assert yb.min() >= 1.8 and yb.max() < 2.2


def test_inverse_cdfs_against_closed_forms():
    from mmctl.sweep.spec import Axis
    from scipy import stats

    u = np.array([0.5, stats.norm.cdf(1.0), stats.norm.cdf(-2.0)])
    normal = Axis(fields=("a.b",), name="x", distribution="normal", params=(3.0, 0.5))
    assert inverse_cdf(normal, u) == pytest.approx([3.0, 3.5, 2.0], abs=1e-12)
    lognormal = Axis(fields=("a.b",), name="x", distribution="lognormal", params=(5.0, 0.2))
    assert inverse_cdf(lognormal, u) == pytest.approx([5.0, 5.0 * math.exp(0.2), 5.0 * math.exp(-0.4)], rel=1e-12)
    integers = Axis(fields=("a.b",), name="x", distribution="integers", params=(0.0, 10.0))
    assert list(inverse_cdf(integers, np.array([0.0, 0.099, 0.1, 0.999]))) == [0, 0, 1, 9]


def test_member_overrides_are_the_scenario_machinery():
    spec = parse_sweep(LHS)
    for m in build_members(spec):
        s = load_scenario("fig-3.2-known-circle", m.overrides)
        assert s.robot.l1 == s.robot.l2 == pytest.approx(m.values["L"] / 2, rel=1e-15)
        assert s.gains.F_t == (m.values["gains.F_t[0]"], -10.0)  # only the element swept
        assert s.sim.t_final == 0.5
    grid = build_members(parse_sweep(GRID))
    assert load_scenario("fig-3.2-known-circle", grid[4].overrides).initial.q == (0.0, 0.7853981633974483, 1.0, 3.0, 0.0)
    seeds = parse_sweep({"base": "fig-4.2-unknown-circle", "axis": [{"field": "sensor.seed", "values": [3, 4]}]})
    assert seeds.axes[0].integer
    assert build_members(seeds)[1].overrides[-1] == "sensor.seed=4"


# ----------------------------------------------------------------------------- rows: executors, single runs


@pytest.fixture(scope="module")
def warm_engine():
    """The compiled engine's kernels in numba's cache (compiled here when cold), so that route = "auto" is the engine."""
    from mmctl.engine.cache import cache_is_warm
    from mmctl.engine.warmup import warm_up

    warm_up()
    assert cache_is_warm()


@pytest.fixture(scope="module")
def reference_rows(warm_engine):
    """Each sweep with the local executor and 1 worker (in this process), on the compiled ensemble route."""
    rows = {s["name"]: run_sweep(s, workers=1, progress=False) for s in (GRID, RANDOM, LHS)}
    assert {r.attrs["route"] for r in rows.values()} == {"engine"}
    return rows


def _same_rows_with(executor, reference_rows, tmp_path):
    for spec in (GRID, RANDOM, LHS):
        ref = reference_rows[spec["name"]]
        assert len(ref) == len(build_members(parse_sweep(spec)))
        assert (ref["status"] == "completed").all()
        out = tmp_path / f"{spec['name']}-{executor.name}"
        rows = run_sweep(spec, executor=executor, progress=False, out=out, charts=False)
        pd.testing.assert_frame_equal(rows, ref, check_exact=True)
        # and what was written is the same table
        pd.testing.assert_frame_equal(pd.read_parquet(out / "members.parquet"), ref, check_exact=True)


def test_rows_do_not_depend_on_the_number_of_local_workers(reference_rows, tmp_path):
    _same_rows_with(LocalExecutor(workers=2), reference_rows, tmp_path)


@pytest.mark.slow
def test_rows_are_the_same_on_a_dask_cluster(reference_rows, tmp_path):
    dask = DaskExecutor(workers=2)
    try:
        assert len(dask.client.scheduler_info()["workers"]) == 2
        _same_rows_with(dask, reference_rows, tmp_path)
    finally:
        dask.close()


@pytest.mark.slow
def test_sweep_on_a_dask_scheduler_address_from_the_command_line(reference_rows, tmp_path, capsys):
    import logging

    from dask.distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, silence_logs=logging.ERROR)
    try:
        path = tmp_path / "grid.toml"
        lines = ['name = "grid"', 'base = "fig-3.2-known-circle"', "chunk_size = 2", "[set]", "sim.t_final = 0.5",
                 "[[axis]]", 'field = "robot.l1"', "values = [0.8, 1.0]",
                 "[[axis]]", 'name = "xb0"', 'field = "initial.q[2]"', "linspace = [0.5, 1.5, 3]"]
        write_toml(path, "\n".join(lines) + "\n")
        code = main(["sweep", str(path), "--out", str(tmp_path / "o"), "--executor", "dask",
                     "--scheduler", cluster.scheduler_address, "--quiet"])
        assert code == 0, capsys.readouterr().err
        pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "o" / "members.parquet"), reference_rows["grid"], check_exact=True)
    finally:
        cluster.close()


def test_members_equal_single_simulate_runs(reference_rows, tmp_path):
    rng = np.random.default_rng(0)
    for spec in (GRID, RANDOM, LHS):
        frame = reference_rows[spec["name"]]
        members = build_members(parse_sweep(spec))
        for k in rng.choice(len(members), size=2, replace=False):
            m = members[k]
            row = frame.loc[frame["member"] == m.id].iloc[0]
            for axis_name, value in m.values.items():
                assert row[axis_name] == value
            result = run_scenario(load_scenario(spec["base"], m.overrides)).result
            assert abs(row["e_pf"] - result.metrics["e_pf"]) <= 1e-9 * abs(result.metrics["e_pf"])
            assert row["final_dist"] == pytest.approx(result.metrics["final_dist"], rel=1e-9, abs=1e-15)
            assert row["max_abs_u"] == pytest.approx(result.metrics["max_abs_u"], rel=1e-9)
            assert row["status"] == result.metrics["status"]
    # and one member through the command line, as a user would re-run it
    m = build_members(parse_sweep(RANDOM))[2]
    out = tmp_path / "single"
    assert main(["simulate", RANDOM["base"], *sum((["--set", o] for o in m.overrides), []), "--out", str(out)]) == 0
    single = pd.read_csv(out / "metrics.csv")
    row = reference_rows["random"].iloc[2]
    assert abs(row["e_pf"] - single["e_pf"][0]) <= 1e-9 * abs(single["e_pf"][0])


def test_single_run_route_equals_the_engine_route(reference_rows):
    from mmctl.simulate import METRIC_COLUMNS

    for spec in (GRID, RANDOM, LHS):
        single = run_sweep({**spec, "route": "single"}, workers=1, progress=False)
        assert single.attrs["route"] == "single"
        engine = reference_rows[spec["name"]]
        assert list(single.columns) == list(engine.columns)
        assert (single["status"] == engine["status"]).all() and (single["reason"] == engine["reason"]).all()
        for col in ("e_pf", "final_dist", "max_abs_u", "winding", "laps", "min_abs_det", "t_end"):
            assert np.allclose(single[col], engine[col], rtol=1e-9, atol=1e-13), col
        members = build_members(parse_sweep(spec))
        result = run_scenario(load_scenario(spec["base"], members[1].overrides)).result
        assert all(single.iloc[1][k] == result.metrics[k] for k in METRIC_COLUMNS)  # the very same numbers


def test_members_the_engine_does_not_cover_fall_back_to_single_runs():
    from mmctl.sweep.evaluate import resolve_route

    # the compiled engine integrates with DOP853 only
    route, note = resolve_route("auto", load_scenario("fig-4.2-unknown-circle", ["sim.method=\"RK45\""]))
    assert route == "single" and note.startswith("falling back to single runs: sim.method")
    # single runs of the adaptive circle carry the estimates' columns (the true path is the loop's)
    spec = {"base": "fig-4.2-unknown-circle", "route": "single", "set": {"sim.t_final": 0.3},
            "axis": [{"field": "estimator.gamma", "values": [2.0, 20.0]}]}
    rows = run_sweep(spec, workers=1, progress=False)
    assert rows.attrs["route"] == "single" and (rows["status"] == "completed").all()
    result = run_scenario(load_scenario("fig-4.2-unknown-circle", ["sim.t_final=0.3", "estimator.gamma=20.0"])).result
    assert rows.iloc[1]["e_pf"] == result.metrics["e_pf"]
    c_err = math.hypot(result.timeseries["c1_hat"].iloc[-1] - 1.0, result.timeseries["c2_hat"].iloc[-1] - 1.0)
    assert rows.iloc[1]["c_hat_error"] == pytest.approx(c_err, rel=1e-12)  # true centre (1, 1) of Fig. 4.2


def test_held_sensor_members_run_in_the_ensemble_with_their_estimate_columns(warm_engine, monkeypatch):
    """Adaptive members with a sample-and-hold sensor share one compiled ensemble call; their rows (the
    estimates' columns included) equal the numpy sampled-data runs (simulate_sampled) to 1e-7."""
    from mmctl.simulate import METRIC_COLUMNS
    from mmctl.sweep.evaluate import ChunkJob, evaluate_chunk

    spec = {"base": "fig-4.2-unknown-circle", "set": {"sim.t_final": 2.0},
            "axis": [{"field": "sensor.noise_std", "values": [0.0, 0.01]}, {"field": "sensor.hold", "values": [0.02, 0.05]}]}
    members = build_members(parse_sweep(spec))
    job = ChunkJob(chunk=0, base="fig-4.2-unknown-circle", members=tuple(members), analyses=(), metrics=METRIC_COLUMNS, route="engine")
    out = evaluate_chunk(job)
    assert out["route"] == "ensemble"
    monkeypatch.setenv("MMCTL_ENGINE", "numpy")  # simulate -> simulate_sampled
    for m, row in zip(members, out["rows"]):
        assert row["status"] == "completed"
        ref = evaluate_chunk(ChunkJob(chunk=1, base=job.base, members=(m,), analyses=(), metrics=METRIC_COLUMNS,
                                      route="single"))["rows"][0]
        for col in ("e_pf", "final_dist", "max_abs_u", "min_abs_det", "r_hat_error", "c_hat_error", "c_hat_rate"):
            assert row[col] == pytest.approx(ref[col], rel=1e-7, abs=1e-9), col


def test_a_member_that_leaves_the_domain_or_is_invalid_is_a_row(tmp_path, warm_engine):
    spec = {"name": "domain", "base": "fig-3.4-known-ellipse-pf1", "set": {"sim.t_final": 0.6},
            "axis": [{"name": "heading0", "field": "initial.q[4]", "values": [0.0, -1.5]},
                     {"field": "robot.mb", "values": [5.0, -1.0]}]}
    frame = run_sweep(spec, out=tmp_path, workers=1, progress=False)
    single = run_sweep({**spec, "route": "single"}, workers=1, progress=False)
    assert frame.attrs["route"] == "engine"
    assert list(frame["status"]) == list(single["status"]) == ["completed", "invalid", "stopped", "invalid"]
    assert list(frame["reason"]) == list(single["reason"])
    stopped = frame.iloc[2]
    assert stopped["stop_code"] == "det" and stopped["reason"].startswith("det at t = ")
    assert 0 < stopped["t_end"] < 0.6 and math.isfinite(stopped["e_pf"])  # what it computed is kept
    for _, bad in frame[frame["status"] == "invalid"].iterrows():
        assert bad["stop_code"] == "invalid" and "robot.mb" in bad["reason"] and math.isnan(bad["e_pf"])
    summary = pd.read_csv(tmp_path / "summary.csv")
    e_pf = summary[summary["metric"] == "e_pf"].iloc[0]
    assert e_pf["count"] == 2 and e_pf["failures"] == 3
    assert e_pf["failures_by_reason"] == "det=1; invalid=2"
    # an initial state outside the domain (arm folded: theta2 = pi, the decoupling matrix is singular)
    folded = {"name": "folded", "base": "fig-3.4-known-ellipse-pf1", "set": {"sim.t_final": 0.3},
              "axis": [{"field": "initial.q[1]", "values": [0.7853981633974483, math.pi]}]}
    for route in ("auto", "single"):
        rows = run_sweep({**folded, "route": route}, workers=1, progress=False)
        assert list(rows["status"]) == ["completed", "invalid"] and rows["stop_code"].iloc[1] == "initial-domain"
        assert rows["reason"].iloc[1].startswith("initial: the initial state is outside the controller's domain: decoupling")
        assert rows.iloc[1].drop(["member", "initial.q[1]", "status", "reason", "stop_code"]).isna().all()


def test_tables_and_charts(tmp_path, reference_rows):
    for spec, expected in ((GRID, "heatmap_e_pf"), (RANDOM, "mc_e_pf"),
                           ({**GRID, "name": "line", "axis": [GRID["axis"][0]]}, "e_pf_vs_robot.l1")):
        out = tmp_path / spec["name"]
        frame = run_sweep(spec, out=out, workers=1, progress=False)
        csv = pd.read_csv(out / "members.csv", keep_default_na=False, na_values=[""])
        for col in ("e_pf", "final_dist", "max_abs_u", "laps"):
            assert np.array_equal(csv[col].to_numpy(), frame[col].to_numpy())  # %.17g round-trips
        assert list(csv.columns[:1 + len(spec["axis"])]) == ["member", *(a.get("name", a.get("field")) for a in spec["axis"])]
        summary = pd.read_csv(out / "summary.csv")
        row = summary[summary["metric"] == "final_dist"].iloc[0]
        v = frame["final_dist"].to_numpy()
        assert row["count"] == len(v) and row["mean"] == pytest.approx(v.mean(), rel=1e-11)
        assert row["q95"] == pytest.approx(np.quantile(v, 0.95), rel=1e-11)
        for ext, magic in (("svg", b"<?xml"), ("png", b"\x89PNG")):
            assert (out / f"{expected}.{ext}").read_bytes()[:5].startswith(magic)
        manifest = json.loads((out / "manifest.json").read_text())
        assert sum(len(c) for c in manifest["chunks"]) == len(frame) == manifest["members"]


# ----------------------------------------------------------------------------- kill -9 and resume, progress


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc")
def test_kill_9_then_resume_equals_the_uninterrupted_sweep(tmp_path, warm_engine):
    spec = {"name": "killed", "base": "fig-3.2-known-circle", "set": {"sim.t_final": 20.0}, "chunk_size": 2,
            "axis": [{"field": "robot.l1", "linspace": [0.8, 1.1, 6]}, {"field": "path.radius", "values": [1.9, 2.1, 2.3, 2.5]}]}
    path = tmp_path / "killed.toml"
    lines = ['name = "killed"', 'base = "fig-3.2-known-circle"', "chunk_size = 2", "[set]", "sim.t_final = 20.0",
             "[[axis]]", 'field = "robot.l1"', "linspace = [0.8, 1.1, 6]", "[[axis]]", 'field = "path.radius"', "values = [1.9, 2.1, 2.3, 2.5]"]
    write_toml(path, "\n".join(lines) + "\n")
    uninterrupted = run_sweep(spec, workers=1, progress=False)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "mmctl.cli", "sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    chunks = out / "chunks"
    deadline = time.monotonic() + 120
    workers = []
    while time.monotonic() < deadline:
        workers = _children(proc.pid) or workers
        if chunks.is_dir() and len(list(chunks.glob("chunk-*.pkl"))) >= 3:
            break
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = len(list(chunks.glob("chunk-*.pkl")))
    assert 3 <= finished < 12, finished  # killed mid-way
    assert workers, "the local executor with 2 workers ran no worker processes"
    time.sleep(1.0)
    alive = [p for p in workers if Path(f"/proc/{p}").exists() and "Z" not in (Path(f"/proc/{p}") / "stat").read_text().rsplit(")", 1)[1].split()[0]]
    assert not alive, f"workers {alive} outlived their parent"
    assert json.loads((out / "manifest.json").read_text())["route"] == uninterrupted.attrs["route"] == "engine"
    resumed = run_sweep(path, out=out, workers=2, resume=True, progress=False)
    assert resumed.attrs["computed"] == len(uninterrupted) - 2 * finished
    pd.testing.assert_frame_equal(resumed, uninterrupted, check_exact=True)
    assert list(resumed["member"]) == list(range(24))  # none lost, none twice


def test_progress_on_stderr_and_only_the_summary_on_stdout(tmp_path, capsys, monkeypatch, warm_engine):
    import mmctl.cli._common as common

    path = write_toml(tmp_path / "p.toml", "base = 'fig-3.2-known-circle'\n[set]\nsim.t_final = 0.3\n"
                      "[[axis]]\nfield = 'robot.l1'\nvalues = [0.9, 1.0, 1.1]\n")
    # stderr not a terminal (piped): no bar, stdout the summary only
    assert main(["sweep", str(path), "--workers", "1", "--out", str(tmp_path / "p")]) == 0
    piped = capsys.readouterr()
    assert "%|" not in piped.err and "%|" not in piped.out
    assert piped.out.startswith("members    3: 3 completed\n")
    # on a terminal: the bar (members done, members/s, failures) and the route note on stderr
    monkeypatch.setattr(common, "_isatty", lambda stream: True)
    assert main(["sweep", str(path), "--workers", "1", "--out", str(tmp_path / "a")]) == 0
    loud = capsys.readouterr()
    assert "3/3" in loud.err and "member/s" in loud.err and "failures=0" in loud.err
    assert "compiled ensemble integrator" in loud.err  # the route note
    assert loud.out.startswith("members    3: 3 completed\n") and "%|" not in loud.out
    assert main(["sweep", str(path), "--workers", "1", "--out", str(tmp_path / "b"), "--quiet"]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == ""
    assert quiet.out.splitlines()[0] == loud.out.splitlines()[0] == piped.out.splitlines()[0]


def test_orbit_adapter_hands_the_members_run_to_analyze_orbit():
    """The one adapter to analyze_orbit: the member's run is the analysis' transient, and the
    columns are the analysis' own numbers (the towed-base closed form on the circle, L = 1 < r)."""
    from mmctl.analysis.orbits import analyze_orbit
    from mmctl.assemble import initial_state, sim_options
    from mmctl.sweep.evaluate import ORBIT_COLUMNS, orbit_columns

    scenario = load_scenario("orbit-circle-l0.5", ["sim.t_final=8.0"])
    run = run_scenario(scenario)
    cols = orbit_columns(scenario, run.loop, run.result)
    assert set(cols) == set(ORBIT_COLUMNS) and cols["orbit_stable"]
    assert cols["orbit_internal_exponent"] == pytest.approx(-math.sqrt((1.9 / 1.0) ** 2 - 1.0), rel=1e-6)
    direct = analyze_orbit(run.loop, initial_state(scenario, run.loop), transient=run.result,
                           sim_options=sim_options(scenario), name=scenario.name)
    assert cols["orbit_period"] == direct.period and cols["orbit_verdict"] == direct.verdict


def test_requirements_verdict_and_the_review_page(tmp_path, capsys, reference_rows):
    ref = reference_rows["grid"]
    bound = float(np.median(ref["final_dist"]))
    meeting = int((ref["final_dist"] <= bound).sum())
    assert 0 < meeting < len(ref)
    for fraction, code in ((meeting / len(ref), 0), (min(1.0, (meeting + 1) / len(ref)), 3)):
        path = tmp_path / f"req-{code}.toml"
        lines = ['name = "grid"', 'base = "fig-3.2-known-circle"', "chunk_size = 2", "[set]", "sim.t_final = 0.5",
                 "[[axis]]", 'field = "robot.l1"', "values = [0.8, 1.0]",
                 "[[axis]]", 'name = "xb0"', 'field = "initial.q[2]"', "linspace = [0.5, 1.5, 3]",
                 "[requirements]", f"fraction = {fraction!r}", "[requirements.max]", f"final_dist = {bound!r}"]
        write_toml(path, "\n".join(lines) + "\n")
        out = tmp_path / f"out-{code}"
        assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == code
        printed = capsys.readouterr().out
        assert f"verdict    {'PASS' if code == 0 else 'FAIL'}: {meeting} of {len(ref)} members" in printed
        verdict = pd.read_csv(out / "verdict.csv")
        assert list(verdict["requirement"]) == ["completed", f"final_dist <= {bound:g}", "every requirement"]
        assert list(verdict["meeting"]) == [len(ref), meeting, meeting]
        assert list(verdict["passed"]) == [True, code == 0, code == 0]
        members = pd.read_parquet(out / "members.parquet")
        assert list(members["meets_requirements"]) == list(ref["final_dist"] <= bound)
        pd.testing.assert_frame_equal(members.drop(columns="meets_requirements"), ref, check_exact=True)  # no row changed
        page = (out / "index.html").read_text(encoding="utf-8")
        assert f"Verdict: {'PASS' if code == 0 else 'FAIL'}" in page
        assert page.count("<svg") == 2 and "<script" not in page  # the two heat maps inline, no script
    # the requirements change no member: the same fingerprint, so a resume keeps the chunks
    assert json.loads((tmp_path / "out-0" / "manifest.json").read_text())["fingerprint"] == parse_sweep(GRID).fingerprint()


def test_mmctl_report_of_a_sweep_writes_its_review_page(tmp_path, capsys, warm_engine):
    from mmctl.sweep.spec import is_sweep

    assert is_sweep("mass-mismatch-mc") and not is_sweep("fig-3.2-known-circle")
    path = write_toml(tmp_path / "s.toml", "base = 'fig-3.2-known-circle'\n[set]\nsim.t_final = 0.3\n"
                      "[[axis]]\nfield = 'robot.l1'\nvalues = [0.9, 1.1]\n[requirements.max]\nfinal_dist = 1e-9\n")
    assert is_sweep(path) and not is_sweep(ROOT / "mmctl" / "scenarios" / "fig-3.2-known-circle.toml")
    assert main(["report", str(path), "--out", str(tmp_path / "r"), "--quiet"]) == 3  # no member within 1 nm after 0.3 s
    out = capsys.readouterr().out
    assert "verdict    FAIL: 0 of 2 members" in out
    assert "Verdict: FAIL" in (tmp_path / "r" / "index.html").read_text(encoding="utf-8")
    assert main(["report", str(path), "--out", str(tmp_path / "r2"), "--set", "robot.l1=1.0"]) == 2
    assert capsys.readouterr().err.startswith("mmctl report: error: --set")


def test_gains_analysis_gives_each_members_linear_margins():
    """analyses = ["gains"]: the margins of each member's linear subsystems; the velocity-tracking
    tangential loop v = F_k e is k/s (crossover |F_k|, phase margin 90 deg): delay margin pi / (2 |F_k|)."""
    spec = {"base": "fig-3.4-known-ellipse-pf1", "set": {"sim.t_final": 0.3}, "analyses": ["gains"],
            "axis": [{"field": "gains.F_k[0]", "values": [-28.0, -10.0, -4.0]}]}
    rows = run_sweep(spec, workers=1, progress=False)
    k = rows["gains.F_k[0]"].to_numpy()
    assert list(k) == [-28.0, -10.0, -4.0]
    assert np.allclose(rows["gains_tangential_max_pole_real"], k, rtol=1e-12)
    assert np.allclose(rows["gains_tangential_phase_margin"], 90.0, rtol=1e-9)
    assert np.allclose(rows["gains_tangential_delay_margin"], np.pi / (2 * np.abs(k)), rtol=1e-6)
    # xi and zeta are untouched by the axis: the thesis gains' margins on every row (gains --check)
    assert np.allclose(rows["gains_xi_delay_margin"], 0.1294823, rtol=1e-5)
    assert (rows["status"] == "completed").all()
