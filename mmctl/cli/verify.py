"""``mmctl verify DIR``: check an output folder against its ``manifest.json``.

Exit 0 when the folder is complete and every file matches its manifest (size and
SHA-256, no file missing, none unlisted, no temporaries left); exit 1 with one line per
problem on stdout otherwise (:func:`mmctl.outdir.verify_folder`); exit 2 when ``DIR`` is
not a folder.  With ``--report`` a folder holding a design-review ``index.html`` is also
read back and checked against its CSVs (:func:`mmctl.report.verify.check_report`).
"""

from __future__ import annotations

from pathlib import Path

from mmctl.cli._common import Console, add_subcommand
from mmctl.errors import MmctlInputError

__all__ = ["register", "run", "EXIT_PROBLEMS"]

#: Exit code when the folder does not match its manifest.
EXIT_PROBLEMS = 1


def register(subparsers) -> None:
    """Add the ``verify`` subcommand."""
    p = add_subcommand(
        subparsers,
        "verify",
        help="check an output folder against its manifest.json (exit 0: complete and intact; 1: one line per problem)",
        description="Check that DIR's manifest.json is complete and that every file it lists is present with its "
                    "size and SHA-256, and that the folder holds nothing else (subfolders with their own manifest "
                    "are checked the same way).",
        examples=("mmctl verify runs/circle", "mmctl verify reports/thesis", "mmctl verify reports/ic5 --report"),
    )
    p.add_argument("folder", metavar="DIR", help="an output folder of mmctl")
    p.add_argument("--report", action="store_true",
                   help="also read index.html back and check every table cell against its CSV")
    p.set_defaults(func=run)


def run(args) -> int:
    """Verify the folder; print one line per problem; return 0 or 1."""
    from mmctl.cli._common import one_line
    from mmctl.outdir import read_manifest, verify_folder

    folder = Path(args.folder)
    if not str(args.folder).strip():
        raise MmctlInputError("DIR", "an output folder is required, got an empty path")
    if not folder.is_dir():
        raise MmctlInputError("DIR", f"{one_line(str(folder))!r} is not a folder")
    problems = verify_folder(folder)
    if args.report and (folder / "index.html").is_file():
        from mmctl.report.verify import check_report

        problems += [f"{folder / 'index.html'}: {p}" for p in check_report(folder / "index.html")]
    console = Console(args)
    for line in problems:
        console.result(one_line(line))
    if problems:
        console.emit_json({"folder": str(folder), "ok": False, "problems": problems})
        return EXIT_PROBLEMS
    manifest = read_manifest(folder)
    console.result(f"ok         {folder}: {len(manifest['files'])} files match manifest.json (status complete)")
    console.emit_json({"folder": str(folder), "ok": True, "problems": [], "files": len(manifest["files"])})
    return 0
