"""MuJoCo against the analytic model, batch against single, failures inside a batch."""

import dataclasses
import threading

import mujoco
import numpy as np
import pytest

from conftest import FAST, gait_array
from snakemj.engine import analytic_backend, mujoco_backend
from snakemj.engine.evaluate import evaluate, evaluate_batches, timestep_for
from snakemj.engine.evaluation import FIELDS
from snakemj.engine.timings import Timings
from snakemj.model.export import default_model_path, model_xml
from snakemj.model.mjcf import calibrate_friction_damping, compile_model, scene
from snakemj.params import Controller, Robot

# Spread over the bounds of eq. 24: low/high amplitude, phase lag and frequency.
SPREAD = gait_array((10, 30, 1.5), (30, 60, 2.0), (60, 120, 5.0), (90, 170, 4.0))
# A 20x tighter accuracy target than the default (about half the step) for a 1e-4 check.
ACCURATE = dataclasses.replace(FAST, max_cycles=4, power_rtol=2e-5)


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_viscous_ground_matches_analytic_model(friction):
    """Same controller, same start, same measurement: 1e-4 in power and speed.

    Both converge as dt^4 to the same limit: measured 1.6e-4 apart at 2 ms,
    1.1e-5 at 1 ms, 1.5e-6 at 0.5 ms (alpha 60 deg, omega 5 rad/s).
    """
    robot = Robot(friction=friction)
    mj = evaluate(SPREAD, robot, ground="viscous", sim=ACCURATE)
    an = evaluate(SPREAD, robot, backend="analytic", sim=ACCURATE)
    np.testing.assert_allclose(mj.power, an.power, rtol=1e-4)
    moving = np.abs(an.speed) > 0.1
    np.testing.assert_allclose(mj.speed[moving], an.speed[moving], rtol=1e-4)
    # MuJoCo's own energy balance: input power = power dissipated by the friction actuators.
    # What is left is the slow transient the 1e-4 half-cycle test lets through (rolling,
    # alpha 10 deg: 9.5e-5, the same at 1 ms and 0.25 ms).
    np.testing.assert_allclose(mj.power, mj.dissipated, rtol=2e-4)


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_contact_ground_matches_analytic_model_within_one_percent(friction):
    robot = Robot(friction=friction)
    mj = evaluate(SPREAD, robot, ground="contact", sim=FAST)
    an = evaluate(SPREAD, robot, backend="analytic", sim=FAST)
    moving = np.abs(an.speed) > 0.1
    assert moving.sum() >= 3
    np.testing.assert_allclose(mj.power[moving], an.power[moving], rtol=1e-2)
    np.testing.assert_allclose(mj.speed[moving], an.speed[moving], rtol=1e-2)


@pytest.mark.parametrize("n", [3, 10])
def test_number_of_links_is_a_true_parameter(n):
    robot = Robot(n_links=n)
    G = gait_array((30, 60, 3.0))
    mj = evaluate(G, robot, ground="viscous", sim=FAST)
    an = evaluate(G, robot, backend="analytic", sim=FAST)
    assert mj.power[0] == pytest.approx(an.power[0], rel=2e-4)
    assert mj.speed[0] == pytest.approx(an.speed[0], rel=2e-4)


def test_batch_equals_single_value_for_value():
    """Rollouts, warm start (einsum, per-gait Newton freezing) and measurement are
    all independent of the batch, so the results are identical bit for bit."""
    G = gait_array((30, 60, 3.0), (50, 90, 4.5), (20, 40, 3.5))
    batch = evaluate(G, ground="viscous", sim=FAST, nthread=2)
    for i in range(len(G)):
        one = evaluate(G[i:i + 1], ground="viscous", sim=FAST, nthread=1)
        assert one.power[0] == batch.power[i] and one.speed[0] == batch.speed[i]
        assert one.status[0] == batch.status[i]


@pytest.mark.parametrize("ground", ["viscous", "contact"])
def test_chunking_and_pipelining_do_not_change_a_number(ground):
    """Chunks of 37 steps (many end a half, so the pipeline often stops to reduce first),
    101 and 256 give the same numbers, bit for bit: each gait sees the same steps,
    states and controls, and its sums run in step order. (A chunk is shorter than
    any half here, 359 steps at omega 5, as the default 256 always is.)"""
    G = gait_array((30, 60, 3.0), (50, 90, 4.5), (10, 170, 5.0))
    robot, controller = Robot(friction="rolling"), Controller()
    sim = dataclasses.replace(FAST, steady_rtol=1e-6, max_cycles=2)  # some gaits need 2+ halves
    y0, ratio = analytic_backend.warm_start(G, robot, controller)
    max_dt = timestep_for(sim, ratio, G[:, 2], robot.friction)
    runs = [mujoco_backend.simulate(G, y0, robot, ground=ground, controller=controller, sim=sim,
                                    nthread=2, chunk_steps=k, max_dt=max_dt)
            for k in (37, 101, 256)]
    assert (runs[0]["cycles"] > 0.5).any() and np.isfinite(runs[0]["power"]).all()
    for other in runs[1:]:
        for key in ("power", "speed", "vx", "vy", "cycles", "steady", "mirror_error"):
            np.testing.assert_array_equal(runs[0][key], other[key], err_msg=key)
        # |phi - phi_r| subtracts numbers 1e4 times larger: last-bit noise of the
        # vectorised sine, whatever the chunks.
        np.testing.assert_allclose(runs[0]["max_tracking_error"], other["max_tracking_error"],
                                   rtol=1e-6)


def test_one_thread_does_all_its_work_in_the_calling_thread_with_the_same_numbers():
    """nthread=1 bounds the cores a call uses (a Dask task, one of several processes):
    every rollout and warm start runs in the caller's thread, none on a helper, and the
    numbers equal those of the overlapped 2-thread path bit for bit (the stage timings
    say which threads ran what)."""
    G = gait_array((30, 60, 3.0), (50, 90, 4.5), (20, 40, 3.5), (40, 70, 2.5), (25, 60, 4.0))
    overlapped = Timings()
    two = evaluate(G, ground="viscous", sim=FAST, nthread=2, batch_size=2, timings=overlapped)
    # The warm starts on a helper; the rollouts of the 2-gait batches waited on one (the
    # lone gait of the last batch rolls out in the caller's thread).
    assert threading.get_ident() not in overlapped.stages["start"].threads
    assert len(overlapped.stages["rollout"].threads) == 2
    inline = Timings()
    one = evaluate(G, ground="viscous", sim=FAST, nthread=1, batch_size=2, timings=inline)
    assert {name: s.threads for name, s in inline.stages.items()
            if name in ("rollout", "start")} == {"rollout": {threading.get_ident()},
                                                 "start": {threading.get_ident()}}
    for key in FIELDS + ("steady", "status"):
        np.testing.assert_array_equal(getattr(one, key), getattr(two, key), err_msg=key)


def test_batches_cover_every_gait_once_and_equal_one_call():
    """evaluate_batches (what the grid stores batch by batch) gives evaluate's numbers."""
    G = gait_array((30, 60, 3.0), (50, 90, 4.5), (20, 40, 3.5), (40, 70, 2.5), (25, 60, 4.0))
    whole = evaluate(G, ground="viscous", sim=FAST, nthread=1)
    seen = np.zeros(len(G), dtype=int)
    for idx, part in evaluate_batches(G, ground="viscous", sim=FAST, nthread=1, batch_size=2):
        assert len(idx) <= 2
        seen[idx] += 1
        np.testing.assert_array_equal(part.gaits, G[idx])
        np.testing.assert_array_equal(part.power, whole.power[idx])
        np.testing.assert_array_equal(part.speed, whole.speed[idx])
        np.testing.assert_array_equal(part.status, whole.status[idx])
    np.testing.assert_array_equal(seen, 1)
    assert len(evaluate(np.zeros((0, 3)), ground="viscous")) == 0


def test_a_large_call_opens_with_a_small_batch():
    """>= 96 gaits: a first batch of FIRST_BATCH (its rollout overlaps the next warm start);
    fewer, or on the kinematic backend (no warm start): plain batches. Either way every gait
    comes once, longest periods first, with one call's numbers."""
    from snakemj.engine.evaluate import FIRST_BATCH, batch_plan
    rng = np.random.default_rng(4)
    G = np.column_stack([rng.uniform(0.1, 1.5, 100), rng.uniform(0.2, 3.0, 100),
                         rng.choice([1.0, 2.5, 4.0], 100)])
    for backend, n, sizes in (("mujoco", 100, [FIRST_BATCH, 40, 40, 4]), ("mujoco", 50, [40, 10]),
                              ("kinematic", 100, [40, 40, 20])):
        plan = batch_plan(G[:n], backend, 40)
        assert [len(idx) for idx in plan] == sizes
        order = np.concatenate(plan)
        np.testing.assert_array_equal(np.sort(order), np.arange(n))
        assert np.all(np.diff(G[order, 2]) >= 0)  # increasing omega: longest periods first
    for nthread in (1, 2):  # the batches side by side on two threads change nothing
        parts = list(evaluate_batches(G, backend="kinematic", batch_size=40, nthread=nthread))
        assert [len(idx) for idx, _ in parts] == [40, 40, 20]
        idx = np.concatenate([i for i, _ in parts])
        whole = evaluate(G, backend="kinematic", nthread=1)
        np.testing.assert_array_equal(np.concatenate([p.power for _, p in parts]), whole.power[idx])


def test_an_unstable_gait_fails_alone_inside_a_batch():
    """At 4 ms the stiff PD (kp = 1e5) diverges under RK4: that gait is a failure, not a number."""
    G = gait_array((30, 60, 3.0), (90, 180, 5.0))
    sim = dataclasses.replace(FAST, max_timestep=4e-3, power_rtol=0.0)  # a fixed 4 ms step
    out = evaluate(G, ground="viscous", sim=sim)
    assert set(out.status) <= {"ok", "not_steady", "unstable"}
    assert "unstable" in out.status
    assert np.isnan(out.power[out.status == "unstable"]).all()
    good = evaluate(G[:1], ground="viscous", sim=FAST)
    ok = out.status != "unstable"
    if ok.any():
        assert np.isfinite(out.power[ok]).all()
    assert good.status[0] == "ok"


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_contact_friction_acts_as_the_viscous_law(friction):
    """One contact per link, below its centre, in the link frame: friction / slip = -c_t, -c_n
    (and -c_rot about the normal when sliding), the cone never binding."""
    robot = Robot(friction=friction)
    model = compile_model(scene(robot, ground="contact"))
    data = mujoco.MjData(model)
    data.qpos[3:] = np.radians([20, -30, 40, -10, 25])  # a bent chain
    data.qvel[:3] = [0.3, 0.7, 0.2]
    model.actuator_gainprm[:] = 0.0
    model.actuator_biasprm[:] = 0.0
    mujoco.mj_forward(model, data)
    assert data.ncon == robot.n_links
    dim = 4 if friction == "sliding" else 3
    assert all(c.dim == dim for c in data.contact[: data.ncon])
    links = np.array([model.geom_bodyid[c.geom2] for c in data.contact[: data.ncon]])
    np.testing.assert_allclose(data.contact.pos[:, :2], data.xpos[links, :2], atol=1e-12)
    axes = data.xmat[links].reshape(-1, 3, 3)[:, :, 0]  # link axis in the world
    np.testing.assert_allclose(np.abs((data.contact.frame[:, 3:6] * axes).sum(1)), 1.0, atol=1e-12)
    f = data.efc_force.reshape(-1, dim)
    v = data.efc_vel.reshape(-1, dim)
    np.testing.assert_allclose(-f[:, 1] / v[:, 1], robot.c_t, rtol=1e-3)
    np.testing.assert_allclose(-f[:, 2] / v[:, 2], robot.c_n, rtol=1e-3)
    if friction == "sliding":  # eq. 5: c_n J / m about the link centre
        np.testing.assert_allclose(-f[:, 3] / v[:, 3], robot.c_n * robot.inertia / robot.mass,
                                   rtol=1e-3)
    # the friction cone never binds: friction is far inside mu * normal force
    assert np.all(np.abs(f[:, 1:]).max(1) < 1e-3 * model.pair_friction[0, 0] * f[:, 0])
    # ...so the solver's cost is quadratic: one Newton iteration from the unconstrained
    # acceleration solves it (why the model runs without the solver's warm start), and
    # a warm-started solve lands on the same forces.
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_WARMSTART
    assert data.solver_niter[0] <= 1
    cold = data.efc_force.copy()
    model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_WARMSTART)
    data.qacc_warmstart[:] = data.qacc * 1.01
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.efc_force, cold, rtol=1e-9, atol=1e-12 * np.abs(cold).max())


def test_calibration_does_not_depend_on_the_pose():
    """MuJoCo's regulariser uses the reference-pose body weights, so one calibration holds."""
    robot = Robot()
    b = calibrate_friction_damping(robot)
    assert b.shape == (6,) and np.all(b > 0)
    np.testing.assert_allclose(b, b[::-1])  # the chain is symmetric end to end


@pytest.mark.parametrize("ground", ["contact", "viscous"])
@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_committed_models_equal_the_builder_output(ground, friction):
    robot = Robot(friction=friction)
    path = default_model_path(robot, ground)
    assert path.read_text() == model_xml(robot, ground), "run scripts/export_models.py"
    model = mujoco.MjModel.from_xml_path(str(path))
    np.testing.assert_allclose(model.body_inertia[1:, 2], robot.inertia)  # J = m l^2 / 3
    np.testing.assert_allclose(model.body_mass[1:], robot.mass)


@pytest.mark.parametrize("ground", ["contact", "viscous"])
def test_random_controls_raise_no_simulator_warning(ground):
    model = mujoco.MjModel.from_xml_path(str(default_model_path(Robot(), ground)))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(500):
        data.ctrl[:] = rng.normal(scale=0.5, size=model.nu)
        mujoco.mj_step(model, data)
    assert all(w.number == 0 for w in data.warning)


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_viscous_trajectories_match_analytic_link_angles_and_com(friction):
    """Step by step over 2 s: link angles and CoM of MuJoCo (viscous) and eq. 4 agree."""
    from mujoco import rollout

    from snakemj.engine import analytic_backend, mujoco_backend
    from snakemj.physics.analytic import closed_loop_rhs, rk4_step, split_state
    from snakemj.physics.gait import reference_slopes
    from snakemj.params import Controller

    robot, controller, dt, steps = Robot(friction=friction), Controller(), 1e-3, 2000
    G = gait_array((40, 70, 3.0))
    y, _ = analytic_backend.warm_start(G, robot)
    model = mujoco_backend.compiled_model(robot, "viscous", controller, "RK4")
    model = __import__("copy").copy(model)
    model.opt.timestep = dt
    lay = mujoco_backend.Layout(model, robot.n_links)
    state = mujoco_backend.initial_mujoco_state(model, y, G, robot)
    _, slope, slope_dot = reference_slopes(G, dt, first=0, steps=steps, n_links=robot.n_links)
    ctrl = lay.controls(slope, slope_dot)
    _, sd = rollout.rollout(model, mujoco.MjData(model), state, ctrl)
    theta_mj = sd[0, :, lay.yaw][:, None] + np.concatenate(
        [np.zeros((steps, 1)), np.cumsum(sd[0][:, lay.phi], axis=1)], axis=1)
    com_mj = sd[0][:, lay.com]
    tt = np.zeros(1)
    theta_an, com_an = [], []
    for _ in range(steps):
        theta, w, _, _ = split_state(y, robot.n_links)
        theta_an.append(theta[0].copy())
        com_an.append(w[0].copy())
        y, _ = rk4_step(lambda a, b: closed_loop_rhs(a, b, G, robot, controller), tt, y,
                        np.full(1, dt))
        tt = tt + dt
    assert np.abs(np.array(theta_an) - theta_mj).max() < 1e-6  # rad
    assert np.abs(np.array(com_an) - com_mj).max() < 1e-6  # m, over ~8 m travelled
    assert np.hypot(*(com_mj[-1] - com_mj[0])) > 5.0


def test_model_copies_are_reused_per_thread_with_each_gaits_step():
    import threading

    base = mujoco_backend.compiled_model(Robot(), "viscous", Controller(), "RK4")
    base_step = base.opt.timestep
    first = mujoco_backend._models_with_steps(base, np.array([1e-3, 1.5e-3, 1.75e-3]))
    again = mujoco_backend._models_with_steps(base, np.array([1.2e-3, 1.4e-3]))
    assert [m.opt.timestep for m in again] == [1.2e-3, 1.4e-3]
    assert all(a is b for a, b in zip(again, first))  # reused, not copied again
    assert all(m is not base for m in first) and base.opt.timestep == base_step
    other = []
    thread = threading.Thread(target=lambda: other.extend(
        mujoco_backend._models_with_steps(base, np.array([1e-3]))))
    thread.start()
    thread.join()
    assert other[0] is not first[0]  # another thread never shares a copy


def test_sensor_column_views_equal_the_gathered_columns_bit_for_bit():
    # The reduction reads sensor columns through slices (views) where they are evenly
    # spaced; the friction power, summed by einsum over those views, must equal the sum
    # over gathered copies to the last bit, or stored results would silently change.
    base = mujoco_backend.compiled_model(Robot(), "viscous", Controller(), "RK4")
    lay = mujoco_backend.Layout(base, Robot().n_links)
    sd = np.random.default_rng(0).standard_normal((7, 33, base.nsensordata))
    for idx in (lay.kp_torque, lay.kd_torque, lay.phi_dot, lay.friction_frc, lay.friction_vel):
        view = mujoco_backend._view(idx)
        assert isinstance(view, slice)
        assert np.array_equal(sd[:, :, view], sd[:, :, idx])
    frc, vel = mujoco_backend._view(lay.friction_frc), mujoco_backend._view(lay.friction_vel)
    gathered = -(sd[:, :, lay.friction_frc] * sd[:, :, lay.friction_vel]).sum(-1)
    assert np.array_equal(-np.einsum("bki,bki->bk", sd[:, :, frc], sd[:, :, vel]), gathered)
    uneven = np.array([1, 2, 4])
    assert mujoco_backend._view(uneven) is uneven
