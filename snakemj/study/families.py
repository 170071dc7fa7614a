"""Gait families against the serpenoid: each family's front by one method, the power it saves.

Every family of :mod:`snakemj.physics.families` contains the serpenoid, so its optimal front
can only lie on or below the serpenoid's; how far below is what the serpenoid leaves on
the table. The fronts are compared as references, not as the output of a budget:

* **The joints' range and rate are the serpenoid's.** A family's gait is admitted only
  when its joints stay within what the serpenoid's bounds allow (eq. 24),
  max |phi_j(t)| <= alpha_max and max |phi_j'(t)| <= alpha_max omega_max
  (:func:`joint_peaks`), so a family gains by the shape of its stroke, not by a larger or
  faster one (a 3rd harmonic at omega = 5 rad/s moves the joints as a serpenoid at
  15 rad/s would). Gaits outside are not simulated: :func:`family_objective` returns NaN
  for them, which every search treats as a failed gait.
* **One method for every family** (:func:`family_reference`): NSGA-II read by its archive
  (every gait it simulated), seeded with the serpenoid's reference front written as the
  family's parameters; the epsilon-constraint refinement of
  :func:`snakemj.study.reference.refine` from those seeds; then the densification and
  dense perturbation check of :func:`snakemj.study.optimality.densify`, which ends when no
  perturbed gait lies more than 0.2 % below the front.
* **An independent check** (:func:`cmaes_check`): CMA-ES (the ``cma`` package) on the
  epsilon-constrained problem at a few target speeds, from the front's own gait nearest
  each, must not beat the family's reference by more than 0.2 %. Where it finds gaits
  below the front, :func:`fold_in` joins them and densifies again, and a second CMA-ES
  with new seeds checks the result: the front reported is the folded one, its checks
  both dense checks and both CMA-ES runs.

:func:`savings` reads the result: the power saved at matched speed, 1 - P_family(v) /
P_serpenoid(v), with each front interpolated as the indicators interpolate fronts.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
from collections.abc import Callable

import numpy as np

from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluators import Evaluator
from snakemj.engine.setup import Setup
from snakemj.params import ParameterError, SearchSpace
from snakemj.physics.families import GaitFamily
from snakemj.physics.gait import joint_reference
from snakemj.study.indicators import reference_power
from snakemj.study.lockstep import BatchObjective
from snakemj.study.optimality import DensifySettings, DenseFront, densify, envelope
from snakemj.study.optimize import run_nsga2
from snakemj.study.reference import ReferenceFront, RefineSettings, refine, union_front

PEAK_SAMPLES = 64  # samples per cycle of the joint angles when their peak is sought
LIMIT_SLACK = 1e-9  # relative: the serpenoid at alpha_max itself is admitted
Front = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(X (M, P) a family's parameters, power (M,) W, speed (M,) m/s)."""


def joint_peaks(fam: GaitFamily, params: np.ndarray, n_links: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """max over joints and a cycle of |phi_j(t)| (rad) and of |phi_j'(t)| (rad/s), each (B,).

    Sampled ``PEAK_SAMPLES`` times a cycle: for one harmonic (serpenoid, taper, fourier1)
    within 1 - cos(pi / 64) (1.2e-3 relative) of the true peaks, never above them.
    """
    w = fam.waveforms(params, n_links)
    t = (2 * np.pi / w[:, 2])[:, None] * np.arange(PEAK_SAMPLES)[None, :] / PEAK_SAMPLES
    phi, phi_dot, _ = joint_reference(w, t, n_links)
    return np.abs(phi).max(axis=(1, 2)), np.abs(phi_dot).max(axis=(1, 2))


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """The joints' largest angle and rate a family's gait may reach."""

    angle: float  # rad
    rate: float  # rad/s

    @classmethod
    def of(cls, space: SearchSpace) -> "JointLimits":
        """What the serpenoid's bounds allow: alpha_max and alpha_max omega_max."""
        return cls(float(space.upper[0]), float(space.upper[0] * space.upper[2]))

    def admits(self, fam: GaitFamily, params: np.ndarray, n_links: int) -> np.ndarray:
        """(B,) True where a gait stays within both limits (1e-9 relative slack)."""
        angle, rate = joint_peaks(fam, params, n_links)
        return ((angle <= self.angle * (1 + LIMIT_SLACK))
                & (rate <= self.rate * (1 + LIMIT_SLACK)))


def family_objective(fam: GaitFamily, setup: Setup, *, limits: JointLimits,
                     nthread: int | None = None,
                     evaluator: Evaluator | None = None) -> BatchObjective:
    """X (B, P) of ``fam`` -> (power W, speed m/s) on ``setup``; NaN beyond the ``limits``.

    Gaits outside the joint limits (:meth:`JointLimits.admits`) are not simulated. The
    others are simulated as their waveforms by ``evaluator`` (a Dask cluster's,
    :mod:`snakemj.engine.evaluators`; None: :func:`~snakemj.engine.evaluate.evaluate` here,
    large batches of a vectorised model split over two threads). Neither changes a number:
    a gait's result does not depend on its batch or where it ran.
    """
    n = setup.robot.n_links
    run = evaluate if evaluator is None else evaluator
    vectorised = setup.backend_class.vectorised
    split = nthread != 1 and vectorised and (evaluator is None or not evaluator.side_by_side)

    def simulate(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e = run(W, setup=setup, nthread=1 if vectorised else nthread,
                batch_size=256 if vectorised else None)
        return e.power, e.speed

    def objective(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = fam.check(X)
        power, speed = np.full(len(X), np.nan), np.full(len(X), np.nan)
        ok = np.flatnonzero(limits.admits(fam, X, n))
        if not ok.size:
            return power, speed
        W = fam.waveforms(X[ok], n)
        if not split or ok.size < 64:
            parts = [simulate(W)]
        else:
            with concurrent.futures.ThreadPoolExecutor(2) as pool:
                parts = list(pool.map(simulate, np.array_split(W, 2)))
        power[ok] = np.concatenate([p for p, _ in parts])
        speed[ok] = np.concatenate([v for _, v in parts])
        return power, speed

    return objective


class Archive:
    """A batch objective that keeps every gait it simulated (its archive)."""

    def __init__(self, objective: BatchObjective) -> None:
        self.objective = objective
        self.parts: list[Front] = []

    def __call__(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        power, speed = (np.asarray(a, dtype=float) for a in self.objective(X))
        self.parts.append((np.array(X, dtype=float), power, speed))
        return power, speed

    @property
    def n_simulated(self) -> int:
        return int(sum(len(p[1]) for p in self.parts))

    def front(self) -> Front:
        """The non-dominated, forward-moving gaits among all simulated ones."""
        return union_front(*self.parts)


@dataclasses.dataclass(frozen=True)
class FamilySettings:
    """How one family's reference front is found (see the module docstring)."""

    pop_size: int = 48
    n_gen: int = 40
    seed: int = 0
    refine: RefineSettings = RefineSettings(n_targets=32, max_passes=2)
    densify: DensifySettings = DensifySettings()


@dataclasses.dataclass(frozen=True)
class FamilyFront:
    """A family's reference front and how it was found."""

    family: str
    X: np.ndarray  # (M, P) parameters, sorted by speed
    power: np.ndarray  # (M,) W
    speed: np.ndarray  # (M,) m/s
    nsga2_simulated: int  # gaits NSGA-II simulated
    n_simulated: int  # gaits simulated in all (NSGA-II, refinement, densification)
    checks: tuple[dict, ...]  # every densification round's dense check

    @property
    def front(self) -> np.ndarray:
        """(M, 2) [power W, speed m/s]."""
        return np.column_stack([self.power, self.speed])

    @property
    def optimality(self) -> dict:
        """The last dense check: the front's own."""
        return self.checks[-1] if self.checks else {}


def family_reference(objective: BatchObjective, fam: GaitFamily, *,
                     seeds: Front | None = None, settings: FamilySettings = FamilySettings(),
                     on_round: Callable[[int, int], None] | None = None) -> FamilyFront:
    """The reference front of ``fam``: NSGA-II's archive, refined and densified.

    Args:
        objective: X (B, P) of ``fam`` -> (power W, speed m/s), NaN for a failed or
            inadmissible gait (:func:`family_objective`).
        seeds: gaits of ``fam`` already simulated (e.g. the serpenoid's reference written in
            the family's parameters); the fastest ``pop_size`` // 2 of their front, spread in
            speed, start NSGA-II, and all of them seed the refinement.
        settings: NSGA-II's size and seed, the refinement's and the densification's settings.
        on_round: ``on_round(searches running, gaits simulated)`` after each search round.

    Returns:
        The densified front; its last check is its own optimality check.

    Raises:
        ParameterError: if fewer than two forward-moving gaits were found.
    """
    archive = Archive(objective)
    initial = None
    if seeds is not None and len(seeds[2]):
        sX, _, sv = union_front(seeds)
        pick = np.unique(np.linspace(0, len(sv) - 1, min(len(sv), settings.pop_size // 2))
                         .astype(int))
        initial = sX[pick]
    run_nsga2(archive, pop_size=settings.pop_size, n_gen=settings.n_gen, seed=settings.seed,
              space=fam, initial=initial)
    nsga2 = archive.n_simulated
    parts = [archive.front()] + ([seeds] if seeds is not None and len(seeds[2]) else [])
    ref: ReferenceFront = refine(archive, union_front(*parts), space=fam,
                                 settings=settings.refine, on_round=on_round)
    dense: DenseFront = densify(archive, ref, space=fam, settings=settings.densify,
                                on_round=on_round)
    return FamilyFront(family=fam.name, X=dense.X, power=dense.power, speed=dense.speed,
                       nsga2_simulated=nsga2, n_simulated=archive.n_simulated,
                       checks=dense.checks)


def polish(objective: BatchObjective, fam: GaitFamily, front: FamilyFront, *,
           settings: DensifySettings, extra: Front | None = None) -> FamilyFront:
    """``front`` joined with ``extra`` and densified further where its own check failed.

    ``extra``: gaits of the family already simulated, e.g. the reported fronts of the
    families it contains, in its parameters; joined to the front they only lower it, so a
    check it passed still holds. Where the check failed, the rounds start from the joined
    points (their speeds count as optimal points) and check with seeds from
    ``settings.check.seed`` on, which the front's own checks did not use; the last check is
    the polished front's own.
    """
    points = (front.X, front.power, front.speed)
    if extra is not None and len(extra[2]):
        points = union_front(points, extra)
    if not front.checks or front.optimality.get("passed"):
        return dataclasses.replace(front, X=points[0], power=points[1], speed=points[2])
    ref = ReferenceFront(X=points[0], power=points[1], speed=points[2], targets=np.zeros(0),
                         passes=((),), moves=(), converged=False, n_simulated=0)
    dense = densify(objective, ref, space=fam, settings=settings, extra=points)
    # Densification prunes points above the chord of close neighbours, and the monotone
    # interpolation between those neighbours can pass above a pruned point: ``extra`` is
    # joined again, so that the front keeps every point of the fronts it contains.
    X, P, v = (dense.X, dense.power, dense.speed) if extra is None or not len(extra[2]) else \
        union_front((dense.X, dense.power, dense.speed), extra)
    return FamilyFront(family=front.family, X=X, power=P, speed=v,
                       nsga2_simulated=front.nsga2_simulated,
                       n_simulated=front.n_simulated + dense.n_simulated - len(points[2]),
                       checks=front.checks + dense.checks)


def fold_in(objective: BatchObjective, fam: GaitFamily, front: FamilyFront,
            found: list[dict], *, settings: DensifySettings,
            extra: Front | None = None) -> FamilyFront:
    """``front`` joined with the gaits another search found below it, and densified from them.

    ``found``: records of :func:`cmaes_check` (``x``, ``power``, ``speed``,
    ``excess_pct``); those below the front (``excess_pct`` < 0) are joined, and where there
    are any, or where the front's own dense check failed, the densification and dense check
    of :func:`snakemj.study.optimality.densify` run again from the joined points, with the
    check's seeds from ``settings.check.seed`` on. A gait found below the front shows that
    the front's basin at that speed is not the best one; densifying from it carries the
    better basin to the neighbouring speeds. ``extra`` (the final fronts of the families
    ``fam`` contains, in its parameters) is joined before and after. Every join is the
    :func:`~snakemj.study.optimality.envelope` of its parts: a point above the chord of
    close lower neighbours from another part is dropped, and the front's interpolation lies
    at or below every gait joined. The last check is the folded front's own; without gaits
    below a front that passed its own check, the envelope of ``front`` and ``extra`` is
    returned with its checks unchanged.
    """
    gaits = _below(found)
    points = (front.X, front.power, front.speed)
    parts = [points] + ([extra] if extra is not None and len(extra[2]) else [])
    if gaits is None and front.optimality.get("passed", True):
        X, P, v = envelope(*parts, span=settings.prune_span)
        return dataclasses.replace(front, X=X, power=P, speed=v)
    if gaits is not None:
        parts.append(gaits)
    joined = envelope(*parts, span=settings.prune_span)
    ref = ReferenceFront(X=joined[0], power=joined[1], speed=joined[2], targets=np.zeros(0),
                         passes=((),), moves=(), converged=False, n_simulated=0)
    dense = densify(objective, ref, space=fam, settings=settings, extra=joined)
    X, P, v = envelope((dense.X, dense.power, dense.speed), *parts, span=settings.prune_span)
    return FamilyFront(family=front.family, X=X, power=P, speed=v,
                       nsga2_simulated=front.nsga2_simulated,
                       n_simulated=front.n_simulated + dense.n_simulated - len(joined[2]),
                       checks=front.checks + dense.checks)


def _below(found: list[dict]) -> Front | None:
    """The gaits of CMA-ES records that lie below the front they were checked against."""
    below = [r for r in found if r.get("x") is not None and r["excess_pct"] < 0.0]
    if not below:
        return None
    return (np.array([r["x"] for r in below], dtype=float),
            np.array([r["power"] for r in below], dtype=float),
            np.array([r["speed"] for r in below], dtype=float))


def join_found(front: FamilyFront, found: list[dict], *, extra: Front | None = None,
               span: float = DensifySettings().prune_span) -> FamilyFront:
    """The envelope of ``front``, the gaits of ``found`` below it and ``extra``; nothing simulated.

    The front a study reports lies at or below every gait its searches found, so that its
    savings read the best gait any of them found at each speed
    (:func:`~snakemj.study.optimality.envelope`, pruned over ``span`` in log speed); its
    checks are ``front``'s.
    """
    parts = [(front.X, front.power, front.speed)]
    parts += [p for p in (_below(found), extra) if p is not None and len(p[2])]
    X, P, v = envelope(*parts, span=span)
    return dataclasses.replace(front, X=X, power=P, speed=v)


def _front_power(front: np.ndarray, speed: np.ndarray) -> np.ndarray:
    return reference_power(np.asarray(front, dtype=float), np.asarray(speed, dtype=float))


def savings(serpenoid: np.ndarray, family: np.ndarray, *,
            fractions: tuple[float, ...] = (0.25, 0.5, 0.75),
            window: tuple[float, float] = (0.10, 0.99), points: int = 200) -> dict:
    """The power a family saves over the serpenoid at matched speed, and its top speed.

    Args:
        serpenoid: (M, 2) the serpenoid's front [power W, speed m/s].
        family: (K, 2) the family's front, likewise.
        fractions: speeds, as fractions of the serpenoid's top speed, to report at.
        window: the speeds the median is taken over, fractions of that top speed.
        points: speeds in the window, spread evenly in log v.

    Returns:
        ``saved_median_pct``, ``saved_max_pct``, ``saved_min_pct`` (over the window),
        ``saved_at`` {fraction: %}, ``top_speed`` (m/s, each front's),
        ``top_speed_gain_pct``; saved is 100 (1 - P_family(v) / P_serpenoid(v)), each front
        interpolated between its points. ``above_at_serpenoid_optima_pct``: the most the
        family's front lies above the serpenoid's own points in the window, %.
    """
    top_s, top_f = float(serpenoid[:, 1].max()), float(family[:, 1].max())
    v = np.geomspace(window[0] * top_s, window[1] * top_s, points)
    saved = 100.0 * (1.0 - _front_power(family, v) / _front_power(serpenoid, v))
    at = np.array(fractions) * top_s
    saved_at = 100.0 * (1.0 - _front_power(family, at) / _front_power(serpenoid, at))
    finite = saved[np.isfinite(saved)]
    # At the serpenoid's own optima, where its front is a simulated gait and not an
    # interpolation: a family containing it lies at most its check's tolerance above.
    inside = (serpenoid[:, 1] >= window[0] * top_s) & (serpenoid[:, 1] <= window[1] * top_s)
    above = 100.0 * (_front_power(family, serpenoid[inside, 1]) / serpenoid[inside, 0] - 1.0)
    above = above[np.isfinite(above)]
    return {
        "above_at_serpenoid_optima_pct": float(above.max()) if above.size else math.nan,
        "saved_median_pct": float(np.median(finite)) if finite.size else math.nan,
        "saved_max_pct": float(finite.max()) if finite.size else math.nan,
        "saved_min_pct": float(finite.min()) if finite.size else math.nan,
        "saved_at": {f"{f:g}": float(s) for f, s in zip(fractions, saved_at)},
        "top_speed": {"serpenoid": top_s, "family": top_f},
        "top_speed_gain_pct": 100.0 * (top_f / top_s - 1.0),
    }


# How cmaes_check scales its step and generations with the variables (in its stages' keys).
CMAES_FORM = "sigma0 sqrt(3/P), iterations P/3"


@dataclasses.dataclass(frozen=True)
class CmaesSettings:
    """CMA-ES on the epsilon-constrained problem (see :func:`cmaes_check`)."""

    fractions: tuple[float, ...] = (0.25, 0.5, 0.75)  # target speeds, of the top speed
    sigma0: float = 0.05  # initial step in the unit box, for 3 variables (scaled by sqrt(3 / P))
    popsize: int = 16
    iterations: int = 60  # generations for 3 variables (scaled by P / 3)
    penalty: float = 10.0  # weight of (1 - v / v*)^2 against P / P_front(v)
    window: float = 0.05  # a gait counts for its target within this relative speed
    seed: int = 1


def cmaes_check(objective: BatchObjective, fam: GaitFamily, front: Front, *,
                settings: CmaesSettings = CmaesSettings()) -> list[dict]:
    """CMA-ES against a family's front at a few target speeds: does it find less power?

    At each target v* (a fraction of the front's top speed) CMA-ES minimises
    P / P_front(v) + penalty (1 - v / v*)^2, the gait's power over the front's at the gait's
    own speed, kept near v*, in the unit box of the family's bounds from the front's gait
    nearest v*, with the initial step ``sigma0`` sqrt(3 / P) for P variables (the same
    length of a step in the box as for the serpenoid's three) and ``iterations`` P / 3
    generations; the searches run side by side, one batch per generation. A search that finds P / P_front(v) < 1 has found a gait
    below the front.

    Returns:
        One record per target: ``fraction``, ``target`` m/s, ``excess_pct`` (100 (P /
        P_front(v) - 1) of the best gait within ``window`` of v*: negative where CMA-ES
        beat the front), its ``power`` W, ``speed`` m/s and ``x``, and ``simulated``.

    Raises:
        ImportError: without the ``cma`` package (``pip install "snakemj[cma]"``).
    """
    try:
        import cma
    except ImportError:
        raise ImportError('cmaes_check needs the cma package: pip install "snakemj[cma]"'
                          ) from None
    X, P, v = front
    ref = np.column_stack([P, v])
    lo, span = np.asarray(fam.lower, float), np.asarray(fam.upper - fam.lower, float)
    targets = np.array(settings.fractions) * float(v.max())
    strategies, best = [], []
    for k, t in enumerate(targets):
        x0 = np.clip((X[int(np.argmin(np.abs(v - t)))] - lo) / span, 0.0, 1.0)
        strategies.append(cma.CMAEvolutionStrategy(
            x0, settings.sigma0 * math.sqrt(3.0 / fam.n_var),
            {"bounds": [0.0, 1.0], "popsize": settings.popsize,
                                  "seed": settings.seed + k, "verbose": -9}))
        best.append((math.inf, math.nan, math.nan, None))
    simulated = 0
    # CMA-ES learns its covariance in about P^2 / popsize generations: more for more variables.
    for _ in range(math.ceil(settings.iterations * fam.n_var / 3)):
        asks = [np.array(es.ask()) for es in strategies]
        power, speed = objective(lo + np.vstack(asks) * span)
        simulated += len(power)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = power / _front_power(ref, speed)
        start = 0
        for k, (es, U) in enumerate(zip(strategies, asks)):
            r, s = ratio[start:start + len(U)], speed[start:start + len(U)]
            p = power[start:start + len(U)]
            start += len(U)
            f = r + settings.penalty * (1.0 - s / targets[k]) ** 2
            es.tell(list(U), list(np.where(np.isfinite(f), f, 1e6)))
            near = np.flatnonzero(np.isfinite(r) & (np.abs(s / targets[k] - 1.0)
                                                    <= settings.window))
            if near.size and r[near].min() < best[k][0]:
                j = near[np.argmin(r[near])]
                best[k] = (float(r[j]), float(p[j]), float(s[j]), lo + U[j] * span)
    return [{"fraction": f, "target": float(t), "excess_pct": 100.0 * (r - 1.0),
             "power": p, "speed": s, "x": None if x is None else x.tolist(),
             "simulated": simulated}
            for f, t, (r, p, s, x) in zip(settings.fractions, targets, best)]


CMAES_TOL_PCT = 0.2  # a CMA-ES gait beats a front when it is more than this % below it


def cmaes_passed(rows: list[dict], tol_pct: float = CMAES_TOL_PCT) -> bool:
    """Whether no record of :func:`cmaes_check` lies more than ``tol_pct`` % below its front."""
    return all(not (r["excess_pct"] < -tol_pct) for r in rows)


def embed_front(fam: GaitFamily, front: Front, n_links: int) -> np.ndarray:
    """The serpenoid gaits (M, 3) of a front as ``fam``'s parameters (M, P)."""
    X = np.asarray(front[0], dtype=float)
    if X.shape[1] != 3:
        raise ParameterError(f"a serpenoid front has 3 columns, got {X.shape[1]}")
    return fam.from_serpenoid(X, n_links)
