"""Coulomb (Coulomb) anisotropic ground friction in the analytic model, batched over gaits.

The ``coulomb`` ground of the ``analytic`` and ``kinematic`` backends. Each link
carries its weight, N = m g, and feels at its centre the friction of the
anisotropic Coulomb law that an elliptic friction cone gives by maximum
dissipation (as MuJoCo's elliptic cones do). With the slip u in the link frame
(v_t along the link, v_n across it and, when ``sliding``, the link's rate r) and
the coefficients mu = (mu_t, mu_n, mu_r),

    f_k = -N mu_k^2 u_k / sqrt(sum_j mu_j^2 u_j^2)                          (law C)

is the force (and torque) in the ellipsoid sum_k (f_k / mu_k)^2 <= N^2 that
maximises the dissipation -f . u; its magnitude in the cone's metric is N. It is
*not* the decoupled law of Hu et al. (2009), f = -N (mu_t v_t, mu_n v_n) / |v|,
which is the maximum-dissipation force of no cone and agrees with law C only for
equal coefficients.

``sliding``: the torsional coefficient mu_r = mu_n l / sqrt(3) (m) is the Coulomb
analogue of the report's eq. 5. The normal slip along the link is v_n + s r, whose
mean square over s in [-l, l] is v_n^2 + (l^2 / 3) r^2, so
mu_n^2 <(v_n + s r)^2> = mu_n^2 v_n^2 + mu_r^2 r^2. ``rolling`` (wheels at the
link centres): mu_r = 0, and u has two components.

Regularisation (law C_reg): the root is replaced by

    sqrt(sum_j mu_j^2 u_j^2 + (mu_max v_reg)^2),    mu_max = max(mu_t, mu_n),

smooth everywhere and law C again as v_reg -> 0 (the force's relative deficit is
(mu_max v_reg)^2 / (2 sum_j mu_j^2 u_j^2) away from zero slip). A slip of v_reg in
the direction of the larger coefficient brings the force to 1 / sqrt(2) of its
Coulomb value; mu_t or mu_n in place of mu_max would only rescale v_reg. Near zero
slip the law is viscous, with coefficients N mu_k^2 / (mu_max v_reg): per unit of a
link's mass, and of its inertia m l^2 / 3 for the torsion, the fastest rate is
g mu_max / v_reg (1/s), which sets the step of the explicit integrators
(:func:`max_step`). Measured with the default six-link robot (perfect tracking,
three gaits, v_reg = 1e-2, 3e-3, 1e-3, 3e-4 m/s): speed and power change about
tenfold less at each step, as v_reg^2, in both friction cases (at 1e-3 within 3e-6
of 3e-4 sliding, 8e-5 rolling). A four-link rolling gait (30 deg, 60 deg, 1 rad/s,
0.085 m/s) converged only about as sqrt(v_reg), its speed moving 0.3 % from 1e-3
to 3e-4: its point contacts stick, and the regularised law lets a stuck contact creep.

The rest is the model of :mod:`snakemj.physics.analytic` (eq. 4-17) with this
friction in place of eq. 18-19 and eq. 5; inertia is kept (Coulomb friction makes the
perfect-tracking model nonlinear in the body velocity, so there is no affine
periodic-orbit solve as in :mod:`snakemj.physics.orbit`).
"""

from __future__ import annotations

import math

import numpy as np

from snakemj.params import GRAVITY, Controller, Robot
from snakemj.physics import analytic, native
from snakemj.physics.analytic import (
    apply,
    chain_matrices,
    link_velocities,
)
from snakemj.physics.gait import joint_reference

# m/s. The speeds and powers of the results depend on it: changing it changes what
# evaluate() returns for the coulomb ground (bump COULOMB_REVISION and
# COULOMB_TRACKING_REVISION with it).
V_REG = 1.0e-3
# Steps of the explicit RK4 (stable to |lambda dt| = 2.78 on a real decay) in units of
# v_reg / (g mu_max). Measured largest |lambda| of the linearised chain with every link
# in the viscous core of law C_reg (n = 3, 6, 10, both cases): perfect tracking
# 0.91-1.0 g mu_max / v_reg; the PD loop at the default gains up to 1.86 (sliding: the
# joint damping and the torsion together), 0.98 (rolling).
KINEMATIC_STEP = 2.0
CLOSED_LOOP_STEP = 1.0


def friction_coefficients(robot: Robot) -> tuple[float, float, float, float]:
    """The coefficients of law C for ``robot`` and the normal force of one link.

    Args:
        robot: its ``mu_t``, ``mu_n`` (dimensionless), ``mu_r`` (m) and ``mass``.

    Returns:
        (mu_t, mu_n, mu_r, N): mu_r in m (mu_n l / sqrt(3) when sliding, else 0) and
        N = m g in newtons (g = :data:`snakemj.params.GRAVITY`).
    """
    return robot.mu_t, robot.mu_n, robot.mu_r, robot.mass * GRAVITY


def elliptic_friction(
    u: np.ndarray, mu: np.ndarray, normal: float | np.ndarray, v_reg: float
) -> np.ndarray:
    """Law C_reg, the regularised maximum-dissipation friction of an elliptic cone.

    f_k = -N mu_k^2 u_k / sqrt(sum_j mu_j^2 u_j^2 + (mu_max v_reg)^2), with mu_max the
    largest of the first two (translational) coefficients.

    Args:
        u: (..., k) slip in the contact frame: m/s, and rad/s for a torsional entry.
        mu: (k,) coefficients, k >= 2: dimensionless, and m for a torsional entry.
        normal: N, normal force, broadcast against ``u[..., 0]``.
        v_reg: m/s, regularisation velocity; 0 gives law C (zero force at zero slip).

    Returns:
        (..., k) force (N) and torque (N m) components, opposing u.

    Raises:
        ValueError: if v_reg < 0, a coefficient is negative or mu has fewer than 2 entries.
    """
    mu = np.asarray(mu, dtype=float)
    if v_reg < 0 or mu.ndim != 1 or mu.size < 2 or (mu < 0).any():
        raise ValueError(f"need v_reg >= 0 and mu >= 0 with k >= 2 entries, got {v_reg}, {mu}")
    eps = float(mu[:2].max()) * v_reg
    weighted = mu**2 * u
    root = np.sqrt((weighted * u).sum(axis=-1) + eps * eps)
    scale = np.divide(np.broadcast_to(np.asarray(normal, dtype=float), root.shape), root,
                      out=np.zeros_like(root), where=root > 0)
    return -weighted * scale[..., None]


def link_friction(
    theta: np.ndarray,
    x_dot: np.ndarray,
    y_dot: np.ndarray,
    rate: np.ndarray,
    robot: Robot,
    v_reg: float,
    sincos: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Law C_reg on every link: the world-frame force at its centre and the torque on it.

    Args:
        theta: (B, n) link angles, rad. x_dot, y_dot: (B, n) link centre velocities, m/s.
        rate: (B, n) link rates theta', rad/s.
        robot: coefficients and normal force (:func:`friction_coefficients`).
        v_reg: m/s, regularisation velocity.
        sincos: (sin theta, cos theta) if the caller has them already.

    Returns:
        f_x, f_y (B, n) in N, and the torque on each link (B, n) in N m (zero when rolling).
    """
    s, c = (np.sin(theta), np.cos(theta)) if sincos is None else sincos
    mu_t, mu_n, mu_r, normal = friction_coefficients(robot)
    # elliptic_friction, written out per component (no stacking: this is the hot path).
    v_t, v_n = c * x_dot + s * y_dot, c * y_dot - s * x_dot
    a_t, a_n, a_r = mu_t * mu_t * v_t, mu_n * mu_n * v_n, mu_r * mu_r * rate
    eps = max(mu_t, mu_n) * v_reg
    root = np.sqrt(a_t * v_t + a_n * v_n + a_r * rate + eps * eps)
    scale = np.divide(normal, root, out=np.zeros_like(root), where=root > 0)
    f_t, f_n = -a_t * scale, -a_n * scale
    return c * f_t - s * f_n, s * f_t + c * f_n, -a_r * scale


def _bias(
    theta: np.ndarray, theta_dot: np.ndarray, w_dot: np.ndarray,
    sincos: tuple[np.ndarray, np.ndarray], robot: Robot, v_reg: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """bias (B, n) N m, com_acc (B, 2) m/s^2 and dissipated (B,) W of :func:`coulomb_terms`.

    The Coriolis term sum_j H_ij sin(theta_i - theta_j) theta_j'^2 is expanded as
    s_i (H (c theta'^2))_i - c_i (H (s theta'^2))_i (s, c: sin, cos theta), without
    the (B, n, n) angle differences.
    """
    ch = chain_matrices(robot)
    s, c = sincos
    squares = theta_dot * theta_dot
    coriolis = s * apply(ch.H, c * squares) - c * apply(ch.H, s * squares)
    x_dot, y_dot = link_velocities(theta, theta_dot, w_dot, ch.N, sincos=sincos)
    f_x, f_y, torque = link_friction(theta, x_dot, y_dot, theta_dot, robot, v_reg, sincos=sincos)
    generalised = s * apply(ch.N.T, f_x) - c * apply(ch.N.T, f_y) + torque  # eq. 10, + torque
    com_acc = np.stack([f_x.sum(axis=1), f_y.sum(axis=1)], axis=1) / robot.total_mass
    dissipated = -(f_x * x_dot + f_y * y_dot + torque * theta_dot).sum(axis=1)
    return coriolis - generalised, com_acc, dissipated


def coulomb_terms(
    theta: np.ndarray, theta_dot: np.ndarray, w_dot: np.ndarray, robot: Robot, v_reg: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The terms of eq. 4 that do not depend on the joint torques, on the Coulomb ground.

    As :func:`snakemj.physics.analytic.dynamics_terms`, with law C_reg in place of
    eq. 18-19 and its torsional torque in place of eq. 5 (cos(theta_i - theta_j) is
    formed as c_i c_j + s_i s_j).

    Args:
        theta, theta_dot: (B, n) link angles and rates, rad and rad/s.
        w_dot: (B, 2) centre-of-mass velocity, m/s. v_reg: m/s.

    Returns:
        inertia (B, n, n) kg m^2 (eq. 6); bias (B, n) N m, C theta'^2 - L' f - tau;
        com_acc (B, 2) m/s^2, E' f / M; dissipated (B,) W, -sum_i (f_i . v_i + tau_i
        theta_i') >= 0.
    """
    s, c = np.sin(theta), np.cos(theta)
    cos_diff = c[:, :, None] * c[:, None, :] + s[:, :, None] * s[:, None, :]
    inertia = robot.inertia * np.eye(robot.n_links) + chain_matrices(robot).H * cos_diff
    return (inertia, *_bias(theta, theta_dot, w_dot, (s, c), robot, v_reg))


def inertia_times(x: np.ndarray, sincos: tuple[np.ndarray, np.ndarray], robot: Robot) -> np.ndarray:
    """J x (B, n) for eq. 6's inertia J = J_0 I + H cos(theta_i - theta_j), without forming J.

    J x = J_0 x + c (H (c x)) + s (H (s x)), with s, c = sin, cos theta (B, n) and x (B, n).
    """
    s, c = sincos
    H = chain_matrices(robot).H
    return robot.inertia * x + c * apply(H, c * x) + s * apply(H, s * x)


def closed_loop_rhs(
    t: float | np.ndarray,
    y: np.ndarray,
    gaits: np.ndarray,
    robot: Robot,
    controller: Controller,
    v_reg: float = V_REG,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Eq. 4 under the joint PD controller on the Coulomb ground (the ``analytic`` backend).

    As :func:`snakemj.physics.analytic.closed_loop_rhs` with :func:`coulomb_terms`.

    Args:
        t: time, s (scalar or (B,)). y: (B, 2n+4) state (theta, w, theta', w').
        gaits: (B, 3) gait array. v_reg: m/s.

    Returns:
        y_dot (B, 2n+4) and per-gait samples: ``power`` (B,) W (u . phi'),
        ``dissipated`` (B,) W, ``phi_error`` (B, n-1) rad.
    """
    def terms(theta, theta_dot, w_dot, robot):
        return coulomb_terms(theta, theta_dot, w_dot, robot, v_reg)

    return analytic.closed_loop_rhs(t, y, gaits, robot, controller, terms=terms)


def kinematic_rhs(
    t: float | np.ndarray,
    z: np.ndarray,
    gaits: np.ndarray,
    robot: Robot,
    v_reg: float = V_REG,
    compiled: bool = False,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Perfect tracking on the Coulomb ground (the ``kinematic`` backend): 3 rigid-body DOF.

    As :func:`snakemj.physics.analytic.kinematic_rhs`: theta = theta_0 e + T phi_r(t)
    (eq. 20), e' eq. 4 gives theta_0'' (e' D' = 0 removes the joint torques), and the
    torques follow by inverse dynamics, u = -(D D')^-1 D (J theta'' + bias).

    Args:
        t: time, s (scalar or (B,)). z: (B, 6) (theta_0 rad, w m, theta_0' rad/s, w' m/s).
        gaits: (B, 3) gait array. v_reg: m/s.
        compiled: the compiled kernel (:func:`snakemj.physics.native.kinematic_rhs` with
            law C_reg) where it is available. It agrees with numpy to rounding, in the
            last bits, so a caller keeps one form for the numbers a cache key names.

    Returns:
        z_dot (B, 6) and samples ``power`` (B,) W, ``dissipated`` (B,) W, ``torque``
        (B, n-1) N m.
    """
    shape = joint_reference(gaits, t, robot.n_links)
    if compiled:
        mu_t, mu_n, mu_r, normal = friction_coefficients(robot)
        out = native.kinematic_rhs(z, shape, chain_matrices(robot),
                                   (robot.inertia, 0.0, 0.0, 0.0, robot.total_mass),
                                   law=(mu_t, mu_n, mu_r, normal, max(mu_t, mu_n) * v_reg))
        if out is not None:
            z_dot, power, dissipated, torque = out
            return z_dot, {"power": power, "dissipated": dissipated, "torque": torque}
    return kinematic_rhs_numpy(z, shape, robot, v_reg)


def kinematic_rhs_numpy(z: np.ndarray, shape: tuple[np.ndarray, np.ndarray, np.ndarray],
                        robot: Robot, v_reg: float = V_REG
                        ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """:func:`kinematic_rhs` in numpy, for the prescribed ``shape`` (phi, phi', phi'')."""
    ch = chain_matrices(robot)
    phi, phi_dot, phi_ddot = shape
    theta = z[:, :1] + apply(ch.T, phi)
    theta_dot = z[:, 3:4] + apply(ch.T, phi_dot)
    sincos = (np.sin(theta), np.cos(theta))
    bias, com_acc, dissipated = _bias(theta, theta_dot, z[:, 4:6], sincos, robot, v_reg)
    known = inertia_times(apply(ch.T, phi_ddot), sincos, robot) + bias
    rows = inertia_times(np.ones_like(theta), sincos, robot)  # J e
    theta0_ddot = -known.sum(axis=1) / rows.sum(axis=1)
    residual = known + rows * theta0_ddot[:, None]  # J theta'' + bias
    u = -apply(ch.DDt_inv_D, residual)
    z_dot = np.concatenate([z[:, 3:6], theta0_ddot[:, None], com_acc], axis=1)
    return z_dot, {"power": (u * phi_dot).sum(axis=1), "dissipated": dissipated, "torque": u}


def max_step(robot: Robot, v_reg: float = V_REG, closed_loop: bool = False) -> float:
    """Largest explicit RK4 step for law C_reg, s: factor v_reg / (g mu_max).

    Args:
        robot: its coefficients (:func:`friction_coefficients`). v_reg: m/s.
        closed_loop: the PD loop's factor (:data:`CLOSED_LOOP_STEP`) instead of perfect
            tracking's (:data:`KINEMATIC_STEP`).

    Returns:
        The step, s (inf when v_reg or mu_max is 0: nothing stiff).
    """
    mu_t, mu_n, _, _ = friction_coefficients(robot)
    rate = GRAVITY * max(mu_t, mu_n) / v_reg if v_reg > 0 else 0.0
    factor = CLOSED_LOOP_STEP if closed_loop else KINEMATIC_STEP
    return factor / rate if rate > 0 else math.inf
