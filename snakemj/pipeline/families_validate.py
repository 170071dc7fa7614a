"""The families study's MuJoCo stage: each family's optima re-simulated on MuJoCo.

Each family's front gaits nearest 25/50/75 % of the serpenoid's top speed run on MuJoCo
(the contact ground for the viscous law, the ``coulomb`` ground for Coulomb friction),
cached as one stage per ground and friction case.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluators import Evaluator
from snakemj.engine.setup import Setup
from snakemj.files import jsonable
from snakemj.params import Robot, SearchSpace
from snakemj.physics.families import family
from snakemj.pipeline.cache import cached_stage
from snakemj.study.families import FamilyFront
from snakemj.study.grid import settings_key

MUJOCO_GROUND = {"viscous": "contact", "coulomb": "coulomb"}  # where each is validated
VALIDATE_FRACTIONS: tuple[float, ...] = (0.25, 0.5, 0.75)  # of the serpenoid's top speed


def best_gaits(front: FamilyFront, top: float, fractions=VALIDATE_FRACTIONS) -> list[int]:
    """Indices of the front points nearest to ``fractions`` of the speed ``top``."""
    return [int(np.argmin(np.abs(front.speed - f * top))) for f in fractions]


def validate_fronts(space: SearchSpace, cache: Path, ground: str, robot: Robot,
              done: dict[str, FamilyFront], timings: dict, report: Callable,
              evaluator: Evaluator | None) -> list[dict]:
    """Each family's optima at 25/50/75 % of the serpenoid's top speed, on MuJoCo."""
    setup = Setup(robot=robot, backend="mujoco", ground=MUJOCO_GROUND[ground])
    top = float(done["serpenoid"].speed.max())
    n = robot.n_links

    def compute() -> dict:
        rows = []
        for name, front in done.items():
            fam = family(name, n_links=n, space=space)
            pick = best_gaits(front, top)
            W = front.X[pick] if name == "serpenoid" else fam.waveforms(front.X[pick], n)
            e = (evaluate if evaluator is None else evaluator)(W, setup=setup)
            for f, i, p, v, status in zip(VALIDATE_FRACTIONS, pick, e.power, e.speed,
                                          e.status):
                rows.append({"family": name, "fraction": f, "x": front.X[i].tolist(),
                             "kinematic_power": float(front.power[i]),
                             "kinematic_speed": float(front.speed[i]),
                             "mujoco_power": float(p), "mujoco_speed": float(v),
                             "status": str(status)})
        return {"rows": rows}

    key = {"stage": "family-validate", "model": setup.settings(),
           "fronts": {k: settings_key(jsonable(f.X)) for k, f in done.items()},
           "fractions": list(VALIDATE_FRACTIONS)}
    label = f"MuJoCo {robot.friction} {ground}"
    return cached_stage(cache, "family-validate", key, compute, timings, label, report,
                        0)["rows"]
