"""Why MuJoCo's ``coulomb`` ground moved slower than the analytic Coulomb model, and what removes it.

On a slipping contact MuJoCo's friction force is the elliptic law taken at u + J q'' / b
(b the friction damping), J q'' the solver's acceleration of the friction row. The slip's
true rate of change is J q'' + J' q', so the law acts on u + u' / b - J' q' / b: the slip a
time 1/b ahead (a time shift) less a bias J' q' / b, the part of the contact point's
acceleration that the joints' rates make alone. The probe measures both halves:

1. **On MuJoCo's orbit** (the ground with b = 1400 /s, alpha 70 deg, beta 100 deg,
   omega 5 rad/s, rolling): per step and contact, the friction force against the law at
   u + J q'' / b; J' q' measured as the central difference of the contact-frame slip less
   J q''; and that J' q' split into the centripetal acceleration of the link centre
   relative to the root, c_i = sum_j (N_ij - N_0j) theta_j'^2 e_j (eq. 11's N), seen in the
   contact frame, and the contact frame's own turning, theta_i' (u_n, -u_t).
2. **The perfect-tracking model given the bias**: the analytic model
   (``evaluate(backend="kinematic", ground="coulomb")``) with each link's slip replaced by
   u - c / b (the centripetal part), or by u - J' q' / b (with the frame's turning),
   against MuJoCo at the same b, over a seeded Sobol sample of the search space, both
   friction cases; and MuJoCo at b = 1400 /s, 1e4 /s, 1e5 /s and the ground's default
   against the plain model. "Moving": faster than 0.01 m/s.

Usage: ``python scripts/probe_coulomb_gap.py [--gaits 64] [--seed 0] [--out DIR]``; writes
``coulomb_gap.{md,json}`` to ``renders/benchmarks/`` (one thread, a few minutes of CPU).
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
from scipy.stats import qmc

from snakemj.engine import coulomb_backend, mujoco_coulomb_orbit, mujoco_backend
from snakemj.engine.analytic_backend import step_plan
from snakemj.engine.evaluate import evaluate
from snakemj.engine.setup import Setup
from snakemj.model import coulomb as coulomb_ground
from snakemj.model.coulomb import CoulombContact
from snakemj.model.mjcf import compile_model, scene
from snakemj.params import FRICTION_CASES, Controller, Gait, Robot, SearchSpace, Simulation
from snakemj.physics import coulomb
from snakemj.physics.analytic import chain_matrices
from snakemj.physics.gait import reference_slopes

ORBIT_GAIT_DEG = (70.0, 100.0, 5.0)
MIN_SPEED = 0.01  # m/s, a gait that moves
# The ground before: b 1400 /s and friction rows near-hard (R_f 1e-3 /kg, its core speed).
FORMER = CoulombContact(friction_damping=1400.0, core_speed=4.24e-7, push=0.0285)
DAMPINGS = (1400.0, 1.0e4, 1.0e5)  # 1/s, besides the default


def sobol_gaits(count: int, seed: int) -> np.ndarray:
    """(count, 3) gaits of a scrambled Sobol sequence over the search space (rad, rad, rad/s)."""
    space = SearchSpace()
    lo, hi = np.asarray(space.lower), np.asarray(space.upper)
    return lo + qmc.Sobol(3, scramble=True, seed=seed).random(count) * (hi - lo)


def tuned_model(robot: Robot, contact: CoulombContact, integrator: str = "RK4",
                controller: Controller | None = None) -> mujoco.MjModel:
    """The coulomb model with ``contact``, regularised as the backend's; the ground's servo
    (its Setup's gains) unless ``controller`` is given."""
    if controller is None:
        controller = Setup(robot=robot, ground="coulomb").controller
    model = compile_model(scene(robot, ground="coulomb", controller=controller,
                                integrator=integrator, coulomb=contact))
    coulomb_ground.regularise(model, robot, contact)
    return model


@contextlib.contextmanager
def mujoco_settings(contact: CoulombContact):
    """Make the MuJoCo backend use ``contact`` on the coulomb ground."""
    original = mujoco_backend.compiled_model

    def compiled(robot, ground, controller, integrator):
        if ground != "coulomb":
            return original(robot, ground, controller, integrator)
        return tuned_model(robot, contact, integrator, controller)

    mujoco_backend.compiled_model = compiled
    try:
        yield
    finally:
        mujoco_backend.compiled_model = original


def centripetal(theta: np.ndarray, rate: np.ndarray, robot: Robot) -> tuple[np.ndarray, ...]:
    """(x, y) of each link centre's acceleration at q'' = 0 in MuJoCo's coordinates, m/s^2.

    The root is link 0's centre (slides x, y): c_i = sum_j (N_ij - N_0j) theta_j'^2 e_j.
    """
    N = chain_matrices(robot).N
    A = N - N[:1]
    squares = rate * rate
    return (np.cos(theta) * squares) @ A.T, (np.sin(theta) * squares) @ A.T


@contextlib.contextmanager
def biased_law(b: float, frame: bool):
    """The analytic law on the slip u - c / b (and the frame's turning with ``frame``)."""
    base = coulomb.link_friction

    def link_friction(theta, x_dot, y_dot, rate, robot, v_reg, sincos=None):
        cx, cy = centripetal(theta, rate, robot)
        if frame:
            cx, cy = cx + rate * y_dot, cy - rate * x_dot
        return base(theta, x_dot - cx / b, y_dot - cy / b, rate, robot, v_reg, sincos)

    coulomb.link_friction = link_friction
    try:
        yield
    finally:
        coulomb.link_friction = base


def orbit_rows(gait: np.ndarray, robot: Robot, contact: CoulombContact) -> dict:
    """One half cycle on MuJoCo's orbit: per step and contact (contact frame, tangents only),
    the friction force, slip u, J q'', and c and the frame term in the contact frame."""
    G, sim = gait[None, :], Simulation()
    base = tuned_model(robot, contact)
    dt, half, _ = step_plan(G, sim, np.array([Setup(robot=robot, ground="coulomb")
                                              .make_backend().max_step()]))
    model = copy.copy(base)
    model.opt.timestep = dt[0]
    lay = mujoco_backend.Layout(base, robot.n_links)
    y0, jac = coulomb_backend.orbit_guess(G, robot)
    state = mujoco_backend.initial_mujoco_state(base, y0, G, robot)
    state = mujoco_coulomb_orbit.orbit_states([model], [mujoco.MjData(base)], rollout.Rollout(nthread=0), lay, G, dt, half, state, rtol=sim.steady_rtol, lever=robot.half_length,
        inverse_jacobian=jac)
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state[0], mujoco_backend.STATE_SPEC)
    steps = int(half[0]) + 2
    _, slope, slope_dot = reference_slopes(G, dt, first=0, steps=steps, n_links=robot.n_links)
    ctrl = lay.controls(slope[0], slope_dot[0])
    first = model.body("link0").id
    rows = []
    for k in range(steps):
        data.ctrl[:] = ctrl[k]
        mujoco.mj_forward(model, data)
        acc = np.zeros(data.nefc)
        mujoco.mj_mulJacVec(model, data, acc, data.qacc)
        con = sorted(data.contact[:data.ncon], key=lambda c: model.geom_bodyid[c.geom2])
        a = np.array([c.efc_address for c in con])
        frames = np.array([np.asarray(c.frame).reshape(3, 3)[1:, :2] for c in con])
        xmat = data.xmat[first:first + robot.n_links].reshape(-1, 3, 3)
        theta = np.arctan2(xmat[:, 1, 0], xmat[:, 0, 0])
        rate = data.cvel[first:first + robot.n_links, 2]
        cx, cy = centripetal(theta[None], rate[None], robot)
        c_frame = np.einsum("ikj,ij->ik", frames, np.stack([cx[0], cy[0]], -1))
        u = np.stack([data.efc_vel[a + 1], data.efc_vel[a + 2]], -1)
        turn = rate[:, None] * np.stack([u[:, 1], -u[:, 0]], -1)
        rows.append({"N": data.efc_force[a], "f": np.stack([data.efc_force[a + 1],
                                                            data.efc_force[a + 2]], -1),
                     "u": u, "Jqdd": np.stack([acc[a + 1], acc[a + 2]], -1), "c": c_frame,
                     "turn": turn})
        mujoco.mj_step(model, data)
    out = {key: np.array([r[key] for r in rows]) for key in rows[0]}
    out["dt"], out["b"] = float(dt[0]), contact.friction_damping
    return out


def orbit_measurement(robot: Robot) -> dict:
    """Force against the law at u + J q'' / b, and J' q' against its two parts."""
    s = orbit_rows(Gait.from_degrees(*ORBIT_GAIT_DEG).as_array(), robot, FORMER)
    mu = np.array([robot.mu_t, robot.mu_n])
    inner = slice(1, -1)
    N, f, u, Jqdd = s["N"][inner], s["f"][inner], s["u"][inner], s["Jqdd"][inner]
    law = coulomb.elliptic_friction(u + Jqdd / s["b"], mu, N, 0.0)
    slipping = np.linalg.norm(u, axis=-1) > 1e-3
    scale = mu.max() * N
    jdot = (s["u"][2:] - s["u"][:-2]) / (2.0 * s["dt"]) - Jqdd
    parts = s["c"][inner] + s["turn"][inner]
    size = np.linalg.norm(jdot, axis=-1)
    return {
        "gait_deg": ORBIT_GAIT_DEG, "friction": robot.friction, "b": s["b"],
        "law_ahead_max": float((np.linalg.norm(f - law, axis=-1) / scale)[slipping].max()),
        "jdot_rms": float(np.sqrt((size ** 2).mean())),
        "jdot_minus_parts_rms": float(np.sqrt((np.linalg.norm(jdot - parts, axis=-1)
                                               ** 2).mean())),
        "centripetal_rms": float(np.sqrt((np.linalg.norm(s["c"][inner], axis=-1) ** 2).mean())),
        "turn_rms": float(np.sqrt((np.linalg.norm(s["turn"][inner], axis=-1) ** 2).mean())),
        "slip_rms": float(np.sqrt((np.linalg.norm(u, axis=-1) ** 2).mean())),
    }


def gap(e_speed, e_power, ref_speed, ref_power) -> dict:
    """Worst and median |relative difference| over the moving gaits."""
    moving = np.abs(ref_speed) > MIN_SPEED
    dv = np.abs(e_speed / ref_speed - 1.0)[moving]
    dp = np.abs(e_power / ref_power - 1.0)[moving]
    return {"speed_max": float(dv.max()), "speed_median": float(np.median(dv)),
            "power_max": float(dp.max()), "moving": int(moving.sum())}


def sample_rows(G: np.ndarray, log) -> list[dict]:
    """MuJoCo at each friction damping against the plain and the biased analytic model."""
    rows = []
    settings = [("former ground (b 1400 /s, near-hard stick)", FORMER)] + [
        (f"b {b:g} /s", dataclasses.replace(CoulombContact(), friction_damping=b)) for b in DAMPINGS
    ] + [("default (b 1e6 /s)", CoulombContact())]
    for friction in FRICTION_CASES:
        robot = Robot(friction=friction)
        plain = evaluate(G, robot, backend="kinematic", ground="coulomb")
        for label, contact in settings:
            with mujoco_settings(contact):
                mj = evaluate(G, robot, ground="coulomb", nthread=1)
            row = {"friction": friction, "case": label, "b": contact.friction_damping,
                   "plain": gap(mj.speed, mj.power, plain.speed, plain.power)}
            for tag, frame in (("centripetal", False), ("with frame", True)):
                with biased_law(contact.friction_damping, frame):
                    biased = evaluate(G, robot, backend="kinematic", ground="coulomb")
                row[tag] = gap(mj.speed, mj.power, biased.speed, biased.power)
            rows.append(row)
            log(f"{friction} {label}: {row}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gaits", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("renders/benchmarks"))
    args = parser.parse_args()
    started, cpu = time.time(), time.process_time()
    log = lambda msg: print(msg, flush=True)  # noqa: E731
    orbit = orbit_measurement(Robot(friction="rolling"))
    log(f"orbit: {orbit}")
    rows = sample_rows(sobol_gaits(args.gaits, args.seed), log)
    result = {"orbit": orbit, "rows": rows, "gaits": args.gaits, "seed": args.seed,
              "min_speed": MIN_SPEED, "mujoco": mujoco.__version__,
              "wall_s": time.time() - started, "cpu_s": time.process_time() - cpu}
    if str(args.out) != "-":  # "-": print only
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "coulomb_gap.json").write_text(json.dumps(result, indent=1) + "\n")
        (args.out / "coulomb_gap.md").write_text(markdown(result))
        print(f"wrote {args.out}/coulomb_gap.{{md,json}}")
    print(markdown(result))


def markdown(r: dict) -> str:
    o = r["orbit"]
    a, b, w = o["gait_deg"]
    lines = [
        "# The coulomb ground's speed gap: MuJoCo against the analytic model", "",
        (f"On MuJoCo's orbit ({o['friction']}, alpha {a:g} deg, beta {b:g} deg, omega {w:g} "
         f"rad/s, b {o['b']:g} /s, one half cycle): a slipping contact's friction force is the "
         f"elliptic law at u + J q'' / b within {o['law_ahead_max']:.1e} of mu_max N. J' q' "
         f"(the slip's central difference less J q'') is {o['jdot_rms']:.1f} m/s^2 rms; the "
         f"centripetal acceleration of the link centres relative to the root, in the contact "
         f"frame, is {o['centripetal_rms']:.1f} m/s^2 rms and the frame's turning "
         f"theta' (u_n, -u_t) {o['turn_rms']:.1f} m/s^2 rms (the slip: {o['slip_rms']:.2f} m/s "
         f"rms); J' q' less the two is {o['jdot_minus_parts_rms']:.1e} m/s^2 rms."), "",
        (f"{r['gaits']} Sobol gaits (seed {r['seed']}) of the search space, each friction case, "
         f"default six-link robot; over the moving gaits (faster than {r['min_speed']:g} m/s) "
         "the worst and median |relative difference| of MuJoCo's speed, and the worst of its "
         "power, against the perfect-tracking model: plain, given the slip bias c / b "
         "(centripetal), and given J' q' / b (with the frame's turning), in %."), "",
        ("| friction | MuJoCo ground | moving | plain dv max | plain dv median | plain dP max "
         "| centripetal dv max | centripetal dv median | with frame dv max "
         "| with frame dv median |"),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        p, c, f = row["plain"], row["centripetal"], row["with frame"]
        lines.append(
            f"| {row['friction']} | {row['case']} | {p['moving']} | {100 * p['speed_max']:.2f} "
            f"| {100 * p['speed_median']:.3f} | {100 * p['power_max']:.2f} "
            f"| {100 * c['speed_max']:.2f} | {100 * c['speed_median']:.3f} "
            f"| {100 * f['speed_max']:.2f} | {100 * f['speed_median']:.3f} |")
    lines += ["", (f"MuJoCo {r['mujoco']}; one thread; {r['cpu_s']:.0f} s CPU, "
                   f"{r['wall_s']:.0f} s wall (on a shared machine)."), ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
