"""The compiled DOP853 flow of an orbit's phase-space field over one period, with dense output.

:func:`orbit_flow` integrates :math:`\\dot x = f(t, x)` from 0 to :math:`T`, where :math:`f` is
the compiled closed-loop field (:func:`mmctl.engine.kernels.rhs`, or
:func:`~mmctl.engine.kernels.rhs_actuated` for an :class:`mmctl.actuation.ActuatedLoop`) restricted
to a phase space: the state :math:`x` (n,) is embedded in a full-state template at the dynamic
indices, the field's components at those indices are the phase-space field (what
``mmctl.analysis.orbits.OrbitSpace.field`` evaluates one call at a time).  The integrator is
SciPy's ``DOP853`` step for step (``scipy.integrate.solve_ivp(method="DOP853", dense_output=True)``:
the initial step of ``select_initial_step``, the 5(3) error norm, the step factors 0.9, 0.2, 10
and the minimum step ``10 * spacing(t)``), so the accepted steps, the end state and the dense
output agree with SciPy's route to rounding; only the loop over steps runs compiled.

:class:`DenseOrbit` is the result: ``sol(t)`` as ``scipy.integrate.OdeSolution`` (shape (n,) for a
scalar ``t``, (n, k) for k times; at a step boundary the earlier step's interpolant), each step's
``Dop853DenseOutput`` polynomial evaluated for all times at once.

Numba's cache and this module
-----------------------------
The kernel here calls :func:`mmctl.engine.kernels.rhs` of another module, and numba's on-disk
cache checks only the source file of the function it compiles (see :mod:`mmctl.engine.kernels`):
a change of ``kernels.py`` would leave a stale cached flow.  :func:`_tie_cache_to_sources` makes
the cache index's source stamp that of this file AND of ``kernels.py`` and
``dop853_coefficients.py`` (a private numba attribute, guarded: on another numba layout the
stamp stays this file's alone).  Checked by hand on numba 0.68.1 in a copy of the package:
cold run a cache miss, second run a hit, after appending a comment to ``kernels.py`` a miss
(the flow recompiled); ``tests/test_orbit_flow.py`` checks the stamp holds ``kernels.py``'s hash.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
from numba import njit

from mmctl.engine import dop853_coefficients as _dc
from mmctl.engine import kernels as K

__all__ = ["DenseOrbit", "orbit_flow", "FLOW_OK", "FLOW_SINGULAR", "FLOW_STEP_SIZE", "FLOW_BUDGET", "FLOW_NONFINITE_STEP",
           "MAX_FLOW_STEPS"]

#: Return codes of :func:`flow_dop853`.
FLOW_OK = 0
FLOW_SINGULAR = 1  # the plant's linear solve is singular (numpy.linalg.LinAlgError in the SciPy route)
FLOW_STEP_SIZE = 2  # SciPy's TOO_SMALL_STEP
FLOW_BUDGET = 3  # more attempted steps than the budget
FLOW_NONFINITE_STEP = 4  # the step size is not a number (a non-finite field at the start)

#: Default budget of attempted steps (accepted + rejected) of one flow.
MAX_FLOW_STEPS = 200_000

# DOP853's constants: the engine's run integrator's (mmctl.engine.kernels, from SciPy's rk.py)
_NS = K._N_STAGES
_NX = K._N_EXT
_A, _B, _C, _E3, _E5, _D = K._A, K._B, K._C, K._E3, K._E5, K._D
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = K.SAFETY, K.MIN_FACTOR, K.MAX_FACTOR
_ERR_EXP = K._ERR_EXP  # -1 / (error_estimator_order + 1), order 7


@njit(cache=True)
def _phase_field(t, y, full, dyn, ws, flags, prm, actuated, fout, scratch, out):
    """The phase-space field at ``y`` (n,) into ``out``: ``full[dyn] = y``, the loop's field, ``out = f[dyn]``."""
    for i in range(dyn.size):
        full[dyn[i]] = y[i]
    if actuated:
        ok = K.rhs_actuated(t, full, ws, flags, prm, fout, scratch)
    else:
        ok = K.rhs(t, full, ws, flags, prm, fout, scratch)
    for i in range(dyn.size):
        out[i] = fout[dyn[i]]
    return ok


@njit(cache=True, inline="always")
def _stage_state(Kst, s, y, h, out):
    """The state of DOP853 stage ``s`` into ``out``: :math:`y + h \\sum_{q<s} a_{sq} k_q` (SciPy's ``rk_step``
    and ``_dense_output_impl``, summed in turn)."""
    for j in range(y.size):
        acc = 0.0
        for q in range(s):
            acc += Kst[q, j] * _A[s, q]
        out[j] = y[j] + acc * h


@njit(cache=True)
def _norm(v, scale):
    """SciPy's ``common.norm(v / scale)``: the RMS norm."""
    s = 0.0
    for i in range(v.size):
        e = v[i] / scale[i]
        s += e * e
    return math.sqrt(s) / math.sqrt(v.size)


@njit(cache=True)
def _pmin(a, b):
    """Python's ``min(a, b)`` (``a`` unless ``b < a``; NaN-propagating as there)."""
    return b if b < a else a


@njit(cache=True)
def _pmax(a, b):
    """Python's ``max(a, b)`` (``a`` unless ``b > a``)."""
    return b if b > a else a


@njit(cache=True)
def flow_dop853(x0, dyn, template, T, rtol, atol, flags, prm, actuated, ws, max_steps):
    """DOP853 from 0 to ``T`` on the phase space of a compiled loop, SciPy's ``solve_ivp`` step for step.

    Parameters
    ----------
    x0 : (n,) phase-space start.  dyn : (n,) int64, its indices in the full state.
    template : (N,) full state holding the parameters (the components outside ``dyn``).
    T : float, > 0.  rtol, atol : float (scalars, as :func:`mmctl.analysis.floquet.integrate_orbit`).
    flags, prm : the compiled loop (:class:`mmctl.engine.field.CompiledField` /
        :class:`~mmctl.engine.field.ActuatedField`); ``actuated`` selects
        :func:`~mmctl.engine.kernels.rhs_actuated` over :func:`~mmctl.engine.kernels.rhs`.
    ws : (8,) the field's workspace (the projection's warm start, carried across calls as the
        field object does; ``ws[4:8]`` = 0, no disturbance).
    max_steps : int, budget of attempted steps.

    Returns
    -------
    (code, m, nfev, t_fail, ts, ys, Fs)
        ``code`` a ``FLOW_*``; ``m`` accepted steps; ``nfev`` field evaluations (SciPy's count:
        2 for the initial step, 12 per attempted step, 3 per accepted step's dense output);
        ``t_fail`` the time of a failure; ``ts`` (>= m + 1,), ``ys`` (>= m + 1, n) the step
        times and states; ``Fs`` (>= m, 7, n) each step's ``Dop853DenseOutput`` coefficients.

    Notes
    -----
    SciPy's ``RungeKutta._step_impl`` (``rk_step``, ``DOP853._estimate_error_norm``,
    ``_dense_output_impl``) and ``common.select_initial_step`` (order 7), Hairer-Norsett-Wanner
    Sec. II.4 and II.10; ``max_step`` = inf.  A singular solve stops at once (the SciPy route's
    field raises ``LinAlgError``); a non-finite field is left to the step control as in SciPy
    (rejections until the step falls below the minimum).
    """
    n = x0.size
    full = template.copy()
    fout = np.empty(full.size)
    scratch = np.zeros(40)
    Kst = np.empty((_NX, n))
    y = x0.copy()
    y_new = np.empty(n)
    f = np.empty(n)
    tmp = np.empty(n)
    scale = np.empty(n)
    err = np.empty(n)
    cap = 256
    ts = np.empty(cap + 1)
    ys = np.empty((cap + 1, n))
    Fs = np.empty((cap, 7, n))
    ts[0] = 0.0
    ys[0, :] = x0
    nfev = 0
    m = 0
    t = 0.0
    t_bound = T
    ok = _phase_field(t, y, full, dyn, ws, flags, prm, actuated, fout, scratch, f)
    nfev += 1
    if not ok:
        return FLOW_SINGULAR, m, nfev, t, ts, ys, Fs
    # select_initial_step (SciPy common.py), order 7, max_step = inf
    interval = abs(t_bound - t)
    for i in range(n):
        scale[i] = atol + abs(y[i]) * rtol
    d0 = _norm(y, scale)
    d1 = _norm(f, scale)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = _pmin(h0, interval)
    for i in range(n):
        tmp[i] = y[i] + h0 * f[i]
    ok = _phase_field(t + h0, tmp, full, dyn, ws, flags, prm, actuated, fout, scratch, err)
    nfev += 1
    if not ok:
        return FLOW_SINGULAR, m, nfev, t + h0, ts, ys, Fs
    for i in range(n):
        err[i] = err[i] - f[i]
    d2 = _norm(err, scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = _pmax(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / _pmax(d1, d2)) ** (1.0 / 8.0)
    h_abs = _pmin(_pmin(100.0 * h0, h1), interval)
    attempts = 0
    while t < t_bound:  # RungeKutta.step; status 'finished' once t >= t_bound
        min_step = 10.0 * abs(np.nextafter(t, math.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        if not math.isfinite(h_abs):
            return FLOW_NONFINITE_STEP, m, nfev, t, ts, ys, Fs
        accepted = False
        rejected = False
        h = 0.0
        t_new = t
        while not accepted:
            if h_abs < min_step:
                return FLOW_STEP_SIZE, m, nfev, t, ts, ys, Fs
            attempts += 1
            if attempts > max_steps:
                return FLOW_BUDGET, m, nfev, t, ts, ys, Fs
            h = h_abs
            t_new = t + h
            if t_new - t_bound > 0.0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            # rk_step
            for j in range(n):
                Kst[0, j] = f[j]
            for s in range(1, _NS):
                _stage_state(Kst, s, y, h, tmp)
                ok = _phase_field(t + _C[s] * h, tmp, full, dyn, ws, flags, prm, actuated, fout, scratch, Kst[s])
                nfev += 1
                if not ok:
                    return FLOW_SINGULAR, m, nfev, t + _C[s] * h, ts, ys, Fs
            for j in range(n):
                acc = 0.0
                for q in range(_NS):
                    acc += Kst[q, j] * _B[q]
                y_new[j] = y[j] + h * acc
            ok = _phase_field(t + h, y_new, full, dyn, ws, flags, prm, actuated, fout, scratch, Kst[_NS])
            nfev += 1
            if not ok:
                return FLOW_SINGULAR, m, nfev, t + h, ts, ys, Fs
            # DOP853._estimate_error_norm
            n5 = 0.0
            n3 = 0.0
            for j in range(n):
                sc = atol + max(abs(y[j]), abs(y_new[j])) * rtol
                e5 = 0.0
                e3 = 0.0
                for q in range(_NS + 1):
                    e5 += Kst[q, j] * _E5[q]
                    e3 += Kst[q, j] * _E3[q]
                e5 /= sc
                e3 /= sc
                n5 += e5 * e5
                n3 += e3 * e3
            if n5 == 0.0 and n3 == 0.0:
                error_norm = 0.0
            else:
                error_norm = abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * n)
            if error_norm < 1.0:
                if error_norm == 0.0:
                    factor = _MAX_FACTOR
                else:
                    factor = _pmin(_MAX_FACTOR, _SAFETY * error_norm**_ERR_EXP)
                if rejected:
                    factor = _pmin(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                h_abs *= _pmax(_MIN_FACTOR, _SAFETY * error_norm**_ERR_EXP)
                rejected = True
        # the accepted step's dense output (DOP853._dense_output_impl): 3 extra stages
        for s in range(_NS + 1, _NX):
            _stage_state(Kst, s, y, h, tmp)
            ok = _phase_field(t + _C[s] * h, tmp, full, dyn, ws, flags, prm, actuated, fout, scratch, Kst[s])
            nfev += 1
            if not ok:
                return FLOW_SINGULAR, m, nfev, t + _C[s] * h, ts, ys, Fs
        if m == cap:
            cap2 = 2 * cap
            ts2 = np.empty(cap2 + 1)
            ys2 = np.empty((cap2 + 1, n))
            Fs2 = np.empty((cap2, 7, n))
            ts2[: m + 1] = ts[: m + 1]
            ys2[: m + 1] = ys[: m + 1]
            Fs2[:m] = Fs[:m]
            ts, ys, Fs, cap = ts2, ys2, Fs2, cap2
        for j in range(n):
            dlt = y_new[j] - y[j]
            Fs[m, 0, j] = dlt
            Fs[m, 1, j] = h * Kst[0, j] - dlt
            Fs[m, 2, j] = 2.0 * dlt - h * (Kst[_NS, j] + Kst[0, j])
            for r in range(4):
                acc = 0.0
                for q in range(_NX):
                    acc += _D[r, q] * Kst[q, j]
                Fs[m, 3 + r, j] = h * acc
        m += 1
        ts[m] = t_new
        for j in range(n):
            y[j] = y_new[j]
            ys[m, j] = y_new[j]
            f[j] = Kst[_NS, j]
        t = t_new
    return FLOW_OK, m, nfev, t, ts, ys, Fs


def _file_hash(path) -> bytes:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).digest()


def _tie_cache_to_sources(*dispatchers) -> None:
    """Make each dispatcher's cache stamp depend on ``kernels.py`` and ``dop853_coefficients.py`` too.

    numba (0.5x-0.6x) keeps the stamp in ``Dispatcher._cache._cache_file._source_stamp`` and
    drops a cache index whose stamp differs; on another layout nothing is changed.
    """
    extra = tuple(_file_hash(p) for p in (K.__file__, _dc.__file__))
    for disp in dispatchers:
        try:
            cache_file = disp._cache._cache_file
            own = cache_file._source_stamp
        except AttributeError:
            continue
        if not (isinstance(own, tuple) and len(own) == 3 and own[1:] == extra):
            cache_file._source_stamp = (own, *extra)


_tie_cache_to_sources(flow_dop853, _phase_field, _norm, _pmin, _pmax)


class DenseOrbit:
    """Dense DOP853 solution over :math:`[0, T]`, a drop-in for ``scipy.integrate.OdeSolution``.

    Parameters
    ----------
    ts : ndarray, shape (m + 1,)
        Step times, strictly increasing from 0 to :math:`T`.
    ys : ndarray, shape (m + 1, n)
        States at ``ts``.
    F : ndarray, shape (m, 7, n)
        Each step's coefficients of SciPy's ``Dop853DenseOutput``.
    nfev : int
        Field evaluations spent.

    Notes
    -----
    On step :math:`i` with :math:`\\sigma = (t - t_i)/h_i`, :math:`h_i = t_{i+1} - t_i`:
    :math:`y(t) = y_i + \\sigma(F_0 + (1 - \\sigma)(F_1 + \\sigma(F_2 + \\dots)))` evaluated
    innermost first exactly as ``Dop853DenseOutput._call_impl`` (the same floating-point
    operations, so the values agree with SciPy's to the bit for the same coefficients).
    """

    def __init__(self, ts, ys, F, nfev: int):
        self.ts = np.asarray(ts, dtype=float)
        self.ys = np.asarray(ys, dtype=float)
        self.F = np.asarray(F, dtype=float)
        self.nfev = int(nfev)
        self.n_segments = self.F.shape[0]
        self.t_min, self.t_max = float(self.ts[0]), float(self.ts[-1])
        self._h = self.ts[1:] - self.ts[:-1]

    @property
    def n_steps(self) -> int:
        """Accepted steps."""
        return self.n_segments

    def _segments(self, t):
        seg = np.searchsorted(self.ts, t, side="left") - 1  # OdeSolution: the lower segment at a boundary
        return np.clip(seg, 0, self.n_segments - 1)

    def __call__(self, t) -> np.ndarray:
        """The state at ``t``: shape (n,) for a scalar, (n, k) for a 1-D array of k times."""
        t = np.asarray(t, dtype=float)
        if t.ndim > 1:
            raise ValueError("`t` must be a float or a 1-D array.")
        seg = self._segments(t)
        x = (t - self.ts[seg]) / self._h[seg]
        F = self.F[seg]  # (7, n) or (k, 7, n)
        if t.ndim == 0:
            y = np.zeros(self.ys.shape[1])
        else:
            x = x[:, None]
            y = np.zeros((t.size, self.ys.shape[1]))
        for i in range(7):
            y += F[..., 6 - i, :]
            if i % 2 == 0:
                y *= x
            else:
                y *= 1 - x
        y += self.ys[seg]
        return y.T


def orbit_flow(flags, prm, actuated: bool, ws, dynamic, template, T, x0, *, rtol: float, atol: float,
               max_steps: int = MAX_FLOW_STEPS) -> DenseOrbit:
    """One period of the phase-space flow of a compiled loop: :func:`flow_dop853` and its :class:`DenseOrbit`.

    Parameters
    ----------
    flags, prm : ndarray
        The compiled loop: ``CompiledField.compiled.flags`` / ``.params`` of
        :class:`mmctl.engine.field.CompiledField`, or ``ActuatedField.flags`` / ``.params``.
    actuated : bool
        True for an :class:`~mmctl.engine.field.ActuatedField` (:func:`~mmctl.engine.kernels.rhs_actuated`).
    ws : ndarray, shape (8,)
        The field's workspace (the projection's warm start, carried on).  ``field.flow_args()``
        (:meth:`mmctl.engine.field.CompiledField.flow_args`) gives ``(flags, prm, actuated, ws)``.
    dynamic : array_like of int, shape (n,)
        Indices of the phase-space state in the full state.
    template : array_like, shape (N,)
        Full state holding the parameters.
    T : float
        End time (> 0).
    x0 : array_like, shape (n,)
        Finite start.
    rtol, atol : float
    max_steps : int
        Budget of attempted steps.

    Returns
    -------
    DenseOrbit

    Raises
    ------
    numpy.linalg.LinAlgError
        A singular plant solve (as the field called one state at a time).
    RuntimeError
        ``"orbit integration failed: ..."``: the step size fell below SciPy's minimum (the message
        of ``solve_ivp``), became non-finite, or the step budget ran out.
    """
    x0 = np.ascontiguousarray(x0, dtype=float)
    T = float(T)
    code, m, nfev, t_fail, ts, ys, Fs = flow_dop853(
        x0, np.ascontiguousarray(dynamic, dtype=np.int64), np.ascontiguousarray(template, dtype=float), T,
        float(rtol), float(atol), np.ascontiguousarray(flags), np.ascontiguousarray(prm, dtype=float), bool(actuated), ws,
        int(max_steps))
    if code == FLOW_SINGULAR:
        raise np.linalg.LinAlgError("Singular matrix")
    if code == FLOW_STEP_SIZE:
        raise RuntimeError(f"orbit integration failed: Required step size is less than spacing between numbers. (t = {t_fail:.9g})")
    if code == FLOW_NONFINITE_STEP:
        raise RuntimeError(f"orbit integration failed: the step size is not finite at t = {t_fail:.9g} (a non-finite field)")
    if code == FLOW_BUDGET:
        raise RuntimeError(f"orbit integration failed: more than {max_steps:,} attempted steps (t = {t_fail:.9g} of {T:.9g})")
    return DenseOrbit(ts[: m + 1].copy(), ys[: m + 1].copy(), Fs[:m].copy(), nfev)
