"""Where an evaluate call spends its time: an optional collector of per-stage seconds.

``evaluate(gaits, timings=Timings())`` fills the collector with the time of each stage of
the engine (the warm start, the rollout calls, the reduction's parts), the counts of the
work done (gait-steps rolled out, the Coulomb orbit search's half cycles) and each MuJoCo
batch's step plan, so that a benchmark times the engine through this interface instead of
replacing its functions. The stages are marked in the engine's code by :func:`stage` and
:func:`timed`; while no collector is active (the normal case) each mark is one context
variable read, and nothing the engine computes depends on whether one is, so results are
the same bit for bit.

Stages (seconds of the thread that ran them, and wall seconds):

* ``start``: a batch's start (:meth:`snakemj.engine.backends.Backend.start`: the warm
  start's periodic orbit, or the Coulomb orbit's guess);
* ``periodic orbit``: the perfect-tracking model's orbit and measured cycle (inside
  ``start`` for the PD loop's warm start, inside ``run`` for the ``kinematic`` backend);
* ``run`` and ``refine``: the batch's simulation and measurement, and the step control's
  second evaluations;
* ``initial state``: the MuJoCo start states of a batch;
* ``reference``: the reference and its controls of each MuJoCo chunk;
* ``rollout``: the calls of MuJoCo's threaded rollout (with one thread, the C rollout
  itself; with more, the thread that waits on the pool);
* ``meter sums`` and ``meter boundaries``: the two parts of the reduction into the
  :class:`~snakemj.engine.measure.CycleMeter`.

Counts: ``rollout steps`` (gait-steps over every rollout call) and ``orbit half cycles``
(gaits times half cycles of the ``coulomb`` ground's orbit search, its measured half
included).
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])


@dataclasses.dataclass
class Stage:
    """The time one stage took, summed over its calls.

    Attributes:
        cpu_s: CPU seconds of the threads that ran it (thread time, so that overlapping
            stages on helper threads are not counted twice).
        wall_s: wall seconds, summed over its calls.
        calls: how many times it ran.
        threads: the ids of the threads that ran it.
    """

    cpu_s: float = 0.0
    wall_s: float = 0.0
    calls: int = 0
    threads: set[int] = dataclasses.field(default_factory=set)


@dataclasses.dataclass(frozen=True)
class BatchPlan:
    """The step plan of one MuJoCo batch of B gaits, as the engine ran it."""

    gaits: np.ndarray  # (B, 3) alpha rad, beta rad, omega rad/s
    state: np.ndarray  # (B, 2n+4) analytic start states at t = 0
    dt: np.ndarray  # (B,) s, each gait's step
    half: np.ndarray  # (B,) steps per half cycle
    settle: np.ndarray  # (B,) settling steps


class Timings:
    """The collector :func:`~snakemj.engine.evaluate.evaluate` fills (see the module docstring).

    Attributes:
        stages: stage name -> :class:`Stage`.
        counts: count name -> total.
        plans: the :class:`BatchPlan` of each MuJoCo simulation call, in the order run.
    """

    def __init__(self) -> None:
        self.stages: dict[str, Stage] = {}
        self.counts: dict[str, int] = {}
        self.plans: list[BatchPlan] = []
        self._lock = threading.Lock()

    def add(self, name: str, cpu_s: float, wall_s: float) -> None:
        """Add one call of stage ``name`` that took ``cpu_s`` thread and ``wall_s`` wall seconds."""
        with self._lock:
            s = self.stages.setdefault(name, Stage())
            s.cpu_s += cpu_s
            s.wall_s += wall_s
            s.calls += 1
            s.threads.add(threading.get_ident())

    def cpu(self, name: str) -> float:
        """CPU seconds of stage ``name`` (0 if it did not run)."""
        return self.stages[name].cpu_s if name in self.stages else 0.0


_ACTIVE: contextvars.ContextVar[Timings | None] = contextvars.ContextVar(
    "snakemj_timings", default=None)
_IDLE = contextlib.nullcontext()


@contextlib.contextmanager
def collecting(timings: Timings) -> Iterator[Timings]:
    """Make ``timings`` the collector of the stages run in this context."""
    token = _ACTIVE.set(timings)
    try:
        yield timings
    finally:
        _ACTIVE.reset(token)


class _Timer:
    def __init__(self, timings: Timings, name: str) -> None:
        self.timings, self.name = timings, name

    def __enter__(self) -> None:
        self.cpu0, self.wall0 = time.thread_time(), time.perf_counter()

    def __exit__(self, *exc: object) -> None:
        self.timings.add(self.name, time.thread_time() - self.cpu0,
                         time.perf_counter() - self.wall0)


def stage(name: str) -> contextlib.AbstractContextManager:
    """A context that times its block as stage ``name`` (does nothing without a collector)."""
    timings = _ACTIVE.get()
    return _IDLE if timings is None else _Timer(timings, name)


def timed(name: str) -> Callable[[F], F]:
    """Decorate a function so that each call is timed as stage ``name``."""
    def wrap(fn: F) -> F:
        @functools.wraps(fn)
        def run(*args: Any, **kwargs: Any) -> Any:
            timings = _ACTIVE.get()
            if timings is None:
                return fn(*args, **kwargs)
            with _Timer(timings, name):
                return fn(*args, **kwargs)
        return run  # type: ignore[return-value]
    return wrap


def count(name: str, amount: int) -> None:
    """Add ``amount`` to the count ``name`` (does nothing without a collector)."""
    timings = _ACTIVE.get()
    if timings is not None:
        with timings._lock:
            timings.counts[name] = timings.counts.get(name, 0) + int(amount)


def record_plan(gaits: np.ndarray, state: np.ndarray, dt: np.ndarray, half: np.ndarray,
                settle: np.ndarray) -> None:
    """Keep a MuJoCo batch's step plan (does nothing without a collector)."""
    timings = _ACTIVE.get()
    if timings is not None:
        with timings._lock:
            timings.plans.append(BatchPlan(*(np.array(a) for a in (gaits, state, dt, half,
                                                                  settle))))


def carried(fn: F) -> F:
    """``fn`` bound to this context's collector, for a call on another thread."""
    if _ACTIVE.get() is None:
        return fn
    return functools.partial(contextvars.copy_context().run, fn)  # type: ignore[return-value]


def rollout(pool: Any, models: list, datas: list, state: np.ndarray,
            ctrl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``pool.rollout(models, datas, state, ctrl)``, timed as ``rollout`` and its steps counted."""
    timings = _ACTIVE.get()
    if timings is None:
        return pool.rollout(models, datas, state, ctrl)
    with _Timer(timings, "rollout"):
        out = pool.rollout(models, datas, state, ctrl)
    count("rollout steps", int(np.prod(np.shape(ctrl)[:2])))
    return out
