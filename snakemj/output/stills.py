"""Still pictures of a gait: a contact sheet of frames over a cycle, and a body-shape strip."""

from __future__ import annotations

import io
import math
import pathlib
from typing import TYPE_CHECKING

import imageio.v3 as iio
import mujoco
import numpy as np

from snakemj.engine import mujoco_backend
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.mujoco_backend import STATE_SPEC
from snakemj.files import atomic_write_bytes
from snakemj.model.mjcf import check_ground
from snakemj.output.media import annotate
from snakemj.output.render import (
    FrameRenderer,
    RenderInfo,
    Trajectory,
    check_positive,
    check_sheet_path,
    check_size,
    check_view,
    mean_scores,
    simulate_frames,
    travel_heading,
)
from snakemj.params import Controller, Gait, ParameterError, Robot, require_int

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def contact_sheet(
    gait: Gait,
    robot: Robot = Robot(),
    *,
    ground: str = "contact",
    n_frames: int = 8,
    columns: int = 4,
    size: tuple[int, int] = (320, 180),
    view: str = "top",
    out: pathlib.Path,
    evaluation: Evaluation | None = None,
    backend: str | None = None,
) -> RenderInfo:
    """Write a PNG grid of frames equally spaced over one gait cycle.

    Args:
        gait, robot, ground: as for :func:`render_gait`.
        n_frames: tiles, at t = k T / n_frames for k = 0 .. n_frames-1 (T the period).
        columns: tiles per row.
        size: (width, height) of one tile, px.
        view: ``top`` or ``oblique``.
        out: ``.png`` file to write.
        evaluation, backend: as for :func:`render_gait`.

    Returns:
        A :class:`RenderInfo` whose size is the whole sheet's.

    Raises:
        ParameterError: for a bad extension, size, tile count, view or ground.
        RenderBackendError: if no OpenGL back-end works.
    """
    out = check_sheet_path(out)
    width, height = check_size(size)
    n_frames = require_int("n_frames", n_frames, minimum=1, maximum=64)
    columns = require_int("columns", columns, minimum=1, maximum=64)
    check_view(view)
    check_ground(ground)
    power, speed = mean_scores(gait, robot, ground=ground, evaluation=evaluation)
    traj = simulate_frames(gait, robot, ground=ground, interval=gait.period / n_frames,
                           count=n_frames)
    rows = math.ceil(n_frames / columns)
    gap = 4  # px, white between tiles
    sheet = np.full((rows * (height + gap) - gap, columns * (width + gap) - gap, 3), 255,
                    dtype=np.uint8)
    with FrameRenderer(robot, ground=ground, size=(width, height), view=view,
                       heading=travel_heading(traj), backend=backend) as renderer:
        for k in range(n_frames):
            image = annotate(renderer.render(traj.state[k], trail=traj.com[: k + 1]),
                             top_left=[f"t = {traj.time[k]:.2f} s = {k}/{n_frames} T"])
            r, c = divmod(k, columns)
            sheet[r * (height + gap):r * (height + gap) + height,
                  c * (width + gap):c * (width + gap) + width] = image
    atomic_write_bytes(out, iio.imwrite("<bytes>", sheet, extension=out.suffix or ".png"))
    return RenderInfo(path=out, frames=n_frames, size=(sheet.shape[1], sheet.shape[0]),
                      fps=n_frames / gait.period, gl_backend=renderer.backend, speed=speed,
                      power=power)


def link_segments(traj: Trajectory, robot: Robot, *, ground: str = "contact") -> np.ndarray:
    """Link centrelines of every sampled state, from MuJoCo's forward kinematics.

    Args:
        traj: sampled states of ``robot`` on ``ground``.

    Returns:
        (K, n, 2, 2) m: for sample k and link i, the tail and head end points (x, y).
    """
    model = mujoco_backend.compiled_model(robot, ground, Controller(), "RK4")
    data = mujoco.MjData(model)
    ids = [model.body(f"link{i}").id for i in range(robot.n_links)]
    out = np.empty((len(traj.state), robot.n_links, 2, 2))
    for k, state in enumerate(traj.state):
        mujoco.mj_setState(model, data, state, STATE_SPEC)
        mujoco.mj_kinematics(model, data)
        centre = data.xpos[ids, :2]
        axis = data.xmat[ids][:, [0, 3]]  # body x axis (along the link) in the world frame
        out[k, :, 0] = centre - robot.half_length * axis
        out[k, :, 1] = centre + robot.half_length * axis
    return out


def body_strip(
    gait: Gait,
    robot: Robot = Robot(),
    *,
    ground: str = "contact",
    n_shapes: int = 9,
    seconds: float | None = None,
    size: tuple[int, int] = (900, 600),
    out: pathlib.Path,
    evaluation: Evaluation | None = None,
) -> RenderInfo:
    """Draw body shapes over time, top view, one row per instant (no OpenGL needed).

    Each row is the snake at one time, in a frame whose x axis is the net
    direction of travel, so a row's horizontal position is the distance
    travelled; rows are stacked downwards in time, and the dashed line through
    the CoM dots has slope 1/speed.

    Args:
        gait, robot, ground: as for :func:`render_gait`.
        n_shapes: rows (>= 2), equally spaced over ``seconds``.
        seconds: s, time spanned (default two gait periods).
        size: (width, height) of the figure, px.
        out: image file to write (any format matplotlib writes, e.g. .png, .svg, .pdf).
        evaluation: as for :func:`render_gait`.

    Returns:
        A :class:`RenderInfo` (``gl_backend`` is ``'none'``).

    Raises:
        ParameterError: for a bad size, shape count, duration or ground.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = pathlib.Path(out)
    width, height = check_size(size)
    n_shapes = require_int("n_shapes", n_shapes, minimum=2, maximum=100)
    seconds = 2.0 * gait.period if seconds is None else check_positive(
        "seconds", seconds, 600.0, "s")
    check_ground(ground)
    power, speed = mean_scores(gait, robot, ground=ground, evaluation=evaluation)
    traj = simulate_frames(gait, robot, ground=ground, interval=seconds / (n_shapes - 1),
                           count=n_shapes)
    seg, com, gap = _strip_frame(traj, robot, ground=ground)
    fig = Figure(figsize=(width / 100, height / 100), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    _draw_strip(ax, seg, com, traj.time, gap=gap)
    ax.set_title(
        f"alpha {math.degrees(gait.alpha):.1f} deg, beta {math.degrees(gait.beta):.1f} deg, "
        f"omega {gait.omega:.2f} rad/s ({robot.friction}, {ground} ground): "
        f"{speed:.4g} m/s, {power:.4g} W (cycle means)", fontsize=10,
    )
    fig.tight_layout()
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format=out.suffix.lstrip(".").lower() or "png")
    except ValueError as exc:
        raise ParameterError(f"cannot write {out.name!r}: {exc}") from None
    atomic_write_bytes(out, buffer.getvalue())
    return RenderInfo(path=out, frames=n_shapes, size=(width, height),
                      fps=(n_shapes - 1) / seconds, gl_backend="none", speed=speed, power=power)


def _strip_frame(traj: Trajectory, robot: Robot, *,
                 ground: str) -> tuple[np.ndarray, np.ndarray, float]:
    """Link segments (K, n, 2, 2) and CoM (K, 2) in the travel frame, and the row gap, m.

    The travel frame starts at the first CoM, its x axis along the net direction of
    travel; the rows are spread so that the widest lateral sweep leaves room.
    """
    seg = link_segments(traj, robot, ground=ground)
    psi = travel_heading(traj)
    rot = np.array([[math.cos(psi), math.sin(psi)], [-math.sin(psi), math.cos(psi)]])
    seg = (seg - traj.com[0]) @ rot.T
    com = (traj.com - traj.com[0]) @ rot.T
    lateral = np.abs(seg[..., 1] - com[:, None, None, 1]).max()
    return seg, com, max(2.5 * lateral, 0.5 * robot.half_length)


def _draw_strip(ax: "Axes", seg: np.ndarray, com: np.ndarray, time: np.ndarray, *,
                gap: float) -> None:
    """Draw one row per sample, ``gap`` m apart downwards, and the CoM's dashed line."""
    from matplotlib import colormaps

    count = len(seg)
    colours = colormaps["viridis"](np.linspace(0.0, 0.9, count))
    for k in range(count):
        dy = -k * gap - com[k, 1]
        pts = np.vstack([seg[k, :, 0], seg[k, -1:, 1]])  # tail of each link, then the head tip
        ax.plot(pts[:, 0], pts[:, 1] + dy, "-", color=colours[k], lw=2.5, solid_capstyle="round")
        ax.plot(pts[1:-1, 0], pts[1:-1, 1] + dy, "o", color=colours[k], ms=3)
        ax.plot(seg[k, -1, 1, 0], seg[k, -1, 1, 1] + dy, "o", color="#d9731f", ms=6)
        ax.plot(com[k, 0], com[k, 1] + dy, "o", color="#d91f1a", ms=5)
        ax.text(seg[:, :, :, 0].min() - 0.3 * gap, -k * gap, f"{time[k]:.2f} s",
                ha="right", va="center", fontsize=9)
    ax.plot(com[:, 0], -np.arange(count) * gap, "--", color="#d91f1a", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("distance along the direction of travel, m")
    ax.set_yticks([])
    ax.set_xlim(seg[..., 0].min() - 1.6 * gap, seg[..., 0].max() + 0.4 * gap)
    for side in ("left", "right", "top"):
        ax.spines[side].set_visible(False)
