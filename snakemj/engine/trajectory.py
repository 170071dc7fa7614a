"""A gait's simulated states sampled at equal times, for pictures (:class:`Trajectory`).

The stepping is MuJoCo's own ``mj_step`` one step at a time, each step's ctrl the
references' slope over it (as :func:`snakemj.engine.mujoco_backend.simulate` feeds them),
and the samples are read from the sensors of each saved state.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import mujoco
import numpy as np

from snakemj.engine.layout import Layout
from snakemj.engine.mujoco_backend import STATE_SPEC, initial_mujoco_state
from snakemj.params import Robot
from snakemj.physics.gait import reference_slopes


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """Simulated states sampled at equally spaced times."""

    time: np.ndarray  # (K,) s
    state: np.ndarray  # (K, nstate) MuJoCo FULLPHYSICS states
    com: np.ndarray  # (K, 2) m, centre of mass in the world frame
    power: np.ndarray  # (K,) W, instantaneous input power sum_j u_j phi_j'
    dt: float  # s, simulation step (divides the sampling interval exactly)


def step_and_sample(model: mujoco.MjModel, data: mujoco.MjData, state0: np.ndarray,
                    ctrl: np.ndarray, per_sample: int, count: int) -> np.ndarray:
    """Step from ``state0`` with ctrl (S, nu), keeping every ``per_sample``-th state: (count, nstate)."""
    mujoco.mj_setState(model, data, state0, STATE_SPEC)
    mujoco.mj_forward(model, data)
    states = np.empty((count, state0.size))
    total = len(ctrl)
    for k in range(total + 1):
        if k % per_sample == 0:
            mujoco.mj_getState(model, data, states[k // per_sample], STATE_SPEC)
        if k == total:
            break
        data.ctrl[:] = ctrl[k]
        mujoco.mj_step(model, data)
    return states


def sensor_samples(model: mujoco.MjModel, data: mujoco.MjData, lay: Layout,
                   states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CoM (K, 2) m and input power (K,) W at each state, from the sensors."""
    # Sensors after an RK4 step describe its start, so read them from each saved state.
    com = np.empty((len(states), 2))
    power = np.empty(len(states))
    for i, state in enumerate(states):
        mujoco.mj_setState(model, data, state, STATE_SPEC)
        mujoco.mj_forward(model, data)
        sd = data.sensordata
        com[i] = sd[lay.com]
        power[i] = float(((sd[lay.kp_torque] + sd[lay.kd_torque]) * sd[lay.phi_dot]).sum())
    return com, power


def sample_trajectory(base: mujoco.MjModel, y0: np.ndarray, gait: np.ndarray, robot: Robot, *,
                      interval: float, count: int, max_dt: float) -> Trajectory:
    """One gait of the compiled model ``base`` from the analytic state ``y0``, sampled.

    Args:
        base: the compiled model (not changed: a copy takes the step).
        y0: (1, 2n+4) analytic full state at t = 0, the gait's start.
        gait: (1, 3) alpha rad, beta rad, omega rad/s.
        robot: robot parameters.
        interval: s, time between samples. count: samples, the first at t = 0.
        max_dt: s, largest step; the step is interval / ceil(interval / max_dt).

    Returns:
        The sampled :class:`Trajectory`.
    """
    per_sample = max(1, math.ceil(interval / max_dt - 1e-9))
    dt = interval / per_sample
    model = copy.copy(base)  # the cached model is shared: never change its time step
    model.opt.timestep = dt
    state0 = initial_mujoco_state(base, y0, gait, robot)[0]
    lay = Layout(model, robot.n_links)
    _, slope, slope_dot = reference_slopes(gait, dt, first=0, steps=(count - 1) * per_sample,
                                           n_links=robot.n_links)
    # One MjData for both passes: the contact solver starts from the last solution.
    data = mujoco.MjData(model)
    states = step_and_sample(model, data, state0, lay.controls(slope[0], slope_dot[0]),
                             per_sample, count)
    com, power = sensor_samples(model, data, lay, states)
    return Trajectory(time=np.arange(count) * interval, state=states, com=com, power=power,
                      dt=dt)
