"""The serpenoid played through the environment gives evaluate's power and speed."""

import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from snakemj.engine.evaluate import evaluate  # noqa: E402
from snakemj.engine.setup import Setup  # noqa: E402
from snakemj.envs import EnvConfig, SerpenoidPolicy, SnakeEnv, SnakeVectorEnv  # noqa: E402
from snakemj.params import Gait, ParameterError, Robot  # noqa: E402

STEPS_PER_CYCLE = 160  # control steps per gait period


def play(env: SnakeEnv, gait: np.ndarray, cycles: int) -> tuple[float, float, float]:
    """Mean power (W), forward speed (m/s) and |CoM displacement| / T (m/s) of the last cycle."""
    policy = SerpenoidPolicy(gait, n_links=env.setup.robot.n_links, config=env.config)
    _, info = env.reset(options={"gait": gait})
    power, speed, com = [], [], [info["com_m"]]
    for _ in range(cycles * STEPS_PER_CYCLE):
        _, _, terminated, _, info = env.step(policy(info["time_s"]))
        assert not terminated
        power.append(info["power_W"])
        speed.append(info["forward_speed_m_s"])
        com.append(info["com_m"])
    period = 2 * math.pi / gait[2]
    last = slice(-STEPS_PER_CYCLE, None)
    return (float(np.mean(power[last])), float(np.mean(speed[last])),
            float(np.linalg.norm(com[-1] - com[-1 - STEPS_PER_CYCLE]) / period))


@pytest.mark.parametrize("friction,gait_deg,ground", [
    ("sliding", (25, 60, 2), "contact"),  # the report's sliding optimum near 2.7 m/s
    ("rolling", (25, 70, 2), "contact"),
    ("sliding", (25, 60, 2), "viscous"),
])
def test_optimal_gaits_through_the_env_give_evaluates_power_and_speed(friction, gait_deg, ground):
    setup = Setup(robot=Robot(friction=friction), ground=ground)
    gait = Gait.from_degrees(*gait_deg).as_array()
    ref = evaluate(gait[None], setup=setup, nthread=1)
    assert ref.status[0] == "ok"
    env = SnakeEnv(setup, EnvConfig(control_dt=2 * math.pi / gait[2] / STEPS_PER_CYCLE,
                                    horizon=100.0))
    power, speed, travel = play(env, gait, cycles=2)
    assert power == pytest.approx(ref.power[0], rel=0.01)
    assert speed == pytest.approx(ref.speed[0], rel=0.01)
    assert travel == pytest.approx(ref.speed[0], rel=0.01)


def test_the_policy_plays_the_reference_at_the_end_of_each_step():
    config = EnvConfig(control_dt=0.05)
    gait = Gait.from_degrees(30, 45, 1.5).as_array()
    policy = SerpenoidPolicy(gait, n_links=4, config=config)
    t = np.array([0.0, 0.3])
    expected = np.radians(30) * np.sin(1.5 * (t[:, None] + 0.05) + np.radians(45) * np.arange(3))
    np.testing.assert_allclose(policy(t), expected / config.max_angle, rtol=1e-6)
    np.testing.assert_allclose(policy(0.3), policy(t)[1])


def test_the_vector_env_plays_one_gait_in_every_snake():
    gait = Gait.from_degrees(25, 60, 2).as_array()
    config = EnvConfig(control_dt=0.02)
    vec = SnakeVectorEnv(4, Setup(robot=Robot(n_links=4)), config)
    policy = SerpenoidPolicy(gait, n_links=4, config=config)
    vec.reset(options={"gait": gait})
    for _ in range(10):
        _, reward, _, _, info = vec.step(policy(vec.batch.time()))
    assert np.ptp(reward) == 0.0 and reward[0] > 0


def test_the_policy_refuses_what_the_env_cannot_play():
    with pytest.raises(ParameterError, match="action='reference'"):
        SerpenoidPolicy((0.4, 1.0, 2.0), n_links=6, config=EnvConfig(action="torque"))
    with pytest.raises(ParameterError, match="exceeds max_angle"):
        SerpenoidPolicy((0.4, 1.0, 2.0), n_links=6, config=EnvConfig(max_angle=0.3))


def test_over_a_cycle_the_input_power_is_what_the_viscous_ground_dissipates():
    # At periodic steady state the kinetic energy comes back: power in = power dissipated.
    setup = Setup(ground="viscous")
    gait = Gait.from_degrees(30, 50, 1.5).as_array()
    env = SnakeEnv(setup, EnvConfig(control_dt=2 * math.pi / gait[2] / STEPS_PER_CYCLE))
    policy = SerpenoidPolicy(gait, n_links=6, config=env.config)
    _, info = env.reset(options={"gait": gait})
    power, dissipated = [], []
    for _ in range(2 * STEPS_PER_CYCLE):
        _, _, _, _, info = env.step(policy(info["time_s"]))
        power.append(info["power_W"])
        dissipated.append(info["dissipated_W"])
    last = slice(-STEPS_PER_CYCLE, None)
    assert np.mean(power[last]) == pytest.approx(np.mean(dissipated[last]), rel=2e-3)
