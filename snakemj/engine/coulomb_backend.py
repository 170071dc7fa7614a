"""The ``analytic`` and ``kinematic`` backends on the ``coulomb`` ground (Coulomb friction).

Coulomb friction (:mod:`snakemj.physics.coulomb`) is not linear in the body velocity,
so the perfect-tracking model has no affine periodic-orbit solve; both backends
are integrated in time by batched fixed-step RK4, each gait's step the largest
that divides its half period and is at most :func:`snakemj.physics.coulomb.max_step`
(and ``sim.max_timestep``), and measured by the same
:class:`~snakemj.engine.measure.CycleMeter` as the other backends.

A body velocity disturbance relaxes at about g mu / |slip| (1/s): Coulomb friction
resists a change of the slip's direction, not of its size. The slip grows with
omega, so at omega = 4 rad/s a half cycle only halves a disturbance, and on the
fastest wide gaits (alpha 60-90 deg, omega 5 rad/s) it keeps 90-95 % of it, so a
run must start on the orbit to be steady within a few cycles. With
``sim.warm_start`` the perfect-tracking orbit is therefore solved first
(:func:`snakemj.engine.coulomb_orbit.kinematic_orbit`: a damped Newton method on the
map of one measured unit, whose fixed point is the periodic orbit: the mirror map of a
half cycle for half-wave symmetric gaits, the map of a whole cycle for gaits with even
harmonics, which are measured over whole cycles), and both backends start on it; without
it they start at rest (:func:`snakemj.engine.analytic_backend.cold_start`).
The symmetric orbit is the one a plain run settles onto: on 488 gaits of the report's
grid (both friction cases) the mirror map's Jacobian there has a spectral radius of at
most 0.952.

The ``kinematic`` backend steps the model in the compiled kernel where it is available
(:func:`snakemj.physics.coulomb.kinematic_rhs` with ``compiled``); the PD loop's start, which
keys the ``analytic`` and ``mujoco`` results, keeps the numpy form. A step's remaining numpy
calls cost about the same for one gait as for a hundred, so the backends want large
batches; docs/performance.md gives the cost per gait in a batch and alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from snakemj.engine.analytic_backend import (
    cold_start,
    measure_rk4,
    observe_closed_loop,
)
from snakemj.engine.coulomb_orbit import (
    _body,
    kinematic_orbit,
    max_steps,
    reduced_state,
    refine_orbit,
)
# The orbit search's start for MuJoCo's coulomb ground, importable beside the backends.
from snakemj.engine.coulomb_orbit import orbit_guess  # noqa: F401
from snakemj.params import Controller, Robot, Simulation
from snakemj.physics import coulomb
from snakemj.physics.analytic import (
    apply,
    chain_matrices,
    full_state_from_kinematic,
)
from snakemj.physics.gait import joint_reference

RETRY_CYCLES = 4.0  # a retried gait's measured cycles, as a multiple of sim.max_cycles


def kinematic_cold_start(gaits: np.ndarray, robot: Robot) -> np.ndarray:
    """(B, 6) perfect-tracking state at t = 0 at rest: as :func:`cold_start`, zero mean rate."""
    _, phi_dot, _ = joint_reference(gaits, 0.0, robot.n_links)
    z = reduced_state(gaits, robot, np.zeros((len(gaits), 3)))
    z[:, 3] = -apply(chain_matrices(robot).T, phi_dot).mean(axis=1)
    return z


def _observe_reduced(z, samples, t, gaits, robot):
    """As :func:`~snakemj.engine.analytic_backend.observe_closed_loop` for the
    perfect-tracking state (no tracking error)."""
    phi, _, _ = joint_reference(gaits, t, robot.n_links)
    heading = z[:, 0] + phi @ chain_matrices(robot).T.mean(axis=0)
    return z[:, 1:3], heading, np.zeros(len(z)), _body(z)


def simulate_kinematic(
    gaits: np.ndarray, robot: Robot, sim: Simulation, v_reg: float = coulomb.V_REG
) -> dict[str, np.ndarray]:
    """The ``kinematic`` backend on the Coulomb ground: perfect tracking, measured in time.

    Starts on :func:`kinematic_orbit` with ``sim.warm_start``, else at rest, and
    measures as ``sim`` says (settling, window, cycles, steady_rtol). With
    ``sim.warm_start``, a gait that is not steady within ``sim.max_cycles`` is tried
    again: its orbit refined (:func:`refine_orbit`) and measured for RETRY_CYCLES times
    as many cycles; only then is it reported not steady.

    Returns:
        :meth:`CycleMeter.results` plus ``orbit_residual`` (B,) m/s (NaN from rest).
    """
    if not sim.warm_start:
        out = _measure_kinematic(gaits, kinematic_cold_start(gaits, robot), robot, sim, v_reg)
        out["orbit_residual"] = np.full(len(gaits), np.nan)
        return out
    xi, residual, _ = kinematic_orbit(gaits, robot, sim, v_reg, compiled=True)
    out = _measure_kinematic(gaits, reduced_state(gaits, robot, xi), robot, sim, v_reg)
    out["orbit_residual"] = residual
    again = np.flatnonzero(~out["steady"] & ~out["failed"])
    if again.size:
        xi, residual = refine_orbit(gaits[again], robot, sim, xi[again], v_reg, compiled=True)
        longer = dataclasses.replace(sim, max_cycles=RETRY_CYCLES * sim.max_cycles)
        redo = _measure_kinematic(gaits[again], reduced_state(gaits[again], robot, xi), robot,
                                  longer, v_reg)
        redo["orbit_residual"] = residual
        for key, value in redo.items():
            out[key][again] = value
    return out


def _measure_kinematic(gaits, z0, robot, sim, v_reg):
    """:func:`measure_rk4` of the perfect-tracking model from z0 (B, 6), compiled."""
    return measure_rk4(gaits, z0,
                       lambda t, z, g: coulomb.kinematic_rhs(t, z, g, robot, v_reg, True),
                       lambda z, s, t, g: _observe_reduced(z, s, t, g, robot), robot, sim,
                       max_steps(gaits, robot, sim, v_reg))


def warm_start(
    gaits: np.ndarray, robot: Robot, sim: Simulation, v_reg: float = coulomb.V_REG
) -> tuple[np.ndarray, np.ndarray]:
    """The closed loop's start on the Coulomb ground, and the reactive power ratio.

    With ``sim.warm_start``: the joints on the reference and the body on the
    perfect-tracking orbit (:func:`kinematic_orbit`); the PD loop's lag (about u / kp,
    decaying at kp / kd) is left to the settling. Else :func:`cold_start`.

    Returns:
        y0 (B, 2n+4) full state at t = 0, and peak |power| / mean power (B,) on the
        orbit (NaN from rest), for the PD loop's step
        (:func:`snakemj.engine.timestep.timestep_for`).
    """
    if not sim.warm_start:
        return cold_start(gaits, robot), np.full(len(gaits), np.nan)
    xi, _, ratio = kinematic_orbit(gaits, robot, sim, v_reg)
    return full_state_from_kinematic(0.0, reduced_state(gaits, robot, xi), gaits, robot), ratio


def simulate_closed_loop(
    gaits: np.ndarray,
    y0: np.ndarray,
    robot: Robot,
    *,
    controller: Controller,
    sim: Simulation,
    max_dt: np.ndarray | None = None,
    v_reg: float = coulomb.V_REG,
) -> dict[str, np.ndarray]:
    """The ``analytic`` backend on the Coulomb ground: eq. 4 under the PD loop, from y0.

    Args:
        y0: (B, 2n+4) state at t = 0 (:func:`warm_start`).
        max_dt: (B,) largest steps, s, capped at the friction's (default ``sim.max_timestep``).

    Returns:
        :meth:`CycleMeter.results`.
    """
    limit = max_steps(gaits, robot, sim, v_reg, closed_loop=True)
    limit = limit if max_dt is None else np.minimum(limit, max_dt)
    return measure_rk4(gaits, y0,
                    lambda t, y, g: coulomb.closed_loop_rhs(t, y, g, robot, controller, v_reg),
                    lambda y, s, t, g: observe_closed_loop(y, s, t, g, robot), robot, sim, limit)
