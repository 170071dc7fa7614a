"""The live gait (snakemj.output.live), its overlay's figures and the viewer's keys, without a window."""

import math

import mujoco
import numpy as np
import pytest

from snakemj.engine.evaluate import evaluate
from snakemj.output.live import GAIT_STEPS, Handover, LiveSnake, step_for
from snakemj.output.overlay import overlay_text, overlay_value, read_front, readout
from snakemj.output.viewer import (
    KEY_DOWN,
    KEY_F9,
    KEY_F10,
    KEY_HOME,
    KEY_PAGE_UP,
    KEY_RIGHT,
    KEY_UP,
    Controls,
    FollowCamera,
)
from snakemj.params import Gait, ParameterError, Robot, SearchSpace

OLD, NEW = Gait.from_degrees(30, 60, 2).as_array(), Gait.from_degrees(45, 120, 2.5).as_array()


def test_handover_reference_is_continuous_and_ends_on_the_new_gait():
    """phi_r and phi_r' have no jump where the handover starts and ends, phi_r' is the
    derivative of phi_r, and after the handover the reference is the new gait's (eq. 20),
    shifted in phase."""
    h = Handover(start=1.0, duration=0.8, phase=0.3, old=OLD, new=NEW)
    eps = 1e-7
    for t in (h.start, h.end):
        phi, phi_dot = h.reference(np.array([t - eps, t + eps]), 6)
        assert np.abs(np.diff(phi, axis=0)).max() < 1e-5
        assert np.abs(np.diff(phi_dot, axis=0)).max() < 1e-5
    t = np.linspace(0.5, 2.5, 40001)
    phi, phi_dot = h.reference(t, 6)
    smooth = (np.abs(t - h.start) > 1e-3) & (np.abs(t - h.end) > 1e-3)  # phi_r is C1 there
    smooth[[0, -1]] = False
    np.testing.assert_allclose(np.gradient(phi, t, axis=0)[smooth], phi_dot[smooth], atol=2e-5)
    after = t > h.end
    shift = h.phase_at(h.end) - NEW[2] * h.end
    j = np.arange(5)
    expected = NEW[0] * np.sin(NEW[2] * t[after, None] + shift + j * NEW[1])
    np.testing.assert_allclose(phi[after], expected, atol=1e-12)
    before = t < h.start
    expected = OLD[0] * np.sin(OLD[2] * (t[before, None] - 1.0) + 0.3 + j * OLD[1])
    np.testing.assert_allclose(phi[before], expected, atol=1e-12)


def test_step_divides_the_half_period():
    dt, steps = step_for(NEW)
    assert dt <= 1.75e-3 and steps * dt == pytest.approx(2 * math.pi / NEW[2], rel=1e-12)
    assert steps % 2 == 0


def test_live_snake_follows_the_same_trajectory_as_the_renderer():
    """The viewer's stepping loop and the renderer's sampled simulation agree."""
    from snakemj.output import render

    gait = Gait.from_degrees(30, 60, 2)
    snake = LiveSnake(gait, ground="viscous")
    for _ in range(100):
        snake.step()
    traj = render.simulate_frames(gait, Robot(), ground="viscous", interval=100 * snake.dt,
                                  count=2, max_dt=snake.dt)
    np.testing.assert_allclose(snake.data.qpos, traj.state[1, 1:1 + snake.model.nq],
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
@pytest.mark.parametrize("gait_deg,ground", [((30, 60, 2), "contact"), ((60, 30, 5), "viscous")])
def test_overlay_figures_equal_evaluate(gait_deg, ground, friction):
    """After a few cycles the numbers the overlay shows are evaluate()'s within 0.5 %
    (measured: 1e-5 or better)."""
    gait, robot = Gait.from_degrees(*gait_deg), Robot(friction=friction)
    snake = LiveSnake(gait, robot, ground=ground)
    snake.advance(3 * gait.period + 0.01)
    shown = overlay_text(readout(snake))
    ev = evaluate(gait, robot, ground=ground)
    power, speed = float(ev.power[0]), float(ev.speed[0])
    assert overlay_value(shown, "power") == pytest.approx(power, rel=5e-3)
    assert overlay_value(shown, "speed") == pytest.approx(speed, rel=5e-3)
    cot = power / (robot.total_mass * 9.81 * abs(speed))
    assert overlay_value(shown, "cost of transport") == pytest.approx(cot, rel=5e-3)
    assert snake.figures.power == pytest.approx(power, rel=1e-4)  # unrounded
    assert readout(snake).state == "steady" and "steady" in shown[1]


def test_overlay_figures_on_the_dry_ground():
    """On the coulomb ground the snake starts at rest on the floor, as evaluate() starts it,
    and settles within a few cycles (measured: 0.01 % after five)."""
    gait = Gait.from_degrees(30, 60, 2)
    snake = LiveSnake(gait, ground="coulomb")
    snake.advance(6 * gait.period + 0.01)
    shown = overlay_text(readout(snake))
    ev = evaluate(gait, Robot(), ground="coulomb")
    assert overlay_value(shown, "power") == pytest.approx(float(ev.power[0]), rel=5e-3)
    assert overlay_value(shown, "speed") == pytest.approx(float(ev.speed[0]), rel=5e-3)


def test_the_keys_line_names_the_steps():
    from snakemj.output.overlay import KEY_HELP

    assert "alpha +-3 deg" in KEY_HELP[0] and "beta +-6 deg" in KEY_HELP[0]
    assert "omega +-0.5 rad/s" in KEY_HELP[0]


def test_a_new_gait_is_reached_without_a_restart():
    """Keys move the reference to a new gait; time runs on, the overlay says handover, then
    steady, and the figures are then the new gait's."""
    snake = LiveSnake(Gait.from_degrees(30, 60, 2))
    snake.advance(1.0)
    controls = Controls(snake, FollowCamera(12.0))
    controls.press(KEY_UP)  # alpha + 3 deg
    controls.press(KEY_RIGHT)  # beta + 6 deg
    controls.press(KEY_PAGE_UP)  # omega + 0.5 rad/s
    new = OLD + GAIT_STEPS
    np.testing.assert_allclose(snake.target, new)
    assert readout(snake).state == "handover" and "target" in overlay_text(readout(snake))[0]
    snake.step()
    assert snake.handover.start == pytest.approx(1.0, abs=4e-3) and snake.in_handover
    steps = 0
    while readout(snake).state != "steady":
        snake.step()
        steps += 1
        assert snake.time < 20.0, "never steady"
    gait = Gait(*new)
    ev = evaluate(gait, Robot())
    shown = overlay_text(readout(snake))
    assert overlay_value(shown, "power") == pytest.approx(float(ev.power[0]), rel=5e-3)
    assert overlay_value(shown, "speed") == pytest.approx(float(ev.speed[0]), rel=5e-3)
    assert np.isfinite(snake.data.qpos).all()


def test_keys_stay_within_the_bounds():
    space = SearchSpace()
    snake = LiveSnake(Gait.from_degrees(6, 60, 2), ground="viscous")
    controls = Controls(snake, FollowCamera(12.0))
    for _ in range(3):
        controls.press(KEY_DOWN)
    assert snake.target[0] == pytest.approx(space.lower[0])
    controls.press(12345)  # any other key: nothing
    assert snake.target[0] == pytest.approx(space.lower[0])


def test_front_keys_step_through_the_file(tmp_path):
    path = tmp_path / "front.csv"
    path.write_text("alpha_deg,beta_deg,omega_rad_s,power_W,speed_m_s\n"
                    "30,60,2,18.3,2.78\n45,120,2.5,13.9,\n200,60,2,1,1\n")
    front = read_front(path)
    assert len(front) == 2 and front[0].power == 18.3 and math.isnan(front[1].speed)
    snake = LiveSnake(Gait.from_degrees(20, 60, 2), ground="viscous")
    controls = Controls(snake, FollowCamera(12.0), front)
    controls.press(KEY_F10)
    np.testing.assert_allclose(snake.target, OLD)
    labels, values = controls.text()
    assert "front gait 1/2" in labels and "(line 2)" in values
    assert "listed 18.3 W" in values and "listed 2.78 m/s" in values  # beside the live ones
    controls.press(KEY_F10)
    controls.press(KEY_F10)  # wraps around
    np.testing.assert_allclose(snake.target, OLD)
    controls.press(KEY_F9)
    np.testing.assert_allclose(snake.target, NEW)
    bad = tmp_path / "bad.csv"
    bad.write_text("alpha_deg,beta_deg,omega_rad_s\n200,60,2\n")
    with pytest.raises(ParameterError, match="no gait within the bounds"):
        read_front(bad)


def test_camera_follows_until_the_user_moves_it_and_home_gives_it_back():
    cam = mujoco.MjvCamera()
    follow = FollowCamera(12.0, heading=0.0)
    follow.update(cam, np.array([1.0, 2.0, 0.05]))
    assert cam.lookat[0] == pytest.approx(1.0) and cam.elevation == pytest.approx(-30.0)
    assert cam.distance == pytest.approx(0.95 * 12.0) and cam.azimuth == pytest.approx(90.0)
    follow.update(cam, np.array([3.0, 2.0, 0.05]))
    assert cam.lookat[0] == pytest.approx(3.0)  # follows
    cam.azimuth += 20.0  # the user drags the mouse
    follow.update(cam, np.array([5.0, 2.0, 0.05]))
    assert not follow.following and cam.lookat[0] == pytest.approx(3.0)
    controls = Controls(LiveSnake(Gait.from_degrees(30, 60, 2), ground="viscous"), follow)
    assert "free" in controls.text()[1]
    controls.press(KEY_HOME)
    follow.update(cam, np.array([5.0, 2.0, 0.05]))
    assert follow.following and cam.lookat[0] == pytest.approx(5.0)
    assert cam.azimuth == pytest.approx(90.0)


def test_key_codes_are_glfw_s():
    glfw = pytest.importorskip("glfw")
    assert (KEY_UP, KEY_DOWN, KEY_RIGHT, KEY_PAGE_UP, KEY_HOME, KEY_F9, KEY_F10) == (
        glfw.KEY_UP, glfw.KEY_DOWN, glfw.KEY_RIGHT, glfw.KEY_PAGE_UP, glfw.KEY_HOME,
        glfw.KEY_F9, glfw.KEY_F10)
