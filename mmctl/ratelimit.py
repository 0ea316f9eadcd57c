"""A rate limit on the plant input, as actuator dynamics (the scenario's ``[actuators] rate_max``).

A rate limit needs a state (what the actuator delivers now), so it is not part of the static
:class:`mmctl.closedloop.Actuator`.  It is MODELLED as a first-order actuator of bandwidth
:math:`K` [1/s] whose slew is clipped, per channel :math:`i`:

.. math::
    \\dot z_i = \\operatorname{clip}\\big(K (\\operatorname{sat}_{u_{max,i}}(c_i) - z_i),\\, -r_i,\\, r_i\\big),
    \\qquad a_i = z_i,

with :math:`c` the commanded generalized force (the preliminary feedback's :math:`u`,
Eq. (2.27)), :math:`r_i` = ``rate_max[i]`` and :math:`a` the force delivered; the base loop's
static actuator then applies the gain and the saturation, :math:`\\operatorname{sat}_{u_{max}}(k
\\odot a)`.  The limiter tracks the SATURATED command (``u_max``, default inf: the plain
:math:`K (c_i - z_i)`): an actuator cannot be asked to build up a force it cannot deliver, so its
state stays within :math:`\\pm u_{max}` (started there: :meth:`RateLimiter.steady_state` is
:math:`\\operatorname{sat}(c)`) and a command far beyond the limit does not wind the state up
(a wound-up state would take :math:`(|c| - u_{max})/r` seconds to come back, a delay the
actuator does not have).  While :math:`K |c_i - z_i| \\le r_i` the channel is a first-order lag of time
constant :math:`1/K` (default :math:`K` = 200 1/s, 5 ms: fast against the loop's fastest designed
pole, -28 1/s); a larger command step is slewed at exactly :math:`\\pm r_i`.  A channel without a
limit (:math:`r_i = \\infty`) passes the command through (:math:`a_i = c_i`, its state is inert).
The limiter is plugged into the loop by :class:`mmctl.actuation.ActuatedLoop` (insertion point
``"input"``), which this module satisfies the contract of (numbered in :mod:`mmctl.actuation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmctl.errors import MmctlInputError
from mmctl.scenario.schema import ActuatorsSection

__all__ = ["RateLimiter", "DEFAULT_RATE_BANDWIDTH"]

#: Default bandwidth :math:`K` of the rate limiter's first-order model [1/s] (the scenario's
#: ``[actuators] rate_bandwidth`` default owns it).
DEFAULT_RATE_BANDWIDTH = ActuatorsSection.rate_bandwidth


@dataclass(frozen=True)
class RateLimiter:
    """Per-channel slew-rate limit: a first-order actuator of bandwidth ``bandwidth`` with clipped slew.

    Parameters
    ----------
    rate_max : float or tuple of 4 float
        :math:`r_i` [N/s or N m/s], > 0; ``inf``: the channel is not limited.
    bandwidth : float
        :math:`K` [1/s], > 0 and finite (:data:`DEFAULT_RATE_BANDWIDTH`).
    u_max : float or tuple of 4 float
        The saturation the tracked command is clipped to (the loop's ``[actuators] u_max``; inf: none).

    Notes
    -----
    The contract of :mod:`mmctl.actuation`: ``n_states`` (4), ``state_names``, ``rate(z, c)``,
    ``output(z, c)``, ``steady_state(c)`` (:math:`z = \\operatorname{sat}(c)`: at rest the actuator
    delivers the command it can deliver), all batched over leading axes (``z``, ``c`` shape (..., 4)).
    """

    rate_max: tuple = (math.inf, math.inf, math.inf, math.inf)
    bandwidth: float = DEFAULT_RATE_BANDWIDTH
    u_max: tuple = (math.inf, math.inf, math.inf, math.inf)

    def __post_init__(self):
        for name in ("rate_max", "u_max"):
            value = getattr(self, name)
            try:
                vals = (float(value),) * 4 if isinstance(value, (int, float)) else tuple(float(v) for v in value)
            except (TypeError, ValueError):
                raise MmctlInputError(f"actuators.{name}", f"expected a number or 4 numbers, got {value!r}") from None
            if len(vals) != 4 or any(math.isnan(v) or v <= 0 for v in vals):
                raise MmctlInputError(f"actuators.{name}", f"expected 4 positive numbers (inf: no limit), got {value!r}")
            object.__setattr__(self, name, vals)
        vals = self.rate_max
        k = self.bandwidth
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not (math.isfinite(k) and k > 0):
            raise MmctlInputError("actuators.rate_bandwidth", f"must be a finite number > 0 [1/s], got {k!r}")
        object.__setattr__(self, "bandwidth", float(k))
        object.__setattr__(self, "_limited", np.array([math.isfinite(v) for v in vals]))
        object.__setattr__(self, "_r", np.asarray(vals))
        object.__setattr__(self, "_u", np.asarray(self.u_max))

    #: the actuator's state dimension (one per channel)
    n_states = 4

    @property
    def state_names(self) -> tuple:
        """``rate_z1 .. rate_z4``: the force each channel delivers (before gain and saturation)."""
        return tuple(f"rate_z{i + 1}" for i in range(4))

    @property
    def limited(self) -> tuple:
        """Per channel: True when it has a rate limit."""
        return tuple(bool(b) for b in self._limited)

    def rate(self, z, c) -> np.ndarray:
        """:math:`\\dot z = \\operatorname{clip}(K (\\operatorname{sat}(c) - z), -r, r)`, shape (..., 4)."""
        z = np.asarray(z, dtype=float)
        c = np.clip(np.asarray(c, dtype=float), -self._u, self._u)
        return np.clip(self.bandwidth * (c - z), -self._r, self._r)

    def output(self, z, c) -> np.ndarray:
        """:math:`a = z` on the limited channels, the command :math:`c` on the others, shape (..., 4)."""
        z = np.asarray(z, dtype=float)
        c = np.asarray(c, dtype=float)
        return np.where(self._limited, z, c)

    def steady_state(self, c) -> np.ndarray:
        """:math:`z = \\operatorname{sat}(c)`: the actuator at rest delivers the constant command (what it can of it), (..., 4)."""
        return np.clip(np.asarray(c, dtype=float), -self._u, self._u)
