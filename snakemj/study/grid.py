"""The report's graphical method: every gait of a regular grid, stored as a resumable dataset.

The report (section 4.3) meshes alpha 3:3:90 deg, beta 6:6:180 deg and omega 0.5:0.5:5
rad/s (30 x 30 x 10 = 9000 gaits), evaluates each by simulation and takes the
non-dominated set of the grid as the "known" front. Here the grid is evaluated through
:func:`snakemj.engine.evaluate.evaluate` in chunks of similar omega and stored as a dataset:

* ``<name>.npz``: the axes (alpha rad, beta rad, omega rad/s), each measured field with
  shape (na, nb, nw), ``status`` and a ``done`` mask of the same shape;
* ``<name>.json``: the settings (grid, backend, ground, robot, controller, simulation as
  dicts), the library versions, and progress counts.

``name`` carries a hash of the settings, so datasets of different settings live side by
side; a dataset is reused only when its stored settings equal the requested ones. Both
files are rewritten atomically (:func:`snakemj.files.atomic_write_bytes`) after every
chunk, so an interrupted run resumes at the first unfinished chunk without recomputing
finished gaits. Library versions and the form of the compiled kernels are recorded; the versions
are not part of the key, and the kernel's form is when it is numpy (see
:func:`settings_dict`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from snakemj.engine.evaluate import evaluate_batches
from snakemj.engine.evaluation import FIELDS
from snakemj.engine.evaluators import Evaluator
from snakemj.engine.setup import Setup

from snakemj.files import atomic_savez, atomic_write_text, dumps, jsonable
from snakemj.params import (
    Controller,
    ParameterError,
    Robot,
    SearchSpace,
    Simulation,
    require_int,
)
from snakemj.physics import native
from snakemj.study.pareto import front_indices

Progress = Callable[[int], None]
STATUS_PENDING = "pending"  # status of a grid node not evaluated yet
_MIN_NODES = 4  # per axis: the cubic surrogate needs four
_STEP_SLACK = 1e-9  # relative slack when counting the nodes that fit in a range
DEFAULT_CHUNK = 96  # gaits per chunk: one batch and one stored update
KINEMATIC_CHUNK = 1024  # the same for the vectorised perfect-tracking backend (seconds per chunk)


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """A regular (alpha, beta, omega) grid from the lower bounds in fixed steps.

    Each axis holds ``lo + k * step`` for k = 0, 1, ... while the node stays within the
    upper bound; the report's steps reach the upper bounds exactly (30 x 30 x 10 nodes).
    """

    alpha_step_deg: float = 3.0  # deg
    beta_step_deg: float = 6.0  # deg
    omega_step: float = 0.5  # rad/s
    space: SearchSpace = SearchSpace()  # bounds (eq. 24)

    def __post_init__(self) -> None:
        for name in ("alpha_step_deg", "beta_step_deg", "omega_step"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ParameterError(f"{name} must be a number, got {value!r}") from None
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
            object.__setattr__(self, name, value)
        for axis_name, axis in zip(("alpha", "beta", "omega"), self._axes_native(), strict=True):
            if axis.size < _MIN_NODES:
                raise ParameterError(
                    f"the {axis_name} axis has {axis.size} nodes; the cubic surrogate needs at "
                    f"least {_MIN_NODES}: use a smaller step"
                )

    def _axes_native(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        def nodes(lo: float, hi: float, step: float) -> np.ndarray:
            count = int(math.floor((hi - lo) / step * (1.0 + _STEP_SLACK) + _STEP_SLACK)) + 1
            return lo + step * np.arange(count)

        s = self.space
        return (
            nodes(*s.alpha_deg, self.alpha_step_deg),
            nodes(*s.beta_deg, self.beta_step_deg),
            nodes(*s.omega, self.omega_step),
        )

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid axes: alpha (rad), beta (rad), omega (rad/s), each strictly increasing."""
        a, b, w = self._axes_native()
        return np.radians(a), np.radians(b), w

    @property
    def axes_deg(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid axes: alpha (deg), beta (deg), omega (rad/s)."""
        return self._axes_native()

    @property
    def shape(self) -> tuple[int, int, int]:
        """(na, nb, nw), the nodes per axis."""
        return tuple(a.size for a in self._axes_native())  # type: ignore[return-value]

    @property
    def size(self) -> int:
        """Number of gaits, na * nb * nw."""
        na, nb, nw = self.shape
        return na * nb * nw

    @property
    def extent(self) -> SearchSpace:
        """The box spanned by the nodes (the surrogate cannot extrapolate beyond it)."""
        a, b, w = self._axes_native()
        return SearchSpace(alpha_deg=(a[0], a[-1]), beta_deg=(b[0], b[-1]), omega=(w[0], w[-1]))

    def gaits(self) -> np.ndarray:
        """All nodes in C order of (na, nb, nw), shape (size, 3).

        Columns: alpha rad, beta rad, omega rad/s.
        """
        A, B, W = np.meshgrid(*self.axes, indexing="ij")
        return np.column_stack([A.ravel(), B.ravel(), W.ravel()])


@dataclasses.dataclass(frozen=True)
class GridFront:
    """A power-speed front taken from a set of gaits, sorted by speed."""

    X: np.ndarray  # (M, 3): alpha rad, beta rad, omega rad/s
    power: np.ndarray  # (M,), W
    speed: np.ndarray  # (M,), m/s

    @property
    def front(self) -> np.ndarray:
        """(M, 2) [power W, speed m/s], the layout :mod:`snakemj.study.metrics` takes."""
        return np.column_stack([self.power, self.speed])


@dataclasses.dataclass(frozen=True)
class GridData:
    """A (possibly partial) evaluated grid.

    Every field array has shape ``spec.shape`` = (na, nb, nw); nodes not evaluated
    yet hold NaN and status ``pending``; unstable gaits hold NaN.
    """

    spec: GridSpec
    fields: Mapping[str, np.ndarray]  # FIELDS of snakemj.engine.evaluate, each (na, nb, nw)
    status: np.ndarray  # (na, nb, nw) str: ok | not_steady | unstable | pending
    done: np.ndarray  # (na, nb, nw) bool
    metadata: Mapping[str, object]  # settings, versions, counts (the JSON file)
    path: Path | None = None  # the .npz file, if stored

    @property
    def power(self) -> np.ndarray:
        """Mean input power, W, shape (na, nb, nw)."""
        return self.fields["power"]

    @property
    def speed(self) -> np.ndarray:
        """Forward speed, m/s, shape (na, nb, nw)."""
        return self.fields["speed"]

    @property
    def complete(self) -> bool:
        """True when every node has been evaluated."""
        return bool(self.done.all())

    def gaits(self) -> np.ndarray:
        """All nodes, shape (size, 3), in the C order of the field arrays."""
        return self.spec.gaits()

    def objectives(self) -> np.ndarray:
        """(na, nb, nw, 2) [power W, speed m/s], the values :class:`CubicSurrogate` takes."""
        return np.stack([self.power, self.speed], axis=-1)

    def counts(self) -> dict[str, int]:
        """Nodes per status."""
        names, counts = np.unique(self.status, return_counts=True)
        return {str(k): int(v) for k, v in zip(names, counts, strict=True)}


def known_front(data: GridData) -> GridFront:
    """The non-dominated (minimum power, maximum speed) set of the evaluated grid nodes.

    Args:
        data: An evaluated grid; pending and unstable nodes (NaN) never enter the front.

    Returns:
        The grid's front (the report's 'known' front), sorted by speed.

    Raises:
        ParameterError: if no node has finite power and speed.
    """
    power, speed = data.power.ravel(), data.speed.ravel()
    idx = front_indices(power, speed)
    if idx.size == 0:
        raise ParameterError("the grid has no evaluated gait with finite power and speed")
    return GridFront(X=data.gaits()[idx], power=power[idx], speed=speed[idx])


def settings_dict(
    spec: GridSpec,
    robot: Robot,
    *,
    backend: str,
    ground: str,
    controller: Controller,
    sim: Simulation,
) -> dict:
    """The settings that determine a grid's values, as a JSON-ready dict (the cache key).

    The key of the grid's :class:`~snakemj.engine.setup.Setup`
    (:meth:`~snakemj.engine.setup.Setup.settings`) with the grid's fields under ``grid``:
    equivalent settings share one dataset (the analytic and kinematic backends model the
    ``contact`` and ``viscous`` grounds by one viscous law; perfect tracking keys no
    controller), and the ``coulomb`` ground adds its own revision.

    Raises:
        ParameterError: for an unknown backend or ground.
    """
    setup = Setup(robot=robot, controller=controller, sim=sim, backend=backend, ground=ground)
    return setup.settings(grid=dataclasses.asdict(spec))


def settings_key(settings: Mapping[str, object]) -> str:
    """A short stable hash (12 hex digits) of a JSON-ready settings dict."""
    text = json.dumps(jsonable(settings), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def versions() -> dict[str, str]:
    """Versions of snakemj and the libraries that shape the results."""
    out = {}
    for name in ("snakemj", "mujoco", "numpy", "scipy", "pymoo"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "unknown"
    return out


def dataset_path(cache_dir: str | os.PathLike, settings: Mapping[str, object]) -> Path:
    """Where the grid of these settings is stored.

    The name is ``<cache_dir>/grid-<backend>-<friction>-<key>.npz``.
    """
    name = f"grid-{settings['backend']}-{settings['friction']}-{settings_key(settings)}.npz"
    return Path(cache_dir) / name


def compute_grid(
    spec: GridSpec,
    robot: Robot = Robot(),
    *,
    cache_dir: str | os.PathLike,
    backend: str = "mujoco",
    ground: str = "contact",
    controller: Controller = Controller(),
    sim: Simulation = Simulation(),
    nthread: int | None = None,
    chunk_size: int | None = None,
    progress: Progress | None = None,
    evaluator: Evaluator | None = None,
) -> GridData:
    """Evaluate every node of a grid, reusing and resuming the stored dataset.

    Nodes are evaluated in chunks of ``chunk_size`` gaits of similar omega, the
    batches of one :func:`~snakemj.engine.evaluate.evaluate_batches` call; after each chunk
    the dataset is rewritten atomically and ``progress`` is called with the chunk's
    size. Nodes already stored under equal settings are never recomputed. An exception
    raised by ``progress`` (e.g. KeyboardInterrupt) propagates after the chunk has been
    stored.

    Args:
        spec: The grid.
        robot: Robot parameters, including the friction case.
        cache_dir: Folder of the datasets (created if missing).
        backend: ``mujoco``, ``analytic`` or ``kinematic`` (see
            :func:`~snakemj.engine.evaluate.evaluate`).
        ground: ``contact`` or ``viscous`` (``mujoco`` only).
        controller: Joint PD gains.
        sim: Simulation and measurement settings.
        nthread: MuJoCo rollout threads (default: all cores); does not change results.
        chunk_size: Gaits per batch and per stored update (>= 1); default
            ``DEFAULT_CHUNK``, and ``KINEMATIC_CHUNK`` for ``kinematic``, whose cost per
            gait falls with the batch (the perfect-tracking model is vectorised over it).
        progress: Called with the number of gaits finished after each chunk, and once
            with the number already stored when a run resumes.
        evaluator: Where the chunks are simulated (a Dask cluster's
            :class:`~snakemj.engine.distributed.DaskEvaluator`, whose chunks finish in any
            order and are stored as they come); None: this process. The numbers are the
            same bit for bit.

    Returns:
        The complete grid.

    Raises:
        ParameterError: on an unknown backend or ground, or chunk_size < 1.
    """
    setup = Setup(robot=robot, controller=controller, sim=sim, backend=backend, ground=ground)
    if chunk_size is None:
        chunk_size = KINEMATIC_CHUNK if setup.backend_class.vectorised else DEFAULT_CHUNK
    chunk_size = require_int("chunk_size", chunk_size, minimum=1)
    settings = setup.settings(grid=dataclasses.asdict(spec))
    path = dataset_path(cache_dir, settings)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = _load_matching(path, settings)
    if data is None:
        data = _empty(spec, settings, path)
    if progress is not None and data.done.any():
        progress(int(data.done.sum()))
    if data.complete:
        return data

    G = spec.gaits()
    fields = {k: v.reshape(-1).copy() for k, v in data.fields.items()}
    status = data.status.reshape(-1).copy()
    done = data.done.reshape(-1).copy()
    computed_s = float(data.metadata.get("compute_seconds", 0.0))
    # One evaluate_batches call for everything left, so that each chunk's warm start
    # overlaps the previous chunk's rollout; every chunk is stored as it comes.
    todo = np.flatnonzero(~done)
    run = evaluate_batches if evaluator is None else evaluator.batches
    batches = run(G[todo], setup=setup, nthread=nthread, batch_size=int(chunk_size))
    t0 = time.perf_counter()
    for local, result in batches:
        idx = todo[local]
        computed_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        for name in FIELDS:
            fields[name][idx] = getattr(result, name)
        status[idx] = result.status
        done[idx] = True
        data = _store(path, spec, settings, fields, status, done, computed_s)
        if progress is not None:
            progress(int(idx.size))
    return data


def load_grid(path: str | os.PathLike) -> GridData:
    """Read a stored grid dataset (the .npz and the .json beside it).

    Raises:
        ParameterError: if either file is missing or unreadable.
    """
    path = Path(path)
    try:
        meta = json.loads(path.with_suffix(".json").read_text())
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError) as exc:
        raise ParameterError(f"cannot read grid dataset {path}: {exc}") from None
    spec = _spec_from_dict(meta["settings"]["grid"])
    shape = spec.shape
    try:
        fields = {k: arrays[k].reshape(shape) for k in FIELDS}
        status = arrays["status"].astype(str).reshape(shape)
        done = arrays["done"].astype(bool).reshape(shape)
    except (KeyError, ValueError) as exc:
        raise ParameterError(f"grid dataset {path} is malformed: {exc}") from None
    return GridData(spec=spec, fields=fields, status=status, done=done, metadata=meta, path=path)


def _spec_from_dict(d: Mapping[str, object]) -> GridSpec:
    space = d["space"]
    return GridSpec(
        alpha_step_deg=d["alpha_step_deg"], beta_step_deg=d["beta_step_deg"],
        omega_step=d["omega_step"],
        space=SearchSpace(alpha_deg=tuple(space["alpha_deg"]), beta_deg=tuple(space["beta_deg"]),
                          omega=tuple(space["omega"])),
    )


def _load_matching(path: Path, settings: Mapping[str, object]) -> GridData | None:
    if not (path.exists() and path.with_suffix(".json").exists()):
        return None
    try:
        data = load_grid(path)
    except (ParameterError, KeyError, TypeError):
        return None  # unreadable: recompute rather than fail
    if jsonable(data.metadata.get("settings")) != jsonable(settings):
        return None
    return data


def _empty(spec: GridSpec, settings: Mapping[str, object], path: Path) -> GridData:
    shape = spec.shape
    fields = {k: np.full(shape, np.nan) for k in FIELDS}
    status = np.full(shape, STATUS_PENDING, dtype="<U10")
    done = np.zeros(shape, dtype=bool)
    meta = {"settings": jsonable(settings), "versions": versions(),
            "kernel": native.kernel_form(), "compute_seconds": 0.0}
    return GridData(spec=spec, fields=fields, status=status, done=done, metadata=meta, path=path)


def _store(path, spec, settings, fields, status, done, computed_s) -> GridData:
    shape = spec.shape
    axes = spec.axes
    arrays = {k: v.reshape(shape) for k, v in fields.items()}
    atomic_savez(
        path, alpha=axes[0], beta=axes[1], omega=axes[2],
        status=status.astype("<U10").reshape(shape), done=done.reshape(shape), **arrays,
    )
    names, counts = np.unique(status, return_counts=True)
    meta = {
        "settings": jsonable(settings),
        "versions": versions(),
        "kernel": native.kernel_form(),
        "shape": list(shape),
        "n_gaits": int(done.size),
        "n_done": int(done.sum()),
        "complete": bool(done.all()),
        "status_counts": {str(k): int(v) for k, v in zip(names, counts, strict=True)},
        "compute_seconds": float(computed_s),
        "fields": {"power": "W", "speed": "m/s", "vx": "m/s", "vy": "m/s",
                   "lateral_speed": "m/s", "heading_rate": "rad/s", "drift_angle": "rad",
                   "dissipated": "W", "max_tracking_error": "rad", "mirror_error": "1",
                   "cycles": "cycles",
                   "alpha": "rad", "beta": "rad", "omega": "rad/s"},
    }
    atomic_write_text(path.with_suffix(".json"), dumps(meta, indent=1, sort_keys=True))
    return GridData(spec=spec, fields=arrays, status=status.reshape(shape),
                    done=done.reshape(shape), metadata=meta, path=path)

