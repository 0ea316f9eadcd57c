"""``mmctl continue``: continuation of the periodic orbit in one parameter, where it is lost.

::

    mmctl continue SCENARIO --param robot.l1,robot.l2 --from 0.5 --to 1.0 --out DIR [--set KEY=VALUE]

The fields of ``--param`` are tied to one value (``robot.l1,robot.l2``: both arm lengths; the
controller's model follows the robot unless the scenario has a ``[controller_robot]`` table).
The orbit is found at ``--from`` (``mmctl orbit``'s analysis), followed by pseudo-arclength
continuation towards ``--to`` with the Floquet exponents, their attribution and accuracy
gates at every point, and each place where the orbit stops being orbitally asymptotically
stable or stops existing (fold of cycles, period doubling, torus, leaving the domain) is
localised by bracketing.  Writes ``continuation.csv`` (one row per point), ``boundaries.csv``
(type, value, bracket, the exponents on both sides, the no-orbit verdict beyond),
``stability.svg`` / ``stability.png`` (exponents against the parameter, the boundaries
marked) and ``report.txt``.  Exit code 0 whatever was found; 2 on bad input (including no
orbit at ``--from``).

Any numeric scenario field can be the parameter, among them the actuator's:
``actuators.gain`` (the plant receives :math:`\\operatorname{sat}(k \\odot u)`, all four inputs),
``actuators.gain[i]`` (input ``i`` only, 0-based: ``[3]`` is u4; the others keep the scenario's
gains) and ``actuators.delay`` [s] (a pure delay on the physical input, as its Padé approximant of
order ``actuators.delay_order``, default 8; every point carries the Padé states; their Floquet analyses take
the doubling step rule: Magnus steps doubled from 512 until the doubling spread holds).  A Floquet
analysis that refuses the loop as too stiff for its variational equation (the Padé states of a
small delay) ends with one line naming the field (exit 2).
"""

from __future__ import annotations

from mmctl.cli._common import Console, add_out_options, add_subcommand, output_folder, parse_float
from mmctl.errors import MmctlInputError

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``continue`` subcommand."""
    p = add_subcommand(
        subparsers,
        "continue",
        help="continue the periodic orbit in a parameter; find where it is lost",
        description=(
            "Follow the closed loop's periodic orbit from --from to --to in the tied scenario fields of --param "
            "(pseudo-arclength continuation of the shooting problem), with the Floquet exponents, attribution and "
            "accuracy gates at every point; localise where the orbit stops being stable or stops existing "
            "(fold of cycles, period doubling, torus, leaving the domain) by bracketing. "
            "Actuator parameters: actuators.gain (input gain k on all four inputs: the plant receives sat(k*u)), "
            "actuators.gain[i] (input i only; 0-based as in Python: actuators.gain[3] is u4, the other inputs keep "
            "the scenario's gains), actuators.delay (input delay [s], as its Pade approximant of order "
            "actuators.delay_order, default 8)."
        ),
        examples=("mmctl continue orbit-circle-l0.5 --param robot.l1,robot.l2 --from 0.5 --to 1.0 --out runs/cont",
                  "mmctl continue orbit-ellipse-l0.5 --param robot.l1,robot.l2 --from 0.5 --to 0.8 --step 0.02 --out runs/ell",
                  "mmctl continue orbit-circle-l0.5 --param actuators.gain --from 1 --to 0.1 --out runs/gain",
                  "mmctl continue orbit-circle-l0.5 --param 'actuators.gain[3]' --from 1 --to 0.05 --out runs/gain-u4"),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--param", required=True, help="comma-separated numeric fields tied to the parameter, e.g. robot.l1,robot.l2; actuators.gain "
                   "(all inputs), actuators.gain[i] (input i, 0-based: [3] is u4), actuators.delay [s] (Pade)")
    p.add_argument("--from", dest="p_from", required=True, help="start value (an orbit must exist there)")
    p.add_argument("--to", dest="p_to", required=True, help="end value")
    add_out_options(p)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field first, e.g. path.radius=2.0")
    p.add_argument("--section", default="0", help="lambda* of the Poincare section (default 0)")
    p.add_argument("--step", default="0.05", help="first continuation step (default 0.05)")
    p.add_argument("--step-max", default="0.2", help="largest step (default 0.2)")
    p.add_argument("--method", default="arclength", choices=("arclength", "natural"), help="predictor-corrector (default arclength)")
    p.add_argument("--max-points", default="200", help="most points on the branch (default 200)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``mmctl continue``."""
    from mmctl.analysis.continuation import ContinuationOptions, continue_orbit, loop_family_orbits
    from dataclasses import replace

    from mmctl.analysis.floquet import StiffVariationalEquation
    from mmctl.analysis.orbits import OrbitOptions
    from mmctl.columns import write_columns
    from mmctl.families import ScenarioFamily, parse_fields
    from mmctl.report.figures import stability_chart
    from mmctl.report.runfiles import write_figure

    console = Console(args)
    fields = parse_fields(args.param)
    p_from, p_to = parse_float(args.p_from, "--from"), parse_float(args.p_to, "--to")
    if p_from == p_to:
        raise MmctlInputError("--to", f"must differ from --from ({p_from:g})")
    max_points = parse_float(args.max_points, "--max-points")
    if max_points != int(max_points) or not 2 <= max_points <= 10_000:
        raise MmctlInputError("--max-points", f"must be an integer in [2, 10000], got {args.max_points!r}")
    step, step_max = parse_float(args.step, "--step"), parse_float(args.step_max, "--step-max")
    if not (step > 0 and step_max >= step):
        raise MmctlInputError("--step", f"need 0 < --step <= --step-max, got {step:g}, {step_max:g}")
    options = ContinuationOptions(method=args.method, step=step, step_max=step_max, step_min=min(1e-5, step),
                                  max_points=int(max_points))
    family = ScenarioFamily(args.scenario, fields, tuple(args.set or ()))
    family.scenario(p_to)  # the end value must be a valid scenario too (one line naming the field if not)
    start_scenario = family.scenario(p_from)
    section = parse_float(args.section, "--section")
    orbit_options = OrbitOptions(section=section)
    if family.ties_delay or family.has_delay:
        # The Padé states make the norm-based Magnus step rule ask for 1e7 steps (entries ~1/d): Floquet's auto
        # route then takes its doubling step rule (Magnus at 512, 1024, ... steps until the doubling spread holds).
        # A FIXED 512-step product fails the gates at Padé order 8 (measured on orbit-circle-l0.5 at d = 0.05 s:
        # |mu_triv - 1| 7.5e-5, spread 2.5e-5; the rule holds at 1024 -> 2048 steps: 6.8e-9, 1.9e-7).  The
        # Newton chord of the corrector only needs an approximate monodromy: the delay margins' 512 steps.
        from mmctl.analysis.margins import DelayOptions

        options = replace(options, magnus_steps=DelayOptions().magnus_steps)
        console.status("floquet    a loop with a Padé delay: Magnus steps by the doubling rule (512, 1024, ... until "
                       "the doubling spread holds)")
    with output_folder(args) as folder, _stiff_names(family, StiffVariationalEquation):
        try:
            problem_of, start, beyond = loop_family_orbits(
                family.loop, p_from, family.initial_state(p_from), sim_options=family.sim_options(p_from),
                orbit_options=orbit_options, parameter_name=family.name)
        except MmctlInputError as exc:
            if exc.field == "continuation.start":
                raise MmctlInputError("--from", exc.message) from None
            raise

        def progress(pt):
            console.status(f"point      {family.name} = {pt.parameter:.9g}: T = {pt.period:.9g} s, {pt.stability}, largest "
                           f"transverse exponent {pt.max_transverse_real:+.6e} 1/s, gates {'hold' if pt.gates.hold else 'FAILED'}")

        result = continue_orbit(problem_of, start.x0, start.period, p_from, p_to, parameter_name=family.name,
                                options=options, beyond_evidence=beyond, progress=progress)
        fmt = "%.12g"
        frame = result.frame()
        bframe = result.boundaries_frame()
        folder.write_csv("continuation.csv", frame, index=False, float_format=fmt)
        folder.write_csv("boundaries.csv", bframe, index=False, float_format=fmt)
        write_figure(stability_chart(frame, bframe, parameter_name=family.name), folder, "stability")
        lines = result.report_lines()
        folder.write_text("report.txt", "\n".join(lines) + "\n")
        folder.write_scenario(start_scenario)
        write_columns(folder)
        folder.write_provenance(scenario=start_scenario, extra={"parameter": family.name, "from": p_from, "to": p_to})
    console.result("\n".join(lines))
    files = console.wrote_folder(folder)
    console.emit_json({"scenario": start_scenario.name, "parameter": family.name, "from": p_from, "to": p_to,
                       "points": len(frame), "boundaries": bframe.to_dict("records"), "out": str(folder.root), "files": files})
    return 0


class _stiff_names:
    """Context: a :class:`~mmctl.analysis.floquet.StiffVariationalEquation` of a family with an input delay
    (tied, or in the scenario) is re-raised naming ``actuators.delay`` (one line, exit 2)."""

    def __init__(self, family, stiff):
        self.family, self.stiff = family, stiff

    def __enter__(self):
        return self

    def __exit__(self, typ, exc, tb):
        if exc is None or not isinstance(exc, self.stiff):
            return False
        from mmctl.families import DELAY_FIELD

        if self.family.ties_delay or self.family.has_delay:
            raise MmctlInputError(DELAY_FIELD, "no continuation: the Floquet analysis refuses the loop with the delay's "
                                               f"Padé states as too stiff ({exc.message})") from None
        return False


