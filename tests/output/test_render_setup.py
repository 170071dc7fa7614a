"""Pictures of a Setup: started and run by the same backend object as evaluate()."""

import numpy as np
import pytest

from snakemj.engine import mujoco_backend
from snakemj.engine.setup import Setup
from snakemj.output import render
from snakemj.params import Controller, Gait, ParameterError, Robot

GAIT = Gait.from_degrees(30.0, 60.0, 2.0)
ROBOT = Robot(n_links=4)


@pytest.mark.parametrize("ground", ["viscous", "coulomb"])
def test_a_picture_starts_where_evaluate_starts(ground):
    setup = Setup(ROBOT, ground=ground)
    traj = render.simulate_frames(GAIT, interval=0.05, count=2, setup=setup)
    G = GAIT.as_array()[None, :]
    model = setup.make_backend()
    base = mujoco_backend.compiled_model(ROBOT, model.ground, setup.controller,
                                         setup.sim.integrator)
    state0 = mujoco_backend.initial_mujoco_state(base, model.start(G).state, G, ROBOT)[0]
    np.testing.assert_array_equal(traj.state[0], state0)


def test_the_controller_reaches_the_frames():
    soft = Controller(kp=2.0e4, kd=100.0)
    given = render.simulate_frames(GAIT, ROBOT, controller=soft, interval=0.1, count=3)
    whole = render.simulate_frames(GAIT, interval=0.1, count=3, setup=Setup(ROBOT, soft))
    stiff = render.simulate_frames(GAIT, ROBOT, interval=0.1, count=3)
    np.testing.assert_array_equal(given.state, whole.state)
    assert not np.array_equal(given.state[-1], stiff.state[-1])


def test_a_picture_of_another_backend_is_refused(tmp_path):
    with pytest.raises(ParameterError, match="backend 'mujoco'"):
        render.render_gait(GAIT, out=tmp_path / "a.gif", seconds=0.2, fps=10,
                           setup=Setup(ROBOT, backend="analytic"))
    assert not (tmp_path / "a.gif").exists()
