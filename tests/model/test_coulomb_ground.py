"""The ``coulomb`` ground: MuJoCo's elliptic-cone contacts as Coulomb anisotropic friction.

Small chains and few gaits: the model compiles and steps quietly, every link carries its
weight, the contact frame follows the link, a slipping contact's friction is mu N in the
direction of the elliptic Coulomb law, anisotropy propels and isotropy does not, the input
power is dissipated by the friction, and the Coulomb coefficients stay out of the old keys.
"""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from conftest import gait_array
from snakemj.engine import analytic_backend, mujoco_backend
from snakemj.engine.evaluate import evaluate
from snakemj.model import coulomb
from snakemj.model.export import default_model_path, model_xml
from snakemj.model.mjcf import compile_model, scene
from snakemj.params import (
    GRAVITY,
    Controller,
    ParameterError,
    Robot,
    Simulation,
    robot_settings,
)
from snakemj.physics.gait import reference_slopes
from snakemj.study import grid as grid_module
from snakemj.study.grid import GridSpec

SMALL = Robot(n_links=4, mu_t=0.1, mu_n=1.0)
SHORT = Simulation(settle_time=0.3, min_cycles=0.5, max_cycles=3)


def _model(robot: Robot, settings: coulomb.CoulombContact = coulomb.CoulombContact()) -> mujoco.MjModel:
    """The coulomb model with ``settings``, its normal regulariser raised as the backend's."""
    model = compile_model(scene(robot, ground="coulomb", coulomb=settings))
    coulomb.regularise(model, robot, settings)
    return model


def _contact_forces(model, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per link: N, friction (t1, t2, torsion) in the contact frame, slip in that frame."""
    n = model.npair
    N, F, U = np.full(n, np.nan), np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    f6 = np.zeros(6)
    for i, c in enumerate(data.contact[:data.ncon]):
        link = int(model.geom_bodyid[c.geom2]) - model.body("link0").id
        mujoco.mj_contactForce(model, data, i, f6)
        N[link], F[link, :c.dim - 1] = f6[0], f6[1:c.dim]
        F[link, c.dim - 1:] = 0.0
        U[link] = data.efc_vel[c.efc_address + 1:c.efc_address + 4] if c.dim == 4 else np.append(
            data.efc_vel[c.efc_address + 1:c.efc_address + 3], 0.0)
    return N, F, U


def _walk(robot: Robot, gait_deg, steps: int, sample, model: mujoco.MjModel | None = None):
    """Step a gait from the backend's start (at rest on the floor) and call sample(k, m, d)."""
    G = gait_array(gait_deg)
    if model is None:
        model = mujoco_backend.compiled_model(robot, "coulomb", Controller(), "RK4")
    dt = math.pi / G[0, 2] / math.ceil(math.pi / G[0, 2] / 1.75e-3)
    model = __import__("copy").copy(model)
    model.opt.timestep = dt
    state = mujoco_backend.initial_mujoco_state(model, analytic_backend.cold_start(G, robot), G,
                                                robot)[0]
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state, mujoco_backend.STATE_SPEC)
    lay = mujoco_backend.Layout(model, robot.n_links)
    _, slope, slope_dot = reference_slopes(G, np.array([dt]), first=0, steps=steps,
                                           n_links=robot.n_links)
    ctrl = lay.controls(slope[0], slope_dot[0])
    for k in range(steps):
        mujoco.mj_forward(model, data)
        sample(k, model, data)
        data.ctrl[:] = ctrl[k]
        mujoco.mj_step(model, data)
    return data


def test_model_compiles_and_steps_with_random_controls_without_warning():
    model = _model(Robot(n_links=3))
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint("root_z").id]] = coulomb.rest_height(model)
    rng = np.random.default_rng(0)
    for _ in range(500):
        data.ctrl[:] = rng.normal(scale=0.5, size=model.nu)
        mujoco.mj_step(model, data)
        assert data.ncon == 3
    assert all(w.number == 0 for w in data.warning)


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_committed_models_equal_the_builder_output(friction):
    robot = Robot(friction=friction)
    path = default_model_path(robot, "coulomb")
    assert path.read_text() == model_xml(robot, "coulomb"), "run scripts/export_models.py"
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.opt.gravity[2] == -GRAVITY and model.pair_dim[0] == (4 if friction == "sliding"
                                                                       else 3)
    np.testing.assert_allclose(model.pair_friction[:, :3],
                               [[robot.mu_t, robot.mu_n, robot.mu_r]] * robot.n_links)


def test_every_link_carries_its_weight_at_rest():
    """Each link on its own vertical slide, one regulariser for all: each carries m g."""
    robot = Robot(n_links=5, mass=2.0)
    model = _model(robot)
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint("root_z").id]] = coulomb.rest_height(model)
    mujoco.mj_forward(model, data)
    N, _, _ = _contact_forces(model, data)
    np.testing.assert_allclose(N, robot.mass * GRAVITY, rtol=1e-9)
    assert np.abs(data.qacc[[model.jnt_dofadr[j] for j in range(model.njnt)
                             if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE
                             and model.jnt_axis[j][2] == 1.0]]).max() < 1e-9
    assert coulomb.rest_height(model) == pytest.approx(-coulomb.CoulombContact().rest_depth(), rel=1e-9)


def test_in_motion_each_link_carries_its_own_weight():
    """Each link has its own height, so slipping cannot shift weight between the links.

    MuJoCo's cone pushes a slipping link up a little; on its own slide that moves the link,
    not the load: each link's normal force stays within 4.8e-5 of m g (measured; 0.991-1.014
    m g on a chain with one vertical slide), and no contact is ever lost.
    """
    robot = SMALL
    loads, found = [], []

    def sample(k, model, data):
        found.append(data.ncon)
        loads.append(_contact_forces(model, data)[0])

    _walk(robot, (30, 60, 2.0), 1200, sample)
    N = np.array(loads[200:]) / (robot.mass * GRAVITY)
    assert min(found) == max(found) == robot.n_links
    assert np.abs(N - 1.0).max() < 1e-3


def test_a_chain_rigid_in_height_shifts_weight_between_its_links():
    """What the links' own slides remove: with one vertical slide (on the root) the n contacts
    share one degree of freedom, and the slip moves weight between them (measured 1.7 % at
    most on the gait above), while the chain's total load stays n m g."""
    robot = SMALL
    model = _model(robot, coulomb.CoulombContact(own_heights=False))
    slides = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE]
    assert len(slides) == 3 and model.nv == robot.n_links + 3  # x, y, z, yaw and the joints
    own = _model(robot)
    assert own.nv == 2 * robot.n_links + 2  # one more vertical slide per link
    loads = []
    _walk(robot, (30, 60, 2.0), 1200, lambda k, m, d: loads.append(_contact_forces(m, d)[0]),
          model=model)
    N = np.array(loads[200:]) / (robot.mass * GRAVITY)
    np.testing.assert_allclose(N.sum(axis=1), robot.n_links, rtol=1e-4)
    assert np.abs(N - 1.0).max() > 0.01


def test_first_tangent_lies_along_the_link():
    model = _model(Robot(n_links=4))
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint("root_z").id]] = coulomb.rest_height(model)
    for j, angle in enumerate([0.7, -0.4, 1.1]):  # a bent chain
        data.qpos[model.jnt_qposadr[model.joint(f"joint{j}").id]] = angle
    mujoco.mj_forward(model, data)
    assert data.ncon == 4
    for c in data.contact[:data.ncon]:
        axis = data.xmat[model.geom_bodyid[c.geom2]].reshape(3, 3)[:, 0]
        assert abs(np.dot(c.frame[3:6], axis)) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(c.frame[:3], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_array_equal(np.abs(coulomb.tangent_signs(model)), 1.0)


def test_a_slipping_contact_obeys_the_elliptic_coulomb_law():
    """|f / mu| = N on the cone (to rounding), along -mu^2 u / |mu u| within 1e-4 of mu N.

    The direction is that of the slip u + J q'' / b (b the friction damping), which at
    b = 1e6 /s is u to 7.3e-6 of mu N at most on this gait (median 9.1e-7, measured).
    """
    robot = SMALL
    mu = np.array([robot.mu_t, robot.mu_n, robot.mu_r])
    worst_cone, worst_law, slipping = 0.0, 0.0, 0

    def sample(k, model, data):
        nonlocal worst_cone, worst_law, slipping
        if k < 400:
            return
        N, F, U = _contact_forces(model, data)
        speed = np.sqrt((mu**2 * U**2).sum(axis=1))
        for i in np.flatnonzero(speed > 0.05):
            slipping += 1
            worst_cone = max(worst_cone, abs(np.sqrt(((F[i] / mu) ** 2).sum()) / N[i] - 1.0))
            law = -N[i] * mu**2 * U[i] / speed[i]
            worst_law = max(worst_law, float(np.abs(F[i] - law).max() / (mu.max() * N[i])))

    _walk(robot, (30, 60, 2.0), 1000, sample)
    assert slipping > 1000
    assert worst_cone < 1e-9
    assert worst_law < 1e-4


def test_isotropic_friction_hardly_propels():
    """mu_t = mu_n: no anisotropy to push against; measured 1.5 % of the anisotropic speed."""
    gaits = gait_array((30, 60, 1.0))
    aniso = evaluate(gaits, Robot(n_links=4, mu_t=0.1, mu_n=1.0), ground="coulomb",
                     sim=SHORT, nthread=1)
    iso = evaluate(gaits, Robot(n_links=4, mu_t=1.0, mu_n=1.0), ground="coulomb",
                   sim=SHORT, nthread=1)
    assert aniso.speed[0] > 0.1
    assert abs(iso.speed[0]) < 0.05 * aniso.speed[0]


def test_input_power_is_dissipated_by_friction():
    """At the periodic steady state the mean input power equals the mean friction loss."""
    ev = evaluate(gait_array((30, 60, 0.5), (40, 90, 2.0)), Robot(n_links=4, mu_t=0.1, mu_n=1.0),
                  ground="coulomb", sim=SHORT, nthread=1)
    assert list(ev.status) == ["ok", "ok"]
    np.testing.assert_allclose(ev.dissipated, ev.power, rtol=1e-4)


@pytest.mark.parametrize("field", ["mu_t", "mu_n"])
@pytest.mark.parametrize("value, message", [(-0.1, "must be > 0"), (0.0, "must be > 0"),
                                            (float("nan"), "must be finite"),
                                            (float("inf"), "must be finite")])
def test_bad_dry_friction_is_refused(field, value, message):
    with pytest.raises(ParameterError, match=f"^{field} {message}, got") as info:
        Robot(**{field: value})
    assert "\n" not in str(info.value)


def test_mu_r_is_the_torsional_lever_when_sliding():
    robot = Robot(half_length=0.3, mu_n=0.5)
    assert robot.mu_r == pytest.approx(0.5 * 0.3 / math.sqrt(3.0))
    assert dataclasses.replace(robot, friction="rolling").mu_r == 0.0


def _key(robot: Robot, ground: str) -> str:
    settings = grid_module.settings_dict(GridSpec(), robot, backend="mujoco", ground=ground,
                                         controller=Controller(), sim=Simulation())
    return grid_module.settings_key(settings)


def test_dry_coefficients_enter_the_coulomb_keys_only(monkeypatch):
    monkeypatch.setattr(grid_module.native, "kernel_form", lambda: "compiled")
    coulomb_robot = Robot(mu_t=0.3, mu_n=0.9)
    assert _key(Robot(), "contact") == "c5d1a6067cdd"  # the stored reproductions' keys
    assert _key(Robot(friction="rolling"), "contact") == "b46b5dd88c59"
    for ground in ("contact", "viscous"):
        assert _key(coulomb_robot, ground) == _key(Robot(), ground)
        assert "mu_t" not in robot_settings(coulomb_robot, coulomb=False)
    assert _key(coulomb_robot, "coulomb") != _key(Robot(), "coulomb")
    assert robot_settings(coulomb_robot, coulomb=True)["mu_n"] == 0.9


@pytest.mark.parametrize("option, value", [("--mu-t", "0"), ("--mu-n", "-1")])
def test_bad_dry_friction_on_the_command_line_is_one_line(option, value, capsys):
    from snakemj.cli import main

    status = main(["evaluate", "--alpha", "30", "--beta", "60", "--omega", "2",
                   "--ground", "coulomb", option, value])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and f"{option[2:].replace('-', '_')} must be > 0" in err


def test_mirroring_a_state_twice_restores_it_and_sets_the_body_velocity():
    from snakemj.engine import mujoco_coulomb_orbit

    robot = Robot(n_links=4)
    G = gait_array((40, 70, 2.0))
    model = mujoco_backend.compiled_model(robot, "coulomb", Controller(), "RK4")
    lay = mujoco_backend.Layout(model, robot.n_links)
    data = mujoco.MjData(model)
    state = mujoco_backend.initial_mujoco_state(model, analytic_backend.cold_start(G, robot), G,
                                                robot)[0]
    twice = mujoco_coulomb_orbit.mirrored(model, data, lay, mujoco_coulomb_orbit.mirrored(model, data, lay, state))
    np.testing.assert_allclose(twice, state, atol=1e-15)
    xi = np.array([0.3, -0.05, 0.2])
    moved = mujoco_coulomb_orbit.mirrored(model, data, lay, state, xi)
    np.testing.assert_allclose(mujoco_coulomb_orbit._xi(model, data, lay, moved), xi, atol=1e-12)


def test_the_orbit_search_starts_the_measurement_on_the_steady_state():
    """From rest this gait needs 4.5 measured cycles (default mu); from the search, one half."""
    gaits = gait_array((30, 60, 2.0))
    found = evaluate(gaits, Robot(), ground="coulomb", nthread=1)
    plain = evaluate(gaits, Robot(), ground="coulomb", nthread=1,
                     sim=Simulation(warm_start=False))
    assert found.status[0] == plain.status[0] == "ok"
    assert found.cycles[0] <= 1.0 < plain.cycles[0]
    np.testing.assert_allclose(found.power, plain.power, rtol=1e-4)
    np.testing.assert_allclose(found.speed, plain.speed, rtol=1e-4)


def test_the_perfect_tracking_orbit_shortens_the_search_to_the_same_orbit():
    """The coarse orbit of the numpy Coulomb law and its Jacobian against a search from rest."""
    from snakemj.engine import coulomb_backend
    from snakemj.engine.timings import Timings, collecting

    robot, sim = Robot(), Simulation()
    G = gait_array((30, 60, 2.0), (60, 30, 4.0), (15, 90, 1.0))

    def run(y0, jac):
        with collecting(Timings()) as timings:  # counts the search's gait-half-cycles
            out = mujoco_backend.simulate(G, y0, robot, ground="coulomb",
                                          controller=Controller(), sim=sim, orbit_jacobian=jac)
        return out, timings.counts["orbit half cycles"]

    rest, from_rest = run(analytic_backend.cold_start(G, robot), None)
    guided, from_guess = run(*coulomb_backend.orbit_guess(G, robot))
    assert rest["steady"].all() and guided["steady"].all()
    assert from_guess < from_rest, (from_guess, from_rest)
    for key in ("power", "speed"):  # one orbit, within the steady test's tolerance
        np.testing.assert_allclose(guided[key], rest[key], rtol=5 * sim.steady_rtol)


def test_the_search_s_last_half_cycle_is_the_measurement():
    """Measured on the half that closed the search, or on a cycle after it: one orbit.

    With ``min_cycles`` 1 the search stops unmeasured and a plain run settles and measures
    a whole cycle from its state; the default measures the search's own last half cycle.
    """
    G = gait_array((30, 60, 2.0), (60, 30, 4.0), (45, 120, 5.0))
    own = evaluate(G, Robot(), ground="coulomb", nthread=1)
    after = evaluate(G, Robot(), ground="coulomb", nthread=1, sim=Simulation(min_cycles=1.0))
    assert (own.status == "ok").all() and (after.status == "ok").all()
    assert (own.cycles == 0.5).all() and (after.cycles >= 1.0).all()
    tol = Simulation().steady_rtol  # the search closes the orbit to it
    np.testing.assert_allclose(own.power, after.power, rtol=tol)
    np.testing.assert_allclose(own.speed, after.speed, rtol=tol)
    np.testing.assert_allclose(own.dissipated, own.power, rtol=2e-3)  # the energy balance


def test_an_older_mujoco_is_a_one_line_error():
    """The ground reads MuJoCo's contact sensors, which MuJoCo 3.3.5 introduced."""
    from snakemj.model.coulomb import check_mujoco

    check_mujoco("3.3.5")
    check_mujoco("4.0.1")
    with pytest.raises(ParameterError, match=r"needs MuJoCo >= 3\.3\.5 .*installed 3\.2\.7"):
        check_mujoco("3.2.7")


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_the_energy_balance_measures_the_power_s_step_error(friction):
    """The mean dissipation read off the contacts is nearly free of the step's error.

    At the planned step the sampled input power of fast, large-beta gaits is off by 1e-3 to
    8e-3 against a quarter of the step; the dissipation (friction force times slip, summed
    over the contacts) matches the quarter step's power within 2e-5 there, so the energy
    balance power / dissipated - 1 is the power's step error, sign included.
    """
    G = gait_array((21, 168, 5.0), (78, 126, 5.0), (30, 60, 2.0))
    robot = Robot(friction=friction)
    coarse = evaluate(G, robot, ground="coulomb", nthread=1, step_control=False)
    fine = evaluate(G, robot, ground="coulomb", nthread=1, step_control=False,
                    sim=Simulation(max_timestep=Simulation().max_timestep / 4))
    assert (coarse.status == "ok").all() and (fine.status == "ok").all()
    step_error = coarse.power / fine.power - 1.0
    assert (np.abs(step_error[:2]) > 1e-3).all(), step_error  # errors worth estimating
    np.testing.assert_allclose(coarse.dissipated, fine.power, rtol=5e-5)
    np.testing.assert_allclose(coarse.power / coarse.dissipated - 1.0, step_error,
                               rtol=0.02, atol=2e-5)


def test_step_control_brings_a_gait_within_the_target_and_leaves_the_others():
    """The coulomb ground's step control runs a gait off the power target again at smaller steps.

    21 deg, 168 deg, 5 rad/s is 2.2e-3 off a quarter of the step at the planned one; with the
    control (the default on MuJoCo's coulomb ground) it is within the 5e-4 target (up to the
    estimate's few per cent); 30 deg, 60 deg, 2 rad/s, within the target already, keeps its
    result bit for bit.
    """
    G = gait_array((21, 168, 5.0), (30, 60, 2.0))
    sim = Simulation()
    plain = evaluate(G, Robot(), ground="coulomb", nthread=1, step_control=False)
    controlled = evaluate(G, Robot(), ground="coulomb", nthread=1)
    fine = evaluate(G, Robot(), ground="coulomb", nthread=1, step_control=False,
                    sim=Simulation(max_timestep=sim.max_timestep / 4))
    error = np.abs(plain.power / fine.power - 1.0)
    assert error[0] > 4 * sim.power_rtol and error[1] < sim.power_rtol, error
    assert abs(controlled.power[0] / fine.power[0] - 1.0) < 1.1 * sim.power_rtol
    assert controlled.power[1] == plain.power[1] and controlled.speed[1] == plain.speed[1]
    explicit = evaluate(G, Robot(), ground="coulomb", nthread=1, step_control=True)
    np.testing.assert_array_equal(explicit.power, controlled.power)
    with pytest.raises(ParameterError, match="step_control"):
        evaluate(G, Robot(), ground="contact", step_control=True)


@pytest.mark.parametrize("field, value, message", [
    ("friction_damping", 0.0, "friction_damping must be > 0"),
    ("core_speed", -1e-3, "core_speed must be > 0"),
    ("push", float("inf"), "push must be > 0"),
    ("tolerance", float("nan"), "tolerance must be > 0"),
    ("impedance", 5e-5, "impedance must be in"),
    ("solver", "Jacobi", "solver must be PGS, CG or Newton"),
])
def test_bad_dry_contact_settings_are_refused(field, value, message):
    with pytest.raises(ParameterError, match=message):
        coulomb.CoulombContact(**{field: value})


def test_the_dry_ground_compiles_with_its_solver():
    model = _model(SMALL)
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_CG and model.opt.tolerance == 1e-10
