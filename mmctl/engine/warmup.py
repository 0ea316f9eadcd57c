"""Compile the engine's kernels (numba, ``cache=True``) once per machine, and know whether that happened.

:func:`warm_up` runs one tiny compiled run of a PF1 ellipse loop, which compiles (or loads
from the cache) the single entry point :func:`mmctl.engine.kernels.integrate_ensemble`.
:func:`cache_is_warm` tells, without compiling, whether numba's cache holds it;
:func:`warm_up_in_background` starts the compilation in a detached process, so that the
first run on a fresh install can take the numpy route at today's speed.
"""

from __future__ import annotations

import os
import subprocess
import sys

__all__ = ["warm_up", "cache_is_warm", "warm_up_in_background"]


def warm_up() -> None:
    """Compile (or load) the kernels by one 0.01 s run of a PF1 ellipse loop."""
    from mmctl import model, paths
    from mmctl.closedloop import ClosedLoop
    from mmctl.control.linear import Gains
    from mmctl.control.pathfollowing import PathFollowingController
    from mmctl.control.timing import constant_speed_timing
    from mmctl.engine.ensemble import integrate_compiled
    from mmctl.outputs import CurveOutput
    from mmctl.simulate import SimOptions

    params = model.RobotParams()
    ctrl = PathFollowingController(
        CurveOutput(paths.Ellipse(a=2.0, b=1.0, center=(1.0, 1.0))),
        Gains(F_t=[-25, -10], F_k=[-28], F_zeta=[-9, -6]), constant_speed_timing(1.0), params,
    )
    loop = ClosedLoop(plant=params, controller=ctrl)
    integrate_compiled(loop, loop.initial_state([0.0, 0.785, 2.0, 2.0, 0.0]), options=SimOptions(t_final=0.01))


def cache_is_warm() -> bool:
    """True when numba's on-disk cache has an entry for the engine's entry point (no compilation)."""
    try:
        from mmctl.engine import kernels

        disp = kernels.integrate_ensemble
        if disp.signatures:  # compiled in this process already
            return True
        cache = disp._cache  # numba FunctionCache (private: guarded)
        index = cache._cache_file._index_path
        return os.path.exists(index)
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
