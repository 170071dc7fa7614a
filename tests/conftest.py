"""Shared fixtures: small, fast settings and gaits used across the test modules."""

import os
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")
warnings.filterwarnings("ignore", message=".*DISPLAY.*")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from snakemj.engine.evaluate import evaluate, evaluate_batches  # noqa: E402
from snakemj.params import Gait, Simulation  # noqa: E402

# A cheap measurement: short settling, at most 3 cycles. Accurate enough for
# cross-backend comparisons because every backend sees the same settings.
FAST = Simulation(settle_time=0.3, min_cycles=1, max_cycles=3)


@pytest.fixture
def fast_sim() -> Simulation:
    return FAST


def gait_array(*gaits_deg: tuple[float, float, float]) -> np.ndarray:
    return np.stack([Gait.from_degrees(*g).as_array() for g in gaits_deg])


class CountingEvaluate:
    """Wraps evaluate and counts the calls and the gaits passed to it."""

    def __init__(self) -> None:
        self.gaits = 0
        self.calls = 0

    def __call__(self, gaits, *args, **kwargs):
        self.calls += 1
        self.gaits += len(gaits)
        return evaluate(gaits, *args, **kwargs)


class CountingBatches:
    """Wraps evaluate_batches and counts the batches and the gaits it yields."""

    def __init__(self) -> None:
        self.gaits = 0
        self.batches = 0

    def __call__(self, *args, **kwargs):
        for idx, part in evaluate_batches(*args, **kwargs):
            self.batches += 1
            self.gaits += len(idx)
            yield idx, part


@pytest.fixture(scope="module")
def cluster():
    """A local Dask cluster of two single-threaded worker processes (per test module)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, silence_logs=50,
    ) as c:
        yield c
