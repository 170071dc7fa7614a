"""NSGA-II over the gait variables (report sections 3, 4.1, 5.1 and 5.3).

The problem is eq. 26: minimise (P_in, v_max - v_x) over (alpha, beta, omega) within the
bounds of eq. 24. Any objective with the batch signature
``objective(X (B, 3)) -> (power W (B,), speed m/s (B,))`` can be optimised: the surrogate,
the simulation, or an analytic test function. pymoo evaluates whole populations, so the
objective is called once per generation.

Operators (section 5.1, with how pymoo 0.6.2 reads each setting):

* SBX with p_c = 0.9, eta_c = 20: ``SBX(prob=0.9, eta=20)``; ``prob`` is per mating pair,
  and each variable of a crossed pair is recombined with pymoo's default probability 0.5,
  as in Deb's C implementation.
* Polynomial mutation with p_m = 1/3 per variable, eta_m = 20: in pymoo 0.6.2
  ``PM(prob=...)`` is the probability that an *individual* is mutated at all (default 0.9)
  and ``prob_var`` the per-variable probability (default min(0.5, 1/n_var)). p_m = 1/n_d
  is per variable, so ``PM(prob=1.0, prob_var=1/3, eta=20)``.
* Binary tournament on domination, then crowding distance (pymoo's NSGA2 default), and
  rank-and-crowding survival of parents and children together.

Failed gaits (NaN or infinite power or speed) get one inequality constraint violated
(G = 1), which Deb's constrained domination ranks behind every feasible gait, and both
objectives set to ``FAILED_PENALTY`` so that they lose under plain domination too. They
never appear in a returned front.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.problem import Problem
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM
from pymoo.optimize import minimize

from snakemj.params import ParameterError, SearchSpace, require_int
from snakemj.study.metrics import FrontMetrics, default_ref_point, front_metrics
from snakemj.study.pareto import front_indices

Objective = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

V_MAX = 7.5  # m/s, eq. 26 offset; the report's value for every case (section 5.1)
FAILED_PENALTY = 1.0e9  # W and m/s, both objectives of a failed gait
P_CROSSOVER = 0.9  # per mating pair (section 5.1)
ETA_CROSSOVER = 20.0
P_MUTATION_VAR = 1.0 / 3.0  # per variable, 1/n_d (section 5.1)
ETA_MUTATION = 20.0
DEFAULT_SPACE = SearchSpace()  # the report's bounds (eq. 24); frozen, safe to share


class GaitProblem(Problem):
    """Eq. 26 as a pymoo problem: n_var = 3, n_obj = 2, one constraint marking failures.

    F = (P_in W, v_max - v_x m/s); G = 1 for a failed gait, 0 otherwise. The raw power
    and speed are also stored on each individual as ``"power"`` and ``"speed"``.

    Attributes:
        objective: The batch objective X (B, 3) -> (power W (B,), speed m/s (B,)).
        v_max: Speed offset of eq. 26, m/s.
        n_evaluations: Gaits evaluated so far (rows passed to the objective).
        n_calls: Calls of the objective so far.
    """

    def __init__(
        self, objective: Objective, *, v_max: float = V_MAX, space: SearchSpace = DEFAULT_SPACE
    ) -> None:
        """Wrap a batch objective.

        Args:
            objective: X (B, 3) [alpha rad, beta rad, omega rad/s] -> (power W (B,),
                speed m/s (B,)), NaN for a failed gait.
            v_max: Offset of eq. 26, m/s; speeds above it give a negative second objective,
                which is harmless for minimisation.
            space: Bounds of the variables (eq. 24), or a gait family
                (:mod:`snakemj.physics.families`): its ``lower`` and ``upper`` set n_var.

        Raises:
            ParameterError: if objective is not callable or v_max is not finite.
        """
        if not callable(objective):
            raise ParameterError(f"objective must be callable, got {objective!r}")
        if not np.isfinite(v_max):
            raise ParameterError(f"v_max must be finite, got {v_max!r}")
        super().__init__(n_var=len(space.lower), n_obj=2, n_ieq_constr=1, xl=space.lower,
                         xu=space.upper)
        self.objective = objective
        self.v_max = float(v_max)
        self.n_evaluations = 0
        self.n_calls = 0

    def _evaluate(self, x: np.ndarray, out: dict, *args: object, **kwargs: object) -> None:
        x = np.asarray(x, dtype=float)
        result = self.objective(x)
        if not (isinstance(result, tuple) and len(result) == 2):
            raise ParameterError("objective must return a tuple (power, speed)")
        power, speed = (np.asarray(r, dtype=float) for r in result)
        if power.shape != (len(x),) or speed.shape != (len(x),):
            raise ParameterError(
                f"objective returned shapes {power.shape} and {speed.shape} for {len(x)} gaits; "
                f"expected ({len(x)},) each"
            )
        self.n_calls += 1
        self.n_evaluations += len(x)
        failed = ~(np.isfinite(power) & np.isfinite(speed))
        F = np.column_stack([power, self.v_max - speed])
        F[failed] = FAILED_PENALTY
        out["F"] = F
        out["G"] = failed.astype(float)[:, None]
        out["power"] = power
        out["speed"] = speed


@dataclasses.dataclass(frozen=True)
class OptimizationResult:
    """The final non-dominated set of one NSGA-II run, sorted by speed."""

    X: np.ndarray  # (N, 3): alpha rad, beta rad, omega rad/s
    power: np.ndarray  # (N,), W
    speed: np.ndarray  # (N,), m/s
    n_evaluations: int  # gaits passed to the objective
    n_calls: int  # objective calls (one per generation)
    n_failed: int  # failed gaits in the final population
    seed: int
    pop_size: int
    n_gen: int
    v_max: float  # m/s

    @property
    def front(self) -> np.ndarray:
        """(N, 2) [power W, speed m/s], the layout the metrics take."""
        return np.column_stack([self.power, self.speed])


def nsga2_algorithm(pop_size: int, *, n_var: int = 3,
                    initial: np.ndarray | None = None, seed: int = 0) -> NSGA2:
    """NSGA-II with the report's operators (see the module docstring).

    The mutation's per-variable probability is 1 / n_var (the report's 1/3 for three).

    Args:
        pop_size: Population size N (>= 2).
        n_var: Number of variables.
        initial: (K, n_var) gaits to start from (K <= N), the rest of the first
            population drawn uniformly from ``bounds`` by ``seed``; None: pymoo's random
            sampling.
        seed: Seed of that draw.

    Returns:
        An unconfigured pymoo NSGA2 instance.

    Raises:
        ParameterError: if pop_size is not an integer >= 2.
    """
    pop_size = require_int("pop_size", pop_size, minimum=2)
    options = {} if initial is None else {"sampling": initial}
    return NSGA2(
        pop_size=pop_size,
        crossover=SBX(prob=P_CROSSOVER, eta=ETA_CROSSOVER),
        mutation=PM(prob=1.0, prob_var=P_MUTATION_VAR if n_var == 3 else 1.0 / n_var,
                    eta=ETA_MUTATION),
        eliminate_duplicates=True,
        **options,
    )


def run_nsga2(
    objective: Objective,
    *,
    pop_size: int,
    n_gen: int,
    seed: int,
    v_max: float = V_MAX,
    space: SearchSpace = DEFAULT_SPACE,
    callback: Callable[[object], None] | None = None,
    initial: np.ndarray | None = None,
) -> OptimizationResult:
    """Run NSGA-II on eq. 26 and return the final population's non-dominated set.

    The first generation is the random initial population, so a run evaluates
    pop_size * n_gen gaits in n_gen objective calls (pymoo's duplicate elimination
    refills every offspring batch to pop_size; only if it fails after 100 matings
    can a generation be smaller). The returned set is the non-dominated, successful
    subset of the final population, duplicates in (power, speed) kept once.

    Args:
        objective: X (B, 3) [alpha rad, beta rad, omega rad/s] -> (power W (B,),
            speed m/s (B,)), NaN for a failed gait.
        pop_size: Population size N (>= 2).
        n_gen: Generations including the initial one (>= 1).
        seed: Seed of pymoo's random generator; the same seed gives the same front.
        v_max: Offset of eq. 26, m/s.
        space: Bounds of the variables (eq. 24), or a gait family
            (:mod:`snakemj.physics.families`) whose parameters are then the variables.
        callback: Called with the pymoo algorithm after every generation.
        initial: (K, n_var) gaits in the first population (K <= pop_size; the rest
            uniform in the bounds, drawn by ``seed``); None: pymoo's random sampling.

    Returns:
        The front with its design variables, sorted by increasing speed, and counts.

    Raises:
        ParameterError: on invalid sizes, seed or objective output.
    """
    n_gen = require_int("n_gen", n_gen, minimum=1)
    seed = require_int("seed", seed, minimum=0)
    problem = GaitProblem(objective, v_max=v_max, space=space)
    # pymoo 0.6.2 calls algorithm.callback unconditionally: pass one only when given.
    options = {} if callback is None else {"callback": callback}
    start = None if initial is None else _first_population(initial, space, pop_size, seed)
    algorithm = nsga2_algorithm(pop_size, n_var=problem.n_var, initial=start)
    res = minimize(problem, algorithm, ("n_gen", n_gen), seed=seed, verbose=False, **options)
    pop = res.algorithm.pop
    X = np.asarray(pop.get("X"), dtype=float)
    power = np.asarray(pop.get("power"), dtype=float).reshape(-1)
    speed = np.asarray(pop.get("speed"), dtype=float).reshape(-1)
    idx = front_indices(power, speed)  # drops NaN (failed) gaits
    return OptimizationResult(
        X=X[idx],
        power=power[idx],
        speed=speed[idx],
        n_evaluations=problem.n_evaluations,
        n_calls=problem.n_calls,
        n_failed=int(np.sum(~(np.isfinite(power) & np.isfinite(speed)))),
        seed=seed,
        pop_size=int(pop_size),
        n_gen=n_gen,
        v_max=float(v_max),
    )


def _first_population(initial: np.ndarray, space: SearchSpace, pop_size: int,
                      seed: int) -> np.ndarray:
    """``initial`` clipped into the bounds, topped up with uniform gaits to ``pop_size``.

    Raises:
        ParameterError: for more initial gaits than ``pop_size`` or the wrong width.
    """
    lo, hi = np.asarray(space.lower, float), np.asarray(space.upper, float)
    X = np.asarray(initial, dtype=float).reshape(-1, len(lo))
    if len(X) > pop_size:
        raise ParameterError(f"initial holds {len(X)} gaits, more than pop_size {pop_size}")
    rng = np.random.default_rng(seed)
    fill = lo + rng.random((pop_size - len(X), len(lo))) * (hi - lo)
    return np.vstack([np.clip(X, lo, hi), fill])


@dataclasses.dataclass(frozen=True)
class StudyCycle:
    """One cycle k of the parametrization study (section 5.3)."""

    cycle: int  # k = 1, 2, ...
    pop_size: int  # k * pop0
    n_gen: int  # k * gen0
    metrics: FrontMetrics
    mse_change_percent: float  # 100 |MSE_k - MSE_(k-1)| / MSE_(k-1); NaN for k = 1
    n_evaluations: int
    converged: bool  # True on the cycle where the change fell below tol
    result: OptimizationResult


def _relative_change(previous: float, current: float) -> float:
    if np.isnan(previous) or np.isnan(current):
        return float("nan")
    if previous == 0.0:
        return 0.0 if current == 0.0 else float("inf")
    return abs(current - previous) / previous


def parametrization_study(
    objective: Objective,
    known_front: np.ndarray,
    *,
    pop0: int = 12,
    gen0: int = 20,
    tol: float = 0.05,
    seed: int,
    max_cycles: int = 10,
    v_max: float = V_MAX,
    space: SearchSpace = DEFAULT_SPACE,
    ref_point: np.ndarray | None = None,
    progress: Callable[[StudyCycle], None] | None = None,
) -> list[StudyCycle]:
    """Grow population and generations until MSE settles (section 5.3).

    Cycle k runs NSGA-II with pop_size = k * pop0 and n_gen = k * gen0 (the report adds
    N_o = 12 and n_gen,o = 20 per cycle) and computes the metrics against the known
    front. The change in MSE of cycle k >= 2 is the relative change between consecutive
    cycles, |MSE_k - MSE_(k-1)| / MSE_(k-1) (0 if both are 0, infinite if only the
    previous one is); the study stops at the first cycle where it is below ``tol``
    ("If the change in MSE in two consecutive iterations is greater than 5 %, ... [grow].
    Otherwise the process is terminated."), and that cycle's pop_size and n_gen are the
    recommended settings (the report's 48 and 80 at k = 4). A NaN MSE (no current point
    inside the known speed range) never stops the study. Every cycle uses the same
    seed, so cycles differ only by their sizes.

    Args:
        objective: The batch objective, as for :func:`run_nsga2`.
        known_front: Known front, shape (M, 2) [power W, speed m/s].
        pop0: Population increment N_o (>= 2).
        gen0: Generation increment n_gen,o (>= 1).
        tol: Threshold on the relative change in MSE (fraction, 0.05 = 5 %).
        seed: Seed of every NSGA-II run.
        max_cycles: Cycles at most; reaching it without convergence returns all cycles
            with ``converged`` False.
        v_max: Offset of eq. 26, m/s.
        space: Bounds of the variables (eq. 24).
        ref_point: Hypervolume reference (power W, speed m/s); by default
            :func:`snakemj.study.metrics.default_ref_point` of the known front.
        progress: Called with each StudyCycle as soon as it is complete.

    Returns:
        The cycles in order; the last one is the converged one if any converged.

    Raises:
        ParameterError: on invalid sizes, tolerance, seed, known front or objective output.
    """
    pop0 = require_int("pop0", pop0, minimum=2)
    gen0 = require_int("gen0", gen0, minimum=1)
    max_cycles = require_int("max_cycles", max_cycles, minimum=1)
    if not (np.isfinite(tol) and tol > 0.0):
        raise ParameterError(f"tol must be a positive fraction, got {tol!r}")
    known_front = np.asarray(known_front, dtype=float)
    ref = default_ref_point(known_front) if ref_point is None else np.asarray(ref_point, float)
    cycles: list[StudyCycle] = []
    for k in range(1, max_cycles + 1):
        result = run_nsga2(
            objective, pop_size=k * pop0, n_gen=k * gen0, seed=seed, v_max=v_max, space=space
        )
        metrics = front_metrics(result.front, known_front, ref_point=ref)
        change = _relative_change(cycles[-1].metrics.mse, metrics.mse) if cycles else float("nan")
        cycle = StudyCycle(
            cycle=k,
            pop_size=k * pop0,
            n_gen=k * gen0,
            metrics=metrics,
            mse_change_percent=100.0 * change,
            n_evaluations=result.n_evaluations,
            converged=bool(change < tol),
            result=result,
        )
        cycles.append(cycle)
        if progress is not None:
            progress(cycle)
        if cycle.converged:
            break
    return cycles
