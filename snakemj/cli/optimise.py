"""``snakemj optimise``: the energy-optimal gait of a robot at target speeds, its front or top speed.

For the robot of the options (gains fitted to it unless ``--kp/--kd`` are given), the
minimum-power gait at each ``--speed``, ``--front N`` gaits from slow to the top speed, or
the fastest gait (``--top-speed``): a coarse perfect-tracking grid, searches on the
perfect-tracking model, then on the chosen backend (:func:`snakemj.optimal_gait`); with
``--family``, of that gait family, its searches started from the serpenoid's optima. Prints
a table (gait, power, speed, status, cost of transport, the best grid gait's power at that
speed); ``--out`` writes it as CSV (``.csv``) or JSON (``.json``), ``--video`` renders the
first result. Exit status 1 when a result is unstable or misses its target speed.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from snakemj.cli import EXIT_FAILED_GAITS, EXIT_OK, HelpFormatter
from snakemj.cli.cluster import add_scheduler_option, evaluator_from
from snakemj.cli.options import (
    add_controller_options,
    add_ground_option,
    add_robot_options,
    add_threads_option,
    controller_from,
    finite_number,
    positive_int,
    robot_from,
)
from snakemj.files import OutputError, atomic_write_text, check_output_path, dumps

# (record key, column title, width, format) of the printed table: the gait's columns, then
# the scores.
GAIT_TABLE = (("alpha_deg", "alpha deg", 9, "{:.3f}"), ("beta_deg", "beta deg", 9, "{:.3f}"),
              ("omega_rad_s", "omega rad/s", 11, "{:.4f}"))
SCORE_TABLE = (("power_W", "power W", 11, "{:.5g}"), ("speed_m_s", "speed m/s", 10, "{:.5g}"),
               ("status", "status", 10, "{}"), ("cost_of_transport", "CoT", 9, "{:.4g}"),
               ("grid_power_W", "grid W", 10, "{:.5g}"))
TABLE = GAIT_TABLE + SCORE_TABLE


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``optimise`` sub-command."""
    from snakemj.engine.evaluate import BACKENDS

    p = subparsers.add_parser(
        "optimise", formatter_class=HelpFormatter,
        help="the minimum-power gait of a robot at target speeds, its front or top speed",
        description=__doc__.split("\n\n", 1)[1],
    )
    want = p.add_argument_group("what to find (at least one)")
    want.add_argument("--speed", type=finite_number, nargs="+", metavar="M_S",
                      help="target speeds, m/s (> 0, below the robot's top speed)")
    want.add_argument("--front", type=positive_int, metavar="N", default=0,
                      help="N optimal gaits from slow to the top speed")
    want.add_argument("--top-speed", action="store_true", help="the fastest gait")
    p.add_argument("--backend", choices=BACKENDS, default="mujoco",
                   help="model the result is refined and scored on")
    from snakemj.physics.families import FAMILIES

    p.add_argument("--family", choices=FAMILIES, default="serpenoid",
                   help="gait family to optimise (docs/families.md); its joints stay within "
                        "the serpenoid box's largest angle and rate")
    add_ground_option(p)
    p.add_argument("--out", type=pathlib.Path, metavar="FILE",
                   help="write the results: .csv or .json")
    p.add_argument("--video", type=pathlib.Path, metavar="FILE",
                   help="render the first result to this .mp4 or .gif (MuJoCo)")
    add_threads_option(p)
    add_scheduler_option(p, what="the chosen model's gaits")
    add_robot_options(p)
    add_controller_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Optimise as asked, print and write the table; return the exit status.

    Raises:
        ParameterError: for nothing asked for, a bad option or target, or an output path
            that cannot be written (checked before any work).
        OutputError: if a file could not be written after the work was done.
    """
    from snakemj.engine.setup import Setup
    from snakemj.params import ParameterError
    from snakemj.study.optimal import optimal_gait

    if not (args.speed or args.front or args.top_speed):
        raise ParameterError("ask for --speed M_S [M_S ...], --front N or --top-speed")
    if args.out is not None:
        if args.out.suffix not in (".csv", ".json"):
            raise ParameterError(f"--out must end in .csv or .json, got {args.out.name!r}")
        check_output_path(args.out)
    if args.video is not None:
        from snakemj.output import render

        if args.family != "serpenoid":
            raise ParameterError("--video draws serpenoid gaits only; leave it out with "
                                 f"--family {args.family}")

        render.check_video(args.video)
        check_output_path(args.video)
    setup = Setup(robot=robot_from(args), controller=controller_from(args),
                  backend=args.backend, ground=args.ground)
    with evaluator_from(args) as evaluator:
        result = optimal_gait(args.speed, setup=setup, front=args.front,
                              top_speed=args.top_speed, family=args.family,
                              nthread=args.threads, evaluator=evaluator)
    records = result.records()
    print(format_table(records, setup, result.gait_columns))
    if args.out is not None:
        _write(records, args.out, result.columns)
        print(f"wrote {args.out}: {len(records)} gaits")
    if args.video is not None:
        status = _video(result, setup, args.video)
        if status != EXIT_OK:
            return status
    failed = any(r["status"] in ("unstable", "off_target") for r in records)
    return EXIT_FAILED_GAITS if failed else EXIT_OK


def format_table(records: list[dict], setup,
                 gait_columns: tuple[str, ...] = tuple(k for k, *_ in GAIT_TABLE)) -> str:
    """The results as a fixed-width table, one line per target, under a line on the model.

    ``gait_columns``: the gait's keys in ``records`` (a family's parameters, in their units).
    """
    serpenoid = {k: (k, title, width, fmt) for k, title, width, fmt in GAIT_TABLE}
    table = tuple(serpenoid.get(k, (k, k, max(9, len(k)), "{:.4g}")) for k in gait_columns)
    table += SCORE_TABLE
    c, r = setup.controller, setup.robot
    head = (f"{setup.backend} backend, {setup.ground} ground, n = {r.n_links}, {r.friction}; "
            f"gains kp {c.kp:.4g}, kd {c.kd:.4g}"
            if not setup.backend_class.tracks_perfectly else
            f"{setup.backend} backend, {setup.ground} ground, n = {r.n_links}, {r.friction}")
    if records and records[0].get("family"):
        head += f"; family {records[0]['family']}"
    lines = [head, "  ".join([f"{'target m/s':>10}"]
                             + [f"{title:>{width}}" for _, title, width, _ in table])]
    for rec in records:
        target = "top" if rec["target_m_s"] is None else f"{rec['target_m_s']:.5g}"
        cells = [f"{target:>10}"]
        for key, _, width, fmt in table:
            text = "-" if rec[key] is None else fmt.format(rec[key])
            cells.append(f"{text:>{width}}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


def _write(records: list[dict], out: pathlib.Path, columns: tuple[str, ...]) -> None:
    from snakemj.output.tables import format_rows

    text = dumps(records, indent=1) + "\n" if out.suffix == ".json" else format_rows(records,
                                                                                     columns)
    try:
        atomic_write_text(out, text)
    except OSError as exc:
        raise OutputError(f"cannot write {out} ({exc.strerror or exc}): free space or choose "
                          "another --out and run again") from None


def _video(result, setup, path: pathlib.Path) -> int:
    """Render the first result on MuJoCo; 1 (no file) if its simulation diverged."""
    import dataclasses

    from snakemj.cli.render import diverged_message
    from snakemj.engine.evaluate import evaluate
    from snakemj.output import render
    from snakemj.params import Gait

    drawn = (setup if setup.backend_class.simulates_scene
             else dataclasses.replace(setup, backend="mujoco"))
    gait = Gait(*(float(x) for x in result.gaits[0]))
    scores = result.evaluation.take([0]) if drawn is setup else evaluate(gait, setup=drawn)
    if scores.status[0] == "unstable":
        print(f"snakemj: error: {diverged_message(drawn, scores.gaits[0])}", file=sys.stderr)
        return EXIT_FAILED_GAITS
    try:
        info = render.render_gait(gait, setup=drawn, out=path, evaluation=scores)
    except OSError as exc:
        raise OutputError(f"cannot write {path} ({exc.strerror or exc})") from None
    print(f"wrote {info.path}: {info.frames} frames ({info.gl_backend}); speed "
          f"{info.speed:.4g} m/s, power {info.power:.4g} W")
    return EXIT_OK
