"""MuJoCo's interactive viewer on a live gait: a camera that follows, figures, keys.

:func:`run_viewer` opens the passive viewer (``mujoco.viewer.launch_passive``) on a
:class:`~snakemj.output.live.LiveSnake` and steps it in real time. The camera
(:class:`FollowCamera`) looks at the snake's centre of mass from the height and angle of
``snakemj render``'s oblique view; moving the camera with the mouse takes it over, and Home
gives it back. The text overlay (:mod:`snakemj.output.overlay`) shows the gait and the last
cycle's mean power, speed and cost of transport; the keys of :data:`KEYS` change the gait
and step through a front's gaits.

Drawing changes only the snake's private model copy, as ``render`` does: the link capsules
are drawn thicker than their physical radius (a 12 m snake stays visible) and the headlight is
dimmed so the checker floor does not saturate.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import time
from typing import Any, Callable

import mujoco
import numpy as np

from snakemj.output.live import GAIT_STEPS, LiveSnake
from snakemj.output.overlay import FrontGait, overlay_text, readout
from snakemj.output.render import CAPTION_CLEARANCE, DRAW_RADIUS, OBLIQUE_ELEVATION

FRAME_TIME = 1.0 / 60.0  # s of wall time between two frames handed to the viewer
MAX_LAG = 0.25  # s, simulated time the loop may fall behind before it stops catching up

# GLFW key codes (the viewer passes them to its key callback).
KEY_UP, KEY_DOWN, KEY_RIGHT, KEY_LEFT = 265, 264, 262, 263
KEY_PAGE_UP, KEY_PAGE_DOWN, KEY_HOME, KEY_F9, KEY_F10 = 266, 267, 268, 298, 299
# Key -> (gait variable 0 alpha, 1 beta, 2 omega; steps of GAIT_STEPS). MuJoCo's viewer gives
# these keys no meaning of its own in passive mode.
KEYS: dict[int, tuple[int, int]] = {
    KEY_UP: (0, 1), KEY_DOWN: (0, -1),
    KEY_RIGHT: (1, 1), KEY_LEFT: (1, -1),
    KEY_PAGE_UP: (2, 1), KEY_PAGE_DOWN: (2, -1),
}


def style(model: mujoco.MjModel, robot) -> None:
    """Thicken the drawn link capsules and dim the headlight (``model`` is a private copy)."""
    model.vis.headlight.ambient[:] = 0.3
    model.vis.headlight.diffuse[:] = 0.3
    radius = max(robot.radius, DRAW_RADIUS * 2.0 * robot.half_length * robot.n_links)
    for i in range(robot.n_links):
        g = model.geom(f"link{i}_visual").id
        model.geom_size[g, 0] = radius
        model.geom_rbound[g] = robot.half_length + radius


@dataclasses.dataclass
class FollowCamera:
    """A free camera aimed at the centre of mass, as ``render``'s oblique view.

    Attributes:
        length: m, the snake's length 2 l n. heading: rad, the direction of travel (the
            camera looks across it, so travel runs left to right on screen).
        following: False once the user has moved the camera.
    """

    length: float
    heading: float = 0.0
    following: bool = True
    _written: tuple | None = None

    def aim(self, com: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        """(lookat (3,) m, distance m, azimuth deg, elevation deg) for the CoM ``com`` (3,)."""
        h = self.heading
        lookat = np.array([com[0], com[1], 0.0]) + CAPTION_CLEARANCE * self.length * np.array(
            [-math.sin(h), math.cos(h), 0.0])
        return lookat, 0.95 * self.length, math.degrees(h) + 90.0, OBLIQUE_ELEVATION

    def update(self, cam: Any, com: np.ndarray) -> None:
        """Aim ``cam`` (an ``MjvCamera``) at ``com``, unless the user has taken it over.

        A camera that differs from what was last written here has been moved by the user:
        from then on it is left alone, until :meth:`follow`.
        """
        if self.following and self._written is not None and self._read(cam) != self._written:
            self.following = False
        if not self.following:
            return
        lookat, distance, azimuth, elevation = self.aim(com)
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = lookat
        cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
        self._written = self._read(cam)

    def follow(self) -> None:
        """Give the camera back to tracking."""
        self.following, self._written = True, None

    @staticmethod
    def _read(cam: Any) -> tuple:
        return (int(cam.type), *(float(x) for x in cam.lookat), float(cam.distance),
                float(cam.azimuth), float(cam.elevation))


class Controls:
    """What the keys do: change the gait, pick a front's gait, give the camera back.

    Args:
        snake: the live snake. camera: its camera.
        front: the gaits of a front file (``--front``), may be empty.
    """

    def __init__(self, snake: LiveSnake, camera: FollowCamera,
                 front: tuple[FrontGait, ...] = ()) -> None:
        self.snake, self.camera, self.front = snake, camera, front
        self.front_index = -1

    def press(self, key: int) -> None:
        """Handle one key press (GLFW key code); other keys are ignored."""
        if key in KEYS:
            which, sign = KEYS[key]
            gait = self.snake.target.copy()
            gait[which] += sign * GAIT_STEPS[which]
            self.snake.set_gait(gait)
            self.front_index = -1  # off the front now
        elif key in (KEY_F9, KEY_F10) and self.front:
            step = 1 if key == KEY_F10 else -1
            start = -1 if self.front_index < 0 and step > 0 else self.front_index
            self.front_index = (start + step) % len(self.front)
            self.snake.set_gait(self.front[self.front_index].gait)
        elif key == KEY_HOME:
            self.camera.follow()

    def text(self) -> tuple[str, str]:
        """The overlay's two columns now."""
        return overlay_text(readout(self.snake, following=self.camera.following,
                                    front=self.front, front_index=self.front_index))


def travel_heading(snake: LiveSnake) -> float:
    """rad, direction of the centre of mass's travel over one cycle ahead (a private copy)."""
    import copy

    ahead = copy.deepcopy(snake)
    start = ahead.com
    ahead.advance(2.0 * math.pi / float(ahead.handover.new[2]))
    d = ahead.com - start
    return math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1e-6 else 0.0


Frame = Callable[[Any, Controls], None]


def run_viewer(snake: LiveSnake, *, front: tuple[FrontGait, ...] = (),
               seconds: float | None = None, pace: float = 1.0,
               launch: Callable[..., Any] | None = None, on_frame: Frame | None = None) -> float:
    """Show ``snake`` in MuJoCo's passive viewer until the window closes or ``seconds``.

    Args:
        snake: the live snake (its model is restyled for drawing).
        front: gaits to step through with F9/F10.
        seconds: s of simulated time to stop at (None: until the window closes).
        pace: simulated seconds per wall-clock second (1: real time).
        launch: opens the viewer (default ``mujoco.viewer.launch_passive``).
        on_frame: called with the viewer's handle and the :class:`Controls` after each frame.

    Returns:
        s, the simulated time reached.
    """
    if launch is None:
        from mujoco import viewer

        launch = viewer.launch_passive
    style(snake.model, snake.robot)
    length = 2.0 * snake.robot.half_length * snake.robot.n_links
    camera = FollowCamera(length, heading=travel_heading(snake))
    controls = Controls(snake, camera, front)
    keys: queue.SimpleQueue[int] = queue.SimpleQueue()
    handle = launch(snake.model, snake.data, key_callback=keys.put, show_left_ui=False,
                    show_right_ui=False)
    with handle:
        wall0, sim0, shown = time.perf_counter(), snake.time, None
        while handle.is_running() and (seconds is None or snake.time < seconds):
            while not keys.empty():
                controls.press(keys.get())
            due = sim0 + pace * (time.perf_counter() - wall0)
            if due - snake.time > MAX_LAG:  # too slow for the pace: drop the backlog
                sim0 += due - snake.time - MAX_LAG
                due = snake.time + MAX_LAG
            if seconds is not None:
                due = min(due, seconds)
            with handle.lock():
                while snake.time < due:
                    snake.step()
                camera.update(handle.cam, snake.com)
            text = controls.text()
            if text != shown:
                handle.set_texts((mujoco.mjtFontScale.mjFONTSCALE_150,
                                  mujoco.mjtGridPos.mjGRID_TOPLEFT, *text))
                shown = text
            handle.sync()
            if on_frame is not None:
                on_frame(handle, controls)
            time.sleep(FRAME_TIME)
    _wait_for_viewer_thread()
    return snake.time


def _wait_for_viewer_thread(timeout: float = 5.0) -> None:
    """Let the viewer's thread close its window: GLFW torn down under it at exit crashes."""
    import threading

    for thread in threading.enumerate():
        if thread is not threading.current_thread() and "_launch_internal" in thread.name:
            thread.join(timeout)
