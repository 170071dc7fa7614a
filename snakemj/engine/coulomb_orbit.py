"""The perfect-tracking model's periodic orbit on the ``coulomb`` ground.

The orbit is the fixed point of the map of one measured unit
(:func:`snakemj.engine.measure.measure_unit`). For a half-wave symmetric gait the unit is
half a cycle and the map mirrors: started from the body velocity xi at t = 0, the run's xi
at T/2, mirrored, is xi again, F(xi) = MIRROR xi(T/2) - xi, whose fixed point is the
symmetric orbit. A gait with even harmonics has no mirror image half a cycle on; its unit is
the whole cycle and its map F(xi) = xi(T) - xi (:func:`snakemj.engine.measure.unit_mirror`
gives either map's factor). A batch shares one unit, as its measurement does.

:func:`kinematic_orbit` solves it by a damped Newton method (:func:`damped_newton`), a coarse
solve first and then one on the model's own law; :func:`refine_orbit` solves again a gait
whose first solve fell short; :func:`orbit_guess` is a cheaper, coarser solve (Broyden's
method, :func:`_broyden`) that starts MuJoCo's own search
(:mod:`snakemj.engine.mujoco_coulomb_orbit`), which also takes :func:`broyden_update` from
here. Each unit is the perfect-tracking model integrated by batched fixed-step RK4
(:func:`_half_map`). The backends that start on the orbit and measure from it are in
:mod:`snakemj.engine.coulomb_backend`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from snakemj.engine.analytic_backend import step_plan
from snakemj.engine.measure import body_velocity, measure_unit, unit_mirror
from snakemj.params import Robot, Simulation
from snakemj.physics import coulomb, orbit
from snakemj.physics.analytic import (
    apply,
    chain_matrices,
    full_state_from_kinematic,
    rk4_step,
)
from snakemj.physics.gait import joint_reference

ORBIT_ITERATIONS = 16  # damped Newton steps at most per orbit solve
DESCENT = 1.0e-4  # the fall of |F| a damped step must give, per unit of its length
MIN_DAMPING = 1.0 / 16.0  # below this step length a Newton step gives way to a plain unit's run
RETRY_ITERATIONS = 32  # Newton steps at most of a retried gait's orbit (simulate_kinematic)
ORBIT_TOL = 0.1  # orbit solved to ORBIT_TOL * steady_rtol of the body speed
COARSE_FACTOR = 10.0  # the first solve's v_reg, as a multiple of the model's
COARSE_STEPS = 64  # RK4 steps per half cycle at least in the first solve
COARSE_TOL = 1.0e-4  # the first solve's tolerance, relative to the body speed
# orbit_guess's solve: the MuJoCo ground's orbit lies a few per cent from this model's, so
# a coarser law and step than the COARSE solve's start MuJoCo's search as well, for less.
GUESS_FACTOR = 30.0  # its v_reg, as a multiple of the model's
GUESS_STEPS = 32  # RK4 steps per half cycle at least
GUESS_TOL = 1.0e-2  # its tolerance, relative to the body speed
GUESS_HALVES = 4  # its maps at most
GUESS_DIFF = 1.0e-3  # the Jacobian's difference step, relative to max |xi|


def max_steps(gaits: np.ndarray, robot: Robot, sim: Simulation, v_reg: float = coulomb.V_REG,
              closed_loop: bool = False) -> np.ndarray:
    """(B,) largest step per gait, s: the smaller of ``sim.max_timestep`` and the friction's
    (:func:`snakemj.physics.coulomb.max_step`, for the PD loop with ``closed_loop``)."""
    step = coulomb.max_step(robot, v_reg, closed_loop=closed_loop)
    return np.full(len(gaits), min(sim.max_timestep, step))


def _start_rotation(gaits: np.ndarray, robot: Robot) -> np.ndarray:
    """(B,) theta_0 that zeroes the reference's mean link angle at t = 0, rad."""
    phi, _, _ = joint_reference(gaits, 0.0, robot.n_links)
    return -apply(chain_matrices(robot).T, phi).mean(axis=1)


def reduced_state(gaits: np.ndarray, robot: Robot, xi: np.ndarray) -> np.ndarray:
    """(B, 6) perfect-tracking state at t = 0 with body velocity xi (B, 3).

    theta_0 zeroes the mean link angle, w = 0; xi = (u_x, u_y, theta_0') as in
    :func:`snakemj.engine.measure.body_velocity` (m/s, m/s, rad/s).
    """
    theta0 = _start_rotation(gaits, robot)
    c, s = np.cos(theta0), np.sin(theta0)
    z = np.zeros((len(gaits), 6))
    z[:, 0], z[:, 3] = theta0, xi[:, 2]
    z[:, 4], z[:, 5] = c * xi[:, 0] - s * xi[:, 1], s * xi[:, 0] + c * xi[:, 1]
    return z


def _body(z: np.ndarray) -> np.ndarray:
    return body_velocity(z[:, 4:6], z[:, 0], z[:, 3])


def viscous_guess(gaits: np.ndarray, robot: Robot) -> np.ndarray:
    """(B, 3) body velocity at t = 0 on the orbit of the nearest viscous ground, a first guess.

    Law C_reg is viscous with coefficients N mu_k^2 / s at the slip's size s: the
    viscous ground c_t = c_n (mu_t / mu_n)^2, c_n = N mu_n / v (and eq. 5's c_rot,
    which matches mu_r) pulls every link in the direction Coulomb friction does. v is the
    gait's joint speed scale |alpha| omega l, rounded to a power of 2 so that gaits
    share orbit solves (:func:`snakemj.physics.orbit.periodic_orbit`).
    """
    mu_t, mu_n, _, normal = coulomb.friction_coefficients(robot)
    speed = np.maximum(np.abs(gaits[:, 0]) * gaits[:, 2] * robot.half_length, 1e-6)
    level = np.round(np.log2(speed))
    xi = np.zeros((len(gaits), 3))
    for value in np.unique(level):
        rows = np.flatnonzero(level == value)
        c_n = normal * mu_n / 2.0**value
        viscous = dataclasses.replace(robot, c_t=c_n * (mu_t / mu_n) ** 2, c_n=c_n)
        xi[rows] = _body(orbit.periodic_orbit(gaits[rows], viscous)["z0"])
    return xi


def _unit(gaits: np.ndarray, robot: Robot, unit: float | None) -> float:
    """``unit``, or the batch's own measured unit (:func:`measure_unit`) where None."""
    return measure_unit(gaits, robot.n_links) if unit is None else unit


def _half_map(gaits, robot, xi, dt, half, v_reg, compiled=False):
    """One unit from body velocity xi (B, 3) at t = 0: RK4, ``half`` (B,) steps of dt (B,).

    ``half`` counts the steps of a half cycle, or of a whole one for a batch whose unit is
    the cycle (:func:`snakemj.engine.analytic_backend.step_plan`). ``compiled``: the
    model's compiled kernel (:func:`snakemj.physics.coulomb.kinematic_rhs`).

    Returns:
        xi at the unit's end (B, 3), and the unit's mean input power (B,) W and peak
        |power| (B,) W.
    """
    z, t = reduced_state(gaits, robot, xi), np.zeros(len(gaits))
    total, peak = np.zeros(len(gaits)), np.zeros(len(gaits))
    rows = np.arange(len(gaits))
    for k in range(int(half.max())):
        rows = rows[half[rows] > k]
        g = gaits[rows]
        z[rows], s = rk4_step(
            lambda tt, zz, g=g: coulomb.kinematic_rhs(tt, zz, g, robot, v_reg, compiled),
            t[rows], z[rows], dt[rows])
        t[rows] += dt[rows]
        total[rows] += s["power"]
        peak[rows] = np.maximum(peak[rows], np.abs(s["power"]))
    return _body(z), total / half, peak


def orbit_guess(gaits: np.ndarray, robot: Robot, *, unit: float | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """A cheap start for another model's orbit search: the coarse perfect-tracking orbit.

    Broyden's method (:func:`_broyden`) with the law regularised GUESS_FACTOR times more
    coarsely, at least GUESS_STEPS per half cycle, from :func:`viscous_guess`, to
    GUESS_TOL in at most GUESS_HALVES maps; then the unit's map's Jacobian at that orbit
    by forward differences (:func:`mirror_jacobian`). MuJoCo's ``coulomb`` ground
    (:mod:`snakemj.engine.mujoco_coulomb_orbit`) starts its own search here, with the inverse of
    that Jacobian instead of -I.

    Args:
        unit: cycles per map, 0.5 or 1 (default the batch's :func:`measure_unit`).

    Returns:
        The full state (B, 2n+4) at t = 0: the joints on the reference, the body velocity
        on that orbit; and the inverse Jacobian (B, 3, 3) of the map in xi scaled by
        (1, 1, l) (Broyden's estimate where the differenced one is singular).
    """
    unit = _unit(gaits, robot, unit)
    scale = np.array([1.0, 1.0, robot.half_length])
    coarse = GUESS_FACTOR * coulomb.V_REG
    dt = np.minimum(coulomb.max_step(robot, coarse), np.pi / gaits[:, 2] / GUESS_STEPS)
    H = np.broadcast_to(-np.eye(3), (len(gaits), 3, 3)).copy()
    x, _, _, F = _broyden(gaits, robot, viscous_guess(gaits, robot) * scale, H, dt, coarse,
                          GUESS_TOL, GUESS_HALVES, unit)
    J = mirror_jacobian(gaits, robot, x, F, dt, coarse, unit=unit)
    ok = np.flatnonzero(np.isfinite(J).all(axis=(1, 2)))
    ok = ok[np.linalg.cond(J[ok]) < 1e12]
    H[ok] = np.linalg.inv(J[ok])
    return full_state_from_kinematic(0.0, reduced_state(gaits, robot, x / scale), gaits,
                                     robot), H


def mirror_jacobian(gaits: np.ndarray, robot: Robot, x: np.ndarray, F: np.ndarray,
                    max_dt: np.ndarray, v_reg: float, *, unit: float | None = None,
                    compiled: bool = False) -> np.ndarray:
    """Jacobian of the unit's map by forward differences: F(x) = MIRROR xi(T/2) - x, or
    xi(T) - x where the unit is the whole cycle.

    Each column costs one unit of every gait (batched), with a step of GUESS_DIFF
    times max |x|. It is the whole Jacobian, where Broyden's estimate knows only the
    directions of its own steps, so MuJoCo's search needs fewer maps from it
    (docs/performance.md).

    Args:
        gaits: (B, 3). x: (B, 3) xi scaled by (1, 1, l) (m/s, m/s, m/s). F: (B, 3) the map
            at x, m/s. max_dt: (B,) largest RK4 step, s. v_reg: the law's regularisation, m/s.
        unit: cycles per map, 0.5 or 1 (default the batch's :func:`measure_unit`).
        compiled: the model's compiled kernel (:func:`_half_map`).

    Returns:
        (B, 3, 3) dF/dx, dimensionless.
    """
    B = len(gaits)
    unit = _unit(gaits, robot, unit)
    dt, half, _ = step_plan(gaits, Simulation(), max_dt, unit=unit)
    scale = np.array([1.0, 1.0, robot.half_length])
    h = GUESS_DIFF * np.maximum(np.abs(x).max(axis=1), 1e-3)
    X = np.concatenate([x + h[:, None] * np.eye(3)[k] for k in range(3)])
    end, _, _ = _half_map(np.tile(gaits, (3, 1)), robot, X / scale, np.tile(dt, 3),
                          np.tile(half, 3), v_reg, compiled)
    moved = (unit_mirror(unit) * end * scale - X).reshape(3, B, 3)
    return np.stack([(moved[k] - F) / h[:, None] for k in range(3)], axis=2)


def kinematic_orbit(
    gaits: np.ndarray,
    robot: Robot,
    sim: Simulation,
    v_reg: float = coulomb.V_REG,
    iterations: int = ORBIT_ITERATIONS,
    *,
    unit: float | None = None,
    compiled: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The periodic orbit of the perfect-tracking model on the Coulomb ground.

    Solves F(xi) = MIRROR xi(T/2) - xi = 0 for the body velocity xi at t = 0 (the
    ``half`` window's mirror test, :mod:`snakemj.engine.measure`), or F(xi) = xi(T) - xi
    = 0 where the unit is the whole cycle, by a damped Newton
    method (:func:`damped_newton`), twice: first with the law regularised COARSE_FACTOR
    times more coarsely, at its own larger step (at least COARSE_STEPS per half cycle),
    from :func:`viscous_guess`, with the Jacobian differenced at every accepted point, to
    COARSE_TOL; then at v_reg from that orbit, with Broyden's updates of the coarse
    Jacobian, to ORBIT_TOL steady_rtol |xi| + 1e-10 m/s.

    Args:
        gaits: (B, 3). sim: its time step and steady_rtol. v_reg: m/s.
        iterations: Newton steps at most, per solve.
        unit: cycles per map, 0.5 or 1 (default the batch's :func:`measure_unit`).
        compiled: the model's compiled kernel (:func:`_half_map`): the ``kinematic``
            backend's, whose results are keyed as its; the PD loop's start keeps numpy.

    Returns:
        xi (B, 3) at t = 0 (m/s, m/s, rad/s), the residual max |F| (B,) m/s (the rate
        times l), and peak |power| / mean power (B,) of the unit from xi.
    """
    B = len(gaits)
    unit = _unit(gaits, robot, unit)
    scale = np.array([1.0, 1.0, robot.half_length])
    coarse = COARSE_FACTOR * v_reg
    half_period = np.pi / gaits[:, 2]
    dt_coarse = np.minimum(coulomb.max_step(robot, coarse), half_period / COARSE_STEPS)
    H = np.broadcast_to(-np.eye(3), (B, 3, 3)).copy()
    x, _, _, H = damped_newton(gaits, robot, viscous_guess(gaits, robot) * scale, H,
                               dt_coarse, coarse, COARSE_TOL, iterations, differenced=True,
                               unit=unit, compiled=compiled)
    x, residual, ratio, _ = damped_newton(gaits, robot, x, H, max_steps(gaits, robot, sim, v_reg),
                                          v_reg, ORBIT_TOL * sim.steady_rtol, iterations,
                                          unit=unit, compiled=compiled)
    return x / scale, residual, ratio


def _mirror_residual(gaits, robot, x, dt, half, v_reg, scale, mirror, compiled=False):
    """F(x) = mirror xi(unit's end) - x (B, 3) in xi scaled by ``scale``, and peak / mean
    power (B,)."""
    end, power, peak = _half_map(gaits, robot, x / scale, dt, half, v_reg, compiled)
    return mirror * end * scale - x, peak / np.maximum(np.abs(power), 1e-300)


def _inverse(J: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Inverses of J (b, 3, 3), ``fallback`` (b, 3, 3) where J is singular or not finite."""
    out = fallback.copy()
    ok = np.flatnonzero(np.isfinite(J).all(axis=(1, 2)))
    ok = ok[np.linalg.cond(J[ok]) < 1e12]
    out[ok] = np.linalg.inv(J[ok])
    return out


def damped_newton(
    gaits: np.ndarray,
    robot: Robot,
    x: np.ndarray,
    H: np.ndarray,
    max_dt: np.ndarray,
    v_reg: float,
    rtol: float,
    iterations: int,
    *,
    differenced: bool = False,
    unit: float | None = None,
    compiled: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A damped (quasi-)Newton method on the unit's map F, in xi scaled by (1, 1, l).

    Each iteration maps one trial point x + lam s per live gait, s = -H F. A trial
    is accepted where |F| falls, |F(trial)| <= (1 - DESCENT lam) |F(x)|; else lam halves,
    and below MIN_DAMPING the gait takes a plain unit (x <- MIRROR xi(T/2), or xi(T), the
    time evolution itself, which contracts onto a stable orbit) and restarts at lam = 1.
    H, the inverse Jacobian, is updated by Broyden's rule from every finite trial and,
    with ``differenced``, differenced afresh (:func:`mirror_jacobian`) at every accepted
    point short of the tolerance. A gait stops once max |F| and the Newton step max |H F|
    are <= rtol |u| + 1e-10 m/s.

    Args:
        x: (B, 3) start. H: (B, 3, 3) its inverse Jacobian (-I: plain units).
        max_dt: (B,) largest RK4 step, s. v_reg: m/s. rtol: relative tolerance.
        iterations: trial maps at most (the start's map and Jacobian come first).
        unit: cycles per map, 0.5 or 1 (default the batch's :func:`measure_unit`).
        compiled: the model's compiled kernel (:func:`_half_map`).

    Returns:
        x (B, 3), its max |F| (B,) m/s, the peak / mean power (B,) of its unit,
        and H (B, 3, 3) there.
    """
    unit = _unit(gaits, robot, unit)
    mirror = unit_mirror(unit)
    dt, half, _ = step_plan(gaits, Simulation(), max_dt, unit=unit)
    scale = np.array([1.0, 1.0, robot.half_length])
    x, H = x.copy(), H.copy()
    F, ratio = _mirror_residual(gaits, robot, x, dt, half, v_reg, scale, mirror, compiled)
    if differenced:
        H = _inverse(mirror_jacobian(gaits, robot, x, F, max_dt, v_reg, unit=unit,
                                     compiled=compiled), H)
    lam = np.ones(len(gaits))
    live = np.flatnonzero(~_converged(x, F, H, rtol))
    for _ in range(iterations):
        if not live.size:
            break
        plain = lam[live] < MIN_DAMPING
        s = -np.einsum("bij,bj->bi", H[live], F[live])
        s[plain] = F[live[plain]]
        lam[live[plain]] = 1.0
        trial = x[live] + lam[live, None] * s
        F_t, ratio_t = _mirror_residual(gaits[live], robot, trial, dt[live], half[live], v_reg,
                                        scale, mirror, compiled)
        norm = np.linalg.norm(F[live], axis=1)
        finite = np.isfinite(F_t).all(axis=1)
        accept = finite & (plain | (np.linalg.norm(F_t, axis=1)
                                    <= (1.0 - DESCENT * lam[live]) * norm))
        known = live[finite]
        H[known] = broyden_update(H[known], (trial - x[live])[finite], (F_t - F[live])[finite])
        rows = live[accept]
        x[rows], F[rows], ratio[rows] = trial[accept], F_t[accept], ratio_t[accept]
        lam[rows] = 1.0
        lam[live[~accept]] *= 0.5
        live = live[~_converged(x[live], F[live], H[live], rtol)]
        rows = np.intersect1d(rows, live)
        if differenced and rows.size:
            J = mirror_jacobian(gaits[rows], robot, x[rows], F[rows], max_dt[rows], v_reg,
                                unit=unit, compiled=compiled)
            H[rows] = _inverse(J, H[rows])
    return x, np.abs(F).max(axis=1), ratio, H


def _converged(x: np.ndarray, F: np.ndarray, H: np.ndarray, rtol: float) -> np.ndarray:
    """(b,) both max |F| and max |H F| <= rtol |u| + 1e-10 m/s.

    H F, the Newton step, estimates the distance to the orbit: a slowly contracting map
    (a disturbance lasting many cycles) hides a far larger error behind a small |F|.
    """
    step = np.einsum("bij,bj->bi", H, F)
    error = np.maximum(np.abs(F).max(axis=1), np.abs(step).max(axis=1))
    return error <= rtol * np.hypot(x[:, 0], x[:, 1]) + 1e-10


def broyden_update(H: np.ndarray, dx: np.ndarray, dF: np.ndarray) -> np.ndarray:
    """Broyden's ("good") update of inverse Jacobians H (b, k, k) after steps dx (b, k).

    H + (dx - H dF) dx^T H / (dx^T H dF), dF (b, k) the change of the residual; a row whose
    denominator vanishes keeps its H.
    """
    H_dF = np.einsum("bij,bj->bi", H, dF)
    den = np.einsum("bi,bi->b", dx, H_dF)
    ok = np.abs(den) > 1e-300
    num = np.einsum("bi,bj,bjk->bik", dx - H_dF, dx, H)
    out = H.copy()
    out[ok] += num[ok] / den[ok, None, None]
    return out


def _broyden(gaits, robot, x, H, max_dt, v_reg, rtol, halves, unit):
    """Broyden's method on the map F of a ``unit`` (cycles), in xi scaled by (1, 1, l).

    Starts at x (B, 3) with the inverse Jacobian H (B, 3, 3), updated in place; restarts
    from the best point with H = -I (a plain unit) where |F| grows tenfold or is
    not finite. A gait stops once max |F| <= rtol |u| + 1e-10 m/s; ``halves`` maps at most.

    Returns:
        the best x (B, 3), its max |F| (B,), the last unit's peak / mean power (B,) and F
        (B, 3) at the best x.
    """
    B = len(gaits)
    mirror = unit_mirror(unit)
    dt, half, _ = step_plan(gaits, Simulation(), max_dt, unit=unit)
    scale = np.array([1.0, 1.0, robot.half_length])
    F, step = np.zeros((B, 3)), np.zeros((B, 3))
    residual, ratio = np.full(B, np.inf), np.full(B, np.nan)
    best = (x.copy(), F.copy(), residual.copy())
    live = np.arange(B)
    for it in range(halves):
        end, power, peak = _half_map(gaits[live], robot, x[live] / scale, dt[live], half[live],
                                     v_reg)
        F_new = mirror * end * scale - x[live]
        ratio[live] = peak / np.maximum(np.abs(power), 1e-300)
        if it:  # from the last step and the change of F
            H[live] = broyden_update(H[live], step[live], F_new - F[live])
        F[live] = F_new
        residual[live] = np.abs(F_new).max(axis=1)
        _keep_best(live, x, F, residual, best, H)
        live = live[residual[live] > rtol * np.hypot(x[live, 0], x[live, 1]) + 1e-10]
        if not live.size or it == halves - 1:
            break
        step[:] = 0.0
        step[live] = -np.einsum("bij,bj->bi", H[live], F[live])
        x[live] += step[live]
    return best[0], best[2], ratio, best[1]


def _keep_best(live, x, F, residual, best, H):
    """Record the best point of each live gait; restart Broyden from it where |F| blew up."""
    bx, bF, bres = best
    better = live[residual[live] <= bres[live]]
    bx[better], bF[better], bres[better] = x[better], F[better], residual[better]
    bad = live[~(residual[live] <= 10.0 * bres[live])]
    x[bad], F[bad], residual[bad] = bx[bad], bF[bad], bres[bad]
    H[bad] = -np.eye(3)


def refine_orbit(
    gaits: np.ndarray, robot: Robot, sim: Simulation, xi: np.ndarray,
    v_reg: float = coulomb.V_REG, *, unit: float | None = None, compiled: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """The orbit of a gait whose first solve fell short, solved on the model's own law.

    :func:`damped_newton` from xi (B, 3) at v_reg, the Jacobian differenced at every
    accepted point, for RETRY_ITERATIONS steps at most, on the map of ``unit`` (default
    the batch's :func:`measure_unit`); ``compiled`` as for :func:`kinematic_orbit`.

    Returns:
        xi (B, 3) at t = 0 (m/s, m/s, rad/s) and the residual max |F| (B,) m/s.
    """
    scale = np.array([1.0, 1.0, robot.half_length])
    H = np.broadcast_to(-np.eye(3), (len(gaits), 3, 3)).copy()
    x, residual, _, _ = damped_newton(gaits, robot, xi * scale, H,
                                      max_steps(gaits, robot, sim, v_reg), v_reg,
                                      ORBIT_TOL * sim.steady_rtol, RETRY_ITERATIONS,
                                      differenced=True, unit=unit, compiled=compiled)
    return x / scale, residual
