"""The serpenoid gait as a policy: the baseline every learned gait is compared with."""

from __future__ import annotations

import numpy as np

from snakemj.envs.config import EnvConfig
from snakemj.params import ParameterError
from snakemj.physics.gait import as_gait_array, joint_reference


class SerpenoidPolicy:
    """Plays phi_i = alpha sin(omega t + (i-1) beta) (eq. 20) through an environment.

    The action of the step that starts at time t is the reference at its end,
    phi_r(t + control_dt) / max_angle: the environment's piecewise-linear reference then
    passes through the gait's reference at every control step.

    Args:
        gait: (alpha rad, beta rad, omega rad/s), a :class:`~snakemj.params.Gait` or (3,).
        n_links: n.
        config: the environment's :class:`EnvConfig` (``reference`` action).

    Raises:
        ParameterError: for a bad gait, a torque action, or an amplitude above ``max_angle``.
    """

    def __init__(self, gait, *, n_links: int, config: EnvConfig) -> None:
        self.gait = as_gait_array(gait if not isinstance(gait, (tuple, list))
                                  else np.asarray(gait, dtype=float))[:1]
        if config.action != "reference":
            raise ParameterError("the serpenoid policy sets reference angles: "
                                 f"use action='reference', got {config.action!r}")
        if self.gait[0, 0] > config.max_angle:
            raise ParameterError(f"alpha ({self.gait[0, 0]:.4g} rad) exceeds max_angle "
                                 f"({config.max_angle:.4g} rad)")
        self.n, self.config = n_links, config

    def __call__(self, time: float | np.ndarray) -> np.ndarray:
        """(n-1,) action for a step starting at ``time`` s, or (b, n-1) for (b,) times."""
        t = np.asarray(time, dtype=float)
        G = np.repeat(self.gait, max(t.size, 1), axis=0)
        phi, _, _ = joint_reference(G, t.reshape(-1) + self.config.control_dt, self.n)
        action = (phi / self.config.max_angle).astype(np.float32)
        return action[0] if t.ndim == 0 else action
