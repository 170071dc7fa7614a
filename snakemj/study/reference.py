"""A converged power-speed front: the epsilon-constraint method on the simulation itself.

The grid's front is only as good as its 3 deg / 6 deg / 0.5 rad/s steps, and NSGA-II's is
only as good as its budget; neither can be the yardstick for the other. The reference front
is built from the model alone:

1. **Seeds**: the non-dominated set of every gait the run simulated (grid, NSGA-II on the
   simulation, the surrogate's fronts re-simulated, ...).
2. **Refinement** (epsilon-constraint): at ``n_targets`` speeds v* up to the seeds' top
   speed (:func:`target_speeds`), minimise P(alpha, beta, omega) subject to v_x(alpha, beta, omega) = v*
   within the bounds of eq. 24, starting from the seed front's point nearest in speed; and
   maximise v_x alone for the top speed. Each search is SciPy's SLSQP in the unit box of
   the bounds, with forward-difference gradients (step ``fd_step``) batched with every other
   search's requests (:mod:`snakemj.study.lockstep`).
3. **Passes**: a pass restarts every search from the previous pass's result (SLSQP's
   quasi-Newton model starts afresh). The front is **converged** when a pass moves it by
   at most ``rtol``: its power at every target speed (interpolated between its points by
   PCHIP in (log v, log P), as the indicators score fronts) changes by at most ``rtol``
   (relative), and so does its top speed; at most ``max_passes`` passes. The front holds
   the best of every pass, so a search that ends a little above its optimum in a later pass
   (SLSQP restarted for a few iterations on the simulation's noisy numbers) does not move
   it; :func:`search_moves` keeps the searches' own changes. (The front's least power at or
   above each target is no such measure: it jumps by the power between two targets when a
   search lands a hair below its target in one pass and above it in the next.)

The front returned is the non-dominated set of the seeds and of every gait the searches
simulated (their difference points included), with the gaits that do not move forward
(v <= 0) left out. So no gait simulated in the run lies below it: each one is on it or
dominated by one of its points, and the monotone interpolation between its points
(:func:`snakemj.study.indicators.reference_power`) keeps it so at every speed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.optimize import minimize

from snakemj.params import ParameterError, SearchSpace
from snakemj.study.indicators import reference_power
from snakemj.study.lockstep import Ask, BatchObjective, run_lockstep
from snakemj.study.pareto import front_indices

CONVERGENCE = "front-pchip"  # what a pass must not move (see the module docstring); in the cache key
FAILED_VALUE = 10.0  # scaled objective and constraint of a failed gait (a start scores 1)


@dataclasses.dataclass(frozen=True)
class RefineSettings:
    """How the reference front is refined (see the module docstring)."""

    n_targets: int = 64  # target speeds below the seeds' top speed (see target_speeds)
    fd_step: float = 1.0e-3  # forward-difference step in the unit box of the bounds
    ftol: float = 1.0e-5  # SLSQP's tolerance on the scaled objective (1 at the start)
    maxiter: int = 30  # SLSQP iterations per search and pass
    max_passes: int = 3
    rtol: float = 1.0e-3  # converged when a pass moves the front by at most this in power
    speed_rtol: float = 1.0e-3  # a search met its target when |v / v* - 1| is at most this
    ctol: float = 1.0e-4  # a search settles once |v / v* - 1| is at most this ...
    # ... and its scaled objective changed by at most ftol in an iteration. Both sit above
    # the noise of the model's numbers (the closed-loop simulation's is about 1e-4).
    prefetch: bool = False  # ask for the difference points with every new point (fewer rounds)

    def __post_init__(self) -> None:
        for name, low in (("n_targets", 1), ("maxiter", 1), ("max_passes", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ParameterError(f"{name} must be an integer >= {low}, got {value!r}")
        for name in ("fd_step", "ftol", "rtol", "speed_rtol", "ctol"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a positive number, got {value!r}")
        if self.fd_step >= 0.5:
            raise ParameterError(f"fd_step must be < 0.5 (unit box), got {self.fd_step!r}")


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """One search of one pass: its final gait and what the model gives there."""

    x: np.ndarray  # (3,) alpha rad, beta rad, omega rad/s
    power: float  # W
    speed: float  # m/s
    target: float  # m/s; NaN for the top-speed search
    nit: int  # SLSQP iterations
    message: str


@dataclasses.dataclass(frozen=True)
class ReferenceFront:
    """The refined front, its searches and how far the last pass moved it."""

    X: np.ndarray  # (M, 3) gaits on the front, sorted by speed
    power: np.ndarray  # (M,) W
    speed: np.ndarray  # (M,) m/s
    targets: np.ndarray  # (K,) m/s
    passes: tuple[tuple[SearchResult, ...], ...]  # per pass: K target searches, then top speed
    moves: tuple[float, ...]  # per pass after the first: how far it moved the front
    converged: bool
    n_simulated: int  # gaits the refinement simulated (seeds not counted)
    # Densification (snakemj.study.optimality): its searches and every round's dense check;
    # empty for a front refined at its targets only.
    dense: tuple[SearchResult, ...] = ()
    checks: tuple[dict, ...] = ()

    @property
    def optimality(self) -> dict:
        """The front's own dense check (the last round's), {} if it was not densified."""
        return dict(self.checks[-1]) if self.checks else {}

    def optima(self, rtol: float = 1.0e-3) -> list[SearchResult]:
        """The searches of the last pass and of the densification that met their target
        speed within ``rtol``, sorted by speed: the front's optimal points."""
        found = [r for r in (*self.passes[-1], *self.dense) if np.isfinite(r.target)
                 and np.isfinite(r.power) and abs(r.speed / r.target - 1.0) <= rtol]
        return sorted(found, key=lambda r: r.speed)

    @property
    def front(self) -> np.ndarray:
        """(M, 2) [power W, speed m/s]."""
        return np.column_stack([self.power, self.speed])


class _Recorder:
    """The batch objective, remembering the gaits it simulated until they are taken."""

    def __init__(self, objective: BatchObjective) -> None:
        self.objective = objective
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.gaits = 0

    def __call__(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        power, speed = (np.asarray(a, dtype=float) for a in self.objective(X))
        self.parts.append((np.array(X, dtype=float), power, speed))
        self.gaits += len(X)
        return power, speed

    def take(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        parts, self.parts = self.parts, []
        return parts


def search(x0: np.ndarray, target: float, space: SearchSpace, settings: RefineSettings,
           *, free: tuple[bool, ...] | None = None
           ) -> Callable[[Ask], SearchResult]:
    """One SLSQP search for :func:`snakemj.study.lockstep.run_lockstep`.

    Args:
        x0: Start (alpha rad, beta rad, omega rad/s), clipped into the bounds.
        target: Speed v* in m/s: minimise P subject to v = v*; NaN: maximise v.
        space: Bounds: a :class:`SearchSpace`, or anything with ``lower`` and ``upper``
            arrays, such as a gait family (:mod:`snakemj.physics.families`) whose
            parameters x0 then holds.
        settings: Tolerances and iterations.
        free: Which of the variables the search may change (None: all); the others stay
            at x0.

    Returns:
        ``run(ask) -> SearchResult``.
    """
    return lambda ask: _Search(x0, target, space, settings, free, ask).run()


class _Search:
    """The state of one search: SLSQP over the free variables scaled to [0, 1], with every
    simulated point memoised, so that a gradient reuses the point it is taken at."""

    def __init__(self, x0: np.ndarray, target: float, space: SearchSpace,
                 settings: RefineSettings, free: tuple[bool, ...] | None, ask: Ask) -> None:
        self.lo, self.span = space.lower, space.upper - space.lower
        self.base = np.clip((np.asarray(x0, dtype=float) - self.lo) / self.span, 0.0, 1.0)
        self.mask = np.ones(len(self.lo), dtype=bool) if free is None else np.asarray(free, bool)
        self.target, self.top = target, not np.isfinite(target)
        self.settings, self.ask = settings, ask
        self.memo: dict[bytes, tuple[float, float]] = {}
        self.scale: float | None = None  # objective scale: the first point's P (or |v|)
        self.history: list[float] = []

    def neighbours(self, u: np.ndarray) -> np.ndarray:
        step = self.settings.fd_step
        h = np.where(u + step <= 1.0, step, -step)
        return u[None, :] + np.diag(h)

    def values(self, U: np.ndarray) -> list[tuple[float, float]]:
        """(power, speed) of every row of U, simulating the ones not seen in one request."""
        missing = [u for u in U if u.tobytes() not in self.memo]
        if len(missing) == 1 and self.settings.prefetch:
            # SLSQP asks for the gradient at almost every point it evaluates: asking for
            # the difference points in the same round halves the rounds.
            missing += [n for n in self.neighbours(missing[0]) if n.tobytes() not in self.memo]
        if missing:
            full = np.repeat(self.base[None], len(missing), axis=0)
            full[:, self.mask] = np.array(missing)
            power, speed = self.ask(self.lo + full * self.span)
            for u, p, v in zip(missing, power, speed, strict=True):
                self.memo[u.tobytes()] = (float(p), float(v))
        return [self.memo[u.tobytes()] for u in U]

    def scaled(self, u: np.ndarray) -> tuple[float, float]:
        """(objective, equality constraint) at u, both scaled to order one."""
        p, v = self.values(u[None])[0]
        if self.scale is None:
            self.scale = abs(v) if self.top else p
        if not (np.isfinite(p) and np.isfinite(v)):
            return FAILED_VALUE, FAILED_VALUE
        f = -v / self.scale if self.top else p / self.scale
        return f, (0.0 if self.top else v / self.target - 1.0)

    def gradients(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shifted = self.neighbours(u)
        h = np.diag(shifted - u[None, :])
        self.values(np.vstack([u[None], shifted]))  # one request: the point and its neighbours
        f0, c0 = self.scaled(u)
        pairs = [self.scaled(s) for s in shifted]
        return (np.array([(f - f0) / hi for (f, _), hi in zip(pairs, h)]),
                np.array([(c - c0) / hi for (_, c), hi in zip(pairs, h)]))

    def settled(self, u: np.ndarray) -> None:
        # SLSQP's own test also asks for a step below ftol, which forward differences
        # rarely allow: stop once the objective settles on the constraint.
        f, c = self.scaled(u)
        if (self.history and abs(f - self.history[-1]) <= self.settings.ftol
                and abs(c) <= self.settings.ctol):
            raise StopIteration
        self.history.append(f)

    def run(self) -> SearchResult:
        u0 = self.base[self.mask]
        constraints = () if self.top else ({"type": "eq", "fun": lambda u: self.scaled(u)[1],
                                            "jac": lambda u: self.gradients(u)[1]},)
        res = minimize(lambda u: self.scaled(u)[0], u0, jac=lambda u: self.gradients(u)[0],
                       method="SLSQP", bounds=[(0.0, 1.0)] * len(u0), constraints=constraints,
                       callback=self.settled,
                       options={"ftol": self.settings.ftol, "maxiter": self.settings.maxiter})
        u = np.clip(res.x, 0.0, 1.0)
        p, v = self.values(u[None])[0]
        x = self.base.copy()
        x[self.mask] = u
        return SearchResult(x=self.lo + x * self.span, power=p, speed=v,
                            target=float(self.target), nit=int(res.nit),
                            message=str(res.message))


def target_speeds(top: float, n: int, low: float = 0.0) -> np.ndarray:
    """``n`` target speeds between ``low`` and ``top``, m/s: half evenly spaced, half geometric.

    Evenly spaced targets leave the slow end, where power changes by orders of magnitude,
    with few points relative to v; geometric ones (from max(low, top / 50)) cover it, the
    evenly spaced ones the fast end. Sorted, distinct, all strictly between low and top.
    """
    start = max(low, 0.02 * top)
    even = low + (top - low) * np.arange(1, n - n // 2 + 1) / (n - n // 2 + 1)
    geometric = np.geomspace(start, top, n // 2 + 2)[1:-1] if n // 2 else np.zeros(0)
    out = np.unique(np.concatenate([even, geometric]))
    while len(out) < n:  # two targets coincided: fill the widest gap
        gaps = np.diff(np.concatenate([[low], out]))
        i = int(np.argmax(gaps))
        out = np.sort(np.append(out, out[i] - gaps[i] / 2))
    return out


def _nearest_start(X: np.ndarray, speed: np.ndarray, target: float) -> np.ndarray:
    return X[int(np.argmin(np.abs(speed - target)))]


def union_front(*parts: tuple[np.ndarray, np.ndarray, np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The non-dominated set of forward-moving gaits of every (X, power, speed) part,
    sorted by speed."""
    X = np.vstack([np.asarray(p[0], dtype=float).reshape(len(p[1]), -1) for p in parts])
    P = np.concatenate([p[1] for p in parts])
    v = np.concatenate([p[2] for p in parts])
    idx = front_indices(P, v)
    idx = idx[v[idx] > 0]  # a gait that does not move forward is no point of this front
    return X[idx], P[idx], v[idx]


def search_moves(before: tuple[SearchResult, ...], after: tuple[SearchResult, ...],
                 speed_rtol: float) -> float:
    """Largest relative change between two passes' searches: power at each target met on
    both, and the top speed."""
    changes = []
    for b, a in zip(before, after, strict=True):
        if not np.isfinite(b.target):
            changes.append(abs(a.speed / b.speed - 1.0))
        elif max(abs(b.speed / b.target - 1.0), abs(a.speed / a.target - 1.0)) <= speed_rtol:
            changes.append(abs(a.power / b.power - 1.0))
    return float(max(changes, default=np.inf))


def front_power(front: tuple[np.ndarray, np.ndarray, np.ndarray], targets: np.ndarray
                ) -> np.ndarray:
    """A front's power at each target speed, W: PCHIP in (log v, log P) between its points, as
    :func:`snakemj.study.indicators.reference_power` scores fronts; NaN outside its range."""
    _, P, v = front
    return reference_power(np.column_stack([P, v]), np.asarray(targets, dtype=float))


def front_move(before: tuple[np.ndarray, np.ndarray, np.ndarray],
               after: tuple[np.ndarray, np.ndarray, np.ndarray], targets: np.ndarray) -> float:
    """How far a pass moved the front: the largest relative change of its power at a target
    speed (:func:`front_power`), or of its top speed."""
    p0, p1 = front_power(before, targets), front_power(after, targets)
    ok = np.isfinite(p0) & np.isfinite(p1)
    change = np.abs(p1[ok] / p0[ok] - 1.0)
    rise = after[2].max() / before[2].max() - 1.0
    return float(max(np.max(change, initial=0.0), abs(rise)))


def refine(
    objective: BatchObjective,
    seeds: tuple[np.ndarray, np.ndarray, np.ndarray],
    *,
    space: SearchSpace,
    settings: RefineSettings = RefineSettings(),
    on_round: Callable[[int, int], None] | None = None,
) -> ReferenceFront:
    """Refine the front of ``seeds`` into a converged reference front.

    Args:
        objective: X (B, 3) [alpha rad, beta rad, omega rad/s] -> (power W, speed m/s),
            NaN for a failed gait.
        seeds: (X (N, 3), power (N,), speed (N,)) of every gait simulated so far.
        space: Bounds of the search (eq. 24).
        settings: Targets, tolerances and passes.
        on_round: ``on_round(searches running, gaits simulated)`` after each round.

    Returns:
        The reference front and the record of its searches.

    Raises:
        ParameterError: if the seeds hold fewer than two forward-moving gaits.
    """
    X0, P0, v0 = (np.asarray(a, dtype=float) for a in seeds)
    X0 = X0.reshape(len(P0), -1)
    fX, fP, fv = union_front((X0, P0, v0))
    if len(fv) < 2:
        raise ParameterError("the seeds need at least two forward-moving gaits on their front")
    targets = target_speeds(fv.max(), settings.n_targets, low=fv.min())
    recorder = _Recorder(objective)
    starts = [_nearest_start(fX, fv, t) for t in targets] + [fX[int(np.argmax(fv))]]
    goals = list(targets) + [float("nan")]
    passes: list[tuple[SearchResult, ...]] = []
    moves: list[float] = []
    front = (fX, fP, fv)
    converged = False
    for _ in range(settings.max_passes):
        searches = [search(x, t, space, settings) for x, t in zip(starts, goals)]
        results = tuple(run_lockstep(recorder, searches, on_round=on_round))
        passes.append(results)
        before, front = front, union_front(front, *recorder.take())
        if len(passes) > 1:
            moves.append(front_move(before, front, targets))
            converged = moves[-1] <= settings.rtol
        starts = [r.x for r in results]
        if converged:
            break
    X, P, v = front
    return ReferenceFront(X=X, power=P, speed=v, targets=targets, passes=tuple(passes),
                          moves=tuple(moves), converged=converged,
                          n_simulated=recorder.gaits)
