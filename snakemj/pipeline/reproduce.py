"""The report's whole pipeline (sections 4-5, Table 1) as library functions returning data.

For each friction case (sliding, rolling):

1. ``grid``: the graphical method, every gait of the grid through :func:`evaluate`
   (:mod:`snakemj.study.grid`); its non-dominated set is the 'known' front.
2. ``pa``: NSGA-II (population 100, 250 generations) on the cubic surrogate of the grid
   (the report's polynomial approximation, PA), one run per seed.
3. ``study``: the parametrization study of section 5.3 on the surrogate (start at 12 and
   20, add 12 and 20 per cycle until the change in MSE is below 5 %).
4. ``as``: NSGA-II on the actual simulation (AS), one whole population per
   :func:`evaluate` call, population 48 and 80 generations (or the study's sizes), one run
   per seed. Every simulated gait is memoised on disk (:class:`EvaluationStore`), so a
   resumed run replays the finished generations of the same seed without simulating.
5. ``compare``: the same grid with a second backend (the analytic eq. 4 model, or the
   perfect-tracking kinematic model), and its front against MuJoCo's.

Then :func:`~snakemj.pipeline.summary.summarise` computes the metrics (MSE, DI, S of eqs. 27-29, hypervolume, IGD)
of PA and AS against the known front, the slopes d(omega)/d(v_x) along each front, the
alpha and beta ranges along them, the spread over seeds and the evaluation counts.

Every stage is cached in ``<out>/cache`` under a hash of its settings, written
atomically, so a second run with the same settings only reads files, and an interrupted
run resumes: grids chunk by chunk, NSGA-II on the simulation generation by generation.
Grid, PA and study run case by case, then AS and the comparison for every case, so that
the first case's surrogate results exist before the second case's grid is computed.
Nothing here prints; progress is reported through a callback.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluators import Evaluator
from snakemj.engine.machine import MachineMeter
from snakemj.engine.setup import Setup
from snakemj.physics.native import kernel_form
from snakemj.pipeline.cache import (
    EvaluationStore,
    Progress,
    RunRecord,
    StageTiming,
    cached_stage,
    cycle_from_dict,
    cycle_to_dict,
    result_from_dict,
    result_to_dict,
)
from snakemj.pipeline.config import (  # the pipeline's settings and results, imported from here
    QUICK_GRID,
    ArchiveFront,
    REPORT,
    CaseResult,
    ReproduceConfig,
    ReproduceResult,
)
from snakemj.pipeline.coulomb import coulomb_stages, summarise_coulomb
from snakemj.pipeline.parallel import Job, pa_job, run_stages, surrogate_objective
from snakemj.pipeline.reference_study import StageContext, cores
from snakemj.pipeline.reference_summary import reference_stages, summarise_reference
from snakemj.pipeline.summary import design_ranges, summarise
from snakemj.study.grid import (
    GridData,
    GridFront,
    atomic_write_text,
    compute_grid,
    known_front,
    settings_dict,
    settings_key,
)
from snakemj.study.optimize import OptimizationResult, parametrization_study, run_nsga2
from snakemj.study.pareto import front_indices
from snakemj.study.surrogate import CubicSurrogate

__all__ = ["QUICK_GRID", "REPORT", "CaseResult", "EvaluationStore", "ReproduceConfig",
           "ReproduceResult", "design_ranges", "reproduce", "simulation_objective",
           "summarise"]


def simulation_objective(
    config: ReproduceConfig,
    friction: str,
    store: EvaluationStore,
    *,
    nthread: int | None = None,
    on_call: Callable[[int], None] | None = None,
    evaluator: Evaluator | None = None,
) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The AS objective: X (B, 3) -> (power W, speed m/s), one :func:`evaluate` call per batch.

    Gaits already in ``store`` are not simulated again; new results are added and the
    store is saved after every call. Unstable gaits give NaN (a failed gait to NSGA-II).
    The new gaits of a call are one batch, simulated by ``evaluator`` (None: this process),
    which gives the same numbers wherever it runs the batch.
    """
    robot = config.robot_for(friction)
    run = evaluate if evaluator is None else evaluator

    def objective(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.asarray(X, dtype=float)
        power, speed, hit = store.lookup(X)
        if not hit.all():
            # Duplicates inside one population are simulated once.
            missing = np.unique(np.round(X[~hit], EvaluationStore._DECIMALS), axis=0)
            result = run(missing, robot, backend=config.backend, ground=config.ground,
                         controller=config.controller, sim=config.sim, nthread=nthread,
                         batch_size=max(len(missing), 1))
            store.add(missing, result.power, result.speed, result.status)
            store.save()
            power, speed, _ = store.lookup(X)
        if on_call is not None:
            on_call(len(X))
        return power, speed

    return objective

def reproduce(
    config: ReproduceConfig,
    out_dir: str | os.PathLike,
    *,
    nthread: int | None = None,
    chunk_size: int | None = None,
    progress: Progress | None = None,
    evaluator: Evaluator | None = None,
) -> ReproduceResult:
    """Run (or resume, or reread) the whole pipeline.

    Args:
        config: All settings.
        out_dir: Output folder; the caches go to ``<out_dir>/cache``.
        nthread: MuJoCo rollout threads and worker processes (default: all cores); does not
            change results.
        chunk_size: Grid gaits per batch and per stored update (default: per backend,
            see :func:`~snakemj.study.grid.compute_grid`).
        progress: ``progress(label, advance, total)`` after each unit of work (grid gaits,
            generations, study cycles, simulated populations).
        evaluator: Where the run's model is simulated: the grids, NSGA-II on the
            simulation, the model's reference fronts and the coulomb ground's cross-evaluation
            (:func:`snakemj.engine.evaluators.evaluator_for`; None: this process). The
            perfect-tracking reference stages and everything on the surrogate run here.
            The numbers are the same bit for bit.

    Returns:
        The per-case data, the wall time per stage and the summary.

    Raises:
        ParameterError: on invalid settings.
    """
    cache = Path(out_dir) / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    ctx = StageContext(config=config, cache=cache, timings={},
                       report=progress or (lambda label, advance, total: None), nthread=nthread,
                       evaluator=evaluator)
    t_start = time.perf_counter()
    machine = MachineMeter()
    # Case-major up to the study, so that one case's surrogate results exist before the
    # next case's grid (hours on two cores) is computed.
    surrogate_parts = {f: _surrogate_stages(ctx, f, chunk_size) for f in config.frictions}
    stores: dict[str, EvaluationStore] = {}
    cases = {}
    for f in config.frictions:
        grid, known, filled, pa, study = surrogate_parts[f]
        as_runs, stores[f], as_gaits, as_archives = _as_stages(ctx, f, study)
        cases[f] = CaseResult(
            friction=f, grid=grid, known=known, surrogate_filled=filled, pa=pa, study=study,
            as_runs=as_runs, as_simulated=len(as_gaits), compare_grid=None, compare_known=None,
            as_gaits=as_gaits, as_archives=as_archives)
    if config.compare_backend is not None:
        for f in config.frictions:
            compare = _grid_stage(ctx, f, config.compare_backend, chunk_size,
                                  prefix="compare grid")
            cases[f] = dataclasses.replace(cases[f], compare_grid=compare,
                                           compare_known=known_front(compare))
    references, robots, coulomb = None, None, None
    if config.reference.enabled:
        def objective_for(f: str) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
            return simulation_objective(config, f, stores[f], nthread=nthread,
                                        evaluator=evaluator)

        references, robots = reference_stages(ctx, cases, stores, objective_for)
        if Setup(backend=config.backend, ground=config.ground).coulomb:
            coulomb = coulomb_stages(ctx, references, objective_for)
    summary = _summary(ctx, cases, references, robots, coulomb, t_start, machine)
    return ReproduceResult(config=config, cases=cases, timings=ctx.timings, summary=summary,
                           cache_dir=cache, references=references, robots=robots, coulomb=coulomb)


def _surrogate_stages(ctx: StageContext, f: str, chunk_size: int | None
                      ) -> tuple[GridData, GridFront, int, tuple, tuple]:
    """The grid of one case, its front, and PA and the study on its surrogate.

    Returns:
        (grid, known front, nodes the surrogate filled, PA results, study cycles).
    """
    config, report = ctx.config, ctx.report
    space = config.grid.extent  # NSGA-II searches the box the surrogate covers
    grid = _grid_stage(ctx, f, config.backend, chunk_size)
    known = known_front(grid)
    surrogate = CubicSurrogate(grid.spec.axes, grid.objectives(),
                               method=config.surrogate_method, nan_policy="nearest")
    objective = surrogate_objective(surrogate)
    grid_key = grid.metadata["settings"]
    jobs = []
    for seed in config.pa_seeds:
        settings = {"stage": "pa", "grid": grid_key, "method": config.surrogate_method,
                    "pop": config.pa_pop, "gen": config.pa_gen, "seed": seed,
                    "v_max": config.v_max, "space": dataclasses.asdict(space)}
        work = functools.partial(pa_job, grid.spec.axes, grid.objectives(),
                                 method=config.surrogate_method, pop=config.pa_pop,
                                 gen=config.pa_gen, seed=seed, v_max=config.v_max, space=space)
        jobs.append(Job("pa", f"PA {f} seed {seed}", settings, work, config.pa_gen))
    # The seeds over the cores, one process each: pymoo's Python holds the GIL.
    pa = [result_from_dict(d) for d in run_stages(ctx, jobs, cores(ctx.nthread))]
    label = f"study {f}"
    settings = {"stage": "study", "grid": grid_key, "method": config.surrogate_method,
                "pop0": config.study_pop0, "gen0": config.study_gen0,
                "tol": config.study_tol, "max_cycles": config.study_max_cycles,
                "seed": config.study_seed, "v_max": config.v_max,
                "space": dataclasses.asdict(space)}

    def run_study() -> dict:
        cycles = parametrization_study(
            objective, known.front, pop0=config.study_pop0, gen0=config.study_gen0,
            tol=config.study_tol, seed=config.study_seed, max_cycles=config.study_max_cycles,
            v_max=config.v_max, space=space,
            progress=lambda c: report(label, 1, config.study_max_cycles))
        return {"cycles": [cycle_to_dict(c) for c in cycles]}

    stored = cached_stage(ctx.cache, "study", settings, run_study, ctx.timings, label, report,
                          config.study_max_cycles)
    study = tuple(cycle_from_dict(c) for c in stored["cycles"])
    return grid, known, surrogate.n_filled, tuple(pa), study


def _as_stages(ctx: StageContext, f: str, study: tuple
               ) -> tuple[tuple[OptimizationResult, ...], EvaluationStore, RunRecord,
                          tuple[ArchiveFront, ...]]:
    """NSGA-II on the simulation, one run per seed, over one store of simulated gaits.

    Returns:
        The runs, the store, the gaits the runs simulated (:func:`_as_record`), and each
        run's archive front: the non-dominated set of every gait that run simulated.
    """
    config, report = ctx.config, ctx.report
    space = config.grid.extent
    pop, gen = config.as_pop, config.as_gen
    if config.as_from_study:
        pop, gen = study[-1].pop_size, study[-1].n_gen
    eval_settings = _eval_settings(config, f)
    store = EvaluationStore(
        ctx.cache / f"evals-{config.backend}-{f}-{settings_key(eval_settings)}.npz",
        eval_settings)
    runs = []
    for seed in config.as_seeds:
        label = f"AS {f} seed {seed}"
        settings = {"stage": "as", "evaluation": eval_settings, "pop": pop, "gen": gen,
                    "seed": seed, "v_max": config.v_max, "space": dataclasses.asdict(space)}

        def run_as(seed=seed, label=label) -> dict:
            objective = simulation_objective(config, f, store, nthread=ctx.nthread,
                                             on_call=lambda n: report(label, 1, gen),
                                             evaluator=ctx.evaluator)
            res = run_nsga2(objective, pop_size=pop, n_gen=gen, seed=seed,
                            v_max=config.v_max, space=space)
            return result_to_dict(res)

        runs.append(result_from_dict(cached_stage(ctx.cache, "as", settings, run_as,
                                                  ctx.timings, label, report, gen)))
    settings = {"stage": "as-gaits", "evaluation": eval_settings, "pop": pop, "gen": gen,
                "seeds": list(config.as_seeds), "v_max": config.v_max,
                "space": dataclasses.asdict(space)}
    gaits = cached_stage(ctx.cache, "as-gaits", settings,
                         lambda: _as_record(config, f, store, pop, gen, space, ctx).to_dict(),
                         ctx.timings, f"AS {f} gaits", report, 1)

    def archives() -> dict:
        out = []
        for seed in config.as_seeds:
            X, P, v = _as_record(config, f, store, pop, gen, space, ctx, seeds=(seed,)).arrays()
            idx = front_indices(P, v)
            out.append({"seed": seed, "X": X[idx].tolist(), "power": P[idx].tolist(),
                        "speed": v[idx].tolist(), "simulated": int(len(P))})
        return {"archives": out}

    stored = cached_stage(ctx.cache, "as-archive", {**settings, "stage": "as-archive"},
                          archives, ctx.timings, f"AS {f} archives", report, 1)
    return (tuple(runs), store, RunRecord.from_dict(gaits),
            tuple(ArchiveFront.from_dict(a) for a in stored["archives"]))


def _as_record(config: ReproduceConfig, f: str, store: EvaluationStore, pop: int, gen: int,
               space, ctx: StageContext, seeds: tuple[int, ...] | None = None) -> RunRecord:
    """The gaits the AS runs simulated, from replaying them on the store.

    NSGA-II with the same seed and the same values makes the same calls, and every value
    is in the store (a missing one is simulated again, to the same value), so the replay
    costs the optimiser's own time and gives the run's gaits whatever else the store holds.
    """
    objective = simulation_objective(config, f, store, nthread=ctx.nthread,
                                     evaluator=ctx.evaluator)
    record = RunRecord()

    def recording(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        power, speed = objective(X)
        record.record(X, power, speed)
        return power, speed

    for seed in config.as_seeds if seeds is None else seeds:
        run_nsga2(recording, pop_size=pop, n_gen=gen, seed=seed, v_max=config.v_max, space=space)
    return record


def _summary(ctx: StageContext, cases: Mapping[str, CaseResult], references, robots, coulomb,
             t_start: float, machine: MachineMeter) -> dict:
    """The summary with the reference (and Coulomb friction) entries, the timings and the machine."""
    t0 = time.perf_counter()
    summary = dict(summarise(ctx.config, cases))
    if references is not None:
        extra = summarise_reference(ctx.config, cases, references, robots)
        for f, entries in extra["cases"].items():
            summary["cases"][f].update(entries)
        summary["robots"] = extra["robots"]
    if coulomb is not None:
        for f, entry in summarise_coulomb(ctx.config, references, coulomb).items():
            summary["cases"][f]["coulomb"] = entry
    timings = ctx.timings
    timings["analysis"] = StageTiming(time.perf_counter() - t0, time.perf_counter() - t0, False)
    timings["total"] = StageTiming(time.perf_counter() - t_start,
                                   sum(t.computed_seconds for t in timings.values()),
                                   all(t.cached for t in timings.values()))
    summary["orbit_kernel"] = kernel_form()  # compiled or numpy: they differ in the last bits
    summary["wall_time_s"] = {k: dataclasses.asdict(v) for k, v in timings.items()}
    summary["machine"] = machine.read()  # this run: CPU used, host's steal share
    summary["machine_when_computed"] = _machine_when_computed(ctx.cache, timings,
                                                              summary["machine"])
    return summary


def _machine_when_computed(cache: Path, timings: Mapping[str, StageTiming],
                           machine: dict) -> dict | None:
    """The machine figures of the last run that computed a stage (this one, if it did).

    Stored beside the stages, so that a rerun that only reads the cache still reports
    what the computation cost and how much of the host it got; None if unknown.
    """
    path = cache / "machine_when_computed.json"
    stages = [name for name, t in timings.items()
              if name not in ("analysis", "total") and not t.cached]
    if stages:
        record = {**machine, "stages": stages}
        atomic_write_text(path, json.dumps(record, indent=1))
        return record
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _eval_settings(config: ReproduceConfig, friction: str) -> dict:
    robot = config.robot_for(friction)
    settings = settings_dict(config.grid, robot, backend=config.backend, ground=config.ground,
                             controller=config.controller, sim=config.sim)
    settings.pop("grid")
    return settings


def _grid_stage(ctx: StageContext, friction: str, backend: str, chunk_size: int | None,
                prefix: str = "grid") -> GridData:
    """The grid of one case and backend, simulated by the run's evaluator."""
    config, report = ctx.config, ctx.report
    label = f"{prefix} {friction} ({backend})"
    total = config.grid.size
    t0 = time.perf_counter()
    report(label, 0, total)
    data = compute_grid(config.grid, config.robot_for(friction), cache_dir=ctx.cache,
                        backend=backend, ground=config.ground, controller=config.controller,
                        sim=config.sim, nthread=ctx.nthread, chunk_size=chunk_size,
                        progress=lambda n: report(label, n, total), evaluator=ctx.evaluator)
    seconds = time.perf_counter() - t0
    computed = float(data.metadata.get("compute_seconds", seconds))
    ctx.timings[label] = StageTiming(seconds, computed, cached=seconds < 0.5 * computed)
    return data
