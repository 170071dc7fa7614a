"""The cycle meter and the steady-state test."""

import dataclasses

import numpy as np
import pytest

from conftest import gait_array
from snakemj.evaluate import evaluate
from snakemj.measure import CycleMeter
from snakemj.params import Robot, Simulation


def test_meter_averages_a_known_periodic_signal_exactly():
    """Rectangle rule on an exact period grid: the mean of 3 + sin^2 is 3.5 to rounding."""
    half, dt = np.array([50]), np.array([0.01])
    meter = CycleMeter(np.array([7]), half, dt, min_cycles=1, max_cycles=2, rtol=1e-9)
    k = np.arange(7 + 4 * 50 + 1)
    t = k * dt[0]
    omega = np.pi / (50 * dt[0])  # period = 2 half cycles
    power = 3 + np.sin(omega * t) ** 2
    com = np.stack([2.0 * t, 0.0 * t], axis=-1)  # 2 m/s along the heading 0
    meter.add(0, power[None], com[None], np.zeros((1, len(k))), np.zeros((1, len(k))))
    out = meter.results()
    assert out["power"][0] == pytest.approx(3.5, rel=1e-12)
    assert out["speed"][0] == pytest.approx(2.0, rel=1e-12)
    assert out["steady"][0] and out["lateral_speed"][0] == pytest.approx(0.0, abs=1e-12)


def test_meter_flags_a_drifting_signal_as_not_steady():
    half, dt = np.array([40]), np.array([0.01])
    meter = CycleMeter(np.array([0]), half, dt, min_cycles=1, max_cycles=2, rtol=1e-4)
    t = np.arange(4 * 40 + 1) * 0.01
    power = 1.0 + 0.1 * np.exp(-t)  # a transient still decaying
    meter.add(0, power[None], np.zeros((1, len(t), 2)), np.zeros((1, len(t))), np.zeros((1, len(t))))
    out = meter.results()
    assert not out["steady"][0] and np.isfinite(out["power"][0])


def test_slowly_converging_gait_is_reported_then_converges():
    """A cold start at small amplitude, rolling: the tangential mode relaxes over
    M / (n c_t) = 10 s, far longer than a cycle. Too few cycles is reported as
    not steady; given time it converges to the warm-started answer."""
    robot = Robot(friction="rolling")
    G = gait_array((6, 60, 5.0))
    cold = Simulation(warm_start=False, settle_time=0.0, max_cycles=2, steady_rtol=1e-4)
    short = evaluate(G, robot, ground="viscous", sim=cold)
    assert short.status[0] == "not_steady"
    long = evaluate(G, robot, ground="viscous",
                    sim=dataclasses.replace(cold, settle_time=60.0, max_cycles=6))
    warm = evaluate(G, robot, ground="viscous")
    assert long.status[0] == "ok" and warm.status[0] == "ok"
    assert long.speed[0] == pytest.approx(warm.speed[0], rel=2e-3)
    assert long.power[0] == pytest.approx(warm.power[0], rel=2e-3)
    assert abs(short.speed[0] / warm.speed[0] - 1) > 10 * abs(long.speed[0] / warm.speed[0] - 1)
