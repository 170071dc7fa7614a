"""``snakemj reproduce``: the report's whole pipeline, written to an output folder.

Parses the options, runs :func:`snakemj.reproduce.reproduce` with tqdm progress bars on
stderr, and hands the data to :func:`snakemj.report_writer.write_report`. A second run
with the same options reuses every cached stage; an interrupted one resumes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snakemj.evaluate import BACKENDS
from snakemj.mjcf_model import GROUNDS

DEFAULT_OUT = Path("renders/paper")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``reproduce`` on the ``snakemj`` sub-command parser."""
    p = subparsers.add_parser(
        "reproduce", help="run the report's grid, surrogate, study and NSGA-II pipeline",
        description="Reproduce sections 4-5 and Table 1 of the report: grid (graphical "
                    "method), NSGA-II on the cubic surrogate, parametrization study, NSGA-II "
                    "on the simulation, metrics, slopes and figures. Cached and resumable.")
    p.add_argument("--quick", action="store_true",
                   help="coarse 5x5x4 grid (omega 2-5 rad/s), small populations, 1-2 seeds "
                        "(about 2 minutes)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                   help=f"output folder; caches go to OUT/cache (default {DEFAULT_OUT})")
    p.add_argument("--ground", choices=GROUNDS, default="contact", help="MuJoCo ground model")
    p.add_argument("--seeds", type=_positive_int, default=None,
                   help="seeds of NSGA-II on the surrogate (default 5, quick 2); the simulation "
                        "runs use the first min(N, 2) (quick: 1)")
    p.add_argument("--threads", type=_positive_int, default=None,
                   help="threads (default: all cores; 1 keeps all the work on one core)")
    p.add_argument("--compare-backend", choices=BACKENDS + ("none",), default=None,
                   help="second model on the same grid (default kinematic: eq. 4 with the joints "
                        "prescribed; analytic: eq. 4 under the PD loop, much slower)")
    p.add_argument("--as-from-study", action="store_true",
                   help="size NSGA-II on the simulation by the study's result, not 48 x 80")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--no-videos", action="store_true",
                   help="skip the GIFs of low/middle/high-speed optimal gaits and sliding vs rolling")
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


def _videos(result, out: Path) -> None:
    """GIFs of the grid fronts' optimal gaits (low, middle, high speed) and sliding vs rolling."""
    from snakemj.front_videos import render_front, side_by_side
    from snakemj.gl import RenderBackendError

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
        ParameterError: on invalid settings (the CLI turns it into one line on stderr).
    """
    from snakemj.reproduce import ReproduceConfig, reproduce
    from snakemj.report_writer import write_report

    options: dict = {"ground": args.ground, "as_from_study": bool(args.as_from_study)}
    if args.seeds is not None:
        options["pa_seeds"] = tuple(range(args.seeds))
        options["as_seeds"] = tuple(range(min(args.seeds, 1 if args.quick else 2)))
    if args.compare_backend is not None:
        compare = args.compare_backend
        options["compare_backend"] = None if compare == "none" else compare
    config = ReproduceConfig.quick_config(**options) if args.quick else ReproduceConfig(**options)
    bars = _Bars(enabled=not args.no_progress)
    try:
        result = reproduce(config, args.out, nthread=args.threads, progress=bars)
    except KeyboardInterrupt:
        bars.close()
        print(f"snakemj: interrupted; run the same command again to resume from {args.out}/cache",
              file=sys.stderr)
        return 130
    finally:
        bars.close()
    written = write_report(result, args.out)
    if not args.no_videos:
        _videos(result, args.out)
    total = result.timings["total"].seconds
    print(f"wrote {len(written)} files to {args.out} in {total:.1f} s "
          f"(report: {written['report']}, summary: {written['summary']})")
    return 0

