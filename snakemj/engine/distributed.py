"""Evaluation on a Dask cluster: :class:`DaskEvaluator` and :func:`evaluate_distributed`.

Everything stays local by default: :func:`scheduler_address` returns None unless
an address is given or ``SNAKEMJ_SCHEDULER`` is set, and nothing here starts a
scheduler or a worker. Given the address of a running ``dask scheduler``
(``tcp://HOST:PORT``), the gaits are cut into the batches the local call would
simulate and every batch is one pure task on some worker,
:func:`snakemj.engine.evaluate.evaluate_batch` on one thread.

The batches are those of :func:`snakemj.engine.evaluate.batch_plan` for the same
``batch_size``: ordered by period, longest first, the opening batch of a call of
many gaits included. A worker therefore integrates the same batch the local call
does, and the result is bit-identical to ``evaluate(gaits, robot,
batch_size=batch_size, **options)``, in the order of ``gaits``, whatever the
backend does inside a batch. (Per-gait values that depend on the batch, e.g.
through BLAS kernels chosen by array shape, were measured at the 1e-9 relative
level; a call with another ``batch_size`` is only guaranteed to agree to
rounding.) Longest periods first is also the order that balances load best: the
slowest batches start first. The batch is the unit of distribution: a call that
the local engine simulates as one batch (an NSGA-II population) runs as one task.

Fault tolerance: when a worker dies the scheduler reschedules the tasks it was
running or holding on the remaining workers (and the nanny restarts it), so no
result is lost; a task whose workers die more than
``distributed.scheduler.allowed-failures`` times (default 3) fails with
``KilledWorker``. ``retries`` re-runs a task that raised (a worker out of
memory, a transient import error).
"""

from __future__ import annotations

import inspect
import os
import re
import threading
from collections.abc import Iterator
from typing import Any, Mapping, Sequence

import numpy as np

from snakemj.engine.evaluate import (
    DEFAULT_BATCH,
    KINEMATIC_BATCH,
    Progress,
    batch_plan,
    check_backend,
    evaluate,
    evaluate_batch,
    evaluate_batches,
)
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.setup import Setup, setup_for
from snakemj.model.mjcf import check_ground
from snakemj.params import Controller, Gait, ParameterError, Robot, Simulation, require_int
from snakemj.physics.gait import as_gait_array

SCHEDULER_ENV = "SNAKEMJ_SCHEDULER"
PROTOCOLS: tuple[str, ...] = ("tcp", "tls")
CONNECT_TIMEOUT = 10.0  # s, to reach the scheduler before giving up
RETRIES = 2  # extra runs of a batch whose task raised

# Options the caller may pass through to evaluate(); the others are fixed here.
_FIXED = ("gaits", "robot", "nthread", "progress")
# A family's gaits go to a cluster as their waveforms (GaitFamily.waveforms).
_OPTIONS = tuple(p for p in inspect.signature(evaluate).parameters
                 if p not in _FIXED + ("batch_size", "family"))

_ADDRESS = re.compile(
    r"^(?:(?P<proto>[A-Za-z][A-Za-z0-9+.-]*)://)?"
    r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
    r":(?P<port>[0-9]{1,5})$"
)


def scheduler_address(
    cli_value: str | None, *, environ: Mapping[str, str] | None = None
) -> str | None:
    """The Dask scheduler to use, or None to evaluate locally.

    The command-line value wins; when it is None the environment variable
    ``SNAKEMJ_SCHEDULER`` is read. An empty or blank value (either source) means
    local, so ``--scheduler ''`` overrides an exported variable.

    Args:
        cli_value: ``tcp://HOST:PORT``, ``tls://HOST:PORT`` or ``HOST:PORT``
            (taken as tcp); HOST is a name, an IPv4 address or ``[IPv6]``.
        environ: where to read the variable (default ``os.environ``).

    Returns:
        The normalised address ``PROTO://HOST:PORT``, or None.

    Raises:
        ParameterError: if the address is malformed, names another protocol or
            has a port outside 1-65535; the message names the source.
    """
    env = os.environ if environ is None else environ
    if cli_value is not None:
        return _parse_address(cli_value, source="--scheduler")
    return _parse_address(env.get(SCHEDULER_ENV), source=SCHEDULER_ENV)


def _parse_address(value: str | None, *, source: str) -> str | None:
    if value is None or not value.strip():
        return None
    value = value.strip()
    match = _ADDRESS.match(value)
    if match is None:
        raise ParameterError(
            f"{source}: malformed scheduler address {value!r}; expected tcp://HOST:PORT, "
            "e.g. tcp://127.0.0.1:8786"
        )
    proto = (match["proto"] or "tcp").lower()
    if proto not in PROTOCOLS:
        raise ParameterError(
            f"{source}: scheduler protocol must be one of {', '.join(PROTOCOLS)}, "
            f"got {proto!r} in {value!r}"
        )
    port = int(match["port"])
    if not 1 <= port <= 65535:
        raise ParameterError(f"{source}: scheduler port must be 1-65535, got {port} in {value!r}")
    return f"{proto}://{match['host']}:{port}"


def batch_indices(gaits: np.ndarray, batch_size: int, *, backend: str = "mujoco"
                  ) -> list[np.ndarray]:
    """Split gait indices into the batches the local :func:`evaluate` would use.

    Args:
        gaits: (B, 3) gait array.
        batch_size: gaits per batch, as the local ``batch_size``.
        backend: the backend's name (the perfect-tracking model has no opening batch).

    Returns:
        Index arrays into ``gaits``, longest periods first, each at most ``batch_size`` long:
        :func:`~snakemj.engine.evaluate.batch_plan`.
    """
    return batch_plan(as_gait_array(gaits), backend, batch_size)


class DaskEvaluator:
    """Gaits simulated on a Dask cluster, one task per local batch.

    The cluster's :class:`~snakemj.engine.evaluators.Evaluator`: called like
    :func:`~snakemj.engine.evaluate.evaluate`, with :meth:`batches` like
    :func:`~snakemj.engine.evaluate.evaluate_batches`, and bit-identical to them. One
    client is connected at the first call and held until :meth:`close` (or the end of
    a ``with`` block), so that a pipeline's many small calls share it.

    Args:
        scheduler: scheduler address, ``tcp://HOST:PORT`` (see :func:`scheduler_address`).
        retries: extra runs of a task that raised.
        connect_timeout: seconds to reach the scheduler.

    Raises:
        ParameterError: for a malformed address, ``retries`` < 0 or ``connect_timeout``
            <= 0.
    """

    side_by_side = True  # calls made at once run on different workers

    def __init__(self, scheduler: str, *, retries: int = RETRIES,
                 connect_timeout: float = CONNECT_TIMEOUT) -> None:
        address = _parse_address(scheduler, source="scheduler")
        if address is None:
            raise ParameterError(
                f"scheduler must be an address tcp://HOST:PORT, got {scheduler!r}")
        self.address = address
        self.retries = require_int("retries", retries, minimum=0)
        if not connect_timeout > 0:
            raise ParameterError(f"connect_timeout must be > 0 s, got {connect_timeout!r}")
        self.connect_timeout = float(connect_timeout)
        self._client: Any = None
        self._lock = threading.Lock()  # calls from several threads share one client

    def __repr__(self) -> str:
        return f"DaskEvaluator({self.address!r})"

    def __enter__(self) -> "DaskEvaluator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the client, if one was connected (a later call connects again)."""
        with self._lock:
            client, self._client = self._client, None
        if client is not None:
            client.close()

    def __call__(
        self,
        gaits: Gait | Sequence[Gait] | np.ndarray,
        robot: Robot = Robot(),
        *,
        backend: str = "mujoco",
        ground: str = "contact",
        controller: Controller = Controller(),
        sim: Simulation = Simulation(),
        nthread: int | None = None,
        batch_size: int | None = None,
        progress: Progress | None = None,
        step_control: bool | None = None,
        setup: Setup | None = None,
    ) -> Evaluation:
        """:func:`~snakemj.engine.evaluate.evaluate` on the cluster, bit for bit.

        Arguments as :func:`~snakemj.engine.evaluate.evaluate`, except ``nthread``: each
        task runs on one thread of a worker (the workers' threads are the parallelism), so
        it is only checked. ``progress`` is called in the calling thread with the number of
        gaits of each batch as it finishes (batches finish in any order).

        Returns:
            An :class:`Evaluation` of shape (B,) in the order of ``gaits``.

        Raises:
            ParameterError: as :func:`~snakemj.engine.evaluate.evaluate`, and for a
                scheduler that cannot be reached within ``connect_timeout``.
            distributed.KilledWorker: if a batch's workers died more often than the
                scheduler allows.
        """
        G = as_gait_array(gaits)
        setup = setup_for(setup, robot, backend=backend, ground=ground, controller=controller,
                          sim=sim)
        indices, parts = [], []
        for idx, part in self.batches(G, setup=setup, nthread=nthread, batch_size=batch_size,
                                      step_control=step_control):
            indices.append(idx)
            parts.append(part)
            if progress is not None:
                progress(len(idx))
        if not parts:  # no gaits: the local engine's empty Evaluation, nothing simulated
            return evaluate(G, setup=setup, nthread=1, step_control=step_control)
        return Evaluation.concatenate(parts).take(np.argsort(np.concatenate(indices)))

    def batches(
        self,
        gaits: Gait | Sequence[Gait] | np.ndarray,
        robot: Robot = Robot(),
        *,
        backend: str = "mujoco",
        ground: str = "contact",
        controller: Controller = Controller(),
        sim: Simulation = Simulation(),
        nthread: int | None = None,
        batch_size: int | None = None,
        step_control: bool | None = None,
        setup: Setup | None = None,
    ) -> Iterator[tuple[np.ndarray, Evaluation]]:
        """:func:`~snakemj.engine.evaluate.evaluate_batches` on the cluster.

        Every batch of the local plan is submitted at once; each is yielded, with its
        indices into ``gaits``, as it finishes (in any order). A consumer that stops early
        cancels the batches not yet finished. Arguments as :meth:`__call__`.

        Raises:
            ParameterError: as :meth:`__call__`.
        """
        G = as_gait_array(gaits)
        setup = setup_for(setup, robot, backend=backend, ground=ground, controller=controller,
                          sim=sim)
        # The local engine checks the options (no gaits: it simulates nothing).
        for _ in evaluate_batches(G[:0], setup=setup, nthread=nthread, batch_size=batch_size,
                                  step_control=step_control):
            pass
        if not len(G):
            return
        model = setup.make_backend()
        if batch_size is None:
            batch_size = KINEMATIC_BATCH if model.vectorised else DEFAULT_BATCH
        plan = batch_plan(G, model, int(batch_size))
        yield from self._run(G, plan, setup, step_control)

    def _connected(self) -> Any:
        with self._lock:
            if self._client is None:
                self._client = _connect(self.address, self.connect_timeout)
            return self._client

    def _run(self, G: np.ndarray, plan: list[np.ndarray], setup: Setup,
             step_control: bool | None) -> Iterator[tuple[np.ndarray, Evaluation]]:
        """One task per batch of ``plan``; yields (indices, Evaluation) as they finish."""
        from distributed import as_completed

        client = self._connected()
        # Identical batches are computed once. Every call's tasks have keys of their own
        # (not pure): cancelling one call's unfinished tasks never touches another's.
        unique: dict[bytes, Any] = {}
        where: dict[Any, list[int]] = {}
        for j, idx in enumerate(plan):
            batch = G[idx]
            if batch.tobytes() not in unique:
                unique[batch.tobytes()] = client.submit(
                    evaluate_batch, batch, setup=setup, nthread=1, step_control=step_control,
                    pure=False, retries=self.retries)
            where.setdefault(unique[batch.tobytes()].key, []).append(j)
        futures = list(unique.values())
        try:
            for future, result in as_completed(futures, with_results=True, loop=client.loop):
                if isinstance(result, BaseException):  # a task cancelled on the scheduler
                    raise result
                for j in where[future.key]:
                    yield plan[j], result
        finally:
            client.cancel([f for f in futures if not f.done()])


def evaluate_distributed(
    gaits: Gait | Sequence[Gait] | np.ndarray,
    robot: Robot = Robot(),
    *,
    scheduler: str,
    batch_size: int = 64,
    progress: Progress | None = None,
    retries: int = RETRIES,
    connect_timeout: float = CONNECT_TIMEOUT,
    **evaluate_options: Any,
) -> Evaluation:
    """Score gaits like :func:`snakemj.engine.evaluate.evaluate`, a batch of ``batch_size`` per task.

    Connects a client to a running scheduler for this call (a :class:`DaskEvaluator`),
    submits one task per batch (one MuJoCo thread each: a worker's threads are the
    parallelism), and gathers the batches back into the order of ``gaits``.

    Args:
        gaits: one :class:`Gait`, a sequence of them, or a (B, 3) array of
            (alpha rad, beta rad, omega rad/s).
        robot: robot parameters.
        scheduler: scheduler address, ``tcp://HOST:PORT`` (see :func:`scheduler_address`).
        batch_size: gaits per task, as the local plan's ``batch_size``.
        progress: called in the calling thread with the number of gaits of each
            batch as it finishes (batches finish in any order).
        retries: extra runs of a batch whose task raised.
        connect_timeout: seconds to reach the scheduler.
        **evaluate_options: ``backend``, ``ground``, ``controller``, ``sim``,
            ``step_control``, ``setup``, passed to :func:`evaluate` unchanged.

    Returns:
        An :class:`Evaluation` of shape (B,) in the order of ``gaits``, bit-identical
        to ``evaluate(gaits, robot, batch_size=batch_size, **evaluate_options)``.

    Raises:
        ParameterError: for malformed gaits, an unknown or fixed option
            (``nthread``), an unknown backend or ground, ``batch_size`` or
            ``retries`` out of range, a malformed address, or a scheduler that cannot
            be reached within ``connect_timeout``.
        distributed.KilledWorker: if a batch's workers died more often than the
            scheduler allows.
    """
    G = as_gait_array(gaits)
    evaluator = DaskEvaluator(scheduler, retries=retries, connect_timeout=connect_timeout)
    _check_options(evaluate_options)
    batch_size = require_int("batch_size", batch_size, minimum=1)
    with evaluator:
        return evaluator(G, robot, batch_size=batch_size, progress=progress, **evaluate_options)


def _connect(address: str, timeout: float) -> Any:
    """A Dask client of the scheduler at ``address``.

    Raises:
        ParameterError: if the scheduler cannot be reached within ``timeout`` s.
    """
    # Imported here so that a purely local run never pays for importing Dask.
    from distributed import Client

    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise ParameterError(
            f"cannot reach the Dask scheduler at {address} within {timeout:g} s ({exc}); "
            f"start one with `dask scheduler` or unset {SCHEDULER_ENV} to run locally"
        ) from None


def _check_options(options: Mapping[str, Any]) -> None:
    for name in options:
        if name in _FIXED:
            raise ParameterError(
                f"{name} is set by evaluate_distributed (one thread per task); "
                f"pass only {', '.join(_OPTIONS)}"
            )
        if name not in _OPTIONS:
            raise ParameterError(
                f"unknown evaluate option {name!r}; allowed: {', '.join(_OPTIONS)}"
            )
    check_backend(options.get("backend", "mujoco"))
    check_ground(options.get("ground", "contact"))
