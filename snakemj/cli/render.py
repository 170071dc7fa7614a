"""``snakemj render``: draw one gait off-screen as an MP4 or GIF video.

A following camera, the floor grid, the centre-of-mass trail and a caption with the
gait, time, mean speed and mean power (from ``snakemj evaluate``). Optionally also a
contact sheet of one gait cycle (``--sheet``, PNG) and a strip of body shapes over time
(``--strip``, PNG, no OpenGL). Needs EGL or OSMesa (Linux) or CGL (macOS); ``MUJOCO_GL``
picks one. Every output path is checked before the simulation starts, and a gait whose
simulation diverges is refused (exit status 1) before any file is written.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

from snakemj.cli import EXIT_FAILED_GAITS, EXIT_OK, HelpFormatter
from snakemj.cli.options import (
    add_controller_options,
    add_gait_options,
    add_ground_option,
    add_robot_options,
    controller_from,
    finite_number,
    gait_from,
    robot_from,
)
from snakemj.files import OutputError, check_output_path


def _size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    try:
        if not sep:
            raise ValueError
        return int(width), int(height)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT in px, got {text!r}") from None


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``render`` sub-command."""
    from snakemj.output.render import VIEWS

    p = subparsers.add_parser(
        "render", formatter_class=HelpFormatter,
        help="render one gait off-screen to an MP4 or GIF video",
        description=__doc__.split("\n\n", 1)[1],
    )
    add_gait_options(p, required=True)
    add_ground_option(p)
    p.add_argument("--seconds", type=finite_number, default=6.0, help="simulated time, s")
    p.add_argument("--fps", type=finite_number, default=30.0, help="frames per second")
    p.add_argument("--size", type=_size, default=(640, 360), metavar="WxH",
                   help="frame size, px (default 640x360)")
    p.add_argument("--view", choices=VIEWS, default="oblique", help="camera of the video")
    p.add_argument("--sheet", type=pathlib.Path, metavar="PNG",
                   help="also write a contact sheet of 8 frames over one cycle")
    p.add_argument("--strip", type=pathlib.Path, metavar="PNG",
                   help="also write a strip of body shapes over two cycles (no OpenGL)")
    p.add_argument("--out", type=pathlib.Path, required=True, metavar="FILE",
                   help="video to write: .mp4 or .gif")
    add_robot_options(p)
    add_controller_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Render as asked; return the exit status (1, and no file, for a gait that diverges).

    Raises:
        ParameterError: for a gait outside the search space, a bad option or an output
            path that cannot be written (exit status 2).
        RenderBackendError: when no OpenGL back-end works (exit status 3).
        OutputError: when a file could not be written after the work was done.
    """
    from snakemj.engine.evaluate import evaluate
    from snakemj.engine.setup import Setup
    from snakemj.output import render, stills

    gait, robot = gait_from(args), robot_from(args)
    setup = Setup(robot=robot, controller=controller_from(args), ground=args.ground)
    render.check_video(args.out, size=args.size, fps=args.fps, seconds=args.seconds)
    check_output_path(args.out)
    for extra in (args.sheet, args.strip):
        if extra is not None:
            render.check_sheet_path(extra)
            check_output_path(extra)
    scores = evaluate(gait, setup=setup)
    if scores.status[0] == "unstable":
        print(f"snakemj: error: {diverged_message(setup, scores.gaits[0])}", file=sys.stderr)
        return EXIT_FAILED_GAITS
    try:
        info = _video(args, gait, setup, scores)
        if args.sheet is not None:
            # The stills fit the robot's gains themselves (they take no controller).
            sheet = stills.contact_sheet(gait, robot, ground=args.ground, out=args.sheet,
                                         evaluation=scores, backend=info.gl_backend)
            print(f"wrote {sheet.path}: {sheet.frames} frames over one cycle, "
                  f"{sheet.size[0]}x{sheet.size[1]}")
        if args.strip is not None:
            strip = stills.body_strip(gait, robot, ground=args.ground, out=args.strip,
                                      evaluation=scores)
            print(f"wrote {strip.path}: {strip.frames} body shapes, "
                  f"{strip.size[0]}x{strip.size[1]}")
    except OSError as exc:
        where = exc.filename or args.out
        raise OutputError(f"cannot write {where} ({exc.strerror or exc}); nothing is cached: "
                          "free space or choose another --out and run again") from None
    return EXIT_OK


def diverged_message(setup, gait) -> str:
    """One line for a gait whose simulation diverged: the likely cause and what to try.

    The joint servo's natural frequency sqrt(kp / J) times the step is what makes RK4
    diverge: the default gains keep it at 548 rad/s (:meth:`Controller.fitted`), which is
    stable up to a step of about 2.7 ms.
    """
    import dataclasses

    from snakemj.params import Controller

    robot, c, dt = setup.robot, setup.controller, setup.sim.max_timestep
    fitted = dataclasses.replace(setup, controller=Controller()).controller
    omega_n = (c.kp / robot.inertia) ** 0.5
    if (c.kp, c.kd) != (fitted.kp, fitted.kd):
        fix = (f"try the gains fitted to this robot: --kp {fitted.kp:.3g} --kd {fitted.kd:.3g} "
               "(or leave --kp/--kd out)")
    else:
        fix = f"try --kp {c.kp / 4:.3g} --kd {c.kd / 2:.3g}"
    return (f"the simulation of alpha {math.degrees(gait[0]):.4g} deg, beta "
            f"{math.degrees(gait[1]):.4g} deg, omega {gait[2]:.4g} rad/s diverged: the "
            f"gains kp {c.kp:.3g}, kd {c.kd:.3g} are likely too stiff for this robot's link "
            f"inertia J = {robot.inertia:.3g} kg m^2 at the {dt * 1e3:.3g} ms step (servo "
            f"frequency {omega_n:.3g} rad/s); {fix}; no video was written")


def _video(args: argparse.Namespace, gait, setup, scores):
    """Render the video with a progress bar; return its ``RenderInfo``."""
    from tqdm import tqdm

    from snakemj.output import render

    frames = render.frame_count(args.seconds, args.fps)
    # disable=None: a bar on a terminal, nothing in logs.
    with tqdm(total=frames, desc="render", unit="frame", file=sys.stderr, disable=None) as bar:
        start = time.perf_counter()
        info = render.render_gait(
            gait, setup=setup, seconds=args.seconds, fps=args.fps,
            size=args.size, view=args.view, out=args.out, evaluation=scores,
            progress=bar.update,
        )
        elapsed = time.perf_counter() - start
    print(f"wrote {info.path}: {info.frames} frames {info.size[0]}x{info.size[1]} at "
          f"{info.fps:g} frames/s ({info.gl_backend}, {elapsed:.1f} s); "
          f"speed {info.speed:.4g} m/s, power {info.power:.4g} W")
    return info
