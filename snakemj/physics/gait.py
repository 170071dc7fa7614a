"""The serpenoid reference (eq. 20) and the chain geometry it implies.

Conventions used everywhere in snakemj (0-based indices in code):

* link ``i`` (0..n-1) has centre ``(x_i, y_i)`` and absolute angle ``theta_i``;
  its axis points from joint ``i-1`` to joint ``i``, so link ``i+1`` hangs off
  the ``+axis`` end of link ``i``;
* joint ``j`` (0..n-2) joins links ``j`` and ``j+1``; its angle is
  ``phi_j = theta_{j+1} - theta_j`` (eq. 21), i.e. ``D theta = -phi`` with D of eq. 16;
* the reference is ``phi_j(t) = alpha sin(omega t + j beta)`` (eq. 20 with i = j+1).

Gaits are given as an array ``G`` of shape (B, 3) holding (alpha rad, beta rad, omega rad/s),
or as the (B, W) waveforms of another gait family (:mod:`snakemj.physics.families`), whose
reference :func:`joint_reference` gives likewise.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from snakemj.params import Gait, ParameterError
from snakemj.physics.families import SERPENOID_WIDTH, fourier_coefficients


def as_gait_array(gaits: Gait | Sequence[Gait] | np.ndarray) -> np.ndarray:
    """Normalise one gait, a sequence of gaits or a (B, 3) array into a (B, 3) float array.

    A (B, W) array of a gait family's waveforms (W = 3 + 2 K (n-1),
    :meth:`snakemj.physics.families.GaitFamily.waveforms`) passes as it is.

    Raises:
        ParameterError: if the array has the wrong shape, is not finite, omega <= 0, or
            |alpha| or |beta| exceeds 2 pi (angles in degrees given as radians).
    """
    if isinstance(gaits, Gait):
        return gaits.as_array()[None, :]
    if isinstance(gaits, (list, tuple)) and gaits and isinstance(gaits[0], Gait):
        return np.stack([g.as_array() for g in gaits])
    arr = np.asarray(gaits, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    waveform = arr.ndim == 2 and arr.shape[1] > 3 and (arr.shape[1] - 3) % 2 == 0
    if arr.ndim != 2 or (arr.shape[1] != 3 and not waveform):
        raise ParameterError(f"gaits must have shape (B, 3) (alpha, beta, omega), or be the "
                             f"waveforms of a gait family (snakemj.physics.families), got "
                             f"{arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError("gait values must be finite")
    if np.any(arr[:, 2] <= 0):
        raise ParameterError("omega must be > 0 for every gait")
    too_big = np.flatnonzero(np.any(np.abs(arr[:, :2]) > 2.0 * np.pi, axis=1))
    if len(too_big):
        a, b, w = arr[too_big[0]]
        raise ParameterError(
            f"gait angles are radians, and |alpha| or |beta| above 2 pi cannot be: row "
            f"{too_big[0]} is ({a:g}, {b:g}, {w:g}); for degrees use Gait.from_degrees("
            f"{a:g}, {b:g}, {w:g}) or np.radians on the first two columns")
    return arr


def joint_reference(
    gaits: np.ndarray, t: np.ndarray | float, n_links: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference joint angles and their first two time derivatives (eq. 20).

    Args:
        gaits: (B, 3) array of (alpha rad, beta rad, omega rad/s).
        t: time in s, scalar or broadcastable to (B,) or (B, T).
        n_links: number of links n.

    Returns:
        phi, phi_dot, phi_ddot, each of shape (B, n-1) for scalar or (B,) t, or
        (B, T, n-1) for (B, T) t; rad, rad/s, rad/s^2.
    """
    if gaits.shape[1] != SERPENOID_WIDTH:
        return fourier_reference(gaits, t, n_links)
    alpha, beta, omega = (gaits[:, k] for k in range(3))
    t = np.asarray(t, dtype=float)
    j = np.arange(n_links - 1)
    extra = (None,) * max(t.ndim - 1, 0)
    if t.ndim == 0:
        t = np.broadcast_to(t, alpha.shape)
    a = alpha[(slice(None),) + extra + (None,)]
    b = beta[(slice(None),) + extra + (None,)]
    w = omega[(slice(None),) + extra + (None,)]
    phase = w * t[..., None] + j * b
    s, c = np.sin(phase), np.cos(phase)
    return a * s, a * w * c, -a * w * w * s


def fourier_reference(
    waveforms: np.ndarray, t: np.ndarray | float, n_links: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`joint_reference` of a gait family's Fourier waveforms (:mod:`snakemj.physics.families`).

    phi_j = sum_k s_kj sin(k omega t) + c_kj cos(k omega t), and its two derivatives.

    Args:
        waveforms: (B, 3 + 2 K (n-1)) rows of :func:`snakemj.physics.families.fourier_row`.
        t, n_links: as :func:`joint_reference`.

    Returns:
        phi, phi_dot, phi_ddot as :func:`joint_reference`.

    Raises:
        ParameterError: for a width that is no waveform of an ``n_links`` robot.
    """
    s, c = fourier_coefficients(waveforms, n_links)  # (B, K, n-1)
    omega = waveforms[:, 2]
    t = np.asarray(t, dtype=float)
    if t.ndim == 0:
        t = np.broadcast_to(t, omega.shape)
    extra = (None,) * max(t.ndim - 1, 0)
    phi = phi_dot = phi_ddot = 0.0
    for k in range(s.shape[1]):
        if not (s[:, k].any() or c[:, k].any()):
            continue  # a harmonic no gait of the batch has (adding its zeros changes nothing)
        kw = (k + 1) * omega[(slice(None),) + extra + (None,)]
        sk = s[(slice(None),) + extra + (k,)]
        ck = c[(slice(None),) + extra + (k,)]
        phase = kw * t[..., None]
        sin, cos = np.sin(phase), np.cos(phase)
        phi = phi + sk * sin + ck * cos
        phi_dot = phi_dot + kw * (sk * cos - ck * sin)
        phi_ddot = phi_ddot - kw * kw * (sk * sin + ck * cos)
    return phi, phi_dot, phi_ddot


def reference_slopes(
    gaits: np.ndarray, dt: np.ndarray | float, *, first: int, steps: int, n_links: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference at steps ``first .. first+steps`` and its slope over each step.

    A joint actuator whose activation integrates its ctrl follows phi_r exactly at
    every step when ctrl holds the slope (phi_r(t_k+1) - phi_r(t_k)) / dt over
    [t_k, t_k+1], t_k = k dt; likewise phi_r'. This is the one place the controls
    are derived from eq. 20.

    Args:
        gaits: (B, 3) array of (alpha rad, beta rad, omega rad/s).
        dt: (B,) or scalar time step, s.
        first: index of the first step (may be negative: t = first dt).
        steps: number of steps S.
        n_links: number of links n.

    Returns:
        phi_r (B, S+1, n-1) rad at steps first .. first+S; the slopes of phi_r
        (rad/s) and of phi_r' (rad/s^2), each (B, S, n-1).
    """
    dt = np.broadcast_to(np.asarray(dt, dtype=float), (len(gaits),))
    t = (first + np.arange(steps + 1))[None, :] * dt[:, None]
    phi_r, phi_r_dot, _ = joint_reference(gaits, t, n_links)
    slope = np.diff(phi_r, axis=1) / dt[:, None, None]
    slope_dot = np.diff(phi_r_dot, axis=1) / dt[:, None, None]
    return phi_r, slope, slope_dot


def cumulative_matrix(n_links: int) -> np.ndarray:
    """T of shape (n, n-1) with theta = theta_0 e + T phi: T[i, j] = 1 if j < i."""
    return np.tril(np.ones((n_links, n_links - 1)), k=-1)


def link_angles(phi: np.ndarray, theta0: np.ndarray) -> np.ndarray:
    """Absolute link angles from joint angles, theta_i = theta_0 + sum_{j<i} phi_j.

    Args:
        phi: (..., n-1) joint angles, rad.
        theta0: (...) angle of link 0, rad.

    Returns:
        (..., n) absolute angles, rad.
    """
    zeros = np.zeros(phi.shape[:-1] + (1,))
    return theta0[..., None] + np.concatenate([zeros, np.cumsum(phi, axis=-1)], axis=-1)


def centred_positions(theta: np.ndarray, half_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Link centres relative to the centre of mass: x = -N cos(theta), y = -N sin(theta).

    Equivalent to the report's eq. 11 (N = l D'(DD')^-1 A) for equal links, computed
    here by walking the chain and subtracting the mean.

    Args:
        theta: (..., n) absolute angles, rad.
        half_length: l, m.

    Returns:
        x, y, each (..., n), m, with zero mean over links.
    """
    c, s = np.cos(theta), np.sin(theta)
    # centre_i = centre_0 + l cos th_0 + 2 l sum_{0<k<i} cos th_k + l cos th_i
    steps_x = half_length * (c[..., :-1] + c[..., 1:])
    steps_y = half_length * (s[..., :-1] + s[..., 1:])
    zeros = np.zeros(theta.shape[:-1] + (1,))
    x = np.concatenate([zeros, np.cumsum(steps_x, axis=-1)], axis=-1)
    y = np.concatenate([zeros, np.cumsum(steps_y, axis=-1)], axis=-1)
    return x - x.mean(axis=-1, keepdims=True), y - y.mean(axis=-1, keepdims=True)
