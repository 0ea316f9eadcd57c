"""Wall time of one periodic QR pass, numpy loop vs compiled pass, and of one whole ``periodic_schur`` by both routes.

One pass of the periodic QR iteration (Bojanczyk, Golub, Van Dooren 1992) round the period,
:math:`F_k Q_k = Q_{k+1} R_k` for :math:`k = 0 \\dots K-1`:

* numpy: :func:`mmctl.analysis.floquet._qr_pass_numpy` (``numpy.linalg.qr`` of ``F @ Q`` one
  factor at a time, the signs normalised so that diag(R) >= 0: the route before the compiled pass);
* compiled: :func:`mmctl.engine.periodic_qr.periodic_qr_pass` (the whole pass in one numba call, the
  same LAPACK Householder QR per factor).

Inputs, measured in the same run:

* synthetic graded factors, K = 2048, n = 41: :math:`F_k = e^{h A(t_k)}`, :math:`h = 2\\pi/K`,
  :math:`A(t) = P(t) V \\operatorname{diag}(\\lambda) V^{-1} P(t)^T` with :math:`\\lambda` from -0.1 to
  -5000 (geometric), :math:`V = I + 0.5 G/\\sqrt n` (non-normal), :math:`P(t) = e^{tW}`, W antisymmetric
  (seeded): each factor spans :math:`e^{-5000 h} \\approx 2\\cdot10^{-7}` .. 1;
* if the file exists (optional first argument, default ``/work/scratch/pade8_factors.npz``, key
  ``factors`` (K, n, n)): real order-8 Padé-delay factors, and one whole
  :func:`mmctl.analysis.floquet.periodic_schur` on them by both routes (``engine="numpy"`` /
  ``"compiled"``): wall time, passes and the largest difference of the multipliers (of the log
  multipliers, relative to the largest).  Without the file the whole ``periodic_schur`` runs on the
  synthetic factors (354 passes: about 2.5 min for both routes on the 2-core machine).

Per pass: the best of ``REPEATS`` wall times of each route (one BLAS thread, as ``periodic_schur``
runs), the ratio, and the largest difference of Q and of the R's between the routes.  The machine is
shared (2 cores, other jobs running): ratios are more trustworthy than absolute times.

Run: ``python benchmarks/periodic_qr.py [factors.npz]`` (numba's cache warm: ``python -m mmctl.engine``).
"""

import os
import sys
import time

import numpy as np
from scipy.linalg import expm

from mmctl.analysis import floquet
from mmctl.engine.periodic_qr import periodic_qr_pass

from _setup import best_of  # benchmarks/_setup.py

REPEATS = 3
DEFAULT_FILE = "/work/scratch/pade8_factors.npz"


def synthetic_factors(K=2048, n=41, seed=7):
    """``(factors (K, n, n), T)``: graded factors of a periodic non-normal linear system (see the module docstring)."""
    rng = np.random.default_rng(seed)
    lam = -np.geomspace(0.1, 5000.0, n)
    V = np.eye(n) + 0.5 * rng.normal(size=(n, n)) / np.sqrt(n)
    A0 = V @ np.diag(lam) @ np.linalg.inv(V)
    G = rng.normal(size=(n, n))
    W = 0.5 * (G - G.T) / np.sqrt(n)
    T = 2.0 * np.pi
    h = T / K
    factors = np.empty((K, n, n))
    for k in range(K):
        P = expm(k * h * W)
        factors[k] = expm(h * (P @ A0 @ P.T))
    return factors, T


def bench_pass(label, factors):
    K, n = factors.shape[0], factors.shape[-1]
    Q0 = np.linalg.qr(np.random.default_rng(20240611).normal(size=(n, n)))[0]
    periodic_qr_pass(factors[:2], Q0)  # load the kernel from numba's cache
    with floquet._one_blas_thread():
        t_n, (Qn, Rn) = best_of(lambda: floquet._qr_pass_numpy(factors, Q0), REPEATS)
        t_c, (Qc, Rc) = best_of(lambda: periodic_qr_pass(factors, Q0), REPEATS)
    dq = float(np.max(np.abs(Qc - Qn)))
    dr = float(np.max(np.linalg.norm(Rc - Rn, axis=(1, 2)) / np.linalg.norm(Rn, axis=(1, 2))))
    print(f"{label}: K = {K}, n = {n}: one pass numpy {t_n * 1e3:.1f} ms, compiled {t_c * 1e3:.1f} ms, "
          f"ratio {t_n / t_c:.2f}x; max |Q_c - Q_n| = {dq:.1e}, max ||R_c - R_n|| / ||R_n|| = {dr:.1e}", flush=True)


def bench_schur(label, factors):
    print(f"{label}: one whole periodic_schur (default FloquetOptions), both routes", flush=True)
    res = {}
    for engine in ("numpy", "compiled"):
        start = time.perf_counter()
        res[engine] = floquet.periodic_schur(factors, engine=engine)
        wall = time.perf_counter() - start
        print(f"  {engine:8s}: {wall:7.2f} s, {res[engine].passes} passes ({wall / res[engine].passes * 1e3:.1f} ms a pass)",
              flush=True)
    a, b = res["numpy"].log_multipliers, res["compiled"].log_multipliers
    mu_a, mu_b = np.exp(a), np.exp(b)
    print(f"  max |mu_c - mu_n| = {np.max(np.abs(mu_b - mu_a)):.1e} (largest |mu| {np.max(np.abs(mu_a)):.3g}); "
          f"max |log mu_c - log mu_n| / max |log mu_n| = {np.max(np.abs(b - a)) / np.max(np.abs(a)):.1e}", flush=True)


def main(argv):
    path = argv[1] if len(argv) > 1 else DEFAULT_FILE
    start = time.perf_counter()
    synth, _ = synthetic_factors()
    print(f"synthetic factors built in {time.perf_counter() - start:.1f} s", flush=True)
    bench_pass("synthetic graded", synth)
    if os.path.exists(path):
        real = np.asarray(np.load(path)["factors"], dtype=float)
        bench_pass(f"Padé-8 factors ({path})", real)
        bench_schur(f"Padé-8 factors ({path})", real)
    else:
        print(f"({path} not found: the whole periodic_schur on the synthetic factors)", flush=True)
        bench_schur("synthetic graded", synth)


if __name__ == "__main__":
    main(sys.argv)
