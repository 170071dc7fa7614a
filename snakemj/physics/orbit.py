"""Perfect-tracking periodic orbits from sampled rigid-body coefficients.

With the joint angles prescribed, the three rigid-body velocities
xi = (u_x, u_y, theta_0'), the centre-of-mass velocity in the frame of the first
link (u = R(-theta_0) w') and that link's rate, obey

    xi' = A(t) xi + b(t) + q(xi),    q(xi) = (theta_0' u_y, -theta_0' u_x, 0),

where A and b depend on the gait's shape alone: friction is linear in the
velocities, the inertia matrix depends on angle differences only, and the
theta_0'^2 Coriolis term drops out of the summed rotation equation (sum_ij
H_ij sin(theta_i - theta_j) = 0). q is the rotation of the body frame.

So one evaluation of the eq. 4 model per sample time and probe gives A and b
(the model is affine in xi at theta_0 = 0, w = 0; four probes), sampled at M
points per cycle. A and b are smooth and periodic, so trigonometric
interpolation recovers them at any time to spectral accuracy; the 3-state ODE
is then integrated by RK4 and solved for its periodic orbit by Newton shooting
with the monodromy matrix, costing a few 3 x 3 products per step
instead of an n x n model evaluation. The orbit's samples at the same M
sample times are what a caller measures it on (the periodic trapezoid rule, also
spectrally accurate): :func:`periodic_orbit` hands them to its ``measure``.

With a controller, the same machinery gives the orbit of the PD loop: its joints
lag the reference by the periodic e that makes u = kp e + kd e' the torque the
shape needs (:func:`joint_lag`), so the orbit is solved again for the shape
phi_r - e, twice. That is the warm start of the closed-loop backends: it puts
them on their steady state to ~1e-5 instead of the ~1e-3 of perfect tracking.

:func:`snakemj.engine.analytic_backend.integrate_kinematic` integrates the full eq. 4
perfect-tracking model directly; the tests check the two against each other.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from snakemj.params import Controller, Robot
from snakemj.physics import native
from snakemj.physics.analytic import (
    apply,
    chain_matrices,
    kinematic_affine,
    kinematic_rhs,
)
from snakemj.physics.gait import joint_reference

# With these defaults, on 2000 grid gaits against 256 samples / 2048 steps / 5 ms, power
# agrees within 5e-6 and speed within 4e-6 (relative; n = 3, 6 and 10, both friction
# cases); the cost per gait is in scripts/benchmark_kinematic.py. A fixed 48 samples leaves
# 1e-4 in velocity on a curled (beta 6 deg) body at alpha 90 deg, hence the per-gait
# refinement.
ORBIT_SAMPLES = 32  # first samples of A, b and of the measurement per cycle
ORBIT_MAX_SAMPLES = 1024  # most samples per cycle (A, b are refined per gait up to this)
ORBIT_SPECTRAL_TOL = 1e-6  # relative size of the top quarter of the harmonics when resolved
ORBIT_MAX_DT = 0.04  # s, RK4 step of the 3-state ODE; the friction rate c_n / m is 10 /s
ORBIT_MIN_STEPS = 256  # RK4 steps per cycle at least: the shape has harmonics up to ~8 omega at large alpha
ORBIT_ITERATIONS = 8  # Newton iterations at most (quadratic: 2-4 are typical)
ORBIT_LIGHT_BELOW = 1e-3  # m/s, rad/s: a Newton step from a smaller residual is checked without Phi
ORBIT_LAG_PASSES = 2  # corrections of the PD loop's lag (see periodic_orbit)
LAG_PASS_TOL = 1e-6  # Newton tolerance of the passes before the last, m/s and rad/s

# measure(power, com, heading, dissipated, dt) -> {name: (G,) array}: turns the samples
# k = 0..M of one cycle of G orbits (each (G, M+1), com (G, M+1, 2); dt (G,) s) into
# measurements. The engine's cycle meter is one; the orbit itself needs none.
OrbitMeasure = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                        dict[str, np.ndarray]]


def _rotate(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _reduced_state(theta0: np.ndarray, w: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """(theta_0, w, xi) -> the (.., 6) state (theta_0, w, theta_0', w') of kinematic_rhs."""
    return np.concatenate([theta0[..., None], w, xi[..., 2:3], _rotate(xi[..., :2], theta0)], -1)


def coefficients(
    gaits: np.ndarray, robot: Robot, t: np.ndarray, shape: tuple | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A (B, K, 3, 3) and b (B, K, 3) of xi' = A xi + b + q(xi) at times t (B, K).

    At theta_0 = 0 the body frame is the world frame, so the model's (w'', theta_0'')
    at velocity xi is A xi + b exactly (:func:`snakemj.physics.analytic.kinematic_affine`). ``shape``:
    prescribed (phi, phi', phi'') at t, each (B, K, n-1) (default: the serpenoid reference).
    """
    B, K = t.shape
    rows_t = t.reshape(-1)
    W = gaits.shape[1]
    rows_g = np.broadcast_to(gaits[:, None, :], (B, K, W)).reshape(-1, W)
    rows_shape = None if shape is None else tuple(a.reshape(B * K, -1) for a in shape)
    b, A = kinematic_affine(rows_t, rows_g, robot, rows_shape)
    return A.reshape(B, K, 3, 3), b.reshape(B, K, 3)


def _upsample(c: np.ndarray, n_out: int) -> np.ndarray:
    """Trigonometric interpolation of periodic samples c (B, M, ...) onto n_out >= M points."""
    M = c.shape[1]
    if n_out == M:
        return c
    spec = np.fft.rfft(c, axis=1)
    if M % 2 == 0:
        spec[:, M // 2] *= 0.5  # the Nyquist term splits into +-M/2 on the finer grid
    pad = np.zeros((spec.shape[0], n_out // 2 + 1) + spec.shape[2:], dtype=spec.dtype)
    pad[:, : spec.shape[1]] = spec
    return np.fft.irfft(pad, n=n_out, axis=1) * (n_out / M)


def _newton(A, b, xi0, h, tol, iterations):
    """Newton shooting for the periodic orbit on the stage grid A, b (B, 2S+1, ...).

    The compiled kernel (:func:`snakemj.physics.native.orbit_newton`) when it is available,
    else :func:`_newton_numpy`; the two agree to rounding.
    """
    out = native.orbit_newton(A, b, xi0, h, tol=tol, light_below=ORBIT_LIGHT_BELOW,
                              iterations=iterations)
    if out is None:
        return _newton_numpy(A, b, xi0, h, tol, ORBIT_LIGHT_BELOW, iterations)
    return out


def _newton_numpy(A, b, xi0, h, tol, light_below, iterations):
    """Newton shooting from xi0 (B, 3) until max |xi(T) - xi(0)| < tol, in numpy.

    The first cycle carries the variational equation (a full cycle). A step taken from a
    residual below ``light_below`` (where Newton's next residual is of order its square)
    is checked by a light cycle, whose monodromy matrix is dropped: if that check fails,
    the next step reuses the last full cycle's matrix (a chord step). Converged gaits are
    frozen; at most ``iterations`` steps.

    Returns:
        xi(0) (B, 3), residual (B,), xi at every step of the last cycle (B, S+1, 3), and
        the full and light cycles run per gait (B, 2).
    """
    x = np.array(xi0, dtype=float)
    xT, Phi, xis = _cycle_numpy(A, b, x, h)
    r = xT - x
    res = np.abs(r).max(axis=1)
    cycles = np.zeros((len(x), 2))
    cycles[:, 0] = 1
    for _ in range(iterations):
        live = res >= tol
        if not live.any():
            break
        x[live] = x[live] - np.linalg.solve(Phi[live] - np.eye(3), r[live][..., None])[..., 0]
        full = live & (res >= light_below)
        xT_l, Phi_l, xis[live] = _cycle_numpy(A[live], b[live], x[live], h[live])
        Phi[full] = Phi_l[full[live]]
        r[live] = xT_l - x[live]
        res[live] = np.abs(r[live]).max(axis=1)
        cycles[full, 0] += 1
        cycles[live & ~full, 1] += 1
    return x, res, xis, cycles


def _cycle_numpy(A, b, xi0, h):
    """RK4 over one cycle of S steps on the stage grid A, b (B, 2S+1, ...), in numpy.

    The variational equation Phi' = J Phi (J = A + dq/dxi) rides along: since q
    is a homogeneous quadratic, f(xi) = J xi + b - q(xi), so one product J [xi | Phi]
    per stage advances both.

    Returns:
        xi(T) (B, 3), the monodromy matrix (B, 3, 3) and xi at every step (B, S+1, 3).
    """
    S = (A.shape[1] - 1) // 2
    B = len(xi0)
    X = np.zeros((B, 3, 4))
    X[:, :, 0] = xi0
    X[:, :, 1:] = np.eye(3)
    xis = np.zeros((B, S + 1, 3))
    xis[:, 0] = xi0
    hh = h[:, None, None]
    weights = (1.0, 2.0, 2.0, 1.0)
    for k in range(S):
        stages = (2 * k, 2 * k + 1, 2 * k + 1, 2 * k + 2)
        acc = np.zeros_like(X)
        F = None
        for s, c in enumerate((0.0, 0.5, 0.5, 1.0)):
            Y = X + (c * hh) * F if s else X
            u_x, u_y, r = Y[:, 0, 0], Y[:, 1, 0], Y[:, 2, 0]
            J = A[:, stages[s]].copy()
            J[:, 0, 1] += r
            J[:, 0, 2] += u_y
            J[:, 1, 0] -= r
            J[:, 1, 2] -= u_x
            F = J @ Y
            F[:, :, 0] += b[:, stages[s]]
            F[:, 0, 0] -= r * u_y
            F[:, 1, 0] += r * u_x
            acc += weights[s] * F
        X += hh / 6 * acc
        xis[:, k + 1] = X[:, :, 0]
    return X[:, :, 0], X[:, :, 1:], xis


def _pose(xis: np.ndarray, period: np.ndarray, every: int) -> tuple[np.ndarray, np.ndarray]:
    """theta_0 and w (from 0) at every ``every``-th step of an orbit sampled at S+1 steps.

    theta_0 integrates theta_0' spectrally (it is periodic on the orbit); w' =
    R(theta_0) u is integrated by Simpson's rule over blocks of ``every`` steps.
    """
    B, S = xis.shape[0], xis.shape[1] - 1
    r = xis[:, :S, 2]
    mean = r.mean(axis=1)
    spec = np.fft.rfft(r - mean[:, None], axis=1)
    k = np.arange(spec.shape[1])
    k[0] = 1
    spec = spec / (1j * k[None, :] * (2 * np.pi / period[:, None]))
    spec[:, 0] = 0.0
    if S % 2 == 0:
        spec[:, -1] = 0.0
    periodic = np.fft.irfft(spec, n=S, axis=1)
    t = period[:, None] * np.arange(S + 1)[None, :] / S
    theta = mean[:, None] * t + np.concatenate([periodic, periodic[:, :1]], axis=1) - periodic[:, :1]
    g = _rotate(xis[:, :, :2], theta)  # (B, S+1, 2)
    simpson = np.ones(every + 1)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    M = S // every
    blocks = g[:, np.arange(M)[:, None] * every + np.arange(every + 1)[None, :]]  # (B, M, e+1, 2)
    step = period / S
    w = np.zeros((B, M + 1, 2))
    w[:, 1:] = np.cumsum(np.einsum("bmkc,k->bmc", blocks, simpson), axis=1) * (step / 3)[:, None, None]
    return theta[:, ::every], w


def steps_per_cycle(
    gaits: np.ndarray, max_dt: float, samples: int, min_steps: int = ORBIT_MIN_STEPS
) -> np.ndarray:
    """RK4 steps per cycle: samples * 2^k, the fewest >= max(min_steps, 4 samples) with step <= max_dt (B,).

    Four steps per sample: a gait that needs many samples has fast harmonics for RK4 too.
    """
    period = 2 * np.pi / gaits[:, 2]
    need = np.maximum(np.maximum(period / max_dt, min_steps) / samples, 4.0)
    return (samples * 2 ** np.ceil(np.log2(need))).astype(np.int64)


def _resolved(A_s: np.ndarray, b_s: np.ndarray, tol: float) -> np.ndarray:
    """(B,) True where the sampled A, b carry less than tol (relative) in their top harmonics.

    Each of the 12 series is judged against its own largest harmonic, floored at
    1e-9 of the gait's largest so that a series that is zero does not count.
    """
    M = A_s.shape[1]
    series = np.concatenate([A_s.reshape(len(A_s), M, 9), b_s], axis=2)
    spec = np.abs(np.fft.rfft(series, axis=1))  # (B, M/2+1, 12)
    scale = spec.max(axis=1)
    scale = np.maximum(scale, 1e-9 * scale.max(axis=1, keepdims=True))
    top = spec[:, M // 4:].max(axis=1)
    return (top / scale).max(axis=1) < tol


def _solve(gaits, period, A_s, b_s, x0, M, max_dt, min_steps, tol, iterations):
    """Periodic orbits of one sample group from its sampled A, b (B, M, ...), Newton from x0.

    Returns:
        xi(0) (B, 3), residual (B,), and theta_0, w, xi at the M+1 sample times.
    """
    B = len(gaits)
    steps = steps_per_cycle(gaits, max_dt, M, min_steps)
    xi0, residual = x0.copy(), np.full(B, np.inf)
    theta_s = np.zeros((B, M + 1))
    w_s = np.zeros((B, M + 1, 2))
    xi_s = np.zeros((B, M + 1, 3))
    for S in np.unique(steps):
        sel = np.flatnonzero(steps == S)
        A = _upsample(A_s[sel], 2 * S)
        b = _upsample(b_s[sel], 2 * S)
        A = np.concatenate([A, A[:, :1]], axis=1)  # stage grid closes at t = T
        b = np.concatenate([b, b[:, :1]], axis=1)
        x, res, xis, _ = _newton(A, b, xi0[sel], period[sel] / S, tol, iterations)
        # The last cycle started from the final x: its steps measure the orbit.
        every = S // M
        theta_s[sel], w_s[sel] = _pose(xis, period[sel], every)
        xi_s[sel] = xis[:, ::every]
        xi0[sel], residual[sel] = x, res
    return xi0, residual, theta_s, w_s, xi_s


def joint_lag(torque: np.ndarray, omega: np.ndarray, controller: Controller) -> tuple:
    """Periodic tracking error e = phi_r - phi of the PD loop that delivers ``torque``.

    On the orbit u = kp e + kd e' (:func:`snakemj.physics.analytic.pd_torque`), so each
    harmonic k of the torque gives E_k = U_k / (kp + i k omega kd).

    Args:
        torque: (B, M, n-1) joint torques at t_m = m T / M, N m. omega: (B,) rad/s.

    Returns:
        e, e', e'' at the same times, each (B, M, n-1): rad, rad/s, rad/s^2.
    """
    M = torque.shape[1]
    U = np.fft.rfft(torque, axis=1)
    kw = np.arange(U.shape[1])[None, :] * omega[:, None]  # (B, K) rad/s
    E = U / (controller.kp + 1j * controller.kd * kw)[..., None]
    deriv = (1j * kw)[..., None]
    if M % 2 == 0:
        deriv[:, -1] = 0.0  # the Nyquist harmonic has no defined derivative; it is below tolerance
    return tuple(np.fft.irfft(E * deriv**p, n=M, axis=1) for p in range(3))


def periodic_orbit(
    gaits: np.ndarray,
    robot: Robot,
    *,
    controller: Controller | None = None,
    measure: OrbitMeasure | None = None,
    lag_passes: int = ORBIT_LAG_PASSES,
    samples: int = ORBIT_SAMPLES,
    max_samples: int = ORBIT_MAX_SAMPLES,
    spectral_tol: float = ORBIT_SPECTRAL_TOL,
    max_dt: float = ORBIT_MAX_DT,
    min_steps: int = ORBIT_MIN_STEPS,
    tol: float = 1e-9,
    iterations: int = ORBIT_ITERATIONS,
) -> dict[str, np.ndarray]:
    """Perfect-tracking periodic orbits of B gaits, and what ``measure`` reads on one cycle.

    Args:
        controller: if given, the orbit of the joint PD loop instead: the joints
            follow phi_r - e, with e the periodic lag of :func:`joint_lag` for
            the torque the shape needs, refined ``lag_passes`` times (each pass
            solves the orbit again for the corrected shape). The lag is first
            order in u / kp; each pass shrinks its error by about |du/dphi| / kp.
        measure: called on the final orbit's samples of each group of gaits solved
            together (see :data:`OrbitMeasure`); None measures nothing.
        samples: first number of coefficient and measurement samples per cycle
            (even); doubled per gait, up to ``max_samples``, until the top quarter
            of the harmonics of A and b is below ``spectral_tol`` of the largest.
        max_dt: largest RK4 step of the 3-state ODE, s. min_steps: fewest steps per cycle.
        tol: Newton stops when max |xi(T) - xi(0)| < tol (m/s, rad/s).

    Returns:
        ``z0`` (B, 6) state (theta_0, w, theta_0', w') at t = 0 with zero mean
        link angle and w = 0; ``lag`` and ``lag_rate`` (B, n-1), e and e' at
        t = 0 (zero without a controller); ``residual`` (B,) final
        max |xi(T) - xi(0)|; ``samples`` (B,) samples used; and each entry of the
        dict ``measure`` returns, gathered into (B,) arrays.
    """
    if samples < 4 or samples % 4:
        raise ValueError(f"samples must be a multiple of 4 and >= 4, got {samples}")
    B, n = len(gaits), robot.n_links
    period = 2 * np.pi / gaits[:, 2]
    xi0 = np.zeros((B, 3))
    residual = np.full(B, np.inf)
    used = np.zeros(B, dtype=np.int64)
    lag = np.zeros((B, n - 1))
    lag_rate = np.zeros((B, n - 1))
    results: dict[str, np.ndarray] = {}
    pending, M = np.arange(B), samples
    ch = chain_matrices(robot)
    # Rotated so that the mean link angle is zero at t = 0, as the other backends start.
    phi0, _, _ = joint_reference(gaits, 0.0, n)
    start = -apply(ch.T, phi0).mean(axis=1)
    passes = lag_passes if controller is not None else 0
    while pending.size:
        t_s = period[pending, None] * np.arange(M)[None, :] / M
        A_all, b_all = coefficients(gaits[pending], robot, t_s)
        ok = _resolved(A_all, b_all, spectral_tol) | (2 * M > max_samples)
        group, A_s, b_s = pending[ok], A_all[ok], b_all[ok]
        pending, M_group, M = pending[~ok], M, 2 * M
        if not group.size:
            continue
        used[group] = M_group
        x, res, s0, measured, lags = _orbit_group(
            gaits[group], period[group], t_s[ok], A_s, b_s, xi0[group], start[group], robot,
            controller=controller, measure=measure, passes=passes, samples=M_group,
            max_dt=max_dt, min_steps=min_steps, tol=tol, iterations=iterations)
        if lags is not None:
            lag[group], lag_rate[group] = lags
        xi0[group], residual[group] = x, res
        start[group] = s0
        for key, value in measured.items():
            results.setdefault(key, np.zeros(B, dtype=value.dtype))[group] = value
    z0 = _reduced_state(start, np.zeros((B, 2)), xi0)
    return {"z0": z0, "lag": lag, "lag_rate": lag_rate, "residual": residual, "samples": used,
            **results}


def _orbit_group(
    g: np.ndarray,
    T: np.ndarray,
    t_s: np.ndarray,
    A_s: np.ndarray,
    b_s: np.ndarray,
    x: np.ndarray,
    start: np.ndarray,
    robot: Robot,
    *,
    controller: Controller | None,
    measure: OrbitMeasure | None,
    passes: int,
    samples: int,
    max_dt: float,
    min_steps: int,
    tol: float,
    iterations: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict, tuple[np.ndarray, np.ndarray] | None]:
    """The orbits of a group of G gaits sampled ``samples`` times per cycle, lag passes included.

    Args:
        g: (G, 3) gaits. T: (G,) periods, s. t_s: (G, M) sample times, s.
        A_s, b_s: the reference shape's coefficients at t_s (see :func:`coefficients`).
        x: (G, 3) first guess of xi(0). start: (G,) rad, rotation that zeroes the mean
            link angle of the reference at t = 0.
        passes: lag passes after the first solve (0 without a controller).

    Returns:
        xi(0) (G, 3), residual (G,), the rotation used (G,), ``measure``'s dict on the
        orbit (empty without one), and the lag e and e' (each (G, n-1)) at t = 0 of the
        last pass (None without passes).
    """
    ch = chain_matrices(robot)
    ref = shape = joint_reference(g, t_s, robot.n_links)
    torque, lags, s0, measured = None, None, start, {}
    for p in range(passes + 1):
        if p:  # the shape the PD loop actually follows, for the torque the last one needed
            e = joint_lag(torque, g[:, 2], controller)
            shape = tuple(r - d for r, d in zip(ref, e))
            A_s, b_s = coefficients(g, robot, t_s, shape)
            s0 = -apply(ch.T, shape[0][:, 0]).mean(axis=1)
            lags = (e[0][:, 0], e[1][:, 0])
        # A pass that only feeds the next one its torques needs no tight closure.
        x, res, theta_s, w_s, xi_s = _solve(g, T, A_s, b_s, x, samples, max_dt, min_steps,
                                            tol if p == passes else max(tol, LAG_PASS_TOL),
                                            iterations)
        if p == passes and measure is None:
            break
        sampled, torque = _samples(g, robot, T, theta_s + s0[:, None],
                                   _rotate(w_s, s0[:, None]), xi_s, samples, shape)
        if p == passes:
            measured = measure(*sampled, T / samples)
    return x, res, s0, measured, lags


def _samples(gaits, robot, period, theta, w, xi, samples, shape):
    """Power, dissipation and motion on the orbit at t_m = m T / M, m = 0..M.

    ``shape``: (phi, phi', phi'') at the M sample times, each (B, M, n-1).

    Returns:
        (power W, com m, heading rad, dissipated W), each (B, M+1) (com (B, M+1, 2)),
        and the joint torques (B, M, n-1), N m.
    """
    B, n = len(gaits), robot.n_links
    t = period[:, None] * np.arange(samples + 1)[None, :] / samples
    z = _reduced_state(theta, w, xi).reshape(-1, 6)
    rows_g = np.repeat(gaits, samples + 1, axis=0)
    closed = tuple(np.concatenate([a, a[:, :1]], axis=1).reshape(-1, n - 1) for a in shape)
    _, out = kinematic_rhs(t.reshape(-1), z, rows_g, robot, shape=closed)
    power = out["power"].reshape(B, -1)
    dissipated = out["dissipated"].reshape(B, -1)
    ch = chain_matrices(robot)
    phi = closed[0].reshape(B, samples + 1, n - 1)
    heading = theta + np.einsum("bkj,j->bk", phi, ch.T.mean(axis=0))
    torque = out["torque"].reshape(B, samples + 1, n - 1)[:, :samples]
    return (power, w, heading, dissipated), torque
