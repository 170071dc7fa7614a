"""Snake domain: the MJCF snake that evaluate simulates, with the environment's reward.

``Physics`` wraps the same compiled model as :class:`~snakemj.envs.SnakeEnv` (the Setup's
calibrated MJCF at the control step's physics step) and meters, after every physics step,
the input power and the forward speed from the sensors that evaluate reads. ``Forward``
rewards the mean forward speed (m/s) minus ``power_weight`` times the mean input power
(W) over the control step; its action is the joints' reference angles over
``max_angle`` in [-1, 1], turned into the integrator actuators' rate.
"""

from __future__ import annotations

import collections
import copy

import mujoco
import numpy as np

from snakemj.engine.mujoco_backend import STATE_SPEC
from snakemj.engine.setup import Setup
from snakemj.envs.batch import SnakeBatch, link_frame_forces
from snakemj.envs.config import EnvConfig
from snakemj.model.mjcf import _no_gl_probe
from snakemj.params import ParameterError

with _no_gl_probe():
    from dm_control import mujoco as dm_mujoco
    from dm_control.rl import control
    from dm_control.suite import base
    from dm_control.utils import containers
    from dm_env import specs

SUITE = containers.TaggedTasks()


class Physics(dm_mujoco.Physics):
    """The snake's physics with a meter of power and forward speed over the steps since reset."""

    def bind_snake(self, batch: SnakeBatch) -> None:
        """Read the sensor layout of ``batch``'s model and clear the meter."""
        self._batch = batch
        self.reset_meter()

    def reset_meter(self) -> None:
        """Start a new control step's sums."""
        self._sums = np.zeros(3)  # power W, forward and lateral speed m/s
        self._count = 0

    def step(self, nstep: int = 1) -> None:
        """``nstep`` physics steps, each metered (sensors hold the values at its start)."""
        lay, avg = self._batch.lay, self._batch.avg
        for _ in range(nstep):
            with self.check_invalid_state():
                mujoco.mj_step(self.model.ptr, self.data.ptr)
            sd = self.data.sensordata
            torque = sd[lay.kp_torque] + sd[lay.kd_torque]
            heading = sd[lay.yaw] + sd[lay.phi] @ avg
            c, s = np.cos(heading), np.sin(heading)
            v = sd[lay.com_vel]
            self._sums += (torque @ sd[lay.phi_dot], c * v[0] + s * v[1], c * v[1] - s * v[0])
            self._count += 1

    def metered(self) -> dict[str, float]:
        """Means since :meth:`reset_meter`: ``power_W``, ``forward_speed_m_s`` and
        ``lateral_speed_m_s``."""
        mean = self._sums / max(self._count, 1)
        return {"power_W": mean[0], "forward_speed_m_s": mean[1], "lateral_speed_m_s": mean[2]}

    def snake_state(self) -> np.ndarray:
        """(nstate,) the FULLPHYSICS state."""
        out = np.empty(mujoco.mj_stateSize(self.model.ptr, STATE_SPEC))
        mujoco.mj_getState(self.model.ptr, self.data.ptr, out, STATE_SPEC)
        return out


class Forward(base.Task):
    """Travel forward at little input power.

    Args:
        batch: the snake's model and layout (a batch of one).
        random: a seed or ``numpy.random.RandomState`` for the reset noise.
    """

    def __init__(self, batch: SnakeBatch, random=None) -> None:
        super().__init__(random=random)
        self._batch, self._config = batch, batch.config

    def initialize_episode(self, physics: Physics) -> None:
        """At rest and straight up to ``reset_noise``, CoM at the origin."""
        noise, J = self._config.reset_noise, self._batch.n - 1
        state = self._batch.rest_state(self.random.uniform(-noise, noise, (1, J)))[0]
        mujoco.mj_setState(physics.model.ptr, physics.data.ptr, state, STATE_SPEC)
        mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
        physics.reset_meter()

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        J = self._batch.n - 1
        return specs.BoundedArray((J,), np.float64, -np.ones(J), np.ones(J), name="reference")

    def before_step(self, action, physics: Physics) -> None:
        """The reference at the step's end, reached at a constant rate (the integrator's ctrl)."""
        lay, c = self._batch.lay, self._config
        target = np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * c.max_angle
        rate = (target - physics.data.act[lay.kp_act]) / c.control_dt
        physics.data.act[lay.kd_act] = rate
        physics.data.ctrl[:] = 0.0
        physics.data.ctrl[lay.kp_ctrl] = rate
        physics.reset_meter()

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        """Joint angles and rates, head heading (cos, sin), body velocity; ground forces."""
        self._batch.set_state(np.array([0]), physics.snake_state()[None])
        k = self._batch.kinematics()
        obs = collections.OrderedDict(
            joints=k["phi"][0], joint_rates=k["phi_dot"][0],
            head=np.array([np.cos(k["head"][0]), np.sin(k["head"][0])]),
            body_velocity=k["body_vel"][0])
        if self._config.contact_forces:
            obs["ground_forces"] = link_frame_forces(physics.model.ptr, physics.data.ptr,
                                                     self._batch.n).ravel()
        return obs

    def get_reward(self, physics: Physics) -> float:
        """Mean forward speed (m/s) - power_weight * mean input power (W) over the step."""
        m = physics.metered()
        return float(m["forward_speed_m_s"] - self._config.power_weight * m["power_W"])

    def get_termination(self, physics: Physics):
        """0 (a terminal discount) once the state is not finite or faster than ``max_speed``."""
        m = physics.metered()
        v = np.hypot(m["forward_speed_m_s"], m["lateral_speed_m_s"])
        finite = np.isfinite(physics.data.qpos).all() and np.isfinite(v)
        if not finite or v > self._config.max_speed:
            return 0.0
        return None


@SUITE.add("benchmarking")
def forward(setup: Setup | None = None, config: EnvConfig | None = None, random=None,
            environment_kwargs: dict | None = None) -> control.Environment:
    """The forward task on ``setup`` (default ``Setup()``) with ``config`` (``EnvConfig()``).

    Raises:
        ParameterError: for a Setup off MuJoCo or a torque action (the task sets references).
    """
    config = EnvConfig() if config is None else config
    if config.action != "reference":
        raise ParameterError("the forward task sets reference angles, got "
                             f"action={config.action!r}")
    batch = SnakeBatch(Setup() if setup is None else setup, config, 1)
    physics = Physics.from_model(dm_mujoco.wrapper.MjModel(copy.copy(batch.model)))
    physics.bind_snake(batch)
    return control.Environment(physics, Forward(batch, random=random),
                               time_limit=config.horizon, control_timestep=config.control_dt,
                               legacy_step=False, **(environment_kwargs or {}))
