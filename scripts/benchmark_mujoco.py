"""The MuJoCo engine on each ground, 1 and 2 threads, against the bare step loop and Python's.

Rows (per gait, n = 6 snake, default Robot and Controller, on the viscous and contact grounds):

* ``engine 1 thread`` / ``engine 2 threads``: ``evaluate(backend="mujoco", nthread=1|2)``.
* ``bare mj_step``: ``mujoco.mj_step(nstep=N)`` on the engine's compiled model with the
  engine's time step and step count N (constant ctrl; the cost floor of MuJoCo).
* ``python loop``: mj_step with the reference slope set in ``ctrl`` and the sensors
  read in Python at every step (one gait at a time; power by the plain rectangle rule).

Each on the single-gait probes and on a seeded sample of the report's grid as one batch
(:class:`_bench_methods.Gaits`), with the errors against MuJoCo at TIGHT on the same ground
(``benchmark_tight.py``). The machine's own ceiling for 2 threads is measured before and
after, on each ground's model: the bare step loop in one process, then in two processes at
once (no shared state, no GIL); on a virtual machine whose two vCPUs do not get two cores'
worth when both are busy (CPU "steal"), that ratio, not 2, bounds any 2-thread speed-up.
``scripts/benchmark.py`` puts these rows in its table beside the analytic model's.

Usage: ``python scripts/benchmark_mujoco.py [--seed S] [--repeats N] [--quick] [--out DIR]``;
the results go to ``renders/benchmarks/benchmark_mujoco.{md,json}`` unless ``--out`` names
another folder.
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Callable

import mujoco
import numpy as np

import _bench as bench
import _bench_methods as methods
import benchmark_tight as tight
from _bench import Clock, EnginePlan
from _bench_methods import GROUNDS, OMEGAS, Gaits, Plan, Rows
from snakemj.engine import mujoco_backend
from snakemj.engine.evaluation import Evaluation
from snakemj.params import Robot, Simulation
from snakemj.physics.gait import reference_slopes


def python_loop(ground: str, plan: EnginePlan, steps: int, measured_end: int, halves: int,
                robot: Robot) -> tuple[np.ndarray, tuple[float, float]]:
    """One gait (plan of one) stepped from Python: set ctrl, mj_step, read sensors, every step.

    Returns:
        (2,) wall and CPU seconds of the loop; mean power (W, rectangle rule) and
        speed (m/s) over the engine's window of ``halves`` half cycles ending at step
        ``measured_end``: |CoM displacement| / time over whole cycles, or over one
        half twice its component along the mirror axis (the mean heading at its ends).
    """
    n = robot.n_links
    models, states = bench.plan_models(ground, plan, robot)
    model, g = models[0], plan.gaits
    dt, half = float(plan.dt[0]), int(plan.half[0])
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, states[0], mujoco_backend.STATE_SPEC)
    lay = mujoco_backend.Layout(model, n)
    avg = np.tril(np.ones((n, n - 1)), k=-1).mean(axis=0)
    k_start = measured_end - halves * half
    power, ends = 0.0, {}
    clock = Clock()
    for k in range(steps):
        # The reference and its slope every step, as a Python controller would.
        _, slope, slope_dot = reference_slopes(g, dt, first=k, steps=1, n_links=n)
        data.ctrl[:] = lay.controls(slope[0, 0], slope_dot[0, 0])
        mujoco.mj_step(model, data)
        s = data.sensordata  # consistent with the start of the step (time k dt)
        if k_start <= k < measured_end:
            power += float((s[lay.kp_torque] + s[lay.kd_torque]) @ s[lay.phi_dot])
        if k in (k_start, measured_end):
            ends[k] = (s[lay.com].copy(), float(s[lay.yaw] + avg @ s[lay.phi]))
    seconds = np.array(clock.read())
    span = halves * half * dt
    speed = math.nan
    if len(ends) == 2:
        (c0, h0), (c1, h1) = ends[k_start], ends[measured_end]
        if halves == 1:
            a = 0.5 * (h0 + h1)
            speed = abs(float((c1 - c0) @ [math.cos(a), math.sin(a)])) / span
        else:
            speed = float(np.hypot(*(c1 - c0))) / span
    return seconds, (power / (halves * half), speed)


def ceilings(plan: Plan) -> dict:
    """The 2-process ceiling on each ground's model (contact steps cost about twice as much)."""
    return {"viscous": bench.machine_ceiling(plan.ceiling_steps, ground="viscous"),
            "contact": bench.machine_ceiling(plan.ceiling_steps // 2, ground="contact")}


def engine_rows(ground: str, gaits: Gaits, plan: Plan, rows: Rows) -> dict:
    """The engine's rows on one ground, 1 and 2 threads; returns what the floor rows need."""
    probes, sample = gaits.probes, gaits.sample
    eng = {}
    for nthread in (1, 2):
        def run(G, nthread=nthread):
            return bench.recorded_evaluate(G, ground=ground, nthread=nthread)
        probe_t, probe_out = methods.probe_runs(lambda i: run(probes[i:i + 1]), plan)
        sample_t, sample_out = bench.per_gait(lambda: run(sample), len(sample))
        eng[nthread] = (probe_t, probe_out, sample_t, sample_out)
    probe_ev = Evaluation.concatenate([ev for ev, _ in eng[1][1]])
    sev, splan = eng[1][3]
    steps_sample = splan.steps(sev)
    values = (probe_ev.power, probe_ev.speed, sev.power, sev.speed)
    for nthread in (1, 2):
        probe_t, _, sample_t, _ = eng[nthread]
        rows.add(f"engine {nthread} thread{'s' if nthread > 1 else ''}", ground, probe_t,
                 sample_t, len(sample), values, ground, float(steps_sample.mean()), sev)
    return {
        "probe_ev": probe_ev, "probe_plans": [p for _, p in eng[1][1]], "sample_plan": splan,
        "steps_probe": np.concatenate([p.steps(ev) for ev, p in eng[1][1]]),
        "steps_sample": steps_sample,
        "speedup": {"sample": float(eng[1][2][0] / eng[2][2][0]),
                    "probes": (eng[1][0][:, 0] / eng[2][0][:, 0]).tolist()},
    }


def floor_rows(ground: str, eng: dict, gaits: Gaits, plan: Plan, rows: Rows,
               robot: Robot, sim: Simulation) -> dict:
    """The bare mj_step and Python-loop rows on one ground; returns the step figures."""
    probe_plans, splan = eng["probe_plans"], eng["sample_plan"]
    steps_probe, steps_sample, probe_ev = eng["steps_probe"], eng["steps_sample"], eng["probe_ev"]
    bare_probe = np.array([bench.repeat_inner(lambda: (bench.bare_steps(
        ground, probe_plans[i], steps_probe[i:i + 1], robot)[0], None), repeats=plan.repeats,
        cheap_s=plan.cheap_s)[0] for i in range(len(OMEGAS))])
    bare_sample = bench.bare_steps(ground, splan, steps_sample, robot)
    bare_us = 1e6 * bare_sample[:, 1].sum() / steps_sample.sum()
    rows.add("bare mj_step (floor)", ground, bare_probe, bare_sample.mean(axis=0),
             len(gaits.sample), None, ground, float(steps_sample.mean()))
    loop = []
    for i, p in enumerate(probe_plans):
        halves = int(round(2 * probe_ev.cycles[i]))
        end = int(p.settle[0] + halves * p.half[0])
        window = 1 if sim.window == "half" else 2
        loop.append(bench.repeat_inner(lambda: python_loop(ground, p, int(steps_probe[i]), end,
                                                           window, robot),
                                       repeats=plan.repeats, cheap_s=plan.cheap_s))
    loop_t = np.array([t for t, _ in loop])
    loop_us = 1e6 * loop_t[:, 1] / steps_probe
    # The loop runs single gaits only; its sample figure is its CPU cost per step
    # times the engine's steps on the sample.
    est = float(np.median(loop_us)) * 1e-6 * steps_sample.mean()
    rows.add("python loop (sample est.)", ground, loop_t, np.array([math.nan, est]), 0,
             ([o[0] for _, o in loop], [o[1] for _, o in loop], [], []), ground,
             float(steps_sample.mean()))
    for r in rows.rows:
        if r["ground"] == ground:
            per_step = r["cpu_s_per_gait_sample"] * 1e6 / r["steps_per_gait_sample"]
            r["cpu_us_per_step_sample"] = per_step
            r["overhead_vs_bare"] = per_step / bare_us
    return {
        "bare_us_per_step": bare_us, "python_loop_us_per_step": loop_us.tolist(),
        "engine_steps_probe": steps_probe.tolist(),
        "engine_dt_probe": [float(p.dt[0]) for p in probe_plans],
        "engine_dt_sample": {"min": float(splan.dt.min()), "median": float(np.median(splan.dt)),
                             "max": float(splan.dt.max())},
        "rollout_steps_sample": splan.rollout_steps,
        "estimated_steps_sample": int(steps_sample.sum()),
    }


def measure(gaits: Gaits, plan: Plan, rows: Rows, robot: Robot, sim: Simulation,
            log: Callable[[str], None]) -> tuple[dict, dict]:
    """The engine, bare-step and Python-loop rows on each ground: its speed-ups and steps."""
    speedup: dict[str, dict] = {}
    steps_info: dict[str, dict] = {}
    for ground in GROUNDS:
        log(f"mujoco {ground}: engine")
        eng = engine_rows(ground, gaits, plan, rows)
        speedup[ground] = eng["speedup"]
        log(f"mujoco {ground}: bare mj_step and python loop")
        steps_info[ground] = floor_rows(ground, eng, gaits, plan, rows, robot, sim)
    return speedup, steps_info


def notes(result: dict) -> list[str]:
    """The 2-process ceilings, the 2-thread speed-ups and the step figures, one line each."""
    lines = []
    ceiling = result.get("machine_ceiling", [])
    for g in ("viscous", "contact"):
        if ceiling and g in ceiling[0]:
            lines.append(f"Machine ceiling for 2 threads, {g} model: two bare-step processes at "
                         "once ran " + " and ".join(
                             f"{c[g]['speedup']:.2f}x one ({100 * c[g]['steal_share']:.0f} % of "
                             "CPU time stolen)" for c in ceiling)
                         + " (at the start and at the end of the run).")
    for g, s in result["thread_speedup_wall"].items():
        lines.append(f"2-thread speed-up (wall), mujoco {g}: {s['sample']:.2f}x on the sample "
                     f"(single-gait probes: {', '.join(f'{x:.2f}' for x in s['probes'])}).")
    for g, s in result["steps"].items():
        dt = s["engine_dt_sample"]
        lines.append(
            f"mujoco {g}: bare mj_step {s['bare_us_per_step']:.1f} CPU us/step; python "
            f"loop {', '.join(f'{x:.1f}' for x in s['python_loop_us_per_step'])} "
            f"CPU us/step (probes); engine steps on the probes "
            f"{', '.join(str(x) for x in s['engine_steps_probe'])} at dt "
            f"{', '.join(f'{x * 1e3:.3g}' for x in s['engine_dt_probe'])} ms; sample dt "
            f"{dt['min'] * 1e3:.3g}-{dt['max'] * 1e3:.3g} ms; sample steps "
            f"{s['estimated_steps_sample']} (rollouts counted {s['rollout_steps_sample']}).")
    return lines


def main(argv: list[str] | None = None) -> int:
    args, plan = methods.setup(__doc__, argv)
    t0 = time.perf_counter()
    log = bench.stamped_log(t0)
    robot, sim = Robot(), Simulation()
    gaits = Gaits.draw(plan, args.seed)
    load_start = os.getloadavg()
    log("machine ceiling: the bare step loop in one and in two processes")
    ceiling = [ceilings(plan)]
    log("warm-up (compile and calibrate each model)")
    methods.warm_up(gaits.probes)
    log("tight references")
    refs = tight.tight_references(gaits, plan, log, analytic=False)
    rows = Rows(refs["ref"], gaits.error_probes)
    speedup, steps_info = measure(gaits, plan, rows, robot, sim, log)
    log("machine ceiling again")
    ceiling.append(ceilings(plan))
    result = {**methods.header(plan, args.seed, gaits, load_start), **tight.as_json(refs),
              "rows": rows.rows, "thread_speedup_wall": speedup, "machine_ceiling": ceiling,
              "steps": steps_info, "wall_s": time.perf_counter() - t0}
    text = "\n".join(methods.preamble(result) + methods.main_table(rows.rows) + [""]
                     + notes(result) + methods.status_notes(rows.rows) + tight.notes(result))
    bench.write_outputs("benchmark_mujoco", text + f"\n\n(benchmark wall time "
                        f"{result['wall_s']:.0f} s)", result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
