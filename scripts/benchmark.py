"""Cost and accuracy of every way snakemj can score a gait, measured side by side in one run.

Rows (per gait, n = 6 snake, default Robot and Controller):

* ``bare mj_step``: ``mujoco.mj_step(nstep=N)`` on the engine's compiled model with the
  engine's time step and step count N (constant ctrl; the cost floor of MuJoCo).
* ``python loop``: mj_step with the reference slope set in ``ctrl`` and the sensors
  read in Python at every step (one gait at a time; power by the plain rectangle rule).
* ``engine 1 thread`` / ``engine 2 threads``: ``evaluate(backend="mujoco", nthread=1|2)``.
* ``solve_ivp``: the analytic eq. 4 closed loop by :func:`snakemj.engine.analytic_backend.simulate_ivp`
  (scipy DOP853, rtol 1e-6, atol 1e-9; warm start, settle, one measured cycle).
* ``analytic``: ``evaluate(backend="analytic")`` (batched fixed-step RK4 in numpy).
* ``kinematic``: ``evaluate(backend="kinematic")`` (perfect tracking).

The machine's own ceiling for 2 threads is measured too, on each ground's model: the bare
step loop in one process, then in two processes at once (no shared state, no GIL); on a virtual machine
whose two vCPUs do not get two cores' worth when both are busy (CPU "steal"), that
ratio, not 2, bounds any 2-thread speed-up. The steal share of the run is read from
``/proc/stat``.

Cost is wall time per gait for single gaits at alpha 30 deg, beta 60 deg and omega
0.5, 2 and 5 rad/s (each a batch of one; median over repeats where a run is cheap),
and over a seeded random sample of the report's 9000-point grid evaluated as one
batch; the full-grid figure is that per-gait cost times 9000 (an extrapolation).
Errors are relative to the tight reference (``snakemj.params.TIGHT``) of the same
model: MuJoCo at TIGHT on the same ground for the MuJoCo rows, the analytic model
at TIGHT for the others (``--quick`` uses MuJoCo viscous at TIGHT for those; the
exact viscous MJCF agrees with it to ~1e-7). Every first call (model compilation
and calibration) is made before timing.

The stage breakdown is :mod:`benchmark_breakdown`'s, on the same sample.

Usage: ``python scripts/benchmark.py [--seed S] [--repeats N] [--quick] [--out DIR]``; the
results go to ``renders/benchmarks/benchmark.{md,json}`` unless ``--out`` names another folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import sys
import time
from typing import Any, Callable

import mujoco
import numpy as np
import scipy

import _bench as bench
from _bench import Clock, EnginePlan
from benchmark_breakdown import all_backends, table
from snakemj.engine import analytic_backend, mujoco_backend
from snakemj.engine.evaluate import Evaluation, evaluate
from snakemj.params import TIGHT, Controller, Robot, Simulation
from snakemj.physics.gait import reference_slopes

GROUNDS = ("viscous", "contact")
OMEGAS = (0.5, 2.0, 5.0)  # rad/s, single-gait probes
PROBE_DEG = (30.0, 60.0)  # alpha, beta of the probes, deg
GRID_POINTS = 9000
IVP_RTOL, IVP_ATOL = 1e-6, 1e-9
FAST_SPEED = 0.1  # m/s; relative speed errors are quoted only for gaits at least this fast


@dataclasses.dataclass(frozen=True)
class Plan:
    """How much to measure."""

    sample: int  # grid gaits timed as one batch
    error_probes: tuple[int, ...]  # probes (indices into OMEGAS) compared with TIGHT
    error_sample: int  # first sample gaits compared with MuJoCo at TIGHT
    analytic_error_sample: int  # first sample gaits compared with the analytic model at TIGHT
    ivp_sample: int  # first sample gaits also run through solve_ivp
    repeats: int  # repeats of a cheap single-gait run (median)
    cheap_s: float  # a run shorter than this is repeated, s
    analytic_tight: bool  # analytic model at TIGHT as reference (else MuJoCo viscous TIGHT)
    ceiling_steps: int = 60000  # bare steps per process in the 2-process ceiling


# The analytic model at TIGHT costs ~1 ms per RK4 step in numpy whatever the batch, and a
# batch runs as long as its slowest gait, so FULL compares it on fewer gaits than MuJoCo.
FULL = Plan(sample=512, error_probes=(0, 1, 2), error_sample=8, analytic_error_sample=4,
            ivp_sample=4, repeats=5, cheap_s=2.0, analytic_tight=True)
# QUICK (about a minute): the reference only at omega 5 (omega 0.5 at TIGHT alone takes ~45 s).
QUICK = Plan(sample=4, error_probes=(2,), error_sample=0, analytic_error_sample=0,
             ivp_sample=0, repeats=1, cheap_s=0.0, analytic_tight=False, ceiling_steps=2000)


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


def run_ivp(gaits: np.ndarray, robot: Robot, sim: Simulation) -> tuple[np.ndarray, np.ndarray,
                                                                         np.ndarray]:
    """(B, 2) wall and CPU seconds (warm start included), (B,) power W and speed m/s."""
    sec, power, speed = np.empty((len(gaits), 2)), np.empty(len(gaits)), np.empty(len(gaits))
    for b, g in enumerate(gaits):
        clock = Clock()
        start = analytic_backend.warm_start(g[None, :], robot, Controller())
        y0 = (start[0] if isinstance(start, tuple) else start)[0]  # (y0, ratio) or y0
        out = analytic_backend.simulate_ivp(g, y0, robot, controller=Controller(),
                                     t_measure=sim.settle_time, cycles=1,
                                     rtol=IVP_RTOL, atol=IVP_ATOL)
        sec[b] = clock.read()
        power[b], speed[b] = out["power"], out["speed"]
    return sec, power, speed


# --- the measurement ----------------------------------------------------------------

def _ceilings(plan: Plan) -> dict:
    """The 2-process ceiling on each ground's model (contact steps cost about twice as much)."""
    return {"viscous": bench.machine_ceiling(plan.ceiling_steps, ground="viscous"),
            "contact": bench.machine_ceiling(plan.ceiling_steps // 2, ground="contact")}


def rel_err(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.abs(np.asarray(x, float) - ref) / np.abs(ref)


def _fast_rel(v: np.ndarray, ref: np.ndarray) -> float | None:
    """Max relative speed error over gaits faster than FAST_SPEED (None if there are none)."""
    fast = np.abs(ref) >= FAST_SPEED
    return float(np.nanmax(rel_err(v[fast], ref[fast]))) if fast.any() else None


@dataclasses.dataclass(frozen=True)
class Gaits:
    """The gaits of a run: probes, the grid, its sample and the sets checked against TIGHT."""

    probes: np.ndarray  # (3, 3) alpha, beta at PROBE_DEG and each of OMEGAS
    grid: np.ndarray  # (9000, 3) the report's grid
    sample: np.ndarray  # (plan.sample, 3) seeded draw from the grid
    error_sets: dict[str, np.ndarray]  # 'mujoco' | 'analytic' -> gaits compared with TIGHT
    error_probes: list[int]  # indices into OMEGAS of the probes in the error sets

    @classmethod
    def draw(cls, plan: Plan, seed: int) -> "Gaits":
        probes = np.array([[math.radians(PROBE_DEG[0]), math.radians(PROBE_DEG[1]), w]
                           for w in OMEGAS])
        grid = bench.report_grid()
        sample = grid[np.random.default_rng(seed).choice(len(grid), plan.sample, replace=False)]
        ep = list(plan.error_probes)
        # Error sets: the chosen probes, then the first gaits of the sample.
        sets = {"mujoco": np.concatenate([probes[ep], sample[:plan.error_sample]]),
                "analytic": np.concatenate([probes[ep], sample[:plan.analytic_error_sample]])}
        return cls(probes, grid, sample, sets, ep)


def warm_up(probes: np.ndarray) -> None:
    """Compile and calibrate every model before anything is timed."""
    cheap = Simulation(settle_time=0.0, max_cycles=1)
    for ground in GROUNDS:
        evaluate(probes[2:], backend="mujoco", ground=ground, sim=cheap, nthread=1)
    evaluate(probes[2:], backend="analytic", sim=cheap)
    evaluate(probes[2:], backend="kinematic")


def tight_references(gaits: Gaits, plan: Plan, log: Callable[[str], None]) -> dict:
    """The TIGHT references of the error sets, their cost and the cross-check between them.

    Returns:
        ``ref`` (key -> Evaluation: each ground, and 'analytic'), ``seconds`` (key -> wall
        s), ``note`` (what the analytic rows are compared with) and ``cross`` (MuJoCo
        viscous against the analytic model at TIGHT, or None under ``--quick``).
    """
    ref: dict[str, Evaluation] = {}
    seconds: dict[str, float] = {}

    def reference(key: str, G: np.ndarray, **options: Any) -> None:
        log(f"  {key} at TIGHT on {len(G)} gaits")
        clock = Clock()
        ref[key] = evaluate(G, sim=TIGHT, **options)
        seconds[key] = clock.read()[0]
        log(f"  ... {seconds[key]:.1f} s wall")

    sets = gaits.error_sets
    for ground in GROUNDS:
        reference(ground, sets["mujoco"], backend="mujoco", ground=ground, nthread=2)
    k = len(sets["analytic"])
    if not plan.analytic_tight:
        ref["analytic"] = ref["viscous"].take(np.arange(k))
        return {"ref": ref, "seconds": seconds, "cross": None, "note":
                "MuJoCo viscous at TIGHT (stand-in for the analytic model at TIGHT, --quick)"}
    reference("analytic", sets["analytic"], backend="analytic")
    v = ref["viscous"].take(np.arange(k))
    cross = {"power": float(np.nanmax(rel_err(v.power, ref["analytic"].power))),
             "speed": float(np.nanmax(rel_err(v.speed, ref["analytic"].speed))), "gaits": k}
    return {"ref": ref, "seconds": seconds, "cross": cross, "note": "analytic model at TIGHT"}


class Rows:
    """The result table: one row per method and ground, errors against the references."""

    def __init__(self, ref: dict[str, Evaluation], error_probes: list[int]) -> None:
        self.ref, self.ep, self.rows = ref, error_probes, []

    def add(self, method: str, ground: str, probe: np.ndarray, sample_s: np.ndarray | None,
            n_sample: int, values: tuple | None, ref_key: str,
            steps_sample: float | None = None, status: Evaluation | None = None) -> dict:
        """Add a row.

        Args:
            probe: (3, 2) wall, CPU s per probe gait. sample_s: (2,) wall, CPU s per gait.
            values: (probe power (3,), probe speed (3,), sample power, sample speed) or None.
            ref_key: the reference the values are compared with.
        """
        row = {
            "method": method, "ground": ground,
            "wall_s_probe": [float(x) for x in probe[:, 0]],
            "cpu_s_probe": [float(x) for x in probe[:, 1]],
            "wall_s_per_gait_sample": None if sample_s is None else float(sample_s[0]),
            "cpu_s_per_gait_sample": None if sample_s is None else float(sample_s[1]),
            "n_sample": n_sample,
            "full_grid_core_h":
                None if sample_s is None else float(sample_s[1]) * GRID_POINTS / 3600,
            "steps_per_gait_sample": steps_sample,
            "power_err_probe": [None] * len(OMEGAS), "speed_err_probe": [None] * len(OMEGAS),
            "power_err_max": None, "speed_err_max": None, "n_err": 0,
            "status": None if status is None else
            {str(k): int(c) for k, c in zip(*np.unique(status.status, return_counts=True))},
        }
        if values is not None:
            row.update(self._errors(values, self.ref[ref_key], row))
        self.rows.append(row)
        return row

    def _errors(self, values: tuple, r: Evaluation, row: dict) -> dict:
        ep = self.ep
        probe_p, probe_v, sample_p, sample_v = (np.asarray(x, float) for x in values)
        n_s = min(len(sample_p), len(r) - len(ep))
        p = np.concatenate([probe_p[ep], sample_p[:n_s]])
        v = np.concatenate([probe_v[ep], sample_v[:n_s]])
        pe = rel_err(p, r.power[:len(p)])
        se = np.abs(v - r.speed[:len(v)])  # m/s: some gaits barely move, so not relative
        for j, i in enumerate(ep):
            row["power_err_probe"][i], row["speed_err_probe"][i] = float(pe[j]), float(se[j])
        return dict(power_err_max=float(np.nanmax(pe)), speed_err_max=float(np.nanmax(se)),
                    n_err=len(pe), power=p.tolist(), speed=v.tolist(),
                    speed_rel_err_max_fast=_fast_rel(v, r.speed[:len(v)]))


def probe_runs(fn: Callable[[int], Any], plan: Plan) -> tuple[np.ndarray, list]:
    """(3, 2) median wall and CPU s of fn(i) for each probe i, and the results."""
    times, outs = np.empty((len(OMEGAS), 2)), []
    for i in range(len(OMEGAS)):
        wall, cpu, out = bench.timed(lambda: fn(i), repeats=plan.repeats, cheap_s=plan.cheap_s)
        times[i] = wall, cpu
        outs.append(out)
    return times, outs


def sample_run(fn: Callable[[], Any], n: int) -> tuple[np.ndarray, Any]:
    """(2,) wall and CPU s per gait of one call fn() on n gaits, and its result."""
    clock = Clock()
    out = fn()
    return np.array(clock.read()) / n, out


def engine_rows(ground: str, gaits: Gaits, plan: Plan, rows: Rows) -> dict:
    """The engine's rows on one ground, 1 and 2 threads; returns what the floor rows need."""
    probes, sample = gaits.probes, gaits.sample
    eng = {}
    for nthread in (1, 2):
        def run(G, nthread=nthread):
            return bench.recorded_evaluate(G, ground=ground, nthread=nthread)
        probe_t, probe_out = probe_runs(lambda i: run(probes[i:i + 1]), plan)
        sample_t, sample_out = sample_run(lambda: run(sample), len(sample))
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


def analytic_rows(gaits: Gaits, plan: Plan, rows: Rows, robot: Robot, sim: Simulation) -> None:
    """The solve_ivp, analytic and kinematic rows (all against the analytic reference)."""
    probes, sample = gaits.probes, gaits.sample
    ivp_set = np.concatenate([probes, sample[:plan.ivp_sample]])
    ivp_t, ivp_p, ivp_v = run_ivp(ivp_set, robot, sim)
    k = len(OMEGAS)
    rows.add(f"solve_ivp DOP853 rtol {IVP_RTOL:g}", "-", ivp_t[:k],
             ivp_t[k:].mean(axis=0) if plan.ivp_sample else None, plan.ivp_sample,
             (ivp_p[:k], ivp_v[:k], ivp_p[k:], ivp_v[k:]), "analytic")
    for backend in ("analytic", "kinematic"):
        probe_t, probe_ev = probe_runs(lambda i: evaluate(probes[i:i + 1], backend=backend),
                                       plan)
        probe_ev = Evaluation.concatenate(probe_ev)
        sample_t, sev = sample_run(lambda: evaluate(sample, backend=backend), len(sample))
        rows.add(f"{backend} backend", "-", probe_t, sample_t, len(sample),
                 (probe_ev.power, probe_ev.speed, sev.power, sev.speed), "analytic", status=sev)


def measure_all(plan: Plan, seed: int, log: Callable[[str], None]) -> dict:
    """Run every measurement; returns a JSON-ready dict (see :func:`markdown`)."""
    robot, sim = Robot(), Simulation()
    gaits = Gaits.draw(plan, seed)
    load_start = os.getloadavg()
    log("machine ceiling: the bare step loop in one and in two processes")
    ceiling = [_ceilings(plan)]
    log("warm-up (compile and calibrate each model)")
    warm_up(gaits.probes)
    log("tight references")
    refs = tight_references(gaits, plan, log)
    rows = Rows(refs["ref"], gaits.error_probes)
    speedup: dict[str, dict] = {}
    steps_info: dict[str, dict] = {}
    for ground in GROUNDS:
        log(f"mujoco {ground}: engine")
        eng = engine_rows(ground, gaits, plan, rows)
        speedup[ground] = eng["speedup"]
        log(f"mujoco {ground}: bare mj_step and python loop")
        steps_info[ground] = floor_rows(ground, eng, gaits, plan, rows, robot, sim)
    log("analytic: solve_ivp, analytic and kinematic backends")
    analytic_rows(gaits, plan, rows, robot, sim)
    log(f"kinematic backend on the whole {len(gaits.grid)}-gait grid (measured, not extrapolated)")
    clock = Clock()
    kin_grid = evaluate(gaits.grid, backend="kinematic")
    wall, cpu = clock.read()
    full_grid = {"kinematic": {"gaits": len(gaits.grid), "wall_s": wall, "cpu_s": cpu,
                               "ok": int((kin_grid.status == "ok").sum())}}
    log("breakdown of evaluate on the sample")
    stages = all_backends(gaits.sample)
    log("machine ceiling again")
    ceiling.append(_ceilings(plan))
    references = {k: {"gaits_deg": _deg(v.gaits), "power": v.power.tolist(),
                      "speed": v.speed.tolist(), "cycles": v.cycles.tolist(),
                      "status": v.status.tolist()} for k, v in refs["ref"].items()}
    return {
        "machine": _machine(load_start),
        "plan": dataclasses.asdict(plan), "seed": seed,
        "simulation": dataclasses.asdict(sim), "tight": dataclasses.asdict(TIGHT),
        "probes_deg": _deg(gaits.probes), "sample_deg": _deg(gaits.sample),
        "reference": refs["note"], "reference_wall_s": refs["seconds"],
        "references": references, "tight_cross_check": refs["cross"],
        "rows": rows.rows, "thread_speedup_wall": speedup, "machine_ceiling": ceiling,
        "steps": steps_info,
        "breakdown_cpu_s": stages, "full_grid_measured": full_grid,
    }


def _machine(load_start: tuple[float, float, float]) -> dict:
    return {
        "cpus": os.cpu_count(), "cpu": bench.cpu_name(), "python": platform.python_version(),
        "mujoco": mujoco.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
        "loadavg_start": list(load_start), "loadavg_end": list(os.getloadavg()),
    }


def _deg(gaits: np.ndarray) -> list:
    return np.column_stack([np.degrees(gaits[:, :2]), gaits[:, 2]]).round(6).tolist()


# --- output -------------------------------------------------------------------------------

def _fmt(x: float | None, spec: str = ".3g") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def markdown(result: dict) -> str:
    """The results as markdown: the main table, speed-ups, step costs and the breakdown."""
    return "\n".join(_preamble(result) + _main_table(result) + [""] + _notes(result)
                     + ["", "Where the time goes (one evaluate call on the sample, nthread=1, "
                        "CPU s):", ""] + table(result["breakdown_cpu_s"]))


def _preamble(result: dict) -> list[str]:
    m, plan = result["machine"], result["plan"]
    la0, la1 = m["loadavg_start"][0], m["loadavg_end"][0]
    return [
        f"Machine: {m['cpus']} cores, {m['cpu']}; Python {m['python']}, MuJoCo {m['mujoco']}, "
        f"numpy {m['numpy']}, scipy {m['scipy']}. 1-min load average {la0:.1f} at start, "
        f"{la1:.1f} at end (above {m['cpus']} means other processes shared the cores: CPU "
        "times are much less affected than wall times and the 2-thread speed-up).",
        f"Probes: alpha {PROBE_DEG[0]:g} deg, beta {PROBE_DEG[1]:g} deg, omega "
        f"{', '.join(f'{w:g}' for w in OMEGAS)} rad/s, each a batch of one (CPU s, median of up "
        f"to {plan['repeats']} runs when a run takes < {plan['cheap_s']:g} s). "
        f"Sample: {plan['sample']} grid gaits (seed {result['seed']}) as one batch; "
        f"full grid = sample CPU s per gait x {GRID_POINTS} (extrapolated, core-hours).",
        "Errors: max relative error against TIGHT over the probes at omega "
        f"{', '.join(f'{OMEGAS[i]:g}' for i in plan['error_probes'])} rad/s plus the "
        f"first sample gaits: {plan['error_sample']} for the MuJoCo rows (MuJoCo at "
        f"TIGHT on the same ground), {plan['analytic_error_sample']} for the others "
        f"({result['reference']}; solve_ivp: at most {plan['ivp_sample']}); n in the "
        "last column.",
        "",
    ]


def _main_table(result: dict) -> list[str]:
    lines = [
        "| method | ground | CPU s/gait w=0.5 | w=2 | w=5 | CPU s/gait sample | wall s/gait sample "
        "| full grid (core-h, est.) | steps/gait | CPU us/step | overhead vs bare "
        "| power rel err | speed err (m/s) | speed rel err (v > 0.1 m/s) | n |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        p = r["cpu_s_probe"]
        has_err = r["n_err"] > 0
        lines.append(
            f"| {r['method']} | {r['ground']} | {_fmt(p[0])} | {_fmt(p[1])} | {_fmt(p[2])} "
            f"| {_fmt(r['cpu_s_per_gait_sample'])} | {_fmt(r['wall_s_per_gait_sample'])} "
            f"| {_fmt(r['full_grid_core_h'])} "
            f"| {_fmt(r['steps_per_gait_sample'], '.0f')} "
            f"| {_fmt(r.get('cpu_us_per_step_sample'))} | {_fmt(r.get('overhead_vs_bare'))} "
            f"| {_fmt(r['power_err_max'] if has_err else None, '.1e')} "
            f"| {_fmt(r['speed_err_max'] if has_err else None, '.1e')} "
            f"| {_fmt(r.get('speed_rel_err_max_fast'), '.1e')} | {r['n_err']} |"
        )
    return lines


def _notes(result: dict) -> list[str]:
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
        lines.append(_steps_note(g, s))
    for name, g in result.get("full_grid_measured", {}).items():
        lines.append(f"{name} backend on the whole {g['gaits']}-gait grid in one call: "
                     f"{g['wall_s']:.1f} s wall, {g['cpu_s']:.1f} CPU s ({g['ok']} gaits ok).")
    for r in result["rows"]:
        if r["status"] and any(k != "ok" for k in r["status"]):
            lines.append(f"{r['method']} {r['ground']} sample status: {r['status']}.")
    if result["tight_cross_check"]:
        c = result["tight_cross_check"]
        lines.append(f"Tight references: MuJoCo viscous vs analytic at TIGHT differ by at most "
                     f"{c['power']:.1e} (power), {c['speed']:.1e} (speed) on {c['gaits']} gaits.")
    lines.append("Tight reference cost (wall): " + ", ".join(
        f"{k} {v:.0f} s" for k, v in result["reference_wall_s"].items()))
    return lines


def _steps_note(ground: str, s: dict) -> str:
    dt = s["engine_dt_sample"]
    return (f"mujoco {ground}: bare mj_step {s['bare_us_per_step']:.1f} CPU us/step; python "
            f"loop {', '.join(f'{x:.1f}' for x in s['python_loop_us_per_step'])} "
            f"CPU us/step (probes); engine steps on the probes "
            f"{', '.join(str(x) for x in s['engine_steps_probe'])} at dt "
            f"{', '.join(f'{x * 1e3:.3g}' for x in s['engine_dt_probe'])} ms; sample dt "
            f"{dt['min'] * 1e3:.3g}-{dt['max'] * 1e3:.3g} ms; sample steps "
            f"{s['estimated_steps_sample']} (rollouts counted {s['rollout_steps_sample']}).")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the grid sample")
    bench.add_options(parser, repeats=FULL.repeats)
    args = bench.parse(parser, argv)
    plan = dataclasses.replace(QUICK if args.quick else FULL, repeats=args.repeats)
    t0 = time.perf_counter()
    result = measure_all(plan, args.seed, bench.stamped_log(t0))
    result["wall_s"] = time.perf_counter() - t0
    text = markdown(result) + f"\n\n(benchmark wall time {result['wall_s']:.0f} s)"
    bench.write_outputs("benchmark", text, result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
