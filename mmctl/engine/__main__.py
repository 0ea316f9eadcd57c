"""``python -m mmctl.engine``: compile the engine's kernels into numba's on-disk cache.

The compilation is a one-off cost per machine (and per change of ``kernels.py``); run this
after installing to take it out of the first ``mmctl simulate``.  Prints the time it took.
"""

import time


def main() -> None:
    start = time.perf_counter()
    from mmctl.engine.warmup import warm_up

    warm_up()
    print(f"mmctl.engine: kernels compiled and cached in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
