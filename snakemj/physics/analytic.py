"""The report's analytic model (eq. 4-19) in numpy, batched over gaits.

State of one gait: ``y = (theta (n), w (2), theta_dot (n), w_dot (2))`` with
``theta`` the absolute link angles (rad) and ``w`` the centre of mass (m).
Arrays carry a leading batch axis B.

Corrections to the report:

* eq. 4's centre-of-mass rows use the total mass ``M = n m`` (eq. 8), not ``m``;
* joint torques: ``u_j`` does positive work on ``phi_j = theta_{j+1} - theta_j``
  (MuJoCo's hinge convention). Since ``D theta = -phi`` (eq. 16), the generalised
  force on ``theta`` is ``-D' u`` (the report writes ``+D' u``) and the input power
  is ``P = u . phi_dot`` (eq. 22), positive for a gait that drives the robot.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from snakemj.params import Controller, Robot
from snakemj.physics import native
from snakemj.physics.gait import cumulative_matrix, joint_reference


@dataclasses.dataclass(frozen=True)
class ChainMatrices:
    """Constant matrices of eq. 7, 11, 16, 17 for one robot."""

    D: np.ndarray  # (n-1, n), eq. 16
    A: np.ndarray  # (n-1, n), eq. 17
    N: np.ndarray  # (n, n), m; eq. 11: x = e w_x - N cos(theta)
    H: np.ndarray  # (n, n), kg m^2; eq. 7
    T: np.ndarray  # (n, n-1): theta = theta_0 e + T phi
    DDt_inv_D: np.ndarray  # (n-1, n): (D D')^-1 D, maps a link-torque residual to u


@functools.lru_cache(maxsize=64)
def _chain(n: int, l: float, m: float) -> ChainMatrices:
    D = np.eye(n - 1, n) - np.eye(n - 1, n, k=1)
    A = np.eye(n - 1, n) + np.eye(n - 1, n, k=1)
    DDt_inv = np.linalg.inv(D @ D.T)
    N = l * D.T @ DDt_inv @ A
    H = m * l**2 * A.T @ DDt_inv @ A
    for arr in (D, A, N, H):
        arr.setflags(write=False)
    return ChainMatrices(D, A, N, H, cumulative_matrix(n), DDt_inv @ D)


def chain_matrices(robot: Robot) -> ChainMatrices:
    """The constant matrices D, A, N, H of eq. 7-17 for ``robot`` (cached)."""
    return _chain(robot.n_links, robot.half_length, robot.mass)


def apply(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """M x for every row x of X: (B, k) -> (B, m) for M of shape (m, k).

    Written with einsum rather than ``X @ M.T`` so that each gait's result does
    not depend on the batch it is computed in (BLAS may block a matrix product
    differently for different batch sizes, which changes the last bits).
    """
    return np.einsum("ij,bj->bi", M, X)


def link_velocities(
    theta: np.ndarray, theta_dot: np.ndarray, w_dot: np.ndarray, N: np.ndarray,
    sincos: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Link centre velocities: x' = e w_x' + N S theta', y' = e w_y' - N C theta' (from eq. 11).

    Args:
        theta, theta_dot: (B, n) rad, rad/s.
        w_dot: (B, 2) centre-of-mass velocity, m/s.
        N: (n, n) matrix of eq. 11, m.
        sincos: (sin theta, cos theta) if the caller has them already.

    Returns:
        x_dot, y_dot: (B, n) m/s.
    """
    s, c = (np.sin(theta), np.cos(theta)) if sincos is None else sincos
    x_dot = w_dot[:, :1] + apply(N, s * theta_dot)
    y_dot = w_dot[:, 1:] - apply(N, c * theta_dot)
    return x_dot, y_dot


def viscous_friction(
    theta: np.ndarray, x_dot: np.ndarray, y_dot: np.ndarray, c_t: float, c_n: float,
    sincos: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Anisotropic viscous friction on each link (eq. 18-19): f = -Omega D_f Omega' v.

    Args:
        theta: (B, n) link angles, rad.
        x_dot, y_dot: (B, n) link centre velocities, m/s.
        c_t, c_n: tangential and normal coefficients, N s/m.
        sincos: (sin theta, cos theta) if the caller has them already.

    Returns:
        f_x, f_y: (B, n) friction forces, N.
    """
    s, c = (np.sin(theta), np.cos(theta)) if sincos is None else sincos
    v_t = c * x_dot + s * y_dot
    v_n = -s * x_dot + c * y_dot
    return -(c_t * v_t * c - c_n * v_n * s), -(c_t * v_t * s + c_n * v_n * c)


def dynamics_terms(
    theta: np.ndarray, theta_dot: np.ndarray, w_dot: np.ndarray, robot: Robot
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Terms of eq. 4 that do not depend on the joint torques.

    Returns:
        inertia: (B, n, n) script-J of eq. 6, kg m^2.
        bias: (B, n) C theta'^2 - L' f + tau (eq. 4, 5, 9, 10), N m.
        com_acc: (B, 2) w'' = E' f / M (eq. 4 with M = n m), m/s^2.
        dissipated: (B,) power dissipated by friction, W (>= 0).
    """
    ch = chain_matrices(robot)
    diff = theta[:, :, None] - theta[:, None, :]
    inertia = robot.inertia * np.eye(robot.n_links) + ch.H * np.cos(diff)
    coriolis = np.einsum("bij,bj->bi", ch.H * np.sin(diff), theta_dot**2)
    s, c = np.sin(theta), np.cos(theta)
    x_dot, y_dot = link_velocities(theta, theta_dot, w_dot, ch.N, sincos=(s, c))
    f_x, f_y = viscous_friction(theta, x_dot, y_dot, robot.c_t, robot.c_n, sincos=(s, c))
    generalised_friction = s * apply(ch.N.T, f_x) - c * apply(ch.N.T, f_y)  # L' f, eq. 10
    tau = robot.c_rot * theta_dot  # eq. 5 (zero when rolling)
    bias = coriolis - generalised_friction + tau
    com_acc = np.stack([f_x.sum(axis=1), f_y.sum(axis=1)], axis=1) / robot.total_mass
    dissipated = -(f_x * x_dot + f_y * y_dot).sum(axis=1) + robot.c_rot * (theta_dot**2).sum(1)
    return inertia, bias, com_acc, dissipated


def pd_torque(
    phi: np.ndarray,
    phi_dot: np.ndarray,
    phi_ref: np.ndarray,
    phi_ref_dot: np.ndarray,
    controller: Controller,
) -> np.ndarray:
    """Joint torque u = kp (phi_r - phi) + kd (phi_r' - phi'), N m, shape of ``phi``."""
    return controller.kp * (phi_ref - phi) + controller.kd * (phi_ref_dot - phi_dot)


def split_state(y: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(B, 2n+4) state into theta (B, n), w (B, 2), theta_dot (B, n), w_dot (B, 2)."""
    return y[:, :n], y[:, n : n + 2], y[:, n + 2 : 2 * n + 2], y[:, 2 * n + 2 :]


def closed_loop_rhs(
    t: float | np.ndarray, y: np.ndarray, gaits: np.ndarray, robot: Robot, controller: Controller,
    *, terms=None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time derivative of the state under the joint PD controller (eq. 4 solved for the accelerations).

    Args:
        t: time, s (scalar or (B,)).
        y: (B, 2n+4) state.
        gaits: (B, 3) gait array.
        terms: ``terms(theta, theta_dot, w_dot, robot) -> (inertia, bias, com_acc,
            dissipated)``, the friction law's terms of eq. 4; default
            :func:`dynamics_terms` (the viscous law, eq. 18-19 and eq. 5).

    Returns:
        y_dot (B, 2n+4) and a dict of per-gait samples: ``power`` (B,) W,
        ``dissipated`` (B,) W, ``phi_error`` (B, n-1) rad.
    """
    n = robot.n_links
    ch = chain_matrices(robot)
    theta, _, theta_dot, w_dot = split_state(y, n)
    phi_r, phi_r_dot, _ = joint_reference(gaits, t, n)
    phi = -apply(ch.D, theta)
    phi_dot = -apply(ch.D, theta_dot)
    u = pd_torque(phi, phi_dot, phi_r, phi_r_dot, controller)
    inertia, bias, com_acc, dissipated = (terms or dynamics_terms)(theta, theta_dot, w_dot, robot)
    theta_ddot = np.linalg.solve(inertia, (-apply(ch.D.T, u) - bias)[..., None])[..., 0]
    y_dot = np.concatenate([theta_dot, w_dot, theta_ddot, com_acc], axis=1)
    samples = {
        "power": (u * phi_dot).sum(axis=1),
        "dissipated": dissipated,
        "phi_error": phi - phi_r,
    }
    return y_dot, samples


def kinematic_rhs(
    t: float | np.ndarray,
    z: np.ndarray,
    gaits: np.ndarray,
    robot: Robot,
    shape: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Perfect-tracking limit: joint angles prescribed by eq. 20, three rigid-body DOF integrated.

    With theta = theta_0 e + T phi_r, premultiplying eq. 4 by e' removes the joint
    torques (e' D' = 0) and gives theta_0''; the torques then follow by inverse
    dynamics, u = -(D D')^-1 D (script-J theta'' + bias).

    Args:
        z: (B, 6) reduced state (theta_0, w_x, w_y, theta_0', w_x', w_y').
        shape: prescribed (phi, phi', phi''), each (B, n-1), instead of the
            serpenoid reference at t (used for the lagging closed-loop shape).

    Returns:
        z_dot (B, 6) and samples ``power`` (B,) W, ``dissipated`` (B,) W,
        ``torque`` (B, n-1) N m.

    The compiled kernel (:func:`snakemj.physics.native.kinematic_rhs`) when it is
    available, else :func:`kinematic_rhs_numpy`; the two agree to rounding.
    """
    if shape is None:
        shape = joint_reference(gaits, t, robot.n_links)
    out = native.kinematic_rhs(z, shape, chain_matrices(robot), _constants(robot))
    if out is None:
        return kinematic_rhs_numpy(z, shape, robot)
    z_dot, power, dissipated, torque = out
    return z_dot, {"power": power, "dissipated": dissipated, "torque": torque}


def _constants(robot: Robot) -> tuple[float, ...]:
    """The robot's scalars the compiled kernels take, in their order."""
    return (robot.inertia, robot.c_t, robot.c_n, robot.c_rot, robot.total_mass)


def kinematic_rhs_numpy(
    z: np.ndarray, shape: tuple[np.ndarray, np.ndarray, np.ndarray], robot: Robot
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """:func:`kinematic_rhs` in numpy, for the prescribed ``shape`` (phi, phi', phi'')."""
    ch = chain_matrices(robot)
    phi, phi_dot, phi_ddot = shape
    theta = z[:, :1] + apply(ch.T, phi)
    theta_dot = z[:, 3:4] + apply(ch.T, phi_dot)
    inertia, bias, com_acc, dissipated = dynamics_terms(theta, theta_dot, z[:, 4:6], robot)
    rhs_known = np.einsum("bij,bj->bi", inertia, apply(ch.T, phi_ddot)) + bias
    theta0_ddot = -rhs_known.sum(axis=1) / inertia.sum(axis=(1, 2))
    theta_ddot = theta0_ddot[:, None] + apply(ch.T, phi_ddot)
    residual = np.einsum("bij,bj->bi", inertia, theta_ddot) + bias
    u = -apply(ch.DDt_inv_D, residual)
    z_dot = np.concatenate([z[:, 3:6], theta0_ddot[:, None], com_acc], axis=1)
    return z_dot, {"power": (u * phi_dot).sum(axis=1), "dissipated": dissipated, "torque": u}


def kinematic_affine(
    t: float | np.ndarray,
    gaits: np.ndarray,
    robot: Robot,
    shape: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The perfect-tracking accelerations at theta_0 = 0 as affine functions of the body velocity.

    With xi = (w_x', w_y', theta_0'), :func:`kinematic_rhs` at theta_0 = 0, w = 0
    gives (w_x'', w_y'', theta_0'') = b + A xi exactly: friction is linear in the
    velocities, and in the summed rotation equation the Coriolis term
    sum_ij H_ij sin(theta_i - theta_j) theta_j'^2 keeps no theta_0'^2 part (H is
    symmetric, the sine odd). The shape terms (the n x n inertia and Coriolis
    matrices) are computed once, not once per probe velocity.

    Args:
        shape: prescribed (phi, phi', phi''), each (B, n-1) (default: the reference at t).

    Returns:
        b (B, 3) and A (B, 3, 3), A[:, i, j] = d f_i / d xi_j.

    The compiled kernel (:func:`snakemj.physics.native.kinematic_affine`) when it is
    available, else :func:`kinematic_affine_numpy`; the two agree to rounding.
    """
    if shape is None:
        shape = joint_reference(gaits, t, robot.n_links)
    out = native.kinematic_affine(shape, chain_matrices(robot), _constants(robot))
    return kinematic_affine_numpy(shape, robot) if out is None else out


def kinematic_affine_numpy(
    shape: tuple[np.ndarray, np.ndarray, np.ndarray], robot: Robot
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`kinematic_affine` in numpy, for the prescribed ``shape`` (phi, phi', phi'')."""
    n = robot.n_links
    ch = chain_matrices(robot)
    phi, phi_dot, phi_ddot = shape
    theta = apply(ch.T, phi)
    s_dot = apply(ch.T, phi_dot)
    diff = theta[:, :, None] - theta[:, None, :]
    inertia = robot.inertia * np.eye(n) + ch.H * np.cos(diff)
    total_inertia = inertia.sum(axis=(1, 2))
    known = np.einsum("bij,bj->b", inertia, apply(ch.T, phi_ddot))
    c = np.einsum("ij,bij->bj", ch.H, np.sin(diff))  # sum_i H_ij sin(theta_i - theta_j)
    R = len(theta)
    zeros, ones = np.zeros((R, n)), np.ones((R, n))
    unit = np.zeros((R, 2))
    # The shape's own motion, then unit w_x', w_y' and theta_0' (each alone, no shape rate).
    cases = [(s_dot, unit), (zeros, unit + [1.0, 0.0]), (zeros, unit + [0.0, 1.0]), (ones, unit)]
    rot, com = [], []
    sn, cs = np.sin(theta), np.cos(theta)  # once for the four cases
    for theta_dot, w_dot in cases:
        x_dot, y_dot = link_velocities(theta, theta_dot, w_dot, ch.N, sincos=(sn, cs))
        f_x, f_y = viscous_friction(theta, x_dot, y_dot, robot.c_t, robot.c_n, sincos=(sn, cs))
        generalised = sn * apply(ch.N.T, f_x) - cs * apply(ch.N.T, f_y)
        rot.append((robot.c_rot * theta_dot - generalised).sum(axis=1))
        com.append(np.stack([f_x.sum(axis=1), f_y.sum(axis=1)], axis=1) / robot.total_mass)
    coriolis = (c * s_dot**2).sum(axis=1)
    coriolis_r = 2.0 * (c * s_dot).sum(axis=1)  # the part linear in theta_0'
    b = np.concatenate([com[0], (-(known + coriolis + rot[0]) / total_inertia)[:, None]], axis=1)
    A = np.zeros((R, 3, 3))
    for j in range(3):
        A[:, :2, j] = com[j + 1]
        A[:, 2, j] = -(rot[j + 1] + (coriolis_r if j == 2 else 0.0)) / total_inertia
    return b, A


def full_state_from_kinematic(
    t: float, z: np.ndarray, gaits: np.ndarray, robot: Robot,
    lag: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Expand a (B, 6) perfect-tracking state at time t into the (B, 2n+4) full state.

    ``lag``: (e, e'), each (B, n-1), subtracted from the reference joint angles and rates.
    """
    ch = chain_matrices(robot)
    phi, phi_dot, _ = joint_reference(gaits, t, robot.n_links)
    if lag is not None:
        phi, phi_dot = phi - lag[0], phi_dot - lag[1]
    theta = z[:, :1] + apply(ch.T, phi)
    theta_dot = z[:, 3:4] + apply(ch.T, phi_dot)
    return np.concatenate([theta, z[:, 1:3], theta_dot, z[:, 4:6]], axis=1)


def rk4_step(rhs, t: np.ndarray, y: np.ndarray, dt: np.ndarray):
    """One classical Runge-Kutta step of ``rhs(t, y) -> (y_dot, samples)`` with per-gait dt (B,).

    Returns the new state and the samples at the start of the step.
    """
    h = dt[:, None]
    k1, samples = rhs(t, y)
    k2, _ = rhs(t + dt / 2, y + h / 2 * k1)
    k3, _ = rhs(t + dt / 2, y + h / 2 * k2)
    k4, _ = rhs(t + dt, y + h * k3)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), samples
