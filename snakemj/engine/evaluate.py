"""The one entry point for scoring gaits: :func:`evaluate`.

Every consumer (command line, grid, surrogate, NSGA-II, validation, rendering)
calls :func:`evaluate` with a batch of gaits; a single gait is a batch of one. It
returns an :class:`~snakemj.engine.evaluation.Evaluation`, whose module defines its fields.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import os
from typing import Callable, Iterator, Sequence

import numpy as np

# BACKENDS and check_backend: the names evaluate() takes, importable beside it.
from snakemj.engine.backends import BACKENDS, Backend  # noqa: F401
from snakemj.engine import sim_warnings
from snakemj.engine.evaluation import FIELDS, Evaluation
from snakemj.engine.executors import INLINE
from snakemj.engine.setup import Setup, check_backend, setup_for  # noqa: F401
from snakemj.engine.timings import Timings, carried, collecting, stage
# The step plan and its error model, importable beside the entry point.
from snakemj.engine.timestep import power_error_coeff, timestep_for  # noqa: F401
from snakemj.params import Controller, Gait, ParameterError, Robot, Simulation
from snakemj.physics.families import GaitFamily, half_wave_symmetric
from snakemj.physics.families import family as gait_family
from snakemj.physics.gait import as_gait_array

# Bumped whenever evaluate() returns different numbers for the same settings
# (stored results keyed on settings alone would otherwise be silently stale).
RESULTS_REVISION = 7
# Likewise for the coulomb ground alone, whose keys alone carry it, so that every other
# stored result keeps its key: COULOMB_REVISION for the backends with a PD loop (mujoco,
# analytic), COULOMB_TRACKING_REVISION for the perfect-tracking one, so that a change to
# the loop leaves the perfect-tracking results their keys.
COULOMB_REVISION = 9
COULOMB_TRACKING_REVISION = 8
Progress = Callable[[int], None]
DEFAULT_BATCH = 256  # gaits per batch (mujoco, analytic)
KINEMATIC_BATCH = 4096  # the perfect-tracking model's cost per gait falls with the batch
FIRST_BATCH = 16  # gaits in the opening batch of a call of >= 96 gaits (see evaluate_batches)

def evaluate(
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
    timings: Timings | None = None,
    family: str | GaitFamily | None = None,
) -> Evaluation:
    """Score a batch of gaits by mean input power and forward speed.

    Args:
        gaits: one :class:`Gait`, a sequence of them, or a (B, 3) array of
            (alpha rad, beta rad, omega rad/s); with ``family``, a (B, P) array of that
            family's parameters.
        robot: robot parameters (n, m, l, c_t, c_n, friction case).
        backend: ``mujoco`` (MJCF model), ``analytic`` (eq. 4 under the same PD
            controller, fixed-step RK4) or ``kinematic`` (perfect tracking).
        ground: ``contact`` or ``viscous`` (``mujoco`` backend only), or ``coulomb``
            (Coulomb friction, :mod:`snakemj.physics.coulomb` for ``analytic`` and
            ``kinematic``; the other grounds give these two the viscous law).
        controller: joint PD gains (ignored by ``kinematic``).
        sim: time step, settling, steady-state test.
        nthread: threads (default: all cores): MuJoCo rollout threads, and with 2 or
            more the warm start and reduction overlap them on helper threads; for
            ``kinematic``, batches computed side by side; with 1 everything runs in the
            calling thread (:mod:`snakemj.engine.executors`).
        batch_size: gaits simulated together (bounds memory; default 256, and
            4096 for ``kinematic``, whose per-step cost is mostly Python overhead).
        progress: called with the number of gaits finished after each batch.
        step_control: MuJoCo's ``coulomb`` ground only: evaluate again, at smaller steps,
            the gaits whose energy balance misses ``sim.power_rtol``
            (:meth:`snakemj.engine.backends.MujocoCoulomb.refine`). None (the default): on
            for MuJoCo's ``coulomb`` ground, off elsewhere; False keeps every gait at its
            planned step.
        setup: the whole model as one :class:`~snakemj.engine.setup.Setup`, in place of
            ``robot``, ``backend``, ``ground``, ``controller`` and ``sim``.
        timings: a collector that the call fills with the seconds of each of its stages,
            its counts and its step plans (:mod:`snakemj.engine.timings`); the results are
            the same with or without one.
        family: the gait family of ``gaits`` (:mod:`snakemj.physics.families`), by name
            or object; None is the serpenoid. Other families are simulated as their
            waveforms, which ``Evaluation.gaits`` holds beside their ``params``.

    Returns:
        An :class:`Evaluation` in the order of ``gaits``.

    Raises:
        ParameterError: for malformed gaits, an unknown backend or ground, a Setup given
            beside those arguments, or ``step_control`` off MuJoCo's ``coulomb`` ground.
    """
    setup = setup_for(setup, robot, backend=backend, ground=ground, controller=controller,
                      sim=sim)
    fam, params = family_gaits(gaits, family, setup.robot.n_links)
    G = as_gait_array(gaits) if fam is None else fam.waveforms(params, setup.robot.n_links)
    indices, parts = [], []
    with collecting(timings) if timings is not None else contextlib.nullcontext():
        for idx, part in evaluate_batches(G, setup=setup, nthread=nthread,
                                          batch_size=batch_size, step_control=step_control):
            indices.append(idx)
            parts.append(part)
            if progress is not None:
                progress(len(idx))
    if not parts:  # no gaits: an empty Evaluation
        empty = {key: np.zeros(0) for key in FIELDS + ("steady", "unstable")}
        result = _as_evaluation(np.zeros((0, G.shape[1])), empty, setup)
    else:
        result = Evaluation.concatenate(parts).take(np.argsort(np.concatenate(indices)))
    return label_family(result, fam, params)


def family_gaits(gaits, family: str | GaitFamily | None, n_links: int
                 ) -> tuple[GaitFamily | None, np.ndarray | None]:
    """The family and its (B, P) parameters of ``gaits``; (None, None) for the serpenoid.

    Raises:
        ParameterError: for an unknown family or parameters of the wrong shape.
    """
    if family is None:
        return None, None
    fam = family if isinstance(family, GaitFamily) else gait_family(family, n_links=n_links)
    if fam.name == "serpenoid":
        return None, None
    return fam, fam.check(gaits)


def label_family(result: Evaluation, fam: GaitFamily | None,
                 params: np.ndarray | None) -> Evaluation:
    """``result`` (of the waveforms of ``params``) labelled with its family and parameters."""
    if fam is None:
        return result
    return dataclasses.replace(result, family=fam.name, params=params,
                               param_columns=fam.columns)


def evaluate_batches(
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
    """:func:`evaluate` batch by batch: yields (indices into ``gaits``, their Evaluation).

    Batches hold gaits of similar period (longest first), so that no gait waits for a
    slower one; a call of 96 gaits or more opens with a batch of ``FIRST_BATCH`` (not on
    ``kinematic``, which has no warm start to overlap). The
    next batch's warm start (one thread, its orbit kernels compiled and without the GIL)
    is computed while the current batch's rollout (threads without the GIL) runs, when
    ``nthread`` >= 2; with one thread it runs in the caller's thread before the batch. A
    consumer that stores each batch as it comes (:func:`snakemj.study.grid.compute_grid`)
    loses at most one batch on interruption and still has every warm start after the
    first overlap a rollout. Arguments as :func:`evaluate`; the numbers do not depend on
    the batches. The backend object (:meth:`Setup.make_backend`) starts, runs and refines
    each batch; this function only batches, schedules and overlaps.
    """
    G = as_gait_array(gaits)
    setup = setup_for(setup, robot, backend=backend, ground=ground, controller=controller,
                      sim=sim)
    model = setup.make_backend()
    step_control = _step_control(model, step_control)
    if batch_size is None:
        batch_size = KINEMATIC_BATCH if model.vectorised else DEFAULT_BATCH
    if batch_size < 1:
        raise ParameterError(f"batch_size must be >= 1, got {batch_size}")
    nthread = (os.cpu_count() or 1) if nthread is None else int(nthread)
    if nthread < 1:
        raise ParameterError(f"nthread must be >= 1, got {nthread}")
    if not len(G):
        return
    batches = batch_plan(G, model, batch_size)
    if model.vectorised and nthread > 1 and len(batches) > 1:
        yield from _side_by_side(G, batches, model, nthread)
        return
    helper = concurrent.futures.ThreadPoolExecutor(max_workers=1) if nthread > 1 else INLINE
    with helper as ahead:
        start = ahead.submit(carried(_start), model, G[batches[0]])
        for i, idx in enumerate(batches):
            begun = start.result()
            if i + 1 < len(batches):
                start = ahead.submit(carried(_start), model, G[batches[i + 1]])
            yield idx, _finish(model, G[idx], begun, nthread=nthread, step_control=step_control)


def evaluate_batch(
    gaits: Gait | Sequence[Gait] | np.ndarray,
    *,
    setup: Setup,
    nthread: int = 1,
    step_control: bool | None = None,
    backend: Backend | None = None,
) -> Evaluation:
    """One batch, simulated whole as :func:`evaluate_batches` simulates each of its batches.

    The same warm start, rollout and refinement, so that a batch of :func:`batch_plan`
    gives the same numbers bit for bit wherever it runs: the unit of work of a Dask
    worker (:mod:`snakemj.engine.distributed`). The batch is neither split nor reordered.

    Args:
        gaits: the batch, a (B, 3) array of (alpha rad, beta rad, omega rad/s).
        setup: the model.
        nthread: MuJoCo rollout threads; does not change results.
        step_control: as :func:`evaluate`.
        backend: the backend object to run in place of ``setup.make_backend()``: an
            instance of a subclass of the Setup's class on that Setup, to measure a variant
            of its start or run.

    Returns:
        An :class:`Evaluation` of shape (B,) in the order of ``gaits``.

    Raises:
        ParameterError: for malformed gaits, ``step_control`` off MuJoCo's ``coulomb``
            ground, or a ``backend`` that is not of the Setup's class on the Setup.
    """
    G = as_gait_array(gaits)
    model = setup.make_backend() if backend is None else backend
    if not isinstance(model, setup.backend_class) or model.setup != setup:
        raise ParameterError(f"backend must be a {setup.backend_class.__name__} (or a "
                             f"subclass) on the given Setup, got {type(model).__name__}")
    step_control = _step_control(model, step_control)
    return _finish(model, G, _start(model, G), nthread=int(nthread), step_control=step_control)


def _step_control(model: Backend, step_control: bool | None) -> bool:
    """``step_control`` for ``model``: None is the backend's own default.

    Raises:
        ParameterError: if asked of a backend and ground without step control.
    """
    if step_control is None:
        return model.step_controlled
    if step_control and not model.step_controlled:
        raise ParameterError("step_control needs backend 'mujoco' and ground 'coulomb' (its "
                             f"error estimate is the coulomb ground's energy balance), got "
                             f"{model.setup.backend!r} and {model.setup.ground!r}")
    return bool(step_control)


def _start(model: Backend, G: np.ndarray) -> object:
    """A batch's start, timed as the stage ``start``."""
    with stage("start"):
        return model.start(G)


def _finish(model: Backend, G: np.ndarray, begun: object, *, nthread: int,
            step_control: bool) -> Evaluation:
    """One batch from its warm start: the rollout, the refinement, the Evaluation."""
    with sim_warnings.gathered(len(G)) as diverged:
        with stage("run"):
            out = model.run(G, begun, nthread=nthread)
        if step_control:
            with stage("refine"):
                out = model.refine(G, out, begun, nthread=nthread)
        diverged[0] = int(np.count_nonzero(out["unstable"]))
    return _as_evaluation(G, out, model.setup)


def batch_plan(G: np.ndarray, backend: str | Backend, batch_size: int) -> list[np.ndarray]:
    """The batches of :func:`evaluate_batches`: indices into G, longest periods first.

    Args:
        backend: the backend object, or a backend's name.
    """
    if isinstance(backend, str):
        backend = Setup(backend=backend).make_backend()
    order = np.argsort(-2 * np.pi / G[:, 2], kind="stable")
    if G.shape[1] != 3:
        # A batch shares its measured unit (engine.measure.measure_unit): the gaits with the
        # half-wave symmetry and the others are batched apart, so neither changes the other's.
        symmetric = half_wave_symmetric(G[order], backend.setup.robot.n_links)
        groups = [order[symmetric], order[~symmetric]]
        return [b for i, part in enumerate(g for g in groups if g.size)
                for b in _batches(part, backend, batch_size, opening=i == 0)]
    return _batches(order, backend, batch_size)


def _batches(order: np.ndarray, backend: Backend, batch_size: int, *,
             opening: bool = True) -> list[np.ndarray]:
    """``order`` cut into batches of ``batch_size``, after an opening batch where it pays."""
    # A call of many gaits opens with a small batch, so that the rest's first warm start
    # overlaps a rollout instead of running alone. A small call stays one batch: split, its
    # longest gaits would run alone at the end of the first part, the other threads idle
    # (docs/performance.md, "The engine against its floor").
    first = (FIRST_BATCH if opening and not backend.vectorised and len(order) >= 6 * FIRST_BATCH
             and batch_size > FIRST_BATCH else batch_size)
    return [order[:first]] + [order[s:s + batch_size]
                              for s in range(first, len(order), batch_size)]


def _side_by_side(G, batches, model: Backend, nthread: int):
    """A vectorised backend's batches on ``nthread`` threads, yielded in order.

    The perfect-tracking model's compiled kernels release the GIL, and so do numpy's FFTs,
    so threads overlap most of a batch (1.6-1.7x on 2 threads, on the report's 9000-gait
    grid in batches of 1024). At most ``nthread`` batches are in flight: a consumer that
    stops early waits for those and starts no other.
    """
    flight: collections.deque = collections.deque()
    with concurrent.futures.ThreadPoolExecutor(nthread) as pool:
        try:
            for idx in batches:
                flight.append((idx, pool.submit(carried(_run), model, G[idx],
                                                _start(model, G[idx]))))
                if len(flight) >= nthread:
                    done, future = flight.popleft()
                    yield done, _as_evaluation(G[done], future.result(), model.setup)
            while flight:
                done, future = flight.popleft()
                yield done, _as_evaluation(G[done], future.result(), model.setup)
        finally:
            for _, future in flight:
                future.cancel()


def _run(model: Backend, G: np.ndarray, begun: object) -> dict:
    """A vectorised batch's run on one thread, timed as the stage ``run``."""
    with stage("run"):
        return model.run(G, begun, nthread=1)


def _as_evaluation(G: np.ndarray, out: dict, setup: Setup) -> Evaluation:
    """A backend's raw batch results as an Evaluation (status set, unstable gaits NaN)."""
    unstable = np.asarray(out["unstable"], dtype=bool)
    steady = np.asarray(out["steady"], dtype=bool)
    status = np.where(steady, "ok", "not_steady").astype(object)
    status[unstable] = "unstable"
    fields = {}
    for key in FIELDS:
        fields[key] = np.array(out[key], dtype=float)
        fields[key][unstable] = np.nan
    return Evaluation(gaits=G, **fields, steady=steady, status=status.astype(str),
                      backend=setup.backend, ground=setup.model_ground)
