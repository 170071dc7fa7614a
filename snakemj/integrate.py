"""Time integration of the analytic model: fixed-step batched RK4, solve_ivp, periodic orbits.

* :func:`simulate_closed_loop` advances B gaits at once under the PD controller
  (classical RK4 with per-gait time steps that divide the period exactly) and
  measures them with the same :class:`~snakemj.measure.CycleMeter` as MuJoCo.
* :func:`simulate_ivp` is the tight-tolerance reference: scipy ``solve_ivp``
  (DOP853) one gait at a time, with power and dissipation integrated as extra states.
* :func:`periodic_orbit` finds the perfect-tracking periodic orbit by Newton
  shooting on the three rigid-body velocities; it is the kinematic backend and
  the warm start of the others.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from snakemj.analytic import (
    apply,
    chain_matrices,
    closed_loop_rhs,
    full_state_from_kinematic,
    kinematic_rhs,
    rk4_step,
    split_state,
)
from snakemj.gait import joint_reference
from snakemj.measure import CycleMeter
from snakemj.params import Controller, Robot, Simulation

KINEMATIC_HALF_STEPS = 24  # RK4 steps per half cycle of the perfect-tracking model, at least
KINEMATIC_MAX_DT = 0.02  # s; the friction rate c_n / m is 10 /s (measured: 3e-6 in speed)
WARM_START_HALF_STEPS = 16  # a start only: the closed loop settles from it
WARM_START_MAX_DT = 0.06  # s (measured on 32 grid gaits: results within 5e-5 of a 24/0.04 start, 25 % less CPU)


def cold_start(gaits: np.ndarray, robot: Robot) -> np.ndarray:
    """Full state at t = 0 on the reference, with zero mean link angle and rate, CoM at rest at 0.

    Returns:
        (B, 2n+4) state.
    """
    ch = chain_matrices(robot)
    phi, phi_dot, _ = joint_reference(gaits, 0.0, robot.n_links)
    theta = apply(ch.T, phi)
    theta_dot = apply(ch.T, phi_dot)
    theta -= theta.mean(axis=1, keepdims=True)
    theta_dot -= theta_dot.mean(axis=1, keepdims=True)
    zeros = np.zeros((len(gaits), 2))
    return np.concatenate([theta, zeros, theta_dot, zeros], axis=1)


def _rotate(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)


def _kinematic_dt(
    gaits: np.ndarray, max_dt: float, min_half: int = KINEMATIC_HALF_STEPS
) -> tuple[np.ndarray, np.ndarray]:
    # Step counts come in powers of two times KINEMATIC_HALF_STEPS so that a
    # batch falls into a few large groups that vectorise well.
    period = 2 * np.pi / gaits[:, 2]
    need = np.maximum(period / (2 * max_dt * min_half), 1.0)
    half = (min_half * 2 ** np.ceil(np.log2(need))).astype(int)
    return period / (2 * half), half


def _kinematic_cycle(gaits, z, robot, dt, steps, meter=None):
    """Integrate the perfect-tracking model over `steps` steps (per-gait dt) from t = 0."""
    t = np.zeros(len(gaits))
    n_max = int(steps.max())
    ch = chain_matrices(robot)
    avg = ch.T.mean(axis=0)
    for k in range(n_max):
        live = k < steps
        z_new, samples = rk4_step(lambda tt, zz: kinematic_rhs(tt, zz, gaits, robot), t, z, dt)
        if meter is not None:
            phi, _, _ = joint_reference(gaits, t, robot.n_links)
            meter.add(k, samples["power"][:, None], z[:, None, 1:3],
                      (z[:, 0] + np.einsum('bj,j->b', phi, avg))[:, None], np.zeros((len(gaits), 1)),
                      samples["dissipated"][:, None])
        z = np.where(live[:, None], z_new, z)
        t = np.where(live, t + dt, t)
    return z


def periodic_orbit(
    gaits: np.ndarray,
    robot: Robot,
    *,
    max_dt: float = KINEMATIC_MAX_DT,
    min_half: int = KINEMATIC_HALF_STEPS,
    iterations: int = 5,
    tol: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray]:
    """Perfect-tracking periodic orbit by Newton shooting (batched).

    The unknowns are the body-frame CoM velocity and theta_0' at phase 0; the
    orientation and position are free (the dynamics are invariant under planar
    rotations and translations). The Jacobian is built once by forward
    differences and reused (chord Newton): the map is nearly linear in the
    velocities, so the residual still falls by orders of magnitude per cycle.
    Gaits are grouped by step count so that no gait waits for a slower one.

    Args:
        max_dt: largest RK4 step, s. min_half: fewest steps per half cycle.

    Returns:
        z0: (B, 6) reduced state (theta_0, w, theta_0', w') at t = 0 on the orbit,
        with w = 0 and zero mean link angle.
        residual: (B,) final max |P(v) - v| in body-frame velocities (m/s, rad/s).
    """
    dt, half = _kinematic_dt(gaits, max_dt, min_half)
    z0 = np.empty((len(gaits), 6))
    residual = np.empty(len(gaits))
    for steps in np.unique(half):
        idx = np.flatnonzero(half == steps)
        z0[idx], residual[idx] = _shoot_group(gaits[idx], robot, dt[idx], 2 * steps, iterations, tol)
    return z0, residual


def _shoot_group(gaits, robot, dt, steps, iterations, tol):
    B = len(gaits)
    ch = chain_matrices(robot)
    phi0, _, _ = joint_reference(gaits, 0.0, robot.n_links)
    theta0 = -apply(ch.T, phi0).mean(axis=1)
    x = np.zeros((B, 3))  # body-frame CoM velocity (vx, vy) and theta_0'
    eps = 1e-6

    def shoot(x_b: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Residual P(x) - x for rows x_b belonging to gaits idx."""
        th0 = theta0[idx]
        z = np.column_stack([th0, np.zeros((len(x_b), 2)), x_b[:, 2], _rotate(x_b[:, :2], th0)])
        zT = _kinematic_cycle(gaits[idx], z, robot, dt[idx], np.full(len(x_b), steps))
        return np.column_stack([_rotate(zT[:, 4:6], -zT[:, 0]), zT[:, 3]]) - x_b

    probes = [x] + [x + eps * np.eye(3)[i] for i in range(3)]
    r_all = shoot(np.concatenate(probes), np.tile(np.arange(B), 4))
    r0 = r_all[:B]
    J = np.stack([(r_all[(i + 1) * B:(i + 2) * B] - r0) / eps for i in range(3)], axis=2)
    residual = np.abs(r0).max(axis=1)
    # Converged gaits are frozen, so a gait's orbit does not depend on its batch.
    for _ in range(iterations):
        live = residual >= tol
        if not live.any():
            break
        x[live] = x[live] - np.linalg.solve(J[live], r0[live][..., None])[..., 0]
        r_live = shoot(x[live], np.flatnonzero(live))
        r0[live] = r_live
        residual[live] = np.abs(r_live).max(axis=1)
    z0 = np.column_stack([theta0, np.zeros((B, 2)), x[:, 2], _rotate(x[:, :2], theta0)])
    return z0, residual


def kinematic_cycle_results(
    gaits: np.ndarray,
    robot: Robot,
    *,
    max_dt: float = KINEMATIC_MAX_DT,
    min_half: int = KINEMATIC_HALF_STEPS,
    tol: float = 1e-9,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Periodic orbit of the perfect-tracking model and one measured cycle on it.

    Returns:
        z0 (B, 6) orbit state at t = 0, and the :meth:`CycleMeter.results` dict
        plus ``orbit_residual`` (B,).
    """
    z0, residual = periodic_orbit(gaits, robot, max_dt=max_dt, min_half=min_half, tol=tol)
    dt, half = _kinematic_dt(gaits, max_dt, min_half)
    meter = CycleMeter(np.zeros(len(gaits), int), half, dt, min_cycles=1, max_cycles=1, rtol=1.0)
    _kinematic_cycle(gaits, z0, robot, dt, 2 * half + 1, meter)
    out = meter.results()
    out["steady"] = residual < 1e-6
    out["orbit_residual"] = residual
    return z0, out


def warm_start(gaits: np.ndarray, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """Start on the perfect-tracking periodic orbit.

    Returns:
        y0: (B, 2n+4) full state at t = 0.
        reactive_ratio: (B,) peak |input power| / mean input power on that orbit,
        which sets how finely the stiff closed loop must be stepped.
    """
    z0, out = kinematic_cycle_results(gaits, robot, max_dt=WARM_START_MAX_DT,
                                      min_half=WARM_START_HALF_STEPS, tol=1e-7)
    ratio = out["peak_power"] / np.maximum(np.abs(out["power"]), 1e-300)
    return full_state_from_kinematic(0.0, z0, gaits, robot), ratio


def simulate_kinematic(gaits: np.ndarray, robot: Robot) -> dict[str, np.ndarray]:
    """Perfect-tracking backend: one measured cycle on the periodic orbit.

    Returns:
        :meth:`CycleMeter.results` dict plus ``orbit_residual`` (B,).
    """
    return kinematic_cycle_results(gaits, robot)[1]


def step_plan(
    gaits: np.ndarray, sim: Simulation, max_dt: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-gait time step (the largest <= max_dt dividing T/2 exactly), half-cycle and settle steps.

    Args:
        max_dt: (B,) largest step per gait, s (default ``sim.timestep`` for all).

    Returns:
        dt (B,) s, half (B,) steps per half cycle, settle (B,) steps before measuring.
    """
    period = 2 * np.pi / gaits[:, 2]
    limit = np.full(len(gaits), sim.timestep) if max_dt is None else np.asarray(max_dt)
    half = np.ceil(period / (2 * limit)).astype(np.int64)
    dt = period / (2 * half)
    settle = np.ceil(sim.settle_time / dt).astype(np.int64)
    return dt, half, settle


def simulate_closed_loop(
    gaits: np.ndarray,
    y0: np.ndarray,
    robot: Robot,
    *,
    controller: Controller,
    sim: Simulation,
    max_dt: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Analytic model under the PD controller, batched fixed-step RK4, measured like MuJoCo.

    Args:
        max_dt: (B,) largest step per gait, s (default ``sim.timestep``).
    """
    n = robot.n_links
    dt, half, settle = step_plan(gaits, sim, max_dt)
    meter = CycleMeter(settle, half, dt, min_cycles=sim.min_cycles, max_cycles=sim.max_cycles,
                       rtol=sim.steady_rtol)
    y = y0.copy()
    t = np.zeros(len(gaits))
    k = 0
    active = np.arange(len(gaits))
    while active.size:
        g = gaits[active]
        y_new, s = rk4_step(lambda tt, yy: closed_loop_rhs(tt, yy, g, robot, controller),
                            t[active], y[active], dt[active])
        theta, w, _, _ = split_state(y[active], n)
        heading = theta.mean(axis=1)
        meter.add(k, s["power"][:, None], w[:, None, :], heading[:, None],
                  np.abs(s["phi_error"]).max(1)[:, None], s["dissipated"][:, None], rows=active)
        y[active] = y_new
        t[active] += dt[active]
        k += 1
        active = np.flatnonzero(~meter.done)
    return meter.results()


def simulate_ivp(
    gait: np.ndarray,
    y0: np.ndarray,
    robot: Robot,
    *,
    controller: Controller,
    t_measure: float,
    cycles: int = 1,
    rtol: float = 1e-10,
    atol: float = 1e-10,
) -> dict[str, float]:
    """Tight-tolerance reference for one gait: solve_ivp (DOP853) on the PD closed loop.

    Integrates from t = 0 to t_measure + cycles T, with the input power, the
    dissipation and cos/sin of the mean link angle as extra states (their time
    integrals), and measures over [t_measure, t_measure + cycles T].

    Args:
        gait: (3,) gait. y0: (2n+4,) initial state at t = 0.

    Returns:
        dict with ``power`` W, ``dissipated`` W, ``speed`` m/s (signed |dw|/T along
        the mean body heading, as in :class:`CycleMeter`), ``vx``, ``vy`` m/s, and
        ``y_end`` final state.
    """
    n = robot.n_links
    g = np.asarray(gait, dtype=float)[None, :]
    T = 2 * math.pi / g[0, 2]
    extra = 4  # power, dissipation, cos and sin of the mean link angle

    def rhs(t, yy):
        y_dot, s = closed_loop_rhs(t, yy[None, :-extra], g, robot, controller)
        psi = np.mean(yy[:n])
        return np.concatenate([y_dot[0], s["power"], s["dissipated"], [np.cos(psi), np.sin(psi)]])

    y_start = np.concatenate([y0, np.zeros(extra)])
    sol1 = solve_ivp(rhs, (0.0, t_measure), y_start, method="DOP853", rtol=rtol, atol=atol)
    ya = sol1.y[:, -1].copy()
    ya[-extra:] = 0.0
    t_end = t_measure + cycles * T
    sol2 = solve_ivp(rhs, (t_measure, t_end), ya, method="DOP853", rtol=rtol, atol=atol)
    yb = sol2.y[:, -1]
    disp = yb[n:n + 2] - ya[n:n + 2]
    along = disp @ yb[-2:]
    dist = float(np.hypot(*disp))
    span = cycles * T
    return {
        "power": yb[-4] / span,
        "dissipated": yb[-3] / span,
        "speed": (dist if along >= 0 else -dist) / span,
        "vx": disp[0] / span,
        "vy": disp[1] / span,
        "y_end": yb[:-extra],
    }
