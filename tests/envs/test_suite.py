"""The dm_control task: the suite's conventions, and the Gymnasium env's reward on the same MJCF."""

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from snakemj import suite  # noqa: E402
from snakemj.engine.setup import Setup  # noqa: E402
from snakemj.envs import EnvConfig, SnakeEnv  # noqa: E402
from snakemj.params import ParameterError, Robot  # noqa: E402


@pytest.mark.parametrize("ground", ["contact", "viscous"])
def test_forward_task_gives_the_gym_envs_rewards_and_observations(ground):
    setup, config = Setup(robot=Robot(n_links=4), ground=ground), EnvConfig(horizon=0.2)
    env = suite.load("snake", "forward", task_kwargs={"setup": setup, "config": config})
    gym_env = SnakeEnv(setup, config)
    ts = env.reset()
    obs, _ = gym_env.reset()
    assert list(ts.observation) == ["joints", "joint_rates", "head", "body_velocity"]
    np.testing.assert_allclose(np.concatenate(list(ts.observation.values())), obs, atol=1e-7)
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-0.3, 0.3, 3).astype(np.float32)
        ts = env.step(a.astype(float))
        obs, reward, *_ = gym_env.step(a)
        assert ts.reward == pytest.approx(reward, rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(np.concatenate(list(ts.observation.values())), obs,
                                   rtol=1e-5, atol=1e-5)
    assert ts.last() and ts.discount == 1.0  # the horizon: 10 steps of 20 ms


def test_the_action_spec_is_the_reference_in_unit_bounds():
    env = suite.load("snake", "forward", task_kwargs={"setup": Setup(robot=Robot(n_links=4))})
    spec = env.action_spec()
    assert spec.shape == (3,) and (spec.minimum == -1).all() and (spec.maximum == 1).all()
    assert env.physics.timestep() * round(0.02 / env.physics.timestep()) == pytest.approx(0.02)


def test_unknown_names_are_refused_with_those_there_are():
    with pytest.raises(ParameterError, match="domain must be one of snake"):
        suite.load("swimmer", "forward")
    with pytest.raises(ParameterError, match="must be one of forward"):
        suite.load("snake", "reach")
    with pytest.raises(ParameterError, match="reference angles"):
        suite.load("snake", "forward", task_kwargs={"config": EnvConfig(action="torque")})


def test_the_task_and_the_baseline_need_no_gymnasium():
    import subprocess
    import sys

    probe = ("import sys; sys.modules['gymnasium'] = None\n"
             "from snakemj import suite\n"
             "import snakemj.envs as envs\n"
             "suite.load('snake', 'forward').reset()\n"
             "envs.SerpenoidPolicy((0.4, 1.0, 2.0), n_links=6, config=envs.EnvConfig())\n"
             "try:\n    envs.SnakeEnv\nexcept ImportError as exc:\n    print(exc)\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert 'needs Gymnasium: pip install "snakemj[envs]"' in out.stdout
