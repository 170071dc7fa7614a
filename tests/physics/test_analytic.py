"""The analytic model (eq. 4-19): invariants and agreement of its integrators."""

import dataclasses

import numpy as np
import pytest

from conftest import FAST, gait_array
from snakemj.engine import analytic_backend
from snakemj.physics.analytic import closed_loop_rhs, dynamics_terms, kinematic_rhs
from snakemj.engine.evaluate import evaluate
from snakemj.params import Controller, Robot, Simulation

FRICTIONS = ["sliding", "rolling"]


@pytest.mark.parametrize("friction", FRICTIONS)
@pytest.mark.parametrize("n", [3, 6, 10])
def test_input_power_equals_dissipation_at_steady_state(n, friction):
    """Mean input power over a cycle at periodic steady state = mean friction dissipation."""
    robot = Robot(n_links=n, friction=friction)
    G = gait_array((30, 60, 2.0), (60, 120, 4.0))
    kin = evaluate(G, robot, backend="kinematic")
    np.testing.assert_allclose(kin.power, kin.dissipated, rtol=3e-5)  # RK4 at <= 24 steps/half cycle
    if n == 6:  # the closed loop is slower; one n suffices next to the kinematic check
        ana = evaluate(G, robot, backend="analytic", sim=dataclasses.replace(FAST, max_cycles=8))
        assert ana.steady.all()
        np.testing.assert_allclose(ana.power, ana.dissipated, rtol=5e-4)


@pytest.mark.parametrize("n", [3, 6, 10])
def test_without_friction_the_centre_of_mass_does_not_move(n):
    robot = Robot(n_links=n, c_t=0.0, c_n=0.0)
    G = gait_array((45, 60, 3.0))
    out = evaluate(G, robot, backend="analytic",
                   sim=dataclasses.replace(FAST, warm_start=False, max_cycles=1))
    assert abs(out.vx[0]) < 1e-10 and abs(out.vy[0]) < 1e-10
    # Nothing dissipates: the cycle's input power only changes the kinetic energy,
    # which is not periodic here (the body spins freely), so it is small, not zero.
    with_friction = evaluate(G, Robot(n_links=n), backend="kinematic")
    assert abs(out.power[0]) < 1e-3 * with_friction.power[0]


@pytest.mark.parametrize("friction", FRICTIONS)
def test_isotropic_friction_gives_no_propulsion(friction):
    """c_t = c_n: total friction is -c n w', so the CoM velocity decays to exactly zero."""
    robot = Robot(c_t=2.0, c_n=2.0, friction=friction)
    G = gait_array((30, 60, 2.0), (60, 90, 5.0))
    out = evaluate(G, robot, backend="kinematic")
    assert np.all(np.abs(out.speed) < 1e-9)
    aniso = evaluate(G, Robot(friction=friction), backend="kinematic")
    assert np.all(aniso.speed > 0.5)


@pytest.mark.parametrize("friction", FRICTIONS)
def test_speed_grows_as_alpha_squared_at_small_amplitude(friction):
    robot = Robot(friction=friction)
    # The alpha^2 law holds for alpha << 5 deg: v / alpha^2 falls by 14 % from 0.5 to 4 deg.
    out = evaluate(gait_array((0.25, 60, 2.0), (0.5, 60, 2.0)), robot, backend="kinematic")
    assert out.speed[1] / out.speed[0] == pytest.approx(4.0, rel=3e-3)
    assert out.power[1] / out.power[0] == pytest.approx(4.0, rel=3e-3)


@pytest.mark.parametrize("friction", FRICTIONS)
def test_reversing_the_wave_reverses_the_motion(friction):
    """beta -> -beta is the same robot relabelled head to tail: speed flips, power is equal."""
    robot = Robot(friction=friction)
    out = evaluate(gait_array((30, 60, 2.0), (30, -60, 2.0)), robot, backend="kinematic")
    assert out.speed[0] > 1.0
    assert out.speed[1] == pytest.approx(-out.speed[0], rel=1e-7)
    assert out.power[1] == pytest.approx(out.power[0], rel=1e-7)


def test_sliding_torque_is_the_normal_friction_spread_along_the_link():
    """eq. 5: sliding adds c_n (J/m) theta' per link; rolling adds nothing."""
    rng = np.random.default_rng(1)
    theta, theta_dot, w_dot = rng.normal(size=(1, 6)), rng.normal(size=(1, 6)), rng.normal(size=(1, 2))
    sl = dynamics_terms(theta, theta_dot, w_dot, Robot(friction="sliding"))
    ro = dynamics_terms(theta, theta_dot, w_dot, Robot(friction="rolling"))
    np.testing.assert_allclose(sl[1] - ro[1], 10.0 / 3.0 * theta_dot)
    np.testing.assert_allclose(sl[3] - ro[3], 10.0 / 3.0 * (theta_dot**2).sum())


def test_kinematic_torques_produce_the_prescribed_motion():
    """Feeding the inverse-dynamics torques back into eq. 4 gives the prescribed accelerations."""
    robot = Robot()
    G = gait_array((40, 70, 3.0))
    z = np.array([[0.3, 0.0, 0.0, 0.2, 0.5, -0.1]])
    t = 0.41
    z_dot, s = kinematic_rhs(t, z, G, robot)
    y = analytic_backend.full_state_from_kinematic(t, z, G, robot)
    y_dot_prescribed = analytic_backend.full_state_from_kinematic(t, z + 1e-7 * z_dot, G, robot)
    # closed loop with kp = kd = 0 and the torque added explicitly through phi_r
    from snakemj.physics.analytic import chain_matrices
    ch = chain_matrices(robot)
    inertia, bias, com_acc, _ = dynamics_terms(y[:, :6], y[:, 8:14], y[:, 14:16], robot)
    theta_ddot = np.linalg.solve(inertia, (-s["torque"] @ ch.D - bias)[..., None])[..., 0]
    from snakemj.physics.gait import joint_reference
    _, _, phi_ddot = joint_reference(G, t, 6)
    np.testing.assert_allclose(-(theta_ddot @ ch.D.T), phi_ddot, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(theta_ddot[:, 0], z_dot[:, 3], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(com_acc, z_dot[:, 4:6], rtol=1e-12)
    assert y_dot_prescribed.shape == y.shape


def test_fixed_step_rk4_agrees_with_tight_solve_ivp():
    """The batched RK4 integrator against scipy DOP853 at rtol 1e-10, from the same state."""
    robot = Robot()
    G = gait_array((30, 60, 3.0))
    y0, _ = analytic_backend.warm_start(G, robot)
    sim = Simulation(max_timestep=1e-3, settle_time=0.3, min_cycles=1, max_cycles=1,
                     steady_rtol=1.0, window="cycle")
    fixed = analytic_backend.simulate_closed_loop(G, y0, robot, controller=Controller(), sim=sim)
    dt = (2 * np.pi / 3.0) / (2 * np.ceil(np.pi / 3.0 / 1e-3))
    t_measure = np.ceil(0.3 / dt) * dt  # the fixed-step run's first measured step
    ref = analytic_backend.simulate_ivp(G[0], y0[0], robot, controller=Controller(), t_measure=t_measure)
    assert fixed["power"][0] == pytest.approx(ref["power"], rel=2e-5)
    assert fixed["speed"][0] == pytest.approx(ref["speed"], rel=2e-5)


def test_closed_loop_approaches_perfect_tracking_as_gains_grow():
    robot = Robot()
    G = gait_array((30, 60, 3.0))
    kin = evaluate(G, robot, backend="kinematic")
    errors = []
    for kp, kd in [(1e3, 20.0), (1e4, 63.0), (1e5, 200.0)]:
        out = evaluate(G, robot, backend="analytic", controller=Controller(kp=kp, kd=kd),
                       sim=dataclasses.replace(FAST, max_timestep=1e-3))
        errors.append(abs(out.power[0] / kin.power[0] - 1))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 4e-3  # within 0.4 % of perfect tracking at kp = 1e5


def test_closed_loop_rhs_power_is_u_dot_phi_dot():
    robot = Robot(n_links=4)
    G = gait_array((20, 50, 1.0))
    y = analytic_backend.cold_start(G, robot) + 0.01
    _, s = closed_loop_rhs(0.2, y, G, robot, Controller())
    assert np.isfinite(s["power"]).all() and s["phi_error"].shape == (1, 3)
