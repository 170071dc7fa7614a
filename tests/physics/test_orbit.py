"""The reduced 3-state periodic orbit (snakemj.physics.orbit) against the full eq. 4 perfect-tracking model."""

import numpy as np
import pytest

from snakemj.engine import analytic_backend
from snakemj.engine.measure import CycleMeter, measure_cycle
from snakemj.params import Robot
from snakemj.physics import orbit
from snakemj.physics.analytic import kinematic_rhs
from snakemj.physics.gait import joint_reference


def gaits(*rows):
    return np.array([(np.radians(a), np.radians(b), w) for a, b, w in rows])


# Extremes of the report's bounds: a curled, strongly turning body (beta 6 deg), large
# amplitude at high frequency, and the slowest frequency, where the friction rate sets the step.
HARD = gaits((90, 6, 0.5), (87, 24, 4.5), (42, 6, 4.5), (30, 60, 2.0), (3, 180, 5.0), (60, 120, 1.0))


def body_velocity(z):
    c, s = np.cos(z[:, 0]), np.sin(z[:, 0])
    return np.column_stack([c * z[:, 4] + s * z[:, 5], -s * z[:, 4] + c * z[:, 5], z[:, 3]])


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_reduced_field_equals_the_full_model(friction):
    # u' = R(-theta_0) w'' + theta_0' (u_y, -u_x) must equal A xi + b + q(xi) at any
    # orientation: the reduction rests on affinity in xi and invariance under rotation.
    robot = Robot(friction=friction)
    rng = np.random.default_rng(0)
    G = HARD
    t = rng.uniform(0, 10, (len(G), 1))
    A, b = orbit.coefficients(G, robot, t)
    xi = rng.normal(size=(len(G), 3))
    theta0 = rng.uniform(-np.pi, np.pi, len(G))
    z = orbit._reduced_state(theta0, rng.normal(size=(len(G), 2)), xi)
    z_dot, _ = kinematic_rhs(t[:, 0], z, G, robot)
    c, s = np.cos(theta0), np.sin(theta0)
    u_dot = np.column_stack([c * z_dot[:, 4] + s * z_dot[:, 5] + xi[:, 2] * xi[:, 1],
                             -s * z_dot[:, 4] + c * z_dot[:, 5] - xi[:, 2] * xi[:, 0]])
    expected = np.einsum("bij,bj->bi", A[:, 0], xi) + b[:, 0]
    expected[:, :2] += np.column_stack([xi[:, 2] * xi[:, 1], -xi[:, 2] * xi[:, 0]])
    got = np.column_stack([u_dot, z_dot[:, 3]])
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


def test_trigonometric_interpolation_is_exact_below_nyquist():
    M, N = 16, 96
    t = np.arange(M) / M
    tf = np.arange(N) / N
    f = lambda x: 1.0 + np.sin(2 * np.pi * 3 * x) - 0.5 * np.cos(2 * np.pi * 7 * x)
    got = orbit._upsample(f(t)[None, :], N)[0]
    np.testing.assert_allclose(got, f(tf), atol=1e-12)


@pytest.mark.parametrize("friction,n", [("sliding", 6), ("rolling", 6), ("sliding", 3), ("rolling", 10)])
def test_orbit_closes_under_direct_integration_and_measures_the_same(friction, n):
    robot = Robot(friction=friction, n_links=n)
    out = orbit.periodic_orbit(HARD, robot, measure=measure_cycle)
    assert (out["residual"] < 1e-9).all()
    # The full 3-DOF eq. 4 model, stepped directly (RK4, 1536 steps per cycle) from the
    # orbit's start, comes back to it and measures the same power and motion.
    period = 2 * np.pi / HARD[:, 2]
    steps = np.full(len(HARD), 1536)
    meter = CycleMeter(np.zeros(len(HARD), int), steps // 2, period / steps, min_cycles=1,
                       max_cycles=1, rtol=1.0)
    zT = analytic_backend.integrate_kinematic(HARD, out["z0"], robot, period / steps, steps + 1, meter)
    direct = meter.results()
    # integrate_kinematic ran one step past T for the meter's end boundary: compare at T.
    z_cycle = analytic_backend.integrate_kinematic(HARD, out["z0"], robot, period / steps, steps)
    closure = np.abs(body_velocity(z_cycle) - body_velocity(out["z0"])).max(axis=1)
    assert closure.max() < 1e-5, closure
    assert np.isfinite(zT).all()
    for key in ("power", "dissipated"):
        np.testing.assert_allclose(out[key], direct[key], rtol=1e-5)
    moving = np.abs(direct["speed"]) > 0.1
    np.testing.assert_allclose(out["speed"][moving], direct["speed"][moving], rtol=1e-4)
    np.testing.assert_allclose(out["heading_rate"], direct["heading_rate"], atol=1e-6)
    np.testing.assert_allclose(out["lateral_speed"], direct["lateral_speed"], atol=1e-5)
    # And the input power equals the power dissipated by friction on the orbit.
    np.testing.assert_allclose(out["power"], out["dissipated"], rtol=1e-5)


def test_orbit_does_not_depend_on_its_batch():
    robot = Robot()
    together = orbit.periodic_orbit(HARD, robot, measure=measure_cycle)
    for i in range(len(HARD)):
        alone = orbit.periodic_orbit(HARD[i:i + 1], robot, measure=measure_cycle)
        for key in ("power", "speed", "dissipated", "heading_rate"):
            assert alone[key][0] == together[key][i], (key, i)



def test_orbit_is_the_same_with_or_without_a_measurement():
    """``measure`` reads the orbit and changes nothing of it; without one nothing is measured."""
    robot = Robot(friction="rolling")
    measured = orbit.periodic_orbit(HARD, robot, measure=measure_cycle)
    plain = orbit.periodic_orbit(HARD, robot)
    assert set(plain) == {"z0", "lag", "lag_rate", "residual", "samples"}
    for key, value in plain.items():
        np.testing.assert_array_equal(value, measured[key])

def test_samples_must_be_a_multiple_of_four():
    with pytest.raises(ValueError, match="multiple of 4"):
        orbit.periodic_orbit(HARD, Robot(), samples=18)


def test_reference_phase_of_the_orbit_start():
    # z0 starts with zero mean link angle, as the closed-loop backends expect.
    robot = Robot()
    z0 = orbit.periodic_orbit(HARD, robot)["z0"]
    phi, _, _ = joint_reference(HARD, 0.0, robot.n_links)
    theta = z0[:, :1] + phi @ np.tril(np.ones((robot.n_links, robot.n_links - 1)), k=-1).T
    np.testing.assert_allclose(theta.mean(axis=1), 0.0, atol=1e-12)
    np.testing.assert_array_equal(z0[:, 1:3], 0.0)
