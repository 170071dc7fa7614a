"""A reference front optimal at every speed: a dense perturbation check, and densification.

:func:`snakemj.study.reference.refine` makes a front optimal at its target speeds. Between
them the front holds whatever was simulated (grid nodes, NSGA-II's gaits): since P grows
roughly as v^2 along the front, a gap of 5 % in speed between two optimal points leaves a
hole of about 10 % in power that a non-optimal gait fills. Such a front flatters any method
whose gaits *are* those fillers. Two tools close the holes:

* :func:`check` is the independent test: it perturbs gaits of the front (Gaussian steps
  in the unit box of the bounds, at several scales, around front points spread evenly in
  log speed over a window of the top speed), simulates them, and reports how far the best
  of them lies below the front at its own speed (the power excess P / P_ref(v) - 1, with
  P_ref the front's PCHIP in (log v, log P)). A front passes when no sample lies more than
  ``tol`` below it.
* :func:`densify` adds target speeds until a fresh check passes: where neighbouring
  optimal points are more than ``max_gap`` apart in log speed, and at the speed of every
  sample that beat the front in the last check, each a search of the reference's own kind
  (minimise P subject to v = v*) started from the best gait near that speed. Every gait
  simulated joins the front; points that lie above the chord (in log v, log P) of their
  close neighbours are dropped (:func:`prune`), so a grid node stays on the front only
  where nothing beats it. Each round ends with a check with a seed of its own; the rounds
  stop when one passes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from snakemj.params import ParameterError, SearchSpace
from snakemj.study.indicators import reference_power
from snakemj.study.lockstep import BatchObjective, run_lockstep
from snakemj.study.reference import (
    ReferenceFront,
    RefineSettings,
    SearchResult,
    search,
    union_front,
)

Front = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(X (M, 3) [alpha rad, beta rad, omega rad/s], power (M,) W, speed (M,) m/s)."""


@dataclasses.dataclass(frozen=True)
class CheckSettings:
    """How densely a front is checked (see :func:`check`)."""

    samples: int = 8000  # perturbed gaits simulated per check
    centres: int = 200  # front points the perturbations start from, spread evenly in log v
    scales: tuple[float, ...] = (0.003, 0.01, 0.03, 0.1)  # step std devs in the unit box
    window: tuple[float, float] = (0.10, 0.99)  # speeds checked, fractions of the top speed
    tol: float = 2.0e-3  # a sample beats the front when it is more than this below it
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("samples", "centres"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ParameterError(f"{name} must be a positive integer, got {value!r}")
        scales = tuple(float(s) for s in self.scales)
        if not scales or not all(0 < s < 1 for s in scales):
            raise ParameterError(f"scales must be numbers in (0, 1), got {self.scales!r}")
        object.__setattr__(self, "scales", scales)
        lo, hi = (float(x) for x in self.window)
        if not 0.0 <= lo < hi <= 1.0:
            raise ParameterError(f"window must be 0 <= low < high <= 1, got {self.window!r}")
        object.__setattr__(self, "window", (lo, hi))
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise ParameterError(f"tol must be a positive number, got {self.tol!r}")


@dataclasses.dataclass(frozen=True)
class DensifySettings:
    """How a front is densified (see :func:`densify`)."""

    max_gap: float = 0.01  # largest gap in log speed between neighbouring optimal points
    max_rounds: int = 4
    max_new: int = 400  # at most this many new target speeds per round
    search: RefineSettings = RefineSettings()
    check: CheckSettings = CheckSettings()
    prune_span: float = 0.04  # a point is pruned only between neighbours this close in log v

    def __post_init__(self) -> None:
        for name in ("max_gap", "prune_span"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a positive number, got {value!r}")
        for name in ("max_rounds", "max_new"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ParameterError(f"{name} must be a positive integer, got {value!r}")


@dataclasses.dataclass(frozen=True)
class CheckResult:
    """One dense perturbation check of a front."""

    samples: int  # gaits simulated
    checked: int  # of them, those inside the checked speed window
    worst_excess_pct: float  # %, the lowest P / P_ref(v) - 1 of a checked sample
    share_below: float  # fraction of the checked samples more than tol below the front
    share_below_0_2pct: float  # fraction more than 0.2 % below it
    tol: float
    seed: int
    X: np.ndarray  # (N, 3) the samples
    power: np.ndarray  # (N,) W
    speed: np.ndarray  # (N,) m/s

    @property
    def passed(self) -> bool:
        return bool(self.worst_excess_pct >= -100.0 * self.tol)

    def record(self) -> dict:
        """The check's figures, JSON-ready (without the samples)."""
        return {"samples": self.samples, "checked": self.checked,
                "worst_excess_pct": self.worst_excess_pct, "share_below": self.share_below,
                "share_below_0_2pct": self.share_below_0_2pct,
                "tol_pct": 100.0 * self.tol, "seed": self.seed, "passed": self.passed}


def prune(front: Front, span: float) -> Front:
    """Drop the points that lie above the chord (in log v, log P) of their neighbours.

    Only where the neighbours are at most ``span`` apart in log speed: over so short a
    span the chord differs from a smooth front by far less than the check's tolerance,
    whereas a non-optimal gait between two optimal ones sits above it by its own excess.
    Dropping such a point lowers the front's chord there. The monotone (PCHIP) interpolation
    the indicators read can still pass a little above the dropped point where the
    neighbours' slopes differ (by up to 0.5 % on a sparse front); the dense check that
    follows each pruning bounds what that leaves.
    """
    X, P, v = front
    keep = np.ones(len(v), dtype=bool)
    while True:
        idx = np.flatnonzero(keep)
        if len(idx) < 3:
            break
        lv, lp = np.log(v[idx]), np.log(P[idx])
        w = (lv[1:-1] - lv[:-2]) / (lv[2:] - lv[:-2])
        chord = lp[:-2] + w * (lp[2:] - lp[:-2])
        bump = lp[1:-1] - chord
        close = (lv[2:] - lv[:-2]) <= span
        flag = np.concatenate([[False], (bump > 0) & close, [False]])
        height = np.concatenate([[-np.inf], np.where(flag[1:-1], bump, -np.inf), [-np.inf]])
        # One of two flagged neighbours at a time: the higher bump goes first.
        peak = flag & (height >= np.roll(height, 1)) & (height >= np.roll(height, -1))
        if not peak.any():
            break
        keep[idx[peak]] = False
    return X[keep], P[keep], v[keep]


ENVELOPE_PASSES = 4  # re-additions of points below the pruned front's interpolation


def envelope(*parts: Front, span: float) -> Front:
    """The front of every part's gaits, pruned (:func:`prune`), and never above any of them.

    Joining fronts found by different searches interleaves their points: a gait of one
    search between two lower gaits of another is no point of the front, and kept it makes
    the interpolation zigzag above the lower ones. Pruning drops such points where the
    neighbours are within ``span`` in log speed. The monotone interpolation between the
    neighbours can pass above a dropped point, so every gait of the parts that lies below
    the pruned front's interpolation is joined again (a few passes, until none is): the
    envelope's interpolation lies at or below every gait of every part within its range.
    """
    joined = union_front(*parts)
    front = prune(joined, span)
    for _ in range(ENVELOPE_PASSES):
        _, P, v = front
        ref = reference_power(np.column_stack([P, v]), joined[2])
        below = np.isfinite(ref) & (joined[1] < ref * (1.0 - 1e-12))
        if not below.any():
            break
        front = union_front(front, tuple(a[below] for a in joined))
    return front


def _centres(front: Front, lo: float, hi: float, n: int) -> np.ndarray:
    """Indices of up to ``n`` front points in [lo, hi] m/s, spread evenly in log speed."""
    _, _, v = front
    inside = np.flatnonzero((v >= lo) & (v <= hi))
    if not inside.size:
        raise ParameterError("no front point lies inside the checked speed window")
    want = np.geomspace(max(lo, v[inside].min()), min(hi, v[inside].max()), n)
    pick = inside[np.abs(np.log(v[inside])[None, :] - np.log(want)[:, None]).argmin(axis=1)]
    return np.unique(pick)


def perturbations(front: Front, space: SearchSpace, settings: CheckSettings) -> np.ndarray:
    """The check's gaits: Gaussian steps in the unit box around front points, (N, 3).

    Each sample picks a centre (:func:`_centres`) and a scale at random and is clipped into
    the bounds; the same seed gives the same samples.
    """
    X, _, v = front
    top = float(v.max())
    lo, hi = settings.window
    centres = _centres(front, lo * top, hi * top, settings.centres)
    rng = np.random.default_rng(settings.seed)
    n = settings.samples
    span = space.upper - space.lower
    u = (X[rng.choice(centres, n)] - space.lower) / span
    sigma = rng.choice(np.asarray(settings.scales), n)[:, None]
    u = np.clip(u + sigma * rng.standard_normal((n, X.shape[1])), 0.0, 1.0)
    return space.lower + u * span


def excess(front: Front, power: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """P / P_ref(v) - 1 of gaits against the front's interpolation (NaN outside its range)."""
    _, P, v = front
    ref = reference_power(np.column_stack([P, v]), np.asarray(speed, dtype=float))
    return np.asarray(power, dtype=float) / ref - 1.0


def check(objective: BatchObjective, front: Front, *, space: SearchSpace,
          settings: CheckSettings = CheckSettings()) -> CheckResult:
    """The dense perturbation check of ``front`` (see the module docstring).

    Args:
        objective: X (B, 3) -> (power W, speed m/s), NaN for a failed gait.
        front: The front checked (its X are the perturbations' centres).
        space: Bounds of the gaits.
        settings: Samples, scales, window, tolerance and seed.

    Returns:
        The check's figures and its samples (which callers may add to the front).

    Raises:
        ParameterError: if no front point lies inside the window.
    """
    X = perturbations(front, space, settings)
    power, speed = (np.asarray(a, dtype=float) for a in objective(X))
    top = float(front[2].max())
    lo, hi = settings.window
    inside = np.isfinite(power) & np.isfinite(speed) & (speed >= lo * top) & (speed <= hi * top)
    e = excess(front, power[inside], speed[inside])
    e = e[np.isfinite(e)]
    worst = float(100.0 * e.min()) if e.size else float("nan")
    return CheckResult(samples=len(X), checked=int(e.size), worst_excess_pct=worst,
                       share_below=float(np.mean(e < -settings.tol)) if e.size else float("nan"),
                       share_below_0_2pct=float(np.mean(e < -2e-3)) if e.size else float("nan"),
                       tol=settings.tol, seed=settings.seed, X=X, power=power, speed=speed)


def gap_targets(speeds: np.ndarray, lo: float, hi: float, max_gap: float) -> np.ndarray:
    """Target speeds that leave no gap wider than ``max_gap`` in log v between ``speeds``
    (and the ends ``lo``, ``hi``), each gap split evenly in log v; m/s, sorted."""
    s = np.log(np.unique(np.clip(np.concatenate([speeds, [lo, hi]]), lo, hi)))
    out = []
    for a, b in zip(s[:-1], s[1:]):
        k = int(np.ceil((b - a) / max_gap)) - 1
        if k > 0:
            out.append(a + (b - a) * np.arange(1, k + 1) / (k + 1))
    return np.exp(np.concatenate(out)) if out else np.zeros(0)


def _met(results: list[SearchResult], rtol: float) -> list[SearchResult]:
    return [r for r in results if np.isfinite(r.target) and np.isfinite(r.power)
            and abs(r.speed / r.target - 1.0) <= rtol]


def _starts(front: Front, targets: np.ndarray, beaters: Front) -> np.ndarray:
    """Per target, the cheapest gait within 1 % in speed of it among the front and the
    check's beating samples, else the front point nearest in speed."""
    pool = union_front(front, beaters) if len(beaters[2]) else front
    X, P, v = pool
    out = []
    for t in targets:
        near = np.flatnonzero(np.abs(v / t - 1.0) <= 0.01)
        if near.size:
            out.append(X[near[np.argmin(P[near] / (v[near] / t) ** 2)]])
        else:
            out.append(X[int(np.argmin(np.abs(v - t)))])
    return np.array(out)


@dataclasses.dataclass(frozen=True)
class DenseFront:
    """A densified front: the points, the searches that made it, and its last check."""

    X: np.ndarray  # (M, 3), sorted by speed
    power: np.ndarray  # (M,) W
    speed: np.ndarray  # (M,) m/s
    searches: tuple[SearchResult, ...]  # every densifying search, in order
    checks: tuple[dict, ...]  # CheckResult.record() of every round's check
    rounds: int
    n_simulated: int  # gaits simulated by the searches and checks (and ``extra``)

    @property
    def front(self) -> np.ndarray:
        """(M, 2) [power W, speed m/s]."""
        return np.column_stack([self.power, self.speed])

    @property
    def optimality(self) -> dict:
        """The last check's figures: the front's own dense check."""
        return self.checks[-1] if self.checks else {}

    @property
    def converged(self) -> bool:
        return bool(self.checks and self.checks[-1]["passed"])


def with_dense(reference: ReferenceFront, dense: DenseFront) -> ReferenceFront:
    """The reference front with its densified points, searches and checks."""
    return dataclasses.replace(reference, X=dense.X, power=dense.power, speed=dense.speed,
                               n_simulated=reference.n_simulated + dense.n_simulated,
                               dense=dense.searches, checks=dense.checks)


def densify(
    objective: BatchObjective,
    reference: ReferenceFront,
    *,
    space: SearchSpace,
    settings: DensifySettings = DensifySettings(),
    extra: Front | None = None,
    on_round: Callable[[int, int], None] | None = None,
) -> DenseFront:
    """Densify a refined reference until a dense check finds no gait below it by ``tol``.

    Args:
        objective: X (B, 3) -> (power W, speed m/s), NaN for a failed gait.
        reference: The front refined at its targets (:func:`snakemj.study.reference.refine`).
        space: Bounds of the search.
        settings: Gap, rounds, the searches' and the check's settings.
        extra: Further gaits already simulated on this model (e.g. another model's optima
            re-simulated), joined to the front before the first round; their speeds count
            as optimal points when the gaps between optimal points are sought.
        on_round: ``on_round(searches running, gaits simulated)`` after each round of
            searches.

    Returns:
        The densified front with its searches and every round's check; the last check
        (``optimality``) is the front's own, with a seed no earlier round used.
    """
    calls = [0]

    def counted(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        calls[0] += len(X)
        power, speed = objective(X)
        recorded.append((np.array(X, dtype=float), np.asarray(power, dtype=float),
                         np.asarray(speed, dtype=float)))
        return power, speed

    recorded: list[Front] = []
    front = (reference.X, reference.power, reference.speed)
    if extra is not None and len(extra[2]):
        front = union_front(front, extra)
        calls[0] += len(extra[2])
    front = prune(front, settings.prune_span)
    lo_frac, hi_frac = settings.check.window
    optima = np.array([r.speed for r in _met(list(reference.passes[-1]),
                                             settings.search.speed_rtol)])
    if extra is not None:
        optima = np.concatenate([optima, np.asarray(extra[2], dtype=float)])
    optima = optima[np.isfinite(optima) & (optima > 0)]
    searches: list[SearchResult] = []
    checks: list[dict] = []
    beaters: Front = (np.zeros((0, front[0].shape[1])), np.zeros(0), np.zeros(0))
    for k in range(settings.max_rounds):
        top = float(front[2].max())
        targets = gap_targets(optima, lo_frac * top, top, settings.max_gap)
        targets = np.unique(np.concatenate([targets, beaters[2]]))
        if len(targets) > settings.max_new:  # the widest gaps first, spread in speed
            targets = targets[np.linspace(0, len(targets) - 1, settings.max_new).astype(int)]
        if len(targets):
            starts = _starts(front, targets, beaters)
            runs = [search(x, float(t), space, settings.search) for x, t in zip(starts, targets)]
            results = run_lockstep(counted, runs, on_round=on_round)
            searches += results
            optima = np.concatenate([optima, [r.speed for r in _met(results,
                                                                    settings.search.speed_rtol)]])
        front = prune(union_front(front, *recorded), settings.prune_span)
        recorded.clear()
        # The check's seed differs every round, so the last check saw none of its samples
        # before the front it judges was fixed.
        result = check(counted, front, space=space,
                       settings=dataclasses.replace(settings.check,
                                                    seed=settings.check.seed + k))
        recorded.clear()
        checks.append(result.record())
        if result.passed:
            break
        e = excess(front, result.power, result.speed)
        bad = np.flatnonzero(np.nan_to_num(e, nan=0.0) < -settings.check.tol)
        beaters = (result.X[bad], result.power[bad], result.speed[bad])
        front = prune(union_front(front, (result.X, result.power, result.speed)),
                      settings.prune_span)
    X, P, v = front
    return DenseFront(X=X, power=P, speed=v, searches=tuple(searches), checks=tuple(checks),
                      rounds=len(checks), n_simulated=calls[0])
