"""Many snakes stepped together: :class:`SnakeVectorEnv`, a Gymnasium vector environment.

One :class:`~snakemj.envs.batch.SnakeBatch` holds every snake, and one threaded
:func:`mujoco.rollout` call advances all of them by a control step, so the cost per
physics step stays near the rollout's own. Spaces, reward and info are the single
environment's (:mod:`snakemj.envs.snake_env`), batched; episodes reset in the
``next_step`` mode: the step after an episode ends resets that snake and returns its first
observation with reward 0.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from snakemj.engine.setup import Setup
from snakemj.envs.batch import SnakeBatch
from snakemj.envs.config import EnvConfig
from snakemj.envs.snake_env import observation_size, observe, reward_terms
from snakemj.params import ParameterError


class SnakeVectorEnv(VectorEnv):
    """``num_envs`` snakes of one Setup stepped by one threaded rollout per step.

    Args:
        num_envs: B, the number of snakes.
        setup: the model (backend ``mujoco``); default ``Setup()``.
        config: as :class:`~snakemj.envs.snake_env.SnakeEnv`; default ``EnvConfig()``.
        nthread: rollout threads (default 1: the calling thread); more run the snakes on a
            thread pool with the GIL released.

    Raises:
        ParameterError: for a bad ``num_envs``, a Setup off MuJoCo or a bad config.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, setup: Setup | None = None,
                 config: EnvConfig | None = None, *, nthread: int = 1) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ParameterError(f"num_envs must be an int >= 1, got {num_envs!r}")
        self.setup = Setup() if setup is None else setup
        self.config = EnvConfig() if config is None else config
        self.num_envs = num_envs
        self.batch = SnakeBatch(self.setup, self.config, num_envs, nthread=nthread)
        n = self.setup.robot.n_links
        self.single_action_space = spaces.Box(-1.0, 1.0, (n - 1,), np.float32)
        size = observation_size(n, self.config.contact_forces)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._horizon = int(round(self.config.horizon / self.config.control_dt))
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._ended = np.zeros(num_envs, dtype=bool)
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset every snake (at rest, straight up to ``reset_noise``; ``options["gait"]``
        starts each on that gait's orbit). Returns (observations (B, size), info)."""
        if seed is not None:
            seeds = seed if isinstance(seed, list) else np.random.SeedSequence(seed).spawn(
                self.num_envs)
            self._rngs = [np.random.default_rng(s) for s in seeds]
        self._reset_rows(np.arange(self.num_envs), options)
        return observe(self.batch), {}

    def _reset_rows(self, rows: np.ndarray, options: dict | None = None) -> None:
        gait = (options or {}).get("gait")
        if gait is not None:
            state = np.repeat(self.batch.gait_state(np.asarray(gait, dtype=float)), len(rows), 0)
        else:
            noise, J = self.config.reset_noise, self.setup.robot.n_links - 1
            phi = np.array([self._rngs[b].uniform(-noise, noise, J) for b in rows])
            state = self.batch.rest_state(phi.reshape(len(rows), J))
        self.batch.set_state(rows, state)
        self._steps[rows] = 0
        self._ended[rows] = False

    def close_extras(self, **kwargs) -> None:
        """Stop the rollout's threads."""
        self.batch.close()

    def step(self, actions):
        """One control step of every snake. Returns (obs, rewards, terminations,
        truncations, info), each batched; info's arrays are keyed as the single env's."""
        actions = np.asarray(actions, dtype=float).reshape(self.num_envs, -1)
        B = self.num_envs
        reward, terminated = np.zeros(B), np.zeros(B, dtype=bool)
        terms: dict[str, np.ndarray] = {}
        restart = np.flatnonzero(self._ended)
        go = np.flatnonzero(~self._ended)
        if restart.size:
            self._reset_rows(restart)
        if go.size:
            result = self.batch.step(actions[go], go)
            values = reward_terms(result, self.config)
            reward[go] = np.where(result.diverged, 0.0, values.pop("reward"))
            for key, v in values.items():
                terms.setdefault(key, np.zeros(B))[go] = v
            terminated[go] = result.diverged
            self._steps[go] += 1
        truncated = (self._steps >= self._horizon) & ~terminated
        truncated[restart] = False
        self._ended = terminated | truncated
        obs = np.nan_to_num(observe(self.batch), nan=0.0, posinf=0.0, neginf=0.0)
        return obs, reward, terminated, truncated, {**terms, "time_s": self.batch.time()}
