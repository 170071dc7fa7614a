"""``snakemj view``: MuJoCo's interactive viewer driving a gait live, in real time.

The snake starts where ``snakemj evaluate`` and ``snakemj render`` start the gait, on its
periodic orbit, and the camera follows it from render's oblique view (drag the mouse to
take the camera over; Home gives it back to the snake). The overlay shows the gait, the
last cycle's mean input power and forward speed and the cost of transport, and says when
the gait is steady. Up/Down change alpha, Right/Left beta, PgUp/PgDn omega; with --front,
F10/F9 step through the file's gaits, showing the power and speed it lists beside the live
ones. A new gait is reached without a restart. Needs a display; without one the error
points to ``snakemj render``, which draws the same scene off-screen into a video.
"""

from __future__ import annotations

import argparse
import os
import sys

from snakemj.cli import EXIT_OK, HelpFormatter
from snakemj.cli.options import (
    add_controller_options,
    add_gait_options,
    add_robot_options,
    controller_from,
    finite_number,
    gait_from,
    robot_from,
)
from snakemj.model.mjcf import GROUNDS
from snakemj.output.gl import RenderBackendError
from snakemj.params import Gait, ParameterError

NO_DISPLAY_HINT = ("use `snakemj render --alpha ... --beta ... --omega ... --out gait.mp4` "
                   "for a video instead")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``view`` sub-command."""
    p = subparsers.add_parser(
        "view", formatter_class=HelpFormatter,
        help="watch a gait live in MuJoCo's interactive viewer (needs a display)",
        description=__doc__.split("\n\n", 1)[1],
    )
    add_gait_options(p, required=False)
    p.add_argument("--front", metavar="FILE", default=None,
                   help="a front (or any gait) CSV whose gaits F10/F9 step through; without "
                        "--alpha/--beta/--omega the view starts on its first gait")
    p.add_argument("--ground", choices=GROUNDS, default="contact", help="MuJoCo ground model")
    p.add_argument("--seconds", type=finite_number, default=None,
                   help="stop after this simulated time, s (default: until the window closes)")
    add_robot_options(p)
    add_controller_options(p)
    p.set_defaults(func=run)


def check_display(*, environ: dict[str, str] | None = None, platform: str | None = None) -> None:
    """Raise unless a window can be opened (a display on Linux; macOS and Windows have one).

    Raises:
        RenderBackendError: with no DISPLAY or WAYLAND_DISPLAY on Linux (one line, pointing
            to ``snakemj render``).
    """
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform.startswith("linux") and not (environ.get("DISPLAY")
                                             or environ.get("WAYLAND_DISPLAY")):
        raise RenderBackendError(f"snakemj view needs a display (DISPLAY is not set); "
                                 f"{NO_DISPLAY_HINT}")


def _first_gait(args: argparse.Namespace, front: tuple) -> Gait:
    given = [v is not None for v in (args.alpha, args.beta, args.omega)]
    if all(given):
        return gait_from(args)
    if any(given):
        raise ParameterError("give all three of --alpha, --beta and --omega, or none with "
                             "--front")
    if not front:
        raise ParameterError("give the gait (--alpha, --beta, --omega) or a --front FILE")
    alpha, beta, omega = (float(x) for x in front[0].gait)
    return Gait(alpha=alpha, beta=beta, omega=omega)


def run(args: argparse.Namespace) -> int:
    """Open the viewer and drive the gait until the window closes; return the exit status.

    Raises:
        ParameterError: for a bad gait, option or front file.
        RenderBackendError: without a display, or when the viewer cannot start.
    """
    from snakemj.output.overlay import read_front

    if args.seconds is not None and args.seconds <= 0:
        raise ParameterError(f"--seconds must be > 0, got {args.seconds:g}")
    front = read_front(args.front) if args.front is not None else ()
    gait, robot, controller = _first_gait(args, front), robot_from(args), controller_from(args)
    check_display()
    from snakemj.engine.setup import Setup
    from snakemj.output.live import LiveSnake
    from snakemj.output.viewer import run_viewer

    # The Setup fits the gains left out to the robot, and its backend starts the gait, as
    # evaluate() and `snakemj render` start it.
    snake = LiveSnake(gait, setup=Setup(robot=robot, controller=controller, ground=args.ground))
    try:
        run_viewer(snake, front=front, seconds=args.seconds, launch=_launcher())
    except _ViewerStartError as exc:
        raise RenderBackendError(f"cannot open MuJoCo's viewer ({exc}); "
                                 f"{NO_DISPLAY_HINT}") from None
    return EXIT_OK


class _ViewerStartError(RuntimeError):
    """The viewer could not open its window."""


def _launcher():
    """``mujoco.viewer.launch_passive``, its start failures turned into one line."""
    import mujoco.viewer

    def launch(*args, **kwargs):
        try:
            return mujoco.viewer.launch_passive(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - any viewer start failure becomes one line
            last = str(exc).strip().splitlines()[-1] if str(exc).strip() else ""
            raise _ViewerStartError(f"{type(exc).__name__}: {last}") from None

    return launch
