"""The stages that answer the report's question, run after the reproduction's own stages.

Per friction case:

* ``reference kinematic`` and ``reference <backend>``: converged fronts
  (:mod:`snakemj.study.reference`) of the perfect-tracking model and of the run's model. The
  kinematic one starts from the kinematic grid and every front of the run re-simulated on
  it; the model's from every gait the run simulated (its grid, the NSGA-II runs on the
  simulation), the surrogate's fronts and the kinematic reference re-simulated.
* ``budget`` and ``budget-sweep``: in :mod:`snakemj.pipeline.budget_stages`.
* ``study``: the parametrization study with several seeds per cycle on the surrogate of the
  run's grid, scored later against the reference.
* ``omega``: at fixed speeds, the least power at each fixed omega (kinematic model).
* ``robots``: kinematic reference fronts for other numbers of links.

Each stage is cached like every other (:func:`snakemj.pipeline.cache.cached_stage`); the model's
refinement simulates through the run's :class:`~snakemj.pipeline.cache.EvaluationStore`, so an
interrupted refinement replays its finished rounds from the store.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluators import Evaluator
from snakemj.engine.setup import Setup
from snakemj.files import jsonable
from snakemj.params import ParameterError, Robot, SearchSpace
from snakemj.pipeline.cache import Progress, StageTiming, cached_stage
from snakemj.pipeline.parallel import Job, parallel_map, run_stages, study_job
from snakemj.pipeline.reference_io import (
    dense_from_dict,
    dense_to_dict,
    reference_from_dict,
    reference_to_dict,
)
from snakemj.study import budget as budget_mod
from snakemj.study.grid import (
    GridData,
    compute_grid,
    settings_dict,
    settings_key,
)
from snakemj.study.lockstep import BatchObjective, run_lockstep
from snakemj.study.optimality import (
    CheckSettings,
    DensifySettings,
    densify,
    with_dense,
)
from snakemj.study.reference import (
    CONVERGENCE,
    ReferenceFront,
    RefineSettings,
    refine,
    search,
)


def _ints(name: str, values: object, low: int) -> tuple[int, ...]:
    try:
        out = tuple(int(v) for v in values)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a sequence of integers, got {values!r}") from None
    if not out or any(v < low for v in out) or len(set(out)) != len(out):
        raise ParameterError(f"{name} must hold distinct integers >= {low}, got {values!r}")
    return out


@dataclasses.dataclass(frozen=True)
class ReferenceSettings:
    """Settings of the reference front and of the studies scored against it."""

    enabled: bool = True
    # The studies scored against the reference: budget, study over seeds, omega profile and
    # robots of other n, all on the perfect-tracking model (off: the reference fronts only).
    studies: bool = True
    # The perfect-tracking model's own reference, whose optima start the model's searches.
    # Off, the model's searches start from its simulated gaits: for the coulomb ground, whose
    # perfect-tracking model integrates in time instead of solving its orbit directly.
    kinematic_reference: bool = True
    refine_kinematic: RefineSettings = RefineSettings()
    # The closed-loop simulation's numbers carry steady-test noise of about 1e-4 relative: a
    # wider difference step keeps it out of the gradients, and the searches settle above it.
    # A round of the simulation has a fixed cost: prefetching the difference points saves rounds.
    # Each round costs a batch of simulations, and the searches start at the kinematic
    # optimum (within about 0.1 % of the model's): 4 iterations a pass, up to 5 passes.
    refine_model: RefineSettings = RefineSettings(fd_step=5.0e-3, ftol=5.0e-4, ctol=3.0e-4,
                                                  maxiter=4, max_passes=5, prefetch=True)
    # Densification until a dense perturbation check finds no gait below the front by more
    # than 0.2 % from 10 % to 99 % of its top speed (snakemj.study.optimality). The
    # perfect-tracking model's check is cheap (8000 gaits); the model's starts from the
    # perfect-tracking optima re-simulated, and checks 1500 gaits a round.
    densify: bool = True
    dense_kinematic: DensifySettings = DensifySettings()
    dense_model: DensifySettings = DensifySettings(
        max_rounds=3, search=RefineSettings(fd_step=5.0e-3, ftol=5.0e-4, ctol=3.0e-4,
                                            maxiter=4, prefetch=True),
        check=CheckSettings(samples=1500, centres=100))
    budget_grids: tuple[tuple[int, int, int], ...] = budget_mod.BUDGET_GRIDS
    budget_seeds: tuple[int, ...] = tuple(range(10))
    budget_pop: int = 48  # the report's population on the simulation
    # 48 x 521 = 25008 simulations per run: the budget axis reaches the largest grids' cost.
    budget_gen: int = 521
    budget_pa_seeds: tuple[int, ...] = (0, 1, 2)
    # NSGA-II at equal budgets, population against generations: the report's 3840 and 9600.
    sweep: tuple[tuple[int, int], ...] = ((48, 80), (96, 40), (192, 20),
                                          (48, 200), (96, 100), (192, 50))
    sweep_seeds: tuple[int, ...] = tuple(range(10))
    study_seeds: tuple[int, ...] = (0, 1, 2)
    omega_speeds: int = 12  # fixed speeds of the omega profile
    omega_step: float = 0.25  # rad/s between the profile's fixed omegas
    robot_links: tuple[int, ...] = (3, 4, 5, 6, 7, 8, 9, 10)
    robot_grid: tuple[int, int, int] = (12, 12, 6)  # seeds of each robot's refinement
    robot_refine: RefineSettings = RefineSettings(n_targets=24, max_passes=2)

    def __post_init__(self) -> None:
        grids = tuple(tuple(int(n) for n in g) for g in self.budget_grids)
        if not grids:
            raise ParameterError("budget_grids must hold at least one grid")
        object.__setattr__(self, "budget_grids", grids)
        object.__setattr__(self, "robot_grid", tuple(int(n) for n in self.robot_grid))
        for g in grids + (self.robot_grid,):
            budget_mod.grid_spec(g)  # raises on an axis of fewer than 4 nodes
        sweep = tuple(tuple(int(n) for n in c) for c in self.sweep)
        if any(len(c) != 2 or c[0] < 2 or c[1] < 1 for c in sweep):
            raise ParameterError(f"sweep must hold (population >= 2, generations >= 1) pairs, "
                                 f"got {self.sweep!r}")
        object.__setattr__(self, "sweep", sweep)
        for name, low in (("budget_seeds", 0), ("budget_pa_seeds", 0), ("study_seeds", 0),
                          ("sweep_seeds", 0), ("robot_links", 2)):
            object.__setattr__(self, name, _ints(name, getattr(self, name), low))
        for name, low in (("budget_pop", 2), ("budget_gen", 1), ("omega_speeds", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ParameterError(f"{name} must be an integer >= {low}, got {value!r}")
        if not (np.isfinite(self.omega_step) and self.omega_step > 0):
            raise ParameterError(f"omega_step must be > 0 rad/s, got {self.omega_step!r}")

    @classmethod
    def coulomb(cls, *, quick: bool = False) -> "ReferenceSettings":
        """The settings of a run on the ``coulomb`` ground: the model's reference only.

        The perfect-tracking model of Coulomb friction integrates each gait in time (seconds
        per gait, against milliseconds for the viscous law's orbit solve), so its reference
        and the studies on it are off; the model's refinement starts from the run's own
        simulated gaits at 16 target speeds, 3 SLSQP iterations a pass (a Coulomb gait costs
        several times a contact one), up to 8 passes.
        """
        base = cls.quick() if quick else cls(refine_model=RefineSettings(
            n_targets=16, fd_step=5.0e-3, ftol=5.0e-4, ctol=3.0e-4, maxiter=3, max_passes=8,
            prefetch=True))
        return dataclasses.replace(base, studies=False, kinematic_reference=False)

    @classmethod
    def quick(cls) -> "ReferenceSettings":
        """Small settings for the smoke run (seconds per stage)."""
        small = RefineSettings(n_targets=6, max_passes=2, maxiter=15)
        model = dataclasses.replace(small, fd_step=5e-3, ftol=2e-4, ctol=3e-4, prefetch=True)
        dense = DensifySettings(max_gap=0.05, max_rounds=2, search=small,
                                check=CheckSettings(samples=200, centres=20))
        dense_model = DensifySettings(max_gap=0.1, max_rounds=1, search=model,
                                      check=CheckSettings(samples=60, centres=10))
        return cls(refine_kinematic=small, refine_model=model, dense_kinematic=dense,
                   dense_model=dense_model,
                   budget_grids=((4, 4, 4), (5, 5, 4), (6, 6, 4)), budget_seeds=(0, 1, 2),
                   budget_pop=8, budget_gen=6, budget_pa_seeds=(0,), study_seeds=(0, 1),
                   sweep=((8, 6), (16, 3)), sweep_seeds=(0, 1),
                   omega_speeds=2, omega_step=1.0, robot_links=(3, 6), robot_grid=(4, 4, 4),
                   robot_refine=dataclasses.replace(small, n_targets=4))


# --- objectives ---------------------------------------------------------------------------

def cores(nthread: int | None) -> int:
    """Processes to use: ``nthread``, or the cores this process may run on."""
    if nthread is not None:
        return max(1, int(nthread))
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def kinematic_objective(robot: Robot, *, ground: str = "viscous",
                        nthread: int | None = None) -> BatchObjective:
    """The perfect-tracking model as a batch objective; large batches split over 2 threads.

    ``ground`` is ``viscous`` (the report's law) or ``coulomb`` (Coulomb friction). The split does
    not change the numbers: a gait's result does not depend on its batch.
    """
    threads = 2 if (nthread is None or nthread >= 2) else 1

    def one(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e = evaluate(X, robot, backend="kinematic", ground=ground, batch_size=256, nthread=1)
        return e.power, e.speed

    def objective(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.asarray(X, dtype=float)
        if threads == 1 or len(X) < 64:
            return one(X)
        half = len(X) // 2
        with concurrent.futures.ThreadPoolExecutor(2) as pool:
            parts = list(pool.map(one, [X[:half], X[half:]]))
        return (np.concatenate([parts[0][0], parts[1][0]]),
                np.concatenate([parts[0][1], parts[1][1]]))

    return objective


def grid_points(grid: GridData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return grid.spec.gaits(), grid.power.ravel(), grid.speed.ravel()


def _join(*parts: tuple[np.ndarray, np.ndarray, np.ndarray]
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    parts = [p for p in parts if len(p[1])]
    return (np.vstack([np.asarray(p[0]).reshape(-1, 3) for p in parts]),
            np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts]))


def simulate_points(objective: BatchObjective, X: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=float).reshape(-1, 3)
    if not len(X):
        return X, np.zeros(0), np.zeros(0)
    power, speed = objective(X)
    return X, np.asarray(power, dtype=float), np.asarray(speed, dtype=float)


# --- the stages ---------------------------------------------------------------------------

@dataclasses.dataclass
class StageContext:
    """What every stage needs from the pipeline."""

    config: object  # snakemj.pipeline.reproduce.ReproduceConfig
    cache: Path
    timings: dict[str, StageTiming]
    report: Progress
    nthread: int | None
    # Where the run's model is simulated (snakemj.engine.evaluators; None: this process).
    # The perfect-tracking stages here run in this process whatever it is.
    evaluator: Evaluator | None = None

    @property
    def settings(self) -> ReferenceSettings:
        return self.config.reference  # type: ignore[attr-defined]

    @property
    def space(self) -> SearchSpace:
        return self.config.grid.extent  # type: ignore[attr-defined]

    def stage(self, name: str, label: str, settings: dict, compute: Callable[[], dict],
              total: int = 1) -> dict:
        return cached_stage(self.cache, name, settings, compute, self.timings, label,
                            self.report, total)

    @property
    def kinematic_ground(self) -> str:
        """The perfect-tracking model's ground: the run's coulomb ground, else the viscous law."""
        ground = self.config.ground  # type: ignore[attr-defined]
        return Setup(backend="kinematic", ground=ground).model_ground

    def kinematic_settings(self, robot: Robot, ground: str | None = None) -> dict:
        ground = self.kinematic_ground if ground is None else ground
        s = settings_dict(self.config.grid, robot, backend="kinematic", ground=ground,
                          controller=self.config.controller, sim=self.config.sim)
        s.pop("grid")
        return s

    def kinematic_grid(self, spec, robot: Robot, label: str, ground: str | None = None
                       ) -> GridData:
        self.report(label, 0, spec.size)
        ground = self.kinematic_ground if ground is None else ground
        return compute_grid(spec, robot, cache_dir=self.cache, backend="kinematic",
                            ground=ground, nthread=self.nthread, progress=lambda n: self.report(label, n, spec.size))


def refine_stage(ctx: StageContext, label: str, settings: dict, objective: BatchObjective,
                  seeds: Callable[[], tuple], refine_settings: RefineSettings) -> ReferenceFront:
    def compute() -> dict:
        rounds = [0]

        def on_round(live: int, gaits: int) -> None:
            rounds[0] += 1
            ctx.report(label, 1, 0)

        ref = refine(objective, seeds(), space=ctx.space, settings=refine_settings,
                     on_round=on_round)
        return {**reference_to_dict(ref), "rounds": rounds[0]}

    key = {**settings, "refine": dataclasses.asdict(refine_settings), "convergence": CONVERGENCE,
           "space": dataclasses.asdict(ctx.space)}
    stored = ctx.stage("reference", label, key, compute)
    return reference_from_dict(stored)


def dense_stage(ctx: StageContext, label: str, settings: dict, objective: BatchObjective,
                ref: ReferenceFront, dense_settings: DensifySettings,
                extra: Callable[[], tuple] | None = None) -> ReferenceFront:
    """The refined ``ref`` densified until its own dense check passes (a stage of its own,
    so that the refinement stays cached when only the densification's settings change)."""
    if not ctx.settings.densify:
        return ref

    def compute() -> dict:
        d = densify(objective, ref, space=ctx.space, settings=dense_settings,
                    extra=extra() if extra is not None else None,
                    on_round=lambda live, gaits: ctx.report(label, 1, 0))
        return dense_to_dict(d)

    key = {**settings, "stage": "reference-dense", "refined": settings_key(jsonable(ref.X)),
           "densify": dataclasses.asdict(dense_settings), "space": dataclasses.asdict(ctx.space)}
    return with_dense(ref, dense_from_dict(ctx.stage("reference-dense", label, key, compute)))


def kinematic_reference(ctx: StageContext, friction: str, case: object) -> ReferenceFront:
    """The converged front of the perfect-tracking model for one friction case."""
    robot = ctx.config.robot_for(friction)  # type: ignore[attr-defined]
    objective = kinematic_objective(robot, ground=ctx.kinematic_ground, nthread=ctx.nthread)
    grid = ctx.kinematic_grid(ctx.config.grid, robot, f"kinematic grid {friction}")
    fronts = [r.X for r in case.pa] + [r.X for r in case.as_runs]  # type: ignore[attr-defined]

    def seeds() -> tuple:
        return _join(grid_points(grid), simulate_points(objective, np.vstack(fronts)))

    settings = {"stage": "reference", "model": ctx.kinematic_settings(robot),
                "grid": grid.metadata["settings"], "fronts": settings_key(jsonable(fronts))}
    label = f"reference {friction} (kinematic)"
    ref = refine_stage(ctx, label, settings, objective, seeds, ctx.settings.refine_kinematic)
    return dense_stage(ctx, f"dense {label}", settings, objective, ref,
                       ctx.settings.dense_kinematic)


def model_reference(ctx: StageContext, friction: str, case: object, store: object,
                    objective: BatchObjective, kinematic: ReferenceFront | None
                    ) -> ReferenceFront:
    """The converged front of the run's model, seeded by every gait the run simulated
    (and by the kinematic reference's optima, when there is one)."""
    pa_fronts = np.vstack([r.X for r in case.pa])  # type: ignore[attr-defined]
    # The kinematic optimum at each target (not every point of its front, thousands of gaits):
    # the models agree to about 0.1 %, so these start the searches next to the model's optimum.
    kinematic_optima = (np.array([r.x for r in kinematic.passes[-1]]) if kinematic is not None
                        else np.zeros((0, 3)))

    def seeds() -> tuple:  # the run's own gaits, whatever else the store holds
        extra = simulate_points(objective, np.vstack([pa_fronts, kinematic_optima]))
        simulated = case.as_gaits.copy()  # type: ignore[attr-defined]
        simulated.record(*extra)
        return _join(grid_points(case.grid), simulated.arrays(), extra)  # type: ignore[attr-defined]

    settings = {"stage": "reference", "model": store.settings,  # type: ignore[attr-defined]
                "grid": case.grid.metadata["settings"],  # type: ignore[attr-defined]
                "as": [settings_key(jsonable(r.X)) for r in case.as_runs],  # type: ignore[attr-defined]
                "pa": settings_key(jsonable(pa_fronts)),
                "kinematic": settings_key(jsonable(kinematic_optima))}
    backend = ctx.config.backend  # type: ignore[attr-defined]
    label = f"reference {friction} ({backend})"
    ref = refine_stage(ctx, label, settings, objective, seeds, ctx.settings.refine_model)
    # The perfect-tracking front's optimal points re-simulated: the models agree closely,
    # so these start the model's front near its optimum between the targets.
    optima = (np.array([r.x for r in kinematic.optima()]) if kinematic is not None
              else np.zeros((0, 3)))

    def extra() -> tuple:
        return simulate_points(objective, optima)

    settings = {**settings, "kinematic_optima": settings_key(jsonable(optima))}
    return dense_stage(ctx, f"dense {label}", settings, objective, ref,
                       ctx.settings.dense_model, extra)


def study_stage(ctx: StageContext, friction: str, grid: GridData) -> dict:
    """Every cycle of the parametrization study for several seeds (surrogate fronts)."""
    cfg = ctx.config
    s = ctx.settings
    label = f"study {friction} ({len(s.study_seeds)} seeds)"
    settings = {"stage": "study-seeds", "grid": grid.metadata["settings"],
                "method": cfg.surrogate_method, "pop0": cfg.study_pop0,  # type: ignore[attr-defined]
                "gen0": cfg.study_gen0, "cycles": cfg.study_max_cycles,  # type: ignore[attr-defined]
                "seeds": list(s.study_seeds), "v_max": cfg.v_max,  # type: ignore[attr-defined]
                "space": dataclasses.asdict(ctx.space)}
    cycles = cfg.study_max_cycles  # type: ignore[attr-defined]

    def compute() -> dict:  # one seed per process: pymoo's Python holds the GIL
        work = functools.partial(study_job, axes=grid.spec.axes, objectives=grid.objectives(),
                                 method=cfg.surrogate_method, pop0=cfg.study_pop0,  # type: ignore[attr-defined]
                                 gen0=cfg.study_gen0, cycles=cycles, v_max=cfg.v_max,  # type: ignore[attr-defined]
                                 space=ctx.space)
        runs = parallel_map(work, list(s.study_seeds), cores(ctx.nthread))
        out = []
        for k in range(1, cycles + 1):
            out.append({"cycle": k, "pop_size": k * cfg.study_pop0, "n_gen": k * cfg.study_gen0,  # type: ignore[attr-defined]
                        "evaluations": runs[0][k - 1][0],
                        "fronts": [r[k - 1][1:] for r in runs]})
        ctx.report(label, cycles, cycles)
        return {"seeds": list(s.study_seeds), "cycles": out}

    return ctx.stage("study-seeds", label, settings, compute, cycles)


def omega_stage(ctx: StageContext, friction: str, kinematic: ReferenceFront) -> dict:
    """Least power at fixed speed and fixed omega over (alpha, beta), kinematic model."""
    s = ctx.settings
    robot = ctx.config.robot_for(friction)  # type: ignore[attr-defined]
    objective = kinematic_objective(robot, ground=ctx.kinematic_ground, nthread=ctx.nthread)
    lo, hi = ctx.space.omega
    omegas = np.arange(lo, hi + 1e-9, s.omega_step)
    speeds = kinematic.speed.max() * np.linspace(0.1, 0.9, s.omega_speeds)
    found = [r for r in kinematic.passes[-1] if np.isfinite(r.target)]
    label = f"omega profile {friction} (kinematic)"
    settings = {"stage": "omega", "model": ctx.kinematic_settings(robot),
                "reference": settings_key(jsonable(kinematic.X)), "omegas": omegas.tolist(),
                "speeds": speeds.tolist(), "refine": dataclasses.asdict(s.refine_kinematic),
                "space": dataclasses.asdict(ctx.space)}

    def compute() -> dict:
        searches = []
        for v in speeds:
            start = min(found, key=lambda r: abs(r.speed - v)).x
            for w in omegas:
                searches.append(search(np.array([start[0], start[1], w]), float(v), ctx.space,
                                       s.refine_kinematic, free=(True, True, False)))
        results = run_lockstep(objective, searches, on_round=lambda *a: ctx.report(label, 1, 0))
        grid = np.array([[r.power, r.speed, r.x[0], r.x[1]] for r in results])
        return {"speeds": speeds.tolist(), "omegas": omegas.tolist(),
                "power": grid[:, 0].reshape(len(speeds), -1).tolist(),
                "speed": grid[:, 1].reshape(len(speeds), -1).tolist(),
                "alpha": grid[:, 2].reshape(len(speeds), -1).tolist(),
                "beta": grid[:, 3].reshape(len(speeds), -1).tolist()}

    return ctx.stage("omega", label, settings, compute)


def robot_job(robot: Robot, spec: object, refine_settings: RefineSettings, space: SearchSpace,
              ground: str, cache: Path) -> dict:
    """The kinematic reference front of ``robot`` from its grid (a worker's stage)."""
    grid = compute_grid(spec, robot, cache_dir=cache, backend="kinematic", ground=ground,
                        nthread=1)
    objective = kinematic_objective(robot, ground=ground, nthread=1)
    rounds = [0]

    def on_round(live: int, gaits: int) -> None:
        rounds[0] += 1

    ref = refine(objective, grid_points(grid), space=space, settings=refine_settings,
                 on_round=on_round)
    return {**reference_to_dict(ref), "rounds": rounds[0]}


def robot_stages(ctx: StageContext, frictions: Sequence[str]
                 ) -> dict[str, dict[int, ReferenceFront]]:
    """The kinematic reference fronts of the same robot with each of ``robot_links`` links.

    One stage per robot and friction case, the ones the cache lacks over the cores (each
    refinement is a sequence of small batches, which threads would not keep busy).
    """
    s = ctx.settings
    spec = budget_mod.grid_spec(s.robot_grid, ctx.space)
    jobs, where = [], []
    for f in frictions:
        for n in s.robot_links:
            robot = dataclasses.replace(ctx.config.robot_for(f), n_links=n)  # type: ignore[attr-defined]
            model = ctx.kinematic_settings(robot)  # the grid's settings, less the grid
            key = {"stage": "reference", "model": model,
                   "grid": jsonable({**model, "grid": dataclasses.asdict(spec)}),
                   "refine": dataclasses.asdict(s.robot_refine), "convergence": CONVERGENCE,
                   "space": dataclasses.asdict(ctx.space)}
            work = functools.partial(robot_job, robot, spec, s.robot_refine, ctx.space,
                                     ctx.kinematic_ground, ctx.cache)
            jobs.append(Job("reference", f"reference {f} n={n} (kinematic)", key, work))
            where.append((f, n))
    out: dict[str, dict[int, ReferenceFront]] = {f: {} for f in frictions}
    for (f, n), stored in zip(where, run_stages(ctx, jobs, cores(ctx.nthread)), strict=True):
        out[f][n] = reference_from_dict(stored)
    return out
