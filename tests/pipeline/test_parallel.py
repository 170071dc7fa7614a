"""Stages in worker processes: the same results as in this process, cached as they arrive."""

import functools

import numpy as np
import pytest

from snakemj.engine.evaluate import evaluate
from snakemj.params import Robot
from snakemj.pipeline.cache import result_to_dict
from snakemj.pipeline.parallel import Job, pa_job, parallel_map, run_stages, study_job
from snakemj.pipeline.reference_study import StageContext
from snakemj.study import budget
from snakemj.study.optimize import run_nsga2
from snakemj.study.surrogate import CubicSurrogate

ROBOT = Robot(n_links=4)
SPEC = budget.grid_spec((5, 5, 4))
OPTIONS = dict(method="convolution", pop=12, gen=6, v_max=7.5, space=SPEC.extent)


def _grid():
    e = evaluate(SPEC.gaits(), ROBOT, backend="kinematic")
    return SPEC.axes, np.stack([e.power, e.speed], axis=-1).reshape(SPEC.shape + (2,))


def _ctx(tmp_path):
    return StageContext(config=None, cache=tmp_path, timings={}, report=lambda *a: None,
                        nthread=2)


def test_a_stage_computed_in_a_worker_is_the_stage_computed_here(tmp_path):
    axes, objectives = _grid()
    jobs = [Job("pa", f"PA seed {seed}", {"seed": seed, "robot": robot is not None},
                functools.partial(pa_job, axes, objectives, seed=seed, robot=robot, **OPTIONS))
            for seed in (0, 1) for robot in (None, ROBOT)]
    ctx = _ctx(tmp_path)
    out = run_stages(ctx, jobs, workers=2)
    here = [j.work() for j in jobs]
    assert out == here
    assert not any(t.cached for t in ctx.timings.values())
    assert all(t.computed_seconds > 0 for t in ctx.timings.values())
    # Without a robot the job is the main pipeline's PA: NSGA-II on the surrogate as before.
    surrogate = CubicSurrogate(axes, objectives, method="convolution", nan_policy="nearest")
    old = run_nsga2(lambda X: tuple(surrogate(X).T), pop_size=12, n_gen=6, seed=1, v_max=7.5,
                    space=SPEC.extent)
    assert out[2] == result_to_dict(old)
    # With one, its front re-simulated on the perfect-tracking model.
    e = evaluate(np.asarray(out[1]["X"]), ROBOT, backend="kinematic")
    assert out[1]["power"] == e.power.tolist() and out[1]["speed"] == e.speed.tolist()
    # A second run reads every stage back.
    again = _ctx(tmp_path)
    assert run_stages(again, jobs, workers=2) == out
    assert all(t.cached for t in again.timings.values())


def test_study_seeds_over_processes(tmp_path):
    axes, objectives = _grid()
    work = functools.partial(study_job, axes=axes, objectives=objectives, method="convolution",
                             pop0=6, gen0=3, cycles=2, v_max=7.5, space=SPEC.extent)
    spread = parallel_map(work, [0, 1, 2], workers=2)
    assert spread == [work(s) for s in (0, 1, 2)]
    evaluations = [cycle[0] for cycle in spread[0]]
    assert evaluations == [6 * 3, 12 * 6]


def test_an_interruption_keeps_what_the_workers_finished(tmp_path):
    """Ctrl-C while the second stage is awaited: the first and third are stored all the same."""
    axes, objectives = _grid()
    small = dict(OPTIONS, pop=8, gen=3)
    jobs = [Job("pa", f"PA seed {seed}", {"seed": seed},
                functools.partial(pa_job, axes, objectives, seed=seed, **small))
            for seed in range(3)]
    calls = []

    def report(label, done, total):
        calls.append(label)
        if label == "PA seed 1" and calls.count(label) == 1:
            raise KeyboardInterrupt

    ctx = StageContext(config=None, cache=tmp_path, timings={}, report=report, nthread=3)
    with pytest.raises(KeyboardInterrupt):
        run_stages(ctx, jobs, workers=3)
    assert len(list(tmp_path.glob("pa-*.json"))) == 3  # all three ran in a worker
    again = _ctx(tmp_path)
    assert run_stages(again, jobs, workers=3) == [j.work() for j in jobs]
    assert all(t.cached for t in again.timings.values())
