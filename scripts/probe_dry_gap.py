"""Why MuJoCo's ``coulomb`` ground and the analytic dry model differ in speed on fast gaits.

The validation's two worst rolling gaits (alpha 60 deg, beta 30 deg, omega 5 rad/s and
45 deg, 120 deg, 2.5 rad/s) and a control that agrees well (30 deg, 60 deg, 3 rad/s), default
six-link rolling robot. Each MuJoCo row changes one thing and is compared with the analytic
model under the PD loop (``evaluate(backend="analytic", ground="coulomb")``):

* the time step (MuJoCo's, and the analytic regularisation v_reg, which sets its step);
* the friction rows' regulariser (``DryContact.friction_regulariser``, through impratio);
* the chain's heights (``DryContact.own_heights``): a vertical slide on every link (the
  ground's setting) or on the root only, the chain rigid in height, whose weight is then
  shared among the contacts by their regularisers;
* the normal rows' regulariser R: MuJoCo clamps the impedance at 1e-4, so R is raised here by
  scaling the link bodies' ``body_invweight0`` (from which MuJoCo forms R) by ``R x``, with the
  pairs' direct ``solref`` and ``impratio`` scaled alike, so that the normal spring-damper and
  the friction rows' regulariser stay as they are and only the coupling of the normal force to
  the slip (the "push", mu b v / (m g R) of the weight) shrinks;
* the friction damping b (``DryContact.friction_damping``; b dt < 2.8 for RK4).

Two measurements explain the rows: (1) on MuJoCo's orbit each link's friction force is read
from the solver (``efc_force``) with its slip (``efc_vel``) and its constraint-space
acceleration J qacc, and compared with the elliptic law at the slip and at the slip 1/b ahead,
v + J qacc / b; (2) the analytic perfect-tracking model is run with each link's normal force
N_i(t) as MuJoCo has it on its orbit (interpolated over the half cycle; N is mirror-invariant),
instead of m g, which shows what a weight shift alone does to speed and power.

Usage: ``python scripts/probe_dry_gap.py [--out DIR]``; writes ``dry_gap.{md,json}`` to
``renders/benchmarks/`` (one thread, about 4 minutes of CPU).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import json
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from snakemj.engine import analytic_backend, coulomb_backend, dry_orbit, mujoco_backend
from snakemj.engine.analytic_backend import step_plan
from snakemj.engine.evaluate import evaluate
from snakemj.model.dry import DryContact
from snakemj.model.mjcf import compile_model, scene
from snakemj.params import GRAVITY, Controller, Gait, Robot, Simulation
from snakemj.physics import coulomb
from snakemj.physics.gait import reference_slopes

GAITS_DEG = ((60.0, 30.0, 5.0), (45.0, 120.0, 2.5), (30.0, 60.0, 3.0))
ROBOT = Robot(friction="rolling")


def dry_model(robot: Robot, controller: Controller, integrator: str, dry: DryContact,
              r_scale: float) -> mujoco.MjModel:
    """The coulomb model with ``dry``, its normal regulariser R scaled by ``r_scale``."""
    model = compile_model(scene(robot, ground="coulomb", controller=controller,
                                integrator=integrator, dry=dry))
    model.body_invweight0[1:] *= r_scale  # R = (1 - d) / d * invweight0 on every row
    model.pair_solref[:] *= r_scale  # the normal rows act as solref / R: unchanged
    model.opt.impratio *= r_scale  # the friction rows' R / impratio: unchanged
    return model


@contextlib.contextmanager
def mujoco_settings(dry: DryContact, r_scale: float):
    """Make the MuJoCo backend use :func:`dry_model` for the coulomb ground."""
    original = mujoco_backend.compiled_model

    def compiled(robot, ground, controller, integrator):
        if ground != "coulomb":
            return original(robot, ground, controller, integrator)
        return dry_model(robot, controller, integrator, dry, r_scale)

    mujoco_backend.compiled_model = compiled
    try:
        yield
    finally:
        mujoco_backend.compiled_model = original


def run_mujoco(G, dry: DryContact, r_scale: float, timestep: float):
    """MuJoCo's coulomb ground with ``dry`` and R x ``r_scale``: its Evaluation and CPU s."""
    with mujoco_settings(dry, r_scale):
        t = time.process_time()
        e = evaluate(G, ROBOT, backend="mujoco", ground="coulomb",
                     sim=Simulation(timestep=timestep), nthread=1)
        return e, time.process_time() - t


def orbit_samples(gait: np.ndarray, dry: DryContact, r_scale: float) -> dict:
    """One half cycle on MuJoCo's orbit (after the settling): per step and contact, the
    normal force, friction force, slip and J qacc in the contact frame."""
    G, sim = gait[None, :], Simulation()
    base = dry_model(ROBOT, Controller(), sim.integrator, dry, r_scale)
    dt, half, settle = step_plan(G, sim, np.full(1, sim.timestep))
    model = copy.copy(base)
    model.opt.timestep = dt[0]
    lay = mujoco_backend.Layout(base, ROBOT.n_links)
    state = mujoco_backend.initial_mujoco_state(base, analytic_backend.cold_start(G, ROBOT), G,
                                                ROBOT)
    state = dry_orbit.orbit_states([model], [mujoco.MjData(base)], rollout.Rollout(nthread=0),
                                   lay, G, dt, half, state, rtol=sim.steady_rtol,
                                   lever=ROBOT.half_length)
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state[0], mujoco_backend.STATE_SPEC)
    steps = int(settle[0] + half[0])
    _, slope, slope_dot = reference_slopes(G, dt, first=0, steps=steps, n_links=ROBOT.n_links)
    ctrl = lay.controls(slope[0], slope_dot[0])
    first = model.body("link0").id
    t, rows = [], []
    for k in range(steps):
        data.ctrl[:] = ctrl[k]
        mujoco.mj_forward(model, data)
        if k >= settle[0]:
            acc = np.zeros(data.nefc)
            mujoco.mj_mulJacVec(model, data, acc, data.qacc)
            con = sorted(data.contact[:data.ncon], key=lambda c: model.geom_bodyid[c.geom2])
            assert [model.geom_bodyid[c.geom2] - first for c in con] == list(range(ROBOT.n_links))
            a = np.array([c.efc_address for c in con])
            rows.append(np.stack([data.efc_force[a], data.efc_force[a + 1], data.efc_force[a + 2],
                                  data.efc_vel[a + 1], data.efc_vel[a + 2], acc[a + 1],
                                  acc[a + 2]], -1))
            t.append(data.time)
        mujoco.mj_step(model, data)
    r = np.array(rows)
    return {"t": np.array(t), "N": r[..., 0], "f": r[..., 1:3], "v": r[..., 3:5],
            "a": r[..., 5:7], "half": np.pi / gait[2], "b": dry.friction_damping}


def law(u: np.ndarray, N: np.ndarray) -> np.ndarray:
    """The elliptic law (rolling, contact frame: first tangent along the link)."""
    return coulomb.elliptic_friction(u, np.array([ROBOT.mu_t, ROBOT.mu_n]), N, 0.0)


def force_errors(s: dict) -> dict:
    """Mean and 95th percentile of |f - law| / (mu_max N) at v and at v + J qacc / b."""
    scale = max(ROBOT.mu_t, ROBOT.mu_n) * s["N"]
    now = np.linalg.norm(s["f"] - law(s["v"], s["N"]), axis=-1) / scale
    ahead = np.linalg.norm(s["f"] - law(s["v"] + s["a"] / s["b"], s["N"]), axis=-1) / scale
    return {"law_at_v_mean": float(now.mean()), "law_at_v_p95": float(np.percentile(now, 95)),
            "law_ahead_mean": float(ahead.mean()), "law_ahead_max": float(ahead.max())}


def kinematic_with_normals(gait: np.ndarray, s: dict) -> dict:
    """The analytic perfect-tracking model with MuJoCo's N_i(t) in place of m g."""
    t0, half = s["t"][0], s["half"]
    grid = np.concatenate([s["t"] - t0, [half]])
    table = np.vstack([s["N"], s["N"][:1]])  # periodic over the half cycle
    now: dict = {"t": None}
    base_fc, base_rhs = coulomb.friction_coefficients, coulomb.kinematic_rhs

    def normals(t):
        phase = (np.atleast_1d(np.asarray(t, dtype=float)) - t0) % half
        return np.stack([np.interp(phase, grid, table[:, i]) for i in range(table.shape[1])], -1)

    def friction_coefficients(robot):
        mu_t, mu_n, mu_r, weight = base_fc(robot)
        return (mu_t, mu_n, mu_r, weight) if now["t"] is None else (mu_t, mu_n, mu_r,
                                                                     normals(now["t"]))

    def kinematic_rhs(t, z, gaits, robot, v_reg=coulomb.V_REG):
        now["t"] = t
        try:
            return base_rhs(t, z, gaits, robot, v_reg)
        finally:
            now["t"] = None

    coulomb.friction_coefficients, coulomb.kinematic_rhs = friction_coefficients, kinematic_rhs
    try:
        return coulomb_backend.simulate_kinematic(gait[None, :], ROBOT, Simulation())
    finally:
        coulomb.friction_coefficients, coulomb.kinematic_rhs = base_fc, base_rhs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("renders/benchmarks"))
    args = parser.parse_args()
    G = np.array([Gait.from_degrees(*g).as_array() for g in GAITS_DEG])
    started, cpu = time.time(), time.process_time()

    ref = evaluate(G, ROBOT, backend="analytic", ground="coulomb", sim=Simulation(), nthread=1)
    rows = []

    def add(label, power, speed, status, cpu=None):
        rows.append({"case": label, "power": [float(x) for x in power],
                     "speed": [float(x) for x in speed], "status": [str(x) for x in status],
                     "dP": [float(x) for x in power / ref.power - 1],
                     "dv": [float(x) for x in speed / ref.speed - 1], "cpu_s": cpu})
        print(f"{label:52s}", np.round(100 * (speed / ref.speed - 1), 2),
              np.round(100 * (power / ref.power - 1), 2), flush=True)

    add("analytic, PD loop (the reference)", ref.power, ref.speed, ref.status)
    kin = evaluate(G, ROBOT, backend="kinematic", ground="coulomb", sim=Simulation())
    add("analytic, perfect tracking", kin.power, kin.speed, kin.status)
    fine = coulomb_backend.simulate_kinematic(G, ROBOT, Simulation(), v_reg=3.0e-4)
    add("analytic, perfect tracking, v_reg 3e-4 m/s (step / 3.3)", fine["power"], fine["speed"],
        np.where(fine["steady"], "ok", "not_steady"))
    one_slide = DryContact(own_heights=False)
    cases = [
        ("MuJoCo, default (own heights, b 1400 /s, dt 1.75 ms)", DryContact(), 1.0, 1.75e-3),
        ("MuJoCo, dt 0.4375 ms", DryContact(), 1.0, 0.4375e-3),
        ("MuJoCo, friction regulariser 1e-4 /kg (x 1/10)",
         DryContact(friction_regulariser=1.0e-4), 1.0, 1.75e-3),
        ("MuJoCo, R x30", DryContact(), 30.0, 1.75e-3),
        ("MuJoCo, b 1000 /s", DryContact(friction_damping=1000.0), 1.0, 1.75e-3),
        ("MuJoCo, b 3000 /s, dt 0.5 ms", DryContact(friction_damping=3000.0), 1.0, 0.5e-3),
        ("MuJoCo, b 10000 /s, dt 0.2 ms", DryContact(friction_damping=1.0e4), 1.0, 0.2e-3),
        ("MuJoCo, one vertical slide", one_slide, 1.0, 1.75e-3),
        ("MuJoCo, one vertical slide, b 1000 /s",
         DryContact(own_heights=False, friction_damping=1000.0), 1.0, 1.75e-3),
        ("MuJoCo, one vertical slide, R x30", one_slide, 30.0, 1.75e-3),
    ]
    for label, dry, r_scale, dt in cases:
        e, cpu = run_mujoco(G, dry, r_scale, dt)
        add(label, e.power, e.speed, e.status, cpu)

    probes = []
    for gait, deg in zip(G, GAITS_DEG):
        entry = {"gait_deg": deg}
        for tag, dry, r_scale in (("default", DryContact(), 1.0), ("one slide", one_slide, 1.0)):
            s = orbit_samples(gait, dry, r_scale)
            weight = ROBOT.mass * GRAVITY
            entry[tag] = {
                "N_over_mg_min": float(s["N"].min() / weight),
                "N_over_mg_max": float(s["N"].max() / weight),
                "N_mean_per_link_over_mg": [float(x) for x in s["N"].mean(0) / weight],
                **force_errors(s),
            }
            # What MuJoCo's normal forces alone do to the perfect-tracking model.
            with_n = kinematic_with_normals(gait, s)
            i = len(probes)
            entry[tag]["kinematic_with_mujoco_N"] = {"power": float(with_n["power"][0]),
                                                     "speed": float(with_n["speed"][0])}
            entry[tag]["kinematic_with_mujoco_N_vs_kinematic"] = {
                "dP": float(with_n["power"][0] / kin.power[i] - 1),
                "dv": float(with_n["speed"][0] / kin.speed[i] - 1)}
            print(deg, tag, {k: v for k, v in entry[tag].items()
                             if k != "N_mean_per_link_over_mg"}, flush=True)
        probes.append(entry)

    result = {"robot": dataclasses.asdict(ROBOT), "gaits_deg": GAITS_DEG, "rows": rows,
              "orbit_probes": probes, "mujoco": mujoco.__version__,
              "wall_s": time.time() - started, "cpu_s": time.process_time() - cpu}
    if str(args.out) != "-":  # "-": print only
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "dry_gap.json").write_text(json.dumps(result, indent=1) + "\n")
        (args.out / "dry_gap.md").write_text(markdown(result))
        print(f"wrote {args.out}/dry_gap.{{md,json}}")
    else:
        print(markdown(result))
    print(f"{result['wall_s']:.0f} s ({result['cpu_s']:.0f} s CPU)")


def markdown(r: dict) -> str:
    names = [f"{a:g}/{b:g}/{w:g}" for a, b, w in r["gaits_deg"]]
    lines = [
        "# The dry ground's speed gap: MuJoCo against the analytic model",
        "",
        ("Default six-link rolling robot (mu_t 0.11, mu_n 0.20); gaits alpha deg / beta deg / "
         "omega rad/s. dv, dP: speed and power relative to the analytic model under the PD loop "
         "(first row), in %. R x: the normal rows' regulariser scaled (MuJoCo's impedance floor "
         "of 1e-4 bypassed through body_invweight0, normal spring-damper and friction rows' "
         "regulariser unchanged); b: friction damping; one vertical slide: the chain rigid in "
         "height (DryContact(own_heights=False))."),
        "",
        "| case | " + " | ".join(f"dv {n}" for n in names) + " | "
        + " | ".join(f"dP {n}" for n in names) + " | CPU s |",
        "|---|" + "---|" * (2 * len(names) + 1),
    ]
    for row in r["rows"]:
        cpu = "" if row["cpu_s"] is None else f"{row['cpu_s']:.1f}"
        lines.append(f"| {row['case']} | " + " | ".join(f"{100 * x:+.2f}" for x in row["dv"])
                     + " | " + " | ".join(f"{100 * x:+.2f}" for x in row["dP"]) + f" | {cpu} |")
    lines += [
        "",
        ("On MuJoCo's orbit (one half cycle, after settling): normal forces, the friction force "
         "against the elliptic law at the slip v and at v + J qacc / b (|f - law| / (mu_max N)), "
         "and the analytic perfect-tracking model run with MuJoCo's N_i(t) instead of m g "
         "(relative to the same model with m g, in %)."),
        "",
        ("| gait | MuJoCo heights | N / mg min..max | law(v): mean, p95 | law(v + a/b): mean, max "
         "| dv with MuJoCo's N | dP with MuJoCo's N |"),
        "|---|---|---|---|---|---|---|",
    ]
    for p, n in zip(r["orbit_probes"], names):
        for tag in ("default", "one slide"):
            q = p[tag]
            d = q.get("kinematic_with_mujoco_N_vs_kinematic")
            shift = (f"| {100 * d['dv']:+.2f} | {100 * d['dP']:+.2f} |" if d else "| | |")
            lines.append(
                f"| {n} | {tag} | {q['N_over_mg_min']:.4f}..{q['N_over_mg_max']:.4f} "
                f"| {q['law_at_v_mean']:.4f}, {q['law_at_v_p95']:.4f} "
                f"| {q['law_ahead_mean']:.1e}, {q['law_ahead_max']:.1e} " + shift)
    lines += ["", (f"MuJoCo {r['mujoco']}; one thread; {r['cpu_s']:.0f} s CPU, "
                   f"{r['wall_s']:.0f} s wall (on a shared machine)."), ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
