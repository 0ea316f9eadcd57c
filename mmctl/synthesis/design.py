""":class:`Design` (a gain and what it achieves) and :func:`analyze_gain`, which evaluates
any gain: poles, damping, settling time, peak input, margins.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mmctl.control.linear import subsystem_matrices
from mmctl.synthesis.margins import loop_margins
from mmctl.synthesis.responses import _box_metrics
from mmctl.synthesis.subsystems import _as_gain_matrix, _check_name, _clean_poles, _validate_box

__all__ = ["Design", "analyze_gain"]


@dataclass(frozen=True, eq=False)
class Design:
    """A gain for one linear subsystem and what it achieves.

    Attributes
    ----------
    subsystem : str
        One of :data:`mmctl.control.linear.SUBSYSTEMS`.
    method : str
        ``"poles"``, ``"lqr"``, ``"lmi"`` or ``"given"`` (gains checked, not designed).
    K : ndarray, shape (m, n)
        Gain in :math:`v = K x` (signs included).
    poles : ndarray, shape (n,)
        Eigenvalues of :math:`A + BK`, sorted by real then imaginary part.
    damping, wn : ndarray, shape (n,)
        Damping ratio :math:`-\\mathrm{Re}\\,p/|p|` and natural frequency :math:`|p|` (rad/s)
        of each pole (``nan`` damping for a pole at 0).
    settling_time : float
        2 % settling time (s) of the free response from the worst vertex of the box
        (see :func:`analyze_gain`); ``inf`` if the loop is not asymptotically stable.
    peak_input : float
        :math:`\\max_{t, i} |v_i(t)|` over the free responses from the box vertices.
    gm : float
        Gain margin (factor, not dB) as ``control.stability_margins`` reports it.
    pm : float
        Phase margin (deg).
    delay_margin : float
        Delay margin (s): :math:`\\min_k \\mathrm{PM}_k / \\omega_{c,k}` over the gain
        crossovers.
    disk_margin : float
        Balanced (skew 0) disk margin :math:`\\alpha_{max}`.
    wc : float
        Gain-crossover frequency (rad/s) at which ``pm`` is attained.
    extra : dict
        Method-specific data: requested poles and algorithm, ``Q``/``R``/Riccati ``S``,
        the LMI solver, status, ``alpha`` and certificate ``P``, per-channel margins,
        disk gain/phase margins, worst vertices.

    Notes
    -----
    For ``zeta`` (two inputs) the margins are loop-at-a-time: channel ``i`` is broken
    with the other channel closed, and the reported figures are the worst over the
    channels (``extra["channels"]`` has each).  Margins of a loop that is not
    asymptotically stable are ``nan``.
    """

    subsystem: str
    method: str
    K: np.ndarray
    poles: np.ndarray
    damping: np.ndarray
    wn: np.ndarray
    settling_time: float
    peak_input: float
    gm: float
    pm: float
    delay_margin: float
    disk_margin: float
    wc: float
    extra: dict = field(default_factory=dict)

    @property
    def stable(self) -> bool:
        """Whether all closed-loop poles are in the open left half-plane."""
        return bool(np.max(self.poles.real) < 0)


def analyze_gain(name: str, K, *, method: str = "given", box=None, extra: dict | None = None) -> Design:
    """Evaluate a gain on subsystem ``name``: poles, time-domain figures, margins.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    K : array_like, shape (m, n)
        Gain in :math:`v = K x` (for ``zeta`` also the per-pair ``[k0, k1]``).
    method : str, optional
        Recorded in the result (default ``"given"``).
    box : array_like, shape (n,), optional
        Half-widths of the initial-error box (for ``zeta`` also 2 entries, per pair
        (position, velocity)).  Default: all ones.
    extra : dict, optional
        Merged into :attr:`Design.extra`.

    Returns
    -------
    Design

    Notes
    -----
    The free responses :math:`x(t) = e^{(A+BK)t} x_0` from every vertex :math:`x_0` of the
    box are computed exactly (matrix exponential steps) on a uniform grid over 40 slowest
    time constants (20 points per fastest time constant, 4000 to 400 000 points).  The settling time of a
    response is the last time it is outside the 2 % band, i.e. the time after which
    :math:`|x_i(t)| \\le 0.02\\, b_i` for every state ``i`` for good (the envelope; a
    zero-width state uses 2 % of its peak), located on a 2000-step subgrid of the last grid
    interval and interpolated; the reported figure is that of the worst vertex
    (``extra["worst_vertex_settling"]``).  ``peak_input`` is the largest :math:`|v_i(t)|`
    over all vertices and times, refined the same way.  Margins: :func:`loop_margins`.
    """
    A, B = subsystem_matrices(_check_name(name))
    K = _as_gain_matrix(name, K)
    b = _validate_box(name, box)
    poles = _clean_poles(np.linalg.eigvals(A + B @ K))
    wn = np.abs(poles)
    with np.errstate(invalid="ignore", divide="ignore"):
        damping = np.where(wn > 0, -poles.real / np.where(wn > 0, wn, 1.0), np.nan)
    metrics = _box_metrics(A, B, K, b)
    margins = loop_margins(name, K)
    info = dict(extra or {})
    info.update({
        "box": b,
        "channels": margins["channels"],
        "disk_gain_margin": margins["disk_gain_margin"],
        "disk_phase_margin": margins["disk_phase_margin"],
        "worst_vertex_settling": metrics["worst_vertex_settling"],
        "worst_vertex_peak": metrics["worst_vertex_peak"],
    })
    return Design(
        subsystem=name, method=method, K=K, poles=poles, damping=damping, wn=wn,
        settling_time=metrics["settling_time"], peak_input=metrics["peak_input"],
        gm=margins["gm"], pm=margins["pm"], delay_margin=margins["delay_margin"],
        disk_margin=margins["disk_margin"], wc=margins["wc"], extra=info,
    )
