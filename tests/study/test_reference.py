"""The epsilon-constraint refinement: a known front recovered, every simulated gait covered."""

import numpy as np
import pytest

from snakemj.engine.evaluate import evaluate
from snakemj.params import ParameterError, Robot, SearchSpace
from snakemj.study.indicators import reference_power
from snakemj.study.lockstep import run_lockstep
from snakemj.study.reference import (
    RefineSettings,
    SearchResult,
    front_move,
    front_power,
    refine,
    search,
    search_moves,
    target_speeds,
)

SPACE = SearchSpace()


def _unit(X):
    return (np.asarray(X) - SPACE.lower) / (SPACE.upper - SPACE.lower)


def analytic(X):
    """v = 0.1 + u3, P = v^2 (1 + (u1 - 0.3)^2 + (u2 + 0.2)^2) in the unit box of the bounds.

    At fixed v the least power is at u1 = 0.3 (inside) and u2 = 0 (on a bound), so the
    Pareto front is P = 1.04 v^2 for v in [0.1, 1.1].
    """
    u = _unit(X)
    v = 0.1 + u[:, 2]
    return v**2 * (1 + (u[:, 0] - 0.3) ** 2 + (u[:, 1] + 0.2) ** 2), v


def _grid(n):
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(SPACE.lower, SPACE.upper)]
    return np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T


def test_recovers_an_analytic_front():
    G = _grid(4)
    P, v = analytic(G)
    ref = refine(analytic, (G, P, v), space=SPACE, settings=RefineSettings(n_targets=12))
    assert ref.converged and len(ref.moves) >= 1 and ref.moves[-1] <= 1e-3
    met = [r for r in ref.passes[-1] if np.isfinite(r.target)]
    assert len(met) == 12
    for r in met:
        assert r.speed == pytest.approx(r.target, rel=1e-3)
        assert r.power == pytest.approx(1.04 * r.speed**2, rel=1e-3)
        u = _unit(r.x[None])[0]
        assert u[0] == pytest.approx(0.3, abs=0.02) and u[1] == pytest.approx(0.0, abs=1e-6)
    top = ref.passes[-1][-1]
    assert np.isnan(top.target) and top.speed == pytest.approx(1.1, rel=1e-9)
    # The whole front, seeds included, lies on or above the true one (no point beats it).
    assert np.all(ref.power >= 1.04 * ref.speed**2 * (1 - 1e-12))
    assert np.all(np.diff(ref.speed) > 0) and np.all(np.diff(ref.power) > 0)


def test_each_search_is_the_search_run_alone():
    G = _grid(4)
    P, v = analytic(G)
    settings = RefineSettings(n_targets=4)
    starts = [G[np.argmin(np.abs(v - t))] for t in (0.3, 0.7)]
    together = run_lockstep(analytic, [search(x, t, SPACE, settings)
                                       for x, t in zip(starts, (0.3, 0.7))])
    for x, t, r in zip(starts, (0.3, 0.7), together):
        alone = run_lockstep(analytic, [search(x, t, SPACE, settings)])[0]
        assert np.array_equal(alone.x, r.x) and alone.power == r.power and alone.nit == r.nit


def test_fixed_variable_stays_fixed():
    x0 = np.array([0.5, 1.0, 2.0])
    r = run_lockstep(analytic, [search(x0, 0.5, SPACE, RefineSettings(),
                                       free=(True, True, False))])[0]
    assert r.x[2] == x0[2]
    assert r.speed == pytest.approx(0.1 + _unit(x0[None])[0, 2])  # v set by omega alone


def test_every_simulated_gait_is_weakly_dominated_by_the_reference():
    """A small run on the perfect-tracking model: no gait it simulated beats its reference.

    Every gait simulated (the grid and every point the searches asked for) must have power
    at least the reference's at its speed, within the convergence tolerance 0.1 %, and no
    gait may be faster than the reference's top speed by more than that.
    """
    robot = Robot(n_links=4, friction="rolling")
    seen = []

    def objective(X):
        e = evaluate(X, robot, backend="kinematic")
        seen.append(np.column_stack([e.power, e.speed]))
        return e.power, e.speed

    G = _grid(4)
    P, v = objective(G)
    ref = refine(objective, (G, P, v), space=SPACE,
                 settings=RefineSettings(n_targets=10, max_passes=3))
    assert ref.converged
    gaits = np.vstack(seen)
    gaits = gaits[np.isfinite(gaits).all(axis=1) & (gaits[:, 1] > 0)]
    top = ref.speed.max()
    assert gaits[:, 1].max() <= top * (1 + 1e-3)
    inside = gaits[(gaits[:, 1] >= ref.speed.min()) & (gaits[:, 1] <= top)]
    excess = inside[:, 0] / reference_power(ref.front, inside[:, 1]) - 1
    assert excess.min() >= -1e-3, f"a simulated gait beats the reference by {-excess.min():.2%}"


def test_targets_and_settings():
    t = target_speeds(7.0, 64)
    assert len(t) == 64 and np.all(np.diff(t) > 0) and 0 < t[0] < 0.2 and t[-1] < 7.0
    with pytest.raises(ParameterError, match="n_targets"):
        RefineSettings(n_targets=0)
    with pytest.raises(ParameterError, match="fd_step"):
        RefineSettings(fd_step=0.6)
    with pytest.raises(ParameterError, match="forward-moving"):
        refine(analytic, (np.zeros((1, 3)), np.ones(1), np.ones(1)), space=SPACE)


def _front(P, v):
    return np.zeros((len(v), 3)), np.asarray(P, dtype=float), np.asarray(v, dtype=float)


def test_front_power_and_front_move_by_hand():
    # On P = v^2 the interpolation in (log v, log P) is exact: 2.25 W at 1.5 m/s.
    before = _front([9.0, 1.0, 4.0], [3.0, 1.0, 2.0])
    targets = np.array([1.5, 2.5])
    assert front_power(before, targets) == pytest.approx([2.25, 6.25], rel=1e-12)
    assert np.isnan(front_power(before, np.array([3.5]))[0])
    # A new point 5 % below the law at 2.5 m/s moves the front there by 5 %, more than
    # anywhere else (the interpolation leans towards it at 1.5 m/s too, by less).
    after = _front([1.0, 4.0, 0.95 * 6.25, 9.0], [1.0, 2.0, 2.5, 3.0])
    assert front_power(after, targets)[1] == pytest.approx(0.95 * 6.25, rel=1e-12)
    assert front_move(before, after, targets) == pytest.approx(0.05, rel=1e-9)
    # A top speed 1 % higher moves it by 1 % when the targets' power stays.
    top = _front([1.0, 4.0, 9.0, 9.5], [1.0, 2.0, 3.0, 3.03])
    assert front_move(before, top, np.array([1.5])) == pytest.approx(0.01, rel=1e-9)
    assert front_move(before, before, targets) == 0.0
    # A search a hair below its target in one pass and above it in the next leaves the
    # front where it was (the least power at or above the target would jump from 9 W to 4 W).
    below = _front([1.0, 4.0 * (1 - 2e-4) ** 2, 9.0], [1.0, 2.0 * (1 - 2e-4), 3.0])
    above = _front([1.0, 4.0 * (1 + 2e-4) ** 2, 9.0], [1.0, 2.0 * (1 + 2e-4), 3.0])
    assert front_move(below, above, np.array([2.0])) < 1e-6


def test_a_search_that_wanders_off_moves_the_searches_not_the_front():
    def result(power, target=1.0):
        return SearchResult(x=np.zeros(3), power=power, speed=target, target=target, nit=1,
                            message="")

    # Pass 2 found 2 % more power at its target than pass 1 (a restart that stopped early):
    # the searches moved by 2 %, the front, which keeps pass 1's point, not at all.
    assert search_moves((result(1.0),), (result(1.02),), 1e-3) == pytest.approx(0.02)
    front = _front([1.0, 4.0], [1.0, 2.0])
    assert front_move(front, front, np.array([1.0])) == 0.0
