"""Independent stages over the cores: NSGA-II on a surrogate runs in worker processes.

NSGA-II on the cubic surrogate (PA, the parametrization study, the budget study's PA on each
grid) spends its time in pymoo's own Python, which the GIL keeps on one core however the
objective is split. Those stages are independent of each other, so :func:`run_stages` gives
the ones the cache lacks to a pool of processes (started by ``spawn``) and stores each result
as it arrives, in the order of the stages (on an interruption, every stage a worker has
finished or is finishing is stored before the interruption goes on); a stage computed in a
worker is the stage computed here (NSGA-II is seeded, the surrogate and the perfect-tracking model are deterministic and a
gait's value does not depend on its batch), and the tests check it.

A job is a module-level function and its arguments (picklable): :func:`pa_job` (NSGA-II on a
surrogate, its front optionally re-simulated on the perfect-tracking model) and
:func:`study_job` (the parametrization study's cycles for one seed).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import time
from collections.abc import Callable, Sequence

import numpy as np

from snakemj.engine.evaluate import evaluate
from snakemj.params import Robot, SearchSpace
from snakemj.pipeline.cache import (
    Computed,
    cached_stage,
    result_to_dict,
    stage_is_cached,
)
from snakemj.study.optimize import run_nsga2
from snakemj.study.surrogate import CubicSurrogate


@dataclasses.dataclass(frozen=True)
class Job:
    """One cached stage: its cache name, label, settings and work (picklable, -> dict)."""

    name: str
    label: str
    settings: dict
    work: Callable[[], dict]
    total: int = 1  # progress units of the stage


def run_stages(ctx, jobs: Sequence[Job], workers: int) -> list[dict]:
    """Every job's result: from the cache, or computed over ``workers`` processes and stored.

    Args:
        ctx: a :class:`~snakemj.pipeline.reference_study.StageContext` (cache, timings, report).
        jobs: the stages, in the order their results are stored and returned.
        workers: processes at most; 1 (or a single stage to compute) computes here.
    """
    missing = [j for j in jobs if not stage_is_cached(ctx.cache, j.name, j.settings)]
    workers = min(int(workers), len(missing))

    def stage(job: Job, compute: Callable[[], dict | Computed]) -> dict:
        return cached_stage(ctx.cache, job.name, job.settings, compute, ctx.timings, job.label,
                            ctx.report, job.total)

    if workers < 2:
        return [stage(j, j.work) for j in jobs]
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
        futures = {id(j): pool.submit(_timed, j.work) for j in missing}
        out: list[dict] = []
        try:
            for j in jobs:
                f = futures.get(id(j))
                out.append(stage(j, j.work if f is None else (lambda f=f: Computed(*f.result()))))
                futures.pop(id(j), None)  # stored
            return out
        except BaseException:  # interrupted: keep what the workers finish, start nothing new
            pool.shutdown(wait=True, cancel_futures=True)
            for j in jobs:
                f = futures.get(id(j))
                if f is not None and f.done() and not f.cancelled() and f.exception() is None:
                    stage(j, lambda f=f: Computed(*f.result()))
            raise


def _timed(work: Callable[[], dict]) -> tuple[dict, float]:
    t0 = time.perf_counter()
    result = work()
    return result, time.perf_counter() - t0


def surrogate_objective(surrogate: CubicSurrogate) -> Callable:
    """A surrogate as NSGA-II's objective: X (B, 3) -> (power W (B,), speed m/s (B,))."""
    def objective(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        values = surrogate(X)
        return values[:, 0], values[:, 1]

    return objective


def _surrogate(axes: tuple, objectives: np.ndarray, method: str) -> Callable:
    return surrogate_objective(CubicSurrogate(axes, objectives, method=method,
                                              nan_policy="nearest"))


def pa_job(axes: tuple, objectives: np.ndarray, *, method: str, pop: int, gen: int, seed: int,
           v_max: float, space: SearchSpace, robot: Robot | None = None,
           ground: str = "viscous") -> dict:
    """NSGA-II on the cubic surrogate of a grid; with ``robot``, its front re-simulated.

    Args:
        axes: the grid's (alpha, beta, omega) nodes (rad, rad, rad/s). objectives: the grid's
            (power W, speed m/s) per node, as :meth:`~snakemj.study.grid.GridData.objectives`.
        robot, ground: the perfect-tracking model that re-simulates the front, or None.

    Returns:
        Without ``robot``, :func:`~snakemj.pipeline.cache.result_to_dict` of the run; with it,
        the front's ``X``, ``predicted_power``, ``predicted_speed``, ``power`` and ``speed``.
    """
    res = run_nsga2(_surrogate(axes, objectives, method), pop_size=pop, n_gen=gen, seed=seed,
                    v_max=v_max, space=space)
    if robot is None:
        return result_to_dict(res)
    X = np.asarray(res.X, dtype=float).reshape(-1, 3)
    if len(X):
        e = evaluate(X, robot, backend="kinematic", ground=ground, batch_size=256)
        P, v = np.asarray(e.power, dtype=float), np.asarray(e.speed, dtype=float)
    else:
        P = v = np.zeros(0)
    return {"X": X.tolist(), "predicted_power": res.power.tolist(),
            "predicted_speed": res.speed.tolist(), "power": P.tolist(), "speed": v.tolist()}


def study_job(seed: int, *, axes: tuple, objectives: np.ndarray, method: str, pop0: int,
              gen0: int, cycles: int, v_max: float, space: SearchSpace) -> list[list]:
    """The study's cycles 1..``cycles`` for one seed: per cycle [evaluations, power, speed]."""
    objective = _surrogate(axes, objectives, method)
    out = []
    for k in range(1, cycles + 1):
        r = run_nsga2(objective, pop_size=k * pop0, n_gen=k * gen0, seed=seed, v_max=v_max,
                      space=space)
        out.append([r.n_evaluations, r.power.tolist(), r.speed.tolist()])
    return out


def parallel_map(work: Callable, items: Sequence, workers: int) -> list:
    """``[work(x) for x in items]`` over ``workers`` processes (``spawn``), in order."""
    workers = min(int(workers), len(items))
    if workers < 2:
        return [work(x) for x in items]
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
        return list(pool.map(work, items))
