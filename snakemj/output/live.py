"""A gait simulated live, step by step, with a continuous handover from one gait to the next.

:class:`LiveSnake` drives the project's own MuJoCo model (:mod:`snakemj.engine.mujoco_backend`)
one time step at a time, as :func:`~snakemj.engine.mujoco_backend.simulate` drives it in a
batch: the kp and kd activations are phi_r and phi_r', and each step's ctrl is their slope
over the step (``dyntype="integrator"``). The reference is never restarted. A new gait is
reached through a :class:`Handover`: alpha, beta and omega move from the old gait to the new
one along a smoothstep over :data:`HANDOVER_TIME`, and the phase psi, the integral of omega,
runs on, so phi_r and phi_r' stay continuous.

Once the handover is over, every whole cycle of the new gait is measured as
:func:`snakemj.engine.evaluate.evaluate` measures one (:func:`~snakemj.engine.measure.measure_cycle`,
on a step that divides the period exactly, the power end-corrected to O(dt^4)): its mean
input power, forward speed and the cost of transport (:func:`live_figures`). The gait counts
as steady once two consecutive cycles agree within :data:`STEADY_RTOL`.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import mujoco
import numpy as np

from snakemj.engine import mujoco_backend
from snakemj.engine.analytic_backend import step_plan
from snakemj.engine.measure import measure_cycle
from snakemj.engine.setup import Setup, setup_for
from snakemj.params import (
    GRAVITY,
    Controller,
    Gait,
    ParameterError,
    Robot,
    SearchSpace,
    Simulation,
)
from snakemj.physics.gait import cumulative_matrix

HANDOVER_TIME = 1.0  # s, time alpha, beta and omega take to move to a new gait
STEADY_RTOL = 1.0e-3  # relative change of power and speed between cycles that counts as steady
STEADY_ATOL = 1.0e-4  # m/s, absolute slack of the speed's test (gaits that barely move)
GAIT_STEPS = np.array([math.radians(3.0), math.radians(6.0), 0.5])  # rad, rad, rad/s per key


@dataclasses.dataclass(frozen=True)
class Handover:
    """The reference from time ``start`` on: ``old`` moves to ``new`` over ``duration``.

    With u = (t - start) / duration and s(u) = 3u^2 - 2u^3 (0 before, 1 after), the gait is
    g(t) = old + (new - old) s(u) and the reference phi_j = alpha sin(psi + j beta), with
    psi(t) = phase + integral of omega from ``start`` (closed form: the integral of s is
    u^3 - u^4 / 2 on [0, 1]). ``duration`` 0 is the new gait from ``start`` on.
    """

    start: float  # s
    duration: float  # s, >= 0
    phase: float  # rad, psi at ``start``
    old: np.ndarray  # (3,) alpha rad, beta rad, omega rad/s
    new: np.ndarray  # (3,) likewise

    @property
    def end(self) -> float:
        """s, when the new gait is reached."""
        return self.start + self.duration

    def reference(self, t: np.ndarray, n_links: int) -> tuple[np.ndarray, np.ndarray]:
        """phi_r (K, n-1) rad and phi_r' (K, n-1) rad/s at times t (K,) s >= ``start``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = t - self.start
        d = self.duration
        u = np.clip(tau / d, 0.0, 1.0) if d > 0 else np.ones_like(tau)
        s = u * u * (3.0 - 2.0 * u)
        ds = 6.0 * u * (1.0 - u) / d if d > 0 else np.zeros_like(tau)  # s'(t), 1/s
        gap = self.new - self.old
        alpha, beta, omega = (self.old[i] + gap[i] * s for i in range(3))
        psi = self.phase + self.old[2] * tau + gap[2] * _integral_of_s(u, tau, d)
        j = np.arange(n_links - 1)
        arg = psi[:, None] + j * beta[:, None]
        phi = alpha[:, None] * np.sin(arg)
        rate = omega[:, None] + j * (gap[1] * ds)[:, None]
        phi_dot = alpha[:, None] * rate * np.cos(arg) + (gap[0] * ds)[:, None] * np.sin(arg)
        return phi, phi_dot

    def phase_at(self, t: float) -> float:
        """psi(t), rad (t >= ``start``)."""
        tau, d = np.array([t - self.start]), self.duration
        u = np.clip(tau / d, 0.0, 1.0) if d > 0 else np.ones(1)
        gap = self.new[2] - self.old[2]
        return float(self.phase + self.old[2] * tau[0] + gap * _integral_of_s(u, tau, d)[0])


def _integral_of_s(u: np.ndarray, tau: np.ndarray, d: float) -> np.ndarray:
    """The integral of s over [start, start + tau], s: d (u^3 - u^4 / 2) on [0, 1], then tau - d/2."""
    return np.where(u < 1.0, d * (u**3 - u**4 / 2.0), tau - d / 2.0)


def step_for(gait: np.ndarray, max_timestep: float = Simulation().max_timestep
             ) -> tuple[float, int]:
    """The largest step <= ``max_timestep`` dividing the half period, s, and the steps per cycle."""
    half = math.ceil(math.pi / gait[2] / max_timestep)
    return math.pi / gait[2] / half, 2 * half


@dataclasses.dataclass(frozen=True)
class Figures:
    """One measured cycle of the live gait."""

    time: float  # s, end of the cycle
    power: float  # W, mean input power over the cycle
    speed: float  # m/s, forward speed over the cycle
    cost_of_transport: float  # P / (n m g |v|), dimensionless (NaN when it does not move)


def live_figures(power: np.ndarray, com: np.ndarray, heading: np.ndarray, dt: float, *,
                 robot: Robot, end: float) -> Figures:
    """The figures of one whole cycle of samples, measured as ``evaluate`` measures one.

    Args:
        power: (K+1,) input power at t_k = k dt, k = 0..K (K even, K dt the period), W.
        com: (K+1, 2) centre of mass, m. heading: (K+1,) mean link angle, rad.
        dt: s. robot: for the weight in the cost of transport. end: s, time of the last sample.

    Returns:
        :class:`Figures`; the cost of transport is P / (n m g |v|) (eq. of the mechanical
        cost of transport, with g = 9.81 m/s^2 whatever the ground), NaN at |v| < 1e-9 m/s.
    """
    out = measure_cycle(power[None, :], com[None, :, :], heading[None, :],
                        np.zeros((1, power.size)), np.array([dt]))
    p, v = float(out["power"][0]), float(out["speed"][0])
    weight = robot.total_mass * GRAVITY
    cot = p / (weight * abs(v)) if abs(v) > 1e-9 else float("nan")
    return Figures(time=end, power=p, speed=v, cost_of_transport=cot)


def is_steady(last: Figures, before: Figures | None) -> bool:
    """Whether two consecutive cycles agree within STEADY_RTOL (speed: plus STEADY_ATOL)."""
    if before is None:
        return False
    dp = abs(last.power - before.power) <= STEADY_RTOL * abs(last.power)
    dv = abs(last.speed - before.speed) <= STEADY_RTOL * abs(last.speed) + STEADY_ATOL
    return bool(dp and dv)


def clamp_gait(gait: np.ndarray, space: SearchSpace = SearchSpace()) -> np.ndarray:
    """``gait`` (3,) clipped to the search space's bounds (eq. 24)."""
    return np.clip(np.asarray(gait, dtype=float), space.lower, space.upper)


class LiveSnake:
    """The MuJoCo snake on a gait, stepped live; the gait may change at any time.

    The first gait starts where :func:`~snakemj.engine.evaluate.evaluate` and the pictures
    (:mod:`snakemj.output.render`) start it: the Setup's backend object
    (:meth:`~snakemj.engine.setup.Setup.make_backend`) gives its initial state and step
    bound (:meth:`~snakemj.engine.backends.Backend.start`), so a live view, a picture and a
    number of one gait on one Setup come from the same start. Every gait, the first and
    each one reached later, runs at the step evaluate() starts it at: the largest dividing
    its half period within the backend's bound
    (:func:`~snakemj.engine.analytic_backend.step_plan`).

    Args:
        gait: the first gait; the snake starts on its periodic orbit (on ``coulomb`` on the
            Coulomb law's perfect-tracking orbit, the chain resting on the floor; at rest without
            ``Simulation.warm_start``).
        robot, controller: as for :func:`~snakemj.engine.evaluate.evaluate` (gains left out
            are fitted to the robot, as the Setup fits them).
        ground: ``contact``, ``viscous`` or ``coulomb``.
        max_timestep: s, the largest step (``Simulation.max_timestep``).
        handover_time: s, how long a change of gait takes (rounded to whole steps).
        setup: the whole model as one :class:`~snakemj.engine.setup.Setup` (backend
            ``mujoco``), in place of ``robot``, ``ground``, ``controller`` and ``max_timestep``.

    Raises:
        ParameterError: for an unknown ground, or a Setup off the MuJoCo backend or beside
            those arguments.
    """

    def __init__(self, gait: Gait, robot: Robot = Robot(), *, ground: str = "contact",
                 controller: Controller = Controller(),
                 max_timestep: float = Simulation().max_timestep,
                 handover_time: float = HANDOVER_TIME, setup: Setup | None = None) -> None:
        setup = setup_for(setup, robot, ground=ground, controller=controller,
                          sim=Simulation(max_timestep=max_timestep))
        if not setup.backend_class.simulates_scene:
            raise ParameterError("the live view steps the MuJoCo model: a Setup with backend "
                                 f"'mujoco', got {setup.backend!r}")
        self.setup, self._backend = setup, setup.make_backend()
        robot, controller = setup.robot, setup.controller
        G = gait.as_array()
        base = mujoco_backend.compiled_model(robot, setup.model_ground, controller,
                                             setup.sim.integrator)
        self.model = copy.copy(base)  # the cached model is shared: its time step changes here
        self.data = mujoco.MjData(self.model)
        start = self._backend.start(G[None, :])
        state0 = mujoco_backend.initial_mujoco_state(base, start.state, G[None, :], robot)[0]
        mujoco.mj_setState(self.model, self.data, state0, mujoco_backend.STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)
        self.robot, self.controller, self.ground = robot, controller, setup.model_ground
        self.lay = mujoco_backend.Layout(self.model, robot.n_links)
        self._avg = cumulative_matrix(robot.n_links).mean(axis=0)
        self._root = self.model.body("link0").id
        self._handover_time = handover_time
        self.target = G.copy()
        self.cycles: list[Figures] = []  # the measured cycles of the present gait
        self._begin(Handover(start=0.0, duration=0.0, phase=0.0, old=G, new=G), 0.0,
                    start.max_dt)
        self._previous = self._slopes(-1)  # the slopes of the step before t = 0

    def _begin(self, handover: Handover, t0: float, max_dt: np.ndarray | None = None) -> None:
        """Start a segment at t0 on ``handover``, at the new gait's step.

        The step is the one evaluate() starts the new gait at: the largest dividing its half
        period within ``max_dt`` (1,), s (None: the bound the backend's start gives it).
        """
        G = handover.new[None, :]
        if max_dt is None:
            max_dt = self._backend.start(G).max_dt
        dt, half, _ = step_plan(G, self.setup.sim, max_dt)
        self.dt, self.cycle_steps = float(dt[0]), 2 * int(half[0])
        steps = int(round(handover.duration / self.dt))
        self.handover = dataclasses.replace(handover, duration=steps * self.dt)
        self._t0, self._k, self._handover_steps = t0, 0, steps
        self.model.opt.timestep = self.dt
        self.cycles, self._samples = [], []

    @property
    def time(self) -> float:
        """s, simulated time of the present state."""
        return self._t0 + self._k * self.dt

    @property
    def gait(self) -> np.ndarray:
        """(3,) the gait the reference follows now (between two gaits during a handover)."""
        h, t = self.handover, self.time
        u = min(max((t - h.start) / h.duration, 0.0), 1.0) if h.duration > 0 else 1.0
        return h.old + (h.new - h.old) * (u * u * (3.0 - 2.0 * u))

    @property
    def in_handover(self) -> bool:
        """Whether the reference is still moving to the new gait."""
        return self._k < self._handover_steps

    @property
    def steady(self) -> bool:
        """Whether the last two cycles of the present gait agree (:func:`is_steady`)."""
        return len(self.cycles) >= 2 and is_steady(self.cycles[-1], self.cycles[-2])

    @property
    def figures(self) -> Figures | None:
        """The last measured cycle of the present gait, or None before the first."""
        return self.cycles[-1] if self.cycles else None

    @property
    def com(self) -> np.ndarray:
        """(3,) m, the snake's centre of mass."""
        return self.data.subtree_com[self._root].copy()

    def set_gait(self, gait: np.ndarray) -> None:
        """Aim at ``gait`` (3,) (clipped to the search space); the handover starts at once, or
        when a running one ends."""
        self.target = clamp_gait(gait)

    def _slopes(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The slopes of phi_r and phi_r' over step k of the segment, rad/s and rad/s^2."""
        t = self._t0 + np.array([k, k + 1]) * self.dt
        phi, phi_dot = self.handover.reference(t, self.robot.n_links)
        return (phi[1] - phi[0]) / self.dt, (phi_dot[1] - phi_dot[0]) / self.dt

    def step(self) -> None:
        """Advance one time step and measure it; start a pending handover where one is due."""
        slope, slope_dot = self._slopes(self._k)
        self.data.ctrl[:] = self.lay.controls(slope, slope_dot)
        mujoco.mj_step(self.model, self.data)
        self._sample(slope, slope_dot)  # after an RK4 step the sensors describe its start
        self._previous = (slope, slope_dot)
        self._k += 1
        if not self.in_handover and not np.array_equal(self.target, self.handover.new):
            t = self.time
            self._begin(Handover(start=t, duration=self._handover_time,
                                 phase=self.handover.phase_at(t), old=self.handover.new,
                                 new=self.target.copy()), t)

    def advance(self, seconds: float) -> None:
        """Step for ``seconds`` of simulated time (whole steps)."""
        end = self.time + seconds
        while self.time < end - 1e-12:
            self.step()

    def _sample(self, slope: np.ndarray, slope_dot: np.ndarray) -> None:
        """Add the sample at the step's start to the cycle being measured."""
        if self.in_handover:
            return
        sd, lay, c = self.data.sensordata, self.lay, self.controller
        phi_dot = sd[lay.phi_dot]
        kink = c.kp * (slope - self._previous[0]) + c.kd * (slope_dot - self._previous[1])
        power = float(((sd[lay.kp_torque] + sd[lay.kd_torque]) * phi_dot).sum()
                      + self.dt / 12.0 * (kink * phi_dot).sum())
        heading = float(sd[lay.yaw] + self._avg @ sd[lay.phi])
        self._samples.append((power, sd[lay.com].copy(), heading))
        if len(self._samples) == self.cycle_steps + 1:
            power_k, com, heading_k = (np.array(x) for x in zip(*self._samples))
            self.cycles.append(live_figures(power_k, com, heading_k, self.dt, robot=self.robot,
                                            end=self.time))
            self._samples = self._samples[-1:]
