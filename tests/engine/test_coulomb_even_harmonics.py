"""Gaits with even harmonics on the ``coulomb`` ground: the orbit of the full-cycle map.

A gait with a 2nd harmonic has no mirror image half a cycle on, so its periodic orbit is
the fixed point of the map of a whole cycle, F(xi) = xi(T) - xi, and it is measured over
whole cycles (:func:`snakemj.engine.measure.measure_unit`). A 2nd harmonic of 1e-12 rad
moves the reference by 1e-12 rad, eight orders below any tolerance here, yet sends a
symmetric gait down that path: the two paths must then find one orbit.
"""

import numpy as np
import pytest

from snakemj.engine import coulomb_orbit
from snakemj.engine.evaluate import evaluate
from snakemj.engine.setup import Setup
from snakemj.params import Robot, Simulation
from snakemj.physics.families import fourier_row

N_LINKS = Robot().n_links
STEADY = Simulation().steady_rtol  # 1e-4, the steady test's tolerance
# MuJoCo against perfect tracking: the PD loop's lag moves power by up to 0.24 % over a
# Sobol sample of symmetric gaits, and speed by a median 0.05 % (docs/coulomb-friction.md).
TRACKING = 2.0e-3
# MuJoCo against the PD loop on the analytic law: 0.05 % in power and 0.13 % in speed
# (sliding) over that sample.
LOOP = 1.0e-3


def _even(*rows: tuple[float, float, float, float, float]) -> np.ndarray:
    """Waveforms (B, W) of (alpha deg, beta deg, omega rad/s, a2 rad, psi2 rad) rows.

    phi_j = alpha sin(omega t + j beta) + a2 sin(2 (omega t + j beta) + psi2): the
    serpenoid and a travelling 2nd harmonic, as Fourier coefficients (fourier_row).
    """
    rows = np.asarray(rows, dtype=float)
    one = np.radians(rows[:, 1:2]) * np.arange(N_LINKS - 1)
    two = 2.0 * one + rows[:, 4:5]
    alpha, a2 = np.radians(rows[:, 0:1]), rows[:, 3:4]
    s = np.stack([alpha * np.cos(one), a2 * np.cos(two)], axis=1)
    c = np.stack([alpha * np.sin(one), a2 * np.sin(two)], axis=1)
    return fourier_row(rows[:, 2], s, c)


def _run(W: np.ndarray, backend: str, robot: Robot = Robot(), **sim):
    return evaluate(W, setup=Setup(robot=robot, backend=backend, ground="coulomb",
                                   sim=Simulation(**sim)), nthread=1)


def test_the_full_cycle_map_s_fixed_point_is_the_symmetric_orbit():
    """On a serpenoid gait both maps solve to one body velocity at t = 0, within the
    solves' tolerance (ORBIT_TOL of the steady test's, relative to the speed)."""
    G, robot, sim = np.array([[np.radians(30), np.radians(60), 2.0]]), Robot(), Simulation()
    half, _, _ = coulomb_orbit.kinematic_orbit(G, robot, sim)
    whole, residual, _ = coulomb_orbit.kinematic_orbit(G, robot, sim, unit=1.0)
    tol = coulomb_orbit.ORBIT_TOL * sim.steady_rtol * np.hypot(*half[0, :2])
    assert residual[0] <= tol
    scale = np.array([1.0, 1.0, robot.half_length])
    assert np.abs((whole - half) * scale).max() <= 2.0 * tol


@pytest.mark.parametrize("backend, rtol", [
    ("kinematic", 2.0 * coulomb_orbit.ORBIT_TOL * STEADY),  # each orbit solved to 1e-5
    ("mujoco", 2.0 * STEADY),  # each search stops on a unit that passes the steady test
])
def test_a_symmetric_gait_measures_the_same_over_a_whole_cycle(backend, rtol):
    """The half-cycle path (a2 = 0) and the full-cycle path (a2 = 1e-12 rad) agree."""
    gaits = ((60, 40, 3.0), (70, 100, 5.0))
    half = _run(_even(*(g + (0.0, 0.0) for g in gaits)), backend)
    whole = _run(_even(*(g + (1e-12, 0.0) for g in gaits)), backend)
    assert list(half.status) == list(whole.status) == ["ok", "ok"]
    np.testing.assert_array_equal(half.cycles, 0.5)
    np.testing.assert_array_equal(whole.cycles, 1.0)
    np.testing.assert_allclose(whole.power, half.power, rtol=rtol)
    np.testing.assert_allclose(whole.speed, half.speed, rtol=rtol)


@pytest.mark.parametrize("friction, gait", [("sliding", (45, 90, 4.0, 0.2, 2.0)),
                                            ("rolling", (30, 90, 5.0, 0.3, 1.0))])
def test_mujoco_agrees_with_perfect_tracking_and_the_pd_loop(friction, gait):
    """Each model on its own full-cycle orbit, all three steady after one measured cycle."""
    W, robot = _even(gait), Robot(friction=friction)
    mj, kin, loop = (_run(W, b, robot) for b in ("mujoco", "kinematic", "analytic"))
    assert mj.status[0] == kin.status[0] == loop.status[0] == "ok"
    assert mj.cycles[0] == kin.cycles[0] == 1.0
    np.testing.assert_allclose(kin.dissipated, kin.power, rtol=1e-6)  # energy balance
    np.testing.assert_allclose(mj.power, kin.power, rtol=TRACKING)
    np.testing.assert_allclose(mj.speed, kin.speed, rtol=TRACKING)
    np.testing.assert_allclose(mj.heading_rate, kin.heading_rate, rtol=1e-2, atol=1e-5)
    np.testing.assert_allclose(mj.power, loop.power, rtol=LOOP)
    np.testing.assert_allclose(mj.speed, loop.speed, rtol=LOOP)


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_a_longer_measurement_gives_the_same_numbers(backend):
    """Two measured cycles after the orbit search (min_cycles 2) against the search's one."""
    W = _even((45, 90, 4.0, 0.2, 2.0))
    own, longer = _run(W, backend), _run(W, backend, min_cycles=2.0)
    assert own.status[0] == longer.status[0] == "ok"
    assert own.cycles[0] == 1.0 and longer.cycles[0] >= 2.0
    np.testing.assert_allclose(longer.power, own.power, rtol=STEADY)
    np.testing.assert_allclose(longer.speed, own.speed, rtol=STEADY)


def test_the_second_harmonic_changes_the_gait():
    """a2 = 0.2 rad against none: 1.9 % more power and 7.6 % less speed, far outside the
    tolerances above."""
    out = _run(_even((45, 90, 4.0, 0.0, 2.0), (45, 90, 4.0, 0.2, 2.0)), "kinematic")
    assert list(out.status) == ["ok", "ok"]
    assert out.power[1] / out.power[0] - 1.0 > 0.01
    assert 1.0 - out.speed[1] / out.speed[0] > 0.05


@pytest.mark.parametrize("backend", ["kinematic", "analytic", "mujoco"])
def test_an_even_harmonic_gait_settles_from_rest(backend):
    """Without the warm start a small, slipping gait settles within six cycles onto the
    orbit MuJoCo's search finds."""
    W = _even((10, 90, 3.0, 0.1, 0.5))
    cold = _run(W, backend, warm_start=False)
    found = _run(W, "mujoco")
    assert cold.status[0] == found.status[0] == "ok"
    assert cold.cycles[0] > 1.0  # not steady on its first cycle: it did start at rest
    np.testing.assert_allclose(cold.power, found.power, rtol=TRACKING)
    np.testing.assert_allclose(cold.speed, found.speed, rtol=TRACKING)
