"""B snakes on one Setup stepped together: the physics under every environment of the package.

:class:`SnakeBatch` holds B MuJoCo states of the calibrated MJCF model that
:func:`~snakemj.engine.evaluate.evaluate` simulates, and advances any subset of them by one
control step with :func:`mujoco.rollout` (a thread pool with the GIL released where
``nthread`` > 1). The single environment is a batch of one.

Actions. The joint actuators integrate their ctrl (``dyntype="integrator"``): the ``kp``
activation *is* the reference angle phi_r and the ``kd`` activation the reference rate. A
``reference`` action sets the reference reached at the end of the control step; the batch
turns it into the rate (target - phi_r) / control_dt on the ``kp`` actuator, and puts that
same rate in the ``kd`` activation, so phi_r is continuous and piecewise linear and the PD
torque u = kp (phi_r - phi) + kd (phi_r' - phi') never sees a held angle. A ``torque``
action drives a copy of the model whose ``kp`` actuators pass their activation through as a
torque (gain 1, no bias) and whose ``kd`` actuators are off.

Measurement, as evaluate's (:meth:`snakemj.engine.mujoco_backend.ChunkReducer.power`):
the input power sum_j u_j phi_j' is read from the actuator-force and joint-velocity sensors,
which after each step hold the values at its start, and averaged over the physics steps of
the control step (the rectangle rule). The forward speed is the CoM velocity (sensor)
along the body heading, the mean link angle, averaged likewise.
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np
from mujoco import rollout

from snakemj.engine.analytic_backend import cold_start
from snakemj.engine.backends import MujocoViscous
from snakemj.engine.layout import Layout
from snakemj.engine.mujoco_backend import STATE_SPEC, compiled_model, initial_mujoco_state
from snakemj.engine.setup import Setup
from snakemj.envs.config import EnvConfig
from snakemj.params import ParameterError
from snakemj.physics.gait import as_gait_array, centred_positions, cumulative_matrix, link_angles


@dataclasses.dataclass(frozen=True)
class StepResult:
    """One control step of b snakes: the means over its physics steps and the end state.

    Attributes:
        power: (b,) W, mean input power sum_j u_j phi_j'.
        speed: (b,) m/s, mean CoM velocity along the body heading (mean link angle).
        lateral: (b,) m/s, mean CoM velocity normal to the body heading.
        dissipated: (b,) W, mean power dissipated by friction (NaN where not measured).
        diverged: (b,) bool, not finite, MuJoCo reset the state, or faster than ``max_speed``.
    """

    power: np.ndarray
    speed: np.ndarray
    lateral: np.ndarray
    dissipated: np.ndarray
    diverged: np.ndarray


def check_setup(setup: Setup) -> Setup:
    """``setup`` if it is simulated by MuJoCo (an environment steps the MJCF model).

    Raises:
        ParameterError: for a Setup of another backend, naming the one to use.
    """
    if not isinstance(setup, Setup):
        raise ParameterError(f"setup must be a Setup, got {type(setup).__name__}")
    if not issubclass(setup.backend_class, MujocoViscous):
        raise ParameterError("an environment steps the MJCF model: give a Setup with "
                             f"backend 'mujoco', got {setup.backend!r}")
    return setup


class SnakeBatch:
    """B snakes of one Setup, advanced one control step at a time.

    Args:
        setup: the model (a MuJoCo Setup, as evaluate takes it).
        config: control step, action scale, limits.
        num: B, the number of snakes.
        nthread: rollout threads (0 or 1: in the calling thread).

    Raises:
        ParameterError: for a Setup off MuJoCo or a bad ``num``.
    """

    def __init__(self, setup: Setup, config: EnvConfig, num: int, *, nthread: int = 0) -> None:
        self.setup, self.config = check_setup(setup), config
        if not (isinstance(num, int) and num >= 1):
            raise ParameterError(f"num must be an int >= 1, got {num!r}")
        s = setup
        base = compiled_model(s.robot, s.model_ground, s.controller, s.sim.integrator)
        self.n = s.robot.n_links
        self.lay = Layout(base, self.n)
        self.K, dt = config.physics_steps(s.make_backend().max_step())
        model = copy.copy(base)
        model.opt.timestep = dt
        if config.action == "torque":
            model.actuator_gainprm[self.lay.kp_ctrl, 0] = 1.0
            model.actuator_biasprm[self.lay.kp_ctrl] = 0.0
            model.actuator_gainprm[self.lay.kd_ctrl] = 0.0
            model.actuator_biasprm[self.lay.kd_ctrl] = 0.0
        self.model, self.dt, self.num = model, dt, num
        self.nthread = nthread if nthread > 1 else 0
        self._pool = rollout.Rollout(nthread=self.nthread)
        self._datas = [mujoco.MjData(model) for _ in range(max(self.nthread, 1))]
        self._act0 = 1 + model.nq + model.nv  # FULLPHYSICS: time, qpos, qvel, act, ...
        self._q = {name: int(model.joint(name).qposadr[0]) for name in ("root_x", "root_y",
                                                                         "root_yaw")}
        self._v = {name: int(model.joint(name).dofadr[0]) for name in ("root_x", "root_y",
                                                                       "root_yaw")}
        self._jq = np.array([model.joint(f"joint{j}").qposadr[0] for j in range(self.n - 1)])
        self._jv = np.array([model.joint(f"joint{j}").dofadr[0] for j in range(self.n - 1)])
        self.avg = cumulative_matrix(self.n).mean(axis=0)  # mean link angle = yaw + avg . phi
        self.nstate = mujoco.mj_stateSize(model, STATE_SPEC)
        self.state = np.tile(self.rest_state(np.zeros((1, self.n - 1))), (num, 1))
        self._buffers: dict[int, tuple] = {}  # b -> the rollout's inputs and outputs for b snakes

    # --- states ---------------------------------------------------------------------------

    def rest_state(self, phi: np.ndarray) -> np.ndarray:
        """(b, nstate) states at rest in the pose ``phi`` (b, n-1) rad, reference on the pose.

        The mean link angle is 0 and the CoM at the origin; on the ``coulomb`` ground the
        chain lies on the floor at its rest height.
        """
        phi = np.atleast_2d(np.asarray(phi, dtype=float))
        # A gait of zero amplitude is the straight chain; the pose is put in below.
        y0 = cold_start(np.tile([0.0, 0.0, 1.0], (len(phi), 1)), self.setup.robot)
        states = initial_mujoco_state(self.model, y0, np.tile([0.0, 0.0, 1.0], (len(phi), 1)),
                                      self.setup.robot)
        theta = link_angles(phi, np.zeros(len(phi)))
        theta -= theta.mean(axis=1, keepdims=True)
        x, y = centred_positions(theta, self.setup.robot.half_length)
        q = 1  # qpos starts after the time
        states[:, q + self._q["root_x"]], states[:, q + self._q["root_y"]] = x[:, 0], y[:, 0]
        states[:, q + self._q["root_yaw"]] = theta[:, 0]
        states[:, q + self._jq] = phi
        states[:, self._act0 + self.lay.kp_act] = phi if self.config.action == "reference" else 0
        states[:, self._act0 + self.lay.kd_act] = 0.0
        return states

    def gait_state(self, gait: np.ndarray) -> np.ndarray:
        """(1, nstate) the start of ``gait`` (alpha rad, beta rad, omega rad/s) evaluate uses.

        With ``sim.warm_start`` that is the PD loop's periodic orbit at t = 0, references on it
        (with the ``torque`` action no torque until the first step).
        """
        G = as_gait_array(np.asarray(gait, dtype=float).reshape(1, 3))
        start = self.setup.make_backend().start(G)
        state = initial_mujoco_state(self.model, start.state, G, self.setup.robot)
        if self.config.action == "torque":
            state[:, self._act0 + self.lay.kp_act] = state[:, self._act0 + self.lay.kd_act] = 0
        return state

    def set_state(self, rows: np.ndarray, states: np.ndarray) -> None:
        """Put ``states`` (b, nstate) into the snakes ``rows`` (b,)."""
        self.state[rows] = states

    def time(self) -> np.ndarray:
        """(B,) s, each snake's simulated time."""
        return self.state[:, 0].copy()

    # --- stepping -------------------------------------------------------------------------

    def step(self, action: np.ndarray, rows: np.ndarray | None = None) -> StepResult:
        """Advance the snakes ``rows`` (default all) by one control step under ``action``.

        Args:
            action: (b, n-1) in [-1, 1] (clipped): reference angles / ``max_angle`` or
                torques / ``max_torque``.
            rows: (b,) which snakes; default all B.

        Returns:
            The step's :class:`StepResult` for those snakes.
        """
        rows = np.arange(self.num) if rows is None else np.asarray(rows)
        a = np.clip(np.asarray(action, dtype=float).reshape(len(rows), self.n - 1), -1.0, 1.0)
        start = self.state[rows]
        kp, kd = self._act0 + self.lay.kp_act, self._act0 + self.lay.kd_act
        models, ctrl, st, sd = self._buffers_for(len(rows))
        if self.config.action == "reference":
            rate = (a * self.config.max_angle - start[:, kp]) / self.config.control_dt
            start[:, kd] = rate
            ctrl[:, :, self.lay.kp_ctrl] = rate[:, None, :]
        else:
            start[:, kp] = a * self.config.max_torque
            start[:, kd] = 0.0
        t0 = start[:, 0].copy()
        # Shapes and types are fixed here, so the rollout's own checks are skipped.
        self._pool.rollout(models, self._datas, start, ctrl, nstep=self.K, state=st,
                           sensordata=sd, skip_checks=True)
        end = st[:, -1].copy()
        self.state[rows] = end
        return self._measure(t0, end, st, sd)

    def _buffers_for(self, b: int) -> tuple:
        """The rollout's model list, controls (b, K, nu), states and sensor data for b snakes."""
        if b not in self._buffers:
            m = self.model
            self._buffers[b] = ([m] * b, np.zeros((b, self.K, m.nu)),
                                np.empty((b, self.K, self.nstate)),
                                np.empty((b, self.K, m.nsensordata)))
        return self._buffers[b]

    def _measure(self, t0, end, st, sd) -> StepResult:
        lay = self.lay
        torque = sd[:, :, lay.kp_torque] + sd[:, :, lay.kd_torque]
        power = (torque * sd[:, :, lay.phi_dot]).sum(-1).mean(-1)
        heading = sd[:, :, lay.yaw] + sd[:, :, lay.phi] @ self.avg
        vel = sd[:, :, lay.com_vel]
        c, s = np.cos(heading), np.sin(heading)
        speed = (c * vel[..., 0] + s * vel[..., 1]).mean(-1)
        lateral = (c * vel[..., 1] - s * vel[..., 0]).mean(-1)
        dissipated = np.full(len(end), np.nan)
        if lay.friction_frc.size:
            dissipated = -np.einsum("bki,bki->b", sd[:, :, lay.friction_frc],
                                    sd[:, :, lay.friction_vel]) / self.K
        time_ok = np.isclose(end[:, 0], t0 + self.K * self.dt, rtol=1e-9, atol=1e-9)
        diverged = (~time_ok | ~np.isfinite(st).all(axis=(1, 2)) | ~np.isfinite(power)
                    | (np.hypot(vel[..., 0], vel[..., 1]).max(-1) > self.config.max_speed))
        if lay.contact_found.size:  # a link off the floor breaks the Coulomb model's premise
            diverged |= (sd[:, :, lay.contact_found] < 0.5).any(axis=(1, 2))
        return StepResult(power, speed, lateral, dissipated, diverged)

    # --- what the environments read --------------------------------------------------------

    def kinematics(self, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The planar state of the snakes ``rows`` from qpos and qvel (no MuJoCo call).

        Returns:
            dict of arrays: ``phi`` (b, n-1) rad, ``phi_dot`` (b, n-1) rad/s, ``head``
            (b,) rad (the head's angle: the last link, the one the snake travels toward),
            ``heading`` (b,) rad (mean link angle), ``com`` (b, 2) m, ``com_vel`` (b, 2)
            m/s (world frame), ``body_vel`` (b, 3): the CoM velocity along and across the
            body heading (m/s) and the heading's rate (rad/s), ``reference`` (b, n-1) rad
            (the ``kp`` activations; torques in N m with the ``torque`` action).
        """
        st = self.state if rows is None else self.state[rows]
        q, v = 1, 1 + self.model.nq
        l = self.setup.robot.half_length
        phi, phi_dot = st[:, q + self._jq], st[:, v + self._jv]
        head, head_rate = st[:, q + self._q["root_yaw"]], st[:, v + self._v["root_yaw"]]
        theta = link_angles(phi, head)
        theta_dot = link_angles(phi_dot, head_rate)
        x, y = centred_positions(theta, l)
        # Link 0's centre minus its offset from the CoM; velocities by the chain rule.
        com = np.stack([st[:, q + self._q["root_x"]] - x[:, 0],
                        st[:, q + self._q["root_y"]] - y[:, 0]], axis=1)
        xd = np.cumsum(np.concatenate([np.zeros((len(st), 1)), -l * (
            np.sin(theta[:, :-1]) * theta_dot[:, :-1] + np.sin(theta[:, 1:]) * theta_dot[:, 1:])],
            axis=1), axis=1)
        yd = np.cumsum(np.concatenate([np.zeros((len(st), 1)), l * (
            np.cos(theta[:, :-1]) * theta_dot[:, :-1] + np.cos(theta[:, 1:]) * theta_dot[:, 1:])],
            axis=1), axis=1)
        com_vel = np.stack([st[:, v + self._v["root_x"]] + xd.mean(1) - xd[:, 0],
                            st[:, v + self._v["root_y"]] + yd.mean(1) - yd[:, 0]], axis=1)
        heading = theta.mean(axis=1)
        c, s = np.cos(heading), np.sin(heading)
        body = np.stack([c * com_vel[:, 0] + s * com_vel[:, 1],
                         c * com_vel[:, 1] - s * com_vel[:, 0], theta_dot.mean(axis=1)], axis=1)
        return {"phi": phi, "phi_dot": phi_dot, "head": theta[:, -1], "heading": heading,
                "com": com, "com_vel": com_vel, "body_vel": body,
                "reference": st[:, self._act0 + self.lay.kp_act]}

    def ground_forces(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(b, n, 2) N, the ground's force on each link along and across it (link frame).

        From the friction sensors on the ``viscous`` ground and from MuJoCo's contact forces
        on the others, at the end of the last control step.
        """
        rows = np.arange(self.num) if rows is None else np.asarray(rows)
        out = np.zeros((len(rows), self.n, 2))
        data = self._datas[0]
        for i, b in enumerate(rows):
            mujoco.mj_setState(self.model, data, self.state[b], STATE_SPEC)
            mujoco.mj_forward(self.model, data)
            out[i] = link_frame_forces(self.model, data, self.n)
        return out

    def close(self) -> None:
        """Stop the rollout's threads (a closed batch cannot step)."""
        self._pool.close()

    def render_state(self, row: int) -> np.ndarray:
        """(nstate,) the state of snake ``row`` as the base model draws it."""
        return self.state[row].copy()


def link_frame_forces(model: mujoco.MjModel, data: mujoco.MjData, n: int) -> np.ndarray:
    """(n, 2) N, the ground's force on each link in its own frame (x along the link).

    Sums MuJoCo's contact forces per link body and the viscous ground's friction
    actuators (their force acts along their gear axis, in the link frame).
    """
    world = np.zeros((n, 3))
    force = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        mujoco.mj_contactForce(model, data, i, force)
        f = c.frame.reshape(3, 3).T @ force[:3]  # contact frame -> world, on geom2
        for geom, sign in ((c.geom2, 1.0), (c.geom1, -1.0)):
            link = int(model.geom_bodyid[geom]) - 1
            if 0 <= link < n:
                world[link] += sign * f
    out = np.zeros((n, 2))
    for i in range(n):
        R = data.xmat[model.body(f"link{i}").id].reshape(3, 3)
        out[i] = (R.T @ world[i])[:2]
        for tag, axis in (("t", 0), ("n", 1)):
            name = f"friction{i}_{tag}"
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) >= 0:
                out[i, axis] += data.actuator_force[model.actuator(name).id]
    return out
