"""The pipeline's cache: stage results keyed by their settings, and memoised simulations.

Every stage of :func:`snakemj.pipeline.reproduce.reproduce` stores its result under a hash of its
settings (:func:`cached_stage`), written atomically, so that a second run with the same
settings reads files only and an interrupted run resumes; simulated gaits are memoised in
an :class:`EvaluationStore`, saved after every batch.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from snakemj.files import atomic_savez, atomic_write_text, jsonable
from snakemj.study.grid import settings_key, versions
from snakemj.study.metrics import FrontMetrics
from snakemj.study.optimize import OptimizationResult, StudyCycle

Progress = Callable[[str, int, int], None]
"""progress(label, advance, total): ``advance`` more units of a stage of ``total`` done."""


@dataclasses.dataclass(frozen=True)
class StageTiming:
    """Wall time of one stage: in this run, and when its result was computed."""

    seconds: float  # s, wall time in this run (reading the cache when cached)
    computed_seconds: float  # s, wall time of the run that computed the result
    cached: bool  # True when this run reused a stored result


class EvaluationStore:
    """On-disk memo of simulated gaits, keyed by the gait rounded to 1e-12.

    One ``.npz`` per set of simulation settings; :meth:`save` rewrites it atomically.
    Results do not depend on the batch a gait was simulated in, so a memoised value is
    the value a fresh simulation would give.
    """

    _DECIMALS = 12

    def __init__(self, path: str | os.PathLike, settings: Mapping[str, object]) -> None:
        """Open (or start) the store at ``path`` for these settings.

        A stored file whose settings differ is ignored and overwritten on the next save.
        """
        self.path = Path(path)
        self.settings = jsonable(settings)
        self._data: dict[bytes, tuple[float, float, str]] = {}
        self._dirty = False
        meta = self.path.with_suffix(".json")
        if self.path.exists() and meta.exists():
            try:
                if json.loads(meta.read_text()).get("settings") == self.settings:
                    with np.load(self.path, allow_pickle=False) as z:
                        for g, p, v, s in zip(z["gaits"], z["power"], z["speed"], z["status"],
                                              strict=True):
                            self._data[self._key(g)] = (float(p), float(v), str(s))
            except (OSError, ValueError, KeyError):
                self._data.clear()

    def __len__(self) -> int:
        return len(self._data)

    def _key(self, gait: np.ndarray) -> bytes:
        return np.round(np.asarray(gait, dtype=float), self._DECIMALS).tobytes()

    def lookup(self, G: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Memoised power (W), speed (m/s) and a hit mask for gaits G (B, 3); NaN where missed."""
        power, speed = np.full(len(G), np.nan), np.full(len(G), np.nan)
        hit = np.zeros(len(G), dtype=bool)
        for i, g in enumerate(G):
            found = self._data.get(self._key(g))
            if found is not None:
                power[i], speed[i], hit[i] = found[0], found[1], True
        return power, speed, hit

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every memoised gait: X (N, 3), power (N,) W, speed (N,) m/s."""
        if not self._data:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        X = np.array([np.frombuffer(k, dtype=float) for k in self._data]).reshape(-1, 3)
        values = np.array([v[:2] for v in self._data.values()], dtype=float)
        return X, values[:, 0], values[:, 1]

    def add(self, G: np.ndarray, power: np.ndarray, speed: np.ndarray, status: np.ndarray) -> None:
        """Memoise results for gaits G (B, 3)."""
        for g, p, v, s in zip(G, power, speed, status, strict=True):
            self._data[self._key(g)] = (float(p), float(v), str(s))
        self._dirty = True

    def save(self) -> None:
        """Write the store atomically if anything was added."""
        if not self._dirty:
            return
        keys = list(self._data)
        gaits = np.array([np.frombuffer(k, dtype=float) for k in keys]).reshape(-1, 3)
        vals = [self._data[k] for k in keys]
        atomic_savez(self.path, gaits=gaits, power=np.array([v[0] for v in vals]),
                     speed=np.array([v[1] for v in vals]),
                     status=np.array([v[2] for v in vals], dtype="<U10"))
        atomic_write_text(self.path.with_suffix(".json"),
                          json.dumps({"settings": self.settings, "n": len(keys),
                                      "versions": versions()}, indent=1))
        self._dirty = False


class RunRecord:
    """The gaits a run's own calls simulated, in the order an empty store would hold them.

    An :class:`EvaluationStore` keeps every gait simulated under its settings, across runs
    and interrupted attempts, so what a stage seeds from must not be read from it: the
    result would depend on the cache's history. :meth:`record` follows the store's own
    rule (each call's gaits not seen before, rounded as its keys, deduplicated and sorted,
    after the earlier ones), so that on a store that started empty :meth:`arrays` is the
    store's :meth:`EvaluationStore.arrays`.
    """

    def __init__(self) -> None:
        self._data: dict[bytes, tuple[float, float]] = {}

    def __len__(self) -> int:
        return len(self._data)

    def copy(self) -> "RunRecord":
        out = RunRecord()
        out._data = dict(self._data)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> "RunRecord":
        """The record :meth:`to_dict` wrote (NaN stored as None), in its order."""
        out = cls()
        X = np.asarray(d["X"], dtype=float).reshape(-1, 3)
        P, v = (np.array([np.nan if x is None else x for x in d[k]], dtype=float)  # type: ignore[union-attr]
                for k in ("power", "speed"))
        for x, p, s in zip(X, P, v, strict=True):
            out._data[x.tobytes()] = (float(p), float(s))
        return out

    def to_dict(self) -> dict:
        X, P, v = self.arrays()
        return {"X": X.tolist(), "power": P.tolist(), "speed": v.tolist()}

    def record(self, X: np.ndarray, power: np.ndarray, speed: np.ndarray) -> None:
        """Add one call's gaits X (B, 3) and their power (W) and speed (m/s)."""
        keys = np.round(np.asarray(X, dtype=float).reshape(-1, 3), EvaluationStore._DECIMALS)
        values = {k.tobytes(): (float(p), float(v)) for k, p, v in zip(keys, power, speed,
                                                                        strict=True)}
        new = np.array([k.tobytes() not in self._data for k in keys], dtype=bool)
        for k in np.unique(keys[new], axis=0) if new.any() else ():
            self._data[k.tobytes()] = values[k.tobytes()]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every recorded gait: X (N, 3), power (N,) W, speed (N,) m/s."""
        if not self._data:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        X = np.array([np.frombuffer(k, dtype=float) for k in self._data]).reshape(-1, 3)
        values = np.array(list(self._data.values()), dtype=float)
        return X, values[:, 0], values[:, 1]


@dataclasses.dataclass(frozen=True)
class Computed:
    """A stage's result computed elsewhere (another process), with the seconds it took there."""

    result: dict
    seconds: float  # s, wall time of the computation itself


def _stage_path(cache: Path, name: str, settings: dict) -> Path:
    return cache / f"{name}-{settings_key(settings)}.json"


def _read_stage(path: Path, settings: dict) -> dict | None:
    if path.exists():
        try:
            stored = json.loads(path.read_text())
            if stored.get("settings") == settings:
                return stored
        except (OSError, ValueError, KeyError):
            pass  # unreadable: recompute
    return None


def stage_is_cached(cache: Path, name: str, settings: dict) -> bool:
    """Whether :func:`cached_stage` would reuse a stored result for these settings."""
    settings = jsonable(settings)
    return _read_stage(_stage_path(cache, name, settings), settings) is not None


def read_stage(cache: Path, name: str, settings: dict) -> dict:
    """The stored result of a cached stage (:func:`stage_is_cached` says whether there is one).

    Raises:
        KeyError: if no result is stored for these settings.
    """
    settings = jsonable(settings)
    stored = _read_stage(_stage_path(cache, name, settings), settings)
    if stored is None or "result" not in stored:
        raise KeyError(f"no cached {name} stage for these settings")
    return stored["result"]


def cached_stage(cache: Path, name: str, settings: dict,
                 compute: Callable[[], dict | Computed], timings: dict, label: str,
                 report: Progress, total: int) -> dict:
    """Return the cached result of a stage with these settings, or compute and store it.

    ``compute`` returns the result, or a :class:`Computed` when the work ran elsewhere: its
    seconds are then stored as the stage's cost, and the wait for it as this run's time.
    """
    settings = jsonable(settings)
    path = _stage_path(cache, name, settings)
    t0 = time.perf_counter()
    report(label, 0, total)
    stored = _read_stage(path, settings)
    if stored is not None and "compute_seconds" in stored and "result" in stored:
        timings[label] = StageTiming(time.perf_counter() - t0,
                                     float(stored["compute_seconds"]), True)
        report(label, total, total)
        return stored["result"]
    result = compute()
    seconds = time.perf_counter() - t0
    computed = seconds
    if isinstance(result, Computed):
        result, computed = result.result, result.seconds
        report(label, total, total)
    atomic_write_text(path, json.dumps({"settings": settings, "compute_seconds": computed,
                                        "versions": versions(), "result": jsonable(result)}))
    timings[label] = StageTiming(seconds, computed, False)
    return result


def result_to_dict(r: OptimizationResult) -> dict:
    return {"X": r.X.tolist(), "power": r.power.tolist(), "speed": r.speed.tolist(),
            "n_evaluations": r.n_evaluations, "n_calls": r.n_calls, "n_failed": r.n_failed,
            "seed": r.seed, "pop_size": r.pop_size, "n_gen": r.n_gen, "v_max": r.v_max}


def result_from_dict(d: Mapping[str, object]) -> OptimizationResult:
    return OptimizationResult(
        X=np.asarray(d["X"], dtype=float).reshape(-1, 3), power=np.asarray(d["power"], float),
        speed=np.asarray(d["speed"], float), n_evaluations=int(d["n_evaluations"]),
        n_calls=int(d["n_calls"]), n_failed=int(d["n_failed"]), seed=int(d["seed"]),
        pop_size=int(d["pop_size"]), n_gen=int(d["n_gen"]), v_max=float(d["v_max"]))


def cycle_to_dict(c: StudyCycle) -> dict:
    return {"cycle": c.cycle, "pop_size": c.pop_size, "n_gen": c.n_gen,
            "metrics": dataclasses.asdict(c.metrics), "mse_change_percent": c.mse_change_percent,
            "n_evaluations": c.n_evaluations, "converged": c.converged,
            "result": result_to_dict(c.result)}


def cycle_from_dict(d: Mapping[str, object]) -> StudyCycle:
    return StudyCycle(cycle=int(d["cycle"]), pop_size=int(d["pop_size"]), n_gen=int(d["n_gen"]),
                      metrics=FrontMetrics(**d["metrics"]),
                      mse_change_percent=float(d["mse_change_percent"]),
                      n_evaluations=int(d["n_evaluations"]), converged=bool(d["converged"]),
                      result=result_from_dict(d["result"]))
