"""Persistence-of-excitation analysis: closed forms of the sliding Gram matrix and the verdicts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from mmctl.analysis.excitation import (
    parameter_excitation,
    persistence_of_excitation,
    regressor_from_timeseries,
    sliding_gram,
)
from mmctl.run import run_scenario
from mmctl.errors import MmctlInputError
from mmctl.scenario import load_scenario

W = 0.5
T = np.linspace(0.0, 60.0, 6001)


def frame(phi):
    return pd.DataFrame({"t": T, "phi1": phi[:, 0], "phi2": phi[:, 1], "phi3": phi[:, 2]})


def test_sliding_gram_closed_form():
    """phi = (1, cos wt, sin wt) over one period: G = T0 diag(1, 1/2, 1/2), for every window."""
    phi = np.stack([np.ones_like(T), np.cos(W * T), np.sin(W * T)], axis=-1)
    T0 = 2 * np.pi / W
    t_end, G = sliding_gram(T, phi, T0)
    assert t_end[0] == pytest.approx(T0, abs=0.01)
    expected = T0 * np.diag([1.0, 0.5, 0.5])
    assert np.allclose(G, expected, atol=2e-3 * T0)  # trapezoid on a 0.01 s grid, interpolated start


def test_parameter_excitation_schur_complement():
    G = np.array([[4.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 3.0]])
    exc, lam, V = parameter_excitation(G)
    assert np.allclose(exc, 1.0 / np.diag(np.linalg.inv(G)))
    assert np.allclose(lam, np.linalg.eigvalsh(G))
    singular = np.diag([0.0, 2.0, 3.0])
    exc, lam, _ = parameter_excitation(singular)
    assert exc[0] < 1e-20 and exc[1:] == pytest.approx([2.0, 3.0])


def test_verdicts_on_the_converged_orbit_and_with_excitation():
    # the converged circle orbit: xi2 = 0, pdot rotating -> r not excited, c excited
    orbit = np.stack([np.zeros_like(T), -0.95 * np.sin(W * T), 0.95 * np.cos(W * T)], axis=-1)
    a = persistence_of_excitation(frame(orbit), window=4 * np.pi)
    assert not a.verdicts["r"].excited and a.verdicts["c1"].excited and a.verdicts["c2"].excited
    assert a.frame["vmin_r"].abs().min() > 0.999
    assert a.verdicts["c1"].final_level == pytest.approx(0.95**2 / 2, rel=1e-2)  # e/T0 = |pdot|^2 / 2
    assert "NOT persistently excited" in a.summary() and "delta = 0.0001" in a.summary()
    # a transient of xi2 that dies out: excited in early windows only -> not persistently
    transient = orbit.copy()
    transient[:, 0] = np.exp(-T)
    b = persistence_of_excitation(frame(transient), window=4 * np.pi)
    assert not b.verdicts["r"].excited and b.frame["rel_r"].iloc[0] > 1e-2
    # a radial oscillation (xi2 = 0.3 sin 3t) excites r too
    excited = orbit.copy()
    excited[:, 0] = 0.3 * np.sin(3 * T)
    c = persistence_of_excitation(frame(excited), window=4 * np.pi)
    assert all(v.excited for v in c.verdicts.values())
    cols = {"t", "lambda_min", "lambda_max", "cond", "exc_r", "exc_c1", "exc_c2"}
    assert cols <= set(c.frame.columns)
    # the window too short to see the rotation: one direction of c looks weak
    d = persistence_of_excitation(frame(orbit), window=0.5, threshold=0.05)
    assert not (d.verdicts["c1"].excited and d.verdicts["c2"].excited)


def test_errors():
    phi = np.zeros((len(T), 3))
    with pytest.raises(MmctlInputError, match="longer than the run"):
        persistence_of_excitation(frame(phi), window=100.0)
    with pytest.raises(MmctlInputError, match="threshold"):
        persistence_of_excitation(frame(phi), window=1.0, threshold=2.0)
    with pytest.raises(MmctlInputError, match="regressor"):
        regressor_from_timeseries(pd.DataFrame({"t": T}))


def test_regressor_recomputed_from_state_columns():
    ts = run_scenario(load_scenario("fig-4.2-unknown-circle", ["sim.t_final=1", "sim.dt_output=0.1"])).result.timeseries
    _, phi = regressor_from_timeseries(ts)
    _, again = regressor_from_timeseries(ts.drop(columns=["phi1", "phi2", "phi3"]))
    assert np.allclose(phi, again, atol=1e-12)
