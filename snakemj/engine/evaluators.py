"""Where gaits are simulated, chosen once: this process, or a Dask cluster.

An :class:`Evaluator` is called like :func:`~snakemj.engine.evaluate.evaluate` and has
:meth:`Evaluator.batches` like :func:`~snakemj.engine.evaluate.evaluate_batches`. The
command line builds one from ``--scheduler`` or ``SNAKEMJ_SCHEDULER``
(:func:`evaluator_for`) and hands it down; the pipeline's simulating stages (the grids,
NSGA-II on the simulation, the model's reference fronts) call it instead of
:func:`~snakemj.engine.evaluate.evaluate`, and take None for this process.

* :class:`LocalEvaluator`: :func:`~snakemj.engine.evaluate.evaluate` and
  :func:`~snakemj.engine.evaluate.evaluate_batches` themselves.
* :class:`~snakemj.engine.distributed.DaskEvaluator`: every batch of the local plan is a
  task on the cluster, so that its numbers equal the local ones bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Protocol, Sequence

import numpy as np

from snakemj.engine.distributed import DaskEvaluator, scheduler_address
from snakemj.engine.evaluate import Progress, evaluate, evaluate_batches
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.setup import Setup
from snakemj.params import Controller, Gait, Robot, Simulation

__all__ = ["DaskEvaluator", "Evaluator", "LocalEvaluator", "evaluator_for"]


class Evaluator(Protocol):
    """Scores gaits as :func:`~snakemj.engine.evaluate.evaluate` does, somewhere.

    Both methods take :func:`~snakemj.engine.evaluate.evaluate`'s arguments and give its
    numbers bit for bit; ``close`` releases what the evaluator holds (a connection), and
    the evaluator is a context manager that closes on exit.
    """

    # Whether calls made at once run side by side (a cluster's workers) rather than
    # share this machine's cores, each of which a local call already keeps busy.
    side_by_side: bool

    def __call__(
        self,
        gaits: Gait | Sequence[Gait] | np.ndarray,
        robot: Robot = ...,
        *,
        backend: str = ...,
        ground: str = ...,
        controller: Controller = ...,
        sim: Simulation = ...,
        nthread: int | None = ...,
        batch_size: int | None = ...,
        progress: Progress | None = ...,
        step_control: bool | None = ...,
        setup: Setup | None = ...,
    ) -> Evaluation:
        """An :class:`Evaluation` of shape (B,) in the order of ``gaits``."""
        ...

    def batches(
        self,
        gaits: Gait | Sequence[Gait] | np.ndarray,
        robot: Robot = ...,
        *,
        backend: str = ...,
        ground: str = ...,
        controller: Controller = ...,
        sim: Simulation = ...,
        nthread: int | None = ...,
        batch_size: int | None = ...,
        step_control: bool | None = ...,
        setup: Setup | None = ...,
    ) -> Iterator[tuple[np.ndarray, Evaluation]]:
        """(indices into ``gaits``, their Evaluation) per batch of the local plan."""
        ...

    def close(self) -> None:
        """Release what the evaluator holds."""
        ...

    def __enter__(self) -> "Evaluator": ...

    def __exit__(self, *exc: object) -> None: ...


class LocalEvaluator:
    """This process: :func:`~snakemj.engine.evaluate.evaluate` and ``evaluate_batches``."""

    side_by_side = False  # a call keeps every core busy

    def __repr__(self) -> str:
        return "LocalEvaluator()"

    def __call__(self, gaits, robot: Robot = Robot(), **options) -> Evaluation:
        """:func:`~snakemj.engine.evaluate.evaluate` with the same arguments."""
        return evaluate(gaits, robot, **options)

    def batches(self, gaits, robot: Robot = Robot(), **options
                ) -> Iterator[tuple[np.ndarray, Evaluation]]:
        """:func:`~snakemj.engine.evaluate.evaluate_batches` with the same arguments."""
        return evaluate_batches(gaits, robot, **options)

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self) -> "LocalEvaluator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def evaluator_for(scheduler: str | None, *,
                  environ: Mapping[str, str] | None = None) -> Evaluator:
    """The evaluator of a ``--scheduler`` value: a cluster's, or this process's.

    Args:
        scheduler: the command line's value; None reads ``SNAKEMJ_SCHEDULER``, and an
            empty value (either source) means this process (see
            :func:`~snakemj.engine.distributed.scheduler_address`).
        environ: where to read the variable (default ``os.environ``).

    Returns:
        A :class:`~snakemj.engine.distributed.DaskEvaluator` of the address (it connects at
        its first call), or a :class:`LocalEvaluator`.

    Raises:
        ParameterError: for a malformed address; the message names its source.
    """
    address = scheduler_address(scheduler, environ=environ)
    return LocalEvaluator() if address is None else DaskEvaluator(address)
