"""The snake as a learning environment (Gymnasium), with the serpenoid gait as baseline.

``import snakemj.envs`` registers ``snakemj/Snake-v0`` (the default Setup: contact ground,
sliding) and one id per ground, ``snakemj/SnakeContact-v0``, ``snakemj/SnakeViscous-v0``
and ``snakemj/SnakeCoulomb-v0``; a rolling robot is ``gymnasium.make(id,
setup=Setup(robot=Robot(friction="rolling"), ground=...))``. Gymnasium is an optional
dependency: ``pip install "snakemj[envs]"``.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError('snakemj.envs needs Gymnasium: pip install "snakemj[envs]"') from exc

from snakemj.envs.baseline import SerpenoidPolicy
from snakemj.envs.config import ACTIONS, EnvConfig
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


def make_setup(ground: str, setup=None):
    """The Setup of an id's ground: ``setup`` if given, else ``Setup(ground=ground)``."""
    from snakemj.engine.setup import Setup

    return Setup(ground=ground) if setup is None else setup


def _make(ground: str):
    def make(setup=None, **kwargs) -> SnakeEnv:
        return SnakeEnv(make_setup(ground, setup), **kwargs)
    return make


def _make_vector(ground: str):
    def make(num_envs: int, setup=None, **kwargs) -> SnakeVectorEnv:
        return SnakeVectorEnv(num_envs, make_setup(ground, setup), **kwargs)
    return make


def _register() -> None:
    for env_id, ground in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=_make(ground),
                               vector_entry_point=_make_vector(ground))


_register()
