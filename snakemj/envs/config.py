"""What an environment step is: :class:`EnvConfig` (control step, action scale, reward weight).

The model itself (robot, controller, ground, friction case, integrator) is the
:class:`~snakemj.engine.setup.Setup` that :func:`~snakemj.engine.evaluate.evaluate` uses;
this dataclass holds only what the learning interface adds on top of it.
"""

from __future__ import annotations

import dataclasses
import math

from snakemj.params import ParameterError

ACTIONS: tuple[str, ...] = ("reference", "torque")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The learning interface to one Setup.

    Attributes:
        control_dt: s, one environment step: a whole number of physics steps, each the
            largest that divides it and is no longer than the Setup's largest step (its backend's
            ``max_step()``: ``sim.max_timestep``, less on the ``coulomb`` ground).
        action: ``reference`` (the joints' reference angles, scaled by ``max_angle``) or
            ``torque`` (the joint torques, scaled by ``max_torque``; no PD loop).
        max_angle: rad, joint reference angle at action +-1.
        max_torque: N m, joint torque at action +-1 (``torque`` action only).
        power_weight: (m/s)/W, reward = forward speed - power_weight * mean input power.
        horizon: s, simulated time after which an episode is truncated.
        contact_forces: add the ground's force on every link (link frame) to the observation.
        reset_noise: rad, half-width of the uniform noise on the joint angles at reset.
        max_speed: m/s, a CoM speed above this is divergence (``terminated``).

    Raises:
        ParameterError: for a value out of its range, naming the range.
    """

    control_dt: float = 0.02  # s
    action: str = "reference"
    max_angle: float = math.pi / 2  # rad
    max_torque: float = 50.0  # N m
    power_weight: float = 0.1  # (m/s)/W
    horizon: float = 20.0  # s
    contact_forces: bool = False
    reset_noise: float = 0.0  # rad
    max_speed: float = 100.0  # m/s

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ParameterError(f"action must be one of {', '.join(ACTIONS)}, got {self.action!r}")
        for name in ("control_dt", "max_angle", "max_torque", "horizon", "max_speed"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("power_weight", "reset_noise"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.horizon < self.control_dt:
            raise ParameterError(f"horizon ({self.horizon} s) must be at least one control "
                                 f"step ({self.control_dt} s)")

    def physics_steps(self, max_dt: float) -> tuple[int, float]:
        """(K, dt): the physics steps of one control step and their length, s (dt <= max_dt)."""
        steps = max(1, math.ceil(self.control_dt / max_dt - 1e-9))
        return steps, self.control_dt / steps
