"""One class per backend and ground: how a batch of gaits is started, run and refined.

Each class wraps the functions of one model (:mod:`snakemj.engine.mujoco_backend`,
:mod:`snakemj.engine.analytic_backend`, :mod:`snakemj.engine.coulomb_backend`) behind the
:class:`Backend` protocol, and :func:`register` files it under the (backend, ground) names
it answers to. :func:`snakemj.engine.evaluate.evaluate` only batches, schedules and
overlaps what these classes do; :mod:`snakemj.output.render` starts and runs the gait of a
picture through the same object, so that a picture and a number of one gait on one
:class:`~snakemj.engine.setup.Setup` come from the same start.

A new ground is one class: subclass the nearest one (or write the four methods), give
it its ``ground`` and decorate it with ``@register(backend, ground)``; the Setup, the
cache key and every consumer pick it up from there (docs/model.md).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Callable, ClassVar, Protocol, TypeVar

import numpy as np

from snakemj.engine import analytic_backend, coulomb_backend, mujoco_backend
from snakemj.engine.timestep import timestep_for
from snakemj.engine.trajectory import Trajectory, sample_trajectory
from snakemj.params import ParameterError

if TYPE_CHECKING:
    from snakemj.engine.setup import Setup

STEP_CONTROL_ROUNDS = 2  # re-evaluations at most of a Coulomb gait off the power target
# The joint servo's natural frequency sqrt(kp / J) times the step, at most, on MuJoCo's
# coulomb ground: its contacts couple the servos, and RK4 diverged on 2 of 64 Sobol gaits
# per friction case at 1.24 (twice the report's stiffness, 1.6 ms) and on none at 1.16.
SERVO_STEP = 1.1
# |power / dissipated - 1| above which a Coulomb run is broken, not merely off its power
# target: a run that conserves energy dissipates what it is given to a step error of
# 5e-4 or so; runs of rolling gaits at alpha near 90 deg, beta near 6 deg, omega near
# 5 rad/s that slowly diverge dissipate 2-200 times their input and report speeds of
# 13-130 m/s (the top speed on that ground is 2.5 m/s).
BROKEN_BALANCE = 0.05


@dataclasses.dataclass(frozen=True)
class Start:
    """Where a batch of B gaits starts, as the backend's :meth:`Backend.start` gives it."""

    state: np.ndarray | None  # (B, 2n+4) analytic full states at t = 0 (None: found by the run)
    max_dt: np.ndarray | None  # (B,) s, largest step per gait (None: no step plan)
    # (B, 3, 3) the first inverse Jacobian of MuJoCo's Coulomb orbit search (None: -I)
    orbit_jacobian: np.ndarray | None = None

    def take(self, rows: np.ndarray) -> "Start":
        """The start of the gaits at ``rows``."""
        return Start(*(None if a is None else a[rows]
                       for a in (self.state, self.max_dt, self.orbit_jacobian)))


class Backend(Protocol):
    """What :func:`~snakemj.engine.evaluate.evaluate` and the pictures ask of a model.

    Class attributes describe the model to the schedulers and the cache key; the methods
    take (B, 3) gait arrays (alpha rad, beta rad, omega rad/s).
    """

    ground: ClassVar[str]  # the ground its results report (and its cache key holds)
    coulomb: ClassVar[bool]  # Coulomb friction: keyed by a coulomb revision too; contact forces drawn
    tracks_perfectly: ClassVar[bool]  # joints on the reference: no controller, no settings keyed
    vectorised: ClassVar[bool]  # cost per gait falls with the batch; batches side by side
    step_controlled: ClassVar[bool]  # refine() evaluates again gaits off the power target
    # runs its ground's MJCF scene in MuJoCo: its states can be drawn or stepped live, and
    # each ground is a model of its own (else contact and viscous are one viscous law)
    simulates_scene: ClassVar[bool]
    setup: Setup

    def max_step(self) -> float:
        """The largest step this model takes, s (``sim.max_timestep``, or less where the
        model needs it)."""
        ...

    def start(self, gaits: np.ndarray) -> Start:
        """The batch's initial states and step bounds (may run on a helper thread)."""
        ...

    def run(self, gaits: np.ndarray, start: Start, *, nthread: int) -> dict[str, np.ndarray]:
        """Simulate and measure the batch: every field of FIELDS, ``steady``, ``unstable`` (B,)."""
        ...

    def refine(self, gaits: np.ndarray, out: dict[str, np.ndarray], start: Start, *,
               nthread: int) -> dict[str, np.ndarray]:
        """``out`` with the gaits whose step missed the accuracy target run again."""
        ...

    def trajectory(self, gait: np.ndarray, *, interval: float, count: int,
                   max_dt: float) -> Trajectory:
        """One gait (3,) from its :meth:`start`, sampled every ``interval`` s, for pictures.

        Raises:
            ParameterError: where the backend has no states to draw.
        """
        ...


REGISTRY: dict[tuple[str, str], type[Backend]] = {}
B = TypeVar("B")


def register(backend: str, *grounds: str) -> Callable[[type[B]], type[B]]:
    """File a class as the model of ``backend`` on each of ``grounds``."""
    def add(cls: type[B]) -> type[B]:
        for ground in grounds:
            REGISTRY[backend, ground] = cls  # type: ignore[assignment]
        return cls
    return add


@dataclasses.dataclass(frozen=True)
class _Model:
    """What every class shares: its Setup, no refinement, no picture."""

    setup: Setup
    coulomb: ClassVar[bool] = False
    tracks_perfectly: ClassVar[bool] = False
    vectorised: ClassVar[bool] = False
    step_controlled: ClassVar[bool] = False
    simulates_scene: ClassVar[bool] = False

    def max_step(self) -> float:
        return self.setup.sim.max_timestep

    def refine(self, gaits, out, start, *, nthread):
        return out

    def trajectory(self, gait, *, interval, count, max_dt):
        raise ParameterError("pictures are drawn from the MuJoCo model: a Setup with backend "
                             f"'mujoco', got {self.setup.backend!r}")

    def _warm_or_cold(self, gaits: np.ndarray) -> Start:
        """The PD loop's periodic orbit with the step it allows, or rest at the plain bound."""
        s = self.setup
        if s.sim.warm_start:
            y0, ratio = analytic_backend.warm_start(gaits, s.robot, s.controller)
            return Start(y0, timestep_for(s.sim, ratio, gaits[:, 2], s.robot.friction))
        # No orbit to learn the reactive ratio from: the plain step bound.
        return Start(analytic_backend.cold_start(gaits, s.robot),
                     np.full(len(gaits), s.sim.max_timestep))


# --- MuJoCo ----------------------------------------------------------------------------


@register("mujoco", "viscous")
class MujocoViscous(_Model):
    """The MJCF snake with the exact viscous law as actuators, warm-started on the PD orbit."""

    ground: ClassVar[str] = "viscous"
    simulates_scene: ClassVar[bool] = True

    def start(self, gaits):
        return self._warm_or_cold(gaits)

    def run(self, gaits, start, *, nthread):
        s = self.setup
        # More rollout threads than gaits only add pool overhead: a thread without a gait
        # has nothing to roll out, so a lone gait runs slower on two threads than on one.
        out = mujoco_backend.simulate(gaits, start.state, s.robot, ground=self.ground,
                                      controller=s.controller, sim=s.sim,
                                      nthread=min(nthread, len(gaits)), max_dt=start.max_dt,
                                      orbit_jacobian=start.orbit_jacobian)
        out["unstable"] = out["unstable"] | out["failed"]
        return out

    def trajectory(self, gait, *, interval, count, max_dt):
        G = np.asarray(gait, dtype=float).reshape(1, -1)
        s = self.setup
        base = mujoco_backend.compiled_model(s.robot, self.ground, s.controller, s.sim.integrator)
        return sample_trajectory(base, self.start(G).state, G, s.robot, interval=interval,
                                 count=count, max_dt=max_dt)


@register("mujoco", "contact")
class MujocoContact(MujocoViscous):
    """MuJoCo's soft contact friction tuned to the viscous law; it measures no dissipation."""

    ground: ClassVar[str] = "contact"

    def run(self, gaits, start, *, nthread):
        out = super().run(gaits, start, nthread=nthread)
        out["dissipated"] = np.full(len(gaits), np.nan)
        return out


@register("mujoco", "coulomb")
class MujocoCoulomb(MujocoViscous):
    """Coulomb friction on the floor: started on the perfect-tracking Coulomb orbit, step-controlled."""

    ground: ClassVar[str] = "coulomb"
    coulomb: ClassVar[bool] = True
    step_controlled: ClassVar[bool] = True

    def max_step(self) -> float:
        """The largest step, s: ``sim.max_timestep``, at most SERVO_STEP / sqrt(kp / J)."""
        s = self.setup
        return min(s.sim.max_timestep, SERVO_STEP / math.sqrt(s.controller.kp / s.robot.inertia))

    def start(self, gaits):
        s = self.setup
        plain = np.full(len(gaits), self.max_step())
        if not s.sim.warm_start:
            return Start(analytic_backend.cold_start(gaits, s.robot), plain)
        # No viscous orbit fits Coulomb friction: the coarse perfect-tracking orbit of the Coulomb
        # law, within a few per cent of MuJoCo's, and its map's inverse Jacobian (the
        # backend sets the chain on the floor at its rest penetration); at the plain step bound.
        y0, jac = coulomb_backend.orbit_guess(gaits, s.robot)
        return Start(y0, plain, jac)

    def refine(self, gaits, out, start, *, nthread):
        """The gaits above ``sim.power_rtol`` evaluated again at smaller steps.

        On the coulomb ground the mean dissipation read off the contacts is nearly free of the
        step's error, so the energy balance |power / dissipated - 1| estimates the power's
        step error (docs/measurement.md). A steady gait above ``sim.power_rtol`` runs again
        from its start with its step shrunk as dt^4 asks for half the target (at most 4
        times smaller a round, never below ``sim.min_timestep``), and a gait that diverged
        or whose balance is off by more than BROKEN_BALANCE, steady or not, runs again at
        half its step, at most STEP_CONTROL_ROUNDS times; one still off by that much is
        unstable (its numbers NaN). ``out`` is updated in place and returned.
        """
        sim = self.setup.sim
        dt, _, _ = analytic_backend.step_plan(gaits, sim, start.max_dt)
        for _ in range(STEP_CONTROL_ROUNDS):
            with np.errstate(divide="ignore", invalid="ignore"):
                balance = np.abs(out["power"] / out["dissipated"] - 1.0)
            broken = out["unstable"] | (balance > BROKEN_BALANCE)
            off = (balance > sim.power_rtol) & out["steady"] & (sim.power_rtol > 0)
            rows = np.flatnonzero((off | broken) & (dt > sim.min_timestep))
            if not rows.size:
                break
            with np.errstate(divide="ignore", invalid="ignore"):
                shrink = np.where(broken[rows], 0.5, np.clip(
                    (0.5 * sim.power_rtol / balance[rows]) ** 0.25, 0.25, 1.0))
            dt[rows] = np.maximum(dt[rows] * shrink, sim.min_timestep)
            again = start.take(rows)
            again = Start(again.state, dt[rows], again.orbit_jacobian)
            for key, value in self.run(gaits[rows], again, nthread=nthread).items():
                out[key][rows] = value
        with np.errstate(divide="ignore", invalid="ignore"):
            out["unstable"] = out["unstable"] | (
                np.abs(out["power"] / out["dissipated"] - 1.0) > BROKEN_BALANCE)
        return out

    def trajectory(self, gait, *, interval, count, max_dt):
        return super().trajectory(gait, interval=interval, count=count,
                                  max_dt=min(max_dt, self.max_step()))


# --- eq. 4 under the PD loop -------------------------------------------------------------


@register("analytic", "contact", "viscous")
class AnalyticViscous(_Model):
    """Eq. 4 with the viscous law under the PD loop, fixed-step RK4 (both viscous grounds)."""

    ground: ClassVar[str] = "viscous"

    def start(self, gaits):
        return self._warm_or_cold(gaits)

    def run(self, gaits, start, *, nthread):
        return self._closed_loop(analytic_backend.simulate_closed_loop, gaits, start)

    def _closed_loop(self, simulate, gaits, start):
        s = self.setup
        out = simulate(gaits, start.state, s.robot, controller=s.controller, sim=s.sim,
                       max_dt=start.max_dt)
        out["unstable"] = out["failed"]
        return out


@register("analytic", "coulomb")
class AnalyticCoulomb(AnalyticViscous):
    """The PD loop on the regularised Coulomb law (:mod:`snakemj.physics.coulomb`)."""

    ground: ClassVar[str] = "coulomb"
    coulomb: ClassVar[bool] = True

    def start(self, gaits):
        s = self.setup
        y0, ratio = coulomb_backend.warm_start(gaits, s.robot, s.sim)  # on the Coulomb orbit
        pd_dt = timestep_for(s.sim, ratio, gaits[:, 2], s.robot.friction)
        return Start(y0, pd_dt if s.sim.warm_start else np.full(len(gaits), s.sim.max_timestep))

    def run(self, gaits, start, *, nthread):
        return self._closed_loop(coulomb_backend.simulate_closed_loop, gaits, start)


# --- perfect tracking --------------------------------------------------------------------


@register("kinematic", "contact", "viscous")
class KinematicViscous(_Model):
    """Joints on the reference, the 3 rigid-body degrees of freedom on the viscous law."""

    ground: ClassVar[str] = "viscous"
    tracks_perfectly: ClassVar[bool] = True
    vectorised: ClassVar[bool] = True

    def start(self, gaits):
        return Start(None, None)  # the model finds its own orbit

    def run(self, gaits, start, *, nthread):
        out = analytic_backend.simulate_kinematic(gaits, self.setup.robot)
        out["unstable"] = out["failed"]
        return out


@register("kinematic", "coulomb")
class KinematicCoulomb(KinematicViscous):
    """Perfect tracking on the Coulomb law, on its periodic orbit."""

    ground: ClassVar[str] = "coulomb"
    coulomb: ClassVar[bool] = True

    def run(self, gaits, start, *, nthread):
        out = coulomb_backend.simulate_kinematic(gaits, self.setup.robot, self.setup.sim)
        out["unstable"] = out["failed"]
        return out


BACKENDS: tuple[str, ...] = tuple(dict.fromkeys(backend for backend, _ in REGISTRY))
