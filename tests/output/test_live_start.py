"""The live view starts a gait where evaluate() and the pictures start it: the Setup's backend."""

import mujoco
import numpy as np
import pytest

from snakemj.engine import mujoco_backend
from snakemj.engine.analytic_backend import step_plan
from snakemj.engine.setup import Setup
from snakemj.output import render
from snakemj.output.live import LiveSnake
from snakemj.params import Gait, ParameterError, Robot, Simulation

GAIT = Gait.from_degrees(30, 60, 2)


def _state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    out = np.empty(mujoco.mj_stateSize(model, mujoco_backend.STATE_SPEC))
    mujoco.mj_getState(model, data, out, mujoco_backend.STATE_SPEC)
    return out


def _backend_state(setup: Setup, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The MuJoCo state and step bound the Setup's backend starts the gaits G (1, 3) at."""
    start = setup.make_backend().start(G)
    base = mujoco_backend.compiled_model(setup.robot, setup.model_ground, setup.controller,
                                         setup.sim.integrator)
    return mujoco_backend.initial_mujoco_state(base, start.state, G, setup.robot)[0], start.max_dt


@pytest.mark.parametrize("setup", [
    Setup(ground="viscous"),
    Setup(ground="coulomb"),
    Setup(robot=Robot(n_links=5, friction="rolling", mass=2.0), ground="coulomb"),
    Setup(ground="viscous", sim=Simulation(warm_start=False)),
], ids=["viscous", "coulomb", "coulomb-5-links", "viscous-cold"])
def test_live_view_starts_where_the_backend_starts_the_gait(setup):
    """The live snake's initial MuJoCo state is the one the backend's start gives, bit for
    bit, its step is evaluate()'s (the largest dividing the half period within the start's
    bound), and a picture's first frame is the same state."""
    G = GAIT.as_array()[None, :]
    expected, max_dt = _backend_state(setup, G)
    snake = LiveSnake(GAIT, setup=setup)
    np.testing.assert_array_equal(_state(snake.model, snake.data), expected)
    dt, half, _ = step_plan(G, setup.sim, max_dt)
    assert snake.dt == dt[0] and snake.cycle_steps == 2 * half[0]
    traj = render.simulate_frames(GAIT, interval=0.1, count=1, setup=setup)
    np.testing.assert_array_equal(traj.state[0], expected)


def test_live_view_on_the_dry_ground_starts_on_the_dry_orbit_not_at_rest():
    """On ``coulomb`` the backend starts the gait on the Coulomb law's orbit (moving), not at rest."""
    snake = LiveSnake(GAIT, ground="coulomb")
    assert np.abs(snake.data.qvel).max() > 1e-3


def test_a_new_gait_runs_at_the_step_the_backend_starts_it_at():
    setup = Setup(ground="viscous")
    snake = LiveSnake(GAIT, setup=setup, handover_time=0.0)
    new = Gait.from_degrees(45, 120, 2.5).as_array()
    snake.set_gait(new)
    snake.step()
    G = snake.target[None, :]
    dt, _, _ = step_plan(G, setup.sim, setup.make_backend().start(G).max_dt)
    assert snake.dt == dt[0]


def test_the_separate_arguments_make_the_same_setup():
    robot = Robot(n_links=5)
    a = LiveSnake(GAIT, robot, ground="coulomb")
    b = LiveSnake(GAIT, setup=Setup(robot=robot, ground="coulomb"))
    assert a.setup == b.setup
    np.testing.assert_array_equal(_state(a.model, a.data), _state(b.model, b.data))


def test_the_live_view_needs_the_mujoco_backend():
    with pytest.raises(ParameterError, match="backend 'mujoco'"):
        LiveSnake(GAIT, setup=Setup(backend="analytic", ground="viscous"))
    with pytest.raises(ParameterError, match="either a Setup"):
        LiveSnake(GAIT, ground="coulomb", setup=Setup())
