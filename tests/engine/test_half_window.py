"""The half-cycle window (mirror test) and the lag-corrected warm start it relies on."""

import dataclasses

import numpy as np
import pytest

from conftest import gait_array
from snakemj.engine import analytic_backend
from snakemj.physics import orbit
from snakemj.physics.analytic import closed_loop_rhs, rk4_step, split_state
from snakemj.engine.evaluate import evaluate
from snakemj.engine.measure import CycleMeter, measure_cycle
from snakemj.params import Controller, Robot, Simulation


def mirror_symmetric_samples(swing: float, drift: float = 0.0):
    """Samples of a mirror-symmetric orbit: travel at 2 m/s along a = 0.3 rad.

    The heading swings by ``swing`` about a, the CoM zigzags across it, and the
    body velocity satisfies xi(t + T/2) = (u_x, -u_y, -r)(t). ``drift`` adds a
    decaying transient to u_x, which breaks the mirror symmetry.
    """
    half, dt, settle = 50, 0.01, 7
    k = np.arange(settle + 4 * half + 1)
    t = k * dt
    omega = np.pi / (half * dt)
    ts = (k - settle) * dt  # the orbit's phase is zero at the first measured sample
    a, v = 0.3, 2.0
    along = v * t
    across = 0.4 * np.sin(omega * ts)
    com = np.stack([along * np.cos(a) - across * np.sin(a),
                    along * np.sin(a) + across * np.cos(a)], axis=-1)
    heading = a + swing * np.sin(omega * ts)
    power = 3 + np.sin(omega * ts) ** 2
    body = np.stack([1 + 0.1 * np.cos(2 * omega * ts) + drift * np.exp(-t),
                     0.2 * np.sin(omega * ts), 0.3 * np.cos(omega * ts)], axis=-1)
    return settle, half, dt, power, com, heading, body


def measure(window: str, samples, rtol: float = 1e-9, max_cycles: float = 2.0):
    """Feed the samples in chunks of 30 steps, as a backend does, until the meter is done."""
    settle, half, dt, power, com, heading, body = samples
    meter = CycleMeter(np.array([settle]), np.array([half]), np.array([dt]),
                       min_cycles=0.5 if window == "half" else 1, max_cycles=max_cycles,
                       rtol=rtol, window=window)
    for k0 in range(0, len(power), 30):
        if meter.done[0]:
            break
        sl = slice(k0, k0 + 30)
        meter.add(k0, power[None, sl], com[None, sl], heading[None, sl],
                  np.zeros((1, len(power[sl]))), body=body[None, sl])
    return meter.results()


@pytest.mark.parametrize("swing", [0.5, 2.5])
def test_half_window_gives_the_whole_cycle_values_on_a_mirror_symmetric_orbit(swing):
    """One half cycle carries the cycle's mean power and, along the mirror axis, its
    travel. A heading swing past 90 deg turns the circular mean heading round, and
    the sign of the speed with it, in both windows alike."""
    samples = mirror_symmetric_samples(swing)
    half, cycle = measure("half", samples), measure("cycle", samples)
    assert half["cycles"][0] == 0.5 and half["steady"][0]
    sign = 1.0 if swing < np.pi / 2 else -1.0
    assert half["power"][0] == pytest.approx(3.5, rel=1e-12)
    assert half["speed"][0] == pytest.approx(sign * 2.0, rel=1e-12)
    assert cycle["speed"][0] == pytest.approx(sign * 2.0, rel=1e-9)
    np.testing.assert_allclose([half["vx"][0], half["vy"][0]],
                               [2.0 * np.cos(0.3), 2.0 * np.sin(0.3)], rtol=1e-12)
    assert half["mirror_error"][0] < 1e-12
    # Not measured in a half window: NaN, not a made-up zero.
    assert np.isnan(half["lateral_speed"][0]) and np.isnan(half["heading_rate"][0])


def test_mirror_test_rejects_a_decaying_transient():
    """A transient in u_x of 1e-3 (relative to the 2 m/s speed) at the end of the
    settling fails the mirror test; the meter measures on until max_cycles."""
    samples = mirror_symmetric_samples(0.5, drift=1e-3 * np.exp(0.07))
    out = measure("half", samples, rtol=1e-5)
    assert not out["steady"][0] and out["cycles"][0] == 2.0
    assert out["mirror_error"][0] > 1e-5


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_lag_corrected_orbit_is_the_closed_loop_orbit(friction):
    """The PD loop started on the lag-corrected orbit (snakemj.physics.orbit) stays on it:
    integrated by RK4 on the full eq. 4 model under the PD law (an independent
    implementation), the body velocity returns after one cycle, and the cycle's
    power and speed are the orbit's. The perfect-tracking start is measurably off."""
    robot = Robot(friction=friction)
    controller = Controller()
    G = gait_array((60, 40, 3.0), (20, 120, 1.5), (80, 150, 4.0))
    n = robot.n_links
    period = 2 * np.pi / G[:, 2]
    steps = 4096  # 1 ms and below: the PD mode's RK4 error must not mask the gap
    dt = period / steps

    def closure(y0):
        y, t = y0.copy(), np.zeros(len(G))
        for _ in range(steps):
            y, _ = rk4_step(lambda tt, yy: closed_loop_rhs(tt, yy, G, robot, controller), t, y, dt)
            t = t + dt
        def xi(state):
            theta, _, theta_dot, w_dot = split_state(state, n)
            c, s = np.cos(theta[:, 0]), np.sin(theta[:, 0])
            return np.stack([c * w_dot[:, 0] + s * w_dot[:, 1], c * w_dot[:, 1] - s * w_dot[:, 0],
                             theta_dot[:, 0]], axis=1)
        return np.abs(xi(y) - xi(y0)).max(axis=1)

    lagged, _ = analytic_backend.warm_start(G, robot, controller)
    rigid, _ = analytic_backend.warm_start(G, robot)
    gap_lagged, gap_rigid = closure(lagged), closure(rigid)
    assert gap_lagged.max() < 1e-5
    assert (gap_rigid > 3 * gap_lagged).all() and gap_rigid.max() > 100 * gap_lagged.max()
    # The orbit's own prediction of power and speed against the closed loop run on it.
    predicted = orbit.periodic_orbit(G, robot, controller=controller, measure=measure_cycle)
    sim = Simulation(max_timestep=period.min() / steps, settle_time=0.0, min_cycles=1, max_cycles=1,
                     steady_rtol=1.0, power_rtol=0.0, window="cycle")
    run = analytic_backend.simulate_closed_loop(G, lagged, robot, controller=controller, sim=sim)
    np.testing.assert_allclose(predicted["power"], run["power"], rtol=3e-5)
    np.testing.assert_allclose(predicted["speed"], run["speed"], rtol=3e-5)
    rigid_orbit = orbit.periodic_orbit(G, robot, measure=measure_cycle)
    assert (np.abs(rigid_orbit["power"] / run["power"] - 1) > 1e-3).any()


def test_half_and_whole_cycle_windows_agree_in_mujoco():
    """The default half window against two whole cycles after a long settling
    (cycle window), viscous ground: the same numbers to ~1e-5."""
    G = gait_array((45, 60, 2.0), (15, 150, 4.5), (81, 6, 1.5))
    for friction in ("sliding", "rolling"):
        robot = Robot(friction=friction)
        half = evaluate(G, robot, ground="viscous")
        long = evaluate(G, robot, ground="viscous",
                        sim=dataclasses.replace(Simulation(), window="cycle", settle_time=6.0,
                                                min_cycles=2, steady_rtol=1e-7))
        assert (half.status == "ok").all() and (half.cycles == 0.5).all()
        np.testing.assert_allclose(half.power, long.power, rtol=3e-5)
        np.testing.assert_allclose(half.speed, long.speed, rtol=3e-5)
        np.testing.assert_allclose(np.hypot(half.vx, half.vy), np.hypot(long.vx, long.vy),
                                   rtol=3e-5)
