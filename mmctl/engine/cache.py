"""Whether numba's on-disk cache holds the engine's kernels, and warming it in the background.

:func:`cache_is_warm` tells, without compiling, whether numba's cache holds the entry points;
:func:`warm_up_in_background` starts ``python -m mmctl.engine`` (:func:`mmctl.engine.warmup.warm_up`)
in a detached process, so that the first run on a fresh install can take the numpy route at
today's speed while the kernels compile.
"""

from __future__ import annotations

import os
import subprocess
import sys

__all__ = ["cache_is_warm", "warm_up_in_background"]


def cache_is_warm() -> bool:
    """True when numba's on-disk cache has an entry for the engine's entry point (no compilation)."""
    try:
        from mmctl.engine import flow, kernels, periodic_qr

        for disp in (kernels.integrate_ensemble, kernels.rhs_one, kernels.rhs_many, kernels.rhs_actuated_one,
                     kernels.rhs_actuated_many, flow.flow_dop853, periodic_qr.qr_pass_kernel):
            if disp.signatures:  # compiled in this process already
                continue
            index = disp._cache._cache_file._index_path  # numba FunctionCache (private: guarded)
            if not os.path.exists(index):
                return False
        return True
    except Exception:  # an unknown numba layout: say cold, the caller takes the numpy route
        return False


_STARTED = [False]


def warm_up_in_background() -> None:
    """Start ``python -m mmctl.engine`` in a detached process (once per process)."""
    if _STARTED[0]:
        return
    _STARTED[0] = True
    try:
        subprocess.Popen(
            [sys.executable, "-m", "mmctl.engine"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True, close_fds=True,
        )
    except OSError:
        pass
