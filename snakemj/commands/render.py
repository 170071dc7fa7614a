"""``snakemj render``: draw one gait off-screen as an MP4 or GIF video.

Optionally also a contact sheet of one gait cycle (``--sheet``, PNG) and a
strip of body shapes over time (``--strip``). Exit status 2 for a bad argument,
3 when no OpenGL back-end works (the message says what to install).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

from tqdm import tqdm

from snakemj import render
from snakemj.evaluate import evaluate
from snakemj.commands import finite_number
from snakemj.gl import RenderBackendError
from snakemj.mjcf_model import GROUNDS
from snakemj.params import FRICTION_CASES, Gait, Robot, SearchSpace

EXIT_NO_BACKEND = 3  # exit status when no OpenGL back-end works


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
    p = subparsers.add_parser(
        "render", help="render one gait off-screen to an MP4 or GIF video",
        description="Render one gait off-screen: a following camera, the floor grid, the "
                    "centre-of-mass trail and a caption with the gait, time, mean speed and "
                    "mean power (from snakemj evaluate). Needs EGL or OSMesa.",
    )
    p.add_argument("--alpha", type=finite_number, required=True, help="amplitude, deg (3-90)")
    p.add_argument("--beta", type=finite_number, required=True, help="phase lag, deg (6-180)")
    p.add_argument("--omega", type=finite_number, required=True, help="frequency, rad/s (0.5-5)")
    p.add_argument("--friction", choices=FRICTION_CASES, default="sliding")
    p.add_argument("--ground", choices=GROUNDS, default="contact")
    p.add_argument("--links", type=int, default=6, help="number of links n (>= 2)")
    p.add_argument("--seconds", type=finite_number, default=6.0, help="simulated time, s (default 6)")
    p.add_argument("--fps", type=finite_number, default=30.0, help="frames per second (default 30)")
    p.add_argument("--size", type=_size, default=(640, 360), metavar="WxH",
                   help="frame size, px (default 640x360)")
    p.add_argument("--view", choices=render.VIEWS, default="oblique",
                   help="camera of the video (default oblique)")
    p.add_argument("--sheet", type=pathlib.Path, metavar="PNG",
                   help="also write a contact sheet of 8 frames over one cycle")
    p.add_argument("--strip", type=pathlib.Path, metavar="PNG",
                   help="also write a strip of body shapes over two cycles (no OpenGL)")
    p.add_argument("--out", type=pathlib.Path, required=True, metavar="FILE",
                   help="video to write: .mp4 or .gif")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Render as asked; return the exit status.

    Raises:
        ParameterError: for a gait outside the search space or a bad option
            (the main command line turns it into one line and exit status 2).
    """
    gait = Gait.from_degrees(args.alpha, args.beta, args.omega)
    SearchSpace().check(gait)
    robot = Robot(n_links=args.links, friction=args.friction)
    render.check_video(args.out, size=args.size, fps=args.fps, seconds=args.seconds)
    if args.sheet is not None:
        render.check_sheet_path(args.sheet)
    scores = evaluate(gait, robot, ground=args.ground)
    try:
        frames = render.frame_count(args.seconds, args.fps)
        # disable=None: a bar on a terminal, nothing in logs.
        with tqdm(total=frames, desc="render", unit="frame", file=sys.stderr,
                  disable=None) as bar:
            start = time.perf_counter()
            info = render.render_gait(
                gait, robot, ground=args.ground, seconds=args.seconds, fps=args.fps,
                size=args.size, view=args.view, out=args.out, evaluation=scores,
                progress=bar.update,
            )
            elapsed = time.perf_counter() - start
        print(f"wrote {info.path}: {info.frames} frames {info.size[0]}x{info.size[1]} at "
              f"{info.fps:g} frames/s ({info.gl_backend}, {elapsed:.1f} s); "
              f"speed {info.speed:.4g} m/s, power {info.power:.4g} W")
        if args.sheet is not None:
            sheet = render.contact_sheet(gait, robot, ground=args.ground, out=args.sheet,
                                         evaluation=scores, backend=info.gl_backend)
            print(f"wrote {sheet.path}: {sheet.frames} frames over one cycle, "
                  f"{sheet.size[0]}x{sheet.size[1]}")
    except RenderBackendError as exc:
        print(f"snakemj: error: {exc}", file=sys.stderr)
        return EXIT_NO_BACKEND
    if args.strip is not None:
        strip = render.body_strip(gait, robot, ground=args.ground, out=args.strip,
                                  evaluation=scores)
        print(f"wrote {strip.path}: {strip.frames} body shapes, {strip.size[0]}x{strip.size[1]}")
    return 0
