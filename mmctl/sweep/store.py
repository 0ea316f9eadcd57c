"""Where a sweep keeps what it has computed: a manifest and one file per finished chunk.

Layout of ``OUT``::

    OUT/manifest.json             the sweep's fingerprint, member count, route and every chunk's member ids
    OUT/chunks/chunk-000012.pkl   the rows of chunk 12 (written atomically when the chunk finishes)

Every file is written to a temporary name in the same directory and renamed into place
(:func:`os.replace`, atomic on POSIX), so after ``kill -9`` a chunk file is either complete
or absent.  ``resume`` keeps the chunk files whose member ids match the manifest; a chunk
is stored exactly as the worker returned it (a pickle of the row dicts: every float
bit for bit), so a resumed sweep gives the rows of an uninterrupted one.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import tempfile
from pathlib import Path

from mmctl.errors import MmctlInputError

__all__ = ["SweepStore", "atomic_write_bytes", "read_manifest"]

MANIFEST_VERSION = 1


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory and :func:`os.replace`."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def read_manifest(out: Path) -> dict | None:
    """The manifest in ``out``, or None when there is none (or it is unreadable)."""
    try:
        return json.loads((Path(out) / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


class SweepStore:
    """The manifest and chunk files of one sweep in ``out``.

    Parameters
    ----------
    out : Path
    fingerprint : str
        :meth:`SweepSpec.fingerprint` (a resumed directory must hold the same sweep).
    chunks : list of list of int
        Member ids of each chunk.
    resume : bool
        Keep the finished chunks of a previous run of the same sweep (else start afresh).
    route : str
        The resolved route (``"engine"`` or ``"single"``), kept so that a resume simulates the same way.
    """

    def __init__(self, out: Path, *, fingerprint: str, chunks: list[list[int]], resume: bool, route: str = "single"):
        self.out = Path(out)
        self.chunk_dir = self.out / "chunks"
        self.chunks = chunks
        manifest = {"version": MANIFEST_VERSION, "fingerprint": fingerprint,
                    "members": sum(len(c) for c in chunks), "route": route, "chunks": chunks}
        path = self.out / "manifest.json"
        if resume and path.is_file():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise MmctlInputError("--resume", f"cannot read {path}: {exc}") from None
            if old.get("fingerprint") != fingerprint:
                raise MmctlInputError("--resume", f"{self.out} holds a different sweep (fingerprint {old.get('fingerprint')} "
                                      f"!= {fingerprint}); use another --out or drop --resume")
            if old.get("route", route) != route:
                raise MmctlInputError("--resume", f"{self.out} was computed by the {old.get('route')} route, not {route}")
            if old.get("chunks") != chunks:
                raise MmctlInputError("--resume", f"{self.out} was chunked differently (chunk_size); cannot resume")
        else:
            if self.chunk_dir.is_dir():
                shutil.rmtree(self.chunk_dir)
            self.out.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, json.dumps(manifest, indent=1).encode())
        self.chunk_dir.mkdir(parents=True, exist_ok=True)

    def chunk_path(self, k: int) -> Path:
        return self.chunk_dir / f"chunk-{k:06d}.pkl"

    def load(self, k: int) -> list[dict] | None:
        """Rows of finished chunk ``k`` or None (missing, unreadable, or not the manifest's members)."""
        path = self.chunk_path(k)
        if not path.is_file():
            return None
        try:
            rows = pickle.loads(path.read_bytes())
        except Exception:  # a foreign or damaged file: recompute the chunk
            return None
        if [r.get("member") for r in rows] != self.chunks[k]:
            return None
        return rows

    def finished(self) -> dict[int, list[dict]]:
        """``{chunk id: rows}`` of every finished chunk."""
        out = {}
        for k in range(len(self.chunks)):
            rows = self.load(k)
            if rows is not None:
                out[k] = rows
        return out

    def save(self, k: int, rows: list[dict]) -> None:
        """Store chunk ``k`` atomically."""
        if [r["member"] for r in rows] != self.chunks[k]:
            raise RuntimeError(f"chunk {k} returned members {[r['member'] for r in rows]}, expected {self.chunks[k]}")
        atomic_write_bytes(self.chunk_path(k), pickle.dumps(rows, protocol=pickle.HIGHEST_PROTOCOL))
