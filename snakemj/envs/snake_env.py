"""The snake as a Gymnasium environment: :class:`SnakeEnv`, ``snakemj/Snake-v0`` and an id a ground.

Spaces (n links, J = n - 1 joints):

* action (J,) in [-1, 1]: the joints' reference angles at the end of the step over
  ``max_angle`` (rad), or with ``action="torque"`` the joint torques over ``max_torque`` (N m);
* observation (2J + 5 [+ 2n]): joint angles phi (rad), joint rates phi' (rad/s), cos and
  sin of the head's heading (the last link's angle), the CoM velocity along and across the
  body heading (mean link angle, m/s) and the heading's rate (rad/s); with
  ``contact_forces`` the ground's force on every link along and across it (N).

Reward: forward speed (m/s, the CoM velocity along the body heading) minus
``power_weight`` times the mean input power (W) over the step, both means over the step's
physics steps of the sensors evaluate reads (:mod:`snakemj.envs.batch`). ``info`` holds each
component with its unit in the key. ``terminated`` on divergence, ``truncated`` at ``horizon``.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from snakemj.engine.setup import Setup
from snakemj.envs.batch import SnakeBatch, StepResult
from snakemj.envs.config import EnvConfig
from snakemj.output.gl import RenderBackendError
from snakemj.params import ParameterError

RENDER_MODES: tuple[str, ...] = ("rgb_array", "human")
RENDER_SIZE = (480, 320)  # px, rgb_array frames


def observation_size(n_links: int, contact_forces: bool) -> int:
    """Length of the observation vector of an n-link snake."""
    return 2 * (n_links - 1) + 5 + (2 * n_links if contact_forces else 0)


def observe(batch: SnakeBatch, rows: np.ndarray | None = None) -> np.ndarray:
    """(b, observation_size) float32 observations of the snakes ``rows`` (default all)."""
    k = batch.kinematics(rows)
    parts = [k["phi"], k["phi_dot"], np.cos(k["head"])[:, None], np.sin(k["head"])[:, None],
             k["body_vel"]]
    if batch.config.contact_forces:
        parts.append(batch.ground_forces(rows).reshape(len(k["phi"]), -1))
    return np.concatenate(parts, axis=1).astype(np.float32)


def reward_terms(result: StepResult, config: EnvConfig) -> dict[str, np.ndarray]:
    """The reward and its components, each (b,), keyed with their units.

    ``dissipated_W`` is there where the ground measures it (the ``viscous`` ground's
    friction sensors).
    """
    terms = {
        "reward": result.speed - config.power_weight * result.power,
        "forward_speed_m_s": result.speed,
        "lateral_speed_m_s": result.lateral,
        "power_W": result.power,
        "power_cost": config.power_weight * result.power,  # (m/s)/W times W: m/s
    }
    if np.isfinite(result.dissipated).any():
        terms["dissipated_W"] = result.dissipated
    return terms


class SnakeEnv(gymnasium.Env):
    """One n-link snake on a Setup, stepped through MuJoCo (see the module docstring).

    Args:
        setup: the model, as :func:`~snakemj.engine.evaluate.evaluate` takes it (backend
            ``mujoco``); default ``Setup()``.
        config: control step, action, reward weight, horizon; default ``EnvConfig()``.
        render_mode: None, ``rgb_array`` (off-screen, EGL or OSMesa) or ``human`` (MuJoCo's
            viewer window).
        **fields: :class:`EnvConfig` fields, in place of ``config``
            (``gymnasium.make("snakemj/Snake-v0", power_weight=0.5)``).

    Raises:
        ParameterError: for a Setup off MuJoCo, a bad config or render mode.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(self, setup: Setup | None = None, config: EnvConfig | None = None, *,
                 render_mode: str | None = None, **fields: Any) -> None:
        if config is not None and fields:
            raise ParameterError("give either config or EnvConfig fields, not both")
        config = EnvConfig(**fields) if config is None else config
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ParameterError(f"render_mode must be None or one of {', '.join(RENDER_MODES)}, "
                                 f"got {render_mode!r}")
        self.setup = Setup() if setup is None else setup
        self.config, self.render_mode = config, render_mode
        self.batch = SnakeBatch(self.setup, config, 1)
        n = self.setup.robot.n_links
        self.action_space = spaces.Box(-1.0, 1.0, (n - 1,), np.float32)
        size = observation_size(n, config.contact_forces)
        self.observation_space = spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / config.control_dt))}
        self._steps, self._horizon = 0, int(round(config.horizon / config.control_dt))
        self._renderer = self._viewer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: at rest, straight (up to ``reset_noise``), CoM at the origin.

        Args:
            seed: seeds the reset noise.
            options: ``{"gait": (alpha rad, beta rad, omega rad/s)}`` starts on that gait's
                periodic orbit at t = 0, where evaluate starts it.

        Returns:
            (observation, info).
        """
        super().reset(seed=seed)
        gait = (options or {}).get("gait")
        if gait is not None:
            state = self.batch.gait_state(np.asarray(gait, dtype=float))
        else:
            noise = self.config.reset_noise
            phi = self.np_random.uniform(-noise, noise, (1, self.setup.robot.n_links - 1))
            state = self.batch.rest_state(phi)
        self.batch.set_state(np.array([0]), state)
        self._steps = 0
        return observe(self.batch)[0], self._info()

    def step(self, action):
        """One control step. Returns (observation, reward, terminated, truncated, info)."""
        result = self.batch.step(np.asarray(action, dtype=float)[None])
        self._steps += 1
        terms = reward_terms(result, self.config)
        terminated = bool(result.diverged[0])
        obs = observe(self.batch)[0]
        if terminated:
            obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
        reward = 0.0 if terminated else float(terms["reward"][0])
        info = self._info({key: float(v[0]) for key, v in terms.items() if key != "reward"})
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, self._steps >= self._horizon, info

    def _info(self, terms: dict | None = None) -> dict:
        k = self.batch.kinematics()
        info = {"time_s": float(self.batch.state[0, 0]), "com_m": k["com"][0].copy(),
                "heading_rad": float(k["heading"][0]),
                "reference_rad" if self.config.action == "reference" else "torque_N_m":
                    k["reference"][0].copy()}
        info.update(terms or {})
        return info

    def render(self):
        """An RGB frame (``rgb_array``) or the viewer window updated (``human``)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode")
            return None
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                from snakemj.output.render import FrameRenderer

                self._renderer = FrameRenderer(setup=self.setup, size=RENDER_SIZE)
            return self._renderer.render(self.batch.render_state(0))
        self._render_human()
        return None

    def _render_human(self) -> None:
        import mujoco
        import mujoco.viewer

        if self._viewer is None:
            if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                         or os.environ.get("WAYLAND_DISPLAY")):
                # GLFW would end the process: a window needs a display.
                raise RenderBackendError("render_mode='human' opens a window and needs a "
                                         "display (DISPLAY is unset); use 'rgb_array' headless")
            self._human_data = mujoco.MjData(self.batch.model)
            self._viewer = mujoco.viewer.launch_passive(self.batch.model, self._human_data)
        from snakemj.engine.mujoco_backend import STATE_SPEC

        mujoco.mj_setState(self.batch.model, self._human_data, self.batch.state[0], STATE_SPEC)
        mujoco.mj_forward(self.batch.model, self._human_data)
        self._viewer.sync()

    def close(self) -> None:
        """Free the renderer and close the viewer window."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
