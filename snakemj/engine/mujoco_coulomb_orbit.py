"""A start on MuJoCo's own periodic orbit for the ``coulomb`` ground.

On Coulomb friction a disturbance of the body velocity relaxes at about g mu / |slip|: the
faster the gait and the smaller mu, the more half cycles a plain run needs before the
``half`` window's mirror test (:mod:`snakemj.engine.measure`) passes; from rest at
omega = 5 rad/s and mu = 0.11 not even six cycles suffice. The symmetric orbit is the
fixed point of the half-cycle map: started from the body velocity xi at t = 0, the run's
xi at T/2, mirrored, is xi again. A gait with even harmonics has no mirror image half a
cycle on: its orbit is the fixed point of the map of a whole cycle, xi(T) = xi
(:func:`snakemj.engine.measure.measure_unit` says which unit a batch takes).
:func:`orbit_states` finds it with Broyden's method on that map, each evaluation one
MuJoCo unit (a half or a whole cycle):

* the run starts from the batch's start; after each half cycle the state is mirrored
  (the world reflected about its x axis: y, yaw, joint angles and the references change
  sign), which is a state at t = 0 again, since phi(t + T/2) = -phi(t) and Coulomb friction
  is mirror-symmetric; after a whole cycle the state is one at t = 0 as it is, since the
  reference is periodic and the floor's friction does not depend on where the chain is or
  which way it faces (:func:`unit_start`);
* its body velocity is then replaced by Broyden's next estimate (the CoM velocity in the
  frame of link 0 and that link's rate, set through the root's slides and hinge) and the
  next unit runs from there, every other state (joint lag, the vertical slide)
  carried over from the simulation itself;
* a gait stops once the mismatch is below ``ORBIT_TOL`` of the steady test's
  tolerance, or after ``MAX_MAPS`` units; a step is at most ``MAX_STRIDE`` times
  the unit's own move (:func:`_safeguarded`).

The search starts from the batch's start and, where given, an inverse Jacobian of
the map from another model; without one the first step is a plain unit (H = -I).
:func:`snakemj.engine.evaluate.evaluate` starts it on the perfect-tracking model's coarse
orbit with the inverse of that model's differenced Jacobian
(:func:`snakemj.engine.coulomb_orbit.orbit_guess`): the joints on the reference, the body
on that orbit, which lies within a few per cent of MuJoCo's.
:func:`snakemj.engine.mujoco_backend.simulate` meters every unit of the search
(:func:`measured_half_cycle`): the first that passes the steady test is the gait's
measurement, and a gait whose search does not close is measured from the result as from any
start.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from snakemj.engine import timings
from snakemj.engine.coulomb_orbit import broyden_update
from snakemj.engine.measure import SPEED_ATOL, body_velocity, measure_unit, unit_mirror
from snakemj.physics.gait import reference_slopes

MAX_MAPS = 16  # units (half or whole cycles) at most in the orbit search
MAX_STRIDE = 10.0  # a step is at most this many times the unit's own move
ORBIT_TOL = 1.0  # of the steady test's tolerance: the search stops once its half would pass
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _xi(model: mujoco.MjModel, data: mujoco.MjData, lay, state: np.ndarray) -> np.ndarray:
    """Body velocity (3,) of one state: CoM velocity in link 0's frame (m/s) and its rate."""
    mujoco.mj_setState(model, data, state, STATE_SPEC)
    mujoco.mj_forward(model, data)
    sd = data.sensordata
    return body_velocity(sd[lay.com_vel], sd[lay.yaw], sd[lay.yaw_rate])


def mirrored(model: mujoco.MjModel, data: mujoco.MjData, lay, state: np.ndarray,
             xi: np.ndarray | None = None) -> np.ndarray:
    """The state reflected about the world x axis, at t = 0, its body velocity set to ``xi``.

    Args:
        state: (nstate,) FULLPHYSICS state at a half-cycle boundary.
        xi: (3,) body velocity of the mirrored state, or None to keep the mirror's.

    Returns:
        (nstate,) the new state.
    """
    return unit_start(model, data, lay, state, xi, unit=0.5)


def unit_start(model: mujoco.MjModel, data: mujoco.MjData, lay, state: np.ndarray,
               xi: np.ndarray | None = None, *, unit: float) -> np.ndarray:
    """The state at the end of a unit as a state at t = 0, its body velocity set to ``xi``.

    After half a cycle (``unit`` 0.5) it is reflected about the world x axis (y, yaw, the
    joint angles and the references change sign); after a whole cycle it is kept as it is.

    Args:
        state: (nstate,) FULLPHYSICS state at a unit's boundary.
        xi: (3,) body velocity of the new state, or None to keep its own.

    Returns:
        (nstate,) the new state.
    """
    mujoco.mj_setState(model, data, state, STATE_SPEC)
    if unit == 0.5:
        flip = np.ones(model.nq)
        for name in ("root_y", "root_yaw") + tuple(f"joint{j}" for j in range(lay.phi.size)):
            flip[model.jnt_qposadr[model.joint(name).id]] = -1.0
        data.qpos[:] *= flip
        data.qvel[:] *= flip  # slides and hinges: one dof per coordinate
        data.act[:] *= -1.0  # the references phi_r, phi_r' change sign
    data.time = 0.0
    if xi is not None:
        set_body_velocity(model, data, lay, xi)
    out = np.empty_like(state)
    mujoco.mj_getState(model, data, out, STATE_SPEC)
    return out


def set_body_velocity(model: mujoco.MjModel, data: mujoco.MjData, lay, xi: np.ndarray) -> None:
    """Give ``data``'s state the body velocity xi (3,), changing only the root's velocities.

    The root hinge turns the chain about link 0's centre, so a change r of its rate moves
    the CoM by r z x (CoM - centre); the root slides make up the rest of the CoM's change.
    """
    mujoco.mj_forward(model, data)
    sd = data.sensordata
    now = body_velocity(sd[lay.com_vel], sd[lay.yaw], sd[lay.yaw_rate])
    du, rate = xi[:2] - now[:2], xi[2] - now[2]
    c, s = np.cos(sd[lay.yaw]), np.sin(sd[lay.yaw])
    dof = {n: model.jnt_dofadr[model.joint(n).id] for n in ("root_x", "root_y", "root_yaw")}
    arm = sd[lay.com] - data.qpos[[model.jnt_qposadr[model.joint(n).id]
                                    for n in ("root_x", "root_y")]]
    dv = np.array([c * du[0] - s * du[1], s * du[0] + c * du[1]])
    dv -= rate * np.array([-arm[1], arm[0]])
    data.qvel[dof["root_x"]] += dv[0]
    data.qvel[dof["root_y"]] += dv[1]
    data.qvel[dof["root_yaw"]] += rate


def half_cycle(models, datas, pool, lay, gaits, dt, half, state, chunk_steps: int = 256
               ) -> np.ndarray:
    """Each gait's state after its ``half`` (B,) steps of dt (B,) from ``state`` (B, nstate) at t = 0.

    ``half`` counts a unit's steps: a half cycle's, or a whole one's for a batch whose unit
    is the cycle.

    Args:
        models: (B,) one model per gait, with its step. datas, pool: the rollout's.
        lay: the model's layout. gaits: (B, 3). chunk_steps: steps per rollout call.
    """
    state = state.copy()
    timings.count("orbit half cycles", len(gaits))
    k0 = 0  # every live gait is at the same step: all start at 0 and advance together
    while (live := np.flatnonzero(half > k0)).size:
        K = int(min(chunk_steps, (half[live] - k0).min()))
        _, slope, slope_dot = reference_slopes(gaits[live], dt[live], first=k0, steps=K,
                                               n_links=lay.phi.size + 1)
        st, _ = timings.rollout(pool, [models[b] for b in live], datas, state[live],
                                lay.controls(slope, slope_dot))
        state[live] = st[:, -1]
        k0 += K
    return state


def _safeguarded(step: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Broyden's steps (b, 3), each shortened to at most ``MAX_STRIDE`` times its residual.

    A plain unit moves xi by |F|; a slowly relaxing gait needs a step many times
    that, but a step far beyond it is an inverse Jacobian learnt on a strongly nonlinear
    map: unbounded, such a step can throw a wide, fast gait's xi to many times its orbit's
    speed, far from the orbit it was near.
    """
    size = np.linalg.norm(step, axis=1)
    limit = MAX_STRIDE * np.linalg.norm(F, axis=1)
    return step * np.minimum(1.0, limit / np.maximum(size, 1e-300))[:, None]


def measured_half_cycle(models, datas, pool, reducer, state: np.ndarray, chunk_steps: int = 256
                        ) -> np.ndarray:
    """:func:`half_cycle` with every chunk's sensor data reduced into ``reducer``'s meter.

    Each gait runs one step past its unit (the meter's ``half``), so that the sample at the
    unit's end (the steady test's second boundary) is recorded; the state returned is the
    one at the end.

    Args:
        models: (B,) one model per gait. reducer: a
            :class:`~snakemj.engine.mujoco_backend.ChunkReducer` of these B gaits, its meter
            measuring one unit (a half or a whole cycle) from step 0. state: (B, nstate) at
            t = 0.

    Returns:
        (B, nstate) each gait's state after its unit.
    """
    half = reducer.meter.half
    timings.count("orbit half cycles", len(models))
    state, end = state.copy(), np.empty_like(state)
    k0 = 0
    while (live := np.flatnonzero(half + 1 > k0)).size:
        K = int(min(chunk_steps, (half[live] + 1 - k0).min()))
        chunk = reducer.inputs(k0, live, steps=K)
        st, sd = timings.rollout(pool, [models[b] for b in live], datas, state[live],
                                 chunk.ctrl)
        at = half[live] - k0  # the half ends after this many of the chunk's steps
        hit = np.flatnonzero((at >= 1) & (at <= K))
        end[live[hit]] = st[hit, at[hit] - 1]
        state[live] = st[:, -1]
        reducer.reduce_chunk(chunk, st, sd)
        k0 += K
    return end


@dataclasses.dataclass
class OrbitSearch:
    """The outcome of :func:`orbit_search`.

    Attributes:
        state: (B, nstate) where to measure from the gaits that are not ``done``.
        measured: the metered units' results, (B,) arrays as
            :meth:`~snakemj.engine.measure.CycleMeter.results` gives them plus ``unstable``,
            valid where ``done``; None without a measure.
        done: (B,) True where the last unit passed the steady test (or failed).
    """

    state: np.ndarray
    measured: dict[str, np.ndarray] | None
    done: np.ndarray


def orbit_states(models, datas, pool, lay, gaits: np.ndarray, dt: np.ndarray, half: np.ndarray,
                 state: np.ndarray, *, rtol: float, lever: float,
                 inverse_jacobian: np.ndarray | None = None,
                 unit: float | None = None) -> np.ndarray:
    """States at t = 0 near MuJoCo's periodic orbit: :func:`orbit_search`'s ``state``."""
    return orbit_search(models, datas, pool, lay, gaits, dt, half, state, rtol=rtol, lever=lever,
                        inverse_jacobian=inverse_jacobian, unit=unit).state


def orbit_search(models, datas, pool, lay, gaits: np.ndarray, dt: np.ndarray, half: np.ndarray,
                 state: np.ndarray, *, rtol: float, lever: float,
                 inverse_jacobian: np.ndarray | None = None,
                 measure=None, unit: float | None = None) -> OrbitSearch:
    """Broyden's search for MuJoCo's periodic orbit (see the module docstring).

    Args:
        models: one model per gait (its step dt). datas: rollout MjData. pool: the rollout pool.
        lay: the model's :class:`~snakemj.engine.layout.Layout`.
        gaits: (B, 3). dt: (B,) s. half: (B,) steps per unit.
        state: (B, nstate) start at t = 0. rtol: the steady test's tolerance.
        lever: m, the rate's weight in the mismatch (the link half-length).
        inverse_jacobian: (B, 3, 3) Broyden's first estimate of the unit's map's inverse
            Jacobian in xi scaled by (1, 1, lever), or None for -I.
        measure: ``measure(rows, start) -> (end, results)``: one metered unit of the
            gaits ``rows`` from ``start`` (b, nstate), its end states and its meter's
            results (``steady``, ``failed`` among them). With it every map is measured, a
            gait's search ends on the first unit that passes the steady test (or
            fails), and that unit is its measurement; without it a gait stops once
            the mismatch is below ``ORBIT_TOL`` of the test's tolerance, unmeasured.
        unit: cycles per map, 0.5 (the mirror map of a half cycle) or 1 (the map of a whole
            cycle); default the batch's :func:`~snakemj.engine.measure.measure_unit`, which
            ``half`` and ``measure`` must have been planned for.
    """
    B = len(gaits)
    unit = measure_unit(gaits, lay.phi.size + 1) if unit is None else unit
    mirror = unit_mirror(unit)
    model, data = models[0], mujoco.MjData(models[0])
    scale = np.array([1.0, 1.0, lever])
    x = np.array([_xi(model, data, lay, s) for s in state]) * scale
    H = (np.broadcast_to(-np.eye(3), (B, 3, 3)) if inverse_jacobian is None
         else np.asarray(inverse_jacobian, dtype=float)).copy()
    F, step = np.zeros((B, 3)), np.zeros((B, 3))
    live, done, measured = np.arange(B), np.zeros(B, dtype=bool), None
    for it in range(MAX_MAPS):
        if measure is None:
            end = half_cycle([models[b] for b in live], datas, pool, lay, gaits[live], dt[live],
                             half[live], state[live])
        else:
            end, results = measure(live, state[live])
            measured = _store(measured, results, live, B)
        xi_end = np.array([_xi(model, data, lay, s) for s in end]) * scale
        F_new = mirror * xi_end - x[live]
        if it:  # from the last step and the change of F
            H[live] = broyden_update(H[live], step[live], F_new - F[live])
        F[live] = F_new
        if measure is None:
            close = np.abs(F_new).max(axis=1) <= ORBIT_TOL * (
                rtol * np.hypot(x[live, 0], x[live, 1]) + SPEED_ATOL)
        else:
            close = results["steady"] | results["failed"]
            done[live[close]] = True
        step[live] = _safeguarded(-np.einsum("bij,bj->bi", H[live], F_new), F_new)
        step[live[close]] = 0.0
        x[live] += step[live]
        for i, b in enumerate(live):
            if not (measure is not None and close[i]):
                state[b] = unit_start(model, data, lay, end[i],
                                      None if close[i] else x[b] / scale, unit=unit)
        live = live[~close]
        if not live.size:
            break
    return OrbitSearch(state, measured, done)


def _store(measured: dict | None, results: dict, rows: np.ndarray, B: int) -> dict:
    """Write one map's results (b,) into the (B,) arrays of ``measured`` at ``rows``."""
    if measured is None:
        measured = {k: np.full(B, np.nan) if v.dtype.kind == "f" else np.zeros(B, dtype=v.dtype)
                    for k, v in results.items()}
    for key, value in results.items():
        measured[key][rows] = value
    return measured
