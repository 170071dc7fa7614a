"""Tests of snakemj.engine.evaluators: the one seam that says where gaits are simulated.

A cluster's evaluator must give the local engine's numbers bit for bit: its tasks are the
local batches (the opening batch of a long call included), each simulated whole.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from snakemj.engine.distributed import SCHEDULER_ENV, DaskEvaluator, batch_indices  # noqa: E402
from snakemj.engine.evaluate import (  # noqa: E402
    FIRST_BATCH,
    evaluate,
    evaluate_batch,
    evaluate_batches,
)
from snakemj.engine.evaluation import FIELDS, Evaluation  # noqa: E402
from snakemj.engine.evaluators import LocalEvaluator, evaluator_for  # noqa: E402
from snakemj.engine.setup import Setup  # noqa: E402
from snakemj.params import ParameterError, Robot, Simulation  # noqa: E402
from snakemj.study.validate import cross_validation  # noqa: E402

CHEAP = Simulation(settle_time=0.2, max_cycles=2)  # short settling, at most 2 cycles
VISCOUS = Setup(backend="mujoco", ground="viscous", sim=CHEAP)


def random_gaits(count: int, seed: int) -> np.ndarray:
    # omega 3-5 rad/s keeps the MuJoCo runs short.
    rng = np.random.default_rng(seed)
    return np.column_stack([np.radians(rng.uniform(10.0, 60.0, count)),
                            np.radians(rng.uniform(30.0, 120.0, count)),
                            rng.uniform(3.0, 5.0, count)])


def assert_same(a: Evaluation, b: Evaluation) -> None:
    np.testing.assert_array_equal(a.gaits, b.gaits)
    for name in FIELDS + ("steady", "status"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.backend, a.ground) == (b.backend, b.ground)


# --- choosing the evaluator (no cluster needed) -------------------------------------------

def test_evaluator_for_reads_the_option_then_the_environment() -> None:
    assert isinstance(evaluator_for(None, environ={}), LocalEvaluator)
    assert isinstance(evaluator_for("", environ={SCHEDULER_ENV: "tcp://h:1"}), LocalEvaluator)
    cluster = evaluator_for(None, environ={SCHEDULER_ENV: "h:1"})
    assert isinstance(cluster, DaskEvaluator) and cluster.address == "tcp://h:1"
    assert evaluator_for("tls://c:2", environ={SCHEDULER_ENV: "h:1"}).address == "tls://c:2"
    assert LocalEvaluator.side_by_side is False and DaskEvaluator.side_by_side is True
    with pytest.raises(ParameterError, match=SCHEDULER_ENV):
        evaluator_for(None, environ={SCHEDULER_ENV: "h"})
    with pytest.raises(ParameterError, match="retries"):
        DaskEvaluator("tcp://h:1", retries=-1)


def test_local_evaluator_is_the_engine() -> None:
    G = random_gaits(5, seed=1)
    local = LocalEvaluator()
    assert_same(local(G, backend="kinematic"), evaluate(G, backend="kinematic"))
    for (i, a), (j, b) in zip(local.batches(G, backend="kinematic", batch_size=2),
                              evaluate_batches(G, backend="kinematic", batch_size=2),
                              strict=True):
        np.testing.assert_array_equal(i, j)
        assert_same(a, b)


def test_the_plan_keeps_the_opening_batch() -> None:
    G = random_gaits(6 * FIRST_BATCH + 4, seed=2)  # long enough for an opening batch
    sizes = [len(c) for c in batch_indices(G, 64)]
    assert sizes == [FIRST_BATCH, 64, len(G) - FIRST_BATCH - 64]
    assert [len(c) for c in batch_indices(G, 64, backend="kinematic")] == [64, len(G) - 64]


def test_one_batch_is_simulated_whole() -> None:
    G = random_gaits(7, seed=3)
    setup = Setup(backend="kinematic")
    assert_same(evaluate_batch(G, setup=setup), evaluate(G, setup=setup, batch_size=7))
    with pytest.raises(ParameterError, match="step_control"):
        evaluate_batch(G, setup=setup, step_control=True)


def test_bad_options_fail_before_connecting() -> None:
    unreachable = DaskEvaluator("tcp://127.0.0.1:1", connect_timeout=1.0)
    with pytest.raises(ParameterError, match="batch_size"):
        unreachable(random_gaits(2, seed=4), batch_size=0)
    with pytest.raises(ParameterError, match="step_control"):
        unreachable(random_gaits(2, seed=4), backend="kinematic", step_control=True)
    assert len(unreachable(np.zeros((0, 3)), backend="kinematic")) == 0  # nothing to send
    with pytest.raises(ParameterError, match="cannot reach"):
        unreachable(random_gaits(2, seed=4), backend="kinematic")


# --- on the cluster -----------------------------------------------------------------------

def test_cluster_batches_are_the_local_batches(cluster) -> None:
    """A long MuJoCo call: the opening batch and the rest, each as the local engine runs it."""
    G = random_gaits(6 * FIRST_BATCH, seed=5)
    local = {tuple(idx): part for idx, part in evaluate_batches(G, setup=VISCOUS, batch_size=40)}
    assert [len(k) for k in local] == [FIRST_BATCH, 40, 40]
    with DaskEvaluator(cluster.scheduler_address) as evaluator:
        got = {tuple(idx): part for idx, part in evaluator.batches(G, setup=VISCOUS,
                                                                   batch_size=40)}
        assert set(got) == set(local)
        for key, part in local.items():
            assert_same(got[key], part)
        calls: list[int] = []
        whole = evaluator(G, setup=VISCOUS, batch_size=40, progress=calls.append)
    assert_same(whole, evaluate(G, setup=VISCOUS, batch_size=40))
    assert sorted(calls) == sorted([FIRST_BATCH, 40, 40])


def test_a_consumer_that_stops_cancels_the_rest(cluster) -> None:
    G = random_gaits(12, seed=6)
    with distributed.Client(cluster, set_as_default=False) as client, \
            DaskEvaluator(cluster.scheduler_address) as evaluator:
        batches = evaluator.batches(G, setup=VISCOUS, batch_size=1)
        next(batches)
        batches.close()

        def tasks(dask_scheduler) -> int:
            return len(dask_scheduler.tasks)

        deadline = time.monotonic() + 30.0
        while client.run_on_scheduler(tasks) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert client.run_on_scheduler(tasks) == 0


def test_validation_on_a_cluster_equals_the_local_rows(cluster) -> None:
    gaits = ((30.0, 60.0, 3.0), (45.0, 90.0, 4.0))
    robot = Robot()
    local = cross_validation(robot, gaits_deg=gaits, sim=CHEAP)
    ticks: list[tuple] = []
    with DaskEvaluator(cluster.scheduler_address) as evaluator:
        got = cross_validation(robot, gaits_deg=gaits, sim=CHEAP, evaluator=evaluator,
                               progress=lambda *a: ticks.append(a))
    assert [r.as_dict() for r in got] == [r.as_dict() for r in local]
    assert len(ticks) == 8


def test_optimal_gait_on_a_cluster_equals_the_local_one(cluster) -> None:
    """``snakemj optimise``'s search sends the chosen model's gaits through the evaluator:
    on a cluster every search takes the same path and ends on the same numbers."""
    import snakemj

    robot = Robot(n_links=4)
    local = snakemj.optimal_gait([2.0], robot, backend="kinematic", nthread=1)
    with DaskEvaluator(cluster.scheduler_address) as evaluator:
        remote = snakemj.optimal_gait([2.0], robot, backend="kinematic", nthread=1,
                                      evaluator=evaluator)
    np.testing.assert_array_equal(remote.power, local.power)
    np.testing.assert_array_equal(remote.speed, local.speed)
    np.testing.assert_array_equal(remote.gaits, local.gaits)
