"""Where the MuJoCo backend reads and writes: the indices of a compiled snake model's
actuators, sensors and activations (:class:`Layout`), found by name."""

from __future__ import annotations

import mujoco
import numpy as np

from snakemj.model import coulomb as coulomb_ground


class Layout:
    """Indices of the actuators, sensors and state entries the backend reads."""

    def __init__(self, model: mujoco.MjModel, n: int) -> None:
        def sensor(name: str) -> int:
            return int(model.sensor_adr[model.sensor(name).id])

        self.kp_torque = np.array([sensor(f"kp_torque{j}") for j in range(n - 1)])
        self.kd_torque = np.array([sensor(f"kd_torque{j}") for j in range(n - 1)])
        self.phi = np.array([sensor(f"phi{j}") for j in range(n - 1)])
        self.phi_dot = np.array([sensor(f"phi_dot{j}") for j in range(n - 1)])
        self.com = sensor("com") + np.arange(2)
        self.com_vel = sensor("com_vel") + np.arange(2)
        self.yaw = sensor("yaw")
        self.yaw_rate = sensor("yaw_rate")
        names = [model.actuator(i).name for i in range(model.nu)]
        self.kp_ctrl = np.array([i for i, a in enumerate(names) if a.startswith("kp")])
        self.kd_ctrl = np.array([i for i, a in enumerate(names) if a.startswith("kd")])
        fr = [model.sensor(i).name for i in range(model.nsensor)]
        self.friction_frc = np.array(
            [sensor(s) for s in fr if s.startswith("friction") and s.endswith("_frc")], dtype=int
        )
        self.friction_vel = np.array(
            [sensor(s) for s in fr if s.startswith("friction") and s.endswith("_vel")], dtype=int
        )
        self.kp_act = model.actuator_actadr[self.kp_ctrl]
        self.kd_act = model.actuator_actadr[self.kd_ctrl]
        self.nu = int(model.nu)
        self._dry_columns(model, [s for s in fr if s.startswith("ground")])

    def _dry_columns(self, model: mujoco.MjModel, contacts: list[str]) -> None:
        """The coulomb ground's sensor columns (all empty on the other grounds).

        Per link: the contact's ``found`` flag, its friction force along the first and
        second tangent and torque about the normal (contact frame), the link centre's
        velocity along and across the link and its rate (link frame), and the sign of the
        first tangent along the link axis.
        """
        found = np.array([int(model.sensor_adr[model.sensor(c).id]) for c in contacts],
                         dtype=int)
        self.contact_found = found
        self.friction_t1, self.friction_t2, self.friction_torque = found + 2, found + 3, found + 4
        vel = np.array([int(model.sensor_adr[model.sensor(f"link{i}_vel").id])
                        for i in range(found.size)], dtype=int)
        rate = np.array([int(model.sensor_adr[model.sensor(f"link{i}_rate").id])
                         for i in range(found.size)], dtype=int)
        self.link_vx, self.link_vy, self.link_rate = vel, vel + 1, rate + 2
        self.tangent_sign = coulomb_ground.tangent_signs(model) if found.size else np.zeros(0)

    def controls(self, slope: np.ndarray, slope_dot: np.ndarray) -> np.ndarray:
        """The ctrl array that makes the kp and kd activations follow phi_r and phi_r'.

        Args:
            slope, slope_dot: (..., K, n-1) per-step slopes of phi_r (rad/s) and phi_r'
                (rad/s^2), from :func:`snakemj.physics.gait.reference_slopes`.

        Returns:
            (..., K, nu) controls: the slopes on the kp and kd actuators, zero elsewhere.
        """
        ctrl = np.zeros(slope.shape[:-1] + (self.nu,))
        ctrl[..., self.kp_ctrl] = slope
        ctrl[..., self.kd_ctrl] = slope_dot
        return ctrl
