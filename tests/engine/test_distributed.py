"""Tests of snakemj.engine.distributed on a two-process LocalCluster bound to loopback.

Distributed results must equal the local evaluate() bit for bit (the chunks are
the local batches), including when a worker process is killed mid-batch.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from snakemj.engine.distributed import (  # noqa: E402
    SCHEDULER_ENV,
    batch_indices,
    evaluate_distributed,
    scheduler_address,
)
from snakemj.engine.evaluate import evaluate  # noqa: E402
from snakemj.engine.evaluation import FIELDS, Evaluation  # noqa: E402
from snakemj.params import ParameterError, Simulation  # noqa: E402

# Cheap MuJoCo measurement: short settling, at most 2 cycles, omega 3-5 rad/s.
CHEAP = Simulation(settle_time=0.2, max_cycles=2)
MUJOCO_GAITS = np.array([
    [np.radians(30.0), np.radians(60.0), 4.0],
    [np.radians(45.0), np.radians(90.0), 5.0],
    [np.radians(20.0), np.radians(40.0), 3.0],
])


def random_gaits(count: int, seed: int) -> np.ndarray:
    # omega >= 2 rad/s keeps the perfect-tracking orbit short (cheap one-gait batches).
    rng = np.random.default_rng(seed)
    return np.column_stack([
        np.radians(rng.uniform(3.0, 90.0, count)),
        np.radians(rng.uniform(6.0, 180.0, count)),
        rng.uniform(2.0, 5.0, count),
    ])


def assert_same(a: Evaluation, b: Evaluation) -> None:
    np.testing.assert_array_equal(a.gaits, b.gaits)
    for name in FIELDS + ("steady", "status"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.backend, a.ground) == (b.backend, b.ground)


@pytest.fixture(scope="module")
def client(cluster):
    with distributed.Client(cluster, set_as_default=False) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


# --- scheduler_address ---------------------------------------------------------

@pytest.mark.parametrize("value, expected", [
    ("tcp://127.0.0.1:8786", "tcp://127.0.0.1:8786"),
    ("  tcp://node-7.cluster.local:9000 ", "tcp://node-7.cluster.local:9000"),
    ("TLS://head:8786", "tls://head:8786"),
    ("10.0.0.5:8786", "tcp://10.0.0.5:8786"),
    ("tcp://[::1]:8786", "tcp://[::1]:8786"),
    ("", None),
])
def test_scheduler_address_valid(value, expected) -> None:
    assert scheduler_address(value, environ={}) == expected


@pytest.mark.parametrize("value", [
    "127.0.0.1", "tcp://127.0.0.1", "tcp://:8786", "tcp://host:port", "tcp://host:0",
    "tcp://host:70000", "http://host:8786", "inproc://host:1", "tcp://a b:8786",
    "tcp://host:8786/path", "tcp://-host:8786",
])
def test_scheduler_address_malformed(value) -> None:
    with pytest.raises(ParameterError, match="scheduler"):
        scheduler_address(value, environ={})


def test_scheduler_address_environment(monkeypatch) -> None:
    assert scheduler_address(None, environ={}) is None
    assert scheduler_address(None, environ={SCHEDULER_ENV: "tcp://h:1"}) == "tcp://h:1"
    assert scheduler_address(None, environ={SCHEDULER_ENV: " "}) is None
    # The command-line value wins, and an empty one forces a local run.
    assert scheduler_address("tcp://c:2", environ={SCHEDULER_ENV: "tcp://h:1"}) == "tcp://c:2"
    assert scheduler_address("", environ={SCHEDULER_ENV: "tcp://h:1"}) is None
    with pytest.raises(ParameterError, match=SCHEDULER_ENV):
        scheduler_address(None, environ={SCHEDULER_ENV: "h"})
    monkeypatch.setenv(SCHEDULER_ENV, "tcp://from-env:8786")
    assert scheduler_address(None) == "tcp://from-env:8786"
    monkeypatch.delenv(SCHEDULER_ENV)
    assert scheduler_address(None) is None


# --- argument checks (no cluster needed) -----------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    ({"scheduler": "nowhere"}, "malformed"),
    ({"scheduler": ""}, "scheduler must be"),
    ({"scheduler": "tcp://127.0.0.1:1", "batch_size": 0}, "batch_size"),
    ({"scheduler": "tcp://127.0.0.1:1", "retries": -1}, "retries"),
    ({"scheduler": "tcp://127.0.0.1:1", "nthread": 4}, "nthread"),
    ({"scheduler": "tcp://127.0.0.1:1", "family": "taper"}, "unknown evaluate option"),
    ({"scheduler": "tcp://127.0.0.1:1", "speed": 4}, "unknown evaluate option"),
    ({"scheduler": "tcp://127.0.0.1:1", "backend": "bullet"}, "backend"),
    ({"scheduler": "tcp://127.0.0.1:1", "ground": "ice"}, "ground"),
])
def test_bad_arguments_fail_before_connecting(kwargs, match) -> None:
    with pytest.raises(ParameterError, match=match):
        evaluate_distributed(MUJOCO_GAITS, **kwargs)


def test_unreachable_scheduler() -> None:
    start = time.perf_counter()
    with pytest.raises(ParameterError, match="cannot reach"):
        evaluate_distributed(MUJOCO_GAITS, scheduler="tcp://127.0.0.1:1", connect_timeout=1.0)
    assert time.perf_counter() - start < 15.0


def test_batches_follow_local_batches() -> None:
    G = random_gaits(11, seed=3)
    chunks = batch_indices(G, 4)
    assert [len(c) for c in chunks] == [4, 4, 3]
    np.testing.assert_array_equal(np.sort(np.concatenate(chunks)), np.arange(11))
    period = 2 * np.pi / G[np.concatenate(chunks), 2]
    assert np.all(np.diff(period) <= 0)


# --- against the local evaluate ------------------------------------------------------

@pytest.mark.parametrize("batch_size", [1, 3, 64])
def test_kinematic_equals_local(cluster, batch_size) -> None:
    G = random_gaits(7, seed=batch_size)
    calls: list[int] = []
    got = evaluate_distributed(G, scheduler=cluster.scheduler_address, batch_size=batch_size,
                               backend="kinematic", progress=calls.append)
    assert_same(got, evaluate(G, backend="kinematic", batch_size=batch_size, nthread=1))
    assert sum(calls) == len(G) and len(calls) == -(-len(G) // batch_size)
    # Another batch composition agrees to rounding only (BLAS, batch-wide Newton stop).
    other = evaluate(G, backend="kinematic")
    for name in ("power", "speed", "dissipated"):
        np.testing.assert_allclose(getattr(got, name), getattr(other, name), rtol=1e-7)


def test_mujoco_viscous_equals_local(cluster) -> None:
    got = evaluate_distributed(MUJOCO_GAITS, scheduler=cluster.scheduler_address, batch_size=1,
                               backend="mujoco", ground="viscous", sim=CHEAP)
    local = evaluate(MUJOCO_GAITS, backend="mujoco", ground="viscous", sim=CHEAP,
                     batch_size=1, nthread=1)
    assert_same(got, local)
    assert np.all(got.ok) and np.all(got.power > 0)


def test_duplicate_batches_and_single_gait(cluster) -> None:
    G = np.repeat(random_gaits(1, seed=9), 3, axis=0)
    calls: list[int] = []
    got = evaluate_distributed(G, scheduler=cluster.scheduler_address, batch_size=1,
                               backend="kinematic", progress=calls.append)
    assert_same(got, evaluate(G, backend="kinematic", batch_size=1))
    assert calls == [1, 1, 1]
    one = evaluate_distributed(G[0], scheduler=cluster.scheduler_address, backend="kinematic")
    assert_same(one, got.take(np.array([0])))


def test_worker_killed_mid_batch(cluster, client) -> None:
    # Six one-gait MuJoCo chunks on two workers; when the first chunk finishes,
    # SIGKILL the worker process that holds the most unfinished tasks.
    G = np.concatenate([MUJOCO_GAITS,
                        np.column_stack([MUJOCO_GAITS[::-1, :2], [3.5, 4.5, 5.0]])])
    killed: dict[str, object] = {}

    def kill_busiest(done: int) -> None:
        if killed:
            return
        processing = client.processing()
        address, keys = max(processing.items(), key=lambda kv: len(kv[1]))
        assert keys, f"no task in flight to lose: {processing}"
        nanny = next(w for w in cluster.workers.values() if w.worker_address == address)
        pid = nanny.process.process.pid
        os.kill(pid, signal.SIGKILL)
        killed.update(address=address, pid=pid, keys=list(keys))

    got = evaluate_distributed(G, scheduler=cluster.scheduler_address, batch_size=1,
                               backend="mujoco", ground="viscous", sim=CHEAP,
                               progress=kill_busiest)
    assert killed, "the worker was never killed"
    # The killed process is gone and its address left the cluster.
    with pytest.raises(ProcessLookupError):
        for _ in range(100):
            os.kill(killed["pid"], 0)
            time.sleep(0.1)
    assert killed["address"] not in client.scheduler_info()["workers"]
    local = evaluate(G, backend="mujoco", ground="viscous", sim=CHEAP, batch_size=1, nthread=1)
    assert_same(got, local)
