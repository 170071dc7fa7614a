"""The perfect-tracking model's periodic orbit on the Coulomb (``coulomb``) ground.

Fast, wide gaits settle slowly on Coulomb friction: a disturbance of their orbit shrinks
only by a few per cent each half cycle, so the measurement cannot settle from a poor
start and the orbit search (:func:`snakemj.engine.coulomb_orbit.kinematic_orbit`)
must converge by itself. The gaits below are such gaits, on the default six-link robot
and its default regularisation, as ``evaluate`` runs them.
"""

import numpy as np
import pytest
from conftest import gait_array

from snakemj.engine import coulomb_backend, coulomb_orbit
from snakemj.engine.analytic_backend import step_plan
from snakemj.engine.evaluate import evaluate
from snakemj.engine.measure import MIRROR
from snakemj.params import Robot, Simulation
from snakemj.physics import coulomb

SLOW_GAITS = ((60.0, 30.0, 5.0), (80.0, 40.0, 5.0), (90.0, 50.0, 5.0))  # deg, deg, rad/s
# Speed (m/s) and mean input power (W) of the periodic orbit, the default Robot of each
# friction case (mu_t 0.11, mu_n 0.20), v_reg = coulomb.V_REG at the backend's own RK4
# step. Derived by a plain run, with no orbit search: 300 half cycles from the viscous
# guess (the last one moved xi by less than 3e-11 m/s), then one measured half cycle
# (mirror mismatch below 1e-11 of the speed; its dissipation equal to its power to 1e-10).
# An independent shooting solve on the full cycle (DOP853, rtol 1e-10) gave the same
# sliding speeds to the 4 digits it was quoted to (2.3096, 2.1268, 1.8620).
REFERENCE = {
    "sliding": {"speed": (2.30962731, 2.12676520, 1.86200816),
                "power": (80.34022376, 83.61656607, 73.66716688)},
    "rolling": {"speed": (2.08268446, 1.94470807, 1.59351087),
                "power": (71.51120368, 71.01481939, 58.85250063)},
}
RTOL = 1.0e-4  # against the reference: the measurement's own steady test is 1e-4


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_slowly_settling_gaits_reach_the_converged_orbit(friction):
    """Every gait steady after its first measured half cycle, at the plain run's values."""
    ev = evaluate(gait_array(*SLOW_GAITS), Robot(friction=friction), backend="kinematic",
                  ground="coulomb")
    assert list(ev.status) == ["ok"] * 3
    np.testing.assert_array_equal(ev.cycles, 0.5)
    np.testing.assert_allclose(ev.speed, REFERENCE[friction]["speed"], rtol=RTOL)
    np.testing.assert_allclose(ev.power, REFERENCE[friction]["power"], rtol=RTOL)
    np.testing.assert_allclose(ev.dissipated, ev.power, rtol=1e-6)  # energy balance


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_the_symmetric_orbit_is_slow_yet_stable(friction):
    """The mirror map's Jacobian at the orbit: spectral radius below 1, but above 0.85.

    Below 1, a plain run settles onto the mirror-symmetric orbit the search solves for;
    close to 1, it settles too slowly for six measured cycles to find it.
    """
    G, robot, sim = gait_array(*SLOW_GAITS), Robot(friction=friction), Simulation()
    xi, residual, _ = coulomb_orbit.kinematic_orbit(G, robot, sim)
    x = xi * np.array([1.0, 1.0, robot.half_length])
    speed = np.hypot(xi[:, 0], xi[:, 1])
    assert (residual <= 0.1 * sim.steady_rtol * speed + 1e-10).all()
    max_dt = coulomb_orbit.max_steps(G, robot, sim)
    dt, half, _ = step_plan(G, sim, max_dt)
    end, _, _ = coulomb_orbit._half_map(G, robot, xi, dt, half, coulomb.V_REG)
    F = MIRROR * end * np.array([1.0, 1.0, robot.half_length]) - x
    J = coulomb_orbit.mirror_jacobian(G, robot, x, F, max_dt, coulomb.V_REG)
    radius = np.abs(np.linalg.eigvals(J + np.eye(3))).max(axis=1)
    assert ((radius > 0.85) & (radius < 1.0)).all(), radius


def test_a_gait_left_unsettled_is_retried_before_it_is_flagged(monkeypatch):
    """A start 2 % off the orbit of 60/30/5 is not steady within a cycle; the retry refines
    the orbit and measures it steady."""
    G, robot, sim = gait_array(SLOW_GAITS[0]), Robot(friction="sliding"), Simulation(max_cycles=1)
    xi, _, _ = coulomb_backend.kinematic_orbit(G, robot, sim)
    off = xi + np.array([0.0, 0.02, 0.0]) * np.hypot(xi[:, 0], xi[:, 1])[:, None]
    retried = []

    def refine(gaits, robot, sim, xi, v_reg=coulomb.V_REG, **options):
        retried.append(np.abs(xi - off).max())
        return real_refine(gaits, robot, sim, xi, v_reg, **options)

    real_refine = coulomb_backend.refine_orbit
    monkeypatch.setattr(coulomb_backend, "kinematic_orbit",
                        lambda gaits, *args, **options: (off, np.full(len(gaits), np.inf), None))
    monkeypatch.setattr(coulomb_backend, "refine_orbit", refine)
    out = coulomb_backend.simulate_kinematic(G, robot, sim)
    assert retried == [0.0]  # once, from where the first solve left it
    assert out["steady"].all()
    assert out["orbit_residual"][0] <= 1e-5 * out["speed"][0]
    np.testing.assert_allclose(out["speed"], REFERENCE["sliding"]["speed"][0], rtol=RTOL)
    np.testing.assert_allclose(out["power"], REFERENCE["sliding"]["power"][0], rtol=RTOL)


def test_damped_newton_recovers_from_a_wrong_jacobian():
    """With +I for the inverse Jacobian (the first steps uphill) the search still converges:
    backtracking, Broyden's updates and plain half cycles take over."""
    G, robot = gait_array((30.0, 60.0, 2.0)), Robot(n_links=4)
    v_reg = 10.0 * coulomb.V_REG
    max_dt = np.minimum(coulomb.max_step(robot, v_reg), np.pi / G[:, 2] / 32)
    scale = np.array([1.0, 1.0, robot.half_length])
    x0 = coulomb_orbit.viscous_guess(G, robot) * scale
    _, start, _, _ = coulomb_orbit.damped_newton(G, robot, x0, -np.eye(3)[None], max_dt,
                                                 v_reg, 1e-6, 0)
    x, end, _, _ = coulomb_orbit.damped_newton(G, robot, x0, np.eye(3)[None], max_dt,
                                               v_reg, 1e-6, 16)
    assert start[0] > 0.05  # the viscous guess is far off
    assert end[0] <= 1e-6 * np.hypot(x[0, 0], x[0, 1]) + 1e-10
