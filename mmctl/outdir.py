"""Output folders: atomic files, a manifest written last, nothing outside the folder.

Every command that writes a folder (``simulate``, ``orbit``, ``zero-dynamics``, ``pe``,
``report``, ``gains --out``, ``reproduce``) writes it through :class:`OutputFolder`::

    with OutputFolder(args.out, force=args.force, command=command_line) as folder:
        folder.write_scenario(scenario)          # scenario.toml (+ the hash in the manifest)
        folder.write_csv("metrics.csv", frame, float_format="%.12g")
        folder.write_text("report.txt", text)
        folder.write_provenance(scenario=scenario)

The contract (issue 13):

1. ``--out`` must not be empty, must not be a symlink and must not contain a symlink
   anywhere below it (refused, naming it); no file is written outside the folder (names
   are relative, without ``..``, and every directory on the way is checked not to be a
   symlink).
2. Each file is written to a temporary name in its own directory
   (``.NAME.mmctl-tmp-PID-N``, created with ``O_EXCL | O_NOFOLLOW``) and moved into
   place with :func:`os.replace`, so a reader (or a ``kill -9``) never sees a truncated
   file under its real name.  Its size and SHA-256 are recorded.
3. ``manifest.json`` (:data:`MANIFEST`) describes the folder: ``status``, the files with
   size and hash, the scenario hash, the mmctl version and the command line.  It is
   written with ``status = "incomplete"`` when the folder is opened and rewritten after
   every file (each rewrite atomic), and written with its final status when the ``with``
   block ends.  Statuses (:data:`STATUSES`):

   * ``"incomplete"``: still being written, or the writer died (``kill -9``); the files
     it lists are complete, the folder as a whole is not;
   * ``"complete"``: the command finished;
   * ``"partial"``: the command stopped on an error (``error`` says which); the listed
     files are complete, the others were never written;
   * ``"interrupted"``: SIGINT / SIGTERM (``interrupted_by``); the listed files are
     complete and hold the data up to the stop.

   While a folder is incomplete its manifest also lists ``pending`` (temporary names
   being written) and ``previous`` (the earlier run's files not yet removed), so a later
   run can clean up after a killed one.
4. Reruns: a folder that holds an mmctl manifest is reused without asking; when the new
   run ends, every file the *previous* manifest listed that the new run did not write is
   removed (only files named in that manifest, and the temporaries it named, never
   anything else; directories left empty by that removal are removed too).  A non-empty
   folder *without* an mmctl manifest (the user's own folder) is refused unless
   ``force=True`` (``--force``); with ``force`` mmctl writes into it and removes nothing
   it did not write.
5. An error or an interrupt before any file was written leaves the folder as it was: a
   folder created by this run is removed again, an earlier run's manifest is restored.
6. The one exception to "only files a manifest names": a leftover temporary of
   ``manifest.json`` itself (``.manifest.json.mmctl-tmp-*``, from a writer killed while
   writing the manifest) is removed when the folder is opened.

A ``with`` block over :class:`OutputFolder` does not swallow the exception; the CLI turns
it into its one-line message and exit code (2, 130, 143).

:func:`verify_folder` checks a folder against its manifest (``mmctl verify DIR``).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import json
import os
import sys
from collections.abc import Iterable, Mapping
from contextlib import contextmanager
from pathlib import Path, PurePosixPath
from typing import Any

from mmctl.errors import MmctlInputError

__all__ = [
    "MANIFEST",
    "MANIFEST_FORMAT",
    "STATUSES",
    "OutputFolder",
    "read_manifest",
    "write_file_atomic",
    "verify_folder",
    "provenance",
    "library_versions",
    "git_commit",
]

#: Name of the manifest file in every output folder.
MANIFEST = "manifest.json"
#: Value of the manifest's ``format`` key (what says the manifest is ours).
MANIFEST_FORMAT = "mmctl-manifest/1"
#: The manifest's ``status`` values.
STATUSES = ("incomplete", "complete", "partial", "interrupted")
#: Marker inside temporary names (``.NAME.mmctl-tmp-PID-N``).
TMP_MARK = ".mmctl-tmp-"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _one_line(text: str) -> str:
    """``text`` with control characters escaped (messages stay one line)."""
    return text.encode("unicode_escape", "backslashreplace").decode("ascii") if any(ord(c) < 32 for c in text) else text


def _check_out_path(path) -> Path:
    """The ``--out`` path, refused when empty or a symlink."""
    text = os.fspath(path) if path is not None else ""
    if not str(text).strip():
        raise MmctlInputError("--out", "an output folder is required, got an empty path")
    if "\x00" in str(text):
        raise MmctlInputError("--out", f"the path contains a NUL character: {_one_line(repr(text))}")
    p = Path(text)
    if p.is_symlink():
        raise MmctlInputError("--out", f"{_one_line(str(p))!r} is a symlink; mmctl never writes through a symlink "
                                       "(give the real folder)")
    if p.exists() and not p.is_dir():
        raise MmctlInputError("--out", f"{_one_line(str(p))!r} exists and is not a folder")
    return p


def _symlinks_below(root: Path, limit: int = 3) -> list[str]:
    found: list[str] = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for name in dirnames + filenames:
            full = Path(dirpath) / name
            if full.is_symlink():
                found.append(str(full.relative_to(root)))
                if len(found) >= limit:
                    return found
    return found


def _clean_name(name: str) -> PurePosixPath:
    """A relative POSIX name inside the folder (no ``..``, not absolute, not the manifest)."""
    if not isinstance(name, str) or not name or "\x00" in name or "\\" in name:
        raise ValueError(f"bad output file name {name!r}")
    pure = PurePosixPath(name)
    if pure.is_absolute() or any(part in ("", ".", "..") for part in pure.parts):
        raise ValueError(f"output file name {name!r} must be relative, without '..'")
    if TMP_MARK in pure.name:
        raise ValueError(f"output file name {name!r} looks like a temporary name")
    return pure


def _sha256_file(path: Path) -> tuple[int, str]:
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
            size += len(chunk)
    return size, h.hexdigest()


def read_manifest(folder) -> dict | None:
    """The folder's manifest as a dict, ``None`` when absent or not an mmctl manifest."""
    path = Path(folder) / MANIFEST
    try:
        if path.is_symlink() or not path.is_file():
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        return None
    if not isinstance(data.get("files"), list):
        return None
    return data


def _listed_names(manifest: Mapping) -> list[str]:
    """Every name a manifest makes ours: its files, and while incomplete its pending and previous."""
    names = []
    for entry in manifest.get("files", []):
        if isinstance(entry, Mapping) and isinstance(entry.get("name"), str):
            names.append(entry["name"])
    for key in ("pending", "previous", "expected"):
        for name in manifest.get(key, []) or []:
            if isinstance(name, str):
                names.append(name)
    return names


def _safe_names(names: Iterable[str]) -> list[str]:
    out = []
    for n in names:
        try:
            pure = PurePosixPath(n)
        except TypeError:
            continue
        if n and not pure.is_absolute() and not any(p in ("", ".", "..") for p in pure.parts) and "\\" not in n:
            out.append(str(pure))
    return out


def _expand_subfolders(root: Path, names: list[str], depth: int = 0) -> list[str]:
    """Names plus, for each listed sub-manifest ``sub/manifest.json``, the names that one lists."""
    out = list(names)
    if depth > 4:
        return out
    for n in names:
        pure = PurePosixPath(n)
        if pure.name == MANIFEST and len(pure.parts) > 1:
            sub = read_manifest(root / pure.parent)
            if sub is not None:
                inner = _safe_names(_listed_names(sub))
                out += [str(pure.parent / m) for m in _expand_subfolders(root / pure.parent, inner, depth + 1)]
    return out


class OutputFolder:
    """An output folder written atomically and described by ``manifest.json`` (see the module).

    Parameters
    ----------
    path : path-like
        The folder (``--out``); created if missing (parents too).
    force : bool
        Write into a non-empty folder that holds no mmctl manifest (``--force``).
    command : str, optional
        The command line, recorded in the manifest and the provenance.  Default:
        ``sys.argv`` quoted.
    scenario_hash : str, optional
        Recorded in the manifest; :meth:`write_scenario` sets it too.
    """

    def __init__(self, path, *, force: bool = False, command: str | None = None, scenario_hash: str | None = None):
        self.root = _check_out_path(path)
        self.force = bool(force)
        if command is None:
            import shlex

            command = " ".join(shlex.quote(a) for a in ["mmctl", *sys.argv[1:]])
        self.command = command
        self.scenario_hash = scenario_hash
        self.files: dict[str, dict] = {}
        self.status = "incomplete"
        self.error: str | None = None
        self.notes: dict[str, Any] = {}
        self._pending: set[str] = set()
        self._expected: list[str] = []
        self._previous: list[str] = []
        self._previous_text: str | None = None
        self._created = False
        self._open = False
        self._counter = 0
        self._started = _now()

    # ------------------------------------------------------------------ context

    def __enter__(self) -> "OutputFolder":
        root = self.root
        if not root.exists():
            root.mkdir(parents=True, exist_ok=True)
            self._created = True
        if root.is_symlink():
            raise MmctlInputError("--out", f"{str(root)!r} is a symlink; mmctl never writes through a symlink")
        links = _symlinks_below(root)
        if links:
            raise MmctlInputError("--out", f"{str(root)!r} contains a symlink ({', '.join(map(repr, links))}); "
                                           "mmctl never writes through a symlink: remove it or choose another folder")
        manifest_path = root / MANIFEST
        for stale in root.glob(f".{MANIFEST}{TMP_MARK}*"):
            # a temporary of the manifest itself, left by a writer killed while writing it:
            # the one kind of file no manifest can name (removed here, nothing else is)
            if stale.is_file() and not stale.is_symlink():
                stale.unlink()
        previous = read_manifest(root)
        if previous is not None:
            self._previous_text = manifest_path.read_text(encoding="utf-8")
            names = _safe_names(_listed_names(previous))
            self._previous = sorted(set(_expand_subfolders(root, names)))
        elif manifest_path.exists() and not self.force:
            raise MmctlInputError("--out", f"{str(root)!r} holds a manifest.json that is not an mmctl manifest; "
                                           "use --force to write into this folder anyway")
        elif not self._created and any(root.iterdir()) and not self.force:
            shown = sorted(p.name for p in root.iterdir())[:3]
            raise MmctlInputError("--out", f"{str(root)!r} is not empty and was not written by mmctl (holds "
                                           f"{', '.join(map(repr, shown))}...); use --force to write into it "
                                           "(mmctl removes nothing it did not write)")
        self._open = True
        self._write_manifest()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        from mmctl import interrupt

        with interrupt.shielded():
            if exc_type is None:
                status = self.status if self.status in ("partial", "interrupted") else "complete"
            elif issubclass(exc_type, (KeyboardInterrupt, interrupt.Terminated)):
                status = "interrupted"
                self.notes["interrupted_by"] = "SIGTERM" if issubclass(exc_type, interrupt.Terminated) else "SIGINT"
            else:
                status = "partial"
                self.error = _one_line(str(exc)) or exc_type.__name__
            if exc_type is not None and not self.files and not self._expected:
                self._undo()
            else:
                self._remove_stale()
                self.status = status
                self._write_manifest()
            self._open = False
        return False

    def _undo(self) -> None:
        """Nothing was written: leave the folder as it was."""
        for tmp in list(self._pending):
            self._unlink(tmp)
        if self._previous_text is not None:
            self._atomic_bytes(self.root / MANIFEST, self._previous_text.encode("utf-8"))
        else:
            self._unlink(MANIFEST)
            if self._created:
                try:
                    self.root.rmdir()
                except OSError:
                    pass

    def _unlink(self, name: str) -> None:
        path = self.root / name
        try:
            if path.is_symlink() or path.is_file():
                path.unlink()
        except FileNotFoundError:
            pass

    def _remove_stale(self) -> None:
        """Remove the previous run's files that this run did not write (only those), and its temporaries."""
        keep = set(self.files)
        sub_names = {str(PurePosixPath(n).parent) for n in keep if PurePosixPath(n).name == MANIFEST}
        dirs = set()
        for name in self._previous:
            if name in keep or name == MANIFEST:
                continue
            parent = str(PurePosixPath(name).parent)
            if parent in sub_names and PurePosixPath(name).name != MANIFEST:
                continue  # a subfolder this run wrote again: its own manifest cleaned it
            self._unlink(name)
            if parent != ".":
                dirs.add(parent)
        for tmp in list(self._pending):
            self._unlink(tmp)
        self._pending.clear()
        for d in sorted(dirs, key=lambda s: -len(PurePosixPath(s).parts)):
            try:
                (self.root / d).rmdir()  # only when empty
            except OSError:
                pass
        self._previous = []

    # ------------------------------------------------------------------ manifest

    def manifest(self) -> dict:
        """The manifest as it stands (what :data:`MANIFEST` holds)."""
        from mmctl import __version__

        data: dict[str, Any] = {
            "format": MANIFEST_FORMAT,
            "status": self.status,
            "mmctl_version": __version__,
            "command": self.command,
            "scenario_hash": self.scenario_hash,
            "started": self._started,
            "written": _now(),
            "files": [dict(name=n, **v) for n, v in sorted(self.files.items())],
        }
        if self.error:
            data["error"] = self.error
        data.update(self.notes)
        if self.status == "incomplete":
            data["pending"] = sorted(self._pending)
            data["previous"] = [n for n in self._previous if n not in self.files and n != MANIFEST]
        expected = [n for n in self._expected if n not in self.files]
        if expected:
            data["expected"] = expected
        return data

    def _write_manifest(self) -> None:
        text = json.dumps(self.manifest(), indent=1, sort_keys=False) + "\n"
        self._atomic_bytes(self.root / MANIFEST, text.encode("utf-8"))

    # ------------------------------------------------------------------ writing

    def _target(self, name: str) -> tuple[str, Path]:
        if not self._open:
            raise RuntimeError("OutputFolder is not open (use it as a context manager)")
        pure = _clean_name(name)
        if str(pure) == MANIFEST:
            raise ValueError("manifest.json is written by OutputFolder itself")
        # every directory on the way: a real directory inside the folder, never a symlink
        current = self.root
        for part in pure.parts[:-1]:
            current = current / part
            if current.is_symlink():
                raise MmctlInputError("--out", f"{str(current)!r} is a symlink; mmctl never writes through a symlink")
            if not current.exists():
                current.mkdir()
            elif not current.is_dir():
                raise MmctlInputError("--out", f"{str(current)!r} is in the way (not a folder)")
        return str(pure), self.root / pure

    def _temp_name(self, target: Path) -> Path:
        self._counter += 1
        return target.with_name(f".{target.name}{TMP_MARK}{os.getpid()}-{self._counter}")

    def _atomic_bytes(self, target: Path, data: bytes) -> None:
        tmp = self._temp_name(target)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, target)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise

    def _begin(self, name: str) -> tuple[str, Path, Path]:
        key, target = self._target(name)
        tmp = self._temp_name(target)
        self._pending.add(str(PurePosixPath(key).parent / tmp.name) if "/" in key else tmp.name)
        self._write_manifest()
        return key, target, tmp

    def _finish(self, key: str, target: Path, tmp: Path) -> Path:
        os.replace(tmp, target)
        rel_tmp = str(PurePosixPath(key).parent / tmp.name) if "/" in key else tmp.name
        self._pending.discard(rel_tmp)
        size, digest = _sha256_file(target)
        self.files[key] = {"size": size, "sha256": digest}
        self._write_manifest()
        return target

    def write_bytes(self, name: str, data: bytes) -> Path:
        """Write ``data`` to ``name`` (relative to the folder) atomically and list it; returns its path."""
        key, target, tmp = self._begin(name)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
        except BaseException:
            self._discard(key, tmp)
            raise
        return self._finish(key, target, tmp)

    def _discard(self, key: str, tmp: Path) -> None:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        self._pending.discard(str(PurePosixPath(key).parent / tmp.name) if "/" in key else tmp.name)

    def write_text(self, name: str, text: str) -> Path:
        """Write ``text`` (UTF-8) to ``name`` atomically and list it; returns its path."""
        return self.write_bytes(name, text.encode("utf-8"))

    def write_csv(self, name: str, frame, **to_csv) -> Path:
        """Write a DataFrame as CSV (``index=False`` unless given; other keywords go to ``to_csv``)."""
        to_csv.setdefault("index", False)
        buf = io.StringIO()
        frame.to_csv(buf, **to_csv)
        return self.write_text(name, buf.getvalue())

    def write_json(self, name: str, data) -> Path:
        """Write ``data`` as JSON (strict: NaN and inf are refused, never written as numbers)."""
        return self.write_text(name, json.dumps(data, indent=1, allow_nan=False) + "\n")

    @contextmanager
    def open(self, name: str, mode: str = "w", **kwargs):
        """A file handle on a temporary name; on a clean exit the file is moved to ``name`` and listed.

        ``mode`` is ``"w"`` (text, UTF-8 unless ``encoding`` is given) or ``"wb"``.  For
        writers that want a path or handle (matplotlib's ``savefig``, ``np.save``).
        """
        if mode not in ("w", "wb"):
            raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
        key, target, tmp = self._begin(name)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
            if mode == "w":
                kwargs.setdefault("encoding", "utf-8")
            with os.fdopen(fd, mode, **kwargs) as fh:
                yield fh
        except BaseException:
            self._discard(key, tmp)
            raise
        self._finish(key, target, tmp)

    def expect_subfolder(self, name: str) -> None:
        """Announce a subfolder another process is about to write (listed as ``expected``).

        Until :meth:`add_subfolder` lists it, the manifest names ``name/manifest.json``
        under ``expected``, so a later run into this folder removes what a killed writer
        left there (the sub-manifest's files), and an interrupt before any file of this
        folder keeps the manifest instead of undoing the folder.
        """
        key = str(_clean_name(f"{name}/{MANIFEST}"))
        if key not in self._expected:
            self._expected.append(key)
            self._write_manifest()

    def add_subfolder(self, name: str) -> Path:
        """List a subfolder written by its own :class:`OutputFolder` (e.g. in a worker process).

        Records ``name/manifest.json`` (size and hash) among this folder's files, so the
        top manifest vouches for the sub-manifest, which vouches for its files.
        """
        key, _ = self._target(f"{name}/{MANIFEST}")
        path = self.root / key
        if read_manifest(path.parent) is None:
            raise FileNotFoundError(f"no mmctl manifest in {str(path.parent)!r}")
        size, digest = _sha256_file(path)
        self.files[key] = {"size": size, "sha256": digest, "folder": True}
        self._write_manifest()
        return path.parent

    def mark(self, status: str, *, error: str | None = None) -> None:
        """Set the final status to ``"partial"`` or ``"interrupted"`` (e.g. the run stopped on a signal but its data was written)."""
        if status not in ("partial", "interrupted"):
            raise ValueError(f"status must be 'partial' or 'interrupted', got {status!r}")
        self.status = status if self._open else self.status
        if error:
            self.error = _one_line(error)

    # ------------------------------------------------------------------ scenario, provenance

    def write_scenario(self, scenario, name: str = "scenario.toml") -> Path:
        """Write the resolved scenario (every override applied) as TOML and record its hash.

        ``mmctl.scenario.load_scenario(folder / "scenario.toml")`` gives a scenario with the
        same :func:`mmctl.scenario.scenario_hash` (the writer is
        :func:`mmctl.scenario.scenario_to_toml`, canonical: every field explicit).
        """
        from mmctl.scenario import scenario_hash, scenario_to_toml

        self.scenario_hash = scenario_hash(scenario)
        return self.write_text(name, scenario_to_toml(scenario))

    def write_provenance(self, *, scenario=None, extra: Mapping[str, Any] | None = None,
                         name: str = "provenance.json") -> Path:
        """Write ``provenance.json``: :func:`provenance` with this folder's command line and scenario hash.

        Parameters
        ----------
        scenario : mmctl.scenario.Scenario, optional
            Its hash is recorded (and becomes the manifest's ``scenario_hash``).
        extra : mapping, optional
            More JSON-serialisable keys (e.g. solver settings).
        """
        if scenario is not None:
            from mmctl.scenario import scenario_hash

            self.scenario_hash = scenario_hash(scenario)
        data = provenance(command=self.command, scenario_hash=self.scenario_hash)
        if extra:
            data.update(dict(extra))
        return self.write_json(name, data)


def write_file_atomic(path, data: str | bytes, *, field: str = "--out") -> Path:
    """Write one file (not a folder: ``gains --out FILE``, ``--csv FILE``) atomically.

    Refuses an empty path, a path that is a symlink or a folder (:class:`MmctlInputError`
    naming ``field``); writes a temporary beside it (``O_EXCL | O_NOFOLLOW``) and renames it.
    """
    text = os.fspath(path) if path is not None else ""
    if not str(text).strip():
        raise MmctlInputError(field, "a file name is required, got an empty path")
    target = Path(text)
    if target.is_symlink():
        raise MmctlInputError(field, f"{_one_line(str(target))!r} is a symlink; mmctl never writes through a symlink")
    if target.is_dir():
        raise MmctlInputError(field, f"{_one_line(str(target))!r} is a folder, expected a file name")
    if not target.parent.is_dir():
        raise MmctlInputError(field, f"folder {_one_line(str(target.parent))!r} does not exist")
    payload = data.encode("utf-8") if isinstance(data, str) else data
    tmp = target.with_name(f".{target.name}{TMP_MARK}{os.getpid()}-0")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
        os.replace(tmp, target)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise MmctlInputError(field, f"cannot write {_one_line(str(target))!r}: {exc.strerror or exc}") from None
    return target


# --------------------------------------------------------------------------- provenance


def git_commit() -> str | None:
    """The git commit of the mmctl source tree (``+dirty`` when modified), ``None`` when not a git checkout."""
    import subprocess

    src = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return None
        commit = head.stdout.strip()
        dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no", "--", "."],
                               capture_output=True, text=True, timeout=5)
        return commit + ("+dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


#: Libraries whose versions provenance.json records.
PROVENANCE_LIBRARIES = ("numpy", "scipy", "pandas", "control", "matplotlib", "cvxpy", "numba", "jinja2")


def library_versions(names: Iterable[str] = PROVENANCE_LIBRARIES) -> dict[str, str | None]:
    """``{library: version}`` from the installed distributions (``None`` when not installed)."""
    from importlib import metadata

    out: dict[str, str | None] = {"python": sys.version.split()[0]}
    for n in names:
        try:
            out[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            out[n] = None
    return out


def provenance(*, command: str | None = None, scenario_hash: str | None = None) -> dict[str, Any]:
    """What produced a result: mmctl version, git commit, command line, scenario hash, library versions, date."""
    import platform

    from mmctl import __version__

    return {
        "mmctl_version": __version__,
        "git_commit": git_commit(),
        "command": command,
        "scenario_hash": scenario_hash,
        "libraries": library_versions(),
        "platform": platform.platform(),
        "date": _now(),
    }


# --------------------------------------------------------------------------- verification


def verify_folder(folder) -> list[str]:
    """Check a folder against its manifest; the problems, one line each (empty: all good).

    Problems: no (or an unreadable / foreign) manifest, a status other than
    ``complete``, a listed file missing, a symlink, or with another size or SHA-256, a
    file in the folder that the manifest does not list (temporaries included).  Listed
    subfolders (``sub/manifest.json``) are checked the same way, recursively.
    """
    root = Path(folder)
    problems: list[str] = []
    if root.is_symlink() or not root.is_dir():
        return [f"{root}: not a folder" + (" (a symlink)" if root.is_symlink() else "")]
    manifest = read_manifest(root)
    if manifest is None:
        what = "not an mmctl manifest" if (root / MANIFEST).exists() else "missing"
        return [f"{root / MANIFEST}: {what}"]
    status = manifest.get("status")
    if status != "complete":
        extra = manifest.get("error") or manifest.get("interrupted_by") or ""
        problems.append(f"{root / MANIFEST}: status is {status!r}, not 'complete'" + (f" ({extra})" if extra else ""))
    listed: set[str] = {MANIFEST}
    subfolders: list[PurePosixPath] = []
    for entry in manifest["files"]:
        name = entry.get("name") if isinstance(entry, Mapping) else None
        if not isinstance(name, str) or not _safe_names([name]):
            problems.append(f"{root / MANIFEST}: bad entry {entry!r}")
            continue
        listed.add(name)
        path = root / name
        if path.is_symlink():
            problems.append(f"{path}: is a symlink")
            continue
        if not path.is_file():
            problems.append(f"{path}: listed in the manifest but missing")
            continue
        size, digest = _sha256_file(path)
        if size != entry.get("size"):
            problems.append(f"{path}: size {size} bytes, the manifest says {entry.get('size')}")
        elif digest != entry.get("sha256"):
            problems.append(f"{path}: SHA-256 differs from the manifest (modified after it was written)")
        if entry.get("folder") and PurePosixPath(name).name == MANIFEST:
            sub = PurePosixPath(name).parent
            subfolders.append(sub)
            problems += verify_folder(root / sub)
    for name in _safe_names(manifest.get("expected", []) or []):
        sub = PurePosixPath(name).parent
        if name not in listed and sub not in subfolders:
            subfolders.append(sub)  # its files are reported once, here
            if (root / sub).exists():
                problems.append(f"{root / sub}: a subfolder announced in the manifest and never finished")
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for fname in filenames + [d for d in dirnames if (Path(dirpath) / d).is_symlink()]:
            rel_path = PurePosixPath(Path(dirpath, fname).relative_to(root).as_posix())
            rel = str(rel_path)
            if any(sub in rel_path.parents for sub in subfolders):
                continue  # checked by the subfolder's own manifest
            if rel not in listed:
                kind = "a temporary of an unfinished write" if TMP_MARK in fname else "not listed in the manifest"
                problems.append(f"{root / rel}: {kind}")
    return problems


