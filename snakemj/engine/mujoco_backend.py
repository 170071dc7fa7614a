"""MuJoCo backend: batched rollouts of the MJCF snake, measured from sensor data.

All gaits of a batch run through :func:`mujoco.rollout` on a thread pool with
the GIL released; time is cut into chunks of ``chunk_steps`` steps so memory
stays bounded, and each chunk's sensor data is reduced into a
:class:`~snakemj.engine.measure.CycleMeter` at once. Every gait gets its own copy of
the model with a time step that divides its period exactly.

Results do not depend on batch composition: chunk boundaries are global step
indices, each trajectory is integrated independently, and a gait stops being
measured once it is done.

On the ``coulomb`` ground (Coulomb friction) the chain starts on the floor, carrying its weight,
and, with ``Simulation.warm_start``, the measurement is on MuJoCo's own periodic orbit,
found unit by unit (half cycles, or whole cycles for gaits with even harmonics,
:mod:`snakemj.engine.mujoco_coulomb_orbit`); the dissipation is the
contact sensors' friction times the links' slip, and a gait whose link leaves the floor
is reported unstable.
"""

from __future__ import annotations

import concurrent.futures
import copy
import dataclasses
import functools
import threading

import mujoco
import numpy as np
from mujoco import rollout

from snakemj.engine import mujoco_coulomb_orbit, timings
from snakemj.engine.analytic_backend import step_plan
from snakemj.engine.executors import INLINE
from snakemj.engine.layout import Layout
from snakemj.engine.measure import CycleMeter, body_velocity, measure_unit
from snakemj.model import coulomb as coulomb_ground
from snakemj.model.mjcf import compile_model, ground_spec, scene
from snakemj.params import Controller, Robot, Simulation
from snakemj.physics.analytic import chain_matrices, split_state
from snakemj.physics.gait import cumulative_matrix, joint_reference, reference_slopes

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@functools.lru_cache(maxsize=32)
def compiled_model(
    robot: Robot, ground: str, controller: Controller, integrator: str
) -> mujoco.MjModel:
    """The calibrated, compiled model (cached per robot, ground, controller and integrator).

    On a coulomb ground (``coulomb``, :attr:`snakemj.model.mjcf.GroundSpec.coulomb`) the compiled
    model's normal regulariser is raised past MuJoCo's impedance floor
    (:func:`snakemj.model.coulomb.regularise`).
    """
    model = compile_model(scene(robot, ground=ground, controller=controller,
                                integrator=integrator))
    if ground_spec(ground).coulomb:
        coulomb_ground.regularise(model, robot, coulomb_ground.CoulombContact())
    return model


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
    a copy, which on the reduction's (B, K, nsensor) chunks costs more than the
    arithmetic (the 36 friction columns alone take about half of a 256 x 256 chunk's time).
    """
    if idx.size >= 2:
        step = int(idx[1] - idx[0])
        if step > 0 and np.all(np.diff(idx) == step):
            return slice(int(idx[0]), int(idx[-1]) + 1, step)
    return idx


def initial_mujoco_state(
    model: mujoco.MjModel, y0: np.ndarray, gaits: np.ndarray, robot: Robot
) -> np.ndarray:
    """Map analytic full states (B, 2n+4) at t = 0 to MuJoCo FULLPHYSICS states (B, nstate).

    qpos = (link-0 centre x, y, theta_0, phi), qvel likewise; the kp and kd actuators'
    activations hold phi_r(0) and phi_r'(0). On the ``coulomb`` ground the chain starts at
    rest on the floor carrying its weight (the root at its rest height, the links' own
    slides at 0): no drop, no bounce.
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
    at = [model.joint(j) for j in ("root_x", "root_y", "root_yaw",
                                   *(f"joint{k}" for k in range(n - 1)))]
    qpos, qvel = np.tile(model.qpos0, (len(gaits), 1)), np.zeros((len(gaits), model.nv))
    qpos[:, [j.qposadr[0] for j in at]] = np.column_stack([x0, y0_, theta[:, 0], -(theta @ ch.D.T)])
    qvel[:, [j.dofadr[0] for j in at]] = np.column_stack(
        [xd0, yd0, theta_dot[:, 0], -(theta_dot @ ch.D.T)])
    if lay.contact_found.size:  # coulomb: the root at rest height, the links' own slides at 0
        qpos[:, model.joint("root_z").qposadr[0]] = coulomb_ground.rest_height(model)
    for b in range(len(gaits)):
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:] = qpos[b], qvel[b]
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
    orbit_jacobian: np.ndarray | None = None,
    metered_search: bool = True,
) -> dict[str, np.ndarray]:
    """Simulate B gaits in MuJoCo and measure them.

    Args:
        gaits: (B, 3) gait array. y0: (B, 2n+4) analytic initial states at t = 0.
        robot, ground, controller, sim: model and measurement settings.
        nthread: rollout threads; with 1 the whole call runs in the calling thread, the
            rollouts and the reduction one after the other (:mod:`snakemj.engine.executors`).
        chunk_steps: steps per rollout call.
        max_dt: (B,) largest step per gait, s (default ``sim.max_timestep``).
        orbit_jacobian: (B, 3, 3) the ``coulomb`` ground's first inverse Jacobian of its
            orbit search (:func:`snakemj.engine.mujoco_coulomb_orbit.orbit_search`), or None for -I.
        metered_search: on the ``coulomb`` ground with the half window, the search's last
            unit (half or whole cycle) is the measurement; False measures by a plain run
            (settle, then the window) from the search's result instead.

    Returns:
        The :meth:`CycleMeter.results` dict, plus ``unstable`` (B,) bool.
    """
    base = compiled_model(robot, ground, controller, sim.integrator)
    unit = measure_unit(gaits, robot.n_links)
    dt, half, settle = step_plan(gaits, sim, max_dt, unit=unit)
    lay = Layout(base, robot.n_links)
    models = _models_with_steps(base, dt)
    datas = [mujoco.MjData(base) for _ in range(max(nthread, 1))]
    pool = _pool(0 if nthread <= 1 else nthread)
    with timings.stage("initial state"):
        state = initial_mujoco_state(base, y0, gaits, robot)
    timings.record_plan(gaits, y0, dt, half, settle)
    out, rest = None, np.arange(len(gaits))
    if lay.contact_found.size and sim.warm_start:  # coulomb: on MuJoCo's own orbit
        def measure(rows: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, dict]:
            meter = CycleMeter(np.zeros(rows.size, np.int64), half[rows], dt[rows],
                               min_cycles=unit, max_cycles=unit, rtol=sim.steady_rtol,
                               window="half", lever=robot.half_length, unit_cycles=unit)
            reducer = ChunkReducer(gaits[rows], dt[rows], lay, meter, controller,
                                   steps=chunk_steps)
            end = mujoco_coulomb_orbit.measured_half_cycle([models[b] for b in rows], datas, pool,
                                                reducer, start, chunk_steps)
            return end, {**meter.results(), "unstable": reducer.unstable}

        # With the half window, the search's last unit is the measurement.
        metered = metered_search and sim.window == "half" and sim.min_cycles <= unit
        found = mujoco_coulomb_orbit.orbit_search(models, datas, pool, lay, gaits, dt, half, state,
                                       rtol=sim.steady_rtol, lever=robot.half_length,
                                       inverse_jacobian=orbit_jacobian,
                                       measure=measure if metered else None, unit=unit)
        state, out = found.state, found.measured
        if out is not None:
            rest = np.flatnonzero(~found.done)
    part = {} if out is not None and not rest.size else _measure(
        [models[b] for b in rest], datas, pool, lay, gaits[rest], dt[rest], half[rest],
        settle[rest], state[rest], controller, sim, robot.half_length, nthread, chunk_steps,
        unit)
    for key, value in part.items() if out is not None else ():
        out[key][rest] = value
    return part if out is None else out


def _measure(models, datas, pool, lay, gaits, dt, half, settle, state, controller, sim, lever,
             nthread, chunk_steps, unit=0.5) -> dict[str, np.ndarray]:
    """Settle and measure gaits from ``state`` (a plain run): :func:`simulate`'s results."""
    meter = CycleMeter(settle, half, dt, min_cycles=sim.min_cycles, max_cycles=sim.max_cycles,
                       rtol=sim.steady_rtol, window=sim.window, lever=lever, unit_cycles=unit)
    reducer = ChunkReducer(gaits, dt, lay, meter, controller, steps=chunk_steps)
    runner = ChunkRunner(models=models, datas=datas, state=state, pool=pool,
                         ahead=INLINE if nthread <= 1 else _rollout_thread())
    runner.run(reducer)
    out = meter.results()
    out["unstable"] = reducer.unstable
    return out


@dataclasses.dataclass(frozen=True)
class Chunk:
    """The inputs of one rollout call: steps k0 .. k0+K-1 of the gaits ``rows``.

    The references cover one step more on each side than the call, so that the
    slope of the step before (k0-1) is there for the power's end correction.
    """

    k0: int  # first step of the call
    rows: np.ndarray  # (b,) indices of the gaits in the batch
    phi_r: np.ndarray  # (b, K+2, n-1) rad, reference at steps k0-1 .. k0+K
    slope: np.ndarray  # (b, K+1, n-1) rad/s, slope of phi_r over steps k0-1 .. k0+K-1
    slope_dot: np.ndarray  # (b, K+1, n-1) rad/s^2, slope of phi_r' likewise
    ctrl: np.ndarray  # (b, K, nu) the rollout's controls

    @property
    def steps(self) -> int:
        """K, the steps of the call."""
        return self.ctrl.shape[1]

    def subset(self, keep: np.ndarray) -> "Chunk":
        """The inputs of the gaits where ``keep`` (b,) is True: row by row the same arrays."""
        return Chunk(self.k0, self.rows[keep], self.phi_r[keep], self.slope[keep],
                     self.slope_dot[keep], self.ctrl[keep])


class Rolled:
    """One chunk rolled out: its inputs, states (b, K, nstate) and sensor data (b, K, nsensor).

    The joint angles and headings are computed on first use and kept, so that the
    half window's early test and the later reduction read the same arrays.
    """

    def __init__(self, chunk: Chunk, st: np.ndarray, sd: np.ndarray, reducer: "ChunkReducer"):
        self.chunk, self.st, self.sd = chunk, st, sd
        self._reducer = reducer
        self.tested = False  # True once its half-boundary samples are in the meter

    @functools.cached_property
    def phi(self) -> np.ndarray:
        """(b, K) rad joint angles, gathered (not a view)."""
        return self.sd[:, :, self._reducer.lay.phi]

    @functools.cached_property
    def heading(self) -> np.ndarray:
        """(b, K) rad, the mean link angle = yaw + avg . phi at every sample."""
        # From the gathered phi: an einsum over a strided view sums in another order.
        return self.sd[:, :, self._reducer.lay.yaw] + np.einsum("bkj,j->bk", self.phi,
                                                                self._reducer.avg)


class ChunkReducer:
    """Prepares each chunk's controls and reduces its sensor data into a CycleMeter.

    Args:
        gaits: (B, 3) gait array. dt: (B,) time step per gait, s.
        lay: the model's :class:`Layout`. meter: the batch's meter.
        controller: the PD gains (the power's end correction uses them).
        steps: K, steps per rollout call.
    """

    def __init__(self, gaits: np.ndarray, dt: np.ndarray, lay: Layout, meter: CycleMeter,
                 controller: Controller, *, steps: int) -> None:
        self.gaits, self.dt, self.lay, self.meter = gaits, dt, lay, meter
        self.controller, self.K = controller, steps
        n = lay.phi.size + 1
        self.avg = cumulative_matrix(n).mean(axis=0)  # mean link angle = yaw + avg . phi
        self.unstable = np.zeros(len(gaits), dtype=bool)
        # Views where the arithmetic's order does not depend on the layout (checked bit for
        # bit against gathered copies); phi stays gathered (see Rolled.heading).
        self.cols = {name: _view(getattr(lay, name)) for name in (
            "kp_torque", "kd_torque", "phi_dot", "friction_frc", "friction_vel",
            "contact_found", "friction_t1", "friction_t2", "friction_torque", "link_vx",
            "link_vy", "link_rate")}

    def inputs(self, k0: int, rows: np.ndarray, steps: int | None = None) -> Chunk:
        """The chunk of steps k0 .. k0+K-1 for the gaits ``rows`` (b,); K = ``steps`` or :attr:`K`.

        The ctrl of step k is the slope of the reference over [t_k, t_k+1].
        """
        K = self.K if steps is None else int(steps)
        with timings.stage("reference"):
            phi_r, slope, slope_dot = reference_slopes(self.gaits[rows], self.dt[rows],
                                                       first=k0 - 1, steps=K + 1,
                                                       n_links=self.lay.phi.size + 1)
            return Chunk(k0, rows, phi_r, slope, slope_dot,
                         self.lay.controls(slope[:, 1:], slope_dot[:, 1:]))

    def ends_half(self, chunk: Chunk) -> bool:
        """Whether the chunk ends a half cycle of some gait (only then can a gait be done)."""
        k0, rows = chunk.k0, chunk.rows
        return bool((self.meter.halves_through(k0 + self.K - 1, rows)
                     != self.meter.halves_through(k0 - 1, rows)).any())

    def test_boundaries(self, rolled: Rolled) -> None:
        """Give the meter the chunk's half-boundary samples: the steady test's only inputs."""
        chunk, sd, lay = rolled.chunk, rolled.sd, self.lay
        where = self.meter.boundaries(chunk.k0, chunk.steps, chunk.rows)
        at = sd[where]
        # The body velocity is needed nowhere else, so only at the boundaries.
        self.meter.add_boundaries(
            chunk.k0, chunk.steps, chunk.rows, where, at[:, lay.com], rolled.heading[where],
            body_velocity(at[:, lay.com_vel], at[:, lay.yaw], at[:, lay.yaw_rate]))
        rolled.tested = True

    def reduce_chunk(self, chunk: Chunk, st: np.ndarray, sd: np.ndarray) -> None:
        """:meth:`reduce` of ``chunk`` rolled out into states ``st`` and sensor data ``sd``."""
        self.reduce(Rolled(chunk, st, sd, self))

    def reduce(self, rolled: Rolled) -> None:
        """Add the chunk's sums (and its boundary samples, unless tested) to the meter."""
        chunk, st, sd, cols = rolled.chunk, rolled.st, rolled.sd, self.cols
        k0, rows, dt = chunk.k0, chunk.rows, self.dt[chunk.rows]
        # Sensor rows are evaluated at the start of each step: row k is time (k0 + k) dt.
        time_ok = np.isclose(st[:, -1, 0], (k0 + chunk.steps) * dt, rtol=1e-9, atol=1e-9)
        bad = ~time_ok | ~np.isfinite(st).all(axis=(1, 2))
        dissipated = None
        if self.lay.contact_found.size:
            # A link that left the floor breaks the model's premise: the gait is unstable.
            bad |= (sd[:, :, cols["contact_found"]] < 0.5).any(axis=(1, 2))
            dissipated = self.coulomb_dissipation(sd)
        self.unstable[rows[bad]] = True
        power = self.power(chunk, sd)
        if self.lay.friction_frc.size:
            dissipated = -np.einsum("bki,bki->bk", sd[:, :, cols["friction_frc"]],
                                    sd[:, :, cols["friction_vel"]])
        error = np.abs(rolled.phi - chunk.phi_r[:, 1:-1]).max(-1)
        power[bad] = np.nan
        self.meter.add_sums(k0, power, sd[:, :, self.lay.com], rolled.heading, error, dissipated,
                            rows)
        if not rolled.tested:
            self.test_boundaries(rolled)
        self.meter.failed[rows[bad]] = True

    def coulomb_dissipation(self, sd: np.ndarray) -> np.ndarray:
        """(b, K) W, power dissipated by Coulomb friction: -sum over links of f . u.

        The first tangent is s x (s = +-1, x the link axis) and the second n x t1 = s y,
        so the slip along them is s v_x and s v_y; the torsion works on the link's rate.
        """
        cols, s = self.cols, self.lay.tangent_sign
        slip = (sd[:, :, cols["friction_t1"]] * sd[:, :, cols["link_vx"]]
                + sd[:, :, cols["friction_t2"]] * sd[:, :, cols["link_vy"]])
        spin = sd[:, :, cols["friction_torque"]] * sd[:, :, cols["link_rate"]]
        return -(slip @ s + spin.sum(-1))

    def power(self, chunk: Chunk, sd: np.ndarray) -> np.ndarray:
        """(b, K) W, input power sum_j u_j phi_j' at each sample, end-corrected.

        The PD torque is continuous but its slope jumps at every step by
        kink = kp (slope_k - slope_k-1) + kd (slope'_k - slope'_k-1). The
        Euler-Maclaurin end correction dt^2/12 * sum(kink . phi') makes the
        step-sampled mean power exact to O(dt^4) instead of O(dt^2).
        """
        cols, c = self.cols, self.controller
        torque = sd[:, :, cols["kp_torque"]] + sd[:, :, cols["kd_torque"]]
        phi_dot = sd[:, :, cols["phi_dot"]]
        kink = c.kp * np.diff(chunk.slope, axis=1) + c.kd * np.diff(chunk.slope_dot, axis=1)
        return ((torque * phi_dot).sum(-1)
                + self.dt[chunk.rows, None] / 12.0 * (kink * phi_dot).sum(-1))


@dataclasses.dataclass
class ChunkRunner:
    """Rolls chunks out on the pool while the calling thread reduces the one before.

    Attributes:
        models: one model per gait of the batch, with its time step.
        datas: one MjData per rollout thread.
        state: (B, nstate) each gait's state at the start of its next chunk (updated).
        pool: the rollout pool. ahead: where the rollout call waits (a thread, or inline).
    """

    models: list[mujoco.MjModel]
    datas: list[mujoco.MjData]
    state: np.ndarray
    pool: rollout.Rollout
    ahead: concurrent.futures.Executor

    def run(self, reducer: ChunkReducer) -> None:
        """Roll out and reduce chunks until every gait of the reducer's meter is done.

        While the threads roll chunk k out, this thread reduces chunk k-1 and prepares
        chunk k+1 for the same gaits. Which of them go on is known before chunk k is
        reduced unless chunk k ends a half of some gait (only then can the steady test
        pass or the cycles run out), which step counts alone tell; then the test runs
        first on the boundary samples (``half`` window; the ``cycle`` window's test
        needs the half's sums, so that chunk is reduced in full first), and the
        prepared chunk drops the gaits that are done. A gait that fails mid-way may so
        run one chunk more: its numbers are NaN either way. Every gait sees the same
        steps, states and controls as without the pipeline, so results do not change.
        """
        meter = reducer.meter
        early = meter.window == "half"
        chunk = reducer.inputs(0, np.flatnonzero(~meter.done))
        pending: Rolled | None = None
        while chunk.rows.size:
            rows = chunk.rows
            job = self.ahead.submit(timings.carried(timings.rollout), self.pool,
                                    [self.models[b] for b in rows], self.datas,
                                    self.state[rows], chunk.ctrl)
            if pending is not None:
                reducer.reduce(pending)
                pending = None
            ends_half = reducer.ends_half(chunk)
            following = reducer.inputs(chunk.k0 + reducer.K, rows)
            st, sd = job.result()
            self.state[rows] = st[:, -1]
            rolled = Rolled(chunk, st, sd, reducer)
            if ends_half:
                if early:
                    reducer.test_boundaries(rolled)
                else:
                    reducer.reduce(rolled)
                following = following.subset(~meter.done[rows])
            if not ends_half or early:
                pending = rolled
            chunk = following
        if pending is not None:
            reducer.reduce(pending)
