"""Front error against simulations spent: grids, NSGA-II and the surrogate (PA).

The report's question is whether NSGA-II on the simulation finds the front as accurately
as the graphical method with fewer simulations. Answering it needs error curves, not one
point each:

* **grids** of increasing resolution (:data:`BUDGET_GRIDS`): a grid of N gaits costs N
  simulations; its error is its front's against the reference;
* **NSGA-II** on the simulation: one run per seed records, after every generation, the
  front of its population and the values of the gaits it simulated, so a run of ``n_gen``
  generations of ``pop_size`` gives its error at every budget ``pop_size * g`` in two
  readouts: ``population`` (the non-dominated set of the population, at most ``pop_size``
  points, as the report reads NSGA-II) and ``archive`` (the non-dominated set of every gait
  the run has simulated so far, as a grid is read); runs of all seeds advance together, one batch of
  simulations per generation (pymoo's ask and tell, each run with its own seeded random
  generator, so every run is the run :func:`snakemj.study.optimize.run_nsga2` makes alone);
* **PA**: NSGA-II on the cubic surrogate of each grid, its front re-simulated; its cost is
  its grid (plus the re-simulated front).

Every curve point is a median with its interquartile band over seeds.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
from collections.abc import Callable, Sequence

import numpy as np

from snakemj.params import ParameterError, SearchSpace
from snakemj.study.grid import GridSpec
from snakemj.study.lockstep import BatchObjective
from snakemj.study.optimize import V_MAX, GaitProblem, nsga2_algorithm
from snakemj.study.pareto import front_indices

BUDGET_GRIDS: tuple[tuple[int, int, int], ...] = (
    (4, 4, 4), (6, 6, 4), (8, 8, 5), (12, 12, 6), (16, 16, 8), (22, 22, 8), (30, 30, 10),
    (40, 40, 14), (60, 60, 20),
)
"""Nodes (alpha, beta, omega) of the grids of the budget study: 64 to 72000 gaits; 30 x 30 x
10 is the report's, 22 x 22 x 8 (3872) about the cost of its NSGA-II run (3840)."""


def grid_spec(nodes: tuple[int, int, int], space: SearchSpace = SearchSpace()) -> GridSpec:
    """The grid with ``nodes`` (alpha, beta, omega) evenly spread over the bounds, ends included.

    Raises:
        ParameterError: if an axis has fewer than 4 nodes (the cubic surrogate's least).
    """
    na, nb, nw = (int(n) for n in nodes)
    if min(na, nb, nw) < 4:
        raise ParameterError(f"every axis needs at least 4 nodes, got {nodes!r}")
    return GridSpec(alpha_step_deg=np.ptp(space.alpha_deg) / (na - 1),
                    beta_step_deg=np.ptp(space.beta_deg) / (nb - 1),
                    omega_step=np.ptp(space.omega) / (nw - 1), space=space)


READOUTS = ("population", "archive")
"""How an NSGA-II run is read: its population's front, or the front of every gait it simulated."""


@dataclasses.dataclass(frozen=True)
class Generation:
    """One generation of a run: its population's front and the gaits it simulated."""

    evaluations: int  # gaits simulated by the run so far
    power: np.ndarray  # (M,) W, the population's front, sorted by speed
    speed: np.ndarray  # (M,) m/s
    simulated: np.ndarray  # (B, 2) [power W, speed m/s] of this generation's gaits, NaN failed

    @property
    def front(self) -> np.ndarray:
        """(M, 2) [power W, speed m/s]."""
        return np.column_stack([self.power, self.speed])


def archive_front(simulated: Sequence[np.ndarray]) -> np.ndarray:
    """The non-dominated set of every gait simulated in the given generations, (M, 2).

    Args:
        simulated: Per generation, (B, 2) [power W, speed m/s] (NaN for a failed gait).

    Returns:
        (M, 2) [P W, v m/s] sorted by speed; empty when no gait succeeded.
    """
    parts = [np.asarray(s, dtype=float).reshape(-1, 2) for s in simulated]
    F = np.vstack(parts) if parts else np.zeros((0, 2))
    F = F[np.isfinite(F).all(axis=1)]
    if not len(F):
        return np.zeros((0, 2))
    idx = front_indices(F[:, 0], F[:, 1])
    return F[idx]


class _Answers:
    """The objective a run's GaitProblem sees: this generation's values, looked up by gait."""

    def __init__(self) -> None:
        self.table: dict[bytes, tuple[float, float]] = {}

    def __call__(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        values = np.array([self.table[np.asarray(x, dtype=float).tobytes()] for x in X])
        return values[:, 0], values[:, 1]


def nsga2_histories(
    objective: BatchObjective,
    *,
    seeds: Sequence[int],
    pop_size: int,
    n_gen: int,
    v_max: float = V_MAX,
    space: SearchSpace = SearchSpace(),
    on_generation: Callable[[int], None] | None = None,
) -> list[list[Generation]]:
    """Run NSGA-II once per seed, all seeds together, recording every generation's front.

    Args:
        objective: X (B, 3) -> (power W (B,), speed m/s (B,)), NaN for a failed gait;
            called once per generation with every run's offspring stacked in seed order.
        seeds: One run per seed.
        pop_size: Population size.
        n_gen: Generations per run, the initial one included.
        v_max: Offset of eq. 26, m/s.
        space: Bounds (eq. 24).
        on_generation: Called with the generation number after each generation.

    Returns:
        Per seed, the n_gen generations (population fronts without failed gaits, and the
        gaits each generation simulated).

    Raises:
        ParameterError: on invalid sizes or seeds.
    """
    runs = []
    for seed in seeds:
        answers = _Answers()
        problem = GaitProblem(answers, v_max=v_max, space=space)
        algorithm = nsga2_algorithm(pop_size)
        algorithm.setup(problem, termination=("n_gen", n_gen), seed=int(seed), verbose=False)
        runs.append((algorithm, problem, answers))
    histories: list[list[Generation]] = [[] for _ in runs]
    generation = 0
    while any(a.has_next() for a, _, _ in runs):
        live = [i for i, (a, _, _) in enumerate(runs) if a.has_next()]
        offspring = [runs[i][0].ask() for i in live]
        X = np.vstack([np.asarray(o.get("X"), dtype=float) for o in offspring])
        power, speed = (np.asarray(a, dtype=float) for a in objective(X))
        start = 0
        for i, pop in zip(live, offspring, strict=True):
            algorithm, problem, answers = runs[i]
            rows = np.asarray(pop.get("X"), dtype=float)
            stop = start + len(rows)
            answers.table = {x.tobytes(): (p, v) for x, p, v in
                             zip(rows, power[start:stop], speed[start:stop], strict=True)}
            start = stop
            algorithm.evaluator.eval(problem, pop, algorithm=algorithm)
            algorithm.tell(infills=pop)
            histories[i].append(_generation(algorithm, problem, np.column_stack(
                [power[stop - len(rows):stop], speed[stop - len(rows):stop]])))
        generation += 1
        if on_generation is not None:
            on_generation(generation)
    return histories


def nsga2_histories_parallel(
    make_objective: Callable[[], BatchObjective],
    *,
    seeds: Sequence[int],
    workers: int,
    on_generation: Callable[[int], None] | None = None,
    **options,
) -> list[list[Generation]]:
    """:func:`nsga2_histories` with the seeds split over ``workers`` processes.

    The seeds are cut into ``workers`` consecutive groups; the first runs in this process
    (and reports ``on_generation``), each other in a process of its own started by
    ``spawn``. A run sees the same offspring and the same values as in one process (a
    gait's value does not depend on its batch), so the histories are those of
    :func:`nsga2_histories`, in seed order. The GIL keeps threads from running two
    numpy-bound models at once; processes do.

    Args:
        make_objective: builds the objective in each process; picklable (a module-level
            function or a :func:`functools.partial` of one).
        seeds: One run per seed. workers: processes, this one included (1: no others).
        options: ``pop_size``, ``n_gen`` and the other arguments of :func:`nsga2_histories`.
    """
    groups = [list(g) for g in np.array_split(np.asarray(seeds, dtype=int),
                                              max(1, min(int(workers), len(seeds)))) if g.size]
    if len(groups) == 1:
        return nsga2_histories(make_objective(), seeds=seeds, on_generation=on_generation,
                               **options)
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(len(groups) - 1, mp_context=context) as pool:
        others = [pool.submit(_histories_of, make_objective, g, options) for g in groups[1:]]
        first = nsga2_histories(make_objective(), seeds=groups[0], on_generation=on_generation,
                                **options)
        return first + [h for f in others for h in f.result()]


def _histories_of(make_objective: Callable[[], BatchObjective], seeds: list[int],
                  options: dict) -> list[list[Generation]]:
    return nsga2_histories(make_objective(), seeds=seeds, **options)


def _generation(algorithm: object, problem: GaitProblem, simulated: np.ndarray) -> Generation:
    pop = algorithm.pop  # type: ignore[attr-defined]
    power = np.asarray(pop.get("power"), dtype=float).reshape(-1)
    speed = np.asarray(pop.get("speed"), dtype=float).reshape(-1)
    idx = front_indices(power, speed)
    return Generation(evaluations=problem.n_evaluations, power=power[idx], speed=speed[idx],
                      simulated=simulated)


@dataclasses.dataclass(frozen=True)
class CurvePoint:
    """An error at one budget: median and interquartile band over seeds."""

    evaluations: int
    seeds: int
    median: float
    q25: float
    q75: float


def curve(evaluations: np.ndarray, values: np.ndarray) -> list[CurvePoint]:
    """Median and quartiles over seeds at each budget.

    Args:
        evaluations: (G,) budgets, simulations.
        values: (S, G) the error of S seeds at each budget; NaN where a seed has none.

    Returns:
        One point per budget with at least one finite value.
    """
    values = np.atleast_2d(np.asarray(values, dtype=float))
    out = []
    for g, n in enumerate(np.asarray(evaluations)):
        v = values[:, g][np.isfinite(values[:, g])]
        if v.size:
            q25, med, q75 = np.percentile(v, [25, 50, 75])
            out.append(CurvePoint(int(n), int(v.size), float(med), float(q25), float(q75)))
    return out


def evaluations_to_match(evaluations: np.ndarray, values: np.ndarray, target: float, *,
                         n_boot: int = 2000, seed: int = 0) -> dict:
    """The budget at which the median error over seeds first falls to ``target``.

    The error is "lower is better". The confidence interval (2.5 and 97.5 percentiles) comes
    from resampling the seeds with replacement; a resample whose median never reaches the
    target counts as beyond the largest budget.

    Args:
        evaluations: (G,) increasing budgets.
        values: (S, G) errors per seed and budget.
        target: The error to match, e.g. the 9000-gait grid's.
        n_boot: Bootstrap resamples.
        seed: Seed of the resampling.

    Returns:
        ``{"evaluations": int | None, "ci": [low, high], "reached_share": float}``; None
        where the median never reaches the target, a CI bound None where beyond.
    """
    evaluations = np.asarray(evaluations)
    values = np.atleast_2d(np.asarray(values, dtype=float))

    def first(median: np.ndarray) -> float:
        hit = np.flatnonzero(median <= target)
        return float(evaluations[hit[0]]) if hit.size else np.inf

    point = first(np.nanmedian(values, axis=0))
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(values), size=(n_boot, len(values)))
    boot = np.array([first(np.nanmedian(values[p], axis=0)) for p in picks])
    low, high = np.percentile(boot, [2.5, 97.5])

    def finite(x: float) -> int | None:
        return int(x) if np.isfinite(x) else None

    return {"evaluations": finite(point), "ci": [finite(low), finite(high)],
            "reached_share": float(np.mean(np.isfinite(boot)))}
