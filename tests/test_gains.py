"""The controller gains that follow the robot (Controller.fitted) and the robots they must run.

The rule keeps the report's joint servo (natural frequency sqrt(kp / J), damping ratio
kd / (2 sqrt(kp J))) on every robot; the report's robot keeps kp = 1e5, kd = 200 exactly.
The test robots are those a user tried: a handful of gaits across the search space must
evaluate ``ok`` on MuJoCo's contact ground with no gains given.
"""

import dataclasses
import math

import numpy as np
import pytest

from snakemj.engine.evaluate import evaluate
from snakemj.engine.setup import Setup
from snakemj.params import Controller, Robot

ROBOTS = {
    "report": Robot(),
    "small": Robot(n_links=8, half_length=0.05, mass=0.2, c_t=0.05, c_n=2.0),
    "tiny": Robot(n_links=12, half_length=0.03, mass=0.05, c_t=0.02, c_n=1.0),
    "heavy": Robot(n_links=4, half_length=0.5, mass=5.0, c_t=0.5, c_n=50.0),
}
# Gaits across the search space (deg, deg, rad/s): corners, the middle, fast and slow.
GAITS_DEG = ((3, 6, 0.5), (30, 60, 2.0), (90, 180, 5.0), (60, 30, 5.0), (45, 120, 4.0),
             (10, 170, 1.0))
GAITS = np.array([[math.radians(a), math.radians(b), w] for a, b, w in GAITS_DEG])


def test_the_reports_robot_keeps_the_reports_gains_exactly() -> None:
    c = Setup().controller
    assert (c.kp, c.kd) == (1.0e5, 200.0)
    assert Controller().fitted(Robot()) == Controller(kp=1.0e5, kd=200.0)
    assert dataclasses.asdict(Setup().controller) == {"kp": 1.0e5, "kd": 200.0}
    assert dataclasses.asdict(Controller()) == {"kp": 1.0e5, "kd": 200.0}


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_fitted_gains_keep_the_servos_frequency_and_damping(name: str) -> None:
    robot = ROBOTS[name]
    c = Setup(robot=robot).controller
    J = robot.inertia
    assert math.sqrt(c.kp / J) == pytest.approx(math.sqrt(3.0e5), rel=1e-12)
    assert c.kd / (2.0 * math.sqrt(c.kp * J)) == pytest.approx(math.sqrt(0.3), rel=1e-12)


def test_explicit_gains_win_and_one_left_out_still_follows() -> None:
    robot = ROBOTS["small"]
    assert Setup(robot=robot, controller=Controller(kp=100.0, kd=0.02)).controller == \
        Controller(kp=100.0, kd=0.02)
    half = Setup(robot=robot, controller=Controller(kp=100.0)).controller
    assert (half.kp, half.kd) == (100.0, pytest.approx(0.1))
    # An explicit gain equal to the report's is not 'left out'.
    assert Controller(kp=1e5, kd=200.0) != Controller()
    assert Setup(robot=robot, controller=Controller(kp=1e5, kd=200.0)).controller.kp == 1e5


def test_default_radius_follows_the_link() -> None:
    assert Robot().radius == 0.05
    assert Robot(half_length=0.03).radius == pytest.approx(0.0015)
    assert Robot(half_length=0.03, radius=0.01).radius == 0.01


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
@pytest.mark.parametrize("name", ["small", "tiny", "heavy"])
def test_every_test_robot_runs_with_no_gains_given(name: str, friction: str) -> None:
    robot = dataclasses.replace(ROBOTS[name], friction=friction)
    out = evaluate(GAITS, robot, ground="contact", nthread=1)
    assert list(out.status) == ["ok"] * len(GAITS)
    assert np.all(out.max_tracking_error < 0.05)  # rad: the joints follow the reference


def test_the_reports_gains_diverge_on_the_small_robot() -> None:
    """What the rule is for: the report's gains are far too stiff for a 0.2 kg, 0.1 m link."""
    out = evaluate(GAITS[1:2], ROBOTS["small"], controller=Controller(kp=1e5, kd=200.0),
                   nthread=1)
    assert out.status[0] == "unstable"
