"""Cost of writing an output folder through :class:`mmctl.outdir.OutputFolder`.

Writes the same files (a report-sized folder: 25 CSVs of ~100 kB and one 240 kB HTML) with
plain ``Path.write_text`` and through ``OutputFolder`` (temporary + rename, SHA-256, the
manifest rewritten after each file), in the same run, and prints the times and their ratio.

    PYTHONPATH=. python benchmarks/outdir.py
"""

import statistics
import tempfile
import time
from pathlib import Path

from mmctl.outdir import OutputFolder

FILES = {f"table_{i:02d}.csv": ("0.123456789012," * 10 + "\n") * 650 for i in range(25)}
FILES["index.html"] = "<p>" + "x" * 240_000 + "</p>"


def plain(root: Path) -> None:
    root.mkdir()
    for name, text in FILES.items():
        (root / name).write_text(text, encoding="utf-8")


def through_folder(root: Path) -> None:
    with OutputFolder(root, command="benchmark") as folder:
        for name, text in FILES.items():
            folder.write_text(name, text)


def best_of(fn, repeats=7) -> float:
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            fn(Path(tmp) / "o")
            times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


if __name__ == "__main__":
    size = sum(len(t) for t in FILES.values())
    p_best, p_med = best_of(plain)
    f_best, f_med = best_of(through_folder)
    print(f"{len(FILES)} files, {size / 1e6:.2f} MB")
    print(f"plain write_text   best {p_best * 1e3:7.2f} ms   median {p_med * 1e3:7.2f} ms")
    print(f"OutputFolder       best {f_best * 1e3:7.2f} ms   median {f_med * 1e3:7.2f} ms")
    print(f"ratio (best)       {f_best / p_best:.2f}x")
