"""MuJoCo backend: batched rollouts of the MJCF snake, measured from sensor data.

All gaits of a batch run through :func:`mujoco.rollout` on a thread pool with
the GIL released; time is cut into chunks of ``chunk_steps`` steps so memory
stays bounded, and each chunk's sensor data is reduced into a
:class:`~snakemj.measure.CycleMeter` at once. Every gait gets its own copy of
the model with a time step that divides its period exactly.

Results do not depend on batch composition: chunk boundaries are global step
indices, each trajectory is integrated independently, and a gait stops being
measured once it is done.
"""

from __future__ import annotations

import concurrent.futures
import copy
import functools
import threading

import mujoco
import numpy as np
from mujoco import rollout

from snakemj.analytic import chain_matrices, split_state
from snakemj.gait import joint_reference
from snakemj.integrate import step_plan
from snakemj.measure import CycleMeter, body_velocity
from snakemj.mjcf_model import compile_model, scene
from snakemj.overlap import INLINE
from snakemj.params import Controller, Robot, Simulation

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@functools.lru_cache(maxsize=32)
def compiled_model(
    robot: Robot, ground: str, controller: Controller, integrator: str
) -> mujoco.MjModel:
    """The calibrated, compiled model (cached per robot, ground, controller and integrator)."""
    return compile_model(scene(robot, ground=ground, controller=controller, integrator=integrator))


@functools.lru_cache(maxsize=8)
def _pool(nthread: int) -> rollout.Rollout:
    """The rollout pool of ``nthread`` threads (0: rollouts run in the calling thread)."""
    return rollout.Rollout(nthread=nthread)


_per_thread = threading.local()


def _models_with_steps(base: mujoco.MjModel, dt: np.ndarray) -> list[mujoco.MjModel]:
    """One copy of ``base`` per gait, with that gait's time step.

    The copies (about 0.8 ms each) are kept per thread and per base model and only
    their time step is set again, so a stream of batches copies each model once; per
    thread, so that concurrent callers never share one.
    """
    cache = getattr(_per_thread, "models", None)
    if cache is None:
        cache = _per_thread.models = {}
    _, pool = cache.setdefault(id(base), (base, []))  # keeps base alive: its id stays unique
    while len(pool) < len(dt):
        pool.append(copy.copy(base))
    for model, step in zip(pool, dt):
        model.opt.timestep = step
    return pool[:len(dt)]


@functools.lru_cache(maxsize=1)
def _rollout_thread() -> concurrent.futures.ThreadPoolExecutor:
    """The thread that waits on the rollout pool, so the caller's thread can reduce meanwhile."""
    return concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="snakemj-rollout")


def _view(idx: np.ndarray) -> slice | np.ndarray:
    """``idx`` as a slice where it is an arithmetic progression, else ``idx`` itself.

    Indexing sensor data with a slice makes a view; with an index array numpy gathers
    a copy, which on the reduction's (B, K, nsensor) chunks cost more than the
    arithmetic (the 36 friction columns alone: 30 of 62 ms per 256 x 256 chunk).
    """
    if idx.size >= 2:
        step = int(idx[1] - idx[0])
        if step > 0 and np.all(np.diff(idx) == step):
            return slice(int(idx[0]), int(idx[-1]) + 1, step)
    return idx


class Layout:
    """Indices of the actuators, sensors and state entries the backend reads."""

    def __init__(self, model: mujoco.MjModel, n: int) -> None:
        def sensor(name: str) -> int:
            return int(model.sensor_adr[model.sensor(name).id])

        self.kp_torque = np.array([sensor(f"kp_torque{j}") for j in range(n - 1)])
        self.kd_torque = np.array([sensor(f"kd_torque{j}") for j in range(n - 1)])
        self.phi = np.array([sensor(f"phi{j}") for j in range(n - 1)])
        self.phi_dot = np.array([sensor(f"phi_dot{j}") for j in range(n - 1)])
        self.com = sensor("com") + np.arange(2)
        self.com_vel = sensor("com_vel") + np.arange(2)
        self.yaw = sensor("yaw")
        self.yaw_rate = sensor("yaw_rate")
        names = [model.actuator(i).name for i in range(model.nu)]
        self.kp_ctrl = np.array([i for i, a in enumerate(names) if a.startswith("kp")])
        self.kd_ctrl = np.array([i for i, a in enumerate(names) if a.startswith("kd")])
        fr = [model.sensor(i).name for i in range(model.nsensor)]
        self.friction_frc = np.array(
            [sensor(s) for s in fr if s.startswith("friction") and s.endswith("_frc")], dtype=int
        )
        self.friction_vel = np.array(
            [sensor(s) for s in fr if s.startswith("friction") and s.endswith("_vel")], dtype=int
        )
        self.kp_act = model.actuator_actadr[self.kp_ctrl]
        self.kd_act = model.actuator_actadr[self.kd_ctrl]


def initial_mujoco_state(
    model: mujoco.MjModel, y0: np.ndarray, gaits: np.ndarray, robot: Robot
) -> np.ndarray:
    """Map analytic full states (B, 2n+4) at t = 0 to MuJoCo FULLPHYSICS states (B, nstate).

    qpos = (link-0 centre x, y, theta_0, phi), qvel likewise; the activations of
    the kp and kd actuators hold the references phi_r(0) and phi_r'(0).
    """
    n = robot.n_links
    ch = chain_matrices(robot)
    theta, w, theta_dot, w_dot = split_state(y0, n)
    # Link 0's centre and velocity (eq. 11), row by row (einsum, batch-independent bits).
    n0 = ch.N[0]
    s, c = np.sin(theta), np.cos(theta)
    x0 = w[:, 0] - np.einsum("bj,j->b", c, n0)
    y0_ = w[:, 1] - np.einsum("bj,j->b", s, n0)
    xd0 = w_dot[:, 0] + np.einsum("bj,j->b", s * theta_dot, n0)
    yd0 = w_dot[:, 1] - np.einsum("bj,j->b", c * theta_dot, n0)
    phi_r, phi_r_dot, _ = joint_reference(gaits, 0.0, n)
    data = mujoco.MjData(model)
    states = np.empty((len(gaits), mujoco.mj_stateSize(model, STATE_SPEC)))
    lay = Layout(model, n)
    for b in range(len(gaits)):
        mujoco.mj_resetData(model, data)
        data.qpos[:] = np.concatenate([[x0[b], y0_[b], theta[b, 0]], -(theta[b] @ ch.D.T)])
        data.qvel[:] = np.concatenate(
            [[xd0[b], yd0[b], theta_dot[b, 0]], -(theta_dot[b] @ ch.D.T)]
        )
        data.act[lay.kp_act] = phi_r[b]
        data.act[lay.kd_act] = phi_r_dot[b]
        mujoco.mj_getState(model, data, states[b], STATE_SPEC)
    return states


def simulate(
    gaits: np.ndarray,
    y0: np.ndarray,
    robot: Robot,
    *,
    ground: str,
    controller: Controller,
    sim: Simulation,
    nthread: int = 1,
    chunk_steps: int = 256,
    max_dt: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Simulate B gaits in MuJoCo and measure them.

    Args:
        gaits: (B, 3) gait array. y0: (B, 2n+4) analytic initial states at t = 0.
        robot, ground, controller, sim: model and measurement settings.
        nthread: rollout threads; with 1 the whole call runs in the calling thread, the
            rollouts and the reduction one after the other (:mod:`snakemj.overlap`).
        chunk_steps: steps per rollout call.
        max_dt: (B,) largest step per gait, s (default ``sim.timestep``).

    Returns:
        The :meth:`CycleMeter.results` dict, plus ``unstable`` (B,) bool.
    """
    n = robot.n_links
    base = compiled_model(robot, ground, controller, sim.integrator)
    lay = Layout(base, n)
    dt, half, settle = step_plan(gaits, sim, max_dt)
    meter = CycleMeter(settle, half, dt, min_cycles=sim.min_cycles, max_cycles=sim.max_cycles,
                       rtol=sim.steady_rtol, window=sim.window, lever=robot.half_length)
    models = _models_with_steps(base, dt)
    state = initial_mujoco_state(base, y0, gaits, robot)
    unstable = np.zeros(len(gaits), dtype=bool)
    avg = np.tril(np.ones((n, n - 1)), k=-1).mean(axis=0)  # mean link angle = yaw + avg . phi
    serial = nthread <= 1
    pool = _pool(0 if serial else nthread)
    datas = [mujoco.MjData(base) for _ in range(max(nthread, 1))]
    K = chunk_steps

    def inputs(k0: int, rows: np.ndarray) -> dict:
        # Reference at steps k0-1 .. k0+K: ctrl of step k is the slope over [t_k, t_k+1].
        t = (k0 - 1 + np.arange(K + 2))[None, :] * dt[rows, None]
        phi_r, phi_r_dot, _ = joint_reference(gaits[rows], t, n)
        slope = np.diff(phi_r, axis=1) / dt[rows, None, None]  # (b, K+1, n-1)
        slope_dot = np.diff(phi_r_dot, axis=1) / dt[rows, None, None]
        ctrl = np.zeros((rows.size, K, base.nu))
        ctrl[:, :, lay.kp_ctrl] = slope[:, 1:]
        ctrl[:, :, lay.kd_ctrl] = slope_dot[:, 1:]
        return {"k0": k0, "rows": rows, "phi_r": phi_r, "slope": slope, "slope_dot": slope_dot,
                "ctrl": ctrl}

    # Views where the arithmetic's order does not depend on the layout (checked bit for bit
    # against gathered copies); phi stays gathered: the heading's einsum sums in another
    # order over a strided view.
    kp_torque, kd_torque, phi_dot_cols, frc_cols, vel_cols = (
        _view(idx) for idx in (lay.kp_torque, lay.kd_torque, lay.phi_dot, lay.friction_frc,
                               lay.friction_vel))

    def reduce(chunk: dict, st: np.ndarray, sd: np.ndarray) -> None:
        k0, rows, slope, slope_dot = chunk["k0"], chunk["rows"], chunk["slope"], chunk["slope_dot"]
        # Sensor rows are evaluated at the start of each step: row k is time (k0 + k) dt.
        time_ok = np.isclose(st[:, -1, 0], (k0 + K) * dt[rows], rtol=1e-9, atol=1e-9)
        bad = ~time_ok | ~np.isfinite(st).all(axis=(1, 2))
        unstable[rows[bad]] = True
        torque = sd[:, :, kp_torque] + sd[:, :, kd_torque]
        phi_dot = sd[:, :, phi_dot_cols]
        phi = chunk["phi"] if "phi" in chunk else sd[:, :, lay.phi]
        # The PD torque is continuous but its slope jumps at every step by
        # kink = kp (slope_k - slope_k-1) + kd (slope'_k - slope'_k-1). The
        # Euler-Maclaurin end correction dt^2/12 * sum(kink . phi') makes the
        # step-sampled mean power exact to O(dt^4) instead of O(dt^2).
        kink = controller.kp * np.diff(slope, axis=1) + controller.kd * np.diff(slope_dot, axis=1)
        power = (torque * phi_dot).sum(-1) + dt[rows, None] / 12.0 * (kink * phi_dot).sum(-1)
        dissipated = None
        if lay.friction_frc.size:
            dissipated = -np.einsum("bki,bki->bk", sd[:, :, frc_cols], sd[:, :, vel_cols])
        heading = chunk["heading"] if "heading" in chunk else headings(sd, phi)
        error = np.abs(phi - chunk["phi_r"][:, 1:-1]).max(-1)
        power[bad] = np.nan
        meter.add_sums(k0, power, sd[:, :, lay.com], heading, error, dissipated, rows)
        if "heading" not in chunk:  # else decide() has added them
            meter.add_boundaries(k0, K, rows, *at_boundaries(chunk, sd, heading))
        meter.failed[rows[bad]] = True

    def headings(sd: np.ndarray, phi: np.ndarray) -> np.ndarray:
        # The mean link angle at every sample, from the gathered phi (an einsum over a
        # strided view sums in another order).
        return sd[:, :, lay.yaw] + np.einsum("bkj,j->bk", phi, avg)

    def at_boundaries(chunk: dict, sd: np.ndarray, heading: np.ndarray) -> tuple:
        # The samples on half boundaries and their com, heading and body velocity, the
        # steady test's only inputs (the body velocity is needed nowhere else).
        where = meter.boundaries(chunk["k0"], K, chunk["rows"])
        at = sd[where]
        return (where, at[:, lay.com], heading[where],
                body_velocity(at[:, lay.com_vel], at[:, lay.yaw], at[:, lay.yaw_rate]))

    def decide(chunk: dict, sd: np.ndarray) -> None:
        # The half window's test reads the boundary samples alone, so it can run before the
        # chunk is reduced; the headings are kept for reduce, so both use the same array.
        chunk["phi"] = sd[:, :, lay.phi]
        chunk["heading"] = headings(sd, chunk["phi"])
        meter.add_boundaries(chunk["k0"], K, chunk["rows"],
                             *at_boundaries(chunk, sd, chunk["heading"]))

    def subset(chunk: dict, keep: np.ndarray) -> dict:
        # The inputs of fewer gaits: row by row the same arrays, so the same numbers.
        return {key: value if key == "k0" else value[keep] for key, value in chunk.items()}

    # Pipelined: while the threads roll chunk k out, this thread reduces chunk k-1 and
    # prepares chunk k+1 for the same gaits. Which of them go on is known before chunk k
    # is reduced unless chunk k ends a half of some gait (only then can the steady test
    # pass or the cycles run out), which step counts alone tell; then the test runs
    # first on the boundary samples (``half`` window; the ``cycle`` window's test needs
    # the half's sums, so that chunk is reduced in full first), and the prepared chunk
    # drops the gaits that are done. A gait that fails mid-way may so run one chunk more:
    # its numbers are NaN either way. Every gait sees the same steps, states and controls
    # as without the pipeline, so results do not change. With one thread the same loop
    # runs inline.
    early = meter.window == "half"
    ahead = INLINE if serial else _rollout_thread()
    chunk = inputs(0, np.flatnonzero(~meter.done))
    pending = None
    while chunk["rows"].size:
        rows, k0 = chunk["rows"], chunk["k0"]
        job = ahead.submit(pool.rollout, [models[b] for b in rows], datas, state[rows],
                           chunk["ctrl"])
        if pending is not None:
            reduce(*pending)
            pending = None
        ends_half = bool((meter.halves_through(k0 + K - 1, rows)
                          != meter.halves_through(k0 - 1, rows)).any())
        following = inputs(k0 + K, rows)
        st, sd = job.result()
        state[rows] = st[:, -1]
        if ends_half:
            if early:
                decide(chunk, sd)
            else:
                reduce(chunk, st, sd)
            following = subset(following, ~meter.done[rows])
        if not ends_half or early:
            pending = (chunk, st, sd)
        chunk = following
    if pending is not None:
        reduce(*pending)
    out = meter.results()
    out["unstable"] = unstable
    return out
