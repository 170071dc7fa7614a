"""The families study: each gait family's reference front beside the serpenoid's.

For every ground (the viscous law and the ``coulomb`` ground, on the perfect-tracking
model), friction case and family, one stage finds the family's reference front
(:func:`snakemj.study.families.family_reference`), seeded with the fronts of the families
it contains (:data:`snakemj.physics.families.CONTAINS`); a second stage checks it with
CMA-ES at nine speeds; while CMA-ES finds gaits more than 0.2 % below the front or the
front fails its own dense check (and at most ``cmaes_rounds`` times), CMA-ES's gaits are
folded in, the front densified again, and CMA-ES with new seeds checks the folded front.
The last front is the one reported.
The best gaits are re-simulated on MuJoCo. Every stage is cached under the output
folder's ``cache`` by its settings and written atomically, so a second run reads files and
an interrupted one resumes at the stage it was in.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from snakemj.engine.evaluators import Evaluator
from snakemj.engine.setup import Setup
from snakemj.files import jsonable
from snakemj.params import FRICTION_CASES, ParameterError, Robot, SearchSpace
from snakemj.physics.families import CONTAINS, FAMILIES, GaitFamily, convert, family
from snakemj.pipeline.cache import (
    Progress,
    StageTiming,
    cached_stage,
    read_stage,
    stage_is_cached,
)
from snakemj.pipeline.families_validate import validate_fronts
from snakemj.pipeline.parallel import parallel_map
from snakemj.pipeline.reference_study import cores
from snakemj.study.families import (
    CMAES_FORM,
    CmaesSettings,
    FamilyFront,
    FamilySettings,
    JointLimits,
    cmaes_check,
    cmaes_passed,
    family_objective,
    fold_in,
    join_found,
    family_reference,
    polish,
    savings,
)
from snakemj.study.grid import settings_key
from snakemj.study.optimality import CheckSettings, DensifySettings
from snakemj.study.reference import RefineSettings, union_front

GROUNDS: tuple[str, ...] = ("viscous", "coulomb")  # the perfect-tracking model's grounds

# The Coulomb law's perfect-tracking model costs about as much for a batch of 8 gaits as for 128
# (its orbit search steps the batch's longest period at the stiff law's step): there the
# searches take few, large rounds.
VISCOUS_SETTINGS = FamilySettings(
    pop_size=48, n_gen=30, refine=RefineSettings(n_targets=24, max_passes=2),
    densify=DensifySettings(max_gap=0.03, max_rounds=8, max_new=48,
                            check=CheckSettings(samples=3000, centres=64)))
COULOMB_SETTINGS = FamilySettings(
    pop_size=64, n_gen=5, refine=RefineSettings(n_targets=24, max_passes=1, maxiter=6),
    densify=DensifySettings(max_gap=0.05, max_rounds=2, max_new=32,
                            search=RefineSettings(maxiter=6),
                            check=CheckSettings(samples=1200, centres=48)))
# CMA-ES checks each front at nine speeds, 10-90 % of the family's top speed: a front
# can be beaten between the speeds a few targets would test.
CMAES_FRACTIONS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
VISCOUS_CMAES = CmaesSettings(fractions=CMAES_FRACTIONS)
COULOMB_CMAES = CmaesSettings(fractions=CMAES_FRACTIONS, popsize=24, iterations=10)
CMAES_ROUNDS = 3  # CMA-ES runs per front at most, with a fold between each two
# A front whose own check failed is densified further before it is reported (seeds of the
# check from 100 on: none of its earlier checks' samples).
VISCOUS_POLISH = dataclasses.replace(VISCOUS_SETTINGS.densify, max_rounds=4,
                                     check=dataclasses.replace(VISCOUS_SETTINGS.densify.check,
                                                               seed=100))
COULOMB_POLISH = dataclasses.replace(COULOMB_SETTINGS.densify, max_rounds=6, max_new=64,
                                 check=dataclasses.replace(COULOMB_SETTINGS.densify.check, seed=100))
# The densification after CMA-ES's gaits are folded in: the polish's, with check seeds from
# 200 on (none of the earlier checks' samples), and on the coulomb ground at most three rounds.
FOLD_SEED = 200
# Round k's CMA-ES seeds are the first's plus k times this, and the dense-check seeds of
# the fold before it FOLD_SEED plus (k - 1) times this: no round reuses a sample.
ROUND_SEED_OFFSET = 100
FOLD_FORM = "envelope"  # how a fold joins its parts (in the fold stages' keys)


COULOMB_FAMILIES: tuple[str, ...] = ("serpenoid", "taper", "harmonic")


@dataclasses.dataclass(frozen=True)
class FamiliesConfig:
    """What the families study computes (see the module docstring).

    ``families`` lists the families in the order they are computed; each is seeded with
    the fronts of those before it that it contains, so the serpenoid comes first. On the
    coulomb ground only those also in ``coulomb_families`` are studied: each of its searches
    costs far more.
    """

    robot: Robot = Robot()
    space: SearchSpace = SearchSpace()
    frictions: tuple[str, ...] = FRICTION_CASES
    grounds: tuple[str, ...] = GROUNDS
    families: tuple[str, ...] = FAMILIES
    viscous: FamilySettings = VISCOUS_SETTINGS
    coulomb: FamilySettings = COULOMB_SETTINGS
    cmaes: CmaesSettings = VISCOUS_CMAES
    coulomb_cmaes: CmaesSettings = COULOMB_CMAES
    # CMA-ES runs per front at most: while one finds a gait more than 0.2 % below the
    # front, or the front fails its own dense check, CMA-ES's gaits are folded in, the
    # front densified again, and CMA-ES runs again with new seeds.
    cmaes_rounds: int = CMAES_ROUNDS
    polish: DensifySettings = VISCOUS_POLISH
    coulomb_polish: DensifySettings = COULOMB_POLISH
    # On the coulomb ground by default the families of few parameters and no even harmonic
    # (a gait with one costs 2.5-2.9x a serpenoid gait there, measured over whole cycles).
    coulomb_families: tuple[str, ...] = COULOMB_FAMILIES
    validate: bool = True  # the best gaits re-simulated on MuJoCo

    def __post_init__(self) -> None:
        for name in self.families:
            family(name)  # raises for an unknown name
        if not self.families or self.families[0] != "serpenoid":
            raise ParameterError("the families study starts with the serpenoid, which every "
                                 f"family is compared with; got {self.families!r}")
        for name in self.coulomb_families:
            family(name)  # raises for an unknown name
        if isinstance(self.cmaes_rounds, bool) or not isinstance(self.cmaes_rounds, int) \
                or self.cmaes_rounds < 1:
            raise ParameterError(f"cmaes_rounds must be a positive integer, "
                                 f"got {self.cmaes_rounds!r}")
        for ground in self.grounds:
            if ground not in GROUNDS:
                raise ParameterError(f"grounds must be among {', '.join(GROUNDS)}, "
                                     f"got {ground!r}")

    @classmethod
    def quick_config(cls, **options: object) -> "FamiliesConfig":
        """A small study for a first look and the tests: 4 links, three families, small searches."""
        small = FamilySettings(
            pop_size=16, n_gen=6, refine=RefineSettings(n_targets=8, max_passes=1, maxiter=10),
            densify=DensifySettings(max_gap=0.1, max_rounds=2, max_new=16,
                                    check=CheckSettings(samples=300, centres=16)))
        coulomb = dataclasses.replace(small, pop_size=8, n_gen=3,
                                  refine=RefineSettings(n_targets=4, max_passes=1, maxiter=5),
                                  densify=dataclasses.replace(
                                      small.densify, max_rounds=1, max_new=4,
                                      check=CheckSettings(samples=48, centres=8)))
        polished = dataclasses.replace(small.densify, max_rounds=2,
                                       check=dataclasses.replace(small.densify.check, seed=100))
        defaults = dict(robot=Robot(n_links=4), families=("serpenoid", "taper", "harmonic"),
                        polish=polished, coulomb_polish=polished,
                        viscous=small, coulomb=coulomb, cmaes=CmaesSettings(iterations=8, popsize=8),
                        coulomb_cmaes=CmaesSettings(iterations=2, popsize=8),
                        frictions=("sliding",), grounds=("viscous",))
        defaults.update(options)
        return cls(**defaults)  # type: ignore[arg-type]

    def families_on(self, ground: str) -> tuple[str, ...]:
        """The families studied on ``ground``: on the coulomb ground, those of ``coulomb_families``."""
        if not Setup(backend="kinematic", ground=ground).coulomb:
            return self.families
        return tuple(f for f in self.families if f in self.coulomb_families)

    def settings_for(self, ground: str) -> FamilySettings:
        return self.coulomb if Setup(backend="kinematic", ground=ground).coulomb else self.viscous

    def cmaes_for(self, ground: str, round: int = 0) -> CmaesSettings:
        """Round ``round``'s CMA-ES: the ground's settings, seeds ``round`` x 100 further on."""
        first = self.coulomb_cmaes if Setup(backend="kinematic", ground=ground).coulomb \
            else self.cmaes
        if not round:
            return first
        return dataclasses.replace(first, seed=first.seed + ROUND_SEED_OFFSET * round)

    def polish_for(self, ground: str) -> DensifySettings:
        return self.coulomb_polish if Setup(backend="kinematic", ground=ground).coulomb else self.polish

    def fold_for(self, ground: str, round: int = 1) -> DensifySettings:
        """The densification after round ``round`` - 1's CMA-ES gaits are folded in
        (:func:`fold_in`): the polish's, with check seeds from 200 + 100 (``round`` - 1) on,
        and on the coulomb ground at most three rounds."""
        polish = self.polish_for(ground)
        rounds = min(polish.max_rounds, 3) if Setup(backend="kinematic", ground=ground).coulomb \
            else polish.max_rounds
        seed = FOLD_SEED + ROUND_SEED_OFFSET * (round - 1)
        return dataclasses.replace(polish, max_rounds=rounds,
                                   check=dataclasses.replace(polish.check, seed=seed))

    @property
    def limits(self) -> JointLimits:
        return JointLimits.of(self.space)


@dataclasses.dataclass(frozen=True)
class FamiliesResult:
    """Every front, check and validation of the study, and the stages' timings."""

    config: FamiliesConfig
    fronts: dict[tuple[str, str, str], FamilyFront]  # (ground, friction, family) -> front
    # Every CMA-ES round's records on each front, in order: the first checks the polished
    # front, each later one the front folded from the round before.
    rounds: dict[tuple[str, str, str], list[list[dict]]]
    savings: dict[tuple[str, str, str], dict]  # against the serpenoid (not for itself)
    validation: dict[tuple[str, str], list[dict]]  # (ground, friction) -> MuJoCo rows
    timings: dict[str, StageTiming]

    @property
    def cmaes(self) -> dict[tuple[str, str, str], list[dict]]:
        """The first CMA-ES check of each front."""
        return {k: r[0] for k, r in self.rounds.items()}

    @property
    def recheck(self) -> dict[tuple[str, str, str], list[dict]]:
        """The last CMA-ES check of each front: the one of the front reported."""
        return {k: r[-1] for k, r in self.rounds.items()}


def front_to_dict(f: FamilyFront) -> dict:
    return {"family": f.family, "X": f.X.tolist(), "power": f.power.tolist(),
            "speed": f.speed.tolist(), "nsga2_simulated": f.nsga2_simulated,
            "n_simulated": f.n_simulated, "checks": list(f.checks)}


def front_from_dict(d: dict) -> FamilyFront:
    return FamilyFront(family=d["family"], X=np.asarray(d["X"], dtype=float),
                       power=np.asarray(d["power"], dtype=float),
                       speed=np.asarray(d["speed"], dtype=float),
                       nsga2_simulated=int(d["nsga2_simulated"]),
                       n_simulated=int(d["n_simulated"]), checks=tuple(d["checks"]))


def _seeds(fam: GaitFamily, done: dict[str, FamilyFront], n_links: int) -> tuple | None:
    """The fronts of the families ``fam`` contains, in its parameters (their numbers kept:
    the same gaits, whose numbers agree to rounding)."""
    parts = [(convert(family(src, n_links=n_links), done[src].X, fam, n_links),
              done[src].power, done[src].speed)
             for src in CONTAINS[fam.name] if src in done]
    if not parts:
        return None
    return (np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]))


def run_families(config: FamiliesConfig, out: Path | str, *, progress: Progress | None = None,
                 nthread: int | None = None,
                 evaluator: Evaluator | None = None) -> FamiliesResult:
    """Compute (or read from ``out``/cache) every stage of the families study.

    The (ground, friction case) chains are independent: with two cores or more and no
    ``evaluator``, those the cache lacks run in worker processes first (the coulomb ground's
    searches take rounds too small to keep two threads busy), each storing its stages as
    it goes; then every stage is read here. A stage computed in a worker is the stage
    computed here (seeded searches, deterministic models, a gait's value independent of
    its batch).

    Args:
        config: what to compute.
        out: the output folder; stages are cached in ``out``/cache.
        progress: ``progress(label, advance, total)`` as stages advance.
        nthread: cores to use (default: all this process may run on).
        evaluator: where gaits are simulated (a Dask cluster's,
            :mod:`snakemj.engine.evaluators`); None: this process. The numbers are the same.

    Returns:
        The fronts, checks, savings and MuJoCo validation, with every stage's timing.
    """
    cache = Path(out) / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    report = progress or (lambda label, advance, total: None)
    timings: dict[str, StageTiming] = {}
    t0 = time.perf_counter()
    chains = [(g, f) for g in config.grounds for f in config.frictions]
    workers = min(cores(nthread), len(chains))
    if evaluator is None and workers >= 2:
        missing = [c for c in chains if not _chain_cached(config, cache, *c)]
        report(f"{len(missing)} ground-case chains in {workers} processes", 0, len(missing))
        parallel_map(_chain_job, [(config, str(cache), g, f) for g, f in
                                  sorted(missing, key=lambda c: c[0] == "viscous")], workers)
    fronts, rounds, saved, validation = {}, {}, {}, {}
    for ground, friction in chains:
        done, cma = _chain(config, cache, ground, friction, timings=timings,
                           report=report, nthread=nthread, evaluator=evaluator)
        for name, front in done.items():
            fronts[ground, friction, name] = front
            rounds[ground, friction, name] = cma[name]
            if name != "serpenoid":
                saved[ground, friction, name] = savings(done["serpenoid"].front, front.front)
        if config.validate:
            robot = dataclasses.replace(config.robot, friction=friction)
            validation[ground, friction] = validate_fronts(config.space, cache, ground, robot,
                                                           done, timings, report, evaluator)
    timings["total"] = StageTiming(time.perf_counter() - t0,
                                   sum(t.computed_seconds for t in timings.values()), False)
    return FamiliesResult(config=config, fronts=fronts, rounds=rounds,
                          savings=saved, validation=validation, timings=timings)


def _chain(config: FamiliesConfig, cache: Path, ground: str, friction: str, *,
           timings: dict, report: Progress, nthread: int | None,
           evaluator: Evaluator | None
           ) -> tuple[dict[str, FamilyFront], dict[str, list[list[dict]]]]:
    """One ground and case: each family's front shown and every CMA-ES round, cached.

    The fronts per family: as found (it seeds the families after it); polished (the
    first CMA-ES checks it); folded, once per further round (the last round's gaits below
    it joined and densified, with the contained families' final fronts; that round's
    CMA-ES, with new seeds, checks it), until a round finds nothing more than 0.2 % below a
    front that passes its own dense check, or ``config.cmaes_rounds`` have run; the last is
    the family's final front. The front
    shown, the one reported, is the envelope of the final front, the last CMA-ES's gaits
    below it, the polished front and the contained families' shown fronts: it lies at or
    below the best gait any search found.
    """
    n = config.robot.n_links
    robot = dataclasses.replace(config.robot, friction=friction)
    setup = Setup(robot=robot, backend="kinematic", ground=ground)
    done: dict[str, FamilyFront] = {}
    reported: dict[str, FamilyFront] = {}
    rounds: dict[str, list[list[dict]]] = {}
    final: dict[str, FamilyFront] = {}
    shown: dict[str, FamilyFront] = {}
    for name in config.families_on(ground):
        fam = family(name, n_links=n, space=config.space)
        objective = family_objective(fam, setup, limits=config.limits, nthread=nthread,
                                     evaluator=evaluator)
        key = _key(config, setup, name, ground, done)
        label = f"{name} {friction} {ground}"
        stored = cached_stage(
            cache, "family-front", key,
            lambda: front_to_dict(family_reference(
                objective, fam, seeds=_seeds(fam, done, n), settings=config.settings_for(ground),
                on_round=lambda live, gaits, label=label: report(label, 1, 0))),
            timings, label, report, 0)
        done[name] = front = front_from_dict(stored)
        # The later families are seeded with the front as found; the one reported (and
        # checked by CMA-ES) is densified further where its own check failed.
        reported[name] = front = front_from_dict(cached_stage(
            cache, "family-polish", _polish_key(config, key, ground, reported),
            lambda: front_to_dict(polish(objective, fam, front,
                                         settings=config.polish_for(ground),
                                         extra=_seeds(fam, reported, n))),
            timings, f"polish {label}", report, 0))

        def checked(stage: str, front: FamilyFront, settings: CmaesSettings, title: str) -> list:
            return cached_stage(
                cache, stage, _cmaes_key(key, front, settings, stage),
                lambda: {"rows": cmaes_check(objective, fam, (front.X, front.power, front.speed),
                                             settings=settings)},
                timings, f"{title} {label}", report, 0)["rows"]

        rows = checked("family-cmaes", front, config.cmaes_for(ground, 0), "CMA-ES")
        rounds[name] = [rows]
        for k in range(1, config.cmaes_rounds):
            if _settled(front, rows):
                break
            front = front_from_dict(cached_stage(
                cache, "family-fold", _fold_key(config, key, ground, front, rows, final, k),
                lambda front=front, rows=rows, k=k: front_to_dict(fold_in(
                    objective, fam, front, rows, settings=config.fold_for(ground, k),
                    extra=_seeds(fam, final, n))),
                timings, f"fold {k} {label}", report, 0))
            rows = checked("family-recheck", front, config.cmaes_for(ground, k),
                           f"CMA-ES {k + 1}")
            rounds[name].append(rows)
        final[name] = front
        # The front shown keeps the polished front's gaits and the contained families' shown
        # fronts where they lie below it (the envelope of all of them).
        polished = reported[name]
        contained = _seeds(fam, shown, n)
        shown[name] = join_found(front, rows, extra=(polished.X, polished.power,
                                                     polished.speed)
                                 if contained is None else union_front(
                                     (polished.X, polished.power, polished.speed), contained),
                                 span=config.fold_for(ground, 1).prune_span)
    return shown, rounds


def _settled(front: FamilyFront, rows: list[dict]) -> bool:
    """Whether a front needs no further round: CMA-ES found nothing 0.2 % below it, and its
    own dense check passed."""
    return cmaes_passed(rows) and bool(front.optimality.get("passed", True))


def _polish_key(config: FamiliesConfig, key: dict, ground: str,
                reported: dict[str, FamilyFront]) -> dict:
    """A polish stage's settings: the front's, its own, and the contained reported fronts."""
    return {**key, "stage": "family-polish",
            "polish": dataclasses.asdict(config.polish_for(ground)),
            "reported": {src: settings_key(jsonable(reported[src].X))
                         for src in CONTAINS[key["family"]] if src in reported}}


def _cmaes_key(key: dict, front: FamilyFront, settings: CmaesSettings, stage: str) -> dict:
    """A CMA-ES stage's settings: the front's stage key, the run's settings, the front checked.

    The first check's key keeps the front stage's name (the keys of every stored check).
    """
    named = {} if stage == "family-cmaes" else {"stage": stage}
    return {**key, **named, "cmaes": dataclasses.asdict(settings), "cmaes_form": CMAES_FORM,
            "front": settings_key(jsonable(front.X))}


def _fold_key(config: FamiliesConfig, key: dict, ground: str, front: FamilyFront,
              rows: list[dict], final: dict[str, FamilyFront], round: int) -> dict:
    """A fold stage's settings: the front folded into, CMA-ES's gaits, the contained finals."""
    return {**key, "stage": "family-fold", "round": round, "fold_form": FOLD_FORM,
            "fold": dataclasses.asdict(config.fold_for(ground, round)),
            "front": settings_key(jsonable(front.X)), "found": settings_key(jsonable(rows)),
            "final": {src: settings_key(jsonable(final[src].X))
                      for src in CONTAINS[key["family"]] if src in final}}


def _chain_cached(config: FamiliesConfig, cache: Path, ground: str, friction: str) -> bool:
    """Whether every stage of a chain is in the cache (its keys follow its fronts in order)."""
    setup = Setup(robot=dataclasses.replace(config.robot, friction=friction),
                  backend="kinematic", ground=ground)
    done: dict[str, FamilyFront] = {}
    reported: dict[str, FamilyFront] = {}
    final: dict[str, FamilyFront] = {}
    for name in config.families_on(ground):
        key = _key(config, setup, name, ground, done)
        if not stage_is_cached(cache, "family-front", key):
            return False
        done[name] = front_from_dict(read_stage(cache, "family-front", key))
        polish_key = _polish_key(config, key, ground, reported)
        if not stage_is_cached(cache, "family-polish", polish_key):
            return False
        reported[name] = front = front_from_dict(read_stage(cache, "family-polish", polish_key))
        cmaes_key = _cmaes_key(key, front, config.cmaes_for(ground, 0), "family-cmaes")
        if not stage_is_cached(cache, "family-cmaes", cmaes_key):
            return False
        rows = read_stage(cache, "family-cmaes", cmaes_key)["rows"]
        for k in range(1, config.cmaes_rounds):
            if _settled(front, rows):
                break
            fold_key = _fold_key(config, key, ground, front, rows, final, k)
            if not stage_is_cached(cache, "family-fold", fold_key):
                return False
            front = front_from_dict(read_stage(cache, "family-fold", fold_key))
            again_key = _cmaes_key(key, front, config.cmaes_for(ground, k), "family-recheck")
            if not stage_is_cached(cache, "family-recheck", again_key):
                return False
            rows = read_stage(cache, "family-recheck", again_key)["rows"]
        final[name] = front
    return True


def _chain_job(args: tuple) -> None:
    """A chain computed in a worker process: its stages land in the cache."""
    config, cache, ground, friction = args
    _chain(config, Path(cache), ground, friction, timings={},
           report=lambda label, advance, total: None, nthread=1, evaluator=None)


def _key(config: FamiliesConfig, setup: Setup, name: str, ground: str,
         done: dict[str, FamilyFront]) -> dict:
    """A front stage's settings: the model, the family, the search, and its seeds' fronts."""
    return {"stage": "family-front", "model": setup.settings(), "family": name,
            "space": dataclasses.asdict(config.space),
            "limits": dataclasses.asdict(config.limits),
            "search": dataclasses.asdict(config.settings_for(ground)),
            "seeds": {src: settings_key(jsonable(done[src].X))
                      for src in CONTAINS[name] if src in done}}
