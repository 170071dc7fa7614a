"""Settings and result types of the pipeline, and the report's own numbers."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from snakemj.engine.evaluate import BACKENDS
from snakemj.engine.setup import Setup
from snakemj.files import jsonable
from snakemj.model.mjcf import check_ground
from snakemj.params import (
    FRICTION_CASES,
    Controller,
    ParameterError,
    Robot,
    SearchSpace,
    Simulation,
    robot_settings,
    simulation_settings,
)
from snakemj.pipeline.cache import StageTiming
from snakemj.pipeline.coulomb import CoulombCase
from snakemj.pipeline.reference_study import ReferenceSettings
from snakemj.pipeline.reference_summary import CaseReference
from snakemj.study.grid import GridData, GridFront, GridSpec
from snakemj.study.optimize import V_MAX, OptimizationResult, StudyCycle
from snakemj.study.reference import ReferenceFront

REPORT = {
    "slope": {"PA": {"sliding": 0.8505, "rolling": 0.8551},
              "AS": {"sliding": 0.8470, "rolling": 0.8418},
              "literature": {"sliding": 0.8327, "rolling": 0.8841}},
    "table1": {  # MSE W, DI, S
        "sliding": {"PA": (2.8592, 1.0000, 0.0229), "AS": (2.1895, 1.0000, 0.0191)},
        "rolling": {"PA": (1.2107, 0.9999, 0.0104), "AS": (1.0295, 0.9999, 0.0090)},
    },
    "alpha_deg": {"sliding": (15.0, 25.0), "rolling": (25.0, 25.0)},
    "beta_deg": {"sliding": (60.0, 60.0), "rolling": (70.0, 70.0)},
    "study": {"pop_size": 48, "n_gen": 80, "cycles": 4},
    "evaluations": {"grid": 9000, "AS": 3840},
}
"""The report's numbers (sections 5.2-5.4, Table 1, conclusions)."""

QUICK_GRID = GridSpec(alpha_step_deg=21.75, beta_step_deg=43.5, omega_step=1.0,
                      space=SearchSpace(omega=(2.0, 5.0)))
"""5 x 5 x 4 gaits; omega from 2 rad/s, since a gait at 0.5 rad/s costs 12.6 s of simulated time."""


def _seeds(name: str, seeds: object) -> tuple[int, ...]:
    try:
        out = tuple(int(s) for s in seeds)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a sequence of integers, got {seeds!r}") from None
    if not out or any(s < 0 for s in out) or len(set(out)) != len(out):
        raise ParameterError(f"{name} must hold at least one distinct seed >= 0, got {seeds!r}")
    return out


@dataclasses.dataclass(frozen=True)
class ReproduceConfig:
    """Every setting of the pipeline (the report's values by default).

    The robot's ``friction`` is replaced by each entry of ``frictions`` in turn.
    """

    grid: GridSpec = GridSpec()  # the report's 30 x 30 x 10 grid
    frictions: tuple[str, ...] = FRICTION_CASES
    robot: Robot = Robot()
    backend: str = "mujoco"  # the 'actual simulation'
    ground: str = "contact"  # MuJoCo ground model
    controller: Controller = Controller()
    sim: Simulation = Simulation()
    # Second model on the same grid (None skips it): eq. 4 in numpy with the joints
    # prescribed, 20 s per grid; "analytic" (eq. 4 under the PD loop) is closer to
    # MuJoCo's closed loop but steps in numpy, one core: tens of minutes per grid.
    compare_backend: str | None = "kinematic"
    surrogate_method: str = "convolution"  # MATLAB interp3 'cubic'
    pa_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    pa_pop: int = 100
    pa_gen: int = 250
    study_pop0: int = 12
    study_gen0: int = 20
    study_tol: float = 0.05  # fraction
    study_max_cycles: int = 10
    study_seed: int = 0
    as_seeds: tuple[int, ...] = (0, 1)
    as_pop: int = 48
    as_gen: int = 80
    as_from_study: bool = False  # size AS by the study's last cycle (converged or not) instead
    v_max: float = V_MAX  # m/s, eq. 26
    quick: bool = False  # a coarse smoke run; recorded so that it is never mistaken
    # The reference fronts and the studies scored against them (enabled=False skips them).
    reference: ReferenceSettings = ReferenceSettings()

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ParameterError(
                f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}"
            )
        if self.compare_backend is not None and self.compare_backend not in BACKENDS:
            raise ParameterError(
                f"compare_backend must be one of {', '.join(BACKENDS)} or None, "
                f"got {self.compare_backend!r}"
            )
        check_ground(self.ground)
        frictions = tuple(self.frictions)
        if not frictions or any(f not in FRICTION_CASES for f in frictions):
            raise ParameterError(
                f"frictions must be a non-empty subset of {FRICTION_CASES}, got {self.frictions!r}"
            )
        object.__setattr__(self, "frictions", frictions)
        object.__setattr__(self, "pa_seeds", _seeds("pa_seeds", self.pa_seeds))
        object.__setattr__(self, "as_seeds", _seeds("as_seeds", self.as_seeds))
        for name, low in (("pa_pop", 2), ("pa_gen", 1), ("study_pop0", 2), ("study_gen0", 1),
                          ("study_max_cycles", 1), ("study_seed", 0), ("as_pop", 2),
                          ("as_gen", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ParameterError(f"{name} must be an integer >= {low}, got {value!r}")
        if not (np.isfinite(self.study_tol) and self.study_tol > 0):
            raise ParameterError(f"study_tol must be a positive fraction, got {self.study_tol!r}")
        if self.surrogate_method not in ("convolution", "spline"):
            raise ParameterError(
                f"surrogate_method must be 'convolution' or 'spline', got {self.surrogate_method!r}"
            )

    @classmethod
    def quick_config(cls, **overrides: object) -> "ReproduceConfig":
        """A coarse configuration that runs in about two minutes on two cores.

        5 x 5 x 4 grid over the report's alpha and beta bounds and omega 2-5 rad/s
        (:data:`QUICK_GRID`), PA population 40 x 40 generations
        for 2 seeds, a study of at most 3 cycles, AS population 8 x 5 generations for one
        seed, and the kinematic model as the second backend. ``overrides`` replace fields.
        """
        base = dict(grid=QUICK_GRID, pa_seeds=(0, 1), pa_pop=40, pa_gen=40,
                    study_max_cycles=3, as_seeds=(0,), as_pop=8, as_gen=5,
                    compare_backend="kinematic", quick=True,
                    reference=ReferenceSettings.quick())
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]

    def robot_for(self, friction: str) -> Robot:
        """The robot of one friction case."""
        return dataclasses.replace(self.robot, friction=friction)

    def as_dict(self) -> dict:
        """All settings as a JSON-ready dict (the robot's Coulomb friction only on the coulomb ground).

        ``sim`` writes ``max_timestep`` under its former name ``timestep``
        (:func:`snakemj.params.simulation_settings`).
        """
        settings = dataclasses.asdict(self)
        coulomb = Setup(backend=self.backend, ground=self.ground).coulomb
        settings["robot"] = robot_settings(self.robot, coulomb=coulomb)
        settings["sim"] = simulation_settings(self.sim)
        return jsonable(settings)


@dataclasses.dataclass(frozen=True)
class ArchiveFront:
    """The non-dominated set of every gait one NSGA-II run simulated (its archive readout)."""

    seed: int
    X: np.ndarray  # (M, 3) alpha rad, beta rad, omega rad/s, sorted by speed
    power: np.ndarray  # (M,) W
    speed: np.ndarray  # (M,) m/s
    simulated: int  # distinct gaits the run simulated

    @property
    def front(self) -> np.ndarray:
        """(M, 2) [power W, speed m/s]."""
        return np.column_stack([self.power, self.speed])

    @classmethod
    def from_dict(cls, d: Mapping) -> "ArchiveFront":
        return cls(seed=int(d["seed"]), X=np.asarray(d["X"], dtype=float).reshape(-1, 3),
                   power=np.asarray(d["power"], dtype=float),
                   speed=np.asarray(d["speed"], dtype=float), simulated=int(d["simulated"]))


@dataclasses.dataclass(frozen=True)
class CaseResult:
    """Everything computed for one friction case."""

    friction: str
    grid: GridData  # the actual-simulation grid
    known: GridFront  # its non-dominated set
    surrogate_filled: int  # grid nodes whose NaN the surrogate filled from a neighbour
    pa: tuple[OptimizationResult, ...]  # one per PA seed
    study: tuple[StudyCycle, ...]
    as_runs: tuple[OptimizationResult, ...]  # one per AS seed
    as_simulated: int  # distinct gaits the AS runs simulated
    compare_grid: GridData | None
    compare_known: GridFront | None
    as_gaits: object = None  # snakemj.pipeline.cache.RunRecord of those gaits
    as_archives: tuple[ArchiveFront, ...] = ()  # one per AS seed


@dataclasses.dataclass(frozen=True)
class ReproduceResult:
    """The pipeline's output: per-case data, timings and the JSON-ready summary."""

    config: ReproduceConfig
    cases: Mapping[str, CaseResult]
    timings: Mapping[str, StageTiming]  # by stage label, in run order
    summary: Mapping[str, object]  # see :func:`summarise`
    cache_dir: Path
    references: Mapping[str, CaseReference] | None = None  # by friction case, if computed
    robots: Mapping[str, Mapping[int, ReferenceFront]] | None = None  # friction -> n -> front
    coulomb: Mapping[str, CoulombCase] | None = None  # by friction case, on the coulomb ground
