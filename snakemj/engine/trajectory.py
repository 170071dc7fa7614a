"""A gait's simulated states sampled at equal times, for pictures (:class:`Trajectory`).

The stepping is MuJoCo's own ``mj_step`` one step at a time, each step's ctrl the
references' slope over it (as :func:`snakemj.engine.mujoco_backend.simulate` feeds them),
and the samples are read from the sensors of each saved state.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from snakemj.engine.layout import Layout
from snakemj.engine.mujoco_backend import STATE_SPEC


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
