"""What is simulated, chosen once: :class:`Setup` (robot, controller, settings, backend, ground).

A Setup is built and validated here, and it is the only place outside the backend classes
(:mod:`snakemj.engine.backends`) where backend and ground names are read: everything else
asks the Setup (:meth:`Setup.make_backend`, :attr:`Setup.coulomb`, :meth:`Setup.settings`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from snakemj.engine.backends import BACKENDS, REGISTRY, Backend
from snakemj.model.mjcf import check_ground, ground_spec
from snakemj.params import (
    Controller,
    ParameterError,
    Robot,
    Simulation,
    robot_settings,
    simulation_settings,
)
from snakemj.physics import native

MODEL = "snakemj serpenoid snake (report eqs. 4-23)"  # the cache key's name of the model


def check_backend(backend: str) -> str:
    """Return ``backend`` if known.

    Raises:
        ParameterError: listing the allowed names.
    """
    if backend not in BACKENDS:
        raise ParameterError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


@dataclasses.dataclass(frozen=True)
class Setup:
    """One model of the snake: the robot, its controller, the settings and the model's names.

    Attributes:
        robot: robot parameters (n, m, l, c_t, c_n, friction case, Coulomb coefficients).
        controller: joint PD gains (the perfect-tracking backend has none); gains left out
            are fitted to the robot and the ground here
            (:meth:`~snakemj.params.Controller.fitted`; the ``coulomb`` ground's servo is
            twice as stiff, :attr:`~snakemj.model.mjcf.GroundSpec.servo_stiffness`).
        sim: time step, settling and steady-state test.
        backend: ``mujoco``, ``analytic`` or ``kinematic``.
        ground: ``contact``, ``viscous`` or ``coulomb``; the analytic and kinematic backends
            model ``contact`` and ``viscous`` by the one viscous law.

    Raises:
        ParameterError: for an unknown backend or ground, or parameters of the wrong type.
    """

    robot: Robot = Robot()
    controller: Controller = Controller()
    sim: Simulation = Simulation()
    backend: str = "mujoco"
    ground: str = "contact"

    def __post_init__(self) -> None:
        for name, kind in (("robot", Robot), ("controller", Controller), ("sim", Simulation)):
            if not isinstance(getattr(self, name), kind):
                raise ParameterError(f"{name} must be a {kind.__name__}, "
                                     f"got {type(getattr(self, name)).__name__}")
        check_backend(self.backend)
        check_ground(self.ground)
        # Gains left out follow the robot and the ground (Controller.fitted): exactly the
        # report's for its robot on the viscous grounds.
        object.__setattr__(self, "controller", self.controller.fitted(
            self.robot, stiffness=ground_spec(self.ground).servo_stiffness))
        if (self.backend, self.ground) not in REGISTRY:
            raise ParameterError(f"no model of backend {self.backend!r} on ground "
                                 f"{self.ground!r}")

    @property
    def backend_class(self) -> type[Backend]:
        """The backend class that simulates this Setup."""
        return REGISTRY[self.backend, self.ground]

    def make_backend(self) -> Backend:
        """The backend object that starts, runs and draws gaits on this Setup."""
        return self.backend_class(self)  # type: ignore[call-arg]

    @property
    def model_ground(self) -> str:
        """The ground as results report it (``viscous`` for both viscous grounds off MuJoCo)."""
        return self.backend_class.ground

    @property
    def coulomb(self) -> bool:
        """Whether the ground is Coulomb friction."""
        return self.backend_class.coulomb

    @property
    def revisions(self) -> dict[str, int]:
        """The revisions of the code that key this Setup's stored results.

        ``revision`` is :data:`snakemj.engine.evaluate.RESULTS_REVISION`; the coulomb ground
        adds ``coulomb_revision`` (:data:`~snakemj.engine.evaluate.COULOMB_REVISION` under
        a PD loop, :data:`~snakemj.engine.evaluate.COULOMB_TRACKING_REVISION` with perfect
        tracking), so that every other stored result keeps its key.
        """
        # The revisions live beside evaluate(), whose numbers they key.
        from snakemj.engine.evaluate import (
            COULOMB_REVISION,
            COULOMB_TRACKING_REVISION,
            RESULTS_REVISION,
        )

        out = {"revision": RESULTS_REVISION}
        if self.coulomb:
            out["coulomb_revision"] = (COULOMB_TRACKING_REVISION
                                       if self.backend_class.tracks_perfectly
                                       else COULOMB_REVISION)
        return out

    def settings(self, grid: Mapping[str, object] | None = None) -> dict:
        """The settings that determine this Setup's results, as a JSON-ready dict (the cache key).

        ``ground`` is the reported one (:attr:`model_ground`), and ``controller`` and
        ``simulation`` are ``None`` for the perfect-tracking backend, so equivalent settings
        share one dataset. The robot's Coulomb friction coefficients enter for the coulomb ground
        only (:func:`snakemj.params.robot_settings`), and ``simulation`` writes
        ``max_timestep`` under its former name ``timestep``
        (:func:`snakemj.params.simulation_settings`).

        The kernels' form (:func:`snakemj.physics.native.kernel_form`) changes results in
        the last bits: results of the numpy form carry ``"kernel": "numpy"``, and those of
        the compiled form carry no such field, so their keys are those of every stored
        result. MuJoCo's version is not in the key: adding it would change the key of every
        result stored so far; it is recorded beside each result instead
        (:func:`snakemj.study.grid.versions`).

        Args:
            grid: the grid's fields (``dataclasses.asdict`` of a
                :class:`~snakemj.study.grid.GridSpec`), stored under ``grid``; None for none.
        """
        revisions = self.revisions
        settings: dict = {"model": MODEL, "revision": revisions.pop("revision")}
        if grid is not None:
            settings["grid"] = dict(grid)
        perfect = self.backend_class.tracks_perfectly
        settings.update({
            "backend": self.backend,
            "ground": self.model_ground,
            "friction": self.robot.friction,
            "robot": robot_settings(self.robot, coulomb=self.coulomb),
            "controller": None if perfect else dataclasses.asdict(self.controller),
            "simulation": None if perfect else simulation_settings(self.sim),
        })
        settings.update(revisions)
        if native.kernel_form() == "numpy":
            settings["kernel"] = "numpy"
        return settings


def setup_for(
    setup: Setup | None,
    robot: Robot = Robot(),
    *,
    backend: str = "mujoco",
    ground: str = "contact",
    controller: Controller = Controller(),
    sim: Simulation = Simulation(),
) -> Setup:
    """``setup``, or the Setup the separate arguments describe where it is None.

    Raises:
        ParameterError: for a Setup given beside arguments other than their defaults, or
            for anything :class:`Setup` rejects.
    """
    given = Setup(robot=robot, controller=controller, sim=sim, backend=backend, ground=ground)
    if setup is None:
        return given
    if not isinstance(setup, Setup):
        raise ParameterError(f"setup must be a Setup, got {type(setup).__name__}")
    if given != Setup():
        raise ParameterError("give either a Setup or robot, backend, ground, controller "
                             "and sim, not both")
    return setup
