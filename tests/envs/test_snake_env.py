"""SnakeEnv: Gymnasium's checker, the reward's parts, determinism, batch against one by one."""

import os

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import snakemj.envs  # noqa: E402, F401 - registers the ids
from snakemj.engine.setup import Setup  # noqa: E402
from snakemj.envs import ENV_IDS, EnvConfig, SnakeEnv, SnakeVectorEnv  # noqa: E402
from snakemj.output import gl  # noqa: E402
from snakemj.params import ParameterError, Robot  # noqa: E402

SMALL = Robot(n_links=4)


def _rollout(env, actions, seed=0):
    obs, info = env.reset(seed=seed)
    out = [np.concatenate([obs, [0.0]])]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append(np.concatenate([obs, [reward]]))
    return np.array(out), info


@pytest.mark.filterwarnings("ignore:.*Box observation space.*")
@pytest.mark.parametrize("ground", ["contact", "viscous", "coulomb"])
@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_gymnasium_checker_passes(ground, friction):
    env = SnakeEnv(Setup(robot=Robot(n_links=4, friction=friction), ground=ground))
    check_env(env)
    assert env.observation_space.shape == (2 * 3 + 5,)


def test_every_id_is_registered_on_its_ground():
    for env_id, ground in ENV_IDS.items():
        env = gymnasium.make(env_id, setup=Setup(robot=SMALL, ground=ground))
        assert env.unwrapped.setup.ground == ground
    assert gymnasium.make("snakemj/SnakeViscous-v0").unwrapped.setup == Setup(ground="viscous")


def test_reward_is_speed_minus_weighted_power_with_units_in_info():
    env = SnakeEnv(Setup(robot=SMALL), power_weight=0.25)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.full(3, 0.2, np.float32))
    assert reward == pytest.approx(info["forward_speed_m_s"] - 0.25 * info["power_W"])
    assert info["power_cost"] == pytest.approx(0.25 * info["power_W"])
    assert {"time_s", "com_m", "heading_rad", "lateral_speed_m_s"} <= set(info)
    assert info["time_s"] == pytest.approx(env.config.control_dt)


def test_reported_speed_is_the_finite_difference_of_the_com():
    # One physics step a control step: the speeds are the samples at each step's start,
    # along and across the heading there, and their sum is the CoM's displacement.
    dt = 1e-3
    env = SnakeEnv(Setup(robot=SMALL, ground="viscous"), control_dt=dt)
    env.reset(seed=0)
    info = env.step(np.zeros(3, np.float32))[4]
    start, v = info["com_m"], []
    for k in range(400):
        h = info["heading_rad"]
        a = (0.3 * np.sin(4.0 * dt * k + np.arange(3))).astype(np.float32)
        _, _, _, _, info = env.step(a)
        v.append(info["forward_speed_m_s"] * np.array([np.cos(h), np.sin(h)])
                 + info["lateral_speed_m_s"] * np.array([-np.sin(h), np.cos(h)]))
    travel = info["com_m"] - start
    assert np.abs(travel).max() > 1e-2
    np.testing.assert_allclose(np.sum(v, axis=0) * dt, travel, rtol=1e-2, atol=1e-4)


def test_kinematic_observation_matches_the_sensors():
    env = SnakeEnv(Setup(robot=SMALL, ground="viscous"))
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.3, -0.2, 0.1], np.float32))
    import mujoco

    from snakemj.engine.mujoco_backend import STATE_SPEC

    batch = env.batch
    data = mujoco.MjData(batch.model)
    mujoco.mj_setState(batch.model, data, batch.state[0], STATE_SPEC)
    mujoco.mj_forward(batch.model, data)
    k = batch.kinematics()
    sd = data.sensordata
    np.testing.assert_allclose(k["com"][0], sd[batch.lay.com], atol=1e-12)
    np.testing.assert_allclose(k["com_vel"][0], sd[batch.lay.com_vel], atol=1e-10)
    np.testing.assert_allclose(k["phi_dot"][0], sd[batch.lay.phi_dot], atol=1e-12)


def test_the_same_seed_repeats_exactly():
    env = SnakeEnv(Setup(robot=SMALL), reset_noise=0.1)
    actions = np.random.default_rng(3).uniform(-0.2, 0.2, (10, 3)).astype(np.float32)
    a, _ = _rollout(env, actions, seed=7)
    b, _ = _rollout(env, actions, seed=7)
    c, _ = _rollout(env, actions, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("nthread", [1, 2])
def test_the_vector_env_steps_each_snake_as_the_single_env(nthread):
    setup, config = Setup(robot=SMALL), EnvConfig(reset_noise=0.05, horizon=0.1)
    vec = SnakeVectorEnv(3, setup, config, nthread=nthread)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.2, 0.2, (8, 3, 3)).astype(np.float32)
    obs, _ = vec.reset(seed=0)
    singles = [SnakeEnv(setup, config) for _ in range(3)]
    for env, b in zip(singles, range(3)):
        env.reset()
        env.batch.set_state(np.array([0]), vec.batch.state[b:b + 1])
    ended = np.zeros(3, bool)
    for a in actions:
        obs, reward, terminated, truncated, info = vec.step(a)
        for b, env in enumerate(singles):
            if ended[b]:
                continue
            o, r, te, tr, _ = env.step(a[b])
            np.testing.assert_array_equal(obs[b], o)
            assert reward[b] == r and terminated[b] == te and truncated[b] == tr
        ended |= truncated
    assert ended.all()  # the horizon of 5 steps truncated every snake


def test_torque_action_drives_the_joints_and_measures_their_power():
    env = SnakeEnv(Setup(robot=SMALL, ground="viscous"), action="torque", max_torque=10.0)
    obs, _ = env.reset(seed=0)
    obs, _, _, _, info = env.step(np.zeros(3, np.float32))
    assert info["power_W"] == 0.0 and np.abs(obs[:6]).max() == 0.0  # no torque: at rest
    obs, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
    assert info["torque_N_m"][0] == 10.0 and obs[3] > 0  # the first joint turns, positive work
    assert info["power_W"] > 0
    # The viscous ground dissipates what the joints put in, plus the kinetic energy's change.
    assert info["dissipated_W"] > 0


def test_divergence_terminates_and_the_horizon_truncates():
    env = SnakeEnv(Setup(robot=SMALL), max_speed=1e-3)
    env.reset(seed=0)
    _, reward, terminated, truncated, _ = env.step(np.ones(3, np.float32))
    assert terminated and not truncated and reward == 0.0
    env = SnakeEnv(Setup(robot=SMALL), horizon=0.06)
    env.reset(seed=0)
    flags = [env.step(np.zeros(3, np.float32))[3] for _ in range(3)]
    assert flags == [False, False, True]


@pytest.mark.parametrize("fields,match", [
    ({"action": "angle"}, "action must be one of"),
    ({"control_dt": 0.0}, "control_dt must be"),
    ({"power_weight": -1.0}, "power_weight must be"),
    ({"horizon": 0.001}, "horizon"),
])
def test_bad_settings_say_what_is_allowed(fields, match):
    with pytest.raises(ParameterError, match=match):
        SnakeEnv(**fields)


def test_a_setup_off_mujoco_is_refused():
    with pytest.raises(ParameterError, match="backend 'mujoco'"):
        SnakeEnv(Setup(backend="analytic"))


def test_rgb_array_renders_off_screen():
    try:
        gl.choose_backend()
    except gl.RenderBackendError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"no OpenGL back-end on CI: {exc}")
        pytest.skip(f"no OpenGL back-end: {exc}")
    env = SnakeEnv(Setup(robot=SMALL), render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (320, 480, 3) and frame.dtype == np.uint8 and frame.std() > 0


def test_human_mode_without_a_display_is_one_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    env = SnakeEnv(Setup(robot=SMALL), render_mode="human")
    env.reset(seed=0)
    with pytest.raises(gl.RenderBackendError, match="needs a display"):
        env.render()


@pytest.mark.parametrize("ground", ["contact", "viscous", "coulomb"])
def test_ground_forces_oppose_each_links_motion(ground):
    import mujoco

    env = SnakeEnv(Setup(robot=SMALL, ground=ground), contact_forces=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2 * 3 + 5 + 2 * 4,) and not obs[-8:].any()  # at rest: no friction
    for k in range(10):
        obs, *_ = env.step(np.array([0.3, -0.3, 0.3], np.float32) * (-1) ** k)
    batch, model = env.batch, env.batch.model
    data = mujoco.MjData(model)
    from snakemj.engine.mujoco_backend import STATE_SPEC

    mujoco.mj_setState(model, data, batch.state[0], STATE_SPEC)
    mujoco.mj_forward(model, data)
    force = obs[-8:].reshape(4, 2)
    velocity = np.zeros(6)
    for i in range(4):
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body(f"link{i}").id,
                                 velocity, 1)  # in the link's frame: rotation, then translation
        assert force[i] @ velocity[3:5] < 0  # friction dissipates
