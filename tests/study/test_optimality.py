"""A reference optimal at every speed: the dense check, pruning and densification."""

import numpy as np
import pytest

from snakemj.params import ParameterError, Robot, SearchSpace
from snakemj.pipeline.reference_study import grid_points, kinematic_objective
from snakemj.study import budget
from snakemj.study.grid import compute_grid
from snakemj.study.optimality import (
    CheckSettings,
    DensifySettings,
    check,
    densify,
    envelope,
    gap_targets,
    perturbations,
    prune,
    with_dense,
)
from snakemj.study.indicators import reference_power
from snakemj.study.reference import RefineSettings, refine, union_front

SPACE = SearchSpace()


def _front(v, P):
    v, P = np.asarray(v, dtype=float), np.asarray(P, dtype=float)
    return np.zeros((len(v), 3)), P, v


def test_prune_drops_a_bump_between_close_neighbours_only():
    v = np.array([1.0, 1.01, 1.02, 1.5, 2.0, 2.01, 2.02])
    P = 3.0 * v**2
    P[1] *= 1.01  # a non-optimal point between two close optimal ones
    P[3] *= 1.01  # the same between neighbours 70 % apart: kept (the chord is no guide)
    _, Pk, vk = prune(_front(v, P), span=0.04)
    assert 1.01 not in vk and 1.5 in vk
    assert len(vk) == len(v) - 1
    # A power law is straight in (log v, log P): nothing on it is pruned.
    assert len(prune(_front(v, 3.0 * v**2), span=0.04)[2]) == len(v)


def test_the_envelope_of_interleaved_fronts_never_lies_above_one_of_their_gaits():
    """Two searches' fronts, one 1 % above the other and interleaved with it in speed: the
    envelope drops the higher points between close lower ones (no zigzag), keeps the
    higher ones where the lower front has no points, and its interpolation lies at or
    below every gait of both."""
    v_low = np.concatenate([np.linspace(1.0, 2.0, 41), np.linspace(3.0, 4.0, 11)])
    v_high = np.concatenate([np.linspace(1.0125, 1.9875, 40), np.linspace(2.1, 2.9, 9)])
    low, high = _front(v_low, 3.0 * v_low**2), _front(v_high, 3.03 * v_high**2)
    _, P, v = envelope(low, high, span=0.04)
    # (points on a straight stretch in log-log may go: the interpolation is the same)
    np.testing.assert_allclose(reference_power(np.column_stack([P, v]), v_low),
                               3.0 * v_low**2, rtol=1e-9)
    assert not set(v_high[:40]) & set(v)  # between close lower neighbours: dropped
    assert set(v_high[40:]) <= set(v)  # the lower front's gap 2-3 m/s: kept
    ref = np.column_stack([P, v])
    for _, Pp, vp in (low, high):
        assert (reference_power(ref, vp) <= Pp * (1 + 1e-9)).all()
    # A plain union keeps the higher points: every point, interleaved: it zigzags.
    _, Pu, vu = union_front(low, high)
    assert len(vu) == len(v_low) + len(v_high)


def test_gap_targets_close_every_gap():
    speeds = np.array([1.0, 1.05, 2.0])
    t = gap_targets(speeds, 1.0, 2.0, max_gap=0.01)
    allv = np.log(np.sort(np.concatenate([speeds, t])))
    assert np.diff(allv).max() <= 0.01 + 1e-12
    assert gap_targets(np.linspace(1, 2, 200), 1.0, 2.0, 0.01).size == 0


def test_perturbations_repeat_with_their_seed_and_stay_in_bounds():
    v = np.geomspace(0.5, 7.0, 50)
    X = np.column_stack([np.full(50, 0.3), np.full(50, 1.0), np.linspace(0.5, 5, 50)])
    front = (X, 3.0 * v**2, v)
    s = CheckSettings(samples=500, centres=20, seed=4)
    a, b = perturbations(front, SPACE, s), perturbations(front, SPACE, s)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, perturbations(front, SPACE, CheckSettings(samples=500,
                                                                           centres=20, seed=5)))
    assert (a >= SPACE.lower).all() and (a <= SPACE.upper).all()
    with pytest.raises(ParameterError):
        CheckSettings(scales=(0.0,))


@pytest.fixture(scope="module")
def small_reference(tmp_path_factory):
    """A 4-link robot's kinematic front refined at 8 targets from a coarse grid."""
    robot = Robot(n_links=4)
    objective = kinematic_objective(robot, nthread=1)
    grid = compute_grid(budget.grid_spec((8, 8, 5), SPACE), robot, backend="kinematic",
                        ground="viscous", cache_dir=tmp_path_factory.mktemp("grid"))
    ref = refine(objective, grid_points(grid), space=SPACE,
                 settings=RefineSettings(n_targets=8, max_passes=2))
    return objective, ref


def test_a_front_refined_at_its_targets_only_fails_the_dense_check(small_reference):
    objective, ref = small_reference
    result = check(objective, (ref.X, ref.power, ref.speed), space=SPACE,
                   settings=CheckSettings(samples=2000, centres=60, seed=11))
    # Between 8 targets the front holds grid nodes: perturbations find gaits far below it.
    assert not result.passed and result.worst_excess_pct < -1.0
    assert result.share_below_0_2pct > 0.01


def test_densified_front_passes_an_independent_dense_check(small_reference):
    objective, ref = small_reference
    settings = DensifySettings(max_gap=0.02, max_rounds=4,
                               check=CheckSettings(samples=2000, centres=60, seed=0))
    dense = densify(objective, ref, space=SPACE, settings=settings)
    assert dense.converged and dense.optimality["passed"]
    assert len(dense.searches) > 20
    # The test's own check, with seeds no round of the densification used.
    for seed in (101, 202):
        result = check(objective, (dense.X, dense.power, dense.speed), space=SPACE,
                       settings=CheckSettings(samples=3000, centres=80, seed=seed))
        assert result.checked > 2000
        assert result.worst_excess_pct >= -0.2, seed
    # Densifying only lowers the front: no gait the refinement simulated lies below it.
    merged = with_dense(ref, dense)
    from snakemj.study.indicators import reference_power

    inside = (ref.speed >= merged.speed.min()) & (ref.speed <= merged.speed.max())
    below = ref.power[inside] / reference_power(merged.front, ref.speed[inside]) - 1
    assert below.min() >= -1e-9
    assert len(merged.optima()) > len([r for r in ref.passes[-1] if np.isfinite(r.target)])
