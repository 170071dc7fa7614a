"""The closed loop's largest step per gait, from an error model of its sampled power.

:func:`timestep_for` gives each gait the largest step that meets ``Simulation.power_rtol``
(docs/measurement.md); the closed-loop backends start their gaits at it.
"""

from __future__ import annotations

import numpy as np

from snakemj.params import Simulation

# The step-sampled input power of the stiff closed loop (RK4) is off by about
# C(omega) (P_peak / P) (dt / 1 ms)^4, relative: u = kp e + kd e' inherits the
# error of the fast PD mode, whose forcing grows with the gait frequency, and a
# gait whose power is mostly reactive (peak >> mean) magnifies it. C(omega) =
# C_max min(1, (omega / omega_c)^2) is the envelope of 240 gaits drawn from the
# report's grid (viscous ground, both friction cases) against 0.25 ms at steps
# of 1-1.75 ms; measured per-omega worst C, from omega = 0.5 to 5 rad/s:
# sliding 1.8e-7 .. 5.6e-5, rolling 2.4e-5 (a 9 deg, 174 deg gait) .. 2.9e-4.
# At 2 ms the dt^4 law fails (up to 7 % on rolling gaits), so
# ``Simulation.max_timestep`` stops at 1.75 ms.
POWER_ERROR_MODEL = {"sliding": (1.0e-4, 2.5), "rolling": (3.5e-4, 1.5)}  # (C_max, omega_c rad/s)


def power_error_coeff(omega: np.ndarray, friction: str) -> np.ndarray:
    """C(omega) of the step error model above, per gait."""
    c_max, omega_c = POWER_ERROR_MODEL[friction]
    return c_max * np.minimum(1.0, (np.asarray(omega, dtype=float) / omega_c) ** 2)


def timestep_for(
    sim: Simulation, reactive_ratio: np.ndarray, omega: np.ndarray, friction: str
) -> np.ndarray:
    """Largest step per gait, s, that meets ``sim.power_rtol`` by the error model above.

    Args:
        reactive_ratio: (B,) peak |power| / mean power on the perfect-tracking orbit.
        omega: (B,) gait frequency, rad/s.
        friction: ``sliding`` or ``rolling`` (each has its own coefficient).

    Returns:
        (B,) steps clipped to [sim.min_timestep, sim.max_timestep].
    """
    ratio = np.where(np.isfinite(reactive_ratio), np.maximum(reactive_ratio, 1.0), 1e12)
    if sim.power_rtol <= 0:
        return np.full(ratio.shape, sim.max_timestep)
    coeff = power_error_coeff(omega, friction)
    dt = 1e-3 * (sim.power_rtol / (coeff * ratio)) ** 0.25
    return np.clip(dt, sim.min_timestep, sim.max_timestep)
