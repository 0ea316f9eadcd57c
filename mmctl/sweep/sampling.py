"""The members of a sweep: grid, random and Latin-hypercube sampling of its axes.

Axes with the same ``tie`` group form one dimension: in a grid they take the same index,
in the sampled modes the same uniform variate :math:`u \\in [0, 1)`, mapped through each
axis's inverse CDF (a finite axis picks its value number :math:`\\lfloor u k \\rfloor`).  The
members are a pure function of the spec (and its seed): the same spec gives the same
members on every machine, executor and number of workers.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy import stats
from scipy.stats import qmc

from mmctl.sweep.spec import Axis, SweepSpec

__all__ = ["axis_groups", "member_values", "inverse_cdf"]


def axis_groups(spec: SweepSpec) -> list[list[int]]:
    """Indices of the axes, grouped into the sweep's dimensions (tied axes together), in file order."""
    groups: list[list[int]] = []
    by_tie: dict[str, list[int]] = {}
    for i, axis in enumerate(spec.axes):
        if axis.tie is None:
            groups.append([i])
        elif axis.tie in by_tie:
            by_tie[axis.tie].append(i)
        else:
            by_tie[axis.tie] = [i]
            groups.append(by_tie[axis.tie])
    return groups


def inverse_cdf(axis: Axis, u: np.ndarray) -> np.ndarray:
    """Values of ``axis`` at the uniform variates ``u``, shape (n,) -> (n,).

    ``uniform(low, high)``: ``low + u (high - low)``; ``normal(mean, std)``; ``lognormal(median,
    sigma)``: ``median * exp(sigma * Phi^-1(u))``; ``integers(low, high)``: ``floor(low + u (high - low))``;
    a finite axis: its value number ``floor(u k)``.
    """
    u = np.asarray(u, dtype=float)
    if axis.values is not None:
        k = len(axis.values)
        return np.asarray(axis.values, dtype=float)[np.minimum((u * k).astype(int), k - 1)]
    p = axis.params
    if axis.distribution == "uniform":
        return p[0] + u * (p[1] - p[0])
    if axis.distribution == "integers":
        return np.minimum(np.floor(p[0] + u * (p[1] - p[0])), p[1] - 1)
    z = stats.norm.ppf(np.clip(u, 1e-15, 1.0 - 1e-15))  # u = 0 has probability 0 but is representable
    if axis.distribution == "normal":
        return p[0] + p[1] * z
    if axis.distribution == "lognormal":
        return p[0] * np.exp(p[1] * z)
    raise ValueError(f"unknown distribution {axis.distribution!r}")


def _as_python(axis: Axis, value: float):
    if axis.integer:
        return int(round(value))
    return float(value)


def member_values(spec: SweepSpec) -> list[dict[str, float]]:
    """The swept values of every member, in member-id order: ``[{axis name: value}, ...]``.

    Grid: the Cartesian product of the dimensions, the first axis varying slowest.  Random:
    ``numpy.random.default_rng(seed).random((n, d))``.  LHS: ``scipy.stats.qmc.LatinHypercube(d,
    seed=seed).random(n)`` (one stratum per member in each dimension).
    """
    groups = axis_groups(spec)
    axes = spec.axes
    members: list[dict[str, float]] = []
    if spec.mode == "grid":
        ranges = [range(len(axes[g[0]].values)) for g in groups]
        for idx in itertools.product(*ranges):
            row = {}
            for g, k in zip(groups, idx):
                for i in g:
                    row[axes[i].name] = _as_python(axes[i], axes[i].values[k])
            members.append(row)
        return members
    d = len(groups)
    if spec.mode == "random":
        u = np.random.default_rng(spec.seed).random((spec.n, d))
    else:
        u = qmc.LatinHypercube(d=d, seed=spec.seed).random(spec.n)
    cols = {}
    for j, g in enumerate(groups):
        for i in g:
            cols[i] = inverse_cdf(axes[i], u[:, j])
    for m in range(spec.n):
        members.append({axes[i].name: _as_python(axes[i], cols[i][m]) for i in range(len(axes))})
    return members
