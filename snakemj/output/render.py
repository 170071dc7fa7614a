"""Off-screen video of a gait; the stills are in :mod:`snakemj.output.stills`.

The gait is simulated once with the project's own MuJoCo model and controller
(:mod:`snakemj.engine.mujoco_backend`, warm-started on the periodic orbit) at a time
step that puts every frame exactly on a step, and the recorded states are then
drawn. The numbers in the caption come from :func:`snakemj.engine.evaluate.evaluate`,
the project's one scoring entry point: mean input power (W) and forward speed
(m/s) over whole cycles at steady state. The caption also shows the
instantaneous input power sum_j u_j phi_j' at the frame (eq. 22, W).

Drawing changes only a private copy of the model: the link capsules are drawn
thicker than their physical radius (which the physics does not use) so that a
12 m snake stays visible, shadows and floor reflection are off (they cost 5-10x
under software OpenGL) and the headlight is dimmed so the checker floor does
not saturate when seen from above.

Videos are written by :mod:`snakemj.output.media` (MP4 or GIF).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pathlib
from typing import TYPE_CHECKING, Callable, Sequence

import mujoco
import numpy as np

from snakemj.engine import mujoco_backend
from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.mujoco_backend import STATE_SPEC
from snakemj.engine.setup import Setup, setup_for
from snakemj.engine.trajectory import Trajectory
from snakemj.output import gl
from snakemj.output.media import TRAIL_RGBA, annotate, write_video
from snakemj.params import (
    GRAVITY,
    Controller,
    Gait,
    ParameterError,
    Robot,
    require_choice,
    require_int,
)

if TYPE_CHECKING:
    pass

VIDEO_FORMATS: tuple[str, ...] = (".mp4", ".gif")
VIEWS: tuple[str, ...] = ("oblique", "top")
MAX_DT = 2.0e-3  # s, largest simulation step (RK4 with kp = 1e5 is unstable above ~2.7 ms)
MAX_TRAIL = 400  # CoM trail segments drawn at most (the most recent ones)
DRAW_RADIUS = 0.0125  # link capsule radius as drawn, fraction of the snake length 2 l n
OBLIQUE_ELEVATION = -30.0  # deg, camera pitch of the oblique view
CAPTION_CLEARANCE = 0.1  # camera aim beyond the CoM, fraction of the snake length
Progress = Callable[[int], None]


class GaitDivergedError(RuntimeError):
    """The gait's simulation diverged: there is nothing finite to draw or caption."""


def check_finite(gait: Gait | np.ndarray, traj: Trajectory, power: float, speed: float,
                 setup: Setup) -> None:
    """Refuse a diverged gait before any file is written.

    Raises:
        GaitDivergedError: if the frames' states or the caption's mean power or speed are
            not finite, naming the gains and the likely fix.
    """
    if np.isfinite(power) and np.isfinite(speed) and np.isfinite(traj.state).all():
        return
    c = setup.controller
    raise GaitDivergedError(
        f"the gait diverged (kp {c.kp:g} N m/rad, kd {c.kd:g} N m s/rad): gains too stiff "
        "for this robot's link inertia at this time step are the likely cause; leave the "
        "gains out (they then scale with the links' inertia) or lower them")


@dataclasses.dataclass(frozen=True)
class RenderInfo:
    """What a render wrote, and the numbers it showed."""

    path: pathlib.Path  # file written
    frames: int  # frames (video), tiles (contact sheet) or shapes (strip)
    size: tuple[int, int]  # px, (width, height) of one frame or of the whole picture
    fps: float  # frames per second of simulated time
    gl_backend: str  # OpenGL back-end used ('none' for the matplotlib strip)
    speed: float  # m/s, mean forward speed shown (evaluate())
    power: float  # W, mean input power shown (evaluate())


def check_size(size: Sequence[int]) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ParameterError(f"size must be (width, height) in pixels, got {size!r}") from None
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ParameterError(f"width and height must be 16-4096 px, got {width}x{height}")
    return width, height


def check_positive(name: str, value: float, upper: float, unit: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and 0.0 < value <= upper):
        raise ParameterError(f"{name} must be > 0 and <= {upper:g} {unit}, got {value!r}")
    return value


def check_video(
    out: pathlib.Path | str,
    *,
    size: Sequence[int] = (640, 360),
    fps: float = 30.0,
    seconds: float = 6.0,
) -> tuple[pathlib.Path, tuple[int, int], float, float]:
    """Validate the options of :func:`render_gait` before any work is done.

    Returns:
        (out as a path, (width, height) px, fps frames/s, seconds s).

    Raises:
        ParameterError: for an extension other than ``.mp4`` or ``.gif``, a size
            outside 16-4096 px (odd for MP4), fps outside (0, 120] or a duration
            outside (0, 600] s.
    """
    out = pathlib.Path(out)
    if out.suffix.lower() not in VIDEO_FORMATS:
        raise ParameterError(
            f"video file must end in {' or '.join(VIDEO_FORMATS)}, got {out.name!r}"
        )
    width, height = check_size(size)
    if out.suffix.lower() == ".mp4" and (width % 2 or height % 2):
        raise ParameterError(f"MP4 needs an even width and height, got {width}x{height}")
    fps = check_positive("fps", fps, 120.0, "frames/s")
    seconds = check_positive("seconds", seconds, 600.0, "s")
    return out, (width, height), fps, seconds


def frame_count(seconds: float, fps: float) -> int:
    """Frames of a video of ``seconds`` s at ``fps`` frames/s (at least 1)."""
    return max(1, int(round(seconds * fps)))


def check_sheet_path(out: pathlib.Path | str) -> pathlib.Path:
    """Return ``out`` as a path if it is a ``.png`` file.

    Raises:
        ParameterError: for any other extension.
    """
    out = pathlib.Path(out)
    if out.suffix.lower() != ".png":
        raise ParameterError(f"contact sheet must be a .png file, got {out.name!r}")
    return out


def check_view(view: str) -> str:
    """Return ``view`` if it names a camera view.

    Raises:
        ParameterError: listing the allowed views.
    """
    return require_choice("view", view, VIEWS)


def simulate_frames(
    gait: Gait,
    robot: Robot = Robot(),
    *,
    ground: str = "contact",
    controller: Controller = Controller(),
    interval: float,
    count: int,
    max_dt: float = MAX_DT,
    setup: Setup | None = None,
) -> Trajectory:
    """Simulate a gait from the start evaluate() gives it, sampled every ``interval`` s.

    The gait is started by the same backend object as in
    :func:`~snakemj.engine.evaluate.evaluate` (:meth:`snakemj.engine.setup.Setup.make_backend`):
    on the periodic orbit of the PD loop, on the ``coulomb`` ground on the Coulomb law's
    perfect-tracking orbit, at rest without ``Simulation.warm_start``. The joint
    references are fed as in :func:`snakemj.engine.mujoco_backend.simulate`: the
    activations of the kp and kd actuators are phi_r and phi_r', and each step's ctrl is
    their slope over the step.

    Args:
        gait: the serpenoid gait (eq. 20).
        robot: robot parameters.
        ground: ``contact``, ``viscous`` or ``coulomb``.
        controller: joint PD gains.
        interval: s, time between samples. count: number of samples (>= 1),
            the first at t = 0.
        max_dt: s, largest simulation step; the step used is interval / ceil(interval / max_dt).
        setup: the whole model as one :class:`~snakemj.engine.setup.Setup` (backend
            ``mujoco``), in place of ``robot``, ``ground`` and ``controller``.

    Returns:
        The sampled :class:`Trajectory`.

    Raises:
        ParameterError: for an unknown ground, a Setup off the MuJoCo backend or beside
            those arguments, or a non-positive interval or count.
    """
    setup = setup_for(setup, robot, ground=ground, controller=controller)
    interval = check_positive("interval", interval, 3600.0, "s")
    count = require_int("count", count, minimum=1)
    return setup.make_backend().trajectory(gait.as_array(), interval=interval, count=count,
                                           max_dt=max_dt)


def travel_heading(traj: Trajectory) -> float:
    """Direction of travel, rad: of the net CoM displacement (0 if it barely moved)."""
    d = traj.com[-1] - traj.com[0]
    return math.atan2(d[1], d[0]) if np.hypot(*d) > 1e-6 else 0.0


class FrameRenderer:
    """Draws recorded states of one robot off-screen (use as a context manager).

    Args:
        robot: robot parameters. ground: ``contact``, ``viscous`` or ``coulomb`` (a Coulomb
            ground also draws the contact forces).
        size: (width, height), px.
        view: ``oblique`` (camera behind and above, to the side of the travel
            direction) or ``top`` (straight down, travel to the right).
        heading: rad, direction of travel, which the camera is aimed by.
        backend: OpenGL back-end (default :func:`snakemj.output.gl.choose_backend`).
        setup: the model drawn, as one :class:`~snakemj.engine.setup.Setup`, in place of
            ``robot`` and ``ground``.

    Raises:
        ParameterError: for a bad size, view or ground.
        RenderBackendError: if no OpenGL back-end works.
    """

    def __init__(
        self,
        robot: Robot = Robot(),
        *,
        ground: str = "contact",
        size: tuple[int, int] = (640, 360),
        view: str = "oblique",
        heading: float = 0.0,
        backend: str | None = None,
        setup: Setup | None = None,
    ) -> None:
        setup = setup_for(setup, robot, ground=ground)
        robot = setup.robot
        check_view(view)
        self.width, self.height = check_size(size)
        self.backend = gl.choose_backend() if backend is None else backend
        model = copy.copy(mujoco_backend.compiled_model(robot, setup.model_ground,
                                                        setup.controller, setup.sim.integrator))
        self._style(model, robot)
        self.model = model
        self.data = mujoco.MjData(model)
        self._context = gl.create_context(self.backend, 16, 16)
        try:
            self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        except Exception as exc:  # noqa: BLE001 - an OpenGL failure becomes one line
            self._context.free()
            raise gl.backend_failure(self.backend, exc) from None
        self._scene = mujoco.MjvScene(model, maxgeom=model.ngeom + MAX_TRAIL + 64)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        length = 2.0 * robot.half_length * robot.n_links
        if setup.coulomb:
            self._show_contact_forces(model, robot)
        self._trail_width = 0.004 * length  # m, radius of the CoM marker / 2.5
        self._line_width = max(2.0, self.height / 90)  # px
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE  # aimed at the CoM in render()
        cam.azimuth = math.degrees(heading) + 90.0  # travel runs left to right on screen
        if view == "top":
            cam.elevation, cam.distance = -90.0, 0.9 * length
        else:
            cam.elevation, cam.distance = OBLIQUE_ELEVATION, 0.95 * length
        self._camera = cam
        self._root = model.body("link0").id  # its subtree CoM is the snake's CoM
        # Aim a little beyond the CoM, so the snake sits below the caption.
        self._aim = CAPTION_CLEARANCE * length * np.array(
            [-math.sin(heading), math.cos(heading), 0.0])
        self._viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        self._pixels = np.zeros((self.height, self.width, 3), dtype=np.uint8)

    def _style(self, model: mujoco.MjModel, robot: Robot) -> None:
        model.vis.global_.offwidth = max(self.width, model.vis.global_.offwidth)
        model.vis.global_.offheight = max(self.height, model.vis.global_.offheight)
        model.vis.quality.offsamples = 4
        model.vis.headlight.ambient[:] = 0.3
        model.vis.headlight.diffuse[:] = 0.3
        radius = max(robot.radius, DRAW_RADIUS * 2.0 * robot.half_length * robot.n_links)
        for i in range(robot.n_links):
            g = model.geom(f"link{i}_visual").id
            model.geom_size[g, 0] = radius
            model.geom_rbound[g] = robot.half_length + radius

    def _show_contact_forces(self, model: mujoco.MjModel, robot: Robot) -> None:
        """Draw each link's contact force (MuJoCo's arrows): a link's weight is half a link long."""
        self._option.flags[mujoco.mjtVisFlag.mjVIS_CONTACTFORCE] = 1
        model.vis.map.force = 0.5 * robot.half_length / (robot.mass * GRAVITY)  # m/N
        model.vis.scale.forcewidth = 0.05 * robot.half_length / model.stat.meansize

    def __enter__(self) -> "FrameRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Free the MuJoCo render context and the OpenGL context."""
        if self._context is not None:
            self._con.free()
            self._context.free()
            self._context = None

    def _add_trail(self, trail: np.ndarray) -> None:
        # Lines, not capsules: a capsule per segment halves the frame rate under llvmpipe.
        scene = self._scene
        trail = trail[-MAX_TRAIL - 1:]
        points = np.column_stack([trail, np.full(len(trail), 0.01)])
        for a, b in zip(points[:-1], points[1:]):
            if scene.ngeom >= scene.maxgeom or np.allclose(a, b):
                continue
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                                np.eye(3).ravel(), TRAIL_RGBA)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, self._line_width, a, b)
            scene.ngeom += 1
        if scene.ngeom < scene.maxgeom and len(points):
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_SPHERE,
                                np.full(3, 2.5 * self._trail_width), points[-1],
                                np.eye(3).ravel(), TRAIL_RGBA)
            scene.ngeom += 1

    def render(self, state: np.ndarray, *, trail: np.ndarray | None = None) -> np.ndarray:
        """Draw one state.

        Args:
            state: (nstate,) MuJoCo FULLPHYSICS state.
            trail: (k, 2) m, CoM positions to draw as a path ending at the CoM marker.

        Returns:
            (height, width, 3) uint8 RGB image, top row first.
        """
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)
        self._camera.lookat[:] = self.data.subtree_com[self._root] + self._aim
        self._camera.lookat[2] = 0.0
        mujoco.mjv_updateScene(self.model, self.data, self._option, self._perturb, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        if trail is not None:
            self._add_trail(np.asarray(trail, dtype=float).reshape(-1, 2))
        mujoco.mjr_render(self._viewport, self._scene, self._con)
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._con)
        return self._pixels[::-1].copy()


def mean_scores(gait: Gait, robot: Robot = Robot(), *, ground: str = "contact",
                evaluation: Evaluation | None = None,
                setup: Setup | None = None) -> tuple[float, float]:
    """Mean input power (W) and forward speed (m/s) of a gait, as the captions show them.

    Args:
        evaluation: the gait's :func:`~snakemj.engine.evaluate.evaluate` result; computed
            when ``None``, on ``setup`` (or on ``robot`` and ``ground``).
    """
    if evaluation is None:
        evaluation = evaluate(gait, setup=setup_for(setup, robot, ground=ground))
    ev = evaluation
    return float(ev.power[0]), float(ev.speed[0])


def caption(gait: Gait, *, t: float, speed: float, power: float, power_now: float) -> list[str]:
    """The two caption lines of a frame: the gait, then the time t (s), the mean speed
    (m/s) and power (W) and the instantaneous power ``power_now`` (W)."""
    if abs(power_now) < 1e-3 * abs(power):  # no "-0.0001 W" at the start (zero PD error)
        power_now = 0.0
    return [
        f"alpha {math.degrees(gait.alpha):.1f} deg   beta {math.degrees(gait.beta):.1f} deg   "
        f"omega {gait.omega:.2f} rad/s",
        f"t {t:.2f} s   mean {speed:.4g} m/s, {power:.4g} W   now {power_now:.3g} W",
    ]


def _footer(robot: Robot, ground: str) -> list[str]:
    return [f"n = {robot.n_links}, {robot.friction}, {ground} ground"]


def render_gait(
    gait: Gait,
    robot: Robot = Robot(),
    *,
    ground: str = "contact",
    controller: Controller = Controller(),
    seconds: float = 6.0,
    fps: float = 30.0,
    size: tuple[int, int] = (640, 360),
    view: str = "oblique",
    out: pathlib.Path,
    evaluation: Evaluation | None = None,
    backend: str | None = None,
    progress: Progress | None = None,
    setup: Setup | None = None,
) -> RenderInfo:
    """Render a video of a gait with a following camera, the CoM trail and a caption.

    Args:
        gait: the serpenoid gait (eq. 20).
        robot: robot parameters.
        ground: ``contact``, ``viscous`` or ``coulomb``.
        controller: joint PD gains.
        seconds: s, simulated (and shown) time, from the start evaluate() gives the gait.
        fps: frames per second of simulated time (the video plays in real time).
        size: (width, height), px; MP4 needs both even.
        view: ``oblique`` or ``top``.
        out: ``.mp4`` or ``.gif`` file to write (its folder is created).
        evaluation: the gait's :func:`~snakemj.engine.evaluate.evaluate` result, for the
            caption's mean speed and power; computed when ``None``.
        backend: OpenGL back-end (default :func:`snakemj.output.gl.choose_backend`).
        progress: called with 1 after each frame is drawn.
        setup: the whole model as one :class:`~snakemj.engine.setup.Setup` (backend
            ``mujoco``), in place of ``robot``, ``ground`` and ``controller``: the caption's
            numbers and the frames are of that model, the gait started by one backend object.

    Returns:
        A :class:`RenderInfo`.

    Raises:
        ParameterError: for a bad extension, size, fps, duration, view or ground, or a
            Setup off the MuJoCo backend or beside ``robot``, ``ground`` or ``controller``.
        RenderBackendError: if no OpenGL back-end works.
        GaitDivergedError: if the gait's simulation diverges (no file is written).
    """
    out, (width, height), fps, seconds = check_video(out, size=size, fps=fps, seconds=seconds)
    check_view(view)
    setup = setup_for(setup, robot, ground=ground, controller=controller)
    frames = frame_count(seconds, fps)
    traj = simulate_frames(gait, interval=1.0 / fps, count=frames, setup=setup)
    power, speed = mean_scores(gait, evaluation=evaluation, setup=setup)
    check_finite(gait, traj, power, speed, setup)
    robot, ground = setup.robot, setup.model_ground
    out.parent.mkdir(parents=True, exist_ok=True)
    with FrameRenderer(size=(width, height), view=view, heading=travel_heading(traj),
                       backend=backend, setup=setup) as renderer:
        images = (annotate(renderer.render(traj.state[k], trail=traj.com[: k + 1]),
                           top_left=caption(gait, t=traj.time[k], speed=speed, power=power,
                                            power_now=traj.power[k]),
                           bottom_right=_footer(robot, ground))
                  for k in range(frames))
        write_video(out, images, fps=fps, progress=progress)
    return RenderInfo(path=out, frames=frames, size=(width, height), fps=fps,
                      gl_backend=renderer.backend, speed=speed, power=power)
