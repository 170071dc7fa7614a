"""The per-gait time step: the error model's shape, and the accuracy it buys against fine steps."""

import dataclasses

import numpy as np
import pytest

from snakemj.engine.evaluate import evaluate, power_error_coeff, timestep_for
from snakemj.params import Robot, Simulation


def test_step_shrinks_with_reactive_power_and_frequency_and_stays_in_bounds():
    sim = Simulation()
    ratio = np.array([1.0, 3.0, 30.0, 1e6, np.nan])
    dt = timestep_for(sim, ratio, np.full(5, 3.0), "rolling")
    assert (np.diff(dt[:4]) <= 0).all()
    assert dt[3] == sim.min_timestep and dt[4] == sim.min_timestep  # unknown ratio: the floor
    assert dt.max() <= sim.max_timestep
    omega = np.array([0.5, 1.0, 2.0, 5.0])
    assert (np.diff(timestep_for(sim, np.full(4, 2.0), omega, "sliding")) <= 0).all()
    off = dataclasses.replace(sim, power_rtol=0.0)
    np.testing.assert_array_equal(timestep_for(off, ratio, np.full(5, 3.0), "rolling"),
                                  sim.max_timestep)
    # The coefficient saturates above omega_c and falls as omega^2 below it.
    c = power_error_coeff(np.array([0.5, 1.0, 5.0, 10.0]), "sliding")
    assert c[2] == c[3] and c[1] == pytest.approx(4 * c[0])


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_default_steps_meet_the_accuracy_target_against_fine_steps(friction):
    # Gaits spread over the bounds, among them low-power reactive ones (small alpha, beta
    # near 180 deg), where the error model is tightest. Fine reference: 0.25 ms everywhere.
    # Measured: the default per-gait steps are within 3.8e-4; a fixed 1.75 ms step (the
    # largest) is off by 1.3e-3 (sliding) and 6 % (rolling, the 9 deg / 174 deg gait).
    G = np.array([(np.radians(a), np.radians(b), w) for a, b, w in
                  [(9, 174, 5.0), (30, 60, 5.0), (60, 30, 3.5), (15, 150, 2.5), (25, 70, 2.0),
                   (6, 162, 4.0)]])
    robot = Robot(friction=friction)
    fine = Simulation(max_timestep=2.5e-4, power_rtol=0.0)
    ref = evaluate(G, robot, ground="viscous", sim=fine)
    out = evaluate(G, robot, ground="viscous")
    np.testing.assert_allclose(out.power, ref.power, rtol=1e-3)
    moving = np.abs(ref.speed) > 0.1
    np.testing.assert_allclose(out.speed[moving], ref.speed[moving], rtol=1e-3)
