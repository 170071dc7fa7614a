"""The model chosen once: Setup and the backend classes (snakemj.engine.setup, .backends)."""

import dataclasses

import numpy as np
import pytest

from conftest import gait_array
from snakemj.engine import backends
from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import FIELDS
from snakemj.engine.setup import Setup, setup_for
from snakemj.model.mjcf import GROUNDS
from snakemj.params import Controller, ParameterError, Robot, Simulation
from snakemj.study.grid import GridSpec, settings_dict

G = gait_array((30, 60, 2.0), (45, 120, 4.0))
ROBOT = Robot(n_links=4)


def test_every_backend_has_a_class_on_every_ground():
    assert backends.BACKENDS == ("mujoco", "analytic", "kinematic")
    for backend in backends.BACKENDS:
        for ground in GROUNDS:
            model = Setup(backend=backend, ground=ground).make_backend()
            assert isinstance(model, backends.REGISTRY[backend, ground])
            assert model.ground in GROUNDS


@pytest.mark.parametrize("options, match", [
    ({"backend": "bullet"}, "backend must be one of mujoco, analytic, kinematic"),
    ({"ground": "ice"}, "ground must be one of contact, viscous, coulomb"),
    ({"robot": "six links"}, "robot must be a Robot"),
    ({"sim": {"max_timestep": 1e-3}}, "sim must be a Simulation"),
])
def test_a_bad_setup_says_what_is_allowed(options, match):
    with pytest.raises(ParameterError, match=match):
        Setup(**options)


@pytest.mark.parametrize("backend", ["mujoco", "analytic", "kinematic"])
@pytest.mark.parametrize("ground", ["contact", "viscous", "coulomb"])
def test_the_setup_key_is_the_grid_key(backend, ground):
    robot, controller, sim = Robot(friction="rolling"), Controller(kp=2e4), Simulation()
    setup = Setup(robot=robot, controller=controller, sim=sim, backend=backend, ground=ground)
    spec = GridSpec()
    key = settings_dict(spec, robot, backend=backend, ground=ground, controller=controller,
                        sim=sim)
    assert setup.settings(grid=dataclasses.asdict(spec)) == key
    assert ("coulomb_revision" in key) == setup.coulomb == (ground == "coulomb")
    assert "grid" not in setup.settings()


def test_equivalent_setups_share_a_key():
    viscous = Setup(backend="analytic", ground="viscous")
    assert Setup(backend="analytic", ground="contact").settings() == viscous.settings()
    assert viscous.model_ground == "viscous"
    tracked = Setup(backend="kinematic", controller=Controller(kp=1.0))
    assert tracked.settings() == Setup(backend="kinematic").settings()
    assert tracked.settings()["controller"] is None


def test_a_setup_gives_the_numbers_of_its_parts():
    sim = Simulation(max_cycles=2.0)
    for backend, ground in (("mujoco", "contact"), ("kinematic", "coulomb")):
        parts = evaluate(G, ROBOT, backend=backend, ground=ground, sim=sim, nthread=1)
        whole = evaluate(G, setup=Setup(ROBOT, sim=sim, backend=backend, ground=ground),
                         nthread=1)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(whole, name), getattr(parts, name))
        assert (whole.backend, whole.ground) == (parts.backend, parts.ground)


def test_a_setup_beside_its_parts_is_refused():
    with pytest.raises(ParameterError, match="either a Setup or"):
        evaluate(G, setup=Setup(), backend="kinematic")
    with pytest.raises(ParameterError, match="setup must be a Setup"):
        setup_for("mujoco")
    assert setup_for(None, ROBOT, ground="viscous") == Setup(ROBOT, ground="viscous")


def test_step_control_is_the_dry_mujoco_class_only():
    flags = {key: cls.step_controlled for key, cls in backends.REGISTRY.items()}
    assert [key for key, on in flags.items() if on] == [("mujoco", "coulomb")]
    with pytest.raises(ParameterError, match="step_control needs backend 'mujoco'"):
        evaluate(G, backend="analytic", ground="coulomb", step_control=True)


def test_a_start_takes_its_rows():
    start = Setup(ROBOT, ground="coulomb").make_backend().start(G)
    part = start.take(np.array([1]))
    np.testing.assert_array_equal(part.state, start.state[1:])
    np.testing.assert_array_equal(part.orbit_jacobian, start.orbit_jacobian[1:])
    assert backends.Start(None, None).take(np.array([0])) == backends.Start(None, None)


def test_pictures_need_the_mujoco_model():
    with pytest.raises(ParameterError, match="backend 'mujoco', got 'kinematic'"):
        Setup(backend="kinematic").make_backend().trajectory(G[0], interval=0.1, count=2,
                                                               max_dt=2e-3)


def test_a_change_to_the_coulomb_loop_leaves_perfect_tracking_its_keys():
    """The PD-loop backends on the coulomb ground carry COULOMB_REVISION, the perfect-tracking
    one COULOMB_TRACKING_REVISION: the servo's stiffness moved the first, not the second."""
    from snakemj.engine.evaluate import COULOMB_REVISION, COULOMB_TRACKING_REVISION

    assert Setup(backend="kinematic", ground="coulomb").settings()["coulomb_revision"] == \
        COULOMB_TRACKING_REVISION
    for backend in ("mujoco", "analytic"):
        assert Setup(backend=backend, ground="coulomb").settings()["coulomb_revision"] == \
            COULOMB_REVISION
