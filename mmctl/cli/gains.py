"""``mmctl gains``: design and check the linear gains of Eq. (3.22)/(3.23).

::

    mmctl gains --subsystem xi --method poles --poles=-5,-5
    mmctl gains --subsystem zeta --method poles --zeta-wn 0.9,6
    mmctl gains --subsystem tangential --method lqr --Q 1,1 --R 1
    mmctl gains --subsystem xi --method lmi --vmax 10 [--box 1,1] [--alpha-min 1]
    mmctl gains --spec design.toml --out DIR
    mmctl gains --check SCENARIO [--set gains.F_t=[-81,-18]]

Values starting with a minus sign may follow the option (``--poles -5,-5``) or be attached
with ``=`` (``--poles=-5,-5``, the portable form).  ``--out DIR`` writes ``DIR/gains.toml``
(a ``[gains]`` table for a scenario) and ``DIR/gains.csv`` (the table of
:func:`mmctl.synthesis.designs_to_numeric_frame`: one numeric column per entry) and
``DIR/columns.csv`` (units, :mod:`mmctl.columns`), as every other command's ``--out`` is a
directory; the old ``--out FILE`` / ``--csv FILE`` forms are refused with a message saying so.
A solver's warning (cvxpy's "Solution may be inaccurate") becomes a stated caveat in the
output (``-v`` also shows the warning as raised).  Bad input is one line on stderr,
``mmctl gains: error: <field>: <message>``, and exit code 2.

The main CLI (:mod:`mmctl.cli`) calls :func:`register` on its subparsers and dispatches to :func:`run`;
:func:`main` is a standalone entry with only this subcommand.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import warnings
from pathlib import Path

from mmctl.cli._common import Console, add_subcommand, report_error
from mmctl.errors import MmctlInputError

#: Largest magnitude of a pole, weight or bound given to ``mmctl gains``.
MAX_MAGNITUDE = 1e6
#: Largest ``--spec`` file read [bytes].
MAX_SPEC_BYTES = 1_000_000

__all__ = ["register", "run", "main", "SUBSYSTEM_CHOICES"]

#: The subsystems of :data:`mmctl.control.linear.SUBSYSTEMS` (repeated here so that building
#: the parser imports no numerical library; tests/test_cli_fast.py checks they agree).
SUBSYSTEM_CHOICES = ("xi", "tangential", "tangential-velocity", "zeta")

_METHOD_OPTIONS = {
    "poles": ("poles", "zeta_wn", "allow_unstable"),
    "lqr": ("Q", "R"),
    "lmi": ("vmax", "alpha_min", "solver"),
}
_OPTION_NAMES = {"poles": "--poles", "zeta_wn": "--zeta-wn", "allow_unstable": "--allow-unstable",
                 "Q": "--Q", "R": "--R", "vmax": "--vmax", "alpha_min": "--alpha-min", "solver": "--solver",
                 "box": "--box"}


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``gains`` subcommand to an argparse ``subparsers`` object.

    Returns the subparser; its default ``func`` is :func:`run`.
    """
    p = add_subcommand(
        subparsers,
        "gains",
        help="design or check the linear gains F_t, F_k, F_zeta (pole placement, LQR, LMI)",
        description=(
            "Design the gains of the linear subsystems of the feedback-linearized loop, Eq. (3.22)/(3.23), "
            "and report poles, damping, settling time, peak |v| and loop margins. Gains are printed with "
            "their signs (v = K x); the thesis prints them without. Values starting with a minus sign may "
            "follow the option or be attached with '=' (--poles=-5,-5, the portable form)."
        ),
        examples=(
            "mmctl gains --subsystem xi --method poles --poles=-5,-5",
            "mmctl gains --subsystem zeta --method poles --zeta-wn 0.9,6",
            "mmctl gains --subsystem tangential --method lqr --Q 144,25 --R 1",
            "mmctl gains --subsystem xi --method lmi --vmax 10            (box defaults to ones)",
            "mmctl gains --spec design.toml --out gains/                  (gains/gains.toml, gains/gains.csv)",
            "mmctl gains --check fig-3.7-ellipse-pf2 --set gains.F_t=[-81,-18]",
        ),
    )
    # Let values such as "-5,-5" or "-1+2j,-1-2j" follow an option without "=" (argparse takes
    # a leading "-" for an option unless the whole string is one negative number).
    if hasattr(p, "_negative_number_matcher"):
        p._negative_number_matcher = re.compile(r"^-\.?\d")
    mode = p.add_argument_group("what to do (exactly one)")
    mode.add_argument("--subsystem", choices=SUBSYSTEM_CHOICES, help="design one subsystem")
    mode.add_argument("--spec", metavar="FILE", help="design the whole controller from a TOML spec")
    mode.add_argument("--check", metavar="SCENARIO", help="print poles and margins of the gains a scenario uses")
    design = p.add_argument_group("design (with --subsystem)")
    design.add_argument("--method", choices=tuple(_METHOD_OPTIONS), help="poles, lqr or lmi")
    design.add_argument("--poles", metavar="P1,P2,...", help="closed-loop poles, e.g. --poles=-5,-5 or --poles=-1+2j,-1-2j "
                        "(zeta: 2 poles for each pair, or 4)")
    design.add_argument("--zeta-wn", dest="zeta_wn", metavar="ZETA,WN", help="damping ratio and natural frequency (rad/s)")
    design.add_argument("--allow-unstable", dest="allow_unstable", action="store_true", default=None,
                        help="design poles outside the open left half-plane")
    design.add_argument("--Q", dest="Q", metavar="Q1,Q2,...", help="LQR state weight (diagonal; full matrices in a --spec file)")
    design.add_argument("--R", dest="R", metavar="R1,...", help="LQR input weight (diagonal)")
    design.add_argument("--vmax", metavar="V", help="LMI: bound on |v| (one, or one per input)")
    design.add_argument("--alpha-min", dest="alpha_min", metavar="A", help="LMI: required decay rate (1/s)")
    design.add_argument("--solver", metavar="NAME", help="LMI: cvxpy solver (default CLARABEL)")
    design.add_argument("--box", metavar="B1,B2,...", help="initial-error box half-widths (default all ones; "
                        "zeta: 2 per pair or 4); the peak |v| and the LMI's input bound hold on it")
    check = p.add_argument_group("check (with --check)")
    check.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario field (repeatable)")
    out = p.add_argument_group("output")
    out.add_argument("--out", metavar="DIR", help="write DIR/gains.toml (the [gains] table for a scenario) and "
                     "DIR/gains.csv (one row per design, numeric columns), with provenance.json and manifest.json")
    out.add_argument("--force", action="store_true",
                     help="write into a non-empty folder that holds no mmctl manifest (nothing of its own is removed)")
    out.add_argument("--csv", metavar="FILE", help=argparse.SUPPRESS)  # the old form: refused with a message
    p.set_defaults(func=run)
    return p


def _parse_list(text: str, option: str, *, complex_ok: bool = False):
    import numpy as np

    items = [s for s in text.replace(";", ",").replace(" ", ",").split(",") if s]
    if not items:
        raise MmctlInputError(option, "expected comma-separated numbers, got nothing")
    values = []
    for item in items:
        try:
            values.append(complex(item.replace("i", "j")) if complex_ok else float(item))
        except ValueError:
            kind = "numbers (complex as -1+2j)" if complex_ok else "numbers"
            raise MmctlInputError(option, f"expected comma-separated {kind}, got {text!r}") from None
        if not (math.isfinite(values[-1].real) and math.isfinite(values[-1].imag)):
            raise MmctlInputError(option, f"must be finite, got {item!r}")
        if abs(values[-1]) > MAX_MAGNITUDE:
            raise MmctlInputError(option, f"magnitude must be <= {MAX_MAGNITUDE:g} (what the design's arithmetic "
                                          f"holds: gains grow like the poles' product), got {item!r}")
    if len(values) > 64:
        raise MmctlInputError(option, f"expected at most 64 numbers, got {len(values)}")
    return np.array(values)


def _design_one(args):
    from mmctl import synthesis

    if args.method is None:
        raise MmctlInputError("--method", "required with --subsystem: poles, lqr or lmi")
    for key, option in _OPTION_NAMES.items():
        if key == "box" or getattr(args, key) is None:
            continue
        if key not in _METHOD_OPTIONS[args.method]:
            raise MmctlInputError(option, f"not used by --method {args.method}")
    box = None if args.box is None else _parse_list(args.box, "--box")
    name = args.subsystem
    if args.method == "poles":
        if (args.poles is None) == (args.zeta_wn is None):
            raise MmctlInputError("--poles", "give exactly one of --poles or --zeta-wn")
        if args.zeta_wn is not None:
            zw = _parse_list(args.zeta_wn, "--zeta-wn")
            if zw.size != 2:
                raise MmctlInputError("--zeta-wn", f"expected ZETA,WN (2 numbers), got {args.zeta_wn!r}")
            poles = synthesis.poles_from_damping(name, zw[0], zw[1])
        else:
            poles = _parse_list(args.poles, "--poles", complex_ok=True)
        return synthesis.place_poles(name, poles, allow_unstable=bool(args.allow_unstable), box=box)
    if args.method == "lqr":
        if args.Q is None or args.R is None:
            raise MmctlInputError("--Q" if args.Q is None else "--R", "required by --method lqr (diagonals, e.g. --Q 1,1 --R 1)")
        return synthesis.lqr_design(name, _parse_list(args.Q, "--Q"), _parse_list(args.R, "--R"), box=box)
    if args.vmax is None:
        raise MmctlInputError("--vmax", "required by --method lmi (e.g. --vmax 10; --box defaults to all ones)")
    alpha_min = None if args.alpha_min is None else float(_parse_list(args.alpha_min, "--alpha-min")[0])
    return synthesis.lmi_design(name, _parse_list(args.vmax, "--vmax"), box, solver=args.solver, alpha_min=alpha_min)


def _load_spec(path: str) -> dict:
    import tomllib

    from mmctl.scenario.validation import check_raw_tree, check_toml_text

    try:
        with open(path, "rb") as fh:
            text = fh.read(MAX_SPEC_BYTES + 1).decode("utf-8")
    except OSError as exc:
        raise MmctlInputError("--spec", f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise MmctlInputError("--spec", f"{path} is not UTF-8 text") from None
    if len(text) > MAX_SPEC_BYTES:
        raise MmctlInputError("--spec", f"{path} is larger than {MAX_SPEC_BYTES} bytes")
    check_toml_text(text, "--spec")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MmctlInputError("--spec", f"{path} is not valid TOML: {exc}") from None
    except (RecursionError, ValueError, OverflowError) as exc:
        raise MmctlInputError("--spec", f"{path}: TOML beyond what mmctl reads ({type(exc).__name__})") from None
    check_raw_tree(data, "")
    return data


def _check(args) -> list:
    from mmctl import synthesis
    from mmctl.control.linear import Gains
    from mmctl.scenario import load_scenario

    scenario = load_scenario(args.check, args.overrides)
    gains = scenario.gains
    if not isinstance(gains, Gains):
        gains = Gains(gains.F_t, gains.F_k, gains.F_zeta, allow_unstable=getattr(gains, "allow_unstable", False))
    kind = getattr(getattr(scenario, "timing", None), "kind", None)
    return synthesis.check_gains(gains, timing_kind=kind)


def _f(x: float, unit: str = "", digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if math.isinf(x):
        return "inf"
    return f"{x:.{digits}g}{unit}"


def _describe(d) -> str:
    import numpy as np

    from mmctl import synthesis

    lines = []
    how = d.method + (f", {d.extra['algorithm']}" if "algorithm" in d.extra else "")
    lines.append(f"{d.subsystem} ({how})")
    lines.append(f"  {synthesis.thesis_layout(d)}")
    lines.append(f"  poles: {', '.join(synthesis.gains_files._fmt_number(p) for p in d.poles)}")
    lines.append(f"  damping: {', '.join(_f(z) for z in d.damping)};  wn: {', '.join(_f(w) for w in d.wn)} rad/s")
    box = ", ".join(f"{b:g}" for b in d.extra["box"])
    lines.append(f"  2 % settling time: {_f(d.settling_time, ' s')};  peak |v|: {_f(d.peak_input)}"
                 f"  (worst vertex of the box [{box}])")
    lines.append(
        f"  margins at the input{' (loop-at-a-time, worst channel)' if d.K.shape[0] > 1 else ''}: "
        f"GM {_f(d.gm)}, PM {_f(d.pm, ' deg')} at {_f(d.wc, ' rad/s')}, delay {_f(d.delay_margin, ' s')}, "
        f"disk {_f(d.disk_margin)} (gain x{_f(d.extra['disk_gain_margin'], digits=3)}, "
        f"phase +-{_f(d.extra['disk_phase_margin'], ' deg', 3)})")
    if d.method == "lqr":
        lines.append(f"  Q = {np.array2string(d.extra['Q'], separator=', ')}, R = {np.array2string(d.extra['R'], separator=', ')}")
    if d.method == "lmi":
        lines.append(f"  LMI: solver {d.extra['solver']}, status {d.extra['status']}, guaranteed decay rate "
                     f"alpha = {_f(d.extra['alpha'])} 1/s (infeasible above {_f(d.extra['alpha_upper'])}), "
                     f"|v| <= {', '.join(f'{v:g}' for v in d.extra['vmax'])}")
        P = np.array2string(d.extra["P"], precision=5, separator=", ", suppress_small=True).replace("\n", "\n      ")
        which = "block-diagonal, one block per pair: each" if d.subsystem == "zeta" else "the"
        lines.append(f"  certificate P ({which} ellipsoid x'Px <= 1 holds the box, V' <= -2 alpha V):\n      {P}")
    if not d.stable:
        lines.append("  WARNING: the closed loop is not asymptotically stable")
    return "\n".join(lines)


#: Warnings of the solvers that become a stated caveat (module of the warning, text it starts with).
_SOLVER_WARNINGS = ("Solution may be inaccurate",)


def _caveats(designs, caught) -> list[str]:
    """The stated caveats of a design run: a solver's warnings, and what the result still guarantees.

    :func:`mmctl.synthesis.lmi_design` re-checks every certificate it accepts in floating
    point (P > 0, the box inside the ellipsoid, the input bound, the decay rate recomputed),
    so an inaccurate solve can cost optimality (a feasible rate rejected), not the guarantee.
    """
    inaccurate = [w for w in caught if any(str(w.message).startswith(t) for t in _SOLVER_WARNINGS)]
    if not inaccurate:
        return []
    lines = [f"caveat: the SDP solver reported 'Solution may be inaccurate' in {len(inaccurate)} solve(s) of the "
             "bisection; every certificate kept was re-checked in floating point, so the guarantees below hold, "
             "but the rate may be below the optimum - compare with another --solver (e.g. SCS)"]
    for d in designs:
        if d.method == "lmi":
            lines.append(f"caveat: {d.subsystem}: checked decay rate alpha = {d.extra['alpha']:.4g} 1/s "
                         f"(slowest pole real part {max(float(p.real) for p in d.poles):.4g} 1/s), peak |v| on the box "
                         f"{d.peak_input:.4g} <= bound {', '.join(f'{v:g}' for v in d.extra['vmax'])}")
    return lines


def _out_dir(path: str) -> Path:
    """``--out`` as a directory; the old ``--out FILE`` form is refused with a message saying so."""
    if not str(path).strip():
        raise MmctlInputError("--out", "a folder name is required, got an empty path")
    out = Path(path)
    if out.is_file() or out.suffix.lower() in (".toml", ".csv"):
        raise MmctlInputError("--out", f"is a directory now (it receives gains.toml and gains.csv), got the file name "
                              f"{path!r}; use --out {str(out.parent) if str(out.parent) != '.' else 'DIR'}")
    return out


def _summary(designs, caveats) -> dict:
    rows = []
    for d in designs:
        rows.append({
            "subsystem": d.subsystem, "method": d.method, "K": d.K, "poles": [complex(p) for p in d.poles],
            "stable": bool(d.stable), "damping": d.damping, "wn_rad_s": d.wn, "settling_time_s": d.settling_time,
            "peak_input": d.peak_input, "gm": d.gm, "pm_deg": d.pm, "wc_rad_s": d.wc, "delay_margin_s": d.delay_margin,
            "disk_margin": d.disk_margin,
        })
    return {"designs": rows, "caveats": caveats}


def run(args) -> int:
    """Run ``mmctl gains`` on parsed arguments; returns the exit code (2 on bad input)."""
    console = Console(args)
    try:
        if getattr(args, "csv", None) is not None:
            raise MmctlInputError("--csv", "was replaced by --out DIR, which writes DIR/gains.toml and DIR/gains.csv")
        modes = [m for m in ("subsystem", "spec", "check") if getattr(args, m) is not None]
        if len(modes) != 1:
            raise MmctlInputError("", "give exactly one of --subsystem, --spec or --check")
        if args.overrides and modes[0] != "check":
            raise MmctlInputError("--set", "only used with --check")
        out = None if args.out is None else _out_dir(args.out)
        from mmctl import synthesis

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if modes[0] == "subsystem":
                designs = [_design_one(args)]
            else:
                for key, option in _OPTION_NAMES.items():
                    if getattr(args, key) is not None:
                        raise MmctlInputError(option, "only used with --subsystem (in a spec file it goes in the subsystem's table)")
                if args.method is not None:
                    raise MmctlInputError("--method", "only used with --subsystem")
                designs = synthesis.design_from_spec(_load_spec(args.spec)) if modes[0] == "spec" else _check(args)
        for w in caught:
            console.detail(f"warning raised: {w.category.__name__}: {w.message}")
        caveats = _caveats(designs, caught)
        text = synthesis.gains_to_toml(designs)
        if modes[0] == "check":
            console.result(f"gains of scenario {args.check}:")
        console.result("\n\n".join(_describe(d) for d in designs))
        for line in caveats:
            console.result(line)
        console.result()
        if not console.json:
            sys.stdout.write(text)
        files = []
        if out is not None:
            from mmctl.columns import write_columns
            from mmctl.outdir import MANIFEST, OutputFolder

            with OutputFolder(out, force=getattr(args, "force", False), command=getattr(args, "command_line", None)) as folder:
                folder.write_text("gains.toml", text)
                folder.write_csv("gains.csv", synthesis.designs_to_numeric_frame(designs), index=False)
                write_columns(folder)
                folder.write_provenance()
            files = [*folder.files, MANIFEST]
            console.wrote(out, files)
        console.emit_json({**_summary(designs, caveats), "gains_toml": text, "out": None if out is None else str(out),
                           "files": files})
        return 0
    except MmctlInputError as exc:
        return report_error("gains", exc)


def main(argv=None) -> int:
    """Standalone ``mmctl gains`` (a parser with only this subcommand), for testing.

    ``argv`` may start with ``"gains"`` or not.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "gains":
        argv = ["gains", *argv]
    from mmctl.cli._common import Parser

    parser = Parser(prog="mmctl")
    register(parser.add_subparsers(dest="command", required=True, parser_class=Parser))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
