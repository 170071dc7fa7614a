"""MuJoCo's ``coulomb`` ground against the analytic Coulomb model across the search space.

The ground's friction acts on the slip biased by J' q' / b (the links' centripetal
acceleration over the friction damping, :mod:`snakemj.model.coulomb`); these tests bound what is
left of it: MuJoCo's speed and power against the perfect-tracking model on a few fast gaits,
and on a seeded Sobol sample of the search space (slow) against the perfect-tracking model
and the PD loop, both friction cases. They also check the settings that make a large
friction damping possible: the regularisers on the compiled model and the stuck contacts'
relaxation rate against RK4's stability limit.
"""

import mujoco
import numpy as np
import pytest
from scipy.stats import qmc

from conftest import gait_array
from snakemj.engine import mujoco_backend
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
def test_a_sobol_sample_is_within_two_percent_of_the_dry_model(friction):
    """64 gaits spread over the search space, every moving one bounded.

    Against the PD loop (the same controller as MuJoCo's) every moving gait, and against
    perfect tracking every moving gait on which the PD loop itself is within 1 % of it: on a
    few slow gaits the loop's own lag moves the speed by more (3.3 % at alpha 89 deg, beta
    10 deg, omega 1.7 rad/s, 0.014 m/s, sliding), which no ground can remove.
    """
    robot = Robot(friction=friction)
    G = _sobol(64, seed=0)
    mj = evaluate(G, robot, ground="coulomb", nthread=1)
    kin = evaluate(G, robot, backend="kinematic", ground="coulomb")
    loop = evaluate(G, robot, backend="analytic", ground="coulomb", nthread=1)
    moving = (np.abs(kin.speed) > MIN_SPEED) & (mj.status == "ok") & (kin.status == "ok")
    assert moving.sum() >= 50
    dv, dp = _gaps(mj, loop)
    assert dv[moving].max() < TARGET and dp[moving].max() < TARGET
    lag, _ = _gaps(loop, kin)
    tracked = moving & (lag < 0.01)
    assert tracked.sum() >= moving.sum() - 3
    dv, dp = _gaps(mj, kin)
    assert dv[tracked].max() < TARGET and dp[tracked].max() < TARGET
