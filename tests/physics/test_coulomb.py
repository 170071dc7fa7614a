"""The Coulomb ground of the analytic model: the friction law and the motion it gives.

The simulations use small robots (n = 4), a coarse regularisation (v_reg = 1e-2 m/s
unless a test is about it) and short periods, so that the file runs in well under a
minute on one core; the default v_reg (1e-3 m/s) is exercised through evaluate().
"""

import dataclasses

import numpy as np
import pytest
from conftest import gait_array

from snakemj.engine import coulomb_backend, coulomb_orbit
from snakemj.engine.analytic_backend import step_plan
from snakemj.engine.evaluate import evaluate, timestep_for
from snakemj.engine.evaluation import FIELDS
from snakemj.engine.measure import MIRROR
from snakemj.params import Controller, Robot, Simulation
from snakemj.physics import coulomb
from snakemj.physics.analytic import chain_matrices, dynamics_terms

V = 1.0e-2  # m/s, the regularisation of the simulations below
SIM = Simulation(settle_time=0.0, min_cycles=0.5, max_cycles=3)


def coulomb_robot(**fields) -> Robot:
    """A four-link robot with the given Coulomb friction fields (mu_t, mu_n) and others."""
    return Robot(n_links=4, **fields)


def random_slips(k: int, count: int = 200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(count, k)) * rng.uniform(0.01, 3.0, size=(count, 1))


@pytest.mark.parametrize("mu", [(0.11, 0.20), (0.11, 0.20, 0.115), (0.5, 0.1, 0.03)])
def test_exact_law_opposes_slip_on_the_ellipse(mu):
    """Law C: -f . u > 0, sum (f_k / mu_k)^2 = N^2, |f| = N mu_eff, mu_n N for pure normal slip."""
    mu = np.array(mu)
    u = random_slips(len(mu))
    f = coulomb.elliptic_friction(u, mu, 9.81, 0.0)
    assert ((f * u).sum(axis=1) < 0).all()
    np.testing.assert_allclose(((f / mu) ** 2).sum(axis=1), 9.81**2, rtol=1e-12)
    mu_eff = np.sqrt((mu**4 * u**2).sum(1) / (mu**2 * u**2).sum(1))
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 9.81 * mu_eff, rtol=1e-12)
    normal_slip = np.zeros(len(mu))
    normal_slip[1] = -0.3
    np.testing.assert_allclose(coulomb.elliptic_friction(normal_slip, mu, 9.81, 0.0)[1],
                               9.81 * mu[1], rtol=1e-14)


def _ellipsoid_points(mu: np.ndarray, count: int, seed: int) -> np.ndarray:
    """Points of the boundary sum (f_k / mu_k)^2 = 1: unit directions scaled by mu."""
    if len(mu) == 2:
        a = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
        return np.stack([np.cos(a), np.sin(a)], axis=1) * mu
    d = np.random.default_rng(seed).normal(size=(count, len(mu)))
    return d / np.linalg.norm(d, axis=1, keepdims=True) * mu


@pytest.mark.parametrize("mu", [(0.11, 0.20), (0.1, 1.0), (0.11, 0.20, 0.115)])
def test_exact_law_is_the_maximum_dissipation_force(mu):
    """Brute force: no point of the ellipse dissipates more than law C, and the best is at it."""
    mu = np.array(mu)
    points = _ellipsoid_points(mu, 200_000 if len(mu) == 3 else 20_000, seed=3)
    for u in random_slips(len(mu), count=12, seed=4):
        f = coulomb.elliptic_friction(u, mu, 1.0, 0.0)
        dissipation = -(points @ u)
        best = points[np.argmax(dissipation)]
        assert dissipation.max() <= -(f @ u) * (1 + 1e-12)
        assert dissipation.max() >= -(f @ u) * (1 - 2e-4)
        assert np.abs(best - f).max() < 0.03 * mu.max()


def test_equal_coefficients_give_isotropic_coulomb_and_differ_from_the_decoupled_law():
    """mu_t = mu_n: f = -N mu u / |u|. Otherwise law C dissipates more than the decoupled law
    f = -N (mu_t v_t, mu_n v_n) / |v|, which lies on the same ellipse."""
    u = random_slips(2)
    f = coulomb.elliptic_friction(u, np.array([0.3, 0.3]), 2.0, 0.0)
    np.testing.assert_allclose(f, -0.6 * u / np.linalg.norm(u, axis=1, keepdims=True),
                               rtol=1e-13)
    mu = np.array([0.11, 0.20])
    elliptic = coulomb.elliptic_friction(u, mu, 1.0, 0.0)
    decoupled = -mu * u / np.linalg.norm(u, axis=1, keepdims=True)
    np.testing.assert_allclose(((decoupled / mu) ** 2).sum(1), 1.0, rtol=1e-12)
    oblique = np.abs(u).min(axis=1) > 0.1 * np.abs(u).max(axis=1)
    gain = (-(elliptic * u).sum(1)) / (-(decoupled * u).sum(1)) - 1
    assert (gain[oblique] > 1e-4).all() and (gain > -1e-12).all()


def test_regularised_law_is_smooth_and_converges_to_the_exact_one():
    """f_reg(0) = 0 with slope N mu_k^2 / (mu_max v_reg); the force falls short of law C by
    the factor s / sqrt(s^2 + (mu_max v_reg)^2), s^2 = sum mu_k^2 u_k^2: O(v_reg^2)."""
    mu = np.array([0.11, 0.20, 0.115])
    u = random_slips(3, count=50)
    exact = coulomb.elliptic_friction(u, mu, 1.0, 0.0)
    s2 = (mu**2 * u**2).sum(1)
    for v_reg in (1e-2, 1e-3, 1e-4):
        reg = coulomb.elliptic_friction(u, mu, 1.0, v_reg)
        deficit = 1 - np.linalg.norm(reg, axis=1) / np.linalg.norm(exact, axis=1)
        np.testing.assert_allclose(deficit, 1 - np.sqrt(s2 / (s2 + (0.2 * v_reg) ** 2)),
                                   rtol=1e-6, atol=1e-15)
        assert deficit.max() <= (0.2 * v_reg) ** 2 / (2 * s2.min())
        tiny = 1e-6 * v_reg * np.eye(3)
        slope = -coulomb.elliptic_friction(tiny, mu, 1.0, v_reg).diagonal() / (1e-6 * v_reg)
        np.testing.assert_allclose(slope, mu**2 / (0.2 * v_reg), rtol=1e-9)
    assert (coulomb.elliptic_friction(np.zeros((1, 3)), mu, 1.0, 1e-3) == 0).all()
    assert coulomb.max_step(coulomb_robot(), 1e-3) == pytest.approx(2e-3 / (9.81 * 0.2))
    assert coulomb.max_step(coulomb_robot(), 1e-3, closed_loop=True) == pytest.approx(1e-3 / 1.962)
    with pytest.raises(ValueError):
        coulomb.elliptic_friction(u, mu, 1.0, -1.0)


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_link_forces_are_the_law_and_do_the_work_that_is_dissipated(friction):
    """Per link, law C_reg with mu_r = mu_n l / sqrt(3) (sliding) or none; the generalised
    forces of eq. 10 deliver the power -sum (f . v + tau r) that coulomb_terms dissipates;
    its inertia and Coriolis terms are those of the viscous model's eq. 6-7."""
    robot = Robot(n_links=5, friction=friction, half_length=0.7, mass=1.3)
    rng = np.random.default_rng(2)
    theta, theta_dot, w_dot = rng.normal(size=(3, 5)), rng.normal(size=(3, 5)), rng.normal(size=(3, 2))
    ch = chain_matrices(robot)
    inertia, bias, com_acc, dissipated = coulomb.coulomb_terms(theta, theta_dot, w_dot, robot, 1e-3)
    no_friction = dataclasses.replace(robot, c_t=0.0, c_n=0.0, friction="rolling")
    inertia_0, coriolis, _, _ = dynamics_terms(theta, theta_dot, w_dot, no_friction)
    np.testing.assert_allclose(inertia, inertia_0, rtol=1e-13, atol=1e-13)
    x = rng.normal(size=(3, 5))
    np.testing.assert_allclose(coulomb.inertia_times(x, (np.sin(theta), np.cos(theta)), robot),
                               np.einsum("bij,bj->bi", inertia_0, x), rtol=1e-12, atol=1e-12)
    generalised = coriolis - bias
    power = (generalised * theta_dot).sum(1) + robot.total_mass * (com_acc * w_dot).sum(1)
    np.testing.assert_allclose(power, -dissipated, rtol=1e-12)
    assert (dissipated > 0).all()
    # One link by hand: slip in its frame, the law, back to the world frame.
    mu_t, mu_n, mu_r, normal = coulomb.friction_coefficients(robot)
    assert mu_r == (pytest.approx(mu_n * 0.7 / np.sqrt(3)) if friction == "sliding" else 0.0)
    s = np.linspace(-0.7, 0.7, 20001)  # mean square normal slip along the link: v_n^2 + l^2 r^2 / 3
    assert np.mean((0.4 + s * 1.5) ** 2) == pytest.approx(0.4**2 + 0.7**2 / 3 * 1.5**2, rel=1e-3)
    c, sn = np.cos(theta[0, 2]), np.sin(theta[0, 2])
    xd = w_dot[0, 0] + (ch.N @ (np.sin(theta[0]) * theta_dot[0]))[2]
    yd = w_dot[0, 1] - (ch.N @ (np.cos(theta[0]) * theta_dot[0]))[2]
    slip = np.array([c * xd + sn * yd, c * yd - sn * xd, theta_dot[0, 2]])
    f = coulomb.elliptic_friction(slip, np.array([mu_t, mu_n, mu_r]), normal, 1e-3)
    fx, fy, tau = coulomb.link_friction(theta, *_velocities(theta, theta_dot, w_dot, ch), theta_dot,
                                        robot, 1e-3)
    np.testing.assert_allclose([fx[0, 2], fy[0, 2], tau[0, 2]],
                               [c * f[0] - sn * f[1], sn * f[0] + c * f[1], f[2]], rtol=1e-12)


def _velocities(theta, theta_dot, w_dot, ch):
    x = w_dot[:, :1] + (np.sin(theta) * theta_dot) @ ch.N.T
    y = w_dot[:, 1:] - (np.cos(theta) * theta_dot) @ ch.N.T
    return x, y


def test_kinematic_torques_produce_the_prescribed_motion():
    """Feeding the perfect-tracking torques into eq. 4 with Coulomb friction gives phi'' = phi_r''."""
    robot = coulomb_robot(friction="rolling")
    G = gait_array((40, 70, 3.0))
    z = np.array([[0.3, 0.0, 0.0, 0.2, 0.5, -0.1]])
    t = 0.41
    z_dot, s = coulomb.kinematic_rhs(t, z, G, robot, 1e-3)
    ch = chain_matrices(robot)
    from snakemj.physics.analytic import full_state_from_kinematic
    from snakemj.physics.gait import joint_reference
    y = full_state_from_kinematic(t, z, G, robot)
    inertia, bias, com_acc, _ = coulomb.coulomb_terms(y[:, :4], y[:, 6:10], y[:, 10:12], robot, 1e-3)
    theta_ddot = np.linalg.solve(inertia, (-s["torque"] @ ch.D - bias)[..., None])[..., 0]
    _, _, phi_ddot = joint_reference(G, t, 4)
    np.testing.assert_allclose(-(theta_ddot @ ch.D.T), phi_ddot, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(theta_ddot[:, 0], z_dot[:, 3], rtol=1e-9)
    np.testing.assert_allclose(com_acc, z_dot[:, 4:6], rtol=1e-12)


COARSE = Simulation(max_timestep=1e-2, settle_time=0.0, min_cycles=0.5, max_cycles=3)
"""Perfect tracking needs no PD step bound: 10 ms (the friction's own bound at V is 10.2 ms)."""


def kinematic(G, robot, v_reg=V, sim=COARSE):
    return coulomb_backend.simulate_kinematic(G, robot, sim, v_reg)


def test_isotropic_friction_gives_hardly_any_propulsion():
    """mu_t = mu_n: the body barely moves (point contacts: rolling), while mu_n / mu_t = 10 glides.

    Measured here (n = 4, v_reg = 5e-2): 0.022 m/s against 2.44 m/s, 0.9 %.
    """
    G = gait_array((30, 60, 3.0))
    aniso = kinematic(G, coulomb_robot(friction="rolling", mu_t=0.1, mu_n=1.0), v_reg=5e-2)
    iso = kinematic(G, coulomb_robot(friction="rolling", mu_t=0.3, mu_n=0.3), v_reg=5e-2)
    assert aniso["steady"].all() and iso["steady"].all()
    assert aniso["speed"][0] > 1.0
    assert abs(iso["speed"][0]) < 0.02 * aniso["speed"][0]


@pytest.fixture(scope="module")
def fast_gaits():
    """Kinematic and PD runs of two quick gaits (omega = 5 rad/s), n = 4, sliding, V.

    The PD loop is stepped as evaluate() steps it (its power's error model sets the step),
    from the perfect-tracking orbit solved at the coarse step.
    """
    G = gait_array((30, 60, 5.0), (50, 100, 5.0))
    robot = coulomb_robot()
    kin = kinematic(G, robot)
    y0, ratio = coulomb_backend.warm_start(G, robot, COARSE, V)  # the orbit at 10 ms steps
    ana = coulomb_backend.simulate_closed_loop(
        G, y0, robot, controller=Controller(), sim=SIM, v_reg=V,
        max_dt=timestep_for(SIM, ratio, G[:, 2], robot.friction))
    return kin, ana, ratio


def test_input_power_equals_dissipation_at_steady_state(fast_gaits):
    kin, ana, ratio = fast_gaits
    assert kin["steady"].all() and ana["steady"].all()
    # Measured: 3e-6 (kinematic: the kinetic energy the measured half gains or loses, its
    # start on the orbit to 1e-5 of the speed) and 7e-5 (PD: the stiff loop's step error,
    # within the 5e-4 power_rtol its step is chosen for).
    np.testing.assert_allclose(kin["power"], kin["dissipated"], rtol=1e-5)
    np.testing.assert_allclose(ana["power"], ana["dissipated"], rtol=2e-4)
    assert (ratio >= 1).all()


def test_perfect_tracking_agrees_with_the_pd_loop(fast_gaits):
    """Measured: power within 5e-4, speed 3.4e-4 (the PD loop's lag, ~0.02 deg, at omega = 5)."""
    kin, ana, _ = fast_gaits
    np.testing.assert_allclose(ana["power"], kin["power"], rtol=1e-3)
    np.testing.assert_allclose(ana["speed"], kin["speed"], rtol=1e-3)
    assert ana["max_tracking_error"].max() < np.radians(0.05)


def test_at_low_frequency_speed_and_power_grow_as_omega():
    """Inertia negligible, the Coulomb law (homogeneous of degree 0 in the velocity) makes a fixed
    shape played twice as fast go twice as fast for twice the power. v_reg grows with omega
    here (0.1 omega, a fifth of the joint speed scale), so that the regularised law scales
    too and only inertia (m alpha omega^2 l against m g mu: 2 % and 7 %) breaks the scaling.
    Measured from omega = 0.25 to 0.5: speed / omega +0.02 %, power / omega +0.15 %,
    power / speed +0.13 %."""
    sim = dataclasses.replace(COARSE, max_timestep=2e-2)
    runs = [kinematic(gait_array((30, 60, w)), coulomb_robot(), v_reg=0.1 * w, sim=sim)
            for w in (0.25, 0.5)]
    assert all(r["steady"].all() for r in runs)
    speed, power = (np.array([r[key][0] for r in runs]) for key in ("speed", "power"))
    assert speed[1] / 0.5 == pytest.approx(speed[0] / 0.25, rel=5e-3)
    assert power[1] / 0.5 == pytest.approx(power[0] / 0.25, rel=5e-3)
    assert power[1] / speed[1] == pytest.approx(power[0] / speed[0], rel=5e-3)


def test_regularisation_converges():
    """Speed and power settle as v_reg shrinks (sliding: the change falls ~v_reg^2).

    Measured (4e-2, 2e-2, 1e-2 m/s): speed changes 5.0e-5 then 1.8e-5, power 4.5e-4 then
    1.1e-4, relative.
    """
    G = gait_array((30, 60, 4.0))
    runs = [kinematic(G, coulomb_robot(), v_reg=v) for v in (4e-2, 2e-2, 1e-2)]
    for key in ("speed", "power"):
        values = np.array([r[key][0] for r in runs])
        change = np.abs(np.diff(values))
        assert change[1] < 0.5 * change[0]
        assert change[1] < 1e-2 * abs(values[-1])


@pytest.mark.parametrize("backend", ["kinematic", "analytic"])
def test_a_cold_start_too_short_to_settle_is_flagged_not_steady(backend):
    """Through evaluate(): the coulomb ground's fields, label and the steady-state test."""
    cold = Simulation(warm_start=False, settle_time=0.0, min_cycles=0.5, max_cycles=0.5)
    G = gait_array((30, 60, 5.0))
    out = evaluate(G, coulomb_robot(), backend=backend, ground="coulomb", sim=cold, nthread=1)
    assert out.ground == "coulomb" and list(out.status) == ["not_steady"]
    assert out.mirror_error[0] > cold.steady_rtol
    record = out.record(0)
    assert all(name in record for name in FIELDS) and record["power"] > 0


def test_mirror_jacobian_predicts_the_map_s_change_in_a_new_direction():
    """The differenced Jacobian of the half-cycle mirror map, checked off its own columns.

    J is built from steps along the three axes; a small step along a diagonal direction
    must change the map by J d to first order (the remainder shrinks as |d|^2, so halving d
    must cut the relative error about in half), on the coarse law the MuJoCo search starts from.
    """
    robot = Robot()
    G = gait_array((30, 60, 2.0), (60, 30, 4.0), (15, 90, 1.0))
    scale = np.array([1.0, 1.0, robot.half_length])
    coarse = coulomb_orbit.GUESS_FACTOR * coulomb.V_REG
    dt = np.minimum(coulomb.max_step(robot, coarse), np.pi / G[:, 2] / coulomb_orbit.GUESS_STEPS)
    steps, half, _ = step_plan(G, Simulation(), dt)

    def F(x):
        end, _, _ = coulomb_orbit._half_map(G, robot, x / scale, steps, half, coarse)
        return MIRROR * end * scale - x

    x = coulomb_orbit.viscous_guess(G, robot) * scale
    J = coulomb_orbit.mirror_jacobian(G, robot, x, F(x), dt, coarse)
    assert np.isfinite(J).all()
    errors = []
    for size in (4e-3, 2e-3):
        d = size * np.abs(x).max(axis=1)[:, None] * np.array([0.6, -0.5, 0.62])
        change = F(x + d) - F(x)
        predicted = np.einsum("bij,bj->bi", J, d)
        errors.append(np.abs(predicted - change).max(axis=1) / np.abs(change).max(axis=1))
    assert (errors[0] < 0.05).all(), errors
    assert (errors[1] < 0.75 * errors[0] + 1e-6).all(), errors
