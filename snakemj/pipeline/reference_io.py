"""Reference fronts and their densification as JSON-ready data (the cache's form)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from snakemj.study.optimality import DenseFront
from snakemj.study.reference import ReferenceFront, SearchResult


def _search_to_dict(r: SearchResult) -> dict:
    return {"x": r.x.tolist(), "power": r.power, "speed": r.speed, "target": r.target,
            "nit": r.nit, "message": r.message}


def _search_from_dict(d: Mapping) -> SearchResult:
    return SearchResult(x=np.asarray(d["x"], dtype=float), power=float(d["power"]),
                        speed=float(d["speed"]), target=float(d["target"]), nit=int(d["nit"]),
                        message=str(d["message"]))


def reference_to_dict(ref: ReferenceFront) -> dict:
    """A reference front as JSON-ready data (NaN targets of top-speed searches as None)."""
    return {"X": ref.X.tolist(), "power": ref.power.tolist(), "speed": ref.speed.tolist(),
            "targets": ref.targets.tolist(),
            "passes": [[_search_to_dict(r) for r in p] for p in ref.passes],
            "moves": list(ref.moves), "converged": ref.converged,
            "n_simulated": ref.n_simulated}


def reference_from_dict(d: Mapping) -> ReferenceFront:
    """Inverse of :func:`reference_to_dict`."""
    def target(r: Mapping) -> Mapping:
        return {**r, "target": float("nan") if r["target"] is None else r["target"]}

    return ReferenceFront(
        X=np.asarray(d["X"], dtype=float).reshape(-1, 3),
        power=np.asarray(d["power"], dtype=float), speed=np.asarray(d["speed"], dtype=float),
        targets=np.asarray(d["targets"], dtype=float),
        passes=tuple(tuple(_search_from_dict(target(r)) for r in p) for p in d["passes"]),
        moves=tuple(float(m) for m in d["moves"]), converged=bool(d["converged"]),
        n_simulated=int(d["n_simulated"]))


def dense_to_dict(d: DenseFront) -> dict:
    return {"X": d.X.tolist(), "power": d.power.tolist(), "speed": d.speed.tolist(),
            "searches": [_search_to_dict(r) for r in d.searches], "checks": list(d.checks),
            "rounds": d.rounds, "n_simulated": d.n_simulated}


def dense_from_dict(d: Mapping) -> DenseFront:
    return DenseFront(X=np.asarray(d["X"], dtype=float).reshape(-1, 3),
                      power=np.asarray(d["power"], dtype=float),
                      speed=np.asarray(d["speed"], dtype=float),
                      searches=tuple(_search_from_dict(r) for r in d["searches"]),
                      checks=tuple(dict(c) for c in d["checks"]), rounds=int(d["rounds"]),
                      n_simulated=int(d["n_simulated"]))


def front_dict(X: np.ndarray, power: np.ndarray, speed: np.ndarray) -> dict:
    return {"X": np.asarray(X).tolist(), "power": np.asarray(power).tolist(),
            "speed": np.asarray(speed).tolist()}
