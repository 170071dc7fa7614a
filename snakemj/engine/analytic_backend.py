"""Time integration of the analytic model: fixed-step batched RK4, solve_ivp, periodic orbits.

* :func:`simulate_closed_loop` advances B gaits at once under the PD controller
  (classical RK4 with per-gait time steps that divide the period exactly) and
  measures them with the same :class:`~snakemj.engine.measure.CycleMeter` as MuJoCo.
* :func:`simulate_ivp` is the tight-tolerance reference: scipy ``solve_ivp``
  (DOP853) one gait at a time, with power and dissipation integrated as extra states.
* :func:`kinematic_cycle_results` measures the perfect-tracking periodic orbit
  (:func:`snakemj.physics.orbit.periodic_orbit`); it is the kinematic backend, and the
  orbit is the warm start of the others. :func:`integrate_kinematic` integrates that model
  directly.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from snakemj.engine.measure import CycleMeter, body_velocity, measure_cycle, measure_unit
from snakemj.engine.timings import stage
from snakemj.params import Controller, Robot, Simulation
from snakemj.physics import orbit
from snakemj.physics.analytic import (
    apply,
    chain_matrices,
    closed_loop_rhs,
    full_state_from_kinematic,
    kinematic_rhs,
    rk4_step,
    split_state,
)
from snakemj.physics.gait import joint_reference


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


def integrate_kinematic(gaits, z, robot, dt, steps, meter=None):
    """Integrate the eq. 4 perfect-tracking model directly: ``steps`` (B,) RK4 steps of dt (B,) from t = 0.

    The independent check of :mod:`snakemj.physics.orbit` (which integrates the reduced
    3-state form); optionally feeds every step's samples to a CycleMeter.

    Returns:
        the (B, 6) reduced state (theta_0, w, theta_0', w') after each gait's steps.
    """
    t = np.zeros(len(gaits))
    ch = chain_matrices(robot)
    avg = ch.T.mean(axis=0)
    for k in range(int(steps.max())):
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


def kinematic_cycle_results(
    gaits: np.ndarray, robot: Robot, **options
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Periodic orbit of the perfect-tracking model and one measured cycle on it.

    Returns:
        z0 (B, 6) orbit state at t = 0, and the :meth:`CycleMeter.results` dict
        plus ``orbit_residual`` (B,), ``lag`` and ``lag_rate`` (B, n-1);
        ``steady`` means the orbit closed within 1e-6.
    """
    with stage("periodic orbit"):
        out = orbit.periodic_orbit(gaits, robot, measure=measure_cycle, **options)
    z0, residual = out.pop("z0"), out.pop("residual")
    out["steady"] = out["steady"] & (residual < 1e-6)
    out["orbit_residual"] = residual
    return z0, out


def warm_start(
    gaits: np.ndarray, robot: Robot, controller: Controller | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Start on the periodic orbit of the PD loop (of perfect tracking without a controller).

    With a controller the joints start on the reference minus the loop's periodic
    lag (:func:`snakemj.physics.orbit.joint_lag`) and the body on the orbit of that
    lagging shape, which matches the closed loop's steady state to ~1e-5 in speed
    instead of ~1e-3; its slow relaxation (c_t / m = 0.1 /s) would otherwise take
    many cycles to fade.

    Returns:
        y0: (B, 2n+4) full state at t = 0.
        reactive_ratio: (B,) peak |input power| / mean input power on that orbit
        (peak over the orbit's samples), which sets how finely the stiff closed
        loop must be stepped.
    """
    z0, out = kinematic_cycle_results(gaits, robot, controller=controller)
    ratio = out["peak_power"] / np.maximum(np.abs(out["power"]), 1e-300)
    y0 = full_state_from_kinematic(0.0, z0, gaits, robot, lag=(out["lag"], out["lag_rate"]))
    return y0, ratio


def simulate_kinematic(gaits: np.ndarray, robot: Robot) -> dict[str, np.ndarray]:
    """Perfect-tracking backend: one measured cycle on the periodic orbit.

    Returns:
        :meth:`CycleMeter.results` dict plus ``orbit_residual`` (B,).
    """
    return kinematic_cycle_results(gaits, robot)[1]


def step_plan(
    gaits: np.ndarray, sim: Simulation, max_dt: np.ndarray | None = None, *,
    unit: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-gait time step (the largest <= max_dt dividing T/2 exactly), half-cycle and settle steps.

    Args:
        max_dt: (B,) largest step per gait, s (default ``sim.max_timestep`` for all).
        unit: cycles per measured unit (:func:`~snakemj.engine.measure.measure_unit`):
            with 1 the step divides T, and ``half`` counts the steps of a whole cycle.

    Returns:
        dt (B,) s, half (B,) steps per half cycle (per unit), settle (B,) steps before
        measuring.
    """
    period = 2 * np.pi / gaits[:, 2]
    limit = np.full(len(gaits), sim.max_timestep) if max_dt is None else np.asarray(max_dt)
    if unit == 0.5:
        half = np.ceil(period / (2 * limit)).astype(np.int64)
        dt = period / (2 * half)
    else:
        half = np.ceil(period * unit / limit).astype(np.int64)
        dt = period * unit / half
    settle = np.ceil(sim.settle_time / dt).astype(np.int64)
    if unit != 0.5:
        # Whole cycles: a gait without the mirror symmetry may turn, and then its chord over
        # a cycle depends on the phase it starts at; every backend measures from phase 0.
        # Rounded down: a settling shorter than a cycle is left to the steady test, which
        # compares whole cycles from phase 0 (the warm start is already on the orbit).
        settle = (settle // half) * half
    return dt, half, settle


def observe_closed_loop(y: np.ndarray, samples: dict, t: np.ndarray, gaits: np.ndarray,
                        robot: Robot) -> tuple[np.ndarray, ...]:
    """CoM (b, 2), heading (b,), tracking error (b,) and body velocity xi (b, 3) of full states."""
    theta, w, theta_dot, w_dot = split_state(y, robot.n_links)
    body = body_velocity(w_dot, theta[:, 0], theta_dot[:, 0])
    return w, theta.mean(axis=1), np.abs(samples["phi_error"]).max(axis=1), body


def measure_rk4(gaits: np.ndarray, y0: np.ndarray, rhs, observe, robot: Robot, sim: Simulation,
                max_dt: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Batched fixed-step RK4 from t = 0 fed to a CycleMeter until each gait is done.

    Args:
        gaits: (B, 3). y0: (B, k) state at t = 0. rhs(t, y, gaits) -> (y', samples), the
            samples holding ``power`` and ``dissipated`` (W). observe(y, samples, t, gaits) ->
            (com, heading, error, body) at each step. max_dt: (B,) largest steps, s
            (default ``sim.max_timestep``).

    Returns:
        :meth:`CycleMeter.results`.
    """
    unit = measure_unit(gaits, robot.n_links)
    dt, half, settle = step_plan(gaits, sim, max_dt, unit=unit)
    meter = CycleMeter(settle, half, dt, min_cycles=sim.min_cycles, max_cycles=sim.max_cycles,
                       rtol=sim.steady_rtol, window=sim.window, lever=robot.half_length,
                       unit_cycles=unit)
    y, t, k = y0.copy(), np.zeros(len(gaits)), 0
    active = np.arange(len(gaits))
    while active.size:
        g = gaits[active]
        y_new, s = rk4_step(lambda tt, yy, g=g: rhs(tt, yy, g), t[active], y[active],
                            dt[active])
        com, heading, error, body = observe(y[active], s, t[active], g)
        meter.add(k, s["power"][:, None], com[:, None, :], heading[:, None], error[:, None],
                  s["dissipated"][:, None], rows=active, body=body[:, None])
        y[active] = y_new
        t[active] += dt[active]
        k += 1
        active = np.flatnonzero(~meter.done)
    return meter.results()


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
        max_dt: (B,) largest step per gait, s (default ``sim.max_timestep``).
    """
    return measure_rk4(gaits, y0, lambda t, y, g: closed_loop_rhs(t, y, g, robot, controller),
                       lambda y, s, t, g: observe_closed_loop(y, s, t, g, robot), robot, sim,
                       max_dt)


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
