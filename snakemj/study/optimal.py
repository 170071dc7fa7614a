"""The energy-optimal gait of any robot: least power at a target speed, the front, the top speed.

:func:`optimal_gait` works in three steps, cheap first:

1. **Coarse grid** on the perfect-tracking (``kinematic``) model, on the Setup's ground:
   ``grid`` = (alpha, beta, omega) nodes spread evenly over the search space (eq. 24),
   under a millisecond a gait.
2. **Perfect-tracking optimum**: one SLSQP search per target (minimise P subject to
   v = v*, or maximise v for the top speed; :func:`snakemj.study.reference.search`), each
   started at the grid front's gait nearest in speed, all run together in batches
   (:func:`snakemj.study.lockstep.run_lockstep`).
3. **Refinement on the chosen model** (skipped when it is the perfect-tracking one): the
   same searches restarted from step 2's gaits on the Setup's backend, which the
   perfect-tracking model approximates within a fraction of a per cent, so that they
   converge in a few iterations.

Each result is then simulated once more on the Setup and its numbers are the ones
returned (so each re-simulates to them). It is checked against the grid: every grid gait
of similar speed (at least as fast as the result, by at most ``GRID_BAND``) is scored on the
chosen model, and if one needs less power the search is restarted from it once; the
least power among them is returned beside the result (``grid_power``).

The cost of transport is the dimensionless P / (M g v), with M = n m the robot's mass and
g = 9.81 m/s^2, although the viscous grounds have no weight: it compares robots of any
size on one scale.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from snakemj.engine.evaluate import evaluate, label_family
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.evaluators import Evaluator
from snakemj.engine.setup import Setup, setup_for
from snakemj.params import (
    GRAVITY,
    Controller,
    ParameterError,
    Robot,
    SearchSpace,
    Simulation,
)
from snakemj.physics.families import GaitFamily
from snakemj.physics.families import family as gait_family
from snakemj.study.families import JointLimits, family_objective
from snakemj.study.lockstep import run_lockstep
from snakemj.study.pareto import front_indices
from snakemj.study.reference import RefineSettings, search, target_speeds

GRID_BAND = 0.05  # relative: grid gaits this much faster than a result at most are 'of similar speed'
SPEED_RTOL = 0.01  # relative: a result further than this from its target speed is 'off_target'
KINEMATIC_SEARCH = RefineSettings(maxiter=60, ctol=1e-5, ftol=1e-6)
MODEL_SEARCH = RefineSettings(maxiter=15)  # restarted next to the optimum: a few iterations


@dataclasses.dataclass(frozen=True)
class OptimalGaits:
    """The optimal gaits found, one per target (a target speed or the top speed).

    Attributes:
        targets: (K,) target speed of each result, m/s (NaN: the top speed).
        evaluation: the K results simulated on the Setup (gaits, power, speed, status).
        cost_of_transport: (K,) P / (M g v), dimensionless (NaN where v <= 0 or unstable).
        grid_power: (K,) least power among the grid gaits of similar speed on the Setup's
            model, W (NaN where there is none: the top speed, or no grid gait that fast).
        status: (K,) the evaluation's status, or ``off_target`` where the speed misses its
            target by more than :data:`SPEED_RTOL`.
        setup: the model the results are for.
        grid: (X (N, 3), power (N,), speed (N,)) of the coarse perfect-tracking grid.
        simulated: gaits simulated on the Setup's model (the final re-simulation included).
    """

    targets: np.ndarray
    evaluation: Evaluation
    cost_of_transport: np.ndarray
    grid_power: np.ndarray
    status: np.ndarray
    setup: Setup
    grid: tuple[np.ndarray, np.ndarray, np.ndarray]
    simulated: int

    def __len__(self) -> int:
        return len(self.targets)

    @property
    def gaits(self) -> np.ndarray:
        """(K, 3) alpha rad, beta rad, omega rad/s."""
        return self.evaluation.gaits

    @property
    def power(self) -> np.ndarray:
        """(K,) mean input power, W."""
        return self.evaluation.power

    @property
    def speed(self) -> np.ndarray:
        """(K,) forward speed, m/s."""
        return self.evaluation.speed

    @property
    def gait_columns(self) -> tuple[str, ...]:
        """The columns of a result's gait: alpha_deg, beta_deg, omega_rad_s for the
        serpenoid, else its family's parameters (:attr:`GaitFamily.columns`)."""
        e = self.evaluation
        return SERPENOID_COLUMNS if e.params is None else tuple(e.param_columns)

    @property
    def columns(self) -> tuple[str, ...]:
        """The keys of :meth:`records`, in order."""
        family = () if self.evaluation.params is None else ("family",)
        return (COLUMNS[:1] + family + self.gait_columns
                + COLUMNS[1 + len(SERPENOID_COLUMNS):])

    def records(self) -> list[dict]:
        """One flat dict per result (angles in degrees), for a table, CSV or JSON."""
        rows = []
        for i in range(len(self)):
            rec = self.evaluation.record(i)
            gait = ({"alpha_deg": rec["alpha_deg"], "beta_deg": rec["beta_deg"],
                     "omega_rad_s": rec["omega"]} if self.evaluation.params is None else
                    {"family": rec["family"], **{k: rec[k] for k in self.gait_columns}})
            rows.append({
                "target_m_s": _finite(self.targets[i]), **gait,
                "power_W": rec["power"],
                "speed_m_s": rec["speed"], "status": str(self.status[i]),
                "cost_of_transport": _finite(self.cost_of_transport[i]),
                "grid_power_W": _finite(self.grid_power[i]),
                "backend": rec["backend"], "ground": rec["ground"],
            })
        return rows


COLUMNS: tuple[str, ...] = ("target_m_s", "alpha_deg", "beta_deg", "omega_rad_s", "power_W",
                            "speed_m_s", "status", "cost_of_transport", "grid_power_W",
                            "backend", "ground")
"""The columns of :meth:`OptimalGaits.records` for the serpenoid, in order."""
SERPENOID_COLUMNS: tuple[str, ...] = ("alpha_deg", "beta_deg", "omega_rad_s")


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def coarse_grid(space: SearchSpace, shape: tuple[int, int, int]) -> np.ndarray:
    """(prod(shape), 3) gaits spread evenly over ``space`` (nodes at both bounds)."""
    axes = [np.linspace(lo, hi, k) for lo, hi, k in zip(space.lower, space.upper, shape)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def optimal_gait(
    speeds: float | Sequence[float] | None = None,
    robot: Robot = Robot(),
    *,
    backend: str = "mujoco",
    ground: str = "contact",
    controller: Controller = Controller(),
    sim: Simulation = Simulation(),
    setup: Setup | None = None,
    front: int = 0,
    top_speed: bool = False,
    space: SearchSpace = SearchSpace(),
    grid: tuple[int, int, int] = (10, 10, 6),
    family: str | GaitFamily | None = None,
    nthread: int | None = None,
    evaluator: Evaluator | None = None,
) -> OptimalGaits:
    """The minimum-power gait at each target speed, and optionally the front and top speed.

    Args:
        speeds: target speeds, m/s (> 0, below the robot's top speed in ``space``).
        robot: the robot, as :func:`evaluate` takes it.
        backend: the model that refines and reports the results, as :func:`evaluate`
            takes it.
        ground: the ground model, as :func:`evaluate` takes it.
        controller: the joint PD gains (gains left out follow the robot,
            :meth:`Controller.fitted`).
        sim: simulation and measurement settings.
        setup: the whole model as one Setup, in place of those arguments.
        front: this many targets spread from slow to the top speed (0: none).
        top_speed: also the fastest gait (the last result, its target NaN).
        space: bounds of the search (eq. 24).
        grid: nodes of the coarse perfect-tracking grid along alpha, beta, omega.
        family: the gait family to optimise (:mod:`snakemj.physics.families`, by name or
            object; None or ``serpenoid``: the serpenoid). Its searches start from the
            serpenoid's perfect-tracking optima written in its parameters, and its gaits
            keep the joints within the serpenoid box's largest angle and rate
            (:class:`~snakemj.study.families.JointLimits`), as in the families study.
        nthread: threads of the simulation (default: all cores).
        evaluator: where the chosen model's gaits are simulated (e.g. a Dask cluster's
            :class:`~snakemj.engine.evaluators.Evaluator`; default this process). The
            perfect-tracking front is always computed here: it is cheap.

    Returns:
        The results, sorted by target (the top speed last).

    Raises:
        ParameterError: for no target asked for, a target speed <= 0 or above the top
            speed the perfect-tracking model reaches in ``space``, an unknown family, or
            bad model arguments.
    """
    setup = setup_for(setup, robot, backend=backend, ground=ground, controller=controller,
                      sim=sim)
    fam = _family(family, setup, space)
    wanted = _targets(speeds, front)
    if not len(wanted) and not front and not top_speed:
        raise ParameterError("ask for at least one target: speeds, front or top_speed")
    cheap = dataclasses.replace(setup, backend="kinematic")
    kinematic = _objective(cheap, nthread)
    X = coarse_grid(space, grid)
    P, v = kinematic(X)
    kin_top = _search_all(kinematic, [X[np.nanargmax(v)]], [np.nan], space, KINEMATIC_SEARCH)[0]
    top = max(kin_top.speed, float(np.nanmax(v)))
    if front:
        wanted = np.unique(np.concatenate([wanted, target_speeds(top, front) * 0.999]))
    _check_targets(wanted, top)
    goals = [*wanted.tolist(), *([np.nan] if top_speed else [])]
    fi = front_indices(P, v)
    fi = fi[v[fi] > 0]
    starts = [X[fi[int(np.argmin(np.abs(v[fi] - t)))]] for t in wanted]
    found = _search_all(kinematic, starts, wanted, space, KINEMATIC_SEARCH)
    starts = [r.x for r in found] + ([kin_top.x] if top_speed else [])
    run = evaluate if evaluator is None else evaluator
    n = setup.robot.n_links
    if fam is None:
        bounds, simulate = space, lambda G: run(G, setup=setup, nthread=nthread)
        chosen, counter = _counting(_objective(setup, nthread, run))
        grid_gaits = X
    else:
        limits = JointLimits.of(space)
        bounds, grid_gaits = fam, fam.from_serpenoid(X, n)
        starts = [r.x for r in _search_all(
            family_objective(fam, cheap, limits=limits, nthread=nthread),
            list(fam.from_serpenoid(np.array(starts), n)), goals, fam, KINEMATIC_SEARCH)]
        chosen, counter = _counting(family_objective(fam, setup, limits=limits,
                                                     nthread=nthread, evaluator=evaluator))

        def simulate(F: np.ndarray) -> Evaluation:
            return label_family(run(fam.waveforms(F, n), setup=setup, nthread=nthread),
                                fam, F)
    if not setup.backend_class.tracks_perfectly:
        starts = [r.x for r in _search_all(chosen, starts, goals, bounds, MODEL_SEARCH)]
    result = simulate(np.array(starts))
    counter[0] += len(starts)
    result, grid_power = _grid_check(result, np.array(goals), (grid_gaits, P, v), chosen,
                                     bounds, simulate=simulate)
    return _assemble(np.array(goals), result, grid_power, setup, (X, P, v),
                     counter[0])


def _family(family: str | GaitFamily | None, setup: Setup, space: SearchSpace
            ) -> GaitFamily | None:
    """The family to optimise; None for the serpenoid (whose searches are the plain ones)."""
    if family is None:
        return None
    fam = family if isinstance(family, GaitFamily) else gait_family(
        family, n_links=setup.robot.n_links, space=space)
    return None if fam.name == "serpenoid" else fam


def _targets(speeds: float | Sequence[float] | None, front: int) -> np.ndarray:
    if isinstance(front, bool) or not isinstance(front, (int, np.integer)) or front < 0:
        raise ParameterError(f"front must be an integer >= 0, got {front!r}")
    if speeds is None:
        return np.zeros(0)
    out = np.atleast_1d(np.asarray(speeds, dtype=float))
    if out.ndim != 1 or not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise ParameterError(f"target speeds must be finite numbers > 0 m/s, got {speeds!r}")
    return np.sort(out)


def _check_targets(wanted: np.ndarray, top: float) -> None:
    if len(wanted) and wanted.max() > top:
        raise ParameterError(f"target speed {wanted.max():g} m/s is above this robot's top "
                             f"speed in the search space ({top:.4g} m/s, perfect tracking): "
                             "ask for a lower speed or widen the search space")


def _objective(setup: Setup, nthread: int | None, run=evaluate):
    def objective(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e = run(np.asarray(X, dtype=float), setup=setup, nthread=nthread)
        return e.power, e.speed
    return objective


def _counting(objective):
    count = [0]

    def counted(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        count[0] += len(X)
        return objective(X)
    return counted, count


def _search_all(objective, starts, goals, space: SearchSpace, settings: RefineSettings):
    searches = [search(np.asarray(x, dtype=float), float(t), space, settings)
                for x, t in zip(starts, goals, strict=True)]
    return run_lockstep(objective, searches)


def _grid_check(result: Evaluation, goals: np.ndarray, grid, chosen, space: SearchSpace, *,
                simulate):
    """Score the grid gaits of similar speed on the chosen model; restart where one is better.

    ``grid``: (gaits in the searched parameters, perfect-tracking power, speed);
    ``simulate``: those parameters (K, P) -> the Evaluation of the results.

    Returns:
        (the results, improved where a grid gait was better, (K,) the grid's least power).
    """
    X, P, v = grid
    near = [np.flatnonzero((v >= t) & (v <= t * (1 + GRID_BAND))) if np.isfinite(t)
            else np.zeros(0, dtype=int) for t in goals]
    union = np.unique(np.concatenate(near)) if near else np.zeros(0, dtype=int)
    grid_power = np.full(len(goals), np.nan)
    if not len(union):
        return result, grid_power
    Pc, vc = chosen(X[union])
    at = {int(j): (p, s) for j, p, s in zip(union, Pc, vc)}
    restarts = {}
    for k, (t, idx) in enumerate(zip(goals, near)):
        similar = [at[int(j)] + (int(j),) for j in idx
                   if np.isfinite(at[int(j)][0]) and at[int(j)][1] >= t]
        if not similar:
            continue
        p, _, j = min(similar)
        grid_power[k] = p
        if not (result.power[k] <= p):
            restarts[k] = X[j]
    if restarts:
        keys = sorted(restarts)
        again = _search_all(chosen, [restarts[k] for k in keys], goals[keys], space,
                            MODEL_SEARCH)
        better = simulate(np.array([r.x for r in again]))
        for n, k in enumerate(keys):
            if better.power[n] < result.power[k] and abs(better.speed[n] / goals[k] - 1) <= SPEED_RTOL:
                result = _replace_row(result, k, better, n)
    return result, grid_power


def _replace_row(result: Evaluation, k: int, other: Evaluation, n: int) -> Evaluation:
    parts = [result.take(np.arange(k)), other.take(np.array([n])),
             result.take(np.arange(k + 1, len(result)))]
    return Evaluation.concatenate(parts)


def _assemble(goals, result: Evaluation, grid_power, setup: Setup, grid, simulated: int
              ) -> OptimalGaits:
    weight = setup.robot.total_mass * GRAVITY
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = np.where(result.speed > 0, result.power / (weight * result.speed), np.nan)
    status = result.status.astype(object)
    finite = np.isfinite(goals)
    with np.errstate(invalid="ignore"):
        off = finite & ~(np.abs(result.speed / np.where(finite, goals, 1.0) - 1) <= SPEED_RTOL)
    status[off & (status != "unstable")] = "off_target"
    return OptimalGaits(targets=goals, evaluation=result, cost_of_transport=cot,
                        grid_power=grid_power, status=status.astype(str), setup=setup,
                        grid=grid, simulated=simulated)
