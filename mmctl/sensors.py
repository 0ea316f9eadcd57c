"""Path sensors of Assumptions 4.1 and 4.2: signed distance to the (unknown) path and its rate.

In Chapter 4 the controller does not know the path; the simulator does.  A
:class:`PathSensor` holds the TRUE curve and gives the controller what Assumptions 4.1/4.2
say sensors provide:

.. math::
    s(t) = d_{\\mathcal C}(p(t)), \\qquad
    \\dot s(t) = \\langle \\nu(\\lambda^*(t)), \\dot p(t) \\rangle,

with :math:`d_{\\mathcal C}` the signed Euclidean distance (positive outside, ERRATA 12),
:math:`\\lambda^* = \\varpi(p)` the closest point (3.7) and :math:`\\nu` the outward unit normal.
The rate formula is the derivative of the distance wherever the projection is smooth
(:math:`p - \\sigma(\\lambda^*) = s\\,\\nu` and :math:`\\langle\\nu, \\sigma'\\rangle = 0`).  For a
circle, :math:`s = \\|p - c\\| - r` is Eq. (4.1) (ERRATA 11) and :math:`\\dot s` is (4.2).

Optional imperfections (off by default), for robustness studies:

* **noise**: additive Gaussian noise of standard deviations ``noise_std`` (on :math:`s`) and
  ``rate_noise_std`` (on :math:`\\dot s`).  It is a *pre-generated, seeded function of time*
  on the grid :math:`t_k = k\\,\\Delta` (:math:`\\Delta` = ``hold`` if a hold is set, else
  ``noise_dt``): sample :math:`n_k` is drawn from ``numpy.random.default_rng((seed, k // 4096))``
  (blocks of 4096 samples, cached).  So the closed-loop field stays a deterministic function
  :math:`f(t, x)`: an adaptive integrator re-evaluating a rejected step sees the same noise,
  and two runs with one seed agree bit for bit.  Without a hold the noise is the
  piecewise-LINEAR interpolation of the :math:`n_k` (band-limited to ~:math:`1/(2\\Delta)`,
  variance between :math:`\\sigma^2/2` and :math:`\\sigma^2`): the field is then continuous in
  :math:`t` with kinks at the :math:`t_k`, which an error-controlled integrator handles with a
  few short steps (a piecewise-constant noise makes it reject steps at every jump: ~25x more
  evaluations); set ``sim.max_step`` to at most :math:`\\Delta` so that no sample is stepped
  over.  With a hold, :math:`n_k` is added to the sample taken at :math:`t_k` and held with it.
* **sample-and-hold**: with ``hold = h > 0`` the controller sees the measurement taken at
  :math:`t_k = \\lfloor t/h \\rfloor h`, i.e. :math:`s(x(t_k))`, constant on :math:`[t_k, t_{k+1})`.
  That makes the closed loop a sampled-data (hybrid) system whose field depends on the
  PAST state :math:`x(t_k)`; it cannot be written as :math:`f(t, x(t))`.  It is therefore
  simulated exactly, interval by interval, by :func:`mmctl.simulate.simulate_sampled`: at each
  :math:`t_k` the sensor is sampled on the true state, the sample is frozen in a
  :class:`SampleTable`, and the ODE is integrated over :math:`[t_k, t_{k+1}]` with the
  held value (a smooth field there).  Afterwards the table makes the held signal a known
  function of :math:`t`, so the timeseries is recomputed from it consistently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mmctl.errors import MmctlInputError

__all__ = ["SensorReading", "PathSensor", "SampleTable"]

_BLOCK = 4096


@dataclass(frozen=True)
class SensorReading:
    """What the sensors of Assumption 4.1/4.2 report (arrays of the batch shape).

    Attributes
    ----------
    distance : ndarray, shape (...)
        Measured signed distance :math:`s` (noisy and held if so configured).
    rate : ndarray, shape (...)
        Measured :math:`\\dot s`.
    true_distance : ndarray, shape (...)
        Noise-free signed distance at the current state (for metrics; the controller does
        not use it).
    lam_star : ndarray, shape (...)
        Closest-point parameter on the true path (for metrics).
    margin, second_gap : ndarray, shape (...)
        Non-degeneracy of the true projection (see :class:`mmctl.paths.Projection`): where
        they vanish the distance signal stops being smooth.
    """

    distance: np.ndarray
    rate: np.ndarray
    true_distance: np.ndarray
    lam_star: np.ndarray
    margin: np.ndarray
    second_gap: np.ndarray


def _finite_nonneg(value, field_name):
    x = float(value)
    if not (math.isfinite(x) and x >= 0.0):
        raise MmctlInputError(field_name, f"must be finite and >= 0, got {value!r}")
    return x


@dataclass(frozen=True)
class SampleTable:
    """Held sensor samples of a sampled-data run: ``values[k] = (s, sdot)`` taken at :math:`t_k = k h`.

    Mutable on purpose (filled by :func:`mmctl.simulate.simulate_sampled` as the run proceeds); a
    :class:`PathSensor` with ``hold > 0`` reads it.
    """

    hold: float
    values: list = field(default_factory=list)

    def lookup(self, t):
        """``(s, sdot)`` arrays held at times ``t`` (..., ) (index :math:`\\lfloor t/h \\rfloor`)."""
        t = np.asarray(t, dtype=float)
        k = np.floor(t / self.hold + 1e-9).astype(int)
        if not self.values:
            raise MmctlInputError("sensor.hold", "no sample taken yet: a held sensor is simulated by mmctl.simulate.simulate_sampled")
        k = np.clip(k, 0, len(self.values) - 1)
        arr = np.asarray(self.values, dtype=float)
        return arr[k, 0], arr[k, 1]


@dataclass(frozen=True)
class PathSensor:
    """Signed distance to the true path and its rate, Assumptions 4.1/4.2 (ERRATA 11, 12).

    Parameters
    ----------
    curve : mmctl.paths.ClosedCurve
        The TRUE path (known to the simulator only).
    noise_std : float
        Standard deviation of the additive Gaussian noise on :math:`s` [m] (0: none).
    rate_noise_std : float
        Standard deviation of the noise on :math:`\\dot s` [m/s] (0: none).
    hold : float
        Sample-and-hold period [s] (0: continuous measurement).
    noise_dt : float
        Period of the piecewise-constant noise signal when ``hold = 0`` [s].
    seed : int
        Seed of the noise.
    table : SampleTable, optional
        Held samples (set by :func:`mmctl.simulate.simulate_sampled`; required when ``hold > 0``).
    """

    curve: Any
    noise_std: float = 0.0
    rate_noise_std: float = 0.0
    hold: float = 0.0
    noise_dt: float = 0.01
    seed: int = 0
    table: SampleTable | None = None
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "noise_std", _finite_nonneg(self.noise_std, "sensor.noise_std"))
        object.__setattr__(self, "rate_noise_std", _finite_nonneg(self.rate_noise_std, "sensor.rate_noise_std"))
        object.__setattr__(self, "hold", _finite_nonneg(self.hold, "sensor.hold"))
        if not (math.isfinite(float(self.noise_dt)) and self.noise_dt > 0):
            raise MmctlInputError("sensor.noise_dt", f"must be > 0, got {self.noise_dt!r}")

    @property
    def noisy(self) -> bool:
        """True when noise is added."""
        return self.noise_std > 0.0 or self.rate_noise_std > 0.0

    @property
    def period(self) -> float:
        """Grid of the piecewise-constant noise: ``hold`` if set, else ``noise_dt``."""
        return self.hold if self.hold > 0 else float(self.noise_dt)

    def noise_samples(self, k) -> np.ndarray:
        """The seeded samples :math:`n_k` (integer ``k`` (...,) >= 0), shape (..., 2), unit variance times the stds."""
        k = np.maximum(np.asarray(k, dtype=np.int64), 0)
        out = np.empty(k.shape + (2,))
        blocks = k // _BLOCK
        for b in np.unique(blocks):
            b = int(b)
            tab = self._cache.get(b)
            if tab is None:
                tab = np.random.default_rng((int(self.seed), b)).standard_normal((_BLOCK, 2))
                self._cache[b] = tab
            sel = blocks == b
            out[sel] = tab[k[sel] - b * _BLOCK]
        return out * np.array([self.noise_std, self.rate_noise_std])

    def noise(self, t) -> np.ndarray:
        """The noise :math:`(n_s, n_{\\dot s})` at times ``t`` (...,), shape (..., 2); a pure function of ``t``.

        With a hold: the sample of the hold interval, :math:`n_{\\lfloor t/h \\rfloor}`.  Without: the
        linear interpolation of :math:`n_k, n_{k+1}` on :math:`[k\\Delta, (k+1)\\Delta]`.
        """
        t = np.asarray(t, dtype=float)
        x = t / self.period
        k = np.floor(x + 1e-9).astype(np.int64)
        if self.hold > 0:
            return self.noise_samples(k)
        frac = np.clip(x - k, 0.0, 1.0)[..., None]
        return (1.0 - frac) * self.noise_samples(k) + frac * self.noise_samples(k + 1)

    def exact(self, p, pdot):
        """Noise-free :math:`(s, \\dot s)` and the projection at positions ``p`` (..., 2), velocities ``pdot``."""
        proj = self.curve.project(p)
        if np.shape(p) == (2,):
            # one point (the integrators' case): the normal from the scalar derivative kernel
            _, _, dx, dy, _, _ = self.curve._d012(float(proj.lam))
            speed = math.hypot(dx, dy)
            o = float(self.curve.orientation)
            nu = np.array((o * dy / speed, -o * dx / speed))  # -o R t, R = [[0, -1], [1, 0]]
        else:
            nu = self.curve.outward_normal(proj.lam)
        # Assumption 4.2 with the Euclidean signed distance (ERRATA 12): sdot = <nu(lambda*), pdot>
        rate = np.einsum("...i,...i->...", nu, pdot)
        return np.asarray(proj.distance, dtype=float), rate, proj

    def measure(self, t, p, pdot) -> SensorReading:
        """The sensor reading at time ``t`` (scalar or (...)), end-effector ``p``, ``pdot`` (..., 2).

        ``t = None`` gives the noise-free, unheld reading (used for domain checks, which
        do not depend on the measurement).
        """
        s, sdot, proj = self.exact(p, pdot)
        ms, mr = s, sdot
        if t is not None:
            if self.hold > 0:
                if self.table is None:
                    raise MmctlInputError(
                        "sensor.hold", "a held sensor needs its sample table: simulate with mmctl.simulate.simulate_sampled"
                    )
                ms, mr = self.table.lookup(t)
                ms = np.broadcast_to(ms, np.shape(s))
                mr = np.broadcast_to(mr, np.shape(s))
            elif self.noisy:
                n = self.noise(np.broadcast_to(np.asarray(t, dtype=float), np.shape(s)))
                ms, mr = s + n[..., 0], sdot + n[..., 1]
        return SensorReading(
            distance=np.asarray(ms, dtype=float),
            rate=np.asarray(mr, dtype=float),
            true_distance=s,
            lam_star=np.asarray(proj.lam, dtype=float),
            margin=np.asarray(proj.margin, dtype=float),
            second_gap=np.asarray(proj.second_gap, dtype=float),
        )

    def sample(self, t_k: float, p, pdot) -> tuple[float, float]:
        """The held sample taken at :math:`t_k`: exact value plus the noise of interval k."""
        s, sdot, _ = self.exact(p, pdot)
        n = self.noise_samples(int(math.floor(t_k / self.hold + 1e-9))) if self.noisy else np.zeros(2)
        return float(s) + float(n[0]), float(sdot) + float(n[1])
