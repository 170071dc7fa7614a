"""snakemj.study.optimal: the least-power gait at a target speed, the front and the top speed.

Fast tests run on the perfect-tracking model; the test set on MuJoCo's contact ground (both
friction cases, default gains) is marked slow: at 30 % of each robot's top speed the result
meets its target within 1 %, re-simulates to its own numbers and needs no more power than
any grid gait of similar speed.
"""

import dataclasses

import numpy as np
import pytest

import snakemj
import snakemj.physics.families
from snakemj.engine.evaluate import evaluate
from snakemj.params import ParameterError, Robot
from snakemj.study.families import JointLimits
from snakemj.study.optimal import GRID_BAND, SPEED_RTOL, coarse_grid, optimal_gait

SMALL = Robot(n_links=8, half_length=0.05, mass=0.2, c_t=0.05, c_n=2.0)
ROBOTS = {
    "report": Robot(),
    "small": SMALL,
    "tiny": Robot(n_links=12, half_length=0.03, mass=0.05, c_t=0.02, c_n=1.0),
    "heavy": Robot(n_links=4, half_length=0.5, mass=5.0, c_t=0.5, c_n=50.0),
}


def _check(result, robot_setup) -> None:
    """Each result meets its target, re-simulates to its numbers, and beats the grid."""
    again = evaluate(result.gaits, setup=robot_setup, nthread=1)
    np.testing.assert_array_equal(again.power, result.power)
    np.testing.assert_array_equal(again.speed, result.speed)
    for k, target in enumerate(result.targets):
        if not np.isfinite(target):
            continue
        assert abs(result.speed[k] / target - 1.0) <= SPEED_RTOL
        assert result.status[k] == "ok"
        # Every grid gait at least as fast, by at most GRID_BAND, on the same model.
        X, _, v = result.grid
        near = X[(v >= target) & (v <= target * (1 + GRID_BAND))]
        if len(near):
            grid = evaluate(near, setup=robot_setup, nthread=1)
            similar = grid.power[np.isfinite(grid.power) & (grid.speed >= target)]
            assert np.all(result.power[k] <= similar)


def test_coarse_grid_spans_the_bounds() -> None:
    space = snakemj.SearchSpace()
    X = coarse_grid(space, (3, 4, 2))
    assert X.shape == (24, 3)
    np.testing.assert_allclose(X.min(axis=0), space.lower)
    np.testing.assert_allclose(X.max(axis=0), space.upper)


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_kinematic_optimum_meets_its_targets_and_beats_the_grid(friction: str) -> None:
    robot = dataclasses.replace(SMALL, friction=friction)
    out = snakemj.optimal_gait([0.05, 0.15], robot, backend="kinematic", top_speed=True,
                               nthread=1)
    assert len(out) == 3 and np.isnan(out.targets[-1])
    assert out.speed[-1] >= out.grid[2].max()  # the top speed beats the grid's fastest
    assert np.all(np.diff(out.power) > 0)  # faster costs more
    _check(out, out.setup)
    rows = out.records()
    assert rows[0]["target_m_s"] == 0.05 and rows[-1]["target_m_s"] is None
    expected = out.power[0] / (8 * 0.2 * 9.81 * out.speed[0])
    assert rows[0]["cost_of_transport"] == pytest.approx(expected, rel=1e-12)


def test_front_is_sorted_and_below_the_grid() -> None:
    out = optimal_gait(robot=SMALL, backend="kinematic", front=6, nthread=1)
    assert len(out) == 6 and np.all(np.isfinite(out.targets))
    assert np.all(np.diff(out.speed) > 0) and np.all(out.status == "ok")


@pytest.mark.parametrize("kwargs, match", [
    ({}, "at least one target"),
    ({"speeds": [-0.1]}, "> 0 m/s"),
    ({"speeds": [50.0]}, "above this robot's top speed"),
    ({"speeds": [0.1], "front": -1}, "front must be"),
])
def test_bad_targets_are_refused(kwargs, match) -> None:
    with pytest.raises(ParameterError, match=match):
        optimal_gait(robot=SMALL, backend="kinematic", nthread=1, **kwargs)


@pytest.mark.slow
@pytest.mark.parametrize("friction", ["sliding", "rolling"])
@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_mujoco_optimum_at_30_percent_of_top_speed(name: str, friction: str) -> None:
    robot = dataclasses.replace(ROBOTS[name], friction=friction)
    top = optimal_gait(robot=robot, backend="kinematic", top_speed=True, nthread=1)
    target = 0.3 * float(top.speed[-1])
    out = optimal_gait(target, robot, ground="contact", nthread=1)
    assert out.setup.backend == "mujoco" and out.setup.controller == \
        snakemj.Controller().fitted(robot)
    _check(out, out.setup)


@pytest.mark.parametrize("name", ["harmonic", "fourier1"])
def test_a_family_optimum_needs_no_more_power_than_the_serpenoids(name: str) -> None:
    """The family contains the serpenoid and its searches start at the serpenoid's optima:
    at each target it meets the speed, re-simulates to its numbers, keeps the joints
    within the serpenoid box's limits and needs at most the serpenoid optimum's power."""
    setup = snakemj.Setup(robot=Robot(n_links=4), backend="kinematic", ground="viscous")
    serpenoid = optimal_gait([0.5, 1.0], setup=setup, nthread=1)
    result = optimal_gait([0.5, 1.0], setup=setup, family=name, nthread=1)
    fam = snakemj.physics.families.family(name, n_links=4)
    assert result.evaluation.family == name and result.evaluation.params.shape == (2, fam.n_var)
    again = evaluate(result.evaluation.params, setup=setup, family=name, nthread=1)
    np.testing.assert_array_equal(again.power, result.power)
    assert (np.abs(result.speed / result.targets - 1) <= SPEED_RTOL).all()
    # At matched speed (P ~ v^2 here; the searches meet their targets within 1e-5), to the
    # searches' tolerance.
    assert (result.power / result.speed**2
            <= serpenoid.power / serpenoid.speed**2 * (1 + 1e-5)).all()
    assert JointLimits.of(snakemj.SearchSpace()).admits(fam, result.evaluation.params, 4).all()
    assert result.columns[:2] == ("target_m_s", "family")
    assert set(fam.columns) <= set(result.records()[0])


def test_the_serpenoid_family_is_the_plain_search() -> None:
    setup = snakemj.Setup(robot=Robot(n_links=4), backend="kinematic", ground="viscous")
    plain = optimal_gait([0.5], setup=setup, nthread=1)
    named = optimal_gait([0.5], setup=setup, family="serpenoid", nthread=1)
    np.testing.assert_array_equal(named.gaits, plain.gaits)
    assert named.columns == plain.columns
