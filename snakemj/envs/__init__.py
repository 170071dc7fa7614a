"""The snake as a learning environment (Gymnasium), with the serpenoid gait as baseline.

``import snakemj.envs`` registers ``snakemj/Snake-v0`` (the default Setup: contact ground,
sliding) and one id per ground, ``snakemj/SnakeContact-v0``, ``snakemj/SnakeViscous-v0``
and ``snakemj/SnakeCoulomb-v0``; a rolling robot is ``gymnasium.make(id,
setup=Setup(robot=Robot(friction="rolling"), ground=...))``. Gymnasium is an optional
dependency (``pip install "snakemj[envs]"``): without it the package still imports, so that
the dm_control task (:mod:`snakemj.suite`) and the baseline work, and :class:`SnakeEnv` and
:class:`SnakeVectorEnv` say what to install.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from snakemj.envs.baseline import SerpenoidPolicy
from snakemj.envs.config import ACTIONS, EnvConfig

try:
    import gymnasium
except ImportError:  # the dm_control task and the baseline need no Gymnasium
    gymnasium = None

if TYPE_CHECKING:
    from snakemj.engine.setup import Setup
    from snakemj.envs.snake_env import SnakeEnv
    from snakemj.envs.vector import SnakeVectorEnv

__all__ = ["ACTIONS", "EnvConfig", "SerpenoidPolicy", "SnakeEnv", "SnakeVectorEnv", "ENV_IDS",
           "make_setup"]

# Environment id -> ground of its Setup.
ENV_IDS: dict[str, str] = {
    "snakemj/Snake-v0": "contact",
    "snakemj/SnakeContact-v0": "contact",
    "snakemj/SnakeViscous-v0": "viscous",
    "snakemj/SnakeCoulomb-v0": "coulomb",
}
_GYMNASIUM_NAMES = {"SnakeEnv": "snakemj.envs.snake_env", "SnakeVectorEnv": "snakemj.envs.vector"}


def __getattr__(name: str) -> object:
    if name not in _GYMNASIUM_NAMES:
        raise AttributeError(f"module 'snakemj.envs' has no attribute {name!r}")
    if gymnasium is None:
        raise ImportError(f'snakemj.envs.{name} needs Gymnasium: pip install "snakemj[envs]"')
    return getattr(importlib.import_module(_GYMNASIUM_NAMES[name]), name)


def make_setup(ground: str, setup: Setup | None = None) -> Setup:
    """The Setup of an id's ground: ``setup`` if given, else ``Setup(ground=ground)``."""
    from snakemj.engine.setup import Setup

    return Setup(ground=ground) if setup is None else setup


def _make(ground: str):
    def make(setup=None, **kwargs) -> SnakeEnv:
        from snakemj.envs.snake_env import SnakeEnv

        return SnakeEnv(make_setup(ground, setup), **kwargs)
    return make


def _make_vector(ground: str):
    def make(num_envs: int, setup=None, **kwargs) -> SnakeVectorEnv:
        from snakemj.envs.vector import SnakeVectorEnv

        return SnakeVectorEnv(num_envs, make_setup(ground, setup), **kwargs)
    return make


def _register() -> None:
    for env_id, ground in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=_make(ground),
                               vector_entry_point=_make_vector(ground))


if gymnasium is not None:
    _register()
