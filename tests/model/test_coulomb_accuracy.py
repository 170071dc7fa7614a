"""MuJoCo's ``coulomb`` ground against the analytic Coulomb model across the search space.

The ground's friction acts on the slip biased by J' q' / b (the links' centripetal
acceleration over the friction damping, :mod:`snakemj.model.coulomb`); these tests bound what is
left of it: MuJoCo's speed and power against the perfect-tracking model on a few fast gaits,
and on a seeded Sobol sample of the search space (slow) against the perfect-tracking model
and the PD loop, both friction cases. They also check the settings that make a large
friction damping possible: the regularisers on the compiled model and the stuck contacts'
relaxation rate against RK4's stability limit.
"""

import math

import mujoco
import numpy as np
import pytest
from scipy.stats import qmc

from conftest import gait_array
from snakemj.engine import backends, mujoco_backend
from snakemj.engine.setup import Setup
from snakemj.engine.evaluate import evaluate
from snakemj.model import coulomb
from snakemj.params import FRICTION_CASES, Controller, Robot, SearchSpace, Simulation

MIN_SPEED = 0.01  # m/s, a gait that moves (as the validation's Coulomb block)
TARGET = 0.02  # relative, speed and power
RK4_LIMIT = 2.785  # |lambda dt| of classical RK4 on a real decay


def _gaps(a, b) -> tuple[np.ndarray, np.ndarray]:
    return np.abs(a.speed / b.speed - 1.0), np.abs(a.power / b.power - 1.0)


@pytest.mark.parametrize("friction", FRICTION_CASES)
def test_fast_gaits_are_within_two_percent_of_perfect_tracking(friction):
    """70/100/5 was 2.5 % (sliding) and 3.4 % (rolling) slow with b = 1400 /s."""
    robot = Robot(friction=friction)
    G = gait_array((70, 100, 5.0), (60, 120, 4.0), (45, 120, 2.5))
    mj = evaluate(G, robot, ground="coulomb", nthread=1)
    kin = evaluate(G, robot, backend="kinematic", ground="coulomb")
    assert (mj.status == "ok").all() and (kin.status == "ok").all()
    dv, dp = _gaps(mj, kin)
    assert dv.max() < TARGET and dp.max() < TARGET, (dv, dp)


@pytest.mark.parametrize("friction", FRICTION_CASES)
def test_regularise_raises_the_normal_rows_and_keeps_the_friction_rows(friction):
    robot = Robot(friction=friction)
    settings = coulomb.CoulombContact()
    model = mujoco_backend.compiled_model(robot, "coulomb", Controller(), "RK4")
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint("root_z").id]] = coulomb.rest_height(model)
    mujoco.mj_forward(model, data)
    mu = np.array(coulomb.pair_friction(robot)[:3])
    R_f = coulomb.friction_regulariser(robot, settings)
    for c in data.contact[:data.ncon]:
        R = data.efc_R[c.efc_address:c.efc_address + c.dim]
        assert R[0] == pytest.approx(coulomb.normal_regulariser(robot, settings), rel=1e-9)
        np.testing.assert_allclose(R[1:], R_f * mu[0] ** 2 / mu[:c.dim - 1] ** 2, rtol=1e-9)
    # The spring-damper is unchanged: at rest every link still carries m g.
    loads = [data.efc_force[c.efc_address] for c in data.contact[:data.ncon]]
    np.testing.assert_allclose(loads, robot.mass * 9.81, rtol=1e-6)


@pytest.mark.parametrize("friction", FRICTION_CASES)
def test_stuck_contacts_relax_within_rk4s_limit_at_the_largest_step(friction):
    """Every friction row stuck: the slips relax as b (A + R)^-1 A, A = J M^-1 J'."""
    robot = Robot(friction=friction)
    settings = coulomb.CoulombContact()
    model = mujoco_backend.compiled_model(robot, "coulomb", Controller(), "RK4")
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint("root_z").id]] = coulomb.rest_height(model)
    mujoco.mj_forward(model, data)
    rows = [c.efc_address + k for c in data.contact[:data.ncon] for k in range(1, c.dim)]
    J = data.efc_J.reshape(data.nefc, model.nv)[rows]
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    A = J @ np.linalg.solve(M, J.T)
    rates = np.linalg.eigvals(settings.friction_damping
                              * np.linalg.solve(A + np.diag(data.efc_R[rows]), A)).real
    assert rates.max() == pytest.approx(settings.stick_rate(robot), rel=0.02)
    assert rates.max() * Simulation().max_timestep < 0.85 * RK4_LIMIT


def _sobol(count: int, seed: int) -> np.ndarray:
    space = SearchSpace()
    unit = qmc.Sobol(3, scramble=True, seed=seed).random(count)
    return space.lower + unit * (space.upper - space.lower)


@pytest.mark.slow
@pytest.mark.parametrize("friction", FRICTION_CASES)
def test_a_sobol_sample_is_within_two_percent_of_the_coulomb_model(friction):
    """64 gaits spread over the search space: every moving one within 2 % of perfect tracking.

    And of the PD loop, the same controller as MuJoCo's. The ground's servo is twice the
    report's stiffness: at the report's, the loop's own lag moved the speed of a few slow
    gaits by more than 2 % (3.3 % at alpha 89 deg, beta 10 deg, omega 1.7 rad/s,
    0.014 m/s, sliding).
    """
    robot = Robot(friction=friction)
    G = _sobol(64, seed=0)
    mj = evaluate(G, robot, ground="coulomb", nthread=1)
    kin = evaluate(G, robot, backend="kinematic", ground="coulomb")
    loop = evaluate(G, robot, backend="analytic", ground="coulomb", nthread=1)
    assert (mj.status == "ok").all() and (kin.status == "ok").all()
    moving = np.abs(kin.speed) > MIN_SPEED
    assert moving.sum() >= 50
    dv, dp = _gaps(mj, loop)
    assert dv[moving].max() < TARGET and dp[moving].max() < TARGET
    dv, dp = _gaps(mj, kin)
    assert dv[moving].max() < TARGET and dp[moving].max() < TARGET, (dv.max(), dp.max())


def test_the_coulomb_ground_fits_a_stiffer_servo_and_a_step_it_is_stable_at():
    """Twice the report's stiffness at its damping ratio, unless a gain is given; the step is
    at most backends.SERVO_STEP over the servo's natural frequency sqrt(kp / J)."""
    robot = Robot()
    assert Setup(ground="coulomb").controller == Controller(kp=2.0e5, kd=200.0 * math.sqrt(2))
    assert Setup(backend="analytic", ground="coulomb").controller.kp == 2.0e5
    assert Setup(ground="contact").controller == Controller(kp=1.0e5, kd=200.0)
    given = Setup(ground="coulomb", controller=Controller(kp=3.0e5)).controller
    assert (given.kp, given.kd) == (3.0e5, pytest.approx(200.0 * math.sqrt(2)))
    step = Setup(ground="coulomb").make_backend().max_step()
    assert step == pytest.approx(backends.SERVO_STEP / math.sqrt(2.0e5 / robot.inertia))
    assert step < Simulation().max_timestep


def test_a_gait_that_diverges_is_run_again_at_half_its_step(monkeypatch):
    """Two gaits on which RK4 diverges at 1.6 ms with the ground's servo: with the step cap
    lifted, the step control runs them again at half the step, as the cap would have."""
    G = np.array([[math.radians(4.0216), math.radians(162.2635), 1.0992],
                  [math.radians(4.9183), math.radians(17.4978), 2.3169]])
    setup = Setup(ground="coulomb", sim=Simulation(max_timestep=1.6e-3))
    capped = evaluate(G, setup=setup)
    monkeypatch.setattr(backends, "SERVO_STEP", 10.0)
    backend = setup.make_backend()
    plain = backend.run(G, backend.start(G), nthread=1)
    assert plain["unstable"].all()  # else this test checks nothing
    again = evaluate(G, setup=setup)
    assert (again.status == "ok").all() and (capped.status == "ok").all()
    np.testing.assert_allclose(again.speed, capped.speed, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(again.power, capped.power, rtol=1e-3)


def test_a_run_that_does_not_conserve_energy_is_run_again_then_called_unstable(monkeypatch):
    """Rolling gaits at alpha near 90 deg, beta near 6-7 deg, omega near 5 rad/s diverge
    slowly: without the guard they come back not steady, dissipating many times their
    input, at speeds far above the ground's top speed (2.5 m/s); with it, run again at half
    their step and still off, they are unstable, their numbers NaN."""
    G = np.array([[1.531189351029, 0.104968724426, 4.860121764643], [1.570324335202, 0.119906609305, 4.998601217631]])
    robot = Robot(friction="rolling")
    monkeypatch.setattr(backends, "BROKEN_BALANCE", math.inf)
    loose = evaluate(G, robot, ground="coulomb", nthread=1)
    assert (loose.status == "not_steady").all()
    assert (np.abs(loose.power / loose.dissipated - 1) > 0.4).all()
    assert (np.abs(loose.speed) > 10.0).all()
    monkeypatch.undo()
    guarded = evaluate(G, robot, ground="coulomb", nthread=1)
    assert (guarded.status == "unstable").all() and np.isnan(guarded.speed).all()
