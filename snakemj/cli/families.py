"""``snakemj families``: how much power the serpenoid leaves, family by family.

For each gait family (serpenoid, taper, harmonic, harmonic2, fourier1-3), friction case and
ground (the viscous law and the coulomb ground, perfect tracking), the family's
reference front is found by one method (NSGA-II's archive, refinement, densification until
a dense check finds nothing 0.2 % below it) and checked by CMA-ES; the power saved at
matched speed is tabled, and the best gaits are re-simulated on MuJoCo. Every stage is
cached under OUT/cache: a second run reuses them, and an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snakemj.cli import EXIT_INTERRUPTED, EXIT_OK, HelpFormatter, require_extra
from snakemj.cli.cluster import add_scheduler_option, evaluator_from
from snakemj.cli.options import add_robot_options, add_threads_option, robot_from
from snakemj.files import OutputError, check_output_folder

DEFAULT_OUT = Path("renders/families")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``families`` on the ``snakemj`` sub-command parser."""
    from snakemj.physics.families import FAMILIES
    from snakemj.pipeline.families import GROUNDS

    p = subparsers.add_parser(
        "families", formatter_class=HelpFormatter,
        help="each gait family's optimal front beside the serpenoid's, and the power saved",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--quick", action="store_true",
                   help="4 links, sliding, viscous law, serpenoid/taper/harmonic, small "
                        "searches (about a minute)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                   help="output folder; caches go to OUT/cache")
    p.add_argument("--families", nargs="+", choices=FAMILIES, default=None, metavar="NAME",
                   help=f"families to study, the serpenoid first ({', '.join(FAMILIES)})")
    p.add_argument("--grounds", nargs="+", choices=GROUNDS, default=None, metavar="GROUND",
                   help="grounds of the perfect-tracking model (viscous, coulomb)")
    p.add_argument("--coulomb-families", nargs="+", choices=FAMILIES, default=None, metavar="NAME",
                   help="the families also studied on the coulomb ground, without even "
                        "harmonics (default serpenoid taper harmonic; fourier1 costs about "
                        "15 core-minutes per case there)")
    p.add_argument("--no-validate", action="store_true",
                   help="skip re-simulating the best gaits on MuJoCo")
    p.add_argument("--no-video", action="store_true",
                   help="skip the GIF of the best family's gait beside the serpenoid's")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_threads_option(p)
    add_scheduler_option(p, what="every family's gaits")
    add_robot_options(p, friction=False)
    p.set_defaults(func=run)


def config_from(args: argparse.Namespace):
    """The :class:`~snakemj.pipeline.families.FamiliesConfig` of the parsed options.

    Raises:
        ParameterError: for a bad robot option or a family list not led by the serpenoid.
    """
    from snakemj.pipeline.families import FamiliesConfig

    options: dict = {"validate": not args.no_validate}
    if args.families is not None:
        options["families"] = tuple(args.families)
    if args.grounds is not None:
        options["grounds"] = tuple(args.grounds)
    if args.coulomb_families is not None:
        options["coulomb_families"] = tuple(args.coulomb_families)
    robot = robot_from(args)
    if args.quick:
        # The quick study's robot is its own small one unless a robot option is given.
        if robot != type(robot)():
            options["robot"] = robot
        return FamiliesConfig.quick_config(**options)
    return FamiliesConfig(robot=robot, **options)


def run(args: argparse.Namespace) -> int:
    """Run the families study and write its outputs; 0 on success.

    Raises:
        ParameterError: on invalid settings or an output folder that cannot be written.
        OutputError: if an output could not be written (the computed stages stay cached).
    """
    from snakemj.cli.reproduce import _Bars
    from snakemj.output.report_families import write_families
    from snakemj.pipeline.families import run_families

    require_extra("cma", "cma", "snakemj families (its CMA-ES check)")
    config = config_from(args)
    check_output_folder(args.out)
    bars = _Bars(enabled=not args.no_progress)
    evaluator = evaluator_from(args)
    try:
        with evaluator:
            result = run_families(config, args.out, progress=bars, nthread=args.threads,
                                  evaluator=None if not evaluator.side_by_side else evaluator)
    except KeyboardInterrupt:
        bars.close()
        print(f"snakemj: interrupted; run the same command again to resume from "
              f"{args.out}/cache", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        bars.close()
    try:
        written = write_families(result, args.out)
        if not args.no_video and config.validate:
            _video(result, args.out, written)
    except OSError as exc:
        raise OutputError(f"cannot write the families study into {args.out} "
                          f"({exc.strerror or exc}); every computed stage is cached in "
                          f"{args.out}/cache: free space and run again") from None
    total = result.timings["total"]
    print(f"wrote {len(written)} files to {args.out} in {total.seconds:.1f} s "
          f"(report: {written['report']})")
    return EXIT_OK


def _video(result, out: Path, written: dict) -> None:
    from snakemj.output.gl import RenderBackendError
    from snakemj.output.report_families import best_vs_serpenoid

    try:
        written["video"] = best_vs_serpenoid(result, out / "best_vs_serpenoid.gif")
    except RenderBackendError as exc:
        print(f"snakemj: video skipped: {exc}", file=sys.stderr)

