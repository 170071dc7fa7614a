"""The budget study: NSGA-II run together over seeds, curves and the budget to match."""

import functools

import numpy as np
import pytest

from snakemj.params import Controller, ParameterError, Robot, Simulation
from snakemj.study.budget import (
    archive_front,
    curve,
    evaluations_to_match,
    grid_spec,
    nsga2_histories,
    nsga2_histories_parallel,
)
from snakemj.study.grid import GridSpec, settings_dict
from snakemj.study.optimize import run_nsga2


def objective(X):
    a, b, w = X.T
    return w**2 * (1 + (b - 1) ** 2) * a, w * np.sin(a)


def test_histories_are_the_runs_made_alone():
    histories = nsga2_histories(objective, seeds=[0, 3], pop_size=12, n_gen=9)
    for seed, h in zip([0, 3], histories):
        alone = run_nsga2(objective, pop_size=12, n_gen=9, seed=seed)
        assert len(h) == 9 and h[-1].evaluations == alone.n_evaluations == 108
        assert [g.evaluations for g in h] == [12 * (k + 1) for k in range(9)]
        assert np.array_equal(h[-1].power, alone.power)
        assert np.array_equal(h[-1].speed, alone.speed)


def test_archive_holds_every_simulated_gait_and_dominates_the_population():
    """The archive readout is the front of every gait the run simulated: its size grows with
    the budget and each population front is weakly dominated by it (every member of a
    population was simulated), which the population readout at most 12 points cannot be."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    h = nsga2_histories(objective, seeds=[1], pop_size=12, n_gen=15)[0]
    assert all(len(g.simulated) == 12 for g in h)
    for k, g in enumerate(h):
        archive = archive_front([x.simulated for x in h[:k + 1]])
        sim = np.vstack([x.simulated for x in h[:k + 1]])
        # Exactly the non-dominated set of the simulated gaits, by pymoo's own sorting.
        flip = np.array([1.0, -1.0])
        first = NonDominatedSorting().do(np.unique(sim, axis=0) * flip,
                                         only_non_dominated_front=True)
        assert len(archive) == len(first)
        for p, v in g.front:
            assert np.any((archive[:, 0] <= p) & (archive[:, 1] >= v))
    assert len(archive_front([x.simulated for x in h])) > len(h[-1].power)


def test_histories_split_over_processes_are_the_histories_of_one():
    """Three seeds over two processes: every generation's front the same, bit for bit."""
    from snakemj.pipeline.reference_study import kinematic_objective

    make = functools.partial(kinematic_objective, Robot(n_links=3), nthread=1)
    options = dict(pop_size=8, n_gen=4)
    one = nsga2_histories(make(), seeds=[0, 1, 2], **options)
    split = nsga2_histories_parallel(make, seeds=[0, 1, 2], workers=2, **options)
    assert len(split) == 3
    for a, b in zip(one, split, strict=True):
        assert [g.evaluations for g in a] == [g.evaluations for g in b] == [8, 16, 24, 32]
        for ga, gb in zip(a, b, strict=True):
            assert np.array_equal(ga.power, gb.power) and np.array_equal(ga.speed, gb.speed)


def test_curve_and_match():
    evals = np.array([10, 20, 30, 40])
    values = np.array([[4.0, 3.0, 2.0, 1.0], [5.0, 2.5, 1.5, 1.0], [6.0, 4.0, 3.0, 2.0]])
    c = curve(evals, values)
    assert [p.median for p in c] == [5.0, 3.0, 2.0, 1.0]
    assert c[0].q25 == 4.5 and c[0].q75 == 5.5 and c[0].seeds == 3
    # The median falls to 2.0 at 30 evaluations; resampled seeds reach it at 20 to 40.
    m = evaluations_to_match(evals, values, 2.0)
    assert m["evaluations"] == 30
    assert m["ci"][0] >= 20 and m["ci"][1] <= 40 and m["reached_share"] == 1.0
    never = evaluations_to_match(evals, values, 0.5)
    assert never["evaluations"] is None and never["ci"] == [None, None]


def test_grid_spec_spans_the_bounds():
    # 30 x 30 x 10 is the report's grid, with the very same settings (and cache key).
    spec = grid_spec((30, 30, 10))
    assert spec == GridSpec()
    robot = Robot()
    kw = dict(backend="kinematic", ground="viscous", controller=Controller(), sim=Simulation())
    assert settings_dict(spec, robot, **kw) == settings_dict(GridSpec(), robot, **kw)
    assert grid_spec((4, 5, 6)).shape == (4, 5, 6)
    with pytest.raises(ParameterError, match="at least 4"):
        grid_spec((3, 4, 4))
