"""``snakemj reproduce``: the report's whole pipeline, written to an output folder.

Reproduces sections 4-5 and Table 1 of the report: the grid (graphical method), NSGA-II
on the cubic surrogate, the parametrization study, NSGA-II on the simulation, metrics,
slopes, figures and videos, for both friction cases. Every computed stage is cached
under OUT/cache: a second run with the same options reuses them, and an interrupted run
(or one that could not write its outputs) resumes where it stopped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snakemj.cli import EXIT_INTERRUPTED, EXIT_OK, HelpFormatter
from snakemj.cli.cluster import add_scheduler_option, evaluator_from
from snakemj.cli.options import (
    add_controller_options,
    add_robot_options,
    add_threads_option,
    controller_from,
    finite_number,
    positive_int,
    robot_from,
)
from snakemj.engine.evaluate import BACKENDS
from snakemj.engine.setup import Setup
from snakemj.files import OutputError, check_output_folder
from snakemj.model.mjcf import GROUNDS

DEFAULT_OUT = Path("renders/paper")  # the contact ground's; other grounds: renders/paper-GROUND


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``reproduce`` on the ``snakemj`` sub-command parser."""
    p = subparsers.add_parser(
        "reproduce", formatter_class=HelpFormatter,
        help="run the report's grid, surrogate, study and NSGA-II pipeline",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--quick", action="store_true",
                   help="coarse 5x5x4 grid (omega 2-5 rad/s), small populations, 1-2 seeds "
                        "(about a minute on two cores, videos included)")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output folder; caches go to OUT/cache (default: {DEFAULT_OUT} for the "
                        "contact ground, renders/paper-GROUND for the others)")
    p.add_argument("--ground", choices=GROUNDS, default="contact",
                   help="MuJoCo ground model (coulomb: Coulomb friction; its run skips the "
                        "perfect-tracking comparison and studies, and adds the comparison with "
                        "the viscous law)")
    p.add_argument("--grid", nargs=3, type=finite_number, default=None,
                   metavar=("ALPHA_STEP", "BETA_STEP", "OMEGA_STEP"),
                   help="grid steps in deg, deg, rad/s over the report's bounds (default: the "
                        "report's 3 6 0.5, 9000 gaits)")
    p.add_argument("--seeds", type=positive_int, default=None,
                   help="seeds of NSGA-II on the surrogate (default 5, quick 2); the simulation "
                        "runs use the first min(N, 2) (quick: 1)")
    add_threads_option(p)
    add_scheduler_option(p, what="the grids, NSGA-II on the simulation and the model's "
                                  "reference fronts")
    p.add_argument("--compare-backend", choices=BACKENDS + ("none",), default=None,
                   help="second model on the same grid (default kinematic: eq. 4 with the joints "
                        "prescribed; analytic: eq. 4 under the PD loop, much slower)")
    p.add_argument("--as-from-study", action="store_true",
                   help="size NSGA-II on the simulation by the study's result, not 48 x 80")
    p.add_argument("--as-size", nargs=2, type=positive_int, default=None, metavar=("POP", "GEN"),
                   help="population and generations of NSGA-II on the simulation (default: "
                        "the report's 48 80)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--no-videos", action="store_true",
                   help="skip the GIFs of low/middle/high-speed optimal gaits and sliding vs rolling")
    add_robot_options(p, friction=False)  # the pipeline runs both friction cases
    add_controller_options(p)
    p.set_defaults(func=run)


class _Bars:
    """One tqdm bar per stage label on stderr; a new label closes the previous bar."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.label: str | None = None
        self.bar = None

    def __call__(self, label: str, advance: int, total: int) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        if label != self.label:
            self.close()
            self.label = label
            self.bar = tqdm(total=total, desc=label, file=sys.stderr, leave=True,
                            dynamic_ncols=True, mininterval=1.0)
        self.bar.update(advance)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def config_from(args: argparse.Namespace):
    """The :class:`~snakemj.pipeline.reproduce.ReproduceConfig` of the parsed options.

    With every option at its default this equals ``ReproduceConfig()`` (or
    ``ReproduceConfig.quick_config()``), so the cache keys are those of the defaults.

    Raises:
        ParameterError: for a bad robot or controller option.
    """
    from snakemj.pipeline.reference_study import ReferenceSettings
    from snakemj.pipeline.reproduce import ReproduceConfig
    from snakemj.study.grid import GridSpec

    options: dict = {"ground": args.ground, "as_from_study": bool(args.as_from_study),
                     "robot": robot_from(args), "controller": controller_from(args)}
    if Setup(ground=args.ground).coulomb:  # the run's MuJoCo model on that ground
        options["reference"] = ReferenceSettings.coulomb(quick=args.quick)
        options["compare_backend"] = None
    if args.as_size is not None:
        options["as_pop"], options["as_gen"] = args.as_size
    if args.grid is not None:
        a, b, w = args.grid
        options["grid"] = GridSpec(alpha_step_deg=a, beta_step_deg=b, omega_step=w)
    if args.seeds is not None:
        options["pa_seeds"] = tuple(range(args.seeds))
        options["as_seeds"] = tuple(range(min(args.seeds, 1 if args.quick else 2)))
    if args.compare_backend is not None:
        compare = args.compare_backend
        options["compare_backend"] = None if compare == "none" else compare
    return ReproduceConfig.quick_config(**options) if args.quick else ReproduceConfig(**options)


def output_folder(args: argparse.Namespace) -> Path:
    """``--out``, or by default renders/paper (contact ground) or renders/paper-GROUND."""
    if args.out is not None:
        return args.out
    default = args.ground == Setup().ground  # the default model's ground: the plain folder
    return DEFAULT_OUT if default else Path(f"renders/paper-{args.ground}")


def _videos(result, out: Path) -> None:
    """GIFs of the grid fronts' optimal gaits (low, middle, high speed) and sliding vs rolling."""
    from snakemj.output.gl import RenderBackendError
    from snakemj.output.videos import render_front, side_by_side

    fronts = {friction: case.known for friction, case in result.cases.items()}
    ground = result.config.ground
    try:
        infos = render_front(fronts, out / "videos", ground=ground)
        if {"sliding", "rolling"} <= set(fronts):
            infos.append(side_by_side(fronts, out / "videos" / "sliding_vs_rolling.gif",
                                      ground=ground))
    except RenderBackendError as exc:
        print(f"snakemj: videos skipped: {exc}", file=sys.stderr)
        return
    print(f"rendered {len(infos)} videos into {out / 'videos'}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Run the pipeline with the parsed options and write the outputs; 0 on success.

    Raises:
        ParameterError: on invalid settings or an output folder that cannot be written.
        OutputError: if an output could not be written (the computed stages stay cached).
    """
    from snakemj.output.report import write_report
    from snakemj.pipeline.reproduce import reproduce

    config = config_from(args)
    args.out = output_folder(args)
    check_output_folder(args.out)
    evaluator = evaluator_from(args)
    bars = _Bars(enabled=not args.no_progress)
    try:
        with evaluator:
            result = reproduce(config, args.out, nthread=args.threads, progress=bars,
                               evaluator=evaluator)
    except KeyboardInterrupt:
        bars.close()
        print(f"snakemj: interrupted; run the same command again to resume from {args.out}/cache",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:
        raise _kept(exc, args.out, "the stages computed so far") from None
    finally:
        bars.close()
    try:
        written = write_report(result, args.out)
        if not args.no_videos:
            _videos(result, args.out)
    except OSError as exc:
        raise _kept(exc, args.out, "every computed stage") from None
    total = result.timings["total"].seconds
    print(f"wrote {len(written)} files to {args.out} in {total:.1f} s "
          f"(report: {written['report']}, summary: {written['summary']})")
    return EXIT_OK


def _kept(exc: OSError, out: Path, what: str) -> OutputError:
    """The one-line error of a failed write: what failed, where the results are, how to resume."""
    where = exc.filename or out
    return OutputError(f"cannot write {where} ({exc.strerror or exc}); {what} are kept in "
                       f"{out / 'cache'}: free space and run the same command again to finish "
                       "from the cache")
